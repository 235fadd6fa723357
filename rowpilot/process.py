"""A node's process: its entry point, its signals, and its end when the launcher goes.

The launcher starts each Python node as `python -m rowpilot.process NAME MODULE` with its spec
(rowpilot.spec) in $ROWPILOT_NODE; `rowpilot run MODULE` starts one by hand. The first SIGINT or
SIGTERM asks the node to stop (its loops end at their next turn); a second one raises Stopped out
of a main still busy. No node outlives its launcher: PR_SET_PDEATHSIG, and a thread watching the
parent pid.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time

from rowpilot.bus import BusConfig
from rowpilot.errors import RowpilotError
from rowpilot.keys import full_key
from rowpilot.lockstep import LOCKSTEP_ENV
from rowpilot.node import Node, Stopped
from rowpilot.params import parse_set_value
from rowpilot.spec import FRAME, SPEC_ENV, InputSpec, NodeSpec, resolve_module, standard_type


def _set_parent_death_signal() -> None:
    """Linux: ask the kernel to send SIGTERM when the launcher dies (even by SIGKILL)."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _watch_parent(parent_pid: int, node: Node) -> None:
    """Belt and braces to PDEATHSIG: exit within 2 s of the launcher going away.

    The node gets a second to stop cleanly (a steer driver sends its stop). The kernel's alarm is
    the guarantee: SIGALRM's default action ends the process even when a C call holds the GIL and
    no Python thread can run.
    """
    while True:
        time.sleep(0.25)
        if os.getppid() != parent_pid:
            signal.alarm(2)
            node.log.error("launcher (pid %d) is gone: stopping", parent_pid)
            node.request_stop()
            time.sleep(1.0)
            os._exit(3)


def run_spec(spec: NodeSpec) -> int:
    module, main, _ = resolve_module(spec.module)
    node = Node(spec, lockstep=os.environ.get(LOCKSTEP_ENV) == "1")

    def on_signal(signum, frame):
        if node.stopping:
            # a second signal: main was too busy to notice the first (a long computation)
            raise Stopped("a second stop signal")
        node.request_stop()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if spec.parent_pid:
        if os.getppid() != spec.parent_pid:
            return 3
        threading.Thread(target=_watch_parent, args=(spec.parent_pid, node), daemon=True).start()
    try:
        return node.run(main)
    except Stopped:
        return 0
    except RowpilotError as e:  # a problem the node explained (no device, bad file): its message, no traceback
        node.log.error("%s: %s", type(e).__name__, e)
        return 1
    finally:
        node.close()


def run_main(argv: list[str]) -> int:
    """`rowpilot run MODULE`: one node by hand, outside a graph (connects to a running graph's hub)."""
    import argparse

    ap = argparse.ArgumentParser(prog="rowpilot run", description=run_main.__doc__)
    ap.add_argument("module", help="node module, e.g. rowpilot.nodes.rows")
    ap.add_argument("--name", help="node name (default: the module's last part)")
    ap.add_argument("--namespace", default="rover/1")
    ap.add_argument("--hub", default=BusConfig().hub, help="the graph's hub endpoint")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE")
    ap.add_argument("--input", action="append", default=[], metavar="NAME=KEY")
    ap.add_argument("--output", action="append", default=[], metavar="NAME=KEY")
    ap.add_argument("--clock", choices=["wall", "driven"], default="wall")
    a = ap.parse_args(argv)
    name = a.name or a.module.rsplit(".", 1)[-1]
    params = {}
    for item in a.set:
        k, _, v = item.partition("=")
        params[k] = parse_set_value(v)

    def pairs(items):
        return dict(item.partition("=")[::2] for item in items)

    # no graph, so no producer in view: a key's standard type says whether it carries frames
    keys = {k: full_key(a.namespace, v) for k, v in pairs(a.input).items()}
    inputs = {k: InputSpec(key=key, queue="latest" if standard_type(a.namespace, key) == FRAME else "fifo")
              for k, key in keys.items()}
    outputs = {k: full_key(a.namespace, v) for k, v in pairs(a.output).items()}
    spec = NodeSpec(name=name, namespace=a.namespace, module=a.module, params=params, inputs=inputs,
                    outputs=outputs, bus=BusConfig(hub=a.hub), clock=a.clock)
    try:
        _wait_for_hub(a.hub)
    except KeyboardInterrupt:
        return 130
    return run_spec(spec)


def _wait_for_hub(hub: str) -> None:
    """Block until a TCP hub accepts connections, saying so once on stderr: zenoh.open would wait
    without a word (and without letting Ctrl-C through)."""
    import socket

    proto, _, addr = hub.partition("/")
    host, _, port = addr.rpartition(":")
    if proto != "tcp" or not port.isdigit():
        return
    told = False
    while True:
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=1.0).close()
            return
        except OSError:
            if not told:
                print(f"rowpilot run: waiting for the graph's hub at {hub} (start the graph with "
                      f"`rowpilot launch`, or point --hub at it)", file=sys.stderr, flush=True)
                told = True
            time.sleep(0.5)


def main() -> int:
    # the spec comes from the environment; argv (node name, module) is there only for `ps`
    text = os.environ.get(SPEC_ENV)
    if not text:
        print(f"python -m rowpilot.process is started by `rowpilot launch`; {SPEC_ENV} is not set "
              f"(to run a node by hand: rowpilot run MODULE)", file=sys.stderr)
        return 2
    spec = NodeSpec.from_json(text)
    if spec.parent_pid:
        _set_parent_death_signal()
    return run_spec(spec)


if __name__ == "__main__":
    sys.exit(main())
