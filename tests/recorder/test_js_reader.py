"""Our files in a reader that is not ours: @mcap/core + @mcap/support + @mcap/nodejs under Node.js.

Installs the npm packages into tests/recorder/js (npm ci) when node_modules is missing.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from rowpilot.recorder.recover import recover
from rowpilot.recorder.testkit import real_fixes, record_fixes, write_sample_recording


F9P = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"


@pytest.fixture
def check(js_check):
    def run(*files):
        return subprocess.run([*js_check, *map(str, files)], capture_output=True, text=True, timeout=120)
    return run


def test_typescript_reader_validates_crcs_and_decodes_every_channel(check, tmp_path):
    files, payloads = write_sample_recording(tmp_path / "js.mcap", n=25, chunk_bytes=30_000)
    r = check(files[0])
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["messages"] == len(payloads) + 2 * 25  # + CameraCalibration and FrameTransform of each CameraInfo
    assert set(out["decoded"]) == {"rover/1/camera/rgb", "rover/1/camera/depth", "rover/1/camera/info",
                                   "rover/1/camera/info/foxglove", "rover/1/camera/info/transform",
                                   "rover/1/node/rows/health"}
    assert out["decoded"]["rover/1/camera/rgb"]["schema"] == "foxglove.RawImage"
    assert out["decoded"]["rover/1/camera/info/foxglove"]["schema"] == "foxglove.CameraCalibration"
    assert "stamp_ns" in out["decoded"]["rover/1/node/rows/health"]["fields"]


def test_typescript_reader_rejects_a_flipped_byte(check, tmp_path):
    files, _ = write_sample_recording(tmp_path / "js.mcap", n=10)
    data = bytearray(open(files[0], "rb").read())
    data[len(data) // 2] ^= 0x01
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    r = check(bad)
    assert r.returncode == 1
    assert "CRC" in r.stderr or "crc" in r.stderr


def test_typescript_reader_accepts_a_recovered_file(check, tmp_path):
    files, _ = write_sample_recording(tmp_path / "js.mcap", n=30, chunk_bytes=20_000)
    data = open(files[0], "rb").read()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    res = recover(str(cut), str(tmp_path / "fixed.mcap"))
    r = check(res.output)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["messages"] == res.messages


def test_typescript_reader_decodes_real_gnss_as_location_fix(check, tmp_path):
    if not F9P.exists():
        pytest.skip(f"real NMEA log missing: {F9P.parent}")
    fixes = real_fixes(F9P)
    path = record_fixes(tmp_path / "gnss.mcap", fixes)
    r = check(path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["messages"] == 2 * len(fixes)
    assert out["decoded"]["rover/1/gnss/fix/foxglove"]["schema"] == "foxglove.LocationFix"
    assert {"latitude", "longitude", "altitude"} <= set(out["decoded"]["rover/1/gnss/fix/foxglove"]["fields"])


def test_typescript_reader_decodes_compressed_images(check, tmp_path):
    files, _ = write_sample_recording(tmp_path / "jpeg.mcap", n=5, image_format="jpeg")
    r = check(files[0])
    assert r.returncode == 0, r.stderr
    decoded = json.loads(r.stdout)["decoded"]
    assert decoded["rover/1/camera/rgb"]["schema"] == "foxglove.CompressedImage"
    assert decoded["rover/1/camera/depth"]["schema"] == "foxglove.CompressedImage"  # 16-bit: PNG
    assert {"data", "format"} <= set(decoded["rover/1/camera/rgb"]["fields"])


def test_typescript_reader_decodes_detection_overlays(check, tmp_path):
    from rowpilot.recorder.testkit import write_detections_recording

    r = check(write_detections_recording(tmp_path / "det.mcap", n=3))
    assert r.returncode == 0, r.stderr
    decoded = json.loads(r.stdout)["decoded"]
    assert decoded["rover/1/rows/annotations"]["schema"] == "foxglove.ImageAnnotations"
    assert decoded["rover/1/bolls/scene"]["schema"] == "foxglove.SceneUpdate"
    assert "entities" in decoded["rover/1/bolls/scene"]["fields"]
    assert decoded["rover/1/rows"]["schema"] == "RowsMsg"


def test_typescript_reader_decodes_edge_headland_and_transforms(check, tmp_path):
    from rowpilot.recorder.testkit import write_overlays_recording

    path, _ = write_overlays_recording(tmp_path / "ov.mcap", n=2)
    r = check(path)
    assert r.returncode == 0, r.stderr
    decoded = json.loads(r.stdout)["decoded"]
    for key in ("edge", "headland"):
        assert decoded[f"rover/1/{key}/annotations"]["schema"] == "foxglove.ImageAnnotations"
        assert {"points", "texts"} <= set(decoded[f"rover/1/{key}/annotations"]["fields"])
        assert decoded[f"rover/1/{key}/scene"]["schema"] == "foxglove.SceneUpdate"
    assert "circles" in decoded["rover/1/headland/annotations"]["fields"]
    for key in ("camera/info", "state"):
        assert decoded[f"rover/1/{key}/transform"]["schema"] == "foxglove.FrameTransform"
        assert {"parent_frame_id", "child_frame_id", "translation", "rotation"} <= set(decoded[f"rover/1/{key}/transform"]["fields"])


def test_typescript_reader_opens_a_field_recording_with_zdepth_and_its_preview(check, tmp_path):
    files, _ = write_sample_recording(tmp_path / "field.mcap", n=40, image_format="jpeg", depth_format="zdepth-lossy")
    r = check(files[0])
    assert r.returncode == 0, r.stderr
    decoded = json.loads(r.stdout)["decoded"]
    for key in ("camera/rgb", "camera/depth", "camera/depth/preview"):
        assert decoded[f"rover/1/{key}"]["schema"] == "foxglove.CompressedImage"
        assert {"data", "format"} <= set(decoded[f"rover/1/{key}"]["fields"])
