"""Benchmark of the gradient method on basis grids (issue 13): time, compile, iterations, memory.

    python benchmarks/gradient_grids.py                     # everything: GRADIENT.md and .json
    python benchmarks/gradient_grids.py --cases grid-3x3 --no-baselines
    python benchmarks/gradient_grids.py --from-json         # GRADIENT.md again from GRADIENT.json
    python benchmarks/gradient_grids.py --write-scenarios   # (re)write the grid TOML files

Cases: the basis grids n = 9, 25, 49, 100 at tf = 20 (``benchmarks/scenarios/grid-*.toml``)
and n = 25 at tf = 100 (``grid-5x5-tf100.toml``). Each run of
:func:`fieldwatch.methods.gradient.solve_gradient` (default settings) happens in a fresh
Python process, so its peak memory (``ru_maxrss``) is its own; inside it the solve is
instrumented, not changed:

- **compile**: JAX reports every tracing, lowering and XLA compilation as a time span
  (``jax.monitoring``); their union is the compile time, and each span is charged to the
  call it happened in (screening, a ``value_and_grad`` of a descent), so that the
  solve's other times exclude it;
- **screening**: ``gradient._screen`` (the starts costed: batched, or one by one with the
  descent's ``value_and_grad`` where the work is small);
- **descent**: ``_descend`` (L-BFGS-B), and within it ``_Objective.value_and_grad``;
- **evaluator**: the judge (:func:`fieldwatch.model.judge.evaluate`: piecewise for n ≤ 12,
  the scalable evaluator above), which re-costs each level's answer.

J of every baseline patrol (:mod:`fieldwatch.methods.baselines`, as ``fieldwatch compare``
runs them) is measured in its own process with a time budget; for n > 12 its final cost is
the scalable evaluator's (the baselines call the judge, Radau, which cannot run there), the
same evaluator that costs the gradient method's answer.

The machine is shared: with each run the script records ``os.getloadavg()`` and the CPU that
other processes used during it (``/proc/stat`` less the child's own CPU time); a run during
which others used more than ``--busy`` cores is run again, once, and the quieter run kept.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
import math
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SCENARIO_DIR = HERE / "scenarios"
OUT_MD, OUT_JSON = HERE / "GRADIENT.md", HERE / "GRADIENT.json"

#: case -> (grid side, tf)
CASES: dict[str, tuple[int, float]] = {
    "grid-3x3": (3, 20.0),
    "grid-5x5": (5, 20.0),
    "grid-7x7": (7, 20.0),
    "grid-10x10": (10, 20.0),
    "grid-5x5-tf100": (5, 100.0),
}
#: issue 13's targets: seconds, and peak memory (GB) where set
TIME_TARGETS = {"grid-3x3": 3.0, "grid-5x5": 20.0, "grid-10x10": 120.0}
MEMORY_TARGETS = {"grid-10x10": 2.0}
BASELINE_NAMES = ("stay", "best-spot", "loop", "lawnmower", "greedy", "random-loops")
COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)


# --------------------------------------------------------------------------- scenarios


def scenario_toml(side: int, tf: float, name: str) -> str:
    """A benchmark grid scenario, written as ``grid-3x3.toml`` and ``grid-5x5.toml`` are.

    Centres at the cell centres of a side×side grid over [0, 50]², ``50 (i + ½) / side``;
    ``sigma = 6`` whatever the spacing (as in both existing files); the paper's dynamics and
    sensor; the robot from (0, 0); the indirect solver's guess held at the first centre.
    The function reproduces the two existing files byte for byte.
    """
    n = side * side
    g = [50.0 * (i + 0.5) / side for i in range(side)]
    centres = ", ".join(f"[{x!r}, {y!r}]" for y in g for x in g)
    row = "[" + ", ".join(["0.1"] * n) + "]"
    lam = "[" + ", ".join([row] * n) + "]"
    times = "[1.0, 5.0, 10.0, 20.0]" if tf <= 20 else f"[1.0, 10.0, {tf / 2!r}, {tf!r}]"
    return f'''name = "{name}"
description = "benchmark: {side}x{side} grid of Gaussian bases (sigma 6) over a 50x50 domain, \
tf = {tf:g}, robot from the corner (0, 0); the paper's dynamics and sensor"

# rectangle Q = [x0, x1] x [y0, y1]
[domain]
x = [0.0, 50.0]
y = [0.0, 50.0]

# Gaussian RBFs c_i(q) = K exp(-|q - q_i|^2 / (2 sigma^2)), eq. (1)
[basis]
centres = [{centres}]
sigma = 6.0
K = 1.0

# weights: dx/dt = A x + w, w ~ N(0, Q); a scalar s means s*I
[dynamics]
A = -0.99
Q = 5.0

# y = C(p) x + v, v ~ N(0, R)
[sensor]
R = 10.0

# robot start p0 and covariance Sigma(t0)
[initial]
p0 = [0.0, 0.0]
Sigma0 = 3.0

# t0 < tf
[horizon]
t0 = 0.0
tf = {tf!r}

# kind = "running" (eq. 4) or "terminal" (eq. 5); M = estimation_weight * int C^T C
[cost]
kind = "running"
control_weight = 1.0
estimation_weight = 1.0

# optional initial guess for the indirect solver (constant, or p as an ellipse)
[guess]
p = [{g[0]!r}, {g[0]!r}]
lam = [0.0, 0.0]
Sigma = 200.0
Lam = {lam}

# times of the panel figures
[plot]
times = {times}
'''


def scenario_path(case: str) -> Path:
    return SCENARIO_DIR / f"{case}.toml"


#: the code a baseline's J depends on (with the scenario file): a change reruns the baselines
BASELINE_SOURCES = (
    "baselines.py",
    "kalman.py",
    "problem.py",
    "field.py",
    "riccati.py",
    "riccati_scalable.py",
    "trajectory.py",
    "symmetric.py",
    "solution.py",
    "budget.py",
    "solvers/common.py",
)


def _code_only(path: Path) -> bytes:
    """The module's syntax tree without docstrings: edits to comments and docs do not count."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            if isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree).encode()


