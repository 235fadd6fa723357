"""Nobody else can steer: credentials, TLS and access control for a graph's Zenoh links.

A graph turns this on with `bus.secure` (the `secure` profile of graph.yaml):

    bus:
      secure:
        users: secrets/users.txt      # `user:password` lines: the Zenoh usrpwd dictionary (mode 0600)
        tls: {ca: secrets/ca.pem, cert: secrets/rover.pem, key: secrets/rover.key}   # tls/ links
        viewers: [tools, base]        # users that may read (never steer/cmd) but publish nothing
        operators: [operator]         # users that may also put operator/cmd (stop, pause, resume)
        uplink_operators: true        # ... and the swarm router's base stations, over the TLS uplink

What changes (rowpilot.bus.zenoh_config calls `session_entries`):
- The launcher's hub session becomes a Zenoh *router*; every node is a *client* of it and listens on
  nothing. So the hub (tcp/127.0.0.1:7447 by default) is the only open port of a rover, and every
  message between two nodes passes the hub's access control.
- Every link needs a user and password (Zenoh usrpwd): the hub checks each client against the
  dictionary `users`; a client with no or wrong credentials gets no session. Each node logs in as its
  own name, the launcher as `launch`, command-line tools as `tools`.
- The hub's access control is generated from the graph (`acl_for_graph`), default deny: a node may
  put exactly its outputs (and its own `node/<name>/...` health and log), subscribe exactly its
  inputs (and the driven `clock`); only the node whose outputs name `steer/cmd` (the pilot) may put
  it, only the nodes whose inputs name it may receive it. Viewers may subscribe to anything under the
  namespace except `steer/cmd`. Only the operators (`bus.secure.operators`, default `operator`, the
  user `rowpilot stop | pause | resume` log in as) may put `operator/cmd`; they read what a viewer
  reads. Every node may receive `operator/cmd` and ask the launcher's `operator/state`, so that
  whichever node obeys an operator can. A link to another machine must be TLS (`tls/` endpoints in
  `bus.connect`, certificates from `tls`): it may read the namespace (not `steer/cmd`) and put
  nothing; a plain tcp link to another machine matches no subject and gets nothing.
- Refusals are counted: the launcher reads Zenoh's own log of its access-control decisions and
  handshakes (`RefusalCounter`) and publishes them as the health of node `bus`
  (`node/bus/health`, counters `refused_sessions`, `denied_put`, `denied_subscribe`, ...;
  `denied_operator` for puts on `operator/cmd` by someone not an operator), which
  `rowpilot nodes` shows with the others.

`make_certificates` makes a CA and leaf certificates with the `cryptography` package (the tests and
`rowpilot router --init` use it); `write_users` makes a dictionary with random passwords.
"""
from __future__ import annotations

import collections
import datetime
import ipaddress
import os
import re
import secrets
import threading
from pathlib import Path
from typing import Any, Iterable

from rowpilot.errors import ConfigError, MissingExtraError

LAUNCH_USER = "launch"
TOOLS_USER = "tools"
OPERATOR_USER = "operator"  # `rowpilot stop | pause | resume` log in as this user (issue 19)
DEFAULT_VIEWERS = ("tools", "base")
DEFAULT_OPERATORS = (OPERATOR_USER,)
PROTECTED = ("steer/cmd",)  # keys a viewer or an uplink never sees, relative to the namespace
OPERATOR_CMD = "operator/cmd"  # only the operators may put it (rowpilot.operator)
OPERATOR_STATE = "operator/state"  # the launcher's latch, a queryable every node and operator may ask

# Zenoh's log: what the launcher needs to see of it to count refusals (see RefusalCounter).
LOG_FILTER = ("warn,zenoh::net::routing::interceptor::access_control=trace,"
              "zenoh_transport::unicast::establishment=debug")


# ---------------------------------------------------------------------------------------------
# credentials
# ---------------------------------------------------------------------------------------------


