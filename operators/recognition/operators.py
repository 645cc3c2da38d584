"""Pipeline operators of the recogniser: the one implementation of its decisions.

The steps live in ``split_op`` (``open-set-split``), ``gate_op`` (``novelty-gate``),
``decide_ops`` (``nb-classifier``, ``online-clusterer``) and ``monitor_op``
(``recognition-monitor``); what flows between them in ``rows``. This module
gathers them. :class:`~streamosr_haptics.operators.recogniser.open_set.OpenSetRecogniser`
chains the same steps in-process for the evaluation protocol, so replay, live
and ``evaluate`` / ``experiment`` decide with the same code.

The replay pipeline (``pipelines/replay.toml``) runs the paper's protocol on the
feature rows of a recording, with one ``open-set-recogniser`` step holding a whole
method's model (:mod:`~streamosr_haptics.operators.recognition.recogniser_op`; the
shipped specs' ``recognise``). With ``method = "paper"`` that step emits what the
paper's method part by part emits, the steps below::

    /features ─▶ open-set-split ─▶ novelty-gate ─┬▶ nb-classifier ──┬▶ recognition-monitor
                                                 └▶ online-clusterer ┘

- ``open-set-split`` buffers :class:`~streamosr_haptics.operators.messages.FeatureRow` messages; at
  end of stream it draws the known classes and the train / test rows exactly as
  :func:`~streamosr_haptics.operators.recogniser.protocol.splits` does (repetition ``repetition``
  of ``seed``) and emits the training rows on ``/recognition/train`` then the test
  rows, in stream order, on ``/recognition/test``. Emitted rows carry *virtual*
  log times 1 µs apart after the last input (their exploration time stays in
  the row's ``t_ns``). Invalid rows are forwarded on ``/recognition/rejected``
  and counted, never streamed.
- ``novelty-gate`` fits the feature scaler and the gate on the training rows (at
  the first test row), forwards the training rows with their scaled features
  ``z``, and routes each test row to ``/recognition/known`` or ``/recognition/novel``
  with its score ln p(x|Y).
- ``nb-classifier`` (training rows + known rows) and ``online-clusterer``
  (training rows + novel rows) emit one :class:`~streamosr_haptics.operators.messages.Decision` per
  row on ``/decisions``; at end of stream the clusterer removes outlier clusters
  and emits their samples on ``/recognition/outliers``.
- ``recognition-monitor`` emits the running metrics after every decision on
  ``/metrics`` and, at end of stream, the final metrics on ``/recognition/summary``.

For a live robot (no protocol split) set ``train_features`` of the gate, the
classifier and the clusterer to a features CSV: they train on all its valid rows
and decide every incoming ``/features`` row.

A resolved :class:`~streamosr_haptics.operators.recogniser.promotion.LabelCommand` on
``/recognition/label`` promotes a novel cluster to a known class: the gate learns
it, forwards the command and emits ``/recognition/promoted``; the classifier and
the clusterer apply the forwarded command (``labels.apply_label`` resolves and
applies one for a built pipeline).

Everything these operators hold round-trips through ``snapshot()`` / ``restore()``.
"""

from streamosr_haptics.operators.recognition.decide_ops import (
    NBClassifierOperator,
    OnlineClustererOperator,
)
from streamosr_haptics.operators.recognition.gate_op import NoveltyGateOperator
from streamosr_haptics.operators.recognition.monitor_op import RecognitionMonitorOperator
from streamosr_haptics.operators.recognition.rows import (
    CURVE_KEYS,
    RT,
    RecognitionRow,
    novel_label,
    row_from_state,
    row_to_state,
)
from streamosr_haptics.operators.recognition.split_op import (
    OpenSetSplitOperator,
    auto_known_classes,
)

__all__ = [
    "CURVE_KEYS",
    "NBClassifierOperator",
    "OnlineClustererOperator",
    "NoveltyGateOperator",
    "RecognitionMonitorOperator",
    "RT",
    "RecognitionRow",
    "OpenSetSplitOperator",
    "auto_known_classes",
    "novel_label",
    "row_from_state",
    "row_to_state",
]
