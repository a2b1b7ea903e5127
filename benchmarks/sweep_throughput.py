"""Sweep throughput (issue 17): the same runs on 1 and 2 Dask workers, and in one plain process.

    python benchmarks/sweep_throughput.py                  # SWEEP.md and SWEEP.json
    python benchmarks/sweep_throughput.py --sweep FILE --repeats 2

Each measurement is a fresh process, timed from outside (wall clock, Python start to exit):

- **serial**: one Python process solving the runs one after another with
  :func:`fieldwatch.app.sweep.execute` (what a worker does), nothing written;
- **workers N**: ``fieldwatch sweep FILE --workers N`` into a new directory: a local
  cluster of N process workers (starting it, and each worker's imports, are included), each
  run written to its run directory, the results and the summary picture.

The default sweep is ``examples/sweep-paper-b.toml`` (12 gradient runs on paper-b). A first
serial pass, not counted, fills JAX's compile cache (``~/.cache/fieldwatch/jax``), so that
every measurement reads the compiled code from it as a user's second sweep does. The
machine is shared: the load average before and after each measurement is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SERIAL = """
import sys
from fieldwatch.app.sweep import execute, load_sweep
sweep = load_sweep(sys.argv[1])
bad = [r.key for r in sweep.runs if "solution" not in execute(r, sweep.method, sweep.options)]
print(len(sweep.runs), len(bad))
"""


def _timed(cmd: list[str]) -> dict:
    load0 = os.getloadavg()[0]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return {"seconds": seconds, "load_before": load0, "load_after": os.getloadavg()[0]}


def serial(sweep: Path) -> dict:
    return _timed([sys.executable, "-c", SERIAL, str(sweep)])


def workers(sweep: Path, n: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix="fieldwatch-sweep-bench-"))
    try:
        return _timed([shutil.which("fieldwatch") or "fieldwatch", "sweep", str(sweep),
                       "--out", str(out / "s"), "--workers", str(n), "--quiet"])
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", type=Path, default=ROOT / "examples" / "sweep-paper-b.toml")
    ap.add_argument("--repeats", type=int, default=1, help="measurements of each (the least kept)")
    ap.add_argument("--out", type=Path, default=HERE / "SWEEP")
    args = ap.parse_args()
    from fieldwatch.app.sweep import load_sweep

    runs = len(load_sweep(args.sweep).runs)
    print(f"warm-up (JAX compile cache): {serial(args.sweep)['seconds']:.1f} s", flush=True)
    results: dict[str, list[dict]] = {"serial": [], "workers 1": [], "workers 2": []}
    for _ in range(args.repeats):
        for name, fn in (("workers 2", lambda: workers(args.sweep, 2)),
                         ("workers 1", lambda: workers(args.sweep, 1)),
                         ("serial", lambda: serial(args.sweep))):
            r = fn()
            results[name].append(r)
            print(f"{name}: {r['seconds']:.1f} s (load {r['load_before']:.1f} -> "
                  f"{r['load_after']:.1f})", flush=True)
    best = {k: min(v, key=lambda r: r["seconds"]) for k, v in results.items()}
    doc = {
        "sweep": str(args.sweep.relative_to(ROOT) if args.sweep.is_relative_to(ROOT)
                     else args.sweep),
        "runs": runs,
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "measurements": results,
        "speedup_2_workers_vs_serial": best["serial"]["seconds"] / best["workers 2"]["seconds"],
        "speedup_2_workers_vs_1": best["workers 1"]["seconds"] / best["workers 2"]["seconds"],
    }
    args.out.with_suffix(".json").write_text(json.dumps(doc, indent=2) + "\n")
    lines = [
        "# Sweep throughput (issue 17)",
        "",
        f"`{doc['sweep']}`: {runs} runs, {doc['cpus']} cores, {doc['date']} "
        "(`benchmarks/sweep_throughput.py`; a shared machine: the load average is other "
        "processes' as much as ours).",
        "",
        "| how | wall time (s) | runs per minute | load before -> after |",
        "|---|---|---|---|",
    ]
    for name, r in best.items():
        lines.append(f"| {name} | {r['seconds']:.1f} | {60 * runs / r['seconds']:.1f} | "
                     f"{r['load_before']:.1f} -> {r['load_after']:.1f} |")
    lines += [
        "",
        f"Speed-up of 2 workers: {doc['speedup_2_workers_vs_serial']:.2f}x against one plain "
        f"process, {doc['speedup_2_workers_vs_1']:.2f}x against 1 worker.",
        "",
    ]
    args.out.with_suffix(".md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
