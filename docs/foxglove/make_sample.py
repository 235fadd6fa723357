"""Cut tests/data/foxglove_session.mcap out of a real session, for the layouts' test.

    rowpilot launch graph.yaml --duration 25 --set bus.hub=tcp/127.0.0.1:7641 \
        --set sim_steer.link=/tmp/s/steer --set steer.port=/tmp/s/steer \
        --set sim_gnss.link=/tmp/s/gnss --set gnss.port=/tmp/s/gnss \
        --set recorder.output=/tmp/s/session.mcap --set monitor.picture=/tmp/s/view.png
    python docs/foxglove/make_sample.py /tmp/s/session_000.mcap --start 4 --end 5.1

The window is replayed onto a private hub (the real Replayer) and recorded again (the real Recorder,
the graph's settings: JPEG colour), without the depth and simulator-truth keys that no layout
shows, so the file stays small (about half a megabyte) and holds every topic a layout names.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from rowpilot.bus import BusConfig, open_session
from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.replay import Replayer, ReplayOptions, key_matches
from rowpilot.recorder.testkit import free_port
from rowpilot.recorder.writer import Recorder, RecorderParams

OUT = Path(__file__).resolve().parents[2] / "tests" / "data" / "foxglove_session.mcap"
LEFT_OUT = ("camera/depth", "front/depth", "sim/truth", "sim/pose", "clock")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session")
    ap.add_argument("--start", type=float, default=4.0)
    ap.add_argument("--end", type=float, default=6.5)
    ap.add_argument("-o", "--output", default=str(OUT))
    a = ap.parse_args(argv)
    with McapReader(a.session) as rd:
        keys = sorted({c.metadata["zenoh.key"] for c in rd.require_summary().channels.values()
                       if "zenoh.key" in c.metadata and not key_matches(LEFT_OUT, c.metadata["zenoh.key"])})
    session = open_session(BusConfig(hub=f"tcp/127.0.0.1:{free_port()}"), hub=True)
    out = Path(a.output)
    out.unlink(missing_ok=True)
    rec = Recorder(RecorderParams(output=str(out), keys=tuple(keys), image_format="jpeg")).start()
    rec.subscribe(session)
    time.sleep(0.5)
    Replayer(a.session, session, ReplayOptions(start_s=a.start, end_s=a.end, keys=tuple(keys), progress=False,
                                               interactive=False, wait_subscribers_s=5)).run()
    time.sleep(0.5)
    files = rec.stop()
    session.close()
    print(*files)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
