"""Sessions sampled at other rates than the 1 kHz control loop (issue #33, item 3)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from streamosr.cli import main
from streamosr_haptics.simulator.session import sampling, session_plan, simulate_trial


def test_below_1khz_keeps_every_kth_sample_of_the_1khz_trial():
    full = simulate_trial("sponge", "tap", 0, seed=0)
    low = simulate_trial("sponge", "tap", 0, seed=0, rate_hz=250)
    assert low["force_n"].size == full["force_n"].size // 4
    np.testing.assert_array_equal(low["force_n"], full["force_n"][3::4])
    np.testing.assert_array_equal(low["t_ns"], full["t_ns"][3::4])
    assert low["truth"] == full["truth"]


def test_above_1khz_runs_the_loop_at_the_rate_on_the_same_physics_step():
    robot, every = sampling(5000)
    assert every == 1 and robot.dt_physics == pytest.approx(1e-4)
    tr = simulate_trial("sponge", "slide", 0, seed=0, rate_hz=5000)
    assert np.diff(tr["t_ns"]).tolist() == [200_000] * (tr["t_ns"].size - 1)
    assert float(tr["force_n"][-2000:].mean()) == pytest.approx(4.0, abs=0.05)


def test_jitter_moves_stamps_within_the_fraction_and_keeps_them_increasing():
    tr = simulate_trial("sponge", "indent", 0, seed=0, rate_hz=100, jitter=0.1)
    nominal = np.arange(1, tr["t_ns"].size + 1) * 10_000_000
    off = tr["t_ns"] - nominal
    assert np.abs(off).max() <= 1_000_000 and np.abs(off).max() > 500_000
    assert (np.diff(tr["t_ns"]) > 0).all()
    again = simulate_trial("sponge", "indent", 0, seed=0, rate_hz=100, jitter=0.1)
    np.testing.assert_array_equal(tr["t_ns"], again["t_ns"])


def test_plan_keeps_trial_durations_at_any_rate():
    a, b = session_plan(1, 1, 0), session_plan(1, 1, 0, rate_hz=100)
    assert [p.end_ns - p.start_ns for p in a] == [p.end_ns - p.start_ns for p in b]
    assert [p.n_samples // 10 for p in a] == [p.n_samples for p in b]


@pytest.mark.parametrize("rate", [300, 3000, 0, 20000])
def test_a_rate_that_does_not_divide_the_loop_is_refused(rate):
    with pytest.raises(ValueError, match="rate_hz must be an integer dividing"):
        sampling(rate)
    with pytest.raises(ValueError, match="jitter must be"):
        simulate_trial("sponge", "tap", jitter=0.5)


def test_simulate_rate_writes_the_rate_it_declares(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    assert main(["simulate", "--out", str(out), "--objects", "1", "--trials", "1", "--jobs", "1",
                 "--rate", "250", "--jitter", "0.1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["samples"] == 27_000 // 4
    with open(out, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["streamosr"]["sample_rate_hz"] == "250"


@pytest.mark.parametrize(("args", "match"), [
    (["--rate", "300"], "--rate: the rate must be an integer dividing"),
    (["--jitter", "0.6"], "--jitter must be a fraction of the period"),
    (["--rate", "250", "--truth-csv", "t.csv"], "--rate and --jitter change the recording only"),
])
def test_simulate_rate_mistakes_are_one_line(tmp_path, capsys, args, match):
    code = main(["simulate", "--out", str(tmp_path / "x.mcap"), "--objects", "1", "--trials", "1", *args])
    assert code != 0 and match in capsys.readouterr().err
