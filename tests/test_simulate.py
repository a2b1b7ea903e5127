"""Monte Carlo of field, sensor and filter: Theorem 1, the discretisation's order, the CLI."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from scipy.special import ndtri

from fieldwatch.app.cli import main
from fieldwatch.app.csv_io import read_readings_csv, write_readings_csv
from fieldwatch.app.scenario import scenario_to_toml
from fieldwatch.app.simulate import write_outputs
from fieldwatch.errors import InputError, NonFiniteError
from fieldwatch.methods import Solution, Status
from fieldwatch.model.judge import evaluate
from fieldwatch.model.kalman import estimate
from fieldwatch.model.simulation import (
    _Progress,
    default_dt,
    filter_covariance,
    memory_estimate,
    simulate,
    summary,
    time_grid,
)
from fieldwatch.model.trajectory import path_from_samples


def _patrol(problem, knots: int = 201):
    """Back and forth between paper-b's centres: x = 30 + 10 sin(t − π/6), from p0 = (25, 25)."""
    t = np.linspace(problem.t0, problem.tf, knots)
    a = t - np.pi / 6
    p = np.column_stack([30 + 10 * np.sin(a), np.full_like(t, 25.0)])
    u = np.column_stack([10 * np.cos(a), np.zeros_like(t)])
    return path_from_samples(t, p, u)


def _z_family(n_times: int, alpha: float = 0.01) -> float:
    """Two-sided Bonferroni threshold: all n_times |z| below it with probability >= 1 − alpha."""
    return float(ndtri(1 - alpha / (2 * n_times)))


@pytest.fixture(scope="module")
def patrol_b(paper_b):
    return _patrol(paper_b.problem)


@pytest.fixture(scope="module")
def theorem1_b(paper_b, patrol_b):
    """4000 seeded runs of paper-b (its whole horizon) along the patrol, dt = 0.01."""
    return simulate(paper_b.problem, patrol_b, runs=4000, seed=20140604, dt=0.01)


# ------------------------------------------------------------------ Theorem 1


def test_theorem1_mean_error_within_the_monte_carlo_band(theorem1_b):
    sim = theorem1_b
    z = (sim.mean_error - sim.predicted) / sim.standard_error
    # at t0 the error is x0ᵀMx0 with x0 ~ N(0, Σ0): noisy like any other time
    assert np.max(np.abs(z)) < _z_family(z.size)
    integ = sim.integrated()
    assert abs(integ["measured"] - integ["predicted"]) < 3 * integ["standard_error"]
    # the pointwise 95% band holds the prediction most of the time (a loose check: the
    # times are strongly correlated, so the covered fraction varies much from seed to seed)
    assert summary(sim)["coverage"] > 0.6
    # the comparison is not blurred by the discretisation: bias far below the MC noise
    assert np.max(np.abs(sim.filter_error - sim.predicted)) < 0.01 * np.min(sim.standard_error)


def test_theorem1_check_fails_for_a_perturbed_gain(paper_b, patrol_b, theorem1_b):
    """Same seed, the gain ×3: the measured error leaves the band that held the Kalman filter's.

    A gain ×1.5 raises E∫(φ̂ − φ)² by only ~0.6 % on paper-b (the Kalman gain is a
    minimum, so the loss is quadratic in the gain's error): about 1.3 standard errors
    of the time integral with 4000 runs, too little to detect. ×3 raises it ~8.5 %.
    """
    sim = simulate(paper_b.problem, patrol_b, runs=4000, seed=20140604, dt=0.01, gain_scale=3.0)
    z = (sim.mean_error - sim.predicted) / sim.standard_error
    outside = np.abs(z) > _z_family(z.size)
    assert outside.mean() > 0.3
    integ = sim.integrated()
    assert (integ["measured"] - integ["predicted"]) / integ["standard_error"] > 8
    # the suboptimal filter's own covariance still predicts its errors
    zf = (sim.mean_error - sim.filter_error) / sim.standard_error
    assert np.max(np.abs(zf)) < _z_family(z.size)
    # why ×1.5 would not do: its expected shift, known exactly from P
    _, P15, _ = filter_covariance(paper_b.problem, patrol_b, 0.01, gain_scale=1.5)
    shift = np.einsum("ij,kji->k", paper_b.problem.gram, P15)[1:] / theorem1_b.predicted[1:] - 1
    assert 0 < shift.min() and shift.max() < 0.02


