"""Shared test configuration: hardware tests run only with BALANCEBOT_HARDWARE=1."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

settings.register_profile("ci", max_examples=60, deadline=None)
settings.load_profile("ci")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if os.environ.get("BALANCEBOT_HARDWARE") == "1":
        return
    skip = pytest.mark.skip(reason="needs the real robot or sensors (set BALANCEBOT_HARDWARE=1)")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
