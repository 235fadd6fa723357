"""ROS bags in and out (recorder/ros.py): bags written by rosbags' own writers, each type and encoding,
truncated files, the real ROS 1 bags of ../shared/data/uga, export read back by rosbags' reader."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import msgspec
import numpy as np
import pytest

pytest.importorskip("rosbags", reason="pip install 'rowpilot[ros]'")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from rowpilot.messages.camera import CameraInfo  # noqa: E402
from rowpilot.messages.gnss import Fix  # noqa: E402
from rowpilot.recorder.reader import McapReader  # noqa: E402
from rowpilot.recorder.ros import export_ros2, import_bag  # noqa: E402
from rowpilot.recorder.images import frame_from_raw_image  # noqa: E402

T0 = 1_700_000_000 * 10**9
THING = "uint32 count\nstring label\n"  # a type no store knows: kept raw, with this definition
RULES = [("/fix", "gnss/fix"), ("/cam", "camera")]


def rgb(h=6, w=8):
    return (np.arange(h * w * 3, dtype=np.uint32).reshape(h, w, 3) * 7 % 251).astype(np.uint8)


def messages(ts, ros1: bool):
    """(topic, msgtype, message) for every mapped type and image encoding, plus an unknown type."""
    T = ts.types

    def header(i):
        kw = {"seq": i} if ros1 else {}
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=T0 // 10**9 + i, nanosec=250),
                                        frame_id="f", **kw)

    def image(i, enc, arr):
        step = arr.strides[0]
        return T["sensor_msgs/msg/Image"](header=header(i), height=arr.shape[0], width=arr.shape[1], encoding=enc,
                                          is_bigendian=0, step=step, data=arr.view(np.uint8).ravel())

    depth_mm = (np.arange(48, dtype=np.uint16).reshape(6, 8) * 100)
    depth_m = depth_mm.astype(np.float32) / 1000
    depth_m[0, 0] = np.nan
    vec = T["geometry_msgs/msg/Vector3"](x=1.0, y=2.0, z=3.0)
    quat = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    twist = T["geometry_msgs/msg/Twist"](linear=vec, angular=vec)
    cov = np.zeros(36)
    k = "K" if ros1 else "k"
    d, r, p = ("D", "R", "P") if ros1 else ("d", "r", "p")
    out = []
    for i in range(3):
        out.append(("/fix", "sensor_msgs/msg/NavSatFix", T["sensor_msgs/msg/NavSatFix"](
            header=header(i), status=T["sensor_msgs/msg/NavSatStatus"](status=2, service=1),
            latitude=31.5 + i * 1e-6, longitude=-83.5, altitude=85.0,
            position_covariance=np.array([4e-4, 0, 0, 0, 9e-4, 0, 0, 0, 16e-4]), position_covariance_type=2)))
    out += [
        ("/cam/bgr", "sensor_msgs/msg/Image", image(1, "bgr8", rgb())),
        ("/cam/rgb", "sensor_msgs/msg/Image", image(1, "rgb8", rgb())),
        ("/cam/mono", "sensor_msgs/msg/Image", image(1, "mono8", rgb()[:, :, 0].copy())),
        ("/cam/depth16", "sensor_msgs/msg/Image", image(1, "16UC1", depth_mm)),
        ("/cam/depth32", "sensor_msgs/msg/Image", image(1, "32FC1", depth_m)),
        ("/cam/jpeg", "sensor_msgs/msg/CompressedImage", T["sensor_msgs/msg/CompressedImage"](
            header=header(1), format="jpeg", data=cv2.imencode(".jpg", rgb(16, 16))[1].ravel())),
        ("/cam/png16", "sensor_msgs/msg/CompressedImage", T["sensor_msgs/msg/CompressedImage"](
            header=header(1), format="png", data=cv2.imencode(".png", depth_mm)[1].ravel())),
        ("/cam/info", "sensor_msgs/msg/CameraInfo", T["sensor_msgs/msg/CameraInfo"](**{
            "header": header(1), "height": 6, "width": 8, "distortion_model": "plumb_bob",
            d: np.array([0.1, -0.2, 0, 0, 0.01]), k: np.array([500.0, 0, 4, 0, 510, 3, 0, 0, 1]),
            r: np.eye(3).ravel(), p: np.zeros(12), "binning_x": 0, "binning_y": 0,
            "roi": T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                        do_rectify=False)})),
        ("/imu", "sensor_msgs/msg/Imu", T["sensor_msgs/msg/Imu"](
            header=header(1), orientation=quat, orientation_covariance=np.zeros(9), angular_velocity=vec,
            angular_velocity_covariance=np.zeros(9), linear_acceleration=vec,
            linear_acceleration_covariance=np.zeros(9))),
        ("/twist", "geometry_msgs/msg/TwistStamped", T["geometry_msgs/msg/TwistStamped"](header=header(1), twist=twist)),
        ("/odom", "nav_msgs/msg/Odometry", T["nav_msgs/msg/Odometry"](
            header=header(1), child_frame_id="base",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=0.0), orientation=quat), covariance=cov),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov))),
        ("/thing", "my_pkg/msg/Thing", T["my_pkg/msg/Thing"](count=7, label="seven")),
    ]
    return out


def write_bag(path: Path, kind: str, repeat: int = 1) -> Path:
    """A bag of every type by rosbags' writers: kind "ros1" (.bag), "db3" or "mcap" (ROS 2)."""
    ros1 = kind == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(THING, "my_pkg/msg/Thing"))
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if ros1:
        w = Writer1(path)
    else:
        w = Writer2(path, version=9, storage_plugin=StoragePlugin.SQLITE3 if kind == "db3" else StoragePlugin.MCAP)
    with w:
        conns = {}
        t = T0
        for _ in range(repeat):
            for topic, msgtype, msg in messages(ts, ros1):
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
                t += 1_000_000
                w.write(conns[topic], t, ser(msg, msgtype))
    if ros1:
        return path
    return next(path.glob("*.db3" if kind == "db3" else "*.mcap"))