def read_users(path: str | os.PathLike) -> dict[str, str]:
    """`user:password` lines -> {user: password}. ConfigError when unreadable or malformed."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise ConfigError(str(path), None, "bus.secure.users",
                          f"cannot read the credentials file: {e.strerror} (make one with "
                          f"`rowpilot secrets graph.yaml --profile secure`)") from None
    users = {}
    for i, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, pw = line.partition(":")
        if not sep or not user or not pw:
            raise ConfigError(str(path), i, "bus.secure.users", "expected user:password")
        users[user] = pw
    return users


def write_users(path: str | os.PathLike, users: Iterable[str], existing: dict[str, str] | None = None) -> dict[str, str]:
    """Write a dictionary with a random 24-byte password per user (kept where `existing` has one), mode 0600."""
    out = dict(existing or {})
    for u in users:
        out.setdefault(u, secrets.token_urlsafe(24))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write("".join(f"{u}:{p}\n" for u, p in out.items()))
    return out


LIVE_TOKEN_FILE = "live-token.txt"  # beside the users file: the live view's login (drivers/live/gate.py)


def write_token(path: str | os.PathLike) -> tuple[str, bool]:
    """A random 32-byte URL-safe token in `path` (mode 0600), kept if the file is there; (token, kept)."""
    path = Path(path)
    if path.exists():
        return path.read_text().strip(), True
    token = secrets.token_urlsafe(32)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return token, False


def graph_users(graph, viewers: Iterable[str] | None = None) -> list[str]:
    """Every user a graph's processes log in as: the launcher, each node, the viewers."""
    v = list(viewers if viewers is not None else graph.bus.secure.get("viewers", DEFAULT_VIEWERS))
    ops = [u for u in graph.bus.secure.get("operators", DEFAULT_OPERATORS) if u not in v]
    up = [graph.bus.secure["uplink_user"]] if graph.bus.secure.get("uplink_user") else []
    return [LAUNCH_USER, *up, *[d.name for d in graph.nodes], *[u for u in [*v, *ops] if u != LAUNCH_USER]]


# ---------------------------------------------------------------------------------------------
# the Zenoh configuration of one process
# ---------------------------------------------------------------------------------------------


def session_entries(bus, user: str | None, hub: bool) -> dict[str, Any]:
    """Zenoh config entries ("path": value) that secure one process of a graph.

    hub: the launcher (router, checks the dictionary, listens on bus.hub); else a client of the hub."""
    sec = bus.secure
    users_file = sec.get("users")
    if not users_file:
        raise ConfigError("graph", None, "bus.secure.users", "a secure bus needs a credentials file (user:password lines)")
    # the hub logs in to a swarm router as the rover (`uplink_user`, e.g. rover-1), else as `launch`
    user = user or ((sec.get("uplink_user") or LAUNCH_USER) if hub else sec.get("user") or TOOLS_USER)
    out: dict[str, Any] = login_entries(users_file, user, checks_others=hub, field="bus.secure.users")
    if hub:
        out["mode"] = "router"
        out["listen/endpoints"] = [bus.hub]
        out["connect/endpoints"] = list(bus.connect)
        # a rover's graph is one router: it must not try to route through others as a peer would
        out["scouting/gossip/enabled"] = False
    else:
        out["mode"] = "client"
        out["listen/endpoints"] = []
        out["connect/endpoints"] = [bus.hub]
        out["scouting/gossip/enabled"] = False
    tls = sec.get("tls") or {}
    if tls:
        out.update(tls_entries(tls, listen=hub))
    return out


def login_entries(users_file, user: str, checks_others: bool, field: str) -> dict[str, Any]:
    """The Zenoh usrpwd entry for logging in as `user` with its password from users_file; a router
    that checks who connects to it (checks_others) also gets the dictionary. field names the setting
    in an error (a missing user)."""
    users = read_users(users_file)
    if user not in users:
        raise ConfigError(str(users_file), None, field, f"no password for user {user!r}")
    auth = {"user": user, "password": users[user]}
    if checks_others:
        auth["dictionary_file"] = str(users_file)
    return {"transport/auth/usrpwd": auth}


