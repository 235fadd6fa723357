"""Wire messages: the contract between processes.

Small messages are msgspec Structs, JSON on the wire, each with a JSON Schema (so MCAP files open in
Foxglove with their schema, and a program in another language can speak the same keys). Every
message carries `stamp_ns` (when its source observed it, ns since the Unix epoch) and `seq` (per key;
the publishing runtime fills it in).

Each domain has its own module (camera, gnss, rows, ...); `REGISTRY` maps a type name to its class.
The type name travels in the Zenoh sample's encoding (`application/json;<TypeName>`), so any
subscriber (the recorder, `rowpilot echo`) knows the schema of what it receives.
"""
from __future__ import annotations

from typing import Annotated

import msgspec

# Type name -> Struct class. Filled by @register in the domain modules, imported below.
REGISTRY: dict[str, type[msgspec.Struct]] = {}

# Physical ranges. Each message type declares its fields' ranges with these (msgspec checks them as
# it decodes, so a value outside is refused, and counted by the receiving runtime, before any node
# sees it); they are in its JSON Schema too. A float that is not finite never arrives: JSON has no
# inf or nan and msgspec refuses a number that overflows (1e999).
FIELD_SIZE_M = 10_000.0  # no offset a rover measures, nor a field, is wider
Offset = Annotated[float, msgspec.Meta(ge=-FIELD_SIZE_M, le=FIELD_SIZE_M)]  # metres within a field
Latitude = Annotated[float, msgspec.Meta(ge=-90.0, le=90.0)]  # WGS 84 degrees
Longitude = Annotated[float, msgspec.Meta(ge=-180.0, le=180.0)]
Positive = Annotated[float, msgspec.Meta(gt=0.0)]  # a width, a focal length, a spacing
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]  # a sigma, a speed over ground, an age
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]  # a confidence
PositiveInt = Annotated[int, msgspec.Meta(gt=0)]  # an image's width and height
Count = Annotated[int, msgspec.Meta(ge=0)]


class Message(msgspec.Struct, kw_only=True, frozen=True, omit_defaults=False):
    """Base of every small message."""

    stamp_ns: int  # when the source observed it, ns since the Unix epoch (from the runtime clock)
    seq: int = 0  # per-key sequence number; the publisher overwrites it


# The type each standard key carries (DESIGN.md's keys, relative to the namespace), for payloads that
# arrive without a type in their encoding (a program in another language sending plain JSON) and
# for inputs that must be frames. A graph input may name another type with `type:`.
KEY_TYPES: dict[str, str] = {
    "camera/rgb": "Frame",
    "camera/depth": "Frame",
    "camera/left": "Frame",
    "camera/right": "Frame",
    "camera/info": "CameraInfo",
    "front/rgb": "Frame",  # a second, forward-looking camera (the headland node's)
    "front/depth": "Frame",
    "front/info": "CameraInfo",
    "gnss/fix": "Fix",
    "rows": "RowsMsg",
    "bolls": "BollsMsg",
    "edge": "EdgeMsg",
    "headland": "HeadlandMsg",
    "state": "State",
    "steer/cmd": "SteerCmd",
    "steer/status": "SteerStatus",
    "operator/cmd": "OperatorCmd",  # stop / pause / resume from a person (rowpilot.operator)
    "operator/state": "OperatorState",  # the launcher's answer to a query: the holds in force
    "sim/truth": "Truth",
    "sim/pose": "SimPose",  # the simulated vehicle's true state (sim_steer): recorded for rowpilot eval session
    "clock": "Clock",
}


def register(cls):
    """Class decorator: put a message type in REGISTRY under its class name."""
    name = cls.__name__
    if name in REGISTRY and REGISTRY[name] is not cls:
        raise TypeError(f"two message types named {name}: {REGISTRY[name]!r} and {cls!r}")
    REGISTRY[name] = cls
    return cls


def json_schema(cls: type[msgspec.Struct]) -> dict:
    """JSON Schema (draft 2020-12) of a message type, self-contained (no external $ref)."""
    (schema,), components = msgspec.json.schema_components([cls], ref_template="#/$defs/{name}")
    out = dict(components.get(cls.__name__, schema))
    defs = {k: v for k, v in components.items() if k != cls.__name__}
    if defs:
        out["$defs"] = defs
    out["title"] = cls.__name__
    return out


_encoder = msgspec.json.Encoder()


def encode(msg: msgspec.Struct) -> bytes:
    return _encoder.encode(msg)


def decode(data: bytes | memoryview, cls: type[msgspec.Struct]):
    """Decode JSON bytes as `cls`; raises msgspec.ValidationError / DecodeError on bad input."""
    return msgspec.json.decode(data, type=cls)


def encoding_for(cls: type) -> str:
    return f"application/json;{cls.__name__}"


def type_from_encoding(encoding: str) -> type[msgspec.Struct] | None:
    """The registered class named in a Zenoh encoding string, or None (plain JSON, bytes, ...)."""
    _, _, name = str(encoding).partition(";")
    return REGISTRY.get(name)


# Import the domain modules so that REGISTRY is complete whoever imports this package.
from rowpilot.messages import common as _common  # noqa: E402,F401
from rowpilot.messages import camera as _camera  # noqa: E402,F401
from rowpilot.messages import gnss as _gnss  # noqa: E402,F401
from rowpilot.messages import rows as _rows  # noqa: E402,F401
from rowpilot.messages import bolls as _bolls  # noqa: E402,F401
from rowpilot.messages import edge as _edge  # noqa: E402,F401
from rowpilot.messages import headland as _headland  # noqa: E402,F401
from rowpilot.messages import state as _state  # noqa: E402,F401
from rowpilot.messages import steer as _steer  # noqa: E402,F401
from rowpilot.messages import operator as _operator  # noqa: E402,F401
from rowpilot.messages import sim as _sim  # noqa: E402,F401
