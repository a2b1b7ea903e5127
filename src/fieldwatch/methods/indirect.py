"""The indirect method: the necessary conditions (16) solved by ``scipy.integrate.solve_bvp``.

Paper: Lan & Schwager solve (16) with MATLAB's bvp4c/bvp5c from a hand-made
guess. Here the BVP is globalised so that a user does not have to babysit it:

1. **Candidate paths** built from the scenario (the start library's plain
   starts, :func:`~fieldwatch.methods.starts.plain_library`): stay at p0, fly
   straight to each basis centre and stay, a loop through the centres, and the
   scenario's own guess if it has one.
2. **Consistent guesses** (a forward–backward sweep): along a candidate path,
   Σ(t) is integrated forward (eq. (6)) and Λ(t), λ(t) backward from their
   final conditions, so the BVP starts from a point that satisfies every
   equation but ``u = −λ/w_u``.
3. **Continuation** when a direct attempt fails: in the horizon tf (solve a
   short horizon, hold the end, extend) and in the sensor strength (solve
   with R inflated, then deflate it).
4. **Verification and choice**: every candidate's answer is re-costed by the
   evaluator and checked (residuals, Hamiltonian drift, ``u(tf) = 0``, Σ ≻ 0);
   the lowest verified cost wins. Every candidate is in the diagnostics.

A team of ``m`` robots (``docs/model.md``, "A team of m robots") is solved the
same way, on the team's conditions (:mod:`fieldwatch.model.pmp`): its candidates
are every robot staying, and every robot flying to its own part of the domain
(the gradient method's parts, :func:`~fieldwatch.methods.starts.team_parts`);
``u_j(tf) = 0`` is checked for each robot. A minimum separation is a state
constraint, not in these conditions: a team with one (or with speed limits, or
the domain constraint) is refused, as for one robot.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial

import numpy as np
from scipy.integrate import solve_bvp, solve_ivp
from scipy.interpolate import CubicSpline

from ..budget import Budget, OutOfTimeError, check_memory, gib, memory_limit, until
from ..errors import InputError, SolverError
from ..model.judge import evaluate
from ..model.pmp import Layout, NecessaryConditions
from ..model.problem import Problem
from ..model.symmetric import pack, unpack
from ..model.trajectory import Trajectory, path_from_samples
from .contract import Status, candidate_record, passing
from .guess import Guess
from .paths import smootherstep
from .result import Solution
from .starts import as_path, flight, plain_library, spline_tour
from .verify import (
    Progress,
    Stopwatch,
    no_progress,
    verify_pmp,
)


def sweep_guess(
    problem: Problem, path: Trajectory, t: np.ndarray, deadline: float | None = None
) -> np.ndarray:
    """A BVP guess consistent with every equation of (16) but ``u = −λ/w_u``.

    Σ is integrated forward along ``path`` (eq. (6)); Λ and λ backward from
    ``Λ(tf)``, ``λ(tf) = 0`` with Σ and p held to the path.

    Parameters
    ----------
    problem : Problem
    path : Trajectory
    t : ndarray, shape (N,)
        Mesh, from t0 to tf.
    deadline : float, optional
        ``time.perf_counter()`` value past which both integrations stop
        (:class:`~fieldwatch.budget.OutOfTimeError`).

    Returns
    -------
    ndarray, shape (2k + 4m, N)
        In the layout of :class:`fieldwatch.model.pmp.Layout` (``k = n(n+1)/2``,
        ``m`` robots).
    """
    nc = NecessaryConditions(problem)
    L = nc.layout
    ev = evaluate(problem, path, t_eval=t, rtol=1e-8, deadline=deadline)
    Sigma_of_t = CubicSpline(t, pack(ev.Sigma), axis=0)

    def backward(s: float, z: np.ndarray) -> np.ndarray:
        y = np.concatenate([Sigma_of_t(s), np.ravel(path.p(s)), z]).reshape(-1, 1)
        return nc.rhs(np.array([s]), y)[L.packed + L.robots :, 0]

    zf = np.concatenate([pack(nc.Lam_final()), np.zeros(L.robots)])
    sol = solve_ivp(
        until(backward, deadline, "the backward costate sweep stopped by the time limit"),
        (t[-1], t[0]),
        zf,
        method="LSODA",
        t_eval=t[::-1],
        rtol=1e-8,
        atol=1e-10,
    )
    if sol.status != 0:
        raise RuntimeError(f"backward costate sweep failed: {sol.message}")
    z = sol.y[:, ::-1]
    return L.stack(ev.Sigma, path.p(t), unpack(z[: L.packed].T, problem.n), z[L.packed :].T)


# --------------------------------------------------------------------------- candidates

#: default number of initial mesh nodes when the scenario does not say
DEFAULT_INITIAL_NODES = 200
#: default cap on mesh nodes (solve_bvp's max_nodes)
DEFAULT_MAX_NODES = 50_000

#: polish: default cap on mesh nodes, per sample of the solution polished (paper-c's
#: 200 s direct answer has 11,077 samples; solve_bvp needs 113,138 nodes to meet
#: tol = 1e-6 on it)
POLISH_NODES_PER_SAMPLE = 15
#: solve_bvp's memory per entry of its per-node Jacobian blocks, per node (paper-c's
#: polish: about 4 GB at 113k nodes of 16 unknowns, 138 bytes)
BVP_BYTES_PER_ENTRY = 150.0


def transfer_path(problem: Problem, target: np.ndarray, duration: float) -> Trajectory:
    """Fly from p0 to ``target`` in ``duration`` (smooth start and stop), then stay.

    For a team ``target`` has shape (m, 2), one per robot: a team's path from samples
    (401 of them, with their velocities). The start library's
    :func:`~fieldwatch.methods.starts.flight` with smootherstep."""
    start = problem.P0 if problem.m > 1 else problem.p0
    motion = partial(flight, start=start, target=target, T=duration, ease=smootherstep)
    return as_path(problem, motion, knots=401)


@dataclass(frozen=True)
class Candidate:
    """A starting point: a path to sweep from, or an explicit BVP guess.

    ``mesh`` with ``y`` (shape (2m + 4, N), the layout of
    :class:`fieldwatch.model.pmp.Layout`) is a ready BVP start, e.g. another
    method's solution with its costates; it is tried once, on the full mesh
    limit, without continuation. ``mesh`` with ``path`` sweeps the path on
    that mesh instead of a uniform one.
    """

    label: str
    path: Trajectory | None = None
    guess: Guess | None = None
    mesh: np.ndarray | None = None
    y: np.ndarray | None = None


def plain_candidates(problem: Problem) -> list[Candidate]:
    """Starts built from the scenario alone: stay, straight to each centre, a loop.

    The start library's plain starts (:func:`~fieldwatch.methods.starts.plain_library`)
    with the indirect method's choices: flights by smootherstep in a third of the
    horizon, to every centre, and the loop a spline tour through the centres
    (:func:`~fieldwatch.methods.starts.spline_tour`, one lap); each is a path the
    costate guess is swept along (:func:`sweep_guess`). A team's: every robot stays,
    and every robot flies to the centroid of its own part of the domain
    (:func:`~fieldwatch.methods.starts.team_parts`, by k-means and by sectors)."""
    team = problem.m > 1

    def label(s) -> str:
        if s.name == "stay":
            return "every robot stays at its p0" if team else "stay at p0"
        if s.name == "loop":
            return "loop through the centres"
        where = np.round(s.target, 3).tolist()
        if team:
            return f"every robot to its own part ({s.name.removeprefix('parts-')}): {where}"
        return f"straight to centre {s.name.removeprefix('line-')} {tuple(where)}"

    library = plain_library(
        problem,
        lambda d: problem.duration / 3,
        ease=smootherstep,
        clip=False,
        empty=True,
        loop=partial(spline_tour, laps=1.0),
    )
    return [Candidate(label(s), path=as_path(problem, s.motion, 2001 if s.name == "loop" else 401))
            for s in library]  # fmt: skip


def guess_array(problem: Problem, guess: Guess, t: np.ndarray) -> np.ndarray:
    """A BVP guess from a scenario's :class:`~fieldwatch.methods.guess.Guess` (the paper's form)."""
    n, N = problem.n, t.size
    Sigma = problem.Sigma0 if guess.Sigma is None else guess.Sigma
    Lam = np.zeros((n, n)) if guess.Lam is None else guess.Lam
    lam = np.zeros(2) if guess.lam is None else guess.lam
    return Layout(n).stack(
        np.broadcast_to(Sigma, (N, n, n)),
        guess.position(t),
        np.broadcast_to(Lam, (N, n, n)),
        np.broadcast_to(lam, (N, 2)),
    )


# --------------------------------------------------------------------------- one BVP


@dataclass
class Attempt:
    """One call of solve_bvp, as listed in the diagnostics."""

    candidate: str
    stage: str
    converged: bool
    message: str
    nodes: int
    seconds: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def bvp_cost(nc: NecessaryConditions, sol) -> float:
    """J of a solve_bvp solution: 5-point Gauss–Legendre on each mesh interval of the
    running cost ``½ w_u ‖u‖² (+ tr(MΣ))`` along ``sol.sol``, plus ``tr(MΣ(tf))`` for (5)."""
    xg, wg = np.polynomial.legendre.leggauss(5)
    a, b = sol.x[:-1], sol.x[1:]
    half = 0.5 * (b - a)
    tq = ((0.5 * (a + b))[:, None] + half[:, None] * xg).ravel()
    integrand = nc.running_cost(sol.sol(tq)).reshape(-1, xg.size)
    J = float(np.sum(half[:, None] * wg * integrand))
    if not nc.running:
        Sigma_f = unpack(sol.y[nc.layout.Sigma, -1], nc.problem.n)
        J += float(np.sum(nc.problem.M * Sigma_f))
    return J


def bvp_memory(states: int, nodes: int) -> float:
    """Bytes solve_bvp needs for ``states`` unknowns per node on ``nodes`` mesh nodes.

    ``BVP_BYTES_PER_ENTRY`` per entry of the per-node Jacobian blocks
    (``states²``): the blocks, the sparse global Jacobian and its LU factors.
    """
    return BVP_BYTES_PER_ENTRY * states**2 * nodes


def bvp_node_cap(states: int) -> int:
    """The most mesh nodes whose :func:`bvp_memory` fits in the machine's memory."""
    return max(int(memory_limit() / (BVP_BYTES_PER_ENTRY * states**2)), 2)


