"""Deterministic replay, the node's side: acknowledge each input once the node is done with it.

The protocol, and its driver, are in rowpilot/recorder/lockstep.py (`rowpilot replay --through`);
the driver starts the nodes with ROWPILOT_LOCKSTEP=1 and rowpilot.node speaks this side through
`Lockstep`. `Acker` is the reference implementation of the acknowledgements (the test nodes use it).
"""
from __future__ import annotations

import collections
import threading
from typing import Any

import zenoh

from rowpilot.keys import full_key, node_key
from rowpilot.messages import encode, encoding_for
from rowpilot.messages.common import Ack

LOCKSTEP_ENV = "ROWPILOT_LOCKSTEP"  # "1": the node speaks the lockstep protocol (set by the driver)


class Acker:
    """The node side of the protocol: `published()` after each publish, `finished(key, seq)` when
    the node asks for its next input."""

    def __init__(self, session: zenoh.Session, ack_key: str, node: str):
        self.node = node
        self._pub = session.declare_publisher(ack_key, encoding=zenoh.Encoding(encoding_for(Ack)),
                                              congestion_control=zenoh.CongestionControl.BLOCK)
        self.outputs = 0
        self.seq = 0
        self._lock = threading.Lock()

    def published(self, n: int = 1) -> None:
        with self._lock:
            self.outputs += n

    def clock_tick(self, clock_key: str, tick_seq: int, stamp_ns: int) -> None:
        """Acknowledge a Clock tick (after advancing the node's clock); the output count stays."""
        with self._lock:
            self.seq += 1
            msg = Ack(stamp_ns=stamp_ns, seq=self.seq, node=self.node, key=clock_key, input_seq=tick_seq, outputs=0)
        self._pub.put(encode(msg))

    def finished(self, key: str, input_seq: int, stamp_ns: int = 0) -> None:
        with self._lock:
            self.seq += 1
            msg = Ack(stamp_ns=stamp_ns, seq=self.seq, node=self.node, key=key, input_seq=input_seq,
                      outputs=self.outputs)
            self.outputs = 0
        self._pub.put(encode(msg))


