"""The MCAP layer on its own: bytes against foxglove-sdk and the `mcap` package, codecs on real frames."""
from __future__ import annotations

import time
from pathlib import Path

import cv2
import foxglove.messages as fg
import numpy as np
import pytest
from mcap.reader import make_reader

from rowpilot.messages.camera import Frame, pack_frame
from rowpilot.recorder.mcapfile import choose_codec
from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.replay import key_matches, outgoing, remap_key
from rowpilot.recorder.images import frame_from_raw_image, raw_image_parts
from rowpilot.recorder.schemas import FRAME_ENCODING
from rowpilot.recorder.testkit import T0, real_fixes, record_fixes, write_sample_recording
from rowpilot.recorder.writer import Recorder, RecorderParams

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
F9P = DATA / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"


@pytest.mark.parametrize("stamp,w,h,enc", [(T0, 4, 3, "bgr8"), (1_000_000_000, 7, 2, "16UC1"), (5, 1, 1, "mono8")])
def test_raw_image_bytes_equal_foxglove_sdk_encoder(stamp, w, h, enc):
    bpp = {"bgr8": 3, "16UC1": 2, "mono8": 1}[enc]
    pixels = bytes(range(256)) * 2
    pixels = pixels[: w * h * bpp]
    ours = b"".join(raw_image_parts(stamp, "rover/1/camera/rgb", w, h, enc, w * bpp, pixels))
    sec, nsec = divmod(stamp, 1_000_000_000)
    theirs = fg.RawImage(timestamp=fg.Timestamp(sec=sec, nsec=nsec), frame_id="rover/1/camera/rgb", width=w,
                         height=h, encoding=enc, step=w * bpp, data=pixels).encode()
    assert ours == theirs


def test_mcap_package_reads_every_message_with_crcs_in_log_time_order(tmp_path):
    files, payloads = write_sample_recording(tmp_path / "a.mcap", n=40, chunk_bytes=10_000)
    with open(files[0], "rb") as f:
        r = make_reader(f, validate_crcs=True)
        msgs = [(ch.topic, m) for _s, ch, m in r.iter_messages(log_time_order=True)]
        assert r.get_summary().statistics.message_count == len(msgs)
    main = [(t, m) for t, m in msgs if not t.endswith(("/foxglove", "/transform"))]
    assert len(main) == len(payloads) and len(msgs) == len(payloads) + 2 * 40  # calibration + transform
    times = [m.log_time for _, m in msgs]
    assert times == sorted(times)
    # several chunk groups (per frame channel, one for JSON) and more than one chunk each
    with McapReader(files[0]) as rd:
        s = rd.summary()
        assert len(s.chunk_indexes) > 3
        assert len({c.compression for c in s.chunk_indexes}) >= 1


def test_replayed_payloads_equal_what_was_recorded(tmp_path):
    files, payloads = write_sample_recording(tmp_path / "b.mcap", n=10)
    with McapReader(files[0]) as rd:
        got = [(o.key, o.payload) for o in (outgoing(m) for m in rd.messages()) if o is not None]
    # same bytes per key, in order (the recorder stamps arrive in put order)
    for key in {k for k, _ in payloads}:
        assert [p for k, p in got if k == key] == [p for k, p in payloads if k == key]


def test_raw_image_frames_round_trip_with_stamp_and_seq(tmp_path):
    files, _ = write_sample_recording(tmp_path / "c.mcap", n=3)
    with McapReader(files[0]) as rd:
        frames = [frame_from_raw_image(m.data, m.sequence, m.publish_time) for m in rd.messages(topics={"rover/1/camera/depth"})]
    assert [f.seq for f in frames] == [1, 2, 3]
    assert [f.stamp_ns for f in frames] == [T0, T0 + 33_333_333, T0 + 66_666_666]
    assert frames[2].data.dtype == np.uint16 and frames[2].data[0, 5] == 5 + 2


def test_deterministic_writer_gives_identical_bytes(tmp_path):
    a, _ = write_sample_recording(tmp_path / "d1.mcap", n=20, deterministic=True, chunk_bytes=20_000)
    time.sleep(0.01)
    b, _ = write_sample_recording(tmp_path / "d2.mcap", n=20, deterministic=True, chunk_bytes=20_000)
    assert open(a[0], "rb").read() == open(b[0], "rb").read()


def test_split_by_size_gives_valid_files_with_every_message(tmp_path):
    # a split is checked on the writer's tick; feed slowly enough that several ticks pass
    rec = Recorder(RecorderParams(output=str(tmp_path / "s.mcap"), split_bytes=20_000, flush_s=0.1)).start()
    n = 0
    rng = np.random.default_rng(3)  # noise: the codec cannot shrink it, so sizes are predictable
    for i in range(60):
        stamp = T0 + i * 10_000_000
        rec.put("rover/1/camera/rgb", FRAME_ENCODING,
                pack_frame(Frame(stamp, i + 1, "bgr8", rng.integers(0, 256, (40, 40, 3), dtype=np.uint8))), stamp,
                block=True)
        n += 1
        time.sleep(0.01)
    files = rec.stop()
    assert len(files) >= 3
    total = 0
    for f in files:
        with open(f, "rb") as fh:
            total += sum(1 for _ in make_reader(fh, validate_crcs=True).iter_messages())
    assert total == n


