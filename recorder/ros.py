"""ROS bags in and out, without ROS: the one place where ROS messages meet rowpilot's.

`rowpilot import BAG -o OUT.mcap` reads a ROS 1 `.bag`, a ROS 2 `.db3` or a ROS 2 `.mcap` bag (a
file, or a rosbag2 folder) with the `rosbags` library and writes a rowpilot session through the
recorder (same channels, schemas and derived Foxglove channels as a live recording):

| ROS type | rowpilot |
|---|---|
| sensor_msgs NavSatFix | Fix: status -1/0/1/2 -> none/single/dgps/rtk-fixed (2 is GBAS, what ROS NMEA drivers give RTK), covariance diagonal -> lon/lat/alt sigmas (ENU) |
| sensor_msgs Image | a frame: bgr8, rgb8, mono8, mono16, 16UC1 (depth, mm) as they are; 32FC1 depth in m -> 16UC1 mm (NaN, inf, <= 0 -> 0) |
| sensor_msgs CompressedImage | a frame, decoded (colour -> bgr8, grey -> mono8, 16-bit PNG and compressedDepth -> 16UC1) |
| sensor_msgs CameraInfo | CameraInfo (K -> fx fy cx cy, D, distortion model, frame_id; T_vehicle_camera identity: a bag does not know the mount) |
| sensor_msgs Imu, geometry_msgs TwistStamped, nav_msgs Odometry | JSON: the ROS fields, plus stamp_ns and seq, with a JSON Schema made from the ROS definition |
| anything else | kept raw (its CDR / ROS 1 bytes) with its ROS schema, and listed |

Header stamps become `stamp_ns` (MCAP publish_time); the bag's receive time becomes the log time.
Topics become keys by rules (`/fix=gnss/fix`: a topic, or a topic prefix, to a key under the
namespace); a topic without a rule keeps its name. A bag whose index is damaged (truncated, killed
recorder) is scanned record by record from the start: what is readable is imported and what was
skipped is named, with the byte offset where reading stopped.

`rowpilot export --ros2 IN.mcap OUT` goes the other way: a session as a ROS 2 bag (MCAP storage,
CDR, standard types: Fix -> NavSatFix, frames -> Image, CameraInfo -> CameraInfo, imported ROS
messages -> their own type, other rowpilot messages -> std_msgs/String holding their JSON).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import sqlite3
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import msgspec
import numpy as np

from rowpilot.errors import MissingExtraError, RecordingError, RowpilotError

JSON_TYPES = ("sensor_msgs/msg/Imu", "geometry_msgs/msg/TwistStamped", "nav_msgs/msg/Odometry")
NAVSAT_QUALITY = {-1: "none", 0: "single", 1: "dgps", 2: "rtk-fixed"}
FRAME_ENCODINGS = ("bgr8", "rgb8", "mono8", "mono16", "16UC1")
RAW_ENCODING = "application/x-ros-raw"  # Zenoh encoding of a kept-raw ROS message: ;<fmt>;<msgtype>


def _rosbags():
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise MissingExtraError("reading and writing ROS bags", "rosbags", "ros") from None


def ros2_name(msgtype: str) -> str:
    """sensor_msgs/NavSatFix (ROS 1) -> sensor_msgs/msg/NavSatFix (what rosbags calls every type)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


# -- reading bags ----------------------------------------------------------------------------------
@dataclass
class BagMessage:
    topic: str
    msgtype: str  # ROS 2 style name
    msgdef: str  # the message definition text (ROS 1 concatenated, or ros2msg)
    fmt: str  # "ros1" | "cdr"
    log_time: int
    raw: bytes
    where: str  # for errors: file and byte offset or row


@dataclass
class Skipped:
    where: str
    what: str

    def __str__(self) -> str:
        return f"{self.where}: {self.what}"


class Decoder:
    """Deserialises raw ROS 1 / CDR bytes with typestores that learn each bag's own definitions."""

    def __init__(self):
        from rosbags.typesys import Stores, get_typestore

        self.stores = {"cdr": get_typestore(Stores.ROS2_HUMBLE), "ros1": get_typestore(Stores.ROS1_NOETIC)}
        self._known: set[tuple[str, str]] = set()

    def learn(self, fmt: str, msgtype: str, msgdef: str) -> None:
        if (fmt, msgtype) in self._known:
            return
        self._known.add((fmt, msgtype))
        if not msgdef:
            return
        from rosbags.typesys import get_types_from_msg

        try:
            self.stores[fmt].register(get_types_from_msg(msgdef, msgtype))
        except Exception:  # noqa: BLE001 -- a definition the store has already (or cannot parse): use its own
            pass

    def decode(self, m: BagMessage):
        self.learn(m.fmt, m.msgtype, m.msgdef)
        ts = self.stores[m.fmt]
        return ts.deserialize_ros1(m.raw, m.msgtype) if m.fmt == "ros1" else ts.deserialize_cdr(m.raw, m.msgtype)

    def msgdef(self, fmt: str, msgtype: str) -> str:
        try:
            return self.stores[fmt].generate_msgdef(msgtype, ros_version=1 if fmt == "ros1" else 2)[0]
        except Exception:  # noqa: BLE001 -- a type the store does not have: no definition to give
            return ""


