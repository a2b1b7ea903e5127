"""Pictures of a solved run: uncertainty maps, a sampled field, an animation, diagnostics.

- :func:`plot_uncertainty`, :func:`plot_uncertainty_panels`: the paper's Figs 2–4, the
  pointwise uncertainty ``w_M C(q) Σ(t) C(q)ᵀ`` over the domain with the trajectory
  up to ``t`` (black line), the robot (yellow circle) and the basis centres (crosses);
- :func:`plot_field`: the paper's Fig. 1, one sampled realisation ``φ(q, t) = C(q) x(t)``;
- :func:`animate`: robot and uncertainty map over the horizon, GIF (Pillow) or MP4 (ffmpeg);
- :func:`plot_diagnostics` and its parts: ``tr(MΣ(t))``, ``‖u(t)‖``, the Hamiltonian (8),
  the costates, and the costs of the solver's candidates.

Figures are ``matplotlib.figure.Figure`` objects made without pyplot, so no
GUI backend is involved and nothing is ever shown. Each function takes an
optional ``ax`` (or ``fig``) to draw into and returns what it drew.

``Σ(t)`` between the solution's samples is the cubic Hermite interpolant of
its ``Sigma`` with the slopes ``Σ̇`` of the Riccati equation (6) at the samples
(the interpolant ``solve_bvp`` itself returns, fourth order in the mesh step);
:meth:`Run.covariance` with ``exact=True`` integrates (6) instead
(:func:`fieldwatch.riccati.evaluate`), which is much slower on long horizons
(minutes on paper-c).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path as FilePath
from typing import Any

import numpy as np
from matplotlib import animation
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from scipy.interpolate import CubicHermiteSpline

from ..errors import InputError, invalid
from ..field import pointwise_variance
from ..problem import Problem, as_array
from ..riccati import evaluate, riccati_rhs
from ..scenario import Scenario, load_scenario
from ..solution import Solution, load_solution
from ..trajectory import Path, path_from_samples

#: colour maps: uncertainty (sequential, dark where it is low) and field (diverging about 0)
UNCERTAINTY_CMAP = "viridis"
FIELD_CMAP = "RdBu_r"
#: filled-contour bands and contour lines per map
FILL_LEVELS = 24
LINE_LEVELS = 8
#: largest frame count :func:`animate` accepts (bounds the file size for any horizon)
MAX_FRAMES = 1000
#: file names written by :func:`write_figures`
FIGURE_FILES = {"maps": "maps.png", "field": "field.png", "diagnostics": "diagnostics.png"}
WHAT_CHOICES = ("maps", "field", "diagnostics", "all")

_ROBOT = dict(marker="o", ms=9, mfc="yellow", mec="k", mew=1.2, ls="none", zorder=5, clip_on=False)
_CENTRES = dict(marker="x", ms=8, color="white", mew=2.0, ls="none", zorder=4)
_TRAIL = dict(color="k", lw=1.3, zorder=3)


# --------------------------------------------------------------------------- the run


@dataclass(frozen=True, eq=False)
class Run:
    """A solved scenario: what every picture is drawn from.

    Parameters
    ----------
    scenario : Scenario
        The scenario solved (its problem gives the field, M and the horizon).
    solution : Solution
        A solution with a trajectory (``t``, ``p``, ``u``, ``Sigma`` non-empty).
    source : str
        Where it came from (a run directory), for titles and messages.
    """

    scenario: Scenario
    solution: Solution
    source: str = ""

    def __post_init__(self) -> None:
        sol, n = self.solution, self.scenario.problem.n
        where = f"run {self.source!r}" if self.source else "run"
        if sol.t is None or sol.t.size < 2:
            raise InputError(
                f"{where} holds no trajectory to plot (solver said: {sol.message})",
                param="run_dir",
            )
        N = sol.t.size
        for name, shape in (("p", (N, 2)), ("u", (N, 2)), ("Sigma", (N, n, n))):
            actual = getattr(sol, name).shape
            if actual != shape:
                raise InputError(
                    f"{where}: {name} has shape {actual}; expected {shape} for the "
                    f"scenario {self.scenario.name!r} (n = {n})",
                    param="run_dir",
                )

    @property
    def problem(self) -> Problem:
        return self.scenario.problem

    @property
    def name(self) -> str:
        return self.scenario.name

    @cached_property
    def path(self) -> Path:
        """The solution's path: the cubic Hermite spline through ``(t, p, u)``."""
        sol = self.solution
        return path_from_samples(sol.t, sol.p, sol.u)

    def position(self, times: Any) -> np.ndarray:
        """Robot position at ``times``, shape (k,) -> (k, 2)."""
        return self.path.p(np.asarray(times, dtype=float))

    @cached_property
    def _Sigma_spline(self) -> CubicHermiteSpline:
        sol, pr = self.solution, self.problem
        # slopes Σ̇ = AΣ + ΣAᵀ − ΣCᵀR⁻¹CΣ + Q at the samples, eq. (6)
        dSigma = riccati_rhs(sol.Sigma, pr.C(sol.p), pr.A, pr.Q, pr.R)
        N = sol.t.size
        return CubicHermiteSpline(sol.t, sol.Sigma.reshape(N, -1), dSigma.reshape(N, -1))

    def covariance(self, times: Any, exact: bool = False) -> np.ndarray:
        """``Σ(t)`` at ``times``, shape (k,) -> (k, n, n).

        Parameters
        ----------
        times : array_like, shape (k,)
            In ``[t0, tf]``.
        exact : bool
            False: the Hermite interpolant of the solution's ``Sigma`` (exact at
            its samples). True: the Riccati equation (6) integrated along the
            path by :func:`fieldwatch.riccati.evaluate` (``rtol = 1e-9``).
        """
        tau = np.asarray(times, dtype=float).reshape(-1)
        n = self.problem.n
        if exact:
            uniq, inverse = np.unique(tau, return_inverse=True)
            return evaluate(self.problem, self.path, t_eval=uniq, rtol=1e-9).Sigma[inverse]
        S = self._Sigma_spline(tau).reshape(-1, n, n)
        return 0.5 * (S + np.swapaxes(S, -1, -2))

    def trail(self, t: float, since: float | None = None) -> np.ndarray:
        """The trajectory up to ``t``: the solution's ``p`` at its times ``≤ t``, then ``p(t)``.

        Parameters
        ----------
        t : float
        since : float, optional
            Drop the samples before ``since`` (a trail of bounded length).

        Returns
        -------
        ndarray, shape (m, 2)
            ``p`` at the knots in ``[since, t]``, followed by ``p(t)`` unless ``t``
            is itself a knot.
        """
        sol = self.solution
        keep = sol.t <= t
        if since is not None:
            keep &= sol.t >= since
        pts = sol.p[keep]
        if not np.any(sol.t == t):
            pts = np.vstack([pts, self.position(t)])
        return pts

    @property
    def label(self) -> str:
        sol = self.solution
        status = "verified" if sol.success else "NOT verified"
        return f"{self.name} ({sol.method}, {status}, J = {sol.cost:.6g})"


