"""Acceptance figures of docs/ROS2.md (a script, not a test: ~1.5 min).

    .venv/bin/python tests/ros2/acceptance.py [OUTDIR]

Writes three bags with rosbags' Writer from the simulator's signals (five objects x two
explorations): with trial events, without them, and with JointState position (mm) and an
upside-down force sensor; runs ``streamosr estimate`` on each (the last with a profile) and
prints the worst-row errors against the synthesised values and the auto trials' differences
to the marked ones, as JSON. A fourth bag has the same layout but signals from the
estimators' own contact laws (``testsignals``), estimated with the default dual filter and
with the cascade.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

OBJECTS = ["sponge", "ceramic_mug", "rubber_ball", "wooden_block", "foam_block"]
PROPS = ("stiffness", "viscosity", "restitution", "friction")
REL = ("stiffness", "viscosity")


def _worst(rows: list[dict[str, str]], truth: dict) -> dict[str, float]:
    return {k: max(abs(float(r[k]) / truth[(r["object"], int(r["repetition"]))][k] - 1) if k in REL
                   else abs(float(r[k]) - truth[(r["object"], int(r["repetition"]))][k]) for r in rows)
            for k in PROPS}


def _estimate(bag: Path, csv_path: Path, root: Path, *extra: str) -> list[dict[str, str]]:
    subprocess.run([sys.executable, "-m", "streamosr", "estimate", str(bag), "--out", str(csv_path), *extra],
                   check=True, cwd=root, stdout=sys.stderr)
    with open(csv_path, newline="") as f:
        return list(csv.DictReader(f))


def main(out: Path) -> dict[str, Any]:
    from tests.ros2.bagmaker import model_session, session, truth_rows, write_bag

    root = Path(__file__).resolve().parents[2]
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    trials = session(OBJECTS, 2)
    truth = truth_rows(trials)
    write_bag(out / "markers", trials)
    write_bag(out / "nomarkers", trials, events=False)
    write_bag(out / "joints", trials, position="joints", upside_down=True)
    prof = out / "profile.toml"
    prof.write_text((root / "examples/profiles/joint_state.toml").read_text() + '\n[force]\nmounting = "upside_down"\n')
    rows: dict[str, list[dict[str, str]]] = {}
    res: dict[str, Any] = {}
    for name, bag, extra in (("markers", "markers", []), ("auto", "nomarkers", []),
                             ("joints_upside_down", "joints", ["--profile", str(prof)])):
        csv_path = out / f"{name}.csv"
        rows[name] = _estimate(out / bag, csv_path, root, *extra)
        res[name] = {"rows": len(rows[name]), "valid": sum(r["valid"] == "True" for r in rows[name])}
        if name != "auto":
            res[name]["worst_error"] = _worst(rows[name], truth)
    res["auto"]["max_diff_to_markers"] = {
        k: max((abs(float(a[k]) / float(m[k]) - 1) if k in REL else abs(float(a[k]) - float(m[k])))
               for a, m in zip(rows["auto"], rows["markers"])) for k in PROPS}
    # the same bag layout from the estimators' own contact laws (their model-matched world)
    ideal = model_session(OBJECTS, 2)
    write_bag(out / "model", ideal)
    itruth = truth_rows(ideal)
    for name, extra in (("model_dual", ()), ("model_cascade", ("--set", "indent.method=cascade"))):
        got = _estimate(out / "model", out / f"{name}.csv", root, *extra)
        res[name] = {"rows": len(got), "valid": sum(r["valid"] == "True" for r in got),
                     "worst_error": _worst(got, itruth)}
    return res


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    print(json.dumps(main(Path(sys.argv[1] if len(sys.argv) > 1 else "build/ros2-acceptance")), indent=1))
