"""`rowpilot replay FILE --foxglove PORT` driven by a real Foxglove WebSocket client: @foxglove/ws-protocol
under Node.js (tests/recorder/wsjs/drive.mjs: subscribe, play at 2x, pause, seek while paused, play).

Installs the npm packages into tests/recorder/wsjs (npm ci) when node_modules is missing.
"""
from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import pytest

from rowpilot.recorder import playback as pbk
from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.testkit import free_port, rowpilot, run_rowpilot, stop, write_sample_recording

WS_DIR = Path(__file__).resolve().parent / "wsjs"
SPEED, PLAY_S, SEEK_S = 2.0, 1.0, 8.0


@pytest.fixture(scope="module")
def drive(npm_packages):
    npm_packages(WS_DIR, "@foxglove/ws-protocol")
    return ["node", str(WS_DIR / "drive.mjs")]


def _serve(path, port, *extra):
    proc = rowpilot("replay", str(path), "--foxglove", str(port), "--no-progress", *extra)
    line = proc.stderr.readline()  # "replay: Foxglove WebSocket on ws://...": listening
    assert "Foxglove WebSocket on ws://127.0.0.1:" in line, line + proc.stderr.read()
    return proc


def test_foxglove_client_plays_pauses_and_seeks_the_recording(drive, tmp_path):
    files, _ = write_sample_recording(tmp_path / "fox.mcap", n=12 * 30)  # 12 s at 30 Hz
    with McapReader(files[0]) as rd:
        s = rd.require_summary()
        start, end = s.statistics.message_start_time, s.statistics.message_end_time
        recorded = {(m.channel.topic, m.log_time): hashlib.sha256(bytes(m.data)).hexdigest() for m in rd.messages()}
        topics = {c.topic for c in s.channels.values()}
    port = free_port()
    proc = _serve(files[0], port)
    try:
        r = subprocess.run([*drive, f"ws://127.0.0.1:{port}", str(SPEED), str(PLAY_S), str(SEEK_S)],
                           capture_output=True, text=True, timeout=60)
    finally:
        stop(proc)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    out = json.loads(r.stdout)
    info = out["serverInfo"]
    assert {"playbackControl", "time"} <= set(info["capabilities"])
    assert info["dataStartTime"]["sec"] * 10**9 + info["dataStartTime"]["nsec"] == start
    assert info["dataEndTime"]["sec"] * 10**9 + info["dataEndTime"]["nsec"] == end
    assert {c["topic"] for c in out["channels"]} == topics  # derived Foxglove channels included
    assert {c["schemaName"] for c in out["channels"]} >= {"foxglove.RawImage", "foxglove.CameraCalibration", "Health"}

    msgs = out["messages"]
    assert msgs, "no message arrived"
    for m in msgs:  # every message is the recorded one, byte for byte, at its recorded time
        assert recorded.get((m["topic"], int(m["logTime"]))) == m["sha256"], m
    st = {s["requestId"]: s for s in out["states"]}
    ph = out["phases"]

    # play at 2x for ~1 s: the time the pause found is 2x the wall time it played, and the messages kept up
    played_s = (ph["pause"]["sentMs"] - ph["play"]["stateMs"]) / 1e3
    at_pause = int(st["pause"]["currentTime"]) - start
    assert st["play"]["status"] == "Playing" and st["pause"]["status"] == "Paused"
    assert abs(at_pause / 1e9 - SPEED * played_s) < 0.3, (at_pause, played_s)
    before = [int(m["logTime"]) - start for m in msgs if m["wallMs"] < ph["pause"]["stateMs"]]
    assert at_pause - 0.3e9 < max(before) <= at_pause

    # paused: nothing arrives (100 ms for what was on the wire), and the time stands still
    quiet = [m for m in msgs if ph["pause"]["stateMs"] + 100 < m["wallMs"] < ph["play2"]["sentMs"]]
    assert quiet == []
    assert all(int(t["time"]) <= int(st["pause"]["currentTime"])
               for t in out["times"] if ph["pause"]["stateMs"] < t["wallMs"] < ph["play2"]["sentMs"])

    # the seek while paused: answered at the seek time, paused; then play: the time jumps there
    seek_ns = int(ph["seek"]["seekNs"])
    assert seek_ns == start + int(SEEK_S * 1e9)
    assert st["seek"]["didSeek"] and st["seek"]["status"] == "Paused" and int(st["seek"]["currentTime"]) == seek_ns
    after = [int(m["logTime"]) for m in msgs if m["wallMs"] > ph["play2"]["sentMs"]]
    assert after and min(after) >= seek_ns and after[0] - seek_ns < 0.1e9
    times_after = [int(t["time"]) for t in out["times"] if t["wallMs"] > ph["play2"]["sentMs"]]
    assert times_after and min(times_after) >= seek_ns > at_pause + start + 5e9  # jumped ~5.9 s forward
    assert max(after) - seek_ns < 1.5e9  # at 1x for 0.8 s


def test_foxglove_port_taken_is_an_error_naming_it(tmp_path):
    files, _ = write_sample_recording(tmp_path / "fox.mcap", n=5)
    port = free_port()
    first = _serve(files[0], port)
    try:
        second = run_rowpilot("replay", files[0], "--foxglove", str(port), "--no-progress", timeout=30)
    finally:
        stop(first)
    assert second.returncode == 1
    assert f"--foxglove 127.0.0.1:{port}: cannot listen" in second.stderr


