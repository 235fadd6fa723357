"""Fixtures of the recorder tests (helpers are in rowpilot.recorder.testkit; this suite runs with
--import-mode=importlib, so test modules do not import each other)."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from rowpilot.bus import BusConfig, open_session
from rowpilot.recorder.testkit import free_port

JS_DIR = Path(__file__).resolve().parent / "js"


@pytest.fixture
def hub():
    """(endpoint, session): the test process is the graph's hub."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(BusConfig(hub=endpoint), hub=True)
    yield endpoint, session
    session.close()


def node_available() -> str | None:
    """Why the JS reader check cannot run here, or None when it can (installs the npm packages)."""
    from shutil import which

    if which("node") is None or which("npm") is None:
        return "node/npm not installed"
    if not (JS_DIR / "node_modules" / "@mcap" / "core").exists():
        cmd = ["npm", "ci"] if (JS_DIR / "package-lock.json").exists() else ["npm", "install"]
        r = subprocess.run(cmd + ["--no-audit", "--no-fund"], cwd=JS_DIR, capture_output=True, text=True,
                           timeout=300, env={**os.environ, "npm_config_update_notifier": "false"})
        if r.returncode != 0:
            return f"`{' '.join(cmd)}` in {JS_DIR} failed: {r.stderr[-500:]}"
    return None


@pytest.fixture(scope="session")
def js_check():
    """The command line of the independent reader check, or a skip saying why it cannot run."""
    why = node_available()
    if why:
        pytest.skip(why)
    return ["node", str(JS_DIR / "check.mjs")]
