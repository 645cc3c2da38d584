"""ROS 2 bags written by rosbags -> streamosr estimate: markers, auto trials, JointState, upside down."""

from __future__ import annotations

import shutil

import pytest

from streamosr.errors import UserError
from streamosr_haptics.workflows.commands.estimate import estimate
from tests.ros2.conftest import read_csv

PROFILES = __import__("pathlib").Path(__file__).resolve().parents[2] / "examples" / "profiles"


def _check(rows, truth, objects=("sponge", "ceramic_mug"), rel=1e-6):
    assert len(rows) == len(truth)
    for row, key in zip(rows, truth):
        assert row["valid"] == "True", row
        t = truth[key]
        # the bag's path gives what the estimators give on the same samples held in memory (the
        # estimators' own accuracy against the simulated world is docs/ESTIMATOR_ACCURACY.md's)
        for k in ("stiffness", "viscosity", "restitution", "friction"):
            assert float(row[k]) == pytest.approx(t[k], rel=rel, abs=1e-9), (key, k)


def test_estimate_from_bag_folder_with_no_profile(bags, truth, tmp_path):
    out = tmp_path / "f.csv"
    s = estimate([str(bags["markers"])], str(out), quiet=True)
    rows = read_csv(out)
    assert s["valid"] == 2
    assert [r["object"] for r in rows] == ["sponge", "ceramic_mug"]
    _check(rows, truth)
    # the .mcap file and the metadata.yaml are accepted as well
    mcap = next(bags["markers"].glob("*.mcap"))
    estimate([str(mcap)], str(tmp_path / "g.csv"), quiet=True)

    def but_input(rows: list[dict]) -> list[dict]:  # the input column names the path given
        return [{k: v for k, v in r.items() if k != "input"} for r in rows]

    assert but_input(read_csv(tmp_path / "g.csv")) == but_input(rows)
    assert {r["input"] for r in read_csv(tmp_path / "g.csv")} == {str(mcap)}
    estimate([str(bags["markers"] / "metadata.yaml")], str(tmp_path / "h.csv"), quiet=True)
    assert but_input(read_csv(tmp_path / "h.csv")) == but_input(rows)


def test_auto_trials_give_the_same_rows(bags, tmp_path):
    estimate([str(bags["markers"])], str(tmp_path / "m.csv"), quiet=True)
    estimate([str(bags["markers"])], str(tmp_path / "a.csv"), quiet=True, trials="auto")
    marked, auto = read_csv(tmp_path / "m.csv"), read_csv(tmp_path / "a.csv")
    assert len(auto) == len(marked)
    for a, m in zip(auto, marked):
        assert a["valid"] == "True"
        for k in ("stiffness", "viscosity", "restitution", "friction"):
            assert float(a[k]) == pytest.approx(float(m[k]), rel=0.02), k


def test_markers_required_but_missing(tmp_path, trials):
    from tests.ros2.bagmaker import write_bag

    bag = write_bag(tmp_path / "nomarkers", trials[:3], events=False)
    with pytest.raises(UserError, match=r"--trials markers: the robot has no trial topic"):
        estimate([str(bag)], str(tmp_path / "f.csv"), quiet=True, trials="markers")


def test_auto_trials_take_labels_from_intervals(bags, tmp_path):
    labels = tmp_path / "labels.csv"
    labels.write_text("start_s,end_s,object\n0,30,sponge\n30,61,ceramic_mug\n")
    estimate([str(bags["markers"])], str(tmp_path / "a.csv"), quiet=True, trials="auto", labels=str(labels))
    assert [(r["object"], r["repetition"]) for r in read_csv(tmp_path / "a.csv")] == [
        ("sponge", "0"), ("ceramic_mug", "0")]


def test_joint_state_and_upside_down_sensor_with_a_profile(bags, truth, tmp_path):
    prof = tmp_path / "p.toml"
    prof.write_text((PROFILES / "joint_state.toml").read_text()
                    + '\n[force]\nmounting = "upside_down"\n')
    estimate([str(bags["joints"])], str(tmp_path / "f.csv"), quiet=True, profile=str(prof))
    _check(read_csv(tmp_path / "f.csv"), truth)


def test_joint_state_without_a_profile_says_what_is_missing(bags, tmp_path):
    with pytest.raises(UserError, match=r"no geometry_msgs/msg/PoseStamped topic for position.*joint_states"):
        estimate([str(bags["joints"])], str(tmp_path / "f.csv"), quiet=True)


def test_two_wrench_topics_are_an_error_listing_them(tmp_path, trials):
    from tests.ros2.bagmaker import write_bag

    bag = write_bag(tmp_path / "two", trials[:1], second_wrench=True)
    with pytest.raises(UserError, match=r"2 geometry_msgs/msg/WrenchStamped topics could be the force: "
                                        r"/ft_sensor/wrench, /wrist/wrench"):
        estimate([str(bag)], str(tmp_path / "f.csv"), quiet=True)


