"""The ``fieldwatch`` command line's parser: argparse and the standard library only.

``fieldwatch --help`` and ``fieldwatch solve --help`` import this module and
nothing numerical (a test checks that NumPy, SciPy, JAX and the methods stay
unloaded); each command's handler (:mod:`.commands`) imports what it needs when
it runs.
"""

from __future__ import annotations

import argparse
import re

from ... import __version__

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
    "replan_every": "--replan-every",
    "refit_every": "--refit-every",
    "horizon": "--horizon",
    "seeds": "--seeds",
    "truth": "--truth",
}
#: names that are not English words, so safe to re-word anywhere in a message
_CODE_NAMES = ("time_limit", "max_nodes", "tol")


def cli_words(text: str) -> str:
    """A library message in the command line's words: ``time_limit`` -> ``--time-limit``,
    ``method='direct'`` -> ``--method direct``."""
    text = re.sub(r"\bmethod='([\w-]+)'", r"--method \1", text)
    names = "|".join(_CODE_NAMES)
    return re.sub(rf"(?<![\w.-])({names})\b(?![.\w])", lambda m: FLAGS[m[1]], text)


def error_words(exc: Exception) -> str:
    """An input error's message with its parameter named as the flag that sets it; a file's
    error (a dotted TOML key, ``solver.max_nodes``, or a scenario file's) keeps the file's
    words: ``max_nodes`` is a TOML key there, not ``--max-nodes``."""
    text = str(exc)
    param = getattr(exc, "param", None)
    if (isinstance(param, str) and "." in param) or type(exc).__name__ == "ScenarioError":
        return text
    if param in FLAGS and text.startswith(param):
        text = FLAGS[param] + text[len(param) :]
    return cli_words(text)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _solve_method(name: str) -> str:
    """``solve --method``'s check: a registered method that is not a baseline.

    A ``type`` rather than ``choices``: argparse lists choices when it formats
    ``--help``, and the registry (NumPy with it) is imported only here, when a
    name is checked. A method registered at run time or by an entry point is a
    choice too.
    """
    from ...methods import REGISTRY

    names = [n for n in REGISTRY if REGISTRY.kind(n) != "baseline"]
    if name not in names:
        choices = ", ".join(map(repr, names))
        raise argparse.ArgumentTypeError(f"invalid choice: {name!r} (choose from {choices})")
    return name


#: what several subcommands take alike: argparse's keywords of each (a subcommand may change
#: some, most often the help)
_SHARED: dict[str, dict] = {
    "scenario": {"metavar": "NAME|FILE", "help": "built-in name or scenario file"},
    "run_dir": {"metavar": "RUN_DIR", "help": "run directory written by fieldwatch solve"},
    "--readings": {
        "required": True,
        "metavar": "CSV",
        "help": "CSV with header t,x,y,reading, or t,robot,x,y,reading for a team (robots 1..m)",
    },
    "--out": {"default": None, "metavar": "DIR"},
    "--times": {
        "type": float,
        "nargs": "+",
        "default": None,
        "metavar": "T",
        "help": "times of the field plot",
    },
    "--time-limit": {"type": float, "default": 900.0, "metavar": "S"},
    "--seed": {"type": int, "default": 0, "metavar": "S"},
    "--json": {"action": "store_true", "help": "print one JSON object"},
    "--quiet": {"action": "store_true", "help": "no progress on stderr"},
}