def load_run(run_dir: str | os.PathLike) -> Run:
    """The run in a directory written by ``fieldwatch solve`` (:meth:`Solution.save`).

    Raises
    ------
    InputError
        Not a directory, ``scenario.toml`` or a solution file missing or
        malformed, or no trajectory in it.
    """
    d = FilePath(run_dir)
    if not d.is_dir():
        raise InputError(f"run directory {str(d)!r}: no such directory", param="run_dir")
    if not (d / "scenario.toml").is_file():
        raise InputError(f"run directory {str(d)!r}: missing scenario.toml", param="run_dir")
    return Run(load_scenario(d / "scenario.toml"), load_solution(d), source=str(d))


def check_times(run: Run, times: Any = None, default: str = "plot") -> np.ndarray:
    """Times to draw at: ``times`` if given, else a default; all in ``[t0, tf]``.

    Parameters
    ----------
    run : Run
    times : array_like, optional
    default : {"plot", "field"}
        ``"plot"``: the scenario's ``plot_times`` (the paper's, for the built-ins),
        else six evenly spaced times. ``"field"``: :func:`field_times`.

    Raises
    ------
    InputError
        Empty, not 1-D, or outside the horizon.
    """
    pr = run.problem
    if times is None:
        if default == "field":
            return field_times(pr)
        own = [t for t in run.scenario.plot_times if pr.t0 <= t <= pr.tf]
        return np.array(own) if own else np.linspace(pr.t0, pr.tf, 6)
    tau = as_array(times, "times").reshape(-1)
    slack = 1e-9 * max(pr.duration, 1.0)
    bad = tau[(tau < pr.t0 - slack) | (tau > pr.tf + slack)]
    if tau.size == 0 or bad.size:
        raise invalid(
            "times",
            f"must be one or more times in [t0, tf] = [{pr.t0:g}, {pr.tf:g}]; got {tau.tolist()}",
        )
    return np.clip(tau, pr.t0, pr.tf)


