"""A sweep's results: one row per run, the best per point, the distinct local optima, a picture.

Written by :func:`fieldwatch.app.sweep.run_sweep` into the sweep directory:

- ``results.csv``: one row per run: the axes' values, ``seed``, ``status``
  (verified, not verified, not converged, time limit, failed, or missing: not
  written yet), ``J`` and its parts, ``seconds``, the verification's kind, the
  message (a failure's reason), and the run directory;
- ``best.csv``: per point, the verified run of least J (with how many runs,
  verified runs, failures and distinct optima the point has);
- ``optima.csv``: per point, the distinct local optima among its verified
  runs: costs within ``optima_rtol`` (relative) of an optimum's least J are
  that optimum; with its J, how many runs found it and their seeds;
- ``summary.png``: J against each axis, one line per value of the other axes
  (the best per point; every verified run as a dot), or with no axis, the J
  of each seed.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any

from ..methods import Status
from ..rundir import replace_file
from .sweep_spec import short

if TYPE_CHECKING:
    from .sweep import SweepResult
    from .sweep_spec import Sweep, SweepRun


PARTS = ("J", "control_cost", "estimation_cost", "terminal_cost")
RUN_COLUMNS = ("seed", "status", *PARTS, "seconds", "verification", "message", "run")


def status_name(status: int) -> str:
    """``"verified"``, ``"not converged"``, ``"not verified"``, ``"time limit"``."""
    try:
        return Status(int(status)).name.lower().replace("_", " ")
    except ValueError:
        return f"status {status}"


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def row(
    sweep: Sweep, run: SweepRun, record: Mapping[str, Any] | None, missing: str | None = None
) -> dict[str, Any]:
    """The ``results.csv`` row of a run from what its directory holds (None: nothing yet)."""
    out: dict[str, Any] = dict(run.values)
    out["seed"] = run.seed
    out.update({k: math.nan for k in PARTS})
    out.update(seconds=math.nan, verification="", run=f"runs/{run.key}")
    if record is None:
        out.update(status="missing", message=missing or "not run yet", run="")
    elif record.get("_file") == "solution.json":
        status = "verified" if record.get("success") else status_name(record.get("status", -1))
        if status == "verified" and not record.get("success"):
            status = "not verified"
        sweep_info = record.get("diagnostics", {}).get("sweep", {})
        out.update(
            status=status,
            J=_number(record.get("cost")),
            control_cost=_number(record.get("control_cost")),
            estimation_cost=_number(record.get("estimation_cost")),
            terminal_cost=_number(record.get("terminal_cost")),
            seconds=_number(sweep_info.get("seconds", record.get("wall_time"))),
            verification=str(record.get("verification", {}).get("kind", "")),
            message=str(record.get("message", "")),
        )
    else:
        out.update(
            status=str(record.get("status", "failed")),
            seconds=_number(record.get("seconds")),
            message=str(record.get("reason", "")),
        )
    out["key"] = run.key
    return out


def _by_point(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> list[list[Mapping[str, Any]]]:
    groups: list[list[Mapping[str, Any]]] = [[] for _ in sweep.points]
    for run, r in zip(sweep.runs, rows, strict=True):
        groups[run.point].append(r)
    return groups


def _verified(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return sorted(
        (r for r in rows if r["status"] == "verified" and math.isfinite(r["J"])),
        key=lambda r: r["J"],
    )


def cluster(rows: Sequence[Mapping[str, Any]], rtol: float) -> list[list[Mapping[str, Any]]]:
    """Verified rows grouped into optima: a J within ``rtol`` of a group's least J joins it."""
    groups: list[list[Mapping[str, Any]]] = []
    for r in _verified(rows):
        for g in groups:
            if abs(r["J"] - g[0]["J"]) <= rtol * abs(g[0]["J"]):
                g.append(r)
                break
        else:
            groups.append([r])
    return groups


