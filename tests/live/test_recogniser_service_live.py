"""The lab-wide recogniser live: two simulated robots, one worker (estimation only), one service.

Acceptance (issue 14, item 3): two robots touch the same novel object and get the same cluster
from the shared recogniser; what the service published equals its replay over the workers'
results files.
"""

from __future__ import annotations

import json

import pytest

from streamosr.io.payload import to_jsonable
from streamosr.io.zenoh.config import open_session
from streamosr_haptics.workflows.service.core import replay_service

from .conftest import wait_for
from .service_helpers import Results, cli, train_without  # noqa: F401 - cli is a fixture
from .test_live import finish

# the catalogue's 3rd object: novel to the recogniser (not in its training). Not the 2nd, the
# wooden block: on a --short session its hard indentation's viscosity may not converge (the row is
# then rejected, not decided), which is the estimator's call, not what this test is about
NOVEL = "rubber_ball"
#: the paper's clusterer with alpha = 1 (see below), in the service spec's recogniser step
ALPHA = "recognise.settings.clusterer_settings.alpha=1.0"
PAPER = 'recognise.method="paper"'  # (compared with the paper's model below)


@pytest.fixture(scope="module")
def train_without_novel(tmp_path_factory) -> str:
    return train_without(tmp_path_factory.mktemp("train") / "train.csv", (NOVEL,))


# exact: live and replay run the same operators on the same samples in the same per-robot order
@pytest.mark.exact
def test_two_robots_same_novel_object_same_cluster_and_replay_equal(router, tmp_path, train_without_novel, cli):  # noqa: F811
    ep = router[0]
    zc = ["--mode", "client", "--connect", ep]
    session = open_session(mode="client", connect=router)
    seen = Results(session)
    try:
        _two_robots(cli, session, seen, zc, tmp_path, train_without_novel)
    finally:
        seen.close()
        session.close()


def _two_robots(cli, session, seen, zc, tmp_path, train_without_novel) -> None:  # noqa: F811
    # alpha = 1: a cluster founded by one sample is centred on it (the paper's 0.4 pulls the centre
    # 60 % towards the regression's prediction, so even an identical second sample may found its own)
    service = cli("recogniser-service", "--train-features", train_without_novel, "--set", PAPER, "--set", ALPHA,
                  *zc, "--exit-when-done",
                  "--expect-robots", "2", "--json", "--state-dir", str(tmp_path / "state"), "--service-id", "svc-a")
    assert wait_for(lambda: any(r.ok is not None for r in session.liveliness().get(
        "streamosr/_recogniser/lab/active/*", timeout=0.5)), timeout_s=30)
    worker = cli("live", "--recogniser", "service", "--train-features", train_without_novel, *zc,
                 "--exit-when-done", "--expect-robots", "2", "--json", "--out", str(tmp_path / "res-{robot}.mcap"))
    # the same seed: both robots explore the same spots of the same objects (sponge, wooden block,
    # rubber ball), so the novel object gives both robots the same feature row
    sims = [cli("sim-robot", "--robot", robot, "--seed", "0", "--objects", "3", "--trials", "1", "--short",
                "--max-rate", "--wait-s", "30", *zc, "--json") for robot in ("arm-1", "arm-2")]
    published = [finish(sim) for sim in sims]
    served = finish(worker)
    summary = finish(service)
    assert sorted(served["robots"]) == ["arm-1", "arm-2"] and summary["robots"] == ["arm-1", "arm-2"]
    assert summary["role"] == "active" and summary["bad_rows"] == 0
    assert (summary["rows"]["late"], summary["rows"]["duplicates"], summary["rows"]["fed"]) == (0, 0, 6), \
        json.dumps({"service": summary, "worker": served, "sims": published})
    assert wait_for(lambda: len(seen.of("/decisions")) + len(seen.of("/recognition/rejected")) >= 6, timeout_s=5)
    novel = {robot: p for robot, _, _, p in seen.of("/decisions") if p["true_label"] == NOVEL}
    assert sorted(novel) == ["arm-1", "arm-2"], seen.of("/recognition/rejected")  # one decision per robot's exploration of it
    a, b = novel["arm-1"], novel["arm-2"]
    assert not a["known"] and not b["known"]
    assert a["label"] == b["label"] and a["label"].startswith("novel-")  # the same cluster
    first, second = sorted((a, b), key=lambda d: d["index"])
    assert second["index"] == first["index"] + 1  # one lab-wide stream: consecutive indices
    assert first["n_clusters"] == second["n_clusters"] == 1  # the second robot's row joined the first one's
    indices = sorted(p["index"] for _, t, _, p in seen.got if t in ("/decisions", "/recognition/rejected"))
    assert indices == list(range(6))  # every row of both robots decided once, in one sequence
    # the same feature stream replayed through the service gives the same results
    replayed = replay_service([str(tmp_path / f"res-{r}.mcap") for r in ("arm-1", "arm-2")],
                              train_features=train_without_novel, overrides=[PAPER, ALPHA])
    as_live = [[r, t, lt, to_jsonable(p)] for r, t, lt, p in replayed]
    assert len(as_live) == len(seen.got) >= 12
    assert sorted(map(json.dumps, as_live)) == sorted(json.dumps(list(g)) for g in seen.got)
    # and so does the command's replay path
    files = sum((["--replay", str(tmp_path / f"res-{r}.mcap")] for r in ("arm-1", "arm-2")), [])
    p = cli("recogniser-service", *files, "--train-features", train_without_novel, "--set", PAPER, "--set", ALPHA)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err[-2000:]
    lines = [json.loads(x) for x in out.splitlines()]
    assert sorted(json.dumps([x["robot"], x["topic"], x["log_time"], x["payload"]]) for x in lines) == \
        sorted(map(json.dumps, as_live))
    # and so does the recogniser's plain model, as evaluate runs it: fitted on the same training
    # rows, fed the same rows in the service's order (its decision indices)
    _the_model_decides_as_the_service(seen, files[1::2], train_without_novel)


def _the_model_decides_as_the_service(seen, files, train) -> None:
    import numpy as np

    from streamosr_haptics.operators.messages import PROPERTIES
    from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser
    from streamosr_haptics.operators.recognition.rows import load_training
    from streamosr_haptics.workflows.service.rows import rows_from_results

    rows = {(robot, t): row for robot, t, row in rows_from_results(files)}
    table = load_training(train, "model", ("stiffness", "viscosity"))
    model = OpenSetRecogniser(seed=0, clusterer_settings={"alpha": 1.0}).fit(table.X, table.labels)
    decided = sorted(((p["index"], robot, t, p) for robot, topic, t, p in seen.got if topic == "/decisions"),
                     key=lambda d: d[0])
    assert decided
    for _, robot, t, p in decided:
        step = model.learn_one(np.array([rows[robot, t][k] for k in PROPERTIES], float))
        assert (step.known, step.label, step.score) == (p["known"], p["label"], p["score"]), (robot, t)
