"""Shared fixtures: the built-in scenarios, loaded once per session."""

from __future__ import annotations

import pytest

from fieldwatch.scenario import load_scenario


@pytest.fixture(scope="session")
def paper_a():
    return load_scenario("paper-a")


@pytest.fixture(scope="session")
def paper_b():
    return load_scenario("paper-b")


@pytest.fixture(scope="session")
def paper_c():
    return load_scenario("paper-c")