def _bag_files(path: Path) -> list[Path]:
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
        if not files:
            raise RecordingError(f"{path}: a folder without .db3 or .mcap files (not a rosbag2 bag)")
        return files
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if path.suffix not in (".bag", ".db3", ".mcap"):
        raise RecordingError(f"{path}: expected a ROS 1 .bag, a ROS 2 .db3 or .mcap bag (or a rosbag2 folder)")
    return [path]


class Bag:
    """The messages of a bag in file order, through rosbags; a damaged file is scanned instead.

    `skipped` lists what could not be read (file, byte offset or row, why); `total` is the message
    count where the index tells it (for the progress bar), else None."""

    def __init__(self, path: str | os.PathLike):
        _rosbags()
        self.path = Path(path)
        self.files = _bag_files(self.path)
        self.skipped: list[Skipped] = []
        self.total: int | None = None
        self.size = sum(f.stat().st_size for f in self.files)
        self.pos = 0  # bytes (or a share of them) read so far, for progress without a count

    def __iter__(self) -> Iterator[BagMessage]:
        for f in self.files:
            yield from self._file(f)

    def _file(self, f: Path) -> Iterator[BagMessage]:
        from rosbags.highlevel import AnyReader

        try:
            reader = AnyReader([f])
            reader.open()
        except Exception as e:  # noqa: BLE001 -- rosbags' errors for a damaged index: scan instead
            self.skipped.append(Skipped(str(f), f"the index does not read ({e}); scanned from the start"))
            scan = {".bag": self._scan_ros1, ".mcap": self._scan_mcap, ".db3": self._scan_db3}[f.suffix]
            base = self.pos
            for m in scan(f):
                yield m
            self.pos = base + f.stat().st_size
            return
        try:
            self.total = (self.total or 0) + reader.message_count
            fmt = "ros1" if f.suffix == ".bag" else "cdr"
            try:
                for i, (c, t, raw) in enumerate(reader.messages()):
                    self.pos += 1
                    yield BagMessage(c.topic, c.msgtype, c.msgdef.data if c.msgdef else "", fmt, t, bytes(raw),
                                     f"{f} message {i}")
            except Exception as e:  # noqa: BLE001 -- a damaged chunk behind a good index
                self.skipped.append(Skipped(str(f), f"reading stopped: {e}"))
        finally:
            reader.close()

    # ROS 1: records of <u32 header length><header fields><u32 data length><data> (rosbag format 2.0)
    def _scan_ros1(self, f: Path) -> Iterator[BagMessage]:
        buf = f.read_bytes()
        magic = b"#ROSBAG V2.0\n"
        if not buf.startswith(magic):
            self.skipped.append(Skipped(f"{f} byte 0", "not a ROS 1 bag (no #ROSBAG V2.0 line)"))
            return
        conns: dict[int, tuple[str, str, str]] = {}
        yield from self._ros1_records(f, memoryview(buf), len(magic), conns, top=True)

    def _ros1_records(self, f: Path, buf: memoryview, p: int, conns: dict, top: bool, base: int = 0):
        import bz2

        import lz4.frame

        n = len(buf)
        while p < n:
            at = base + p
            try:
                (hlen,) = struct.unpack_from("<I", buf, p)
                if p + 4 + hlen + 4 > n:
                    raise ValueError("the record's header runs past the end")
                header = _ros1_header(buf[p + 4:p + 4 + hlen])
                (dlen,) = struct.unpack_from("<I", buf, p + 4 + hlen)
                d0 = p + 8 + hlen
                data = buf[d0:d0 + dlen]
                op = header.get("op", b"\0")[0]
            except (struct.error, ValueError) as e:
                self.skipped.append(Skipped(f"{f} byte {at}", f"{e}; the rest ({n - p} bytes) not read"))
                return
            truncated = d0 + dlen > n
            if op == 0x05:  # chunk
                comp = header.get("compression", b"none").decode()
                if comp == "none":
                    yield from self._ros1_records(f, data, 0, conns, False, base + d0)
                elif truncated:
                    self.skipped.append(Skipped(f"{f} byte {at}", f"a {comp} chunk cut off by the end of the file"))
                    return
                else:
                    try:
                        inner = bz2.decompress(data) if comp == "bz2" else lz4.frame.decompress(bytes(data))
                    except Exception as e:  # noqa: BLE001 -- a damaged chunk: skip it, go on
                        self.skipped.append(Skipped(f"{f} byte {at}", f"{comp} chunk does not decompress ({e})"))
                    else:
                        yield from self._ros1_records(f, memoryview(inner), 0, conns, False, base + d0)
            elif truncated:
                self.skipped.append(Skipped(f"{f} byte {at}", "a record cut off by the end of the file"))
                return
            elif op == 0x07:  # connection
                fields = _ros1_header(data)
                cid = struct.unpack("<I", header["conn"])[0]
                conns[cid] = (fields.get("topic", header.get("topic", b"")).decode(),
                              ros2_name(fields["type"].decode()), fields.get("message_definition", b"").decode())
            elif op == 0x02:  # message data
                cid = struct.unpack("<I", header["conn"])[0]
                sec, nsec = struct.unpack("<II", header["time"])
                if cid not in conns:
                    self.skipped.append(Skipped(f"{f} byte {at}", f"a message of unknown connection {cid}"))
                else:
                    topic, msgtype, msgdef = conns[cid]
                    yield BagMessage(topic, msgtype, msgdef, "ros1", sec * 1_000_000_000 + nsec, bytes(data),
                                     f"{f} byte {at}")
            if top:
                self.pos = base + p
            p = d0 + dlen

    def _scan_mcap(self, f: Path) -> Iterator[BagMessage]:
        from rowpilot.recorder.reader import McapReader

        try:
            with McapReader(f) as rd:
                for kind, obj, off in rd.scan():
                    if kind != "message":
                        continue
                    ch = obj.channel
                    sch = rd.schemas.get(ch.schema_id)
                    self.pos = off
                    yield BagMessage(ch.topic, sch.name if sch else "", bytes(sch.data).decode() if sch else "",
                                     "cdr", obj.log_time, bytes(obj.data), f"{f} byte {off}")
        except RecordingError as e:
            self.skipped.append(Skipped(str(f), f"reading stopped: {e}"))

    def _scan_db3(self, f: Path) -> Iterator[BagMessage]:
        import tempfile

        with tempfile.TemporaryDirectory(prefix="rowpilot-db3-") as tmp:
            yield from self._read_db3(f, _padded_sqlite(f, Path(tmp) / f.name))

    def _read_db3(self, f: Path, path: Path) -> Iterator[BagMessage]:
        try:
            db = sqlite3.connect(f"file:{path}?mode=ro&immutable=1", uri=True)
            topics = {i: (n, t) for i, n, t in db.execute("SELECT id, name, type FROM topics")}
            defs = {}
            try:  # rosbag2 >= Iron keeps the definitions
                defs = dict(db.execute("SELECT topic_type, encoded_message_definition FROM message_definitions"))
            except sqlite3.Error:
                pass
            cur = db.execute("SELECT rowid, topic_id, timestamp, data FROM messages ORDER BY rowid")
        except sqlite3.Error as e:
            self.skipped.append(Skipped(str(f), f"the database does not open ({e}): nothing read"))
            return
        row, bad, first_bad = 0, 0, None
        try:
            for row, tid, t, data in cur:
                if tid not in topics or t is None or data is None:  # a row on a page the file no longer has
                    bad += 1
                    first_bad = f"after row {row}" if first_bad is None else first_bad
                    continue
                name, msgtype = topics[tid]
                self.pos = min(row * 64, self.size)  # rows, not bytes: the bar is rough here
                yield BagMessage(name, msgtype, defs.get(msgtype, ""), "cdr", int(t), bytes(data), f"{f} row {row}")
        except sqlite3.Error as e:
            self.skipped.append(Skipped(f"{f} after row {row}", f"reading stopped ({e})"))
        finally:
            db.close()
        if bad:
            self.skipped.append(Skipped(f"{f} {first_bad}", f"{bad} rows unreadable (their pages are cut off)"))