def best_rows(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per point: the verified run of least J, and counts."""
    out = []
    for values, group in zip(sweep.points, _by_point(sweep, rows), strict=True):
        verified = _verified(group)
        b: dict[str, Any] = dict(values)
        b.update(
            runs=len(group),
            verified=len(verified),
            failed=sum(r["status"] == "failed" for r in group),
            missing=sum(r["status"] == "missing" for r in group),
            optima=len(cluster(group, sweep.optima_rtol)),
        )
        if verified:
            top = verified[0]
            b.update({k: top[k] for k in ("seed", *PARTS, "status", "run")})
            b["note"] = ""
        else:
            b.update({k: math.nan for k in PARTS}, seed=None, status="none verified", run="")
            found = [r for r in group if math.isfinite(r["J"])]
            b["note"] = (
                f"best found J = {min(r['J'] for r in found):.10g}, not verified" if found else ""
            )
        out.append(b)
    return out


def optima_rows(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per point, each distinct local optimum: J (its least), how many runs, their seeds."""
    out = []
    for values, group in zip(sweep.points, _by_point(sweep, rows), strict=True):
        for i, g in enumerate(cluster(group, sweep.optima_rtol), start=1):
            o: dict[str, Any] = dict(values)
            o.update(
                optimum=i,
                J=g[0]["J"],
                count=len(g),
                seeds=" ".join(str(r["seed"]) for r in g if r["seed"] is not None),
                run=g[0]["run"],
            )
            out.append(o)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    if isinstance(value, (list, dict, bool)):
        return json.dumps(value)
    return str(value)


def csv_text(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def _write(path: FilePath, text: str) -> FilePath:
    return replace_file(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_all(sweep: Sweep, out: FilePath, rows, best, optima) -> list[FilePath]:
    """``results.csv``, ``best.csv``, ``optima.csv`` and ``summary.png`` in ``out``."""
    axes = list(sweep.axes)
    files = [
        _write(out / "results.csv", csv_text(rows, [*axes, *RUN_COLUMNS, "key"])),
        _write(
            out / "best.csv",
            csv_text(best, [*axes, "runs", "verified", "failed", "missing", "optima", "seed",
                            *PARTS, "status", "run", "note"]),
        ),
        _write(out / "optima.csv", csv_text(optima, [*axes, "optimum", "J", "count", "seeds",
                                                     "run"])),
    ]
    png = replace_file(out / "summary.png", lambda tmp: plot_summary(sweep, rows, best, tmp, out))
    files.append(png)
    return files


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _label(value: Any) -> str:
    return f"{value:g}" if _numeric([value]) else json.dumps(value)


#: the paths panel shows the best run of at most this many points
PATHS_MAX_POINTS = 12


def plot_summary(sweep: Sweep, rows, best, filename, out: FilePath | None = None) -> None:
    """J against each axis, one line per value of the other axes (no axis: J of each seed),
    and, with ``out`` (the sweep directory), the best path of each point."""
    from matplotlib.figure import Figure

    axes = list(sweep.axes)
    paths = _best_paths(sweep, best, out) if out is not None else []
    panels = max(1, len(axes)) + bool(paths)
    fig = Figure(figsize=(5.0 * panels, 4.2), layout="constrained")
    if not axes:
        _plot_seeds(fig.add_subplot(1, panels, 1), sweep, rows)
    for i, key in enumerate(axes):
        _plot_axis(fig.add_subplot(1, panels, i + 1), sweep, rows, best, key)
    if paths:
        _plot_paths(fig.add_subplot(1, panels, panels), sweep, paths)
    fig.suptitle(f"sweep {sweep.name}: {sweep.method} on {sweep.scenario}", fontsize=10)
    fig.savefig(filename, dpi=110)


def _plot_seeds(ax, sweep: Sweep, rows) -> None:
    """No axis (a global search): J of each seed's run, the distinct optima as lines."""
    for verified, style in ((True, {"label": "verified"}),
                            (False, {"marker": "x", "color": "tab:red", "label": "not verified"})):
        pts = [(r["seed"] or 0, r["J"]) for r in rows
               if (r["status"] == "verified") is verified and math.isfinite(r["J"])]
        if pts:
            ax.scatter(*zip(*pts, strict=True), **style)
    for g in cluster(rows, sweep.optima_rtol):
        ax.axhline(g[0]["J"], color="0.7", lw=0.8, zorder=0)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("seed")
    ax.set_ylabel("J (grey lines: the distinct optima)")
    ax.legend(fontsize=8)


def _plot_axis(ax, sweep: Sweep, rows, best, key: str) -> None:
    """J (best verified per point) against one axis, a line per value of the others."""
    values = sweep.axes[key]
    numeric = _numeric(values)
    xs = {json.dumps(v): (v if numeric else j) for j, v in enumerate(values)}
    others = [k for k in sweep.axes if k != key]
    lines: dict[str, list[tuple[float, float]]] = {}
    for values_at, b in zip(sweep.points, best, strict=True):
        label = ", ".join(f"{k} = {_label(values_at[k])}" for k in others) or "best per point"
        lines.setdefault(label, []).append((xs[json.dumps(values_at[key])], b["J"]))
    for label, pts in lines.items():
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=label)
    dots = [(xs[json.dumps(r[key])], r["J"]) for r in rows
            if r["status"] == "verified" and math.isfinite(r["J"])]
    if dots:
        ax.scatter(*zip(*dots, strict=True), s=10, color="0.45", zorder=3,
                   label="every verified run")
    if numeric and min(values) > 0 and max(values) / min(values) >= 20:
        ax.set_xscale("log")
    if not numeric:
        ax.set_xticks(range(len(values)), [_label(v) for v in values], fontsize=8)
    finite = [b["J"] for b in best if math.isfinite(b["J"])]
    if finite and min(finite) > 0 and max(finite) / min(finite) >= 20:
        ax.set_yscale("log")
    failed = sorted({xs[json.dumps(v[key])] for v, b in zip(sweep.points, best, strict=True)
                     if b["verified"] == 0})
    if failed:  # at the foot of the panel: a point with no verified run
        ax.plot(failed, [0.03] * len(failed), "x", color="tab:red", ms=8,
                transform=ax.get_xaxis_transform(), label="a point with none verified")
    ax.set_xlabel(key)
    ax.set_ylabel("J (best verified per point)")
    ax.legend(fontsize=7)


def _best_paths(sweep: Sweep, best, out: FilePath) -> list[tuple[str, Any]]:
    """(label, positions (N, 2)) of each point's best verified run, from its trajectory.csv."""
    import numpy as np

    if len(best) > PATHS_MAX_POINTS:
        return []
    paths = []
    for values, b in zip(sweep.points, best, strict=True):
        if not b["run"]:
            continue
        try:
            data = np.loadtxt(out / b["run"] / "trajectory.csv", delimiter=",", skiprows=1,
                              usecols=(1, 2), ndmin=2)
        except (OSError, ValueError):
            continue
        label = ", ".join(f"{k} = {_label(v)}" for k, v in values.items()) or "best"
        paths.append((label, data))
    return paths


def _plot_paths(ax, sweep: Sweep, paths) -> None:
    """The best path of each point over the base scenario's domain and basis centres."""
    from .scenario import parse_scenario

    problem = parse_scenario(sweep.runs[0].scenario_toml).problem
    centres = problem.basis.centres
    ax.scatter(centres[:, 0], centres[:, 1], marker="+", s=80, color="k", label="basis centres")
    ax.plot(*problem.p0, "s", color="k", ms=5, label="p0")
    for label, p in paths:
        ax.plot(p[:, 0], p[:, 1], lw=1.2, label=label)
        ax.plot(p[-1, 0], p[-1, 1], "o", ms=4, color=ax.lines[-1].get_color())
    (x0, x1), (y0, y1) = problem.domain.x, problem.domain.y
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_title("best path per point (dot: at tf)", fontsize=9)
    ax.legend(fontsize=7)


def report(sweep: Sweep, result: SweepResult) -> list[str]:
    """The lines ``fieldwatch sweep`` prints: counts, the best per point, the optima."""
    counts = {k: sum(r["status"] == k for r in result.rows) for k in ("verified", "failed",
                                                                        "missing")}
    unverified = len(result.rows) - sum(counts.values())
    seeds = f" x {len(sweep.seeds)} seeds" if sweep.seeds else ""
    lines = [
        f"sweep {sweep.name}: {len(sweep.runs)} runs "
        f"({_count(len(sweep.points), 'point')}{seeds}), "
        f"{sweep.method} on {sweep.scenario}",
        f"  {result.computed} run now, {result.skipped} already written; "
        f"{counts['verified']} verified, {unverified} not verified, {counts['failed']} failed, "
        f"{counts['missing']} missing",
    ]
    by_point: dict[int, list[dict[str, Any]]] = {}
    for o in result.optima:
        by_point.setdefault(_point_index(sweep, o), []).append(o)
    for i, (values, b) in enumerate(zip(sweep.points, result.best, strict=True)):
        where = ", ".join(f"{k} = {short(v)}" for k, v in values.items()) or "the scenario"
        if b["verified"]:
            seed = f"seed {b['seed']}, " if b["seed"] is not None else ""
            head = f"  {where}: best J = {b['J']:.10g} ({seed}{b['verified']}/{b['runs']} verified)"
        else:
            head = f"  {where}: none verified of {b['runs']}" + (f" ({b['note']})" if b["note"]
                                                                  else "")
        optima = by_point.get(i, [])
        if optima:
            shown = ", ".join(f"{o['J']:.10g} (x{o['count']})" for o in optima[:6])
            more = f", ... {len(optima) - 6} more" if len(optima) > 6 else ""
            head += f"; {len(optima)} distinct optim{'um' if len(optima) == 1 else 'a'}: "
            head += shown + more
        lines.append(head)
    for key, why in list(result.missing.items())[:5]:
        lines.append(f"  missing {key}: {why}")
    if not result.complete:
        lines.append(f"  {len(result.missing)} runs not written: run the sweep again to do them")
    lines.append(f"  wrote {result.out}: " + ", ".join(f.name for f in result.files))
    return lines


def _count(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _point_index(sweep: Sweep, row: Mapping[str, Any]) -> int:
    for i, values in enumerate(sweep.points):
        if all(json.dumps(row.get(k)) == json.dumps(v) for k, v in values.items()):
            return i
    return -1
