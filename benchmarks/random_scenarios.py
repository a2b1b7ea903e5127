"""Benchmark on seeded random scenarios (issue 14): the default method against every baseline.

    python benchmarks/random_scenarios.py                    # seeds 0..39: RANDOM.md and .json
    python benchmarks/random_scenarios.py --seeds 3 --time-limit 60
    python benchmarks/random_scenarios.py --only 5 17        # just these seeds
    python benchmarks/random_scenarios.py --from-json        # the summary and RANDOM.md again

Scenarios are :func:`fieldwatch.app.random_scenarios.random_scenario` (seed). Each seed runs in
its own fresh Python process (one at a time: the machine is shared), which

1. solves with ``fieldwatch.solve(scenario, method="auto", time_limit=...)``: the public
   path a user runs (it calls :func:`fieldwatch.app.solve.solve_scenario`, as the CLI does),
   so the answer is the default method's after its second-order check (issue 28) and a
   saddle's escape; its J is the evaluator's, at ``VERIFY_RTOL``. (Until issue 28 the child
   called ``solve_scenario`` directly; the docstring had named ``fieldwatch.methods.solve``.)
   The record keeps ``verification["second_order"]`` (the classification, ``λ_min/λ_max``,
   both grids, whether it is firm, the Hessian-vector products, the check's seconds) and,
   where a saddle was escaped, ``diagnostics["escape"]`` (the saddle's J and the escaped J).
   The second-order phase is also timed from the solve's progress messages (from the first
   ``"second order:"`` line to the return), which counts every check and escape; then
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


def _second_order_fields(sol, marks: list[tuple[float, str]], wall: float) -> dict[str, Any]:
    """The record's second-order entries: the check that was returned, the escape if any,
    and the whole second-order phase's seconds (every check and escape)."""
    so = (sol.verification or {}).get("second_order")
    out: dict[str, Any] = {"second_order": None, "escape": None, "saddles_met": 0}
    if isinstance(so, dict):
        d = {k: (_finite(v) if isinstance(v, float) else v) for k, v in so.items()}
        lo, hi = _finite(so.get("lambda_min")), _finite(so.get("lambda_max"))
        d["ratio"] = lo / hi if lo is not None and hi else None
        out["second_order"] = d
    diagnostics = sol.diagnostics or {}
    esc = diagnostics.get("escape")
    if isinstance(esc, dict):
        out["escape"] = {k: (_finite(v) if isinstance(v, float) else v) for k, v in esc.items()}
    out["saddles_met"] = sum(
        isinstance(o, dict) and o.get("label") == "saddle (second order)"
        for o in diagnostics.get("optima", [])
    )
    out["second_order_messages"] = [m for _, m in marks]
    out["second_order_phase_seconds"] = wall - marks[0][0] if marks else None
    return out


def code_fingerprint() -> dict[str, Any]:
    """What code runs: the ``fieldwatch`` package that is imported (its directory), its
    checkout's ``HEAD`` and a SHA-1 of every source file in it (path and bytes), which
    tells apart a working tree changed mid-run. (A module imported later in the solve is
    read then: an edit after this fingerprint can still reach it.)"""
    import hashlib

    import fieldwatch

    h = hashlib.sha1()
    src = Path(fieldwatch.__file__).resolve().parent
    for f in sorted(src.rglob("*.py")):
        h.update(str(f.relative_to(src)).encode() + b"\0" + f.read_bytes() + b"\0")
    head = _git(["git", "-C", str(src), "rev-parse", "--short", "HEAD"])
    return {"package": str(src), "head": head, "src_sha1": h.hexdigest()[:12]}


def child(seed: int, time_limit: float, out: Path) -> None:
    """One seed: the solve, then every baseline; the record rewritten after each step."""
    import numpy as np

    import fieldwatch
    from fieldwatch.app.random_scenarios import random_scenario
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
        "code": code_fingerprint(),
        "method": None,
        "baselines": {},
    }

    def save() -> None:
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(rec))
        tmp.replace(out)

    save()
    start = time.perf_counter()
    # when each "second order:" progress line came (seconds since the start)
    marks: list[tuple[float, str]] = []

    def progress(message: str) -> None:
        if message.startswith("second order"):
            marks.append((time.perf_counter() - start, message))

    try:
        sol = fieldwatch.solve(sc, method="auto", time_limit=time_limit, progress=progress)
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
        rec["method"].update(_second_order_fields(sol, marks, rec["method"]["wall_time"]))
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
        "code_versions": _code_versions(records),
        **second_order_summary(records),
    }


