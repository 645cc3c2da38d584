"""Every shipped spec in pipelines/ runs with ``streamosr run SPEC --param ...`` on small inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from streamosr.cli import main
from streamosr.pipeline import Pipeline

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = str(ROOT / "recordings" / "sample.mcap")
SPECS = sorted(p.stem for p in (ROOT / "pipelines").glob("*.toml"))


def _params(name: str, tmp_path: Path) -> list[str]:
    """The ``--param`` options each shipped spec is run with here."""
    if name == "ros2_estimate":
        from tests.ros2.bagmaker import session, write_bag

        bag = write_bag(tmp_path / "bag", session(["sponge"], 1), events=True)
        return [f"bags=['{bag}']", f"out={tmp_path / 'out.csv'}"]
    if name == "live":  # a session of its own (no router, no scouting), no robot: ends at max_wait_s
        return ["robots=['nobody']", "max_wait_s=0.2", "method=bayes"]
    if name == "recogniser":  # the service feeds its rows; run alone it has none
        return ["method=bayes"]
    out = tmp_path / ("out.jsonl" if name == "example" else "out.csv" if name == "estimate" else "out.mcap")
    extra = ["seed=1", "known_classes=2"] if name == "replay" else []
    return [f"recordings=['{SAMPLE}']", f"out={out}", *extra]


def test_the_shipped_specs_are_these():
    assert SPECS == ["estimate", "example", "live", "recogniser", "replay", "ros2_estimate"]


@pytest.mark.parametrize("name", SPECS)
def test_a_shipped_spec_runs_with_params(name, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("STREAMOSR_NO_PROGRESS", "1")
    spec = str(ROOT / "pipelines" / f"{name}.toml")
    args = [a for p in _params(name, tmp_path) for a in ("--param", p)]
    if name == "live":
        args += ["--set", "source.mode='peer'", "--set", "source.listen=[]",
                 "--set", "publish.mode='peer'", "--set", "publish.listen=[]"]
    assert main(["run", spec, *args, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["stopped"] == "end"
    if name not in ("live", "recogniser"):
        out = next(tmp_path.glob("out.*"))
        assert out.stat().st_size > 0, name
    assert main(["run", spec, "--help-params"]) == 0
    assert "default" in capsys.readouterr().out


@pytest.mark.parametrize("name", SPECS)
def test_a_shipped_spec_declares_its_paths_and_choices_as_params(name):
    declared = Pipeline.declared(ROOT / "pipelines" / f"{name}.toml")
    assert all(par.doc for par in declared.values()), name
    want = {"estimate": {"recordings", "out"}, "example": {"recordings", "out"}, "ros2_estimate": {"bags", "out"},
            "replay": {"recordings", "out", "seed", "method"}, "live": {"robots", "method"},
            "recogniser": {"method"}}[name]
    assert want <= set(declared), name
