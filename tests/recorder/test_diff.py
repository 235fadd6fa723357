"""`rowpilot diff` and `rowpilot replay --through ... --verify`: where two recordings differ.

Files are written by the real Recorder (deterministic mode, no bus) and read back by the real reader;
the replay tests launch real node processes through `rowpilot replay --through`.
"""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import msgspec
import numpy as np
import pytest

from rowpilot.errors import ConfigError
from rowpilot.messages import decode, encode, encoding_for
from rowpilot.messages.camera import Frame, pack_frame
from rowpilot.messages.rows import RowsMsg
from rowpilot.messages.state import State
from rowpilot.messages.steer import SteerCmd
from rowpilot.recorder.diff import diff_files
from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.schemas import FRAME_ENCODING
from rowpilot.recorder.testkit import FUSER_GRAPH, T0, real_fixes, record_fixes, run_rowpilot
from rowpilot.recorder.writer import Recorder, RecorderParams

ROOT = Path(__file__).resolve().parents[2]
PERIOD = 200_000_000  # 5 Hz


def write(path, items) -> str:
    """items: (key, message or Frame, log_time) -> an MCAP file by the real recorder."""
    rec = Recorder(RecorderParams(output=str(path), deterministic=True)).start()
    for key, msg, t in items:
        if isinstance(msg, Frame):
            rec.put(key, FRAME_ENCODING, pack_frame(msg), t, block=True)
        else:
            rec.put(key, encoding_for(type(msg)), encode(msg), t, block=True)
    files = rec.stop()
    assert files == [str(path)]
    return str(path)


def rows(i: int, seq: int | None = None, offset: float = 0.0) -> RowsMsg:
    return RowsMsg(stamp_ns=T0 + i * PERIOD, seq=i + 1 if seq is None else seq, method="pattern", quality="good",
                   confidence=0.8, centre_offset_m=0.01 * i + offset, centre_heading_rad=0.001 * i,
                   elapsed_ms=float(np.random.default_rng().uniform(1, 50)))  # wall time: never compared


def state(i: int, dx: float = 0.0) -> State:
    return State(stamp_ns=T0 + i * PERIOD, seq=i + 1, datum_lat_deg=31.0, datum_lon_deg=-83.0, datum_alt_m=0.0,
                 x_east_m=0.8 * i + dx, y_north_m=0.0, yaw_rad=0.0, speed_mps=0.8, yaw_rate_radps=0.0,
                 lat_deg=31.0, lon_deg=-83.0, covariance=[0.0] * 25, xte_m=0.02 + dx)


def cmd(i: int, angle: float = 0.0) -> SteerCmd:
    return SteerCmd(stamp_ns=T0 + i * PERIOD, seq=i + 1, steer_angle_rad=0.01 * i + angle, speed_mps=0.8,
                    steer_on=True)


def session(n: int = 10) -> list:
    out = []
    for i in range(n):
        t = T0 + i * PERIOD + 3_000_000  # received 3 ms after the stamp
        out += [("rover/1/rows", rows(i), t), ("rover/1/state", state(i), t + 1), ("rover/1/steer/cmd", cmd(i), t + 2)]
    return out


def summary(stdout: str) -> str:
    return stdout.strip().splitlines()[-1]


def test_identical_recordings_report_identical_and_exit_0(tmp_path):
    a = write(tmp_path / "a.mcap", session())
    b = write(tmp_path / "b.mcap", session())  # other elapsed_ms (wall time): still identical
    r = run_rowpilot("diff", a, b)
    assert r.returncode == 0, r.stdout + r.stderr
    assert summary(r.stdout) == "summary: keys=3 identical=3 differ=0 first_divergence=none"
    assert re.search(r"^rover/1/rows +0 +0 +10 +0 +-$", r.stdout, re.M)  # only A, only B, identical, different