def _padded_sqlite(f: Path, tmp: Path) -> Path:
    """A truncated SQLite file padded with empty pages to the size its header says: SQLite then
    reads every page that is there (unpadded, it refuses the whole file as malformed)."""
    with open(f, "rb") as fh:
        head = fh.read(100)
    size = f.stat().st_size
    if len(head) < 100 or not head.startswith(b"SQLite format 3\0"):
        return f
    page = struct.unpack(">H", head[16:18])[0]
    page = 65536 if page == 1 else page
    want = page * struct.unpack(">I", head[28:32])[0]
    if want <= size:
        return f
    import shutil

    shutil.copyfile(f, tmp)
    with open(tmp, "ab") as fh:
        fh.truncate(want)
    return tmp


def _ros1_header(buf: memoryview) -> dict[str, bytes]:
    out, p, n = {}, 0, len(buf)
    while p < n:
        (ln,) = struct.unpack_from("<I", buf, p)
        if p + 4 + ln > n:
            raise ValueError("a header field runs past the end")
        k, _, v = bytes(buf[p + 4:p + 4 + ln]).partition(b"=")
        out[k.decode(errors="replace")] = v
        p += 4 + ln
    return out


# -- topic -> key rules ----------------------------------------------------------------------------
def parse_rules(items: list[str], yaml_file: str | None = None) -> list[tuple[str, str]]:
    """`--map /fix=gnss/fix` items and a YAML file ({topic: key, ...}) as (topic or prefix, key) rules."""
    rules = []
    if yaml_file:
        import yaml

        try:
            with open(yaml_file) as fh:
                doc = yaml.safe_load(fh) or {}
        except (OSError, yaml.YAMLError) as e:
            raise RowpilotError(f"{yaml_file}: {e}") from None
        if not isinstance(doc, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in doc.items()):
            raise RowpilotError(f"{yaml_file}: expected a mapping of ROS topic to key, e.g. '/fix: gnss/fix'")
        rules += list(doc.items())
    for it in items:
        src, sep, dst = it.partition("=")
        if not sep or not src or not dst:
            raise RowpilotError(f"--map {it!r}: expected TOPIC=KEY, e.g. /fix=gnss/fix")
        rules.append((src, dst))
    return rules


