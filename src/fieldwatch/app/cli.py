"""The ``fieldwatch`` command line.

Exit status: 0 on success, 1 when a solver found no verified solution (``solve``
still writes its best-found trajectory when the evaluator re-costed one), 2 on
bad input (with a one-line message on stderr, never a traceback).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import shutil
import signal
import sys
import time
from collections.abc import Sequence

import numpy as np

from .. import __version__, interrupts
from ..errors import InputError, NonFiniteError
from ..methods import REGISTRY
from ..model.riccati import evaluate
from ..model.trajectory import path_from_samples
from ..rundir import check_output, remove_temporaries
from .csv_io import read_trajectory_csv
from .scenario import builtin_names, load_scenario, scenario_to_toml

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2

#: the library's parameter names as this command line spells them
FLAGS = {
    "time_limit": "--time-limit",
    "max_nodes": "--max-nodes",
    "tol": "--tol",
    "out": "--out",
    "times": "--times",
    "what": "--what",
    "animate": "--animate",
}
#: names that are not English words, so safe to re-word anywhere in a message
_CODE_NAMES = ("time_limit", "max_nodes", "tol")


def cli_words(text: str) -> str:
    """A library message in the command line's words: ``time_limit`` -> ``--time-limit``,
    ``method='direct'`` -> ``--method direct``."""
    text = re.sub(r"\bmethod='([\w-]+)'", r"--method \1", text)
    names = "|".join(_CODE_NAMES)
    return re.sub(rf"(?<![\w.-])({names})\b(?![.\w])", lambda m: FLAGS[m[1]], text)


def error_words(exc: InputError) -> str:
    """An input error's message with its parameter named as the flag that sets it."""
    text = str(exc)
    if exc.param in FLAGS and text.startswith(exc.param):
        text = FLAGS[exc.param] + text[len(exc.param) :]
    return cli_words(text)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _json(doc) -> str:
    """``json.dumps`` of finite numbers only (``Infinity`` and ``NaN`` are not JSON)."""
    try:
        return json.dumps(doc, allow_nan=False)
    except ValueError as exc:
        raise NonFiniteError(f"a result is not finite, so not written as JSON: {exc}") from None


def _cmd_scenarios(args: argparse.Namespace) -> int:
    for name in builtin_names():
        sc = load_scenario(name)
        print(f"{name:10s} {sc.description}")
    return EXIT_OK


def _cmd_show(args: argparse.Namespace) -> int:
    sys.stdout.write(scenario_to_toml(load_scenario(args.scenario)))
    return EXIT_OK


def _cmd_evaluate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    t, p, u = read_trajectory_csv(args.trajectory)
    ev = evaluate(scenario.problem, path_from_samples(t, p, u))
    if args.json:
        out = {"scenario": scenario.name, "trajectory": str(args.trajectory), "samples": len(t)}
        out.update(ev.parts())
        out["min_eig_Sigma"] = ev.min_eig_Sigma
        print(_json(out))
    else:
        print(f"scenario {scenario.name}, trajectory {args.trajectory} ({len(t)} samples)")
        print(f"  J            = {ev.cost:.10g}")
        print(f"  control      = {ev.control_cost:.10g}")
        print(f"  estimation   = {ev.estimation_cost:.10g}")
        print(f"  terminal     = {ev.terminal_cost:.10g}")
    return EXIT_OK


def _cmd_simulate(args: argparse.Namespace) -> int:
    from ..model.simulation import format_summary, simulate, summary
    from .simulate import plot_times, resolve_target, write_outputs

    if args.runs < 2:
        raise InputError(f"--runs must be >= 2 (for the band's standard error); got {args.runs}")
    scenario, path, label = resolve_target(args.target, args.trajectory)
    times = plot_times(scenario, args.times)
    pr = scenario.problem
    sim = simulate(pr, path, runs=args.runs, seed=args.seed, dt=args.dt, progress=True)
    report = summary(sim)
    print("\n".join(format_summary(report, label)))
    out = args.out if args.out is not None else f"simulation-{scenario.name}"
    files = write_outputs(out, scenario, sim, times, report)
    print(f"wrote {', '.join(str(f) for f in files)}")
    return EXIT_OK