def tls_entries(tls: dict, listen: bool) -> dict[str, Any]:
    """Zenoh TLS entries from {ca, cert, key, mtls}: the CA verifies the other end; cert/key are ours."""
    out: dict[str, Any] = {}
    if tls.get("ca"):
        out["transport/link/tls/root_ca_certificate"] = str(tls["ca"])
    if tls.get("cert") and tls.get("key"):
        out["transport/link/tls/listen_certificate"] = str(tls["cert"])
        out["transport/link/tls/listen_private_key"] = str(tls["key"])
        out["transport/link/tls/connect_certificate"] = str(tls["cert"])
        out["transport/link/tls/connect_private_key"] = str(tls["key"])
    if tls.get("mtls"):
        out["transport/link/tls/enable_mtls"] = True
    out["transport/link/tls/verify_name_on_connect"] = bool(tls.get("verify_name", True))
    return out


# ---------------------------------------------------------------------------------------------
# access control, generated from the graph
# ---------------------------------------------------------------------------------------------


def _rule(rid: str, messages: list[str], flow: str, keys: Iterable[str], permission: str = "allow") -> dict:
    return {"id": rid, "messages": messages, "flows": [flow], "permission": permission,
            "key_exprs": sorted(set(keys))}


def node_keys(graph, decl) -> tuple[set[str], set[str]]:
    """(keys the node may put, keys it may subscribe to), full keys, from its outputs and inputs."""
    from rowpilot.keys import full_key

    ns = graph.namespace
    puts = set(decl.outputs.values()) | {full_key(ns, f"node/{decl.name}/**")}
    subs = {i.key for i in decl.inputs.values()}
    if graph.clock == "driven":
        subs.add(full_key(ns, "clock"))
    return puts, subs


