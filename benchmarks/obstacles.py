"""Sites on random scenarios: 20 seeded problems with 1-4 random obstacles (issue 25).

Each problem is ``random_problem(seed)`` (app/random_scenarios.py) with its horizon cut to
at most ``TF_MAX`` s (the run's length), plus a seeded layout: 1-4 obstacles, each a circle
(radius ``U(0.04, 0.12) L``) or a rotated rectangle (sides ``U(0.08, 0.3) L``), placed
uniformly where they keep the clearance from ``p0``, and a clearance ``U(0, 0.03) L``
(``L`` the domain's smaller side). The default solve (``--method auto``) is checked:

- feasible along the whole path: the spline's Bézier hulls keep the clearance and stay in
  the domain (``check_path``) and, independently, a 1 ms resampling of the spline keeps the
  clearance (shapely's distances);
- at or below every site baseline that is clear (stay, best-spot, loop, lawnmower,
  random-loops: routed round the obstacles; greedy, which does not see them, counts only
  where its path is clear), each itself checked along its whole path.

Run: ``python benchmarks/obstacles.py [--seeds 0-19] [--out benchmarks/OBSTACLES.json]``;
it also writes the table ``benchmarks/OBSTACLES.md`` (``--md``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from shapely.affinity import rotate
from shapely.geometry import Point, box

from fieldwatch.app.random_scenarios import random_problem
from fieldwatch.methods.auto import solve_auto
from fieldwatch.methods.patrols import run_baseline
from fieldwatch.model.site import Obstacle, SiteLayout
from fieldwatch.model.trajectory import path_from_samples

TF_MAX = 15.0
BASELINES = ("stay", "best-spot", "loop", "lawnmower", "random-loops", "greedy")


def site_problem(seed: int):
    """``random_problem(seed)`` with its horizon cut and a seeded random layout."""
    pr = random_problem(seed)
    pr = pr.replace(tf=min(pr.tf, TF_MAX))
    rng = np.random.default_rng([seed, 2025])
    b = pr.domain.bounds
    L = float(min(b[:, 1] - b[:, 0]))
    clearance = round(float(rng.uniform(0.0, 0.03)) * L, 3)
    obstacles = []
    for _ in range(int(rng.integers(1, 5))):
        for _try in range(100):
            c = rng.uniform(b[:, 0] + 0.1 * L, b[:, 1] - 0.1 * L)
            if rng.random() < 0.5:
                r = float(rng.uniform(0.04, 0.12)) * L
                ob = Obstacle(circle=[c[0], c[1], r], param=f"obstacles[{len(obstacles) + 1}]")
            else:
                w, h = rng.uniform(0.08, 0.3, size=2) * L
                g = rotate(box(c[0] - w / 2, c[1] - h / 2, c[0] + w / 2, c[1] + h / 2),
                           float(rng.uniform(0, 90)))
                ob = Obstacle(vertices=np.asarray(g.exterior.coords)[:-1],
                              param=f"obstacles[{len(obstacles) + 1}]")
            if ob.geometry.distance(Point(pr.p0)) > clearance + 0.02 * L and not any(
                ob.geometry.intersects(o.geometry) for o in obstacles
            ):
                obstacles.append(ob)
                break
    return pr.replace(layout=SiteLayout(obstacles=tuple(obstacles), clearance=clearance))


def least_distance_1ms(problem, sol) -> float:
    """Least signed distance of the path's 1 ms resampling to an obstacle, less clearance."""
    path = path_from_samples(sol.t, sol.p, sol.u)
    t = np.arange(problem.t0, problem.tf + 5e-4, 1e-3)
    q = path.p(t).reshape(-1, 2)
    d = min(float(np.min(ob.distance(q))) for ob in problem.layout.obstacles)
    return d - problem.layout.clearance