def _cmd_estimate(args: argparse.Namespace) -> int:
    import numpy as np

    from ..model.kalman import estimate
    from .csv_io import read_readings_csv
    from .simulate import plot_times, write_estimate_outputs

    scenario = load_scenario(args.scenario)
    pr = scenario.problem
    readings = read_readings_csv(args.readings)
    est = estimate(pr, readings)
    times = plot_times(scenario, args.times, end=float(est.t[-1]))
    print(
        f"scenario {scenario.name}, {len(readings)} readings from {args.readings}, "
        f"t in [{est.t[0]:g}, {est.t[-1]:g}]"
    )
    sd = np.sqrt(np.diag(est.P[-1]))
    print(f"  x̂(t = {est.t[-1]:g}) = {np.array2string(est.xhat[-1], precision=5)}")
    print(f"  standard deviations  {np.array2string(sd, precision=5)}")
    print(f"  expected field error tr(MP) = {np.einsum('ij,ji->', pr.gram, est.P[-1]):.6g}")
    out = args.out if args.out is not None else f"estimate-{scenario.name}"
    files = write_estimate_outputs(out, scenario, est, times)
    print(f"wrote {', '.join(str(f) for f in files)}")
    return EXIT_OK


def _cmd_plot(args: argparse.Namespace) -> int:
    from .plot import animate, load_run, write_figures

    run = load_run(args.run_dir)
    what = args.what or (None if args.animate else "all")
    out = args.out if args.out is not None else args.run_dir
    files = [] if what is None else write_figures(run, out, what, times=args.times, seed=args.seed)
    if args.animate:
        opts = dict(frames=args.frames, duration=args.duration, span=args.span, trail=args.trail)
        files.append(animate(run, args.animate, **opts))
    print(f"{run.label}: wrote {', '.join(str(f) for f in files)}")
    return EXIT_OK


#: IPOPT's per-iteration progress messages (from the direct solver)
_ITERATION = re.compile(r"\biter\s+\d+\b")

#: away from a terminal, at most one iteration line per this many seconds
ITERATION_LINE_EVERY = 5.0


class _ProgressPrinter:
    """Progress on stderr, stamped with the elapsed time.

    IPOPT's iteration messages share one updating line on a terminal (each
    overwrites the last, cut to the terminal's width so that it never wraps;
    the next other message starts a new line). Away from a terminal (a log
    file), or with ``updating=False`` (when IPOPT's own log is printed too),
    they are thinned to one every ``ITERATION_LINE_EVERY`` seconds of each
    stage (the first of a stage always shows), so that a long solve's log
    stays short.
    """

    def __init__(self, quiet: bool, stream=None, updating: bool = True):
        self._clock = time.perf_counter
        self.start = self._clock()
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.updating = updating and bool(getattr(self.stream, "isatty", lambda: False)())
        self._open_line = False  # an iteration line is showing, without its newline
        self._last_iteration_line = -math.inf

    def __call__(self, message: str) -> None:
        if self.quiet:
            return
        now = self._clock() - self.start
        line = f"[{now:7.1f} s] {message}"
        if _ITERATION.search(message):
            if self.updating:
                width = shutil.get_terminal_size().columns - 1
                self.stream.write("\r" + line[:width] + "\x1b[K")
                self._open_line = True
            elif now - self._last_iteration_line >= ITERATION_LINE_EVERY:
                self.stream.write(line + "\n")
                self._last_iteration_line = now
        else:
            self.stream.write(("\n" if self._open_line else "") + line + "\n")
            self._open_line = False
            self._last_iteration_line = -math.inf  # a new stage: show its first iteration
        self.stream.flush()

    def close(self) -> None:
        """End an open iteration line (before printing a summary)."""
        if self._open_line and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()
        self._open_line = False


