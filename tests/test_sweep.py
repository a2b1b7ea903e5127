"""Tests for sweeps (:mod:`fieldwatch.app.sweep`) and the seed of a method's random starts."""

from __future__ import annotations

import numpy as np
import pytest

from fieldwatch.errors import InputError
from fieldwatch.methods import Options, get_method
from fieldwatch.methods.starts import start_library

# --------------------------------------------------------------------------- seeds (Options.seed)


def test_options_seed_is_checked():
    assert Options(seed=3).seed == 3
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(InputError, match="seed") as info:
            Options(seed=bad)
        assert info.value.param == "seed"


def test_start_library_random_loops_follow_the_seed(paper_b):
    t = np.linspace(paper_b.problem.t0, paper_b.problem.tf, 101)
    a, b, c = (dict(start_library(paper_b.problem, t, seed=s)) for s in (0, 0, 1))
    randoms = [k for k in a if k.startswith("random-")]
    assert randoms
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert any(not np.array_equal(a[k], c[k]) for k in randoms)
    # the rest of the library does not depend on the seed
    assert all(np.array_equal(a[k], c[k]) for k in a if not k.startswith("random-"))


@pytest.mark.parametrize("method", ["gradient", "auto"])
def test_seed_reaches_the_gradient_starts(paper_b, method):
    """Options.seed seeds the random loops: same seed, same result; another, other starts."""
    solve = get_method(method).solve

    def run(seed):
        sol = solve(paper_b.problem, seed=seed, time_limit=60)
        records = sol.diagnostics["candidates"]
        starts = {r["candidate"]: r["start_cost"] for r in records
                  if r["candidate"].startswith("random-")}
        return sol, starts

    s0, starts0 = run(0)
    s0b, starts0b = run(0)
    s1, starts1 = run(1)
    assert starts0 and starts0 == starts0b
    assert s0.cost == s0b.cost
    assert starts0 != starts1
