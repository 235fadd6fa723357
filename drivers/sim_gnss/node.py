"""sim_gnss node: the simulated RTK receiver, writing NMEA into a pty the real gnss driver reads.

At `rate_hz` on the graph's clock it takes the newest `pose` (from sim_steer), puts the antenna at
its lever arm, and writes one epoch of GN-talker RMC, VTG, GGA, GST, HDT (rowpilot.sim.gnss) into
the pty linked at `link`, with the scripted degradations and receiver faults of its params.
"""
from __future__ import annotations

from dataclasses import dataclass, field as dc_field

from rowpilot.params import param
from rowpilot.sim.gnss import GnssParams, GnssState, epoch
from rowpilot.sim.render import Pose
from rowpilot.sim.vehicle import VehicleParams, VehicleState, antenna_position, antenna_velocity
from rowpilot.sim.world import field_from, open_linked_pty, parse_script


@dataclass(frozen=True)
class Params:
    kind: str = "cotton"          # the field (its GNSS datum)
    seed: int = 0
    difficulty: str = "default"   # "hard" doubles the position noise
    crop: str = ""
    field: dict = dc_field(default_factory=dict)   # FieldParams overrides, e.g. {row_length_m: 15, n_rows: 4}
    rate_hz: float = param(10.0, gt=0)  # 1-10 Hz
    quality: str = "fixed"        # nominal: fixed | float | dgps | single | none
    script: str = ""              # degradations, e.g. "60-90:single, 200-230:float" (s since start)
    reconverge_s: float = param(15.0, ge=0)
    garble_probability: float = param(0.0, ge=0, le=1)
    truncate_probability: float = param(0.0, ge=0, le=1)
    drop_probability: float = param(0.0, ge=0, le=1)
    cog_min_speed_mps: float = param(0.15, ge=0)  # course empty below this speed (u-blox); 0: always printed
    antenna_x_m: float = 0.0      # lever arm in the vehicle frame
    antenna_y_m: float = 0.0
    antenna_z_m: float = 1.6
    link: str = param("/tmp/rowpilot-sim/gnss", output_path=True)  # the gnss driver opens this path (symlink to our pty; its folder made)
    noise_seed: int = 1
    cache: bool = True            # the field kept between runs (rowpilot.sim.cache, ~/.cache/rowpilot/sim)


def main(node) -> None:
    p = node.params(Params)
    with node.preparing("making the field") as progress:
        field = field_from(p.kind, p.seed, p.difficulty, p.crop, p.field, disk_cache=p.cache, progress=progress)
    fp = field.params
    gp = GnssParams(rate_hz=p.rate_hz, quality=p.quality, script=parse_script(p.script),
                    reconverge_s=p.reconverge_s, garble_probability=p.garble_probability,
                    truncate_probability=p.truncate_probability, drop_probability=p.drop_probability,
                    cog_min_speed_mps=p.cog_min_speed_mps, noise_scale=2.0 if p.difficulty == "hard" else 1.0)
    vp = VehicleParams(antenna_xyz_m=(p.antenna_x_m, p.antenna_y_m, p.antenna_z_m))
    datum = (fp.lat0_deg, fp.lon0_deg, fp.alt0_m)
    port = open_linked_pty(p.link)
    node.log.info("sim_gnss: NMEA at %.0f Hz on %s -> %s", p.rate_hz, p.link, port.path)
    state = GnssState(seed=p.noise_seed)
    try:
        node.wait_for("pose")
        for now_ns in node.every(1.0 / p.rate_hz):
            m = node.latest("pose")
            vs = VehicleState(x_m=m.x_m, y_m=m.y_m, yaw_rad=m.yaw_rad, speed_mps=m.speed_mps,
                              yaw_rate_rad_s=m.yaw_rate_rad_s)
            state, data, rep = epoch(state, now_ns, antenna_position(vs, vp), antenna_velocity(vs, vp),
                                     m.yaw_rad, datum, gp)
            n = port.write(data)
            if n < len(data):
                node.count("bytes_not_read", len(data) - n)   # nobody reading: the pty buffer filled
            node.count("epochs")
            node.count(f"quality_{rep.quality}")
    finally:
        port.close()