def run(seed: int) -> dict:
    pr = site_problem(seed)
    start = time.perf_counter()
    sol = solve_auto(pr)
    seconds = time.perf_counter() - start
    base = {}
    for name in BASELINES:
        b = run_baseline(pr, name)
        base[name] = {"J": b.cost, "clear": bool(b.success), "message": b.message}
    clear = [v["J"] for v in base.values() if v["clear"]]
    margin = least_distance_1ms(pr, sol)
    v = sol.verification
    row = {
        "seed": seed,
        "n": pr.n,
        "tf": pr.tf,
        "obstacles": len(pr.layout.obstacles),
        "clearance": pr.layout.clearance,
        "stay_in_domain": bool(pr.stay_in_domain),
        "u_max": pr.u_max,
        "J": sol.cost,
        "status": sol.status.name,
        "message": sol.message,
        "seconds": seconds,
        "hull_clearance_excess": v.get("hull_clearance_excess"),
        "least_clearance_1ms_excess": margin,
        "feasible": bool(margin >= 0 and v.get("hull_clearance_excess", 0) >= -1e-9),
        "baselines": base,
        "best_baseline": min(clear) if clear else None,
        "at_or_below_baselines": bool(not clear or sol.cost <= min(clear) * (1 + 1e-9)),
    }
    return row


def table(rows: list[dict], commit: str) -> str:
    """The rows as the Markdown table of benchmarks/OBSTACLES.md."""
    lines = [
        "# Sites: 20 seeded random scenarios with 1-4 obstacles (issue 25)",
        "",
        f"`python benchmarks/obstacles.py` at commit {commit} (`fieldwatch solve`'s default,",
        "`--method auto`, on a 2-core machine shared with other jobs: the seconds are wall",
        "time under load). *hull* is the least distance of the spline's Bézier hulls to an",
        "obstacle less the clearance (>= 0 proves the whole path clear); *1 ms* the same on a",
        "1 ms resampling of the spline. *best baseline* is the least J of the baselines whose",
        "paths are clear (greedy, which does not see obstacles, is left out where it is not).",
        "",
        "| seed | n | obstacles | clearance | tf | J | best baseline (which) | J / best | "
        "hull | 1 ms | feasible | <= baselines | status | s |",
        "|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---|---|---|---:|",
    ]
    for r in rows:
        clear = {k: v["J"] for k, v in r["baselines"].items() if v["clear"]}
        which = min(clear, key=clear.get) if clear else "-"
        best = r["best_baseline"]
        ratio = f"{r['J'] / best:.6f}" if best else "-"
        lines.append(
            f"| {r['seed']} | {r['n']} | {r['obstacles']} | {r['clearance']:g} | {r['tf']:g} | "
            f"{r['J']:.6g} | {best:.6g} ({which}) | {ratio} | "
            f"{r['hull_clearance_excess']:+.3g} | {r['least_clearance_1ms_excess']:+.3g} | "
            f"{'yes' if r['feasible'] else 'NO'} | "
            f"{'yes' if r['at_or_below_baselines'] else 'NO'} | {r['status']} | "
            f"{r['seconds']:.1f} |"
        )
    ok = sum(r["feasible"] and r["at_or_below_baselines"] for r in rows)
    lines += ["", f"{ok} of {len(rows)} feasible along the whole path and at or below every "
              "clear baseline."]
    unclear = [(r["seed"], k) for r in rows for k, v in r["baselines"].items() if not v["clear"]]
    if unclear:
        lines.append("Baselines not clear (dropped as bounds): " + ", ".join(
            f"seed {s} {k}" for s, k in unclear) + ".")
    return "\n".join(lines) + "\n"


def main() -> None:
    import subprocess

    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--out", default="benchmarks/OBSTACLES.json")
    ap.add_argument("--md", default="benchmarks/OBSTACLES.md")
    args = ap.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = range(int(lo), int(hi or lo) + 1)
    rows = []
    for seed in seeds:
        row = run(seed)
        rows.append(row)
        print(f"seed {seed:2d}: n={row['n']} obstacles={row['obstacles']} J={row['J']:.6g} "
              f"best baseline={row['best_baseline']:.6g} feasible={row['feasible']} "
              f"(1 ms margin {row['least_clearance_1ms_excess']:+.3g}) below="
              f"{row['at_or_below_baselines']} {row['status']} {row['seconds']:.1f} s",
              flush=True)
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1, default=str)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                            "src"], capture_output=True, text=True).stdout.strip()
    with open(args.md, "w") as f:
        f.write(table(rows, commit + (" (src/ with uncommitted changes)" if dirty else "")))


if __name__ == "__main__":
    main()