def field_times(problem: Problem, count: int = 4) -> np.ndarray:
    """Default times of :func:`plot_field`: ``count`` times over three correlation times.

    The weights decorrelate at the slowest rate of ``A`` (``1/0.99`` s on the
    paper's cases), so panels that far apart show the field evolving rather
    than unrelated snapshots. The span is capped by the horizon.
    """
    rate = float(np.min(np.abs(np.linalg.eigvals(problem.A).real)))
    span = problem.duration if rate == 0 else min(problem.duration, 3.0 / rate)
    return problem.t0 + np.linspace(0.0, span, count)


# --------------------------------------------------------------------------- uncertainty maps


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
        :meth:`fieldwatch.field.Domain.grid`.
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
        Path so far (black), robot (yellow circle), basis centres.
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


def _norm(values: np.ndarray, symmetric: bool = False) -> Normalize:
    """One colour scale over all of ``values``: their min and max (or ±max|v|)."""
    if symmetric:
        top = float(np.max(np.abs(values)))
        lo, hi = -top, top
    else:
        lo, hi = float(np.min(values)), float(np.max(values))
    if not hi > lo:  # a constant map: widen so that the levels increase
        pad = max(abs(hi), 1.0) * 1e-9
        lo, hi = lo - pad, hi + pad
    return Normalize(lo, hi)


def _contours(ax, grid, values, norm, cmap):
    """Filled contours on the norm's range and thin contour lines between; both shared-scale."""
    X, Y = grid[..., 0], grid[..., 1]
    levels = np.linspace(norm.vmin, norm.vmax, FILL_LEVELS + 1)
    fill = ax.contourf(X, Y, values, levels=levels, norm=norm, cmap=cmap)
    line_levels = np.linspace(norm.vmin, norm.vmax, LINE_LEVELS + 2)[1:-1]
    lines = ax.contour(X, Y, values, levels=line_levels, colors="k", linewidths=0.5, alpha=0.45)
    return fill, lines


def _draw_map(ax, problem: Problem, grid, values, norm, cmap, trail, robot, title):
    """Filled contours + contour lines + trail + robot + centres on ``ax``."""
    fill, lines = _contours(ax, grid, values, norm, cmap)
    c = problem.basis.centres
    (centres,) = ax.plot(c[:, 0], c[:, 1], **_CENTRES)
    artists = [None, None]
    if trail is not None:
        (artists[0],) = ax.plot(trail[:, 0], trail[:, 1], **_TRAIL)
        artists[0].set_gid("trajectory")
    if robot is not None:
        (artists[1],) = ax.plot([robot[0]], [robot[1]], **_ROBOT)
        artists[1].set_gid("robot")
    centres.set_gid("centres")
    d = problem.domain
    ax.set_xlim(*d.x)
    ax.set_ylim(*d.y)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(title, fontsize="medium")
    return fill, lines, artists[0], artists[1], centres


