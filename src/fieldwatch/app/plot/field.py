"""The field itself, the paper's Fig. 1: one sampled realisation ``φ(q, t) = C(q) x(t)``."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ...model.problem import Problem
from ..runs import Run, check_times
from .drawing import FIELD_CMAP, add_colorbar, colour_scale, draw_map, panel_figure, time_text


def sample_field(problem: Problem, times: Any, seed: int = 0, steps: int = 2000):
    """One realisation of the weights ``x(t)`` (``ẋ = A x + w``, ``x(t0) ~ N(0, Σ0)``).

    Uses the exact sampler of :func:`fieldwatch.model.simulation.simulate` on a grid of
    ``steps`` steps from ``t0`` to ``max(times)``; each time is moved to the
    nearest grid time.

    Returns
    -------
    t : ndarray, shape (k,)
        The grid times used.
    x : ndarray, shape (k, n)
    """
    from ...model.simulation import simulate

    tau = np.asarray(times, dtype=float).reshape(-1)
    end = max(float(tau.max()), problem.t0 + 1e-3 * problem.duration)
    sub = problem.replace(tf=end)
    if problem.m > 1:  # the weights do not depend on the robots: sample them for one
        sub = problem.replace(tf=end, p0=problem.P0[0], R=float(np.min(np.diag(problem.R_matrix))),
                              control_weight=1.0, u_max=None, min_separation=None)
    sim = simulate(sub, runs=1, keep=1, seed=seed, dt=(end - problem.t0) / steps, predict=False)
    k = sim.index(tau)
    return sim.t[k], sim.x[k, 0]


def plot_field(
    run: Run,
    times: Any = None,
    *,
    seed: int = 0,
    nx: int = 50,
    columns: int | None = None,
    robot: bool = True,
    fig=None,
) -> Figure:
    """One sampled realisation of the field ``φ(q, t) = C(q) x(t)`` (the paper's Fig. 1).

    The weights follow their own dynamics, independent of the robot; the
    robot's position and path at each time are drawn on top (``robot=True``)
    to show where it is measuring.

    Parameters
    ----------
    run : Run
    times : array_like, optional
        Default :func:`field_times` (four times over three correlation times).
    seed : int
        Seed of the realisation.
    nx : int
    columns : int, optional
    robot : bool
    fig : Figure, optional

    Returns
    -------
    Figure
    """
    pr = run.problem
    tau = check_times(run, times, default="field")
    t_used, x = sample_field(pr, tau, seed)
    grid = pr.domain.grid(nx)
    phi = np.einsum("abi,ki->kab", pr.basis.C(grid), x)  # φ = C(q) x(t)
    norm = colour_scale(phi, symmetric=True)
    fig, axes = panel_figure(pr, tau.size, columns if columns is not None else 4, fig)
    fill = None
    for ax, t, v in zip(axes, t_used, phi, strict=True):
        fill = draw_map(
            ax,
            pr,
            grid,
            v,
            norm,
            FIELD_CMAP,
            run.trail(t) if robot else None,
            run.position(t) if robot else None,
            f"t = {time_text(t)}",
        )[0]
    add_colorbar(fig, fill, list(axes), f"φ(q, t) = C(q)x(t), seed {seed}  (one colour scale)")
    fig.suptitle(f"{run.name}: one realisation of the field")
    return fig