def _run_bvp(problem, t, y, tol, max_nodes, label, stage, attempts, progress, deadline=None):
    """One solve_bvp call, recorded in ``attempts``; None unless it converged.

    Past ``deadline`` (a ``time.perf_counter()`` value) the right-hand side
    raises, which stops solve_bvp within one of its Newton steps."""
    nc = NecessaryConditions(problem)
    progress(f"{label}: {stage}: solve_bvp from {t.size} nodes")
    clock = Stopwatch()
    stop = "stopped by the time limit"
    try:
        sol = solve_bvp(
            until(nc.rhs, deadline, stop),
            nc.bc,
            t,
            y,
            fun_jac=until(nc.rhs_jacobian, deadline, stop),
            bc_jac=nc.bc_jacobian,
            tol=tol,
            max_nodes=max_nodes,
        )
        ok, message, nodes = sol.status == 0, sol.message, sol.x.size
        if sol.status == 1 and max_nodes < DEFAULT_MAX_NODES:
            message += f" (max_nodes = {max_nodes:,}, capped by memory)"
    except OutOfTimeError:
        sol, ok, message, nodes = None, False, stop, t.size
    except (MemoryError, np.linalg.LinAlgError, FloatingPointError) as exc:
        sol, ok, message, nodes = None, False, f"{type(exc).__name__}: {exc}", t.size
    if ok and not np.all(np.isfinite(sol.y)):
        ok, message = False, "solution holds non-finite values"
    attempts.append(Attempt(label, stage, ok, message, nodes, clock.elapsed))
    return sol if ok else None