def _colorbar(fig, mappable, ax, label: str):
    """A colour bar over the mappable's whole scale, with round ticks (not one per level)."""
    cbar = fig.colorbar(mappable, ax=ax, shrink=0.9, label=label)
    lo, hi = mappable.get_clim()
    ticks = MaxNLocator(7).tick_values(lo, hi)
    cbar.set_ticks(ticks[(ticks >= lo) & (ticks <= hi)])
    return cbar


def _map_title(run: Run, t: float, Sigma: np.ndarray, spacing: float | None = None) -> str:
    """``t = …`` with ``tr(MΣ(t))``, the map's integral (Theorem 1)."""
    return f"t = {_time_text(t, spacing)}   tr(MΣ) = {np.trace(run.problem.M @ Sigma):.4g}"


def _time_text(t: float, spacing: float | None = None) -> str:
    """``t`` with enough decimals to tell frames ``spacing`` apart."""
    if spacing is None or spacing <= 0:
        return f"{t:.4g}"
    decimals = max(0, int(np.ceil(-np.log10(spacing)))) + 1
    return f"{t:.{decimals}f}"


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
    norm = _norm(values) if norm is None else norm
    since = None if trail is None else t - trail
    parts = _draw_map(
        ax,
        run.problem,
        grid,
        values,
        norm,
        UNCERTAINTY_CMAP,
        run.trail(t, since),
        run.position(t),
        _map_title(run, t, Sigma),
    )
    cbar = None
    if colorbar:
        cbar = _colorbar(ax.figure, parts[0], ax, uncertainty_label(run.problem))
    return MapArtists(ax, *parts, colorbar=cbar, values=values, t=t)


def _panel_figure(problem: Problem, k: int, columns: int | None, fig):
    """A figure with ``k`` map axes in rows of ``columns`` (default up to 3)."""
    columns = min(k, 3) if columns is None else max(1, min(int(columns), k))
    rows = int(np.ceil(k / columns))
    d = problem.domain
    aspect = (d.y[1] - d.y[0]) / (d.x[1] - d.x[0])
    if fig is None:
        fig = Figure(figsize=(3.3 * columns + 1.3, 3.3 * aspect * rows + 0.9), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False, sharex=True, sharey=True).ravel()
    for ax in axes[k:]:
        ax.set_visible(False)
    return fig, axes[:k]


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
    norm = _norm(values)  # one scale: the min and max over every panel
    fig, axes = _panel_figure(run.problem, tau.size, columns, fig)
    fill = None
    for ax, t, v, S in zip(axes, tau, values, Sigmas, strict=True):
        since = None if trail is None else t - trail
        fill = _draw_map(
            ax,
            run.problem,
            grid,
            v,
            norm,
            UNCERTAINTY_CMAP,
            run.trail(t, since),
            run.position(t),
            _map_title(run, t, S),
        )[0]
    _colorbar(
        fig,
        fill,
        list(axes),
        f"{uncertainty_label(run.problem)}  (one colour scale for all panels)",
    )
    fig.suptitle(f"{run.label}: pointwise uncertainty; robot ○, path —, basis centres ×")
    return fig


# --------------------------------------------------------------------------- the field


