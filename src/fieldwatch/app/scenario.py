"""Scenario files (TOML): one file fully describes a problem, plus optional extras.

A scenario file has these tables (``*`` = required)::

    name = "paper-a"                 # optional, default: the file's stem
    description = "..."              # optional
    [domain]*      x = [x0, x1], y = [y0, y1], polygon = [[x, y], ...] (optional geofence)
    [basis]*       centres = [[x, y], ...], sigma = σ_c, K = 1.0 (optional)
    [dynamics]*    A = scalar or matrix, Q = scalar or matrix (SPD)
    [sensor]*      R = noise intensity (> 0); a team: one per robot [R1, ...] or an m×m matrix
    [initial]*     p0 = [x, y] or, a team of m robots, [[x1, y1], ...]; Sigma0 = scalar or
                   matrix (SPD)
    [horizon]*     t0 = 0.0 (optional), tf; or kind = "periodic", period_min, period_max
    [cost]         kind = "running" | "terminal", control_weight (a team: or one per
                   robot), estimation_weight
    [constraints]  u_max = speed limit (a team: or one per robot), stay_in_domain = true |
                   false, min_separation = least distance between two robots of a team,
                   clearance = least distance between a path and an obstacle
    [[obstacles]]  polygon = [[x, y], ...] or circle = [x, y, r]; monitored = true | false
                   (one table per obstacle; docs/guide/sites.md)
    [guess]        p = [x, y] or { centre, radii, omega, phase }, lam, Sigma, Lam
    [plot]         times = [t, ...]
    [solver]       max_nodes, initial_nodes, tol
    [site]         origin = [lat, lon] (WGS84 degrees), altitude = metres (optional), crs =
                   a projected CRS (optional; default the tangent plane at the origin)

A periodic horizon (``kind = "periodic"``, default ``"finite"``) asks for the
loop of least average cost (4) with its period in ``[period_min, period_max]``
(the ``periodic`` method; ``tf`` is then optional, default ``t0 + period_max``,
the horizon a finite-horizon method or a plot would use); it needs the running cost.

A scalar where a matrix is expected means ``s·I``. Unknown keys, missing
keys, wrong shapes and invalid values raise :class:`~fieldwatch.errors.ScenarioError`
naming the key and the value. The built-in scenarios ``paper-a``, ``paper-b``
and ``paper-c`` are the paper's three cases (``docs/model.md``).
"""

from __future__ import annotations

import tomllib
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..errors import InputError, ScenarioError, invalid
from ..methods.guess import Ellipse, Guess
from ..model.field import Domain, RBFBasis
from ..model.problem import LIMIT, Problem, as_array, as_float, as_matrix, as_vector
from ..model.site import Obstacle, SiteLayout
from ..rundir import check_run_name
from . import toml_io
from .geo import SITE_KEYS, Site, parse_site

BUILTIN_PACKAGE = "fieldwatch.scenarios"

# scenario key of each Problem parameter, for re-wording the problem's own errors
_PROBLEM_KEYS = {
    "A": "dynamics.A",
    "Q": "dynamics.Q",
    "R": "sensor.R",
    "Sigma0": "initial.Sigma0",
    "p0": "initial.p0",
    "t0": "horizon.t0",
    "tf": "horizon.tf",
    "cost": "cost.kind",
    "control_weight": "cost.control_weight",
    "estimation_weight": "cost.estimation_weight",
    "u_max": "constraints.u_max",
    "stay_in_domain": "constraints.stay_in_domain",
    "min_separation": "constraints.min_separation",
    "name": "name",
    "clearance": "constraints.clearance",
}


