"""Live streams over zenoh: a source, a sink, a publisher, sequence numbers and gaps.

This module is the package's front: the parts live in :mod:`~streamosr.io.zenoh.keys` (the key
layout and the attachment), :mod:`~streamosr.io.zenoh.publisher` (a robot's publisher),
:mod:`~streamosr.io.zenoh.hub` (one subscriber for many robots), :mod:`~streamosr.io.zenoh.source`
(``zenoh-source``) and :mod:`~streamosr.io.zenoh.sink` (``zenoh-sink``); the gap and silence
markers are :class:`streamosr.message.StreamGap` and :class:`streamosr.message.StreamSilence`.

Key-expression layout (one prefix per robot; ``root`` defaults to ``streamosr``)::

    <root>/<robot>/<kind>                 input a robot publishes (e.g. force, trial)
    <root>/<robot>/out/<topic path>       what a pipeline publishes back (JSON)
    <root>/<robot>/robot                  liveliness token of the robot's publisher
    <root>/<robot>/pipeline/<id>          liveliness token of a pipeline serving it
    <root>/_workers/<id>                  liveliness token of a pipeline serving a wildcard

``<robot>`` is one key chunk of letters, digits, ``_``, ``-`` and ``.``, not
starting with ``_``. A source selects robots with a key expression for that
chunk: ``*`` (all), ``arm-3``, ``lab-a-$*`` (every id starting ``lab-a-``); a
list of them subscribes to each.

Every put carries an attachment of 33 bytes (:func:`encode_attachment`,
little endian): version ``u8`` (1), publisher epoch ``u64`` (random per
publisher session), sequence ``u64`` (per key, from 0), log time ``i64`` (ns)
and publication wall-clock time ``i64`` (ns). The payload is exactly the
message bytes a recording holds; its zenoh encoding names the schema
(``application/cdr;streamosr_msgs/msg/ForceBatch``). So the source can hand
the pipeline the same :class:`~streamosr.records.RawRecord` payloads
the MCAP source emits, with the robot in the channel metadata (``robot``)
and, optionally, in the topic (``topic_format``).

Losslessness: publishers are reliable with blocking congestion control (zenoh's
default for puts drops when a queue is full). The source's zenoh callback puts
each sample on a bounded queue per robot and **blocks** when it is full, which
pushes back through zenoh to the publisher; the runner's bounded queue
(``backpressure = "block"``) does the same downstream. Whatever is still lost
(a publisher restarted, a link cut, a message without a valid attachment) is
detected from the sequence numbers, counted per robot and kind, and announced
downstream as a :class:`StreamGap` message; a robot that goes quiet (its
liveliness token gone, or nothing for ``silence_s``) is announced as a
:class:`StreamSilence` message, so a domain operator can flag what it touched.

>>> a = encode_attachment(7, 3, 1_000, 2_000)
>>> len(a), decode_attachment(a)
(33, Attachment(epoch=7, seq=3, log_time=1000, pub_ns=2000))
>>> check_robot_id("arm-3")
'arm-3'
>>> check_robot_id("a/b")
Traceback (most recent call last):
...
streamosr.errors.ConfigError: setting 'robot' must be one key chunk of letters, digits, '_', '-', '.' (not starting with '_'); got 'a/b' (str)
"""

from __future__ import annotations

from streamosr.io.zenoh.hub import ZenohHub, open_hub
from streamosr.io.zenoh.keys import (
    ATTACHMENT_SIZE,
    KEY_ROOT,
    Attachment,
    attachment_pub_ns,
    check_robot_expr,
    check_robot_id,
    command_key,
    decode_attachment,
    encode_attachment,
    input_key,
    output_key,
    pipeline_token_key,
    robot_token_key,
)
from streamosr.io.zenoh.publisher import RobotPublisher
from streamosr.io.zenoh.sink import ZenohSink
from streamosr.io.zenoh.source import ZenohSource
from streamosr.message import GAP_TOPIC, SILENCE_TOPIC, StreamGap, StreamSilence

__all__ = [
    "ATTACHMENT_SIZE",
    "Attachment",
    "GAP_TOPIC",
    "KEY_ROOT",
    "SILENCE_TOPIC",
    "RobotPublisher",
    "StreamGap",
    "StreamSilence",
    "ZenohHub",
    "ZenohSink",
    "ZenohSource",
    "attachment_pub_ns",
    "check_robot_expr",
    "check_robot_id",
    "command_key",
    "decode_attachment",
    "encode_attachment",
    "input_key",
    "open_hub",
    "output_key",
    "pipeline_token_key",
    "robot_token_key",
]
