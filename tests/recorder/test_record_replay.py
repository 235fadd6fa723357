"""Record a live bus with `rowpilot record`, `info` it, `replay` it: the same payloads come back."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import time

from mcap.reader import make_reader

from rowpilot.recorder.testkit import Collector, Sources, rowpilot, run_rowpilot, stop, wait_recorder_ready
from rowpilot.recorder.reader import McapReader

N = 60  # frames at 30 Hz: 2 s (the record_live fixture's)


def test_record_info_replay_gives_back_every_payload(record_live, replay_fast, tmp_path):
    out = tmp_path / "live.mcap"
    src = record_live(out, "rover/1/camera/**")

    # info: every key with its schema, count, rate and no drops
    r = run_rowpilot("info", "--json", str(out))
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    keys = {k["topic"]: k for k in info["keys"]}
    assert keys["rover/1/camera/rgb"]["schema"] == "foxglove.RawImage"
    assert keys["rover/1/camera/depth"]["schema"] == "foxglove.RawImage"
    assert keys["rover/1/camera/info"]["schema"] == "CameraInfo"
    assert keys["rover/1/camera/info/foxglove"]["schema"] == "foxglove.CameraCalibration"
    for k in ("rgb", "depth", "info"):
        ki = keys[f"rover/1/camera/{k}"]
        assert ki["count"] == N and ki["dropped"] == 0 and ki["seq_gaps"] == 0
        assert 25.0 < ki["rate_hz"] < 36.0  # published at 30 Hz; receive-time jitter on a shared VM
    assert 1.6 < info["duration_s"] < 2.6  # 59 periods of 33 ms
    text = run_rowpilot("info", str(out)).stdout
    assert "duration:" in text and "rover/1/camera/rgb" in text and "foxglove.RawImage" in text

    # times: log_time is receive time, publish_time the source stamp (a little earlier)
    with McapReader(out) as rd:
        lag = [m.log_time - m.publish_time for m in rd.messages(topics={"rover/1/camera/rgb"})]
        seqs = [m.sequence for m in rd.messages(topics={"rover/1/camera/rgb"})]
    assert seqs == list(range(1, N + 1))
    assert all(0 <= d < 2_000_000_000 for d in lag)

    # replay as fast as possible into a subscriber: the same bytes per key, in order
    samples = replay_fast(out, 3 * N)
    for k in ("camera/rgb", "camera/depth", "camera/info"):
        mine = [hashlib.sha256(p).hexdigest() for key, _, p in samples if key == f"rover/1/{k}"]
        assert mine == src.sent[k], k
    assert not [key for key, _, _ in samples if key.endswith("/foxglove")]
    enc = {key: e for key, e, _ in samples}
    assert enc["rover/1/camera/info"] == "application/json;CameraInfo"


def test_replay_paces_by_recorded_time_and_filters_keys_window_and_remaps(hub, tmp_path):
    endpoint, session = hub
    out = tmp_path / "paced.mcap"
    rec = rowpilot("record", "-o", str(out), "--connect", endpoint, "rover/1/**")
    try:
        wait_recorder_ready(session)
        Sources(session).run(45, rate_hz=30.0)  # 1.5 s
        time.sleep(0.3)
    finally:
        stop(rec)
    got = Collector(session, "rover/9/**")
    try:
        t0 = time.monotonic()
        r = run_rowpilot("replay", str(out), "--rate", "2", "--start", "0.5", "--keys", "camera/rgb",
                         "--remap", "rover/1=rover/9", "--connect", endpoint, "--wait-subscribers", "10",
                         "--no-progress")
        wall = time.monotonic() - t0
        assert r.returncode == 0, r.stderr
        got.wait(1, 1.0)
    finally:
        got.close()
    keys = {k for k, _, _ in got.samples}
    assert keys == {"rover/9/camera/rgb"}
    # 1.5 s recording minus the first 0.5 s = ~30 frames, at twice the speed: ~0.5 s of pacing
    assert 27 <= len(got.samples) <= 31
    assert wall > 0.45  # it waited for the recorded times (not as fast as possible)


def test_kill_9_then_recover_loses_at_most_the_last_second(hub, tmp_path):
    endpoint, session = hub
    out = tmp_path / "crash.mcap"
    rec = rowpilot("record", "-o", str(out), "--connect", endpoint, "rover/1/**")
    wait_recorder_ready(session)
    src = Sources(session)
    t0 = time.monotonic()
    i = 0
    killed_at = None
    while time.monotonic() - t0 < 3.5:
        src.publish(i)
        i += 1
        if killed_at is None and time.monotonic() - t0 > 2.5:
            os.kill(rec.pid, signal.SIGKILL)
            killed_at = time.time()
        time.sleep(1 / 30)
    rec.communicate(timeout=10)
    assert rec.returncode == -signal.SIGKILL

    r = run_rowpilot("info", str(out))
    # read by scanning, flagged, and an error: the file needs recovering
    assert r.returncode == 1 and "truncated" in r.stdout and "rowpilot recover" in r.stderr
    r = run_rowpilot("replay", str(out), "--connect", endpoint, "--no-progress")
    assert r.returncode == 1 and "rowpilot recover" in r.stderr and str(out) in r.stderr

    fixed = tmp_path / "crash.recovered.mcap"
    r = run_rowpilot("recover", str(out))
    assert r.returncode == 0, r.stderr
    assert str(fixed) in r.stdout
    with open(fixed, "rb") as f:  # an independent reader, CRCs on
        reader = make_reader(f, validate_crcs=True)
        seqs = sorted(m.sequence for _s, ch, m in reader.iter_messages() if ch.topic == "rover/1/camera/rgb")
    assert seqs, "nothing survived the kill"
    assert seqs == list(range(1, len(seqs) + 1))  # a clean prefix: nothing lost in the middle
    sent_before = [seq for seq, t in src.sent_at if t < killed_at - 1.0]
    assert sent_before and max(sent_before) <= seqs[-1], (max(sent_before), seqs[-1])


def test_replace_replays_only_the_sources_and_drives_the_clock(hub, tmp_path):
    from rowpilot.messages import decode
    from rowpilot.messages.common import Clock
    from rowpilot.recorder.replay import Replayer, ReplayOptions
    from rowpilot.recorder.testkit import T0, write_sample_recording

    endpoint, session = hub
    files, _ = write_sample_recording(tmp_path / "src.mcap", n=10)  # camera/rgb, depth, info + node/rows/health
    got = Collector(session, "rover/**")
    try:
        opt = ReplayOptions(rate=0, sources_only=True, clock_key="rover/1/clock", progress=False, interactive=False,
                            wait_subscribers_s=5)
        rp = Replayer(files[0], session, opt)
        st = rp.run()
        rp.close()
        got.wait(60, 5.0)
    finally:
        got.close()
    keys = [k for k, _, _ in got.samples]
    assert set(keys) == {"rover/1/camera/rgb", "rover/1/camera/depth", "rover/1/camera/info", "rover/1/clock"}
    assert st.published == 60  # 30 source messages, each after its clock tick
    ticks = [decode(p, Clock).stamp_ns for k, _, p in got.samples if k == "rover/1/clock"]
    assert ticks[0] == T0 + 1_000_000 and ticks == sorted(ticks)  # the recorded receive times


def test_space_pauses_and_right_arrow_steps_on_a_terminal(hub, tmp_path):
    import pty
    import subprocess
    import sys

    from rowpilot.recorder.testkit import write_sample_recording

    endpoint, session = hub
    files, _ = write_sample_recording(tmp_path / "tty.mcap", n=40)  # 1.3 s of recording, 4 keys
    got = Collector(session, "rover/1/camera/rgb")
    master, slave = pty.openpty()
    p = subprocess.Popen([sys.executable, "-m", "rowpilot.cli", "replay", files[0], "--keys", "camera/rgb",
                          "--rate", "0.5", "--connect", endpoint, "--wait-subscribers", "10"],
                         stdin=slave, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert got.wait(3, 20.0)
        os.write(master, b" ")  # pause
        time.sleep(0.5)
        n_paused = len(got.samples)
        time.sleep(1.0)
        assert len(got.samples) == n_paused  # nothing while paused (at rate 0.5, 15 would have come)
        os.write(master, b"\x1b[C")  # right arrow: one message
        assert got.wait(n_paused + 1, 5.0)
        time.sleep(0.5)
        assert len(got.samples) == n_paused + 1
        os.write(master, b" ")  # resume
        _, err = p.communicate(timeout=30)
    finally:
        got.close()
        os.close(master)
        os.close(slave)
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    got.wait(40, 2.0)
    assert len(got.samples) == 40
    assert "paused" in err  # the progress bar said so


def test_zdepth_recorded_live_replays_the_same_depth_bytes_and_no_preview(record_live, replay_fast, tmp_path):
    out = tmp_path / "zdepth.mcap"
    src = record_live(out, "--depth-format", "zdepth", "rover/1/camera/**")
    info = {k["topic"]: k for k in json.loads(run_rowpilot("info", "--json", str(out)).stdout)["keys"]}
    assert info["rover/1/camera/depth"]["schema"] == "foxglove.CompressedImage"
    assert info["rover/1/camera/rgb"]["schema"] == "foxglove.RawImage"  # colour stays as --image-format says
    assert 3 <= info["rover/1/camera/depth/preview"]["count"] <= 5  # 2 Hz over the 2 s of frames
    samples = replay_fast(out, 3 * N)
    depth = [hashlib.sha256(p).hexdigest() for key, _, p in samples if key == "rover/1/camera/depth"]
    assert depth == src.sent["camera/depth"]  # lossless: header, stamp, seq and every pixel
    assert not [key for key, _, _ in samples if key.endswith("/preview")]