def test_a_dropped_and_an_extra_message_are_both_found(tmp_path):
    base = session()
    a = write(tmp_path / "a.mcap", base)
    # B: rows message 4 (seq 5) dropped; an extra one after message 7; B's own counter numbers them on
    kept = [it for it in base if not (it[0] == "rover/1/rows" and it[1].seq == 5)]
    extra = ("rover/1/rows", msgspec.structs.replace(rows(7), stamp_ns=T0 + 7 * PERIOD + 40_000_000),
             T0 + 7 * PERIOD + 50_000_000)
    items = sorted(kept + [extra], key=lambda it: it[2])
    n = 0
    renumbered = []
    for key, msg, t in items:
        if key == "rover/1/rows":
            n += 1
            msg = msgspec.structs.replace(msg, seq=n)
        renumbered.append((key, msg, t))
    b = write(tmp_path / "b.mcap", renumbered)
    d = diff_files(a, b)
    k = {x.key: x for x in d.keys}["rover/1/rows"]
    assert (k.only_a, k.only_b, k.identical, k.different) == (1, 1, 9, 0)
    assert d.first.key == "rover/1/rows" and d.first.seq == 5 and d.first.what == "only in A"
    r = run_rowpilot("diff", a, b, "--keys", "rows")
    assert r.returncode == 1
    assert summary(r.stdout) == "summary: keys=1 identical=0 differ=1 first_divergence=rover/1/rows@5"
    assert d.first.publisher == ""  # no graph said who publishes rows
    # the other way round, the dropped message is the one only B has
    d2 = diff_files(b, a)
    assert d2.first.what == "only in B" and d2.first.seq == 5
    assert {x.key: x for x in d2.keys}["rover/1/rows"].only_a == 1  # the extra one


