"""Wire messages: the contract between processes.

Small messages are msgspec Structs, JSON on the wire, each with a JSON Schema (so MCAP files open in
Foxglove with their schema, and a program in another language can speak the same keys). Every
message carries `stamp_ns` (when its source observed it, ns since the Unix epoch) and `seq` (per key;
the publishing runtime fills it in).

Each domain has its own module (camera, gnss, rows, ...); `REGISTRY` maps a type name to its class,
`KEY_TYPES` a standard key to the type it carries; both are filled where each type is declared
(`@register(keys=(...))`). Its Foxglove picture, if it has one, is in `rowpilot.messages.foxglove`.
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
# for inputs that must be frames. A graph input may name another type with `type:`. Each message
# module declares its keys next to its type: `@register(keys=("gnss/fix",))`, or `declare_keys`.
KEY_TYPES: dict[str, str] = {}


def declare_keys(type_name: str, *keys: str) -> None:
    """Say that the standard keys `keys` (relative to the namespace) carry `type_name`."""
    for key in keys:
        if KEY_TYPES.get(key, type_name) != type_name:
            raise TypeError(f"key {key!r} declared twice: {KEY_TYPES[key]} and {type_name}")
        KEY_TYPES[key] = type_name


def register(cls=None, *, keys: tuple[str, ...] = ()):
    """Class decorator: put a message type in REGISTRY under its class name, and its standard keys
    (if any) in KEY_TYPES. `@register` or `@register(keys=("state",))`."""
    def put(cls):
        name = cls.__name__
        if name in REGISTRY and REGISTRY[name] is not cls:
            raise TypeError(f"two message types named {name}: {REGISTRY[name]!r} and {cls!r}")
        REGISTRY[name] = cls
        declare_keys(name, *keys)
        return cls
    return put if cls is None else put(cls)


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


# Import the domain modules so that REGISTRY and KEY_TYPES are complete whoever imports this
# package (in this order: it is KEY_TYPES' order). A new module of messages adds its line here.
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
from rowpilot.messages import common as _common  # noqa: E402,F401
