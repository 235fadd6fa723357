"""`rowpilot replay FILE --foxglove PORT`: the recording over the Foxglove WebSocket, under Foxglove's
playback controls (play, pause, seek, speed).

The server is foxglove-sdk's, as the live view's (drivers/live); it advertises the `playbackControl`
and `time` capabilities and the recording's time range, so Foxglove shows its timeline and sends a
`playbackControlRequest` for each press of play or pause, each move of the time slider and each
speed; the answer is a `playbackState`. Every channel of the recording goes out as recorded: the
same topics, schemas and bytes, the derived Foxglove channels (`<key>/annotations`, `/scene`,
`/foxglove`, `/transform`) included, so a layout made for the file (docs/foxglove/) works on the
replay. Where the replay is: recorder/playback.py. Nothing is published on Zenoh.

With `--through graph.yaml`, `ThroughGate` paces the deterministic re-run instead (see its doc).
"""
from __future__ import annotations

import signal
import sys
import threading
import time

from rowpilot.errors import RecordingError
from rowpilot.recorder import playback as pbk
from rowpilot.recorder.reader import McapReader

TIME_EVERY_NS = 50_000_000  # a `time` message at most every 50 ms of recording (Foxglove's cursor)
STATUS = {"playing": "Playing", "paused": "Paused", "ended": "Ended"}


def _state(pb: pbk.Playback, wall_ns: int, *, did_seek: bool, request_id: str | None):
    from foxglove.websocket import PlaybackState, PlaybackStatus

    return PlaybackState(status=getattr(PlaybackStatus, STATUS[pb.status]), current_time=pbk.now_ns(pb, wall_ns),
                         playback_speed=pb.speed, did_seek=did_seek, request_id=request_id)


class Control:
    """The playback state, shared by the server's callback thread and the replay loop."""

    def __init__(self, pb: pbk.Playback, forward_only: bool = False):
        self.pb = pb
        self.cond = threading.Condition()
        self.server = None
        self.requests = 0
        self.forward_only = forward_only  # a re-run of nodes: what they have seen cannot be unseen
        self.position_ns = pb.start_ns  # with forward_only: the log time of the last message fed
        self.refused_ns: int | None = None  # a seek backward refused, to say so in Foxglove

    def on_request(self, req):
        from foxglove.websocket import PlaybackCommand

        with self.cond:
            wall = time.monotonic_ns()
            seek = req.seek_time
            if seek is not None and self.forward_only and seek < self.position_ns:
                self.refused_ns, seek = seek, None
            self.pb = pbk.request(self.pb, wall, play_=req.playback_command == PlaybackCommand.Play,
                                  speed=req.playback_speed, seek_ns=seek)
            self.requests += 1
            self.cond.notify_all()
            return _state(self.pb, wall, did_seek=seek is not None, request_id=req.request_id)

    def broadcast(self, did_seek: bool = False) -> None:
        with self.cond:
            st = _state(self.pb, time.monotonic_ns(), did_seek=did_seek, request_id=None)
        if self.server is not None:
            self.server.broadcast_playback_state(st)

    def wait_until_due(self, log_ns: int, seeks: int, stop: threading.Event) -> bool:
        """Block until the message at log_ns is due; False when a seek came in meanwhile (or stop)."""
        with self.cond:
            while not stop.is_set():
                if self.pb.seeks != seeks:
                    return False
                w = pbk.wait_s(self.pb, log_ns, time.monotonic_ns())
                if w is not None and w <= 0:
                    return True
                self.cond.wait(0.2 if w is None else min(w, 0.2))
            return False


def _listener(control: Control):
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_playback_control_request(self, playback_control_request):
            return control.on_request(playback_control_request)

    return Listener()


def start_server(control: Control, port: int, host: str, name: str):
    """foxglove-sdk's WebSocket server with playback control; raises RuntimeError when the port is taken."""
    import foxglove
    from foxglove.websocket import Capability

    server = foxglove.start_server(name=name, host=host, port=port,
                                   capabilities=[Capability.PlaybackControl, Capability.Time],
                                   playback_time_range=(control.pb.start_ns, control.pb.end_ns),
                                   server_listener=_listener(control))
    control.server = server
    return server


def channels_of(rd: McapReader, topics: set[str]) -> dict[int, object]:
    """A foxglove-sdk channel per recorded channel (channel id -> Channel): topic, encoding, schema as recorded."""
    import foxglove

    s = rd.require_summary()
    out = {}
    for c in s.channels.values():
        if c.topic not in topics:
            continue
        sch = s.schemas.get(c.schema_id) if c.schema_id else None
        schema = foxglove.Schema(name=sch.name, encoding=sch.encoding, data=bytes(sch.data)) if sch else None
        out[c.id] = foxglove.Channel(c.topic, message_encoding=c.message_encoding, schema=schema)
    return out


