"""The steer driver's send/stop rules, stepped through on a synthetic clock (ns)."""
from __future__ import annotations

import math

from rowpilot.drivers.steer import protocol
from rowpilot.drivers.steer.watchdog import Command, WatchdogParams, WatchState, step

MS = 1_000_000
GO = Command(math.radians(2.0), 1.0, True, 0.04)


def run(events: dict[int, Command], until_ms: int, params=WatchdogParams(), dt_ms: int = 5):
    """Step every dt_ms; events maps ms -> fresh command. Returns [(ms, decoded frame)]."""
    state, sent = WatchState(), []
    for t in range(0, until_ms + 1, dt_ms):
        state, frame = step(state, t * MS, events.get(t), params)
        if frame is not None:
            sent.append((t, protocol.parse(protocol.ParserState(), frame)[1][0]))
    return sent, state


def test_stops_are_sent_at_10hz_before_any_command():
    sent, state = run({}, 500)
    assert [t for t, _ in sent] == [0, 100, 200, 300, 400, 500]
    assert all(not m.steer_on and m.speed_kmh == 0 for _, m in sent) and state.tripped


def test_a_fresh_command_goes_out_at_once_then_repeats_at_the_rate():
    sent, _ = run({20: GO}, 250)
    times = [t for t, _ in sent]
    assert times[:2] == [0, 20]  # stop at start, the command the moment it arrives
    assert times[2:] == [120, 220]  # every 100 ms while fresh (215 - 20 < 200 is fresh),
    assert not sent[-1][1].steer_on  # and the stop the step 200 ms have passed (220 - 20 = 200)
    assert sent[1][1].steer_on and sent[1][1].speed_kmh == 3.6 and sent[1][1].steer_angle_deg == -2.0


def test_watchdog_sends_steer_off_speed_zero_as_soon_as_200ms_pass():
    sent, state = run({0: GO, 50: GO}, 600)
    # 50 ms + 200 ms = 250 ms: stale at that step, not the one after it (a driven clock's steps are
    # 10 ms: the trip was 10 ms late, issue 20); 245 ms is still fresh
    stops = [t for t, m in sent if not m.steer_on]
    assert stops[0] == 250 and sent[[t for t, _ in sent].index(250)][1].speed_kmh == 0.0
    assert [t for t in stops] == [250, 350, 450, 550]  # then stops at the rate
    assert state.trips == 1


def test_without_send_on_command_frames_keep_the_fixed_rate():
    params = WatchdogParams(send_on_command=False)
    sent, _ = run({0: GO, 30: GO, 60: GO, 90: GO, 120: GO, 150: GO, 180: GO}, 300, params)
    assert [t for t, _ in sent] == [0, 100, 200, 300]
    assert [m.steer_on for _, m in sent] == [True, True, True, True]  # 180 + 200 > 300: fresh


def test_a_command_after_a_trip_resumes_steering_at_once():
    sent, state = run({0: GO, 400: GO}, 450)
    on = [(t, m.steer_on) for t, m in sent]
    assert (200, False) in on and (400, True) in on and not state.tripped
