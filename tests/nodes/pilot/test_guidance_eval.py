"""The closed loop of `rowpilot eval guidance`, shortened: sim vehicle and receiver, the real NMEA
parser and steer protocol, fuser and pilot."""
from __future__ import annotations

import re

from rowpilot.nodes.pilot import evaluate


def test_eval_prints_the_summary_and_meets_the_targets_on_a_short_field(capsys):
    assert evaluate.main(["--seed", "1", "--length-m", "60"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    m = re.fullmatch(r"summary: xte_rms_cm_rtk=([\d.]+) xte_rms_cm_outage=([\d.]+) xte_max_cm_outage=([\d.]+) "
                     r"xte_rms_cm_outage_novision=([\d.]+)", last)
    assert m, last
    rtk, outage, outage_max, _ = map(float, m.groups())
    assert rtk <= 2.5  # issue 8: the commercial autosteer figure
    assert outage <= 5.0  # issue 8, through the outage
    assert outage_max < 20.0  # far inside half a row (38-51 cm)


def test_stanley_also_holds_the_row_with_rtk():
    r = evaluate.run(evaluate.Scenario(seed=2, length_m=40.0, outage_s=0.0),
                     pilot_params=evaluate.PilotParams(method="stanley"))
    assert r.xte_rms_cm < 5.0 and r.xte_max_cm < r.row_half_width_cm
