"""The ``>>>`` examples in the docstrings of the small geometry, control and analysis helpers run
and hold.

Only these pure modules are imported (no drivers, no simulation), and each must contribute
examples: a module whose examples were all lost would fail here instead of passing empty.
"""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = (
    "balancebot.core.vec3",
    "balancebot.core.geometry",
    "balancebot.core.feet",
    "balancebot.balance.registration",
    "balancebot.control.admittance",
    "balancebot.control.setpoints",
    "balancebot.control.dz_edges",
    "balancebot.control.wrench",
    "balancebot.analysis.elbow",
)


@pytest.mark.parametrize("name", MODULES)
def test_the_docstring_examples_hold(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0, f"{name} has no docstring examples"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
