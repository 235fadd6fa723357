"""The spec of one node process: what the launcher hands it, what a graph resolves each node to.

The launcher starts a node with its spec as JSON in the environment variable ROWPILOT_NODE (name,
namespace, module, params, inputs, outputs, bus, clock), so that a node written in another language
(`cmd:` in graph.yaml) can read the same spec. rowpilot.graph builds these; rowpilot.node runs them.
"""
from __future__ import annotations

import importlib
import json
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Callable

from rowpilot import messages
from rowpilot.bus import BusConfig
from rowpilot.keys import relative_key

SPEC_ENV = "ROWPILOT_NODE"
FRAME = "Frame"  # the type of a frame stream (rowpilot.frames): in `type:`, KEY_TYPES and InputSpec.type


def standard_type(namespace: str, key: str) -> str | None:
    """The type a standard key carries (rowpilot.messages.KEY_TYPES), for a key whose producer is not
    in view: a graph types each input by the output that produces it (rowpilot.graph), and falls
    back to this only for a key no node of the graph publishes (a program outside it)."""
    return messages.KEY_TYPES.get(relative_key(namespace, key))


@dataclass
class InputSpec:
    key: str  # full key, namespace applied
    queue: str = "fifo"  # "latest" | "fifo"
    depth: int = 100  # fifo length before the oldest is dropped (and counted)
    type: str | None = None  # message type name (the graph's: declared, or its producer's); None: the key's standard type


@dataclass
class NodeSpec:
    name: str
    namespace: str
    module: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    inputs: dict[str, InputSpec] = field(default_factory=dict)
    outputs: dict[str, str] = field(default_factory=dict)  # output name -> full key
    bus: BusConfig = field(default_factory=BusConfig)
    clock: str = "wall"  # "wall" | "driven" (follow the `clock` key)
    hang_timeout_s: float = 1.5
    parent_pid: int | None = None

    def to_json(self) -> str:
        d = {
            "name": self.name, "namespace": self.namespace, "module": self.module, "params": self.params,
            "inputs": {k: vars(v) for k, v in self.inputs.items()}, "outputs": self.outputs,
            "bus": self.bus.to_json(), "clock": self.clock, "hang_timeout_s": self.hang_timeout_s,
            "parent_pid": self.parent_pid,
        }
        return json.dumps(d)

    @classmethod
    def from_json(cls, text: str) -> "NodeSpec":
        d = json.loads(text)
        d["inputs"] = {k: InputSpec(**v) for k, v in d.get("inputs", {}).items()}
        d["bus"] = BusConfig.from_json(d.get("bus", {}))
        return cls(**d)


def resolve_module(run: str) -> tuple[ModuleType, Callable, type | None]:
    """`rowpilot.nodes.rows` -> (module, main, Params). Looks in `<run>.node` when `<run>` itself
    has no main (a package whose __init__ stays light for the algorithm modules)."""
    module = importlib.import_module(run)
    if not hasattr(module, "main"):
        try:
            module = importlib.import_module(run + ".node")
        except ModuleNotFoundError as e:
            if e.name != run + ".node":
                raise
            raise AttributeError(f"module {run} has no main(node) (nor does {run}.node)") from None
        if not hasattr(module, "main"):
            raise AttributeError(f"module {module.__name__} has no main(node)")
    return module, module.main, getattr(module, "Params", None)
