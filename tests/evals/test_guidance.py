"""The closed loop of `rowpilot eval guidance`, shortened: sim vehicle and receiver, the real NMEA
parser and steer protocol, fuser and pilot."""
from __future__ import annotations

import re

from rowpilot.evals import guidance


def test_eval_prints_the_summary_and_meets_the_targets_on_a_short_field(capsys):
    assert guidance.main(["--seed", "1", "--length-m", "60"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    m = re.fullmatch(r"summary: xte_rms_cm_rtk=([\d.]+) xte_rms_cm_outage=([\d.]+) xte_max_cm_outage=([\d.]+) "
                     r"xte_rms_cm_outage_novision=([\d.]+)", last)
    assert m, last
    rtk, outage, outage_max, _ = map(float, m.groups())
    assert rtk <= 2.5  # issue 8: the commercial autosteer figure
    assert outage <= 5.0  # issue 8, through the outage
    assert outage_max < 20.0  # far inside half a row (38-51 cm)


def test_stanley_also_holds_the_row_with_rtk():
    r = guidance.run(guidance.Scenario(seed=2, length_m=40.0, outage_s=0.0),
                     pilot_params=guidance.PilotParams(method="stanley"))
    assert r.xte_rms_cm < 5.0 and r.xte_max_cm < r.row_half_width_cm


def test_hard_field_holds_the_row_with_rtk():
    """--difficulty hard: 2.5x the row curvature, twice the receiver noise, receiver faults; pure
    pursuit on the map's curvature keeps the commercial figure."""
    r = guidance.run(guidance.Scenario(seed=2, length_m=40.0, outage_s=0.0, difficulty="hard"))
    assert r.xte_rms_cm <= 2.5 and r.xte_max_cm < r.row_half_width_cm


def test_rows_detector_on_rendered_frames_feeds_the_fuser():
    """--vision detector: the rows node's detect() on frames rendered at the true pose, its RowsMsg
    through the fuser node's line_obs; errors against the truth line are measured."""
    sc = guidance.Scenario(seed=0, length_m=12.0, outage_s=2.0, vision_source="detector", vision_hz=2.0,
                           detector_lead_s=1.0)
    r = guidance.run(sc)
    assert r.detector["frames"] >= 5
    assert sum(v for k, v in r.detector.items() if k in ("good", "moderate", "none")) == r.detector["frames"]
    assert "angle_rms_deg" in r.detector or r.detector.get("none", 0) == r.detector["frames"]
    assert r.xte_max_cm < r.row_half_width_cm


def test_rows_off_the_ab_line_are_followed_with_follow_rows_not_with_line():
    """--rows-off-line, shortened: a straight AB line 10 cm left of rows that also curve 15 cm /
    60 m; follow "line" keeps to the AB line, follow "rows" to the rows (true distance to the row
    centre, RTK fixed, modelled vision)."""
    from dataclasses import replace

    from rowpilot.nodes.fuser.params import FuserParams

    sc = guidance.Scenario(seed=0, length_m=40.0, outage_s=0.0, guidance="ab", ab_offset_m=0.10)
    line = guidance.run(sc, fuser_params=replace(FuserParams(), follow="line"))
    rows = guidance.run(sc, fuser_params=replace(FuserParams(), follow="rows"))
    assert line.xte_rms_cm > 6.0  # the AB line's 10 cm and more
    assert rows.xte_rms_cm < 3.5 and rows.xte_rms_cm < 0.5 * line.xte_rms_cm
    assert rows.xte_step_max_cm < 2.0  # no jump in the published xte when vision locks on


def test_follow_rows_publishes_no_step_when_rtk_returns():
    """follow "rows", rows 10 cm off (and curving 15 cm about) a straight AB line, 30 s RTK outage
    on 60 m: when RTK fixes again the position moves by its outage error (7 cm here) and so does
    the filter's row offset (vision tied the two). Rate-limiting that offset (follow_carry "none",
    the second session's) made the published xte step 5.3 cm in one 10 Hz pilot step; with the
    common shift carried at once ("common") the largest step is 1.2 cm."""
    from dataclasses import replace

    from rowpilot.nodes.fuser.params import FuserParams

    sc = guidance.Scenario(seed=0, length_m=60.0, outage_s=30.0, guidance="ab", ab_offset_m=0.10)
    old = guidance.run(sc, fuser_params=replace(FuserParams(), follow="rows", follow_carry="none"))
    new = guidance.run(sc, fuser_params=replace(FuserParams(), follow="rows"))
    assert old.xte_step_max_cm > 4.0
    assert new.xte_step_max_cm < 2.5 and new.xte_max_cm < new.row_half_width_cm


def test_hard_field_outage_holds_5_cm_with_adaptive_vision_noise():
    """--difficulty hard, seed 1, 60 m, 30 s outage: vision twice as noisy as the fuser's nominal
    sigma. The second session's fuser (fixed noise, 99 % gate) weaved to 9.61 cm RMS here; with
    the noise matched to the innovations (nodes/fuser/adaptive.py) 3.44 cm."""
    r = guidance.run(guidance.Scenario(seed=1, length_m=60.0, outage_s=30.0, difficulty="hard"))
    assert r.xte_rms_outage_cm <= 5.0 and r.xte_max_outage_cm < r.row_half_width_cm


def test_detector_runs_use_the_default_graphs_rows_params():
    """--vision detector's rows params are graph.yaml's rows node's (on cotton seed 0, the default
    graph's field, expected_spacing_m included): a change there shows up here."""
    from pathlib import Path

    import yaml

    from rowpilot.sim.field import make_field

    graph = yaml.safe_load((Path(__file__).resolve().parents[2] / "graph.yaml").read_text())
    rows = next(n for n in graph["nodes"] if n["name"] == "rows")["params"]
    p = guidance.rows_params_for(make_field("cotton", 0, row_length_m=40.0), guidance.Scenario())
    for key, value in rows.items():
        assert getattr(p, key) == value, key
    assert guidance.Scenario().image_size == (640, 480)


def test_a_rows_line_at_1e308_m_leaves_the_rover_within_5_cm_of_its_row():
    """Issue 20: one RowsMsg with centre_offset_m 1e308 (and a 3 s burst of them) while following
    rows 10 cm off a straight AB line. Before, the one line poisoned the rows' noise window with inf
    and the filter's rows gate refused every later line: the rover drifted to the AB line, 25 cm
    from its row, for the rest of the run. Now the lines are refused as implausible and the good
    ones after them are fused at once."""
    from dataclasses import replace

    from rowpilot.nodes.fuser.params import FuserParams

    fp = replace(FuserParams(), follow="rows")
    for count in (1, 30):
        sc = guidance.Scenario(seed=0, length_m=40.0, outage_s=0.0, guidance="ab", ab_offset_m=0.10,
                               vision_fault=(10.0, 1e308, count))
        r = guidance.run(sc, fuser_params=fp)
        assert r.gated.get("rows_implausible") == count
        assert r.xte_max_after_fault_cm < 5.0, (count, r.xte_max_after_fault_cm, r.gated)
