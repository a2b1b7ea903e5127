"""Benchmark of the periodic method (issue 15): paper-c-periodic's time, and plain random starts.

Measures, on this machine:

1. ``fieldwatch solve paper-c-periodic`` as a user runs it (a fresh process,
   import and XLA compilation included), with XLA's disk cache cold (an
   empty cache directory) and warm (the same directory again);
2. today's solver (``solve_periodic`` from the circle r = 0.4, T0 = 1.5 that
   the tests use) and the periodic method started from that circle alone: the
   same T and ρ?
3. the periodic method from each of 20 seeded random plain starts alone
   (:func:`fieldwatch.methods.periodic_gradient.random_loop`: a closed polygon of
   3–5 vertices anywhere in the domain, period log-uniform in [0.5, 10] s):
   did Newton converge to a PMP-verified loop, and to which.

Writes ``benchmarks/PERIODIC.md`` and ``benchmarks/PERIODIC.json``.
Run: ``python benchmarks/periodic.py`` (about two minutes on 2 cores).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fieldwatch.app.scenario import load_scenario
from fieldwatch.methods.periodic import solve_periodic
from fieldwatch.methods.periodic_gradient import (
    _loop_theta,
    random_loop,
    solve_periodic_gradient,
)

HERE = Path(__file__).parent
SEEDS = range(20)
#: two loops agree when T and ρ agree to this, relative
SAME = 1e-6


def cli_run(cache: str, out: str) -> tuple[float, str]:
    env = dict(os.environ, FIELDWATCH_JAX_CACHE=cache)
    clock = time.perf_counter()
    run = subprocess.run(
        ["fieldwatch", "solve", "paper-c-periodic", "--out", out, "--quiet"],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    seconds = time.perf_counter() - clock
    if run.returncode != 0:
        raise RuntimeError(f"fieldwatch solve failed: {run.stderr}")
    return seconds, run.stdout


def main() -> None:
    scenario = load_scenario("paper-c-periodic")
    problem, bounds = scenario.problem, scenario.period_bounds
    report: dict = {"machine": {"cores": os.cpu_count(), "load": os.getloadavg()}}

    with tempfile.TemporaryDirectory() as tmp:
        cache = str(Path(tmp) / "xla-cache")
        cold, text = cli_run(cache, str(Path(tmp) / "run-cold"))
        warm, _ = cli_run(cache, str(Path(tmp) / "run-warm"))
    report["cli"] = {"cold_seconds": cold, "warm_seconds": warm, "summary": text.splitlines()}
    print(f"fieldwatch solve paper-c-periodic: {cold:.1f} s cold, {warm:.1f} s warm")

    sol = solve_periodic_gradient(problem, period_bounds=bounds)
    per = sol.diagnostics["periodic"]
    best = {"period": per["period"], "rho": per["average_cost"]}
    report["method"] = {**best, "success": sol.success, "seconds": sol.wall_time}

    clock = time.perf_counter()
    today = solve_periodic(problem, radii=(0.4,), periods=(1.5,))
    report["today"] = {
        "period": today.period,
        "rho": today.average_cost,
        "success": today.success,
        "seconds": time.perf_counter() - clock,
    }
    centroid = problem.basis.centres.mean(axis=0)
    scale = float(np.mean(np.linalg.norm(problem.basis.centres - centroid, axis=1)))

    def todays_circle(cost):
        a = 2 * np.pi * np.arange(cost.N) * cost.ds
        p = centroid + 0.4 * scale * np.stack([np.cos(a), np.sin(a)], axis=1)
        return [("circle r=0.4", _loop_theta(cost, p, 1.5))]

    from_circle = solve_periodic_gradient(problem, period_bounds=bounds, starts=todays_circle)
    fc_per = from_circle.diagnostics.get("periodic", {})
    report["from_todays_circle"] = fc = {
        "period": fc_per.get("period"),
        "rho": fc_per.get("average_cost"),
        "success": from_circle.success,
        "seconds": from_circle.wall_time,
    }
    print(f"today's solver: T = {today.period:.10g}, rho = {today.average_cost:.10g}")
    print(f"periodic method from that circle: T = {fc.get('period')}, rho = {fc.get('rho')}")

    def same(a, b):
        return abs(a["period"] / b["period"] - 1) < SAME and abs(a["rho"] / b["rho"] - 1) < SAME

    rows = []
    for seed in SEEDS:

        def one(cost, seed=seed):
            return [(f"random-seed-{seed}", random_loop(cost, np.random.default_rng(seed)))]

        s = solve_periodic_gradient(problem, period_bounds=bounds, starts=one, keep=1)
        per = s.diagnostics.get("periodic")
        row = {"seed": seed, "verified": bool(s.success), "seconds": s.wall_time}
        if per is not None:
            row.update(period=per["period"], rho=per["average_cost"])
            row["which"] = (
                "least-cost loop"
                if same(row, best)
                else "today's loop"
                if same(row, report["today"])
                else "another loop"
            )
        else:
            row["which"] = "Newton did not converge"
        cand = s.diagnostics["candidates"][0]
        row["rho_descent"] = cand.get("cost")
        rows.append(row)
        print(
            f"  seed {seed:2d}: {row['which']:24s} T = {row.get('period', math.nan):.6g}, "
            f"rho = {row.get('rho', math.nan):.10g}, verified {row['verified']}, "
            f"{row['seconds']:.1f} s"
        )
    report["random_starts"] = rows
    (HERE / "PERIODIC.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    write_md(report)


def write_md(r: dict) -> None:
    rows = r["random_starts"]
    verified = sum(x["verified"] for x in rows)
    at_best = sum(x["which"] == "least-cost loop" for x in rows)
    at_today = sum(x["which"] == "today's loop" for x in rows)
    m, t, fc = r["method"], r["today"], r["from_todays_circle"]
    lines = [
        "# The periodic method on paper-c-periodic (issue 15)",
        "",
        f"Machine: {r['machine']['cores']} cores, load {r['machine']['load'][0]:.2f} at the start.",
        "Written by `python benchmarks/periodic.py`; the figures are in PERIODIC.json.",
        "",
        "## Time",
        "",
        "| run | seconds |",
        "|---|---|",
        f"| `fieldwatch solve paper-c-periodic`, XLA cache cold (process, import, compile) "
        f"| {r['cli']['cold_seconds']:.1f} |",
        f"| the same, cache warm | {r['cli']['warm_seconds']:.1f} |",
        f"| today's `solve_periodic` (circle r = 0.4, T0 = 1.5, one start) | {t['seconds']:.1f} |",
        "",
        "## The loop",
        "",
        "| | T (s) | ρ | PMP-verified |",
        "|---|---|---|---|",
        f"| periodic method (its start library) | {m['period']:.10g} | {m['rho']:.10g} "
        f"| {m['success']} |",
        f"| today's solver | {t['period']:.10g} | {t['rho']:.10g} | {t['success']} |",
        f"| periodic method from today's circle alone | {fc['period']:.10g} | {fc['rho']:.10g} "
        f"| {fc['success']} |",
        "",
        "From today's circle the new method lands on today's loop (same T and ρ to "
        f"{abs(fc['rho'] / t['rho'] - 1):.0e}); from its start library it finds a cheaper one, "
        "a shuttle back and forth along an arc through the triangle's middle (u = 0 at its "
        "two ends), by "
        f"{t['rho'] - m['rho']:.4f} per second ({(t['rho'] - m['rho']) / t['rho']:.1e} relative).",
        "",
        "## 20 seeded random plain starts, each alone",
        "",
        f"- Newton converged to a PMP-verified periodic loop: **{verified}/20**",
        f"- that loop is the least-cost one found (T, ρ as above to {SAME:g}): **{at_best}/20**",
        f"- today's loop: {at_today}/20; other verified loops (local optima): "
        f"{verified - at_best - at_today}/20",
        "",
        "| seed | outcome | T (s) | ρ | verified | s |",
        "|---|---|---|---|---|---|",
    ]
    for x in rows:
        lines.append(
            f"| {x['seed']} | {x['which']} | {x.get('period', math.nan):.6g} "
            f"| {x.get('rho', math.nan):.10g} | {x['verified']} | {x['seconds']:.1f} |"
        )
    (HERE / "PERIODIC.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