def _add(p: argparse.ArgumentParser, name: str, **changes) -> None:
    """Give ``p`` the shared argument ``name`` (:data:`_SHARED`), its keywords with ``changes``."""
    p.add_argument(name, **{**_SHARED[name], **changes})


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fieldwatch",
        description="Plan and check trajectories of a sensing robot that monitors a "
        "time-changing field (Lan & Schwager, ACC 2014).",
    )
    parser.add_argument("--version", action="version", version=f"fieldwatch {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("scenarios", help="list the built-in scenarios")

    p = sub.add_parser("show", help="print a scenario as TOML (copy it to edit)")
    _add(p, "scenario")

    p = sub.add_parser("evaluate", help="cost of a given trajectory (CSV t,x,y)")
    _add(p, "scenario")
    p.add_argument("--trajectory", required=True, metavar="PATH", help="CSV with header t,x,y")
    _add(p, "--json")

    p = sub.add_parser("solve", help="find a verified, locally optimal trajectory")
    _add(p, "scenario")
    _add(p, "--out", help="run directory (default runs/NAME)")
    p.add_argument(
        "--method",
        type=_solve_method,
        default="auto",
        metavar="NAME",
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
    _add(
        p,
        "--time-limit",
        help="stop after S seconds (default 900): no new attempt starts and a running "
        "IPOPT or solve_bvp is stopped; an answer found by then is still verified, and if "
        "it does not verify the best found is written (exit 1)",
    )
    _add(p, "--quiet")
    p.add_argument(
        "--verbose",
        action="store_true",
        help="also print IPOPT's own log (direct and auto methods)",
    )
    p.add_argument(
        "--plot", action="store_true", help="also write maps.png, field.png, diagnostics.png"
    )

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
    _add(p, "--seed", help="random seed (default 0)")
    p.add_argument("--dt", type=float, default=None, metavar="D", help="largest time step")
    _add(p, "--out", help="output directory")
    p.add_argument("--trajectory", default=None, metavar="CSV", help="CSV with header t,x,y")
    _add(p, "--times")

    p = sub.add_parser(
        "estimate", help="run the filter on sensor readings (CSV t,x,y,reading; teams: t,robot,…)"
    )
    _add(p, "scenario")
    _add(p, "--readings")
    _add(p, "--out", help="output directory")
    _add(p, "--times")

    p = sub.add_parser(
        "fit", help="learn A, Q and R from readings: a fitted scenario, estimates ± SE, residuals"
    )
    _add(
        p,
        "scenario",
        help="basis, domain and start; its [dynamics] and [sensor] are the first guess",
    )
    _add(p, "--readings", help="CSV with header t,x,y,reading, or t,robot,x,y,reading for a team")
    _add(p, "--out", help="run directory (default runs/NAME-fit)")
    p.add_argument("--a", choices=("diagonal", "full", "scalar"), default="diagonal",
                   help="structure of A (default diagonal)")
    p.add_argument("--q", choices=("diagonal", "full", "scalar"), default="diagonal",
                   help="structure of Q (default diagonal)")
    p.add_argument("--fit-sigma", action="store_true", help="also fit the basis width sigma")
    p.add_argument("--sigma0", choices=("posterior", "stationary"), default="posterior",
                   help="Sigma0 of the fitted scenario: the filter's posterior at the last "
                   "reading (default) or the stationary covariance")
    p.add_argument("--starts", type=int, default=1, metavar="N",
                   help="starts of the optimiser: the scenario's model and N - 1 perturbed (1)")
    _add(p, "--seed", help="seed of the extra starts (0)")
    p.add_argument("--compare", action="store_true",
                   help="fit every structure of A and Q, rank them by BIC and by the held-out "
                   "log-likelihood of the last 20 %% of the readings; write the one BIC "
                   "ranks first")

    p = sub.add_parser(
        "mission", help="a simulated deployment that re-plans as it flies and re-fits its model, "
        "against the open-loop plan, the oracle and the best patrol"
    )
    _add(p, "scenario", help="the robot's scenario: its A, Q, R and Sigma0 are the prior model")
    p.add_argument("--truth", default=None, metavar="FILE",
                   help="the field as it really is: the same basis, other A, Q, R "
                   "(default the scenario itself)")
    p.add_argument("--replan-every", type=float, default=None, metavar="S",
                   help="re-plan every S seconds (default a tenth of the horizon)")
    p.add_argument("--horizon", type=float, default=None, metavar="H",
                   help="each plan covers the next H seconds (default 4 S), or the rest")
    p.add_argument("--refit-every", type=float, default=None, metavar="S",
                   help="re-fit A, Q and R to the readings every S seconds (default the "
                   "re-plan interval)")
    p.add_argument("--no-refit", action="store_true",
                   help="never re-fit: re-plan on the prior model only")
    p.add_argument("--seeds", type=int, default=5, metavar="K",
                   help="fields and sensor noises to fly through (default 5)")
    _add(p, "--out", help="run directory (default runs/NAME-mission)")
    _add(p, "--quiet", help="no progress lines")

    p = sub.add_parser(
        "plot", help="figures of a run directory: uncertainty maps, field, diagnostics, animation"
    )
    _add(p, "run_dir")
    _add(p, "--times", help="panel times (default the scenario's)")
    p.add_argument(
        "--what",
        choices=["maps", "field", "diagnostics", "all"],
        help="figures to write (default all; none when only --animate is given)",
    )
    _add(p, "--out", help="output directory (default RUN_DIR)")
    p.add_argument("--animate", default=None, metavar="FILE", help="write a .gif (or .mp4: ffmpeg)")
    p.add_argument("--frames", type=int, default=100, metavar="N", help="animation frames (100)")
    p.add_argument("--duration", type=float, default=10.0, metavar="S", help="playing time (10 s)")
    p.add_argument(
        "--span", type=float, nargs=2, metavar=("T0", "T1"), help="animate only [T0, T1]"
    )
    p.add_argument(
        "--trail", type=float, metavar="S", help="seconds of path behind the animated robot (all)"
    )
    _add(p, "--seed", help="seed of the field sample (0)")

    p = sub.add_parser("compare", help="baselines and solvers side by side: J, parts, wall time")
    _add(p, "scenario")
    p.add_argument(
        "--methods",
        nargs="+",
        metavar="M",
        help="baselines (stay best-spot loop lawnmower greedy random-loops) and solver "
        "methods to run (default all)",
    )
    _add(
        p,
        "--time-limit",
        help="seconds for each solver method: it starts no new attempt after S (default 900)",
    )
    _add(p, "--json")
    p.add_argument("--plot", metavar="FILE", help="write a bar chart (PNG)")
    _add(p, "--quiet")

    p = sub.add_parser(
        "sweep", help="many solves on Dask: axes over scenario keys x seeded starts (a TOML file)"
    )
    p.add_argument("file", metavar="FILE", help="sweep file (see examples/sweep-paper-b.toml)")
    _add(p, "--out", help="sweep directory (default sweeps/NAME)")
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
    p.add_argument(
        "--force", action="store_true",
        help="replace another sweep's directory at --out as a whole (default: refused)",
    )
    _add(p, "--quiet", help="no progress line on stderr")

    p = sub.add_parser(
        "team-size", help="how many robots? J against m = 1..M, its parts, each robot's benefit"
    )
    _add(p, "scenario")
    p.add_argument("--max-robots", type=int, default=6, metavar="M", help="up to M robots (6)")
    p.add_argument(
        "--starts", choices=("spread", "depot"), default="spread",
        help="robots start spread over the site (default) or abreast at the scenario's p0",
    )
    p.add_argument("--method", choices=("gradient", "auto"), default="gradient")
    _add(p, "--time-limit", default=None, help="seconds for each team size")
    _add(p, "--out", help="where team_size.csv and .png go (default runs/NAME-team-size)")
    _add(p, "--quiet")

    p = sub.add_parser(
        "export", help="a run as a robot's files: QGroundControl mission, MAVLink waypoints, "
        "Nav2 goal, ROS 2 bag, GeoJSON, CSV"
    )
    _add(p, "run_dir")
    p.add_argument(
        "--format", required=True, metavar="FORMAT", dest="fmt",
        choices=("qgc", "wpl", "nav2", "rosbag", "geojson", "csv"),
        help="qgc (.plan), wpl (QGC WPL 110), nav2 (FollowWaypoints YAML), rosbag "
        "(nav_msgs/Path), geojson, csv",
    )
    p.add_argument(
        "--out", metavar="FILE", help="output file (default beside RUN_DIR: RUN.plan, "
        "RUN.waypoints, RUN.nav2.yaml, RUN-bag, RUN.geojson, RUN.waypoints.csv)"
    )
    p.add_argument(
        "--origin", metavar="LAT,LON",
        help="WGS84 origin of the plane's (0, 0), where the scenario has no [site] or to "
        "override it (a southern or western one as --origin=-33.9,151.2)",
    )
    p.add_argument("--tolerance", type=float, default=None, metavar="T",
                   help="largest distance of the flown legs from the plan, m (default 0.1)")
    p.add_argument("--altitude", type=float, default=None, metavar="Z",
                   help="flight height above the ground, m (missions: default 10)")
    p.add_argument("--laps", type=int, default=None, metavar="N",
                   help="a periodic run's laps (default: enough to cover the horizon)")

    p = sub.add_parser(
        "import-bag", help="the readings CSV of estimate and fit from a ROS 2 bag "
        "(readings and poses)"
    )
    p.add_argument("bag", metavar="BAG", help="ROS 2 bag directory (or .mcap/.db3 file)")
    p.add_argument("--readings-topic", action="append", required=True, metavar="T",
                   help="readings (std_msgs Float64/Float32, or sensor_msgs Temperature, ...); "
                   "a team: once per robot")
    p.add_argument("--pose-topic", action="append", required=True, metavar="P",
                   help="poses (PoseStamped, PoseWithCovarianceStamped, Odometry); a team: "
                   "once per robot, in the readings topics' order")
    p.add_argument("--out", default="readings.csv", metavar="CSV",
                   help="output CSV (default readings.csv)")

    # a new subcommand goes here (sub.add_parser), its handler in commands.HANDLERS
    return parser

