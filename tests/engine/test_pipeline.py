"""Spec loading and validation: one clear message per problem."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from streamosr import ConfigError, Pipeline, SpecError, UserError
from streamosr.pipeline import parse_override

H = "tests.engine.helpers"


def write(tmp_path, text: str):
    p = tmp_path / "spec.toml"
    p.write_text(textwrap.dedent(text))
    return p


def test_valid_spec_builds_in_topological_order(tmp_path):
    spec = write(tmp_path, f"""
        [pipeline]
        name = "t"
        [steps.sink]
        operator = "memory-sink"
        inputs = ["mid"]
        [steps.mid]
        operator = "passthrough"
        inputs = ["src"]
        [steps.src]
        operator = "{H}:Numbers"
        settings = {{ count = 4 }}
    """)
    built = Pipeline.from_toml(spec).build()
    assert built.order == ["src", "mid", "sink"]
    assert built.sources == ["src"]


@pytest.mark.parametrize(
    "body, expected",
    [
        ('[steps.a]\noperator = "nope"\n', r"step 'a': unknown operator 'nope'"),
        ('[steps.a]\noperator = "passthroug"\ninputs=["x"]\n', r"did you mean 'passthrough'"),
        (f'[steps.s]\noperator = "{H}:Numbers"\n[steps.a]\noperator = "passthrough"\ninputs = ["ghost"]\n',
         r"step 'a': input 'ghost' is not a step \(dangling input\)"),
        (f'[steps.s]\noperator = "{H}:Numbers"\n[steps.a]\noperator = "passthrough"\n',
         r"step 'a' \(passthrough\) is not a source and has no inputs \(missing input\)"),
        (f'[steps.s]\noperator = "{H}:Numbers"\ninputs = ["a"]\n[steps.a]\noperator = "passthrough"\ninputs=["s"]\n',
         r"is a source and takes no inputs"),
        ('[steps.a]\noperator = "passthrough"\ninputs = ["b"]\n[steps.b]\noperator = "passthrough"\ninputs = ["a"]\n',
         r"cycle between steps: (a -> b -> a|b -> a -> b)"),
        (f'[steps.s]\noperator = "{H}:Numbers"\nsettings = {{ count = -1 }}\n',
         r"step 's': setting 'count' must be an integer >= 0; got -1 \(int\)"),
        (f'[steps.s]\noperator = "{H}:Numbers"\nsettings = {{ count = "many" }}\n',
         r"step 's': setting 'count' must be an integer >= 0; got 'many' \(str\)"),
        (f'[steps.s]\noperator = "{H}:Numbers"\nsettings = {{ colour = 1 }}\n',
         r"step 's': setting 'colour' must be one of the known settings"),
        (f'[steps.s]\noperator = "{H}:Numbers"\non_error = "ignore"\n', r"on_error must be one of fail, skip"),
        (f'[steps.s]\noperator = "{H}:Numbers"\nsetings = {{}}\n', r"unknown key 'setings'"),
        ('[pipeline]\nname = "x"\n', r"the spec has no steps"),
        ('[steps.a]\noperator = "passthrough"\ninputs=["a"]\n', r"cycle between steps: a -> a"),
        ('[steps.a]\noperator = "no.such.module:X"\n', r"cannot import module 'no.such.module'"),
        ('[steps.a]\noperator = "streamosr.errors:UserError"\n', r"is not an Operator subclass"),
        (f'[steps.s]\noperator = "{H}:Numbers"\n[steps.dead_letter]\noperator = "passthrough"\ninputs=["s"]\n',
         r"reserved for the dead-letter output"),
        ('[steps.a]\noperator = "passthrough"\ninputs=["b"]\n[steps.b]\noperator = "passthrough"\ninputs=["a"]\n',
         r"the pipeline has no source step"),
    ],
)
def test_each_validation_error_is_named(tmp_path, body, expected):
    with pytest.raises(SpecError, match=expected):
        Pipeline.from_toml(write(tmp_path, body)).build()


def test_all_problems_reported_at_once(tmp_path):
    spec = write(tmp_path, f"""
        [steps.s]
        operator = "{H}:Numbers"
        settings = {{ count = -1 }}
        [steps.a]
        operator = "nope"
        inputs = ["s"]
        [steps.b]
        operator = "passthrough"
        inputs = ["ghost"]
    """)
    with pytest.raises(SpecError) as info:
        Pipeline.from_toml(spec).build()
    assert len(info.value.problems) == 3
    assert "3 problems" in str(info.value)
    assert str(spec) in str(info.value)


def test_invalid_toml_names_file(tmp_path):
    spec = write(tmp_path, "[steps.a\n")
    with pytest.raises(SpecError, match=r"spec.toml: invalid TOML"):
        Pipeline.from_toml(spec)


def test_missing_spec_file(tmp_path):
    with pytest.raises(UserError, match=r"nope.toml: pipeline spec not found"):
        Pipeline.from_toml(tmp_path / "nope.toml")


def test_overrides_apply_and_validate(tmp_path):
    spec = write(tmp_path, f'[steps.s]\noperator = "{H}:Numbers"\n')
    p = Pipeline.from_toml(spec, ["s.count=3"])
    assert p.steps["s"].settings == {"count": 3}
    with pytest.raises(UserError, match=r"no step 'x'"):
        Pipeline.from_toml(spec, ["x.count=3"])
    with pytest.raises(UserError, match=r"expected STEP.SETTING=VALUE"):
        parse_override("count=3")


def test_config_error_names_step_setting_expected_and_got():
    from tests.engine.helpers import Numbers

    with pytest.raises(ConfigError, match=r"step 'src': setting 'step' must be an integer >= 1; got 0 \(int\)"):
        Numbers.build("src", {"step": 0})


def test_python_api_builds_same_graph():
    from tests.engine.helpers import Numbers

    p = Pipeline("py").add("src", Numbers, count=2).add("out", "memory-sink", inputs=["src"])
    built = p.build()
    assert built.order == ["src", "out"]
    assert built.operators["src"].count == 2


# -- paths written in a spec are relative to it --------------------------------------------
def _spec(folder, body: str):
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "p.toml"
    path.write_text(body)
    return path


_PATHS = """
[pipeline]
name = "paths"
{base}
[steps.source]
operator = "mcap-source"
settings = {{ paths = ["data/a.mcap", "/abs/b.mcap", "-"] }}
[steps.out]
operator = "jsonl-sink"
inputs = ["source"]
settings = {{ path = "out.jsonl" }}
"""


def test_spec_paths_are_relative_to_the_spec(tmp_path, monkeypatch):
    spec = _spec(tmp_path / "app" / "pipelines", _PATHS.format(base=""))
    monkeypatch.chdir(tmp_path)  # anywhere but the spec's folder
    p = Pipeline.from_toml(spec)
    here = spec.parent.resolve()
    assert p.steps["source"].settings["paths"] == [str(here / "data/a.mcap"), "/abs/b.mcap", "-"]
    assert p.steps["out"].settings["path"] == str(here / "out.jsonl")
    # what the user types is theirs: relative to where they are
    p = Pipeline.from_toml(spec, ["out.path=mine.jsonl", 'source.paths=["x.mcap"]'])
    assert p.steps["out"].settings["path"] == "mine.jsonl" and p.steps["source"].settings["paths"] == ["x.mcap"]


def test_a_declared_base(tmp_path):
    spec = _spec(tmp_path / "app" / "pipelines", _PATHS.format(base='base = ".."'))
    p = Pipeline.from_toml(spec)
    assert p.steps["out"].settings["path"] == str((tmp_path / "app").resolve() / "out.jsonl")
    bad = _spec(tmp_path / "bad", _PATHS.format(base="base = 3"))
    with pytest.raises(SpecError, match=r"\[pipeline\] base must be a folder .*; got 3"):
        Pipeline.from_toml(bad).build()


def test_the_repository_example_runs_from_another_folder(tmp_path, monkeypatch):
    from streamosr.runner import Runner

    root = Path(__file__).resolve().parents[2]
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "e.jsonl"
    result = Runner(Pipeline.from_toml(root / "pipelines" / "example.toml", [f'out.path="{out}"']).build(),
                    handle_signals=False).run()
    assert result.stopped == "end" and out.stat().st_size > 0