def acl_for_graph(graph, viewers: Iterable[str] | None = None) -> dict:
    """The hub's access_control section: default deny, per-node allow rules from inputs/outputs."""
    from rowpilot.keys import full_key

    ns = graph.namespace
    v = [u for u in (viewers if viewers is not None else graph.bus.secure.get("viewers", DEFAULT_VIEWERS))]
    protected = [full_key(ns, k) for k in PROTECTED]
    everything = [full_key(ns, "**")]
    # a publisher learns who subscribes (a client sends only what someone asked for): metadata only
    rules = [_rule("learn-subs", ["declare_subscriber"], "egress", everything)]
    subjects, policies = [], []
    # operator commands: every node may hear them and ask the launcher what is in force
    op_cmd, op_state = full_key(ns, OPERATOR_CMD), full_key(ns, OPERATOR_STATE)
    rules.append(_rule("op-hear", ["declare_subscriber"], "ingress", [op_cmd]))
    rules.append(_rule("op-recv", ["put"], "egress", [op_cmd]))
    rules.append(_rule("op-ask", ["query"], "ingress", [op_state]))
    rules.append(_rule("op-answer", ["reply"], "egress", [op_state]))
    hear = ["op-hear", "op-recv", "op-ask", "op-answer"]
    for d in graph.nodes:
        puts, subs = node_keys(graph, d)
        rid = f"n-{d.name}"
        rules.append(_rule(f"{rid}-put", ["put", "delete"], "ingress", puts))
        rules.append(_rule(f"{rid}-token", ["liveliness_token"], "ingress", puts))
        ids = [f"{rid}-put", f"{rid}-token", "learn-subs", *hear]
        if subs:
            rules.append(_rule(f"{rid}-sub", ["declare_subscriber"], "ingress", subs))
            rules.append(_rule(f"{rid}-recv", ["put", "delete"], "egress", subs))
            ids += [f"{rid}-sub", f"{rid}-recv"]
        subjects.append({"id": f"u-{d.name}", "usernames": [d.name]})
        policies.append({"rules": ids, "subjects": [f"u-{d.name}"]})
    # readers: the viewers (by user) and links to other machines (TLS only): the namespace but steer/cmd
    rules.append(_rule("read-sub", ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                       "ingress", everything))
    rules.append(_rule("read-recv", ["put", "delete", "liveliness_token"], "egress", everything))
    rules.append(_rule("read-no-sub", ["declare_subscriber"], "ingress", protected, "deny"))
    rules.append(_rule("read-no-recv", ["put", "delete"], "egress", protected, "deny"))
    reader_rules = ["read-sub", "read-recv", "read-no-sub", "read-no-recv"]
    # the viewers' own health (a base station, the recorder)
    viewer_puts = [full_key(ns, f"node/{u}/**") for u in v]
    if v:
        rules.append(_rule("viewer-put", ["put"], "ingress", viewer_puts))
        subjects.append({"id": "viewers", "usernames": v})
        # ... and what the operator's latch holds (`operator/state`: who stopped the rover, and why)
        policies.append({"rules": reader_rules + ["viewer-put", "op-ask", "op-answer"], "subjects": ["viewers"]})
    ops = [u for u in graph.bus.secure.get("operators", DEFAULT_OPERATORS)]
    if ops:
        rules.append(_rule("operator-put", ["put"], "ingress", [op_cmd]))
        subjects.append({"id": "operators", "usernames": ops})
        policies.append({"rules": reader_rules + hear + ["operator-put", "learn-subs"], "subjects": ["operators"]})
    subjects.append({"id": "uplink", "link_protocols": ["tls"]})
    uplink_rules = list(reader_rules)
    if graph.bus.secure.get("uplink_operators", True):
        # the swarm router's operators (its base station users, rowpilot.swarm.router) may stop,
        # pause and resume this rover: their commands come in over the uplink
        rules.append(_rule("uplink-operate", ["put", "query"], "ingress", [op_cmd, op_state]))
        rules.append(_rule("uplink-hear", ["declare_subscriber", "declare_queryable", "reply"], "egress",
                           [op_cmd, op_state]))
        uplink_rules += ["uplink-operate", "uplink-hear"]
    policies.append({"rules": uplink_rules, "subjects": ["uplink"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def check_acl(graph) -> list[str]:
    """Problems of a secure graph: a protected key with no publisher or two (the ACL is from the graph)."""
    from rowpilot.keys import full_key

    problems = []
    op = full_key(graph.namespace, OPERATOR_CMD)
    for d in graph.nodes:
        if op in d.outputs.values():
            problems.append(f"node {d.name} outputs {op}: it may stop, pause and resume the rover as the "
                            f"operators (bus.secure.operators) do (the live view's Foxglove publish)")
    for k in PROTECTED:
        key = full_key(graph.namespace, k)
        pubs = [d.name for d in graph.nodes if key in d.outputs.values()]
        if len(pubs) > 1:
            problems.append(f"{key} has {len(pubs)} publishers ({', '.join(pubs)}); a secure graph lets one steer")
    return problems


# ---------------------------------------------------------------------------------------------
# refusals, from Zenoh's own log
# ---------------------------------------------------------------------------------------------

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_THREAD = re.compile(r"ThreadId\(\d+\)")
_DECISION = re.compile(r"Username\((?P<user>[^)]*)\).*? is unauthorized to (?P<what>Put|Delete|Declare Subscriber|"
                       r"Declare Liveliness Subscriber|Liveliness Token|Query|Liveliness Query) \(ingress\) on (?P<key>\S+)")
_ANON_DECISION = re.compile(r"is unauthorized to (?P<what>Put|Delete|Declare Subscriber) \(ingress\) on (?P<key>\S+)")
_HANDSHAKE = re.compile(r"UsrPwd extension - (?!From config)(?P<why>[^.]*)")
_COUNTER = {"Put": "denied_put", "Delete": "denied_put", "Declare Subscriber": "denied_subscribe",
            "Declare Liveliness Subscriber": "denied_subscribe", "Liveliness Token": "denied_token",
            "Query": "denied_query", "Liveliness Query": "denied_query"}


class RefusalCounter:
    """Counts what the hub refused, from the Zenoh log lines of this process.

    Zenoh (Rust) writes its log to file descriptor 1. `start()` puts a pipe there, reads it in a
    thread, counts refusals and passes every line that is not one of the access-control or handshake
    debug lines through to the original stdout. Lines that only list the permissions Zenoh caches
    for a new key (the nine after "caching permissions") are not decisions and are not counted.
    """

    def __init__(self):
        self.counts: collections.Counter = collections.Counter()
        self.last: str | None = None  # the latest refusal, in words
        self._lock = threading.Lock()
        self._skip: dict[str, int] = {}
        self._fd_out: int | None = None
        self._thread: threading.Thread | None = None

    def feed(self, line: str) -> bool:
        """Count one log line; True when it is a Zenoh debug line that should not be shown."""
        if "interceptor::access_control" in line and " is authorized to " in line:
            # the common case (every message through the hub logs one): no regex, just the block count
            i = line.find("ThreadId(")
            thread = line[i:line.find(")", i) + 1] if i >= 0 else ""
            if self._skip.get(thread, 0) > 0 and "Using cached result" not in line:
                self._skip[thread] -= 1
            return True
        clean = _ANSI.sub("", line)
        if "zenoh::net::routing::interceptor::access_control" in clean:
            m = _THREAD.search(clean)
            thread = m.group(0) if m else ""
            if "caching permissions" in clean:
                self._skip[thread] = 9
                return True
            if self._skip.get(thread, 0) > 0 and "Using cached result" not in clean:
                self._skip[thread] -= 1
                return True
            m = _DECISION.search(clean) or _ANON_DECISION.search(clean)
            if m:
                user = m.groupdict().get("user") or "?"
                with self._lock:
                    self.counts[_COUNTER.get(m.group("what"), "denied_other")] += 1
                    if m.group("key").endswith("/" + OPERATOR_CMD) and m.group("what") == "Put":
                        self.counts["denied_operator"] += 1  # someone not an operator tried to stop or resume
                    self.last = f"{user}: {m.group('what').lower()} {m.group('key')} denied"
            return " WARN" not in clean and "ERROR" not in clean
        if "routing::hat::broker::pubsub" in clean and "Unknown subscriber" in clean:
            # a client undeclaring a subscriber the access control refused (its refusal is counted):
            # an ERROR line per refused subscription at shutdown, which says nothing new
            return True
        if "zenoh_transport::unicast::establishment" in clean:
            m = _HANDSHAKE.search(clean)
            if m and "accept" in clean:
                with self._lock:
                    self.counts["refused_sessions"] += 1
                    self.last = f"session refused: {m.group('why').strip()}"
            return " WARN" not in clean and "ERROR" not in clean
        return False

    def snapshot(self) -> tuple[dict[str, int], str | None]:
        with self._lock:
            return dict(self.counts), self.last

    def start(self) -> None:
        """Route fd 1 through this counter and turn on Zenoh's log of decisions (once per process)."""
        import sys

        import zenoh

        sys.stdout.flush()
        self._fd_out = os.dup(1)
        r, w = os.pipe()
        os.dup2(w, 1)
        os.close(w)
        out = os.fdopen(self._fd_out, "wb", buffering=0)

        show_all = bool(os.environ.get("ROWPILOT_ZENOH_LOG"))  # debugging: show Zenoh's lines too

        def pump():
            with os.fdopen(r, "rb") as f:
                for raw in f:
                    try:
                        hide = self.feed(raw.decode(errors="replace"))
                    except Exception:  # noqa: BLE001 -- counting must never block the launcher's output
                        hide = False
                    if not hide or show_all:
                        try:
                            out.write(raw)
                        except OSError:
                            pass

        self._thread = threading.Thread(target=pump, name="zenoh-log", daemon=True)
        self._thread.start()
        zenoh.init_log_from_env_or(LOG_FILTER)


def refusal_health(counter: RefusalCounter, namespace: str, pid: int, stamp_ns: int, seq: int):
    """The hub's refusals as the Health of node `bus`."""
    from rowpilot.messages.common import Health

    counts, last = counter.snapshot()
    total = sum(counts.values())
    return Health(stamp_ns=stamp_ns, seq=seq, node="bus", state="running", pid=pid, rate_hz=0.0, received=0,
                  processed=0, dropped=total, errors=0, last_error=last,
                  counters={k: counts.get(k, 0) for k in ("refused_sessions", "denied_put", "denied_subscribe",
                                                          "denied_token", "denied_query", "denied_operator")})


# ---------------------------------------------------------------------------------------------
# certificates
# ---------------------------------------------------------------------------------------------


def require_cryptography() -> None:
    """Certificates need `cryptography`, an optional package (the `secure` extra): a clear error if absent."""
    import importlib.util

    if importlib.util.find_spec("cryptography") is None:
        raise MissingExtraError("making certificates (--certs)", "cryptography", "secure")


def make_certificates(folder: str | os.PathLike, names: dict[str, list[str]], days: int = 825) -> dict[str, dict]:
    """A CA and one leaf certificate per name, each valid for the given hosts (IPs or DNS names).

    Returns {"ca": {"cert": path}, name: {"cert": path, "key": path}, ...}; keys are mode 0600.
    The CN of each leaf is its name (Zenoh's ACL can match it with cert_common_names)."""
    require_cryptography()
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.timezone.utc) - datetime.timedelta(minutes=5)

    def write_key(path: Path, key) -> None:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                      serialization.NoEncryption()))

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "rowpilot farm CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(now)
          .not_valid_after(now + datetime.timedelta(days=days))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                                       key_encipherment=False, data_encipherment=False, key_agreement=False,
                                       encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    (folder / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    write_key(folder / "ca.key", ca_key)
    out: dict[str, dict] = {"ca": {"cert": str(folder / "ca.pem"), "key": str(folder / "ca.key")}}
    for name, hosts in names.items():
        key = ec.generate_private_key(ec.SECP256R1())
        sans = []
        for h in hosts:
            try:
                sans.append(x509.IPAddress(ipaddress.ip_address(h)))
            except ValueError:
                sans.append(x509.DNSName(h))
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
                .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=days))
                .add_extension(x509.SubjectAlternativeName(sans or [x509.DNSName(name)]), critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        (folder / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        write_key(folder / f"{name}.key", key)
        out[name] = {"cert": str(folder / f"{name}.pem"), "key": str(folder / f"{name}.key")}
    return out


def resolve_paths(secure: dict, base: Path) -> dict:
    """bus.secure with its file paths (users, tls.ca/cert/key) made absolute against `base`."""
    out = dict(secure)

    def fix(p):
        p = Path(os.path.expanduser(str(p)))
        return str(p if p.is_absolute() else base / p)

    if out.get("users"):
        out["users"] = fix(out["users"])
    if isinstance(out.get("tls"), dict):
        out["tls"] = {k: (fix(v) if k in ("ca", "cert", "key") and v else v) for k, v in out["tls"].items()}
    return out


def secrets_main(argv: list[str]) -> int:
    """`rowpilot secrets [graph.yaml] [--profile secure]`: the credentials (and certificates) a secure graph needs."""
    import argparse
    import sys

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