def _cmd_solve(args: argparse.Namespace) -> int:
    from .solve import solve_scenario as solve

    scenario = load_scenario(args.scenario)
    # the output is checked before any work: only a run directory is ever replaced
    out = args.out if args.out is not None else os.path.join("runs", scenario.name)
    from_file = args.scenario not in builtin_names()
    target = check_output(out, protect=[args.scenario] if from_file else [])
    progress = _ProgressPrinter(args.quiet, updating=not args.verbose)
    # IPOPT's own log (--verbose) goes with the progress, to stderr: stdout is the summary
    log_to_stderr = contextlib.redirect_stdout(sys.stderr) if args.verbose else None
    try:
        with log_to_stderr or contextlib.nullcontext():
            solution = solve(
                scenario,
                method=args.method,
                tol=args.tol,
                max_nodes=args.max_nodes,
                time_limit=args.time_limit,
                verbose=args.verbose,
                progress=progress,
            )
    finally:
        progress.close()
    if not _has_trajectory(solution):
        print(f"fieldwatch: no verified solution: {_nothing_written(solution)}", file=sys.stderr)
        return EXIT_FAILED
    run_dir = solution.save(target, scenario_to_toml(scenario))
    print("\n".join(solve_summary(scenario.name, solution, run_dir)))
    for line in optima_lines(solution.diagnostics):
        print(line)
    if args.plot:
        from .plot import Run, write_figures

        files = write_figures(Run(scenario, solution, str(run_dir)), run_dir)
        print(f"  figures: {', '.join(f.name for f in files)}")
    if solution.success:
        return EXIT_OK
    print(f"fieldwatch: best found, optimality not verified; written to {run_dir}", file=sys.stderr)
    return EXIT_FAILED


# --------------------------------------------------------------------------- solve's report


def _has_trajectory(solution) -> bool:
    """A trajectory worth writing: two samples or more, re-costed by the evaluator (finite J)."""
    t = solution.t
    return t is not None and t.size > 1 and math.isfinite(solution.cost)


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _nothing_written(solution) -> str:
    """Why no run directory is written, with the solver's own cost when there is a path."""
    text = f"{cli_words(solution.message)}; nothing written"
    own = solution.verification.get("cost_solver")
    has_path = solution.t is not None and solution.t.size > 1
    if has_path and _number(own) and math.isfinite(own) and f"{own:.10g}" not in text:
        what = "J_Δ" if "kind" in solution.verification else "the solver's own J"  # gradient
        text += f" ({what} = {own:.10g}, not re-costed by the evaluator)"
    return text


def verification_kind(solution) -> str:
    """Which check the answer's figures come from: ``"pmp"``, ``"first-order"``, ``"ipopt"``...

    ``"pmp"``: the necessary conditions (16) solved by solve_bvp (the indirect
    method, auto's polish); ``"first-order"``: the gradient method's vanishing
    projected gradient of ``J_Δ`` with Δt refined; ``"ipopt"``: the direct
    method's IPOPT convergence; ``"other"``: anything else.
    """
    v = solution.verification or {}
    if v.get("kind") == "first-order":
        return "first-order"
    if "hamiltonian_relative_drift" in v and "bvp_max_rms_residual" in v:
        return "pmp"
    if "ipopt_status" in v or "ipopt_iterations" in v:
        return "ipopt"
    return "other"


#: the figures printed for each kind of verification: (key, label, format); absent keys skipped
_FIGURES = {
    "pmp": [
        ("cost_relative_error", "solver vs evaluator cost", "{:.2e} relative"),
        ("bvp_max_rms_residual", "BVP max rms residual", "{:.2e}"),
        ("hamiltonian_relative_drift", "Hamiltonian drift", "{:.2e} relative"),
        ("u_tf_norm", "|u(tf)|", "{:.2e}"),
    ],
    "first-order": [
        ("gradient_relative", "projected |grad J_Δ| / |J|", "{:.2e}"),
        ("discretisation_error", "J_Δ vs evaluator J", "{:.2e} relative (discretisation)"),
        ("refinement_change", "J moved on last Δt halving", "{:.2e} relative"),
        ("steps", "time steps", "{:d}"),
        ("u_tf_norm", "|u(tf)|", "{:.2e}"),
        ("speed_limit_excess", "speed over u_max", "{:.2e} relative"),
        ("hull_outside_domain", "path outside the domain", "{:.2e}"),
    ],
    "ipopt": [
        ("cost_relative_error", "solver vs evaluator cost", "{:.2e} relative"),
        ("ipopt_iterations", "IPOPT iterations", "{:d}"),
        ("hamiltonian_drift", "Hamiltonian drift", "{:.2e} relative (multipliers)"),
        ("u_tf_norm", "|u(tf)|", "{:.2e}"),
        ("speed_limit_excess", "speed over u_max", "{:.2e} relative"),
    ],
    "other": [
        ("cost_relative_error", "solver vs evaluator cost", "{:.2e} relative"),
        ("u_tf_norm", "|u(tf)|", "{:.2e}"),
    ],
}