def key_for(topic: str, rules: list[tuple[str, str]], namespace: str) -> str:
    """The key of a topic: an exact rule, else the longest prefix rule, else the topic's own name."""
    from rowpilot.keys import full_key

    t = topic.rstrip("/")
    best = None
    for src, dst in rules:
        s = src.rstrip("/")
        if t == s:
            best = (1 << 30, dst)
            break
        if t.startswith(s + "/") and (best is None or len(s) > best[0]):
            best = (len(s), dst.rstrip("/") + t[len(s):])
    key = best[1] if best else t.lstrip("/")
    return full_key(namespace, key.strip("/")) if not key.startswith("/") else key.lstrip("/")


# -- ROS message -> rowpilot message -----------------------------------------------------------------
def stamp_ns(msg) -> int | None:
    h = getattr(msg, "header", None)
    st = getattr(h, "stamp", None)
    if st is None:
        return None
    return int(st.sec) * 1_000_000_000 + int(getattr(st, "nanosec", getattr(st, "nsec", 0)))


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def navsat_to_fix(msg, stamp: int, seq: int):
    from rowpilot.messages.gnss import Fix

    status = int(msg.status.status)
    quality = NAVSAT_QUALITY.get(status, "single" if status > 2 else "none")
    lat, lon, alt = _finite(msg.latitude), _finite(msg.longitude), _finite(msg.altitude)
    if quality == "none" or lat is None or lon is None:
        return Fix(stamp_ns=stamp, seq=seq, quality="none")
    sig = [None, None, None]
    if int(msg.position_covariance_type) > 0:  # ENU: [0] east, [4] north, [8] up
        cov = np.asarray(msg.position_covariance, dtype=float)
        sig = [math.sqrt(c) if math.isfinite(c) and c >= 0 else None for c in (cov[0], cov[4], cov[8])]
    # NavSatFix.altitude is above the WGS 84 ellipsoid and carries no geoid: the Fix keeps that
    # height, with a separation of 0 (alt_m + geoid_sep_m is the ellipsoidal height either way)
    return Fix(stamp_ns=stamp, seq=seq, quality=quality, lat_deg=lat, lon_deg=lon, alt_m=alt,
               geoid_sep_m=0.0 if alt is not None else None,
               lon_sigma_m=sig[0], lat_sigma_m=sig[1], alt_sigma_m=sig[2])


def image_to_frame(msg, stamp: int, seq: int):
    """sensor_msgs/Image -> Frame; raises ValueError for an encoding we do not map."""
    from rowpilot.messages.camera import Frame

    enc, h, w, step = str(msg.encoding), int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    kinds = {"bgr8": (np.uint8, 3), "rgb8": (np.uint8, 3), "mono8": (np.uint8, 1), "8UC1": (np.uint8, 1),
             "mono16": (np.uint16, 1), "16UC1": (np.uint16, 1), "32FC1": (np.float32, 1)}
    if enc not in kinds:
        raise ValueError(f"image encoding {enc!r} is not mapped (expected one of {', '.join(kinds)})")
    dtype, ch = kinds[enc]
    row = w * ch * np.dtype(dtype).itemsize
    if step < row or data.size < step * h:
        raise ValueError(f"{enc} {w}x{h} step {step} needs {step * h} bytes, found {data.size}")
    arr = data[:step * h].reshape(h, step)[:, :row].copy().view(np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<"))
    arr = arr.astype(dtype).reshape((h, w, ch) if ch > 1 else (h, w))
    if enc == "32FC1":  # depth in metres -> our 16UC1 millimetres, no return = 0
        mm = np.where(np.isfinite(arr) & (arr > 0), np.rint(arr * 1000.0), 0)
        arr, enc = np.clip(mm, 0, 65535).astype(np.uint16), "16UC1"
    enc = {"8UC1": "mono8"}.get(enc, enc)
    return Frame(stamp, seq, enc, np.ascontiguousarray(arr))


def compressed_to_frame(msg, stamp: int, seq: int):
    import cv2

    from rowpilot.messages.camera import Frame

    fmt = str(msg.format)
    buf = np.asarray(msg.data, dtype=np.uint8)
    if "compresseddepth" in fmt.lower():
        buf = buf[12:]  # compressed_depth_image_transport's header (format and quantisation), then a PNG
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"compressed image ({fmt!r}, {buf.size} bytes) does not decode")
    if img.dtype == np.uint16 and img.ndim == 2:
        enc = "16UC1"
    elif img.ndim == 2:
        enc = "mono8"
    elif img.dtype == np.uint8 and img.shape[2] in (3, 4):
        img, enc = (img[:, :, :3] if img.shape[2] == 4 else img), "bgr8"
    else:
        raise ValueError(f"compressed image decodes to {img.dtype} {img.shape}, which is not mapped")
    return Frame(stamp, seq, enc, np.ascontiguousarray(img))


