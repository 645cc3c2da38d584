"""The recogniser service's rows: parsing a robot's published feature row, the source step that
holds them in order, and reading them back from results files (the replay).

A worker publishes one row per exploration on ``<root>/<robot>/out/features``: the JSON of
:class:`~streamosr_haptics.operators.messages.FeatureRow` (the ``streamosr.FeatureRow`` schema of
``operators/results_schemas.py``: object, repetition, the four properties, valid, reason, the
true properties when known, session), the robot in the key and the exploration's log time (its
last trial end) in the attachment. :func:`row_from_json` checks a payload against that schema
(``jsonschema``) and rebuilds the row.

>>> r = row_from_json({"object": "cup", "repetition": 0, "stiffness": 800.0, "viscosity": 4.0,
...                    "restitution": 0.5, "friction": None, "valid": True, "reason": "",
...                    "session": "arm-1-s0"}, log_time=7, where="streamosr/arm-1/out/features")
>>> r.object, r.t_ns, r.friction != r.friction   # null -> NaN
('cup', 7, True)
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from streamosr.errors import DataError
from streamosr.message import Message
from streamosr.operator import Param, Source
from streamosr_haptics.operators.messages import PROPERTIES, TOPIC, FeatureRow
from streamosr_haptics.workflows.service.order import OrderedRow, RowOrder

__all__ = ["FeatureFeed", "row_from_json", "rows_from_results"]

_validator: Any = None


def _schema_validator() -> Any:
    global _validator
    if _validator is None:
        import jsonschema

        # deferred: results_schemas loads scipy (~0.17 s); the CLI's parser imports this module
        from streamosr_haptics.operators.results_schemas import RESULTS_SCHEMAS

        schema = RESULTS_SCHEMAS[TOPIC["features"]]
        _validator = jsonschema.Draft202012Validator(schema)
    return _validator


def row_from_json(payload: Any, *, log_time: int, where: str) -> FeatureRow:
    """The :class:`FeatureRow` of one published row; :class:`DataError` names ``where`` and the field."""
    if not isinstance(payload, dict):
        raise DataError(f"{where}: expected a feature row (JSON object); got {type(payload).__name__}")
    err = next(iter(sorted(_schema_validator().iter_errors(payload), key=lambda e: list(e.path))), None)
    if err is not None:
        field = "/".join(str(p) for p in err.path) or "(row)"
        raise DataError(f"{where}: field {field}: {err.message} (schema streamosr.FeatureRow)")
    num = {k: (math.nan if payload[k] is None else float(payload[k])) for k in PROPERTIES}
    truth = {k: float(payload[f"true_{k}"]) for k in PROPERTIES if payload.get(f"true_{k}") is not None}
    return FeatureRow(str(payload["session"]), str(payload["object"]), int(payload["repetition"]), **num,
                      valid=bool(payload["valid"]), reason=str(payload["reason"]), truth=truth or None,
                      t_ns=int(log_time))


class FeatureFeed(Source):
    """The service's source step: every robot's feature rows, held in :class:`RowOrder` and emitted
    on ``/features`` in its order. It reads nothing itself: the recogniser service (or its replay)
    gives it rows (:meth:`add`), progress (:meth:`order`) and takes the released rows
    (:meth:`release`), which it feeds through the runner. Its snapshot is the order's state, so
    a restarted or standby service resumes the same sequence."""

    name = "feature-feed"
    params = {"idle_s": Param(float, 30.0, interval=(0.0, None),
                              doc="a live robot without progress for this long (wall s) stops holding "
                                  "other robots' rows back (0: never)"),
              "horizon_s": Param(float, 3600.0, interval=(0.0, None), open_low=True,
                                 doc="log time (s) behind the stream for which decided keys are kept "
                                     "(duplicates told apart); older rows are dropped as stale"),
              "linger_s": Param(float, 0.5, interval=(0.0, None),
                                doc="after a robot's pipeline token goes, its rows still hold others back for "
                                    "this long (wall s; a token's end can overtake the worker's last rows)")}

    def validate(self) -> None:
        self.order = RowOrder(self.idle_s, self.horizon_s, self.linger_s)
        self.fed = 0  # rows emitted so far: the next row's index in the gate (its n_live)

    def chunks(self) -> Iterator[list[Message]]:
        yield from ()

    def message(self, r: OrderedRow) -> Message:
        """The ``/features`` message of a released row (counted: :attr:`fed`)."""
        where = f"robot {r.robot}: feature row at log time {r.log_time}"
        msg = Message(TOPIC["features"], r.log_time, row_from_json(r.row, log_time=r.log_time, where=where))
        self.fed += 1
        return msg

    def position(self) -> dict[str, Any]:
        return {"fed": self.fed, "last": list(self.order.last) if self.order.last else None}

    def stats(self) -> dict[str, Any]:
        return {**self.order.counts, "pending": self.order.pending, "fed": self.fed}

    def snapshot(self) -> dict[str, Any]:
        return {"order": self.order.to_state(), "fed": self.fed}

    def restore(self, state: dict[str, Any]) -> None:
        self.order = RowOrder.from_state(state["order"])
        self.fed = int(state["fed"])


def rows_from_results(paths: list[str]) -> list[tuple[str, int, dict[str, Any]]]:
    """``(robot, log_time, row JSON)`` of every ``/features`` message in results MCAP files
    (``streamosr live --out``, the service's ``--out``): the robot from the channel's or the file's
    ``robot`` metadata. :class:`DataError` names a file without a robot."""
    from mcap.reader import make_reader

    out: list[tuple[str, int, dict[str, Any]]] = []
    for path in paths:
        if not Path(path).is_file():
            raise DataError(f"{path}: no such results file")
        with open(path, "rb") as f:
            reader = make_reader(f)
            meta: dict[str, str] = {}
            for m in reader.iter_metadata():
                meta.update(m.metadata)
            f.seek(0)
            reader = make_reader(f)
            for _, channel, m in reader.iter_messages(topics=[TOPIC["features"]], log_time_order=False):
                robot = channel.metadata.get("robot") or meta.get("robot")
                if not robot:
                    raise DataError(f"{path}: channel {channel.topic} has no robot (channel or file metadata "
                                    "'robot'); expected the results file of one robot")
                out.append((robot, int(m.log_time), json.loads(m.data)))
    return out
