"""`rowpilot check` refuses what the sim drivers would crash on at run time (issue 20): a pty link
that cannot be made (its folder not writable, or a folder where the link goes) and values outside
their ranges, each with file:line: field, as for every other node."""
import re

import pytest

from rowpilot.errors import ConfigError
from rowpilot.graph import load_graph

GRAPH = """\
namespace: rover/1
clock: driven
nodes:
  - name: sim_steer
    run: rowpilot.drivers.sim_steer
    params: {{kind: beet, link: {steer}}}
    outputs: {{clock: clock, pose: sim/pose}}
  - name: sim_gnss
    run: rowpilot.drivers.sim_gnss
    params: {{kind: beet, link: {gnss}}}
    inputs: {{pose: sim/pose}}
  - name: camera
    run: rowpilot.drivers.sim_camera
    params: {{kind: beet, width: 64, height: 48}}
    inputs: {{pose: sim/pose}}
    outputs: {{rgb: camera/rgb, depth: camera/depth, info: camera/info, truth: sim/truth}}
"""


def graph(tmp_path, steer=None, gnss=None):
    p = tmp_path / "graph.yaml"
    p.write_text(GRAPH.format(steer=steer or tmp_path / "pty" / "steer", gnss=gnss or tmp_path / "pty" / "gnss"))
    return p


@pytest.mark.parametrize("item,expected", [
    ("sim_steer.link=/proc/x/steer", r"--set: sim_steer\.link: cannot write '/proc/x/steer': /proc: .*\(node sim_steer at \S+graph\.yaml:4\)"),
    ("sim_gnss.link=/proc/x/gnss", r"--set: sim_gnss\.link: cannot write '/proc/x/gnss'"),
    ("sim_steer.tick_s=0", r"--set: sim_steer\.tick_s: expected > 0, found 0"),
    ("sim_steer.rate=-1", r"--set: sim_steer\.rate: expected > 0, found -1"),
    ("sim_steer.track_m=-1", r"--set: sim_steer\.track_m: expected > 0, found -1"),
    ("sim_steer.track_m=wide", r"--set: sim_steer\.track_m: expected float \| NoneType, found 'wide'"),
    ("sim_steer.pose_hz=.nan", r"--set: sim_steer\.pose_hz: expected > 0, found nan"),
    ("sim_steer.lockstep_timeout_s=-1", r"--set: sim_steer\.lockstep_timeout_s: expected >= 0"),
    ("sim_gnss.rate_hz=0", r"--set: sim_gnss\.rate_hz: expected > 0, found 0"),
    ("sim_gnss.drop_probability=1.5", r"--set: sim_gnss\.drop_probability: expected >= 0 and <= 1, found 1\.5"),
    ("camera.width=0", r"--set: camera\.width: expected > 0, found 0"),
    ("camera.rate_hz=-5", r"--set: camera\.rate_hz: expected > 0, found -5"),
])
def test_a_sim_driver_value_outside_its_range_or_an_unmakeable_link_is_refused(tmp_path, item, expected):
    with pytest.raises(ConfigError, match=expected):
        load_graph(graph(tmp_path), sets=[item])


def test_a_link_where_a_folder_is_is_refused_at_its_line_and_a_folder_still_to_make_is_fine(tmp_path):
    (tmp_path / "adir").mkdir()
    with pytest.raises(ConfigError) as info:
        load_graph(graph(tmp_path, gnss=tmp_path / "adir"))
    assert re.search(r"graph\.yaml:10: nodes\[1\]\.params\.link: expected a file to write, found the folder",
                     str(info.value)), str(info.value)
    g = load_graph(graph(tmp_path, steer=tmp_path / "new" / "dir" / "steer"))
    assert g.node("sim_steer").params["link"].endswith("steer")
    assert not (tmp_path / "new").exists()  # check makes nothing