def camera_info(msg, stamp: int, seq: int):
    from rowpilot.messages.camera import CameraInfo

    K = list(getattr(msg, "k", None) if getattr(msg, "k", None) is not None else msg.K)
    D = getattr(msg, "d", None)
    D = list(D if D is not None else msg.D)
    frame_id = str(msg.header.frame_id) or "camera"
    return CameraInfo(stamp_ns=stamp, seq=seq, width=int(msg.width), height=int(msg.height), fx=float(K[0]),
                      fy=float(K[4]), cx=float(K[2]), cy=float(K[5]),
                      distortion_model=str(msg.distortion_model) or "plumb_bob", D=[float(x) for x in D],
                      frame_id=frame_id)


def plain(msg):
    """A rosbags message as JSON-able Python (dicts, lists, numbers, strings)."""
    if dataclasses.is_dataclass(msg):
        return {f.name: plain(getattr(msg, f.name)) for f in dataclasses.fields(msg) if not f.name.startswith("__")}
    if isinstance(msg, np.ndarray):
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [plain(x) for x in msg]
    if isinstance(msg, float) and not math.isfinite(msg):
        return None
    return msg


_BASE_JSON = {"bool": "boolean", "string": "string", "float32": "number", "float64": "number"}


def json_schema_for(typestore, msgtype: str) -> dict:
    """JSON Schema of a ROS message type from its field definitions (self-contained, $defs)."""
    defs: dict[str, dict] = {}

    def of(node) -> dict:
        kind, desc = node
        kind = int(kind)
        if kind == 1:  # base
            name = desc[0]
            return {"type": _BASE_JSON.get(name, "integer")}
        if kind == 2:  # a named message type
            ref(desc)
            return {"$ref": f"#/$defs/{desc.replace('/', '.')}"}
        inner, n = desc
        out = {"type": "array", "items": of(inner)}
        if kind == 3:
            out["minItems"] = out["maxItems"] = n
        return out

    def body(t: str) -> dict:
        _, fields = typestore.fielddefs[t]
        return {"type": "object", "properties": {name: of(node) for name, node in fields},
                "required": [name for name, _ in fields], "title": t}

    def ref(t: str) -> None:
        k = t.replace("/", ".")
        if k not in defs:
            defs[k] = {}
            defs[k] = body(t)

    out = body(msgtype)
    out["properties"] = {"stamp_ns": {"type": "integer"}, "seq": {"type": "integer"}, **out["properties"]}
    out["required"] = ["stamp_ns", "seq", *out["required"]]
    if defs:
        out["$defs"] = defs
    return out


def from_plain(typestore, msgtype: str, value: dict):
    """The inverse of plain(): a rosbags message of `msgtype` from a dict (export of imported JSON)."""
    cls = typestore.types[msgtype]
    _, fields = typestore.fielddefs[msgtype]
    kw = {}
    for name, (kind, desc) in fields:
        v = value.get(name)
        kind = int(kind)
        if kind == 1:
            kw[name] = v if v is not None else (float("nan") if desc[0].startswith("float") else 0)
        elif kind == 2:
            kw[name] = from_plain(typestore, desc, v or {})
        else:
            (ikind, idesc), _ = desc
            if int(ikind) == 1 and idesc[0] != "string":
                kw[name] = np.asarray([x if x is not None else float("nan") for x in (v or [])],
                                      dtype=np.dtype({"bool": "bool", "byte": "uint8", "char": "uint8"}.get(idesc[0], idesc[0])))
            elif int(ikind) == 2:
                kw[name] = [from_plain(typestore, idesc, x) for x in (v or [])]
            else:
                kw[name] = list(v or [])
    return cls(**kw)


# -- import ----------------------------------------------------------------------------------------
class RosJson(msgspec.Struct):
    """What the recorder reads from an imported JSON message: its stamp and seq (the rest is ignored)."""

    stamp_ns: int = 0
    seq: int = 0


@dataclass
class TopicReport:
    topic: str
    msgtype: str
    key: str
    kind: str  # Fix | Frame | CameraInfo | json | raw
    count: int = 0
    skipped: int = 0
    first_problem: str = ""


@dataclass
class ImportReport:
    source: str
    output: str
    topics: dict[str, TopicReport] = field(default_factory=dict)
    skipped: list[Skipped] = field(default_factory=list)
    messages: int = 0
    wall_s: float = 0.0

    @property
    def raw_types(self) -> list[str]:
        return sorted({t.msgtype for t in self.topics.values() if t.kind == "raw"})

    def lines(self) -> list[str]:
        out = [f"{self.source} -> {self.output}: {self.messages} messages, {len(self.topics)} topics, "
               f"{self.wall_s:.1f} s"]
        for t in sorted(self.topics.values(), key=lambda t: t.topic):
            extra = f", {t.skipped} skipped (first: {t.first_problem})" if t.skipped else ""
            out.append(f"  {t.topic}  {t.msgtype} -> {t.key}  {t.kind}  {t.count}{extra}")
        if self.raw_types:
            out.append(f"kept raw with their ROS schema (not mapped): {', '.join(self.raw_types)}")
        for s in self.skipped:
            out.append(f"skipped: {s}")
        return out


