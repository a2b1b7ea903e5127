"""``fieldwatch fit``: learn A, Q and R from readings; the run directory it writes.

The engine is :func:`fieldwatch.model.likelihood.fit_model` (maximum likelihood
through the Kalman filter's innovations). This module reads the scenario and
the readings, fits, and writes a run directory atomically
(:func:`fieldwatch.rundir.write_run_dir`):

- ``scenario.toml``: the input with ``[dynamics]`` and ``[sensor]`` replaced by
  the estimates (``[basis] sigma`` too with ``--fit-sigma``) and ``Sigma0`` the
  filter's posterior at the last reading (or the stationary covariance); every
  command loads it as it stands;
- ``fit.json``: each parameter's estimate, standard error and 95 % interval,
  ``log L``, AIC, BIC, the number of readings, the iterations and the status;
- ``residuals.png``: the standardised innovations over time, their
  autocorrelation and a normal QQ plot;
- with ``--compare``, ``compare.json``: every structure of A and Q ranked by BIC
  and by the held-out predictive log-likelihood of the last 20 % of the readings
  (:func:`fieldwatch.model.likelihood.compare_structures`); the run is then the
  fit of the structure BIC ranks first.

A fit that does not converge writes nothing: it is reported, not presented as
an estimate.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..errors import NonFiniteError
from ..model.kalman import Readings
from ..model.likelihood import Comparison, FitResult, compare_structures, fit_model
from ..rundir import write_run_dir
from .scenario import Scenario, scenario_to_toml

#: lags of the autocorrelation panel
ACF_LAGS = 40


def fit_scenario(
    scenario: Scenario,
    readings: Readings,
    *,
    a: str = "diagonal",
    q: str = "diagonal",
    fit_sigma: bool = False,
    sigma0: str = "posterior",
    starts: int = 1,
    seed: int = 0,
) -> tuple[Scenario, FitResult]:
    """Fit a scenario's model to readings: the fitted scenario and the fit.

    The scenario's ``[dynamics]`` and ``[sensor]`` (and ``σ_c``) are the start;
    everything else (domain, centres, ``K``, ``p0``, horizon, cost, guess) is kept.
    See :func:`fieldwatch.model.likelihood.fit_model` for the options.
    """
    fit = fit_model(
        scenario.problem, readings, a=a, q=q, fit_sigma=fit_sigma, sigma0=sigma0,
        starts=starts, seed=seed,
    )
    return replace(scenario, problem=fit.problem), fit


def fit_document(scenario: Scenario, fit: FitResult, readings_path: str | None = None) -> str:
    """``fit.json``'s text (finite numbers only; an infinite standard error is ``null``)."""
    doc: dict[str, Any] = {"scenario": scenario.name}
    if readings_path is not None:
        doc["readings"] = str(readings_path)
    doc.update(fit.summary())
    try:
        return json.dumps(doc, indent=2, allow_nan=False) + "\n"
    except ValueError as exc:
        raise NonFiniteError(f"the fit's summary is not finite, so not written: {exc}") from None


def autocorrelation(z: np.ndarray, lags: int = ACF_LAGS) -> np.ndarray:
    """Sample autocorrelation of ``z`` at lags 1 … ``lags``, shape (lags,)."""
    z = np.asarray(z, dtype=float) - np.mean(z)
    denom = float(z @ z)
    lags = min(lags, z.size - 1)
    return np.array([float(z[:-k] @ z[k:]) / denom for k in range(1, lags + 1)])


