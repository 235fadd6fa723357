"""The operator's holds on the pilot's command (issue 19): pure, the node shell calls `obey`.

stop   steering off, speed 0, at once (mode "stop", reason "operator-stop"), whatever the pilot computed.
pause  the rover slows to a halt on its plan: the speed is capped by a ramp from the speed it had
       when the pause began down to 0 at `pause_decel_mps2`; the steering stays on the path and the
       turn, the line and the pass count go on as they were (reason "operator-pause"), so a resume
       drives on from where it stood. Cap, never raise: a pilot that slows for its own reasons
       (a stale state) stays slower.
run    the command as computed.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from rowpilot.nodes.pilot.pilot import Command


@dataclass(frozen=True)
class Pause:
    """Where a pause began: the pilot's time (ns) and the speed last commanded then (m/s)."""

    since_ns: int | None = None
    from_speed_mps: float = 0.0


def obey(cmd: Command, mode: str, pause: Pause, now_ns: int, last_speed_mps: float,
         decel_mps2: float) -> tuple[Command, Pause]:
    """The command to publish under the operator's `mode` ("run" | "pause" | "stop")."""
    if mode == "stop":
        return replace(cmd, steer_angle_rad=0.0, speed_mps=0.0, steer_on=False, curvature_1pm=0.0,
                       mode="stop", reason="operator-stop"), Pause()
    if mode != "pause":
        return cmd, Pause()
    if pause.since_ns is None:
        pause = Pause(now_ns, max(0.0, last_speed_mps))
    # v(t) = v0 - a (t - t0), not below 0
    cap = max(0.0, pause.from_speed_mps - decel_mps2 * (now_ns - pause.since_ns) * 1e-9)
    if cmd.speed_mps <= cap and cmd.reason != "ok":
        return cmd, pause  # already slower (or stopped) for a reason of its own
    return replace(cmd, speed_mps=min(cmd.speed_mps, cap), reason="operator-pause"), pause