def _samples_path(path: Trajectory, t0: float, tf: float, nodes: int) -> Trajectory:
    """``path`` restricted to [t0, tf], as samples (p and u)."""
    t = np.linspace(t0, tf, nodes)
    return path_from_samples(t, path.p(t), path.u(t))


def _extended(problem: Problem, sol, nc: NecessaryConditions, tf: float) -> Trajectory:
    """The path of a BVP solution on [t0, tf_old], held at its end until ``tf``."""
    _, p, _, lam = nc.layout.split(sol.y)
    u = nc.control(lam)
    hold = np.linspace(sol.x[-1], tf, 20)[1:]
    return path_from_samples(
        np.concatenate([sol.x, hold]),
        np.concatenate([p, np.broadcast_to(p[-1], (hold.size, *p.shape[1:]))]),
        np.concatenate([u, np.zeros((hold.size, *u.shape[1:]))]),
    )


def _out_of_time(deadline: float | None) -> bool:
    """Whether ``deadline`` (a ``time.perf_counter()`` value, or None: none) has passed."""
    return deadline is not None and time.perf_counter() > deadline


def _solve_candidate(problem, cand, nodes, tol, max_nodes, attempts, progress, deadline=None):
    """solve_bvp from one candidate: directly, else by continuation in tf, else in R.

    ``deadline`` is checked between attempts, and a running solve_bvp is
    stopped at it (see :func:`_run_bvp`)."""
    if cand.mesh is not None:
        y = cand.y if cand.y is not None else sweep_guess(problem, cand.path, cand.mesh, deadline)
        return _run_bvp(
            problem,
            cand.mesh,
            y,
            tol,
            max_nodes,
            cand.label,
            "polish",
            attempts,
            progress,
            deadline,
        )
    t = np.linspace(problem.t0, problem.tf, nodes)

    def start(pr: Problem, tt: np.ndarray) -> np.ndarray:
        if cand.guess is not None:
            return guess_array(pr, cand.guess, tt)
        path = _samples_path(cand.path, pr.t0, pr.tf, max(tt.size, 200))
        return sweep_guess(pr, path, tt, deadline)

    # a quick direct try on a capped mesh: when it fails, it fails by growing the mesh
    cap = min(max_nodes, 10 * nodes)
    sol = _run_bvp(
        problem, t, start(problem, t), tol, cap, cand.label, "direct", attempts, progress, deadline
    )
    if sol is not None:
        return sol

    if _out_of_time(deadline):
        return None
    # continuation in the horizon: solve a short one, hold its end, extend
    fractions = (0.125, 0.25, 0.5, 1.0)
    prev = None
    for frac in fractions:
        pr = problem.replace(tf=problem.t0 + frac * problem.duration)
        tt = np.linspace(pr.t0, pr.tf, max(int(nodes * frac), 50))
        if prev is None:
            y = start(pr, tt)
        else:
            y = sweep_guess(pr, _extended(pr, prev, NecessaryConditions(pr), pr.tf), tt, deadline)
        prev = _run_bvp(
            pr, tt, y, tol, max_nodes, cand.label, f"tf = {pr.tf:g}", attempts, progress, deadline
        )
        if prev is None:
            break
    if prev is not None:
        return prev

    if _out_of_time(deadline):
        return None
    # continuation in the sensor: a weak sensor (large R) first, then the real one
    prev = None
    for factor in (100.0, 10.0, 1.0):
        pr = problem.replace(R=problem.R * factor)
        if prev is None:
            tt, y = t, start(pr, t)
        else:
            tt, y = prev.x, prev.y
        prev = _run_bvp(
            pr, tt, y, tol, max_nodes, cand.label, f"R x {factor:g}", attempts, progress, deadline
        )
        if prev is None:
            break
    return prev