def test_first_divergence_names_the_fields_and_the_change_sizes(tmp_path):
    a = write(tmp_path / "a.mcap", session())
    changed = [(k, state(i, dx=0.03) if k == "rover/1/state" and i >= 6 else
                cmd(i, angle=0.02) if k == "rover/1/steer/cmd" and i >= 6 else m, t)
               for i, (k, m, t) in ((j // 3, it) for j, it in enumerate(session()))]
    b = write(tmp_path / "b.mcap", changed)
    r = run_rowpilot("diff", a, b)
    assert r.returncode == 1
    out = r.stdout
    assert summary(out) == "summary: keys=3 identical=1 differ=2 first_divergence=rover/1/state@7"
    assert "first divergence: rover/1/state seq 7 at log time" in out
    assert "  x_east_m: 4.8 -> 4.83" in out
    assert "  xte_m: 0.02 -> 0.05" in out
    assert "rover/1/state: position difference RMS 0.0190 m, max 0.0300 m; XTE difference RMS 0.0190 m" in out
    assert "rover/1/steer/cmd: steering angle difference max 1.146 deg, RMS 0.725 deg (10 pairs)" in out


def test_a_16_bit_depth_frame_changed_in_one_pixel_is_found(tmp_path):
    rng = np.random.default_rng(3)
    depth = [rng.integers(300, 5000, (48, 64), dtype=np.uint16) for _ in range(6)]
    rgb = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(6)]

    def frames(depths):
        return [item for i in range(6) for item in (
            ("rover/1/camera/rgb", Frame(T0 + i * PERIOD, i + 1, "bgr8", rgb[i]), T0 + i * PERIOD + 1000),
            ("rover/1/camera/depth", Frame(T0 + i * PERIOD, i + 1, "16UC1", depths[i]), T0 + i * PERIOD + 2000))]

    a = write(tmp_path / "a.mcap", frames(depth))
    changed = [d.copy() for d in depth]
    changed[3][17, 40] += 1  # one millimetre, one pixel, frame seq 4
    b = write(tmp_path / "b.mcap", frames(changed))
    r = run_rowpilot("diff", a, b)
    assert r.returncode == 1, r.stderr
    assert summary(r.stdout) == "summary: keys=2 identical=1 differ=1 first_divergence=rover/1/camera/depth@4"
    assert "  1 pixels differ, largest |difference| 1, mean 1" in r.stdout
    assert "rover/1/camera/depth: 1 of 6 paired frames differ; pixels differing per frame max 1" in r.stdout
    assert run_rowpilot("diff", a, a).returncode == 0


def test_the_default_graph_re_runs_its_processing_nodes_not_its_sources():
    from rowpilot.graph import load_graph
    from rowpilot.recorder.lockstep import rerun_nodes

    graph = load_graph(ROOT / "graph.yaml", check_modules=False)
    assert [d.name for d in rerun_nodes(graph)] == ["rows", "bolls", "edge", "headland", "fuser", "pilot"]
    vehicle = load_graph(ROOT / "graph.yaml", profile="vehicle", check_modules=False)
    assert {"rows", "bolls", "edge", "fuser", "pilot"} <= {d.name for d in rerun_nodes(vehicle)}
    assert not {"camera", "gnss", "steer", "recorder", "monitor"} & {d.name for d in rerun_nodes(vehicle)}
    assert [d.name for d in rerun_nodes(graph, ("fuser", "pilot"))] == ["fuser", "pilot"]
    with pytest.raises(ConfigError, match="camera is a source"):
        rerun_nodes(graph, ("camera",))
    # a module outside lockstep.py's tables: a source when it has no inputs (a user's own driver)
    from rowpilot.recorder.lockstep import node_role

    own = dataclasses.replace(graph.node("rows"), run="my_robot.lidar_driver", inputs={})
    assert (node_role(own), node_role(dataclasses.replace(own, inputs=graph.node("rows").inputs))) == \
        ("source", "processing")


@pytest.mark.slow  # three replays through the real fuser: ~45 s on the loaded 2-core machine
def test_replay_verify_proves_an_unchanged_graph_identical_and_finds_a_parameter_change(tmp_path, shared_data):
    """Real F9P fixes through the real fuser. The first-pass line is fitted after 10 m by default (the
    receiver hardly moves: never); at 0.1 m it is fitted part way through, and the first state that
    differs is the one where B's guidance changes."""
    fixes = real_fixes(shared_data / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log")[:50]
    recording = record_fixes(tmp_path / "in.mcap", fixes, period_ns=500_000_000, latency_ns=2_000_000)
    graph = tmp_path / "graph.yaml"
    graph.write_text(FUSER_GRAPH)
    base, again, changed = (str(tmp_path / f) for f in ("base.mcap", "again.mcap", "changed.mcap"))

    def replay(out, *extra):
        return run_rowpilot("replay", recording, "--through", str(graph), "-o", out, "--no-progress", *extra,
                            timeout=180)

    r = replay(base)
    assert r.returncode == 0, r.stderr[-3000:]
    r = replay(again, "--verify", base)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    assert summary(r.stdout) == "summary: keys=1 identical=1 differ=0 first_divergence=none"
    r = replay(changed, "--set", "fuser.first_pass_length_m=0.1", "--verify", base)
    assert r.returncode == 1, r.stdout + r.stderr[-3000:]
    with McapReader(changed) as rd:
        states = [decode(m.data, State) for m in rd.messages() if m.channel.topic == "rover/1/state"]
    assert len(states) == len(fixes)
    fitted = next(s.seq for s in states if s.guidance != "none")
    assert 1 < fitted < len(fixes)
    assert summary(r.stdout) == f"summary: keys=1 identical=0 differ=1 first_divergence=rover/1/state@{fitted}"
    assert "published by fuser: differs" in r.stdout and "  guidance: none -> first-pass" in r.stdout
    assert "--set fuser.first_pass_length_m=0.1" in r.stdout  # B says what it was replayed through


def test_swap_puts_another_module_in_and_checks_its_params(tmp_path):
    from rowpilot.recorder.deterministic import parse_swaps, replay_graph

    graph = tmp_path / "graph.yaml"
    graph.write_text(FUSER_GRAPH)
    # the node's params go with it: the swapped-in module must take them
    with pytest.raises(ConfigError, match="lockstep_demo: unknown parameter"):
        replay_graph(str(graph), swaps=parse_swaps(["fuser=rowpilot.recorder.lockstep_demo"]))
    with pytest.raises(ConfigError, match="no node named 'nosuch'"):
        replay_graph(str(graph), swaps=parse_swaps(["nosuch=rowpilot.nodes.fuser"]))
    with pytest.raises(ConfigError, match="does not import"):
        replay_graph(str(graph), swaps=parse_swaps(["fuser=rowpilot.nodes.nosuch"]))
    with pytest.raises(ConfigError, match="NODE=MODULE"):
        parse_swaps(["fuser"])
    g = replay_graph(str(graph), sets=("fuser.first_pass_length_m=0.1",))
    assert g.node("fuser").params["first_pass_length_m"] == 0.1
    # --set on a parameter only the swapped-in module has is checked against that module
    graph.write_text(FUSER_GRAPH.replace("params: {guidance: first-pass}", ""))
    g = replay_graph(str(graph), sets=("fuser.role=rgbstat",), swaps=parse_swaps(["fuser=rowpilot.recorder.lockstep_demo"]))
    assert (g.node("fuser").run, g.node("fuser").params) == ("rowpilot.recorder.lockstep_demo", {"role": "rgbstat"})


def test_bolls_and_rows_change_sizes(tmp_path):
    from rowpilot.messages.bolls import BollsMsg, TrackedBoll

    def boll(i, h):
        return TrackedBoll(id=i, u_px=1.0, v_px=1.0, x_m=1.0, y_m=0.0, z_m=h, height_above_ground_m=h,
                           height_count=1, observations=1, observed=True, last_seen_ns=T0)

    def bolls(ids_heights):
        return BollsMsg(stamp_ns=T0, seq=1, bolls=[boll(i, h) for i, h in ids_heights], homography=None, matches=0,
                        detections=len(ids_heights), frame_ok=True)

    a = write(tmp_path / "a.mcap", [("rover/1/bolls", bolls([(1, 0.5), (2, 0.6), (3, 0.7)]), T0 + 1),
                                    ("rover/1/rows", rows(0), T0 + 1)])
    b = write(tmp_path / "b.mcap", [("rover/1/bolls", bolls([(1, 0.5), (2, 0.64), (4, 0.7)]), T0 + 1),
                                    ("rover/1/rows", rows(0, offset=0.03), T0 + 1)])
    sizes = diff_files(a, b).sizes
    assert sizes == [
        "rover/1/bolls: tracks added 1, lost 1 (of 3); height difference RMS 0.0283 m, max 0.0400 m over 2 tracks in both",
        "rover/1/rows: centre offset RMS difference 0.0300 m, heading RMS difference 0.000 deg over 1 pairs with a "
        "centre line in both"]


@pytest.mark.slow  # two replays of real fixes through the fuser and the pilot: ~20 s each here
@pytest.mark.parametrize("profile", [None, "vehicle"])
def test_an_imported_rover_bag_replays_through_the_default_graph(tmp_path, shared_data, profile):
    """A real ROS 1 bag (a rover's RTK fixes) imported, then through the repository's graph.yaml: its
    sources are left out by module, the fixes reach the fuser, the pilot's timer runs on log time."""
    pytest.importorskip("rosbags", reason="pip install 'rowpilot[ros]'")
    session = tmp_path / "course_3.mcap"
    r = run_rowpilot("import", str(shared_data / "uga" / "course_3.bag"), "-o", str(session), "--map", "/fix=gnss/fix",
                     "--no-progress")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out.mcap"
    r = run_rowpilot("replay", str(session), "--through", str(ROOT / "graph.yaml"), *(["--profile", profile] if profile else []),
                     "--nodes", "fuser,pilot", "--end", "10", "-o", str(out), "--no-progress", "--verify", timeout=240)
    assert r.returncode == 1, r.stderr[-3000:]  # the bag has no states: every one is new
    assert "fed rover/1/gnss/fix; time from log time" in r.stderr
    with McapReader(session) as rd:
        fixes = sum(1 for m in rd.messages(None, rd.require_summary().statistics.message_start_time + 10_000_000_000)
                    if m.channel.topic == "rover/1/gnss/fix")
    assert re.search(rf"^rover/1/state +0 +{fixes} +0 +0 +fuser$", r.stdout, re.M), r.stdout
    assert re.search(r"^rover/1/steer/cmd +0 +\d+ +0 +0 +pilot$", r.stdout, re.M), r.stdout
