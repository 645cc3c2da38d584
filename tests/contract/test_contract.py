"""The contract every operator keeps (cf. river's check suite), run over every registered one.

The checks themselves are public, :func:`streamosr.testing.check_operator`, and every
operator's case is on its class (``contract_case``), so a plugin author runs the same suite
on an operator outside this repository (``examples/plugin``). Sources are checked by the
tests of their area (files, sockets).
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from streamosr import Operator, PushSource, Source
from streamosr.builtins import example_messages
from streamosr.registry import available, resolve
from streamosr.testing import Case, check_operator

NAMES = sorted(available())
OPERATORS = [n for n in NAMES if not issubclass(resolve(n), Source)]
ROOT = Path(__file__).resolve().parents[2]
PLUGIN = ROOT / "examples" / "plugin"


def _folder(tmp_path: Path, name: str) -> Path:
    path = tmp_path / name  # a folder per operator: cases write files there
    path.mkdir(exist_ok=True)
    return path


def test_every_registered_operator_has_a_case_on_its_class(tmp_path):
    missing = [n for n in OPERATORS if resolve(n).contract_case(_folder(tmp_path, n)) is None]
    assert missing == []


@pytest.mark.parametrize("name", OPERATORS)
def test_contract(name, tmp_path):
    cls = resolve(name)
    assert cls.name == name
    check_operator(cls, tmp_path=_folder(tmp_path, name))


#: the sources' own tests feed them; here only that validate() builds nothing
SOURCE_SETTINGS = {"mcap-source": {"paths": [str(ROOT / "recordings" / "sample.mcap")]},
                   "rosbag-source": {"paths": ["no-such-bag"]},
                   "table-source": {"paths": ["no-such.csv"], "time_column": "t"}, "zenoh-source": {}, "rmw-zenoh-source": {}}


PUSH_SOURCES = [n for n in NAMES if issubclass(resolve(n), PushSource)]


def test_the_push_sources_are_these():
    assert PUSH_SOURCES == ["rmw-zenoh-source", "zenoh-source"]


@pytest.mark.parametrize("name", [n for n in PUSH_SOURCES if resolve(n).contract_case(None) is not None])
def test_push_source_contract(name, tmp_path):
    check_operator(resolve(name), tmp_path=_folder(tmp_path, name))


def test_a_push_source_that_forgets_its_state_breaks_the_contract(tmp_path):
    from streamosr.message import Message

    class Numbering(PushSource):
        """Numbers what it is handed; a forgetful one keeps the count out of its snapshot."""

        name = "example-numbering"

        def setup(self) -> None:
            self.n = 0

        def convert(self, items):
            out = []
            for item in items:
                self.n += 1
                out.append(Message("/n", self.n, item))
            return out

        def snapshot(self):
            return {"n": self.n}

        def restore(self, state):
            self.n = state["n"]

    case = Case({}, items=["a", "b", "c"])
    check_operator(Numbering, case, tmp_path)
    Numbering.snapshot, Numbering.restore = PushSource.snapshot, lambda self, state: None
    with pytest.raises(AssertionError, match="example-numbering: snapshot/restore after 1 items changes the messages"):
        check_operator(Numbering, case, tmp_path)
    with pytest.raises(AssertionError, match="a push source's case needs items"):
        check_operator(Numbering, Case({}), tmp_path)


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
    spec = importlib.util.spec_from_file_location("example_plugin", PLUGIN / "example_plugin.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    check_operator(mod.RunningMean, tmp_path=tmp_path)
    with pytest.raises(AssertionError, match="snapshot/restore after .* messages changes the outputs"):
        check_operator(mod.ForgetfulMean, tmp_path=tmp_path)


def test_the_plugins_own_tests_run_from_its_folder_outside_the_repository(tmp_path):
    # the example plugin copied elsewhere, its tests run there as a plugin author runs them:
    # only the installed streamosr is importable, not the repository's tests or folders
    where = tmp_path / "my-plugin"
    shutil.copytree(PLUGIN, where, ignore=shutil.ignore_patterns("__pycache__"))
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(where),
           "--doctest-modules", "."]
    out = subprocess.run(cmd, cwd=where, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "3 passed" in out.stdout  # the two tests and the module's docstring example


def test_the_suite_closes_every_instance_it_builds_once():
    class Tracked(Operator):
        """Passes messages on; records its instances and their closing."""

        name = "example-tracked"
        instances: list = []

        def setup(self) -> None:
            Tracked.instances.append(self)
            self.closed = 0

        def process(self, msg, emit):
            emit(msg)

        def close(self) -> None:
            self.closed += 1

        @classmethod
        def contract_case(cls, tmp_path):
            return Case({}, example_messages(6))

    check_operator(Tracked)
    assert len(Tracked.instances) > 5 and [o.closed for o in Tracked.instances] == [1] * len(Tracked.instances)
