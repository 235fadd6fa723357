"""rowpilot.sim.cache: a field and a camera's first patches kept on disk between runs render the
same bytes as those built (issue 24: the default graph's cameras read them instead of building)."""
import numpy as np

from rowpilot.sim import cache, rig_preset
from rowpilot.sim.render import Renderer
from rowpilot.sim.world import _FIELDS, field_from


def _frames(field, rig, disk_cache):
    r = Renderer(field, rig, prefetch=True, disk_cache=disk_cache)
    x, y, yaw = field.start_pose()
    r.prepare((x, y, yaw))
    out = [r.render((x + 0.3 * k, y, yaw), seed=k) for k in range(3)]
    return r, [(a.tobytes(), b.tobytes()) for a, b in out]


def test_a_cached_field_and_first_patches_render_the_same_bytes(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    rig = rig_preset("seed002-headland", 160, 120)      # two bands at this size: two first patches
    _FIELDS.clear()
    made = field_from("beet", 5, "default", disk_cache=True)        # made, then stored
    _FIELDS.clear()
    read = field_from("beet", 5, "default", disk_cache=True)        # read back
    assert read is not made and np.array_equal(read.prim_xy_m, made.prim_xy_m)
    r0, built = _frames(made, rig, disk_cache=False)
    r1, stored = _frames(made, rig, disk_cache=True)     # rasterised and stored
    r2, loaded = _frames(read, rig, disk_cache=True)     # every first patch from the disk
    assert (r1.disk_hits, r2.disk_hits) == (0, len(r2.bands)) and len(r2.bands) >= 2
    assert built == stored == loaded
    assert {p.name.split("-")[1] for p in (tmp_path / "rowpilot" / "sim").glob("*.pkl")} == {"field", "patch"}


def test_entries_of_other_code_go_and_an_unwritable_cache_is_no_error(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    folder = tmp_path / "rowpilot" / "sim"
    folder.mkdir(parents=True)
    stale = folder / "0123456789abcdef-patch-000000000000000000000000.pkl"
    stale.write_bytes(b"built by other code")
    assert cache.store("thing", ("a", 1), {"x": 1}) is not None
    assert cache.load("thing", ("a", 1)) == {"x": 1} and cache.load("thing", ("a", 2)) is None
    assert not stale.exists()
    monkeypatch.setenv("XDG_CACHE_HOME", "/proc/no-such-cache")
    assert cache.store("thing", ("a", 1), {"x": 1}) is None and cache.load("thing", ("a", 1)) is None
