"""Memory stays bounded while recording: what the recorder holds does not grow with the messages it
has written, once a split has reset the per-file indexes (bench/record_hour.py measures the RSS
over a simulated hour of the default graph's traffic)."""
from __future__ import annotations

import gc
import os
import tracemalloc

import numpy as np

from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.testkit import T0, push_traffic, synthetic_streams
from rowpilot.recorder.writer import Recorder, RecorderParams

STEP_S = 10  # simulated seconds between two measurements (one split of the main test)


def traced(tmp_path, split_s: float, steps: int = 4):
    """Python's traced memory (bytes) after each STEP_S simulated seconds of the synthetic
    default-graph-like traffic (~137 messages/s, frames and JSON), relative to a first 10 s of
    warm-up; and the messages of each step, the recorder, the closed files' message counts."""
    # deterministic: chunks close by log time only, never by the wall clock, so what is in flight at
    # each measurement (the last half second's chunk) is the same every step and on every machine;
    # with wall-clock flushing a sample caught a chunk in flight (+80 kB) or not by thread timing
    rec = Recorder(RecorderParams(output=str(tmp_path / "m.mcap"), split_s=split_s, deterministic=True)).start()
    streams = synthetic_streams()
    push_traffic(rec, streams, T0, 10)
    closed: dict[str, int] = {}

    def check_and_delete(_done):  # as a long recording would be archived: each closed file goes
        for f in rec.files[:-1]:
            if f not in closed:
                with McapReader(f) as rd:
                    s = rd.require_summary()
                    closed[f] = s.statistics.message_count
                    assert s.statistics.message_end_time - s.statistics.message_start_time < split_s * 1e9
                os.remove(f)

    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        mem, counts = [], []
        for k in range(steps):
            n = push_traffic(rec, streams, T0, STEP_S, start_s=10 + STEP_S * k,
                             on_second=check_and_delete if split_s else None)
            gc.collect()
            mem.append(tracemalloc.get_traced_memory()[0] - base)
            counts.append(n)
    finally:
        tracemalloc.stop()
    rec.stop()
    return mem, counts, rec, closed


def test_recorder_memory_does_not_grow_with_messages_across_splits(tmp_path):
    mem, counts, rec, closed = traced(tmp_path, split_s=10.0, steps=9)
    assert sum(counts) > 12_000 and rec.dropped == 0 and not rec.errors, rec.last_error
    # split by log time: 100 simulated s in 10 s files, each closed one complete and readable
    assert len(rec.files) == 10 and len(closed) == 9
    # each step is ~1 370 messages and one split. Measured: the floor grows +1 to +2 kB a step (a
    # file name and its summary's leftovers: ~1 kB a split), and any measurement may catch one
    # chunk in flight (+80 kB), so the samples are bimodal: compare the floors of the first and
    # the last three. A leak of 4 bytes a message would raise the floor +5.5 kB a step, 33 kB here.
    floor_growth = min(mem[-3:]) - min(mem[:3])
    assert floor_growth < 18_000, f"Python memory's floor grew {floor_growth / 1e3:.1f} kB over {len(mem) - 3} steps of {STEP_S} s: {mem}"
    assert max(mem) - mem[0] < 120_000, mem


def test_without_splits_the_per_file_indexes_grow_and_the_bound_sees_it(tmp_path):
    # the control: the same traffic into one file, whose chunk index lives until the file closes
    # (measured +50 kB a step); per-file indexes are fine only because a split resets them
    mem, _, rec, _ = traced(tmp_path, split_s=0.0, steps=4)
    assert len(rec.files) == 1
    assert np.median(np.diff(mem)) > 25_000, mem