def _code_versions(records: list[dict[str, Any]]) -> dict[str, list[int]]:
    """The seeds per code fingerprint (``HEAD`` / source SHA-1) they ran on."""
    out: dict[str, list[int]] = {}
    for r in records:
        c = r.get("code") or {}
        out.setdefault(f"{c.get('head')} / src {c.get('src_sha1')}", []).append(r["seed"])
    return out


def _check_seconds(m: dict[str, Any]) -> float | None:
    """The second-order phase's seconds (every check and escape), else the check's."""
    if m.get("second_order_phase_seconds") is not None:
        return m["second_order_phase_seconds"]
    so = m.get("second_order") or {}
    return so.get("seconds") if so.get("classification") is not None else None


def second_order_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Issue 28's figures: each answer's classification, the saddles met and escaped, and
    what the check costs."""
    counts: dict[str, int] = {c: 0 for c in ("strict local minimum", "degenerate", "saddle")}
    reasons: dict[str, list[int]] = {}
    saddles, escaped, not_escaped, differ, not_firm = [], [], [], [], []
    secs: list[tuple[float, int]] = []
    walls, shares = [], []
    for r in records:
        m = r.get("method") or {}
        so = m.get("second_order")
        if not m or "second_order" not in m:
            reasons.setdefault("no record (the solve raised or was killed)", []).append(r["seed"])
            continue
        if so is None:
            reasons.setdefault("no verification['second_order'] on the answer", []).append(
                r["seed"]
            )
            continue
        c = so.get("classification")
        if c is None:
            reasons.setdefault(so.get("reason") or "(no reason)", []).append(r["seed"])
        else:
            counts[c] = counts.get(c, 0) + 1
            if so.get("classification_coarse") != c:
                differ.append(r["seed"])
            if not so.get("firm"):
                not_firm.append(r["seed"])
        # each saddle listed among the optima was escaped to a lower J (escape_saddle lists
        # it only then); an answer returned as a saddle was not (its escape found nothing
        # lower, or had no time)
        left = int(c == "saddle")
        met = int(m.get("saddles_met") or 0) + left
        if met:
            saddles.append((r["seed"], met))
            escaped.append((r["seed"], met - left))
            if left:
                not_escaped.append(r["seed"])
        t = _check_seconds(m)
        if t is not None and m.get("wall_time"):
            secs.append((t, r["seed"]))
            walls.append(m["wall_time"])
            shares.append(t / m["wall_time"])
    times = [t for t, _ in secs]
    return {
        "second_order_counts": counts,
        "second_order_not_classified": reasons,
        "second_order_coarse_differs": differ,
        "second_order_not_firm": not_firm,
        "saddle_seeds": [seed for seed, _ in saddles],
        "saddles_met": sum(k for _, k in saddles),
        "saddles_escaped": sum(k for _, k in escaped),
        "saddles_not_escaped_seeds": not_escaped,
        "check_median_seconds": statistics.median(times) if times else None,
        "check_worst_seconds": max(secs)[0] if secs else None,
        "check_worst_seed": max(secs)[1] if secs else None,
        "check_median_share": statistics.median(shares) if shares else None,
        "check_worst_share": max(shares) if shares else None,
        "check_total_share": sum(times) / sum(walls) if secs else None,
    }


# --------------------------------------------------------------------------- report


def _fmt(x: float | None, spec: str = ".6g") -> str:
    return "—" if x is None else format(x, spec)


_SHORT = {"strict local minimum": "min", "degenerate": "degen.", "saddle": "saddle"}


def _tree(lines: list[str] | None) -> str:
    if lines is None:
        return "not recorded"
    return "clean" if not lines else "; ".join(f"`{ln}`" for ln in lines)


def _versions(doc: dict[str, Any]) -> str:
    """Which code the seeds ran on (each child fingerprints ``src/fieldwatch`` as it starts)."""
    v = doc["summary"].get("code_versions")
    if not v:
        return ""
    where = (doc.get("code") or {}).get("package")
    if where:
        where = f"fieldwatch imported from `{where}`. "
    if len(v) == 1:
        return (
            f"{where or ''}Every seed ran on the same source (HEAD / SHA-1 of src: "
            f"{next(iter(v))})."
        )
    parts = "; ".join(f"{k}: seed {_seeds(seeds)}" for k, seeds in v.items())
    return f"{where or ''}**The source changed during the run** (HEAD / SHA-1 of src): {parts}."


def _class_cell(m: dict[str, Any]) -> str:
    so = m.get("second_order")
    if not so:
        return "—"
    c = so.get("classification")
    if c is None:
        return "n/c"
    cell = _SHORT.get(c, c)
    if so.get("classification_coarse") != c:
        cell += "°"
    if not so.get("firm"):
        cell += "~"
    if m.get("escape"):
        cell += " (escaped a saddle)"
    return cell


def _seeds(xs: list[int]) -> str:
    return ", ".join(map(str, xs)) or "none"


def _second_order_rows(s: dict[str, Any], n: int) -> list[str]:
    if "second_order_counts" not in s:
        return []
    c = s["second_order_counts"]
    classified = sum(c.values())
    nc = s["second_order_not_classified"]
    nc_text = "; ".join(f"{reason} (seed {_seeds(seeds)})" for reason, seeds in nc.items())
    return [
        f"| second order: classified | {classified} of {n}: strict local minimum "
        f"{c.get('strict local minimum', 0)}, degenerate {c.get('degenerate', 0)}, saddle "
        f"{c.get('saddle', 0)} | each stated |",
        f"| second order: not classified | {sum(len(v) for v in nc.values())}"
        + (f": {nc_text}" if nc_text else "")
        + " | reason stated |",
        f"| second order: not firm (within the discretisation error) | "
        f"{len(s['second_order_not_firm'])} (seed {_seeds(s['second_order_not_firm'])}) | |",
        f"| second order: the coarse grid classifies otherwise | "
        f"{len(s['second_order_coarse_differs'])} (seed "
        f"{_seeds(s['second_order_coarse_differs'])}) | |",
        f"| saddles met (the answer, or an answer it was escaped from) | {s['saddles_met']} on "
        f"{len(s['saddle_seeds'])} seed(s) ({_seeds(s['saddle_seeds'])}) | |",
        f"| saddles escaped to a lower J | {s['saddles_escaped']} of {s['saddles_met']} "
        f"(returned as a saddle: seed {_seeds(s['saddles_not_escaped_seeds'])}) | every one |",
        f"| second-order check, median / worst | {_fmt(s['check_median_seconds'], '.1f')} s / "
        f"{_fmt(s['check_worst_seconds'], '.1f')} s (seed {s['check_worst_seed']}) | |",
        f"| its share of the solve time, median / worst / all seeds | "
        f"{_pct(s['check_median_share'])} / {_pct(s['check_worst_share'])} / "
        f"{_pct(s['check_total_share'])} | |",
    ]


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f}%"


def _second_order_details(recs: list[dict[str, Any]]) -> list[str]:
    out = []
    for r in recs:
        m = r.get("method") or {}
        so = m.get("second_order")
        esc = m.get("escape")
        if so is None:
            continue
        c = so.get("classification")
        if (
            c == "strict local minimum"
            and so.get("firm")
            and not esc
            and (so.get("classification_coarse") == c)
        ):
            continue
        if c is None:
            text = f"not classified: {so.get('reason')}"
        else:
            text = (
                f"{c} (coarse grid: {so.get('classification_coarse')}; firm: "
                f"{so.get('firm')}): λ_min/λ_max = {_fmt(so.get('ratio'), '.3g')}, λ_min = "
                f"{_fmt(so.get('lambda_min'), '.4g')} ± {_fmt(so.get('discretisation'), '.1g')}"
                f" (coarse {_fmt(so.get('lambda_min_coarse'), '.4g')}), λ_max = "
                f"{_fmt(so.get('lambda_max'), '.4g')}; {so.get('hessian_vector_products')} "
                f"products on {so.get('steps')} steps, {so.get('active_constraints')} active "
                f"constraints, {_fmt(so.get('seconds'), '.1f')} s"
            )
            if so.get("flat_motion"):
                text += f"; its direction moves {so['flat_motion']}"
            if so.get("flat_directions"):
                text += f"; projected out: {', '.join(so['flat_directions'])}"
        if esc:
            text += (
                f". Escaped a saddle: J {esc.get('saddle_cost'):.10g} → {esc.get('cost'):.10g} "
                f"({esc['cost'] / esc['saddle_cost'] - 1:+.2g} relative; "
                f"λ_min/λ_max = {_fmt(esc.get('lambda_ratio'), '.3g')}, {esc.get('method')}; "
                f"{m.get('saddles_met')} saddle(s) met)"
            )
        out.append(f"- seed {r['seed']}: {text}")
    return out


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
        f"\"≤ best\": the method's J ≤ best baseline's J · (1 + {TOLERANCE:g}). "
        f"Commit measured: {doc.get('commit', '—')}; the working tree at the start of the "
        f"run (`git status --short`): {_tree(doc.get('worktree'))}. {_versions(doc)}",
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
        *_second_order_rows(s, n),
        "",
        "## Per seed",
        "",
        'Second order (issue 28): *class* is `verification["second_order"]`\'s '
        "classification of the answer returned (min = strict local minimum, degen. = "
        "degenerate, saddle, n/c = not classified), with ° where the coarse grid's differs "
        "and ~ where it is not firm; *check s* is the second-order phase (every check and "
        "escape).",
        "",
        "| seed | n | tf | cost | constraints | method J | status | verified | kind | time/s "
        "| class | λ_min/λ_max | check s | best baseline | its J | vs best | ≤ best |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in recs:
        m = r.get("method") or {}
        gap = r.get("gap_vs_best")
        lines.append(
            f"| {r['seed']} | {r.get('n', '—')} | {_fmt(r.get('tf'), 'g')} "
            f"| {r.get('cost_kind', '—')} | {', '.join(r.get('constraints', [])) or '—'} "
            f"| {_fmt(m.get('J'), '.8g')} | {m.get('status', '—')} "
            f"| {'yes' if m.get('success') else 'no'} | {m.get('verification_kind') or '—'} "
            f"| {_fmt(m.get('wall_time'), '.1f')} | {_class_cell(m)} "
            f"| {_fmt((m.get('second_order') or {}).get('ratio'), '.3g')} "
            f"| {_fmt(_check_seconds(m), '.1f')} | {r.get('best_baseline') or '—'} "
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
    lines += ["", "## Second order: every answer not a firm strict local minimum", ""]
    lines += _second_order_details(recs) or ["none"]
    lines += ["", "## Failures and unverified answers", ""]
    lines += problems or ["none"]
    lines += ["", "Tracebacks in full are in RANDOM.json.", ""]
    OUT_MD.write_text("\n".join(lines))


def _git(cmd: list[str]) -> str | None:
    try:
        return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.rstrip()
    except (OSError, subprocess.CalledProcessError):
        return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40, help="seeds 0..N-1 (default 40)")
    ap.add_argument("--only", type=int, nargs="+", help="just these seeds")
    ap.add_argument("--time-limit", type=float, default=120.0, help="seconds per solve")
    ap.add_argument("--cap", type=float, default=40.0, help="wall-clock cap in minutes")
    ap.add_argument("--from-json", action="store_true", help="the summary and RANDOM.md again")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--record", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        child(args.child, args.time_limit, args.record)
        return 0
    if args.from_json:  # the summary recomputed from the records
        doc = json.loads(OUT_JSON.read_text())
        doc["summary"] = summary(doc["records"], doc["summary"]["seeds_skipped"])
        OUT_JSON.write_text(json.dumps(doc, indent=1))
        write_md(doc)
        return 0
    from fieldwatch.methods.baselines import BASELINES
    from fieldwatch.methods.verify import VERIFY_RTOL

    seeds = args.only if args.only else list(range(args.seeds))
    # the solve's limit, its compile and slack, and the six baselines (bounded by design)
    timeout = 2 * args.time_limit + 600
    t0 = time.perf_counter()
    records, skipped = [], []
    git = ["git", "-C", str(HERE.parent)]
    doc: dict[str, Any] = {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": _git(git + ["rev-parse", "--short", "HEAD"]),
        "worktree": (_git(git + ["status", "--short"]) or "").splitlines(),
        "code": code_fingerprint(),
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
            f"≤ best: {rec.get('at_or_below_best')}; second order: {_class_cell(m)} "
            f"({_fmt(_check_seconds(m), '.1f')} s)"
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
