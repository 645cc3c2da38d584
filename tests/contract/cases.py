"""Contract cases still kept in the test tree, for operators whose class has none yet.

Every registered operator carries its contract case on its class
(``Operator.contract_case``, as river's ``_unit_test_params``), so that
:func:`streamosr.testing.check_operator` runs on an installed copy and on a plugin
alike; ``tests/contract/test_contract.py`` fails for an operator without one,
except those in :data:`AWAITING`, each with the reason. Their cases come from the
test tree meanwhile (:data:`CASES`), so the suite still runs on them.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from streamosr.testing import Case
from tests.recognition.contract_cases import CASES as _RECOGNITION_CASES

__all__ = ["AWAITING", "CASES"]

#: registered operators allowed, for now, to have no case on their class: name -> why
AWAITING: dict[str, str] = {
    "open-set-split": "moved by the lead",
    "novelty-gate": "moved by the lead",
    "nb-classifier": "moved by the lead",
    "online-clusterer": "moved by the lead",
    "recognition-monitor": "moved by the lead",
}


def _case(name: str) -> Callable[[Path], Case]:
    make = _RECOGNITION_CASES[name]
    return lambda tmp: Case(**make(tmp))


#: the test tree's cases of the operators in AWAITING
CASES: dict[str, Callable[[Path], Case]] = {n: _case(n) for n in AWAITING if n in _RECOGNITION_CASES}
