"""Time of the scalable evaluator against n, beside the judge (Radau) where it can run.

Basis grids of n = 9, 25, 49, 100 Gaussians over a 50×50 domain (width = the
grid spacing, K = 1), A = −0.99 I (diagonal) or −I plus a small random coupling
(dense), Q = 5 I, R = 10, Σ0 = 3 I, tf = 20, the robot on a circular loop.

Run: ``python benchmarks/evaluator_scaling.py [--judge-max-n 25] [--rtol 1e-11]``.
Prints one line per case and the fitted growth exponent of time against n.

BLAS runs on one thread unless ``OPENBLAS_NUM_THREADS`` is set: on a shared
2-core machine OpenBLAS's threads on these small (n ≤ 100) products contend
with other processes and were measured 10× slower.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from fieldwatch.model.field import Domain, RBFBasis  # noqa: E402
from fieldwatch.model.judge import evaluate  # noqa: E402
from fieldwatch.model.problem import Problem  # noqa: E402
from fieldwatch.model.riccati_scalable import evaluate_scalable  # noqa: E402
from fieldwatch.model.trajectory import path_from_callables  # noqa: E402


def grid_problem(side: int, dense: bool, seed: int = 0) -> Problem:
    """A side×side basis grid over [0, 50]², with a diagonal or dense stable A."""
    spacing = 50.0 / side
    g = (np.arange(side) + 0.5) * spacing
    centres = np.array([(x, y) for y in g for x in g])
    n = side * side
    A = -0.99 * np.eye(n)
    if dense:
        rng = np.random.default_rng(seed)
        A = -np.eye(n) + 0.2 * rng.standard_normal((n, n)) / np.sqrt(n)
        assert np.max(np.linalg.eigvals(A).real) < 0
    return Problem(
        domain=Domain((0.0, 50.0), (0.0, 50.0)),
        basis=RBFBasis(centres=centres, sigma=spacing, K=1.0),
        A=A,
        Q=5.0,
        R=10.0,
        Sigma0=3.0,
        p0=[40.0, 25.0],
        tf=20.0,
        name=f"grid-{side}x{side}" + ("-dense" if dense else ""),
    )


def loop_path(problem: Problem):
    """The circle of radius 15 about the domain's centre, one lap in 10 s, from p0."""
    w = 2 * np.pi / 10.0

    def p(t):
        return np.stack([25 + 15 * np.cos(w * t), 25 + 15 * np.sin(w * t)], axis=-1)

    def u(t):
        return np.stack([-15 * w * np.sin(w * t), 15 * w * np.cos(w * t)], axis=-1)

    return path_from_callables(p, u, problem.t0, problem.tf, knots=201)


def timed(fn, *args, **kwargs):
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--judge-max-n", type=int, default=25)
    parser.add_argument("--rtol", type=float, default=1e-11)
    parser.add_argument("--sides", type=int, nargs="+", default=[3, 5, 7, 10])
    args = parser.parse_args()
    for dense in (False, True):
        ns, times = [], []
        for side in args.sides:
            problem = grid_problem(side, dense)
            path = loop_path(problem)
            ev, dt = timed(evaluate_scalable, problem, path, rtol=args.rtol)
            line = (
                f"{problem.name:18s} n={problem.n:4d}  scalable {dt:8.3f} s  nfev {ev.nfev:6d}  "
                f"J = {ev.cost:.12g}  min eig {ev.min_eig_Sigma:.3g}"
            )
            if problem.n <= args.judge_max_n:
                ref, dt_ref = timed(evaluate, problem, path, rtol=args.rtol)
                rel = abs(ref.cost - ev.cost) / abs(ref.cost)
                line += f"  | judge {dt_ref:8.3f} s  rel diff J {rel:.2e}"
            print(line, flush=True)
            ns.append(problem.n)
            times.append(dt)
        slope = np.polyfit(np.log(ns), np.log(times), 1)[0]
        kind = "dense A" if dense else "diagonal A"
        print(f"{kind}: time ~ n^{slope:.2f} over n = {ns}", flush=True)


if __name__ == "__main__":
    main()
