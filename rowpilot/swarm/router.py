"""`rowpilot router`: the Zenoh router that links the rovers' graphs and the base station.

It is a plain Zenoh session in router mode: no broker of ours, no state. Each rover's launcher (its
hub, itself a router) connects to it with `bus.connect: [tls/<router>:7447]`; the base station
connects as a client. The rover keeps driving when the router is gone: everything that steers is
inside the rover's own graph, and the rover's hub reconnects by itself when the router is back.

With `--users` every link logs in (Zenoh usrpwd) and the router's access control is generated for
the rovers it is told about (`--rovers 1,2,3`): rover k logs in as `rover-k` and may put, and
declare liveliness tokens, only under `rover/k/**`, never `rover/k/steer/cmd`; the base station users
(`--base base`) may subscribe to `rover/**` except any `steer/cmd`, and publish nothing. Nothing of
one rover's keys can reach another rover: no rover may subscribe through the router at all.
`--tls-cert/--tls-key` (and `--tls-ca` to require client certificates) secure `tls/` endpoints.
The base station users are the swarm's operators (issue 19): they, and only they, may put
`rover/<k>/operator/cmd` (stop, pause, resume) and ask `rover/<k>/operator/state`; rover k hears
and answers them on its own namespace only.

    rowpilot router --listen tls/0.0.0.0:7447 --users secrets/users.txt --rovers 1,2,3 \
        --tls-ca secrets/ca.pem --tls-cert secrets/router.pem --tls-key secrets/router.key
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

import zenoh

from rowpilot import credentials
from rowpilot.errors import ConfigError
from rowpilot.refusals import RefusalCounter

PORT = 7447


def router_acl(rovers: list[str], base_users: list[str]) -> dict:
    """Access control of the swarm router: each rover its own namespace, read-only base stations."""
    rules, subjects, policies = [], [], []
    for r in rovers:
        ns = f"rover/{r}"
        rid = f"rover-{r}"
        rules += [
            {"id": f"{rid}-put", "messages": ["put", "delete", "liveliness_token"], "flows": ["ingress"],
             "permission": "allow", "key_exprs": [f"{ns}/**"]},
            {"id": f"{rid}-no-steer", "messages": ["put", "delete"], "flows": ["ingress", "egress"],
             "permission": "deny", "key_exprs": [f"{ns}/steer/cmd"]},
            # the rover's hub learns what the base station asks for (so that it sends it at all)
            {"id": f"{rid}-learn", "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
             "flows": ["egress"], "permission": "allow", "key_exprs": [f"{ns}/**", "rover/*/alive"]},
            # the operators' commands to it, and its launcher's answer on what is in force
            {"id": f"{rid}-hear", "messages": ["declare_subscriber", "declare_queryable", "reply"], "flows": ["ingress"],
             "permission": "allow", "key_exprs": [f"{ns}/operator/cmd", f"{ns}/operator/state"]},
            {"id": f"{rid}-told", "messages": ["put", "query"], "flows": ["egress"],
             "permission": "allow", "key_exprs": [f"{ns}/operator/cmd", f"{ns}/operator/state"]},
        ]
        subjects.append({"id": rid, "usernames": [rid]})
        policies.append({"rules": [f"{rid}-put", f"{rid}-no-steer", f"{rid}-learn", f"{rid}-hear", f"{rid}-told"],
                         "subjects": [rid]})
    if base_users:
        rules += [
            {"id": "base-read", "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
             "flows": ["ingress"], "permission": "allow", "key_exprs": ["rover/**"]},
            {"id": "base-recv", "messages": ["put", "delete", "liveliness_token"], "flows": ["egress"],
             "permission": "allow", "key_exprs": ["rover/**"]},
            {"id": "base-no-steer", "messages": ["put", "delete", "declare_subscriber"], "flows": ["ingress", "egress"],
             "permission": "deny", "key_exprs": ["rover/*/steer/cmd"]},
            # the operators: stop, pause, resume any rover, and ask what holds it
            {"id": "base-operate", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
             "key_exprs": ["rover/*/operator/cmd"]},
            {"id": "base-ask", "messages": ["query"], "flows": ["ingress"], "permission": "allow",
             "key_exprs": ["rover/*/operator/state"]},
            {"id": "base-answer", "messages": ["reply", "declare_queryable"], "flows": ["egress"], "permission": "allow",
             "key_exprs": ["rover/*/operator/state"]},
        ]
        subjects.append({"id": "base", "usernames": list(base_users)})
        policies.append({"rules": ["base-read", "base-recv", "base-no-steer", "base-operate", "base-ask", "base-answer"],
                         "subjects": ["base"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_config(listen: list[str], users_file: str | None = None, user: str = "router", rovers: list[str] = (),
                  base_users: list[str] = ("base",), tls: dict | None = None, connect: list[str] = ()) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", '"router"')
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("connect/exit_on_failure", "false")
    c.insert_json5("listen/exit_on_failure", "true")
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("transport/shared_memory/enabled", "false")
    entries = {}
    if users_file:
        entries.update(credentials.login_entries(users_file, user, checks_others=True, field="--user"))
        entries["access_control"] = router_acl(list(rovers), list(base_users))
    entries.update(credentials.tls_entries(tls, listen=True) if tls else {})
    for path, value in entries.items():
        c.insert_json5(path, json.dumps(value))
    return c


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot router", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--listen", action="append", default=[], help=f"endpoint (default tcp/127.0.0.1:{PORT}); repeatable")
    ap.add_argument("--connect", action="append", default=[], help="another router to link with")
    ap.add_argument("--users", help="credentials dictionary (user:password lines); turns on login and access control")
    ap.add_argument("--user", default="router", help="this router's own user in --users")
    ap.add_argument("--rovers", default="", help="rover ids allowed in, e.g. 1,2,3 (each logs in as rover-<id>)")
    ap.add_argument("--base", default="base", help="base-station users, comma separated")
    ap.add_argument("--tls-ca", help="CA that signs the others' certificates (with --tls-mtls: required of clients)")
    ap.add_argument("--tls-cert", help="this router's certificate (PEM) for tls/ endpoints")
    ap.add_argument("--tls-key", help="its private key (PEM)")
    ap.add_argument("--tls-mtls", action="store_true", help="require a client certificate signed by --tls-ca")
    ap.add_argument("--status-s", type=float, default=5.0, help="print the rovers seen every S seconds (0: never)")
    a = ap.parse_args(argv)
    listen = a.listen or [f"tcp/127.0.0.1:{PORT}"]
    tls = {k: v for k, v in (("ca", a.tls_ca), ("cert", a.tls_cert), ("key", a.tls_key)) if v}
    if a.tls_mtls:
        tls["mtls"] = True
    refusals = None
    if a.users:
        refusals = RefusalCounter()
        refusals.start()
    rovers = [r.strip() for r in a.rovers.split(",") if r.strip()]
    try:
        conf = router_config(listen, a.users, a.user, rovers, [b for b in a.base.split(",") if b], tls or None, a.connect)
        session = zenoh.open(conf)
    except (zenoh.ZError, ConfigError) as e:
        print(f"rowpilot router: {e}", file=sys.stderr)
        return 1
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"router {session.info.zid()}: listening on {', '.join(listen)}"
          + (f", login and access control for rovers {', '.join(rovers) or 'none'}" if a.users else ", open (no --users)"),
          flush=True)
    seen: set[str] = set()

    def on_token(sample):
        rover = str(sample.key_expr).rsplit("/", 1)[0]
        if sample.kind == zenoh.SampleKind.PUT:
            seen.add(rover)
            print(f"router: {rover} joined", flush=True)
        else:
            seen.discard(rover)
            print(f"router: {rover} left", flush=True)

    sub = session.liveliness().declare_subscriber("rover/*/alive", on_token, history=True)
    last = time.monotonic()
    while not stop.wait(0.2):
        if a.status_s and time.monotonic() - last >= a.status_s:
            last = time.monotonic()
            extra = ""
            if refusals is not None:
                counts, why = refusals.snapshot()
                extra = f"; refused: {sum(counts.values())}" + (f" (last: {why})" if why else "")
            print(f"router: {len(seen)} rovers: {', '.join(sorted(seen)) or 'none'}{extra}", flush=True)
    sub.undeclare()
    session.close()
    return 0
