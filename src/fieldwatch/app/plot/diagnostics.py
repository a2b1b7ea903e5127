"""Diagnostics of a solved run: ``tr(MΣ(t))``, speed, the Hamiltonian (8), the costates, the path
and the costs of the solver's candidates.

Long horizons. When the robot goes round many times within the horizon (paper-c:
about 140 laps of 1.42 s in 200 s) the time series over the whole horizon are
solid bands. :func:`plot_diagnostics` then adds a *detail window*
(:func:`detail_window`): the same panels over a few periods of the motion in
the middle of the horizon, the window shaded on the whole-horizon panels.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib import patheffects
from matplotlib.figure import Figure

from ...errors import invalid
from ...methods.contract import candidate_records
from ..runs import Run
from .drawing import TEAM_COLOURS, TRAIL, draw_site

#: the detail window is added when the horizon holds more than this many periods of the motion
DETAIL_ABOVE = 12
#: periods of the motion the detail window spans
DETAIL_PERIODS = 4
#: a sign change of a velocity component counts once the component has gone past this
#: fraction of its largest magnitude (the noise of a parked robot is no turn)
TURN_THRESHOLD = 0.1

_SPAN = dict(color="gold", alpha=0.6, lw=0, zorder=3)
#: a dark edge under a team's coloured lines (the light colours stay visible on white)
_EDGE = [patheffects.withStroke(linewidth=2.6, foreground="k")]


def _new_ax(ax, size=(6.0, 3.5)):
    return Figure(figsize=size, layout="constrained").add_subplot() if ax is None else ax


def _empty(ax, text: str, title: str):
    """An axes that says what is missing instead of drawing it."""
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize="medium")
    return ax


def motion_period(run: Run) -> float | None:
    r"""The period of the robot's motion, from the turns of its velocity; None if it hardly turns.

    A turn of a velocity component ``u_i(t)`` is a change of its sign, counted
    only once ``u_i`` has gone past ``±TURN_THRESHOLD · max|u_i|`` since the
    last turn (so that the numerical noise about a parked robot is no turn). A
    closed loop turns each component twice a period; over the ``k ≥ 3`` turn
    times ``τ_1 … τ_k`` of the component that turns more often,

    .. math:: T = 2\, (τ_k − τ_1) / (k − 1)

    (twice the mean time between turns).

    Returns
    -------
    float or None
        ``T``, or None when neither component turns three times.
    """
    sol = run.solution
    best: tuple[int, float] | None = None
    for v in sol.u.reshape(sol.t.size, -1).T:  # each component (of each robot of a team)
        big = np.abs(v) > TURN_THRESHOLD * np.max(np.abs(v))
        sign, when = np.sign(v[big]), sol.t[big]
        turns = when[1:][sign[1:] != sign[:-1]]
        if turns.size >= 3 and (best is None or turns.size > best[0]):
            best = (turns.size, 2.0 * float(turns[-1] - turns[0]) / (turns.size - 1))
    return None if best is None else best[1]


def detail_window(
    run: Run, periods: float = DETAIL_PERIODS, above: float = DETAIL_ABOVE
) -> tuple[float, float] | None:
    """The detail window of :func:`plot_diagnostics`, or None when the horizon needs none.

    The rule: with ``T`` the :func:`motion_period`, a horizon ``[t0, tf]``
    longer than ``above · T`` (12 periods) gets the window of ``periods · T``
    (4 periods) centred on ``(t0 + tf) / 2``. A robot that hardly turns (a
    straight flight, then parked: no period), or a horizon of ``above`` periods
    or fewer, needs none.

    Parameters
    ----------
    run : Run
    periods : float
        Width of the window in periods, ``0 < periods <= above``.
    above : float

    Returns
    -------
    (float, float) or None
    """
    if not (np.isfinite(above) and 0 < periods <= above):
        raise invalid("periods", f"must satisfy 0 < periods <= above = {above!r}; got {periods!r}")
    T = motion_period(run)
    t0, tf = float(run.solution.t[0]), float(run.solution.t[-1])
    if T is None or tf - t0 <= above * T:
        return None
    mid, half = 0.5 * (t0 + tf), 0.5 * periods * T
    return mid - half, mid + half


def _samples(run: Run, window: tuple[float, float] | None):
    """The solution's samples in ``window`` (all of them without one); checks ``window``."""
    if window is None:
        return slice(None)
    a, b = _check_window(run, window)
    return (run.solution.t >= a) & (run.solution.t <= b)


