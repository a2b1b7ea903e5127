"""A toy method from outside fieldwatch: fly to the nearest basis centre, then stay there.

It shows what a method from another package needs: one :class:`~fieldwatch.methods.Method`,
registered with :func:`fieldwatch.methods.register` or named by an entry point in the group
``fieldwatch.methods``. Nothing in ``src/`` knows about it.
"""

from __future__ import annotations

import numpy as np

from fieldwatch.methods import Method, Options, Solution, Status
from fieldwatch.model.judge import evaluate
from fieldwatch.model.problem import Problem
from fieldwatch.model.trajectory import path_from_samples


def fly_to_nearest_centre(problem: Problem, options: Options) -> Solution:
    t = np.linspace(problem.t0, problem.tf, 401)
    centres = np.asarray(problem.basis.centres, dtype=float)
    goal = centres[np.argmin(np.linalg.norm(centres - problem.p0, axis=1))]
    s = np.clip((t - problem.t0) / (0.5 * problem.duration), 0.0, 1.0)
    s = s * s * (3 - 2 * s)  # smoothstep: at rest at both ends of the flight
    p = problem.p0 + s[:, None] * (goal - problem.p0)
    ev = evaluate(problem, path_from_samples(t, p))
    return Solution.from_evaluation(
        problem, "toy", Status.VERIFIED, f"flew to the centre at {goal.tolist()} and stayed",
        ev, kind="toy", verification={"min_eig_Sigma": ev.min_eig_Sigma, "goal_x": goal[0]},
    )  # fmt: skip


def _refuses(problem: Problem) -> str | None:
    return "the toy method plans the running cost (4) only" if problem.cost != "running" else None


TOY = Method(
    name="toy",
    kind="solver",
    summary="fly to the nearest basis centre and stay (a plug-in example)",
    needs=(),
    run=fly_to_nearest_centre,
    refuses=_refuses,
)
