"""One family of errors for the whole project.

Every message says what was wrong, where, what was expected and what was found.
"""
from __future__ import annotations


class RowpilotError(Exception):
    """Base of every error rowpilot raises on purpose."""


class ConfigError(RowpilotError):
    """A graph.yaml (or --set) problem, located by file, line and field.

    str() reads `graph.yaml:12: nodes[2].params.beta: expected float, found 'abc'`.
    """

    def __init__(self, file: str, line: int | None, field: str, problem: str):
        self.file, self.line, self.field, self.problem = file, line, field, problem
        where = f"{file}:{line}" if line is not None else file
        super().__init__(f"{where}: {field}: {problem}" if field else f"{where}: {problem}")


class DecodeError(RowpilotError):
    """A message on the bus that does not decode as its declared type."""

    def __init__(self, key: str, seq: int | None, problem: str):
        self.key, self.seq, self.problem = key, seq, problem
        at = f" (seq {seq})" if seq is not None else ""
        super().__init__(f"{key}{at}: {problem}")


class ShapeError(RowpilotError, ValueError):
    """A caller passed an array of the wrong shape or dtype."""


class RecordingError(RowpilotError):
    """An MCAP file that cannot be read, with the file and byte offset."""


class DeviceError(RowpilotError):
    """Hardware that is missing or misbehaves (camera, serial port), with what to do about it."""


class MissingExtraError(RowpilotError):
    """A feature needs an optional package that is not installed; says which extra brings it."""

    def __init__(self, feature: str, package: str, extra: str):
        self.feature, self.package, self.extra = feature, package, extra
        super().__init__(f"{feature} needs the {package!r} package, not installed: pip install 'rowpilot[{extra}]' "
                         f"(from a checkout: pip install -e '.[{extra}]')")