def test_theorem1_on_paper_c_strong_sensor(paper_c):
    """K = 30: the filter is fast (rate ~20/s); the first 2 s of case C at the default step."""
    pr = paper_c.problem.replace(tf=2.0)
    sim = simulate(pr, runs=2000, seed=11)
    assert sim.dt == pytest.approx(default_dt(pr), rel=0.01)
    z = (sim.mean_error - sim.predicted) / sim.standard_error
    assert np.max(np.abs(z)) < _z_family(z.size)
    integ = sim.integrated()
    assert abs(integ["measured"] - integ["predicted"]) < 3 * integ["standard_error"]


# ------------------------------------------------------------------ the discretisation


def test_filter_covariance_converges_to_riccati_at_order_2(paper_b, patrol_b):
    """Readings at step midpoints make P a Strang splitting of eq. (6): error ∝ dt²."""
    pr = paper_b.problem
    common = np.linspace(pr.t0, pr.tf, 51)  # on every grid below
    Sigma = evaluate(pr, patrol_b, t_eval=common).Sigma
    dts = np.array([0.2, 0.1, 0.05, 0.025])
    err = []
    for dt in dts:
        t, P, _ = filter_covariance(pr, patrol_b, dt)
        idx = np.searchsorted(t, common - 1e-9)
        np.testing.assert_allclose(t[idx], common, atol=1e-12)
        err.append(np.max(np.abs(P[idx] - Sigma)))
    slope = np.polyfit(np.log(dts), np.log(err), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.1)
    assert err[-1] < 1e-4 * np.max(np.abs(Sigma))


def test_closed_form_field_error_against_grid_quadrature(paper_b, patrol_b):
    pr = paper_b.problem
    sim = simulate(pr, patrol_b, runs=3, keep=3, seed=2, dt=0.05, predict=False)
    xg, wg = np.polynomial.legendre.leggauss(40)

    def nodes(lo, hi, panels=8):
        edges = np.linspace(lo, hi, panels + 1)
        half, mid = np.diff(edges) / 2, (edges[1:] + edges[:-1]) / 2
        return (mid[:, None] + half[:, None] * xg).ravel(), (half[:, None] * wg).ravel()

    x, wx = nodes(*pr.domain.x)
    y, wy = nodes(*pr.domain.y)
    q = np.stack(np.meshgrid(x, y), axis=-1)
    W = np.outer(wy, wx)
    Cq = pr.C(q)
    for k in (0, 57, 200):
        for r in range(3):
            phi = Cq @ sim.x[k, r]
            phi_hat = Cq @ sim.xhat[k, r]
            quad = float(np.sum(W * (phi_hat - phi) ** 2))
            assert sim.errors[k, r] == pytest.approx(quad, rel=1e-10)


def test_default_dt_and_grid(paper_b, paper_c):
    assert default_dt(paper_b.problem) == pytest.approx(0.01)  # duration / 1000
    assert default_dt(paper_c.problem) == pytest.approx(0.25 / (0.99 + 30 * np.sqrt(0.5)))
    t = time_grid(paper_b.problem, 0.3)
    assert t[0] == 0.0 and t[-1] == 10.0 and np.diff(t).max() <= 0.3
    np.testing.assert_allclose(np.diff(t), 10 / 34)


# ------------------------------------------------------------------ runs, batches, seeds


def test_vectorised_runs_equal_one_by_one(paper_b, patrol_b):
    pr = paper_b.problem
    kw = dict(seed=5, dt=0.02, predict=False)
    together = simulate(pr, patrol_b, runs=5, keep=5, batch=2, **kw)
    for r in range(5):
        alone = simulate(pr, patrol_b, runs=1, first_run=r, **kw)
        for name in ("x", "xhat", "y", "errors"):
            np.testing.assert_allclose(
                getattr(alone, name)[:, 0], getattr(together, name)[:, r], rtol=1e-12, atol=1e-12
            )
        np.testing.assert_allclose(alone.integrated_error[0], together.integrated_error[r])
    np.testing.assert_allclose(together.mean_error, together.errors.mean(axis=1), rtol=1e-10)
    np.testing.assert_allclose(together.std_error, together.errors.std(axis=1, ddof=1), rtol=1e-8)
    # and the batch size does not matter
    other = simulate(pr, patrol_b, runs=5, keep=5, batch=64, **kw)
    np.testing.assert_allclose(other.errors, together.errors, rtol=1e-12, atol=1e-12)