def serve(path: str, port: int, *, host: str = "127.0.0.1", rate: float = 1.0, start_s: float | None = None,
          end_s: float | None = None, loop: bool = False, keys: tuple[str, ...] = (), play_at_start: bool = False,
          stop: threading.Event | None = None, log=sys.stderr) -> int:
    """Serve the recording until `stop` (or Ctrl-C); returns the number of messages sent."""
    from rowpilot.recorder.replay import key_matches

    stop = stop or threading.Event()
    with McapReader(path) as rd:
        s = rd.require_summary()
        if s.statistics is None or s.statistics.message_count == 0:
            raise RecordingError(f"{path}: the recording holds no messages")
        t_first, t_last = s.statistics.message_start_time, s.statistics.message_end_time
        start_ns = t_first + int(start_s * 1e9) if start_s is not None else t_first
        end_ns = min(t_first + int(end_s * 1e9), t_last) if end_s is not None else t_last
        topics = {c.topic for c in s.channels.values()
                  if not keys or key_matches(keys, c.metadata.get("rowpilot.derived_from") or c.metadata.get("zenoh.key", c.topic))}
        if not topics:
            raise RecordingError(f"{path}: no recorded key matches {list(keys)}")
        control = Control(pbk.Playback.at_start(start_ns, end_ns, rate))
        server = start_server(control, port, host, name=f"rowpilot replay {path}")
        chans = channels_of(rd, topics)
        print(f"replay: Foxglove WebSocket on ws://{host}:{server.port} ({len(chans)} channels, "
              f"{(end_ns - start_ns) / 1e9:.1f} s); press play in Foxglove", file=log, flush=True)
        if play_at_start:
            with control.cond:
                control.pb = pbk.play(control.pb, time.monotonic_ns())
        sent = 0
        try:
            while not stop.is_set():
                with control.cond:
                    seeks, t0 = control.pb.seeks, control.pb.anchor_log_ns
                last_time = None
                for m in rd.messages(t0, end_ns + 1, topics):
                    if not control.wait_until_due(m.log_time, seeks, stop):
                        break
                    chans[m.channel.id].log(bytes(m.data), log_time=m.log_time)
                    sent += 1
                    if last_time is None or m.log_time - last_time >= TIME_EVERY_NS:
                        server.broadcast_time(m.log_time)
                        last_time = m.log_time
                else:  # the window's end: Ended, or from the start again with --loop
                    with control.cond:
                        if control.pb.seeks != seeks:
                            continue
                        wall = time.monotonic_ns()
                        control.pb = pbk.seek(control.pb, start_ns, wall) if loop else pbk.ended(control.pb, wall)
                    server.broadcast_time(end_ns)
                    control.broadcast(did_seek=loop)
                    with control.cond:
                        while not loop and not stop.is_set() and control.pb.status == "ended":
                            control.cond.wait(0.2)
        finally:
            server.stop()
    return sent


# -- --through: the deterministic re-run under Foxglove's control -------------------------------------
class Tee:
    """What the recorder would write for a (key, encoding, payload, log_time), sent over the WebSocket:
    the same plans (recorder/schemas.py: channel, schema, derived Foxglove channels); frames of a key
    not in the recording as JPEG (a raw frame would be megabytes a message on the socket)."""

    def __init__(self):
        self.plans: dict = {}
        self.channels: dict = {}
        self.cameras: dict = {}
        self.image_formats: dict = {"*": "jpeg"}
        self.errors = 0

    def advertise(self, summary, keys: set[str]) -> None:
        """The recording's channels of these keys (and their derived ones), advertised before any
        message: Foxglove lists the topics (and can subscribe) before play is pressed. A key's frames
        then go out in the recording's image format, so a channel keeps its schema."""
        for c in summary.channels.values():
            key = c.metadata.get("rowpilot.derived_from") or c.metadata.get("zenoh.key", c.topic)
            if key not in keys:
                continue
            if c.metadata.get("rowpilot.kind") == "frame":
                self.image_formats[key] = c.metadata.get("rowpilot.image_format", "raw")
            sch = summary.schemas.get(c.schema_id) if c.schema_id else None
            self._channel(c.topic, c.message_encoding, (sch.name, sch.encoding, bytes(sch.data)) if sch else None)

    def _channel(self, topic: str, encoding: str, schema):
        import foxglove

        ch = self.channels.get(topic)
        if ch is None:
            sch = foxglove.Schema(name=schema[0], encoding=schema[1], data=schema[2]) if schema else None
            ch = self.channels[topic] = foxglove.Channel(topic, message_encoding=encoding, schema=sch)
        return ch

    def put(self, key: str, encoding: str, payload, log_time: int) -> None:
        from rowpilot.recorder.schemas import frame_message_parts, json_stamp_seq, plan_for

        plan = self.plans.get(key)
        if plan is None:
            plan = self.plans[key] = plan_for(key, encoding, payload, codecs={}, image_formats=self.image_formats)
        if plan.kind == "bytes":
            return  # no schema: nothing Foxglove would draw
        decoded = None
        if plan.kind == "frame":
            _, _, parts = frame_message_parts(plan, payload)
            data = b"".join(bytes(p) for p in parts)
        else:
            _, _, decoded = json_stamp_seq(plan, payload)
            data = bytes(payload)
        self._channel(plan.topic, plan.message_encoding, plan.schema).log(data, log_time=log_time)
        if decoded is None:
            return
        if plan.type_name == "CameraInfo":
            self.cameras[plan.namespace] = self.cameras[None] = decoded
        camera = self.cameras.get(plan.namespace) or self.cameras.get(None)
        for suffix, dschema, convert in plan.derived:
            try:
                derived = convert(decoded, camera)
            except Exception:  # noqa: BLE001 -- as the recorder: a converter's failure costs its message only
                self.errors += 1
                continue
            if derived is not None:
                self._channel(plan.topic + suffix, "protobuf", dschema).log(derived, log_time=log_time)


