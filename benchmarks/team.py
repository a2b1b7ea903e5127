"""Teams (issue 16): ``fieldwatch solve team-3`` timed, and what a second robot buys on paper-b.

    python benchmarks/team.py                 # TEAM.md and TEAM.json beside this file
    python benchmarks/team.py --repeats 3

Each timing is a fresh process, timed from outside (wall clock, Python start to exit), as a
user runs it: ``fieldwatch solve team-3 --out DIR --quiet``. **cold** runs with JAX's compile
cache off (``FIELDWATCH_JAX_CACHE=off``: every program compiled), **warm** with the cache a
first run filled (``~/.cache/fieldwatch/jax``), as a user's second solve. The target is 60 s
on 2 cores. The machine is shared: the load average before and after each run is recorded.

paper-b: the gradient method for one robot (the scenario's p0) and for two robots started
near the two centres, (22, 24) and (38, 24); J, its parts and the benefit of the second robot.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

HERE = Path(__file__).resolve().parent
TARGET_SECONDS = 60.0


def solve_team_3(cold: bool) -> dict:
    """``fieldwatch solve team-3`` in a fresh process; wall time and the solution's figures."""
    out = Path(tempfile.mkdtemp(prefix="fieldwatch-team-bench-"))
    env = dict(os.environ)
    if cold:
        env["FIELDWATCH_JAX_CACHE"] = "off"
    cmd = [shutil.which("fieldwatch") or "fieldwatch", "solve", "team-3", "--out",
           str(out / "team-3"), "--quiet"]
    try:
        load0 = os.getloadavg()[0]
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
        seconds = time.perf_counter() - start
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
        summary = json.loads((out / "team-3" / "solution.json").read_text())
    finally:
        shutil.rmtree(out, ignore_errors=True)
    v = summary["verification"]
    return {
        "seconds": seconds,
        "solver_seconds": summary["wall_time"],
        "load_before": load0,
        "load_after": os.getloadavg()[0],
        "status": summary["status"],
        "cost": summary["cost"],
        "control_cost": summary["control_cost"],
        "estimation_cost": summary["estimation_cost"],
        "least_separation": v.get("least_separation"),
        "steps": v.get("steps"),
    }


def paper_b() -> dict:
    """One robot and two on paper-b (the gradient method, in this process)."""
    from fieldwatch.app.scenario import load_scenario
    from fieldwatch.methods.gradient import solve_gradient

    pr = load_scenario("paper-b").problem
    out = {}
    for name, problem in (("one", pr), ("two", pr.replace(p0=[[22.0, 24.0], [38.0, 24.0]]))):
        start = time.perf_counter()
        sol = solve_gradient(problem)
        out[name] = {
            "p0": problem.p0.tolist(),
            "success": bool(sol.success),
            "cost": sol.cost,
            "control_cost": sol.control_cost,
            "estimation_cost": sol.estimation_cost,
            "ends": sol.p[-1].tolist(),
            "seconds": time.perf_counter() - start,
        }
    out["benefit"] = out["one"]["cost"] - out["two"]["cost"]
    out["benefit_relative"] = out["benefit"] / out["one"]["cost"]
    return out


def _row(r: dict, how: str) -> str:
    from fieldwatch.methods.contract import Status

    ok = "yes" if r["seconds"] <= TARGET_SECONDS else "NO"
    status = Status(r["status"]).name.lower().replace("_", " ")
    return (f"| {how} | {r['seconds']:.1f} | {r['solver_seconds']:.1f} | {ok} | "
            f"{r['cost']:.8g} | {status} | {r['load_before']:.1f} -> {r['load_after']:.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="timed runs of each (all listed)")
    ap.add_argument("--out", type=Path, default=HERE / "TEAM")
    args = ap.parse_args()
    runs: dict[str, list[dict]] = {"cold": [], "warm": []}
    print("warm-up (fills the compile cache):", f"{solve_team_3(False)['seconds']:.1f} s",
          flush=True)
    for _ in range(args.repeats):
        for how in ("cold", "warm"):
            r = solve_team_3(how == "cold")
            runs[how].append(r)
            print(f"team-3 {how}: {r['seconds']:.1f} s (J = {r['cost']:.8g})", flush=True)
    b = paper_b()
    print(f"paper-b: one robot J = {b['one']['cost']:.8g}, two J = {b['two']['cost']:.8g}",
          flush=True)
    stamp = datetime.now(UTC).isoformat(timespec="seconds")
    record = {"when": stamp, "machine": platform.platform(), "cpus": os.cpu_count(),
              "team_3": runs, "paper_b": b, "target_seconds": TARGET_SECONDS}
    args.out.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    one, two = b["one"], b["two"]
    lines = [
        "# Teams (issue 16)",
        "",
        f"{os.cpu_count()} cores, {stamp} (`benchmarks/team.py`; a shared machine: the load "
        "average is other processes' as much as ours).",
        "",
        "## `fieldwatch solve team-3`",
        "",
        "Three robots from a depot on the south edge, 25 bases (a 5 x 5 grid), tf = 20, "
        "min_separation = 2; auto runs the gradient method (no PMP polish for a team). Wall "
        "time of the whole command in a fresh process; the solver's own in the next column.",
        "",
        f"| run | wall time (s) | solver (s) | <= {TARGET_SECONDS:g} s | J | status | load |",
        "|---|---|---|---|---|---|---|",
        *[_row(r, how) for how in ("cold", "warm") for r in runs[how]],
        "",
        f"J's parts (last warm run): control {runs['warm'][-1]['control_cost']:.8g}, "
        f"estimation {runs['warm'][-1]['estimation_cost']:.8g}; robots at least "
        f"{runs['warm'][-1]['least_separation']:.4g} apart; {runs['warm'][-1]['steps']} steps.",
        "",
        "## paper-b: one robot or two",
        "",
        "| robots | p0 | J | control | estimation | verified | ends at | seconds |",
        "|---|---|---|---|---|---|---|---|",
        *[f"| {k} | {r['p0']} | {r['cost']:.10g} | {r['control_cost']:.6g} | "
          f"{r['estimation_cost']:.10g} | {r['success']} | "
          f"{[[round(c, 3) for c in q] for q in r['ends']] if k == 'two' else [round(c, 3) for c in r['ends']]} | "  # noqa: E501
          f"{r['seconds']:.1f} |" for k, r in (("one", one), ("two", two))],
        "",
        f"The second robot lowers J by {b['benefit']:.6g} ({100 * b['benefit_relative']:.2f} %).",
        "",
    ]
    args.out.with_suffix(".md").write_text("\n".join(lines))
    print(f"wrote {args.out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
