"""Shared fixtures: the built-in scenarios, loaded once per session."""

from __future__ import annotations

import pytest

from fieldwatch.app.scenario import load_scenario


@pytest.fixture(scope="session")
def paper_a():
    return load_scenario("paper-a")


@pytest.fixture(scope="session")
def paper_b():
    return load_scenario("paper-b")


@pytest.fixture(scope="session")
def paper_c():
    return load_scenario("paper-c")


@pytest.fixture(scope="session")
def paper_c_orbit(paper_c):
    """paper-c's periodic loop of least average cost (about 20 s)."""
    from fieldwatch.methods.periodic import solve_periodic

    return solve_periodic(paper_c.problem, radii=(0.4,), periods=(1.5,))
