"""``streamosr.bench.report.render``: a command's nested result as readable text."""

from __future__ import annotations

from streamosr.bench.report import render


def test_steps_become_columns_and_what_is_nested_deeper_is_named():
    text = render({"ramp": [{"robots": 5, "lossless": True, "breakdown": {"q": {"p99": 1.0}}},
                            {"robots": 10, "lossless": False}]})
    assert text.splitlines() == ["ramp:", "  robots    5    10", "  lossless  yes  no",
                                 "  (not shown: breakdown; see --json)"]


def test_sections_empty_values_and_lists_of_scalars():
    text = render({"two": {"sustained": 30, "nice": [-10, 0]}, "floor": {}, "steps": [], "note": None})
    assert text.splitlines() == ["two:", "  sustained  30", "  nice       -10, 0", "floor: none", "steps  []",
                                 "note   -"]


def test_a_field_missing_in_one_step_is_left_blank():
    text = render({"ramp": [{"robots": 5, "p99_ms": 2.5}, {"robots": 10}]})
    assert text.splitlines() == ["ramp:", "  robots  5    10", "  p99_ms  2.5"]