def test_seeds_matter_and_repeat(paper_a):
    pr = paper_a.problem
    a = simulate(pr, runs=3, seed=1, dt=0.1, predict=False)
    b = simulate(pr, runs=3, seed=1, dt=0.1, predict=False)
    c = simulate(pr, runs=3, seed=2, dt=0.1, predict=False)
    np.testing.assert_array_equal(a.integrated_error, b.integrated_error)
    assert not np.allclose(a.integrated_error, c.integrated_error)


def test_initial_state_and_process_noise_statistics(paper_a):
    """Held far from the basis the robot learns nothing: x̂ stays 0 and e = −x, Var x = P."""
    pr = paper_a.problem  # p0 = (0, 0) is ~4 σ_c from the centre (20, 25)
    sim = simulate(pr, runs=20000, seed=9, dt=0.5, predict=False)
    # the error's mean matches tr(MP) where P ≈ e^{2At}Σ0 + Q(1 − e^{2At})/(−2A)
    z = (sim.mean_error - sim.filter_error) / sim.standard_error
    assert np.max(np.abs(z)) < _z_family(z.size)
    t = sim.t
    stat = 3.0 * np.exp(-1.98 * t) + 5.0 * (1 - np.exp(-1.98 * t)) / 1.98
    np.testing.assert_allclose(sim.P[:, 0, 0], stat, rtol=1e-6)


# ------------------------------------------------------------------ the estimator on simulations


def test_estimator_on_a_csv_of_simulated_readings(tmp_path, paper_b, patrol_b):
    pr = paper_b.problem
    sim = simulate(pr, patrol_b, runs=1, seed=3, dt=0.01, predict=False)
    f = tmp_path / "readings.csv"
    write_readings_csv(f, sim.sample(0))
    est = estimate(pr, read_readings_csv(f))
    # the estimator is the simulator's filter: identical estimates on the grid
    xh, P = est.at(sim.t)
    np.testing.assert_allclose(xh, sim.xhat[:, 0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(P, sim.P, rtol=1e-9)
    # and its field estimate on a grid is C(q) x̂
    grid, phi, _ = est.field([5.0], nx=20)
    np.testing.assert_allclose(phi[0], pr.C(grid) @ sim.xhat[sim.index(5.0)[0], 0], atol=1e-9)


def test_estimator_beats_the_prior_with_an_informative_sensor(paper_c):
    """Case C's sensor (K = 30): the estimate tracks the seen weight far better than x̂ = 0."""
    pr = paper_c.problem.replace(tf=20.0)
    sim = simulate(pr, runs=1, seed=4, predict=False)
    est = estimate(pr, sim.sample(0))
    xh, P = est.at(sim.t)
    seen = int(np.argmax(pr.C(pr.p0)))  # the centre nearest p0
    late = sim.t > 2.0
    err = np.mean((xh[late, seen] - sim.x[late, 0, seen]) ** 2)
    prior = np.mean(sim.x[late, 0, seen] ** 2)
    assert err < 0.3 * prior
    assert err == pytest.approx(np.mean(P[late, seen, seen]), rel=0.5)


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(runs=0), "runs must be >= 1; got 0"),
        (dict(runs=2.5), "runs must be a whole number; got 2.5"),
        (dict(runs=True), "runs must be a whole number; got True"),
        (dict(seed=-1), "seed must be >= 0"),
        (dict(keep=-1), "keep must be >= 0"),
        (dict(dt=0.0), "dt must be > 0; got 0.0"),
        (dict(dt=20.0), r"dt must be <= the horizon tf - t0 = 10.0; got 20.0"),
        (dict(gain_scale=-1.0), "gain_scale must be > 0"),
        (dict(x0_mean=[1.0]), r"x0_mean must have shape \(2,\)"),
    ],
)
def test_bad_simulate_input(paper_b, kwargs, match):
    with pytest.raises(InputError, match=match):
        simulate(paper_b.problem, **kwargs)


