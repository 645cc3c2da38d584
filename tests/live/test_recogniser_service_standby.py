"""A standby recogniser service takes over when the active one is killed (SIGKILL).

Feature rows of two robots come from a plain zenoh publisher (as a worker publishes them:
JSON on ``streamosr/<robot>/out/features``, the log time in the attachment), with trial ends as
progress and a pipeline liveliness token per robot. The active service decides the first rows,
is killed, more rows are published, and the standby (same ``--state-dir``) must decide each of
them exactly once; what both published together equals a replay of the whole feature stream.
"""

from __future__ import annotations

import json
import os
import signal

import pytest

from streamosr.io.payload import to_jsonable
from streamosr.io.zenoh.config import open_session
from streamosr.io.zenoh.keys import encode_attachment
from streamosr_haptics.workflows.service.core import replay_service

from .conftest import wait_for
from .service_helpers import Results, cli, train_without  # noqa: F401 - cli is a fixture

NOVEL = ("rubber_ball", "foam_block")  # rows 6-8 (before the kill) and 12-14 (after): novel
ROBOTS = ("r-1", "r-2")


def feature_rows(n: int) -> list[tuple[str, int, dict]]:
    """``n`` rows (robot, log time, row JSON) of the simulator's true features, robots alternating."""
    from streamosr_haptics.simulator.truth import true_features

    truth = true_features(8, 3, seed=7)
    out = []
    for i in range(n):
        t = truth[i % len(truth)]
        row = {"object": t["object"], "repetition": i // len(truth), "valid": True, "reason": "",
               **{k: t[k] for k in ("stiffness", "viscosity", "restitution", "friction")},
               "session": f"{ROBOTS[i % 2]}-s7"}
        out.append((ROBOTS[i % 2], 1_000_000_000 * (i + 1), row))
    return out


def publish(session, rows, seq: list[int]) -> None:
    """Each row, then a trial end of every robot just after it (their progress)."""
    for robot, t, row in rows:
        seq[0] += 1
        session.put(f"streamosr/{robot}/out/features", json.dumps(row), attachment=encode_attachment(1, seq[0], t, 0))
        for r in ROBOTS:
            seq[0] += 1
            session.put(f"streamosr/{r}/out/trial/end", b"{}", attachment=encode_attachment(1, seq[0], t + 1, 0))


@pytest.mark.parametrize("method", [None, "paper"])  # the default (bayes) and the paper's
def test_standby_takes_over_after_sigkill_nothing_lost_nor_duplicated(router, tmp_path, cli, method):  # noqa: F811
    ep = router[0]
    train = train_without(tmp_path / "train.csv", NOVEL)
    session = open_session(mode="client", connect=router)
    seen = Results(session)
    tokens = [session.liveliness().declare_token(f"streamosr/{r}/pipeline/test") for r in ROBOTS]
    common = ["--train-features", train, "--mode", "client", "--connect", ep, "--state-dir", str(tmp_path / "state"),
              "--exit-when-done", "--expect-robots", "2", "--json", *(["--method", method] if method else [])]

    def role(which: str, sid: str) -> bool:
        return any(r.ok is not None for r in session.liveliness().get(
            f"streamosr/_recogniser/lab/{which}/{sid}", timeout=0.5))

    def decided() -> list[int]:
        return sorted(p["index"] for _, _, _, p in seen.of("/decisions", "/recognition/rejected"))

    try:
        active = cli("recogniser-service", *common, "--service-id", "svc-a")
        assert wait_for(lambda: role("active", "svc-a"), timeout_s=30)
        # the standby at a lower priority (the host's nice value; raising one needs no privilege)
        standby_nice = min(19, os.getpriority(os.PRIO_PROCESS, 0) + 1)
        standby = cli("recogniser-service", *common, "--service-id", "svc-b", nice=standby_nice)
        assert wait_for(lambda: role("standby", "svc-b") or standby.poll() is not None, timeout_s=30)
        assert standby.poll() is None, standby.communicate()[1][-3000:]
        assert role("standby", "svc-b") and not role("active", "svc-b")
        rows = feature_rows(20)
        seq = [0]
        publish(session, rows[:10], seq)
        assert wait_for(lambda: decided() == list(range(10)), timeout_s=20), decided()
        # the active saves its state after it publishes a decision: killed in between, it leaves none
        # and the standby starts from the training features (not what this test is about)
        assert wait_for(lambda: (tmp_path / "state" / "recogniser-lab.npz").exists(), timeout_s=10)
        active.send_signal(signal.SIGKILL)
        active.communicate(timeout=10)
        publish(session, rows[10:], seq)  # published after the kill
        assert wait_for(lambda: role("active", "svc-b"), timeout_s=20)
        assert wait_for(lambda: len(decided()) >= 20, timeout_s=20), decided()
        # a label command to the service that took over: the shared recogniser learns the class of
        # the cluster the foam block's first row after the kill went to
        foam = next(p for _, _, lt, p in seen.of("/decisions") if lt == rows[12][1])
        assert not foam["known"], foam
        session.put("streamosr/r-1/cmd/label", json.dumps({"cluster": foam["cluster"], "name": "foam"}))
        assert wait_for(lambda: seen.of("/recognition/promoted"), timeout_s=10), seen.of("/recognition/label-rejected")
        robot, _, _, promoted = seen.of("/recognition/promoted")[0]
        assert robot == "r-1" and promoted["name"] == "foam" and promoted["new_class"]
        for t in tokens:
            t.undeclare()
        out, err = standby.communicate(timeout=30)
        assert standby.returncode == 0, err[-3000:]
        summary = json.loads(out)
        assert summary["role"] == "active" and summary["takeovers"] == 1 and summary["resumed"]
        assert summary["nice"] == standby_nice
        assert decided() == list(range(20))  # every row decided once: none lost, none twice
        after = {t for _, t, _ in rows[10:]}
        results_after = [g for g in seen.of("/decisions", "/recognition/rejected") if g[2] in after]
        assert sorted(g[2] for g in results_after) == sorted(after)
        # the two services together published exactly what one replay of the whole stream gives
        replayed = [[r, t, lt, to_jsonable(p)] for r, t, lt, p in replay_service(
            rows, train_features=train, overrides=[f"recognise.method={method}"] if method else None)]
        streamed = [g for g in seen.got if not g[1].startswith(("/recognition/promoted", "/recognition/label"))]
        assert sorted(map(json.dumps, replayed)) == sorted(json.dumps(list(g)) for g in streamed)
        labels = {lt: p["label"] for _, _, lt, p in seen.of("/decisions")}
        if method == "paper":
            # the clusters founded before the kill are in the state the standby took over: the foam
            # block's rows after the kill get the next cluster id, and two of them share it
            assert [labels[rows[i][1]] for i in (6, 7, 8)] == ["novel-0", "novel-1", "novel-2"]
            assert labels[rows[12][1]] == labels[rows[14][1]] == "novel-3"
    finally:
        seen.close()
        session.close()
