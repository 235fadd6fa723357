"""Where evaluations live (issue 22): no node, driver, recorder, simulator or runtime module imports
an evaluation (rowpilot.evals) or a benchmark (bench/), and no evaluation imports a benchmark."""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PRODUCT = ("nodes", "drivers", "recorder", "sim", "rowpilot")


def imported(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import in a file (`from a import b`: a and a.b)."""
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            out += [(n.lineno, a.name) for a in n.names]
        elif isinstance(n, ast.ImportFrom) and n.module and n.level == 0:
            out += [(n.lineno, n.module)] + [(n.lineno, f"{n.module}.{a.name}") for a in n.names]
    return out


def offending(folders, bad) -> list[str]:
    found = []
    for folder in folders:
        for path in sorted((REPO / folder).rglob("*.py")):
            for line, mod in imported(path):
                if bad(mod):
                    found.append(f"{path.relative_to(REPO)}:{line}: imports {mod}")
    return found


def is_eval(mod: str) -> bool:
    return mod == "rowpilot.evals" or mod.startswith("rowpilot.evals.")


def is_bench(mod: str) -> bool:
    return mod == "bench" or mod.startswith("bench.")


def test_no_product_module_imports_an_evaluation_or_a_benchmark():
    found = offending(PRODUCT, lambda m: is_eval(m) or is_bench(m))
    assert not found, "\n".join(found)


def test_no_evaluation_imports_a_benchmark():
    found = offending(("evals",), is_bench)
    assert not found, "\n".join(found)


def test_the_checks_see_an_import_of_an_evaluation(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import os\nfrom rowpilot.evals.common import headland_rig\n")
    assert [m for _, m in imported(f) if is_eval(m)] == ["rowpilot.evals.common", "rowpilot.evals.common.headland_rig"]
