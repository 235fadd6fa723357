"""graph.yaml validation: every malformed case names the file, the line and the field."""
import re
import textwrap

import pytest

from rowpilot.errors import ConfigError
from rowpilot.graph import load_graph

GOOD = """\
namespace: rover/7
bus: {hub: tcp/127.0.0.1:17999}
nodes:
  - name: source
    run: rowpilot.drivers.demo.source
    params: {rate_hz: 5}
    outputs: [count]
  - name: sink
    run: rowpilot.drivers.demo.sink
    inputs: {count: count}
    restart: {policy: always, max_restarts: 3}
profiles:
  quick:
    nodes:
      source: {params: {rate_hz: 50}}
      sink: null
"""


def write(tmp_path, text):
    p = tmp_path / "graph.yaml"
    p.write_text(textwrap.dedent(text))
    return p


def test_good_graph_resolves_keys_params_and_policies(tmp_path):
    g = load_graph(write(tmp_path, GOOD))
    assert [n.name for n in g.nodes] == ["source", "sink"]
    assert g.node("source").outputs == {"count": "rover/7/count"}
    assert g.node("sink").inputs["count"].key == "rover/7/count"
    assert g.node("sink").inputs["count"].queue == "fifo"
    assert g.node("sink").restart.policy == "always" and g.node("sink").restart.max_restarts == 3
    assert g.bus.hub == "tcp/127.0.0.1:17999" and not g.bus.multicast_scouting
    assert g.warnings == []


def test_profile_overrides_params_and_removes_nodes(tmp_path):
    g = load_graph(write(tmp_path, GOOD), profile="quick")
    assert [n.name for n in g.nodes] == ["source"]
    assert g.node("source").params == {"rate_hz": 50}


def test_set_overrides_a_param_and_the_namespace(tmp_path):
    g = load_graph(write(tmp_path, GOOD), sets=["source.rate_hz=2.5", "namespace=rover/9"])
    assert g.node("source").params["rate_hz"] == 2.5
    assert g.node("sink").inputs["count"].key == "rover/9/count"


@pytest.mark.parametrize("edit, expected", [
    (("    outputs: [count]\n", "    outputs: [count]\n    colour: red\n"),
     r"graph.yaml:8: nodes\[0\]\.colour: unknown field"),
    (("  - name: sink\n", "  - name: source\n"),
     r"graph.yaml:8: nodes\[1\]\.name: duplicate node name 'source' \(first declared at line 4\)"),
    (("run: rowpilot.drivers.demo.sink", "run: rowpilot.drivers.no_such_module"),
     r"graph.yaml:9: nodes\[1\]\.run: module 'rowpilot.drivers.no_such_module' does not import: ModuleNotFoundError"),
    (("params: {rate_hz: 5}", "params: {rate_hz: fast}"),
     r"graph.yaml:6: nodes\[0\]\.params\.rate_hz: expected a number, found 'fast'"),
    (("params: {rate_hz: 5}", "params: {rate_hz: 5, speed: 3}"),
     r"graph.yaml:6: nodes\[0\]\.params\.speed: unknown parameter; Params has: rate_hz"),
    (("    restart: {policy: always, max_restarts: 3}", "    restart: sometimes"),
     r"graph.yaml:11: nodes\[1\]\.restart: expected one of never, on-failure, always, found 'sometimes'"),
    (("    inputs: {count: count}", "    inputs: {count: {key: count, queue: newest}}"),
     r"graph.yaml:10: nodes\[1\]\.inputs\.count\.queue: expected latest or fifo, found 'newest'"),
    (("    run: rowpilot.drivers.demo.source\n", "    run: rowpilot.drivers.demo.source\n    cmd: [./x]\n"),
     r"graph.yaml:5: nodes\[0\]\.run: node 'source' needs exactly one of run: \(a Python module\) or cmd:"),
    (("      source: {params: {rate_hz: 50}}", "      source: {params: {rate_hz: [1]}}"),
     r"graph.yaml:15: profiles\.quick\.nodes\.source\.params\.rate_hz: expected a number"),
    (("namespace: rover/7\n", "namespace: rover/7\nnamespace: rover/8\n"),
     r"graph.yaml:2: namespace: appears twice in the same mapping"),
    (("    params: {rate_hz: 5}\n", "    params: {rate_hz: 5\n"),
     r"graph.yaml:\d+: not valid YAML"),
])
def test_malformed_graph_names_file_line_and_field(tmp_path, edit, expected):
    old, new = edit
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    profile = "quick" if "profiles" in expected else None
    with pytest.raises(ConfigError) as info:
        load_graph(path, profile=profile)
    assert re.search(expected, str(info.value)), str(info.value)
    assert str(path) in str(info.value)


