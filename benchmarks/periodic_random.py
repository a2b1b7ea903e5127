"""Benchmark (issue 30): the periodic method on seeded random periodic scenarios nobody tuned for.

The first ``count`` random problems (:func:`fieldwatch.app.random_scenarios.random_problem`,
seeds 0, 1, …) with 2–6 bases, made periodic: running cost (4), no speed limit, free
to leave the domain (what the periodic method takes), period bounds [0.5, 30] s. Each
is solved by the periodic method under a time limit, as ``fieldwatch solve`` would
(:func:`fieldwatch.app.solve.solve_scenario`: the bound check included). Recorded: the
status, whether the answer is a PMP-verified loop, a loop at a period bound, the best
loop found (Newton failed) or parking, its T and ρ, parking's ρ, and the wall time
against the limit.

Writes ``benchmarks/PERIODIC_RANDOM.md`` and ``.json``.
Run: ``python benchmarks/periodic_random.py [--count 20] [--time-limit 300]``
(each scenario takes 10 s to the limit; with 20 of them, tens of minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from fieldwatch.app.random_scenarios import random_problem
from fieldwatch.app.scenario import Scenario
from fieldwatch.app.solve import solve_scenario
from fieldwatch.budget import SLACK_FRACTION, SLACK_SECONDS

HERE = Path(__file__).parent
BOUNDS = (0.5, 30.0)


def periodic_scenarios(count: int, n_range=(2, 6)):
    """The first ``count`` random problems with ``n`` in ``n_range``, made periodic."""
    seed = 0
    while count:
        pr = random_problem(seed)
        if n_range[0] <= pr.n <= n_range[1]:
            pr = pr.replace(cost="running", u_max=None, stay_in_domain=False)
            yield seed, Scenario(
                problem=pr,
                description=f"random-{seed}, periodic",
                periodic={"period_min": BOUNDS[0], "period_max": BOUNDS[1]},
            )
            count -= 1
        seed += 1


def kind(sol) -> str:
    per = sol.diagnostics.get("periodic") or {}
    return classify(per, sol.success, sol.t.size > 1)


def classify(per: dict, success: bool, trajectory: bool) -> str:
    if per.get("parked"):
        return "parking (first-order verified)" if success else "parking (best found)"
    if per.get("best_found"):
        return "best loop found"
    if success:
        return "PMP-verified at a bound" if per.get("period_at_bound") else "PMP-verified"
    return "loop, not verified" if trajectory else "nothing"


def promise(limit: float) -> float:
    """The wall time a solve under ``limit`` promises to end within (fieldwatch.budget)."""
    return limit * (1 + SLACK_FRACTION) + SLACK_SECONDS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--render", action="store_true",
                    help="only write PERIODIC_RANDOM.md again from PERIODIC_RANDOM.json")
    ap.add_argument("--commit", default=None,
                    help="the commit the rows were measured at (default HEAD)")
    args = ap.parse_args()
    if args.render:
        render(json.loads((HERE / "PERIODIC_RANDOM.json").read_text()), args)
        return
    rows = []
    for seed, sc in periodic_scenarios(args.count):
        start = time.perf_counter()
        try:
            sol = solve_scenario(sc, method="periodic", time_limit=args.time_limit)
        except Exception as exc:  # a benchmark records a crash as a row
            rows.append({"seed": seed, "n": sc.problem.n, "kind": f"error: {exc}",
                         "seconds": time.perf_counter() - start})  # fmt: skip
            print(rows[-1], flush=True)
            continue
        seconds = time.perf_counter() - start
        per = sol.diagnostics.get("periodic") or {}
        rows.append({
            "seed": seed,
            "n": sc.problem.n,
            "kind": kind(sol),
            "status": int(sol.status),
            "period": per.get("period"),
            "rho": per.get("average_cost"),
            "parked_rho": sol.verification.get("parked_average_cost"),
            "seconds": seconds,
            "within_limit": seconds <= promise(args.time_limit),
            "message": sol.message[:300],
            "periodic": {k: per.get(k) for k in ("parked", "best_found", "period_at_bound")},
        })  # fmt: skip
        print({k: rows[-1][k] for k in ("seed", "n", "kind", "period", "rho", "seconds")},
              flush=True)  # fmt: skip
    (HERE / "PERIODIC_RANDOM.json").write_text(json.dumps(rows, indent=1) + "\n")
    render(rows, args)


def render(rows: list[dict], args) -> None:
    """PERIODIC_RANDOM.md from the rows."""
    import subprocess

    commit = args.commit or subprocess.run(["git", "rev-parse", "--short", "HEAD"],
                                           capture_output=True, text=True,
                                           cwd=HERE).stdout.strip()  # fmt: skip
    for r in rows:  # the promise of fieldwatch.budget: limit (1 + 0.1) + 5 s
        r["within_limit"] = r["seconds"] <= promise(args.time_limit)
    lines = [
        "# The periodic method on random periodic scenarios",
        "",
        f"`python benchmarks/periodic_random.py --count {args.count} --time-limit "
        f"{args.time_limit:g}`: random problems with 2–6 bases made periodic (running cost, "
        f"no u_max, period in [{BOUNDS[0]:g}, {BOUNDS[1]:g}] s), at commit {commit}; "
        f"a solve under a limit L promises to end within 1.1 L + 5 s.",
        "",
        "| seed | n | answer | T (s) | ρ | ρ parked | s |",
        "|---:|---:|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        def f(x, spec):
            return "" if x is None else format(x, spec)

        period = None if r["kind"].startswith("parking") else r.get("period")  # no lap
        lines.append(
            f"| {r['seed']} | {r['n']} | {r['kind']} | {f(period, '.4g')} | "
            f"{f(r.get('rho'), '.8g')} | {f(r.get('parked_rho'), '.8g')} | {r['seconds']:.0f} |"
        )
    verified = sum(r["kind"].startswith("PMP-verified") for r in rows)
    answered = sum(r["kind"] not in ("nothing",) and not r["kind"].startswith("error")
                   for r in rows)  # fmt: skip
    over = sum(not r.get("within_limit", True) for r in rows)
    longest = max((r["seconds"] for r in rows), default=0.0)
    lines += ["", f"{answered} of {len(rows)} return a loop or parking; {verified} PMP-verified; "
              f"{over} past the time limit's promise (the longest {longest:.1f} s against a "
              f"limit of {args.time_limit:g} s)."]  # fmt: skip
    (HERE / "PERIODIC_RANDOM.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[-1:]))


if __name__ == "__main__":
    main()
