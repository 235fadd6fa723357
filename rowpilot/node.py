"""The node API: what `main(node)` gets from the runtime.

A node module has `main(node)` and, where it has tunables, `Params` (a frozen dataclass). The
launcher starts it as a process of its own (rowpilot.process) with its spec (rowpilot.spec).

Inputs are Zenoh subscriptions (frames: rowpilot.frames) whose callbacks only decode and enqueue,
so a slow node never stalls a publisher or another subscriber. Each input has a queue policy:
`latest` keeps only the newest message (camera streams), `fifo` keeps up to `depth` in order and
counts what overflows (commands). Decode failures are counted and reported in health; they never
reach `main`. In deterministic replay (ROWPILOT_LOCKSTEP=1) rowpilot.lockstep acknowledges each
input once main is done with it.

Health goes out on `node/<name>/health` twice a second. A loop that has not come back to the
runtime (to take an input, publish, or tick) for `hang_timeout_s` shows as `hung` although the
process is alive; a process that stopped publishing health at all is shown as unresponsive by
whoever watches (the launcher, `rowpilot nodes`).
"""
from __future__ import annotations

import collections
import contextlib
import itertools
import logging
import os
import sys
import threading
import time
from typing import Any, Callable, Iterator

import msgspec
import zenoh

from rowpilot import messages
from rowpilot.bus import open_session
from rowpilot.clock import Clock, DrivenClock, WallClock
from rowpilot.errors import ConfigError, DecodeError
from rowpilot.frames import FRAME_ENCODING, FramePublisher, FrameSubscriber
from rowpilot.keys import CLOCK, full_key, node_key, relative_key
from rowpilot.lockstep import CountedFrames, Lockstep
from rowpilot.messages.camera import Frame, unpack_frame
from rowpilot.messages.common import Clock as ClockMsg
from rowpilot.messages.common import Health, Log
from rowpilot.params import build_params
from rowpilot.spec import FRAME, InputSpec, NodeSpec, standard_type


class Stopped(BaseException):
    """Raised out of a blocking runtime call (wait_for) or a long computation (a second stop signal)
    once the node is asked to stop; Node.run ends main there as a normal stop. A BaseException, so
    that a node's `except Exception` does not swallow it."""


class RefusedInput(DecodeError):
    """A sample an input refuses; `reason` ("wrong_type", "invalid", "malformed", "oversized") is counted in
    health as `refused_<reason>`."""

    def __init__(self, key: str, reason: str, problem: str):
        super().__init__(key, None, problem)
        self.reason = reason


HEALTH_PERIOD_S = 0.5


# ---------------------------------------------------------------------------------------------
# Input queues
# ---------------------------------------------------------------------------------------------


class _Input:
    def __init__(self, name: str, spec: InputSpec, wake: threading.Condition, arrivals: Iterator[int]):
        self.name, self.spec, self._wake, self._arrivals = name, spec, wake, arrivals
        maxlen = 1 if spec.queue == "latest" else max(1, spec.depth)
        self.queue: collections.deque = collections.deque(maxlen=maxlen)
        self.latest: Any = None
        self.received = 0
        self.dropped = 0
        self.last_stamp_ns: int | None = None
        self.iterated = False  # taken from by inputs()/synced(); else only read through latest()
        self.last_read: Any = None  # what latest() returned last

    def push(self, msg: Any) -> None:
        with self._wake:
            if not self.iterated and self.last_read is not None:
                # read only through latest(): a newer message supersedes the older, nothing is lost
                self.queue.clear()
            elif len(self.queue) == self.queue.maxlen:
                # latest-only replaces by design; a full fifo loses its oldest: both are drops
                self.dropped += 1
            self.queue.append((next(self._arrivals), msg))  # arrival number: order across inputs
            self.latest = msg
            self.received += 1
            self.last_stamp_ns = getattr(msg, "stamp_ns", None)
            self._wake.notify_all()


