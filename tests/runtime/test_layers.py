"""The runtime core's layering, read from its source (ast, nothing imported).

The core is every module `rowpilot/*.py`. Its imports, the lazy ones inside functions included (an
import inside a function is still a dependency, only a later one), must form no circle, and no core
module may import a layer above the core: rowpilot.nodes, .drivers, .recorder, .sim, .evals, .swarm.
"""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2] / "rowpilot"
HIGHER = ("rowpilot.nodes", "rowpilot.drivers", "rowpilot.recorder", "rowpilot.sim", "rowpilot.evals",
          "rowpilot.swarm")


def core_modules(root: Path = ROOT) -> dict[str, Path]:
    return {f"rowpilot.{p.stem}": p for p in sorted(root.glob("*.py")) if p.stem != "__init__"}


def imports_of(path: Path, package: str = "rowpilot") -> list[tuple[str, int]]:
    """(module imported, line) for every import statement of a file. `from rowpilot import x` names
    module rowpilot.x when x is a module; a relative import is resolved against `package`."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1] + ([base] if base else []))
            out.append((base, node.lineno))
            out += [(f"{base}.{a.name}", node.lineno) for a in node.names]
    return out


def import_graph(root: Path = ROOT) -> tuple[dict[str, dict[str, int]], list[str]]:
    """({core module: {core module it imports: line}}, ["file:line: imports higher.layer", ...])."""
    mods = core_modules(root)
    edges: dict[str, dict[str, int]] = {m: {} for m in mods}
    higher, seen = [], set()
    for m, path in mods.items():
        for name, line in imports_of(path):
            if name in mods and name != m:
                edges[m].setdefault(name, line)
            top = next((h for h in HIGHER if name == h or name.startswith(h + ".")), None)
            if top is not None and (path, line) not in seen:  # `from x import y`: x, not x.y too
                seen.add((path, line))
                higher.append(f"{path.relative_to(root.parent)}:{line}: imports {name} ({top} is above the core)")
    return edges, sorted(higher)


def circles(edges: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return sorted(found)


def describe(comp: list[str], edges: dict[str, dict[str, int]]) -> str:
    inside = [f"{a.split('.')[-1]}.py:{line} -> {b}" for a in comp for b, line in sorted(edges[a].items()) if b in comp]
    return f"{', '.join(comp)}: " + "; ".join(inside)


def test_core_modules_import_each_other_without_a_circle():
    edges, _ = import_graph()
    found = circles(edges)
    assert not found, "import circles in the runtime core:\n" + "\n".join(describe(c, edges) for c in found)


def test_core_imports_no_layer_above_it():
    _, higher = import_graph()
    assert not higher, "the runtime core imports a higher layer:\n" + "\n".join(higher)


def test_the_checks_see_a_circle_and_a_higher_import(tmp_path):
    """The two checks above fail on a tree that has what they look for (a lazy import included)."""
    (tmp_path / "a.py").write_text("from rowpilot.b import x\n")
    (tmp_path / "b.py").write_text("def f():\n    from rowpilot import a\n")
    (tmp_path / "c.py").write_text("import rowpilot.recorder.lockstep\n")
    edges, higher = import_graph(tmp_path)
    assert circles(edges) == [["rowpilot.a", "rowpilot.b"]]
    assert higher == [f"{tmp_path.name}/c.py:1: imports rowpilot.recorder.lockstep (rowpilot.recorder is above the core)"]
