"""`rowpilot base`: the base station. It finds rovers as they appear and shows what each is doing.

Discovery is by liveliness: every rover's launcher declares the token `rover/<id>/alive`, so the base
sees a rover join the moment its graph runs and leave when it stops or drops off the network (the
token goes with the session). For each rover it subscribes to `rover/<id>/state` (the fuser's State:
position, speed, guidance line, cross-track error, fix quality) and keeps its track.

The operator's commands go out from here too, to every rover or one (rowpilot.operator): type
`stop [ROVER|all] [REASON]`, `pause ...` or `resume ...` on its standard input (ROVER as `rover/2`
or `2`; without one, every rover). Each is confirmed by the rover's launcher and reported; each
rover's line shows who stopped it, when and why (its `launch/status`).

Every `--every` seconds it prints one line per rover and redraws `--picture` (a PNG written by
rename, so a viewer never reads half a file): the tracks over the field in a local ENU frame, each
rover in its own colour, with its id, fix quality and cross-track error. Foxglove's Map and 3D
panels get the same through the live view (rowpilot.drivers.live).

    rowpilot base --connect tls/10.0.0.2:7447 --users secrets/base-users.txt --tls-ca secrets/ca.pem
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np
import zenoh

from rowpilot import operator as op
from rowpilot import credentials
from rowpilot.errors import ConfigError
from rowpilot.messages.common import LaunchStatus
from rowpilot.messages.operator import OperatorState
from rowpilot.messages.state import State

TRACK_MAX = 20000
COLOURS = [(66, 135, 245), (40, 180, 60), (230, 90, 40), (200, 60, 200), (30, 190, 200), (120, 120, 120)]  # BGR


@dataclass
class Rover:
    name: str  # "rover/1"
    alive: bool = True
    joined_at: float = 0.0
    left_at: float | None = None
    joins: int = 0
    state: State | None = None
    states: int = 0
    last_state_at: float | None = None
    track: list[tuple[float, float]] = field(default_factory=list)  # (lat, lon)
    operator: OperatorState | None = None  # the launcher's latch, from its launch/status


class BaseStation:
    """Rovers by liveliness, their state, their tracks. Thread-safe; callbacks only record."""

    def __init__(self, session: zenoh.Session, pattern: str = "rover/*", on_state=None):
        self.session = session
        self.on_state = on_state  # called (rover name, State) from Zenoh's thread, e.g. the Foxglove view
        self.rovers: dict[str, Rover] = {}
        self._lock = threading.Lock()
        self._subs: dict[str, object] = {}
        self._token_sub = session.liveliness().declare_subscriber(f"{pattern}/alive", self._on_token, history=True)

    def _on_token(self, sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[0]
        now = time.monotonic()
        with self._lock:
            r = self.rovers.get(name)
            if sample.kind == zenoh.SampleKind.PUT:
                if r is None:
                    r = self.rovers[name] = Rover(name, joined_at=now)
                r.alive, r.left_at = True, None
                r.joins += 1
                new = name not in self._subs
            else:
                if r is not None:
                    r.alive, r.left_at = False, now
                new = False
        if new:  # subscribe per rover: the key is the rover's own, which its access control lets out
            self._subs[name] = self.session.declare_subscriber(f"{name}/state", lambda s, n=name: self._on_state(n, s))
            self._subs[name + "/launch"] = self.session.declare_subscriber(
                f"{name}/launch/status", lambda s, n=name: self._on_status(n, s))

    def _on_status(self, name: str, sample) -> None:
        try:
            st = msgspec.json.decode(sample.payload.to_bytes(), type=LaunchStatus)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return
        with self._lock:
            r = self.rovers.get(name)
            if r is not None:
                r.operator = st.operator

    def command(self, command: str, rover: str | None = None, operator: str | None = None, reason: str = "",
                timeout_s: float = 3.0) -> list[op.Sent]:
        """An operator's command to one rover (`rover/2`) or, with None, every rover alive; each
        confirmed by its launcher (rowpilot.operator.send), sent to all at once."""
        with self._lock:
            alive = sorted(n for n, r in self.rovers.items() if r.alive)
        targets = alive if rover is None else [rover]
        who = operator or op.operator_name()
        out: list[op.Sent] = []
        threads = [threading.Thread(target=lambda ns=ns: out.append(
            op.send(self.session, ns, command, who, reason, "base", timeout_s))) for ns in targets]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for sent in out:
            if sent.state is not None:
                with self._lock:
                    if sent.namespace in self.rovers:
                        self.rovers[sent.namespace].operator = sent.state
        return sorted(out, key=lambda s: s.namespace)

    def _on_state(self, name: str, sample) -> None:
        try:
            st = msgspec.json.decode(sample.payload.to_bytes(), type=State)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return
        with self._lock:
            r = self.rovers.setdefault(name, Rover(name, joined_at=time.monotonic()))
            r.state, r.states, r.last_state_at = st, r.states + 1, time.monotonic()
            if st.valid and (not r.track or r.track[-1] != (st.lat_deg, st.lon_deg)):
                r.track.append((st.lat_deg, st.lon_deg))
                if len(r.track) > TRACK_MAX:
                    del r.track[: TRACK_MAX // 10]
        if self.on_state is not None:
            self.on_state(name, st)

    def snapshot(self) -> dict[str, Rover]:
        with self._lock:
            return {k: Rover(**{**vars(v), "track": list(v.track)}) for k, v in self.rovers.items()}

    def lines(self) -> list[str]:
        now = time.monotonic()
        out = []
        for name, r in sorted(self.snapshot().items()):
            if not r.alive:
                out.append(f"{name}: gone ({now - (r.left_at or now):.0f} s ago)")
                continue
            st = r.state
            held = ""
            if r.operator is not None and r.operator.holds:
                held = (f" {'STOPPED' if r.operator.mode == 'stop' else 'PAUSED'}: "
                        f"{op.describe(r.operator.holds[-1])}")
            if st is None:
                out.append(f"{name}: joined, no state yet{held}")
                continue
            xte = f"{st.xte_m * 100:+.1f} cm" if st.xte_m is not None else "-"
            age = now - (r.last_state_at or now)
            out.append(f"{name}: {'valid' if st.valid else 'invalid'} fix={st.gnss_quality} speed={st.speed_mps:.2f} m/s "
                       f"xte={xte} line={st.line_index} track={len(r.track)} pts age={age:.1f} s{held}")
        return out or ["no rovers yet"]

    def close(self) -> None:
        for s in self._subs.values():
            s.undeclare()
        self._token_sub.undeclare()


def draw(rovers: dict[str, Rover], path: str | Path, size_px: int = 800) -> np.ndarray:
    """The rovers' tracks in a local ENU frame around their mean position; writes a PNG by rename."""
    import cv2

    img = np.full((size_px, size_px, 3), 245, np.uint8)
    pts = [p for r in rovers.values() for p in r.track]
    if pts:
        lat0 = float(np.mean([p[0] for p in pts]))
        lon0 = float(np.mean([p[1] for p in pts]))
        k_lat = 111_320.0
        k_lon = 111_320.0 * math.cos(math.radians(lat0))
        enu = {n: np.array([[(lon - lon0) * k_lon, (lat - lat0) * k_lat] for lat, lon in r.track]).reshape(-1, 2)
               for n, r in rovers.items()}
        allp = np.concatenate([v for v in enu.values() if len(v)])
        span = max(5.0, float(np.max(np.ptp(allp, axis=0))) * 1.15)
        scale = (size_px - 80) / span
        c = (allp.min(axis=0) + allp.max(axis=0)) / 2

        def px(e, n):
            return int(size_px / 2 + (e - c[0]) * scale), int(size_px / 2 - (n - c[1]) * scale)

        # a 1 m grid
        step = 1.0 if span < 40 else 10.0
        for g in np.arange(math.floor((c[0] - span / 2) / step) * step, c[0] + span / 2, step):
            x, _ = px(g, 0)
            cv2.line(img, (x, 0), (x, size_px), (225, 225, 225), 1)
        for g in np.arange(math.floor((c[1] - span / 2) / step) * step, c[1] + span / 2, step):
            _, y = px(0, g)
            cv2.line(img, (0, y), (size_px, y), (225, 225, 225), 1)
        for i, (name, r) in enumerate(sorted(rovers.items())):
            col = COLOURS[i % len(COLOURS)]
            e = enu[name]
            if len(e) >= 2:
                cv2.polylines(img, [np.array([px(*p) for p in e], np.int32)], False, col, 2, cv2.LINE_AA)
            if len(e):
                x, y = px(*e[-1])
                cv2.circle(img, (x, y), 6, col if r.alive else (160, 160, 160), -1, cv2.LINE_AA)
                st = r.state
                label = name + ("" if r.alive else " (gone)")
                if st is not None and st.xte_m is not None:
                    label += f"  {st.gnss_quality}  xte {st.xte_m * 100:+.1f} cm"
                (tw, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
                tx = x + 10 if x + 10 + tw < size_px - 5 else x - 10 - tw  # keep the label in the picture
                cv2.putText(img, label, (tx, y - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, col, 1, cv2.LINE_AA)
        cv2.putText(img, f"grid {step:g} m", (10, size_px - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (90, 90, 90), 1)
    cv2.putText(img, f"rowpilot base: {sum(r.alive for r in rovers.values())} rovers", (10, 22),
                cv2.FONT_HERSHEY_SIMPLEX, 0.6, (30, 30, 30), 1, cv2.LINE_AA)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    cv2.imwrite(str(tmp), img)
    os.replace(tmp, path)
    return img


def client_config(connect: list[str], users_file: str | None = None, user: str = "base",
                  tls: dict | None = None, timeout_ms: int = -1) -> zenoh.Config:
    """A client session to a router (the base station, the swarm eval's observers)."""
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("connect/timeout_ms", str(timeout_ms))
    c.insert_json5("connect/exit_on_failure", "false")
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/shared_memory/enabled", "false")
    entries = credentials.login_entries(users_file, user, checks_others=False, field="--user") if users_file else {}
    entries.update(credentials.tls_entries(tls, listen=False) if tls else {})
    for path, value in entries.items():
        c.insert_json5(path, json.dumps(value))
    return c


def foxglove_view(port: int, host: str = "127.0.0.1", token: str | None = None,
                  tls: tuple[str, str] | None = None):
    """A Foxglove WebSocket server with a LocationFix and a State channel per rover; returns on_state.

    With `token`, behind the live view's login (rowpilot.drivers.live.gate: `?token=` or a bearer
    header, else 401), over TLS with `tls` = (cert, key); without, open to whoever reaches it."""
    import foxglove
    from foxglove.channels import LocationFixChannel
    from foxglove.messages import LocationFix, Timestamp

    from rowpilot import messages

    if token is None:
        foxglove.start_server(name="rowpilot base", host=host, port=port)
    else:
        from rowpilot.drivers.live.gate import Gate

        inner = foxglove.start_server(name="rowpilot base", host="127.0.0.1", port=0)
        foxglove_view.gate = Gate(host, port, inner.port, token, *(tls or (None, None)))
    channels: dict[str, tuple] = {}
    lock = threading.Lock()
    schema = messages.json_schema(State)

    def on_state(name: str, st: State) -> None:
        with lock:
            if name not in channels:
                channels[name] = (LocationFixChannel(f"/{name}/fix"),
                                  foxglove.Channel(f"/{name}/state", schema=schema, message_encoding="json"))
            fix_ch, state_ch = channels[name]
        ts = Timestamp(sec=st.stamp_ns // 1_000_000_000, nsec=st.stamp_ns % 1_000_000_000)
        if st.valid:
            fix_ch.log(LocationFix(timestamp=ts, frame_id=name, latitude=st.lat_deg, longitude=st.lon_deg,
                                   altitude=st.datum_alt_m), log_time=st.stamp_ns)
        state_ch.log(msgspec.json.encode(st), log_time=st.stamp_ns)

    return on_state


def parse_command(line: str) -> tuple[str, str | None, str] | None:
    """`stop rover/2 fence down` -> ("stop", "rover/2", "fence down"); `stop 2 ...` the same;
    `pause all` or `pause` -> every rover (None). None for a line that is no command."""
    words = line.split()
    if not words or words[0] not in ("stop", "pause", "resume"):
        return None
    rover, rest = None, words[1:]
    if rest and (rest[0] == "all" or rest[0].isdigit() or rest[0].startswith("rover/")):
        rover = None if rest[0] == "all" else (f"rover/{rest[0]}" if rest[0].isdigit() else rest[0])
        rest = rest[1:]
    return words[0], rover, " ".join(rest)


def read_commands(base: BaseStation, stream, operator: str | None, stop: threading.Event) -> None:
    """The operator's commands typed on `stream`, one a line; each rover's answer printed."""
    for line in stream:
        parsed = parse_command(line)
        if parsed is None:
            if line.strip():
                print("commands: stop | pause | resume [ROVER|all] [REASON]", flush=True)
            continue
        command, rover, reason = parsed
        sent = base.command(command, rover, operator, reason)
        if not sent:
            print(f"{command}: no rover is up", flush=True)
        for s in sent:
            print(op.report(s), flush=True)
        if stop.is_set():
            break


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot base", description=__doc__.split("\n\n")[0])
    ap.add_argument("--connect", action="append", default=[], help="the router (default tcp/127.0.0.1:7447)")
    ap.add_argument("--users", help="credentials file with this station's user")
    ap.add_argument("--user", default="base")
    ap.add_argument("--tls-ca", help="CA of the router's certificate (tls/ endpoints)")
    ap.add_argument("--tls-cert", help="this station's certificate (routers that require mTLS)")
    ap.add_argument("--tls-key")
    ap.add_argument("--picture", default="out/base.png", help="PNG of the tracks, refreshed (empty: none)")
    ap.add_argument("--every", type=float, default=1.0, help="seconds between status lines and pictures")
    ap.add_argument("--duration", type=float, help="stop after S seconds")
    ap.add_argument("--operator", help="who you are, shown with your stop | pause | resume (default: user@host)")
    ap.add_argument("--foxglove", type=int, metavar="PORT",
                    help="also serve every rover to Foxglove (Map: /rover/<id>/fix, Plot: /rover/<id>/state), "
                         "behind a login: ws://HOST:PORT/?token=TOKEN")
    ap.add_argument("--foxglove-host", default="127.0.0.1", help="where the Foxglove server listens")
    ap.add_argument("--foxglove-token", default="secrets/live-token.txt", metavar="FILE",
                    help="the token a Foxglove client must give (`rowpilot secrets` makes it)")
    ap.add_argument("--foxglove-cert", help="PEM certificate: the Foxglove server speaks wss:// only")
    ap.add_argument("--foxglove-key", help="its private key")
    ap.add_argument("--insecure", action="store_true", help="serve Foxglove with no login at all (a warning says so)")
    a = ap.parse_args(argv)
    tls = {k: v for k, v in (("ca", a.tls_ca), ("cert", a.tls_cert), ("key", a.tls_key)) if v}
    token = None
    if a.foxglove and not a.insecure:  # before anything connects: a missing token is the user's to fix now
        try:
            token = Path(a.foxglove_token).read_text().strip()
        except OSError as e:
            print(f"rowpilot base: {a.foxglove_token}: --foxglove-token: cannot read it: {e.strerror} (make it "
                  f"with `rowpilot secrets graph.yaml`, or serve with no login with --insecure)", file=sys.stderr)
            return 2
    try:
        session = zenoh.open(client_config(a.connect or ["tcp/127.0.0.1:7447"], a.users, a.user, tls or None))
    except (zenoh.ZError, ConfigError) as e:
        print(f"rowpilot base: {e}", file=sys.stderr)
        return 1
    on_state = None
    if a.foxglove:
        fox_tls = (a.foxglove_cert, a.foxglove_key) if a.foxglove_cert and a.foxglove_key and not a.insecure else None
        scheme = "wss" if fox_tls else "ws"
        if a.insecure:
            print(f"rowpilot base: warning: --insecure: the Foxglove WebSocket on {scheme}://{a.foxglove_host}:"
                  f"{a.foxglove} has NO login; anyone who reaches it sees every rover", file=sys.stderr, flush=True)
        on_state = foxglove_view(a.foxglove, a.foxglove_host, token, fox_tls)
        print(f"rowpilot base: Foxglove WebSocket on {scheme}://{a.foxglove_host}:{a.foxglove}"
              + ("" if a.insecure else f" (login: ?token= from {a.foxglove_token})"), flush=True)
    base = BaseStation(session, on_state=on_state)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    end = None if a.duration is None else time.monotonic() + a.duration
    threading.Thread(target=read_commands, args=(base, sys.stdin, a.operator, stop), daemon=True).start()
    while not stop.wait(a.every):
        print(f"--- {time.strftime('%H:%M:%S')}", flush=True)
        for line in base.lines():
            print(line, flush=True)
        if a.picture:
            draw(base.snapshot(), a.picture)
        if end is not None and time.monotonic() >= end:
            break
    base.close()
    session.close()
    return 0
