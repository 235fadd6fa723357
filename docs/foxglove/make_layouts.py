"""Write the Foxglove layouts of docs/foxglove/ (python docs/foxglove/make_layouts.py [--check]).

Each panel's configuration is built with foxglove-sdk's `foxglove.layouts` classes, whose field
names are generated from the app's own panel schemas; the file around them is the app's
"Import from file" format (`configById`, `layout` as a tree of splits, `globalVariables`,
`userNodes`, `playbackConfig`). --check exits 1 when a file differs from what this script writes
(tests/docs/test_foxglove_layouts.py runs it, and checks each topic against what we publish).
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import foxglove.layouts as fl

HERE = Path(__file__).resolve().parent
# the app's panel type ids in a layout file, where they differ from the SDK's panelType
PANEL_TYPE = {"Map": "map"}
# the nodes shown in the health panel: every node of graph.yaml that also runs on the rover
HEALTH_NODES = ("camera", "front_camera", "gnss", "fuser", "rows", "bolls", "edge", "headland", "pilot", "steer",
                "recorder")


def _series(path: str, label: str) -> fl.PlotSeries:
    return fl.PlotSeries(value=path, label=label, enabled=True, timestamp_method="receiveTime")


def plot(title: str, *series: tuple[str, str]):
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=[_series(p, lab) for p, lab in series],
                                                          show_legend=True))


def image(title: str, topic: str, annotations: list[str], calibration: str | None = None):
    return fl.ImagePanel(title=title, config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
        image_topic=topic, calibration_topic=calibration,
        annotations={t: fl.ImageAnnotationSettings(visible=True) for t in annotations})))


def track_map(title: str, *fixes: str, latest: tuple[str, ...] = ()):
    """The map: each fix topic's whole track, and of each `latest` topic (a planned path) the newest."""
    return fl.MapPanel(title=title, config=fl.MapConfig(
        layer="map", follow_topic=fixes[0] if len(fixes) == 1 else None, disabled_topics=[],
        topic_config={**{t: fl.MapTopicSettings(history_mode="all") for t in fixes},
                      **{t: fl.MapTopicSettings(history_mode="none") for t in latest}}))


def health(title: str, paths: list[tuple[str, str]]):
    return fl.StateTransitionsPanel(title=title, config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=p, label=lab, timestamp_method="receiveTime") for p, lab in paths],
        show_legend=True))


def split(direction: str, *items: tuple[object, float]):
    """A split of panels (or splits) with their shares, as nested two-way splits."""
    return ("split", direction, list(items))


def _mosaic(node, config_by_id: dict, ids: dict):
    if not (isinstance(node, tuple) and node[0] == "split"):
        d = json.loads(node.to_json())
        kind = PANEL_TYPE.get(d["panelType"], d["panelType"])
        slug = re.sub(r"[^a-z0-9]+", "_", (d.get("title") or kind).lower()).strip("_")
        ids[slug] = ids.get(slug, 0) + 1
        pid = f"{kind}!{slug}" + (f"{ids[slug]}" if ids[slug] > 1 else "")
        config_by_id[pid] = {**d["config"], **({"foxglovePanelTitle": d["title"]} if d.get("title") else {})}
        return pid
    _, direction, items = node
    (first, share), rest = items[0], items[1:]
    if not rest:
        return _mosaic(first, config_by_id, ids)
    rest_share = sum(s for _, s in rest)
    return {"first": _mosaic(first, config_by_id, ids),
            "second": _mosaic(split(direction, *rest), config_by_id, ids),
            "direction": direction, "splitPercentage": round(100 * share / (share + rest_share), 2)}


def layout_file(tree) -> dict:
    config_by_id: dict = {}
    root = _mosaic(tree, config_by_id, {})
    return {"configById": config_by_id, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1.0},
            "layout": root}


def recorded(ns: str = "rover/1"):
    """A recorded session (the MCAP file, or `rowpilot replay FILE --foxglove PORT`): topics as recorded."""
    k = lambda rel: f"{ns}/{rel}"  # noqa: E731
    return split("row",
                 (split("column",
                        (image("Camera: rows, bolls, edge, headland", k("camera/rgb"),
                               [k("rows/annotations"), k("bolls/annotations"), k("edge/annotations"),
                                k("headland/annotations")], k("camera/info/foxglove")), 3),
                        (image("Front camera: headland", k("front/rgb"), [k("headland/annotations")],
                               k("front/info/foxglove")), 2)), 4),
                 (split("column",
                        (track_map("GNSS track, planned turn", k("gnss/fix/foxglove"), latest=(k("headland/path"),)), 3),
                        (health("Node health", [(k(f"node/{n}/health.state"), n) for n in HEALTH_NODES]), 2)), 3),
                 (split("column",
                        (plot("Cross-track error (m)", (k("state.xte_m"), "xte_m"), (k("steer/cmd.xte_m"), "pilot xte_m")), 1),
                        (plot("Heading error (rad)", (k("state.heading_error_rad"), "heading_error_rad")), 1),
                        (plot("Speed (m/s)", (k("state.speed_mps"), "measured"), (k("steer/cmd.speed_mps"), "commanded")), 1),
                        (plot("Steering (rad)", (k("steer/cmd.steer_angle_rad"), "commanded"),
                              (k("steer/status.actual_steer_angle_rad"), "actual")), 1)), 3))


def live():
    """The rover's live view (drivers/live, wired as docs/foxglove/live-node.yaml): its own topic names."""
    return split("row",
                 (split("column",
                        (image("Camera: rows, bolls", "/camera/image", ["/camera/annotations"]), 3),
                        (health("Node health", [(f"/node/{n}/health.state", n) for n in HEALTH_NODES]), 2)), 4),
                 (track_map("GNSS track", "/gnss/fix"), 3),
                 (split("column",
                        (plot("Cross-track error (m)", ("/state.xte_m", "xte_m")), 1),
                        (plot("Heading error (rad)", ("/state.heading_error_rad", "heading_error_rad")), 1),
                        (plot("Speed (m/s)", ("/state.speed_mps", "measured"), ("/steer/status.last_sent_speed_mps", "sent")), 1),
                        (plot("Steering (rad)", ("/steer/status.actual_steer_angle_rad", "actual")), 1)), 3))


def base(rovers=("rover/1", "rover/2")):
    """The base station (`rowpilot base --foxglove PORT`): every rover's fix and state, by namespace."""
    return split("row",
                 (track_map("Rovers", *[f"/{r}/fix" for r in rovers]), 3),
                 (split("column",
                        (plot("Cross-track error (m)", *[(f"/{r}/state.xte_m", r) for r in rovers]), 1),
                        (plot("Heading error (rad)", *[(f"/{r}/state.heading_error_rad", r) for r in rovers]), 1),
                        (plot("Speed (m/s)", *[(f"/{r}/state.speed_mps", r) for r in rovers]), 1)), 2))


LAYOUTS = {"recorded.json": recorded, "live.json": live, "base.json": base}


def render(name: str) -> str:
    return json.dumps(layout_file(LAYOUTS[name]()), indent=2, sort_keys=False) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 when a file differs from what would be written")
    a = ap.parse_args(argv)
    stale = []
    for name in LAYOUTS:
        path, text = HERE / name, render(name)
        if a.check:
            if not path.exists() or path.read_text() != text:
                stale.append(str(path))
        else:
            path.write_text(text)
    if stale:
        print(f"{', '.join(stale)}: not what {Path(__file__).name} writes (run it)", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
