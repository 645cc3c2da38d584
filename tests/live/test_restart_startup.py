"""A restarted worker's start: the training check is made once per training file (kept in the
state directory), not at every restart."""

from __future__ import annotations

import streamosr_haptics.workflows.live_worker as live_worker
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
