"""The pilot's field job (`passes`): on the last pass it does not take the turn; it stops where the
turn would start, reason "done", and stays stopped."""
from __future__ import annotations

import dataclasses

import numpy as np

from rowpilot.nodes.pilot import pilot
from rowpilot.nodes.pilot.params import PilotParams


def _view(x, t_ns):
    return pilot.StateView(t_ns, x, 0.0, 0.0, 0.8, True, 0.0, 0.0, 0.01, 0.0)


def _drive(params, turns=0):
    # a path along the line to x = 10, then a left swing: it leaves the line by 0.1 m at x = 11
    xs = np.arange(0.0, 10.0, 0.1)
    a = np.linspace(0, np.pi, 30)
    xy = np.vstack([np.stack([xs, np.zeros_like(xs)], 1), np.stack([10 + 3 * np.sin(a), 3 - 3 * np.cos(a)], 1)])
    turn, out = pilot.Turn(turns=turns), []
    for i, x in enumerate(np.arange(0.0, 12.0, 0.1)):
        view = _view(float(x), i * 100_000_000)
        if x < 9.0:  # the headland node publishes its path while it sees the row end
            turn = pilot.offer(turn, pilot.Path(xy, view.stamp_ns), view, params)
        turn, cmd = pilot.step(turn, view, view.stamp_ns, params)
        out.append((float(x), cmd.mode, cmd.reason))
    return out


def test_the_last_pass_stops_at_the_turn_start_and_stays_stopped():
    p = dataclasses.replace(PilotParams(), passes=2)
    out = _drive(p, turns=1)                      # one turn done: this is the last of 2 passes
    done = [x for x, _, r in out if r == "done"]
    assert done and 10.5 <= done[0] <= 11.5, out[90:110]
    assert all(r == "done" for x, _, r in out if x >= done[0])
    assert not any(m == "headland" for _, m, _ in out)


def test_before_the_last_pass_and_without_passes_the_turn_is_taken():
    for p, turns in ((dataclasses.replace(PilotParams(), passes=2), 0), (PilotParams(), 5)):
        out = _drive(p, turns=turns)
        assert any(m == "headland" for _, m, _ in out) and not any(r == "done" for _, _, r in out)


def test_a_rover_off_its_line_when_the_path_comes_does_not_turn_or_stop_at_once():
    """The path starts at the vehicle, here 15 cm left of its line, and joins the line before the
    turn (hard seed 6: the last pass said "done" 4.3 m before the row end): the turn starts where
    the path leaves the line again, at x = 11, not where it starts."""
    xs = np.arange(0.0, 10.0, 0.1)
    join = np.clip(1.0 - xs / 3.0, 0.0, 1.0) * 0.15        # from 15 cm off onto the line by x = 3
    a = np.linspace(0, np.pi, 30)
    xy = np.vstack([np.stack([xs, join], 1), np.stack([10 + 3 * np.sin(a), 3 - 3 * np.cos(a)], 1)])
    view = pilot.StateView(0, 0.0, 0.15, 0.0, 0.8, True, 0.15, 0.0, 0.01, 0.0)
    assert 10.5 < pilot.departure_m(xy, view, 0.10) < 11.5
    p = dataclasses.replace(PilotParams(), passes=2)
    turn, cmd = pilot.step(pilot.offer(pilot.Turn(turns=1), pilot.Path(xy, 0), view, p), view, 0, p)
    assert cmd.reason != "done" and turn.phase == "pending"
