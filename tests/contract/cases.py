"""One contract case per registered operator: how to build it and what to feed it.

Every operator registered with the engine (built-ins and the ``streamosr.operators``
plugins) must have a case here; ``test_every_operator_has_a_case`` enforces it.
A case is a function ``(tmp_path) -> Case``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from streamosr import Message
from streamosr.builtins import example_messages
from streamosr.testing import Case

__all__ = ["CASES", "Case", "SOURCE_CASES"]


def _numbers(n: int = 12) -> list[Message]:
    return example_messages(n)


#: cases kept with the tests of their area (the engine's generic operators carry theirs on the
#: class: ``Operator.contract_case``, which :func:`streamosr.testing.check_operator` uses)
CASES: dict[str, Callable[[Path], Case]] = {}

#: sources are checked by their own tests (files, sockets); the contract checks the rest
SOURCE_CASES: dict[str, Callable[[Path], Case]] = {}



def _case(make: Callable[[Path], dict[str, Any]]) -> Callable[[Path], Case]:
    return lambda tmp: Case(**make(tmp))


# the MCAP area's cases (sensor-decoder, mcap-sink) live with its tests (issue 3)
from tests.mcap.cases import MCAP_CASES  # noqa: E402

CASES.update(MCAP_CASES)  # type: ignore[arg-type]

# the estimators' cases live with their tests (issue 4)
from tests.estimators.contract_cases import CASES as _ESTIMATOR_CASES  # noqa: E402

CASES.update({n: _case(f) for n, f in _ESTIMATOR_CASES.items()})

# the live area's cases (zenoh-sink) live with its tests (issue 7)
from tests.live.contract_cases import CASES as _LIVE_CASES  # noqa: E402

CASES.update({n: _case(f) for n, f in _LIVE_CASES.items()})

# the ROS 2 area's cases (ros2-haptics, trial-finder) live with its tests (issue 11)
from tests.ros2.contract_cases import CASES as _ROS2_CASES  # noqa: E402

CASES.update({n: _case(f) for n, f in _ROS2_CASES.items()})