# --------------------------------------------------------------------------- the solver


def _verify(problem: Problem, sol, label: str, deadline: float | None = None):
    """Cost, verification figures and failures of one converged BVP solution
    (:func:`~fieldwatch.methods.verify.verify_pmp`, with the BVP's residual and mesh); the
    evaluator stops at ``deadline`` (OutOfTimeError)."""
    nc = NecessaryConditions(problem)
    ev, figures, failures, H = verify_pmp(problem, nc, sol.x, sol.y, bvp_cost(nc, sol),
                                          deadline=deadline)  # fmt: skip
    figures.update(
        {
            "bvp_max_rms_residual": float(np.max(sol.rms_residuals)),
            "bvp_nodes": int(sol.x.size),
        }
    )
    return ev, figures, failures, H


def solve_indirect(
    problem: Problem,
    *,
    guess: Guess | None = None,
    candidates: list[Candidate] | None = None,
    tol: float = 1e-6,
    initial_nodes: int | None = None,
    max_nodes: int | None = None,
    progress: Progress | None = None,
    raise_on_failure: bool = False,
    time_limit: float | Budget | None = None,
    first_verified: bool = False,
) -> Solution:
    """Solve the necessary conditions (16) from several starts; return the best verified one.

    Parameters
    ----------
    problem : Problem
        Must have no constraints (``u_max``, ``stay_in_domain``, a team's
        ``min_separation``): eq. (16) is for the unconstrained problem. A team
        (``problem.m > 1``) is solved on the team's conditions (docs/model.md).
    guess : Guess, optional
        A scenario's own guess (the paper's), tried in addition to the plain
        candidates; one robot's, so not used for a team (progress says so).
    candidates : list of Candidate, optional
        Replace the plain candidates (:func:`plain_candidates`).
    tol : float
        solve_bvp's tolerance on the relative collocation residuals.
    initial_nodes, max_nodes : int
        Initial mesh size and solve_bvp's cap on it.
    progress : callable, optional
        Receives one line per attempt.
    raise_on_failure : bool
        Raise :class:`~fieldwatch.errors.SolverError` instead of returning an
        unsuccessful Solution.
    time_limit : float or Budget, optional
        Seconds (or a :class:`~fieldwatch.budget.Budget` shared with other
        stages) after which no new attempt is started and a running
        solve_bvp, sweep or evaluator is stopped (within one evaluation of
        its right-hand side); an answer already found is verified within the
        budget's grace. The candidates not tried are listed as such; a time
        limit stop has ``status`` 3.
    first_verified : bool
        Stop at the first candidate that verifies (for :func:`polish`, whose
        candidates are two views of one answer); the rest are listed as not
        tried.

    Returns
    -------
    Solution
        ``success`` only when some candidate converged and passed
        verification; then the lowest verified cost. ``diagnostics`` lists
        every candidate and every solve_bvp attempt. A candidate that raises
        (an integration failure, the time limit) is recorded with its reason
        and the search goes on.

    Raises
    ------
    TooLargeError
        solve_bvp's first mesh would not fit in memory (:func:`bvp_memory`);
        larger meshes are capped to what fits (``max_nodes``).
    """
    if problem.has_constraints:
        if problem.m > 1:
            raise InputError(
                "the indirect method solves the unconstrained conditions (16) (for a team, "
                "docs/model.md); this team sets constraints (u_max / stay_in_domain / "
                "min_separation: a separation is a state constraint, not in them): use "
                "method='gradient', method='direct' or method='auto'",
                param="method",
            )
        raise InputError(
            "the indirect method solves the unconstrained problem (16); this scenario sets "
            "constraints (u_max / stay_in_domain): use method='gradient' or method='direct'",
            param="method",
        )
    progress = progress or no_progress
    budget = Budget.of(time_limit)
    max_nodes = max_nodes or DEFAULT_MAX_NODES
    nodes = min(initial_nodes or DEFAULT_INITIAL_NODES, max_nodes)
    clock = Stopwatch()
    states = Layout(problem.n, problem.m).size
    check_memory(  # the first mesh must fit; larger meshes are capped to what fits
        bvp_memory(states, nodes),
        f"solve_bvp on the necessary conditions (16) ({states:,} unknowns per node, "
        f"{nodes:,} nodes)",
        "use fewer basis functions",
    )
    cap = bvp_node_cap(states)
    if max_nodes > cap:
        progress(
            f"indirect: max_nodes capped from {max_nodes:,} to {cap:,}: "
            f"{gib(bvp_memory(states, max_nodes))} would not fit in memory"
        )
        max_nodes = cap
    cands = list(candidates) if candidates is not None else plain_candidates(problem)
    if guess is not None and problem.m > 1:
        progress("indirect: the scenario's [guess] is one robot's: not used for a team")
    elif guess is not None:
        cands.append(Candidate("the scenario's own guess", guess=guess))

    attempts: list[Attempt] = []
    records: list[dict] = []
    best = None
    deadline = budget.deadline

    for k, cand in enumerate(cands, start=1):
        done = first_verified and best is not None
        if done or budget.expired():
            if done:
                why = "an earlier candidate verified"
            else:
                why = f"time limit of {budget.limit:g} s reached"
            records.append(
                {
                    "candidate": cand.label,
                    "converged": False,
                    "cost": None,
                    "verified": False,
                    "seconds": 0.0,
                    "failures": [f"not tried: {why}"],
                }
            )
            continue
        progress(f"candidate {k}/{len(cands)}: {cand.label}")
        c_clock = Stopwatch()
        try:
            # overflow in a diverging attempt is caught as non-finite values, not printed
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                sol = _solve_candidate(
                    problem, cand, nodes, tol, max_nodes, attempts, progress, deadline
                )
            failed = "solve_bvp did not converge"
        except Exception as exc:  # this candidate's failure, not the search's
            sol, failed = None, _reason(exc)
            attempts.append(Attempt(cand.label, "start", False, failed, 0, c_clock.elapsed))
        record: dict = {"candidate": cand.label, "converged": sol is not None}
        if sol is not None:
            try:
                ev, figures, failures, H = _verify(problem, sol, cand.label, budget.final)
            except Exception as exc:  # the evaluator stopped or failed: not verified
                ev, failures = None, [f"converged, but not verified: {_reason(exc)}"]
            record.update(
                cost=None if ev is None else ev.cost,
                verified=not failures,
                failures=failures,
            )
            if ev is not None:
                record.update(end_position=ev.p[-1].tolist(), verification=figures)
            if not failures and (best is None or ev.cost < best[0].cost * (1 - 1e-9)):
                best = (ev, figures, sol, H, cand.label)
        else:
            record.update(cost=None, verified=False, failures=[failed])
        record["seconds"] = c_clock.elapsed
        records.append(record)
        progress(_record_line(record))

    diagnostics = {
        "candidates": [
            candidate_record(r, start_key="candidate", outcome=_outcome(r)) for r in records
        ],
        "attempts": [a.as_dict() for a in attempts],
        "tol": tol,
        "initial_nodes": nodes,
        "max_nodes": max_nodes,
    }
    timed_out = any("time limit" in r["failures"][0] for r in records if r["failures"])
    if best is None:
        tried = sum(1 for r in records if not r["failures"][0].startswith("not tried"))
        advice = (
            f"Try a larger max_nodes (now {max_nodes}) or a looser tol (now {tol:g})."
            if first_verified  # the polish of another method's answer
            else (
                f"Try a larger max_nodes (now {max_nodes}), a looser tol (now {tol:g}), "
                + (f"a longer time limit (now {budget.limit:g} s), " if budget.limit else "")
                + "a [guess] in the scenario, or method='auto' (the gradient method first, "
                + "then this method from its answer)."
            )
        )
        message = (
            (f"stopped by the time limit of {budget.limit:g} s: " if timed_out else "")
            + f"no candidate converged to a verified solution ({tried} of {len(cands)} tried: "
            + "; ".join(f"{r['candidate']}: {r['failures'][0]}" for r in records)
            + f"). {advice}"
        )
        if raise_on_failure:
            raise SolverError(message)
        status = Status.TIME_LIMIT if timed_out else Status.NOT_CONVERGED
        return Solution.nothing(
            problem, "indirect", status, message, diagnostics=diagnostics, wall_time=clock.elapsed
        )

    ev, figures, sol, H, label = best
    diagnostics["chosen"] = label
    nc = NecessaryConditions(problem)
    Sigma, p, Lam, lam = nc.layout.split(sol.y)
    better = sum(1 for r in records if r.get("verified") and r["cost"] > ev.cost * (1 + 1e-9))
    skipped = sum(
        1 for r in records if r["failures"][:1] and r["failures"][0].startswith("not tried: time")
    )
    errors = [
        f"'{r['candidate']}': {r['failures'][0]}"
        for r in records
        if r["failures"][:1] and not r["failures"][0].startswith("not tried")
    ]
    return Solution.from_evaluation(
        problem,
        "indirect",
        Status.VERIFIED,
        (
            f"verified local optimum from candidate '{label}' "
            f"(lowest of {sum(1 for r in records if r.get('verified'))} verified, "
            f"{better} worse stationary points found)"
            + (f"; {skipped} candidate(s) not tried within the time limit" if skipped else "")
            + (f"; {len(errors)} failed (first: {errors[0]})" if errors else "")
        ),
        ev,
        t=sol.x,
        p=p,
        u=nc.control(lam),
        Sigma=Sigma,
        Lam=Lam,
        lam=lam,
        H=H,
        kind="pmp",
        verification=figures,
        diagnostics=diagnostics,
        wall_time=clock.elapsed,
    )


