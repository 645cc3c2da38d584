"""streamosr.batch.broadcast: the same arrays scattered batch after batch stay available to every
batch's tasks (content-hashed keys lost them: experiment all failed with "lost dependencies")."""

from __future__ import annotations

import numpy as np
import pytest

from streamosr.batch import broadcast, dask_cluster

pytestmark = pytest.mark.slow  # a LocalCluster of 2 processes and a few hundred round trips


def _total(a: np.ndarray, b: np.ndarray) -> float:
    return float(a.sum() + b.sum())


def test_the_same_data_broadcast_again_and_again_is_never_lost():
    X, y = np.arange(1000.0), np.arange(10.0)
    with dask_cluster(2) as client:
        for _ in range(150):  # one batch of tasks after another over the same data, as experiment's sections
            data = broadcast(client, [X, y])
            futures = [client.submit(_total, data[0], data[1], pure=False) for _ in range(4)]
            assert [f.result(timeout=60) for f in futures] == [_total(X, y)] * 4
            del data, futures
