"""The README's run command: the default graph drives the simulated rover between its rows."""
import time
from pathlib import Path

import pytest

from rowpilot.messages.state import State
from rowpilot.testing import BusProbe, launch_graph

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_default_graph_drives_the_rover_along_its_rows_and_draws_the_picture(tmp_path):
    picture = tmp_path / "view.png"
    sets = [f"sim_steer.link={tmp_path}/steer", f"steer.port={tmp_path}/steer",
            f"sim_gnss.link={tmp_path}/gnss", f"gnss.port={tmp_path}/gnss", f"monitor.picture={picture}", f"recorder.output={tmp_path}/session.mcap"]
    args = [a for s in sets for a in ("--set", s)]
    with launch_graph((REPO / "graph.yaml").read_text(), tmp_path, *args) as g, \
            BusProbe(g.hub, g.namespace, ["state", "sim/truth"]) as probe:
        state = probe.wait("state", timeout_s=120, where=lambda s: isinstance(s, State) and s.valid
                           and s.gnss_quality == "rtk-fixed" and s.speed_mps > 0.5)
        # keep driving for a while: the rover stays on its line
        later = probe.wait("state", timeout_s=60, where=lambda s: isinstance(s, State) and s.stamp_ns > state.stamp_ns + 10e9)
        assert abs(later.xte_m) < 0.10
        truth = probe.received["sim/truth"][-1]
        assert abs(truth.centre_offset_m) < 0.25  # between its two rows (half a row spacing is 0.46 m)
        deadline = time.monotonic() + 30
        while not picture.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert picture.stat().st_size > 10_000
        assert "speed" in g.output() and "fix rtk-fixed" in g.output()
    # the session was recorded, and the file reads back (state among its keys)
    from rowpilot.recorder.reader import McapReader

    files = sorted(tmp_path.glob("session*.mcap"))
    assert files, g.output()[-2000:]
    with McapReader(files[0]) as rd:
        topics = {m.channel.topic for m in rd.messages()}
    assert {"rover/1/state", "rover/1/camera/rgb", "rover/1/gnss/fix"} <= topics
