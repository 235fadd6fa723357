"""On-disk cache of what the simulator builds before its first frame: fields and first patches.

Building the default graph's cotton field takes 0.8 CPU s in each of the four simulated drivers and
the camera's first patch 1.5 s more; loaded from here they take a few milliseconds. Entries live in
`$XDG_CACHE_HOME/rowpilot/sim` (default `~/.cache/rowpilot/sim`), one pickle each, named by a hash
of everything the value is built from: what the caller gives as the key (a field's kind, seed,
difficulty, crop and overrides; a patch's field, texel and window) and `version()`, a hash of the
source of every module of `rowpilot.sim` and of numpy's and OpenCV's versions, so that any change
to the code that builds them builds new entries instead of reading stale ones. A cached value is
the very object that was built (same arrays, same bytes rendered).

Processes that start together may build the same entry: each writes a temporary file and renames
it into place, so a reader sees a whole entry or none. Entries of another version (older code) are
removed when a new entry is stored, and beyond `MAX_BYTES` in all the least recently used. A cache that cannot be read or written (a read-only home) is
no error: the value is built as without it.
"""
from __future__ import annotations

import functools
import hashlib
import os
import pickle
import tempfile
from pathlib import Path

MAX_BYTES = 1_000_000_000   # the default graph's entries take 90 MB, a 1280x720 camera's patch 80 MB


def cache_dir() -> Path:
    """Where the entries live: $XDG_CACHE_HOME/rowpilot/sim, by default ~/.cache/rowpilot/sim."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rowpilot" / "sim"


@functools.cache
def version() -> str:
    """Hash of the simulator's source and of the libraries whose results it stores."""
    import cv2
    import numpy as np

    h = hashlib.sha256(f"numpy {np.__version__} opencv {cv2.__version__}".encode())
    for p in sorted(Path(__file__).resolve().parent.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _path(kind: str, key: tuple, folder: Path | None) -> Path:
    digest = hashlib.sha256(repr((version(), kind, key)).encode()).hexdigest()[:24]
    return (folder or cache_dir()) / f"{version()}-{kind}-{digest}.pkl"


def load(kind: str, key: tuple, folder: Path | None = None):
    """The value stored under (kind, key), or None."""
    path = _path(kind, key, folder)
    try:
        with open(path, "rb") as f:
            value = pickle.load(f)
        os.utime(path)   # recently used: pruned last
        return value
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError):
        return None


def store(kind: str, key: tuple, value, folder: Path | None = None) -> Path | None:
    """Store value under (kind, key) (atomically: a temporary file renamed into place); the path,
    or None if the cache cannot be written."""
    path = _path(kind, key, folder)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
        _prune(path.parent)
        return path
    except OSError:
        return None


def _prune(folder: Path) -> None:
    entries = []
    for p in folder.glob("*.pkl"):
        try:
            if not p.name.startswith(version() + "-"):
                p.unlink()   # built by other code: never read again
                continue
            st = p.stat()
        except OSError:
            continue
        entries.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in entries)
    for _, size, p in sorted(entries):
        if total <= MAX_BYTES:
            break
        try:
            p.unlink()
        except OSError:
            pass
        total -= size