def _time_axis(ax, run: Run, window, ylabel: str, title: str, from_zero: bool = False):
    """Label a time-series panel; its x range the horizon or the window."""
    t = run.solution.t
    ax.set_xlim(*((t[0], t[-1]) if window is None else window))
    ax.set_xlabel("t")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize="medium")
    if from_zero and window is None:
        ax.set_ylim(bottom=0)
    return ax


def _gid(name: str, window) -> str:
    return name if window is None else f"{name}_detail"


def plot_trace(run: Run, ax=None, window: tuple[float, float] | None = None):
    """``tr(MΣ(t))`` (the running estimation cost) over time; returns ``ax``.

    ``window = (a, b)``: only the samples in ``[a, b]`` (``t0 <= a < b <= tf``, two
    samples or more), the y range fitted to them.
    """
    ax = _new_ax(ax)
    sol, k = run.solution, _samples(run, window)
    ax.plot(sol.t[k], sol.trace_MSigma[k], color="C0", gid=_gid("trace_MSigma", window))
    title = f"estimation: ∫ tr(MΣ) dt = {sol.estimation_cost:.6g}" if window is None else "tr(MΣ)"
    return _time_axis(ax, run, window, "tr(MΣ(t))", title, from_zero=True)


def plot_speed(run: Run, ax=None, window: tuple[float, float] | None = None):
    """Speed ``‖u(t)‖``; returns ``ax``. ``window`` as for :func:`plot_trace`."""
    ax = _new_ax(ax)
    sol, k = run.solution, _samples(run, window)
    speed = np.linalg.norm(sol.u[k], axis=-1)  # a team's: (k, m), one line per robot
    if speed.ndim == 2:
        for j in range(speed.shape[1]):
            colour = TEAM_COLOURS[j % len(TEAM_COLOURS)]
            ax.plot(sol.t[k], speed[:, j], color=colour, gid=_gid("speed", window),
                    path_effects=_EDGE, label=f"robot {j + 1}")
        ax.legend(fontsize="small")
    else:
        ax.plot(sol.t[k], speed, color="C1", gid=_gid("speed", window))
    title = f"speed: control cost {sol.control_cost:.6g}" if window is None else "speed"
    return _time_axis(ax, run, window, "‖u(t)‖", title, from_zero=True)


def plot_hamiltonian(run: Run, ax=None, window: tuple[float, float] | None = None):
    """Hamiltonian ``H(t)`` (8), constant along an optimum; returns ``ax``.

    The y-range is at least ±5 % of ``|H̄|`` so that a constant ``H`` is drawn
    flat; the title gives the relative drift ``(max H − min H) / |H̄|`` (over
    the whole horizon). ``window`` as for :func:`plot_trace`.
    """
    ax = _new_ax(ax)
    sol = run.solution
    if sol.H is None or sol.H.size != sol.t.size:
        return _empty(ax, "no Hamiltonian in this run", "Hamiltonian H(t)")
    mean = float(np.mean(sol.H))
    drift = float(np.ptp(sol.H)) / max(abs(mean), 1e-300)
    k = _samples(run, window)
    t, H = sol.t[k], sol.H[k]
    ax.plot(t, H, color="C2", gid=_gid("hamiltonian", window))
    centre = float(np.mean(H))
    half = max(0.05 * abs(centre), 0.6 * float(np.ptp(H)), 1e-12)
    ax.set_ylim(centre - half, centre + half)
    title = f"Hamiltonian: {mean:.6g}, relative drift {drift:.1e}" if window is None else "H(t)"
    return _time_axis(ax, run, window, "H(t)", title)


