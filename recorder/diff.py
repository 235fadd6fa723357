"""`rowpilot diff A.mcap B.mcap [--keys ...]`: where and by how much two recordings differ.

Messages of a key are paired by their source stamp (MCAP publish_time = the message's `stamp_ns`;
the k-th message with one stamp pairs with the k-th of the other file), so that a replay's outputs
meet the live run's ones they stand for (their log times differ: a live recorder logs when it
received, a replay at the recorded input's time) and a dropped or an extra message leaves the rest
paired. A pair is identical when its contents are, except the message counter `seq` (one message
more shifts every later seq) and the fields that measure wall time (WALL_TIME_FIELDS: the same
work takes another time on each run). Frames are compared by the hash of their recorded bytes, and
where those differ by their pixels.

Which keys: those given (`--keys`, patterns relative to any namespace or absolute); else, where a
file is the output of `rowpilot replay --through` (its `replay/graph` message), the outputs of the
nodes it re-ran; else every key but the runtime's bookkeeping (health, logs, launch status).
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
from collections import defaultdict

import numpy as np

from rowpilot.errors import RowpilotError
from rowpilot.recorder.reader import McapReader

# fields that measure wall time: they differ between any two runs and are left out of the comparison
WALL_TIME_FIELDS = {"RowsMsg": ("elapsed_ms",)}
IGNORED_FIELDS = ("seq",)
BOOKKEEPING = ("node/*/health", "node/*/log", "node/*/ack", "launch/**", "replay/**")
REPLAY_INFO = "replay/graph"  # recorder/deterministic.py's REPLAY_INFO_KEY
MAX_FIELDS = 12  # fields printed for the first divergence


@dataclasses.dataclass
class Entry:
    seq: int
    log_time: int
    digest: bytes
    content: object  # decoded JSON (dict) for JSON messages; None for frames and bytes


@dataclasses.dataclass
class KeyDiff:
    key: str
    type_name: str  # rowpilot.type, "frame" or "bytes"
    only_a: int = 0
    only_b: int = 0
    identical: int = 0
    different: int = 0
    publisher: str = ""
    pairs: list = dataclasses.field(default_factory=list)  # (a Entry, b Entry) of every pair
    frame_stats: list = dataclasses.field(default_factory=list)  # per differing frame: (pixels, max, mean)

    @property
    def same(self) -> bool:
        return self.only_a == self.only_b == self.different == 0


@dataclasses.dataclass
class Divergence:
    key: str
    seq: int
    log_time: int
    what: str  # "differs", "only in A", "only in B"
    publisher: str
    fields: list  # (field, value in A, value in B)


@dataclasses.dataclass
class DiffResult:
    a: str
    b: str
    keys: list  # KeyDiff, sorted by key
    first: Divergence | None
    about: dict  # file -> its replay/graph message (what it was replayed through), if any
    sizes: list  # lines: the size of the change per known message type
    silent: list = dataclasses.field(default_factory=list)  # keys compared that neither file has a message of

    @property
    def identical(self) -> bool:
        return all(k.same for k in self.keys)


def _matches(patterns, key: str) -> bool:
    from rowpilot.recorder.replay import key_matches

    return key_matches(tuple(patterns), key)


def _keys_and_about(path: str) -> tuple[set[str], dict | None]:
    """The keys a file holds (derived channels aside) and its replay/graph message, if any."""
    with McapReader(path) as rd:
        chans = [c for c in rd.require_summary().channels.values() if "rowpilot.derived_from" not in c.metadata]
        keys = {c.metadata.get("zenoh.key", c.topic) for c in chans}
        info = {c.topic for c in chans if c.metadata.get("zenoh.key", c.topic).endswith(REPLAY_INFO)}
        about = next((json.loads(bytes(m.data)) for m in rd.messages(None, None, info)), None) if info else None
    return {k for k in keys if not k.endswith(REPLAY_INFO)}, about


def _read(path: str, window, keys: set[str]) -> tuple[dict, dict]:
    """key -> {(publish_time, k): Entry} and key -> type name, for `keys` within the log-time window."""
    start, end = window
    by_key: dict[str, dict] = defaultdict(dict)
    types: dict[str, str] = {}
    with McapReader(path) as rd:
        s = rd.require_summary()
        topics = {c.topic for c in s.channels.values() if "rowpilot.derived_from" not in c.metadata
                  and c.metadata.get("zenoh.key", c.topic) in keys}
        for m in rd.messages(start, end, topics):
            meta = m.channel.metadata
            key = meta.get("zenoh.key", m.channel.topic)
            kind = meta.get("rowpilot.kind", "bytes")
            types.setdefault(key, meta.get("rowpilot.type") or ("frame" if kind == "frame" else kind))
            content = None
            if kind == "json":
                try:
                    content = json.loads(bytes(m.data))
                except ValueError:
                    content = None
            entries = by_key[key]
            k = 0
            while (m.publish_time, k) in entries:
                k += 1
            entries[(m.publish_time, k)] = Entry(m.sequence, m.log_time, hashlib.sha256(m.data).digest(), content)
    return by_key, types


def _comparable(content, type_name: str):
    if not isinstance(content, dict):
        return content
    drop = set(IGNORED_FIELDS) | set(WALL_TIME_FIELDS.get(type_name, ()))
    return {k: v for k, v in content.items() if k not in drop}


def _flatten(v, prefix: str, out: dict) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flatten(x, f"{prefix}.{k}" if prefix else k, out)
    elif isinstance(v, list) and len(v) <= 64:
        out[f"{prefix}.len" if prefix else "len"] = len(v)
        for i, x in enumerate(v):
            _flatten(x, f"{prefix}[{i}]", out)
    else:
        out[prefix] = v


def field_differences(a, b) -> list[tuple[str, object, object]]:
    """(field, value in A, value in B) for every leaf field that differs (lists longer than 64 as one)."""
    fa, fb = {}, {}
    _flatten(a, "", fa)
    _flatten(b, "", fb)
    missing = object()
    out = []
    for k in list(fa) + [k for k in fb if k not in fa]:
        va, vb = fa.get(k, missing), fb.get(k, missing)
        if va != vb:
            out.append((k, "(absent)" if va is missing else va, "(absent)" if vb is missing else vb))
    return out


def _frame(path: str, key: str, log_time: int, seq: int):
    """The pixels of one recorded frame (found by key, log time and sequence)."""
    from rowpilot.messages.camera import unpack_frame
    from rowpilot.recorder.replay import outgoing

    with McapReader(path) as rd:
        topics = {c.topic for c in rd.require_summary().channels.values() if c.metadata.get("zenoh.key", c.topic) == key
                  and "rowpilot.derived_from" not in c.metadata}
        for m in rd.messages(log_time, log_time + 1, topics):
            if m.sequence == seq:
                return unpack_frame(outgoing(m).payload, key).data.copy()
    return None


def pixel_stats(a: np.ndarray | None, b: np.ndarray | None) -> tuple[int, float, float] | None:
    """(pixels that differ, largest |difference|, mean |difference| over those); None if the shapes differ;
    (0, 0, 0) when the pixels are the same."""
    if a is None or b is None or a.shape != b.shape:
        return None
    d = np.abs(a.astype(np.int64) - b.astype(np.int64)) if a.dtype.kind in "ui" else np.abs(a.astype(np.float64) - b)
    px = d.reshape(d.shape[0], d.shape[1], -1).max(axis=2)
    n = int(np.count_nonzero(px))
    return (n, float(px.max()), float(px[px > 0].mean()) if n else 0.0)


def diff_files(a: str, b: str, *, keys=(), window=(None, None), producers: dict | None = None) -> DiffResult:
    """Compare two recordings (see the module's docstring). keys: patterns, or full keys; producers:
    key -> node that published it (else from the files' replay/graph messages)."""
    ka, about_a = _keys_and_about(a)
    kb, about_b = _keys_and_about(b)
    about = {p: x for p, x in ((a, about_a), (b, about_b)) if x is not None}
    pub = {}
    for x in about.values():
        for node, d in x.get("nodes", {}).items():
            for k in d.get("outputs", ()):
                pub.setdefault(k, node)
    pub.update(producers or {})
    every = sorted(ka | kb)
    if keys:
        chosen = [k for k in every if k in keys or _matches(keys, k)]
        chosen += [k for k in keys if k in pub and k not in chosen]  # an output that neither file has
    elif about:
        chosen = sorted({k for x in about.values() for d in x.get("nodes", {}).values() for k in d.get("outputs", ())})
    else:
        chosen = [k for k in every if not _matches(BOOKKEEPING, k)]
    results = []
    candidates = []  # (log_time, key, seq, what, a Entry, b Entry)
    ea, ta = _read(a, window, set(chosen))
    eb, tb = _read(b, window, set(chosen))
    silent = sorted(k for k in set(chosen) if not ea.get(k) and not eb.get(k))  # outputs nobody published
    for key in sorted(set(chosen) - set(silent)):
        type_name = ta.get(key) or tb.get(key) or "?"
        kd = KeyDiff(key, type_name, publisher=pub.get(key, ""))
        A, B = ea.get(key, {}), eb.get(key, {})
        for pk, x in A.items():
            y = B.get(pk)
            if y is None:
                kd.only_a += 1
                candidates.append((x.log_time, key, x.seq, "only in A", x, None))
                continue
            kd.pairs.append((x, y))
            if x.digest == y.digest:
                kd.identical += 1
            elif type_name == "frame":
                st = pixel_stats(_frame(a, key, x.log_time, x.seq), _frame(b, key, y.log_time, y.seq))
                if st is not None and st[0] == 0:
                    kd.identical += 1
                else:
                    kd.different += 1
                    kd.frame_stats.append(st)
                    candidates.append((x.log_time, key, x.seq, "differs", x, y))
            elif _comparable(x.content, type_name) == _comparable(y.content, type_name) and x.content is not None:
                kd.identical += 1
            else:
                kd.different += 1
                candidates.append((x.log_time, key, x.seq, "differs", x, y))
        for pk, y in B.items():
            if pk not in A:
                kd.only_b += 1
                candidates.append((y.log_time, key, y.seq, "only in B", None, y))
        results.append(kd)
    first = None
    if candidates:
        t, key, seq, what, x, y = min(candidates, key=lambda c: (c[0], c[1], c[2]))
        kd = next(k for k in results if k.key == key)
        if what == "differs" and kd.type_name == "frame":
            st = pixel_stats(_frame(a, key, x.log_time, x.seq), _frame(b, key, y.log_time, y.seq))
            fields = [("pixels", "", _frame_line(st))]
        elif what == "differs":
            fields = field_differences(_comparable(x.content, kd.type_name), _comparable(y.content, kd.type_name))
        else:
            fields = []
        first = Divergence(key, seq, t, what, kd.publisher, fields)
    return DiffResult(a, b, results, first, about, change_sizes(results), silent)


def _frame_line(st) -> str:
    if st is None:
        return "a different size or encoding"
    n, mx, mean = st
    return f"{n} pixels differ, largest |difference| {mx:g}, mean {mean:.3g}"


def _rms(v) -> float:
    return math.sqrt(sum(x * x for x in v) / len(v)) if v else 0.0


def _num(d, k):
    v = d.get(k) if isinstance(d, dict) else None
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _deltas(pairs, fa, fb=None):
    out = []
    for x, y in pairs:
        va, vb = fa(x.content), (fb or fa)(y.content)
        if va is not None and vb is not None:
            out.append(vb - va)
    return out


def change_sizes(keys: list[KeyDiff]) -> list[str]:
    """One line per differing key of a known type: how large the change is over the whole run."""
    lines = []
    for kd in keys:
        if kd.same or not kd.pairs:
            continue
        p = kd.pairs
        if kd.type_name == "RowsMsg":
            off = _deltas(p, lambda c: _num(c, "centre_offset_m"))
            hd = _deltas(p, lambda c: _num(c, "centre_heading_rad"))
            lost = sum(1 for x, y in p if (_num(x.content, "centre_offset_m") is None) != (_num(y.content, "centre_offset_m") is None))
            lines.append(f"{kd.key}: centre offset RMS difference {_rms(off):.4f} m, heading RMS difference "
                         f"{math.degrees(_rms(hd)):.3f} deg over {len(off)} pairs with a centre line in both"
                         + (f"; {lost} pairs with a centre line in only one" if lost else ""))
        elif kd.type_name == "State":
            pos = [math.hypot(dx, dy) for dx, dy in zip(_deltas(p, lambda c: _num(c, "x_east_m")),
                                                       _deltas(p, lambda c: _num(c, "y_north_m")))]
            xte = [abs(v) for v in _deltas(p, lambda c: _num(c, "xte_m"))]
            lines.append(f"{kd.key}: position difference RMS {_rms(pos):.4f} m, max {max(pos, default=0):.4f} m; "
                         f"XTE difference RMS {_rms(xte):.4f} m, max {max(xte, default=0):.4f} m ({len(pos)} pairs)")
        elif kd.type_name == "SteerCmd":
            ang = [abs(v) for v in _deltas(p, lambda c: _num(c, "steer_angle_rad"))]
            lines.append(f"{kd.key}: steering angle difference max {math.degrees(max(ang, default=0)):.3f} deg, "
                         f"RMS {math.degrees(_rms(ang)):.3f} deg ({len(ang)} pairs)")
        elif kd.type_name == "BollsMsg":
            lines.append(f"{kd.key}: " + _bolls_line(p))
        elif kd.type_name == "frame":
            stats = [s for s in kd.frame_stats if s is not None]
            odd = len(kd.frame_stats) - len(stats)
            lines.append(f"{kd.key}: {kd.different} of {len(p)} paired frames differ"
                         + (f"; pixels differing per frame max {max(s[0] for s in stats)}, largest |difference| "
                            f"{max(s[1] for s in stats):g}" if stats else "")
                         + (f"; {odd} of another size or encoding" if odd else ""))
    return lines


def _bolls_line(pairs) -> str:
    """Tracks added (ids only B holds), lost (only A), and the height difference of the tracks in both
    (their last height in each file)."""
    def tracks(side):
        last = {}
        for e in side:
            for t in (e.content or {}).get("bolls", ()):
                last[t.get("id")] = t.get("height_above_ground_m")
        return last

    ta, tb = tracks(x for x, _ in pairs), tracks(y for _, y in pairs)
    both = [tb[i] - ta[i] for i in set(ta) & set(tb) if ta[i] is not None and tb[i] is not None]
    return (f"tracks added {len(set(tb) - set(ta))}, lost {len(set(ta) - set(tb))} (of {len(ta)}); height "
            f"difference RMS {_rms(both):.4f} m, max {max((abs(v) for v in both), default=0):.4f} m "
            f"over {len(both)} tracks in both")


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    s = json.dumps(v) if not isinstance(v, str) else v
    return s if len(s) <= 60 else s[:57] + "..."


def format_report(d: DiffResult) -> str:
    from datetime import datetime, timezone

    lines = []
    for tag, path in (("A", d.a), ("B", d.b)):
        x = d.about.get(path)
        how = ""
        if x is not None:
            how = f" (replay of {x.get('recording')} through {x.get('graph')}" + "".join(
                f" --{opt} {v}" for opt, vs in (("profile", [x["profile"]] if x.get("profile") else []),
                                               ("set", x.get("sets", ())), ("swap", x.get("swaps", ()))) for v in vs) + ")"
        lines.append(f"{tag}: {path}{how}")
    w = max([len(k.key) for k in d.keys] + [3])
    lines.append(f"{'key':<{w}}  {'only_A':>6}  {'only_B':>6}  {'identical':>9}  {'different':>9}  publisher")
    for k in d.keys:
        lines.append(f"{k.key:<{w}}  {k.only_a:>6}  {k.only_b:>6}  {k.identical:>9}  {k.different:>9}  {k.publisher or '-'}")
    if d.silent:
        lines.append(f"no message in either file: {', '.join(d.silent)}")
    f = d.first
    if f is not None:
        when = datetime.fromtimestamp(f.log_time / 1e9, tz=timezone.utc).strftime("%H:%M:%S.%f")[:-3]
        lines.append(f"first divergence: {f.key} seq {f.seq} at log time {f.log_time} ({when} UTC), published by "
                     f"{f.publisher or '?'}: {f.what}")
        for name, va, vb in f.fields[:MAX_FIELDS]:
            lines.append(f"  {vb}" if name == "pixels" else f"  {name}: {_short(va)} -> {_short(vb)}")
        if len(f.fields) > MAX_FIELDS:
            lines.append(f"  ... and {len(f.fields) - MAX_FIELDS} more fields")
    lines.extend(d.sizes)
    same = sum(1 for k in d.keys if k.same)
    lines.append(f"summary: keys={len(d.keys)} identical={same} differ={len(d.keys) - same} "
                 f"first_divergence={f'{f.key}@{f.seq}' if f else 'none'}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot diff", description=(
        "Where and by how much two recordings differ (a replay's outputs against the live run's, or two "
        "replays). Exit 0 when identical, 1 when not."))
    ap.add_argument("a", metavar="A.mcap")
    ap.add_argument("b", metavar="B.mcap")
    ap.add_argument("--keys", nargs="+", default=[],
                    help="compare only these keys (patterns, e.g. rows camera/** or rows,state,steer/cmd)")
    a = ap.parse_args(argv)
    keys = tuple(k for item in a.keys for k in item.split(",") if k)
    try:
        d = diff_files(a.a, a.b, keys=keys)
    except RowpilotError as e:
        print(f"rowpilot diff: {e}", file=sys.stderr)
        return 2
    print(format_report(d))
    return 0 if d.identical else 1