def polish(
    problem: Problem,
    start: Solution,
    *,
    tol: float = 1e-6,
    max_nodes: int | None = None,
    time_limit: float | Budget | None = None,
    progress: Progress | None = None,
) -> Solution:
    """Polish another method's solution into a PMP-verified one.

    Two starts on the other solution's own time grid: its states with its
    costates (when it has them, e.g. from a direct solver's multipliers), and
    its path with costates swept anew (:func:`sweep_guess`); the second only
    when the first does not verify.

    Parameters
    ----------
    problem : Problem
    start : Solution
        The answer to polish (``t``, ``p``, ``u``, ``Sigma``; ``Lam`` and
        ``lam`` when it has them).
    tol : float
        solve_bvp's tolerance.
    max_nodes : int, optional
        solve_bvp's mesh cap; default ``POLISH_NODES_PER_SAMPLE`` times
        ``start``'s sample count, at least ``DEFAULT_MAX_NODES`` (a long
        horizon needs a large mesh: paper-c's took 113k nodes).
    time_limit : float or Budget, optional
        Seconds (or a shared Budget); a running solve_bvp is stopped when they are up.
    progress : callable, optional
    """
    path = path_from_samples(start.t, start.p, start.u)
    cands = []
    if start.Lam is not None and start.lam is not None:
        y = Layout(problem.n, problem.m).stack(start.Sigma, start.p, start.Lam, start.lam)
        cands.append(Candidate("its states and costates", mesh=start.t, y=y))
    cands.append(Candidate("its path, costates swept", path=path, mesh=start.t))
    return solve_indirect(
        problem,
        candidates=cands,
        tol=tol,
        max_nodes=max_nodes or max(DEFAULT_MAX_NODES, POLISH_NODES_PER_SAMPLE * start.t.size),
        time_limit=time_limit,
        progress=progress,
        first_verified=True,
    )


