"""graph.yaml: loading, profiles, `--set` overrides and validation before anything starts.

Every problem is a ConfigError naming the file, the line and the field (`graph.yaml:12:
nodes[2].params.beta: expected a number, found 'abc'`); all problems of a file are reported at once.
An input that no node of the graph publishes is a warning, not an error: a program outside the
graph may publish it.

    namespace: rover/1            # every key lives under it
    clock: wall                   # wall | driven (a simulator or replay publishes `clock`)
    bus: {hub: tcp/127.0.0.1:7447, multicast_scouting: false, shared_memory: true}
    nodes:
      - name: rows
        run: rowpilot.nodes.rows  # a Python node module ... or
        # cmd: [./my_rows, --fast] # any executable that speaks the same keys (spec in $ROWPILOT_NODE)
        params: {method: pattern}
        inputs: {depth: camera/depth, info: {key: camera/info, queue: latest}}
        outputs: [rows]           # or {rows: some/other/key}, or {rows: {key: some/key, type: RowsMsg}}
        restart: on-failure       # never | on-failure | always, or {policy, max_restarts, window_s, backoff_s}
    profiles:
      vehicle:                    # --profile vehicle: per-node overrides by name (null removes a node)
        nodes:
          camera: {run: rowpilot.drivers.oakd, params: {fps: 30}}
"""
from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from rowpilot import messages
from rowpilot.bus import BusConfig
from rowpilot.credentials import resolve_paths
from rowpilot.errors import ConfigError
from rowpilot.keys import CLOCK, full_key
from rowpilot.params import check_params, parse_set_value
from rowpilot.spec import FRAME, InputSpec, NodeSpec, resolve_module, standard_type

GRAPH_FIELDS = {"namespace", "clock", "bus", "nodes", "profiles", "description"}
NODE_FIELDS = {"name", "run", "cmd", "params", "inputs", "outputs", "restart", "env", "hang_timeout_s", "nice",
               "description"}
BUS_FIELDS = {"mode", "hub", "connect", "listen", "multicast_scouting", "shared_memory", "zenoh", "secure",
              "max_message_bytes"}
INPUT_FIELDS = {"key", "queue", "depth", "type"}
OUTPUT_FIELDS = {"key", "type"}
RESTART_FIELDS = {"policy", "max_restarts", "window_s", "backoff_s", "backoff_max_s"}
RESTART_POLICIES = ("never", "on-failure", "always")
PROFILE_FIELDS = {"namespace", "clock", "bus", "nodes", "description"}
NAME_RE = re.compile(r"^[a-z][a-z0-9_-]*$")
RUNTIME_KEYS = (CLOCK,)  # published by the runtime side of sims/replays, never an unresolved input


class ConfigErrors(ConfigError):
    """Several ConfigErrors of one file, reported together (one per line of the message)."""

    def __init__(self, errors: list[ConfigError]):
        self.errors = errors
        Exception.__init__(self, "\n".join(str(e) for e in errors))
        self.file, self.line, self.field, self.problem = errors[0].file, errors[0].line, errors[0].field, errors[0].problem


# ---------------------------------------------------------------------------------------------
# YAML with line numbers
# ---------------------------------------------------------------------------------------------


