"""Benchmark: ``fieldwatch fit`` (fieldwatch.model.likelihood.fit_model) on lawnmower readings.

    python benchmarks/fit.py                 # the speed cases, each in a fresh process
    python benchmarks/fit.py --case n4-diag  # one case, in this process
    python benchmarks/fit.py --regret        # the regret experiment (slow: solves)
    python benchmarks/fit.py --coverage      # the 95 % intervals' coverage on 200 datasets

Speed (issue 24): one robot flies the lawnmower loop at 2 m/s and reads at 10 Hz
(``simulate`` with ``dt = 0.1``; readings exact under the model); the fit starts
from a wrong model (A halved, Q doubled, R × 1.5) and runs to convergence
(L-BFGS-B, Newton, standard errors). Each case runs in a fresh interpreter, so
its time includes JAX's compilation (no persistent cache is configured here).

- ``n4-diag``, ``n4-full``: 18,000 readings (1,800 s), 4 bases (2 x 2 on a 40 x 40 site),
  diagonal A with distinct rates, diagonal or full A fitted;
- ``n25-diag``: 36,000 readings (3,600 s), benchmarks/scenarios/grid-5x5.toml's 25 bases.

Regret: a plan (the gradient method, the scenario's horizon and Σ0) solved on a
model fitted from 300, 600 and 1,800 s of lawnmower readings, costed on the true
model, against the plan solved on the true model.

Writes benchmarks/FIT.json (results are appended per section).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path as FilePath

import numpy as np

HERE = FilePath(__file__).resolve().parent
OUT = HERE / "FIT.json"
SPEED_CASES = ("n4-diag", "n4-full", "n25-diag")


def _grid4():
    from fieldwatch.model.field import Domain, RBFBasis
    from fieldwatch.model.problem import Problem

    return Problem(
        domain=Domain(x=(0.0, 40.0), y=(0.0, 40.0)),
        basis=RBFBasis(centres=[[10, 10], [30, 10], [10, 30], [30, 30]], sigma=6.0, K=1.0),
        A=np.diag([-0.5, -0.8, -1.1, -1.4]),
        Q=5.0,
        R=10.0,
        Sigma0=3.0,
        p0=[0.0, 0.0],
        tf=20.0,
        name="grid-2x2",
    )


def _problem(case: str):
    if case.startswith("n4"):
        return _grid4(), 1800.0
    from fieldwatch.app.scenario import load_scenario

    return load_scenario(HERE / "scenarios" / "grid-5x5.toml").problem, 3600.0


def lawnmower_readings(problem, duration: float, seed: int = 0):
    """10 Hz readings along the lawnmower loop at 2 m/s over ``duration`` seconds."""
    from fieldwatch.methods.baselines import lawnmower_loop, loop_path
    from fieldwatch.model.simulation import simulate

    long = problem.replace(tf=problem.t0 + duration)
    path = loop_path(long, lawnmower_loop(long), 2.0)
    sim = simulate(long, path, runs=2, seed=seed, dt=0.1, keep=1, predict=False)
    return sim.sample(0)


def wrong_start(problem):
    return {"A": 0.5 * problem.A, "Q": 2.0 * problem.Q, "R": 1.5 * problem.R}


def speed_case(case: str) -> dict:
    from fieldwatch.model.likelihood import fit_model

    problem, duration = _problem(case)
    t0 = time.perf_counter()
    rd = lawnmower_readings(problem, duration)
    simulated = time.perf_counter() - t0
    a = "full" if case.endswith("full") else "diagonal"
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    fit = fit_model(problem, rd, a=a, start=wrong_start(problem))
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    truth = np.diag(problem.A) if a == "diagonal" else problem.A.reshape(-1)
    intervals = [v for k, v in fit.ci95.items() if k.startswith("A_")]
    covered = sum(lo <= x <= hi for x, (lo, hi) in zip(truth, intervals, strict=True))
    return {
        "case": case,
        "n": problem.n,
        "readings": len(rd),
        "A": a,
        "params": fit.n_params,
        "status": fit.status,
        "iterations": fit.iterations,
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "timing": {k: round(v, 2) for k, v in fit.timing.items()},
        "loglik": fit.loglik,
        "R": [fit.estimates["R"], fit.stderr["R"]],
        "A_in_95_interval": f"{covered} of {len(intervals)}",
        "simulate_s": round(simulated, 2),
        "load_before": os.getloadavg()[0],
    }


def regret(cases=("paper-a", "paper-b", "grid-2x2"), durations=(300.0, 600.0, 1800.0)):
    from fieldwatch.app.scenario import load_scenario
    from fieldwatch.app.solve import solve_scenario
    from fieldwatch.model.judge import evaluate
    from fieldwatch.model.likelihood import fit_model
    from fieldwatch.model.trajectory import path_from_samples

    rows = []
    for name in cases:
        sc = load_scenario(name) if name != "grid-2x2" else None
        if sc is None:
            from fieldwatch.app.scenario import Scenario

            sc = Scenario(problem=_grid4())
        truth = sc.problem
        t0 = time.perf_counter()
        best = solve_scenario(sc, method="gradient")
        J_true = evaluate(truth, path_from_samples(best.t, best.p, best.u)).cost
        for duration in durations:
            rd = lawnmower_readings(truth, duration, seed=7)
            fit = fit_model(truth, rd, start=wrong_start(truth), starts=3, seed=1)
            if not fit.success:  # fieldwatch fit writes nothing then: there is no plan
                rows.append({
                    "scenario": name, "seconds_of_readings": duration, "readings": len(rd),
                    "fit_status": fit.status, "fit_message": fit.message[:400],
                    "estimates": fit.estimates, "J_plan_on_true": J_true,
                })  # fmt: skip
                print(json.dumps(rows[-1]), flush=True)
                continue
            planned = truth.replace(A=fit.problem.A, Q=fit.problem.Q, R=fit.problem.R)
            from dataclasses import replace

            plan = solve_scenario(replace(sc, problem=planned), method="gradient",
                                  time_limit=300)  # fmt: skip
            J = evaluate(truth, path_from_samples(plan.t, plan.p, plan.u)).cost
            rows.append({
                "scenario": name,
                "seconds_of_readings": duration,
                "readings": len(rd),
                "fit_status": fit.status,
                "estimates": fit.estimates,
                "stderr": fit.stderr,
                "J_plan_on_true": J_true,
                "J_plan_on_fit_costed_true": J,
                "regret_percent": 100.0 * (J - J_true) / J_true,
                "plan_end_fit": np.asarray(plan.p[-1]).tolist(),
                "plan_end_true": np.asarray(best.p[-1]).tolist(),
                "verified": [bool(best.success), bool(plan.success)],
            })
            print(json.dumps(rows[-1]), flush=True)
        print(f"{name}: {time.perf_counter() - t0:.0f} s", flush=True)
    return rows


def coverage(runs: int = 200) -> dict:
    """The slow test's experiment, with its counts (tests/test_fit.py)."""
    sys.path.insert(0, str(HERE.parent / "tests"))
    from fieldwatch.model.likelihood import fit_model
    from fieldwatch.model.simulation import simulate
    from test_fit import small_problem

    pr = small_problem(1, tf=100.0).replace(p0=[8.0, 10.0])
    sim = simulate(pr, None, runs=runs, seed=2024, dt=0.1, keep=runs, predict=False)
    truth = {"A_11": -1.0, "Q_11": 3.0, "R": 1.0}
    hits = dict.fromkeys(truth, 0)
    t0 = time.perf_counter()
    ok = 0
    for r in range(runs):
        fit = fit_model(pr, sim.sample(r))
        ok += fit.success
        for name, value in truth.items():
            lo, hi = fit.ci95[name]
            hits[name] += bool(fit.success and lo <= value <= hi)
    return {"runs": runs, "converged": ok, "hits": hits, "seconds": time.perf_counter() - t0}


def _save(section: str, value) -> None:
    doc = json.loads(OUT.read_text()) if OUT.exists() else {}
    doc[section] = value
    OUT.write_text(json.dumps(doc, indent=2) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", choices=SPEED_CASES)
    ap.add_argument("--regret", action="store_true")
    ap.add_argument("--coverage", action="store_true")
    args = ap.parse_args()
    if args.case:
        print(json.dumps(speed_case(args.case)), flush=True)
        return
    if args.regret:
        _save("regret", regret())
        return
    if args.coverage:
        result = coverage()
        print(json.dumps(result))
        _save("coverage", result)
        return
    rows = []
    for case in SPEED_CASES:
        out = subprocess.run(
            [sys.executable, __file__, "--case", case], capture_output=True, text=True, check=True
        )
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), flush=True)
    _save("speed", rows)


if __name__ == "__main__":
    main()
