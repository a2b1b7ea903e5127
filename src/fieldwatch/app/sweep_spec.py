"""Sweep files: a base scenario, axes over its keys, seeds, a method; checked before any work.

A sweep file (TOML) names a base scenario, axes that override its keys, a
number of seeded starts per point and a method::

    name = "paper-b-R"              # optional, default: the file's stem
    scenario = "paper-b"            # a built-in name, or a scenario file (relative to this one)
    seeds = 4                       # seeds 0..3 at every point, or a list: [0, 7, 9]
    optima_rtol = 1e-5              # optional: costs within this (relative) are one optimum

    [method]
    name = "gradient"               # any of fieldwatch.methods.REGISTRY (default auto)
    time_limit = 120                # seconds per run (default 900)
    tol = 1e-5                      # optional, as for fieldwatch solve; also max_nodes

    [axes]
    sensor.R = [1.0, 10.0, 100.0]   # any scenario key: horizon.tf, constraints.u_max, ...

The runs are the product of the axes' values (the points) and the seeds.
Each run is the base scenario with the point's values put in (its
``scenario_to_dict``, re-read by ``parse_scenario``, so every value is checked
as a scenario file's is, before any work), solved by the method with the
seed in :class:`~fieldwatch.methods.Options` (``seed``: the gradient
method's random loops; a method without random starts takes one seed only).

Errors name the sweep file's key (``param``): ``"seeds"``, ``"method.tol"``,
``"axes.sensor.R"``.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import time
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

from ..errors import InputError
from ..methods import REGISTRY, get_method
from ..rundir import check_run_name
from .scenario import builtin_names, load_scenario, parse_scenario, scenario_to_dict
from .scenario import scenario_to_toml as _scenario_toml
from .toml_io import dumps

#: the default time limit of a run, as ``fieldwatch solve``'s
DEFAULT_TIME_LIMIT = 900.0
#: the most runs one sweep file may ask for
MAX_RUNS = 100_000
#: costs within this relative distance are one local optimum (as the gradient method's)
OPTIMA_RTOL = 1e-5

_TOP_KEYS = {"name", "description", "scenario", "seeds", "optima_rtol", "method", "axes"}
_METHOD_KEYS = {"name", "time_limit", "tol", "max_nodes"}


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: a point (axis values), a seed, the scenario to solve.

    Attributes
    ----------
    key : str
        Hash of the run's settings; its run directory is ``runs/<key>``.
    point : int
        Index of the point (0-based, in the order of the axes' product).
    values : dict
        Axis key -> value at this point.
    seed : int or None
        None when the method takes no seed.
    scenario_toml : str
        The point's scenario, as a scenario file.
    """

    key: str
    point: int
    values: dict[str, Any]
    seed: int | None
    scenario_toml: str


@dataclass(frozen=True)
class Sweep:
    """A sweep file, checked: the runs to do and how."""

    name: str
    source: str
    scenario: str
    method: str
    options: dict[str, Any]
    axes: dict[str, list[Any]]
    seeds: tuple[int, ...] | None
    optima_rtol: float
    runs: tuple[SweepRun, ...]
    text: str = ""
    description: str = ""

    @property
    def points(self) -> list[dict[str, Any]]:
        """The axis values of each point, in order."""
        out: dict[int, dict[str, Any]] = {}
        for run in self.runs:
            out.setdefault(run.point, run.values)
        return [out[i] for i in sorted(out)]


# --------------------------------------------------------------------------- reading

#: a sweep of more than this many points says that it is checking them ...
PROGRESS_POINTS = 1000
#: ... and how far it has got, this often (s)
PROGRESS_SECONDS = 5.0


def load_sweep(path: str | os.PathLike, progress: Callable[[str], None] | None = None) -> Sweep:
    """A sweep file by path (a relative ``scenario`` path is read beside it); ``progress`` as
    :func:`parse_sweep`'s.

    Raises
    ------
    InputError
        No such file, or a malformed one (the message names the key).
    """
    p = FilePath(path)
    try:
        text = p.read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"sweep file {str(p)!r}: cannot read it: {exc}", param="sweep") from None
    return parse_sweep(text, source=str(p), default_name=p.stem, base_dir=p.parent,
                       progress=progress)  # fmt: skip