class _Doc:
    """A parsed YAML document and the line (1-based) where each path starts."""

    def __init__(self, file: str, text: str):
        self.file = file
        self.lines: dict[tuple, int] = {}
        self.errors: list[ConfigError] = []
        try:
            self._loader = yaml.SafeLoader(text)
            root = self._loader.get_single_node()
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            line = mark.line + 1 if mark is not None else None
            raise ConfigError(file, line, "", f"not valid YAML: {getattr(e, 'problem', None) or e}") from None
        cycle = _find_cycle(root) if root is not None else None
        if cycle is not None:
            raise ConfigError(file, cycle[0], "", f"an alias here repeats the anchor of line {cycle[1]}, which "
                                                  f"contains it: a cyclic anchor has no value")
        self.data = self._build(root, ()) if root is not None else {}

    def _build(self, node: yaml.Node, path: tuple) -> Any:
        self.lines[path] = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            self._loader.flatten_mapping(node)  # YAML merge keys (`<<: *field`) share settings between nodes
            out = {}
            for k, v in node.value:
                key = yaml.safe_load(yaml.serialize(k)) if k.tag != "tag:yaml.org,2002:str" else k.value
                if key in out:
                    self.errors.append(ConfigError(self.file, k.start_mark.line + 1, _fmt(path + (key,)),
                                                   "appears twice in the same mapping"))
                out[key] = self._build(v, path + (key,))
                self.lines[path + (key,)] = k.start_mark.line + 1
            return out
        if isinstance(node, yaml.SequenceNode):
            return [self._build(v, path + (i,)) for i, v in enumerate(node.value)]
        return yaml.safe_load(yaml.serialize(node))

    def line(self, path: tuple) -> int | None:
        while path and path not in self.lines:
            path = path[:-1]
        return self.lines.get(path)


def _find_cycle(root: yaml.Node) -> tuple[int, int] | None:
    """(line, anchor line) of an alias inside the node it refers to (`a: &a {b: *a}`), or None.
    PyYAML composes such a node into a graph with a cycle; building it recursed until RecursionError.
    The line is the key the alias is the value of (an alias keeps no position of its own)."""
    open_, done = set(), set()

    def visit(node: yaml.Node, line: int) -> tuple[int, int] | None:
        if id(node) in open_:
            return line, node.start_mark.line + 1
        if id(node) in done or not isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
            return None
        open_.add(id(node))
        if isinstance(node, yaml.MappingNode):
            children = [(v, k.start_mark.line + 1) for k, v in node.value]
        else:
            children = [(v, line if v.start_mark.line < node.start_mark.line else v.start_mark.line + 1)
                        for v in node.value]
        for child, child_line in children:
            found = visit(child, child_line)
            if found is not None:
                return found
        open_.discard(id(node))
        done.add(id(node))
        return None

    return visit(root, root.start_mark.line + 1)


def _fmt(path: tuple) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


# ---------------------------------------------------------------------------------------------
# The resolved graph
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RestartPolicy:
    policy: str = "on-failure"
    max_restarts: int = 5  # within window_s; then the node stays down and the launcher says why
    window_s: float = 60.0
    backoff_s: float = 0.5  # doubled after each restart, up to backoff_max_s
    backoff_max_s: float = 10.0


@dataclass
class NodeDecl:
    name: str
    run: str | None
    cmd: list[str] | None
    params: dict[str, Any]
    inputs: dict[str, InputSpec]
    outputs: dict[str, str]
    restart: RestartPolicy
    # what each output carries: its `type:`, else its key's standard type (KEY_TYPES), else None.
    # The single source of whether a key carries frames: every input the graph wires to it follows.
    output_types: dict[str, str | None] = field(default_factory=dict)
    env: dict[str, str] = field(default_factory=dict)
    hang_timeout_s: float = 1.5
    nice: int = 0  # process priority the launcher gives it (-20 highest .. 19; below 0 needs root / CAP_SYS_NICE)
    where: str = ""  # file:line of its declaration


@dataclass
class Graph:
    file: str
    namespace: str
    bus: BusConfig
    clock: str
    nodes: list[NodeDecl]
    profile: str | None = None
    warnings: list[str] = field(default_factory=list)

    def node(self, name: str) -> NodeDecl:
        return next(n for n in self.nodes if n.name == name)

    def key_type(self, key: str) -> str | None:
        """What a full key carries, as the output that produces it declares (None: no node of the
        graph produces it, or its output declares nothing)."""
        return next((d.output_types.get(o) for d in self.nodes for o, k in d.outputs.items() if k == key), None)

    def frame_keys(self) -> list[str]:
        """The full keys that carry frames, as the outputs producing them declare, in graph order."""
        return [k for d in self.nodes for o, k in d.outputs.items() if d.output_types.get(o) == FRAME]

    def spec(self, decl: NodeDecl, parent_pid: int | None = None) -> NodeSpec:
        return NodeSpec(name=decl.name, namespace=self.namespace, module=decl.run, params=decl.params,
                        inputs=decl.inputs, outputs=decl.outputs, bus=self.bus, clock=self.clock,
                        hang_timeout_s=decl.hang_timeout_s, parent_pid=parent_pid)


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------


