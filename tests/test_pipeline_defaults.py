"""Defaults are written once, in the operators' ``Param`` tables: a spec in pipelines/
names only the settings it changes (a setting equal to its default is repetition that
drifts when the default moves)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from streamosr.registry import resolve

ROOT = Path(__file__).resolve().parents[1]
SPECS = sorted((ROOT / "pipelines").glob("*.toml"))
#: (spec, step, setting) -> why a spec repeats a default on purpose
ALLOWED: dict[tuple[str, str, str], str] = {
    (spec, "recognise", "method"): "the method a user runs is said where the recogniser is (`--method` "
                                   "changes it); a spec's default method is this one line"
    for spec in ("replay.toml", "live.toml", "recogniser.toml")
}


def _repeated_defaults(spec: dict) -> list[tuple[str, str]]:
    out = []
    for step, body in spec["steps"].items():
        params = resolve(body["operator"]).params
        for key, value in body.get("settings", {}).items():
            if isinstance(value, str) and "${" in value:
                continue  # a spec parameter ([params]): what a command or --param fills in
            param = params[key]  # an unknown setting is the spec tests' business: fail loudly
            if param.check(key, value) == param.default:
                out.append((step, key))
    return out


@pytest.mark.parametrize("path", SPECS, ids=[p.name for p in SPECS])
def test_specs_set_no_setting_to_its_default(path):
    spec = tomllib.loads(path.read_text())
    repeated = [(step, key) for step, key in _repeated_defaults(spec)
                if (path.name, step, key) not in ALLOWED]
    assert repeated == [], f"{path.name} repeats the defaults of {repeated}"


def test_a_repeated_default_is_found():
    spec = {"steps": {"cluster": {"operator": "online-clusterer",
                                  "settings": {"alpha": 0.4, "beta": 2.0}}}}
    assert _repeated_defaults(spec) == [("cluster", "alpha")]
