import os
import subprocess
from pathlib import Path
from shutil import which

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """../shared/data beside the checkout; tests that need it skip where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not found: {SHARED_DATA} (the shared/ folder beside the checkout)")
    return SHARED_DATA


def npm_install(folder: Path, module: str) -> str | None:
    """Install a test folder's npm packages (`npm ci` from its package-lock.json) when `module` is
    not in its node_modules yet; why the JS side cannot run here, or None when it can."""
    if which("node") is None or which("npm") is None:
        return "node/npm not installed"
    if not (folder / "node_modules" / module).exists():
        cmd = ["npm", "ci"] if (folder / "package-lock.json").exists() else ["npm", "install"]
        r = subprocess.run(cmd + ["--no-audit", "--no-fund"], cwd=folder, capture_output=True, text=True,
                           timeout=300, env={**os.environ, "npm_config_update_notifier": "false"})
        if r.returncode != 0:
            return f"`{' '.join(cmd)}` in {folder} failed: {r.stderr[-500:]}"
    return None


@pytest.fixture(scope="session")
def npm_packages():
    """need(folder, module): the folder's npm packages installed, or the test skipped saying why."""
    def need(folder: Path, module: str) -> None:
        why = npm_install(folder, module)
        if why:
            pytest.skip(why)
    return need
