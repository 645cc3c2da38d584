"""A restarted worker's start: the training check is made once per training file (kept in the
state directory), not at every restart."""

from __future__ import annotations

import streamosr_haptics.workflows.live.worker as live_worker
from streamosr_haptics.simulator.truth import true_features, write_features_csv


def test_the_training_check_is_kept_in_the_state_dir_and_redone_when_the_file_changes(tmp_path, monkeypatch):
    train = tmp_path / "train.csv"
    write_features_csv(true_features(4, 3, seed=5), train)
    calls: list[str] = []
    real = live_worker.check_training

    def counted(path, *a, **k):
        calls.append(path)
        return real(path, *a, **k)

    monkeypatch.setattr(live_worker, "check_training", counted)
    state = tmp_path / "state"
    first = live_worker.Worker(train_features=str(train), state_dir=str(state))
    again = live_worker.Worker(train_features=str(train), state_dir=str(state))  # a restart
    assert len(calls) == 1 and again.training_warnings == first.training_warnings
    live_worker.Worker(train_features=str(train))  # no state directory: checked every time
    assert len(calls) == 2
    write_features_csv(true_features(5, 3, seed=6), train)  # another training file: checked again
    live_worker.Worker(train_features=str(train), state_dir=str(state))
    assert len(calls) == 3


def test_every_step_is_warmed_up_before_the_worker_subscribes(tmp_path, monkeypatch):
    """On a fresh install the estimators' numba kernels compile for 10-20 s; a worker doing it at
    its first robot's first message held the dispatcher up while the data filled its queue (and
    zenoh closed the router's blocked link): it compiles them before it opens its session."""
    from streamosr_haptics.operators.estimators import operators as est_ops

    said: list[str] = []
    real = est_ops._EstimatorOperator.warm_up

    def warm(self):
        said.append(f"warm {self.step_name}")
        real(self)

    class Stop(Exception):
        pass

    def no_session(*a, **k):
        said.append("session")
        raise Stop

    monkeypatch.setattr(est_ops._EstimatorOperator, "warm_up", warm)
    monkeypatch.setattr(live_worker, "open_session", no_session)
    w = live_worker.Worker(session={"mode": "peer", "listen": [], "connect": []})
    try:
        w.run()
    except Stop:
        pass
    assert said == ["warm tap", "warm indent", "warm slide", "session"]
    assert w.warm_up_s > 0


def test_a_worker_stopped_during_its_warm_up_opens_no_session(monkeypatch):
    """SIGINT / SIGTERM while numba compiles (it finishes first): the worker ends at once after
    it, with no session opened and nothing served."""
    opened: list[bool] = []
    monkeypatch.setattr(live_worker, "open_session", lambda *a, **k: opened.append(True))
    w = live_worker.Worker(session={"mode": "peer", "listen": [], "connect": []})
    real = w.warm_up

    def stopped_meanwhile() -> float:
        w.stop()  # as the CLI's signal handler does
        return real()

    monkeypatch.setattr(w, "warm_up", stopped_meanwhile)
    summary = w.run()
    assert opened == [] and summary["robots"] == {} and summary["warm_up_s"] > 0