#: printed whatever the kind
_EVERY_KIND = [("min_eig_Sigma", "min eigenvalue of Sigma", "{:.4g}")]

_VERIFIED_AS = {
    "pmp": "PMP-verified (the necessary conditions (16) solved by solve_bvp)",
    "first-order": "first-order (projected gradient of J_Δ ~ 0, Δt refined until J settles)",
    "ipopt": "verified (IPOPT converged; cost re-checked by the evaluator)",
    "other": "verified (the method's own checks; cost re-checked by the evaluator)",
}


def _figure(value, fmt: str) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "not measured (one grid only)" if math.isinf(value) else "not measured"
    return fmt.format(int(value) if fmt == "{:d}" else value)


def _point(xy) -> str:
    """``(x, y)`` to 4 digits, round-off about 0 shown as 0."""
    scale = max(abs(float(xy[0])), abs(float(xy[1])), 1.0)
    x, y = (float(c) if abs(c) > 1e-9 * scale else 0.0 for c in xy)
    return f"({x:.4g}, {y:.4g})"


def solve_summary(name: str, solution, run_dir) -> list[str]:
    """The lines ``fieldwatch solve`` prints about a written run.

    The first says what the answer is (a best-found, unverified one says so);
    the verification block says which kind of check it passed (or was put to)
    and prints the figures that kind has.
    """
    v = solution.verification or {}
    kind = verification_kind(solution)
    head = cli_words(solution.message)
    if solution.success:
        verified = _VERIFIED_AS[kind]
    else:
        if "not verified" not in head:
            head = f"best found, optimality not verified: {head}"
        check = {"pmp": "PMP", "first-order": "first-order", "ipopt": "IPOPT"}.get(kind, "solver's")
        verified = f"NOT verified (status {solution.status}; figures of the {check} check)"
    lines = [f"{name}: {head}"]
    for key, label in (
        ("cost", "J"),
        ("control_cost", "control"),
        ("estimation_cost", "estimation"),
        ("terminal_cost", "terminal"),
    ):
        lines.append(f"  {label:12s} = {getattr(solution, key):.10g}")
    lines.append(f"  verification: {verified}")
    for key, label, fmt in _FIGURES[kind] + _EVERY_KIND:
        if _number(v.get(key)):
            lines.append(f"    {label:28s} {_figure(v[key], fmt)}")
    lines.extend(periodic_lines(solution.diagnostics))
    speed = float(np.max(np.linalg.norm(solution.u, axis=-1)))
    if solution.p.ndim == 3:  # a team: where each robot ends
        ends = ", ".join(_point(q) for q in solution.p[-1])
        lines.append(f"  {solution.p.shape[1]} robots end at {ends}; fastest speed {speed:.4g}")
        if _number(v.get("least_separation")):
            lines.append(
                f"  robots at least {v['least_separation']:.6g} apart "
                f"(min_separation {v['min_separation']:g})"
            )
    else:
        lines.append(f"  ends at {_point(solution.p[-1])}; fastest speed {speed:.4g}")
    lines.append(f"  wall time {solution.wall_time:.1f} s; files in {run_dir}")
    return lines


def _multiplier(z) -> str:
    re_, im = (float(v) for v in z)
    return f"{re_:.3g}" if abs(im) <= 1e-12 * max(abs(re_), 1e-300) else f"{re_:.3g}{im:+.3g}i"


def periodic_lines(diagnostics) -> list[str]:
    """A periodic loop's figures (``diagnostics["periodic"]``): T, ρ, Floquet, contraction."""
    per = (diagnostics or {}).get("periodic")
    if not isinstance(per, dict) or not _number(per.get("period")):
        return []
    lines = [
        f"  periodic loop: period T = {per['period']:.7g} s, average cost rho = "
        f"{per['average_cost']:.10g} (J above: one lap, rho T)"
    ]
    mu = per.get("floquet_multipliers") or []
    radius = per.get("floquet_spectral_radius")
    if mu and _number(radius):
        inside = "all inside the unit circle" if radius < 1 else "NOT all inside the unit circle"
        lines.append(
            f"    Floquet multipliers (Sigma-map over a lap): {', '.join(map(_multiplier, mu))}"
        )
        lines.append(f"      {inside} (largest |mu| = {radius:.3g}): the stabilising Sigma")
    contraction = per.get("contraction_per_lap")
    if _number(contraction):
        starts = per.get("contraction") or {}
        laps = [v.get("laps_to_1e-9") for v in starts.values() if isinstance(v, dict)]
        settled = f", settled to 1e-9 within {max(laps)} laps" if laps and None not in laps else ""
        lines.append(
            f"    Sigma contracts per lap from any Sigma0: at most {contraction:.3g} "
            f"({len(starts)} starts{settled})"
        )
    return lines


