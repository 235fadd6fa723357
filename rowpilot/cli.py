"""The `rowpilot` command: one table from command words to the function that runs them.

Each target is "module:function", imported only when its command runs, taking argv (the words after
the command) and returning an exit code. To add a command, add a line here.
"""
from __future__ import annotations

import importlib
import os
import sys

from rowpilot.errors import RowpilotError

COMMANDS: dict[tuple[str, ...], tuple[str, str]] = {
    # runtime
    ("launch",): ("rowpilot.launch:main", "launch a graph: every node as its own process, supervised"),
    ("check",): ("rowpilot.graph:check_main", "validate a graph.yaml without launching it"),
    ("nodes",): ("rowpilot.tools:nodes_main", "the running graph's nodes with their health"),
    ("topics",): ("rowpilot.tools:topics_main", "keys on the bus with rate and type"),
    ("echo",): ("rowpilot.tools:echo_main", "print the messages on a key"),
    ("hz",): ("rowpilot.tools:hz_main", "measure the rate of a key"),
    ("run",): ("rowpilot.process:run_main", "run one node module by hand, outside a graph"),
    ("secrets",): ("rowpilot.tools:secrets_main", "make the credentials (and certificates) of a secure graph"),
    # the operator (a person supervising the rover)
    ("stop",): ("rowpilot.operator:stop_main", "stop the rover (steering off, speed 0), held until resume"),
    ("pause",): ("rowpilot.operator:pause_main", "pause the rover: slow to a halt, keep the plan, until resume"),
    ("resume",): ("rowpilot.operator:resume_main", "undo the stops and pauses in force that this command sees"),
    # swarm
    ("router",): ("rowpilot.swarm.router:main", "a Zenoh router linking rovers and a base station"),
    ("base",): ("rowpilot.swarm.base:main", "the base station: rovers by liveliness, their state and tracks"),
    # recording
    ("record",): ("rowpilot.recorder.cli:record_main", "record keys to an MCAP file"),
    ("replay",): ("rowpilot.recorder.cli:replay_main", "publish an MCAP recording back onto its keys"),
    ("info",): ("rowpilot.recorder.cli:info_main", "summarise an MCAP recording"),
    ("recover",): ("rowpilot.recorder.cli:recover_main", "rewrite a truncated MCAP recording as a valid file"),
    ("diff",): ("rowpilot.recorder.diff:main", "where and by how much two recordings differ (a swapped node's effect)"),
    ("import",): ("rowpilot.recorder.cli:import_main", "a ROS 1/2 bag (.bag, .db3, .mcap) as a session, without ROS"),
    ("export",): ("rowpilot.recorder.cli:export_main", "a session as a ROS 2 bag (--ros2)"),
    # drivers
    ("gnss", "parse"): ("rowpilot.drivers.gnss.cli:parse_main", "decode an NMEA log, one JSON fix per epoch"),
    ("devices",): ("rowpilot.drivers.oakd.cli:devices_main", "list attached OAK-D cameras"),
    # evaluations
    ("eval", "crbd"): ("rowpilot.evals.crbd:main", "score a row detector on CRBD images (CRDA)"),
    ("eval", "rows"): ("rowpilot.evals.rows:main", "score the rows node on simulated fields"),
    ("eval", "bolls"): ("rowpilot.evals.bolls:main", "score the boll tracker on simulated cotton"),
    ("eval", "edge"): ("rowpilot.evals.edge:main", "score the crop-edge node on simulated harvests"),
    ("eval", "headland"): ("rowpilot.evals.headland:main", "score headland detection and the turn"),
    ("eval", "approach"): ("rowpilot.evals.approach:main", "the headland node driving up to the row end on every lane: missed ends, plan error, false ends"),
    ("eval", "guidance"): ("rowpilot.evals.guidance:main", "closed-loop guidance in the simulator"),
    ("eval", "swarm"): ("rowpilot.evals.swarm:main", "rovers through a router, one killed for 10 s"),
    ("eval", "track"): ("rowpilot.evals.track:main", "a real RTK track (.pos) through the fuser: fix gaps vs constant velocity"),
    ("eval", "mission"): ("rowpilot.evals.mission:main", "launch the graph on a simulated field, drive it end to end, score it"),
    ("eval", "chaos"): ("rowpilot.evals.chaos:main", "the default graph under every fault of issue 20 and node kills, each measured"),
    ("eval", "session"): ("rowpilot.evals.session:main", "score a recorded simulator run: passes, XTE, turns, wheels on crop"),
}


def usage() -> str:
    width = max(len(" ".join(words)) for words in COMMANDS)
    lines = ["usage: rowpilot COMMAND [ARGS...]", "", "commands:"]
    for words, (_, text) in COMMANDS.items():
        lines.append(f"  {' '.join(words):<{width}}  {text}")
    lines.append("")
    lines.append("`rowpilot COMMAND --help` tells more.")
    return "\n".join(lines)


def resolve(argv: list[str]) -> tuple[tuple[str, ...], list[str]] | None:
    """The longest command in COMMANDS that starts argv, and the words after it."""
    for n in (2, 1):
        words = tuple(argv[:n])
        if len(words) == n and words in COMMANDS:
            return words, argv[n:]
    return None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    found = resolve(argv)
    if found is None:
        group = [w for w in COMMANDS if w[0] == argv[0]]
        if group:
            subs = ", ".join(w[1] for w in group)
            print(f"rowpilot {argv[0]}: expected one of: {subs}", file=sys.stderr)
        else:
            print(f"rowpilot: unknown command {argv[0]!r}\n\n{usage()}", file=sys.stderr)
        return 2
    words, rest = found
    target, _ = COMMANDS[words]
    module_name, _, func_name = target.partition(":")
    func = getattr(importlib.import_module(module_name), func_name)
    try:
        return int(func(rest) or 0)
    except KeyboardInterrupt:
        return 130
    except RowpilotError as e:  # a problem we explain (bad config, missing file): the message, no traceback
        print(f"rowpilot {' '.join(words)}: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # `rowpilot info f.mcap | head`: the reader left; say nothing more (Python would print a
        # traceback, and another one when it flushes stdout at exit)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