def plot_costates(run: Run, ax=None, which: str = "lam", window: tuple[float, float] | None = None):
    """Costates: ``λ(t)`` (``which="lam"``) or the entries ``Λ_ij(t)``, ``i ≤ j`` (``"Lam"``).

    Returns ``ax``. ``window`` as for :func:`plot_trace`.
    """
    if which not in ("lam", "Lam"):
        raise invalid("which", f"must be 'lam' or 'Lam'; got {which!r}")
    ax = _new_ax(ax)
    sol = run.solution
    data = sol.lam if which == "lam" else sol.Lam
    if data is None or data.shape[0] != sol.t.size:
        symbol = "λ" if which == "lam" else "Λ"
        return _empty(ax, f"no costate {symbol} in this run", f"costate {symbol}(t)")
    k = _samples(run, window)
    t, data = sol.t[k], data[k]
    if which == "lam":
        for i, name in enumerate(("λ_x", "λ_y")):
            ax.plot(t, data[:, i], label=name, gid=_gid(f"lam{i}", window))
        title = "costate λ(t) of p (u = −λ)"
    else:
        n = data.shape[1]
        for i in range(n):
            for j in range(i, n):
                gid = _gid(f"Lam{i}{j}", window)
                ax.plot(t, data[:, i, j], label=f"Λ_{i + 1}{j + 1}", gid=gid)
        title = "costate Λ(t) of Σ"
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.legend(fontsize="small", ncols=2)
    return _time_axis(ax, run, window, "", title)


def candidate_costs(run: Run) -> list[dict]:
    """The solver's candidates that reached a cost: ``label, cost, verified, chosen, end``.

    ``end`` is the candidate's final position (or None), from the diagnostics.
    """
    diag = run.solution.diagnostics or {}
    chosen = diag.get("chosen")
    return [
        dict(
            label=rec.start,
            cost=float(rec.cost),
            verified=rec.verified,
            chosen=rec.start == chosen,
            end=rec.end_position,
        )
        for rec in candidate_records(diag)
        if rec.cost is not None and rec.outcome != "screened"
    ]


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
        c["label"] + (" → ends ({:.1f}, {:.1f})".format(*c["end"]) if _is_point(c["end"]) else "")
        for c in cands
    ]
    ax.set_yticks(y, labels, fontsize="small")
    ax.set_xlim(0, costs.max() * 1.45)
    ax.set_xlabel("cost J")
    ax.set_title(f"candidates: {len(cands)} of {total} reached a cost", fontsize="medium")
    return ax


def _is_point(end: Any) -> bool:
    """One robot's end ``[x, y]`` (a team's nested list is not drawn in a label)."""
    return isinstance(end, (list, tuple)) and len(end) == 2 and all(
        isinstance(v, (int, float)) for v in end
    )


def plot_diagnostics(run: Run, fig=None, detail: Any = "auto") -> Figure:
    """``tr(MΣ)``, speed, Hamiltonian, costates, the path and (with several) the candidates' costs.

    Parameters
    ----------
    run : Run
    fig : Figure, optional
        An empty figure to draw into.
    detail : "auto", None or (float, float)
        A detail window: the six panels drawn again over ``[a, b]``, below the
        whole horizon, the window shaded in gold on the whole-horizon panels.
        ``"auto"``: the window of :func:`detail_window`, which is 4 periods of
        the motion mid-horizon when the horizon holds more than 12 of them (a
        fast loop: the whole-horizon series are solid bands), else none.
        None: none. ``(a, b)``: that window, ``t0 <= a < b <= tf``, holding two or
        more of the solution's samples.

    Returns
    -------
    Figure
        The whole-horizon lines carry the ``gid`` of their quantity
        (``"trace_MSigma"``, ``"speed"``, ``"hamiltonian"``, ``"lam0"``,
        ``"Lam01"``...), the detail lines the same with ``"_detail"``.
    """
    window = _check_detail(run, detail)
    several = len(candidate_costs(run)) > 1
    blocks = ["horizon"] + (["detail"] if window else []) + (["candidates"] if several else [])
    inches = {"horizon": 5.6, "detail": 5.4, "candidates": 2.4}  # and 0.4 for the title
    if fig is None:
        fig = Figure(figsize=(13.0, 0.4 + sum(inches[b] for b in blocks)), layout="constrained")
    subfigs = fig.subfigures(len(blocks), 1, height_ratios=[inches[b] for b in blocks])
    subfigs = dict(zip(blocks, np.atleast_1d(subfigs), strict=True))
    _draw_panels(run, subfigs["horizon"].subplots(2, 3).ravel(), None, window)
    if window is not None:
        a, b = window
        T = motion_period(run)
        what = "" if T is None else f", {(b - a) / T:.3g} periods of the motion (T ≈ {T:.3g} s)"
        t0, tf = run.solution.t[0], run.solution.t[-1]
        head = f"whole horizon, t in [{t0:.5g}, {tf:.5g}] (gold: the detail window below)"
        subfigs["horizon"].suptitle(head, fontsize="medium")
        subfigs["detail"].suptitle(f"detail: t in [{a:.5g}, {b:.5g}]{what}", fontsize="medium")
        _draw_panels(run, subfigs["detail"].subplots(2, 3).ravel(), window, None)
    if several:
        plot_candidates(run, subfigs["candidates"].add_subplot())
    fig.suptitle(f"{run.label}: diagnostics")
    return fig


