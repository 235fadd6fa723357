"""Nobody else can steer: a secure rover graph (real launcher, real drivers, real Zenoh) under attack.

The graph is the swarm scenario's rover (sim_steer, sim_gnss, gnss, steer, fuser, pilot) plus a
`meddler` node that tries to steer. Garbage that reached the steer driver would show as a decode
error in its health, so `errors == 0` there is the proof that nothing got through.
"""
from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import msgspec
import pytest
import yaml
import zenoh

from rowpilot import credentials, refusals
from rowpilot.acl import acl_for_graph
from rowpilot.evals.scenes.swarm import rover_graph
from rowpilot.messages.common import Health
from rowpilot.testing import free_port, launch_graph

HERE = Path(__file__).resolve().parent


def _client(hub: str, user: str | None = None, password: str | None = None, mode: str = "client",
            timeout_ms: int = 3000) -> zenoh.Session:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("connect/endpoints", json.dumps([hub]))
    c.insert_json5("connect/timeout_ms", str(timeout_ms))
    c.insert_json5("scouting/multicast/enabled", "false")
    if mode == "peer":
        c.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
        c.insert_json5("connect/exit_on_failure", "false")
    if user is not None:
        c.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    return zenoh.open(c)


class HealthWatch:
    def __init__(self, session: zenoh.Session, namespace: str):
        self.latest: dict[str, Health] = {}
        self._cond = threading.Condition()
        self._sub = session.declare_subscriber(f"{namespace}/node/*/health", self._on)

    def _on(self, sample) -> None:
        h = msgspec.json.decode(sample.payload.to_bytes(), type=Health)
        with self._cond:
            self.latest[h.node] = h
            self._cond.notify_all()

    def wait(self, node: str, cond, timeout_s: float = 30.0) -> Health:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                h = self.latest.get(node)
                if h is not None and cond(h):
                    return h
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{node}: condition not met within {timeout_s} s; last health {h}")
                self._cond.wait(min(left, 0.2))


@pytest.fixture(scope="module")
def secure_rover(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("secure")
    g = rover_graph(1, 1, tmp, "tcp/127.0.0.1:7447")
    g["nodes"].append({"name": "meddler", "run": "meddler", "env": {"PYTHONPATH": str(HERE)},
                       "outputs": {"status": "meddler/status"}, "restart": "never"})
    users = credentials.write_users(tmp / "secrets" / "users.txt",
                                 ["launch", *[n["name"] for n in g["nodes"]], "tools", "base", "operator"])
    g["bus"]["secure"] = {"users": "secrets/users.txt"}  # relative to the graph file
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(HERE), *([old] if old else [])])  # the validator imports meddler
    try:
        launched = launch_graph(yaml.safe_dump(g), tmp)
        lg = launched.__enter__()
    finally:
        if old is None:
            os.environ.pop("PYTHONPATH")
        else:
            os.environ["PYTHONPATH"] = old
    try:
        tools = _client(lg.hub, "tools", users["tools"], timeout_ms=20000)
        watch = HealthWatch(tools, "rover/1")
        # the pilot's commands reach the steer driver through the hub's access control
        watch.wait("steer", lambda h: h.received >= 20, timeout_s=60)
        yield lg, users, tools, watch
        tools.close()
    finally:
        launched.__exit__(None, None, None)


def test_the_pilot_steers_through_the_secure_hub(secure_rover):
    lg, users, tools, watch = secure_rover
    h = watch.wait("steer", lambda h: h.received >= 20)
    assert h.errors == 0, h
    fuser = watch.wait("fuser", lambda h: h.received > 0)
    assert fuser.state in ("running", "waiting"), fuser


def test_a_rogue_without_credentials_gets_no_session_and_never_steers(secure_rover):
    lg, users, tools, watch = secure_rover
    before = watch.wait("bus", lambda h: True).counters["refused_sessions"]
    with pytest.raises(zenoh.ZError):
        _client(lg.hub)  # no user, no password: the handshake is refused
    with pytest.raises(zenoh.ZError):
        _client(lg.hub, "pilot", "not-the-password")  # a stolen name is not enough
    # a rogue peer opens (peers start alone) but has no link to anyone, so its puts go nowhere
    rogue = _client(lg.hub, mode="peer", timeout_ms=0)
    try:
        for _ in range(10):
            rogue.put("rover/1/steer/cmd", b"rogue", encoding="application/json;SteerCmd")
            time.sleep(0.05)
    finally:
        rogue.close()
    bus = watch.wait("bus", lambda h: h.counters["refused_sessions"] >= before + 2, timeout_s=15)
    assert bus.counters["refused_sessions"] >= before + 2
    steer = watch.latest["steer"]
    received = steer.received
    steer = watch.wait("steer", lambda h: h.received > received + 5)  # it keeps taking the pilot's
    assert steer.errors == 0, steer  # garbage that arrived would be a decode error


