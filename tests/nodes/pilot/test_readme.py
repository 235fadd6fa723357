"""The README's parameter table is the dataclass's, and the defaults match their sources."""
import math
from pathlib import Path

import pytest

from rowpilot.params import param_table
from rowpilot.nodes.pilot.params import PilotParams

README = Path(__file__).resolve().parents[3] / "nodes" / "pilot" / "README.md"


def test_readme_parameter_table_matches_the_dataclass():
    assert param_table(PilotParams) in README.read_text(), \
        f"regenerate the table between <!-- params --> markers in {README}:\n{param_table(PilotParams)}"


def test_pilot_defaults_match_their_sources():
    p = PilotParams()
    assert p.speed_mps == pytest.approx(3.0 / 3.6)  # issue 8: 3 km/h
    assert p.rate_hz == 10.0  # issue 8: the AgOpenGPS module at 10 Hz
    # seed 000 §2.1's rover, as rowpilot.sim.vehicle reads it (the paper gives no axle positions)
    from rowpilot.sim.vehicle import VehicleParams

    v = VehicleParams()
    assert (p.vehicle, p.front_m, p.rear_m) == ("articulated", v.lf_m, v.lr_m)
    assert p.max_steer_rad == pytest.approx(v.max_angle_rad, abs=1e-4) == pytest.approx(math.radians(35), abs=1e-4)