def sample_field(problem: Problem, times: Any, seed: int = 0, steps: int = 2000):
    """One realisation of the weights ``x(t)`` (``ẋ = A x + w``, ``x(t0) ~ N(0, Σ0)``).

    Uses the exact sampler of :func:`fieldwatch.simulate.simulate` on a grid of
    ``steps`` steps from ``t0`` to ``max(times)``; each time is moved to the
    nearest grid time.

    Returns
    -------
    t : ndarray, shape (k,)
        The grid times used.
    x : ndarray, shape (k, n)
    """
    from ..simulate import simulate

    tau = np.asarray(times, dtype=float).reshape(-1)
    end = max(float(tau.max()), problem.t0 + 1e-3 * problem.duration)
    sub = problem.replace(tf=end)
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
    norm = _norm(phi, symmetric=True)
    fig, axes = _panel_figure(pr, tau.size, columns if columns is not None else 4, fig)
    fill = None
    for ax, t, v in zip(axes, t_used, phi, strict=True):
        fill = _draw_map(
            ax,
            pr,
            grid,
            v,
            norm,
            FIELD_CMAP,
            run.trail(t) if robot else None,
            run.position(t) if robot else None,
            f"t = {_time_text(t)}",
        )[0]
    _colorbar(fig, fill, list(axes), f"φ(q, t) = C(q)x(t), seed {seed}  (one colour scale)")
    fig.suptitle(f"{run.name}: one realisation of the field")
    return fig


# --------------------------------------------------------------------------- animation


def animate(
    run: Run,
    filename: str | os.PathLike,
    *,
    frames: int = 100,
    duration: float = 10.0,
    span: tuple[float, float] | None = None,
    trail: float | None = None,
    nx: int = 40,
    width: float = 5.0,
    dpi: int = 80,
) -> FilePath:
    """Robot and uncertainty map over the horizon, as a GIF (Pillow) or an MP4 (ffmpeg).

    The file's size is bounded whatever the horizon: ``frames`` evenly spaced
    times (at most :data:`MAX_FRAMES`) on a figure of fixed pixel size
    (``width × dpi`` pixels wide). One colour scale for all frames.

    Parameters
    ----------
    run : Run
    filename : path
        Ends in ``.gif`` or ``.mp4`` (MP4 needs ``ffmpeg`` on PATH).
    frames : int
        Number of frames, 2 to :data:`MAX_FRAMES`.
    duration : float
        Playing time in seconds (frame rate ``frames / duration``).
    span : (float, float), optional
        Part of the horizon to animate (default ``[t0, tf]``).
    trail : float, optional
        Seconds of path shown behind the robot (default all; a few periods
        help on long horizons).
    nx : int
        Grid points per axis.
    width : float
        Figure width in inches.
    dpi : int

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        Bad options, an unknown suffix, or MP4 without ffmpeg.
    """
    out = FilePath(filename)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise invalid("--animate", f"must name a .gif or .mp4 file; got {str(out)!r}")
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)):
        raise invalid("frames", f"must be a whole number; got {frames!r}")
    if not 2 <= frames <= MAX_FRAMES:
        raise invalid("frames", f"must be in [2, {MAX_FRAMES}]; got {frames}")
    if not (np.isfinite(duration) and duration > 0):
        raise invalid("duration", f"must be > 0 seconds; got {duration!r}")
    pr = run.problem
    a, b = (pr.t0, pr.tf) if span is None else (float(span[0]), float(span[1]))
    if not pr.t0 <= a < b <= pr.tf:
        raise invalid("span", f"must satisfy t0 <= start < end <= tf = {pr.tf:g}; got {[a, b]}")
    fps = frames / duration
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise invalid("--animate", f"{str(out)!r}: an .mp4 needs ffmpeg, not on PATH; use .gif")
        writer = animation.FFMpegWriter(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])
    else:
        writer = animation.PillowWriter(fps=fps)

    tau = np.linspace(a, b, frames)
    Sigmas = run.covariance(tau)
    grid, values = uncertainty(pr, Sigmas, nx)
    pos = run.position(tau)
    norm = _norm(values)
    d = pr.domain
    aspect = (d.y[1] - d.y[0]) / (d.x[1] - d.x[0])
    fig = Figure(figsize=(width, width * aspect * 0.8 + 0.6), dpi=dpi, layout="constrained")
    ax = fig.add_subplot()
    spacing = (b - a) / (frames - 1)

    since = None if trail is None else a - trail
    title = f"{run.name}   {_map_title(run, a, Sigmas[0], spacing)}"
    fill, lines, traj, robot, _ = _draw_map(
        ax, pr, grid, values[0], norm, UNCERTAINTY_CMAP, run.trail(a, since), pos[0], title
    )
    _colorbar(fig, fill, ax, f"{uncertainty_label(pr)} (one scale)")
    fig.draw_without_rendering()
    fig.set_layout_engine("none")  # keep the first frame's layout: no re-layout per frame
    out.parent.mkdir(parents=True, exist_ok=True)
    with writer.saving(fig, str(out), dpi):
        writer.grab_frame()
        for k in range(1, frames):
            # redraw the contours on the fixed scale; move the path and the robot
            fill.remove()
            lines.remove()
            fill, lines = _contours(ax, grid, values[k], norm, UNCERTAINTY_CMAP)
            since = None if trail is None else tau[k] - trail
            path_k = run.trail(tau[k], since)
            traj.set_data(path_k[:, 0], path_k[:, 1])
            robot.set_data([pos[k, 0]], [pos[k, 1]])
            ax.set_title(
                f"{run.name}   {_map_title(run, tau[k], Sigmas[k], spacing)}", fontsize="medium"
            )
            writer.grab_frame()
    return out


