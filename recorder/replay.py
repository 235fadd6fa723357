"""Publish a recording back onto its Zenoh keys, paced by the recorded receive times.

JSON messages go out as the bytes that were recorded, with their recorded Zenoh encoding; frames
are rebuilt from foxglove.RawImage (stamp = publish_time, seq = MCAP sequence) into the same
FRAME_HEADER + pixels a camera driver puts on Zenoh, so a node cannot tell a replay from the field.
Derived Foxglove channels (`<key>/foxglove`) are not published.

Pacing: message i goes out at wall time t0 + (log_time_i - log_time_0) / rate; rate 0 publishes as
fast as the subscribers take it. With `clock_key`, a Clock message with the recorded time is
published before each message, so nodes that read the runtime clock follow the recording.
"""
from __future__ import annotations

import os
import select
import sys
import time
from dataclasses import dataclass, field

import zenoh

from rowpilot.errors import RecordingError
from rowpilot.frames import FRAME_ENCODING
from rowpilot.messages import encode, encoding_for
from rowpilot.messages.camera import pack_frame
from rowpilot.messages.common import Clock
from rowpilot.recorder.publishers import Publishers
from rowpilot.recorder.reader import McapReader, Msg
from rowpilot.recorder.images import frame_from_compressed, raw_image_to_frame_bytes

# keys that a sensor driver publishes: what --replace replays (the rest the live graph recomputes)
SOURCE_PATTERNS = ("camera/**", "gnss/**")  # relative: matched under any namespace


@dataclass(frozen=True)
class ReplayOptions:
    rate: float = 1.0  # 1 = recorded speed, 2 = twice as fast, 0 = as fast as possible
    loop: bool = False
    start_s: float | None = None  # seconds after the recording's first message
    end_s: float | None = None
    keys: tuple[str, ...] = ()  # key expressions to replay (absolute, or relative like camera/rgb); () = all
    remap: tuple[tuple[str, str], ...] = ()  # key prefix FROM -> TO
    sources_only: bool = False  # --replace: camera and GNSS keys only
    clock_key: str | None = None  # publish Clock(stamp_ns=log_time) here before each message
    progress: bool = True
    interactive: bool = True  # space pauses, right arrow steps (only when stdin is a terminal)
    wait_subscribers_s: float = 0.0  # first wait (up to this long) until every replayed key has a subscriber


def key_matches(patterns: tuple[str, ...], topic: str) -> bool:
    """Whether a topic matches one of the patterns, absolute (rover/1/camera/**) or relative (camera/rgb)."""
    ke = zenoh.KeyExpr(topic)
    for p in patterns:
        p = p.strip("/")
        rel = p if p.startswith("**") else "**/" + p
        if zenoh.KeyExpr(p).intersects(ke) or zenoh.KeyExpr(rel).intersects(ke):
            return True
    return False


def remap_key(remap: tuple[tuple[str, str], ...], key: str) -> str:
    for src, dst in remap:
        src, dst = src.strip("/"), dst.strip("/")
        if key == src:
            return dst
        if key.startswith(src + "/"):
            return dst + key[len(src):]
        if src and "/" + src + "/" in "/" + key + "/":  # relative: camera/rgb=camera2/rgb under any namespace
            i = ("/" + key + "/").index("/" + src + "/")
            return (key[:i] + dst + key[i + len(src):]).strip("/")
    return key


def parse_remap(items: list[str]) -> tuple[tuple[str, str], ...]:
    out = []
    for it in items:
        src, sep, dst = it.partition("=")
        if not sep or not src or not dst:
            raise ValueError(f"--remap {it!r}: expected FROM=TO (a key prefix and its replacement)")
        out.append((src, dst))
    return tuple(out)


@dataclass
class Outgoing:
    key: str
    payload: bytes
    encoding: str
    log_time: int


def outgoing(msg: Msg, remap=()) -> Outgoing | None:
    """What to publish for one recorded message, or None for a derived Foxglove channel."""
    ch = msg.channel
    meta = ch.metadata
    if "rowpilot.derived_from" in meta:
        return None
    key = remap_key(remap, meta.get("zenoh.key", ch.topic))
    kind = meta.get("rowpilot.kind")
    if kind == "frame":
        if meta.get("rowpilot.image_format", "raw") == "raw":
            payload = raw_image_to_frame_bytes(msg.data, msg.sequence, msg.publish_time, ch.topic)
        else:
            payload = pack_frame(frame_from_compressed(msg.data, msg.sequence, msg.publish_time, ch.topic,
                                                       meta.get("rowpilot.frame_encoding", "bgr8")))
        enc = meta.get("zenoh.encoding") or FRAME_ENCODING
        if enc in ("", "zenoh/bytes"):
            enc = FRAME_ENCODING
        return Outgoing(key, payload, enc, msg.log_time)
    enc = meta.get("zenoh.encoding") or ("application/json" if ch.message_encoding == "json" else "zenoh/bytes")
    return Outgoing(key, bytes(msg.data), enc, msg.log_time)