def load_graph(path: str | Path, profile: str | None = None, sets: list[str] | tuple[str, ...] = (),
               check_modules: bool = True) -> Graph:
    """Read, apply the profile and --set overrides, validate. Raises ConfigError(s)."""
    path = Path(path)
    file = str(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(file, None, "", f"cannot read the graph file: {e.strerror}") from None
    doc = _Doc(file, text)
    errors = list(doc.errors)
    data = doc.data
    if not isinstance(data, dict):
        raise ConfigError(file, 1, "", f"expected a mapping with `nodes:`, found {type(data).__name__}")

    def err(path: tuple, problem: str, line_path: tuple | None = None):
        errors.append(ConfigError(file, doc.line(line_path if line_path is not None else path), _fmt(path), problem))

    # top-level `x-...` keys are free for YAML anchors shared by nodes (`x-field: &field {...}`)
    _unknown({k: v for k, v in data.items() if not str(k).startswith("x-")}, GRAPH_FIELDS, (), err)

    # nodes, each remembering where each field came from (the base file or a profile)
    raw_nodes: list[tuple[dict, dict[str, tuple]]] = []  # (node dict, field -> source path)
    nodes_raw = data.get("nodes")
    if not isinstance(nodes_raw, list) or not nodes_raw:
        err(("nodes",), "expected a list of nodes (each with a name and run: or cmd:)")
        nodes_raw = []
    seen: dict[str, tuple] = {}
    for i, nd in enumerate(nodes_raw):
        p = ("nodes", i)
        if not isinstance(nd, dict):
            err(p, f"expected a mapping with name and run: or cmd:, found {nd!r}")
            continue
        name = nd.get("name")
        if not isinstance(name, str) or not NAME_RE.match(name):
            err(p + ("name",), f"expected a name of lower-case letters, digits, '_' or '-', found {name!r}")
            continue
        if name in seen:
            err(p + ("name",), f"duplicate node name {name!r} (first declared at line {doc.line(seen[name])})")
            continue
        seen[name] = p
        raw_nodes.append((dict(nd), {k: p + (k,) for k in nd} | {"": p}))

    top = {k: data.get(k) for k in ("namespace", "clock", "bus")}
    top_src = {k: (k,) for k in top}

    profiles = data.get("profiles") or {}
    if not isinstance(profiles, dict):
        err(("profiles",), "expected a mapping of profile name -> overrides")
        profiles = {}
    for pname, pdata in profiles.items():
        pp = ("profiles", pname)
        if not isinstance(pdata, dict):
            err(pp, "expected a mapping (namespace, clock, bus, nodes)")
            continue
        _unknown(pdata, PROFILE_FIELDS, pp, err)
        pnodes = pdata.get("nodes") or {}
        if not isinstance(pnodes, dict):
            err(pp + ("nodes",), "expected a mapping of node name -> fields to override (null removes the node)")
    if profile is not None:
        if profile not in profiles:
            known = ", ".join(profiles) or "none"
            errors.append(ConfigError(file, doc.line(("profiles",)) if profiles else None, "--profile",
                                      f"no profile named {profile!r}; the graph has: {known}"))
        else:
            pdata = profiles[profile] if isinstance(profiles[profile], dict) else {}
            pp = ("profiles", profile)
            for k in ("namespace", "clock"):
                if k in pdata:
                    top[k], top_src[k] = pdata[k], pp + (k,)
            if "bus" in pdata:
                if isinstance(top["bus"], dict) and isinstance(pdata["bus"], dict):
                    top["bus"] = {**top["bus"], **pdata["bus"]}
                else:
                    top["bus"] = pdata["bus"]
                top_src["bus"] = pp + ("bus",)
            pnodes = pdata.get("nodes") or {}
            if isinstance(pnodes, dict):
                by_name = {nd["name"]: (nd, src) for nd, src in raw_nodes}
                for nname, over in pnodes.items():
                    op = pp + ("nodes", nname)
                    if over is None:
                        if nname not in by_name:
                            err(op, f"removes node {nname!r}, which the graph does not have")
                        raw_nodes = [(nd, s) for nd, s in raw_nodes if nd["name"] != nname]
                        by_name.pop(nname, None)
                        continue
                    if not isinstance(over, dict):
                        err(op, "expected a mapping of fields to override, or null to remove the node")
                        continue
                    if nname in by_name:
                        nd, src = by_name[nname]
                        if "run" in over:
                            nd.pop("cmd", None)
                        if "cmd" in over:
                            nd.pop("run", None)
                        for k, v in over.items():
                            if k == "params" and isinstance(v, dict) and isinstance(nd.get("params"), dict) and "run" not in over:
                                nd["params"] = {**nd["params"], **v}
                            else:
                                nd[k] = v
                            src[k] = op + (k,)
                    else:
                        nd = {"name": nname, **over}
                        src = {k: op + (k,) for k in over} | {"": op, "name": op}
                        raw_nodes.append((nd, src))
                        by_name[nname] = (nd, src)

    # --set overrides: node.param=value, or namespace=..., clock=..., bus.field=...
    set_src: dict[tuple, str] = {}
    by_name = {nd["name"]: (nd, src) for nd, src in raw_nodes}
    for item in sets:
        target, eq, value_text = item.partition("=")
        if not eq or not target:
            errors.append(ConfigError("--set", None, item, "expected NODE.PARAM=VALUE (or namespace=..., bus.FIELD=...)"))
            continue
        value = parse_set_value(value_text)
        head, _, rest = target.partition(".")
        if head in ("namespace", "clock") and not rest:
            top[head], top_src[head] = value, ("--set",)
        elif head == "bus" and rest:
            top["bus"] = {**(top.get("bus") or {}), rest: value}
            top_src["bus"] = ("--set",)
        elif head in by_name and rest:
            nd, src = by_name[head]
            if not isinstance(nd.get("params"), dict):
                nd["params"] = {}
            nd["params"] = {**nd["params"], rest: value}
            set_src[(head, rest)] = item
        else:
            known = ", ".join(by_name) or "none"
            errors.append(ConfigError("--set", None, target, f"no node named {head!r} (nodes: {known})"
                                      if head not in by_name else "expected NODE.PARAM=VALUE"))

    def where(src_path: tuple) -> tuple[str, int | None, str]:
        if src_path == ("--set",):
            return "--set", None, ""
        return file, doc.line(src_path), _fmt(src_path)

    def err_at(src_path: tuple, problem: str, field_name: str | None = None):
        f, line, fld = where(src_path)
        errors.append(ConfigError(f, line, field_name or fld, problem))

    # top level
    namespace = top.get("namespace") if top.get("namespace") is not None else "rover/1"
    if not isinstance(namespace, str) or not re.match(r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$", namespace):
        err_at(top_src["namespace"], f"expected a key prefix such as rover/1, found {namespace!r}", "namespace")
        namespace = "rover/1"
    clock = top.get("clock") if top.get("clock") is not None else "wall"
    if clock not in ("wall", "driven"):
        err_at(top_src["clock"], f"expected wall or driven, found {clock!r}", "clock")
        clock = "wall"
    bus = BusConfig()
    bus_raw = top.get("bus")
    if bus_raw is not None:
        if not isinstance(bus_raw, dict):
            err_at(top_src["bus"], f"expected a mapping ({', '.join(sorted(BUS_FIELDS))}), found {bus_raw!r}", "bus")
        else:
            bad = [k for k in bus_raw if k not in BUS_FIELDS]
            for k in bad:
                err_at(top_src["bus"] + ((k,) if top_src["bus"] != ("--set",) else ()),
                       f"unknown field; bus has: {', '.join(sorted(BUS_FIELDS))}", f"bus.{k}")
            try:
                good = {k: v for k, v in bus_raw.items() if k in BUS_FIELDS}
                for k in ("connect", "listen"):
                    if isinstance(good.get(k), str):
                        good[k] = [good[k]]
                    if k in good:
                        good[k] = tuple(good[k])
                bus = BusConfig(**good)
            except TypeError as e:
                err_at(top_src["bus"], str(e), "bus")
            limit = bus.max_message_bytes
            if isinstance(limit, bool) or not isinstance(limit, int) or limit <= 0:
                err_at(top_src["bus"] + (("max_message_bytes",) if top_src["bus"] != ("--set",) else ()),
                       f"expected a positive number of bytes, found {limit!r}", "bus.max_message_bytes")

    if bus.secure:  # credentials and certificates: paths relative to the graph file's folder
        from dataclasses import replace

        if not isinstance(bus.secure, dict):
            err_at(top_src["bus"], f"expected a mapping (users, tls, viewers), found {bus.secure!r}", "bus.secure")
        else:
            bus = replace(bus, secure=resolve_paths(bus.secure, path.resolve().parent))

    # nodes
    decls: list[NodeDecl] = []
    for nd, src in raw_nodes:
        f, line, _ = where(src[""])
        decl = _node_decl(nd, src, namespace, err_at, set_src, check_modules, f"{f}:{line}" if line else f)
        if decl is not None:
            decls.append(decl)

    if errors:
        raise ConfigErrors(errors) if len(errors) > 1 else errors[0]

    graph = Graph(file=file, namespace=namespace, bus=bus, clock=clock, nodes=decls, profile=profile)
    _type_inputs(graph)
    published = {k for d in decls for k in d.outputs.values()} | {full_key(namespace, k) for k in RUNTIME_KEYS}
    for d in decls:
        for iname, inp in d.inputs.items():
            if inp.key not in published and not any(_matches(pub, inp.key) for pub in published):
                graph.warnings.append(f"{d.where}: nodes.{d.name}.inputs.{iname}: no node of this graph publishes "
                                      f"{inp.key} (fine if a program outside the graph does)")
    return graph


def _type_inputs(graph: Graph) -> None:
    """Each input takes the type of the output that produces its key (or its own `type:`; with
    neither, its key's standard type, at the node), and an input of frames is latest-only unless it
    says otherwise."""
    for d in graph.nodes:
        for iname, inp in d.inputs.items():
            if inp.type is None:
                inp.type = graph.key_type(inp.key)
            if inp.queue is None:  # not given
                kind = inp.type or standard_type(graph.namespace, inp.key)
                inp.queue = "latest" if kind == FRAME else "fifo"


def _matches(published: str, pattern: str) -> bool:
    """Does a Zenoh key expression (with * and **) match a published key?"""
    import zenoh

    try:
        return zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(published))
    except Exception:  # noqa: BLE001
        return False


def _unknown(d: dict, allowed: set, path: tuple, err) -> None:
    for k in d:
        if k not in allowed:
            err(path + (k,), f"unknown field; expected one of: {', '.join(sorted(allowed))}")


def _node_decl(nd: dict, src: dict, namespace: str, err_at, set_src: dict, check_modules: bool,
               where: str) -> NodeDecl | None:
    name = nd["name"]
    here = src[""]
    ok = True

    def bad(fld: str, problem: str, sub: tuple = ()):
        nonlocal ok
        ok = False
        err_at(src.get(fld, here) + sub, problem)

    for k in nd:
        if k not in NODE_FIELDS:
            bad(k, f"unknown field; a node has: {', '.join(sorted(NODE_FIELDS))}")
    run, cmd = nd.get("run"), nd.get("cmd")
    if (run is None) == (cmd is None):
        bad("run" if run is not None else "", f"node {name!r} needs exactly one of run: (a Python module) or cmd: (an executable)")
        return None
    params = nd.get("params") or {}
    if not isinstance(params, dict):
        bad("params", f"expected a mapping of parameter -> value, found {params!r}")
        params = {}
    if run is not None:
        if not isinstance(run, str):
            bad("run", f"expected a Python module name, found {run!r}")
        elif check_modules:
            try:
                _, _, Params = resolve_module(run)
            except Exception as e:  # noqa: BLE001 -- whatever the import raised, it is the user's to see
                bad("run", f"module {run!r} does not import: {type(e).__name__}: {e}")
            else:
                if Params is not None:
                    for pname, problem in check_params(Params, params).items():
                        if (name, pname) in set_src:  # where the node it changes is declared, too
                            err_at(("--set",), f"{problem} (node {name} at {where})", f"{name}.{pname}")
                            ok = False
                        else:
                            psrc = src.get("params", here)
                            bad("params", problem, (pname,) if pname and psrc != ("--set",) else ())
                elif params:
                    bad("params", f"module {run} declares no Params, so it takes no parameters; found {', '.join(params)}")
    else:
        if isinstance(cmd, str):
            cmd = cmd.split()
        if not isinstance(cmd, list) or not cmd or not all(isinstance(c, (str, int, float)) for c in cmd):
            bad("cmd", f"expected an executable and its arguments, found {cmd!r}")
            cmd = None
        else:
            cmd = [str(c) for c in cmd]

    inputs: dict[str, InputSpec] = {}
    raw_in = nd.get("inputs") or {}
    if not isinstance(raw_in, dict):
        bad("inputs", f"expected a mapping of input name -> key, found {raw_in!r}")
        raw_in = {}
    for iname, v in raw_in.items():
        if isinstance(v, str):
            v = {"key": v}
        if not isinstance(v, dict) or not isinstance(v.get("key"), str):
            bad("inputs", f"expected a key or {{key, queue, depth, type}}, found {v!r}", (iname,))
            continue
        for k in v:
            if k not in INPUT_FIELDS:
                bad("inputs", f"unknown field; an input has: {', '.join(sorted(INPUT_FIELDS))}", (iname, k))
        queue = v.get("queue")  # None: by the type (_type_inputs)
        if queue is not None and queue not in ("latest", "fifo"):
            bad("inputs", f"expected latest or fifo, found {queue!r}", (iname, "queue"))
        depth = v.get("depth", 100)
        if not isinstance(depth, int) or isinstance(depth, bool) or depth < 1:
            bad("inputs", f"expected a positive integer, found {depth!r}", (iname, "depth"))
            depth = 100
        if v.get("type") is not None and not _known_type(v["type"]):
            bad("inputs", f"unknown message type {v['type']!r}; known: {FRAME}, {', '.join(sorted(messages.REGISTRY))}", (iname, "type"))
        inputs[iname] = InputSpec(key=full_key(namespace, v["key"]), queue=queue, depth=depth, type=v.get("type"))

    raw_out = nd.get("outputs") or []
    outputs: dict[str, str] = {}
    output_types: dict[str, str | None] = {}
    if isinstance(raw_out, list) and all(isinstance(o, str) for o in raw_out):
        raw_out = {o: o for o in raw_out}
    if isinstance(raw_out, dict) and all(isinstance(v, (str, dict)) for v in raw_out.values()):
        for oname, v in raw_out.items():
            if isinstance(v, str):
                v = {"key": v}
            if not isinstance(v.get("key"), str):
                bad("outputs", f"expected a key or {{key, type}}, found {v!r}", (oname,))
                continue
            for k in v:
                if k not in OUTPUT_FIELDS:
                    bad("outputs", f"unknown field; an output has: {', '.join(sorted(OUTPUT_FIELDS))}", (oname, k))
            if v.get("type") is not None and not _known_type(v["type"]):
                bad("outputs", f"unknown message type {v['type']!r}; known: {FRAME}, {', '.join(sorted(messages.REGISTRY))}",
                    (oname, "type"))
            outputs[oname] = full_key(namespace, v["key"])
            output_types[oname] = v.get("type") or standard_type(namespace, outputs[oname])
    else:
        bad("outputs", f"expected a list of output names or a mapping name -> key, found {raw_out!r}")

    restart = _restart(nd.get("restart", "on-failure"), lambda problem, sub=(): bad("restart", problem, sub))
    env = nd.get("env") or {}
    if not isinstance(env, dict):
        bad("env", f"expected a mapping of variable -> value, found {env!r}")
        env = {}
    hang = nd.get("hang_timeout_s", 1.5)
    if not isinstance(hang, (int, float)) or isinstance(hang, bool) or hang <= 0:
        bad("hang_timeout_s", f"expected a positive number of seconds, found {hang!r}")
        hang = 1.5
    nice = nd.get("nice", 0)
    if not isinstance(nice, int) or isinstance(nice, bool) or not -20 <= nice <= 19:
        bad("nice", f"expected an integer from -20 (highest priority) to 19, found {nice!r}")
        nice = 0
    if not ok:
        return None
    return NodeDecl(name=name, run=run, cmd=cmd, params=params, inputs=inputs, outputs=outputs,
                    output_types=output_types, restart=restart,
                    env={str(k): str(v) for k, v in env.items()}, hang_timeout_s=float(hang),
                    nice=nice, where=where)


def _known_type(name: Any) -> bool:
    return name == FRAME or name in messages.REGISTRY


def _restart(raw: Any, bad) -> RestartPolicy:
    if isinstance(raw, str):
        raw = {"policy": raw}
    if not isinstance(raw, dict):
        bad(f"expected never, on-failure, always or a mapping ({', '.join(sorted(RESTART_FIELDS))}), found {raw!r}")
        return RestartPolicy()
    for k in raw:
        if k not in RESTART_FIELDS:
            bad(f"unknown field; restart has: {', '.join(sorted(RESTART_FIELDS))}", (k,))
    policy = raw.get("policy", "on-failure")
    if policy not in RESTART_POLICIES:
        bad(f"expected one of {', '.join(RESTART_POLICIES)}, found {policy!r}", ("policy",) if len(raw) > 1 else ())
        policy = "on-failure"
    values = {}
    for k, tp in (("max_restarts", int), ("window_s", float), ("backoff_s", float), ("backoff_max_s", float)):
        if k in raw:
            v = raw[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or (tp is int and not isinstance(v, int)) or v < 0:
                bad(f"expected a non-negative {'integer' if tp is int else 'number'}, found {v!r}", (k,))
                continue
            values[k] = tp(v)
    return RestartPolicy(policy=policy, **values)


def add_graph_arguments(ap) -> None:
    """The graph, --profile and --set arguments of every command that loads a graph."""
    ap.add_argument("graph", nargs="?", default="graph.yaml")
    ap.add_argument("--profile", help="a profile of the graph (e.g. vehicle)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override a parameter (or namespace=..., bus.FIELD=...)")


def graph_from_arguments(a) -> Graph | None:
    """The graph those arguments name, its warnings on stderr; None (the errors said) if it is invalid."""
    try:
        g = load_graph(a.graph, a.profile, a.set)
    except ConfigError as e:
        print(e, file=sys.stderr)
        return None
    for w in g.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return g


def check_main(argv: list[str]) -> int:
    """`rowpilot check graph.yaml [--profile P] [--set ...]`: validate without launching."""
    import argparse

    ap = argparse.ArgumentParser(prog="rowpilot check", description="validate a graph.yaml without launching it")
    add_graph_arguments(ap)
    a = ap.parse_args(argv)
    g = graph_from_arguments(a)
    if g is None:
        return 1
    print(f"{a.graph}: ok: {len(g.nodes)} nodes under {g.namespace}"
          + (f" (profile {g.profile})" if g.profile else ""))
    for d in g.nodes:
        what = d.run or " ".join(d.cmd or [])
        print(f"  {d.name:<14} {what}")
    users = (g.bus.secure or {}).get("users")
    if users and not Path(users).exists():
        print(f"  note: the credentials file {users} does not exist yet; launching needs it "
              f"(`rowpilot secrets {a.graph}{' --profile ' + g.profile if g.profile else ''}` makes one)")
    return 0
