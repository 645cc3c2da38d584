"""A replay's results MCAP validates: one fixed, declared schema per topic, one name per schema.

Every message of every topic is checked against the schema stored in the file
with ``jsonschema``; the file is read with ``mcap``. ``rosbags`` reads ROS 2
bags only (profile ``ros2``, ``ros2msg``/``ros2idl`` schemas, CDR messages): it
refuses a JSON-encoded MCAP at open, which the last test pins down.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from streamosr.errors import ConfigError
from streamosr.io.mcap.sink import McapSink
from streamosr.io.payload import to_jsonable
from streamosr.message import Message
from streamosr.operator import collect
from streamosr_haptics.operators.messages import FeatureRow
from streamosr_haptics.operators.results_schemas import RESULTS_SCHEMAS

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    from streamosr_haptics.workflows.commands.replay import replay

    out = tmp_path_factory.mktemp("results") / "results.mcap"
    replay([str(SAMPLE)], seed=1, known_classes=2, out=str(out), quiet=True)
    return out


def _read(path: Path) -> tuple[dict[str, tuple[str, str, bytes]], list[tuple[str, dict]]]:
    """(topic -> (schema name, schema encoding, schema bytes), [(topic, message)])."""
    channels: dict[str, set] = {}
    msgs = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert channel.message_encoding == "json"
            channels.setdefault(channel.topic, set()).add((schema.name, schema.encoding, schema.data))
            msgs.append((channel.topic, json.loads(message.data)))
    for topic, s in channels.items():
        assert len(s) == 1, f"{topic} has {len(s)} schemas"
    return {t: next(iter(s)) for t, s in channels.items()}, msgs


def _has_null(value) -> bool:
    if value is None:
        return True
    if isinstance(value, dict):
        return any(_has_null(v) for v in value.values())
    if isinstance(value, list):
        return any(_has_null(v) for v in value)
    return False


def test_every_topic_of_the_replay_spec_has_a_declared_schema():
    spec = tomllib.loads((ROOT / "pipelines" / "replay.toml").read_text())
    sink = spec["steps"]["results"]["settings"]
    assert sink["schemas"] == "streamosr_haptics.operators.results_schemas:RESULTS_SCHEMAS"
    assert set(sink["topics"]) == set(RESULTS_SCHEMAS)
    for schema in RESULTS_SCHEMAS.values():
        jsonschema.Draft202012Validator.check_schema(schema)


def test_every_message_validates_against_its_declared_schema(results):
    schemas, msgs = _read(results)
    assert {"/estimate/tap", "/estimate/indent", "/estimate/slide", "/trial/end", "/features", "/decisions",
            "/metrics", "/recognition/outliers", "/recognition/summary"} <= set(schemas)
    names: dict[str, bytes] = {}
    for topic, (name, encoding, data) in schemas.items():
        assert encoding == "jsonschema"
        declared = RESULTS_SCHEMAS[topic]
        assert name == declared["title"] and json.loads(data) == declared  # declared, not derived
        assert names.setdefault(name, data) == data  # one schema per name
    assert len(set(names)) == len(schemas)  # and one name per schema
    validators = {t: jsonschema.Draft202012Validator(json.loads(s[2])) for t, s in schemas.items()}
    nulls = 0
    for topic, m in msgs:
        errors = list(validators[topic].iter_errors(m))
        assert not errors, (topic, m, errors[0].message)
        nulls += _has_null(m)
    assert len(msgs) > 100 and nulls > 0  # nullable fields were exercised (e.g. the summary's ari)


def test_rejected_rows_and_nan_values_validate_too(tmp_path):
    from streamosr_haptics.operators.recognition.operators import OpenSetSplitOperator

    row = FeatureRow("s", "cup", 0, 800.0, math.nan, 0.5, 0.3, valid=False, reason="indent: no contact",
                     truth={"stiffness": 810.0, "viscosity": 4.0, "restitution": 0.5, "friction": 0.3})
    (rej,) = collect(OpenSetSplitOperator(), [Message("/features", 5, row)], flush=False)
    path = tmp_path / "r.mcap"
    sink = McapSink(path=str(path), schemas="streamosr_haptics.operators.results_schemas:RESULTS_SCHEMAS")
    collect(sink, [rej, Message("/features", 6, row)])
    sink.close()
    schemas, msgs = _read(path)
    assert schemas["/recognition/rejected"][0] == "streamosr.RejectedRow"
    for topic, m in msgs:
        jsonschema.validate(m, RESULTS_SCHEMAS[topic], cls=jsonschema.Draft202012Validator)
    assert msgs[1][1]["viscosity"] is None
    # a payload that drifts from its schema is caught
    bad = {**to_jsonable(row), "stiffness": "stiff"}
    with pytest.raises(jsonschema.ValidationError, match="'stiff' is not of type 'number', 'null'"):
        jsonschema.validate(bad, RESULTS_SCHEMAS["/features"], cls=jsonschema.Draft202012Validator)


def test_undeclared_topics_keep_a_derived_schema(tmp_path):
    path = tmp_path / "r.mcap"
    sink = McapSink(path=str(path), schemas="streamosr_haptics.operators.results_schemas:RESULTS_SCHEMAS")
    collect(sink, [Message("/other", 1, {"a": 1})])
    sink.close()
    schemas, _ = _read(path)
    assert schemas["/other"][0] == "streamosr.dict"


def test_bad_schemas_setting_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"setting 'schemas' must be 'module:attribute' .* \(no ':'\)"):
        McapSink(path="x.mcap", schemas="streamosr_haptics.operators.results_schemas")
    with pytest.raises(ConfigError, match="module 'streamosr_haptics.operators.results_schemas' has no 'NOPE'"):
        McapSink(path="x.mcap", schemas="streamosr_haptics.operators.results_schemas:NOPE")
    with pytest.raises(ConfigError, match="it is a tuple"):
        McapSink(path="x.mcap", schemas="streamosr_haptics.operators.messages:PROPERTIES")


def test_rosbags_refuses_a_json_mcap(results):
    """rosbags (0.11) opens MCAP storage only with the ros2 profile and ros2msg/ros2idl
    schemas; a results file (JSON messages) is not a ROS 2 bag, so it stops at open."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    with pytest.raises(ReaderError, match="Profile is not ros2"):
        Reader(results).open()


def test_live_results_use_the_same_schemas(results, tmp_path):
    from streamosr_haptics.workflows.live.command import results_recorder

    _, msgs = _read(results)
    rec = results_recorder(str(tmp_path / "live.mcap"), "arm-1")
    collect(rec, [Message(t, i, m) for i, (t, m) in enumerate(msgs)])
    rec.close()
    schemas, back = _read(tmp_path / "live.mcap")
    assert back == msgs
    for topic, (name, _, data) in schemas.items():
        assert name == RESULTS_SCHEMAS[topic]["title"] and json.loads(data) == RESULTS_SCHEMAS[topic]