def kind_of(msgtype: str) -> str:
    return {"sensor_msgs/msg/NavSatFix": "Fix", "sensor_msgs/msg/Image": "Frame",
            "sensor_msgs/msg/CompressedImage": "Frame", "sensor_msgs/msg/CameraInfo": "CameraInfo"}.get(
        msgtype, "json" if msgtype in JSON_TYPES else "raw")


class Mapper:
    """ROS messages -> (key, Zenoh encoding, payload) for the recorder, and the plans it cannot guess."""

    def __init__(self, rules, namespace: str):
        self.rules, self.namespace = rules, namespace
        self.decoder = Decoder()
        self.seq: dict[str, int] = {}
        self.plans: dict[str, object] = {}  # key -> Plan for json and raw channels
        self.topics: dict[str, TopicReport] = {}

    def convert(self, m: BagMessage) -> tuple[str, str, bytes]:
        """Raises ValueError (or rosbags' errors) when the message does not convert."""
        from rowpilot.messages import encode, encoding_for
        from rowpilot.frames import FRAME_ENCODING

        tr = self.topics.get(m.topic)
        if tr is None:
            tr = self.topics[m.topic] = TopicReport(m.topic, m.msgtype, key_for(m.topic, self.rules, self.namespace),
                                                    kind_of(m.msgtype))
        key, kind = tr.key, tr.kind
        if kind == "raw":
            self._plan_raw(key, m)
            return key, f"{RAW_ENCODING};{m.fmt};{m.msgtype}", m.raw
        msg = self.decoder.decode(m)
        seq = self.seq[key] = self.seq.get(key, 0) + 1
        ros_seq = getattr(getattr(msg, "header", None), "seq", None)  # ROS 1 headers count themselves
        seq = int(ros_seq) if ros_seq else seq
        stamp = stamp_ns(msg)
        stamp = stamp if stamp else m.log_time  # no header, or a zero stamp: the bag's time
        if kind == "Fix":
            return key, "application/json;Fix", encode(navsat_to_fix(msg, stamp, seq))
        if kind == "CameraInfo":
            info = camera_info(msg, stamp, seq)
            return key, encoding_for(type(info)), encode(info)
        if kind == "Frame":
            from rowpilot.messages.camera import pack_frame

            conv = image_to_frame if m.msgtype.endswith("/Image") else compressed_to_frame
            return key, FRAME_ENCODING, pack_frame(conv(msg, stamp, seq))
        self._plan_json(key, m)
        return key, f"application/json;{m.msgtype}", json.dumps({"stamp_ns": stamp, "seq": seq, **plain(msg)}).encode()

    def _plan_json(self, key: str, m: BagMessage) -> None:
        if key in self.plans:
            return
        from rowpilot.recorder.schemas import Plan

        schema = json.dumps(json_schema_for(self.decoder.stores[m.fmt], m.msgtype), sort_keys=True).encode()
        meta = {"zenoh.key": key, "zenoh.encoding": f"application/json;{m.msgtype}", "rowpilot.kind": "json",
                "rowpilot.type": m.msgtype, "ros.topic": m.topic, "ros.type": m.msgtype}
        self.plans[key] = Plan(key, "json", key, "json", (m.msgtype, "jsonschema", schema), meta, "zstd", "json",
                               type_name=m.msgtype, msg_cls=RosJson)

    def _plan_raw(self, key: str, m: BagMessage) -> None:
        if key in self.plans:
            return
        from rowpilot.recorder.schemas import Plan

        msgdef = m.msgdef or self.decoder.msgdef(m.fmt, m.msgtype)
        enc = "ros1" if m.fmt == "ros1" else "cdr"
        meta = {"zenoh.key": key, "zenoh.encoding": f"{RAW_ENCODING};{m.fmt};{m.msgtype}", "rowpilot.kind": "bytes",
                "ros.topic": m.topic, "ros.type": m.msgtype}
        self.plans[key] = Plan(key, "bytes", key, enc, (m.msgtype, "ros1msg" if enc == "ros1" else "ros2msg",
                                                       msgdef.encode()), meta, "zstd", "json")

    def plan(self, key: str, encoding: str, payload):
        return self.plans.get(key)


def _bar(done: float, total: float, n: int, t0: float) -> None:
    width = 30
    frac = min(done / total, 1.0) if total else 1.0
    fill = int(frac * width)
    sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {frac * 100:5.1f} % {n} messages "
                     f"{time.monotonic() - t0:.1f} s   ")
    sys.stderr.flush()