def session(path) -> dict[str, list]:
    """key -> [(msg, channel, schema)] of a session, derived channels left out."""
    out: dict[str, list] = {}
    with McapReader(path) as rd:
        schemas = rd.require_summary().schemas
        for m in rd.messages():
            if "rowpilot.derived_from" not in m.channel.metadata:
                out.setdefault(m.channel.metadata["zenoh.key"], []).append((m, m.channel, schemas.get(m.channel.schema_id)))
    return out


@pytest.mark.parametrize("kind", ["ros1", "db3", "mcap"])
def test_every_type_and_encoding_arrives_mapped(tmp_path, kind):
    bag = write_bag(tmp_path / ("b.bag" if kind == "ros1" else "b"), kind)
    r = import_bag(str(bag), str(tmp_path / "s.mcap"), rules=RULES)
    assert not r.skipped and not any(t.skipped for t in r.topics.values()), r.lines()
    assert r.raw_types == ["my_pkg/msg/Thing"]  # listed: nothing is lost silently
    s = session(tmp_path / "s.mcap")
    fixes = [msgspec.json.decode(bytes(m.data), type=Fix) for m, _, _ in s["rover/1/gnss/fix"]]
    assert [f.lat_deg for f in fixes] == [31.5, 31.5 + 1e-6, 31.5 + 2e-6]
    assert [f.stamp_ns for f in fixes] == [T0 + i * 10**9 + 250 for i in range(3)]  # header stamps
    assert [m.log_time for m, _, _ in s["rover/1/gnss/fix"]] == [T0 + 1_000_000 * (i + 1) for i in range(3)]  # bag time
    assert fixes[0].quality == "rtk-fixed" and fixes[0].lon_sigma_m == pytest.approx(0.02)
    assert fixes[0].lat_sigma_m == pytest.approx(0.03) and fixes[0].alt_sigma_m == pytest.approx(0.04)

    def frame(key):
        (m, ch, sch), = s[key]
        assert sch.name == "foxglove.RawImage"
        return frame_from_raw_image(m.data, m.sequence, m.publish_time, key)

    assert frame("rover/1/camera/bgr").encoding == "bgr8" and np.array_equal(frame("rover/1/camera/bgr").data, rgb())
    assert frame("rover/1/camera/rgb").encoding == "rgb8" and np.array_equal(frame("rover/1/camera/rgb").data, rgb())
    assert np.array_equal(frame("rover/1/camera/mono").data, rgb()[:, :, 0])
    mm = np.arange(48, dtype=np.uint16).reshape(6, 8) * 100
    assert frame("rover/1/camera/depth16").encoding == "16UC1" and np.array_equal(frame("rover/1/camera/depth16").data, mm)
    d32 = frame("rover/1/camera/depth32")  # metres -> millimetres, NaN -> 0 (no return)
    assert d32.encoding == "16UC1" and d32.data[0, 0] == 0 and np.array_equal(d32.data.ravel()[1:], mm.ravel()[1:])
    assert frame("rover/1/camera/png16").encoding == "16UC1" and np.array_equal(frame("rover/1/camera/png16").data, mm)
    jpg = frame("rover/1/camera/jpeg")
    assert jpg.encoding == "bgr8" and np.array_equal(jpg.data, cv2.imdecode(cv2.imencode(".jpg", rgb(16, 16))[1], 1))
    assert jpg.stamp_ns == T0 + 10**9 + 250
    (m, _, sch), = s["rover/1/camera/info"]
    info = msgspec.json.decode(bytes(m.data), type=CameraInfo)
    assert (info.fx, info.fy, info.cx, info.cy, info.D[0]) == (500.0, 510.0, 4.0, 3.0, 0.1) and sch.name == "CameraInfo"
    for key, typ in (("rover/1/imu", "sensor_msgs/msg/Imu"), ("rover/1/twist", "geometry_msgs/msg/TwistStamped"),
                     ("rover/1/odom", "nav_msgs/msg/Odometry")):
        (m, ch, sch), = s[key]
        assert ch.message_encoding == "json" and sch.name == typ and sch.encoding == "jsonschema"
        doc = msgspec.json.decode(bytes(m.data))
        assert doc["stamp_ns"] == T0 + 10**9 + 250 and set(msgspec.json.decode(sch.data)["required"]) >= set(doc)
    assert msgspec.json.decode(bytes(s["rover/1/twist"][0][0].data))["twist"]["linear"]["y"] == 2.0
    (m, ch, sch), = s["rover/1/thing"]
    assert sch.name == "my_pkg/msg/Thing" and "string label" in sch.data.decode()
    assert ch.message_encoding == ("ros1" if kind == "ros1" else "cdr") and sch.encoding in ("ros1msg", "ros2msg")


