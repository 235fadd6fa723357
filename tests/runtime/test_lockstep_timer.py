"""Deterministic replay covers timer-driven nodes: the pilot commands from `every()`, not per input."""
from __future__ import annotations

import hashlib

from rowpilot.messages import decode
from rowpilot.messages.steer import SteerCmd
from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.testkit import FUSER_GRAPH, T0, real_fixes, record_fixes, replay_through_twice

GRAPH = FUSER_GRAPH + """\
  - name: pilot                       # a timer loop (every 1/poll_hz) that reads latest("state")
    run: rowpilot.nodes.pilot
    inputs: {state: state}
    outputs: {cmd: steer/cmd}
"""


def test_two_replays_through_fuser_and_timer_driven_pilot_are_identical(tmp_path, shared_data):
    fixes = real_fixes(shared_data / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log")[:20]
    recording = record_fixes(tmp_path / "in.mcap", fixes, period_ns=500_000_000, latency_ns=2_000_000)
    digests, cmds = [], []
    for out in replay_through_twice(recording, GRAPH, tmp_path):
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
        with McapReader(out) as rd:
            cmds.append([(m.log_time, decode(m.data, SteerCmd))
                         for m in rd.messages() if m.channel.topic == "rover/1/steer/cmd"])
    assert digests[0] == digests[1]
    got = cmds[0]
    # the first fix's tick wakes the pilot before any state exists; every later tick finds the state of
    # the fix before it: one command per tick from the second on, at that tick's time
    ticks = [T0 + i * 500_000_000 + 2_000_000 for i in range(len(fixes))]
    assert [t for t, _ in got] == sorted(t for t, _ in got)
    assert set(t for t, _ in got) <= set(ticks)
    assert {t for t, _ in got} >= set(ticks[1:])
    with_state = [c for _, c in got if c.reason not in ("no-state", "stale")]
    assert with_state, [c.reason for _, c in got]
    # a command computed from a state carries that state's stamp: a fix recorded earlier
    fix_stamps = {T0 + i * 500_000_000 for i in range(len(fixes))}
    assert {c.stamp_ns for c in with_state} <= fix_stamps
