"""The README's parameter table is the dataclass's (rowpilot.params.param_table), so they cannot drift."""
from pathlib import Path

from rowpilot.drivers.steer.node import Params
from rowpilot.drivers.steer.watchdog import WatchdogParams
from rowpilot.params import param_table

README = Path(__file__).resolve().parents[3] / "drivers" / "steer" / "README.md"


def test_readme_parameter_table_matches_the_dataclass():
    assert param_table(Params) in README.read_text()


def test_defaults_are_the_issues():
    # issue 8, "steer driver": 38400 8N1, 10 Hz, watchdog 200 ms
    p = Params()
    assert (p.baud, p.rate_hz, p.watchdog_s) == (38400, 10.0, 0.2)
    assert (WatchdogParams().rate_hz, WatchdogParams().watchdog_s) == (10.0, 0.2)
