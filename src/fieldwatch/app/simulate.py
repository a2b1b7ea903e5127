"""``fieldwatch simulate`` and ``fieldwatch estimate``: what to run along, and the files written.

The engine is :mod:`fieldwatch.model.simulation` (Monte Carlo of Theorem 1)
and :func:`fieldwatch.model.kalman.estimate`; this module resolves the
command's target (a run directory, or a scenario and a trajectory CSV) and
writes its JSON, CSV and pictures.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from ..errors import NonFiniteError, invalid
from ..model.kalman import Estimate
from ..model.problem import as_array
from ..model.simulation import Simulation, flatten_numbers
from ..model.trajectory import Trajectory, path_from_samples
from .csv_io import read_trajectory_csv, write_readings_csv
from .scenario import Scenario, load_scenario

# --------------------------------------------------------------------------- the command line


def resolve_target(
    ref: str, trajectory: str | None = None
) -> tuple[Scenario, Trajectory | None, str]:
    """What ``fieldwatch simulate`` runs along: ``(scenario, path, label)``.

    ``ref`` is a run directory (written by :meth:`fieldwatch.methods.result.Solution.save`:
    its ``scenario.toml`` and trajectory are used), or a scenario name or file;
    then ``trajectory`` is a CSV (``t,x,y[,ux,uy]``), or None for the robot
    held at ``p0`` (path None).

    Raises
    ------
    InputError
        Missing or malformed files, or a trajectory given with a run directory.
    """
    from pathlib import Path as FilePath

    from .runs import load_run

    if FilePath(ref).is_dir():
        if trajectory is not None:
            raise invalid(
                "--trajectory", f"cannot be combined with a run directory ({ref}): it has its own"
            )
        run = load_run(ref)
        status = "verified" if run.solution.success else "NOT verified"
        label = f"run directory {ref} ({run.solution.method}, {status})"
        return run.scenario, run.path, f"{run.name}: along the solved trajectory of {label}"
    scenario = load_scenario(ref)
    if trajectory is not None:
        t, p, u = read_trajectory_csv(trajectory)
        return scenario, path_from_samples(t, p, u), f"{scenario.name}: along {trajectory}"
    p0 = scenario.problem.p0.tolist()
    who = "robot" if scenario.problem.m == 1 else f"{scenario.problem.m} robots"
    return scenario, None, f"{scenario.name}: {who} held at p0 = {p0}"


def plot_times(scenario: Scenario, times: Any = None, end: float | None = None) -> np.ndarray:
    """Times of the field panels: ``times``, else the scenario's, else 4 evenly spaced ones.

    All must lie in ``[t0, end]`` (``end`` defaults to ``tf``).
    """
    pr = scenario.problem
    end = pr.tf if end is None else end
    if times is not None:
        tau = as_array(list(times), "times").reshape(-1)
        bad = tau[(tau < pr.t0) | (tau > end)]
        if tau.size == 0 or bad.size:
            raise invalid("times", f"must lie in [{pr.t0}, {end:g}]; got {tau.tolist()}")
        return tau
    own = np.array([t for t in scenario.plot_times if pr.t0 <= t <= end])
    return own if own.size else np.linspace(pr.t0, end, 5)[1:]


def write_outputs(out_dir, scenario: Scenario, sim: Simulation, times: Any, report: dict) -> list:
    """Write ``error.png``, ``field.png``, ``simulation.csv``, ``readings.csv`` and
    ``summary.json`` into ``out_dir``; returns the paths."""
    from pathlib import Path as FilePath

    from .plot.simulation import plot_error, plot_fields

    # every number checked before any file is written
    try:
        text = json.dumps({"scenario": scenario.name, **report}, indent=2, allow_nan=False)
    except ValueError:
        bad = [k for k, v in flatten_numbers(report) if not np.isfinite(v)]
        raise NonFiniteError(f"the simulation's summary is not finite: {', '.join(bad)}") from None
    for name, a in (("P", sim.P), ("the measured error", sim.mean_error), ("x", sim.x)):
        if not np.all(np.isfinite(a)):
            raise NonFiniteError(f"the simulation overflowed: {name} is not finite")
    out = FilePath(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise invalid("out", f"cannot create {str(out)!r}: {exc}") from None
    files = []
    ax = plot_error(sim)
    ax.figure.savefig(out / "error.png", dpi=120)
    files.append(out / "error.png")
    if sim.x.shape[1]:
        plot_fields(scenario.problem, sim, times).savefig(out / "field.png", dpi=100)
        files.append(out / "field.png")
        write_readings_csv(out / "readings.csv", sim.sample(0))
        files.append(out / "readings.csv")
    lo, hi = sim.band(report["level"])
    names = ["t", "predicted", "filter", "measured_mean", "band_low", "band_high", "standard_error"]
    cols = [sim.t, sim.predicted, sim.filter_error, sim.mean_error, lo, hi, sim.standard_error]
    if sim.predicted is None:  # no column rather than a column of NaN
        del names[1], cols[1]
    np.savetxt(
        out / "simulation.csv",
        np.column_stack(cols),
        delimiter=",",
        header=",".join(names),
        comments="",
        fmt="%.10g",
    )
    files.append(out / "simulation.csv")
    (out / "summary.json").write_text(text + "\n", encoding="utf-8")
    files.append(out / "summary.json")
    return files


#: a reading this many of its prior standard deviations from zero is flagged
FAR_READING_SD = 1e6


def reading_warnings(problem, readings) -> list[str]:
    """What in a readings file the filter will take but the scenario does not expect.

    One line each, with the count: readings after the horizon's ``tf``; readings taken
    outside the domain; readings more than ``FAR_READING_SD`` standard deviations of the
    prior (``sqrt(C(p) Σ0 C(p)ᵀ + R)`` at the reading's position) from zero, a unit or
    sign slip rather than a measurement.
    """
    t, p, y = readings.t, readings.p, readings.y
    out = []
    late = t > problem.tf
    if late.any():
        out.append(f"{int(late.sum())} of {t.size} readings lie after the horizon's tf = "
                   f"{problem.tf:g} (the last at t = {t[-1]:.6g})")  # fmt: skip
    outside = ~problem.domain.contains(p)
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        (x0, x1), (y0, y1) = problem.domain.x, problem.domain.y
        out.append(f"{int(outside.sum())} of {t.size} readings were taken outside the domain "
                   f"[{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] (the first at ({p[k, 0]:.6g}, "
                   f"{p[k, 1]:.6g}), t = {t[k]:.6g})")  # fmt: skip
    C = problem.C(p)  # (N, n)
    R = float(np.max(np.diag(np.atleast_2d(problem.R_matrix))))
    with np.errstate(over="ignore", invalid="ignore"):
        sd = np.sqrt(np.einsum("ki,ij,kj->k", C, np.asarray(problem.Sigma0), C) + R)
        far = ~(np.abs(y) <= FAR_READING_SD * sd)
    if far.any():
        k = int(np.flatnonzero(far)[0])
        out.append(f"{int(far.sum())} of {t.size} readings are more than {FAR_READING_SD:g} "
                   f"prior standard deviations from zero (the first: {y[k]:.6g} at t = "
                   f"{t[k]:.6g}); a unit or sign slip?")  # fmt: skip
    return out


def write_estimate_outputs(out_dir, scenario: Scenario, est: Estimate, times: Any) -> list:
    """Write ``estimate.csv`` (``t,x,y,xhat_1..xhat_n,expected_error``) and ``field.png``.

    ``expected_error`` is ``tr(M P)`` with ``M = ∫CᵀC``, the filter's own
    expectation of ``∫_Q (φ̂ − φ)² dq`` (Theorem 1). A team's rows are its
    reading times, with ``x1,y1,…,xm,ym`` each robot's latest reading position
    (empty before its first). Returns the paths.
    """
    from pathlib import Path as FilePath

    from .plot.simulation import plot_estimate

    out = FilePath(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise invalid("out", f"cannot create {str(out)!r}: {exc}") from None
    pr = scenario.problem
    expected = np.einsum("ij,kji->k", pr.gram, est.P)
    names = ",".join(f"xhat_{i + 1}" for i in range(pr.n))
    where = "x,y"
    p = est.p
    if p.ndim == 3:
        where = ",".join(f"x{j},y{j}" for j in range(1, p.shape[1] + 1))
        p = p.reshape(p.shape[0], -1)
    table = np.column_stack([est.t, p, est.xhat, expected])
    header = f"t,{where},{names},expected_error"
    if np.all(np.isfinite(table)):
        np.savetxt(
            out / "estimate.csv", table, delimiter=",", header=header, comments="", fmt="%.17g"
        )
    else:  # a robot's position before its first reading: an empty cell
        lines = [header] + [
            ",".join("" if np.isnan(v) else f"{v:.17g}" for v in row) for row in table
        ]
        (out / "estimate.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    plot_estimate(pr, est, times).savefig(out / "field.png", dpi=100)
    return [out / "estimate.csv", out / "field.png"]
