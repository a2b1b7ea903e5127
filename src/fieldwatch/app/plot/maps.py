"""Uncertainty maps, the paper's Figs 2–4: ``w_M C(q) Σ(t) C(q)ᵀ`` over the domain.

The trajectory up to ``t`` is the black line, the robot the yellow circle, the
basis centres the white crosses; a title gives ``tr(MΣ(t))``, the map's
integral (Theorem 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from ...model.field import pointwise_variance
from ...model.problem import Problem
from ..runs import Run, check_times
from .drawing import UNCERTAINTY_CMAP, add_colorbar, colour_scale, draw_map, panel_figure, time_text


def uncertainty(problem: Problem, Sigma: np.ndarray, nx: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise uncertainty ``w_M C(q) Σ C(q)ᵀ`` on an ``nx × nx`` grid of the domain.

    Parameters
    ----------
    problem : Problem
        Gives the basis, the domain and ``w_M`` (``estimation_weight``).
    Sigma : ndarray, shape (n, n) or (k, n, n)
    nx : int
        Grid points per axis.

    Returns
    -------
    grid : ndarray, shape (nx, nx, 2)
        :meth:`fieldwatch.model.field.Domain.grid`.
    values : ndarray, shape (nx, nx) or (k, nx, nx)
    """
    grid = problem.domain.grid(nx)
    Cq = problem.basis.C(grid)
    S = np.asarray(Sigma, dtype=float)
    flat = S.reshape(-1, problem.n, problem.n)
    values = problem.estimation_weight * np.stack([pointwise_variance(Cq, s) for s in flat])
    return grid, values.reshape(S.shape[:-2] + values.shape[1:])


def uncertainty_label(problem: Problem) -> str:
    """``C(q)Σ(t)C(q)ᵀ`` with the scenario's weight on it (``/ 900`` on paper-c)."""
    core = "C(q)Σ(t)C(q)ᵀ"
    w = problem.estimation_weight
    if w == 1.0:
        return core
    inv = 1.0 / w
    if abs(inv - round(inv)) < 1e-9 * inv:
        return f"{core} / {round(inv)}"
    return f"{w:.4g} · {core}"


@dataclass(frozen=True, eq=False)
class MapArtists:
    """What one map drew.

    Attributes
    ----------
    ax : Axes
    fill, lines : ContourSet
        Filled contours (the colour) and contour lines.
    trajectory, robot, centres : Line2D
        Trajectory so far (black), robot (yellow circle), basis centres.
    colorbar : Colorbar or None
    values : ndarray, shape (ny, nx)
        The values coloured.
    t : float
    """

    ax: Any
    fill: Any
    lines: Any
    trajectory: Any
    robot: Any
    centres: Any
    colorbar: Any
    values: np.ndarray
    t: float


def map_title(run: Run, t: float, Sigma: np.ndarray, spacing: float | None = None) -> str:
    """``t = …`` with ``tr(MΣ(t))``, the map's integral (Theorem 1)."""
    return f"t = {time_text(t, spacing)}   tr(MΣ) = {np.trace(run.problem.M @ Sigma):.4g}"


def _draw(ax, run: Run, t: float, Sigma, grid, values, norm, trail: float | None):
    """One uncertainty map at ``t``: contours, the last ``trail`` seconds of path, the robot."""
    since = None if trail is None else t - trail
    title = map_title(run, t, Sigma)
    pr = run.problem
    robot = run.position(t)
    return draw_map(ax, pr, grid, values, norm, UNCERTAINTY_CMAP, run.trail(t, since), robot, title)


def plot_uncertainty(
    run: Run,
    t: float,
    ax=None,
    *,
    nx: int = 50,
    norm: Normalize | None = None,
    colorbar: bool = True,
    trail: float | None = None,
) -> MapArtists:
    """One uncertainty map at time ``t`` (one panel of the paper's Figs 2–4).

    .. math:: w_M\\, C(q)\\, Σ(t)\\, C(q)^T  \\quad (\\text{Theorem 1's integrand in expectation})

    Parameters
    ----------
    run : Run
    t : float
        In ``[t0, tf]``.
    ax : Axes, optional
        Default: a new 5-inch figure.
    nx : int
        Grid points per axis (50 as in the paper).
    norm : Normalize, optional
        Colour scale; default this map's min and max.
    colorbar : bool
    trail : float, optional
        Show only the last ``trail`` seconds of the path (default all of it).

    Returns
    -------
    MapArtists
    """
    t = float(check_times(run, [t])[0])
    if ax is None:
        ax = Figure(figsize=(5.5, 4.5), layout="constrained").add_subplot()
    Sigma = run.covariance([t])[0]
    grid, values = uncertainty(run.problem, Sigma, nx)
    norm = colour_scale(values) if norm is None else norm
    parts = _draw(ax, run, t, Sigma, grid, values, norm, trail)
    cbar = None
    if colorbar:
        cbar = add_colorbar(ax.figure, parts[0], ax, uncertainty_label(run.problem))
    return MapArtists(ax, *parts, colorbar=cbar, values=values, t=t)


def plot_uncertainty_panels(
    run: Run,
    times: Any = None,
    *,
    nx: int = 50,
    columns: int | None = None,
    trail: float | None = None,
    fig=None,
) -> Figure:
    """Uncertainty maps at several times, one colour scale for all (the paper's Figs 2–4).

    Parameters
    ----------
    run : Run
    times : array_like, optional
        Default the scenario's ``plot_times`` (the paper's times for the built-ins).
    nx : int
        Grid points per axis.
    columns : int, optional
        Panels per row (default up to 3).
    trail : float, optional
        Seconds of path shown behind the robot (default all).
    fig : Figure, optional
        An empty figure to draw into.

    Returns
    -------
    Figure
        Its map axes carry the artists (``gid`` ``"trajectory"``, ``"robot"``,
        ``"centres"``; the filled contours are each axes' first collection).
    """
    tau = check_times(run, times)
    Sigmas = run.covariance(tau)
    grid, values = uncertainty(run.problem, Sigmas, nx)
    norm = colour_scale(values)  # one scale: the min and max over every panel
    fig, axes = panel_figure(run.problem, tau.size, columns, fig)
    fill = None
    for ax, t, v, S in zip(axes, tau, values, Sigmas, strict=True):
        fill = _draw(ax, run, t, S, grid, v, norm, trail)[0]
    add_colorbar(
        fig,
        fill,
        list(axes),
        f"{uncertainty_label(run.problem)}  (one colour scale for all panels)",
    )
    fig.suptitle(f"{run.label}: pointwise uncertainty; robot ○, path —, basis centres ×")
    return fig