def import_bag(path: str, output: str, *, rules=(), namespace: str = "rover/1", progress: bool = False) -> ImportReport:
    """A ROS bag as a rowpilot session (OUT.mcap, overwritten): see the module's docstring."""
    from rowpilot.recorder.writer import Recorder, RecorderParams

    bag = Bag(path)
    mapper = Mapper(list(rules), namespace)
    report = ImportReport(str(path), output)
    if os.path.exists(output):
        os.remove(output)  # an import is a conversion: OUT is what this bag becomes
    rec = Recorder(RecorderParams(output=output, keys=(), deterministic=True, frame_codec="zstd",
                                  json_codec="zstd", queue_bytes=256 << 20, flush_s=5.0),
                   planner=mapper.plan).start()  # chunks of 5 s of bag time (a live recorder's 0.5 s is its crash bound)
    t0 = last = time.monotonic()
    try:
        for m in bag:
            try:
                key, enc, payload = mapper.convert(m)
            except Exception as e:  # noqa: BLE001 -- one message that does not convert: counted, named, skipped
                tr = mapper.topics[m.topic]
                tr.skipped += 1
                if not tr.first_problem:
                    tr.first_problem = f"{m.where}: {e}"
                continue
            rec.put(key, enc, payload, int(m.log_time), block=True)
            mapper.topics[m.topic].count += 1
            report.messages += 1
            if progress and time.monotonic() - last > 0.2:
                last = time.monotonic()
                _bar(bag.pos, bag.total or bag.size, report.messages, t0)
    finally:
        files = rec.stop()
    if progress:
        _bar(1, 1, report.messages, t0)
        sys.stderr.write("\n")
    report.output = files[0] if files else output
    report.topics, report.skipped = mapper.topics, bag.skipped
    report.wall_s = time.monotonic() - t0
    return report


def is_ros2_mcap(path: str) -> bool:
    """Whether an MCAP file is a ROS 2 bag (CDR messages), not a rowpilot session."""
    from rowpilot.recorder.reader import McapReader

    try:
        with McapReader(path) as rd:
            s = rd.summary()
            chans = s.channels.values() if s else (o for k, o, _ in rd.scan() if k == "channel")
            for c in chans:
                return c.message_encoding == "cdr"
    except RecordingError:
        return False
    return False


# -- export ----------------------------------------------------------------------------------------
@dataclass
class ExportReport:
    source: str
    output: str
    topics: dict[str, list] = field(default_factory=dict)  # topic -> [msgtype, count]
    skipped: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f"{self.source} -> {self.output}: ROS 2 bag (mcap storage, cdr), "
               f"{sum(c for _, c in self.topics.values())} messages"]
        for t, (mt, c) in sorted(self.topics.items()):
            out.append(f"  {t}  {mt}  {c}")
        out += [f"skipped: {s}" for s in self.skipped]
        return out


def _ros_time(ts, ns: int):
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def _header(ts, ns: int, frame_id: str):
    return ts.types["std_msgs/msg/Header"](stamp=_ros_time(ts, ns), frame_id=frame_id)


