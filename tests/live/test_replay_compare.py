"""``differences_from_replay``: a worker's results against the replay of its recording."""

from __future__ import annotations

from streamosr_haptics.workflows.live.spec import differences_from_replay


def est(t: int, n: int, k: float, trial: str = "a", topic: str = "/estimate/indent") -> tuple[str, int, dict]:
    return topic, t, {"trial_id": trial, "t_ns": t, "n": n, "estimate": {"k": k}}


REPLAYED = [est(10, 10, 1.0), est(20, 10, 2.0), ("/trial/end", 25, {"trial_id": "a"}),
            est(40, 10, 4.0, "b", "/estimate/slide"), est(50, 10, 5.0, "b", "/estimate/slide"),
            ("/decisions", 60, {"label": "mug"})]


def test_the_same_results_agree_and_coarser_running_estimates_too():
    assert differences_from_replay(REPLAYED, REPLAYED) == []
    coarse = [est(20, 20, 2.0), REPLAYED[2], est(50, 20, 5.0, "b", "/estimate/slide"), REPLAYED[-1]]
    assert differences_from_replay(coarse, REPLAYED) == []


def test_a_missing_or_changed_result_is_named():
    (got,) = differences_from_replay(REPLAYED[:-1], REPLAYED)
    assert got.startswith("result 1 (not a running estimate): none where the replay has ('/decisions', 60")
    changed = [*REPLAYED[:-1], ("/decisions", 60, {"label": "cup"})]
    assert "{'label': 'cup'}" in differences_from_replay(changed, REPLAYED)[0]


def test_an_estimate_that_counts_other_samples_or_has_no_replayed_twin_is_named():
    wrong_n = [est(20, 10, 2.0), *REPLAYED[2:]]  # says 10 samples where the replay's two cover 20
    assert differences_from_replay(wrong_n, REPLAYED) == [
        "/estimate/indent at 20: {'trial_id': 'a', 't_ns': 20, 'n': 10, 'estimate': {'k': 2.0}} where the replay "
        "has {'trial_id': 'a', 't_ns': 20, 'n': 10, 'estimate': {'k': 2.0}} (n: 10 of 20)"]
    stray = [*REPLAYED[:2], est(21, 1, 2.1), *REPLAYED[2:]]
    assert differences_from_replay(stray, REPLAYED) == [
        "/estimate/indent at 21: {'trial_id': 'a', 't_ns': 21, 'n': 1, 'estimate': {'k': 2.1}} has no replayed "
        "estimate at that time"]
    short = [REPLAYED[0], *REPLAYED[2:]]  # the worker's last estimate of trial a is missing
    assert differences_from_replay(short, REPLAYED) == [
        "/estimate/indent: the replay has 1 estimate(s) after the worker's last"]


def test_a_trial_whose_estimates_the_worker_did_not_publish_is_named():
    two = [est(10, 10, 1.0), est(20, 10, 2.0), est(40, 10, 4.0, "b"), est(50, 10, 5.0, "b")]
    (got,) = differences_from_replay([est(40, 10, 4.0, "b"), est(50, 10, 5.0, "b")], two)
    assert got == "/estimate/indent at 10: the replay's estimate of trial 'a' is not covered by the worker's " \
                  "(next: 'b' at 40)"
    # the last estimates of a trial missing: named as such, not counted into the next trial's
    (got,) = differences_from_replay([est(10, 10, 1.0), est(50, 20, 5.0, "b")], two)
    assert got.startswith("/estimate/indent at 20: the replay's estimate of trial 'a' is not covered")


def test_a_tap_trial_cut_where_a_worker_behind_cut_it_agrees():
    """The CI failure of 2026-12-24: a worker behind took a tap trial's last sample with the batch
    before it (one estimate of 501 samples where the replay has 500, then 1): a running estimate
    like the others, compared at its stamp and by the samples it covers."""
    replayed = [est(999, 500, 0.2, "t", "/estimate/tap"), est(1499, 500, 0.17, "t", "/estimate/tap"),
                est(1500, 1, 0.166, "t", "/estimate/tap"), ("/trial/end", 1500, {"trial_id": "t"})]
    live = [replayed[0], est(1500, 501, 0.166, "t", "/estimate/tap"), replayed[-1]]
    assert differences_from_replay(live, replayed) == []
    wrong = [replayed[0], est(1500, 501, 0.2, "t", "/estimate/tap"), replayed[-1]]
    assert differences_from_replay(wrong, replayed)[0].startswith("/estimate/tap at 1500:")
