"""What the three sim drivers share: the field spec in their params, and pty links for serial.

Each driver process builds the same field from the same (kind, seed, difficulty, crop) — a field is
deterministic — so the world is shared without shipping it over the bus; the vehicle's state travels
on `sim/pose`.
"""
from __future__ import annotations

import os
from pathlib import Path

from rowpilot.errors import ConfigError, DeviceError
from rowpilot.sim.field import Field, make_field
from rowpilot.sim.gnss import Degradation, PtyPort

_FIELDS: dict = {}


def field_from(kind: str, seed: int, difficulty: str, crop: str = "", overrides: dict | None = None, *,
               disk_cache: bool = False, progress=None) -> Field:
    """make_field with a per-process cache (drivers and tests ask for the same field often).
    overrides: FieldParams fields (the drivers' `field` param, e.g. {row_length_m: 15, n_rows: 4}).
    disk_cache: also keep it in rowpilot.sim.cache between runs (the cotton field takes 0.8 CPU s to
    make, in each of the four simulated drivers of the default graph; 10 ms to read).
    progress(fraction): how far making it is."""
    overrides = dict(overrides or {})
    key = (kind, int(seed), difficulty, crop or None, tuple(sorted(overrides.items())))
    f = _FIELDS.get(key)
    if f is None and disk_cache:
        from rowpilot.sim import cache

        f = cache.load("field", key)
        if not isinstance(f, Field):
            f = make_field(kind, seed=int(seed), difficulty=difficulty, crop=crop or None, progress=progress, **overrides)
            cache.store("field", key, f)
        _FIELDS[key] = f
    if f is None:
        f = _FIELDS[key] = make_field(kind, seed=int(seed), difficulty=difficulty, crop=crop or None,
                                      progress=progress, **overrides)
    return f


def open_linked_pty(link: str) -> PtyPort:
    """A raw pty whose slave is reachable at `link` (a symlink, replaced if present).

    The link is replaced atomically (a new link under a temporary name, renamed over the old one), so
    a driver opening `link` meanwhile finds the old pty or the new one, never no link; the port
    removes the link when it closes, so a later run's driver does not follow it to a /dev/pts number
    the kernel has since given to another pty (the steering one: issue 20)."""
    port = PtyPort()
    p = Path(link)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        if tmp.is_symlink():
            tmp.unlink()
        os.symlink(port.path, tmp)
        os.replace(tmp, p)
        port.link = str(p)
    except OSError as e:
        port.close()
        raise DeviceError(f"cannot link the simulated serial port {port.path} at {link}: {e}; "
                          f"choose a writable path for the link") from e
    return port


def parse_script(text: str) -> tuple[Degradation, ...]:
    """'60-90:float, 120-150:single' -> Degradation windows (seconds since the receiver started)."""
    out = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        try:
            span, quality = item.split(":")
            a, b = span.split("-")
            out.append(Degradation(float(a), float(b), quality.strip()))
        except ValueError:
            raise ConfigError("graph", None, "script",
                              f"expected 'start-end:quality' items like '60-90:float', found {item!r}") from None
    return tuple(out)
