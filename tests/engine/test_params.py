"""One settings dialect: :class:`streamosr.params.Configurable` and its ``Param`` table."""

from __future__ import annotations

import numpy as np
import pytest

from streamosr.errors import ConfigError, NotFittedError, UserError
from streamosr.operator import Operator
from streamosr.params import REQUIRED, Configurable, Param


class Window(Configurable):
    params = {
        "size": Param(int, REQUIRED, interval=(1, None)),
        "weights": Param(list, [1.0], items=float),
        "lo": Param(float, 0.0),
        "hi": Param(float, 1.0),
    }

    def validate(self) -> None:
        if self.lo >= self.hi:
            raise ConfigError("lo", f"< hi ({self.hi:g})", self.lo)

    def setup(self) -> None:
        self.buffer_ = np.zeros(self.size)


def test_settings_are_checked_set_then_validated_then_set_up():
    w = Window(size=3, lo=-1)
    assert (w.size, w.lo, w.hi, w.weights) == (3, -1.0, 1.0, [1.0])
    assert w.buffer_.shape == (3,)
    assert w.get_params() == {"size": 3, "weights": [1.0], "lo": -1.0, "hi": 1.0}
    assert repr(w) == "Window(size=3, weights=[1.0], lo=-1.0, hi=1.0)"
    assert Window(**w.get_params()).get_params() == w.get_params()


def test_defaults_are_copied_not_shared():
    a, b = Window(size=1), Window(size=1)
    a.weights.append(2.0)
    assert b.weights == [1.0] and Window.params["weights"].default == [1.0]


@pytest.mark.parametrize("kw,match", [
    ({}, r"step 'Window': setting 'size' must be given \(an integer >= 1\)"),
    ({"size": 0}, r"step 'Window': setting 'size' must be an integer >= 1; got 0 \(int\)"),
    ({"size": 2, "sise": 2}, r"setting 'sise' must be one of the known settings \(hi, lo, size, weights\)"),
    ({"size": 2, "lo": 2}, r"step 'Window': setting 'lo' must be < hi \(1\); got 2"),
    ({"size": "2"}, r"setting 'size' must be an integer >= 1; got '2' \(str\)"),
])
def test_bad_settings_name_the_class_and_setting(kw, match):
    with pytest.raises(ConfigError, match=match):
        Window(**kw)


def test_numpy_numbers_are_stored_as_python_numbers():
    w = Window(size=np.int64(4), lo=np.float32(0.5))
    assert type(w.size) is int and type(w.lo) is float and w.lo == 0.5
    with pytest.raises(ConfigError, match="setting 'size'"):
        Window(size=np.bool_(True))


def test_operators_keep_their_messages_and_the_step_is_added_by_build():
    class Gain(Operator):
        name = "example-gain"
        params = {"k": Param(float, 1.0, interval=(0.0, None))}

    with pytest.raises(ConfigError, match=r"^setting 'k' must be a float >= 0.0; got -1 \(int\)$"):
        Gain(k=-1)
    with pytest.raises(ConfigError, match=r"^step 'g': setting 'k' must be a float >= 0.0"):
        Gain.build("g", {"k": -1})


def test_open_ends():
    p = Param(float, 0.5, interval=(0.0, 1.0), open_low=True, open_high=True)
    assert p.expected() == "a float in (0.0, 1.0)" and p.check("x", 0.999) == 0.999
    for bad in (0.0, 1.0):
        with pytest.raises(ConfigError, match=r"setting 'x' must be a float in \(0.0, 1.0\)"):
            p.check("x", bad)
    assert Param(int, 0, interval=(None, 10), open_high=True).expected() == "an integer < 10"


def test_check_setting_is_the_table_check():
    w = Window(size=2)
    assert w.check_setting("hi", 3) == 3.0
    with pytest.raises(ConfigError, match="step 'Window': setting 'hi' must be a float"):
        w.check_setting("hi", "x")


def test_misuse_is_not_a_user_error():
    # a model used before fit is a bug in the calling code: exit 1 with a traceback, not "bad input"
    assert not issubclass(NotFittedError, UserError)
    assert issubclass(NotFittedError, ValueError) and issubclass(NotFittedError, AttributeError)