@dataclass(frozen=True, eq=False)
class Scenario:
    """A problem plus what a scenario file may add around it.

    Attributes
    ----------
    problem : Problem
    description : str
    guess : Guess, optional
        The scenario's own initial guess (the paper's, for the built-ins).
    plot_times : tuple of float
        Times of the panel figures (the paper's, for the built-ins).
    solver : dict
        Solver settings (``max_nodes``, ``initial_nodes``, ``tol``).
    periodic : dict, optional
        For a periodic horizon: ``{"period_min": T_min, "period_max": T_max}``;
        None for a finite one.
    site : Site, optional
        Where the plane lies on Earth (:mod:`fieldwatch.app.geo`); None if not placed.
    """

    problem: Problem
    description: str = ""
    guess: Guess | None = None
    plot_times: tuple[float, ...] = ()
    solver: Mapping[str, Any] = field(default_factory=dict)
    periodic: Mapping[str, float] | None = None
    site: Site | None = None

    @property
    def name(self) -> str:
        return self.problem.name

    @property
    def period_bounds(self) -> tuple[float, float] | None:
        """``(period_min, period_max)`` of a periodic horizon; None for a finite one."""
        if self.periodic is None:
            return None
        return (float(self.periodic["period_min"]), float(self.periodic["period_max"]))


# --------------------------------------------------------------------------- reading


def builtin_names() -> list[str]:
    """Names of the built-in scenarios."""
    files = resources.files(BUILTIN_PACKAGE).iterdir()
    return sorted(f.name[: -len(".toml")] for f in files if f.name.endswith(".toml"))


def load_scenario(ref: str | FilePath) -> Scenario:
    """A built-in scenario by name, or a scenario file by path.

    Raises
    ------
    ScenarioError
        No such built-in or file, or the file is malformed.
    """
    ref_str = str(ref)
    if ref_str in builtin_names():
        text = resources.files(BUILTIN_PACKAGE).joinpath(f"{ref_str}.toml").read_text("utf-8")
        return parse_scenario(text, source=ref_str, default_name=ref_str)
    path = FilePath(ref_str)
    if not path.is_file():
        raise ScenarioError(
            f"scenario {ref_str!r}: no built-in scenario or file of that name "
            f"(built-ins: {', '.join(builtin_names())})"
        )
    try:
        text = path.read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"scenario {ref_str!r}: cannot read the file: {exc}") from None
    return parse_scenario(text, source=ref_str, default_name=path.stem)