def test_unknown_profile_lists_the_known_ones(tmp_path):
    with pytest.raises(ConfigError, match=r"graph.yaml:12: --profile: no profile named 'vehicle'; the graph has: quick"):
        load_graph(write(tmp_path, GOOD), profile="vehicle")


def test_set_of_a_missing_node_or_a_wrong_type_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match=r"--set: camera\.fps: no node named 'camera' \(nodes: source, sink\)"):
        load_graph(write(tmp_path, GOOD), sets=["camera.fps=30"])
    with pytest.raises(ConfigError, match=r"--set: source\.rate_hz: expected a number, found 'x'"):
        load_graph(write(tmp_path, GOOD), sets=["source.rate_hz=x"])


def test_all_problems_of_a_file_are_reported_at_once(tmp_path):
    bad = GOOD.replace("params: {rate_hz: 5}", "params: {rate_hz: no}").replace("run: rowpilot.drivers.demo.sink", "run: nope.nope")
    with pytest.raises(ConfigError) as info:
        load_graph(write(tmp_path, bad))
    assert len(str(info.value).splitlines()) == 2


def test_input_that_nobody_publishes_is_a_warning_not_an_error(tmp_path):
    g = load_graph(write(tmp_path, GOOD.replace("inputs: {count: count}", "inputs: {count: elsewhere/count}")))
    assert len(g.warnings) == 1
    assert re.search(r"graph.yaml:8: nodes.sink.inputs.count: no node of this graph publishes rover/7/elsewhere/count",
                     g.warnings[0])


def test_check_command_reports_errors_and_exit_codes(tmp_path, capsys):
    from rowpilot.cli import main

    assert main(["check", str(write(tmp_path, GOOD))]) == 0
    assert "ok: 2 nodes under rover/7" in capsys.readouterr().out
    bad = write(tmp_path, GOOD.replace("rate_hz: 5}", "rate_hz: '5'}", 1))
    assert main(["check", str(bad)]) == 1
    assert "nodes[0].params.rate_hz: expected a number, found '5'" in capsys.readouterr().err


def test_yaml_anchors_and_merge_keys_share_params_between_nodes(tmp_path):
    text = GOOD.replace("    params: {rate_hz: 5}\n", "    params: {<<: &common {rate_hz: 5}, crash_after: 7}\n")
    g = load_graph(write(tmp_path, text))
    assert g.node("source").params == {"rate_hz": 5, "crash_after": 7}


def test_a_param_of_the_right_type_but_out_of_range_is_caught_before_launch(tmp_path):
    text = GOOD.replace("    run: rowpilot.drivers.demo.sink\n", "    run: rowpilot.nodes.edge\n    params: {beta: 1.5}\n")
    with pytest.raises(ConfigError, match=r"graph.yaml:10: nodes\[1\]\.params\.beta: expected a number in \(0, 1\], found 1.5"):
        load_graph(write(tmp_path, text))


def test_a_params_validate_method_runs_before_launch(tmp_path):
    """Some nodes' Params check themselves in validate() rather than __post_init__: `check` runs it too."""
    text = GOOD.replace("    run: rowpilot.drivers.demo.sink\n", "    run: rowpilot.nodes.rows\n    params: {method: hough}\n")
    with pytest.raises(ConfigError, match=r"nodes\[1\]\.params\.method: expected one of .*found 'hough'"):
        load_graph(write(tmp_path, text))


def test_yaml_lists_fill_tuple_params(tmp_path):
    text = GOOD.replace("    run: rowpilot.drivers.demo.sink\n",
                        "    run: rowpilot.nodes.rows\n    params: {dw_src: [[0.65, 0.4], [1, 1], [0, 1], [0.4, 0.4]]}\n")
    g = load_graph(write(tmp_path, text))
    from rowpilot.nodes.rows.params import RowsParams
    from rowpilot.params import build_params

    assert build_params(RowsParams, g.node("sink").params).dw_src[0] == (0.65, 0.4)


RANGED = """\
namespace: rover/1
nodes:
  - name: steer
    run: rowpilot.drivers.steer
    params: {port: /dev/null, watchdog_s: 0.2}
    inputs: {cmd: steer/cmd}
    outputs: [steer/status]
  - name: recorder
    run: rowpilot.recorder
    params: {output: out/session.mcap}
"""


@pytest.mark.parametrize("item,expected", [
    # issue 20: each of these passed `rowpilot check`, then crash-looped the node until it was given up
    ("steer.watchdog_s=-5", r"--set: steer\.watchdog_s: expected > 0, found -5 \(node steer at \S+graph\.yaml:3\)"),
    ("steer.rate_hz=.nan", r"--set: steer\.rate_hz: expected > 0, found nan"),
    ("recorder.output=/proc/x.mcap", r"--set: recorder\.output: cannot write '/proc/x\.mcap': /proc: "
                                     r".* \(node recorder at \S+graph\.yaml:8\)"),
    ("recorder.flush_s=0", r"--set: recorder\.flush_s: expected > 0, found 0"),
])
def test_a_value_outside_its_range_or_an_unwritable_output_is_refused_by_check(tmp_path, item, expected):
    with pytest.raises(ConfigError, match=expected):
        load_graph(write(tmp_path, RANGED), sets=[item])