def fix_to_navsat(ts, fix):
    from rowpilot.messages.foxglove import ellipsoidal_height_m

    T = ts.types
    status = {v: k for k, v in NAVSAT_QUALITY.items()}.get(fix.quality, 2 if fix.quality == "rtk-float" else 0)
    sig = (fix.lon_sigma_m, fix.lat_sigma_m, fix.alt_sigma_m)
    known = sig[0] is not None and sig[1] is not None
    cov = np.zeros(9)
    if known:
        cov[0], cov[4], cov[8] = sig[0] ** 2, sig[1] ** 2, (sig[2] or 0.0) ** 2
    nan = float("nan")
    return T["sensor_msgs/msg/NavSatFix"](
        header=_header(ts, fix.stamp_ns, "gnss"), status=T["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
        latitude=fix.lat_deg if fix.lat_deg is not None else nan,
        longitude=fix.lon_deg if fix.lon_deg is not None else nan,
        altitude=h if (h := ellipsoidal_height_m(fix)) is not None else nan, position_covariance=cov,  # above the ellipsoid
        position_covariance_type=2 if known else 0)


def frame_to_image(ts, frame, frame_id: str):
    data = np.ascontiguousarray(frame.data)
    return ts.types["sensor_msgs/msg/Image"](
        header=_header(ts, frame.stamp_ns, frame_id), height=data.shape[0], width=data.shape[1],
        encoding=frame.encoding, is_bigendian=0, step=data.strides[0], data=data.view(np.uint8).ravel())


def info_to_camera_info(ts, info):
    T = ts.types
    K = np.array([info.fx, 0, info.cx, 0, info.fy, info.cy, 0, 0, 1], dtype=float)
    P = np.array([info.fx, 0, info.cx, 0, 0, info.fy, info.cy, 0, 0, 0, 1, 0], dtype=float)
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return T["sensor_msgs/msg/CameraInfo"](
        header=_header(ts, info.stamp_ns, info.frame_id), height=info.height, width=info.width,
        distortion_model=info.distortion_model, d=np.asarray(info.D, dtype=float), k=K, r=np.eye(3).ravel(), p=P,
        binning_x=0, binning_y=0, roi=roi)


def export_ros2(path: str, output: str, *, progress: bool = False) -> ExportReport:
    """A rowpilot session as a ROS 2 bag folder (MCAP storage): see the module's docstring."""
    _rosbags()
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg

    from rowpilot.messages import REGISTRY
    from rowpilot.recorder.reader import McapReader
    from rowpilot.recorder.images import frame_from_compressed, frame_from_raw_image

    dec = Decoder()
    ts = dec.stores["cdr"]
    report = ExportReport(path, output)
    if os.path.exists(output):
        raise RowpilotError(f"{output}: exists (a ROS 2 bag is a new folder)")
    conns: dict[int, tuple] = {}  # channel id -> (writer connection, converter)
    with McapReader(path) as rd, Writer(output, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        s = rd.require_summary()
        total = s.statistics.message_count if s.statistics else 0
        t0 = time.monotonic()
        for i, m in enumerate(rd.messages()):
            ch = m.channel
            meta = ch.metadata
            if "rowpilot.derived_from" in meta:
                continue
            if ch.id not in conns:
                conns[ch.id] = _export_channel(rd, ch, ts, w, get_types_from_msg, REGISTRY)
                if conns[ch.id][0] is None:
                    report.skipped.append(f"{ch.topic}: {conns[ch.id][1]}")
            conn, convert = conns[ch.id]
            if conn is None:
                continue
            try:
                data = convert(m, frame_from_raw_image, frame_from_compressed, msgspec)
            except Exception as e:  # noqa: BLE001 -- one message that does not convert: named, skipped
                report.skipped.append(f"{ch.topic} at log time {m.log_time}: {e}")
                continue
            w.write(conn, m.log_time, data)
            report.topics.setdefault(conn.topic, [conn.msgtype, 0])[1] += 1
            if progress and i % 200 == 0:
                _bar(i, total, i, t0)
        if progress:
            _bar(1, 1, total, t0)
            sys.stderr.write("\n")
    return report


def _export_channel(rd, ch, ts, w, get_types_from_msg, REGISTRY):
    """(rosbags connection, converter(msg, ...) -> CDR bytes) for one channel, or (None, why)."""
    meta = ch.metadata
    key = meta.get("zenoh.key", ch.topic)
    topic = "/" + key.strip("/")
    kind = meta.get("rowpilot.kind")
    ser = ts.serialize_cdr
    if kind == "frame":
        fmt = meta.get("rowpilot.image_format", "raw")
        enc = meta.get("rowpilot.frame_encoding", "bgr8")

        def conv(m, raw, comp, _):
            f = raw(m.data, m.sequence, m.publish_time, ch.topic) if fmt == "raw" else \
                comp(m.data, m.sequence, m.publish_time, ch.topic, enc)
            return ser(frame_to_image(ts, f, key), "sensor_msgs/msg/Image")
        return w.add_connection(topic, "sensor_msgs/msg/Image", typestore=ts), conv
    ros_type = meta.get("ros.type")
    if kind == "bytes" and ros_type:
        sch = rd.schemas.get(ch.schema_id)
        if ch.message_encoding != "cdr":
            return None, f"kept raw as {ch.message_encoding} ({ros_type}): not CDR, not exported"
        try:
            ts.register(get_types_from_msg(bytes(sch.data).decode(), ros_type))
        except Exception:  # noqa: BLE001 -- the store knows it already
            pass
        return w.add_connection(topic, ros_type, typestore=ts), lambda m, *a: bytes(m.data)
    if kind == "json" and ros_type:
        def conv(m, raw, comp, msgspec):
            d = json.loads(bytes(m.data))
            return ser(from_plain(ts, ros_type, d), ros_type)
        return w.add_connection(topic, ros_type, typestore=ts), conv
    type_name = meta.get("rowpilot.type")
    if type_name == "Fix":
        cls = REGISTRY["Fix"]
        return (w.add_connection(topic, "sensor_msgs/msg/NavSatFix", typestore=ts),
                lambda m, r, c, msgspec: ser(fix_to_navsat(ts, msgspec.json.decode(bytes(m.data), type=cls)),
                                             "sensor_msgs/msg/NavSatFix"))
    if type_name == "CameraInfo":
        cls = REGISTRY["CameraInfo"]
        return (w.add_connection(topic, "sensor_msgs/msg/CameraInfo", typestore=ts),
                lambda m, r, c, msgspec: ser(info_to_camera_info(ts, msgspec.json.decode(bytes(m.data), type=cls)),
                                             "sensor_msgs/msg/CameraInfo"))
    if kind == "json" or ch.message_encoding == "json":
        String = ts.types["std_msgs/msg/String"]
        return (w.add_connection(topic, "std_msgs/msg/String", typestore=ts),
                lambda m, *a: ser(String(data=bytes(m.data).decode()), "std_msgs/msg/String"))
    return None, f"{ch.message_encoding or 'bytes'} without a ROS equivalent: not exported"
