"""Spec parameters: ``[params]`` with defaults, ``${name}`` references, ``enabled``, ``--param``."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from streamosr.cli import main
from streamosr.errors import SpecError, UserError
from streamosr.pipeline import Pipeline

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"

SPEC = """
[params]
recordings = { default = ["rec.mcap"], doc = "recordings to read" }
out = "out.jsonl"
tag = "a"
every = { default = 3 }
flag = true
needed = { doc = "no default: required" }

[steps.source]
operator = "mcap-source"
settings = { paths = "${recordings}" }

[steps.out]
operator = "jsonl-sink"
inputs = ["source"]
enabled = "${flag}"
settings = { path = "run-${tag}-${every}.jsonl" }
"""


def _spec(tmp_path: Path, text: str = SPEC) -> Path:
    path = tmp_path / "p.toml"
    path.write_text(textwrap.dedent(text))
    return path


def test_a_whole_reference_keeps_the_type_and_a_default_path_is_the_specs(tmp_path):
    p = Pipeline.from_toml(_spec(tmp_path), params={"needed": 1})
    assert p.steps["source"].settings["paths"] == [str(tmp_path / "rec.mcap")]
    assert p.steps["out"].settings["path"] == str(tmp_path / "run-a-3.jsonl")
    assert list(p.parameters) == ["recordings", "out", "tag", "every", "flag", "needed"]
    assert p.parameters["needed"].required and p.parameters["recordings"].doc == "recordings to read"


def test_given_values_are_the_users_as_typed(tmp_path):
    p = Pipeline.from_toml(_spec(tmp_path), params={"needed": 1, "recordings": ["mine.mcap"], "tag": "b", "every": 7})
    assert p.steps["source"].settings["paths"] == ["mine.mcap"]
    assert p.steps["out"].settings["path"] == "run-b-7.jsonl"


def test_a_disabled_step_is_left_out(tmp_path):
    p = Pipeline.from_toml(_spec(tmp_path), params={"needed": 1, "flag": False})
    assert list(p.steps) == ["source"]


@pytest.mark.parametrize("params,match", [
    ({"needed": 1, "nope": 2}, r"p\.toml: parameter 'nope' is not declared \(parameters: recordings, out, tag, "),
    ({}, r"p\.toml: parameter 'needed' has no default: give it \(--param needed=VALUE\); no default: required"),
])
def test_an_unknown_or_missing_parameter_is_one_line(tmp_path, params, match):
    with pytest.raises(UserError, match=match):
        Pipeline.from_toml(_spec(tmp_path), params=params)


def test_a_reference_naming_no_parameter_says_where(tmp_path):
    path = _spec(tmp_path, SPEC.replace("run-${tag}", "run-${tga}"))
    with pytest.raises(UserError, match=r"p\.toml: step 'out': setting 'path': \$\{tga\} names no parameter "
                                        r"\(parameters: recordings, out"):
        Pipeline.from_toml(path, params={"needed": 1})


def test_a_list_inside_a_string_and_a_bad_params_table_are_errors(tmp_path):
    with pytest.raises(UserError, match=r"\$\{recordings\} inside a longer string must be a string or number"):
        Pipeline.from_toml(_spec(tmp_path, SPEC.replace("run-${tag}", "run-${recordings}")), params={"needed": 1})
    path = _spec(tmp_path, SPEC.replace('every = { default = 3 }', 'every = { default = 3, typo = 1 }'))
    with pytest.raises(SpecError, match="parameter 'every': unknown key 'typo'"):
        Pipeline.from_toml(path, params={"needed": 1}).build()


def test_set_overrides_apply_after_the_parameters(tmp_path):
    p = Pipeline.from_toml(_spec(tmp_path), ["out.path=x.jsonl"], params={"needed": 1})
    assert p.steps["out"].settings["path"] == "x.jsonl"


def test_run_param_and_help_params(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("STREAMOSR_NO_PROGRESS", "1")
    path = _spec(tmp_path)
    out = tmp_path / "o.jsonl"
    assert main(["run", str(path), "--param", f"recordings=['{SAMPLE}']", "--param", "needed=1",
                 "--param", "tag=z", "--set", f"out.path={out}"]) == 0
    assert out.stat().st_size > 0
    capsys.readouterr()
    assert main(["run", str(path), "--param", "needed=1", "--param", "nope=1"]) == 2
    assert capsys.readouterr().err == (f"streamosr: error: {path}: parameter 'nope' is not declared "
                                       "(parameters: recordings, out, tag, every, flag, needed)\n")
    assert main(["run", str(path), "--param", "needed"]) == 2
    assert "--param 'needed': expected NAME=VALUE" in capsys.readouterr().err
    assert main(["run", str(path), "--help-params"]) == 0
    text = capsys.readouterr().out
    assert "recordings       default [\"rec.mcap\"]\n" in text and "needed           required\n" in text