#: at most this many local optima are listed on the terminal (all are in solution.json)
OPTIMA_SHOWN = 4
#: at most this many start names per optimum
STARTS_SHOWN = 4


def optima_lines(diagnostics) -> list[str]:
    """The distinct local optima the solver met (``diagnostics["optima"]``), a few lines.

    Each entry is ``{"cost", "count", "starts", "end_position"}`` (and
    ``"measure"``, what the cost is), sorted by cost; nothing is derived when
    the solver gave none (an empty list).
    """
    optima = (diagnostics or {}).get("optima")
    if not isinstance(optima, list) or not optima:
        return []
    shown = []
    for opt in optima:
        if not isinstance(opt, dict) or not _number(opt.get("cost")):
            continue
        starts = [str(s) for s in opt.get("starts") or []]
        count = opt.get("count", len(starts))
        names = ", ".join(starts[:STARTS_SHOWN]) + (", ..." if len(starts) > STARTS_SHOWN else "")
        text = f"J = {opt['cost']:.10g} ({count} start{'' if count == 1 else 's'}"
        text += f": {names})" if names else ")"
        end = opt.get("end_position")
        if isinstance(end, (list, tuple)) and len(end) == 2 and all(map(_number, end)):
            text += f", ends at {_point(end)}"
        shown.append(text)
    if not shown:
        return []
    label = optima[0].get("measure") if isinstance(optima[0], dict) else None
    lines = [f"  local optima met: {len(shown)}" + (f" ({label})" if label else "")]
    lines += [f"    {text}" for text in shown[:OPTIMA_SHOWN]]
    if len(shown) > OPTIMA_SHOWN:
        lines.append(f"    ... and {len(shown) - OPTIMA_SHOWN} more (solution.json)")
    return lines


def _cmd_compare(args: argparse.Namespace) -> int:
    from pathlib import Path as FilePath

    from .compare import as_json, check_methods, compare, format_table, plot

    scenario = load_scenario(args.scenario)
    # a periodic scenario compares loops (compare_loops checks its own methods)
    methods = args.methods if scenario.periodic is not None else check_methods(args.methods)
    if args.plot is not None and not FilePath(args.plot).resolve().parent.is_dir():
        raise InputError(f"--plot {args.plot!r}: no such directory", param="plot")
    progress = _ProgressPrinter(args.quiet)
    try:
        rows = compare(scenario, methods, time_limit=args.time_limit, progress=progress)
    finally:
        progress.close()
    if args.json:
        print(_json(as_json(scenario.name, rows)))
    else:
        quantity = "ρ (per s)" if scenario.periodic is not None else "J"
        print(format_table(scenario.name, rows, quantity))
    if args.plot is not None:
        plot(scenario.name, rows, args.plot)
        if not args.json:
            print(f"wrote {args.plot}")
    return EXIT_OK


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import sweep_command

    result = sweep_command(
        args.file,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        retry_failed=args.retry_failed,
        quiet=args.quiet,
    )
    return EXIT_OK if result.complete else EXIT_FAILED