def baseline_key(case: str) -> str:
    """A hash of the scenario file and of the code its baselines run (docstrings aside)."""
    h = hashlib.sha256(scenario_path(case).read_bytes())
    for name in BASELINE_SOURCES:
        h.update(_code_only(ROOT / "src" / "fieldwatch" / name))
    return h.hexdigest()[:16]


def write_scenarios() -> None:
    for case, (side, tf) in CASES.items():
        text = scenario_toml(side, tf, case)
        path = scenario_path(case)
        if path.exists() and path.read_text(encoding="utf-8") == text:
            print(f"{path.relative_to(ROOT)}: unchanged")
            continue
        path.write_text(text, encoding="utf-8")
        print(f"wrote {path.relative_to(ROOT)}")


# --------------------------------------------------------------------------- children


def _union(spans: list[tuple[float, float]]) -> float:
    """Total length of a union of intervals."""
    total, end = 0.0, -math.inf
    for a, b in sorted(spans):
        if b > end:
            total += b - max(a, end)
            end = b
    return total


def _inside(spans, a: float, b: float) -> float:
    """Length of the union of ``spans`` clipped to [a, b]."""
    return _union([(max(s, a), min(e, b)) for s, e in spans if e > a and s < b])


def code_version() -> dict[str, str]:
    """HEAD, and a hash of each solver module as it is on disk now (uncommitted edits too)."""
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
        capture_output=True,
        text=True,
        check=False,
    ).stdout.strip()
    out = {"head": head or "?"}
    for ring in ("methods", "model"):  # (before the rings: src/fieldwatch/solvers)
        for path in sorted((ROOT / "src" / "fieldwatch" / ring).glob("*.py")):
            out[f"{ring}/{path.name}"] = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    return out