# --------------------------------------------------------------------------- diagnostics


def _new_ax(ax, size=(6.0, 3.5)):
    return Figure(figsize=size, layout="constrained").add_subplot() if ax is None else ax


def _empty(ax, text: str, title: str):
    """An axes that says what is missing instead of drawing it."""
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize="medium")
    return ax


def plot_trace(run: Run, ax=None):
    """``tr(MΣ(t))`` (the running estimation cost) over time; returns ``ax``."""
    ax = _new_ax(ax)
    sol = run.solution
    ax.plot(sol.t, sol.trace_MSigma, color="C0", gid="trace_MSigma")
    ax.set_xlabel("t")
    ax.set_ylabel("tr(MΣ(t))")
    ax.set_title(f"estimation: ∫ tr(MΣ) dt = {sol.estimation_cost:.6g}", fontsize="medium")
    ax.set_xlim(sol.t[0], sol.t[-1])
    ax.set_ylim(bottom=0)
    return ax


def plot_speed(run: Run, ax=None):
    """Speed ``‖u(t)‖``; returns ``ax``."""
    ax = _new_ax(ax)
    sol = run.solution
    ax.plot(sol.t, np.linalg.norm(sol.u, axis=1), color="C1", gid="speed")
    ax.set_xlabel("t")
    ax.set_ylabel("‖u(t)‖")
    ax.set_title(f"speed: control cost {sol.control_cost:.6g}", fontsize="medium")
    ax.set_xlim(sol.t[0], sol.t[-1])
    ax.set_ylim(bottom=0)
    return ax


def plot_hamiltonian(run: Run, ax=None):
    """Hamiltonian ``H(t)`` (8), constant along an optimum; returns ``ax``.

    The y-range is at least ±5 % of ``|H̄|`` so that a constant ``H`` is drawn
    flat; the title gives the relative drift ``(max H − min H) / |H̄|``.
    """
    ax = _new_ax(ax)
    sol = run.solution
    if sol.H is None or sol.H.size != sol.t.size:
        return _empty(ax, "no Hamiltonian in this run", "Hamiltonian H(t)")
    H = sol.H
    mean = float(np.mean(H))
    scale = max(abs(mean), 1e-300)
    drift = float(np.ptp(H)) / scale
    ax.plot(sol.t, H, color="C2", gid="hamiltonian")
    half = max(0.05 * abs(mean), 0.6 * float(np.ptp(H)), 1e-12)
    ax.set_ylim(mean - half, mean + half)
    ax.set_xlim(sol.t[0], sol.t[-1])
    ax.set_xlabel("t")
    ax.set_ylabel("H(t)")
    ax.set_title(f"Hamiltonian: {mean:.6g}, relative drift {drift:.1e}", fontsize="medium")
    return ax


