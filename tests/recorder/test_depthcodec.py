"""A field day's recording: depth as zdepth (zstd over row differences) on real Kinect depth,
lossless and on its 1 % grid, what a recording made with it gives back to replay, recover and a
viewer, and the colour's JPEG quality."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from rowpilot.messages.camera import unpack_frame
from rowpilot.recorder import depthcodec
from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.recover import recover
from rowpilot.recorder.replay import outgoing
from rowpilot.recorder.images import parse_protobuf
from rowpilot.recorder.testkit import write_sample_recording

KINECT = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "bonirob" / "kinect" / "depth"


@pytest.fixture(scope="module")
def kinect_depth():
    files = sorted(KINECT.glob("*.png"))
    if not files:
        pytest.skip(f"real depth missing: {KINECT}")
    return [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in files]


def test_zdepth_is_bit_exact_and_smaller_than_png_on_real_kinect_depth(kinect_depth):
    for d in kinect_depth:
        payload = depthcodec.encode(d)
        assert np.array_equal(depthcodec.decode(payload), d)
        # the measurement that chose it: PNG level 1 (what the recorder wrote before) 181 kB, zdepth 138 kB
        png = cv2.imencode(".png", d, [cv2.IMWRITE_PNG_COMPRESSION, 1])[1]
        assert len(payload) < 0.85 * len(png)


@pytest.mark.parametrize("depth", [
    np.random.default_rng(1).integers(0, 65536, (7, 13), dtype=np.uint16),  # every difference wraps somewhere
    np.zeros((3, 5), np.uint16), np.full((2, 9), 65535, np.uint16), np.arange(6, dtype=np.uint16).reshape(6, 1),
    np.array([[65535, 0, 65535, 1, 0]], np.uint16),
])
def test_zdepth_round_trips_the_extremes(depth):
    assert np.array_equal(depthcodec.decode(depthcodec.encode(depth)), depth)


def test_lossy_zdepth_stays_within_its_stated_error_and_keeps_the_holes(kinect_depth):
    step = 0.01
    for d in kinect_depth:
        lossless, lossy = depthcodec.encode(d), depthcodec.encode(d, step)
        back = depthcodec.decode(lossy)
        assert np.array_equal(back == 0, d == 0)
        v = d > 0
        rel = np.abs(back[v].astype(np.float64) - d[v]) / d[v]
        bound = np.sqrt(1 + step) - 1 + 0.5 / d[v]  # the half grid step and the mm rounding, per pixel
        assert np.all(rel <= bound + 1e-9)
        assert rel.max() <= 0.01  # the option's promise: <= 1 % of range (this depth starts at 100 mm)
        assert rel.max() > 0.004  # it is lossy: a grid of 1 % steps does move values by up to ~0.5 %
        assert len(lossy) < 0.6 * len(lossless)
    assert depthcodec.max_relative_error(step, 350.0) == pytest.approx(math.sqrt(1.01) - 1 + 0.5 / 350)


def test_zdepth_refuses_what_is_not_its_payload():
    with pytest.raises(ValueError, match="no RPZD header"):
        depthcodec.decode(b"\x89PNG\r\n\x1a\n")
    good = depthcodec.encode(np.ones((4, 4), np.uint16))
    with pytest.raises(ValueError, match="does not decompress"):
        depthcodec.decode(good[:-3])
    with pytest.raises(ValueError, match=r"rel_step must be 0 \(lossless\) or in \[0.001, 0.1\], found 0.5"):
        depthcodec.encode(np.ones((4, 4), np.uint16), 0.5)


def _depth_and_previews(path):
    with McapReader(path) as rd:
        chans = {c.topic: c for c in rd.summary().channels.values()}
        schemas = {c.topic: rd.schemas[c.schema_id].name for c in chans.values()}
        depth = [unpack_frame(o.payload) for o in (outgoing(m) for m in rd.messages()) if o and o.key.endswith("camera/depth")]
        previews = [m for m in rd.messages(topics={"rover/1/camera/depth/preview"})]
    return chans, schemas, depth, previews


def test_a_jpeg_recording_keeps_depth_lossless_with_a_viewable_preview(tmp_path):
    files, payloads = write_sample_recording(tmp_path / "field.mcap", n=40, image_format="jpeg")
    chans, schemas, depth, previews = _depth_and_previews(files[0])
    assert chans["rover/1/camera/depth"].metadata["rowpilot.image_format"] == "zdepth"
    sent = [unpack_frame(p) for k, p in payloads if k.endswith("camera/depth")]
    assert [f.seq for f in depth] == [f.seq for f in sent]
    assert all(a.encoding == b.encoding == "16UC1" and np.array_equal(a.data, b.data) for a, b in zip(sent, depth))
    # 40 frames at 30 Hz span 1.3 s: previews at 2 Hz of log time -> at 0, 0.5, 1.0 s
    assert schemas["rover/1/camera/depth/preview"] == "foxglove.CompressedImage"
    assert len(previews) == 3
    assert chans["rover/1/camera/depth/preview"].metadata["rowpilot.derived_from"] == "rover/1/camera/depth"
    f = parse_protobuf(memoryview(previews[0].data))
    assert bytes(f[3]) == b"jpeg"
    img = cv2.imdecode(np.frombuffer(bytes(f[2]), np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (12, 16, 3)  # half size of the 24 x 32 depth


def test_a_cut_zdepth_recording_recovers_and_replays_its_depth(tmp_path):
    files, payloads = write_sample_recording(tmp_path / "cut.mcap", n=60, image_format="jpeg",
                                             depth_format="zdepth-lossy", chunk_bytes=20_000)
    data = open(files[0], "rb").read()
    cut = tmp_path / "cut_at_70.mcap"
    cut.write_bytes(data[: len(data) * 7 // 10])
    res = recover(str(cut), str(tmp_path / "fixed.mcap"))
    chans, _, depth, _ = _depth_and_previews(res.output)
    assert chans["rover/1/camera/depth"].metadata["rowpilot.image_format"] == "zdepth-lossy"
    sent = {unpack_frame(p).seq: unpack_frame(p).data for k, p in payloads if k.endswith("camera/depth")}
    assert 10 < len(depth) < 60
    for f in depth:
        ref = sent[f.seq]
        v = ref > 0
        assert np.max(np.abs(f.data[v].astype(float) - ref[v]) / ref[v]) <= 0.01


def test_a_recording_with_png_depth_as_before_still_replays_bit_exact(tmp_path):
    # what `image_format: jpeg` wrote before zdepth: JPEG colour, PNG depth, no preview channel
    files, payloads = write_sample_recording(tmp_path / "old.mcap", n=5, image_format="jpeg", depth_format="png")
    chans, _, depth, previews = _depth_and_previews(files[0])
    assert chans["rover/1/camera/depth"].metadata["rowpilot.image_format"] == "png"
    assert "rover/1/camera/depth/preview" not in chans and not previews
    sent = [unpack_frame(p) for k, p in payloads if k.endswith("camera/depth")]
    assert len(depth) == 5 and all(np.array_equal(a.data, b.data) for a, b in zip(sent, depth))


def test_jpeg_quality_sets_the_colour_frames_size(tmp_path):
    sizes = {}
    for q in (30, 95):
        files, _ = write_sample_recording(tmp_path / f"q{q}.mcap", n=3, image_format="jpeg", jpeg_quality=q)
        with McapReader(files[0]) as rd:
            sizes[q] = sum(len(m.data) for m in rd.messages(topics={"rover/1/camera/rgb"}))
    assert sizes[30] < 0.65 * sizes[95]  # 24 x 32 noise: ~0.9 kB a frame at 30, ~1.6 kB at 95
