"""Commands against a running graph, from another terminal: nodes, topics, echo, hz; and
`rowpilot secrets`, the credentials a secure graph needs before it is launched.

Each of the first four opens a peer session that connects to the graph's hub (from
`--graph graph.yaml`, or `--hub`).
"""
from __future__ import annotations

import argparse
import collections
import sys
import threading
import time
from pathlib import Path

import msgspec
import zenoh

from rowpilot import messages
from rowpilot.bus import BusConfig, open_session
from rowpilot.credentials import TOOLS_USER
from rowpilot.errors import ConfigError
from rowpilot.frames import FRAME_ENCODING
from rowpilot.keys import LAUNCH_STATUS, full_key, node_key
from rowpilot.messages.camera import unpack_frame
from rowpilot.messages.common import Health, LaunchStatus
from rowpilot.spec import FRAME, standard_type


def _common(prog: str, doc: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=doc)
    ap.add_argument("--graph", help="read the namespace and hub from this graph.yaml")
    ap.add_argument("--namespace", help="default: the graph's, or rover/1")
    ap.add_argument("--hub", help=f"the graph's hub endpoint (default: the graph's, or {BusConfig().hub})")
    return ap


def _bus(a) -> tuple[BusConfig, str]:
    bus, namespace = BusConfig(), "rover/1"
    if a.graph:
        from rowpilot.graph import load_graph

        g = load_graph(a.graph, check_modules=False)
        bus, namespace = g.bus, g.namespace
    if a.hub:
        bus = BusConfig(**{**bus.__dict__, "hub": a.hub})
    return bus, a.namespace or namespace


def _session(a):
    try:
        bus, ns = _bus(a)
    except ConfigError as e:
        print(e, file=sys.stderr)
        raise SystemExit(1)
    # on a secure graph (bus.secure) the tools log in as the read-only `tools` user
    return open_session(bus, user=TOOLS_USER if bus.secure else None), ns


def describe(sample: zenoh.Sample) -> tuple[str, str]:
    """(type name, one-line text) of a sample, whatever it carries."""
    enc = str(sample.encoding)
    payload = sample.payload.to_bytes()
    if enc.startswith(FRAME_ENCODING):
        try:
            return "Frame", frame_text(unpack_frame(payload, str(sample.key_expr)))
        except Exception as e:  # noqa: BLE001
            return "Frame", f"<bad frame: {e}>"
    cls = messages.type_from_encoding(enc)
    if cls is not None or enc.startswith("application/json"):
        return (cls.__name__ if cls else "json"), payload.decode(errors="replace")
    return enc or "bytes", f"<{len(payload)} bytes>"


def frame_text(f) -> str:
    return f"Frame stamp_ns={f.stamp_ns} seq={f.seq} {f.encoding} {f.width}x{f.height}"


def subscribe(s: zenoh.Session, ns: str, key: str, on_text, domain: str = ""):
    """Subscribe to one key (or a wildcard), calling on_text(key, text) per message; returns the
    function that ends the subscription. A camera key
    (KEY_TYPES says Frame) is read through shared memory like a node reads it, so that watching it
    does not make its publisher put a Zenoh copy of every frame."""
    if standard_type(ns, key) == FRAME:
        from rowpilot.frames import FrameSubscriber

        return FrameSubscriber(s, key, lambda f: on_text(key, frame_text(f)),
                               on_error=lambda e: on_text(key, f"<bad frame: {e}>"), domain=domain).close
    return s.declare_subscriber(key, lambda sample: on_text(str(sample.key_expr), describe(sample)[1])).undeclare


