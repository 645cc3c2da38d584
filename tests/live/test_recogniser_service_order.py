"""The recogniser service without zenoh: its order rule, its state, its replay, its errors."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamosr.errors import DataError, UserError
from streamosr_haptics.workflows.service.core import ServiceCore, replay_service
from streamosr_haptics.workflows.service.order import RowOrder
from streamosr_haptics.workflows.service.rows import row_from_json

from .service_helpers import train_without
from .test_recogniser_service_standby import NOVEL, feature_rows


def _row(session="s", obj="cup", rep=0):
    return {"session": session, "object": obj, "repetition": rep}


def test_a_row_waits_for_every_live_robot_to_pass_its_log_time():
    o = RowOrder()
    for r in ("a", "b"):
        o.set_alive(r, True)
    assert o.add("a", 100, _row()) == "pending"
    o.mark("a", 150)
    assert o.release() == []  # b may still send an earlier row
    o.mark("b", 100)
    assert o.release() == []  # strictly past: b may still send a row at 100
    o.mark("b", 101)
    assert [r.log_time for r in o.release()] == [100]
    assert o.add("a", 100, _row()) == "duplicate"
    assert o.add("b", 90, _row("t")) == "late" and [r.robot for r in o.take_late()] == ["b"]
    assert o.counts["late"] == o.counts["duplicates"] == 1


def test_a_gone_robot_holds_nothing_back_and_expect_waits_for_the_fleet():
    o = RowOrder()
    o.set_alive("a", True)
    o.add("a", 5, _row())
    o.mark("a", 9)
    assert o.release(expect=2) == []  # the second robot's pipeline is not up yet
    o.set_alive("b", True)
    assert o.release(expect=2) == []
    o.set_alive("b", False)
    assert [r.log_time for r in o.release(expect=2)] == [5]


def test_a_gone_robots_rows_still_hold_others_back_for_linger_s():
    """A token's end can overtake the worker's last row: within linger_s of the token going (and of
    the robot's last message) the robot still holds later rows back, so its last row is not late."""
    o = RowOrder(linger_s=0.5)
    for r in "ab":
        o.set_alive(r, True, now=0.0)
    o.add("b", 50, _row(), now=0.0)
    o.mark("b", 60, now=0.0)
    o.set_alive("a", False, now=1.0)  # a's token went before its row at log time 40 arrived
    assert o.release(now=1.2) == [] and o.lingering(1.2)
    assert o.add("a", 40, _row(), now=1.3) == "pending"  # in time: not late
    assert o.release(now=1.5) == []  # 0.2 s after a's last message: it may still send more
    assert [r.log_time for r in o.release(now=1.8)] == [40, 50] and not o.lingering(1.8)
    assert o.counts["late"] == 0
    no_linger = RowOrder()  # without linger_s the same arrival order makes a's row late
    for r in "ab":
        no_linger.set_alive(r, True)
    no_linger.add("b", 50, _row())
    no_linger.mark("b", 60)
    no_linger.set_alive("a", False)
    assert len(no_linger.release(now=1.2)) == 1 and no_linger.add("a", 40, _row()) == "late"
    with pytest.raises(ValueError, match="linger_s"):
        RowOrder(linger_s=-1)


def test_an_idle_robot_stops_holding_rows_back_after_idle_s():
    o = RowOrder(idle_s=10.0)
    o.set_alive("a", True)
    o.set_alive("b", True)
    o.mark("b", 1, now=0.0)
    o.add("a", 50, _row(), now=0.0)
    o.mark("a", 60, now=0.0)
    assert o.release(now=5.0) == []
    assert len(o.release(now=10.0)) == 1 and o.counts["idle_releases"] == 1


# exact: live and replay run the same operators on the same samples in the same per-robot order
@pytest.mark.exact
@settings(max_examples=40, derandomize=True, deadline=None)
@given(st.permutations(list(range(12))), st.integers(1, 5))
def test_live_release_equals_the_replay_order_whatever_the_arrival_order(perm, step):
    """Rows of 3 robots, each robot's rows in its own order but interleaved at random with the
    others', watermarks after each row: the released order is the key order of a replay."""
    rows = [("abc"[i % 3], 10 * i, _row(rep=i)) for i in range(12)]
    per_robot = {r: [x for x in rows if x[0] == r] for r in "abc"}
    arrival, seen = [], {r: 0 for r in "abc"}
    for p in perm:  # the permutation picks which robot speaks next; each robot's own rows stay in order
        r = "abc"[p % 3]
        if seen[r] < len(per_robot[r]):
            arrival.append(per_robot[r][seen[r]])
            seen[r] += 1
    for r in "abc":
        arrival += per_robot[r][seen[r]:]
    o = RowOrder()
    for r in "abc":
        o.set_alive(r, True)
    out = []
    for i, (robot, t, row) in enumerate(arrival):
        o.add(robot, t, row)
        if i % step == 0:
            out += o.release()
    for r in "abc":
        o.set_alive(r, False)
    out += o.release()
    assert [(r.robot, r.log_time) for r in out] == [(r, t) for r, t, _ in sorted(rows, key=lambda x: x[1])]
    assert o.counts["late"] == 0


def test_the_order_state_round_trips_and_merges_a_standbys_view():
    o = RowOrder()
    o.set_alive("a", True)
    o.add("a", 1, _row(rep=1))
    o.add("a", 2, _row(rep=2))
    o.mark("a", 3)
    assert len(o.release()) == 2
    o.add("a", 4, _row(rep=4))
    back = RowOrder.from_state(json.loads(json.dumps(o.to_state())))
    assert back.to_state() == o.to_state()
    view = RowOrder()  # a standby saw rows 2 (decided by the active), 4 (pending there) and 5 (new)
    view.set_alive("a", True)
    for t in (2, 4, 5):
        view.add("a", t, _row(rep=t))
    view.mark("a", 9)
    back.merge(view)
    assert [r.log_time for r in back.release()] == [4, 5]


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_the_service_state_resumes_the_same_decisions(tmp_path):
    """Half the rows, save, a new service from the state file, the other half == one replay."""
    train = train_without(tmp_path / "train.csv", NOVEL)
    rows = feature_rows(16)
    whole = replay_service(rows, train_features=train)
    out: list = []
    first = ServiceCore(train_features=train, state_path=str(tmp_path / "s.npz"))
    first.start()
    for r in rows[:8]:
        first.feed.order.add(*r)
    first.decide(first.feed.order.release(final=True), lambda robot, m: out.append((robot, m.topic, m.log_time)))
    first.save()
    second = ServiceCore(train_features=train, state_path=str(tmp_path / "s.npz"))
    second.start()
    assert second.resumed and second.feed.fed == 8
    for r in rows[8:]:
        second.feed.order.add(*r)
    second.decide(second.feed.order.release(final=True), lambda robot, m: out.append((robot, m.topic, m.log_time)))
    assert out == [(r, t, lt) for r, t, lt, _ in whole]


def test_bad_rows_and_bad_setups_are_named():
    with pytest.raises(DataError, match=r"streamosr/arm-1/out/features: field friction: 'x' is not of type"):
        row_from_json({**_row(), "stiffness": 1.0, "viscosity": 1.0, "restitution": 0.5, "friction": "x",
                       "valid": True, "reason": ""}, log_time=1, where="streamosr/arm-1/out/features")
    with pytest.raises(DataError, match=r"field \(row\): 'valid' is a required property"):
        row_from_json({**_row(), "stiffness": 1.0, "viscosity": 1.0, "restitution": 0.5, "friction": 1.0,
                       "reason": ""}, log_time=1, where="k")
    with pytest.raises(DataError, match="expected a feature row"):
        row_from_json([1], log_time=1, where="k")
    with pytest.raises(UserError, match="needs --train-features"):
        ServiceCore(train_features=None)
    with pytest.raises(DataError, match="nowhere.mcap: no such results file"):
        replay_service(["nowhere.mcap"])
    with pytest.raises(ValueError, match="idle_s must be >= 0"):
        RowOrder(-1)


def test_a_bad_row_is_counted_and_skipped_not_decided(tmp_path):
    train = train_without(tmp_path / "train.csv", NOVEL)
    core = ServiceCore(train_features=train)
    core.start()
    core.feed.order.add("a", 1, {**_row(), "valid": "yes"})
    out: list = []
    assert core.decide(core.feed.order.release(final=True), lambda r, m: out.append(m)) == 0
    assert out == [] and core.bad_rows == 1 and "robot a: feature row at log time 1: field (row)" in core.errors[0]
    with pytest.raises(DataError, match="not a recogniser service state"):
        core.restore({"steps": {}})


def test_keys_are_kept_for_the_horizon_only_and_older_rows_are_stale():
    o = RowOrder(horizon_s=1e-6)  # 1000 ns of log time
    o.set_alive("a", True)
    for t in (100, 600, 1500, 3000):
        o.add("a", t, _row(rep=t))
    o.mark("a", 5000)
    assert [r.log_time for r in o.release()] == [100, 600, 1500, 3000]
    assert o.to_state()["released"] == [list(k) for k in sorted({(3000, "a", "s", "cup", 3000)})]
    assert o.add("a", 1000, _row(rep=1000)) == "stale" and o.counts["stale"] == 1
    assert o.add("a", 2500, _row(rep=2500)) == "late"
    standby = RowOrder(horizon_s=1e-6)  # never releases: its pending rows are cut to the window too
    for t in (100, 200, 5000):
        standby.add("a", t, _row(rep=t))
    standby.forget()
    assert standby.pending == 1 and standby.counts["stale"] == 2
