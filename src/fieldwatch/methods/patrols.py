"""The baselines by name, as methods: the plain patrols of :mod:`.baselines` or, on a site
with obstacles, their routed versions (:mod:`.routes`).

:func:`run_baseline` is the one way in (``fieldwatch compare``, ``auto``'s bounds, the
registry's ``stay``, ``best-spot``, ``loop``, ``lawnmower``, ``greedy``, ``random-loops``):
it checks the name and what the baseline accepts, then picks the plain or the routed patrol.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..errors import InputError
from ..model.problem import Problem
from .baselines import BASELINES, TEAM_BASELINES
from .contract import Method, Options
from .result import Solution
from .routes import SITE_BASELINES, run_site_baseline


def run_baseline(problem: Problem, name: str, **options: Any) -> Solution:
    """Run one baseline by name (a key of :data:`BASELINES`).

    Raises
    ------
    InputError
        Unknown name; a team given to a baseline not in :data:`TEAM_BASELINES`.
    """
    if name not in BASELINES:
        raise InputError(
            f"baseline must be one of {list(BASELINES)}; got {name!r}", param="baseline"
        )
    reason = METHODS[name].accepts(problem)
    if reason is not None:
        raise InputError(reason, param="p0")
    if problem.layout is not None and problem.layout.obstacles and problem.m == 1:
        if name in SITE_BASELINES:  # routed round the obstacles
            return run_site_baseline(problem, name, **options)
    return BASELINES[name](problem, **options)


def _baseline_method(name: str, function: Callable[..., Solution]) -> Method:
    def run(problem: Problem, options: Options) -> Solution:
        return run_baseline(problem, name)  # (a site's, where it has obstacles)

    summary = (function.__doc__ or name).strip().splitlines()[0]
    return Method(name=name, kind="baseline", summary=summary, needs=(), run=run,
                  teams=name in TEAM_BASELINES)  # fmt: skip


#: the baselines as methods of the contract (:mod:`fieldwatch.methods.contract`)
METHODS = {name: _baseline_method(name, function) for name, function in BASELINES.items()}