def _cmd_team_size(args: argparse.Namespace) -> int:
    from .team_size import table_lines, team_size, write_team_size

    scenario = load_scenario(args.scenario)
    out = args.out if args.out is not None else os.path.join("runs", f"{scenario.name}-team-size")
    progress = _ProgressPrinter(args.quiet, updating=True)
    try:
        rows = team_size(scenario, args.max_robots, starts=args.starts, method=args.method,
                         time_limit=args.time_limit, progress=progress)
    finally:
        progress.close()
    print("\n".join(table_lines(scenario.name, rows)))
    files = write_team_size(out, scenario.name, rows)
    print(f"  wrote {', '.join(str(f) for f in files)}")
    if all(r.verified for r in rows):
        return EXIT_OK
    print("fieldwatch: some team sizes are not verified (see the table)", file=sys.stderr)
    return EXIT_FAILED


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fieldwatch",
        description="Plan and check trajectories of a sensing robot that monitors a "
        "time-changing field (Lan & Schwager, ACC 2014).",
    )
    parser.add_argument("--version", action="version", version=f"fieldwatch {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("scenarios", help="list the built-in scenarios")
    p.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("show", help="print a scenario as TOML (copy it to edit)")
    p.add_argument("scenario", metavar="NAME|FILE", help="built-in name or scenario file")
    p.set_defaults(func=_cmd_show)

    p = sub.add_parser("evaluate", help="cost of a given trajectory (CSV t,x,y)")
    p.add_argument("scenario", metavar="NAME|FILE", help="built-in name or scenario file")
    p.add_argument("--trajectory", required=True, metavar="PATH", help="CSV with header t,x,y")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("solve", help="find a verified, locally optimal trajectory")
    p.add_argument("scenario", metavar="NAME|FILE", help="built-in name or scenario file")
    p.add_argument("--out", metavar="DIR", help="run directory (default runs/NAME)")
    p.add_argument(
        "--method",
        choices=[name for name in REGISTRY if REGISTRY.kind(name) != "baseline"],
        default="auto",
        help="auto (default): the gradient method for the basin, then (n <= 10, no "
        "constraints) the indirect method to polish it; gradient: L-BFGS with the adjoint "
        "gradient only (any n); direct: CasADi + IPOPT only; indirect: solve_bvp only; "
        "periodic: the loop of least average cost (what auto picks for a periodic scenario)",
    )
    p.add_argument(
        "--tol",
        type=float,
        default=None,
        metavar="T",
        help="solve_bvp's tolerance (indirect method, auto's polish; default 1e-6)",
    )
    p.add_argument(
        "--max-nodes",
        type=int,
        default=None,
        metavar="N",
        help="cap on solve_bvp's mesh (indirect method, auto's polish)",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=900.0,
        metavar="S",
        help="stop after S seconds (default 900): no new attempt starts and a running "
        "IPOPT or solve_bvp is stopped; an answer found by then is still verified, and if "
        "it does not verify the best found is written (exit 1)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument(
        "--verbose",
        action="store_true",
        help="also print IPOPT's own log (direct and auto methods)",
    )
    p.add_argument(
        "--plot", action="store_true", help="also write maps.png, field.png, diagnostics.png"
    )
    p.set_defaults(func=_cmd_solve)

    p = sub.add_parser(
        "simulate",
        help="Monte Carlo of field, sensor and filter: Theorem 1's predicted vs measured error",
    )
    p.add_argument(
        "target",
        metavar="NAME|FILE|RUN_DIR",
        help="built-in name or scenario file (robot held at p0, or --trajectory), "
        "or a run directory from a solve",
    )
    p.add_argument("--runs", type=int, default=1000, metavar="N", help="runs (default 1000)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--dt", type=float, default=None, metavar="D", help="largest time step")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory")
    p.add_argument("--trajectory", default=None, metavar="CSV", help="CSV with header t,x,y")
    p.add_argument(
        "--times", type=float, nargs="+", default=None, metavar="T", help="times of the field plot"
    )
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser(
        "estimate", help="run the filter on sensor readings (CSV t,x,y,reading; teams: t,robot,…)"
    )
    p.add_argument("scenario", metavar="NAME|FILE", help="built-in name or scenario file")
    p.add_argument(
        "--readings",
        required=True,
        metavar="CSV",
        help="CSV with header t,x,y,reading, or t,robot,x,y,reading for a team (robots 1..m)",
    )
    p.add_argument("--out", default=None, metavar="DIR", help="output directory")
    p.add_argument(
        "--times", type=float, nargs="+", default=None, metavar="T", help="times of the field plot"
    )
    p.set_defaults(func=_cmd_estimate)

    p = sub.add_parser(
        "plot", help="figures of a run directory: uncertainty maps, field, diagnostics, animation"
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="run directory written by fieldwatch solve")
    p.add_argument(
        "--times", type=float, nargs="+", metavar="T", help="panel times (default the scenario's)"
    )
    p.add_argument(
        "--what",
        choices=["maps", "field", "diagnostics", "all"],
        help="figures to write (default all; none when only --animate is given)",
    )
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default RUN_DIR)")
    p.add_argument("--animate", default=None, metavar="FILE", help="write a .gif (or .mp4: ffmpeg)")
    p.add_argument("--frames", type=int, default=100, metavar="N", help="animation frames (100)")
    p.add_argument("--duration", type=float, default=10.0, metavar="S", help="playing time (10 s)")
    p.add_argument(
        "--span", type=float, nargs=2, metavar=("T0", "T1"), help="animate only [T0, T1]"
    )
    p.add_argument(
        "--trail", type=float, metavar="S", help="seconds of path behind the animated robot (all)"
    )
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the field sample (0)")
    p.set_defaults(func=_cmd_plot)

    p = sub.add_parser("compare", help="baselines and solvers side by side: J, parts, wall time")
    p.add_argument("scenario", metavar="NAME|FILE", help="built-in name or scenario file")
    p.add_argument(
        "--methods",
        nargs="+",
        metavar="M",
        help="baselines (stay best-spot loop lawnmower greedy random-loops) and solver "
        "methods to run (default all)",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=900.0,
        metavar="S",
        help="seconds for each solver method: it starts no new attempt after S (default 900)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE", help="write a bar chart (PNG)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser(
        "sweep", help="many solves on Dask: axes over scenario keys x seeded starts (a TOML file)"
    )
    p.add_argument("file", metavar="FILE", help="sweep file (see examples/sweep-paper-b.toml)")
    p.add_argument("--out", metavar="DIR", help="sweep directory (default sweeps/NAME)")
    p.add_argument(
        "--workers", type=int, default=None, metavar="N",
        help="process workers of the local Dask cluster (default: the machine's cores)",
    )
    p.add_argument(
        "--scheduler", default=None, metavar="ADDRESS",
        help="a running Dask cluster's scheduler (tcp://host:8786) instead of a local one",
    )
    p.add_argument(
        "--retry-failed", action="store_true", help="run failed runs again (default: kept)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser(
        "team-size", help="how many robots? J against m = 1..M, its parts, each robot's benefit"
    )
    p.add_argument("scenario", metavar="NAME|FILE", help="built-in name or scenario file")
    p.add_argument("--max-robots", type=int, default=6, metavar="M", help="up to M robots (6)")
    p.add_argument(
        "--starts", choices=("spread", "depot"), default="spread",
        help="robots start spread over the site (default) or abreast at the scenario's p0",
    )
    p.add_argument("--method", choices=("gradient", "auto"), default="gradient")
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="seconds for each team size")
    p.add_argument("--out", metavar="DIR", help="where team_size.csv and .png go "
                   "(default runs/NAME-team-size)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_team_size)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    SIGINT and SIGTERM end any command with 130 and 143 (``128 + signum``) and
    one line, also from inside IPOPT (:mod:`fieldwatch.interrupts`); what an
    interrupted save had written is removed.
    """
    with interrupts.handling():
        try:
            parser = build_parser()
            args = parser.parse_args(argv)
            return args.func(args)
        except BaseException as exc:
            signum = interrupts.received()
            if signum is None and not isinstance(exc, KeyboardInterrupt):
                return _failure(exc)
            interrupts.ending()
            remove_temporaries()
            signum = signal.SIGINT if signum is None else signum
            print(f"fieldwatch: {interrupts.SIGNALS[signum]}", file=sys.stderr)
            return 128 + signum


def _failure(exc: BaseException) -> int:
    """Exit status and one line for an exception that is not an interrupt."""
    if isinstance(exc, SystemExit):
        raise exc
    if isinstance(exc, InputError):
        print(f"fieldwatch: error: {error_words(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if isinstance(exc, (RuntimeError, OSError)):  # a numerical failure, or the disk
        print(f"fieldwatch: failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    raise exc


def entry() -> None:
    """Console-script entry point.

    Signals stay handled until the command's work is done; then they are
    ignored, since Python's shutdown (a few tenths of a second with CasADi
    loaded) would otherwise meet them with the default action.
    """
    interrupts.install()
    try:
        try:
            status = main()
        finally:
            interrupts.ignore()
    except KeyboardInterrupt as exc:  # a signal just after main() returned
        interrupts.ignore()
        status = getattr(exc, "exit_status", 130)
        print(f"fieldwatch: {exc or 'interrupted'}", file=sys.stderr)
    sys.exit(status)