def child_gradient(case: str) -> dict[str, Any]:
    """One solve_gradient run, instrumented; run in a fresh process."""
    t_start = time.perf_counter()
    import jax
    import jax.monitoring
    import numpy as np

    import fieldwatch.methods.gradient as grad
    from fieldwatch.app.scenario import load_scenario

    imported = time.perf_counter() - t_start
    start = time.perf_counter()
    jax.numpy.zeros(1).block_until_ready()  # the backend's start-up, outside the solve
    backend = time.perf_counter() - start

    spans: list[tuple[float, float]] = []  # time.time() spans of tracing/lowering/compiling
    jax.monitoring.register_event_time_span_listener(
        lambda event, a, b, **kw: spans.append((a, b)) if event in COMPILE_EVENTS else None
    )
    calls: dict[str, list] = {"vg": [], "screen": [], "descend": [], "judge": []}

    def timed(kind, fn, info=None):
        def wrapper(*args, **kwargs):
            a = time.time()
            out = fn(*args, **kwargs)
            calls[kind].append({"a": a, "b": time.time(), **(info(args, out) if info else {})})
            return out

        return wrapper

    grad._Objective.value_and_grad = timed(
        "vg", grad._Objective.value_and_grad, lambda args, out: {"N": args[0].N}
    )
    grad._screen = timed("screen", grad._screen)  # batched, or start by start (small work)
    grad._descend = timed(
        "descend",
        grad._descend,
        lambda args, out: {"N": args[0].N, "iterations": out.iterations, "name": out.name},
    )
    grad.evaluate = timed("judge", grad.evaluate)

    problem = load_scenario(str(scenario_path(case))).problem
    code = code_version()  # the shared tree may change between runs: each records its own
    load = os.getloadavg()
    a = time.time()
    start = time.perf_counter()
    sol = grad.solve_gradient(problem)
    wall = time.perf_counter() - start
    b = time.time()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB

    def net(c):  # seconds of a call without the compiling inside it
        return (c["b"] - c["a"]) - _inside(spans, c["a"], c["b"])

    compile_total = _inside(spans, a, b)
    vg_by_N: dict[int, list[float]] = {}
    for c in calls["vg"]:
        vg_by_N.setdefault(c["N"], []).append(net(c))
    # a grid's first value_and_grad pays for compiling; the steady cost is the median of the rest
    per_eval = {
        N: {"calls": len(ts), "median": float(np.median(ts[1:] if len(ts) > 1 else ts))}
        for N, ts in sorted(vg_by_N.items())
    }
    descents = [
        {
            "N": c["N"],
            "start": c["name"],
            "iterations": c["iterations"],
            "seconds": c["b"] - c["a"],
            "compile": _inside(spans, c["a"], c["b"]),
            "evaluations": sum(1 for v in calls["vg"] if c["a"] <= v["a"] <= c["b"]),
        }
        for c in calls["descend"]
    ]
    for d in descents:
        d["per_iteration"] = (d["seconds"] - d["compile"]) / max(d["iterations"], 1)
    parts = {
        "compile": compile_total,
        "screening": sum(net(c) for c in calls["screen"]),
        "descent": sum(d["seconds"] - d["compile"] for d in descents),
        "value_and_grad": sum(  # those of the descents (screening may use it too)
            net(v) for v in calls["vg"]
            if any(c["a"] <= v["a"] <= c["b"] for c in calls["descend"])
        ),
        "evaluator": sum(net(c) for c in calls["judge"]),
    }
    parts["other"] = wall - sum(parts[k] for k in ("compile", "screening", "descent", "evaluator"))
    return {
        "case": case,
        "code": code,
        "n": problem.n,
        "tf": problem.tf,
        "imports": imported,
        "backend_start": backend,
        "wall": wall,
        "parts": parts,
        "evaluator_calls": [c["b"] - c["a"] for c in calls["judge"]],
        "per_evaluation": per_eval,
        "descents": descents,
        "levels": sol.diagnostics.get("levels", []),
        "candidates": sol.diagnostics.get("candidates", []),
        "max_rss_gb": rss,
        "load_child": list(load),
        "success": bool(sol.success),
        "status": sol.status,
        "message": sol.message,
        "cost": sol.cost,
        "verification": sol.verification,
        "evaluator": "riccati.evaluate (Radau)"
        if problem.n <= grad.RADAU_MAX_N
        else "riccati_scalable.evaluate_scalable (DOP853)",
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
    }


