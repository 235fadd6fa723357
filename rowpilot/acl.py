"""Nobody else can steer: the access control of a secure graph's hub, generated from the graph.

A graph turns the secure bus on with `bus.secure` (the `secure` profile of graph.yaml):

    bus:
      secure:
        users: secrets/users.txt      # `user:password` lines: the Zenoh usrpwd dictionary (mode 0600)
        tls: {ca: secrets/ca.pem, cert: secrets/rover.pem, key: secrets/rover.key}   # tls/ links
        viewers: [tools, base]        # users that may read (never steer/cmd) but publish nothing
        operators: [operator]         # users that may also put operator/cmd (stop, pause, resume)
        uplink_operators: true        # ... and the swarm router's base stations, over the TLS uplink

Three modules make it: rowpilot.credentials (who logs in: the users file, TLS certificates, the
Zenoh entries of one process, which rowpilot.bus.zenoh_config applies), this one (what each may
do), rowpilot.refusals (what the hub refused, counted).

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
- Refusals are counted (rowpilot.refusals) and published as the health of node `bus`.
"""
from __future__ import annotations

from typing import Iterable

from rowpilot.credentials import DEFAULT_OPERATORS, DEFAULT_VIEWERS
from rowpilot.keys import CLOCK, OPERATOR_CMD, OPERATOR_STATE, full_key, node_key

PROTECTED = ("steer/cmd",)  # keys a viewer or an uplink never sees, relative to the namespace


def _rule(rid: str, messages: list[str], flow: str, keys: Iterable[str], permission: str = "allow") -> dict:
    return {"id": rid, "messages": messages, "flows": [flow], "permission": permission,
            "key_exprs": sorted(set(keys))}


def node_keys(graph, decl) -> tuple[set[str], set[str]]:
    """(keys the node may put, keys it may subscribe to), full keys, from its outputs and inputs."""
    ns = graph.namespace
    puts = set(decl.outputs.values()) | {full_key(ns, node_key(decl.name, "**"))}
    subs = {i.key for i in decl.inputs.values()}
    if graph.clock == "driven":
        subs.add(full_key(ns, CLOCK))
    return puts, subs


def acl_for_graph(graph, viewers: Iterable[str] | None = None) -> dict:
    """The hub's access_control section: default deny, per-node allow rules from inputs/outputs."""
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
    viewer_puts = [full_key(ns, node_key(u, "**")) for u in v]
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