class Lockstep:
    """The node side of deterministic replay (`ROWPILOT_LOCKSTEP=1`; the protocol is in
    rowpilot/recorder/lockstep.py): acknowledge each input once the node is done with it.

    An input the node iterates (inputs(), synced()) is done when the node comes back for the next
    one; an input it only reads as state (latest(), wait_for(): a calibration) is done on arrival.
    Until the node has shown which kind an input is, its arrivals wait in `pending`.

    A clock tick is done on arrival, except for a node in an every() loop: a tick that makes its
    timer due is done (and its Ack carries the outputs published meanwhile) once the loop has run
    every iteration due and sleeps again, so the driver waits for what a timer publishes. Ticks
    that arrive before the node's main first waits for anything (inputs, wait_for, every) are held
    until then: a slow-starting node must not let the driver's first tick pass unseen by its timer.
    """

    def __init__(self, node):
        self.clock = node.clock
        self.acker = Acker(node.session, full_key(node.namespace, node_key(node.name, "ack")), node.name)
        self.iterated: set[str] = set()
        self.state: set[str] = set()
        self.pending: dict[str, list[tuple[str, int, int]]] = collections.defaultdict(list)
        self.taken: tuple[str, int, int] | None = None
        self._lock = threading.Lock()
        self.ready = False  # main has waited for something once
        self.timer_due_ns: int | None = None  # an every() loop sleeps until then
        self.timer_running = False  # ... or is running the iterations a tick made due
        self.owed_ticks: list[tuple[str, int, int]] = []
        self.awaited: str | None = None  # main waits in wait_for() for this input's first message

    def tick(self, clock_key: str, seq: int, stamp_ns: int) -> None:
        """A clock tick arrived: advance the clock, and ack it now or once the timer has run."""
        with self._lock:
            self.clock.advance(stamp_ns)
            if not self.ready or self.timer_running or (self.timer_due_ns is not None and stamp_ns >= self.timer_due_ns):
                self.timer_running = self.ready and self.timer_due_ns is not None
                self.owed_ticks.append((clock_key, seq, stamp_ns))
                return
        self.acker.clock_tick(clock_key, seq, stamp_ns)

    def waiting(self) -> None:
        """Main waits for input (or sleeps in every()): the ticks held since startup are done."""
        with self._lock:
            if self.ready:
                return
            self.ready = True
            owed, self.owed_ticks = self.owed_ticks, []
        for t in owed:
            self.acker.clock_tick(*t)

    def timer_sleeps(self, due_ns: int) -> None:
        """The every() loop is about to sleep until due_ns: if that is in the future, the ticks
        that woke it are done, the first one carrying the outputs the iterations published."""
        with self._lock:
            self.timer_due_ns = due_ns
            self._pending_done()  # a timer loop iterates no input: what it reads, it reads as state
            if self.clock.now_ns() >= due_ns:
                return  # due already: the loop runs again before it sleeps
            self.timer_running = False
            owed, self.owed_ticks = self.owed_ticks, []
        for i, (key, seq, stamp) in enumerate(owed):
            if i == 0:
                self.acker.finished(key, seq, stamp)  # outputs since the last Ack
            else:
                self.acker.clock_tick(key, seq, stamp)

    @staticmethod
    def _id(inp, msg: Any) -> tuple[str, int, int]:
        return inp.spec.key, int(getattr(msg, "seq", 0) or 0), int(getattr(msg, "stamp_ns", 0) or 0)

    def blocked_on(self, name: str, blocked: bool) -> None:
        """Main waits in wait_for(name) (until that input's first message)."""
        with self._lock:
            self.awaited = name if blocked else None

    def passed_by(self, inp, msg: Any) -> bool:
        """While main waits for the first message of another input (a calibration that a recording
        may not have), a message is done on arrival and not kept: nothing would ever take it, and
        the replay waits for it to be done. The awaited message itself ends the wait."""
        with self._lock:
            if self.awaited is None or inp.name == self.awaited:
                self.awaited = None
                return False
            self.acker.clock_tick(*self._id(inp, msg))
            return True

    def arrived(self, inp, msg: Any) -> None:
        with self._lock:
            # read as state, or (main iterates other inputs, or runs a timer) read as state if ever:
            # it makes no output of its own
            if inp.name in self.state or ((self.iterated or self.timer_due_ns is not None)
                                          and inp.name not in self.iterated):
                self.acker.clock_tick(*self._id(inp, msg))  # an Ack with no outputs, the count kept
            elif inp.name not in self.iterated:
                self.pending[inp.name].append(self._id(inp, msg))

    def iterating(self, names) -> None:
        with self._lock:
            for n in names:
                self.iterated.add(n)
                self.pending.pop(n, None)  # those messages are still queued: acked once taken
            # an input main does not iterate (the rows node's rgb when it works on depth) is done on
            # arrival: nothing waits for it to be taken
            self._pending_done()

    def _pending_done(self) -> None:
        for n in list(self.pending):
            for ident in self.pending.pop(n):
                self.acker.clock_tick(*ident)

    def reading_state(self, name: str) -> None:
        with self._lock:
            if name in self.iterated or name in self.state:
                return
            self.state.add(name)
            for ident in self.pending.pop(name, []):
                self.acker.clock_tick(*ident)

    def took(self, inp, msg: Any) -> None:
        self.done()
        self.taken = self._id(inp, msg)

    def done(self) -> None:
        if self.taken is not None:
            key, seq, stamp = self.taken
            self.taken = None
            self.acker.finished(key, seq, stamp)


class CountedFrames:
    """A FramePublisher that tells the lockstep side about every frame it sends."""

    def __init__(self, pub, lockstep: Lockstep):
        self._pub, self._lockstep = pub, lockstep

    def __getattr__(self, name):
        return getattr(self._pub, name)

    def send(self, loan, stamp_ns: int) -> int:
        self._lockstep.acker.published()
        return self._pub.send(loan, stamp_ns)

    def publish(self, data, encoding: str, stamp_ns: int) -> int:
        self._lockstep.acker.published()
        return self._pub.publish(data, encoding, stamp_ns)
