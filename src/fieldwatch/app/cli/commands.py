"""The ``fieldwatch`` subcommands' handlers: ``HANDLERS[args.command](args)`` -> exit status.

Each handler imports what it needs when it runs, so that the command line's
start (:mod:`.parser`) loads nothing numerical.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Callable

from ...errors import InputError, NonFiniteError
from ...rundir import check_output, default_out
from .parser import EXIT_FAILED, EXIT_OK
from .report import ProgressPrinter, has_trajectory, nothing_written


def json_text(doc) -> str:
    """``json.dumps`` of finite numbers only (``Infinity`` and ``NaN`` are not JSON)."""
    try:
        return json.dumps(doc, allow_nan=False)
    except ValueError as exc:
        raise NonFiniteError(f"a result is not finite, so not written as JSON: {exc}") from None


def passed(args: argparse.Namespace, *names: str) -> dict:
    """The parsed arguments ``names`` as keywords of the same names, for a handler that
    passes them on as they are."""
    return {name: getattr(args, name) for name in names}


def cmd_scenarios(args: argparse.Namespace) -> int:
    from ..scenario import builtin_names, load_scenario

    for name in builtin_names():
        sc = load_scenario(name)
        print(f"{name:10s} {sc.description}")
    return EXIT_OK


def cmd_show(args: argparse.Namespace) -> int:
    from ..scenario import load_scenario, scenario_to_toml

    sys.stdout.write(scenario_to_toml(load_scenario(args.scenario)))
    return EXIT_OK


def cmd_evaluate(args: argparse.Namespace) -> int:
    from ... import evaluate  # the one judge choice, wherever the model keeps it
    from ...model.trajectory import path_from_samples
    from ..csv_io import read_trajectory_csv
    from ..scenario import load_scenario

    scenario = load_scenario(args.scenario)
    t, p, u = read_trajectory_csv(args.trajectory)
    ev = evaluate(scenario.problem, path_from_samples(t, p, u))
    if args.json:
        out = {"scenario": scenario.name, "trajectory": str(args.trajectory), "samples": len(t)}
        out.update(ev.parts())
        out["min_eig_Sigma"] = ev.min_eig_Sigma
        print(json_text(out))
    else:
        print(f"scenario {scenario.name}, trajectory {args.trajectory} ({len(t)} samples)")
        print(f"  J            = {ev.cost:.10g}")
        print(f"  control      = {ev.control_cost:.10g}")
        print(f"  estimation   = {ev.estimation_cost:.10g}")
        print(f"  terminal     = {ev.terminal_cost:.10g}")
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    from ...model.simulation import format_summary, simulate, summary
    from ..simulate import plot_times, resolve_target, write_outputs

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


def cmd_estimate(args: argparse.Namespace) -> int:
    import numpy as np

    from ...model.kalman import estimate
    from ..csv_io import read_readings_csv
    from ..scenario import load_scenario
    from ..simulate import plot_times, reading_warnings, write_estimate_outputs

    scenario = load_scenario(args.scenario)
    pr = scenario.problem
    readings = read_readings_csv(args.readings)
    est = estimate(pr, readings)  # before the warnings: refused input is one line, alone
    for line in reading_warnings(pr, readings):
        print(f"fieldwatch: warning: {line}", file=sys.stderr)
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


def cmd_fit(args: argparse.Namespace) -> int:
    from ..fit import fit_command

    options = passed(args, "out", "a", "q", "fit_sigma", "sigma0", "starts", "seed", "compare")
    return fit_command(args.scenario, args.readings, **options)


def cmd_mission(args: argparse.Namespace) -> int:
    from ..mission import mission_command

    progress = ProgressPrinter(args.quiet, updating=False)
    try:
        return mission_command(
            args.scenario, truth_ref=args.truth, replan_every=args.replan_every,
            horizon=args.horizon, refit_every=args.refit_every, refit=not args.no_refit,
            seeds=args.seeds, out=args.out, progress=progress,
        )  # fmt: skip
    finally:
        progress.close()


def cmd_plot(args: argparse.Namespace) -> int:
    from ..plot import animate, load_run, write_figures

    run = load_run(args.run_dir)
    what = args.what or (None if args.animate else "all")
    out = args.out if args.out is not None else args.run_dir
    files = [] if what is None else write_figures(run, out, what, times=args.times, seed=args.seed)
    if args.animate:
        opts = passed(args, "frames", "duration", "span", "trail")
        files.append(animate(run, args.animate, **opts))
    print(f"{run.label}: wrote {', '.join(str(f) for f in files)}")
    return EXIT_OK


def cmd_solve(args: argparse.Namespace) -> int:
    from ..scenario import builtin_names, load_scenario, scenario_to_toml
    from ..solve import solve_scenario as solve
    from .report import optima_lines, solve_summary

    scenario = load_scenario(args.scenario)
    # the output is checked before any work: only a run directory is ever replaced
    out = args.out if args.out is not None else os.path.join("runs", scenario.name)
    from_file = args.scenario not in builtin_names()
    with default_out(args.out is None, "runs/<name>"):
        target = check_output(out, protect=[args.scenario] if from_file else [])
    progress = ProgressPrinter(args.quiet, updating=not args.verbose)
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
    if not has_trajectory(solution):
        print(f"fieldwatch: no verified solution: {nothing_written(solution)}", file=sys.stderr)
        return EXIT_FAILED
    run_dir = solution.save(target, scenario_to_toml(scenario))
    print("\n".join(solve_summary(scenario.name, solution, run_dir)))
    for line in optima_lines(solution.diagnostics):
        print(line)
    if args.plot:
        from ..plot import Run, write_figures

        files = write_figures(Run(scenario, solution, str(run_dir)), run_dir)
        print(f"  figures: {', '.join(f.name for f in files)}")
    if solution.success:
        return EXIT_OK
    print(f"fieldwatch: best found, optimality not verified; written to {run_dir}", file=sys.stderr)
    return EXIT_FAILED


def cmd_compare(args: argparse.Namespace) -> int:
    from pathlib import Path as FilePath

    from ..compare import as_json, check_methods, compare, format_table, plot
    from ..scenario import load_scenario

    scenario = load_scenario(args.scenario)
    # a periodic scenario compares loops (compare_loops checks its own methods)
    methods = args.methods if scenario.periodic is not None else check_methods(args.methods)
    if args.plot is not None and not FilePath(args.plot).resolve().parent.is_dir():
        raise InputError(f"--plot {args.plot!r}: no such directory", param="plot")
    if args.plot is not None:  # before the work: Matplotlib would refuse it only at the end
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        kinds = FigureCanvasAgg(Figure()).get_supported_filetypes()
        suffix = FilePath(args.plot).suffix.lower().lstrip(".")
        if suffix not in kinds:
            raise InputError(
                f"--plot {args.plot!r}: the picture's name must end in one of "
                f"{', '.join('.' + k for k in sorted(kinds))}",
                param="plot",
            )
    progress = ProgressPrinter(args.quiet)
    try:
        rows = compare(scenario, methods, time_limit=args.time_limit, progress=progress)
    finally:
        progress.close()
    if args.json:
        print(json_text(as_json(scenario.name, rows)))
    else:
        quantity = "ρ (per s)" if scenario.periodic is not None else "J"
        print(format_table(scenario.name, rows, quantity))
    if args.plot is not None:
        plot(scenario.name, rows, args.plot)
        if not args.json:
            print(f"wrote {args.plot}")
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..sweep import sweep_command

    options = passed(args, "workers", "scheduler", "retry_failed", "quiet", "force")
    result = sweep_command(args.file, args.out, **options)
    return EXIT_OK if result.complete else EXIT_FAILED


def cmd_team_size(args: argparse.Namespace) -> int:
    from ..scenario import load_scenario
    from ..team_size import table_lines, team_size, write_team_size

    scenario = load_scenario(args.scenario)
    out = args.out if args.out is not None else os.path.join("runs", f"{scenario.name}-team-size")
    progress = ProgressPrinter(args.quiet, updating=True)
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


def cmd_export(args: argparse.Namespace) -> int:
    from ..export import export_run

    options = passed(args, "origin", "tolerance", "altitude", "laps")
    exported = export_run(args.run_dir, args.fmt, args.out, **options)
    print("\n".join(exported.summary()))
    return EXIT_OK


def cmd_import_bag(args: argparse.Namespace) -> int:
    from ..bag_import import import_bag

    imported = import_bag(args.bag, args.readings_topic, args.pose_topic, args.out)
    print("\n".join(imported.summary()))
    return EXIT_OK


#: the handler of each subcommand of :func:`.parser.build_parser`
HANDLERS: dict[str, Callable[[argparse.Namespace], int]] = {
    "scenarios": cmd_scenarios,
    "show": cmd_show,
    "evaluate": cmd_evaluate,
    "solve": cmd_solve,
    "simulate": cmd_simulate,
    "estimate": cmd_estimate,
    "fit": cmd_fit,
    "mission": cmd_mission,
    "plot": cmd_plot,
    "compare": cmd_compare,
    "sweep": cmd_sweep,
    "team-size": cmd_team_size,
    "export": cmd_export,
    "import-bag": cmd_import_bag,
}