def parse_sweep(
    text: str,
    source: str = "<sweep>",
    default_name: str = "sweep",
    base_dir: str | os.PathLike | None = None,
    progress: Callable[[str], None] | None = None,
) -> Sweep:
    """A sweep from TOML text; every run's scenario is built and checked here.

    ``progress`` is told, for a sweep of more than :data:`PROGRESS_POINTS` points, that the
    points' scenarios are being checked, and how far it has got every
    :data:`PROGRESS_SECONDS` (100,000 points take minutes).

    Raises
    ------
    InputError
        Bad TOML, an unknown or missing key, a bad value, or a point whose
        scenario is invalid; ``param`` is the sweep file's key
        (``"seeds"``, ``"method.tol"``, ``"axes.sensor.R"``...).
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML: {exc}", param="sweep") from None

    def bad(param: str, detail: str) -> InputError:
        return InputError(f"{source}: {param} {detail}", param=param, detail=detail)

    for key in doc:
        if key not in _TOP_KEYS:
            raise bad(key, f"is not a known key (known: {', '.join(sorted(_TOP_KEYS))})")
    name = doc.get("name", default_name)
    description = doc.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise bad(key, f"must be a string; got {value!r}")
    try:  # it names the sweep directory sweeps/<name>: one safe path component
        check_run_name(name)
    except InputError as exc:
        detail = exc.detail.replace(
            "the run directory runs/<name>", "the sweep directory sweeps/<name>"
        )
        raise bad("name", detail) from None
    if "scenario" not in doc:
        raise bad("scenario", "is missing: a built-in name or a scenario file")
    ref = doc["scenario"]
    if not isinstance(ref, str) or not ref:
        raise bad("scenario", f"must be a built-in name or a path; got {ref!r}")
    if ref not in builtin_names() and base_dir is not None and not os.path.isabs(ref):
        ref = str(FilePath(base_dir) / ref)
    try:
        base = load_scenario(ref)
    except InputError as exc:
        raise bad("scenario", f"cannot be loaded: {exc}") from None

    method, options = _method(doc.get("method", {}), bad)
    seeded = "seed" in get_method(method).needs
    seeds = _seeds(doc.get("seeds", 1), seeded, method, bad)
    rtol = doc.get("optima_rtol", OPTIMA_RTOL)
    if isinstance(rtol, bool) or not isinstance(rtol, (int, float)) or not 0 < rtol < 1:
        raise bad("optima_rtol", f"must be a number in (0, 1); got {rtol!r}")
    axes = _axes(doc.get("axes", {}), bad)
    points = math.prod(len(v) for v in axes.values())
    count = points * len(seeds or (None,))
    if count > MAX_RUNS:
        raise bad("axes", f"ask for {count} runs; at most {MAX_RUNS} in one sweep")

    base_doc = scenario_to_dict(base)
    runs: list[SweepRun] = []
    keys = list(axes)
    seen: dict[str, dict[str, Any]] = {}  # a point's scenario, as read -> its axis values
    say = progress if progress is not None and points > PROGRESS_POINTS else None
    if say is not None:
        say(f"sweep {name}: checking the scenarios of its {points:,} points")
    last = time.perf_counter()
    for point, combo in enumerate(itertools.product(*axes.values())):
        if say is not None and time.perf_counter() - last > PROGRESS_SECONDS:
            say(f"sweep {name}: {point:,} of {points:,} points checked")
            last = time.perf_counter()
        values = dict(zip(keys, combo, strict=True))
        scenario = _point_scenario(base_doc, values, bad, source)
        scenario_toml = _scenario_toml(scenario)
        settings = {
            "scenario": scenario_to_dict(scenario),
            "method": method,
            "options": options,
        }
        same = seen.setdefault(run_key(settings), values)
        if same is not values:  # two values of an axis that read as one ([1.0, 1])
            key = next(k for k in keys if values[k] != same[k] or type(values[k]) is not
                       type(same[k]))  # fmt: skip
            raise bad(f"axes.{key}", f"has {short(same[key])} and {short(values[key])}, one "
                      "value once read: the sweep would run it twice")  # fmt: skip
        for seed in seeds or (None,):
            runs.append(
                SweepRun(
                    key=run_key({**settings, "seed": seed}),
                    point=point,
                    values=values,
                    seed=seed,
                    scenario_toml=scenario_toml,
                )
            )
    return Sweep(
        name=name,
        source=source,
        scenario=str(doc["scenario"]),
        method=method,
        options=options,
        axes=axes,
        seeds=seeds,
        optima_rtol=float(rtol),
        runs=tuple(runs),
        text=text,
        description=description,
    )


def _method(table: Any, bad) -> tuple[str, dict[str, Any]]:
    if not isinstance(table, Mapping):
        raise bad("method", f"must be a table [method]; got {table!r}")
    for key in table:
        if key not in _METHOD_KEYS:
            raise bad(f"method.{key}", f"is not a known key ({', '.join(sorted(_METHOD_KEYS))})")
    name = table.get("name", "auto")
    if name not in REGISTRY:
        raise bad("method.name", f"must be one of {list(REGISTRY)}; got {name!r}")
    needs = get_method(name).needs
    options: dict[str, Any] = {}
    for key in ("time_limit", "tol", "max_nodes"):
        if key not in table:
            continue
        if key not in needs:
            raise bad(f"method.{key}", f"is not used by {name} (it uses: "
                      f"{', '.join(k for k in needs if k in _METHOD_KEYS) or 'none of them'})")
        value = table[key]
        integer = key == "max_nodes"
        if (isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0
                or (integer and int(value) != value) or not math.isfinite(value)):
            what = "a whole number > 0" if integer else "a number > 0"
            raise bad(f"method.{key}", f"must be {what}; got {value!r}")
        options[key] = int(value) if integer else float(value)
    if "time_limit" in needs:
        options.setdefault("time_limit", DEFAULT_TIME_LIMIT)
    return name, options


def _seeds(value: Any, seeded: bool, method: str, bad) -> tuple[int, ...] | None:
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise bad("seeds", f"must be >= 1 (seeds 0..seeds-1) or a list of seeds; got {value}")
        seeds = tuple(range(value))
    elif isinstance(value, list) and value:
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in value):
            raise bad("seeds", f"must be whole numbers >= 0; got {value!r}")
        if len(set(value)) != len(value):
            raise bad("seeds", f"must be distinct; got {value!r}")
        seeds = tuple(value)
    else:
        raise bad("seeds", f"must be a whole number >= 1 or a list of seeds; got {value!r}")
    if not seeded:
        if len(seeds) > 1:
            raise bad("seeds", f"must be 1: {method} has no random starts, so "
                      f"{len(seeds)} seeds would repeat one run")
        return None
    return seeds


def _axes(table: Any, bad) -> dict[str, list[Any]]:
    """``[axes]`` as ``{dotted key: values}`` (``sensor.R = [...]`` is a nested table in TOML)."""
    if not isinstance(table, Mapping):
        raise bad("axes", f"must be a table [axes]; got {table!r}")
    out: dict[str, list[Any]] = {}

    def walk(prefix: str, node: Mapping) -> None:
        for k, v in node.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, Mapping):
                walk(key, v)
                continue
            if not isinstance(v, list) or not v:
                raise bad(f"axes.{key}", f"must be a non-empty list of values; got {v!r}")
            canon = [json.dumps(x, sort_keys=True) for x in v]
            if len(set(canon)) != len(canon):
                raise bad(f"axes.{key}", f"has a value twice; got {v!r}")
            if key in ("name", "description") or key.startswith("plot."):
                raise bad(f"axes.{key}", "is not a setting of the problem; it cannot be an axis")
            if key in out:  # "sensor.R" (quoted) and sensor.R (dotted) are one key
                raise bad(f"axes.{key}", "is given twice (a quoted and a dotted key name it)")
            out[key] = v

    walk("", table)
    return out


def _point_scenario(base_doc: Mapping[str, Any], values: Mapping[str, Any], bad, source: str):
    """The base scenario with the point's values put in, re-read as a scenario file."""
    doc = copy.deepcopy(dict(base_doc))
    for key, value in values.items():
        node: Any = doc
        parts = key.split(".")
        for i, part in enumerate(parts[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise bad(f"axes.{key}", f"names a key inside {'.'.join(parts[: i + 1])!r}, "
                          "which is not a table")
        node[parts[-1]] = value
    horizon = doc.get("horizon", {})
    if "plot" in doc and isinstance(horizon, Mapping):  # panel times out of a changed horizon
        t0, tf = horizon.get("t0", 0.0), horizon.get("tf")
        times = doc["plot"].get("times", [])
        if isinstance(tf, (int, float)) and isinstance(t0, (int, float)):
            kept = [t for t in times if isinstance(t, (int, float)) and t0 <= t <= tf]
            if kept:
                doc["plot"]["times"] = kept
            else:
                del doc["plot"]
    where = ", ".join(f"{k} = {short(v)}" for k, v in values.items()) or "the base scenario"
    try:
        return parse_scenario(dumps(doc), source=f"axes at {where}")
    except InputError as exc:
        if exc.param in values:
            key = exc.param
            raise bad(f"axes.{key}", f"= {short(values[key])}: {exc.detail}") from None
        raise InputError(f"{source}: {exc}", param="axes") from None


def short(value: Any) -> str:
    """A value as JSON, cut to 40 characters (for messages)."""
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def run_key(settings: Mapping[str, Any]) -> str:
    """16 hex digits of SHA-256 of the settings as canonical JSON."""
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"), default=_plain)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _plain(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"not JSON: {obj!r}")
