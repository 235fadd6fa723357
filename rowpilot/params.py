"""Node parameters: a frozen dataclass per node, filled from graph.yaml and `--set`.

`check_params` is what the graph validator runs before anything starts; `build_params` is what a
node calls at start-up. Both use the dataclass's type hints, so a parameter's type and default live
in exactly one place (the dataclass).
"""
from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Literal, get_args, get_origin, get_type_hints


class ParamTypeError(ValueError):
    """`value` does not fit the parameter's type; the message says expected and found."""


def _type_name(tp: Any) -> str:
    if get_origin(tp) is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def coerce(tp: Any, value: Any) -> Any:
    """Check `value` against type hint `tp`; returns the value converted where lossless (int -> float,
    list -> tuple). Raises ParamTypeError."""
    origin, args = get_origin(tp), get_args(tp)
    if tp is Any:
        return value
    if origin is Literal:
        if value in args:
            return value
        raise ParamTypeError(f"expected one of {', '.join(repr(a) for a in args)}, found {value!r}")
    if origin in (typing.Union, types.UnionType):
        for a in args:
            try:
                return coerce(a, value)
            except ParamTypeError:
                continue
        raise ParamTypeError(f"expected {' | '.join(_type_name(a) for a in args)}, found {value!r}")
    if tp is type(None):
        if value is None:
            return None
        raise ParamTypeError(f"expected null, found {value!r}")
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ParamTypeError(f"expected true or false, found {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ParamTypeError(f"expected an integer, found {value!r}")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise ParamTypeError(f"expected a number, found {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ParamTypeError(f"expected a string, found {value!r}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ParamTypeError(f"expected a list, found {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ParamTypeError(f"expected a list of {len(args)}, found {len(value)} items: {value!r}")
            items = [coerce(a, v) for a, v in zip(args, value)]
        else:
            item_type = args[0] if args else Any
            items = [coerce(item_type, v) for v in value]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ParamTypeError(f"expected a mapping, found {value!r}")
        return dict(value)
    if tp in (tuple, list) and isinstance(value, (list, tuple)):  # a bare `tuple` hint: any items
        return tp(tuple(v) if isinstance(v, list) and tp is tuple else v for v in value)
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise ParamTypeError(f"expected {_type_name(tp)}, found {value!r}")


def param(default: Any, *, gt: float | None = None, ge: float | None = None, lt: float | None = None,
          le: float | None = None, output_path: bool = False) -> Any:
    """A parameter with its range, the one way Params declare one (check_params enforces it):

        watchdog_s: float = param(0.2, gt=0)  # no fresh command this long -> stop
        output: str = param("recording.mcap", output_path=True)  # a file this process writes

    A number outside gt/ge/lt/le (or nan) is refused, and so is an output_path whose folder cannot
    be written (`rowpilot check` says so before anything starts)."""
    bounds = {k: v for k, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le)) if v is not None}
    return dataclasses.field(default=default, metadata={"range": bounds, "output_path": output_path})


_BOUNDS = {"gt": (lambda v, b: v > b, ">"), "ge": (lambda v, b: v >= b, ">="),
           "lt": (lambda v, b: v < b, "<"), "le": (lambda v, b: v <= b, "<=")}


def range_problem(f: dataclasses.Field, value: Any) -> str | None:
    """Why `value` is outside the range `param()` gave field `f` (None: inside, or no range)."""
    bounds = f.metadata.get("range") or {}
    if not bounds or value is None or isinstance(value, (bool, str)):
        return None
    values = value if isinstance(value, (list, tuple)) else (value,)  # a range applies to each item
    for v in values:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if not all(ok(v, b) for ok, b in ((_BOUNDS[k][0], b) for k, b in bounds.items())):
            want = " and ".join(f"{_BOUNDS[k][1]} {b:g}" for k, b in bounds.items())
            return f"expected {want}, found {value!r}"
    return None


def output_path_problem(path: str) -> str | None:
    """Why a file cannot be written at `path` (its missing folders would be made), or None."""
    import os
    import tempfile
    from pathlib import Path

    if not path:
        return None
    p = Path(path).expanduser()
    if p.is_dir():
        return f"expected a file to write, found the folder {path!r}"
    folder = p.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        return f"cannot write {path!r}: {folder} is not a folder"
    try:  # os.access says yes to root anywhere, /proc included: try it
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".rowpilot-check-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        return f"cannot write {path!r}: {folder}: {e.strerror}"
    return None


def param_types(cls: type) -> dict[str, Any]:
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}


def check_params(cls: type, values: dict[str, Any]) -> dict[str, str]:
    """Problems with `values` for dataclass `cls`, by parameter name (empty when all is well)."""
    types_ = param_types(cls)
    problems = {}
    for name, value in values.items():
        if name not in types_:
            problems[name] = f"unknown parameter; {cls.__name__} has: {', '.join(types_)}"
            continue
        try:
            coerce(types_[name], value)
        except ParamTypeError as e:
            problems[name] = str(e)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name, value in values.items():
        if name in problems or name not in fields:
            continue
        problem = range_problem(fields[name], value)
        if problem is None and fields[name].metadata.get("output_path") and isinstance(value, str):
            problem = output_path_problem(value)
        if problem is not None:
            problems[name] = problem
    for name, f in fields.items():  # a default output path is written too
        if name not in values and f.metadata.get("output_path") and isinstance(f.default, str):
            problem = output_path_problem(f.default)
            if problem is not None:
                problems[name] = problem
    if not problems:
        # the dataclass's own checks (ranges, one-of): a value of the right type can still be wrong
        try:
            instance = cls(**{k: coerce(types_[k], v) for k, v in values.items()})
            if callable(getattr(instance, "validate", None)):  # the convention of some nodes' Params
                instance.validate()
        except Exception as e:  # noqa: BLE001 -- whatever the dataclass raises is the user's to see
            text = getattr(e, "problem", None) or str(e)
            named = getattr(e, "field", None)
            if named not in values:
                named = next((k for k in values if k in str(e)), "")
            problems[named] = text
    return problems


def build_params(cls: type, values: dict[str, Any]):
    types_ = param_types(cls)
    problems = check_params(cls, values)
    if problems:
        raise ParamTypeError("; ".join(f"{k}: {v}" for k, v in problems.items()))
    return cls(**{k: coerce(types_[k], v) for k, v in values.items()})


def parse_set_value(text: str) -> Any:
    """`--set node.param=VALUE`: VALUE is read as YAML (so 3, 0.5, true, [1, 2], 'text')."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def _field_comments(cls: type, continued: bool) -> dict[str, str]:
    """The comment on each field's line of `cls`'s source (the last such line, for a name declared
    twice); with `continued`, plus the comment-only lines right under it that continue it: their
    `#` right of the field's indentation, or followed by two spaces or more (text indented under
    the comment above)."""
    import inspect
    import re

    notes: dict[str, str] = {}
    current = None
    for line in inspect.getsource(cls).splitlines():
        m = re.match(r"^(\s+)(\w+)\s*:[^#\n]*#\s*(.*)$", line)
        if m:
            current, indent = m.group(2), len(m.group(1))
            notes[current] = m.group(3)
            continue
        c = re.match(r"^(\s*)#(\s*)(.*)$", line)
        if continued and current and c and (len(c.group(1)) > indent or len(c.group(2)) >= 2):
            notes[current] += " " + c.group(3).strip()
        else:
            current = None
    return notes


def param_table(cls: type, *, columns: tuple[str, str, str] = ("parameter", "default", "meaning"),
                continued: bool = False, spaces: str = "as-is", bar: str | None = None, missing: str = "") -> str:
    """THE Markdown table of a params dataclass (name, default, the comment beside the field in the
    source) that READMEs carry; a test checks each README holds it, so the two cannot disagree.

    continued: a comment goes on in the comment-only lines under the field (_field_comments).
    spaces: "as-is", "trim" (the comment's ends trimmed) or "one" (trimmed, and each run of spaces
    inside becomes one: the columns that align a source's comments do not reach the table).
    bar: what a `|` in a comment becomes (None: left as it is). missing: the text of a field
    without a comment. A default_factory's value is shown for a field that has one.
    """
    import re

    comments = _field_comments(cls, continued)
    rows = ["| " + " | ".join(columns) + " |", "|---|---|---|"]
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else "")
        note = comments.get(f.name)
        note = missing if note is None else note
        if spaces != "as-is":
            note = (re.sub(r"\s{2,}", " ", note) if spaces == "one" else note).strip()
        if bar is not None:
            note = note.replace("|", bar)
        rows.append(f"| `{f.name}` | `{default!r}` | {note} |")
    return "\n".join(rows)
