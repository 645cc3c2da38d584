"""Write the Foxglove / Lichtblick layouts of this folder (run from the repository's root).

    python docs/foxglove/make_layout.py                  # both files below
    python docs/foxglove/make_layout.py --robot arm-2    # the live layout for robot arm-2, on stdout

``streamosr-layout.json``: the live view of ``streamosr live --foxglove`` for robot ``arm-1``
(topics ``/arm-1/...``); ``streamosr-results-layout.json``: the same panels over a results MCAP
opened as a file (``streamosr replay --out``, ``streamosr live --out``; topics without a robot,
and no force/position: results files do not keep the sample batches). The format is the one
both apps import (``configById`` + ``layout``). tests/live/test_foxglove.py checks that the
committed files are this script's output and that every path they plot is a served field.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
FILES = {"streamosr-layout.json": "/arm-1", "streamosr-results-layout.json": ""}


def _plot(title: str, series: list[tuple[str, str]], points: bool = False) -> dict[str, Any]:
    return {"paths": [{"value": v, "enabled": True, "timestampMethod": "receiveTime", "label": label,
                       **({"showLine": False} if points else {})} for v, label in series],
            "minYValue": "", "maxYValue": "", "showLegend": True, "legendDisplay": "floating",
            "showPlotValuesInLegend": True, "isSynced": True, "xAxisVal": "timestamp",
            "showXAxisLabels": True, "showYAxisLabels": True, "sidebarDimension": 240,
            "foxglovePanelTitle": title, "lichtblickPanelTitle": title}


def _split(a: Any, b: Any, direction: str, pct: float = 50) -> dict[str, Any]:
    return {"first": a, "second": b, "direction": direction, "splitPercentage": pct}


def layout(prefix: str) -> dict[str, Any]:
    """The layout over the topics under ``prefix`` (``/<robot>``, or ``""`` for a results file)."""
    r = prefix
    s = f"{r}/trial/samples"
    cfg: dict[str, Any] = {
        "Plot!stiffness": _plot("running estimate: stiffness (N/m)", [(f"{r}/estimate/indent.estimate.stiffness",
                                                                       "stiffness")]),
        "Plot!others": _plot("running estimates: viscosity (N s/m), restitution, friction", [
            (f"{r}/estimate/indent.estimate.viscosity", "viscosity"),
            (f"{r}/estimate/tap.estimate.restitution", "restitution"),
            (f"{r}/estimate/slide.estimate.friction", "friction")]),
        "Plot!features": _plot("feature rows (one per exploration)", [
            (f"{r}/features.restitution", "restitution"), (f"{r}/features.friction", "friction"),
            (f"{r}/features.viscosity", "viscosity")], points=True),
        "Plot!score": _plot("decisions: novelty score ln p(x|Y), label probability", [
            (f"{r}/decisions.score", "score"), (f"{r}/decisions.probability", "probability")], points=True),
        "Plot!ari": _plot("online ARI and accuracy", [
            (f"{r}/metrics.ari", "ARI (novel clusters)"), (f"{r}/metrics.recognition_rate", "recognition rate"),
            (f"{r}/metrics.overall_accuracy", "novelty detection accuracy")]),
        "RawMessages!decision": {"topicPath": f"{r}/decisions", "diffTopicPath": "", "diffMethod": "custom",
                                 "diffEnabled": False, "showFullMessageForDiff": False, "autoExpandMode": "auto",
                                 "foxglovePanelTitle": "latest decision", "lichtblickPanelTitle": "latest decision"},
    }
    right = _split(_split("Plot!stiffness", "Plot!others", "column"),
                   _split(_split("Plot!features", "Plot!score", "column"),
                          _split("Plot!ari", "RawMessages!decision", "column"), "row"), "row", 40)
    tree: Any = right
    if prefix:  # live: the signals too
        cfg["Plot!force"] = _plot("force (N)", [(f"{s}.force_n", "normal"), (f"{s}.force_t", "tangential")])
        cfg["Plot!position"] = _plot("position (m)", [(f"{s}.pos_n", "normal"), (f"{s}.pos_t", "tangential")])
        tree = _split(_split("Plot!force", "Plot!position", "column"), right, "row", 33)
    return {"configById": dict(sorted(cfg.items())), "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1}, "layout": tree}


def text(prefix: str) -> str:
    return json.dumps(layout(prefix), indent=2) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", help="print the live layout of this robot instead of writing the files")
    args = ap.parse_args()
    if args.robot:
        print(text(f"/{args.robot}"), end="")
        return
    for name, prefix in FILES.items():
        (HERE / name).write_text(text(prefix))


if __name__ == "__main__":
    main()
