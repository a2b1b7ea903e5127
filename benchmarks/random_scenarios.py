"""Benchmark on seeded random scenarios (issue 14): the default method against every baseline.

    python benchmarks/random_scenarios.py                    # seeds 0..39: RANDOM.md and .json
    python benchmarks/random_scenarios.py --seeds 3 --time-limit 60
    python benchmarks/random_scenarios.py --only 5 17        # just these seeds
    python benchmarks/random_scenarios.py --from-json        # RANDOM.md again from RANDOM.json

Scenarios are :func:`fieldwatch.app.random_scenarios.random_scenario` (seed). Each seed runs in
its own fresh Python process (one at a time: the machine is shared), which

1. solves with ``fieldwatch.methods.solve(scenario, method="auto", time_limit=...)`` (the
   default method; its J is the evaluator's, at ``VERIFY_RTOL``), then
2. runs every baseline of :data:`fieldwatch.methods.baselines.BASELINES` as ``fieldwatch compare``
   does (``run_baseline``), but with the evaluator at the same tolerance, ``VERIFY_RTOL``,
   so that every J of a row comes from the same evaluator at the same accuracy.

The child writes its record after each step, so a child killed by its timeout still leaves
what it finished. A solve or baseline that raises is recorded with its traceback; nothing
stops the benchmark. The method is "at or below every baseline" when its J is at most
``(1 + 1e-9)`` times the best baseline's. No seed is started once ``--cap`` minutes have
passed; skipped seeds are listed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
OUT_MD, OUT_JSON = HERE / "RANDOM.md", HERE / "RANDOM.json"
#: the method's J may exceed the best baseline's by this much, relative (evaluator noise)
TOLERANCE = 1e-9
#: issue 14's targets on 40 seeds
TARGET_VERIFIED = 38


# --------------------------------------------------------------------------- child


def _last_line(exc: BaseException) -> str:
    return traceback.format_exception_only(type(exc), exc)[-1].strip()


def _scalars(d: dict[str, Any]) -> dict[str, Any]:
    """The JSON-able scalar entries of a dict (verification figures)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            out[k] = v if not (isinstance(v, float) and not math.isfinite(v)) else None
    return out


def _finite(x: Any) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def child(seed: int, time_limit: float, out: Path) -> None:
    """One seed: the solve, then every baseline; the record rewritten after each step."""
    import numpy as np

    from fieldwatch.app.random_scenarios import random_scenario
    from fieldwatch.app.solve import solve_scenario as solve
    from fieldwatch.methods.baselines import BASELINES
    from fieldwatch.methods.patrols import run_baseline
    from fieldwatch.methods.verify import VERIFY_RTOL

    sc = random_scenario(seed)
    pr = sc.problem
    constraints = [f"u_max={pr.u_max:g}"] if pr.u_max is not None else []
    if pr.stay_in_domain:
        constraints.append("stay_in_domain")
    rec: dict[str, Any] = {
        "seed": seed,
        "name": pr.name,
        "n": pr.n,
        "tf": pr.tf,
        "cost_kind": pr.cost,
        "constraints": constraints,
        "K": pr.basis.K,
        "R": pr.R,
        "evaluator_rtol": VERIFY_RTOL,
        "time_limit": time_limit,
        "load_before": os.getloadavg()[0],
        "method": None,
        "baselines": {},
    }

    def save() -> None:
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(rec))
        tmp.replace(out)

    save()
    start = time.perf_counter()
    try:
        sol = solve(sc, method="auto", time_limit=time_limit)
        v = dict(sol.verification)
        kind = v.get("kind")
        if kind is None and "hamiltonian_relative_drift" in v:
            kind = "PMP"
        returned = sol.t is not None and len(sol.t) > 1 and bool(np.all(np.isfinite(sol.p)))
        rec["method"] = {
            "J": _finite(sol.cost),
            "returned": bool(returned and _finite(sol.cost) is not None),
            "success": bool(sol.success),
            "status": int(sol.status),
            "message": sol.message,
            "verification_kind": kind,
            "pmp": "hamiltonian_relative_drift" in v,
            "verification": _scalars(v),
            "wall_time": time.perf_counter() - start,
        }
    except BaseException as exc:  # noqa: BLE001 - every failure is a row
        if isinstance(exc, KeyboardInterrupt):
            raise
        rec["method"] = {
            "J": None,
            "returned": False,
            "success": False,
            "status": None,
            "message": f"raised: {_last_line(exc)}",
            "error": _last_line(exc),
            "traceback": traceback.format_exc(),
            "wall_time": time.perf_counter() - start,
        }
    save()
    for name in BASELINES:
        start = time.perf_counter()
        try:
            b = run_baseline(pr, name, rtol=VERIFY_RTOL)
            row = {"J": _finite(b.cost), "success": bool(b.success), "message": b.message}
        except Exception as exc:  # noqa: BLE001 - every failure is a row
            row = {
                "J": None,
                "success": False,
                "message": f"raised: {_last_line(exc)}",
                "error": _last_line(exc),
                "traceback": traceback.format_exc(),
            }
        row["wall_time"] = time.perf_counter() - start
        rec["baselines"][name] = row
        save()
    rec["load_after"] = os.getloadavg()[0]
    rec["complete"] = True
    save()