def test_a_full_queue_drops_and_counts_without_blocking():
    rec = Recorder(RecorderParams(output="/nonexistent/never-opened.mcap", queue_bytes=1000))  # writer not started
    t0 = time.perf_counter()
    ok = [rec.put("k", "application/json", b"x" * 400, i) for i in range(10)]
    dt = time.perf_counter() - t0
    assert ok == [True, True] + [False] * 8
    assert rec.stats["k"].dropped == 8 and rec.dropped == 8
    assert dt < 0.05


def _bonirob():
    rgb = sorted((DATA / "bonirob" / "jai" / "rgb").glob("*.png"))
    depth = sorted((DATA / "bonirob" / "kinect" / "depth").glob("*.png"))
    if not rgb or not depth:
        pytest.skip(f"real frames missing: {DATA / 'bonirob'}")
    return rgb, depth


def test_auto_codec_on_real_frames_picks_zstd_for_colour_and_depth_and_none_for_noise():
    rgb_files, depth_files = _bonirob()
    rgb = cv2.imread(str(rgb_files[0]))[:720, :1280].copy()  # JAI 1296x966 cut to 720p
    depth = cv2.imread(str(depth_files[0]), cv2.IMREAD_UNCHANGED)
    # min_mb_per_s=0: the rule without the throughput gate (the machine is shared; speed is the bench's job)
    codec, trials = choose_codec(rgb.tobytes(), min_mb_per_s=0)
    ratio = {t.codec: t.ratio for t in trials}
    assert codec == "zstd"
    assert ratio["lz4"] > 0.9 and ratio["zstd"] < 0.8  # lz4 finds nothing in real colour pixels, zstd-1 a quarter
    codec, trials = choose_codec(depth.tobytes(), min_mb_per_s=0)
    ratio = {t.codec: t.ratio for t in trials}
    assert codec in ("zstd", "lz4") and ratio[codec] < 0.5
    noise = np.random.default_rng(0).integers(0, 256, 2_000_000, dtype=np.uint8).tobytes()
    assert choose_codec(noise, min_mb_per_s=0)[0] == ""


def test_key_patterns_and_remaps():
    assert key_matches(("camera/rgb",), "rover/1/camera/rgb")
    assert key_matches(("rover/1/**",), "rover/1/gnss/fix")
    assert not key_matches(("camera/*",), "rover/1/gnss/fix")
    assert remap_key((("rover/1", "rover/2"),), "rover/1/camera/rgb") == "rover/2/camera/rgb"
    assert remap_key((("camera/rgb", "cam2/rgb"),), "rover/1/camera/rgb") == "rover/1/cam2/rgb"
    assert remap_key((("camera/rgb", "cam2/rgb"),), "rover/1/camera/rgbx") == "rover/1/camera/rgbx"


def test_gnss_fixes_become_foxglove_location_fixes_with_the_same_position(tmp_path):
    import struct

    from rowpilot.recorder.images import parse_protobuf

    if not F9P.exists():
        pytest.skip(f"real NMEA log missing: {F9P.parent}")
    fixes = real_fixes(F9P)
    path = record_fixes(tmp_path / "gnss.mcap", fixes)
    assert len(fixes) == 120  # the F9P log: 120 epochs at 2 Hz
    with McapReader(path) as rd:
        loc = [parse_protobuf(m.data) for m in rd.messages(topics={"rover/1/gnss/fix/foxglove"})]
        schema = {c.topic: rd.schemas[c.schema_id].name for c in rd.summary().channels.values()}
    assert schema["rover/1/gnss/fix/foxglove"] == "foxglove.LocationFix"
    assert schema["rover/1/gnss/fix"] == "Fix"
    # foxglove LocationFix.proto: latitude = 1, longitude = 2, altitude = 3 (doubles)
    as_double = lambda u: struct.unpack("<d", struct.pack("<Q", u))[0]  # noqa: E731
    assert [as_double(d[1]) for d in loc] == [f.lat_deg for f in fixes]
    assert [as_double(d[2]) for d in loc] == [f.lon_deg for f in fixes]
    # altitude above the WGS 84 ellipsoid (LocationFix, like NavSatFix): GGA's height above mean sea
    # level plus its geoid separation, which this log gives in every epoch
    assert all(f.geoid_sep_m is not None and f.geoid_sep_m != 0.0 for f in fixes)
    assert [as_double(d[3]) for d in loc] == [f.alt_m + f.geoid_sep_m for f in fixes]


def test_readme_parameter_table_is_the_dataclass():
    from rowpilot.recorder.writer import params_markdown

    readme = (Path(__file__).resolve().parents[2] / "recorder" / "README.md").read_text()
    assert params_markdown() in readme