def plot_costates(run: Run, ax=None, which: str = "lam"):
    """Costates: ``λ(t)`` (``which="lam"``) or the entries ``Λ_ij(t)``, ``i ≤ j`` (``"Lam"``).

    Returns ``ax``.
    """
    if which not in ("lam", "Lam"):
        raise invalid("which", f"must be 'lam' or 'Lam'; got {which!r}")
    ax = _new_ax(ax)
    sol = run.solution
    data = sol.lam if which == "lam" else sol.Lam
    if data is None or data.shape[0] != sol.t.size:
        symbol = "λ" if which == "lam" else "Λ"
        return _empty(ax, f"no costate {symbol} in this run", f"costate {symbol}(t)")
    if which == "lam":
        for i, name in enumerate(("λ_x", "λ_y")):
            ax.plot(sol.t, data[:, i], label=name, gid=f"lam{i}")
        ax.set_title("costate λ(t) of p (u = −λ)", fontsize="medium")
    else:
        n = data.shape[1]
        for i in range(n):
            for j in range(i, n):
                ax.plot(sol.t, data[:, i, j], label=f"Λ_{i + 1}{j + 1}", gid=f"Lam{i}{j}")
        ax.set_title("costate Λ(t) of Σ", fontsize="medium")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlim(sol.t[0], sol.t[-1])
    ax.set_xlabel("t")
    ax.legend(fontsize="small", ncols=2)
    return ax


def candidate_costs(run: Run) -> list[dict]:
    """The solver's candidates that reached a cost: ``label, cost, verified, chosen, end``.

    ``end`` is the candidate's final position (or None), from the diagnostics.
    """
    diag = run.solution.diagnostics or {}
    chosen = diag.get("chosen")
    out = []
    for rec in diag.get("candidates", []):
        cost = rec.get("cost")
        if isinstance(cost, (int, float)) and np.isfinite(cost):
            label = str(rec.get("candidate", rec.get("start", "?")))  # indirect / direct
            out.append(
                dict(
                    label=label,
                    cost=float(cost),
                    verified=bool(rec.get("verified")),
                    chosen=label == chosen,
                    end=rec.get("end_position"),
                )
            )
    return out


def plot_candidates(run: Run, ax=None):
    """Horizontal bars of the candidates' costs, the chosen one highlighted; returns ``ax``.

    Each bar is annotated with its cost and its excess over the lowest.
    Candidates that did not converge are listed in the title's count.
    """
    ax = _new_ax(ax)
    cands = candidate_costs(run)
    total = len((run.solution.diagnostics or {}).get("candidates", []))
    if not cands:
        return _empty(ax, "no candidate costs in this run", "candidates")
    costs = np.array([c["cost"] for c in cands])
    best = costs.min()
    colours = ["C3" if c["chosen"] else ("C0" if c["verified"] else "0.6") for c in cands]
    y = np.arange(len(cands))[::-1]
    ax.barh(y, costs, color=colours, gid="candidates")
    for yi, c in zip(y, cands, strict=True):
        excess = 100 * (c["cost"] - best) / abs(best)
        note = "chosen" if c["chosen"] else f"+{excess:.2f} %"
        if not c["verified"]:
            note += ", not verified"
        ax.text(c["cost"], yi, f" {c['cost']:.6g} ({note})", va="center", fontsize="small")
    labels = [
        c["label"] + ("" if c["end"] is None else " → ends ({:.1f}, {:.1f})".format(*c["end"]))
        for c in cands
    ]
    ax.set_yticks(y, labels, fontsize="small")
    ax.set_xlim(0, costs.max() * 1.45)
    ax.set_xlabel("cost J")
    ax.set_title(f"candidates: {len(cands)} of {total} reached a cost", fontsize="medium")
    return ax


