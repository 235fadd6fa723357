"""Messages of the runtime itself: health heartbeats, log records, the driven clock."""
from __future__ import annotations

import msgspec

from rowpilot.messages import Message, register
from rowpilot.messages.operator import OperatorState


@register
class Health(Message, frozen=True):
    """Heartbeat of one node, on `node/<name>/health`, about twice a second."""

    node: str
    state: str  # "starting" | "preparing" | "waiting" | "running" | "hung" | "stopping" (or a node's own)
    pid: int
    rate_hz: float  # inputs processed per second over the last few seconds
    received: int
    processed: int
    dropped: int
    errors: int
    last_input_stamp_ns: int | None = None
    last_error: str | None = None
    waiting_for: list[str] = msgspec.field(default_factory=list)  # inputs that never arrived
    counters: dict[str, int] = msgspec.field(default_factory=dict)  # node-specific counts
    activity: str | None = None  # while preparing: what, and how far ("building the field, 60 %")


@register
class Log(Message, frozen=True):
    """A log record, on `node/<name>/log` (Foxglove's Log schema has the same meaning)."""

    node: str
    level: str  # "debug" | "info" | "warning" | "error"
    text: str


@register(keys=("clock",))
class Clock(Message, frozen=True):
    """The graph's time when a simulator or a replay drives it, on key `clock`.

    stamp_ns is the driven time. Nodes read it through their runtime clock, never directly.
    """


class ProcessStatus(msgspec.Struct, frozen=True):
    """One node's process as the launcher sees it."""

    name: str
    state: str  # starting | running | waiting for ... | hung | unresponsive | restarting | exited | failed | gave-up | stopped
    pid: int | None
    restarts: int
    last_exit: int | None  # exit code, negative for a signal
    command: str


@register
class LaunchStatus(Message, frozen=True):
    """The launcher's view of the graph's processes, on `launch/status`, twice a second."""

    graph: str
    profile: str | None
    launcher_pid: int
    nodes: list[ProcessStatus]
    # the operator's latch (rowpilot.operator): mode, the stops and pauses in force (who, when,
    # why), the latest change; None from a launcher before issue 19
    operator: OperatorState | None = None


@register
class Ack(Message, frozen=True):
    """A node in lockstep mode has finished with one input, on `node/<name>/ack`.

    key: full key of the input it finished; input_seq: that message's seq; outputs: how many
    messages (JSON and frames) the node published since its previous Ack.
    """

    node: str
    key: str
    input_seq: int
    outputs: int
