"""`rowpilot replay FILE --through graph.yaml -o OUT`: two runs, byte-identical OUT files."""
from __future__ import annotations

import hashlib
import textwrap

from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.testkit import T0, replay_through_twice, write_sample_recording

GRAPH = textwrap.dedent("""
    namespace: rover/1
    nodes:
      - name: camera                      # replaced by the recording (a source: no inputs)
        run: rowpilot.drivers.demo.source
        outputs: [camera/rgb]
      - name: rgbstat
        run: rowpilot.recorder.lockstep_demo
        params: {role: rgbstat}
        inputs: {rgb: camera/rgb}
        outputs: [stat]
      - name: depthstat
        run: rowpilot.recorder.lockstep_demo
        params: {role: depthstat}
        inputs: {depth: camera/depth}
        outputs: [dstat]
      - name: fuse
        run: rowpilot.recorder.lockstep_demo
        params: {role: fuse, seed: 7}
        inputs: {stat: stat, dstat: dstat}
        outputs: [fused]
""")


def test_two_deterministic_replays_through_a_three_node_graph_give_identical_files(tmp_path):
    files, _ = write_sample_recording(tmp_path / "in.mcap", n=15)
    outs = replay_through_twice(files[0], GRAPH, tmp_path, timeout=120)
    a, b = (o.read_bytes() for o in outs)
    assert hashlib.sha256(a).hexdigest() == hashlib.sha256(b).hexdigest()
    with McapReader(outs[0]) as rd:
        by_key: dict[str, list] = {}
        for m in rd.messages():
            by_key.setdefault(m.channel.topic, []).append(m)
    # 15 rgb and 15 depth frames in: 15 stats, 15 dstats, 30 fused (one per stat and per dstat)
    # (and one replay/graph message: what was replayed through what, for `rowpilot diff`)
    assert {k: len(v) for k, v in by_key.items()} == {"rover/1/stat": 15, "rover/1/dstat": 15, "rover/1/fused": 30,
                                                      "rover/1/replay/graph": 1}
    # outputs carry the recorded time: log_time is the input's receive time, which is what the driven
    # clock read while the node worked on it (its stamp, the publish_time)
    stat_times = [m.log_time for m in by_key["rover/1/stat"]]
    assert stat_times == [T0 + i * 33_333_333 + 1_000_000 for i in range(15)]
    assert all(m.publish_time == m.log_time for m in by_key["rover/1/stat"])
    # and the seeded generator's numbers are in the fused texts, the same in both runs by the hash above


def test_deterministic_replay_drives_a_real_node_through_the_runtime(tmp_path, shared_data):
    """Real F9P fixes recorded, replayed twice through the fuser node: one state per fix, same bytes."""
    from rowpilot.recorder.testkit import FUSER_GRAPH, real_fixes, record_fixes

    fixes = real_fixes(shared_data / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log")[:40]
    recording = record_fixes(tmp_path / "in.mcap", fixes, period_ns=500_000_000, latency_ns=2_000_000)  # 2 Hz
    digests, counts = [], []
    for out in replay_through_twice(recording, FUSER_GRAPH, tmp_path):
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
        with McapReader(out) as rd:
            counts.append(sum(1 for m in rd.messages() if m.channel.topic == "rover/1/state"))
    assert counts == [len(fixes), len(fixes)]
    assert digests[0] == digests[1]

