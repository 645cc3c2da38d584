"""The contract every operator keeps (cf. river's check suite), run over every registered one.

The checks themselves are public, :func:`streamosr.testing.check_operator`, so a plugin author
runs the same suite on an operator outside this repository (``examples/plugin``). The case of an
operator is its class's ``contract_case`` when it has one, else the one kept with the tests of
its area (``tests/contract/cases.py``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from streamosr import Source
from streamosr.registry import available, resolve
from streamosr.testing import check_operator
from tests.contract.cases import CASES, SOURCE_CASES

NAMES = sorted(available())
ROOT = Path(__file__).resolve().parents[2]
#: operators whose validate() still builds runtime state: their module is being rewritten on
#: another branch (the sensor decoder, by its owner), which moves that state into setup().
#: Until then the contract says so: they must fail the validate check and only it; remove a
#: name once its setup() holds the state (the test fails when an operator listed here passes).
VALIDATE_BUILDS_STATE = {"sensor-decoder"}


def _case(name: str, tmp_path: Path):
    tmp_path = tmp_path / name  # a folder per operator: cases write files there
    tmp_path.mkdir(exist_ok=True)
    cls = resolve(name)
    case = cls.contract_case(tmp_path)
    if case is None and name in CASES:
        case = CASES[name](tmp_path)
    return case


def test_every_operator_has_a_case(tmp_path):
    missing = [n for n in NAMES if not issubclass(resolve(n), Source) and n not in SOURCE_CASES
               and _case(n, tmp_path) is None]
    assert missing == []


@pytest.mark.parametrize("name", [n for n in NAMES if not issubclass(resolve(n), Source)])
def test_contract(name, tmp_path):
    cls = resolve(name)
    assert cls.name == name
    if name in VALIDATE_BUILDS_STATE:
        with pytest.raises(AssertionError, match=r"validate\(\) changed"):
            check_operator(cls, _case(name, tmp_path), tmp_path / name)
        return
    check_operator(cls, _case(name, tmp_path), tmp_path / name)


#: the sources' own tests feed them; here only that validate() builds nothing
SOURCE_SETTINGS = {"mcap-source": {"paths": [str(ROOT / "recordings" / "sample.mcap")]},
                   "rosbag-source": {"paths": ["no-such-bag"]}, "zenoh-source": {}}


def test_sources_validate_builds_nothing():
    from streamosr.testing import _check_validate

    sources = [n for n in NAMES if issubclass(resolve(n), Source)]
    assert sorted(SOURCE_SETTINGS) == sources
    for name in sources:
        _check_validate(resolve(name).build("source", SOURCE_SETTINGS[name]), name)


def test_validate_that_builds_state_breaks_the_contract(tmp_path):
    from streamosr.message import Message
    from streamosr.operator import Operator
    from streamosr.testing import Case

    class Counting(Operator):
        name = "example-counting"

        def validate(self) -> None:
            self._seen = []  # runtime state: belongs in setup()

        def process(self, msg, emit):
            self._seen.append(msg.payload)
            emit(msg)

    case = Case({}, [Message("/x", i, i) for i in range(3)], stateful=False)
    with pytest.raises(AssertionError, match=r"example-counting: validate\(\) changed _seen"):
        check_operator(Counting, case, tmp_path)
    Counting.setup, Counting.validate = Counting.validate, Operator.validate
    check_operator(Counting, case, tmp_path)


def test_a_plugin_outside_the_repository_runs_the_same_suite(tmp_path):
    spec = importlib.util.spec_from_file_location("example_plugin", ROOT / "examples" / "plugin" / "example_plugin.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    check_operator(mod.RunningMean, tmp_path=tmp_path)
    with pytest.raises(AssertionError, match="snapshot/restore after .* messages changes the outputs"):
        check_operator(mod.ForgetfulMean, tmp_path=tmp_path)
