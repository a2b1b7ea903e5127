"""Draw the documentation's gallery: the paper's cases as uncertainty-map panels (Figs 2–4).

    python docs/make_gallery.py [CASE ...] [--runs DIR] [--out DIR]
                                [--solve {missing,always,never}] [--timeout S]

For each case (default ``paper-a paper-b paper-c``) the run directory
``RUNS/CASE`` (default: ``runs/`` at the top of the repository, where
``fieldwatch solve`` writes) is used when it holds a solution; otherwise (``--solve missing``,
the default) ``fieldwatch solve CASE --out RUNS/CASE`` is run in a subprocess,
stopped after ``--timeout`` seconds. The figure ``OUT/CASE.png`` shows the
uncertainty maps at the scenario's plot times (the paper's), one colour scale
for all panels.

A case without a verified solution is skipped and said so; its PNG is not
written, and an older one is left as it is. Solving all three takes a few minutes,
most of them paper-c's 200 s horizon.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from fieldwatch.app.plot import load_run, plot_uncertainty_panels  # noqa: E402
from fieldwatch.errors import InputError  # noqa: E402

HERE = Path(__file__).resolve().parent
CASES = ("paper-a", "paper-b", "paper-c")
#: gallery PNGs are committed: keep each under this many bytes
MAX_BYTES = 300_000


def solve_case(case: str, run_dir: Path, timeout: float) -> str | None:
    """Run ``fieldwatch solve`` for ``case`` into ``run_dir``; None on success, else why not."""
    cmd = [
        sys.executable,
        "-c",
        "import sys; from fieldwatch.app.cli import main; sys.exit(main())",
        "solve",
        case,
        "--out",
        str(run_dir),
        "--quiet",
    ]
    print(f"{case}: solving ({' '.join(cmd[3:])}, at most {timeout:g} s)", flush=True)
    start = time.perf_counter()
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return f"fieldwatch solve {case} did not finish within {timeout:g} s"
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no message)"])[-1]
        return f"fieldwatch solve {case} exited {done.returncode}: {last[:300]}"
    print(f"{case}: solved in {time.perf_counter() - start:.0f} s", flush=True)
    return None


def draw_case(case: str, run_dir: Path, out: Path, dpi: int = 100) -> Path:
    """The panel figure of one run, written to ``out/CASE.png``."""
    run = load_run(run_dir)
    fig = plot_uncertainty_panels(run)
    path = out / f"{case}.png"
    fig.savefig(path, dpi=dpi)
    size = path.stat().st_size
    note = "" if size <= MAX_BYTES else f"  (WARNING: over {MAX_BYTES // 1000} KB)"
    print(f"{case}: wrote {path} ({size / 1000:.0f} KB) from {run_dir}{note}", flush=True)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cases", nargs="*", default=list(CASES), metavar="CASE")
    parser.add_argument(
        "--runs", type=Path, default=HERE.parent / "runs", help="run directories (default runs/)"
    )
    parser.add_argument("--out", type=Path, default=HERE / "gallery", help="docs/gallery/")
    parser.add_argument(
        "--solve",
        choices=["missing", "always", "never"],
        default="missing",
        help="solve cases without a run directory (default), all of them, or none",
    )
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per solve (1800)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    drawn, skipped = [], []
    for case in args.cases:
        run_dir = args.runs / case
        have = (run_dir / "solution.json").is_file()
        why = None
        if args.solve == "always" or (args.solve == "missing" and not have):
            why = solve_case(case, run_dir, args.timeout)
            if why is not None and have:
                print(f"{case}: {why}; drawing the existing run instead", flush=True)
                why = None
        elif not have:
            why = f"no run directory {run_dir} (run: fieldwatch solve {case} --out {run_dir})"
        if why is None:
            try:
                drawn.append(draw_case(case, run_dir, args.out))
            except InputError as exc:
                why = str(exc)
        if why is not None:
            skipped.append(case)
            print(f"{case}: not drawn: {why}", flush=True)
    print(
        f"gallery: drew {len(drawn)} of {len(args.cases)} cases"
        + (f"; not drawn (no verified solution yet): {', '.join(skipped)}" if skipped else "")
    )
    return 0 if drawn or not args.cases else 1


if __name__ == "__main__":
    sys.exit(main())
