"""The wheel installs nodes/, drivers/, recorder/ and sim/ under rowpilot, nothing else at the top; a plain
install (no extra) runs every command of the CLI table."""
import os
import shutil
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    # build from a copy: setuptools leaves a build/ folder behind in the tree it builds
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".git", "build", "dist", "out", "node_modules",
                                                              "*.egg-info", "__pycache__", "*.mcap"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(tmp), str(src)], check=True, capture_output=True, timeout=240)
    return next(tmp.glob("rowpilot-*.whl"))


def test_wheel_puts_everything_under_rowpilot(wheel):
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
    assert {"vehicle", "secure", "stereo", "vehicle-sim", "soybean", "beet", "harvest", "harvest-rapeseed"} <= set(profiles)
    for name in profiles:
        load_graph(path, profile=name)
    stereo = {d.name: d for d in load_graph(path, profile="stereo").nodes}
    assert set(stereo["camera"].outputs) >= {"left", "right"} and "rgb" not in stereo["camera"].outputs
    assert stereo["stereo"].outputs["depth"] == "rover/1/camera/depth"


def test_the_secure_profile_records_everything_but_the_steering_commands():
    # the recorder subscribes by its `keys`, not by declared inputs: unless it is a viewer the hub's
    # access control let it record only the clock and the shared-memory frames
    from rowpilot.acl import acl_for_graph
    from rowpilot.graph import load_graph

    g = load_graph(Path(__file__).resolve().parents[1] / "graph.yaml", profile="secure")
    acl = acl_for_graph(g)
    viewers = next(p for p in acl["policies"] if p["subjects"] == ["viewers"])
    assert "recorder" in next(s for s in acl["subjects"] if s["id"] == "viewers")["usernames"]
    rules = {r["id"]: r for r in acl["rules"]}
    assert {"read-sub", "read-no-sub"} <= set(viewers["rules"])
    assert rules["read-sub"]["key_exprs"] == ["rover/1/**"]
    assert rules["read-no-sub"]["key_exprs"] == ["rover/1/steer/cmd"]
    assert rules["read-no-sub"]["permission"] == "deny"


# -- a plain install ------------------------------------------------------------------------------


def _closure(requirements: list[str], extras: tuple[str, ...] = ()) -> dict[str, metadata.Distribution]:
    """The installed distributions that pip would install for these requirements (markers and extras
    evaluated as pip does), found in this interpreter's environment: name -> distribution."""
    found: dict[str, metadata.Distribution] = {}
    todo = [(Requirement(r), ("",) + extras) for r in requirements]
    done: set[tuple[str, frozenset]] = set()
    while todo:
        req, context = todo.pop()
        if req.marker is not None and not any(req.marker.evaluate({"extra": e}) for e in context):
            continue
        key = (req.name.lower().replace("_", "-"), frozenset(req.extras))
        if key in done:
            continue
        done.add(key)
        dist = metadata.distribution(req.name)  # PackageNotFoundError: the tests' environment lacks it
        found[key[0]] = dist
        todo += [(Requirement(r), ("",) + tuple(req.extras)) for r in dist.requires or ()]
    return found


def _plain_env(root: Path, wheel: Path, extras: tuple[str, ...] = ()) -> Path:
    """A virtual environment holding the wheel and only what its metadata requires (with `extras`).

    Genuinely plain and offline in seconds: no system site-packages; each required distribution's files
    (its RECORD) are symlinked from this interpreter's environment, the versions the tests run with,
    instead of downloaded and unpacked again. What the wheel does not declare cannot be imported.
    Returns the environment's bin/ folder."""
    if not root.exists():
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True, timeout=120)
        py = root / "bin" / "python"
        subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index",
                        "-q", str(wheel)], check=True, capture_output=True, timeout=240)
    py = root / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    ours = next(d for d in metadata.distributions(path=[str(site)]) if d.metadata["Name"] == "rowpilot")
    extras_known = ours.metadata.get_all("Provides-Extra") or []
    assert set(extras) <= set(extras_known), f"the wheel provides extras {extras_known}, not all of {extras}"
    for dist in _closure(ours.requires or [], extras).values():
        base = Path(dist.locate_file(""))
        assert dist.files, f"{dist.metadata['Name']}: installed without a RECORD, cannot be linked"
        for f in dist.files:
            if f.parts[0] == ".." or not (base / f).is_file():
                continue  # scripts outside site-packages; RECORD lines of files not kept
            dst = site / f
            if not dst.exists():
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.symlink(base / f, dst)
    return root / "bin"


def _no_traceback(result: subprocess.CompletedProcess, what: str) -> None:
    assert "Traceback" not in result.stderr + result.stdout, f"{what}:\n{result.stderr[-3000:]}"


@pytest.mark.slow
def test_a_plain_install_runs_every_command(wheel, tmp_path):
    """`pip install rowpilot` with no extra: every command of the CLI table answers --help without a
    traceback (an undeclared import fails here), and `secrets --certs` names the extra it needs in one
    line; with that extra added it makes the certificates."""
    from rowpilot.cli import COMMANDS

    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    bin_dir = _plain_env(tmp_path / "venv", wheel)
    rowpilot = str(bin_dir / "rowpilot")
    probe = subprocess.run([str(bin_dir / "python"), "-c", "import cryptography"], capture_output=True, env=env)
    assert probe.returncode != 0, "the plain environment must not see the tests' environment"
    for words in COMMANDS:
        r = subprocess.run([rowpilot, *words, "--help"], capture_output=True, text=True, timeout=120, env=env,
                           cwd=tmp_path)
        _no_traceback(r, f"rowpilot {' '.join(words)} --help")
        assert r.returncode == 0 and "usage:" in r.stdout, f"rowpilot {' '.join(words)} --help: {r.stderr[-2000:]}"

    shutil.copy(REPO / "graph.yaml", tmp_path / "graph.yaml")
    secrets = [rowpilot, "secrets", "graph.yaml", "--profile", "secure", "--certs", "certs", "--cert",
               "router=127.0.0.1"]
    r = subprocess.run(secrets, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    _no_traceback(r, "rowpilot secrets --certs (plain)")
    assert r.returncode == 2 and "pip install 'rowpilot[secure]'" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "certs").exists() and not (tmp_path / "secrets").exists(), "nothing written before"

    _plain_env(tmp_path / "venv", wheel, extras=("secure",))
    r = subprocess.run(secrets, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    _no_traceback(r, "rowpilot secrets --certs (with the secure extra)")
    assert r.returncode == 0, r.stderr
    assert {"ca.pem", "router.pem", "router.key"} <= {p.name for p in (tmp_path / "certs").iterdir()}
