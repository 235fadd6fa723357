"""Camera frames between processes: iceoryx2 shared memory on this host, Zenoh to other hosts.

A frame on the wire is `pack_frame_header(...)` followed by the pixel rows
(rowpilot.messages.camera). The same bytes travel both ways:

* **Same host: iceoryx2** (publish-subscribe over a `Slice[c_uint8]` service, plus an event service
  of the same name that wakes subscribers). The producer asks for a loan, writes (renders, or lets
  the camera driver copy) the pixels straight into the shared-memory sample, and sends it. Every
  subscriber process maps the same sample and gets a numpy view of it: no copy per subscriber, and
  none at all when the producer writes into the loan.
* **Other hosts: Zenoh.** The publisher puts a Zenoh copy of a frame only while Zenoh's matching
  status says a Zenoh subscriber exists on the key. Local FrameSubscribers undeclare their Zenoh
  subscriber as soon as iceoryx2 delivers to them, so on a host where every subscriber is local the
  matching status goes false and no Zenoh copy is made. A subscriber on another machine never sees
  the iceoryx2 service, keeps its Zenoh subscriber, and so keeps the copies flowing (so does any
  plain Zenoh subscriber on the key: `rowpilot echo`, a recorder that subscribes to `**`).

Why this split, by measurement (`python bench/bus.py`, 2 vCPU VM shared with other jobs; tables
in docs/bus.md). 4.6 MB to 3 subscriber processes, p50 latency from just before publish to the
subscriber holding a numpy array: this transport 0.67 ms (8 B: 0.63 ms), p99 3.7 ms, zero loss,
~1 % of a core per subscriber; a plain zenoh put of bytes 4.7 ms and ~4.6 % CPU per subscriber; an
OS pipe 11.5 ms (p99 197 ms). While planning (/work/shared/BUS-MEASUREMENTS.md): zenoh put 19.7 ms with
14/900 lost, zenoh's own SHM 4.3 ms (its Python API takes and returns `bytes`, a copy in and one
per subscriber out, and needs locked memory), dora-rs 3.4 ms tuned. iceoryx2 cannot leave the
host; Zenoh can.

Local vs remote is decided by each subscriber, not configured: a FrameSubscriber listens on Zenoh
from the start and tries to open the iceoryx2 service (its name derives from the graph's frames
domain, the hub's port, and the full key: `rowpilot/frames/hub7447/rover/1/camera/rgb`, which keeps
two graphs on one host apart even when they share a namespace) every `retry_s`. Once iceoryx2 has delivered a frame it drops its Zenoh
subscriber; while iceoryx2 is delivering, frames that still come over Zenoh (the switch-over) are
ignored, and exact duplicates (same seq and stamp) are dropped. When the service loses its
publisher (it closed, or was killed and its node cleaned up) the subscriber closes its iceoryx2
ports, declares Zenoh again and retries the service, so a restarted publisher (or one moved to
another host) is picked up without restarting the subscriber. This needs no host identity,
liveliness tokens or configuration.

Limits and how they are kept (iceoryx2 fixes them when the service is created):

* `subscriber_max_buffer_size = buffer_size` (3 by default) with safe overflow: a subscriber that
  does not read has at most the newest 3 frames waiting; the publisher overwrites the oldest, never
  blocks. Slow subscribers therefore drop, they never stall the publisher or each other. With 1
  (latest only) bench/bus.py lost 1-2 frames in 900 on this VM: a subscriber thread stalled for
  more than one 33 ms period; the node runtime's latest-only queue does the dropping instead, and
  counts it.
* `subscriber_max_borrowed_samples = borrowed_max` (4): how many frames one subscriber process may
  hold at once. A frame's numpy array keeps its sample borrowed (the array's buffer owns the
  sample). When a subscriber already holds `borrowed_max - 1` frames, the next frame is copied to
  the heap and its sample returned at once, so receiving never fails; `copied_over_borrow_limit`
  counts these.
* The data segment is sized by iceoryx2 for the worst case (every subscriber's buffer and borrows
  full), so the publisher can always loan. About (subscribers_max x (buffer_size + borrowed_max) +
  3) slots of `max_bytes` each are reserved in /dev/shm (tmpfs; pages are only backed once written).
  A frame larger than `max_bytes` grows the segment (power of two).

Cleanup: closing the last port of a service removes its files from /dev/shm; a process killed with
SIGKILL leaves its node behind, and iceoryx2 removes it the next time any process opens the
service or creates a node (config `cleanup_dead_nodes_on_open`, `..._on_creation`); subscribers
also clean dead nodes of their service every `maintenance_s`.
"""
from __future__ import annotations

