"""Fixtures of the recorder tests (helpers are in rowpilot.recorder.testkit; this suite runs with
--import-mode=importlib, so test modules do not import each other)."""
from __future__ import annotations

import time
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


@pytest.fixture
def record_live(hub):
    """record_live(out, *args): `rowpilot record -o out *args` of the hub while the test sources
    publish 60 camera frames at 30 Hz (2 s); checks it exits 0 and returns the Sources (what they sent)."""
    from rowpilot.recorder.testkit import Sources, rowpilot, stop, wait_recorder_ready

    endpoint, session = hub

    def record(out, *args: str):
        rec = rowpilot("record", "-o", str(out), "--connect", endpoint, *args)
        try:
            wait_recorder_ready(session)
            src = Sources(session)
            src.run(60, rate_hz=30.0)
            time.sleep(0.3)
        finally:
            rc, _, err = stop(rec)
        assert rc == 0, err
        return src
    return record


@pytest.fixture
def replay_fast(hub):
    """replay_fast(path, n): `rowpilot replay --rate 0` of a file onto the hub; the (key, encoding,
    payload) samples of rover/1/** a subscriber got, once n have arrived and the replay exited 0."""
    from rowpilot.recorder.testkit import Collector, rowpilot

    endpoint, session = hub

    def replay(path, n: int) -> list[tuple[str, str, bytes]]:
        got = Collector(session, "rover/1/**")
        try:
            rp = rowpilot("replay", str(path), "--rate", "0", "--connect", endpoint, "--wait-subscribers", "10",
                          "--no-progress")
            assert got.wait(n, 30.0), f"replay delivered {len(got.samples)} of {n}"
            _, err = rp.communicate(timeout=30)
            assert rp.returncode == 0, err
        finally:
            got.close()
        return got.samples
    return replay


@pytest.fixture
def demo_graph():
    """demo_graph(recorder_params, rate_hz=20.0, **top): graph.yaml text of the demo source counting on
    rover/1/count at rate_hz and the recorder node with recorder_params; top: more top-level keys (bus)."""
    def graph(recorder_params: dict, rate_hz: float = 20.0, **top) -> str:
        import yaml

        return yaml.safe_dump({"namespace": "rover/1", **top, "nodes": [
            {"name": "source", "run": "rowpilot.drivers.demo.source", "params": {"rate_hz": rate_hz},
             "outputs": ["count"]},
            {"name": "recorder", "run": "rowpilot.recorder", "params": recorder_params}]}, sort_keys=False)
    return graph


@pytest.fixture(scope="session")
def js_check(npm_packages):
    """The command line of the independent reader check, or a skip saying why it cannot run."""
    npm_packages(JS_DIR, "@mcap/core")
    return ["node", str(JS_DIR / "check.mjs")]
