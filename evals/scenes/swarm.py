"""The swarm scenario in the simulator: n rovers on one cotton field, each on its own pass.

Each rover is a whole graph of its own (its own launcher and node processes, namespace
`rover/<id>`): sim_steer, sim_gnss, the real gnss and steer drivers over ptys, fuser and pilot.
No camera, bolls, edge or monitor: guidance here is RTK-GNSS on an AB line, and the machine has 2
cores for everything (a 640x480 camera per rover would cost more than the rest of a rover together).

Rover k (1..n) starts on guidance line `line_index(k, n)` (lines are the AB line shifted by
row_spacing_m; rovers sit two rows apart, centred on the AB line) and drives along +x from x = 3 m.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

ROW_SPACING_M = 0.914  # the cotton field's rows (seed 000 §2.5), also the fuser's line spacing
START_X_M = 3.0
AB = {"ab_a_lat_deg": 31.4667, "ab_a_lon_deg": -83.5167, "ab_b_lat_deg": 31.4667, "ab_b_lon_deg": -83.5145}


def line_index(k: int, n: int) -> int:
    """Guidance line of rover k of n (1-based): ..., -2, 0, 2, ... two rows apart, centred on the AB line."""
    return 2 * (k - 1) - (n - 1)


def line_y_m(k: int, n: int, field) -> float:
    """Field-frame y of rover k's guidance line (the AB line's y plus line_index spacings, + = left/north)."""
    return ab_line_y_m(field) + line_index(k, n) * ROW_SPACING_M


def ab_line_y_m(field) -> float:
    """Field-frame y of the AB line (it runs east at the latitude of A)."""
    from rowpilot.geodesy import geodetic_to_enu

    p = field.params
    _, y, _ = geodetic_to_enu(AB["ab_a_lat_deg"], AB["ab_a_lon_deg"], 0.0, p.lat0_deg, p.lon0_deg, p.alt0_m)
    return float(y)


def rover_graph(k: int, n: int, folder: str | Path, hub: str, *, seed: int = 0, connect: list[str] | None = None,
                secure: dict | None = None, rate: float = 1.0, gnss_hz: float = 10.0,
                fuser_reads_cmd: bool = False) -> dict[str, Any]:
    """The graph.yaml (as a dict) of rover k of n; ptys under folder/rover-<k>/.

    fuser_reads_cmd: also feed steer/cmd to the fuser's motion model. Off by default, so that only
    the steer driver receives the steering commands (issue 11); on RTK the model hardly needs them."""
    from rowpilot.sim.world import field_from

    folder = Path(folder) / f"rover-{k}"
    folder.mkdir(parents=True, exist_ok=True)
    field = field_from("cotton", seed, "default", "")
    fld = {"kind": "cotton", "seed": seed}
    bus: dict[str, Any] = {"hub": hub, "multicast_scouting": False, "shared_memory": False}
    if connect:
        bus["connect"] = list(connect)
    if secure:
        bus["secure"] = dict(secure)
    steer_link, gnss_link = str(folder / "steer"), str(folder / "gnss")
    return {
        "namespace": f"rover/{k}",
        "clock": "driven",
        "bus": bus,
        "nodes": [
            {"name": "sim_steer", "run": "rowpilot.drivers.sim_steer",
             "params": {**fld, "link": steer_link, "rate": rate, "start_x_m": START_X_M,
                        "start_y_m": line_y_m(k, n, field), "start_yaw_rad": 0.0},
             "outputs": {"clock": "clock", "pose": "sim/pose"}},
            {"name": "sim_gnss", "run": "rowpilot.drivers.sim_gnss",
             "params": {**fld, "link": gnss_link, "rate_hz": gnss_hz}, "inputs": {"pose": "sim/pose"}},
            {"name": "gnss", "run": "rowpilot.drivers.gnss", "params": {"port": gnss_link}, "outputs": {"fix": "gnss/fix"}},
            {"name": "steer", "run": "rowpilot.drivers.steer", "params": {"port": steer_link},
             "inputs": {"cmd": "steer/cmd"}, "outputs": {"status": "steer/status"}},
            {"name": "fuser", "run": "rowpilot.nodes.fuser",
             "params": {"guidance": "ab", **AB, "row_spacing_m": ROW_SPACING_M},
             "inputs": {"fix": "gnss/fix", **({"cmd": "steer/cmd"} if fuser_reads_cmd else {})},
             "outputs": ["state"]},
            {"name": "pilot", "run": "rowpilot.nodes.pilot", "inputs": {"state": "state"},
             "outputs": {"cmd": "steer/cmd"}},
        ],
    }
