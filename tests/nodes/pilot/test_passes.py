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
