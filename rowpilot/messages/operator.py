"""Messages of the operator: stop, pause and resume a rover, on `operator/cmd` (issue 19).

Heartbeat-free: nothing has to keep coming for the rover to keep going, and a stop stays in force
until a resume that names it. Every command has an `id` (unique: its sender's user, host, time and
a random part); a resume carries the ids of the stops and pauses it undoes (`clears`), the ones its
sender saw in force, so it can never undo a stop it has not seen (one sent meanwhile by someone
else, or one it missed). Receivers apply each command once (a resent copy is a no-op), and a stop
that a resume already cleared never latches again when a late copy of it comes. The latch lives in
every node that obeys and in the launcher, which answers `operator/state` (OperatorState) for a
node that (re)starts and for the sender, who waits for it to show the command applied
(rowpilot.operator).
"""
from __future__ import annotations

import msgspec

from rowpilot.messages import Message, register

COMMANDS = ("stop", "pause", "resume")


@register(keys=("operator/cmd",))  # stop / pause / resume from a person (rowpilot.operator)
class OperatorCmd(Message, frozen=True):
    """One command of a person supervising the rover, on `operator/cmd`.

    stamp_ns: the sender's wall clock when it was sent (shown to people: who stopped it, when).
    """

    command: str  # "stop" (steering off, speed 0, latched) | "pause" (slow to a halt, plan kept) | "resume"
    id: str  # unique per command; a resend keeps it
    operator: str  # who sent it: user@host
    reason: str = ""  # why, in the sender's words
    clears: list[str] = msgspec.field(default_factory=list)  # resume: the ids of the holds it undoes
    via: str = ""  # where it was sent from: "cli", "base", "foxglove", ...


class Hold(msgspec.Struct, frozen=True, kw_only=True):
    """A stop or pause in force: the command that latched it."""

    command: str  # "stop" | "pause"
    id: str
    operator: str
    reason: str
    stamp_ns: int  # the sender's clock when it was sent
    via: str = ""


@register(keys=("operator/state",))  # the launcher's answer to a query: the holds in force
class OperatorState(Message, frozen=True):
    """A holder's latch (the launcher's; a node's in its health), the answer on `operator/state`.

    mode: "run" (no hold), "pause" (only pauses in force), "stop" (any stop in force).
    holds: in force, oldest first; cleared: ids of holds that resumes undid (a late copy of one of
    these never latches again); last_*: the latest command applied or refused, in words.
    """

    holder: str  # who answers: "launch", or a node's name
    mode: str
    holds: list[Hold] = msgspec.field(default_factory=list)
    cleared: list[str] = msgspec.field(default_factory=list)
    applied: list[str] = msgspec.field(default_factory=list)  # ids of the latest commands applied, newest last
    refused: int = 0  # resumes that named no hold in force here (they undo nothing)
    last: str = ""  # the latest change, in words ("stop by ann@base 12:03:04: fence down")