import collections
import ctypes
import logging
import os
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import zenoh

from rowpilot.errors import DecodeError, RowpilotError, ShapeError
from rowpilot.messages.camera import (FRAME_HEADER, Frame, check_frame_array, frame_shape,
                                      pack_frame_header, unpack_frame)

log = logging.getLogger("rowpilot.frames")

# The Zenoh encoding of a frame sample (the node runtime recognises it by this prefix).
FRAME_ENCODING = "application/x-rowpilot-frame"
SERVICE_PREFIX = "rowpilot/frames/"

# Event service limits: fixed so that whoever creates it (publisher or subscriber) creates the same.
_EVENT_MAX_LISTENERS = 64
_EVENT_MAX_NOTIFIERS = 4
_EVENT_MAX_NODES = 80
_EVENT_NEW_FRAME = 1
_MAX_LOANS = 2  # loans a publisher may hold unsent at once (a driver double-buffering)

try:  # iceoryx2 is a hard dependency, but a host without it still gets Zenoh frames.
    import iceoryx2 as iox
except ImportError:  # pragma: no cover - exercised only on hosts without the wheel
    iox = None


def service_name(key: str, domain: str = "") -> str:
    """The iceoryx2 service of a full Zenoh key in a graph's frames domain (BusConfig.frames_domain):
    `rover/1/camera/rgb` in `hub7447` -> `rowpilot/frames/hub7447/rover/1/camera/rgb`."""
    if not key or "*" in key or "$" in key:
        raise RowpilotError(f"frame key must be a concrete Zenoh key, found {key!r}")
    return SERVICE_PREFIX + (f"{domain}/" if domain else "") + key.strip("/")


# ---------------------------------------------------------------------------------------------
# One iceoryx2 node per process, shared by its publishers and subscribers
# ---------------------------------------------------------------------------------------------

_node_lock = threading.Lock()
_node_state: dict[str, Any] = {"pid": None, "node": None, "users": 0}


def _acquire_node():
    with _node_lock:
        if _node_state["pid"] != os.getpid():  # fork: never reuse the parent's node
            _node_state.update(pid=os.getpid(), node=None, users=0)
        if _node_state["node"] is None:
            iox.set_log_level(iox.LogLevel.Error)
            # Signal handling off: the node runtime owns SIGINT/SIGTERM.
            _node_state["node"] = (iox.NodeBuilder.new()
                                   .name(iox.NodeName.new(f"rowpilot-{os.getpid()}"))
                                   .signal_handling_mode(iox.SignalHandlingMode.Disabled)
                                   .create(iox.ServiceType.Ipc))
        _node_state["users"] += 1
        return _node_state["node"]


def _release_node() -> None:
    with _node_lock:
        if _node_state["pid"] != os.getpid() or _node_state["users"] <= 0:
            return
        _node_state["users"] -= 1
        if _node_state["users"] == 0:
            _node_state["node"] = None  # dropping the last reference removes the node's files


def _event_service(node, name: str):
    return (node.service_builder(iox.ServiceName.new(name)).event()
            .max_listeners(_EVENT_MAX_LISTENERS).max_notifiers(_EVENT_MAX_NOTIFIERS)
            .max_nodes(_EVENT_MAX_NODES).open_or_create())