# --------------------------------------------------------------------------- parent


def run_seed(seed: int, time_limit: float, timeout: float) -> dict[str, Any]:
    """Run :func:`child` in a fresh interpreter; its record, marked if it was killed."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "record.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(seed)]
        cmd += ["--time-limit", str(time_limit), "--record", str(out)]
        start = time.perf_counter()
        err = ""
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
            code: int | None = proc.returncode
            err = proc.stderr
        except subprocess.TimeoutExpired as exc:
            code = None
            err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        wall = time.perf_counter() - start
        rec = json.loads(out.read_text()) if out.exists() else {"seed": seed, "baselines": {}}
    rec["process_wall_time"] = wall
    rec["exit_code"] = code
    if code is None:
        rec["killed"] = f"killed after the child's timeout of {timeout:.0f} s"
    elif code != 0:
        tail = [ln for ln in err.strip().splitlines() if ln.strip()]
        rec["killed"] = f"child exited {code}: {tail[-1] if tail else 'no stderr'}"
    return summarise_seed(rec)


def summarise_seed(rec: dict[str, Any]) -> dict[str, Any]:
    """Add the best baseline and whether the method is at or below it."""
    ok = {k: b["J"] for k, b in rec.get("baselines", {}).items() if b.get("J") is not None}
    best = min(ok, key=ok.get) if ok else None
    rec["best_baseline"] = best
    rec["best_baseline_J"] = ok[best] if best else None
    m = rec.get("method") or {}
    J = m.get("J") if m.get("returned") else None
    rec["at_or_below_best"] = (
        None if J is None or best is None else bool(J <= ok[best] * (1 + TOLERANCE))
    )
    rec["gap_vs_best"] = None if J is None or best is None else J / ok[best] - 1
    return rec


def summary(records: list[dict[str, Any]], skipped: list[int]) -> dict[str, Any]:
    ran = len(records)
    methods = [r.get("method") or {} for r in records]
    times = [m["wall_time"] for m in methods if m.get("wall_time") is not None]
    return {
        "seeds_run": ran,
        "seeds_skipped": skipped,
        "returned": sum(bool(m.get("returned")) for m in methods),
        "at_or_below_every_baseline": sum(r.get("at_or_below_best") is True for r in records),
        "baselines_complete": sum(
            len(r.get("baselines", {})) == 6
            and all(b.get("J") is not None for b in r["baselines"].values())
            for r in records
        ),
        "verified": sum(bool(m.get("success")) for m in methods),
        "verified_pmp": sum(bool(m.get("success")) and bool(m.get("pmp")) for m in methods),
        "verified_first_order": sum(
            bool(m.get("success")) and m.get("verification_kind") == "first-order" for m in methods
        ),
        "median_time": statistics.median(times) if times else None,
        "worst_time": max(times) if times else None,
        "worst_time_seed": (
            records[max(range(ran), key=lambda i: methods[i].get("wall_time") or -1)]["seed"]
            if times
            else None
        ),
    }


# --------------------------------------------------------------------------- report


def _fmt(x: float | None, spec: str = ".6g") -> str:
    return "—" if x is None else format(x, spec)


def write_md(doc: dict[str, Any]) -> None:
    s, recs = doc["summary"], doc["records"]
    n = s["seeds_run"] + len(s["seeds_skipped"])
    lines = [
        "# Random scenarios: the default method against every baseline (issue 14)",
        "",
        f"Written by `benchmarks/random_scenarios.py` on {doc['date']} ({doc['machine']}); "
        f"seeds {doc['seeds'][0]}..{doc['seeds'][-1]}, time limit {doc['time_limit']:g} s per "
        f"solve, one fresh process per seed, one at a time. Every J is the evaluator's at "
        f"rtol = {doc['evaluator_rtol']:g} (the baselines are run with that tolerance too). "
        f"\"≤ best\": the method's J ≤ best baseline's J · (1 + {TOLERANCE:g}).",
        "",
        "## Summary",
        "",
        "| | result | issue's target |",
        "|---|---|---|",
        f"| trajectory returned | {s['returned']} of {n} | every one |",
        f"| at or below every baseline | {s['at_or_below_every_baseline']} of {n} | every one |",
        f"| verified (success) | {s['verified']} of {n} (PMP {s['verified_pmp']}, first-order "
        f"{s['verified_first_order']}) | ≥ {TARGET_VERIFIED} of 40 |",
        f"| median solve time | {_fmt(s['median_time'], '.1f')} s | stated |",
        f"| worst solve time | {_fmt(s['worst_time'], '.1f')} s (seed {s['worst_time_seed']}) "
        "| stated |",
        f"| seeds with all 6 baselines costed | {s['baselines_complete']} of {s['seeds_run']} | |",
        f"| seeds skipped (wall-clock cap {doc['cap_minutes']:g} min) | "
        f"{', '.join(map(str, s['seeds_skipped'])) or 'none'} | |",
        "",
        "## Per seed",
        "",
        "| seed | n | tf | cost | constraints | method J | status | verified | kind | time/s "
        "| best baseline | its J | vs best | ≤ best |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in recs:
        m = r.get("method") or {}
        gap = r.get("gap_vs_best")
        lines.append(
            f"| {r['seed']} | {r.get('n', '—')} | {_fmt(r.get('tf'), 'g')} "
            f"| {r.get('cost_kind', '—')} | {', '.join(r.get('constraints', [])) or '—'} "
            f"| {_fmt(m.get('J'), '.8g')} | {m.get('status', '—')} "
            f"| {'yes' if m.get('success') else 'no'} | {m.get('verification_kind') or '—'} "
            f"| {_fmt(m.get('wall_time'), '.1f')} | {r.get('best_baseline') or '—'} "
            f"| {_fmt(r.get('best_baseline_J'), '.8g')} "
            f"| {'—' if gap is None else f'{100 * gap:+.3f}%'} "
            f"| {({True: 'yes', False: '**no**', None: '—'})[r.get('at_or_below_best')]} |"
        )
    names = doc["baselines"]
    lines += [
        "",
        "## Every baseline's J",
        "",
        "| seed | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for r in recs:
        bs = r.get("baselines", {})
        cells = []
        for k in names:
            b = bs.get(k)
            if b is None:
                cells.append("not run")
            elif b["J"] is None:
                cells.append("failed")
            else:
                cells.append(f"{b['J']:.8g} ({b['wall_time']:.0f} s)")
        lines.append(f"| {r['seed']} | " + " | ".join(cells) + " |")
    problems = []
    for r in recs:
        m = r.get("method") or {}
        if r.get("killed"):
            problems.append(f"- seed {r['seed']}: {r['killed']}")
        if m.get("error"):
            problems.append(f"- seed {r['seed']}, solve raised: `{m['error']}`")
        elif m and not m.get("success"):
            problems.append(f"- seed {r['seed']}, solve not verified: {m.get('message', '')}")
        for k, b in r.get("baselines", {}).items():
            if b.get("error"):
                problems.append(f"- seed {r['seed']}, baseline {k} raised: `{b['error']}`")
    lines += ["", "## Failures and unverified answers", ""]
    lines += problems or ["none"]
    lines += ["", "Tracebacks in full are in RANDOM.json.", ""]
    OUT_MD.write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40, help="seeds 0..N-1 (default 40)")
    ap.add_argument("--only", type=int, nargs="+", help="just these seeds")
    ap.add_argument("--time-limit", type=float, default=120.0, help="seconds per solve")
    ap.add_argument("--cap", type=float, default=40.0, help="wall-clock cap in minutes")
    ap.add_argument("--from-json", action="store_true", help="rewrite RANDOM.md only")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--record", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        child(args.child, args.time_limit, args.record)
        return 0
    if args.from_json:
        write_md(json.loads(OUT_JSON.read_text()))
        return 0
    from fieldwatch.methods.baselines import BASELINES
    from fieldwatch.methods.verify import VERIFY_RTOL

    seeds = args.only if args.only else list(range(args.seeds))
    # the solve's limit, its compile and slack, and the six baselines (bounded by design)
    timeout = 2 * args.time_limit + 600
    t0 = time.perf_counter()
    records, skipped = [], []
    doc: dict[str, Any] = {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{os.cpu_count()} cores, Python {sys.version.split()[0]}",
        "seeds": seeds,
        "time_limit": args.time_limit,
        "cap_minutes": args.cap,
        "evaluator_rtol": VERIFY_RTOL,
        "tolerance": TOLERANCE,
        "baselines": list(BASELINES),
    }
    for seed in seeds:
        if time.perf_counter() - t0 > 60 * args.cap:
            skipped.append(seed)
            continue
        rec = run_seed(seed, args.time_limit, timeout)
        records.append(rec)
        m = rec.get("method") or {}
        print(
            f"seed {seed:2d}: J = {_fmt(m.get('J'), '.8g')} ({m.get('verification_kind')}, "
            f"success={m.get('success')}, {_fmt(m.get('wall_time'), '.1f')} s); best baseline "
            f"{rec.get('best_baseline')} {_fmt(rec.get('best_baseline_J'), '.8g')}; "
            f"≤ best: {rec.get('at_or_below_best')}"
            + (f"; {rec['killed']}" if rec.get("killed") else ""),
            flush=True,
        )
        doc.update(records=records, summary=summary(records, skipped))
        OUT_JSON.write_text(json.dumps(doc, indent=1))
        write_md(doc)
    doc.update(records=records, summary=summary(records, skipped))
    OUT_JSON.write_text(json.dumps(doc, indent=1))
    write_md(doc)
    print(json.dumps(doc["summary"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