def test_bad_profile_names_the_key(bags, tmp_path):
    prof = tmp_path / "p.toml"
    prof.write_text('[force]\nnormal = { sign = 2 }\n')
    with pytest.raises(UserError, match=r"p.toml: robot profile: force.normal.sign must be 1 or -1; got 2"):
        estimate([str(bags["markers"])], str(tmp_path / "f.csv"), quiet=True, profile=str(prof))
    prof.write_text('[force]\ntopc = "/x"\n')
    with pytest.raises(UserError, match=r"unknown key 'force.topc'"):
        estimate([str(bags["markers"])], str(tmp_path / "f.csv"), quiet=True, profile=str(prof))
    for typ in ("WrenchStamped", "geometry_msgs/WrenchStamped"):  # a ROS 1 habit, or the bare name
        prof.write_text(f'[position]\ntype = "{typ}"\n')
        with pytest.raises(UserError, match=rf"position.type must be a ROS message type, 'package/msg/Name' .*"
                                            rf"got '{typ}'"):
            estimate([str(bags["markers"])], str(tmp_path / "f.csv"), quiet=True, profile=str(prof))


def test_a_folder_that_is_not_a_bag(tmp_path):
    d = tmp_path / "empty"
    d.mkdir()
    (d / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: chunky\n"
                                     "  relative_file_paths: [a.db3]\n")
    with pytest.raises(UserError, match=r"storage .chunky. is not read \(MCAP and sqlite3 storage are\)"):
        estimate([str(d)], str(tmp_path / "f.csv"), quiet=True)
    shutil.rmtree(d)


def test_two_robots_in_one_bag(tmp_path, trials, truth):
    from tests.ros2.bagmaker import write_robots_bag

    sponge = [t for t in trials if t["object"] == "sponge"]
    mug = [dict(t, session="right") for t in trials if t["object"] == "ceramic_mug"]
    bag = write_robots_bag(tmp_path / "two", {"left": (sponge, {}), "right": (mug, {"events": False, "upside_down": True})})
    prof = tmp_path / "p.toml"
    prof.write_text(
        '[robots.left]\nforce = { topic = "/left/ft_sensor/wrench" }\nposition = { topic = "/left/tcp_pose" }\n'
        '[robots.right]\nsession = "right"\nobject = "ceramic_mug"\n'
        'force = { topic = "/right/ft_sensor/wrench", mounting = "upside_down" }\n'
        'position = { topic = "/right/tcp_pose" }\ntrials = { mode = "auto" }\n')
    estimate([str(bag)], str(tmp_path / "f.csv"), quiet=True, profile=str(prof))
    rows = sorted(read_csv(tmp_path / "f.csv"), key=lambda r: r["object"])
    assert [(r["object"], r["session"]) for r in rows] == [("ceramic_mug", "right"), ("sponge", "bag-0")]
    _check(rows[1:], {("sponge", 0): truth[("sponge", 0)]})  # trial events: exactly the same samples
    _check(rows[:1], {("ceramic_mug", 0): truth[("ceramic_mug", 0)]}, rel=0.02)  # trials found (auto)


def test_lost_force_messages_flag_the_trial_with_that_reason_only(tmp_path, trials):
    """Five WrenchStamped lost mid-indentation: the indent row is invalid for the gap, and the
    samples the decoder then withholds are not misread as a loss of contact."""
    from tests.ros2 import bagmaker

    one = [t for t in trials if t["object"] == trials[0]["object"] and t["repetition"] == 0]
    ind = next(t for t in one if t["primitive"] == "indent")
    mid = int(ind["t_ns"][len(ind["t_ns"]) // 2])
    bag = bagmaker.write_bag(tmp_path / "holes", one,
                             drop_wrench=frozenset(mid + 1_000_000 * k for k in range(5)))
    out = tmp_path / "f.csv"
    estimate([str(bag)], str(out), quiet=True)
    (row,) = read_csv(out)
    assert row["valid"] == "False"
    assert row["reason"].startswith("indent: gap in the force stream: 1 step(s) > 1.5 ms, the largest 6.000 ms")
    assert "no contact" not in row["reason"]


def test_model_matched_bag_gives_back_the_values_it_was_made_with(tmp_path):
    """A bag from the estimators' own contact laws (no file format adds error): both indentation
    methods are within the ROS 2 issue's bounds (stiffness 1 %, viscosity 5 %, restitution 0.03,
    friction 0.02); the dual filter without its smoother (``lag_samples = 0``) is biased low by
    1-2 % in stiffness on its own model (docs/ROS2.md, "Acceptance on synthesised bags")."""
    from tests.ros2 import bagmaker

    trials = bagmaker.model_session(["sponge", "ceramic_mug"], 1)
    truth = bagmaker.truth_rows(trials)
    bag = bagmaker.write_bag(tmp_path / "model", trials)
    for method, k_tol in (("cascade", 0.01), ("dual", 0.01)):
        out = tmp_path / f"{method}.csv"
        estimate([str(bag)], str(out), overrides=[f"indent.method={method}"], quiet=True)
        rows = read_csv(out)
        assert len(rows) == 2 and all(r["valid"] == "True" for r in rows)
        for r in rows:
            t = truth[(r["object"], int(r["repetition"]))]
            assert abs(float(r["stiffness"]) / t["stiffness"] - 1) < k_tol, (method, r)
            assert abs(float(r["viscosity"]) / t["viscosity"] - 1) < 0.05, (method, r)
            assert abs(float(r["restitution"]) - t["restitution"]) < 0.03, (method, r)
            assert abs(float(r["friction"]) - t["friction"]) < 0.02, (method, r)
    out = tmp_path / "unsmoothed.csv"
    estimate([str(bag)], str(out), overrides=["indent.lag_samples=0"], quiet=True)
    for r in read_csv(out):  # why the dual smooths: on the filtered state at once it reads k low
        t = truth[(r["object"], int(r["repetition"]))]
        assert -0.03 < float(r["stiffness"]) / t["stiffness"] - 1 < -0.005, r
