"""The ``fieldwatch`` command line.

Exit status: 0 on success, 1 when a solver found no verified solution, 2 on
bad input (with a one-line message on stderr, never a traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from . import __version__
from .errors import InputError
from .riccati import evaluate
from .scenario import builtin_names, load_scenario, scenario_to_toml
from .trajectory import path_from_samples, read_trajectory_csv

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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
        print(json.dumps(out))
    else:
        print(f"scenario {scenario.name}, trajectory {args.trajectory} ({len(t)} samples)")
        print(f"  J            = {ev.cost:.10g}")
        print(f"  control      = {ev.control_cost:.10g}")
        print(f"  estimation   = {ev.estimation_cost:.10g}")
        print(f"  terminal     = {ev.terminal_cost:.10g}")
    return EXIT_OK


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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"fieldwatch: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("fieldwatch: interrupted", file=sys.stderr)
        return 130


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())