class _BusLogHandler(logging.Handler):
    def __init__(self, node: "Node"):
        super().__init__(logging.INFO)
        self.node = node

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = Log(stamp_ns=self.node.clock.now_ns(), node=self.node.name,
                      level=record.levelname.lower(), text=record.getMessage())
            self.node._put(self.node._log_key, msg)
        except Exception:  # logging must never take a node down
            pass



# ---------------------------------------------------------------------------------------------
# The node
# ---------------------------------------------------------------------------------------------


class Node:
    """What `main(node)` receives. See docs/ARCHITECTURE.md for the contract."""

    def __init__(self, spec: NodeSpec, session: zenoh.Session | None = None, lockstep: bool = False):
        self.spec = spec
        self.name = spec.name
        self.namespace = spec.namespace
        self.session = session if session is not None else open_session(spec.bus, user=spec.name)
        self._stop = threading.Event()
        self._wake = threading.Condition()
        arrivals = itertools.count()
        self._inputs: dict[str, _Input] = {n: _Input(n, s, self._wake, arrivals) for n, s in spec.inputs.items()}
        self._publishers: dict[str, Any] = {}
        self._frame_publishers: dict[str, Any] = {}
        self._seq: dict[str, int] = collections.defaultdict(int)
        self._subscribers: list[Any] = []
        self._oversized_keys: set[str] = set()  # keys a message was refused on for its size
        self._lock = threading.Lock()
        self.processed = 0
        self._looping = False  # in inputs()/every(): they count what is processed
        self.errors = 0
        self.last_error: str | None = None
        self.counters: dict[str, int] = collections.defaultdict(int)
        self._state = "starting"
        self._reported_state: str | None = None  # report_state(): what the node says of itself
        self._published = False  # a node with outputs shows "starting" until its first one
        self._waiting_on: tuple[str, ...] = ()  # inputs waited on that never received anything
        self._starved = False  # ... and none of the inputs waited on ever did
        self._in_wait = False
        self._ticks_wake = False  # sleep(wake_on=...) on a driven clock: each tick notifies _wake
        self._preparing: list | None = None  # preparing(): [what, fraction done or None]
        self._last_activity = time.monotonic()
        self._processed_times: collections.deque = collections.deque(maxlen=256)

        self.clock: Clock = WallClock(self._stop) if spec.clock == "wall" else DrivenClock(self._stop)
        self._health_key = full_key(self.namespace, node_key(self.name, "health"))
        self._log_key = full_key(self.namespace, node_key(self.name, "log"))
        self.log = logging.getLogger(f"rowpilot.{self.name}")
        self.log.setLevel(logging.INFO)
        self.log.propagate = False
        if not self.log.handlers:
            stderr = logging.StreamHandler(sys.stderr)
            stderr.setFormatter(logging.Formatter("%(levelname)s %(message)s"))
            self.log.addHandler(stderr)
            self.log.addHandler(_BusLogHandler(self))

        self._lockstep = Lockstep(self) if lockstep else None
        if isinstance(self.clock, DrivenClock):
            clock_key = full_key(self.namespace, CLOCK)
            self._subscribers.append(self.session.declare_subscriber(clock_key, self._on_clock))
        for inp in self._inputs.values():
            self._subscribe(inp)
        self._health_pub = self.session.declare_publisher(self._health_key)
        self._health_thread = threading.Thread(target=self._health_loop, name="health", daemon=True)
        self._health_thread.start()

    # -- parameters ----------------------------------------------------------------------------

    def params(self, cls: type):
        """The node's params as an instance of dataclass `cls` (graph.yaml + --set)."""
        return build_params(cls, self.spec.params)

    # -- inputs --------------------------------------------------------------------------------

    def _subscribe(self, inp: _Input) -> None:
        type_name = inp.spec.type or standard_type(self.namespace, inp.spec.key)
        if type_name == FRAME:
            sub = FrameSubscriber(self.session, inp.spec.key, lambda f, i=inp: self._arrived(i, f),
                                  on_error=lambda e, i=inp: self._decode_failed(i, e),
                                  domain=self.spec.bus.frames_domain)
        else:
            cls = messages.REGISTRY.get(type_name) if type_name else None

            limit = self.spec.bus.max_message_bytes

            def on_sample(sample: zenoh.Sample, inp=inp, cls=cls) -> None:
                try:
                    # refused before it is copied or decoded: a 50 MB JSON decode in a callback of the
                    # steering chain (what Zenoh delivers of an oversized put: a blocking one, or a
                    # dropping one on a quiet machine; issue 20)
                    if len(sample.payload) > limit:
                        raise RefusedInput(inp.spec.key, "oversized", f"a {len(sample.payload)}-byte message "
                                           f"is over bus.max_message_bytes ({limit})")
                    msg = self._decode(sample, inp.spec.key, cls)
                except Exception as e:  # noqa: BLE001 -- any bad payload is counted, never raised
                    self._decode_failed(inp, e)
                else:
                    self._arrived(inp, msg)

            sub = self.session.declare_subscriber(inp.spec.key, on_sample)
        self._subscribers.append(sub)

    def _arrived(self, inp: _Input, msg: Any) -> None:
        if self._lockstep is not None and self._lockstep.passed_by(inp, msg):
            with self._lock:
                self.counters["lockstep_passed_by"] += 1
            return
        inp.push(msg)
        if self._lockstep is not None:
            self._lockstep.arrived(inp, msg)

    def _relative(self, key: str) -> str:
        return relative_key(self.namespace, key)

    @staticmethod
    def _decode(sample: zenoh.Sample, key: str, cls: type | None) -> Any:
        """A sample as the input's declared type `cls` (its graph `type:` or its key's, KEY_TYPES):
        the type named in the encoding never overrides it, and a sample labelled as another type, or
        whose fields are not `cls`'s or out of their ranges (rowpilot.messages), is refused
        (RefusedInput). With no declared type (a tool listening to any key): the encoding's type."""
        encoding = str(sample.encoding)
        payload = sample.payload.to_bytes()
        if cls is not None:
            label = FRAME if encoding.startswith(FRAME_ENCODING) else encoding.partition(";")[2]
            if label.isidentifier() and label != cls.__name__:  # a type name, not `charset=utf-8`
                raise RefusedInput(key, "wrong_type", f"labelled {label}, but this input takes {cls.__name__}")
        elif encoding.startswith(FRAME_ENCODING):
            return unpack_frame(payload, key)
        target = cls or messages.type_from_encoding(encoding)
        try:
            if target is not None:
                return msgspec.json.decode(payload, type=target)
            if encoding.startswith("application/json") or encoding.startswith("text/json"):
                return msgspec.json.decode(payload)
        except msgspec.ValidationError as e:
            raise RefusedInput(key, "invalid", f"{target.__name__ if target else 'JSON'}: {e}") from None
        except msgspec.DecodeError as e:
            raise RefusedInput(key, "malformed", f"{target.__name__ if target else 'JSON'}: {e}") from None
        return payload

    def _decode_failed(self, inp: _Input, e: Exception) -> None:
        """A sample that never reaches main: counted as an error, a drop and `refused_<reason>`."""
        with self._lock:
            self.errors += 1
            inp.dropped += 1
            self.counters[f"refused_{getattr(e, 'reason', 'undecodable')}"] += 1
            self.last_error = f"{inp.name}: {e}"

    def _mark(self) -> None:
        self._last_activity = time.monotonic()

    def inputs(self, *names: str, timeout_s: float | None = None) -> Iterator[Any]:
        """Messages of the named inputs as they arrive; ends when the node is asked to stop.

        One name yields messages; several yield (name, message) in arrival order. With timeout_s,
        None (or (None, None)) is yielded whenever nothing arrived for that long, so a node can act
        on time as well as on input (a pilot that must stop when its state goes stale).
        """
        if not names:
            names = tuple(self._inputs)
        for n in names:
            self._check_input(n)
        single = len(names) == 1
        queues = [self._inputs[n] for n in names]
        self._looping = True
        for q in queues:
            q.iterated = True
        if self._lockstep is not None:
            self._lockstep.iterating(names)
        while True:
            item = self._take(queues, timeout_s)
            if item is None:
                if self._stop.is_set() or timeout_s is None:
                    if self._lockstep is not None:
                        self._lockstep.done()
                    return
                yield None if single else (None, None)
                continue
            name, msg = item
            yield msg if single else (name, msg)

    def _take(self, queues: list[_Input], timeout_s: float | None = None) -> tuple[str, Any] | None:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        if self._lockstep is not None:
            self._lockstep.done()  # the node is back for more: it has finished the last one
            self._lockstep.waiting()
        with self._wake:
            self._in_wait = True
            self._waiting_on = tuple(q.name for q in queues if q.received == 0)
            self._starved = len(self._waiting_on) == len(queues)
            try:
                while not self._stop.is_set():
                    # the oldest head first, so that several fifo inputs come out in arrival order
                    ready = [q for q in queues if q.queue]
                    if ready:
                        q = min(ready, key=lambda q: q.queue[0][0])
                        _, msg = q.queue.popleft()
                        if self._lockstep is not None:
                            self._lockstep.took(q, msg)
                        self.processed += 1
                        self._processed_times.append(time.monotonic())
                        return q.name, msg
                    if deadline is not None and time.monotonic() >= deadline:
                        return None
                    self._wake.wait(0.1)
                    self._waiting_on = tuple(q.name for q in queues if q.received == 0)
                    self._starved = len(self._waiting_on) == len(queues)
                return None
            finally:
                self._in_wait = False
                self._waiting_on = ()
                self._starved = False
                self._mark()

    def synced(self, *names: str, slop_ns: int = 0, keep: int = 8) -> Iterator[tuple]:
        """Tuples of one message per input whose stamp_ns agree within slop_ns (rgb with its depth)."""
        pending: dict[str, collections.deque] = {n: collections.deque(maxlen=keep) for n in names}
        for name, msg in self.inputs(*names):
            pending[name].append(msg)
            stamp = msg.stamp_ns
            match = []
            for n in names:
                found = next((m for m in pending[n] if abs(m.stamp_ns - stamp) <= slop_ns), None)
                if found is None:
                    break
                match.append(found)
            else:
                for n, m in zip(names, match):
                    while pending[n] and pending[n][0].stamp_ns <= m.stamp_ns:
                        pending[n].popleft()
                yield tuple(match)

    def latest(self, name: str) -> Any:
        """The newest message of an input, or None; never blocks (calibration, state)."""
        self._check_input(name)
        self._mark()
        if self._lockstep is not None:
            self._lockstep.reading_state(name)
        inp = self._inputs[name]
        with self._wake:
            msg = inp.latest
            if not inp.iterated:
                inp.queue.clear()
                if msg is not None and msg is not inp.last_read and not self._looping:
                    # a node with a loop of its own (the steer driver): each new message it reads
                    # is one processed; inputs()/every() count for the others
                    self.processed += 1
                    self._processed_times.append(time.monotonic())
            inp.last_read = msg
        return msg

    def wait_for(self, name: str, timeout_s: float | None = None) -> Any:
        """The first message of an input (health shows `waiting` until it comes); None after timeout_s.
        Asked to stop meanwhile, it raises Stopped, which ends main as a normal stop."""
        self._check_input(name)
        inp = self._inputs[name]
        if self._lockstep is not None:
            self._lockstep.reading_state(name)
            self._lockstep.blocked_on(name, inp.latest is None)
            self._lockstep.waiting()
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._wake:
            self._in_wait = True
            try:
                while inp.latest is None and not self._stop.is_set():
                    self._waiting_on, self._starved = (name,), True
                    if deadline is not None and time.monotonic() >= deadline:
                        return None
                    self._wake.wait(0.1)
                if inp.latest is None:
                    raise Stopped(f"stopped while waiting for {name}")
                return inp.latest
            finally:
                self._in_wait = False
                self._waiting_on, self._starved = (), False
                self._mark()

    def _check_input(self, name: str) -> None:
        if name not in self._inputs:
            raise ConfigError("graph", None, f"nodes.{self.name}.inputs.{name}",
                              f"node reads input {name!r}, but the graph declares only: {', '.join(self._inputs) or 'none'}")

    # -- outputs -------------------------------------------------------------------------------

    def _output_key(self, output: str) -> str:
        if output not in self.spec.outputs:
            self.count("refused_undeclared_output")
            raise ConfigError("graph", None, f"nodes.{self.name}.outputs.{output}",
                              f"node publishes {output!r}, but the graph declares only: {', '.join(self.spec.outputs) or 'none'}")
        return self.spec.outputs[output]

    def publish(self, output: str, msg: Any) -> int:
        """Publish a Message (JSON), a Frame (shared memory / Zenoh), a dict (JSON) or bytes.

        Returns the sequence number given to it."""
        key = self._output_key(output)
        self._mark()
        self._published = True
        if isinstance(msg, Frame):
            return self.frame_output(output).publish(msg.data, msg.encoding, msg.stamp_ns)
        return self._put(key, msg)

    def _put(self, key: str, msg: Any) -> int:
        with self._lock:
            self._seq[key] += 1
            seq = self._seq[key]
            pub = self._publishers.get(key)
            if pub is None:
                pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                self._publishers[key] = pub
        if isinstance(msg, messages.Message):
            msg = msgspec.structs.replace(msg, seq=seq)
            payload, encoding = messages.encode(msg), messages.encoding_for(type(msg))
        elif isinstance(msg, (bytes, bytearray, memoryview)):
            payload, encoding = bytes(msg), "application/octet-stream"
        else:
            payload, encoding = msgspec.json.encode(msg), "application/json"
        if len(payload) > self.spec.bus.max_message_bytes:
            self._refuse_oversized(key, len(payload))
            return seq  # the missing seq shows downstream as a gap (the recorder's seq_gaps)
        if self._lockstep is not None and key not in (self._health_key, self._log_key):
            self._lockstep.acker.published()
        pub.put(payload, encoding=encoding)
        return seq

    def _refuse_oversized(self, key: str, size: int) -> None:
        """A message over bus.max_message_bytes is not put: an error in health (`refused_oversized`),
        logged once per key (a node that makes them at 30 Hz must not flood its log)."""
        problem = f"{key}: a {size}-byte message is over bus.max_message_bytes ({self.spec.bus.max_message_bytes}): not published"
        with self._lock:
            self.errors += 1
            self.counters["refused_oversized"] += 1
            self.last_error = problem
            first = key not in self._oversized_keys
            self._oversized_keys.add(key)
        if first and key != self._log_key:
            self.log.warning("%s", problem)

    def frame_output(self, output: str):
        """The FramePublisher of an output: `loan(encoding, w, h)` to render into, `send(loan, stamp_ns)`."""
        key = self._output_key(output)
        pub = self._frame_publishers.get(output)
        if pub is None:
            pub = FramePublisher(self.session, key, domain=self.spec.bus.frames_domain)
            if self._lockstep is not None:
                pub = CountedFrames(pub, self._lockstep)
            self._frame_publishers[output] = pub
        return pub

    # -- time ----------------------------------------------------------------------------------

    def every(self, period_s: float) -> Iterator[int]:
        """now_ns at a fixed rate on the runtime clock, until the node is asked to stop."""
        self._looping = True
        period_ns = int(period_s * 1e9)
        lockstep = self._lockstep
        if isinstance(self.clock, DrivenClock):
            self._in_wait = True  # waiting for the clock's source is waiting, not hanging
            try:
                if lockstep is not None:
                    lockstep.waiting()
                self.clock.sleep_until(1, self._stop)  # the first tick
                if lockstep is not None:  # the driver's priming tick only says the graph is up
                    first_ns = self.clock.now_ns() + 1
                    lockstep.timer_sleeps(first_ns)
                    self.clock.sleep_until(first_ns, self._stop)
            finally:
                self._in_wait = False
        next_ns = self.clock.now_ns()
        while not self._stop.is_set():
            self._mark()
            self.processed += 1  # a source's rate is its tick rate
            self._processed_times.append(time.monotonic())
            yield next_ns
            next_ns += period_ns
            now = self.clock.now_ns()
            if next_ns < now - period_ns:  # fell behind by more than a period: skip, don't burst
                self.count("ticks_skipped", (now - next_ns) // period_ns)
                next_ns = now
            self._in_wait = True
            if lockstep is not None:
                lockstep.timer_sleeps(next_ns)
            try:
                if not self.clock.sleep_until(next_ns, self._stop):
                    return
            finally:
                self._in_wait = False
                self._mark()

    def sleep(self, seconds: float, wake_on: str | None = None) -> bool:
        """Sleep on the runtime clock; health counts it as waiting, not hanging (a driven clock held
        by a simulator waiting for its camera made the steer driver's own loop look hung).

        wake_on: an input read through latest(); a message newer than the one latest() returned
        last ends the sleep early (the steer driver: a command goes out when it arrives, not at the
        next tick of a driven clock). False only when the node is asked to stop."""
        self._in_wait = True
        try:
            if wake_on is None:
                return self.clock.sleep(seconds, self._stop)
            self._check_input(wake_on)
            inp = self._inputs[wake_on]
            due_ns = self.clock.now_ns() + int(seconds * 1e9)
            wall = isinstance(self.clock, WallClock)
            with self._wake:  # notified by each arrival, and (_ticks_wake) by each tick of a driven clock
                self._ticks_wake = not wall
                while not self._stop.is_set():
                    if inp.latest is not inp.last_read:
                        return True
                    left_ns = due_ns - self.clock.now_ns()
                    if left_ns <= 0:
                        return True
                    self._wake.wait(min(left_ns / 1e9, 0.05) if wall else 0.1)
            return False
        finally:
            self._in_wait = False
            self._ticks_wake = False
            self._mark()

    def _on_clock(self, sample: zenoh.Sample) -> None:
        try:
            tick = msgspec.json.decode(sample.payload.to_bytes(), type=ClockMsg)
        except (msgspec.DecodeError, msgspec.ValidationError):
            self.count("bad_clock_ticks")
            return
        if self._lockstep is not None:
            self._lockstep.tick(str(sample.key_expr), tick.seq, tick.stamp_ns)
        else:
            self.clock.advance(tick.stamp_ns)
        if self._ticks_wake:  # a sleep(wake_on=...) waits on inputs and ticks together
            with self._wake:
                self._wake.notify_all()

    # -- health --------------------------------------------------------------------------------

    def count(self, name: str, n: int = 1) -> None:
        """A node-specific counter, shown in health (e.g. `nmea_bad_checksum`)."""
        with self._lock:
            self.counters[name] += int(n)

    def error(self, problem: str | BaseException, n: int = 1, log: bool = True) -> None:
        """Count `n` errors the node handled itself, and show `problem` as last_error."""
        with self._lock:
            self.errors += int(n)
            self.last_error = str(problem)
        if log:
            self.log.warning("%s", problem)

    def report_state(self, state: str | None) -> None:
        """What health shows instead of "running" while it holds (the steer driver: "watchdog-tripped",
        a recorder that cannot write: "error"); None: back to the runtime's own state."""
        self._reported_state = state

    @contextlib.contextmanager
    def preparing(self, what: str) -> Iterator[Callable[[float], None]]:
        """While the block runs, health says `preparing`, with `what` and how far, and never `hung`
        (a simulated camera building its field is busy, not stuck); the launcher prints it every
        second. The block gets a function to call with the fraction done (0-1):

            with node.preparing("building the field's first patches") as progress:
                renderer.prepare(pose, progress)
        """
        prep = [what, None]

        def progress(fraction: float) -> None:
            prep[1] = min(1.0, max(0.0, float(fraction)))

        self._preparing = prep
        try:
            yield progress
        finally:
            self._preparing = None
            self._mark()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def request_stop(self) -> None:
        self._stop.set()
        with self._wake:
            self._wake.notify_all()

    def health(self) -> Health:
        now = time.monotonic()
        while self._processed_times and now - self._processed_times[0] > 5.0:
            self._processed_times.popleft()
        window = min(5.0, max(1e-3, now - (self._processed_times[0] if self._processed_times else now)))
        rate = len(self._processed_times) / window if len(self._processed_times) > 1 else 0.0
        prep = self._preparing
        activity = None
        if prep is not None:
            activity = prep[0] if prep[1] is None else f"{prep[0]}, {100 * prep[1]:.0f} %"
        if self._state in ("starting", "stopping"):
            state = self._state
        elif prep is not None:
            state = "preparing"
        elif not self._in_wait and now - self._last_activity > self.spec.hang_timeout_s:
            state = "hung"
        elif self._starved:  # nothing to work on yet; inputs that never came are listed either way
            state = "waiting"
        elif self._reported_state:  # what the node says of itself (no-nmea, watchdog-tripped, error)
            state = self._reported_state
        elif self.spec.outputs and not self._published and not self._any_frame_sent():
            state = "starting"  # a source is not running before its first output (a camera building its field)
        else:
            state = "running"
        stamps = [i.last_stamp_ns for i in self._inputs.values() if i.last_stamp_ns is not None]
        counters = dict(self.counters)
        for sub in self._subscribers:  # the frame transport's own counts (copies over the borrow limit, ...)
            for k, v in (getattr(sub, "counters", None) or {}).items():
                if v:
                    counters[f"frames_{k}"] = counters.get(f"frames_{k}", 0) + int(v)
        with self._lock:
            return Health(
                stamp_ns=self.clock.now_ns() or time.time_ns(), node=self.name, state=state, pid=os.getpid(),
                rate_hz=round(rate, 3), received=sum(i.received for i in self._inputs.values()),
                processed=self.processed, dropped=sum(i.dropped for i in self._inputs.values()),
                errors=self.errors, last_input_stamp_ns=max(stamps) if stamps else None,
                last_error=self.last_error, waiting_for=list(self._waiting_on), counters=counters,
                activity=activity)

    def _any_frame_sent(self) -> bool:
        if any(getattr(p, "_seq", 0) for p in self._frame_publishers.values()):
            self._published = True
        return self._published

    def _health_loop(self) -> None:
        seq = 0
        while not self._stop.wait(HEALTH_PERIOD_S):
            seq += 1
            try:
                h = msgspec.structs.replace(self.health(), seq=seq)
                self._health_pub.put(messages.encode(h), encoding=messages.encoding_for(Health))
            except Exception:  # noqa: BLE001 -- a closing session; the process is on its way out
                return

    # -- lifetime ------------------------------------------------------------------------------

    def run(self, main: Callable[["Node"], Any]) -> int:
        self._state = "running"
        self._mark()
        try:
            main(self)
            return 0
        except Stopped:
            return 0
        finally:
            self._state = "stopping"

    def close(self) -> None:
        self.request_stop()
        for pub in self._frame_publishers.values():
            try:
                pub.close()
            except Exception:  # noqa: BLE001
                pass
        for sub in self._subscribers:
            try:
                sub.close() if hasattr(sub, "close") else sub.undeclare()
            except Exception:  # noqa: BLE001
                pass
        try:
            self.session.close()
        except Exception:  # noqa: BLE001
            pass

