"""What the benchmarks that launch the graph as a user does share (bench/graph.py, bench/startup.py):
whether the graph's hub is up, the CPU seconds of a process, and stopping the launcher.

Not a benchmark itself; the two import it from their own folder (`python bench/x.py` puts bench/ on
the path; tests/test_bench_graph.py loads bench/graph.py by file, which puts it there too).
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process (all its threads) so far."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) * TICK_S


def hub_up(port: int) -> bool:
    """Whether something accepts TCP connections on 127.0.0.1:port (the graph's hub)."""
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
        return True
    except OSError:
        return False


def stop(proc: subprocess.Popen, wait_s: float = 20.0) -> None:
    """Stop a launcher started in a session of its own (start_new_session=True) as Ctrl-C does: SIGINT
    to its process group, SIGKILL to it after `wait_s`."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(wait_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