def test_playback_time_runs_at_speed_holds_on_pause_and_jumps_on_seek():
    pb = pbk.Playback.at_start(1_000, 11_000_000_000, speed=2.0)
    assert pbk.now_ns(pb, 5_000_000_000) == 1_000  # paused at the start
    pb = pbk.play(pb, 0)
    assert pbk.now_ns(pb, 1_000_000_000) == 2_000_001_000  # 2x
    assert pbk.wait_s(pb, 3_000_001_000, 1_000_000_000) == pytest.approx(0.5)
    pb = pbk.pause(pb, 1_000_000_000)
    assert pbk.now_ns(pb, 9_000_000_000) == 2_000_001_000 and pbk.wait_s(pb, 0, 0) is None
    pb = pbk.request(pb, 9_000_000_000, play_=True, speed=0.5, seek_ns=8_000_000_000)
    assert pb.seeks == 1 and pbk.now_ns(pb, 11_000_000_000) == 9_000_000_000
    assert pbk.now_ns(pb, 99_000_000_000) == 11_000_000_000  # never past the window's end
    pb = pbk.play(pbk.ended(pb, 0), 0)  # play after the end: from the start again
    assert pb.status == "playing" and pbk.now_ns(pb, 0) == 1_000 and pb.seeks == 2
    assert pbk.clamp_speed(float("nan")) == pbk.MIN_SPEED and pbk.clamp_speed(1e6) == pbk.MAX_SPEED


THROUGH_GRAPH = """
namespace: rover/1
nodes:
  - name: camera                      # replaced by the recording (a source: no inputs)
    run: rowpilot.drivers.demo.source
    outputs: [camera/rgb]
  - name: rgbstat                     # re-run in lockstep: one Log on `stat` per frame
    run: rowpilot.recorder.lockstep_demo
    params: {role: rgbstat}
    inputs: {rgb: camera/rgb}
    outputs: [stat]
"""


def test_foxglove_client_pauses_and_steps_a_deterministic_rerun_and_nothing_is_lost(drive, tmp_path):
    files, _ = write_sample_recording(tmp_path / "in.mcap", n=4 * 30)  # rgbstat reads only the rgb frames
    graph = tmp_path / "graph.yaml"
    graph.write_text(THROUGH_GRAPH)
    with McapReader(files[0]) as rd:
        start = rd.require_summary().statistics.message_start_time
        rgb_times = [m.log_time for m in rd.messages(topics={"rover/1/camera/rgb"})]
    port = free_port()
    proc = rowpilot("replay", files[0], "--through", str(graph), "-o", str(tmp_path / "out.mcap"),
                    "--foxglove", str(port))
    lines = []
    while not any("Foxglove WebSocket on" in ln for ln in lines):
        ln = proc.stderr.readline()
        assert ln, "".join(lines)
        lines.append(ln)
    try:
        r = subprocess.run([*drive, f"ws://127.0.0.1:{port}", "2", "0.6", "2.5", "finish"],
                           capture_output=True, text=True, timeout=90)
    finally:
        rc, _, err = stop(proc, timeout=60)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert rc == 0, err
    out = json.loads(r.stdout)
    assert {c["topic"] for c in out["channels"]} == {"rover/1/camera/rgb", "rover/1/stat"}  # before play
    st = {s["requestId"]: s for s in out["states"]}
    ph = out["phases"]
    msgs = out["messages"]
    stats = [m for m in msgs if m["topic"] == "rover/1/stat"]
    assert stats, "no output of the re-run node reached Foxglove"
    # paused: the nodes are fed nothing (300 ms for the step on its way when the pause came)
    assert [m for m in msgs if ph["pause"]["stateMs"] + 300 < m["wallMs"] < ph["seek"]["sentMs"]] == []
    # the seek forward, while paused: answered at the seek time; nothing before it is sent after it
    seek_ns = int(ph["seek"]["seekNs"])
    assert st["seek"]["didSeek"] and int(st["seek"]["currentTime"]) == seek_ns
    after = [int(m["logTime"]) for m in msgs if m["wallMs"] > ph["seek"]["stateMs"]]
    assert after and min(after) >= seek_ns  # what was run fast up to the seek was not sent
    before = [int(m["logTime"]) for m in msgs if m["wallMs"] < ph["seek"]["sentMs"]]
    assert max(before) < start + 2.0e9 < seek_ns  # the time jumped over it
    # a seek back: what the nodes have seen cannot be unseen; refused, and Foxglove is told why
    assert not st["seekback"]["didSeek"] and int(st["seekback"]["currentTime"]) > seek_ns
    assert any("cannot seek back" in s["message"] for s in out["statuses"]), out["statuses"]
    assert min(int(m["logTime"]) for m in msgs if m["wallMs"] > ph["seekback"]["sentMs"]) >= seek_ns
    assert any(s["status"] == "Ended" for s in out["states"])
    # and the re-run itself lost nothing: one output per recorded frame, at the frame's time
    with McapReader(tmp_path / "out.mcap") as rd:
        assert [m.log_time for m in rd.messages(topics={"rover/1/stat"})] == rgb_times
    assert "120 recorded messages through rgbstat, 120 outputs" in err
