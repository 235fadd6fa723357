"""Truncated, damaged or foreign files: a clear message naming the file and the offset, no traceback."""
from __future__ import annotations

import os

import pytest

from rowpilot.errors import RecordingError
from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.recover import recover
from rowpilot.recorder.testkit import run_rowpilot, write_sample_recording


@pytest.fixture
def good(tmp_path):
    files, payloads = write_sample_recording(tmp_path / "good.mcap", n=30, chunk_bytes=20_000)
    return files[0], len(payloads)


def _no_traceback(r):
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr


def test_garbage_file_names_file_and_offset_zero(tmp_path):
    bad = tmp_path / "garbage.mcap"
    bad.write_bytes(os.urandom(5000))
    for cmd in (["info", str(bad)], ["replay", str(bad), "--no-progress"], ["recover", str(bad)]):
        r = run_rowpilot(*cmd)
        _no_traceback(r)
        assert r.returncode == 1
        assert f"{bad}: offset 0: not an MCAP file" in r.stderr


def test_empty_and_missing_files(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    r = run_rowpilot("info", str(empty))
    _no_traceback(r)
    assert r.returncode == 1 and "too short for an MCAP file" in r.stderr
    r = run_rowpilot("info", str(tmp_path / "nope.mcap"))
    _no_traceback(r)
    assert r.returncode == 1 and "cannot open" in r.stderr


def test_truncated_file_is_read_by_scan_refused_by_replay_and_recovered(good, tmp_path):
    path, n = good
    data = open(path, "rb").read()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    r = run_rowpilot("info", str(cut))
    _no_traceback(r)
    # scanning stops at the cut record, with its offset
    assert r.returncode == 1 and str(cut) in r.stderr and "offset" in r.stderr and "truncated" in r.stderr
    r = run_rowpilot("replay", str(cut), "--no-progress")
    _no_traceback(r)
    assert r.returncode == 1 and f"{cut}: offset {len(data[: int(len(data) * 0.6)])}: no footer" in r.stderr
    res = recover(str(cut), str(tmp_path / "fixed.mcap"))
    assert 0 < res.messages < n + 30  # main + derived channels, minus the lost tail
    with McapReader(res.output) as rd:
        assert sum(1 for _ in rd.messages()) == res.messages


def test_damaged_chunk_gives_its_offset_and_recover_skips_it(good, tmp_path):
    path, _ = good
    with McapReader(path) as rd:
        chunk = rd.summary().chunk_indexes[1]
    data = bytearray(open(path, "rb").read())
    p = chunk.chunk_start_offset + chunk.chunk_length - 10  # inside the compressed records
    data[p] ^= 0xFF
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with McapReader(bad) as rd:
        with pytest.raises(RecordingError, match=rf"{bad}: offset {chunk.chunk_start_offset}: "):
            list(rd.messages())
    r = run_rowpilot("info", "--scan", str(bad))
    _no_traceback(r)
    assert r.returncode == 1 and f"offset {chunk.chunk_start_offset}" in r.stderr
    res = recover(str(bad), str(tmp_path / "fixed.mcap"))
    assert res.skipped_chunks == 1


def test_record_to_an_unwritable_file_says_so_at_once():
    r = run_rowpilot("record", "-o", "/dev/full", "--connect", "tcp/127.0.0.1:9", timeout=30)  # ENOSPC on write
    _no_traceback(r)
    assert r.returncode == 1 and "/dev/full: cannot write (No space left on device)" in r.stderr
