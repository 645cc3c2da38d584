"""The Pipeline's rewrites (configure, replace, insert_before, remove, expand) and the spec that runs
(to_dict / to_toml): what commands do to a spec is recorded and can be written back as a spec."""

from __future__ import annotations

import tomllib

import pytest

from streamosr.builtins import PassThroughOperator
from streamosr.errors import UserError
from streamosr.pipeline import Pipeline, Step


def _graph() -> Pipeline:
    return (Pipeline("g").add("src", "mcap-source", paths=["a.mcap"])
            .add("dec", "passthrough", inputs=["src"]).add("out", "jsonl-sink", inputs=["dec"], path="o.jsonl"))


def test_each_rewrite_names_a_missing_step():
    p = _graph()
    for call, word in ((lambda: p.configure("nope", x=1), "configure"),
                       (lambda: p.replace("nope", "passthrough"), "replace"),
                       (lambda: p.insert_before("nope", "t", "passthrough"), "insert"),
                       (lambda: p.remove("dec", "nope"), "remove"),
                       (lambda: p.expand("nope", [], []), "expand")):
        with pytest.raises(UserError, match=rf"{word}.*no step 'nope' \(steps: src, dec, out\)"):
            call()
    assert list(p.steps) == ["src", "dec", "out"] and p.rewrites == []  # a refused rewrite changes nothing


def test_expand_refuses_outputs_that_are_not_its_steps():
    with pytest.raises(ValueError, match=r"outputs \['x'\] are not among its steps"):
        _graph().expand("dec", [Step("d1", "passthrough", inputs=["src"])], outputs=["x"])


def test_a_rewritten_pipeline_written_back_is_the_same_pipeline(tmp_path):
    p = _graph()
    p.insert_before("dec", "trials", "passthrough", on_error="skip")
    p.expand("dec", [Step("d1", "passthrough", inputs=["trials"]), Step("d2", "passthrough", inputs=["trials"])],
             outputs=["d1", "d2"])
    p.configure("out", keep=True, topics=("/a", "/b"))
    p.replace("src", "mcap-source", paths=["b.mcap"], strict=None)  # None: left out (the default)
    assert p.rewrites == ["trials (passthrough) before dec", "dec: expanded into d1, d2",
                          "out: topics = ('/a', '/b')", "src: mcap-source -> mcap-source"]
    text = p.to_toml(base=tmp_path)
    assert text.splitlines()[1] == "#   trials (passthrough) before dec"
    doc = tomllib.loads(text)
    assert doc["pipeline"] == {"name": "g", "base": str(tmp_path)}
    assert doc["steps"]["trials"] == {"operator": "passthrough", "inputs": ["src"], "on_error": "skip"}
    assert doc["steps"]["out"]["inputs"] == ["d1", "d2"]
    assert doc["steps"]["out"]["settings"] == {"path": "o.jsonl", "topics": ["/a", "/b"]}
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    again = Pipeline.from_toml(spec)
    assert again.steps["src"].settings == {"paths": [str(tmp_path / "b.mcap")]}  # relative to base
    assert {k: (s.operator, s.inputs, s.on_error) for k, s in again.steps.items()} == \
        {k: (s.operator, s.inputs, s.on_error) for k, s in p.steps.items()}
    assert again.problems() == []


def test_an_operator_given_as_a_class_is_written_as_its_path():
    p = Pipeline("c").add("src", "mcap-source").add("x", PassThroughOperator, inputs=["src"])
    assert p.to_dict()["steps"]["x"]["operator"] == "streamosr.builtins:PassThroughOperator"


def test_a_setting_toml_cannot_hold_names_the_step_and_setting():
    p = Pipeline("c").add("src", "mcap-source", paths=[object()])
    with pytest.raises(UserError, match=r"step 'src': setting 'paths': object .* cannot be written in a spec"):
        p.to_dict()
