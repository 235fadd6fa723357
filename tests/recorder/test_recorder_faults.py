"""The recorder under faults (issue 20): it never truncates a file, and a full disk is said, not hidden."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import pytest

from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.writer import Recorder, RecorderParams
from rowpilot.testing import BusProbe, free_port, launch_graph


def _record(params: RecorderParams, n: int = 5) -> list[str]:
    rec = Recorder(params).start()
    for k in range(n):
        rec.put("rover/1/x", "application/octet-stream", b"x" * 100, 1_000_000_000 + k)
    return rec.stop()


def test_each_start_takes_the_next_free_name_and_leaves_earlier_files_untouched(tmp_path):
    split = RecorderParams(output=str(tmp_path / "session.mcap"), split_s=600)
    first = _record(split)
    before = (tmp_path / "session_000.mcap").read_bytes()
    second = _record(split)  # a restarted recorder, or the next launch
    assert first == [str(tmp_path / "session_000.mcap")] and second == [str(tmp_path / "session_001.mcap")]
    assert (tmp_path / "session_000.mcap").read_bytes() == before
    single = RecorderParams(output=str(tmp_path / "field.mcap"))
    assert _record(single) == [str(tmp_path / "field.mcap")]
    assert _record(single) == [str(tmp_path / "field_001.mcap")]
    with McapReader(tmp_path / "field.mcap") as rd:
        assert rd.require_summary().statistics.message_count == 5


def test_a_recorder_that_cannot_write_says_so_in_health_and_the_launchers_exit_code(tmp_path, demo_graph):
    """/dev/full: the kernel answers every write with ENOSPC (a real full disk, no mock)."""
    graph = demo_graph({"output": "/dev/full", "keys": ["rover/1/**"]})
    with launch_graph(graph, tmp_path) as g:
        with BusProbe(g.hub, g.namespace, ["count", "node/recorder/health"]) as probe:
            h = probe.wait("node/recorder/health", timeout_s=30, where=lambda h: h.state == "error")
            assert h.errors == 1 and "/dev/full: cannot record (No space left on device)" in h.last_error
            n = len(probe.received["count"])
            probe.wait("count", timeout_s=10, count=n + 10)  # the graph drives on
        rc = g.stop()
    text = g.output()
    assert rc == 1, text[-3000:]
    assert "failed: recorder" in text
    assert text.count("No space left on device") == 1, text[-3000:]  # said once


def _can_mount_tmpfs(tmp_path) -> bool:
    if shutil.which("unshare") is None:
        return False
    d = tmp_path / "probe"
    d.mkdir()
    r = subprocess.run(["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o size=64k tmpfs {d}"],
                       capture_output=True)
    return r.returncode == 0


@pytest.mark.slow
def test_a_full_disk_in_a_running_graph_is_an_error_in_health_and_the_exit_code(tmp_path, demo_graph):
    """A real full file system (an 8 kB tmpfs in a private mount namespace), the real launcher."""
    if not _can_mount_tmpfs(tmp_path):
        pytest.skip("needs `unshare -rm` and a tmpfs mount (user namespaces) for a real full disk")
    disk = tmp_path / "disk"
    disk.mkdir()
    hub = f"tcp/127.0.0.1:{free_port()}"
    graph = tmp_path / "graph.yaml"
    graph.write_text(demo_graph({"output": f"{disk}/session.mcap", "keys": ["rover/1/**"], "json_codec": "none",
                                 "flush_s": 0.1}, rate_hz=200.0, bus={"hub": hub}))
    log = tmp_path / "launch.log"
    cmd = (f"mount -t tmpfs -o size=8k tmpfs {disk} && exec {sys.executable} -m rowpilot.cli launch {graph} "
           f"--duration 25")
    with open(log, "wb") as out:
        proc = subprocess.Popen(["unshare", "-rm", "sh", "-c", cmd], stdout=out, stderr=subprocess.STDOUT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        with BusProbe(hub, "rover/1", ["count", "node/recorder/health"]) as probe:
            h = probe.wait("node/recorder/health", timeout_s=60, where=lambda h: h.state == "error")
            assert h.errors >= 1 and "No space left on device" in h.last_error
            n = len(probe.received["count"])
            probe.wait("count", timeout_s=10, count=n + 50)  # the graph drives on
            proc.send_signal(2)
        rc = proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text(errors="replace")
    assert rc == 1, text[-3000:]
    assert "failed: recorder" in text
    assert text.count("cannot write (No space left on device)") <= 3  # said once (log + final line), not per sample
