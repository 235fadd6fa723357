"""The wheel installs nodes/, drivers/, recorder/ and sim/ under rowpilot, nothing else at the top."""
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_wheel_puts_everything_under_rowpilot(tmp_path):
    # build from a copy: setuptools leaves a build/ folder behind in the tree it builds
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".git", "build", "dist", "out", "node_modules",
                                                              "*.egg-info", "__pycache__", "*.mcap"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(tmp_path), str(src)], check=True, capture_output=True, timeout=240)
    wheel = next(tmp_path.glob("rowpilot-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"rowpilot"}
    for package in ("nodes", "drivers", "recorder", "sim", "evals"):
        assert f"rowpilot/{package}/__init__.py" in names
    assert "rowpilot/drivers/demo/source.py" in names
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "rowpilot = rowpilot.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()


def test_every_profile_of_the_default_graph_loads_and_checks_its_nodes_params():
    """`rowpilot launch graph.yaml --profile P` must get past validation for each profile it documents."""
    import yaml

    from rowpilot.graph import load_graph  # validates every node's params against its Params dataclass

    path = Path(__file__).resolve().parents[1] / "graph.yaml"
    profiles = yaml.safe_load(path.read_text())["profiles"]
    assert {"vehicle", "secure", "stereo"} <= set(profiles)
    for name in profiles:
        load_graph(path, profile=name)
    stereo = {d.name: d for d in load_graph(path, profile="stereo").nodes}
    assert set(stereo["camera"].outputs) >= {"left", "right"} and "rgb" not in stereo["camera"].outputs
    assert stereo["stereo"].outputs["depth"] == "rover/1/camera/depth"


def test_the_secure_profile_records_everything_but_the_steering_commands():
    # the recorder subscribes by its `keys`, not by declared inputs: unless it is a viewer the hub's
    # access control let it record only the clock and the shared-memory frames
    from rowpilot import security
    from rowpilot.graph import load_graph

    g = load_graph(Path(__file__).resolve().parents[1] / "graph.yaml", profile="secure")
    acl = security.acl_for_graph(g)
    viewers = next(p for p in acl["policies"] if p["subjects"] == ["viewers"])
    assert "recorder" in next(s for s in acl["subjects"] if s["id"] == "viewers")["usernames"]
    rules = {r["id"]: r for r in acl["rules"]}
    assert {"read-sub", "read-no-sub"} <= set(viewers["rules"])
    assert rules["read-sub"]["key_exprs"] == ["rover/1/**"]
    assert rules["read-no-sub"]["key_exprs"] == ["rover/1/steer/cmd"]
    assert rules["read-no-sub"]["permission"] == "deny"