@pytest.mark.parametrize("fmt", ["png", "jpeg"])
def test_compressed_image_formats_replay_as_frames(tmp_path, fmt):
    files, payloads = write_sample_recording(tmp_path / f"{fmt}.mcap", n=3, image_format=fmt)
    with McapReader(files[0]) as rd:
        names = {c.topic: rd.schemas[c.schema_id].name for c in rd.summary().channels.values()}
        outs = [o for o in (outgoing(m) for m in rd.messages()) if o is not None]
    assert names["rover/1/camera/rgb"] == names["rover/1/camera/depth"] == "foxglove.CompressedImage"
    from rowpilot.messages.camera import unpack_frame

    sent = {k: [unpack_frame(p) for kk, p in payloads if kk == k] for k in ("rover/1/camera/rgb", "rover/1/camera/depth")}
    for key, frames in sent.items():
        back = [unpack_frame(o.payload) for o in outs if o.key == key]
        assert [f.seq for f in back] == [f.seq for f in frames]
        for a, b in zip(frames, back):
            assert a.data.shape == b.data.shape and a.data.dtype == b.data.dtype
            if fmt == "png":  # lossless, 16-bit depth included
                assert np.array_equal(a.data, b.data)
            elif key.endswith("rgb"):  # JPEG of noise: lossy, but the mean survives
                assert abs(float(a.data.mean()) - float(b.data.mean())) < 3.0


def test_rows_and_bolls_get_image_annotations_and_scene_updates(tmp_path):
    import struct

    from rowpilot.recorder.images import parse_protobuf
    from rowpilot.recorder.testkit import write_detections_recording

    path = write_detections_recording(tmp_path / "det.mcap", n=4)
    with McapReader(path) as rd:
        s = rd.summary()
        schema = {c.topic: rd.schemas[c.schema_id].name for c in s.channels.values()}
        scene = [bytes(m.data) for m in rd.messages(topics={"rover/1/rows/scene"})]
        ann = [bytes(m.data) for m in rd.messages(topics={"rover/1/bolls/annotations"})]
        counts = {s.channels[k].topic: v for k, v in s.statistics.channel_message_counts.items()}
    assert schema["rover/1/rows/annotations"] == schema["rover/1/bolls/annotations"] == "foxglove.ImageAnnotations"
    assert schema["rover/1/rows/scene"] == schema["rover/1/bolls/scene"] == "foxglove.SceneUpdate"
    assert all(counts[t] == 4 for t in schema)
    as_double = lambda u: struct.unpack("<d", struct.pack("<Q", u))[0]  # noqa: E731
    # foxglove protos: SceneUpdate.entities = 2, SceneEntity.lines = 11, LinePrimitive.points = 5,
    # Point3 x = 1, y = 2. The first row: offset 0.375 m, heading 0.05 rad, drawn from x = 0 to 10 m.
    (entity,) = _repeated(scene[0], 2)
    lines = list(_repeated(entity, 11))
    assert len(lines) == 2
    near, far = (parse_protobuf(p) for p in _repeated(lines[0], 5))
    assert as_double(near.get(2, 0)) == 0.375 and as_double(far[1]) == 10.0
    assert abs(as_double(far[2]) - (0.375 + np.tan(0.05) * 10.0)) < 1e-12
    # ImageAnnotations.circles = 1 (CircleAnnotation.position = 2, Point2 x = 1, y = 2): both bolls
    # were observed, so two circles, the first at (640, 360)
    circles = list(_repeated(ann[0], 1))
    assert len(circles) == 2
    centre = parse_protobuf(parse_protobuf(circles[0])[2])
    assert (as_double(centre[1]), as_double(centre[2])) == (640.0, 360.0)


def _repeated(buf, field_no):
    """Every occurrence of a length-delimited field of a protobuf message (parse_protobuf keeps the last)."""
    from rowpilot.recorder.images import _read_varint

    buf = memoryview(buf)
    p = 0
    while p < len(buf):
        key, p = _read_varint(buf, p)
        num, wt = key >> 3, key & 7
        if wt == 2:
            n, p = _read_varint(buf, p)
            if num == field_no:
                yield bytes(buf[p:p + n])
            p += n
        elif wt == 0:
            _, p = _read_varint(buf, p)
        else:
            p += 8 if wt == 1 else 4


def test_a_frame_delivered_twice_is_written_once(tmp_path):
    # rowpilot.frames may hand a frame over both transports while switching; same seq and stamp
    rec = Recorder(RecorderParams(output=str(tmp_path / "dup.mcap"))).start()
    frames = [Frame(T0 + i, i + 1, "mono8", np.full((4, 6), i, np.uint8)) for i in range(5)]
    for f in frames + frames[2:4]:
        rec._on_frame("rover/1/camera/rgb", f)
    rec.stop()
    assert rec.duplicates == 2
    with McapReader(tmp_path / "dup.mcap") as rd:
        assert [m.sequence for m in rd.messages()] == [1, 2, 3, 4, 5]
