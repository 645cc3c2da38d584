"""The JSON schemas of the results topics (what ``mcap-sink`` writes for a replay or live run).

One fixed schema per topic, declared before anything is written, each with its own
name (its ``title``): a reader (Foxglove, ``jsonschema``, ``mcap``) sees the same
schema for every message of a topic. Fields that can be null (a NaN estimate, an
undefined accuracy, a trial without ground truth) are typed as such
(``{"type": ["number", "null"]}``). The engine's sink knows nothing of these: a
pipeline names this mapping in the sink's settings,
``schemas = "streamosr_haptics.operators.results_schemas:RESULTS_SCHEMAS"`` (pipelines/replay.toml).

>>> sorted(RESULTS_SCHEMAS)[:3]
['/decisions', '/estimate/indent', '/estimate/slide']
>>> RESULTS_SCHEMAS["/estimate/tap"]["title"]
'streamosr.TapEstimate'
>>> len({s["title"] for s in RESULTS_SCHEMAS.values()}) == len(RESULTS_SCHEMAS)  # one name per schema
True

The live view (``streamosr live --foxglove``, ``foxglove-sink``) serves the results topics
and three more, declared in :data:`LIVE_VIEW_SCHEMAS`: the force and position signals
(``/trial/samples``, a point every 10 ms of sensor time, made by :func:`sample_points`, the encoder
named in :data:`LIVE_VIEW_ENCODERS`) and the gate's routed rows (``/recognition/known``,
``/recognition/novel``, with their novelty score).

>>> sorted(set(LIVE_VIEW_SCHEMAS) - set(RESULTS_SCHEMAS))
['/recognition/known', '/recognition/novel', '/trial/samples']
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from streamosr_haptics.operators.estimators.indent import IndentEstimator
from streamosr_haptics.operators.estimators.slide import SlideEstimator
from streamosr_haptics.operators.estimators.tap import TapEstimator
from streamosr_haptics.operators.messages import PRIMITIVES, PROPERTIES, TOPIC, SampleBatch
from streamosr_haptics.operators.recognition.operators import RT

__all__ = ["LIVE_VIEW_ENCODERS", "LIVE_VIEW_SCHEMAS", "RESULTS_SCHEMAS", "sample_points"]

_DRAFT = "https://json-schema.org/draft/2020-12/schema"
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT_OR_NULL = {"type": ["integer", "null"]}
_BOOL_OR_NULL = {"type": ["boolean", "null"]}


def _object(title: str, description: str, props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    """A closed object schema: every field declared, ``required`` (default: all) present."""
    return {
        "$schema": _DRAFT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": list(props) if required is None else required,
        "additionalProperties": False,
    }


def _estimate(title: str, primitive: str, outputs: tuple[str, ...]) -> dict[str, Any]:
    per = {"type": "object", "properties": {k: _NUM_OR_NULL for k in outputs}, "additionalProperties": False}
    return _object(title, f"the {primitive} estimator's latest estimate and variance after one decoder batch", {
        "trial_id": _STR,
        "primitive": {"const": primitive},
        "object": _STR,
        "t_ns": _INT_OR_NULL,
        "n": _INT,
        "estimate": per,
        "variance": per,
    })


_TRUTH = {"oneOf": [{"type": "null"}, {"type": "object", "properties": {k: _NUM_OR_NULL for k in PROPERTIES},
                                      "required": list(PROPERTIES), "additionalProperties": False}]}

_TRIAL_END = _object("streamosr.TrialEnd", "a trial is over: its samples, validity and ground truth", {
    "trial_id": _STR,
    "session": _STR,
    "object": _STR,
    "primitive": {"enum": list(PRIMITIVES)},
    "repetition": _INT,
    "start_ns": _INT,
    "end_ns": _INT,
    "n_samples": _INT,
    "valid": _BOOL,
    "reasons": {"type": "array", "items": _STR},
    "truth": _TRUTH,
})

_ROW_FIELDS: dict[str, Any] = {
    "object": _STR,
    "repetition": _INT,
    **{k: _NUM_OR_NULL for k in PROPERTIES},
    "valid": _BOOL,
    "reason": _STR,
    **{f"true_{k}": _NUM_OR_NULL for k in PROPERTIES},
    "session": _STR,
}
_ROW_REQUIRED = ["object", "repetition", *PROPERTIES, "valid", "reason", "session"]

_FEATURES = _object("streamosr.FeatureRow", "one exploration as one feature row (true_* when the recording has "
                    "ground truth)", _ROW_FIELDS, _ROW_REQUIRED)

_REJECTED = _object(
    "streamosr.RejectedRow", "a feature row the recogniser does not use, with the reason",
    {"index": _INT, "role": _STR, **_ROW_FIELDS, "truth_known": _BOOL_OR_NULL, "known": _BOOL_OR_NULL,
     "score": _NUM_OR_NULL},
    ["index", "role", *_ROW_REQUIRED, "truth_known", "known", "score"],
)

_DECISION = _object(
    "streamosr.Decision", "the recogniser's answer for one feature row (probability of the label; "
    "n_clusters for a novel row)",
    {"index": _INT, "known": _BOOL, "label": _STR, "score": _NUM_OR_NULL, "true_label": _STR, "cluster": _INT,
     "truth_known": _BOOL_OR_NULL, "role": _STR, "repetition": _INT, "session": _STR,
     "probability": _NUM_OR_NULL, "n_clusters": _INT},
    ["index", "known", "label", "score", "true_label", "cluster", "truth_known", "role", "repetition", "session",
     "probability"],
)

_METRIC_FIELDS: dict[str, Any] = {
    "n": _INT,
    **{k: _NUM_OR_NULL for k in ("known_accuracy", "novel_accuracy", "overall_accuracy", "recognition_rate",
                                 "classifier_accuracy", "ari", "ari_truly_novel")},
    "n_routed": _INT,
    "n_removed": _INT,
}

_METRICS = _object(
    "streamosr.RunningMetrics", "open-set metrics after each decision (index -1: after outlier removal)",
    {"index": _INT, "after_outlier_removal": _BOOL, **_METRIC_FIELDS},
    ["index", *_METRIC_FIELDS],
)

_SUMMARY = _object("streamosr.RecognitionSummary", "the final open-set metrics of the run", _METRIC_FIELDS)

_OUTLIERS = _object("streamosr.Outliers", "the rows of the clusters removed as outliers at the end", {
    "indices": {"type": "array", "items": _INT},
    "objects": {"type": "array", "items": _STR},
    "tau_out": _INT,
    "clusters_kept": _INT,
})

#: topic -> JSON schema (its ``title`` is the schema name written to the MCAP file)
RESULTS_SCHEMAS: dict[str, dict[str, Any]] = {
    **{f"{TOPIC['estimate']}/{cls.primitive}": _estimate(title, cls.primitive, cls.outputs)
       for cls, title in ((TapEstimator, "streamosr.TapEstimate"), (IndentEstimator, "streamosr.IndentEstimate"),
                          (SlideEstimator, "streamosr.SlideEstimate"))},
    TOPIC["end"]: _TRIAL_END,
    TOPIC["features"]: _FEATURES,
    RT["rejected"]: _REJECTED,
    TOPIC["decisions"]: _DECISION,
    RT["outliers"]: _OUTLIERS,
    TOPIC["metrics"]: _METRICS,
    RT["summary"]: _SUMMARY,
}


# -- the live view (Foxglove): the results topics and three more ---------------------------

_ROUTED = _object(
    "streamosr.RoutedRow", "a feature row the novelty gate routed (known: to the classifier, else to the "
    "clusterer), with its score ln p(x|Y)",
    {"index": _INT, "role": _STR, **_ROW_FIELDS, "truth_known": _BOOL_OR_NULL, "known": _BOOL_OR_NULL,
     "score": _NUM_OR_NULL},
    ["index", "role", *_ROW_REQUIRED, "truth_known", "known", "score"],
)

_SAMPLE_POINT = _object(
    "streamosr.SamplePoint", "the last sample of a 10 ms window of the signals: force in N, position in m, "
    "at the sensor's stamp t_ns (the message's log time); n: the samples of its decoder batch", {
        "trial_id": _STR,
        "object": _STR,
        "primitive": {"enum": list(PRIMITIVES)},
        "n": _INT,
        "t_ns": _INT_OR_NULL,
        **{k: _NUM_OR_NULL for k in ("force_n", "force_t", "pos_n", "pos_t")},
    })


def sample_points(batch: SampleBatch, period_ns: int = 10_000_000) -> list[tuple[int, dict[str, Any]]]:
    """The plot points of a decoder batch (``/trial/samples`` in the live view): the last sample
    of each ``period_ns`` window of sensor time (10 ms: 100 Hz), as ``(log time, point)`` pairs.

    A handful of dictionaries per batch, never one per 1 kHz sample: a 10-sample live batch
    gives one or two points, a 1500-sample batch of a recording 150.

    >>> import numpy as np
    >>> from streamosr_haptics.operators.messages import TrialInfo
    >>> info = TrialInfo("s/cup/tap/0", "s", "cup", "tap", 0, 0)
    >>> t = np.arange(25) * 1_000_000                      # 25 ms at 1 kHz
    >>> pts = sample_points(SampleBatch(info, t, t / 1e6, np.zeros(25), np.zeros(25), np.zeros(25)))
    >>> [(lt, p["force_n"], p["n"]) for lt, p in pts]
    [(9000000, 9.0, 25), (19000000, 19.0, 25), (24000000, 24.0, 25)]
    """
    tr = batch.trial
    n = len(batch)
    if n == 0:
        return []
    bucket = np.asarray(batch.t_ns) // period_ns
    idx = np.append(np.flatnonzero(bucket[1:] != bucket[:-1]), n - 1)
    cols = {k: np.asarray(getattr(batch, k), float)[idx] for k in ("force_n", "force_t", "pos_n", "pos_t")}
    t = np.asarray(batch.t_ns)[idx]
    out = []
    for j in range(len(idx)):
        point: dict[str, Any] = {"trial_id": tr.trial_id, "object": tr.object, "primitive": tr.primitive, "n": n,
                                 "t_ns": int(t[j])}
        for k, col in cols.items():
            v = float(col[j])
            point[k] = v if math.isfinite(v) else None  # a NaN sample is null
        out.append((int(t[j]), point))
    return out


#: topic -> JSON schema of everything the live view serves (``foxglove-sink``'s ``schemas``)
LIVE_VIEW_SCHEMAS: dict[str, dict[str, Any]] = {
    **RESULTS_SCHEMAS,
    TOPIC["samples"]: _SAMPLE_POINT,
    RT["known"]: _ROUTED,
    RT["novel"]: _ROUTED,
}

#: topic -> the encoder of its payload in the live view (``foxglove-sink``'s ``encoders``)
LIVE_VIEW_ENCODERS = {TOPIC["samples"]: sample_points}