def plot_residuals(fit: FitResult):
    """The standardised innovations ``e_k/√S_k``: over time, their autocorrelation with the
    ``±1.96/√N`` band of white noise, and a normal QQ plot. Returns the Figure."""
    from matplotlib.figure import Figure
    from scipy import stats

    t, z = fit.innovations["t"], fit.innovations["z"]
    fig = Figure(figsize=(12, 3.8), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(1, 3, width_ratios=[2.2, 1, 1])
    ax1.plot(t, z, ".", ms=1.5, color="C0", alpha=0.5)
    ax1.axhline(0, color="k", lw=0.6)
    for s in (-1.96, 1.96):
        ax1.axhline(s, color="k", ls="--", lw=0.6)
    ax1.set_xlabel("t")
    ax1.set_ylabel("e_k / √S_k")
    ax1.set_title(f"Standardised innovations ({z.size} readings)")
    acf = autocorrelation(z)
    lags = np.arange(1, acf.size + 1)
    ax2.vlines(lags, 0, acf, color="C0")
    band = 1.96 / math.sqrt(z.size)
    ax2.axhspan(-band, band, color="0.85")
    ax2.axhline(0, color="k", lw=0.6)
    ax2.set_xlabel("lag (readings)")
    ax2.set_title("Autocorrelation")
    (osm, osr), (slope, intercept, _) = stats.probplot(z, dist="norm")
    ax3.plot(osm, osr, ".", ms=2, color="C0")
    ax3.plot(osm, slope * osm + intercept, "k-", lw=0.8)
    lim = float(max(abs(osm).max(), abs(osr).max()))
    ax3.plot([-lim, lim], [-lim, lim], color="0.6", ls=":", lw=0.8)
    ax3.set_xlabel("normal quantile")
    ax3.set_ylabel("sample quantile")
    ax3.set_title("Normal QQ")
    return fig


def compare_document(scenario: Scenario, rows: list[Comparison]) -> str:
    """``compare.json``'s text: one entry per structure, in BIC order."""
    doc = {"scenario": scenario.name, "structures": [r.summary() for r in rows]}
    try:
        return json.dumps(doc, indent=2, allow_nan=False) + "\n"
    except ValueError as exc:
        raise NonFiniteError(f"the comparison is not finite, so not written: {exc}") from None


def write_fit(
    target: str | FilePath,
    scenario: Scenario,
    fit: FitResult,
    readings_path: str | None = None,
    comparison: list[Comparison] | None = None,
) -> FilePath:
    """Write the run directory (atomically: a temporary folder renamed into place).

    Everything is computed before the folder is made; an error leaves no file.
    """
    toml_text = scenario_to_toml(scenario)
    json_text = fit_document(scenario, fit, readings_path)
    compare_text = None if comparison is None else compare_document(scenario, comparison)
    fig = plot_residuals(fit)

    def fill(tmp: FilePath) -> None:
        (tmp / "scenario.toml").write_text(toml_text, encoding="utf-8")
        (tmp / "fit.json").write_text(json_text, encoding="utf-8")
        if compare_text is not None:
            (tmp / "compare.json").write_text(compare_text, encoding="utf-8")
        fig.savefig(tmp / "residuals.png", dpi=110)

    return write_run_dir(target, fill)


def _number(v: float) -> str:
    return f"{v:.6g}" if np.isfinite(v) else "inf"


def fit_lines(name: str, fit: FitResult) -> list[str]:
    """The terminal's report: each estimate ± its standard error, then log L, AIC, BIC."""
    par = fit.par
    lines = [
        f"fit {name}: A {par.a}, Q {par.q}{', sigma fitted' if par.fit_sigma else ''}; "
        f"{fit.n_readings} readings, {fit.n_params} parameters: {fit.status}",
    ]
    width = max(len(k) for k in fit.estimates)
    for k, v in fit.estimates.items():
        lo, hi = fit.ci95[k]
        lines.append(
            f"  {k:<{width}} = {v:<12.6g} ± {_number(fit.stderr[k]):<10} "
            f"95 % [{_number(lo)}, {_number(hi)}]"
        )
    lines.append(
        f"  log L = {fit.loglik:.10g}, AIC = {fit.aic:.10g}, BIC = {fit.bic:.10g} "
        f"({fit.iterations} iterations, {fit.seconds:.1f} s)"
    )
    for words in fit.identifiability:
        lines.append(f"  not identifiable: {words}")
    return lines


def compare_lines(name: str, rows: list[Comparison]) -> list[str]:
    """``--compare``'s table: each structure's k, log L, BIC, held-out log L and ranks."""
    first = rows[0]
    held = first.heldout
    lines = [
        f"compare {name}: {len(rows)} structures; BIC on {first.fit.n_readings} readings, "
        f"held-out log L of the last {held.n_heldout} given the first {held.n_readings}",
        f"  {'A':<9} {'Q':<9} {'k':>4} {'log L':>14} {'BIC':>14} {'held-out log L':>15}"
        f" {'BIC rank':>8} {'held-out rank':>13}",
    ]

    def rank(v: int | None) -> str:
        return "-" if v is None else str(v)

    for r in rows:
        if r.success:
            status = ""
        elif not r.fit.success:
            status = f"  ({r.fit.status})"
        else:
            status = f"  (held-out fit: {r.heldout.status})"
        lines.append(
            f"  {r.a:<9} {r.q:<9} {r.fit.n_params:>4} {r.fit.loglik:>14.8g} {r.fit.bic:>14.8g}"
            f" {r.heldout.heldout_loglik:>15.8g} {rank(r.bic_rank):>8}"
            f" {rank(r.heldout_rank):>13}{status}"
        )
    return lines


def fit_command(
    scenario_ref: str,
    readings_path: str,
    *,
    out: str | None = None,
    a: str = "diagonal",
    q: str = "diagonal",
    fit_sigma: bool = False,
    sigma0: str = "posterior",
    starts: int = 1,
    seed: int = 0,
    compare: bool = False,
) -> int:
    """``fieldwatch fit``: returns the exit status (0 converged and written, 1 not converged).

    With ``compare``, every structure is fitted (``a`` and ``q`` are then not used), the
    table is printed and the run is the fit of the structure BIC ranks first.

    The output is checked before any work (only a run directory or an empty one is
    replaced); bad input raises :class:`~fieldwatch.errors.InputError` (exit 2) with
    nothing written.
    """
    import os
    import sys

    from ..rundir import check_output, default_out
    from .csv_io import read_readings_csv
    from .scenario import builtin_names, load_scenario

    scenario = load_scenario(scenario_ref)
    target_name = out if out is not None else os.path.join("runs", f"{scenario.name}-fit")
    protect = [scenario_ref] if scenario_ref not in builtin_names() else []
    with default_out(out is None, "runs/<name>-fit"):
        target = check_output(target_name, protect=[*protect, readings_path])
    readings = read_readings_csv(readings_path)
    comparison = None
    if compare:
        comparison = compare_structures(
            scenario.problem, readings, fit_sigma=fit_sigma, sigma0=sigma0, starts=starts,
            seed=seed,
        )
        print("\n".join(compare_lines(scenario.name, comparison)))
        if comparison[0].bic_rank is None:
            print("fieldwatch: no structure's fit converged, nothing written", file=sys.stderr)
            return 1
        fit = comparison[0].fit
        fitted = replace(scenario, problem=fit.problem)
    else:
        fitted, fit = fit_scenario(
            scenario, readings, a=a, q=q, fit_sigma=fit_sigma, sigma0=sigma0, starts=starts,
            seed=seed,
        )
    if not fit.success:
        lines = fit_lines(scenario.name, fit)
        print(lines[0])
        print(f"fieldwatch: the fit did not converge, nothing written: {fit.message}",
              file=sys.stderr)
        return 1
    run_dir = write_fit(target, fitted, fit, readings_path, comparison)
    print("\n".join(fit_lines(scenario.name, fit)))
    files = "scenario.toml, fit.json, residuals.png" + (", compare.json" if compare else "")
    print(f"  wrote {run_dir}: {files}")
    return 0
