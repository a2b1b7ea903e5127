"""Pictures of a Monte Carlo simulation and of the estimator (``fieldwatch simulate`` and
``fieldwatch estimate``): predicted against measured field error, true and estimated fields.

The maps are images of the grid values (one cell a grid point) with the look
of :mod:`.drawing`: robot, path so far and basis centres as on the uncertainty
maps, one colour scale per row kind.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

from ...errors import invalid
from ...model.problem import Problem, as_array
from .drawing import (
    FIELD_CMAP,
    UNCERTAINTY_CMAP,
    add_colorbar,
    colour_scale,
    image,
    overlay,
    panel_figure,
)

if TYPE_CHECKING:
    from ...model.kalman import Estimate
    from ...model.simulation import Simulation


def plot_error(sim: Simulation, ax=None, level: float = 0.95):
    """Predicted ``tr(MΣ(t))`` against the measured mean error with its band; returns ``ax``."""
    if ax is None:
        ax = Figure(figsize=(8, 4.5), layout="constrained").add_subplot()
    lo, hi = sim.band(level)
    top = [hi.max()]
    if sim.errors.shape[1]:
        ax.plot(sim.t, sim.errors[:, 0], color="0.75", lw=0.4, alpha=0.6, label="one run")
    ax.fill_between(
        sim.t, lo, hi, color="C0", alpha=0.3, lw=0, label=f"{level:.0%} band of the mean"
    )
    ax.plot(sim.t, sim.mean_error, color="C0", lw=1.0, label=f"measured mean, {sim.runs} runs")
    if sim.predicted is not None:
        ax.plot(sim.t, sim.predicted, "k--", lw=1.2, label="predicted tr(MΣ(t)), Theorem 1")
        top.append(sim.predicted.max())
    ax.set_ylim(0, 1.25 * max(top))
    ax.set_xlim(sim.t[0], sim.t[-1])
    ax.set_xlabel("t")
    ax.set_ylabel("∫ (φ̂ − φ)² dq")
    ax.set_title("Field error: predicted and measured")
    ax.legend(loc="upper right", fontsize="small")
    return ax


def plot_fields(
    problem: Problem, sim: Simulation, times: Any, run: int = 0, nx: int = 50, fig=None
) -> Figure:
    """True field ``C(q)x(t)`` (top row) and its estimate ``C(q)x̂(t)`` (bottom) at ``times``.

    One colour scale, symmetric about 0, for both rows. ``times`` are moved to
    the nearest grid times of the simulation.

    Parameters
    ----------
    problem : Problem
    sim : Simulation
    times : array_like, shape (k,)
    run : int
        One of the kept runs (``sim.x.shape[1]``).
    nx : int
        Grid points per axis.
    fig : Figure, optional

    Returns
    -------
    Figure
        Axes in two rows of ``k``; each carries the artists of :func:`.drawing.overlay`.
    """
    if not 0 <= run < sim.x.shape[1]:
        raise invalid("run", f"must be one of the {sim.x.shape[1]} kept runs; got {run}")
    k = sim.index(times)
    fig, axes = panel_figure(problem, 2 * k.size, k.size, fig)
    axes = axes.reshape(2, k.size)
    grid = problem.domain.grid(nx)
    Cq = problem.C(grid)
    fields = np.stack([np.einsum("abi,ti->tab", Cq, a[k, run]) for a in (sim.x, sim.xhat)])
    norm = colour_scale(fields, symmetric=True)
    shown = None
    for row, name in enumerate(("true φ", "estimate φ̂")):
        for col, kk in enumerate(k):
            ax = axes[row, col]
            shown = image(ax, grid, fields[row, col], norm, FIELD_CMAP)
            overlay(ax, problem, sim.p[: kk + 1], sim.p[kk], f"{name}, t = {sim.t[kk]:.4g}")
    add_colorbar(fig, shown, list(axes.ravel()), "φ  (one colour scale)")
    return fig


def plot_estimate(problem: Problem, est: Estimate, times: Any, nx: int = 50, fig=None) -> Figure:
    """The field estimate ``C(q)x̂(t)`` (top row) and its standard deviation (bottom) at ``times``.

    The black line is the robot's path (the readings' positions) up to each
    time, the yellow circle its last reading's position.

    Parameters
    ----------
    problem : Problem
    est : Estimate
    times : array_like, shape (k,)
    nx : int
    fig : Figure, optional

    Returns
    -------
    Figure
    """
    tau = as_array(times, "times").reshape(-1)
    grid, phi, var = est.field(tau, nx)
    fig, axes = panel_figure(problem, 2 * tau.size, tau.size, fig)
    axes = axes.reshape(2, tau.size)
    std = np.sqrt(np.clip(var, 0.0, None))
    phi_norm = colour_scale(phi, symmetric=True)
    std_norm = colour_scale(np.append(std, 0.0))  # from 0
    top = bottom = None
    for col, tc in enumerate(tau):
        upto = est.t <= tc
        trail = est.p[upto]
        robot = trail[-1] if upto.any() else None
        top = image(axes[0, col], grid, phi[col], phi_norm, FIELD_CMAP)
        overlay(axes[0, col], problem, trail, robot, f"estimate φ̂, t = {tc:.4g}")
        bottom = image(axes[1, col], grid, std[col], std_norm, UNCERTAINTY_CMAP)
        overlay(axes[1, col], problem, trail, robot, f"std of φ̂, t = {tc:.4g}")
    add_colorbar(fig, top, list(axes[0]), "φ̂")
    add_colorbar(fig, bottom, list(axes[1]), "std of φ̂")
    return fig