def nodes_main(argv: list[str]) -> int:
    """`rowpilot nodes`: the running graph's nodes with their health."""
    ap = _common("rowpilot nodes", nodes_main.__doc__)
    ap.add_argument("--wait", type=float, default=2.0, help="seconds to listen before printing")
    a = ap.parse_args(argv)
    s, ns = _session(a)
    health: dict[str, Health] = {}
    status: list[LaunchStatus] = []

    def on_health(sample):
        try:
            h = msgspec.json.decode(sample.payload.to_bytes(), type=Health)
            health[h.node] = h
        except (msgspec.DecodeError, msgspec.ValidationError):
            pass

    def on_status(sample):
        try:
            status.append(msgspec.json.decode(sample.payload.to_bytes(), type=LaunchStatus))
        except (msgspec.DecodeError, msgspec.ValidationError):
            pass

    subs = [s.declare_subscriber(full_key(ns, node_key("*", "health")), on_health),
            s.declare_subscriber(full_key(ns, LAUNCH_STATUS), on_status)]
    time.sleep(a.wait)
    for sub in subs:
        sub.undeclare()
    s.close()
    if not health and not status:
        print(f"no graph answers under {ns} (is `rowpilot launch` running? --hub/--graph)", file=sys.stderr)
        return 1
    rows = []
    procs = {p.name: p for p in status[-1].nodes} if status else {}
    for name in sorted(set(procs) | set(health)):
        p, h = procs.get(name), health.get(name)
        state = p.state if p else (h.state if h else "?")
        rows.append((name, state, str(p.pid if p and p.pid else (h.pid if h else "")),
                     str(p.restarts) if p else "", f"{h.rate_hz:.1f}" if h else "",
                     f"{h.received}/{h.processed}/{h.dropped}/{h.errors}" if h else "",
                     (h.last_error or "") if h else ""))
    header = ("node", "state", "pid", "restarts", "rate_hz", "recv/proc/drop/err", "last error")
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(len(header))]
    for r in [header, *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    held = status[-1].operator if status else None
    if held is not None and held.holds:  # who stopped the rover, when and why (rowpilot stop)
        from rowpilot.operator import describe

        print(f"operator: {'STOPPED' if held.mode == 'stop' else 'PAUSED'}: "
              + "; ".join(describe(h) for h in held.holds))
    return 0


def topics_main(argv: list[str]) -> int:
    """`rowpilot topics`: keys on the bus with their rate and type."""
    ap = _common("rowpilot topics", topics_main.__doc__)
    ap.add_argument("--wait", type=float, default=3.0, help="seconds to listen")
    a = ap.parse_args(argv)
    s, ns = _session(a)
    seen: dict[str, list] = collections.defaultdict(list)
    types: dict[str, str] = {}

    def on_sample(sample):
        k = str(sample.key_expr)
        seen[k].append(time.monotonic())
        if k not in types:
            enc = str(sample.encoding)
            cls = messages.type_from_encoding(enc)
            types[k] = "Frame" if enc.startswith(FRAME_ENCODING) else (cls.__name__ if cls else enc)

    sub = s.declare_subscriber(full_key(ns, "**"), on_sample)
    time.sleep(a.wait)
    sub.undeclare()
    s.close()
    if not seen:
        print(f"nothing published under {ns}/** in {a.wait:g} s", file=sys.stderr)
        return 1
    width = max(len(k) for k in seen)
    print(f"{'key':<{width}}  {'rate_hz':>8}  type")
    for k in sorted(seen):
        t = seen[k]
        rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 0.0
        print(f"{k:<{width}}  {rate:>8.1f}  {types[k]}")
    return 0


def echo_main(argv: list[str]) -> int:
    """`rowpilot echo KEY`: print the messages on a key (relative to the namespace, wildcards allowed)."""
    ap = _common("rowpilot echo", echo_main.__doc__)
    ap.add_argument("key")
    ap.add_argument("-n", "--count", type=int, default=0, help="stop after N messages")
    ap.add_argument("--timeout", type=float, default=0, help="give up after S seconds (0: never)")
    a = ap.parse_args(argv)
    s, ns = _session(a)
    key = full_key(ns, a.key)
    got = threading.Semaphore(0)
    lock = threading.Lock()
    n = [0]

    def on_text(k, text):
        with lock:
            if a.count and n[0] >= a.count:
                return
            n[0] += 1
            print(f"{k}: {text}", flush=True)
        got.release()

    unsubscribe = subscribe(s, ns, key, on_text, _bus(a)[0].frames_domain)
    deadline = time.monotonic() + a.timeout if a.timeout else None
    try:
        while not a.count or n[0] < a.count:
            if deadline is not None and time.monotonic() > deadline:
                print(f"rowpilot echo: nothing more on {key} within {a.timeout:g} s", file=sys.stderr)
                return 1
            got.acquire(timeout=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        unsubscribe()
        s.close()
    return 0


def hz_main(argv: list[str]) -> int:
    """`rowpilot hz KEY`: the rate of a key, printed every second (mean, min/max interval, jitter)."""
    ap = _common("rowpilot hz", hz_main.__doc__)
    ap.add_argument("key")
    ap.add_argument("--window", type=int, default=100, help="intervals to average over")
    ap.add_argument("--duration", type=float, default=0, help="stop after S seconds (0: never)")
    a = ap.parse_args(argv)
    s, ns = _session(a)
    key = full_key(ns, a.key)
    times: collections.deque = collections.deque(maxlen=a.window + 1)
    lock = threading.Lock()

    def on_text(k, text):
        with lock:
            times.append(time.monotonic())

    unsubscribe = subscribe(s, ns, key, on_text, _bus(a)[0].frames_domain)
    end = time.monotonic() + a.duration if a.duration else None
    printed = False
    try:
        while end is None or time.monotonic() < end:
            time.sleep(1.0)
            with lock:
                t = list(times)
            if len(t) < 2:
                print(f"{key}: no messages yet", flush=True)
                continue
            dt = [b - c for c, b in zip(t, t[1:])]
            mean = sum(dt) / len(dt)
            jitter = (sum((d - mean) ** 2 for d in dt) / len(dt)) ** 0.5
            print(f"{key}: rate {1 / mean:.2f} Hz  min {min(dt) * 1e3:.1f} ms  max {max(dt) * 1e3:.1f} ms  "
                  f"std {jitter * 1e3:.1f} ms  window {len(dt)}", flush=True)
            printed = True
    except KeyboardInterrupt:
        pass
    finally:
        unsubscribe()
        s.close()
    return 0 if printed else 1


def secrets_main(argv: list[str]) -> int:
    """`rowpilot secrets [graph.yaml] [--profile secure]`: the credentials (and certificates) a secure graph needs."""
    from rowpilot.credentials import (LIVE_TOKEN_FILE, graph_users, make_certificates, read_users,
                                      require_cryptography, write_token, write_users)
    from rowpilot.graph import load_graph

    ap = argparse.ArgumentParser(prog="rowpilot secrets", description=secrets_main.__doc__)
    ap.add_argument("graph", nargs="?", default="graph.yaml")
    ap.add_argument("--profile", default="secure")
    ap.add_argument("--user", action="append", default=[], help="another user to add (a base station, a router)")
    ap.add_argument("--certs", metavar="DIR", help="also make a CA and certificates in DIR (needs the secure extra)")
    ap.add_argument("--cert", action="append", default=[], metavar="NAME=HOST[,HOST]",
                    help="a certificate for NAME valid for the hosts (with --certs), e.g. router=10.0.0.2,base.farm")
    a = ap.parse_args(argv)
    if a.certs:
        require_cryptography()  # before anything is written
    try:
        g = load_graph(a.graph, a.profile, check_modules=False)
    except ConfigError as e:
        print(e, file=sys.stderr)
        return 1
    if not g.bus.secure.get("users"):
        print(f"{a.graph}: profile {a.profile} has no bus.secure.users", file=sys.stderr)
        return 1
    path = Path(g.bus.secure["users"])
    existing = read_users(path) if path.exists() else {}
    users = write_users(path, graph_users(g) + a.user, existing)
    print(f"{path}: {len(users)} users ({len(users) - len(existing)} new), mode 0600")
    token = write_token(path.parent / LIVE_TOKEN_FILE)
    print(f"{path.parent / LIVE_TOKEN_FILE}: the live view's token, mode 0600 (Foxglove: ws://ROVER:8765/?token=...; "
          f"{'kept' if token[1] else 'new'})")
    if a.certs:
        names = {}
        for item in a.cert:
            n, _, hosts = item.partition("=")
            names[n] = [h for h in hosts.split(",") if h]
        made = make_certificates(a.certs, names)
        for n, p in made.items():
            print(f"{n}: {p['cert']}")
    return 0
