"""Benchmark of ``fieldwatch mission`` (issue 27) on paper-c with a wrong prior.

    python benchmarks/mission.py                       # 20 seeds at S = 10 s, then S = 5 s
    python benchmarks/mission.py --seeds 3 --replan-every 10 --skip-realtime
    python benchmarks/mission.py --from-json           # MISSION.md again from MISSION.json

The truth is paper-c with ``Q_11`` four times the scenario's and ``R`` twice: the robot's
prior has Q four times too small on one basis and R half the truth. Two runs:

1. **the comparison**: ``--seeds`` seeds (default 20) at ``--replan-every`` (default 10 s),
   the four strategies of :func:`fieldwatch.app.mission.run_mission` on the same field and
   sensor noise per seed; the adaptive mission's error against the open loop's (the paired
   difference and its standard error) and against the oracle's;
2. **real time**: one seed at S = 5 s; the slowest re-plan cycle (fit, filter and solve)
   against S.

Both keep a checkpoint in ``benchmarks/.mission-*.json`` (an interrupted run resumes).
Writes MISSION.json and MISSION.md beside this file, with the commit and machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT_MD, OUT_JSON = HERE / "MISSION.md", HERE / "MISSION.json"


def _wrong_prior():
    from fieldwatch.app.scenario import load_scenario

    prior = load_scenario("paper-c").problem
    Q = np.asarray(prior.Q).copy()
    Q[0, 0] *= 4.0
    return prior, dataclasses.replace(prior, Q=Q, R=prior.R * 2.0)


def run(seeds: int, S: float, tag: str) -> dict:
    from fieldwatch.app.mission import mission_settings, run_mission

    prior, truth = _wrong_prior()
    settings = mission_settings(prior, replan_every=S)
    clock = time.perf_counter()
    doc = run_mission(prior, truth, settings, seeds=list(range(seeds)),
                      checkpoint=HERE / f".mission-{tag}.json",
                      progress=lambda s: print(s, flush=True))  # fmt: skip
    per_seed = [{k: r[k] for k in ("seed", "adaptive", "open_loop", "oracle", "baseline",
                                   "replan_seconds_max")} for r in doc["per_seed"]]  # fmt: skip
    fits = [f for r in doc["per_seed"] for f in r["fits"]]
    return {
        "summary": doc["summary"],
        "per_seed": per_seed,
        "seconds": time.perf_counter() - clock,
        "fits_adopted": sum(bool(f.get("adopted")) for f in fits),
        "fits": len(fits),
    }


def markdown(doc: dict) -> str:
    c, r = doc["comparison"], doc.get("realtime")
    s = c["summary"]
    d, g = s["adaptive_minus_open_loop"], s["adaptive_minus_oracle"]
    lines = [
        "# Missions: re-planning and re-fitting on paper-c with a wrong prior (issue 27)",
        "",
        f"Written by `benchmarks/mission.py` on {doc['date']} at commit {doc['commit']} "
        f"({doc['machine']}). The truth is paper-c with Q_11 × 4 and R × 2: the prior's Q is "
        "four times too small on one basis and its R half the truth. Errors are the measured "
        "∫∫ (φ̂ − φ)² dq dt over the 200 s (unweighted by w_M), mean ± standard error over "
        "seeds; every strategy meets the same field and sensor noise on a seed.",
        "",
        f"## The comparison: {len(c['per_seed'])} seeds, re-planning every "
        f"{s['settings']['replan_every']:g} s over {s['settings']['horizon']:g} s, re-fitting "
        f"every {s['settings']['refit_every']:g} s ({c['seconds'] / 60:.0f} min)",
        "",
        "| strategy | error, mean ± SE |",
        "|---|---|",
    ]
    for k in ("adaptive", "open_loop", "oracle", "baseline"):
        name = k + (f" ({s['baseline_name']})" if k == "baseline" else "")
        lines.append(f"| {name} | {s[k]['error_mean']:.4g} ± {s[k]['error_se']:.2g} |")
    z = -d["mean"] / d["se"] if d["se"] else float("nan")
    lines += [
        "",
        f"- adaptive − open loop, paired by seed: {d['mean']:.4g} ± {d['se']:.2g} "
        f"({z:.1f} standard errors below 0; the issue asks for more than 2).",
        f"- adaptive − oracle: {g['mean']:.4g} ± {g['se']:.2g} "
        f"({100 * g['mean'] / s['oracle']['error_mean']:.1f} % of the oracle's error).",
        f"- fits adopted (the readings rejected the current model): {c['fits_adopted']} of "
        f"{c['fits']}.",
        f"- slowest re-plan cycle {s['replan_seconds_max']:.2f} s against "
        f"S = {s['settings']['replan_every']:g} s.",
        "",
        "| seed | adaptive | open loop | oracle | baseline | slowest cycle (s) |",
        "|---|---|---|---|---|---|",
    ]
    for row in c["per_seed"]:
        lines.append(f"| {row['seed']} | {row['adaptive']:.4g} | {row['open_loop']:.4g} | "
                     f"{row['oracle']:.4g} | {row['baseline']:.4g} | "
                     f"{row['replan_seconds_max']:.2f} |")  # fmt: skip
    if r:
        rs = r["summary"]
        lines += [
            "",
            f"## Real time: S = {rs['settings']['replan_every']:g} s, one seed",
            "",
            f"The slowest re-plan cycle (the fit when due, the filter over every reading, the "
            f"solve) took {rs['replan_seconds_max']:.2f} s: the loop "
            f"{'keeps up' if rs['keeps_up'] else 'does NOT keep up'} with the robot. "
            f"Errors: adaptive {rs['adaptive']['error_mean']:.4g}, open loop "
            f"{rs['open_loop']['error_mean']:.4g}, oracle {rs['oracle']['error_mean']:.4g}.",
        ]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--replan-every", type=float, default=10.0)
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--from-json", action="store_true")
    args = ap.parse_args()
    if args.from_json:
        OUT_MD.write_text(markdown(json.loads(OUT_JSON.read_text())))
        return 0
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=HERE).stdout.strip()  # fmt: skip
    doc = {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": commit,
        "machine": f"{os.cpu_count()} cores, Python {platform.python_version()}",
        "comparison": run(args.seeds, args.replan_every, "comparison"),
    }
    OUT_JSON.write_text(json.dumps(doc, indent=1))
    if not args.skip_realtime:
        doc["realtime"] = run(1, 5.0, "realtime")
        OUT_JSON.write_text(json.dumps(doc, indent=1))
    OUT_MD.write_text(markdown(doc))
    print(OUT_MD.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
