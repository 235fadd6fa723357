"""steer node: `steer/cmd` to an AgOpenGPS steering module over serial, its reports on `steer/status`."""
from __future__ import annotations

from dataclasses import dataclass

from rowpilot.drivers.gnss.port import ReconnectingPort
from rowpilot.drivers.steer.link import LinkParams, SteerLink
from rowpilot.drivers.steer.watchdog import WatchdogParams
from rowpilot import operator as operator_cmd
from rowpilot.params import param


@dataclass(frozen=True)
class Params:
    port: str = "/dev/ttyUSB0"  # device or pyserial URL of the steering module
    baud: int = param(38400, gt=0)  # the issue; AgOpenGPS's USB steering modules run 38400 8N1
    rate_hz: float = param(WatchdogParams.rate_hz, gt=0)  # PGN 254 rate, the issue
    watchdog_s: float = param(WatchdogParams.watchdog_s, gt=0)  # no fresh command this long -> steer off, speed 0
    send_on_command: bool = WatchdogParams.send_on_command  # a fresh command goes out at once
    status_timeout_s: float = param(LinkParams.status_timeout_s, gt=0)  # no PGN 253 this long: link no-status (ours)
    backoff_min_s: float = param(0.1, gt=0)  # first reopen delay when the port disappears, doubling each try
    backoff_max_s: float = param(2.0, gt=0)  # longest reopen delay (the module's own watchdog stops it meanwhile)


def main(node) -> None:
    params = node.params(Params)
    port = ReconnectingPort(params.port, params.baud, read_timeout_s=0.0, write_timeout_s=0.05,
                            backoff_min_s=params.backoff_min_s, backoff_max_s=params.backoff_max_s,
                            log=node.log, sleep=node.sleep)
    link = SteerLink(port, WatchdogParams(params.rate_hz, params.watchdog_s, params.send_on_command),
                     LinkParams(status_timeout_s=params.status_timeout_s))
    # an operator's stop (operator/cmd, rowpilot.operator) is written at once and held until resumed;
    # a driver (re)started after a stop learns it from the launcher before it opens the port
    operator = operator_cmd.for_node(node)
    counted = {"frames_sent": 0, "write_failures": 0, "status_frames": 0, "bad_frames": 0,
               "watchdog_trips": 0, "port_losses": 0, "bad_commands": 0}

    def publish_status(status) -> None:
        node.publish("status", status)
        # health tells the truth: a live command went stale and the vehicle is held stopped
        node.report_state("operator-stop" if operator.mode == "stop" else
                          "watchdog-tripped" if link.state.tripped and link.state.trips else None)
        now = {"frames_sent": link.frames_sent, "write_failures": link.write_failures,
               "status_frames": link.status_frames, "bad_frames": link.bad_frames,
               "watchdog_trips": link.state.trips, "port_losses": port.losses,
               "bad_commands": link.bad_commands}
        for k, v in now.items():
            if v != counted[k]:
                node.count(k, v - counted[k])
                counted[k] = v

    try:
        # the loop's sleep ends when a command arrives: it goes out then (and the watchdog counts
        # from then), not at the next tick of a driven clock, 10 ms later (issue 20)
        link.run(lambda: node.latest("cmd"), node.clock.now_ns, lambda s: node.sleep(s, wake_on="cmd"),
                 lambda: node.stopping,
                 publish_status, operator_stop=lambda: operator.mode == "stop")
    finally:
        operator.close()
