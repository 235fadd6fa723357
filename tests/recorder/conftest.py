"""Fixtures of the recorder tests (helpers are in rowpilot.recorder.testkit; this suite runs with
--import-mode=importlib, so test modules do not import each other)."""
from __future__ import annotations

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


@pytest.fixture(scope="session")
def js_check(npm_packages):
    """The command line of the independent reader check, or a skip saying why it cannot run."""
    npm_packages(JS_DIR, "@mcap/core")
    return ["node", str(JS_DIR / "check.mjs")]
