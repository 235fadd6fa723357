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

    def __init__(self, pb: pbk.Playback):
        self.pb = pb
        self.cond = threading.Condition()
        self.server = None
        self.requests = 0

    def on_request(self, req):
        from foxglove.websocket import PlaybackCommand

        with self.cond:
            wall = time.monotonic_ns()
            self.pb = pbk.request(self.pb, wall, play_=req.playback_command == PlaybackCommand.Play,
                                  speed=req.playback_speed, seek_ns=req.seek_time)
            self.requests += 1
            self.cond.notify_all()
            return _state(self.pb, wall, did_seek=req.seek_time is not None, request_id=req.request_id)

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