def _memoryview_at(address: int, nbytes: int, owner: object) -> memoryview:
    """A writable memoryview of `nbytes` at `address` whose buffer keeps `owner` alive."""
    arr = (ctypes.c_uint8 * nbytes).from_address(address)
    arr._rowpilot_owner = owner  # the ctypes array is the memoryview's exporter: it holds the owner
    return memoryview(arr).cast("B")


# ---------------------------------------------------------------------------------------------
# Publisher
# ---------------------------------------------------------------------------------------------


@dataclass
class LoanedFrame:
    """A frame being written. `data` is a writable view into shared memory (or a heap buffer when
    the publisher runs Zenoh-only); fill it, then `FramePublisher.send(loan, stamp_ns)`. After send
    the memory belongs to the subscribers: do not keep or touch `data`."""

    encoding: str
    width: int
    height: int
    data: np.ndarray | None
    _buf: memoryview | None
    _sample: Any = None  # iceoryx2 SampleMutUninit, or None for a heap loan
    _owner: "FramePublisher | None" = None


class FramePublisher:
    """Publishes frames on one key: iceoryx2 to this host's subscribers, Zenoh to other hosts.

    session: the process's Zenoh session. key: the full key (namespace applied).
    max_bytes: initial largest pixel buffer (the service grows beyond it, power of two).
    subscribers_max: most subscriber processes on this host at once (fixed at service creation).
    buffer_size: frames waiting per subscriber; when full the oldest is overwritten (never blocks).
        3 = 100 ms at 30 Hz: a subscriber thread the VM stalls for that long still loses nothing.
    borrowed_max: frames one subscriber process may hold at once without copies.
    shared_memory: False runs Zenoh-only (every frame is put on Zenoh while anyone matches).
    zenoh_copy: "auto" (when Zenoh's matching status is true), "always" or "never".
    domain: the graph's BusConfig.frames_domain; publishers and subscribers meet only within one.
    """

    def __init__(self, session: "zenoh.Session", key: str, *, max_bytes: int = 1280 * 720 * 3 * 2,
                 subscribers_max: int = 8, buffer_size: int = 3, borrowed_max: int = 4,
                 shared_memory: bool = True, zenoh_copy: str = "auto", domain: str = ""):
        if zenoh_copy not in ("auto", "always", "never"):
            raise RowpilotError(f"zenoh_copy must be 'auto', 'always' or 'never', found {zenoh_copy!r}")
        self.key = key
        self.service = service_name(key, domain)
        self._zenoh_copy = zenoh_copy
        self._seq = 0
        self._closed = False
        self._lock = threading.Lock()
        self.counters = collections.Counter()
        self._zpub = session.declare_publisher(key, encoding=zenoh.Encoding(FRAME_ENCODING),
                                               congestion_control=zenoh.CongestionControl.DROP)
        self._matching = bool(self._zpub.matching_status.matching)
        self._matching_listener = self._zpub.declare_matching_listener(self._on_matching)
        self._node = self._ps = self._pub = self._notifier = None
        self._heap: bytearray | None = None
        if shared_memory and iox is not None:
            try:
                self._open_iceoryx2(max_bytes, subscribers_max, buffer_size, borrowed_max)
            except Exception as e:  # noqa: BLE001 -- an incompatible leftover service: Zenoh still works
                log.warning("%s: no shared memory (%s: %s); frames go over Zenoh only",
                            key, type(e).__name__, e)
                self._drop_iceoryx2()

    def _open_iceoryx2(self, max_bytes: int, subscribers_max: int, buffer_size: int, borrowed_max: int) -> None:
        self._node = _acquire_node()
        name = iox.ServiceName.new(self.service)
        self._ps = (self._node.service_builder(name).publish_subscribe(iox.Slice[ctypes.c_uint8])
                    .max_publishers(2)  # 2: a restarted publisher may open before the dead one is cleaned up
                    .max_subscribers(subscribers_max)
                    .max_nodes(subscribers_max + 4)
                    .subscriber_max_buffer_size(buffer_size)
                    .subscriber_max_borrowed_samples(borrowed_max)
                    .history_size(0)
                    .enable_safe_overflow(True)
                    .open_or_create())
        self._pub = (self._ps.publisher_builder()
                     .initial_max_slice_len(FRAME_HEADER.size + max_bytes)
                     .allocation_strategy(iox.AllocationStrategy.PowerOfTwo)
                     .max_loaned_samples(_MAX_LOANS)
                     .create())
        self._notifier = (_event_service(self._node, self.service).notifier_builder()
                          .default_event_id(iox.EventId.new(_EVENT_NEW_FRAME)).create())

    def _drop_iceoryx2(self) -> None:
        had_node = self._node is not None
        self._notifier = self._pub = self._ps = self._node = None
        if had_node:
            _release_node()

    def _on_matching(self, status: "zenoh.MatchingStatus") -> None:
        self._matching = bool(status.matching)

    @property
    def shared_memory(self) -> bool:
        """True while frames go through iceoryx2."""
        return self._pub is not None

    @property
    def remote_subscribers(self) -> bool:
        """Zenoh's matching status: some Zenoh subscriber (another host, or a local one still
        switching over to shared memory) matches the key."""
        return self._matching

    def loan(self, encoding: str, width: int, height: int) -> LoanedFrame:
        """A frame to write into: `.data` is (height, width[, C]) of the encoding's dtype."""
        if self._closed:
            raise RowpilotError(f"{self.key}: loan on a closed FramePublisher")
        shape, dtype = frame_shape(encoding, width, height)
        nbytes = int(np.prod(shape)) * dtype.itemsize
        total = FRAME_HEADER.size + nbytes
        if self._pub is not None:
            try:
                sample = self._pub.loan_slice_uninit(total)
            except Exception as e:  # noqa: BLE001 -- iceoryx2's LoanError, made readable
                raise RowpilotError(f"{self.key}: cannot loan a {total}-byte frame in shared memory "
                                    f"({type(e).__name__}: {e}); at most {_MAX_LOANS} loans may be open "
                                    f"at once: send or drop one first") from e
            buf = _memoryview_at(sample.payload_ptr, total, sample)
        else:
            if self._heap is None or len(self._heap) != total:
                self._heap = bytearray(total)
            sample, buf = None, memoryview(self._heap)
        data = np.frombuffer(buf, dtype=dtype, count=nbytes // dtype.itemsize,
                             offset=FRAME_HEADER.size).reshape(shape)
        return LoanedFrame(encoding, width, height, data, buf, sample, self)

    def send(self, loan: LoanedFrame, stamp_ns: int) -> int:
        """Publish a filled loan; returns the seq it assigned. The loan is spent."""
        if loan._owner is not self or loan._buf is None:
            raise RowpilotError(f"{self.key}: send of a loan that is not this publisher's or was already sent")
        with self._lock:
            seq = self._seq
            self._seq += 1
            step = loan.data.strides[0]
            buf = loan._buf
            buf[:FRAME_HEADER.size] = pack_frame_header(int(stamp_ns), seq, loan.encoding, loan.width,
                                                        loan.height, step)
            sample = loan._sample
            loan.data = loan._buf = loan._sample = None
            want_zenoh = (self._zenoh_copy == "always" or
                          (self._zenoh_copy == "auto" and self._matching) or sample is None)
            payload = bytes(buf) if want_zenoh else None  # copy before the sample leaves our hands
            del buf
            if sample is not None:
                sample.assume_init().send()
                self._notifier.notify()
                self.counters["sent_shm"] += 1
            if payload is not None and (self._matching or self._zenoh_copy == "always"):
                self._zpub.put(payload)
                self.counters["sent_zenoh"] += 1
            return seq

    def publish(self, data: np.ndarray, encoding: str, stamp_ns: int) -> int:
        """Copy `data` into a loan and send it (for producers that cannot write into a loan)."""
        check_frame_array(encoding, data)
        loan = self.loan(encoding, data.shape[1], data.shape[0])
        np.copyto(loan.data, data)
        return self.send(loan, stamp_ns)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for obj in (self._matching_listener, self._zpub):
                try:
                    obj.undeclare()
                except Exception:  # noqa: BLE001 -- the session may be closed already
                    pass
            self._drop_iceoryx2()

    def __enter__(self) -> "FramePublisher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# Subscriber