def parse_scenario(
    text: str, source: str = "<scenario>", default_name: str = "scenario"
) -> Scenario:
    """A scenario from TOML text. Errors name ``source`` and the key."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise ScenarioError(f"{source}: malformed: arrays or tables nested too deeply") from None
    try:
        return _build(doc, default_name)
    except RecursionError:  # a nested value checked element by element
        raise ScenarioError(f"{source}: malformed: a value is nested too deeply") from None
    except InputError as exc:
        key = _PROBLEM_KEYS.get(exc.param, exc.param) if exc.param else None
        where = f"{key} " if key else ""
        raise ScenarioError(
            f"{source}: {where}{exc.detail}", param=key, detail=exc.detail
        ) from None


_SECTIONS: dict[str, tuple[bool, set[str], set[str]]] = {
    # name: (required, required keys, optional keys)
    "domain": (True, {"x", "y"}, {"polygon"}),
    "basis": (True, {"centres", "sigma"}, {"K"}),
    "dynamics": (True, {"A", "Q"}, set()),
    "sensor": (True, {"R"}, set()),
    "initial": (True, {"p0", "Sigma0"}, set()),
    "horizon": (True, set(), {"t0", "tf", "kind", "period_min", "period_max"}),
    "cost": (False, set(), {"kind", "control_weight", "estimation_weight"}),
    "constraints": (False, set(), {"u_max", "stay_in_domain", "min_separation", "clearance"}),
    "guess": (False, {"p"}, {"lam", "Sigma", "Lam"}),
    "plot": (False, set(), {"times"}),
    "solver": (False, set(), {"max_nodes", "initial_nodes", "tol"}),
    "site": (False, *SITE_KEYS),
}
_TOP_KEYS = {"name", "description"}


def _key(key: str) -> str:
    """A key as TOML writes it: quoted and escaped unless bare, so messages stay on one line."""
    return toml_io._bare_key(key)


def _check_keys(doc: Mapping[str, Any]) -> None:
    for key, value in doc.items():
        if key in _TOP_KEYS:
            if not isinstance(value, str):
                raise invalid(key, f"must be a string; got {value!r}")
            continue
        if key == "obstacles":  # an array of tables, read by _layout
            continue
        if key not in _SECTIONS:
            known = sorted(_TOP_KEYS | set(_SECTIONS) | {"obstacles"})
            raise invalid(_key(key), f"is not a known key (known: {', '.join(known)})")
        if not isinstance(value, Mapping):
            raise invalid(key, f"must be a table [{key}]; got {value!r}")
    for section, (required, req_keys, opt_keys) in _SECTIONS.items():
        if section not in doc:
            if required:
                raise invalid(section, "is missing: the table is required")
            continue
        table = doc[section]
        for key in table:
            if key not in req_keys | opt_keys:
                known = ", ".join(sorted(req_keys | opt_keys))
                raise invalid(
                    f"{section}.{_key(key)}", f"is not a known key of [{section}] ({known})"
                )
        for key in sorted(req_keys):
            if key not in table:
                raise invalid(f"{section}.{key}", "is missing: the key is required")


def _as_int(value: Any, param: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise invalid(param, f"must be a whole number; got {value!r}")
    if value < minimum:
        raise invalid(param, f"must be >= {minimum}; got {value!r}")
    return value


_SOLVER_KEYS: dict[str, Callable[[Any, str], Any]] = {
    "max_nodes": lambda v, k: _as_int(v, k, 10),
    "initial_nodes": lambda v, k: _as_int(v, k, 3),
    "tol": lambda v, k: as_float(v, k, positive=True),
}


HORIZON_KINDS = ("finite", "periodic")


def _horizon(h: Mapping[str, Any], cost_kind: Any) -> tuple[Any, dict[str, float] | None]:
    """``tf`` and the periodic settings of ``[horizon]`` (None for a finite horizon)."""
    kind = h.get("kind", "finite")
    if not isinstance(kind, str):
        raise invalid("horizon.kind", f"must be a string; got {kind!r}")
    if kind not in HORIZON_KINDS:
        raise invalid("horizon.kind", f"must be one of {list(HORIZON_KINDS)}; got {kind!r}")
    if kind == "finite":
        for key in ("period_min", "period_max"):
            if key in h:
                raise invalid(f"horizon.{key}", 'applies only to kind = "periodic"')
        if "tf" not in h:
            raise invalid("horizon.tf", "is missing: the key is required")
        return h["tf"], None
    bounds = {}
    for key in ("period_min", "period_max"):
        if key not in h:
            raise invalid(f"horizon.{key}", "is missing: a periodic horizon needs it")
        bounds[key] = as_float(h[key], f"horizon.{key}", positive=True)
        if bounds[key] > LIMIT:
            raise invalid(f"horizon.{key}", f"is too large: up to {LIMIT:g}; got {h[key]!r}")
    if bounds["period_min"] > bounds["period_max"]:
        raise invalid(
            "horizon.period_max",
            f"must be >= period_min = {bounds['period_min']:g}; got {bounds['period_max']:g}",
        )
    if cost_kind != "running":
        raise invalid(
            "cost.kind",
            f'must be "running" for a periodic horizon (an average cost); got {cost_kind!r}',
        )
    t0 = as_float(h.get("t0", 0.0), "horizon.t0")
    return h.get("tf", t0 + bounds["period_max"]), bounds


def _build(doc: Mapping[str, Any], default_name: str) -> Scenario:
    _check_keys(doc)
    d, b = doc["domain"], doc["basis"]
    domain = Domain(x=_pair(d["x"], "domain.x"), y=_pair(d["y"], "domain.y"))
    centres = as_array(b["centres"], "basis.centres")
    basis = RBFBasis(centres=centres, sigma=b["sigma"], K=b.get("K", 1.0))
    cost = doc.get("cost", {})
    kind = cost.get("kind", "running")
    if not isinstance(kind, str):
        raise invalid("cost.kind", f"must be a string; got {kind!r}")
    constraints = doc.get("constraints", {})
    tf, periodic = _horizon(doc["horizon"], kind)
    problem = Problem(
        domain=domain,
        basis=basis,
        A=doc["dynamics"]["A"],
        Q=doc["dynamics"]["Q"],
        R=doc["sensor"]["R"],
        Sigma0=doc["initial"]["Sigma0"],
        p0=doc["initial"]["p0"],
        t0=doc["horizon"].get("t0", 0.0),
        tf=tf,
        cost=kind,
        control_weight=cost.get("control_weight", 1.0),
        estimation_weight=cost.get("estimation_weight", 1.0),
        u_max=constraints.get("u_max"),
        stay_in_domain=constraints.get("stay_in_domain", False),
        name=check_run_name(doc.get("name", default_name)),  # it names runs/<name>
        min_separation=constraints.get("min_separation"),
        layout=_layout(doc),
    )
    if problem.layout is not None:
        for note in problem.layout.warnings(
            problem.domain, problem.P0, problem.basis.centres, problem.stay_in_domain
        ):
            warnings.warn(note, LayoutWarning, stacklevel=3)
    guess = _build_guess(doc["guess"], problem.n) if "guess" in doc else None
    plot_times: tuple[float, ...] = ()
    if "times" in doc.get("plot", {}):
        times = as_array(doc["plot"]["times"], "plot.times")
        if times.ndim != 1:
            raise invalid("plot.times", f"must be a list of times; got {times.tolist()}")
        outside = times[(times < problem.t0) | (times > problem.tf)]
        if outside.size:
            raise invalid(
                "plot.times",
                f"must lie in [t0, tf] = [{problem.t0}, {problem.tf}]; got {outside.tolist()}",
            )
        plot_times = tuple(float(x) for x in times)
    solver = {k: _SOLVER_KEYS[k](v, f"solver.{k}") for k, v in doc.get("solver", {}).items()}
    return Scenario(
        problem=problem,
        description=doc.get("description", ""),
        guess=guess,
        plot_times=plot_times,
        solver=solver,
        periodic=periodic,
        site=parse_site(doc["site"]) if "site" in doc else None,
    )


class LayoutWarning(UserWarning):
    """A site layout that is allowed but worth saying (a centre inside an obstacle)."""


_OBSTACLE_KEYS = {"polygon", "circle", "monitored"}


def _layout(doc: Mapping[str, Any]) -> SiteLayout | None:
    """The site layout of ``[domain] polygon``, ``[[obstacles]]`` and ``[constraints]
    clearance`` (:mod:`fieldwatch.model.site`); None when the file has none of them."""
    polygon = doc["domain"].get("polygon")
    clearance = doc.get("constraints", {}).get("clearance")
    tables = doc.get("obstacles", [])
    if not isinstance(tables, list) or not all(isinstance(t, Mapping) for t in tables):
        raise invalid("obstacles", "must be tables [[obstacles]], one per obstacle")
    obstacles = []
    for k, table in enumerate(tables, start=1):
        param = f"obstacles[{k}]"
        for key in table:
            if key not in _OBSTACLE_KEYS:
                raise invalid(f"{param}.{_key(key)}", f"is not a known key of [[obstacles]] "
                              f"({', '.join(sorted(_OBSTACLE_KEYS))})")
        if ("polygon" in table) == ("circle" in table):
            raise invalid(param, "needs exactly one of polygon = [[x, y], ...] or "
                          "circle = [x, y, radius]")
        obstacles.append(Obstacle(vertices=table.get("polygon"), circle=table.get("circle"),
                                  monitored=table.get("monitored", True), param=param))
    if polygon is None and not obstacles and clearance is None:
        return None
    return SiteLayout(polygon=polygon, obstacles=tuple(obstacles),
                      clearance=0.0 if clearance is None else clearance)


def _pair(value: Any, param: str) -> tuple[float, float]:
    a = as_vector(value, 2, param)
    return float(a[0]), float(a[1])


def _build_guess(g: Mapping[str, Any], n: int) -> Guess:
    p = g["p"]
    if isinstance(p, Mapping):
        allowed = {"centre", "radii", "omega", "phase"}
        for key in p:
            if key not in allowed:
                raise invalid(
                    f"guess.p.{_key(key)}", f"is not a known key ({', '.join(sorted(allowed))})"
                )
        for key in ("centre", "radii"):
            if key not in p:
                raise invalid(f"guess.p.{key}", "is missing: an ellipse needs centre and radii")
        path: Any = Ellipse(
            centre=as_vector(p["centre"], 2, "guess.p.centre"),
            radii=as_vector(p["radii"], 2, "guess.p.radii"),
            omega=as_float(p.get("omega", 1.0), "guess.p.omega"),
            phase=as_float(p.get("phase", 0.0), "guess.p.phase"),
        )
    else:
        path = as_vector(p, 2, "guess.p")
    lam = as_vector(g["lam"], 2, "guess.lam") if "lam" in g else None
    mats = {}
    for key in ("Sigma", "Lam"):
        if key in g:
            S = as_matrix(g[key], n, f"guess.{key}")
            if not np.allclose(S, S.T, rtol=1e-10, atol=0):
                raise invalid(f"guess.{key}", f"must be symmetric; got {S.tolist()}")
            mats[key] = S
    parts = {"guess.lam": lam, **{f"guess.{k}": v for k, v in mats.items()}}
    if isinstance(path, Ellipse):
        parts.update({"guess.p.centre": path.centre, "guess.p.radii": path.radii})
        parts.update({"guess.p.omega": path.omega, "guess.p.phase": path.phase})
    else:
        parts["guess.p"] = path
    for param, value in parts.items():  # the model's range (Problem's LIMIT)
        if value is not None and float(np.max(np.abs(value))) > LIMIT:
            raise invalid(param, f"is too large: entries up to {LIMIT:g} in magnitude; got {value}")
    return Guess(p=path, lam=lam, **mats)


# --------------------------------------------------------------------------- writing


def _matrix_value(S: np.ndarray) -> Any:
    """A scalar when ``S = s·I``, else the nested list."""
    S = np.asarray(S)
    s = float(S[0, 0])
    if np.array_equal(S, s * np.eye(S.shape[0])):
        return s
    return S.tolist()


def _noise_value(R: Any) -> Any:
    """``R`` as a file holds it: a number, one per robot (a diagonal), or the matrix."""
    R = np.asarray(R, dtype=float)
    if R.ndim == 0:
        return float(R)
    if np.array_equal(R, np.diag(np.diag(R))):
        return np.diag(R).tolist()
    return R.tolist()


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as the nested dict a scenario file holds."""
    pr = scenario.problem
    doc: dict[str, Any] = {"name": pr.name}
    if scenario.description:
        doc["description"] = scenario.description
    doc["domain"] = {"x": list(pr.domain.x), "y": list(pr.domain.y)}
    layout = pr.layout
    if layout is not None and layout.polygon is not None:
        doc["domain"]["polygon"] = layout.polygon.tolist()
    doc["basis"] = {"centres": pr.basis.centres.tolist(), "sigma": pr.basis.sigma, "K": pr.basis.K}
    doc["dynamics"] = {"A": _matrix_value(pr.A), "Q": _matrix_value(pr.Q)}
    doc["sensor"] = {"R": _noise_value(pr.R)}
    doc["initial"] = {"p0": pr.p0.tolist(), "Sigma0": _matrix_value(pr.Sigma0)}
    doc["horizon"] = {"t0": pr.t0, "tf": pr.tf}
    if scenario.periodic is not None:
        doc["horizon"]["kind"] = "periodic"
        doc["horizon"].update({k: float(v) for k, v in scenario.periodic.items()})
    doc["cost"] = {
        "kind": pr.cost,
        "control_weight": pr.control_weight,
        "estimation_weight": pr.estimation_weight,
    }
    if pr.has_constraints or pr.min_separation is not None:
        cons: dict[str, Any] = {"stay_in_domain": bool(pr.stay_in_domain)}
        if pr.u_max is not None:
            cons["u_max"] = pr.u_max
        if pr.min_separation is not None:
            cons["min_separation"] = pr.min_separation
        if layout is not None:
            cons["clearance"] = layout.clearance
        doc["constraints"] = cons
    elif layout is not None:
        doc["constraints"] = {"clearance": layout.clearance}
    if layout is not None and layout.obstacles:
        doc["obstacles"] = [
            {"polygon": ob.vertices.tolist()} if ob.circle is None
            else {"circle": ob.circle.tolist()} for ob in layout.obstacles
        ]
        for table, ob in zip(doc["obstacles"], layout.obstacles, strict=True):
            if not ob.monitored:
                table["monitored"] = False
    g = scenario.guess
    if g is not None:
        if isinstance(g.p, Ellipse):
            p: Any = {
                "centre": g.p.centre.tolist(),
                "radii": g.p.radii.tolist(),
                "omega": g.p.omega,
                "phase": g.p.phase,
            }
        else:
            p = np.asarray(g.p).tolist()
        guess: dict[str, Any] = {"p": p}
        if g.lam is not None:
            guess["lam"] = g.lam.tolist()
        if g.Sigma is not None:
            guess["Sigma"] = _matrix_value(g.Sigma)
        if g.Lam is not None:
            guess["Lam"] = _matrix_value(g.Lam)
        doc["guess"] = guess
    if scenario.plot_times:
        doc["plot"] = {"times": list(scenario.plot_times)}
    if scenario.solver:
        doc["solver"] = dict(scenario.solver)
    if scenario.site is not None:
        doc["site"] = scenario.site.to_dict()
    return doc


