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
    for package in ("nodes", "drivers", "recorder", "sim"):
        assert f"rowpilot/{package}/__init__.py" in names
    assert "rowpilot/drivers/demo/source.py" in names
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "rowpilot = rowpilot.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()