# ---------------------------------------------------------------------------------------------


class _Lease:
    """Holds one borrowed iceoryx2 sample; returns it when the last view of the frame is gone."""

    __slots__ = ("sample", "sub", "__weakref__")

    def __init__(self, sample, sub: "FrameSubscriber"):
        self.sample, self.sub = sample, sub
        sub._borrowed += 1

    def __del__(self):
        self.sample = None
        self.sub._returned += 1


class FrameSubscriber:
    """Calls `deliver(frame)` from its own thread for each frame on `key`, by whichever transport.

    A frame that came through shared memory has `data` as a read-only view of the sample (no copy);
    the sample stays borrowed while the frame or any array made from its `data` is alive.
    on_error(exc): malformed frames (DecodeError) and exceptions raised by `deliver`; the thread
    goes on. Without on_error they are logged.
    shared_memory: False never opens iceoryx2 (frames come over Zenoh only, as on another host).
    retry_s: how often to look for the iceoryx2 service while it is missing.
    maintenance_s: how often to check that the service still has a live publisher.
    domain: the graph's BusConfig.frames_domain (the publisher's).
    """

    def __init__(self, session: "zenoh.Session", key: str, deliver: Callable[[Frame], None], *,
                 on_error: Callable[[Exception], None] | None = None, shared_memory: bool = True,
                 retry_s: float = 0.2, maintenance_s: float = 0.5, domain: str = ""):
        self.key = key
        self.service = service_name(key, domain)
        self._session = session
        self._deliver = deliver
        self._on_error = on_error
        self._use_shm = shared_memory and iox is not None
        self._retry_s, self._maintenance_s = retry_s, maintenance_s
        self.counters = collections.Counter()
        self._borrowed = 0  # written by this thread only
        self._returned = 0  # written by _Lease.__del__ (any thread)
        self._borrowed_max = 1
        self._closed = threading.Event()
        self._zq: collections.deque = collections.deque(maxlen=4)
        self._wake_r, self._wake_w = os.pipe()
        self._wake_lock = threading.Lock()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._zsub = None
        self._zsub_lock = threading.Lock()
        self._last_shm_ns = 0  # monotonic time of the last frame iceoryx2 delivered
        self._recent: collections.deque = collections.deque(maxlen=32)  # (seq, stamp) delivered
        self._declare_zenoh()
        self._thread = threading.Thread(target=self._run, name=f"frames:{key}", daemon=True)
        self._thread.start()

    # -- state ---------------------------------------------------------------------------------

    @property
    def shared_memory(self) -> bool:
        """True while connected to the iceoryx2 service of a live publisher."""
        return getattr(self, "_sub", None) is not None

    @property
    def zenoh_declared(self) -> bool:
        return self._zsub is not None

    # -- Zenoh side (callbacks run on Zenoh's threads: only enqueue and wake) ------------------

    def _declare_zenoh(self) -> None:
        with self._zsub_lock:
            if self._zsub is None and not self._closed.is_set():
                self._zsub = self._session.declare_subscriber(self.key, self._on_zenoh)
                self.counters["zenoh_declared"] += 1

    def _undeclare_zenoh(self) -> None:
        with self._zsub_lock:
            zsub, self._zsub = self._zsub, None
        if zsub is not None:
            try:
                zsub.undeclare()
            except Exception:  # noqa: BLE001 -- session closing
                pass

    def _on_zenoh(self, sample: "zenoh.Sample") -> None:
        if len(self._zq) == self._zq.maxlen:
            self.counters["dropped_zenoh_queue"] += 1
        self._zq.append(sample.payload.to_bytes())
        self._wake()

    def _wake(self) -> None:
        with self._wake_lock:  # never write to a closed (and maybe reused) descriptor
            if self._wake_w < 0:
                return
            try:
                os.write(self._wake_w, b"\0")
            except (BlockingIOError, OSError):
                pass  # a full pipe already wakes the thread

    # -- the thread ----------------------------------------------------------------------------

    def _run(self) -> None:
        self._node = _acquire_node() if self._use_shm else None
        self._ps = self._sub = self._listener = self._guard = None
        waitset = fd_guard = None
        try:
            if self._node is not None:
                waitset = (iox.WaitSetBuilder.new().signal_handling_mode(iox.SignalHandlingMode.Disabled)
                           .create(iox.ServiceType.Ipc))
                fd_guard = waitset.attach_notification_fd(iox.FileDescriptor.non_owning_new(self._wake_r))
            next_check = 0.0
            while not self._closed.is_set():
                now = time.monotonic()
                if self._node is not None and now >= next_check:
                    self._maintain(waitset)
                    next_check = now + (self._maintenance_s if self._sub is not None else self._retry_s)
                timeout_s = max(0.0, next_check - time.monotonic()) if self._node is not None else 0.5
                if waitset is not None:
                    waitset.wait_and_process_with_timeout(iox.Duration.from_secs_f64(timeout_s))
                else:
                    import select
                    select.select([self._wake_r], [], [], timeout_s)
                self._drain_wake()
                if self._closed.is_set():
                    break
                if self._sub is not None:
                    self._receive_shm()
                self._receive_zenoh()
        except Exception as e:  # noqa: BLE001 -- report, never die silently
            self._report(e)
        finally:
            self._disconnect(waitset)
            fd_guard = None
            waitset = None
            if self._node is not None:
                self._node = None
                _release_node()

    def _drain_wake(self) -> None:
        try:
            while os.read(self._wake_r, 4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def _maintain(self, waitset) -> None:
        """Connect to the service when it has a publisher; disconnect when it has none."""
        if self._sub is not None:
            try:
                self._ps.try_cleanup_dead_nodes()
                publishers = self._ps.dynamic_config.number_of_publishers
            except Exception as e:  # noqa: BLE001
                self._report(e)
                publishers = 0
            if publishers == 0:
                self.counters["shm_lost_publisher"] += 1
                self._disconnect(waitset)
                self._declare_zenoh()
            return
        try:
            ps = (self._node.service_builder(iox.ServiceName.new(self.service))
                  .publish_subscribe(iox.Slice[ctypes.c_uint8])
                  # opening states minimum requirements: ask for the least, use what the publisher made
                  .max_publishers(1).max_subscribers(1).max_nodes(1)
                  .subscriber_max_buffer_size(1).subscriber_max_borrowed_samples(1)
                  .history_size(0).enable_safe_overflow(True)
                  .open())
        except Exception:  # noqa: BLE001 -- not there (yet): Zenoh carries the frames meanwhile
            return
        try:
            if ps.dynamic_config.number_of_publishers == 0:
                return
            self._borrowed_max = int(ps.static_config.subscriber_max_borrowed_samples)
            sub = ps.subscriber_builder().create()
            listener = _event_service(self._node, self.service).listener_builder().create()
            self._guard = waitset.attach_notification(listener)
        except Exception as e:  # noqa: BLE001 -- e.g. the service is full of subscribers
            self.counters["shm_connect_failed"] += 1
            if self.counters["shm_connect_failed"] == 1:
                self._report(RowpilotError(f"{self.key}: cannot subscribe to shared memory service "
                                           f"{self.service!r} ({type(e).__name__}: {e}); using Zenoh"))
            return
        self._ps, self._sub, self._listener = ps, sub, listener
        self.counters["shm_connected"] += 1

    def _disconnect(self, waitset) -> None:
        # Frames still held by the application keep their samples (and the mapping) alive.
        if self._guard is not None:
            try:
                self._guard.delete()
            except Exception:  # noqa: BLE001
                pass
        self._guard = self._listener = self._sub = self._ps = None

    def _receive_shm(self) -> None:
        try:
            self._listener.try_wait()  # consume the wake-up events
        except Exception:  # noqa: BLE001
            pass
        while not self._closed.is_set():
            try:
                sample = self._sub.receive()
            except Exception as e:  # noqa: BLE001 -- e.g. ExceedsMaxBorrows, a broken connection
                self.counters["shm_receive_errors"] += 1
                self._report(RowpilotError(f"{self.key}: shared-memory receive failed: {type(e).__name__}: {e}"))
                return
            if sample is None:
                return
            self._last_shm_ns = time.monotonic_ns()
            nbytes = int(sample.header.number_of_elements)
            outstanding = self._borrowed - self._returned
            if outstanding + 1 >= self._borrowed_max:
                # The application holds borrowed_max - 1 frames: copy this one so the next receive
                # still has a borrow slot, and give the sample back now.
                buf = bytes(_memoryview_at(sample.payload_ptr, nbytes, sample))
                sample = None
                keep: object = buf
                self.counters["copied_over_borrow_limit"] += 1
            else:
                lease = _Lease(sample, self)
                sample = None
                buf = _memoryview_at(lease.sample.payload_ptr, nbytes, lease)
                buf = buf.toreadonly()
                keep = lease
            try:
                frame = unpack_frame(buf, self.key, keepalive=keep)
            except DecodeError as e:
                self.counters["decode_errors"] += 1
                self._report(e)
                continue
            finally:
                del buf, keep
            self._emit(frame, "shm")
            if self._zsub is not None:
                self._undeclare_zenoh()  # local: no more Zenoh copies needed for us

    def _receive_zenoh(self) -> None:
        while self._zq:
            try:
                payload = self._zq.popleft()
            except IndexError:
                return
            if self._sub is not None and time.monotonic_ns() - self._last_shm_ns < 1_000_000_000:
                self.counters["ignored_zenoh_while_shm"] += 1
                continue
            try:
                frame = unpack_frame(payload, self.key)
            except DecodeError as e:
                self.counters["decode_errors"] += 1
                self._report(e)
                continue
            self._emit(frame, "zenoh")

    def _emit(self, frame: Frame, via: str) -> None:
        ident = (frame.seq, frame.stamp_ns)
        if ident in self._recent:
            self.counters["duplicates"] += 1
            return
        self._recent.append(ident)
        self.counters[f"received_{via}"] += 1
        try:
            self._deliver(frame)
        except Exception as e:  # noqa: BLE001 -- a failing consumer must not end the thread
            self.counters["deliver_errors"] += 1
            self._report(e)

    def _report(self, exc: Exception) -> None:
        if self._on_error is None:
            log.warning("%s: %s", self.key, exc)
            return
        try:
            self._on_error(exc)
        except Exception:  # noqa: BLE001
            log.exception("%s: on_error raised", self.key)

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        self._undeclare_zenoh()
        self._wake()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=5)
        if self._thread.is_alive():
            return  # still draining (deliver blocked?): leave the pipe to the daemon thread
        with self._wake_lock:
            for fd in (self._wake_r, self._wake_w):
                try:
                    os.close(fd)
                except OSError:
                    pass
            self._wake_r = self._wake_w = -1

    def __enter__(self) -> "FrameSubscriber":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
