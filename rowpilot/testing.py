"""Helpers for tests that run real graphs: a launched graph in a subprocess, and a bus probe.

    with launch_graph(GRAPH_YAML, tmp_path) as g:       # `rowpilot launch` on a free hub port
        probe = BusProbe(g.hub, g.namespace, ["count"])
        msg = probe.wait("count", timeout_s=10)           # a deadline, never a fixed sleep
"""
from __future__ import annotations

import collections
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import msgspec
import yaml

from rowpilot.bus import BusConfig, free_port, open_session
from rowpilot.keys import full_key
from rowpilot.node import Node

__all__ = ["free_port", "launch_graph", "LaunchedGraph", "BusProbe", "Inbox", "decode_json"]


class LaunchedGraph:
    def __init__(self, proc: subprocess.Popen, hub: str, namespace: str, path: Path, log: Path):
        self.proc, self.hub, self.namespace, self.path, self.log_path = proc, hub, namespace, path, log

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_output(self, text: str, timeout_s: float = 20.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            out = self.output()
            if text in out:
                return out
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise TimeoutError(f"{text!r} not in the launcher's output within {timeout_s} s:\n{self.output()[-3000:]}")

    @contextlib.contextmanager
    def explained(self):
        """A TimeoutError inside (a probe's wait) fails the test with the launcher's last output."""
        try:
            yield
        except TimeoutError as e:
            raise AssertionError(f"{e}; launcher output:\n{self.output()[-3000:]}") from None

    def stop(self, sig=signal.SIGINT, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.proc.wait(timeout_s)


class launch_graph:
    """Context manager: write `yaml_text` to tmp_path/graph.yaml with a free hub port and launch it.
    pythonpath: folders put before PYTHONPATH for the launcher and its nodes (a test's own node
    modules, such as a scene source beside the test)."""

    def __init__(self, yaml_text: str, tmp_path: Path, *args: str, name: str = "graph.yaml",
                 pythonpath: Sequence[Path | str] = ()):
        self.data = yaml.safe_load(yaml_text)
        self.tmp_path, self.args, self.name = Path(tmp_path), args, name
        self.pythonpath = [str(p) for p in pythonpath]

    def __enter__(self) -> LaunchedGraph:
        hub = f"tcp/127.0.0.1:{free_port()}"
        self.data.setdefault("bus", {})["hub"] = hub
        path = self.tmp_path / self.name
        path.write_text(yaml.safe_dump(self.data, sort_keys=False))
        log = self.tmp_path / (self.name + ".log")
        out = open(log, "wb")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        if self.pythonpath:
            env["PYTHONPATH"] = os.pathsep.join([*self.pythonpath, os.environ.get("PYTHONPATH", "")])
        proc = subprocess.Popen([sys.executable, "-m", "rowpilot.cli", "launch", str(path), *self.args],
                                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
        out.close()
        self.graph = LaunchedGraph(proc, hub, self.data.get("namespace", "rover/1"), path, log)
        return self.graph

    def __exit__(self, *exc) -> None:
        p = self.graph.proc
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


class BusProbe:
    """A Zenoh peer on a graph's hub that collects what arrives on some keys (relative to namespace)."""

    def __init__(self, hub: str, namespace: str, keys: list[str], decode: bool = True):
        self.session = open_session(BusConfig(hub=hub))
        self.namespace = namespace
        self.received: dict[str, list] = collections.defaultdict(list)
        self._cond = threading.Condition()
        self._subs = []
        for k in keys:
            self._subs.append(self.session.declare_subscriber(full_key(namespace, k), self._on(k, decode)))

    def _on(self, key: str, decode: bool):
        def cb(sample):
            value = sample.payload.to_bytes()
            if decode:
                try:
                    value = Node._decode(sample, str(sample.key_expr), None)
                except Exception as e:  # noqa: BLE001 -- a test looks at what arrived, good or bad
                    value = e
            with self._cond:
                self.received[key].append(value)
                self._cond.notify_all()
        return cb

    def wait(self, key: str, timeout_s: float = 10.0, count: int = 1, where=None):
        """The count-th message on key (matching `where(msg)` if given); TimeoutError at the deadline."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                got = [m for m in self.received[key] if where is None or where(m)]
                if len(got) >= count:
                    return got[count - 1]
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{count} message(s) on {key} not received within {timeout_s} s "
                                       f"(got {len(got)})")
                self._cond.wait(min(left, 0.1))

    def publisher(self, key: str):
        return self.session.declare_publisher(full_key(self.namespace, key))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Inbox:
    """A Zenoh subscriber callback that keeps what each sample carries (by default its key and
    payload) and waits for a count of them: `session.declare_subscriber(key, inbox)`."""

    def __init__(self, keep=lambda s: (str(s.key_expr), s.payload.to_bytes())):
        self.got: list = []
        self.keep = keep
        self.cond = threading.Condition()

    def __call__(self, sample) -> None:
        with self.cond:
            self.got.append(self.keep(sample))
            self.cond.notify_all()

    def wait(self, n: int = 1, timeout_s: float = 5.0) -> bool:
        """True once n samples are in, False at the deadline."""
        end = time.monotonic() + timeout_s
        with self.cond:
            while len(self.got) < n and time.monotonic() < end:
                self.cond.wait(0.05)
            return len(self.got) >= n


def decode_json(data: bytes, cls):
    return msgspec.json.decode(data, type=cls)
