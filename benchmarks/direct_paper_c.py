"""The direct solver on case C (tf = 200 s, K = 30): cost, wall time, every candidate.

    python benchmarks/direct_paper_c.py                  # all plain starts
    python benchmarks/direct_paper_c.py --starts loop --out runs/paper-c-direct

Prints one line per continuation step and every 25th IPOPT iteration, then
the candidates (start, horizon, cost, status, iterations, time), the
verification figures and the wall time. Heavy: minutes on one core, most of
it in the short-horizon solves and in the evaluator's re-costing of the
200 s answer. Run it alone.
"""

from __future__ import annotations

import argparse
import json
import time

from fieldwatch.app.scenario import load_scenario
from fieldwatch.methods.direct import solve_direct


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-c")
    ap.add_argument("--starts", help="comma-separated start names (default: all plain starts)")
    ap.add_argument("--extend", type=int, default=1, help="short solutions extended to tf")
    ap.add_argument("--time-limit", type=float, help="seconds (default: none)")
    ap.add_argument("--out", help="save the run directory here")
    args = ap.parse_args(argv)

    problem = load_scenario(args.scenario).problem
    t0 = time.perf_counter()

    def progress(line: str) -> None:
        if " iter " in line and int(line.split(" iter ")[1].split()[0]) % 25:
            return
        print(f"[{time.perf_counter() - t0:7.1f} s] {line}", flush=True)

    starts = args.starts.split(",") if args.starts else None
    sol = solve_direct(
        problem, starts=starts, extend=args.extend, time_limit=args.time_limit, progress=progress
    )
    wall = time.perf_counter() - t0

    print(f"\n{problem.name}: success={sol.success}  J = {sol.cost:.10g}  wall {wall:.1f} s")
    print(f"  {sol.message}")
    print(f"\n  {'start':8s} {'horizon':>9s} {'J':>14s} {'status':28s} {'iter':>5s} {'time':>7s}")
    for c in sol.diagnostics["candidates"]:
        c = {**c["extra"], **c}  # the direct method's own figures (horizon, status, nlp_cost)
        c["time"] = c["seconds"]
        if c["outcome"] == "not tried":
            print(f"  {c['start']:8s} {c['horizon']:9.4g} {'':14s} {c['status']}")
            continue
        J = c["nlp_cost"] if c["cost"] is None else c["cost"]
        print(
            f"  {c['start']:8s} {c['horizon']:9.4g} {J:14.8g} {c['status']:28s} "
            f"{c['iterations']:5d} {c['time']:7.1f}"
            + (f"  period {c['period']:.4g} s" if c.get("period") else "")
        )
    print("\n" + json.dumps(sol.verification, indent=1, default=str))
    if args.out:
        print(f"saved to {sol.save(args.out)}")
    return 0 if sol.success else 1


if __name__ == "__main__":
    raise SystemExit(main())