def plot_diagnostics(run: Run, fig=None) -> Figure:
    """``tr(MΣ)``, speed, Hamiltonian, costates and (with several) the candidates' costs.

    Returns
    -------
    Figure
    """
    several = len(candidate_costs(run)) > 1
    if fig is None:
        fig = Figure(figsize=(13.0, 7.5 if several else 6.0), layout="constrained")
    if several:
        grid = fig.add_gridspec(3, 3, height_ratios=[1, 1, 1.1])
        cand_ax = fig.add_subplot(grid[2, :])
    else:
        grid = fig.add_gridspec(2, 3)
        cand_ax = None
    axes = [fig.add_subplot(grid[i, j]) for i in range(2) for j in range(3)]
    plot_trace(run, axes[0])
    plot_speed(run, axes[1])
    plot_hamiltonian(run, axes[2])
    plot_costates(run, axes[3], "lam")
    plot_costates(run, axes[4], "Lam")
    _plot_path(run, axes[5])
    if cand_ax is not None:
        plot_candidates(run, cand_ax)
    fig.suptitle(f"{run.label}: diagnostics")
    return fig


def _plot_path(run: Run, ax):
    """The whole path in the domain, coloured dots at equal time steps."""
    pr, sol = run.problem, run.solution
    ax.plot(sol.p[:, 0], sol.p[:, 1], **_TRAIL)
    tau = np.linspace(pr.t0, pr.tf, 11)
    pts = run.position(tau)
    sc = ax.scatter(pts[:, 0], pts[:, 1], c=tau, cmap="plasma", s=18, zorder=4)
    ax.plot(*pr.p0, "ks", ms=6)
    c = pr.basis.centres
    ax.plot(c[:, 0], c[:, 1], "x", color="C3", ms=8, mew=2)
    ax.set_xlim(*pr.domain.x)
    ax.set_ylim(*pr.domain.y)
    ax.set_aspect("equal")
    ax.set_title("path (■ start, × centres)", fontsize="medium")
    ax.figure.colorbar(sc, ax=ax, label="t")
    return ax


# --------------------------------------------------------------------------- files


def write_figures(
    run: Run,
    out_dir: str | os.PathLike,
    what: str = "all",
    *,
    times: Any = None,
    field_at: Any = None,
    seed: int = 0,
    dpi: int = 100,
) -> list[FilePath]:
    """Write ``maps.png``, ``field.png`` and/or ``diagnostics.png`` into ``out_dir``.

    Parameters
    ----------
    run : Run
    out_dir : path
    what : {"maps", "field", "diagnostics", "all"}
    times : array_like, optional
        Times of the uncertainty maps (default the scenario's plot times).
    field_at : array_like, optional
        Times of the field panels (default ``times`` if given, else :func:`field_times`).
    seed : int
        Seed of the field realisation.
    dpi : int

    Returns
    -------
    list of pathlib.Path
    """
    if what not in WHAT_CHOICES:
        raise invalid("--what", f"must be one of {list(WHAT_CHOICES)}; got {what!r}")
    kinds = list(FIGURE_FILES) if what == "all" else [what]
    out = FilePath(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise invalid("--out", f"cannot create {str(out)!r}: {exc}") from None
    field_at = times if field_at is None else field_at
    makers = {
        "maps": lambda: plot_uncertainty_panels(run, times),
        "field": lambda: plot_field(run, field_at, seed=seed),
        "diagnostics": lambda: plot_diagnostics(run),
    }
    files = []
    for kind in kinds:
        fig = makers[kind]()
        path = out / FIGURE_FILES[kind]
        fig.savefig(path, dpi=dpi)
        files.append(path)
    return files
