"""rowpilot eval approach: one lane's approach to the row end, scored as the command scores it."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from rowpilot.evals import approach
from rowpilot.nodes.headland.detect import Calib
from rowpilot.nodes.headland.params import HeadlandParams
from rowpilot.sim import make_field
from rowpilot.sim.camera import rig_preset


def test_an_outer_lane_of_a_hard_field_is_confirmed_with_the_graphs_agreement_and_missed_with_three_rows():
    """Hard seed 9's outer lane (three rows in view, the third ending metres early): the default
    graph's agree_m 0.75 / min_rows 2 confirm the row end, the parameters' defaults (3 rows within
    0.5 m) never do, and the rover would stop there."""
    rig = rig_preset("seed002-headland").resized(320, 240)
    calib = Calib.from_info(rig.info(0))
    field = make_field("cotton", 9, difficulty="hard", row_length_m=20.0)
    end = field.headland_x_m
    lane = float(approach._lanes(field)[0])
    frames = list(approach._frames(field, rig, lane, np.arange(end - 8.0, end - 2.0, 0.415), 9))
    graph = HeadlandParams(row_spacing_m=1.828, crop_feature="height", agree_m=0.75, min_rows=2)
    s = approach.score(graph, [(end, frames)], [], calib)
    assert s["missed"] == 0
    s = approach.score(dataclasses.replace(graph, agree_m=0.5, min_rows=3), [(end, frames)], [], calib)
    assert s["missed"] == 1


def test_garbage_arguments_are_refused_with_what_was_wrong_before_anything_is_rendered(capsys):
    import pytest

    for argv, said in ((["--set", "agree_m=abc"], "agree_m: expected a number"),
                       (["--set", "nosuch=1"], "nosuch: unknown parameter"),
                       (["--set", "agree_m"], "expected PARAM=VALUE"),
                       (["--variant", "foo"], "expected NAME:PARAM=VALUE"),
                       (["--variant", "x:min_rows=zero"], "x: min_rows: expected an integer")):
        with pytest.raises(SystemExit) as e:
            approach.main(["--graph", str(Path(__file__).resolve().parents[2] / "graph.yaml"), *argv])
        assert e.value.code == 2 and said in capsys.readouterr().err, argv
