"""docs/tutorial-node.md as written: its files cut out of the page, its tests run, its graph checked."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "tutorial-node.md"


def marked_blocks(marker: str) -> dict[str, str]:
    """The fenced code blocks that follow a `<!-- MARKER: NAME -->` line, by NAME."""
    pattern = rf"<!-- {marker}: (\S+) -->\n```\w*\n(.*?)\n```"
    return {name: body + "\n" for name, body in re.findall(pattern, PAGE.read_text(), flags=re.S)}


@pytest.fixture(scope="module")
def tutorial(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("tutorial")
    files = marked_blocks("file")
    assert {"ridge/detect.py", "ridge/node.py", "ridge/messages.py", "test_ridge.py", "ridge_zenoh.py"} <= set(files)
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    (root / "ridge" / "__init__.py").touch()
    return root


def run_in(root: Path, *argv: str, timeout_s: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([sys.executable, *argv], cwd=root, env=env, capture_output=True, text=True,
                          timeout=timeout_s)


def test_the_tutorials_algorithm_tests_pass(tutorial):
    r = run_in(tutorial, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_ridge.py", "-m", "not slow")
    assert r.returncode == 0 and "3 passed" in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]


@pytest.mark.slow
def test_the_tutorials_node_and_its_plain_zenoh_twin_run_in_real_graphs(tutorial):
    r = run_in(tutorial, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_ridge.py", "-m", "slow")
    assert r.returncode == 0 and "2 passed" in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]


def test_the_tutorials_graph_checks(tutorial):
    # the page's rows entry in place of the default graph's, as the page tells the reader to do
    graph = yaml.safe_load((REPO / "graph.yaml").read_text())
    (entry,) = yaml.safe_load(marked_blocks("node")["rows"])
    graph["nodes"] = [entry if n["name"] == "rows" else n for n in graph["nodes"]]
    (tutorial / "my-graph.yaml").write_text(yaml.safe_dump(graph, sort_keys=False))
    r = run_in(tutorial, "-m", "rowpilot.cli", "check", "my-graph.yaml", timeout_s=60)
    assert r.returncode == 0 and "ok" in r.stdout, r.stdout + r.stderr
