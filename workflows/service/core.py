"""The recogniser service's pipeline, driven through the Runner's push API: live and replay alike.

:class:`ServiceCore` builds ``pipelines/recogniser.toml`` (the ``rows`` source, then the
recogniser step of ``pipelines/live.toml``: open-set-recogniser, of the ``--method`` given, and
recognition-monitor) plus a ``collect`` memory-sink over every step, fits the recogniser from
the training features (or restores a saved state) and starts the runner with
``open_sources=False``. :meth:`ServiceCore.decide` feeds released rows one at a time; what
the steps emit for a row is that row's, published under its robot. The live service
(:mod:`~streamosr_haptics.workflows.service.command`) and :func:`replay_service` call the
same methods, so a replay of the same rows gives the same results.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from streamosr.errors import DataError, UserError
from streamosr.message import Message
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr.state import load_state, save_state
from streamosr_haptics.pipelines import spec_path
from streamosr_haptics.workflows.live.spec import fit_recogniser, train_or_drop
from streamosr_haptics.workflows.service.order import OrderedRow
from streamosr_haptics.workflows.service.rows import FeatureFeed, rows_from_results

__all__ = ["SERVICE_SPEC", "ServiceCore", "replay_service"]

SERVICE_SPEC = str(spec_path("recogniser"))

#: what a row's results are published as (``<root>/<robot>/out/<topic>``): the per-robot mode's topics
RESULT_TOPICS = ("/decisions", "/metrics", "/recognition/")

Publish = Callable[[str, Message], None]


def build_service(spec: str = SERVICE_SPEC, train_features: str | None = None,
                  overrides: list[str] | None = None) -> Any:
    """The service pipeline, built: its one ``feature-feed`` source and a ``collect`` memory-sink."""
    p = Pipeline.from_toml(spec, overrides or [])
    feeds = [s for s in p.steps.values() if s.operator in ("feature-feed", f"{FeatureFeed.__module__}:FeatureFeed")]
    if len(feeds) != 1 or any(not s.inputs and s.name != feeds[0].name for s in p.steps.values()):
        raise UserError(f"{spec}: the recogniser service needs exactly one source, a "
                        f"'{FeatureFeed.__module__}:FeatureFeed' step; found {len(feeds)} such step(s)"
                        + (" and other steps without inputs" if feeds else ""))
    if not train_or_drop(p, train_features):
        raise UserError(f"{spec}: the recogniser service needs --train-features (a features CSV to start from) "
                        "or train_features set on its recogniser steps")
    p.add("collect", "memory-sink", inputs=[s for s in p.steps if s != feeds[0].name])
    return p.build()


class ServiceCore:
    """One recogniser for every robot: feed rows in order, hand each row's results to ``publish``."""

    def __init__(self, spec: str = SERVICE_SPEC, *, train_features: str | None = None,
                 overrides: list[str] | None = None, state_path: str | None = None):
        self.built = build_service(spec, train_features, overrides)
        self.runner = Runner(self.built, handle_signals=False)
        self.feed_name = self.built.sources[0]
        self.feed: FeatureFeed = self.built.operators[self.feed_name]
        self.collect = self.built.operators["collect"]
        self.state_path = state_path
        self.bad_rows = 0
        self.errors: list[str] = []
        self.resumed = False

    def start(self, state: dict[str, Any] | None = None) -> None:
        """Restore ``state`` (else the state file, if any; else fit from the training features), start."""
        if state is None and self.state_path and Path(self.state_path).exists():
            state = load_state(self.state_path)
        if state is not None:
            self.restore(state)
        else:
            fit_recogniser(self.built)
        self.runner.start(open_sources=False)

    def restore(self, state: dict[str, Any]) -> None:
        steps = state.get("steps") if isinstance(state, dict) else None
        if not isinstance(steps, dict) or self.feed_name not in steps:
            raise DataError(f"{self.state_path or 'state'}: not a recogniser service state (no step "
                            f"{self.feed_name!r}; expected what `streamosr recogniser-service --state-dir` writes)")
        for name in self.built.order:
            if name != "collect" and steps.get(name):
                self.built.operators[name].restore(steps[name])
        self.resumed = True

    def decide(self, rows: list[OrderedRow], publish: Publish, *, silent_upto: int = -1) -> int:
        """Pass ``rows`` (in their order) through the recogniser; each row's results go to
        ``publish(robot, message)`` unless its index is ``<= silent_upto`` (already published by
        the service whose state this is: a standby replaying what it missed). Returns rows fed."""
        n = 0
        for r in rows:
            index = self.feed.fed
            try:
                msg = self.feed.message(r)
            except DataError as exc:
                self.bad_rows += 1
                self.errors = (self.errors + [str(exc)])[-5:]
                continue
            self.runner.feed(self.feed_name, [msg])
            n += 1
            outs, self.collect.messages = self.collect.messages, []
            if index > silent_upto:
                for m in outs:
                    publish(r.robot, m)
        return n

    def snapshot(self) -> dict[str, Any]:
        return self.runner.snapshot()

    def save(self) -> None:
        """Write the state atomically (``state_path``; nothing without one)."""
        if not self.state_path:
            return
        path = Path(self.state_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        save_state(tmp, self.snapshot())
        os.replace(tmp, path)

    def close(self) -> Any:
        """End the run without a final flush (a lab's stream has no end: no outlier removal)."""
        self.runner.stop("signal")
        return self.runner.finish()

    def stats(self) -> dict[str, Any]:
        out = {"rows": self.feed.stats(), "bad_rows": self.bad_rows, "errors": self.errors}
        for name in self.built.order:
            if name not in (self.feed_name, "collect"):
                out[name] = self.built.operators[name].stats()
        return out


def replay_service(rows: list[tuple[str, int, dict[str, Any]]] | list[str], *, train_features: str | None = None,
                   spec: str = SERVICE_SPEC, overrides: list[str] | None = None
                   ) -> list[tuple[str, str, int, Any]]:
    """The service over recorded rows: ``(robot, log_time, row JSON)`` tuples, or results MCAP files
    of several robots (their ``/features``). Every row is released in the order's key order, as
    live (late rows apart). Returns ``(robot, topic, log_time, payload)`` of every result.

    >>> from streamosr_haptics.simulator.truth import true_features, write_features_csv
    >>> import tempfile, os
    >>> train = os.path.join(tempfile.mkdtemp(), "t.csv")
    >>> _ = write_features_csv(true_features(4, 3, seed=1), train)
    >>> row = {"object": "tennis_ball", "repetition": 0, "stiffness": 4700.0, "viscosity": 15.9,
    ...        "restitution": 0.66, "friction": 0.85, "valid": True, "reason": "", "session": "s"}
    >>> out = replay_service([("arm-2", 20, row), ("arm-1", 10, row)], train_features=train)
    >>> [(r, t, p.index, p.label) for r, topic, t, p in out if topic == "/decisions"]  # not trained on
    [('arm-1', 10, 0, 'novel-0'), ('arm-2', 20, 1, 'novel-0')]
    """
    if rows and isinstance(rows[0], str):
        rows = rows_from_results(list(rows))  # type: ignore[arg-type]
    core = ServiceCore(spec, train_features=train_features, overrides=overrides)
    core.start()
    for robot, log_time, row in rows:  # type: ignore[misc]
        core.feed.order.add(robot, log_time, row)
    out: list[tuple[str, str, int, Any]] = []
    core.decide(core.feed.order.release(final=True), lambda robot, m: out.append((robot, m.topic, m.log_time,
                                                                                   m.payload)))
    core.close()
    return out