def _draw_panels(run: Run, axes, window, shade) -> None:
    """The six panels over the horizon or ``window``; ``shade`` a window to mark on them."""
    plot_trace(run, axes[0], window)
    plot_speed(run, axes[1], window)
    plot_hamiltonian(run, axes[2], window)
    plot_costates(run, axes[3], "lam", window)
    plot_costates(run, axes[4], "Lam", window)
    _plot_path(run, axes[5], window)
    if shade is not None:
        for ax in axes[:5]:
            if ax.get_lines():
                ax.axvspan(*shade, gid="detail_window", **_SPAN)


def _check_detail(run: Run, detail: Any) -> tuple[float, float] | None:
    if isinstance(detail, str):
        if detail != "auto":
            raise invalid("detail", f"must be 'auto', None or (start, end); got {detail!r}")
        return detail_window(run)
    return None if detail is None else _check_window(run, detail, "detail")


def _check_window(run: Run, window: Any, param: str = "window") -> tuple[float, float]:
    """``(a, b)`` with ``t0 <= a < b <= tf`` and two or more of the solution's samples in it."""
    t = run.solution.t
    try:
        a, b = (float(x) for x in window)
    except (TypeError, ValueError):
        raise invalid(param, f"must be (start, end) in the horizon; got {window!r}") from None
    if not t[0] <= a < b <= t[-1]:
        raise invalid(param, f"must satisfy t0 <= start < end <= tf = {t[-1]:g}; got {[a, b]}")
    if np.count_nonzero((t >= a) & (t <= b)) < 2:
        raise invalid(param, f"must hold two or more of the solution's times; got {[a, b]}")
    return a, b


def _plot_path(run: Run, ax, window: tuple[float, float] | None = None):
    """The path in the domain, coloured dots at equal time steps.

    With ``window``: only the samples in it, zoomed on them.
    """
    pr, sol = run.problem, run.solution
    k = _samples(run, window)
    p = sol.p[k]
    a, b = (run.t0, run.tf) if window is None else window
    tau = np.linspace(a, b, 11)
    pts = run.position(tau)
    if p.ndim == 3:  # a team: one colour per robot, the time dots on every path
        for j in range(p.shape[1]):
            colour = TEAM_COLOURS[j % len(TEAM_COLOURS)]
            ax.plot(p[:, j, 0], p[:, j, 1], color=colour, lw=1.4, path_effects=_EDGE,
                    gid=_gid("path", window))
        p, pts = p.reshape(-1, 2), pts.reshape(-1, 2)
        tau = np.repeat(tau, pr.m)
    else:
        ax.plot(p[:, 0], p[:, 1], **TRAIL, gid=_gid("path", window))
    sc = ax.scatter(pts[:, 0], pts[:, 1], c=tau, cmap="plasma", s=18, zorder=4)
    draw_site(ax, pr)
    c = pr.basis.centres
    ax.plot(c[:, 0], c[:, 1], "x", color="C3", ms=8, mew=2)
    if window is None:
        ax.plot(pr.P0[:, 0], pr.P0[:, 1], "ks", ms=6)
        ax.set_xlim(*pr.domain.x)
        ax.set_ylim(*pr.domain.y)
        ax.set_title("path (■ start, × centres)", fontsize="medium")
    else:
        lo, hi = p.min(axis=0), p.max(axis=0)
        pad = 0.15 * max(float(np.max(hi - lo)), 1e-9)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_title("path", fontsize="medium")
    ax.set_aspect("equal")
    ax.figure.colorbar(sc, ax=ax, label="t")
    return ax