def test_a_range_in_the_file_is_refused_at_its_line(tmp_path):
    bad = RANGED.replace("watchdog_s: 0.2", "watchdog_s: -5").replace("out/session.mcap", str(tmp_path))
    with pytest.raises(ConfigError) as info:
        load_graph(write(tmp_path, bad))
    lines = str(info.value).splitlines()
    assert re.search(r"graph\.yaml:5: nodes\[0\]\.params\.watchdog_s: expected > 0, found -5", lines[0]), lines
    assert re.search(r"graph\.yaml:10: nodes\[1\]\.params\.output: expected a file to write, found the folder", lines[1])
    g = load_graph(write(tmp_path, RANGED.replace("out/session.mcap", str(tmp_path / "new" / "dir" / "x.mcap"))))
    assert g.node("recorder").params["output"].endswith("x.mcap")  # a folder still to make is fine
    assert not (tmp_path / "new").exists() and not list(tmp_path.glob(".rowpilot-check-*"))  # check leaves nothing


@pytest.mark.parametrize("text,line,anchor", [
    ("x-a: &a\n  b: *a\n", 3, 2),  # a mapping holding itself
    ("x-a: &a\n  every: 3\n  <<: *a\n", 4, 2),  # a merge key of itself
    ("x-l: &l\n  - [1, *l]\n", 3, 2),  # a list inside itself
])
def test_a_cyclic_anchor_is_reported_at_its_line_not_as_a_recursion_error(tmp_path, text, line, anchor):
    """Before: a 35-line RecursionError traceback."""
    with pytest.raises(ConfigError, match=rf"graph\.yaml:{line}: an alias here repeats the anchor of line {anchor}"):
        load_graph(write(tmp_path, "namespace: rover/1\n" + text + GOOD.split("\n", 2)[2]))


def test_bus_max_message_bytes_must_be_a_positive_size(tmp_path):
    g = load_graph(write(tmp_path, GOOD.replace("hub: tcp/127.0.0.1:17999", "hub: tcp/127.0.0.1:17999, max_message_bytes: 4096")))
    assert g.bus.max_message_bytes == 4096 and g.spec(g.node("source")).bus.max_message_bytes == 4096
    with pytest.raises(ConfigError, match=r"graph\.yaml:2: bus\.max_message_bytes: expected a positive number of bytes, found 0"):
        load_graph(write(tmp_path, GOOD.replace("hub: tcp/127.0.0.1:17999", "hub: tcp/127.0.0.1:17999, max_message_bytes: 0")))


FRAMES_ON_ANY_KEY = """\
namespace: rover/7
nodes:
  - name: camera2
    cmd: [./my_camera]
    outputs: {rgb: {key: cam2/rgb, type: Frame}, info: cam2/info, depth: camera/depth}
  - name: viewer
    cmd: [./my_viewer]
    inputs: {rgb: cam2/rgb, info: cam2/info, depth: camera/depth, lagging: {key: cam2/rgb, queue: fifo}}
"""


def test_the_output_that_produces_a_key_says_whether_it_carries_frames(tmp_path):
    g = load_graph(write(tmp_path, FRAMES_ON_ANY_KEY))
    assert g.node("camera2").output_types == {"rgb": "Frame", "info": None, "depth": "Frame"}  # depth: its key's
    assert g.frame_keys() == ["rover/7/cam2/rgb", "rover/7/camera/depth"]
    viewer = g.node("viewer").inputs
    # an input of the frames output is a latest-only frame input, wherever its key; the producer's
    # declaration travels in the spec, so the node subscribes through shared memory
    assert (viewer["rgb"].type, viewer["rgb"].queue) == ("Frame", "latest")
    assert (viewer["depth"].type, viewer["depth"].queue) == ("Frame", "latest")
    assert (viewer["info"].type, viewer["info"].queue) == (None, "fifo")
    assert viewer["lagging"].queue == "fifo"  # a queue the input names stays
    assert g.spec(g.node("viewer")).inputs["rgb"].type == "Frame"


def test_an_output_of_an_unknown_type_is_refused_at_its_line(tmp_path):
    with pytest.raises(ConfigError, match=r"graph.yaml:5: nodes\[0\].outputs.rgb.type: unknown message type 'Frames'"):
        load_graph(write(tmp_path, FRAMES_ON_ANY_KEY.replace("type: Frame}", "type: Frames}")))
