"""The evaluator on a long horizon: Radau against the piecewise integrator, in one process.

``fieldwatch.model.riccati.evaluate`` integrates the Riccati equation (6) along a path
either by Radau on the packed Σ (``integrator="radau"``, the judge until now) or knot
interval by knot interval through its linear Hamiltonian form
(``integrator="piecewise"``, :mod:`fieldwatch.model.riccati_piecewise`). This times both
on the same paths, in the same process, and writes ``benchmarks/EVALUATOR.md`` and
``benchmarks/EVALUATOR.json``.

Paths:

- **paper-c's loop tiled over 200 s**, sampled every 0.01 s (20,001 knots), its start
  pulled onto p0 by ``(p0 − p(0)) e^(−t)`` (positions only, as the lead's script did;
  the correction makes the first seconds rough between knots). The loop is
  :func:`fieldwatch.methods.periodic.solve_periodic`'s (radius 0.4, period 1.5: about
  20 s), or a saved one (``--loop run_dir``, a run directory or ``.npz`` with t, p, u).
- ``--answer FILE`` (repeatable): saved answers of the scenario (``.npz`` or run
  directory with t, p, u), e.g. paper-c's gradient answer.
- ``--paper-answers``: paper-a and paper-b solved by ``fieldwatch.solve`` (about 6 s each).
- ``--sizes``: the grid problems of ``benchmarks/evaluator_scaling.py`` (n = 9, 16, 25),
  on its loop (201 knots) and on a 2-knot line: where ``auto``'s choice comes from.

Tolerances: rtol 1e-9 (``VERIFY_RTOL``, what verification asks) and 1e-11 (the default).
Agreement is the relative difference of J between the two integrators at the same rtol,
and against Radau at rtol 1e-11 as the reference.

Run: ``python benchmarks/evaluator_long.py [--loop DIR] [--answer F ...] [--paper-answers]
[--sizes] [--horizon 200] [--no-write]``.

BLAS runs on one thread (as in evaluator_scaling.py) unless ``OPENBLAS_NUM_THREADS`` is
set: these are small matrices on a shared 2-core machine.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.interpolate import CubicHermiteSpline  # noqa: E402

from fieldwatch.app.scenario import load_scenario  # noqa: E402
from fieldwatch.model.judge import evaluate  # noqa: E402
from fieldwatch.model.trajectory import path_from_samples  # noqa: E402

HERE = Path(__file__).resolve().parent
RTOLS = (1e-9, 1e-11)


def _samples(source: str) -> dict[str, np.ndarray]:
    """t, p, u from an .npz file or a run directory's solution.npz."""
    f = Path(source)
    data = np.load(f / "solution.npz" if f.is_dir() else f)
    return {k: np.asarray(data[k]) for k in ("t", "p", "u")}


def paper_c_loop(source: str | None):
    """One lap of paper-c's periodic loop: t (0..T), p, u."""
    if source:
        return _samples(source)
    from fieldwatch.methods.periodic import solve_periodic

    orbit = solve_periodic(load_scenario("paper-c").problem, radii=(0.4,), periods=(1.5,))
    if not orbit.success:
        raise SystemExit(f"paper-c's loop did not converge: {orbit.message}")
    return {"t": orbit.t, "p": orbit.p, "u": orbit.u}


def tiled(problem, lap, horizon: float, dt: float = 0.01):
    """The loop repeated over [0, horizon], sampled every dt, its start pulled onto p0."""
    T = float(lap["t"][-1])
    curve = CubicHermiteSpline(lap["t"], lap["p"], lap["u"], axis=0)
    k = int(np.argmin(np.linalg.norm(lap["p"] - problem.p0, axis=1)))
    t = np.arange(0.0, horizon + dt / 2, dt)
    s = (t + lap["t"][k]) % T
    p = curve(s) - (curve(s[0]) - problem.p0) * np.exp(-t)[:, None]
    return path_from_samples(t, p, curve(s, 1))


def timed(problem, path, integrator, rtol):
    start = time.perf_counter()
    ev = evaluate(problem, path, integrator=integrator, rtol=rtol)
    return ev, time.perf_counter() - start


def compare(label: str, problem, path, rtols=RTOLS) -> dict:
    """Both integrators at each rtol; printed as it goes."""
    row: dict = {"path": label, "knots": int(path.knots.size), "n": problem.n, "runs": {}}
    for rtol in rtols:
        for integrator in ("radau", "piecewise"):
            ev, dt = timed(problem, path, integrator, rtol)
            row["runs"][f"{integrator} {rtol:g}"] = {
                "seconds": dt,
                "J": ev.cost,
                "nfev": ev.nfev,
                "error_estimate": None if np.isnan(ev.error_estimate) else ev.error_estimate,
                "min_eig_Sigma": ev.min_eig_Sigma,
            }
            print(
                f"{label:34s} {integrator:9s} rtol {rtol:g}: {dt:8.3f} s  J = {ev.cost:.13g}  "
                f"nfev {ev.nfev:8d}  est {ev.error_estimate:.1e}",
                flush=True,
            )
    runs = row["runs"]
    ref = runs[f"radau {RTOLS[-1]:g}"]["J"] if f"radau {RTOLS[-1]:g}" in runs else None
    for rtol in rtols:
        r, q = runs[f"radau {rtol:g}"], runs[f"piecewise {rtol:g}"]
        q["speedup"] = r["seconds"] / q["seconds"]
        q["rel_diff_J_same_rtol"] = abs(q["J"] - r["J"]) / abs(r["J"])
        if ref is not None:
            q["rel_diff_J_vs_radau_1e-11"] = abs(q["J"] - ref) / abs(ref)
        print(
            f"{label:34s} rtol {rtol:g}: piecewise {q['speedup']:.1f}x faster, "
            f"|ΔJ|/J = {q['rel_diff_J_same_rtol']:.1e}",
            flush=True,
        )
    return row