def child_baseline(case: str, name: str) -> dict[str, Any]:
    """One baseline's J; for n > 12 its final cost by the scalable evaluator."""
    from fieldwatch.app.scenario import load_scenario
    from fieldwatch.methods.patrols import run_baseline
    from fieldwatch.model.judge import choose_integrator

    problem = load_scenario(str(scenario_path(case))).problem
    scalable = choose_integrator(problem) == "scalable"
    start = time.perf_counter()
    sol = run_baseline(problem, name)
    return {
        "case": case,
        "baseline": name,
        "seconds": time.perf_counter() - start,
        "cost": sol.cost,
        "message": sol.message,
        "evaluator": "scalable" if scalable else "radau",
        "max_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    }


# --------------------------------------------------------------------------- parent


def _cpu_busy() -> float:
    """Seconds of CPU all processes have used (``/proc/stat``: all but idle and iowait)."""
    fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(fields) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_child(args: list[str], timeout: float, env: dict | None = None) -> dict[str, Any]:
    """Run this script as a child (``--child ...``); its result and the machine's load.

    ``env``: variables set for the child on top of this process's environment."""
    load = os.getloadavg()
    busy, own, wall = _cpu_busy(), _children_cpu(), time.perf_counter()
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", *args]
    try:
        proc = subprocess.run(
            cmd,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            env={**os.environ, **(env or {})},
        )
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
        if proc.returncode == 0 and lines:
            out = json.loads(lines[-1][len("RESULT ") :])
            out["outcome"] = "ok"
        else:
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            out = {"outcome": "error", "message": f"exit {proc.returncode}: {tail}"}
    except subprocess.TimeoutExpired:
        out = {"outcome": "timed out", "message": f"stopped after {timeout:g} s"}
    elapsed = time.perf_counter() - wall
    child_cpu = _children_cpu() - own
    others = max(0.0, (_cpu_busy() - busy - child_cpu) / elapsed)
    out.update(
        process_seconds=elapsed,
        load_before=list(load),
        load_after=list(os.getloadavg()),
        others_cores=others,
        child_cpu=child_cpu,
    )
    return out


def cold_cache(where: str | None) -> dict[str, str]:
    return {} if where is None else {"FIELDWATCH_JAX_CACHE": where}


def measure_gradient(case: str, args, log, spare, env=None, label="") -> dict[str, Any]:
    """A gradient run; once more when others were busy and ``spare()`` seconds allow it."""
    runs = []
    for attempt in range(2):
        # cold: an empty JAX compilation cache per run (as a first solve of this size), unless
        # env names one
        cache = None if env and "FIELDWATCH_JAX_CACHE" in env else tempfile.mkdtemp()
        r = run_child(["gradient", case], args.budget, {**(env or {}), **cold_cache(cache)})
        r["cache_dir"] = cache or env["FIELDWATCH_JAX_CACHE"]
        runs.append(r)
        log(
            f"  gradient {case}{label}: {r['outcome']}"
            + (f", {r['wall']:.1f} s, J = {r['cost']:.8g}" if r["outcome"] == "ok" else "")
            + f"; others used {r['others_cores']:.2f} cores, load {r['load_after'][0]:.2f}"
        )
        if r["others_cores"] <= args.busy or attempt == 1 or r["outcome"] != "ok":
            break
        if spare() < r["process_seconds"]:
            log(f"  busy machine (> {args.busy:g} cores used by others); no time to run again")
            break
        log(f"  busy machine (> {args.busy:g} cores used by others): once more")
    # the faster run is the less disturbed one (others' CPU is a coarse, whole-run average)
    best = min(runs, key=lambda r: (r["outcome"] != "ok", r.get("wall", math.inf)))
    best["attempts"] = [
        {"others_cores": r["others_cores"], "wall": r.get("wall"), "outcome": r["outcome"]}
        for r in runs
    ]
    if env:
        best["env"] = env
    return best


def fit_exponent(ns, ts) -> float | None:
    import numpy as np

    pts = [(n, t) for n, t in zip(ns, ts, strict=True) if t and t > 0]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def analyse(results: dict[str, Any]) -> dict[str, Any]:
    """Growth of the time per evaluation and per iteration with n (the tf = 20 grids)."""
    rows = [r for c, r in results.items() if CASES[c][1] == 20.0 and r.get("outcome") == "ok"]
    rows.sort(key=lambda r: r["n"])
    out: dict[str, Any] = {"n": [r["n"] for r in rows]}
    if not rows:
        return out
    N0 = min(int(k) for k in rows[0]["per_evaluation"])
    evals = [r["per_evaluation"].get(str(N0), r["per_evaluation"].get(N0)) for r in rows]
    out["steps"] = N0
    out["per_evaluation"] = [e["median"] if e else None for e in evals]
    coarse = [[d for d in r["descents"] if d["N"] == N0] for r in rows]
    out["per_iteration"] = [
        sum(d["seconds"] - d["compile"] for d in ds) / max(sum(d["iterations"] for d in ds), 1)
        for ds in coarse
    ]
    out["exponent_evaluation"] = fit_exponent(out["n"], out["per_evaluation"])
    out["exponent_iteration"] = fit_exponent(out["n"], out["per_iteration"])
    big = [i for i, n in enumerate(out["n"]) if n >= 25]
    if len(big) >= 2:
        out["exponent_evaluation_n25"] = fit_exponent(
            [out["n"][i] for i in big], [out["per_evaluation"][i] for i in big]
        )
    return out


# --------------------------------------------------------------------------- report


def _f(x, fmt="{:.1f}", none="—"):
    return none if x is None else fmt.format(x)


def _iterations(r: dict) -> str:
    """L-BFGS iterations: every start on the coarsest grid, then each refined grid."""
    starts = [  # (rows of older runs: candidate records with "descended", no "outcome")
        c.get("iterations") or 0
        for c in r["candidates"]
        if c.get("outcome", "descended" if c.get("descended") else "screened") != "screened"
    ]
    levels = [lv["iterations"] for lv in r["levels"][1:]]
    first = r["levels"][0]["steps"] if r["levels"] else "?"
    return f"{'+'.join(map(str, starts))} @ {first}" + "".join(
        f"; {it} @ {lv['steps']}" for it, lv in zip(levels, r["levels"][1:], strict=True)
    )


def _code_note(rows) -> list[str]:
    """Which version of the gradient code each run measured (the tree is shared)."""
    seen: dict[str, list[str]] = {}
    for _, label, r in rows:
        c = r.get("code")
        if c:  # grouped by the solver files' contents (HEAD also moves with other commits)
            files = ", ".join(f"{k} {v}" for k, v in c.items() if k != "head")
            seen.setdefault(files, []).append(f"{label} (HEAD {c['head']})")
    if not seen:
        return []
    if len(seen) == 1:
        key, labels = next(iter(seen.items()))
        heads = sorted({lb.rsplit("(HEAD ", 1)[1].rstrip(")") for lb in labels})
        return [
            f"Solver code measured, the same in every run (sha256 prefixes of the files on disk, "
            f"HEAD {', '.join(heads)}): {key}.",
            "",
        ]
    lines = ["**The runs measured different versions of the gradient code** (shared tree):", ""]
    lines += [f"- {key}: {', '.join(labels)}" for key, labels in seen.items()]
    return [*lines, ""]


def _kept_note(doc: dict[str, Any]) -> list[str]:
    kept = doc.get("kept", [])
    if not kept:
        return []
    when = ", ".join(f"{c} ({doc['kept_dates'].get(c, '?')})" for c in kept)
    return [
        f"**Rows kept from earlier runs** (not run this time; machine and load as they were "
        f"then, in the JSON): {when}.",
        "",
    ]


def report(doc: dict[str, Any]) -> str:
    results, baselines, info = doc["results"], doc.get("baselines", {}), doc["machine"]
    growth = doc.get("growth", {})
    rows = [(case, case, r) for case, r in results.items()] + [
        (v["case"], f"{v['case']} ({v['label']})", v) for v in doc.get("variants", [])
    ]
    lines = [
        "# Gradient method on basis grids (issue 13)",
        "",
        f"Written by `python benchmarks/gradient_grids.py{doc['argv']}` on {doc['date']} "
        f"({doc['elapsed']:.0f} s in all).",
        "",
        f"Machine: {info['cpu']}, {info['cores']} cores shared with other work (load average "
        f"at start {info['load']}); {info['platform']}; Python {info['python']}, JAX "
        f"{info.get('jax', '?')} on {info.get('devices', '?')}; fieldwatch at commit "
        f"{info['commit']}. Thread settings (`OMP_NUM_THREADS`, XLA) left at their defaults.",
        "",
        "Every run is `solve_gradient(problem)` with its defaults (tolerance, starts and grids "
        "as the module sets them; the iterations column shows what it did), in a fresh "
        "process. **Wall** is the "
        "call alone (imports and JAX's start-up excluded, listed in the JSON). **Compile** is "
        "the union of the time spans JAX reports for tracing, lowering and XLA compilation "
        "(`jax.monitoring`); **solve** = wall − compile. Each grid of the Δt refinement is a "
        "new shape, so compile is paid once per grid. Every run starts with an empty JAX "
        "compilation cache (`FIELDWATCH_JAX_CACHE` set to a new directory: a first solve of "
        "its size) except the *warm compilation cache* row, which reuses the cache its case's "
        "kept run filled. **Others** is the CPU (in cores) that "
        "other processes used during the run; a run above "
        f"{doc['busy']:g} cores was run once more (while the deadline allowed) and the faster "
        "run kept (both attempts are in the JSON).",
        "",
        *_kept_note(doc),
        *_code_note(rows),
        "## Results",
        "",
        "| case | n | tf | wall (s) | compile (s) | solve (s) | target | L-BFGS iterations "
        "(starts @ coarsest grid; refinements) | peak memory (GB) | J (evaluator) | verified "
        "| ≤ every baseline | others (cores) | load 1/5/15 min |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case, label, r in rows:
        side, tf = CASES[case]
        n = side * side
        if r.get("outcome") != "ok":
            lines.append(
                f"| {label} | {n} | {tf:g} | {r['outcome']}: {r.get('message', '')} "
                "| | | | | | | | | | |"
            )
            continue
        target = TIME_TARGETS.get(case)
        tgt = "—"
        if target is not None:
            tgt = f"≤ {target:g} s: " + ("met" if r["wall"] <= target else "**not met**")
        mem = f"{r['max_rss_gb']:.2f}"
        if case in MEMORY_TARGETS:
            ok = r["max_rss_gb"] <= MEMORY_TARGETS[case]
            mem += f" (≤ {MEMORY_TARGETS[case]:g}: {'met' if ok else '**not met**'})"
        b = baselines.get(case, {})
        costed = [x["cost"] for x in b.values() if x.get("outcome") == "ok"]
        if not b:
            below = "not run"
        elif not costed:
            below = "no baseline costed"
        else:
            below = "yes" if r["cost"] <= min(costed) else "**no**"
            missing = len(BASELINE_NAMES) - len(costed)
            if missing:
                below += f" ({missing} not costed)"
        verified = "yes" if r["success"] else f"**no**: {r['message']}"
        load = "/".join(f"{x:.1f}" for x in r["load_after"])
        lines.append(
            f"| {label} | {n} | {tf:g} | {r['wall']:.1f} | {r['parts']['compile']:.1f} | "
            f"{r['wall'] - r['parts']['compile']:.1f} | {tgt} | {_iterations(r)} | {mem} | "
            f"{r['cost']:.6f} | {verified} | {below} | {r['others_cores']:.2f} | {load} |"
        )
    lines += [
        "",
        "Verification is the gradient method's own, *first order*: ‖projected ∇J_Δ‖ ≤ 1e-5 "
        "|J| on the last grid and J (evaluator) moved ≤ tol on the last halving of Δt. J is the "
        "evaluator's on the returned path: Radau (`riccati.evaluate`) for n ≤ 12, "
        "`riccati_scalable.evaluate_scalable` above.",
        "",
        "## Where the time goes",
        "",
        "Seconds of the wall time: compile (all grids), screening the starts, the "
        "descents without their compiling (L-BFGS-B, of which the `value_and_grad` calls), the "
        "evaluator re-costing each grid's answer, and the rest.",
        "",
        "| case | compile | screening | descent | (of it value_and_grad) | evaluator (calls) "
        "| other | per evaluation at each grid (ms; steps: calls) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for _, label, r in rows:
        if r.get("outcome") != "ok":
            continue
        p = r["parts"]
        ev = ", ".join(f"{s:.1f}" for s in r["evaluator_calls"])
        per = "; ".join(
            f"{N}: {1e3 * e['median']:.1f} ({e['calls']})" for N, e in r["per_evaluation"].items()
        )
        lines.append(
            f"| {label} | {p['compile']:.1f} | {p['screening']:.1f} | {p['descent']:.1f} | "
            f"{p['value_and_grad']:.1f} | {p['evaluator']:.1f} ({ev}) | {p['other']:.1f} "
            f"| {per} |"
        )
    if growth.get("per_evaluation"):
        lines += [
            "",
            f"## Time per iteration against n (tf = 20, the coarsest grid: {growth['steps']} "
            "steps)",
            "",
            "| n | " + " | ".join(map(str, growth["n"])) + " | fitted exponent |",
            "|---|" + "---|" * len(growth["n"]) + "---|",
            "| ms per value_and_grad (median, compile excluded) | "
            + " | ".join(_f(1e3 * x if x else None, "{:.2f}") for x in growth["per_evaluation"])
            + f" | n^{_f(growth.get('exponent_evaluation'), '{:.2f}')}"
            + (
                f" (n ≥ 25: n^{growth['exponent_evaluation_n25']:.2f})"
                if growth.get("exponent_evaluation_n25") is not None
                else ""
            )
            + " |",
            "| ms per L-BFGS iteration (descents on that grid, compile excluded) | "
            + " | ".join(_f(1e3 * x, "{:.2f}") for x in growth["per_iteration"])
            + f" | n^{_f(growth.get('exponent_iteration'), '{:.2f}')} |",
            "",
            "The exponent is the least-squares slope of log time against log n. The "
            "rank-one update and the diagonal prediction are O(n²) per step.",
        ]
    if baselines:
        lines += [
            "",
            "## J of the baseline patrols",
            "",
            "Each baseline (`fieldwatch.methods.baselines`, as `fieldwatch compare` runs them) "
            "in its own "
            "process with a time budget (default "
            f"{doc['baseline_budget']:g} s); for n > 12 its final cost is "
            "`evaluate_scalable`'s (the baselines' own judge, Radau, cannot run there). "
            "Seconds in brackets. A baseline's J depends only on the scenario and the baseline "
            "code, so `GRADIENT.json` keeps it, keyed by a hash of both, and later runs reuse it "
            "(`--rerun-baselines` to measure again); when each was measured is in the JSON. "
            "The gradient J column repeats the table above.",
            "",
            "| case | " + " | ".join(BASELINE_NAMES) + " | gradient J | gradient − best baseline |",
            "|---|" + "---|" * len(BASELINE_NAMES) + "---|---|",
        ]
        for case, b in baselines.items():
            r = results.get(case, {})
            cells = []
            for name in BASELINE_NAMES:
                x = b.get(name)
                if x is None:
                    cells.append("not run")
                elif x.get("outcome") == "ok":
                    cells.append(f"{x['cost']:.4f} ({x['seconds']:.0f} s)")
                else:
                    cells.append(f"**not costed**: {x['outcome']} ({x.get('message', '')})")
            costed = [x["cost"] for x in b.values() if x.get("outcome") == "ok"]
            gj = r.get("cost") if r.get("outcome") == "ok" else None
            diff = _f(gj - min(costed), "{:+.4f}") if gj is not None and costed else "—"
            lines.append(f"| {case} | " + " | ".join(cells) + f" | {_f(gj, '{:.4f}')} | {diff} |")
    lines += ["", *doc.get("notes_md", [])]
    return "\n".join(lines).rstrip() + "\n"


# --------------------------------------------------------------------------- main


def machine() -> dict[str, str]:
    cpu = platform.processor() or "?"
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    git = ["git", "-C", str(ROOT)]
    commit = subprocess.run(
        [*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
    ).stdout.strip()
    dirty = subprocess.run(
        [*git, "status", "--porcelain", "--", "src"], capture_output=True, text=True, check=False
    ).stdout.strip()
    return {
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "load": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "python": platform.python_version(),
        "commit": (commit or "?") + (" (with uncommitted changes under src/)" if dirty else ""),
        "platform": platform.platform(),
    }


def _finite(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    parser.add_argument("--no-baselines", action="store_true")
    parser.add_argument(
        "--baseline-cases",
        nargs="+",
        choices=list(CASES),
        help="cases whose baselines are costed (default: every case run)",
    )
    parser.add_argument("--budget", type=float, default=240.0, help="seconds per gradient run")
    parser.add_argument(
        "--baseline-budget", type=float, default=120.0, help="seconds per baseline run"
    )
    parser.add_argument(
        "--busy", type=float, default=1.0, help="others' cores above which a run is repeated"
    )
    parser.add_argument(
        "--deadline",
        type=float,
        default=600.0,
        help="seconds for the gradient runs: a busy run is repeated only while they allow",
    )
    parser.add_argument(
        "--one-blas-thread",
        nargs="*",
        default=["grid-3x3"],
        help="cases run once more with OPENBLAS_NUM_THREADS=1 (a supplementary row)",
    )
    parser.add_argument(
        "--rerun-baselines",
        action="store_true",
        help="run the baselines even where GRADIENT.json has them for the same code and scenario",
    )
    parser.add_argument("--from-json", action="store_true")
    parser.add_argument("--write-scenarios", action="store_true")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.child:
        kind, *rest = args.child
        out = child_gradient(*rest) if kind == "gradient" else child_baseline(*rest)
        print("RESULT " + json.dumps(_finite(out), default=float), flush=True)
        return 0
    if args.write_scenarios:
        write_scenarios()
        return 0
    if args.from_json:
        doc = json.loads(OUT_JSON.read_text(encoding="utf-8"))
        OUT_MD.write_text(report(doc), encoding="utf-8")
        print(f"wrote {OUT_MD.relative_to(ROOT)} from {OUT_JSON.relative_to(ROOT)}")
        return 0

    started = time.perf_counter()

    def log(message: str) -> None:
        print(f"[{time.perf_counter() - started:6.1f} s] {message}", flush=True)

    doc: dict[str, Any] = {
        "argv": "".join(f" {a}" for a in sys.argv[1:]),
        "machine": machine(),
        "busy": args.busy,
        "baseline_budget": args.baseline_budget,
        "results": {},
        "baselines": {},
    }
    previous = json.loads(OUT_JSON.read_text(encoding="utf-8")) if OUT_JSON.exists() else {}
    doc["notes_md"] = previous.get("notes_md", [])  # the hand-written analysis, kept
    # the cases not run this time keep their previous rows (each row names its code version)
    doc["kept"] = sorted(
        {c for c in previous.get("results", {}) if c not in args.cases}
        | set(previous.get("kept_dates", {})) - set(args.cases),
        key=list(CASES).index,
    )
    doc["kept_dates"] = {
        c: previous.get("kept_dates", {}).get(c, previous.get("date", "?")) for c in doc["kept"]
    }
    doc["results"] = {c: previous["results"][c] for c in doc["kept"]}
    doc["baselines"] = dict(previous.get("baselines", {}))

    def write() -> None:
        doc["date"] = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
        doc["elapsed"] = time.perf_counter() - started
        doc["results"] = {c: doc["results"][c] for c in CASES if c in doc["results"]}
        doc["growth"] = analyse(doc["results"])
        OUT_JSON.write_text(json.dumps(_finite(doc), indent=1) + "\n", encoding="utf-8")
        OUT_MD.write_text(report(doc), encoding="utf-8")

    #: rough seconds of each case's process, for the rerun decisions (the previous run's if known)
    estimate = {c: 30.0 for c in CASES} | {"grid-10x10": 120.0, "grid-5x5-tf100": 90.0}
    for c, r in previous.get("results", {}).items():
        if r.get("process_seconds"):
            estimate[c] = r["process_seconds"]
    variants = [c for c in args.one_blas_thread if c in args.cases]
    todo = list(args.cases) + [f"{c} (variant)" for c in variants for _ in range(2)]

    def spare() -> float:
        left = args.deadline - (time.perf_counter() - started)
        return left - sum(estimate.get(c.split(" ")[0], 30.0) for c in todo)

    for case in args.cases:
        todo.remove(case)
        r = measure_gradient(case, args, log, spare)
        doc["results"][case] = r
        if r.get("outcome") == "ok":
            doc["machine"].setdefault("jax", r["jax"])
            doc["machine"].setdefault("devices", ", ".join(r["devices"]))
        write()
    doc["variants"] = [v for v in previous.get("variants", []) if v["case"] not in args.cases]
    for case in variants:
        # the same run with OpenBLAS on one thread (L-BFGS-B's BLAS calls), cold; and with the
        # compilation cache that the kept run filled (a second solve of the same size)
        for label, env in (
            ("OPENBLAS_NUM_THREADS=1", {"OPENBLAS_NUM_THREADS": "1"}),
            ("warm compilation cache", cold_cache(doc["results"][case].get("cache_dir"))),
        ):
            todo.remove(f"{case} (variant)")
            if not env:
                continue
            r = measure_gradient(case, args, log, spare, env, f" ({label})")
            doc["variants"].append({"case": case, "label": label, **r})
            write()
    for r in [*(doc["results"][c] for c in args.cases), *doc["variants"]]:
        where = r.get("cache_dir")
        if where and where.startswith(tempfile.gettempdir()):
            shutil.rmtree(where, ignore_errors=True)
    if not args.no_baselines:
        old = previous.get("baselines", {})
        for case in [c for c in args.cases if c in (args.baseline_cases or args.cases)]:
            key = baseline_key(case)
            cached = old.get(case, {})
            doc["baselines"][case] = {}
            for name in BASELINE_NAMES:
                b = cached.get(name)
                if b is None or b.get("key") != key or args.rerun_baselines:
                    b = run_child(["baseline", case, name], args.baseline_budget)
                    b["key"] = key
                    b["measured"] = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
                    b["budget"] = args.baseline_budget
                    how = "run"
                else:
                    how = f"cached from {b['measured']}"
                doc["baselines"][case][name] = b
                log(
                    f"  baseline {case} {name}: {b['outcome']}"
                    + (f", J = {b['cost']:.8g}" if b["outcome"] == "ok" else "")
                    + f" ({how})"
                )
            write()
    log(f"done; wrote {OUT_MD.relative_to(ROOT)} and {OUT_JSON.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