def test_a_node_of_the_graph_cannot_publish_what_it_did_not_declare(secure_rover):
    lg, users, tools, watch = secure_rover
    m = watch.wait("meddler", lambda h: h.counters.get("bypass_puts", 0) >= 3)
    assert m.counters["refused_undeclared_output"] == 1, m  # node.publish refused and counted
    bus = watch.wait("bus", lambda h: h.counters["denied_put"] >= 3)  # the bypass, at the hub
    assert "meddler" in (bus.last_error or "") or bus.counters["denied_put"] >= 3, bus
    steer = watch.wait("steer", lambda h: h.received > 0)
    assert steer.errors == 0, steer


def test_a_credentialed_node_cannot_steer_or_listen_to_steering(secure_rover):
    lg, users, tools, watch = secure_rover
    before = watch.wait("bus", lambda h: True).counters
    s = _client(lg.hub, "fuser", users["fuser"])  # a graph member that does not publish steer/cmd
    got_state, got_cmd = [], []
    try:
        s.declare_subscriber("rover/1/state", lambda x: got_state.append(1))  # fuser's own output: not its input
        for _ in range(10):
            s.put("rover/1/steer/cmd", b"not the pilot", encoding="application/json;SteerCmd")
            time.sleep(0.05)
        v = _client(lg.hub, "tools", users["tools"])
        v.declare_subscriber("rover/1/steer/cmd", lambda x: got_cmd.append(1))
        v.declare_subscriber("rover/1/gnss/fix", lambda x: got_state.append(2))
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and 2 not in got_state:
            time.sleep(0.1)
        v.close()
    finally:
        s.close()
    assert 2 in got_state  # a viewer reads the rover...
    assert got_cmd == []  # ...but never its steering
    bus = watch.wait("bus", lambda h: h.counters["denied_put"] >= before["denied_put"] + 10
                     and h.counters["denied_subscribe"] > before["denied_subscribe"])
    assert watch.latest["steer"].errors == 0


def test_only_the_operator_may_stop_the_rover_and_the_others_are_refused_and_counted(secure_rover):
    import subprocess
    import sys

    from rowpilot import messages
    from rowpilot import operator as op
    from rowpilot.messages.operator import OperatorCmd

    lg, users, tools, watch = secure_rover
    before = watch.wait("bus", lambda h: True).counters["denied_operator"]
    stop = op.new_command("stop", "eve@nowhere", "rogue", via="test")
    fuser = _client(lg.hub, "fuser", users["fuser"])  # a graph member, and a viewer: neither is an operator
    try:
        for s in (tools, fuser):
            for _ in range(3):
                s.put("rover/1/operator/cmd", messages.encode(stop), encoding=messages.encoding_for(OperatorCmd))
                time.sleep(0.05)
    finally:
        fuser.close()
    watch.wait("bus", lambda h: h.counters["denied_operator"] >= before + 6, timeout_s=15)  # counted, each
    (state,) = op.query_states(tools, "rover/1")  # a viewer may ask what is in force: nothing
    assert state.mode == "run" and stop.id not in state.applied, state
    assert watch.wait("steer", lambda h: True).state != "operator-stop"

    def cli(command):
        return subprocess.run([sys.executable, "-m", "rowpilot", command, "--graph", str(lg.path), "--hub", lg.hub,
                               "--operator", "ann@base", "--reason", "test"], capture_output=True, text=True, timeout=60)

    r = cli("stop")  # logs in as `operator`, from the graph's users file
    assert r.returncode == 0 and "rover/1: STOPPED" in r.stdout, r.stdout + r.stderr
    steer = watch.wait("steer", lambda h: h.state == "operator-stop", timeout_s=10)
    assert steer.errors == 0 and steer.counters["operator_stop"] == 1, steer
    pilot = watch.wait("pilot", lambda h: h.counters.get("cmd_operator-stop", 0) > 0, timeout_s=10)
    assert pilot.counters["operator_stop"] == 1
    r = cli("resume")
    assert r.returncode == 0 and "rover/1: running" in r.stdout, r.stdout + r.stderr
    watch.wait("steer", lambda h: h.state != "operator-stop", timeout_s=10)