_COMMENTS = {
    "domain": "rectangle [x0, x1] x [y0, y1]; polygon: an optional geofence inside it "
    "(Q, and where stay_in_domain keeps the robots)",
    "basis": "Gaussian RBFs c_i(q) = K exp(-|q - q_i|^2 / (2 sigma^2)), eq. (1)",
    "dynamics": "weights: dx/dt = A x + w, w ~ N(0, Q); a scalar s means s*I",
    "sensor": "y = C(p) x + v, v ~ N(0, R)",
    "initial": "robot start p0 (a team: one [x, y] per robot) and covariance Sigma(t0)",
    "horizon": 't0 < tf; kind = "periodic": the loop of least average cost, period bounds',
    "cost": 'kind = "running" (eq. 4) or "terminal" (eq. 5); M = estimation_weight * int C^T C',
    "constraints": "not in the paper: speed limit |u| <= u_max, keep the robot in the domain "
    "(the polygon), clearance: least distance from every obstacle",
    "obstacles": "kept out of by every path: polygon = [[x, y], ...] (a building) or "
    "circle = [x, y, r] (a mast); monitored = false cuts it out of Q",
    "guess": "optional initial guess for the indirect solver (constant, or p as an ellipse)",
    "plot": "times of the panel figures",
    "solver": "solver settings",
    "site": "where (x, y) = (0, 0) lies: WGS84 [lat, lon]; x east, y north (metres)",
}


def scenario_to_toml(scenario: Scenario) -> str:
    """The scenario as a TOML file a user can copy and edit (reads back identically)."""
    return toml_io.dumps(scenario_to_dict(scenario), comments=_COMMENTS)
