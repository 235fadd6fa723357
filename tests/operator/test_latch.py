"""The operator's latch (rowpilot.operator): a stop is undone only by a resume that names it."""
from __future__ import annotations

from rowpilot import operator as op
from rowpilot.messages import decode, encode
from rowpilot.messages.operator import OperatorCmd, OperatorState
from rowpilot.nodes.pilot.operator import Pause, obey
from rowpilot.nodes.pilot.pilot import Command


def _run(latch, *cmds):
    outcomes = []
    for c in cmds:
        latch, o = op.apply(latch, c)
        outcomes.append(o)
    return latch, outcomes


def test_a_resume_undoes_only_the_stops_it_saw():
    a = op.new_command("stop", "ann@base", "fence down", stamp_ns=1)
    b = op.new_command("stop", "bob@cab", "people in the row", stamp_ns=2)
    resume_a = op.new_command("resume", "ann@base", clears=[a.id], stamp_ns=3)  # ann never saw bob's
    latch, out = _run(op.Latch(), a, b, resume_a)
    assert latch.mode == "stop" and [h.id for h in latch.holds] == [b.id]
    assert out[-1].startswith("still held: stop by bob@cab")
    latch, out = _run(latch, op.new_command("resume", "bob@cab", clears=[b.id], stamp_ns=4))
    assert latch.mode == "run" and out == ["resumed"]


def test_a_resume_that_names_nothing_in_force_is_refused_and_counted():
    a = op.new_command("stop", "ann@base", stamp_ns=1)
    stale = op.new_command("resume", "eve@x", clears=["some/other/id"], stamp_ns=2)
    latch, out = _run(op.Latch(), a, stale)
    assert latch.mode == "stop" and latch.refused == 1 and out[-1].startswith("refused")


def test_resends_are_no_ops_and_a_late_copy_of_a_cleared_stop_never_latches():
    a = op.new_command("stop", "ann@base", stamp_ns=1)
    r = op.new_command("resume", "ann@base", clears=[a.id], stamp_ns=2)
    # the resume overtook the stop (another route), then the stop and resends arrive
    latch, out = _run(op.Latch(), r, a, a, r)
    assert latch.mode == "run", out
    assert out == ["nothing to resume", "already cleared", "duplicate", "duplicate"]


def test_pause_is_a_hold_below_stop():
    p = op.new_command("pause", "ann@base", stamp_ns=1)
    s = op.new_command("stop", "ann@base", stamp_ns=2)
    latch, _ = _run(op.Latch(), p)
    assert latch.mode == "pause"
    latch, _ = _run(latch, s)
    assert latch.mode == "stop"
    latch, _ = _run(latch, op.new_command("resume", "ann@base", clears=[s.id], stamp_ns=3))
    assert latch.mode == "pause"  # the pause was not named


def test_a_node_that_starts_late_learns_the_holds_from_the_launchers_state():
    a = op.new_command("stop", "ann@base", "fence down", stamp_ns=1)
    b = op.new_command("stop", "bob@cab", stamp_ns=2)
    launcher, _ = _run(op.Latch(), a, b, op.new_command("resume", "bob", clears=[b.id], stamp_ns=3))
    state = decode(encode(op.to_state(launcher, "launch", 10)), OperatorState)  # over the wire
    late = op.learn(op.Latch(), state)
    assert late.mode == "stop" and [h.id for h in late.holds] == [a.id]
    # a copy of b arriving after the learning never latches; a resend of a is a no-op
    late, out = _run(late, b, a)
    assert out == ["already cleared", "duplicate"] and len(late.holds) == 1


def test_the_command_round_trips_as_json():
    c = op.new_command("resume", "ann@base", "clear", clears=["x"], via="base")
    assert decode(encode(c), OperatorCmd) == c


def _cmd(speed=0.8, reason="ok"):
    return Command(0, 0.05, speed, True, 0.01, 0.02, "pure-pursuit", reason)


def test_the_pilot_stops_at_once_and_pauses_down_a_ramp_keeping_the_steering():
    stop, _ = obey(_cmd(), "stop", Pause(), 0, 0.8, 0.5)
    assert (stop.speed_mps, stop.steer_on, stop.reason) == (0.0, False, "operator-stop")
    c, pause = obey(_cmd(), "pause", Pause(), 1_000_000_000, 0.8, 0.5)
    assert c.speed_mps == 0.8 and c.steer_on and c.steer_angle_rad == 0.05
    c, pause = obey(_cmd(), "pause", pause, 1_000_000_000 + 1_000_000_000, c.speed_mps, 0.5)
    assert abs(c.speed_mps - 0.3) < 1e-9 and c.reason == "operator-pause"  # 0.8 - 0.5 * 1 s
    c, pause = obey(_cmd(), "pause", pause, 4_000_000_000, c.speed_mps, 0.5)
    assert c.speed_mps == 0.0 and c.steer_on  # halted on its path
    c, pause = obey(_cmd(), "run", pause, 5_000_000_000, 0.0, 0.5)
    assert c.speed_mps == 0.8 and pause == Pause()
