"""The Foxglove layouts of docs/foxglove/ name only topics (and fields) that we publish, so they cannot rot.

- recorded.json against a real session (tests/data/foxglove_session.mcap, cut from a launch of
  graph.yaml by docs/foxglove/make_sample.py): every topic is in it, with the schema its panel
  draws, and every plotted field is in its messages;
- live.json against what the live view (drivers/live, wired as docs/foxglove/live-node.yaml, in a
  launched graph) advertises to a real Foxglove client (@foxglove/ws-protocol, tests/recorder/wsjs);
- base.json against what the base station's Foxglove server (rowpilot.swarm.base.foxglove_view)
  advertises once two rovers' states came in.
"""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from rowpilot.drivers.live.node import Params as LiveParams
from rowpilot.recorder.reader import McapReader
from rowpilot.testing import free_port, launch_graph

REPO = Path(__file__).resolve().parents[2]
LAYOUTS = REPO / "docs" / "foxglove"
SAMPLE = REPO / "tests" / "data" / "foxglove_session.mcap"
WS_DIR = Path(__file__).resolve().parent / "wsjs"
IMAGE_SCHEMAS = {"foxglove.CompressedImage", "foxglove.RawImage"}


def references(layout: dict) -> dict[str, set]:
    """{topic: {(panel kind, field or None), ...}} for every topic a layout's panels read."""
    refs: dict[str, set] = {}

    def add(topic, kind, field=None):
        refs.setdefault(topic, set()).add((kind, field))

    def path(p, kind):
        topic, _, field = p.partition(".")
        add(topic, kind, field.split(".")[0] if field else None)

    for pid, cfg in layout["configById"].items():
        kind = pid.split("!")[0]
        if kind == "Image":
            im = cfg["imageMode"]
            add(im["imageTopic"], "image")
            if im.get("calibrationTopic"):
                add(im["calibrationTopic"], "calibration")
            for t in im.get("annotations", {}):
                add(t, "annotations")
        elif kind == "map":
            for t in cfg.get("topicConfig", {}):
                add(t, "map")
            if cfg.get("followTopic"):
                add(cfg["followTopic"], "map")
        elif kind in ("Plot", "StateTransitions"):
            for p in cfg["paths"]:
                path(p["value"], kind)
        else:
            raise AssertionError(f"{pid}: a panel this test does not check")
    return refs


def _leaves(node):
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def _load(name):
    return json.loads((LAYOUTS / name).read_text())


def _check(refs: dict, schemas: dict[str, str], fields: dict[str, set]):
    """schemas: topic -> schema name; fields: topic -> the top-level fields of its messages."""
    want = {"image": IMAGE_SCHEMAS, "calibration": {"foxglove.CameraCalibration"},
            "annotations": {"foxglove.ImageAnnotations"}, "map": {"foxglove.LocationFix", "foxglove.GeoJSON"}}
    for topic, uses in refs.items():
        assert topic in schemas, f"{topic}: named by the layout, not published (published: {sorted(schemas)})"
        for kind, field in uses:
            if kind in want:
                assert schemas[topic] in want[kind], f"{topic}: {schemas[topic]}, a {kind} panel needs {want[kind]}"
            if field is not None:
                assert field in fields.get(topic, set()), f"{topic}.{field}: no such field ({sorted(fields.get(topic, ()))})"


def test_layout_files_are_what_make_layouts_writes():
    r = subprocess.run([sys.executable, str(LAYOUTS / "make_layouts.py"), "--check"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for name in ("recorded.json", "live.json", "base.json"):
        layout = _load(name)
        assert sorted(_leaves(layout["layout"])) == sorted(layout["configById"]), name  # every panel placed once


def _sample() -> tuple[dict, dict]:
    schemas, fields = {}, {}
    with McapReader(SAMPLE) as rd:
        s = rd.require_summary()
        for c in s.channels.values():
            schemas[c.topic] = s.schemas[c.schema_id].name if c.schema_id else ""
        for m in rd.messages():
            if m.channel.message_encoding == "json" and m.channel.topic not in fields:
                fields[m.channel.topic] = set(json.loads(bytes(m.data)))
    return schemas, fields


def test_recorded_layout_names_only_topics_and_fields_of_a_real_session():
    schemas, fields = _sample()
    refs = references(_load("recorded.json"))
    assert {"rover/1/camera/rgb", "rover/1/rows/annotations", "rover/1/bolls/annotations", "rover/1/edge/annotations",
            "rover/1/headland/annotations", "rover/1/gnss/fix/foxglove", "rover/1/headland/path", "rover/1/state",
            "rover/1/steer/cmd",
            "rover/1/node/rows/health"} <= set(refs)
    _check(refs, schemas, fields)


def test_the_check_fails_on_a_topic_a_field_or_a_schema_we_do_not_publish():
    schemas, fields = _sample()
    for topic, use, why in (("rover/1/plan", ("map", None), "rover/1/plan: named by the layout, not published"),
                            ("rover/1/state", ("Plot", "xte_cm"), r"rover/1/state.xte_cm: no such field"),
                            ("rover/1/rows", ("annotations", None), "rover/1/rows: RowsMsg, a annotations panel")):
        refs = references(_load("recorded.json"))
        refs.setdefault(topic, set()).add(use)
        with pytest.raises(AssertionError, match=why):
            _check(refs, schemas, fields)


@pytest.fixture(scope="module")
def advertised(npm_packages):
    npm_packages(WS_DIR, "@foxglove/ws-protocol")

    def run(port: int, settle_s: float = 1.0, query: str = "") -> tuple[dict, dict]:
        r = subprocess.run(["node", str(WS_DIR / "topics.mjs"), f"ws://127.0.0.1:{port}/{query}", str(settle_s)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        chans = json.loads(r.stdout)["channels"]
        schemas = {c["topic"]: c["schemaName"] for c in chans}
        fields = {c["topic"]: set(json.loads(c["schema"]).get("properties", {})) for c in chans
                  if c["encoding"] == "json" and c["schema"]}
        return schemas, fields
    return run


def test_live_layout_names_what_the_live_view_advertises(advertised, tmp_path):
    port = free_port()
    node = yaml.safe_load((LAYOUTS / "live-node.yaml").read_text())[0]
    node["params"]["port"] = port
    query = ""
    if "token_file" in {f.name for f in dataclasses.fields(LiveParams)}:  # the live view behind its login
        (tmp_path / "token.txt").write_text("layout-test-token\n")
        node["params"]["token_file"] = str(tmp_path / "token.txt")
        query = "?token=layout-test-token"
    graph = yaml.safe_dump({"namespace": "rover/1", "nodes": [node]})
    with launch_graph(graph, tmp_path) as g:
        g.wait_output("Foxglove WebSocket on", timeout_s=30)
        schemas, fields = advertised(port, query=query)
    _check(references(_load("live.json")), schemas, fields)


def test_base_layout_names_what_the_base_station_advertises(advertised):
    from rowpilot import messages
    from rowpilot.swarm.base import foxglove_view

    with McapReader(SAMPLE) as rd:
        state = next(messages.decode(bytes(m.data), messages.REGISTRY["State"])
                     for m in rd.messages(topics={"rover/1/state"}) if json.loads(bytes(m.data))["valid"])
    port = free_port()
    on_state = foxglove_view(port)
    for rover in ("rover/1", "rover/2"):
        on_state(rover, state)
    schemas, fields = advertised(port)
    _check(references(_load("base.json")), schemas, fields)