def sizes() -> list[dict]:
    """Where auto's choice comes from: the grids of evaluator_scaling.py, rtol 1e-9."""
    import sys

    sys.path.insert(0, str(HERE))
    from evaluator_scaling import grid_problem, loop_path

    rows = []
    for side in (3, 4, 5):
        problem = grid_problem(side, dense=False)
        line = path_from_samples([problem.t0, problem.tf], [problem.p0, problem.p0 - 20.0])
        for label, path in (("loop, 201 knots", loop_path(problem)), ("line, 2 knots", line)):
            rows.append(compare(f"{problem.name} {label}", problem, path, rtols=(1e-9,)))
    return rows


BEGIN, END = "<!-- table: benchmarks/evaluator_long.py -->", "<!-- /table -->"


def table(results: dict) -> str:
    lines = [
        BEGIN,
        "Written by `benchmarks/evaluator_long.py` "
        f"({results['date']}, {results['machine']}, BLAS threads "
        f"{results['blas_threads']}, load average {results['load']}). Both integrators run "
        "in the same process, one after the other; `speedup` is Radau's time over the "
        "piecewise one's at the same rtol, `ΔJ/J` the relative difference of their costs "
        "and `vs Radau 1e-11` the piecewise J against Radau's at rtol 1e-11. `est` is the "
        "piecewise integrator's own (upper) error estimate.",
        "",
        "| path | n | knots | rtol | Radau s | piecewise s | speedup | ΔJ/J same rtol | "
        "vs Radau 1e-11 | est | J (piecewise) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in results["rows"]:
        for key, q in row["runs"].items():
            if not key.startswith("piecewise"):
                continue
            rtol = key.split()[1]
            r = row["runs"][f"radau {rtol}"]
            vs = q.get("rel_diff_J_vs_radau_1e-11")
            lines.append(
                f"| {row['path']} | {row['n']} | {row['knots']:,} | {rtol} | "
                f"{r['seconds']:.2f} | {q['seconds']:.3f} | {q['speedup']:.0f}× | "
                f"{q['rel_diff_J_same_rtol']:.1e} | "
                f"{'' if vs is None else f'{vs:.1e}'} | {q['error_estimate']:.1e} | "
                f"{q['J']:.10g} |"
            )
    return "\n".join(lines + [END])


def write_markdown(results: dict, target: Path) -> None:
    """The table between its markers in ``target``; the text around it is kept."""
    text = target.read_text() if target.exists() else ""
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
    else:
        head = "# The evaluator on long horizons: Radau against the piecewise integrator\n\n"
        tail = "\n"
    target.write_text(head + table(results) + tail)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loop", help="run directory or .npz of paper-c's loop (one lap)")
    parser.add_argument("--answer", action="append", default=[], help="saved paper-c answer")
    parser.add_argument("--paper-answers", action="store_true")
    parser.add_argument("--sizes", action="store_true")
    parser.add_argument("--horizon", type=float, default=200.0)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()

    paper_c = load_scenario("paper-c").problem
    rows = []
    problem = paper_c if args.horizon == paper_c.tf else paper_c.replace(tf=args.horizon)
    path = tiled(problem, paper_c_loop(args.loop), args.horizon)
    rows.append(compare(f"paper-c loop tiled, {args.horizon:g} s", problem, path))
    for source in args.answer:
        s = _samples(source)
        rows.append(compare(f"paper-c answer {Path(source).stem}", paper_c, path_from_samples(**s)))
    if args.paper_answers:
        import fieldwatch

        for name in ("paper-a", "paper-b"):
            sol = fieldwatch.solve(name)
            pr = load_scenario(name).problem
            rows.append(compare(f"{name} answer", pr, path_from_samples(sol.t, sol.p, sol.u)))
    if args.sizes:
        rows += sizes()
    results = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "load": " ".join(f"{x:.1f}" for x in os.getloadavg()),
        "rows": rows,
    }
    if not args.no_write:
        (HERE / "EVALUATOR.json").write_text(json.dumps(results, indent=1) + "\n")
        write_markdown(results, HERE / "EVALUATOR.md")
        print(f"wrote {HERE / 'EVALUATOR.md'}")


if __name__ == "__main__":
    main()