def test_bad_paths(paper_b):
    pr = paper_b.problem
    short = path_from_samples([0.0, 5.0], [pr.p0, pr.p0])
    with pytest.raises(InputError, match=r"path must span the horizon \[t0, tf\] = \[0.0, 10.0\]"):
        simulate(pr, short)
    with pytest.raises(InputError, match="path must be a fieldwatch.Trajectory or None; got list"):
        simulate(pr, [[0, 0]])
    elsewhere = path_from_samples([0.0, 10.0], [[30.0, 20.0], [30.0, 20.0]])
    with pytest.raises(InputError, match=r"trajectory must start at p0 = \[25.0, 25.0\]"):
        simulate(pr, elsewhere)  # Theorem 1's prediction needs the problem's start


def test_progress_line(capsys):
    meter = _Progress(100, enabled=True)
    meter.start -= 5.0  # pretend it has been running for a while
    meter.update(50)
    meter.close()
    err = capsys.readouterr().err
    assert err.startswith("\rsimulate:  50.0%") and err.endswith("\n") and err.count("\n") == 1
    quiet = _Progress(100, enabled=True)
    quiet.update(50)  # under a second: nothing
    quiet.close()
    assert capsys.readouterr().err == ""


# ------------------------------------------------------------------ the command line


def test_cli_simulate_held_at_p0(tmp_path, capsys):
    out = tmp_path / "sim"
    rc = main(["simulate", "paper-a", "--runs", "200", "--dt", "0.05", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "paper-a: robot held at p0 = [0.0, 0.0]" in text and "200 runs (seed 0)" in text
    for name in ("error.png", "field.png", "simulation.csv", "readings.csv", "summary.json"):
        assert (out / name).stat().st_size > 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["scenario"] == "paper-a" and doc["runs"] == 200 and doc["steps"] == 200
    assert abs(doc["integrated"]["z"]) < 4
    table = np.loadtxt(out / "simulation.csv", delimiter=",", skiprows=1)
    assert table.shape == (201, 7)
    assert np.all(table[:, 4] <= table[:, 3]) and np.all(table[:, 3] <= table[:, 5])


def test_cli_simulate_run_directory_and_trajectory(tmp_path, capsys, paper_b, patrol_b):
    pr = paper_b.problem
    ev = evaluate(pr, patrol_b)
    sol = Solution.from_evaluation(pr, "test", Status.VERIFIED, "", ev, kind="pmp")
    run = sol.save(tmp_path / "run", scenario_toml=scenario_to_toml(paper_b))
    args = ["--runs", "100", "--dt", "0.05", "--times", "1", "5"]
    assert main(["simulate", str(run), *args, "--out", str(tmp_path / "a")]) == 0
    assert "along the solved trajectory of run directory" in capsys.readouterr().out
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    # the same path from a CSV gives the same numbers
    csv = tmp_path / "path.csv"
    np.savetxt(csv, np.column_stack([ev.t, ev.p, ev.u]), delimiter=",", header="t,x,y,ux,uy",
               comments="", fmt="%.17g")  # fmt: skip
    rc = main(
        ["simulate", "paper-b", "--trajectory", str(csv), *args, "--out", str(tmp_path / "b")]
    )
    assert rc == 0
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert a["integrated"]["measured"] == pytest.approx(b["integrated"]["measured"], rel=1e-9)


def test_cli_estimate(tmp_path, capsys, paper_b):
    sim = simulate(paper_b.problem, runs=1, seed=8, dt=0.05, predict=False)
    f = tmp_path / "readings.csv"
    write_readings_csv(f, sim.sample(0))
    out = tmp_path / "est"
    assert main(["estimate", "paper-b", "--readings", str(f), "--out", str(out)]) == 0
    assert "200 readings" in capsys.readouterr().out
    table = np.loadtxt(out / "estimate.csv", delimiter=",", skiprows=1)
    est = estimate(paper_b.problem, sim.sample(0))
    np.testing.assert_allclose(table[:, 3:5], est.xhat, rtol=1e-12)
    assert (out / "field.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["simulate", "no-such-scenario"], "no built-in scenario or file"),
        (["simulate", "paper-a", "--runs", "0"], "runs must be >= 2"),
        (["simulate", "paper-a", "--runs", "1"], r"--runs must be >= 2 .*; got 1"),  # issue 11
        (["simulate", "paper-b", "--dt", "1e-7"], r"dt = 1e-07 makes 1e\+08 steps .* GiB"),
        (["simulate", "paper-b", "--dt", "1e-320"], r"makes inf steps"),
        (["simulate", "paper-a", "--dt", "-1"], "dt must be > 0"),
        (["simulate", "paper-a", "--times", "11"], r"--times must lie in \[0.0, 10\]"),
        (["simulate", "paper-a", "--trajectory", "missing.csv"], "cannot read 'missing.csv'"),
        (["estimate", "paper-a", "--readings", "missing.csv"], "cannot read 'missing.csv'"),
    ],
)
def test_cli_bad_input(tmp_path, monkeypatch, capsys, argv, match):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("fieldwatch: error:") and err.count("\n") == 1
    assert re.search(match, err)


def test_cli_bad_run_directories(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["simulate", str(empty)]) == 2
    assert "missing scenario.toml" in capsys.readouterr().err
    (empty / "scenario.toml").write_text(scenario_to_toml_builtin("paper-a"))
    assert main(["simulate", str(empty)]) == 2
    assert "missing solution.json" in capsys.readouterr().err
    assert main(["simulate", str(empty), "--trajectory", "x.csv"]) == 2
    assert "--trajectory cannot be combined with a run directory" in capsys.readouterr().err


def scenario_to_toml_builtin(name: str) -> str:
    from fieldwatch.app.scenario import load_scenario

    return scenario_to_toml(load_scenario(name))


# ------------------------------------------------------------------ issue 11: bounds, finiteness


def test_a_grid_too_fine_for_memory_is_refused_before_allocating(paper_b, monkeypatch):
    import time

    import fieldwatch.model.simulation as simulate_module

    pr = paper_b.problem
    monkeypatch.setattr(simulate_module, "machine_memory", lambda: 1e9)  # 0.5 GB allowed
    steps = pr.duration / 1e-6
    assert memory_estimate(pr, steps) > 0.5e9  # 1e7 steps: ~3.7 GB
    start = time.perf_counter()
    with pytest.raises(InputError, match=r"^dt = 1e-06 makes 1e\+07 steps .* about 3\.\d+ GiB"):
        simulate(pr, runs=2, dt=1e-6)
    assert time.perf_counter() - start < 1.0
    with pytest.raises(InputError, match=r"limit is 0\.466 GiB.*use dt >= ") as info:
        filter_covariance(pr, dt=1e-6)
    smallest = float(str(info.value).rsplit(">= ", 1)[1])
    assert time_grid(pr, 1.05 * smallest, keep=0).size > 1e6  # the advice holds
    with pytest.raises(InputError, match="GiB"):
        time_grid(pr, 0.95 * smallest, keep=0)
    assert time_grid(pr, 1e-4).size == 100_001  # ~0.04 GB: fine


def test_memory_estimate_bounds_the_measured_peak(paper_c):
    """The estimate is at least the peak RSS growth of a real run (a generous 20 % margin)."""
    import resource

    pr = paper_c.problem
    steps = 100_000
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    simulate(pr, runs=2, dt=pr.duration / steps)
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - before
    assert grown <= 1.2 * memory_estimate(pr, steps)


def test_summary_needs_two_runs_and_outputs_are_finite(paper_a, tmp_path):
    pr = paper_a.problem
    one = simulate(pr, runs=1, dt=0.1)
    with pytest.raises(InputError, match=r"^runs must be >= 2 for a summary"):
        summary(one)
    sim = simulate(pr, runs=3, dt=0.1, predict=False)
    files = write_outputs(tmp_path / "out", paper_a, sim, [5.0], summary(sim))
    assert tmp_path / "out" / "simulation.csv" in files
    lines = (tmp_path / "out" / "simulation.csv").read_text().splitlines()
    assert lines[0] == "t,filter,measured_mean,band_low,band_high,standard_error"  # no NaN column
    assert "nan" not in "".join(lines).lower()
    broken = simulate(pr, runs=3, dt=0.1, predict=False)
    broken.mean_error[-1] = np.nan
    with pytest.raises(NonFiniteError, match="summary is not finite: final.measured"):
        summary(broken)  # before anything is printed
    report = summary(sim)
    report["final"]["measured"] = float("inf")
    with pytest.raises(NonFiniteError, match="summary is not finite: final.measured"):
        write_outputs(tmp_path / "bad", paper_a, sim, [5.0], report)
    assert not (tmp_path / "bad").exists()  # refused before writing anything