def _record_line(r: dict) -> str:
    if r["cost"] is None:
        return f"  {r['candidate']}: did not converge ({r['seconds']:.1f} s)"
    tag = "verified" if r["verified"] else "NOT verified: " + "; ".join(r["failures"])
    return f"  {r['candidate']}: J = {r['cost']:.6f}, {tag} ({r['seconds']:.1f} s)"


def _outcome(record: dict) -> str:
    """The contract's outcome of one candidate's record."""
    first = (record.get("failures") or [""])[0]
    if record.get("verified"):
        return "verified"
    if first.startswith("not tried"):
        return "not tried"
    if record.get("converged"):
        return "converged"
    return "not converged" if first == "solve_bvp did not converge" else "failed"


def _reason(exc: BaseException) -> str:
    """One line saying why a candidate failed: a time-limit stop as it reads, else the
    exception's type and the first line of its message."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, OutOfTimeError):
        return text or "stopped by the time limit"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


METHODS = {
    "indirect": passing(
        solve_indirect,
        name="indirect",
        kind="solver",
        summary="the necessary conditions (16) as a BVP (solve_bvp), PMP-verified; n <= 10",
        needs=("guess", "tol", "initial_nodes", "max_nodes", "time_limit", "progress"),
        defaults={"tol": 1e-6},
        teams=True,
    )
}