@pytest.mark.parametrize("fuser_reads_cmd, readers", [(False, ["steer"]), (True, ["fuser", "steer"])])
def test_acl_is_generated_from_the_graph(tmp_path, fuser_reads_cmd, readers):
    from rowpilot.graph import load_graph

    g = rover_graph(1, 1, tmp_path, "tcp/127.0.0.1:7447", fuser_reads_cmd=fuser_reads_cmd)
    credentials.write_users(tmp_path / "u.txt", ["launch", *[n["name"] for n in g["nodes"]], "tools", "base"])
    g["bus"]["secure"] = {"users": "u.txt"}
    (tmp_path / "g.yaml").write_text(yaml.safe_dump(g))
    graph = load_graph(tmp_path / "g.yaml")
    assert graph.bus.secure["users"] == str(tmp_path / "u.txt")
    acl = acl_for_graph(graph)
    rules = {r["id"]: r for r in acl["rules"]}
    puts = {name: set(rules[f"n-{name}-put"]["key_exprs"]) for name in [d.name for d in graph.nodes]}
    publishers = [n for n, keys in puts.items() if "rover/1/steer/cmd" in keys]
    assert publishers == ["pilot"]
    got = [d.name for d in graph.nodes if "rover/1/steer/cmd" in rules.get(f"n-{d.name}-sub", {}).get("key_exprs", [])]
    assert sorted(got) == readers  # exactly the nodes whose inputs name it
    assert set(rules["n-steer-sub"]["key_exprs"]) == {"rover/1/steer/cmd", "rover/1/clock"}
    assert rules["read-no-sub"]["permission"] == "deny" and rules["read-no-sub"]["key_exprs"] == ["rover/1/steer/cmd"]
    assert acl["default_permission"] == "deny"


def test_refusal_counter_reads_zenoh_decisions_not_its_permission_listing():
    c = refusals.RefusalCounter()
    cache = ("2026 TRACE  rx-1 ThreadId(09) zenoh::net::routing::interceptor::access_control: "
             "ACL (ingress): caching permissions for `rover/1/steer/cmd` ...")
    listing = ("2026 TRACE  rx-1 ThreadId(09) zenoh::net::routing::interceptor::access_control: ab on "
               "Interface(lo)+Username(steer)+Transport(Tcp)+ab is unauthorized to Put (ingress) on rover/1/steer/cmd")
    decision = listing.replace("ThreadId(09)", "ThreadId(08)").replace("Username(steer)", "Username(meddler)")
    refused = ("2026 DEBUG acc-0 ThreadId(05) zenoh_transport::unicast::establishment::accept: UsrPwd extension - "
               "Recv InitSyn. Expected extension. at usrpwd.rs:380.")
    assert c.feed(cache) and c.feed(listing)
    assert c.snapshot()[0] == {}
    assert c.feed(decision) and c.feed(refused)
    counts, last = c.snapshot()
    assert counts == {"denied_put": 1, "refused_sessions": 1}
    assert not c.feed("[launch] rover/1: hello")  # the launcher's own lines pass through
    # the undeclaring of a refused subscription, at shutdown: hidden, and no refusal of its own
    assert c.feed("\x1b[2m2026-12-14T06:57:46.649113Z\x1b[0m \x1b[31mERROR\x1b[0m  rx-0 ThreadId(09) "
                  "\x1b[2mzenoh::net::routing::hat::broker::pubsub\x1b[0m\x1b[2m:\x1b[0m Unknown subscriber "
                  "\x1b[3mid\x1b[0m\x1b[2m=\x1b[0m11")
    assert c.snapshot()[0] == counts


def test_certificates_verify_against_their_ca(tmp_path):
    from cryptography import x509

    paths = credentials.make_certificates(tmp_path, {"router": ["127.0.0.1", "router.farm"]})
    ca = x509.load_pem_x509_certificate(Path(paths["ca"]["cert"]).read_bytes())
    leaf = x509.load_pem_x509_certificate(Path(paths["router"]["cert"]).read_bytes())
    leaf.verify_directly_issued_by(ca)
    san = leaf.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "router.farm" in san.get_values_for_type(x509.DNSName)
    assert oct(os.stat(paths["router"]["key"]).st_mode & 0o777) == "0o600"


def test_launching_without_the_credentials_file_says_how_to_make_it(tmp_path):
    # a secure profile before `rowpilot secrets`: one line naming the file and the command, no traceback
    import subprocess
    import sys

    graph = tmp_path / "graph.yaml"
    graph.write_text("namespace: rover/1\nbus: {hub: tcp/127.0.0.1:%d, secure: {users: %s}}\nnodes:\n"
                     "  - {name: source, run: rowpilot.drivers.demo.source, outputs: [count]}\n"
                     % (free_port(), tmp_path / "secrets" / "users.txt"))
    r = subprocess.run([sys.executable, "-m", "rowpilot", "launch", str(graph), "--duration", "1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert f"{tmp_path / 'secrets' / 'users.txt'}: bus.secure.users: cannot read the credentials file" in r.stderr
    assert "rowpilot secrets graph.yaml --profile secure" in r.stderr
