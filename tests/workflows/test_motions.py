"""The motion study: one setting varied, the estimate pipeline's verdict per value."""

from __future__ import annotations

import numpy as np

from streamosr_haptics.workflows.experiments.motions import GRID, measure, to_markdown


def test_a_slide_too_short_is_never_valid_and_the_robots_own_is():
    slide = next(s for s in GRID if s.field == "slide_move_s")
    with np.errstate(invalid="ignore"):  # the world's truth of a slide that never slid is not defined
        short = measure(slide, 1, objects=2, trials=1)
    own = measure(slide, slide.nominal(), objects=2, trials=1)
    assert (short["valid"], own["valid"]) == (0.0, 1.0) and own["friction"] < 0.05
    md = to_markdown([short, own], objects=2, trials=1, seed=0, seconds=1.0)
    assert "### slide: duration (s)" in md and "| 5 * | 100 % |" in md and "| 1 | 0 % | – |" in md


def test_every_setting_changes_one_robot_field_and_keeps_its_own_value():
    from streamosr_haptics.simulator.robot import HMAN

    for s in GRID:
        assert any(abs(v - s.nominal()) < 1e-9 for v in s.values), s.field
        changed = {f for f in HMAN.__dataclass_fields__ if getattr(s.robot(s.values[0]), f) != getattr(HMAN, f)}
        assert changed <= {s.field, "indent_offset"} and s.field in changed