class ThroughGate:
    """Paces `run_through` (recorder/deterministic.py) by Foxglove's playback controls.

    `before(log_time)` is called before each recorded message is fed to the nodes and returns when it
    is due: while paused it waits (the nodes wait with it: nothing is dropped, the lockstep protocol
    does not time out between steps); a seek forward is run as fast as the nodes go, sending nothing;
    a seek backward is refused (what the nodes have seen cannot be unseen) and said so in Foxglove.
    `emit()` sends what the recorder writes, the fed messages and the nodes' outputs, when not seeking.
    """

    def __init__(self, port: int, host: str = "127.0.0.1", rate: float = 1.0, log=sys.stderr):
        self.port, self.host, self.rate, self.log = port, host, rate, log
        self.control: Control | None = None
        self.server = None
        self.tee = Tee()
        self.sending = True
        self._seeks = 0
        self._target: int | None = None
        self._last_time: int | None = None

    def start(self, start_ns: int, end_ns: int, name: str, summary=None, keys: set[str] = frozenset()) -> None:
        """Listen (RuntimeError when the port is taken), advertising the recording's channels of `keys`."""
        self.control = Control(pbk.Playback.at_start(start_ns, end_ns, self.rate), forward_only=True)
        self.server = start_server(self.control, self.port, self.host, name)
        if summary is not None:
            self.tee.advertise(summary, keys)
        print(f"replay: Foxglove WebSocket on ws://{self.host}:{self.server.port} (the re-run, "
              f"{(end_ns - start_ns) / 1e9:.1f} s); press play in Foxglove", file=self.log, flush=True)

    def before(self, log_ns: int) -> None:
        from foxglove.websocket import StatusLevel

        c = self.control
        with c.cond:
            c.position_ns = log_ns
            while True:
                if c.refused_ns is not None:
                    self.server.publish_status(
                        f"replay --through: cannot seek back to {c.refused_ns} ns: the nodes have run to "
                        f"{log_ns} ns (seek forward, or start the replay again with --start)", StatusLevel.Warning)
                    c.refused_ns = None
                if c.pb.seeks != self._seeks:
                    self._seeks, self._target = c.pb.seeks, c.pb.anchor_log_ns
                if self._target is not None:
                    if log_ns < self._target:
                        self.sending = False
                        return  # fast forward: fed at once, nothing sent
                    c.pb = pbk.rebase(c.pb, log_ns, time.monotonic_ns())  # caught up: the time goes on from here
                    self._target = None
                w = pbk.wait_s(c.pb, log_ns, time.monotonic_ns())
                if w is not None and w <= 0:
                    break
                c.cond.wait(0.2 if w is None else min(w, 0.2))
        self.sending = True
        if self._last_time is None or log_ns - self._last_time >= TIME_EVERY_NS:
            self.server.broadcast_time(log_ns)
            self._last_time = log_ns

    def emit(self, key: str, encoding: str, payload, log_time: int) -> None:
        if self.sending and self.server is not None:
            self.tee.put(key, encoding, payload, log_time)

    def finish(self) -> None:
        """The re-run is over: say "ended", and keep serving (Foxglove keeps its panels) until Ctrl-C."""
        if self.server is None:
            return
        with self.control.cond:
            self.control.pb = pbk.ended(self.control.pb, time.monotonic_ns())
        self.control.broadcast()
        print("replay: the re-run has ended; Ctrl-C stops the Foxglove server", file=self.log, flush=True)
        # Ctrl-C or a kill: handlers of our own, as a SIGINT ignored by whoever started us is inherited
        stop = threading.Event()
        try:
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: stop.set())
        except ValueError:  # not the main thread: Ctrl-C as it comes
            pass
        try:
            while not stop.wait(0.2):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            self.server.stop()
