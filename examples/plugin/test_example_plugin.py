"""The example plugin's own tests, as a plugin author keeps them: streamosr's contract suite on it.

Run from this folder (``python -m pytest test_example_plugin.py``) with streamosr installed;
``tests/contract/test_contract.py`` runs it so from a copy outside the repository.
"""

import pytest
from example_plugin import ForgetfulMean, RunningMean

from streamosr.testing import check_operator


def test_running_mean_keeps_the_operator_contract():
    check_operator(RunningMean)


def test_the_suite_catches_a_snapshot_that_forgets_state():
    with pytest.raises(AssertionError, match="snapshot/restore after .* messages changes the outputs"):
        check_operator(ForgetfulMean)