class _Keys:
    """Space / right arrow on a terminal, read without blocking (cbreak mode while replaying)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stdin.isatty()
        self._old = None

    def __enter__(self):
        if self.enabled:
            import termios
            import tty

            self._old = termios.tcgetattr(sys.stdin.fileno())
            tty.setcbreak(sys.stdin.fileno())
        return self

    def __exit__(self, *exc):
        if self._old is not None:
            import termios

            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._old)

    def read(self, timeout_s: float) -> str | None:
        """'pause', 'step' or None after waiting up to timeout_s."""
        if not self.enabled:
            if timeout_s > 0:
                time.sleep(timeout_s)
            return None
        r, _, _ = select.select([sys.stdin], [], [], max(timeout_s, 0))
        if not r:
            return None
        ch = os.read(sys.stdin.fileno(), 8)
        if ch.startswith(b" "):
            return "pause"
        if ch.startswith(b"\x1b[C"):
            return "step"
        return None


@dataclass
class ReplayStats:
    published: int = 0
    bytes: int = 0
    wall_s: float = 0.0
    recorded_s: float = 0.0
    loops: int = 0
    per_key: dict = field(default_factory=dict)

    @property
    def realtime_x(self) -> float:
        return self.recorded_s / self.wall_s if self.wall_s > 0 else float("inf")


class Replayer:
    def __init__(self, path: str, session: zenoh.Session, options: ReplayOptions = ReplayOptions()):
        self.path = path
        self.session = session
        self.opt = options
        self._pubs = Publishers(session)
        self.stats = ReplayStats()

    def _publish(self, out: Outgoing) -> None:
        self._pubs.get(out.key, out.encoding).put(out.payload)
        self.stats.published += 1
        self.stats.bytes += len(out.payload)
        self.stats.per_key[out.key] = self.stats.per_key.get(out.key, 0) + 1

    def _wait_for_subscribers(self, s, topics: set[str], timeout_s: float) -> bool:
        pubs = []
        for c in s.channels.values():
            if c.topic in topics:
                key = remap_key(self.opt.remap, c.metadata.get("zenoh.key", c.topic))
                enc = c.metadata.get("zenoh.encoding") or FRAME_ENCODING
                if c.metadata.get("rowpilot.kind") == "frame" and enc in ("", "zenoh/bytes"):
                    enc = FRAME_ENCODING
                pubs.append(self._pubs.get(key, enc))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(p.matching_status.matching for p in pubs):
                return True
            time.sleep(0.02)
        return False

    def _clock(self, log_time: int) -> None:
        if self.opt.clock_key:
            self._publish(Outgoing(self.opt.clock_key, encode(Clock(stamp_ns=log_time)), encoding_for(Clock), log_time))

    def run(self) -> ReplayStats:
        opt = self.opt
        with McapReader(self.path) as rd:
            s = rd.require_summary()
            if s.statistics is None or s.statistics.message_count == 0:
                raise RecordingError(f"{self.path}: the recording holds no messages")
            t_first, t_last = s.statistics.message_start_time, s.statistics.message_end_time
            start_ns = t_first + int(opt.start_s * 1e9) if opt.start_s is not None else None
            end_ns = t_first + int(opt.end_s * 1e9) if opt.end_s is not None else None
            topics = {c.topic for c in s.channels.values()
                      if "rowpilot.derived_from" not in c.metadata
                      and (not opt.keys or key_matches(opt.keys, c.metadata.get("zenoh.key", c.topic)))
                      and (not opt.sources_only or key_matches(SOURCE_PATTERNS, c.metadata.get("zenoh.key", c.topic)))}
            if not topics:
                raise RecordingError(f"{self.path}: no recorded key matches {list(opt.keys) or 'the sources'}")
            if opt.wait_subscribers_s > 0:
                self._wait_for_subscribers(s, topics, opt.wait_subscribers_s)
            span_start = start_ns if start_ns is not None else t_first
            span_end = min(end_ns, t_last) if end_ns is not None else t_last
            total_s = max(span_end - span_start, 0) / 1e9
            wall0 = time.monotonic()
            paused = False
            last_bar = 0.0
            with _Keys(opt.interactive) as keys:
                while True:
                    t0_wall = time.monotonic()
                    t0_log = None
                    pause_total = 0.0
                    for m in rd.messages(start_ns, end_ns, topics):
                        out = outgoing(m, opt.remap)
                        if out is None:
                            continue
                        if t0_log is None:
                            t0_log = m.log_time
                        # wait until the message is due, reacting to the keys meanwhile
                        while True:
                            if paused:
                                p0 = time.monotonic()
                                k = keys.read(0.1)
                                pause_total += time.monotonic() - p0
                                if k == "pause":
                                    paused = False
                                elif k == "step":
                                    break
                                continue
                            due = t0_wall + pause_total + ((m.log_time - t0_log) / 1e9 / opt.rate if opt.rate > 0 else 0)
                            wait = due - time.monotonic()
                            if wait <= 0:
                                if keys.enabled and keys.read(0) == "pause":
                                    paused = True
                                    continue
                                break
                            k = keys.read(min(wait, 0.05))
                            if k == "pause":
                                paused = True
                        self._clock(m.log_time)
                        self._publish(out)
                        self.stats.recorded_s = (m.log_time - span_start) / 1e9 + self.stats.loops * total_s
                        if opt.progress and time.monotonic() - last_bar > 0.1:
                            last_bar = time.monotonic()
                            self._bar((m.log_time - span_start) / 1e9, total_s, paused)
                    self.stats.loops += 1
                    if not opt.loop:
                        break
            self.stats.recorded_s = total_s * self.stats.loops
            self.stats.wall_s = time.monotonic() - wall0
            if opt.progress:
                self._bar(total_s, total_s, False)
                sys.stderr.write("\n")
        return self.stats

    def _bar(self, done_s: float, total_s: float, paused: bool) -> None:
        width = 30
        frac = min(done_s / total_s, 1.0) if total_s > 0 else 1.0
        fill = int(frac * width)
        state = " paused (space resumes, → steps)" if paused else ""
        sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {done_s:7.1f}/{total_s:.1f} s "
                         f"{self.stats.published} msgs{state}   ")
        sys.stderr.flush()

    def close(self) -> None:
        self._pubs.close()
