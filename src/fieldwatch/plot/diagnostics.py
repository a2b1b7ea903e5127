"""Diagnostics of a solved run: ``tr(MΣ(t))``, speed, the Hamiltonian (8), the costates, the path
and the costs of the solver's candidates.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..errors import invalid
from .drawing import TRAIL
from .run import Run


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
    ax.plot(sol.p[:, 0], sol.p[:, 1], **TRAIL)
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