@pytest.mark.parametrize("kind", ["ros1", "db3", "mcap"])
def test_a_truncated_bag_imports_what_is_readable_and_says_where_it_stopped(tmp_path, kind):
    # MCAP: rosbags' writer makes ~1 MB chunks; 2.4 MB leaves complete chunks before the cut (a cut-off
    # chunk is lost whole, as after a killed recorder)
    repeat = 600 if kind == "mcap" else 200
    bag = write_bag(tmp_path / ("b.bag" if kind == "ros1" else "b"), kind, repeat=repeat)
    data = bag.read_bytes()
    cut = tmp_path / ("cut" + bag.suffix)
    cut.write_bytes(data[:len(data) * 6 // 10])
    out = tmp_path / "s.mcap"
    p = subprocess.run([sys.executable, "-m", "rowpilot.cli", "import", str(cut), "-o", str(out), "--map", "/fix=gnss/fix"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1, p.stdout + p.stderr
    assert "skipped:" in p.stdout and str(cut) in p.stdout, p.stdout
    n = len(session(out).get("rover/1/gnss/fix", []))
    assert 0 < n < 3 * repeat, p.stdout  # part of the fixes, as far as the file was readable
    print(p.stdout)


def test_a_file_that_is_no_bag_is_a_clear_error(tmp_path):
    f = tmp_path / "x.txt"
    f.write_text("hello")
    p = subprocess.run([sys.executable, "-m", "rowpilot.cli", "import", str(f), "-o", str(tmp_path / "o.mcap")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode != 0 and "x.txt" in p.stderr and ".bag" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize("name", ["course_3.bag", "course_4.bag"])
def test_real_ros1_bag_every_navsatfix_arrives_as_a_fix(tmp_path, shared_data, name):
    UGA = shared_data / "uga"
    want = []
    with AnyReader([UGA / name]) as rd:
        for c, t, raw in rd.messages():
            if c.msgtype == "sensor_msgs/msg/NavSatFix":
                m = rd.deserialize(raw, c.msgtype)
                want.append((m.latitude, m.longitude, m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, t))
    r = import_bag(str(UGA / name), str(tmp_path / "s.mcap"), rules=[("/fix", "gnss/fix")])
    assert not r.skipped
    got = [(f.lat_deg, f.lon_deg, f.stamp_ns, m.log_time)
           for m, _, _ in session(tmp_path / "s.mcap")["rover/1/gnss/fix"]
           for f in [msgspec.json.decode(bytes(m.data), type=Fix)]]
    assert len(want) > 400 and got == want
    assert all(q == "rtk-fixed" for q in [msgspec.json.decode(bytes(m.data), type=Fix).quality
                                          for m, _, _ in session(tmp_path / "s.mcap")["rover/1/gnss/fix"]])


def test_export_ros2_is_read_by_rosbags_and_round_trips(tmp_path):
    bag = write_bag(tmp_path / "b", "mcap")
    import_bag(str(bag), str(tmp_path / "s.mcap"), rules=RULES)
    r = export_ros2(str(tmp_path / "s.mcap"), str(tmp_path / "out"))
    assert not r.skipped, r.lines()
    got: dict[str, list] = {}
    with AnyReader([tmp_path / "out"]) as rd:
        types = {c.topic: c.msgtype for c in rd.connections}
        for c, t, raw in rd.messages():
            got.setdefault(c.topic, []).append((t, rd.deserialize(raw, c.msgtype)))
    assert types["/rover/1/gnss/fix"] == "sensor_msgs/msg/NavSatFix"
    assert [m.latitude for _, m in got["/rover/1/gnss/fix"]] == [31.5, 31.5 + 1e-6, 31.5 + 2e-6]
    assert got["/rover/1/gnss/fix"][0][1].header.stamp.nanosec == 250
    assert got["/rover/1/gnss/fix"][0][1].altitude == 85.0   # the bag's ellipsoidal height, back as it came
    assert got["/rover/1/gnss/fix"][0][1].position_covariance[4] == pytest.approx(9e-4)
    img = got["/rover/1/camera/bgr"][0][1]
    assert img.encoding == "bgr8" and np.array_equal(np.asarray(img.data).reshape(6, 8, 3), rgb())
    assert types["/rover/1/camera/info"] == "sensor_msgs/msg/CameraInfo" and got["/rover/1/camera/info"][0][1].k[0] == 500
    assert got["/rover/1/twist"][0][1].twist.linear.y == 2.0 and types["/rover/1/odom"] == "nav_msgs/msg/Odometry"
    assert got["/rover/1/thing"][0][1].label == "seven"  # kept raw, exported as it came


def test_replay_takes_a_ros2_mcap_bag_directly(hub, tmp_path):
    from rowpilot.recorder.testkit import Collector

    endpoint, sess = hub
    bag = write_bag(tmp_path / "b", "mcap")
    got = Collector(sess, "rover/1/gnss/fix")
    try:
        p = subprocess.run([sys.executable, "-m", "rowpilot.cli", "replay", str(bag), "--map", "/fix=gnss/fix",
                            "--keys", "gnss/fix", "--rate", "0", "--connect", endpoint, "--no-progress",
                            "--wait-subscribers", "5"], capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr
        assert got.wait(3, 10)
    finally:
        got.close()
    assert [msgspec.json.decode(pl, type=Fix).lat_deg for _, _, pl in got.samples] == [31.5, 31.5 + 1e-6, 31.5 + 2e-6]


def test_navsatfix_altitude_is_the_height_above_the_ellipsoid_both_ways():
    """A receiver's Fix is above mean sea level with the geoid's separation beside it; NavSatFix (like
    Foxglove's LocationFix, rowpilot.messages.foxglove) is above the WGS 84 ellipsoid: exported as
    alt_m + geoid_sep_m, and imported as that height with a separation of 0."""
    from rosbags.typesys import Stores, get_typestore

    from rowpilot.messages.gnss import Fix
    from rowpilot.recorder.ros import fix_to_navsat, navsat_to_fix

    fix = Fix(stamp_ns=1, quality="rtk-fixed", lat_deg=31.5, lon_deg=-83.5, alt_m=85.0, geoid_sep_m=-30.0)
    nav = fix_to_navsat(get_typestore(Stores.ROS2_HUMBLE), fix)
    assert nav.altitude == 55.0
    back = navsat_to_fix(nav, 1, 1)
    assert back.alt_m + back.geoid_sep_m == 55.0
