"""live node: the running graph in Foxglove, over the Foxglove WebSocket protocol (foxglove-sdk).

Open Foxglove, "Open connection", ws://<rover>:8765. Every input is optional; wire what you want to
see. What each becomes:

| input (graph key)       | Foxglove topic          | schema                               | panel          |
|-------------------------|-------------------------|--------------------------------------|----------------|
| rgb (camera/rgb)        | /camera/image           | foxglove.CompressedImage (JPEG)      | Image          |
| bolls, rows, headland   | /camera/annotations     | foxglove.ImageAnnotations            | Image (overlay)|
| fix (gnss/fix)          | /gnss/fix               | foxglove.LocationFix (as recorded)   | Map            |
| state (state)           | /state                  | State (JSON Schema of the message)   | Plot, Raw      |
| cmd (steer/cmd)         | /steer/cmd              | SteerCmd                             | Plot           |
| status (steer/status)   | /steer/status           | SteerStatus                          | Plot           |
| any other input `x`     | /x                      | its message's JSON Schema            | Raw, Plot      |

Each camera frame goes out with the newest detections drawn over it (stamped with the frame's time):
bolls as circles (green when seen in their frame, orange when only propagated) with their ids, rows
as polylines. The detector runs a frame or two behind the camera, so the overlay may lag by that much. Images are downscaled to
`max_width_px` and sent every `image_every`-th frame, so a Wi-Fi link is not flooded.
The server listens on `host` (127.0.0.1 by default: reach it through an SSH tunnel, see
docs/deploy.md) behind a login (gate.py, issue 19): a client must give the token of `token_file`
(`rowpilot secrets` makes it), as `ws://rover:8765/?token=T` or `Authorization: Bearer T`; with
`tls_cert`/`tls_key` the server speaks wss:// only. `insecure: true` (`--set live.insecure=true`)
serves without a login, and says so in a warning.

Behind the login a Foxglove client may stop, pause and resume the rover it shows (issue 19): it
advertises `/operator/cmd` (json) and publishes `{"command": "stop" | "pause" | "resume", "reason":
"...", "operator": "ann"}` (Foxglove's Publish panel); the node sends it as `rowpilot stop` does
(rowpilot.operator.send: a resume undoes the holds in force, the launcher confirms) and logs the
answer. Without a login (`insecure`) nobody may: the capability is not offered.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import msgspec

from rowpilot import messages
from rowpilot.errors import ConfigError
from rowpilot.messages.camera import Frame

from rowpilot.params import param

OPTIONAL_ANNOTATIONS = ("bolls", "rows", "headland")


@dataclass(frozen=True)
class Params:
    host: str = "127.0.0.1"  # where the WebSocket server listens; ours (loopback: nobody else on the Wi-Fi)
    port: int = param(8765, ge=0, le=65535)  # Foxglove's default WebSocket port
    name: str = "rowpilot"  # server name shown in Foxglove
    max_width_px: int = param(640, gt=0)  # images wider than this are downscaled before JPEG, ours
    jpeg_quality: int = param(80, ge=0, le=100)  # ours
    image_every: int = param(1, ge=1)  # send every n-th camera frame
    token_file: str = "secrets/live-token.txt"  # the token a client must give (`rowpilot secrets` makes it)
    insecure: bool = False  # no login at all (a warning says so); only on a trusted network
    tls_cert: str = ""  # PEM certificate (rowpilot secrets --certs): wss:// only
    tls_key: str = ""  # its private key
    operator_publish: bool = True  # behind the login: a Foxglove client may publish stop / pause / resume on /operator/cmd


def _read(path: str, field: str) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as e:
        how = ("make it with `rowpilot secrets graph.yaml`, or serve without a login on a trusted network "
               "with --set live.insecure=true") if field == "token_file" else "make them with `rowpilot secrets --certs`"
        raise ConfigError(path, None, f"live.params.{field}", f"cannot read it: {e.strerror} ({how})") from None


class OperatorPublish:
    """A foxglove-sdk ServerListener: client messages on `/operator/cmd` become operator commands."""

    TOPIC = "/operator/cmd"

    def __init__(self, node):
        self.node, self.channels = node, {}

    def on_client_advertise(self, client, channel) -> None:
        if channel.topic == self.TOPIC:
            self.channels[(client.id, channel.id)] = channel.topic

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        self.channels.pop((client.id, client_channel_id), None)

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        import threading

        from rowpilot import operator as op

        if (client.id, client_channel_id) not in self.channels:
            return
        try:
            msg = json.loads(bytes(data))
            command = msg["command"]
            if command not in ("stop", "pause", "resume"):
                raise ValueError(f"command {command!r}")
        except (ValueError, KeyError, TypeError) as e:
            self.node.count("operator_bad")
            self.node.log.warning("live: a Foxglove client's /operator/cmd is no command (%s): %r", e, bytes(data)[:80])
            return
        who = f"{str(msg.get('operator') or 'client')[:40]}@foxglove-{client.id}"

        def send():
            sent = op.send(self.node.session, self.node.namespace, command, who, str(msg.get("reason", ""))[:200],
                           via="foxglove")
            self.node.count("operator_sent" if sent.confirmed else "operator_unconfirmed")
            self.node.log.warning("live: %s", op.report(sent))

        threading.Thread(target=send, daemon=True).start()


def _ts(stamp_ns: int):
    from foxglove.messages import Timestamp

    return Timestamp(sec=int(stamp_ns // 1_000_000_000), nsec=int(stamp_ns % 1_000_000_000))


def jpeg(frame: Frame, max_width_px: int, quality: int) -> tuple[bytes, float]:
    """JPEG bytes of a frame (bgr8/rgb8/mono8/mono16), and the scale applied (<= 1)."""
    import cv2
    import numpy as np

    img = frame.data
    if frame.encoding == "rgb8":
        img = img[..., ::-1]
    elif frame.encoding in ("mono16", "16UC1"):
        img = cv2.convertScaleAbs(img, alpha=255.0 / max(1.0, float(np.percentile(img, 99))))
    scale = min(1.0, max_width_px / img.shape[1])
    if scale < 1.0:
        img = cv2.resize(img, (int(img.shape[1] * scale), int(img.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(img), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return buf.tobytes(), scale


def annotations(stamp_ns: int, scale: float, bolls=None, rows=None):
    """foxglove ImageAnnotations for the frame at stamp_ns: bolls as circles with ids, rows as lines."""
    from foxglove.messages import (CircleAnnotation, Color, ImageAnnotations, Point2, PointsAnnotation,
                                   PointsAnnotationType, TextAnnotation)

    ts = _ts(stamp_ns)
    circles, texts, points = [], [], []
    green, orange = Color(r=0.1, g=0.9, b=0.2, a=1.0), Color(r=1.0, g=0.6, b=0.1, a=1.0)
    for b in (bolls.bolls if bolls is not None else []):
        col = green if b.observed else orange
        u, v = b.u_px * scale, b.v_px * scale
        circles.append(CircleAnnotation(timestamp=ts, position=Point2(x=u, y=v), diameter=14.0 * max(scale, 0.5), thickness=2.0,
                                        outline_color=col, fill_color=Color(r=0, g=0, b=0, a=0)))
        texts.append(TextAnnotation(timestamp=ts, position=Point2(x=u + 8, y=v - 8), text=str(b.id),
                                    font_size=12.0, text_color=col, background_color=Color(r=0, g=0, b=0, a=0.5)))
    for r in (rows.rows if rows is not None else []):
        if len(r.polyline_px) >= 2:
            points.append(PointsAnnotation(timestamp=ts, type=PointsAnnotationType.LineStrip,
                                           points=[Point2(x=u * scale, y=v * scale) for u, v in r.polyline_px],
                                           outline_color=Color(r=0.2, g=0.6, b=1.0, a=1.0), thickness=3.0))
    return ImageAnnotations(circles=circles, points=points, texts=texts)


def main(node) -> None:
    import foxglove
    from foxglove.channels import CompressedImageChannel, ImageAnnotationsChannel
    from foxglove.messages import CompressedImage

    from rowpilot.messages.foxglove import LOCATION_FIX_SCHEMA, location_fix

    p = node.params(Params)
    wired = list(node.spec.inputs)
    tls = (p.tls_cert, p.tls_key) if p.tls_cert and p.tls_key else None
    scheme = "wss" if tls else "ws"
    gate = None
    if p.insecure:
        server = foxglove.start_server(name=p.name, host=p.host, port=p.port,
                                       **({"tls_cert": _read(p.tls_cert, "tls_cert"), "tls_key": _read(p.tls_key, "tls_key")}
                                          if tls else {}))
        port = server.port
        node.log.warning("live: insecure: the Foxglove WebSocket on %s://%s:%d has NO login; anyone who reaches "
                         "it sees the rover", scheme, p.host, port)
    else:
        from rowpilot.drivers.live.gate import Gate

        from foxglove.websocket import Capability

        token = _read(p.token_file, "token_file").decode().strip()
        publish = {"capabilities": [Capability.ClientPublish], "supported_encodings": ["json"],
                   "server_listener": OperatorPublish(node)} if p.operator_publish else {}
        server = foxglove.start_server(name=p.name, host="127.0.0.1", port=0, **publish)  # the gate's upstream only
        gate = Gate(p.host, p.port, server.port, token, *(tls or (None, None)), log=node.log)
        port = gate.port
    node.log.info("live: Foxglove WebSocket on %s://%s:%d%s, inputs %s", scheme, p.host, port,
                  "" if gate is None else f" (login: ?token= from {p.token_file})", ", ".join(wired) or "none")
    channels: dict[str, object] = {}
    if "rgb" in wired:
        channels["rgb"] = CompressedImageChannel("/camera/image")
        if any(n in wired for n in OPTIONAL_ANNOTATIONS):
            channels["annotations"] = ImageAnnotationsChannel("/camera/annotations")
    if "fix" in wired:
        name, encoding, data = LOCATION_FIX_SCHEMA  # the recorder's conversion (rowpilot.messages.foxglove)
        channels["fix"] = foxglove.Channel("/gnss/fix", message_encoding="protobuf",
                                           schema=foxglove.Schema(name=name, encoding=encoding, data=data))
    topics = {"state": "/state", "cmd": "/steer/cmd", "status": "/steer/status"}
    for name in wired:
        if name in ("rgb", "fix", "info", *OPTIONAL_ANNOTATIONS):
            continue
        key = node._relative(node.spec.inputs[name].key)
        type_name = node.spec.inputs[name].type or messages.KEY_TYPES.get(key)
        cls = messages.REGISTRY.get(type_name) if type_name else None
        schema = messages.json_schema(cls) if cls is not None else {"type": "object"}
        channels[name] = foxglove.Channel(topics.get(name, "/" + key), schema=schema, message_encoding="json")
    latest: dict[str, object] = {}
    frames = 0
    try:
        stream = node.inputs(*wired, timeout_s=0.5)
        if len(wired) == 1:  # one input yields bare messages (None at a timeout): pair them with its name
            stream = ((wired[0] if m is not None else None, m) for m in stream)
        for name, msg in stream:
            if gate is not None and gate.refused != node.counters.get("refused_clients", 0):
                node.count("refused_clients", gate.refused - node.counters.get("refused_clients", 0))
            if name is None:
                continue
            if name in OPTIONAL_ANNOTATIONS or name == "info":
                latest[name] = msg
                continue
            if name == "rgb":
                frames += 1
                if (frames - 1) % max(1, p.image_every):
                    continue
                data, scale = jpeg(msg, p.max_width_px, p.jpeg_quality)
                channels["rgb"].log(CompressedImage(timestamp=_ts(msg.stamp_ns), frame_id="camera", data=data,
                                                    format="jpeg"), log_time=msg.stamp_ns)
                if "annotations" in channels:
                    ann = annotations(msg.stamp_ns, scale, latest.get("bolls"), latest.get("rows"))
                    channels["annotations"].log(ann, log_time=msg.stamp_ns)
                node.count("images")
            elif name == "fix":
                lf = location_fix(msg)
                if lf is not None:
                    channels["fix"].log(lf, log_time=msg.stamp_ns)
                    node.count("fixes")
            else:
                payload = msgspec.json.encode(msg) if isinstance(msg, msgspec.Struct) else json.dumps(msg).encode()
                channels[name].log(payload, log_time=getattr(msg, "stamp_ns", None))
                node.count("messages")
    finally:
        if gate is not None:
            gate.close()
        server.stop()
