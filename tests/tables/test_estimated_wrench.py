"""force.estimated = true in a profile: estimate compensates each trial's offset and drift."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from streamosr.errors import UserError
from streamosr_haptics.workflows.commands.estimate import estimate
from streamosr_haptics.workflows.ros2_input import estimated_wrench
from tests.estimators.offsets import session

PROFILE = """
[table]
time = { column = "t_ns", unit = "ns" }

[force]
estimated = ESTIMATED
normal = { column = "fz" }
tangential = { column = "fx" }

[position]
normal = { column = "z" }
tangential = { column = "x" }

[trials]
session = "arm"
pattern = '^(?P<object>.+)_(?P<primitive>tap|indent|slide)\\.csv$'
"""


def _write(folder, trials):
    folder.mkdir()
    for tr in trials:
        cols = [tr["t_ns"].astype(str)] + [np.char.mod("%.17g", tr[k]) for k in ("force_n", "force_t", "pos_n", "pos_t")]
        rows = np.stack(cols, axis=1).tolist()
        (folder / f"{tr['object']}_{tr['primitive']}.csv").write_text(
            "t_ns,fz,fx,z,x\n" + "\n".join(",".join(r) for r in rows) + "\n")
    return folder


def _rows(path):
    with open(path, newline="") as f:
        return {r["object"]: r for r in csv.DictReader(f)}


def test_an_estimated_wrench_is_compensated_and_a_measured_one_is_not(tmp_path):
    clean, biased = session((0, 1), seed=0)
    folder = _write(tmp_path / "arm", biased)
    truth = {tr["object"]: tr["truth"] for tr in biased}
    for est in ("true", "false"):
        (tmp_path / f"{est}.toml").write_text(PROFILE.replace("ESTIMATED", est))
        estimate([str(folder)], str(tmp_path / f"{est}.csv"), quiet=True, profile=str(tmp_path / f"{est}.toml"))
    on, off = _rows(tmp_path / "true.csv"), _rows(tmp_path / "false.csv")
    assert all(r["valid"] == "True" for r in on.values())
    for obj, r in on.items():
        assert float(r["stiffness"]) == pytest.approx(truth[obj]["stiffness"], rel=0.05)
        assert float(r["friction"]) == pytest.approx(truth[obj]["friction"], abs=0.03)
    assert not any(r["valid"] == "True" for r in off.values())


def test_the_profile_says_whether_the_wrench_is_estimated():
    assert estimated_wrench({}) is False
    assert estimated_wrench({"force": {"estimated": True}}) is True
    with pytest.raises(UserError, match=r"robot profile: force.estimated must be true or false; got 'yes'"):
        estimated_wrench({"force": {"estimated": "yes"}})
    with pytest.raises(UserError, match=r"position.estimated must be left out"):
        estimated_wrench({"position": {"estimated": True}})
    two = {"robots": {"a": {"force": {"topic": "/a/ft", "estimated": True}, "position": {"topic": "/a/p"}},
                      "b": {"force": {"topic": "/b/ft"}, "position": {"topic": "/b/p"}}}}
    with pytest.raises(UserError, match=r"force.estimated differs between robots \(a: True, b: False\)"):
        estimated_wrench(two)
