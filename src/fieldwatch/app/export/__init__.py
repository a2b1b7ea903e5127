"""``fieldwatch export``: a solved run as the files a robot or a map reads.

Formats (one module each):

- ``qgc``: QGroundControl's ``.plan`` (:mod:`.mavlink`);
- ``wpl``: the plain-text MAVLink mission ``QGC WPL 110`` (:mod:`.mavlink`);
- ``nav2``: a Nav2 ``FollowWaypoints`` goal as YAML (:mod:`.nav2`);
- ``rosbag``: a ROS 2 bag of ``nav_msgs/msg/Path`` (:mod:`.rosbag`);
- ``geojson``: the path, geofence, obstacles and basis centres in WGS84 (:mod:`.geojson`);
- ``csv``: ``t, lat, lon[, alt], speed`` of the waypoints (:mod:`.table`).

Every format but ``rosbag`` writes the waypoints of :mod:`.waypoints`, thinned to a
tolerance; ``qgc``, ``wpl``, ``geojson`` and ``csv`` need the site's origin (the
scenario's ``[site]``, or ``origin``). :func:`export_run` checks everything before it
writes, renders every file in memory, then writes each beside its target and renames
it into place: bad input writes nothing, and an interrupted export leaves the old file
or the new one. A team's ``qgc``, ``wpl`` and ``nav2`` are one file per robot
(``NAME-robot1.plan`` …).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

from ...errors import invalid
from ..geo import Site, parse_origin

FORMATS = ("qgc", "wpl", "nav2", "rosbag", "geojson", "csv")
#: formats that write latitudes and longitudes
NEEDS_ORIGIN = frozenset({"qgc", "wpl", "geojson", "csv"})
#: formats written one file per robot of a team
PER_ROBOT = frozenset({"qgc", "wpl", "nav2"})
#: default file name after the run directory's
SUFFIX = {
    "qgc": ".plan",
    "wpl": ".waypoints",
    "nav2": ".nav2.yaml",
    "rosbag": "-bag",
    "geojson": ".geojson",
    "csv": ".waypoints.csv",
}


@dataclass(frozen=True, eq=False)
class Exported:
    """What an export wrote.

    Attributes
    ----------
    files : list of Path
        Files (a bag: its directory) written, absolute.
    plan : Plan
        The waypoints and their figures (:class:`~fieldwatch.app.export.plan.Plan`).
    fmt : str
    """

    files: list[FilePath]
    plan: Any
    fmt: str
    notes: list[str] = field(default_factory=list)

    def summary(self) -> list[str]:
        """Lines for the command line: what was written, the deviation, the time error."""
        plan = self.plan
        lines = [f"wrote {shown(f)}" for f in self.files]
        if self.fmt == "rosbag":
            n = plan.run.solution.t.size
            lines.append(
                f"  {n} poses per robot (the solved samples, not thinned), local frame, "
                f"stamped from t0 = {plan.t0:g}"
            )
        else:
            counts = ", ".join(str(w.count) for w in plan.robots)
            lines.append(
                f"  {counts} waypoints (tolerance {plan.tolerance:g} m): the flown legs within "
                f"{plan.sync_deviation:.4g} m of the plan at every time, {plan.deviation:.4g} m "
                f"of its path; each waypoint reached within {plan.time_error:.3g} s of its time"
            )
        if plan.periodic:
            lines.append(
                f"  periodic: one lap of {plan.period:.6g} s written, flown {plan.laps} "
                f"times (repeat count {plan.laps - 1})"
            )
        return lines + [f"  {n}" for n in self.notes]


def shown(path: FilePath) -> str:
    """A path as a message shows it: relative to the working directory when inside it."""
    rel = os.path.relpath(path)
    return rel if not rel.startswith("..") else str(path)


def default_out(run_dir: str | os.PathLike, fmt: str) -> FilePath:
    """``RUN.plan`` (… see ``SUFFIX``) beside the run directory."""
    d = FilePath(run_dir).resolve()
    return d.with_name(d.name + SUFFIX[fmt])


def _robot_paths(out: FilePath, robots: int, fmt: str) -> list[FilePath]:
    if robots == 1 or fmt not in PER_ROBOT:
        return [out]
    suffix = SUFFIX[fmt]
    name = out.name
    stem = name[: -len(suffix)] if name.endswith(suffix) else out.stem
    tail = suffix if name.endswith(suffix) else out.suffix
    return [out.with_name(f"{stem}-robot{j}{tail}") for j in range(1, robots + 1)]


def _check_target(path: FilePath, fmt: str) -> None:
    """Refuse a target that cannot be written or must not be replaced."""
    parent = path.parent
    if not parent.is_dir():
        raise invalid("--out", f"{str(path)!r}: the directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise invalid("--out", f"{str(path)!r}: the directory {str(parent)!r} is not writable")
    if fmt == "rosbag":
        if os.path.lexists(path) and not _is_bag(path):
            raise invalid(
                "--out",
                f"{str(path)!r} exists and is not a ROS 2 bag directory; it is not replaced",
            )
        return
    if path.is_dir():
        raise invalid("--out", f"{str(path)!r} is a directory; give a file name")


def _is_bag(path: FilePath) -> bool:
    """A directory holding a rosbag2 ``metadata.yaml`` and storage files only."""
    if path.is_symlink() or not path.is_dir():
        return False
    names = os.listdir(path)
    return "metadata.yaml" in names and all(
        n == "metadata.yaml" or n.endswith((".db3", ".mcap", ".db3-shm", ".db3-wal")) for n in names
    )


def write_atomically(path: FilePath, fill: Callable[[FilePath], None]) -> None:
    """``fill(tmp)`` writes a temporary file beside ``path``; it is then renamed into place
    (the umask's permissions), or removed if anything fails."""
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = FilePath(name)
    try:
        fill(tmp)
        mask = os.umask(0o022)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_text(path: FilePath, text: str) -> None:
    write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _write_bag_dir(plan: Any, path: FilePath) -> None:
    from .rosbag import write_bag

    work = FilePath(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        write_bag(plan, work / "bag")
        aside = None
        if os.path.lexists(path):
            aside = work / "old"
            os.rename(path, aside)
        try:
            os.rename(work / "bag", path)
        except BaseException:
            if aside is not None:
                os.rename(aside, path)
            raise
    finally:
        shutil.rmtree(work, ignore_errors=True)


def export_run(
    run_dir: str | os.PathLike,
    fmt: str,
    out: str | os.PathLike | None = None,
    *,
    origin: str | tuple[float, float] | None = None,
    tolerance: float | None = None,
    altitude: float | None = None,
    laps: int | None = None,
) -> Exported:
    """Export a run directory written by ``fieldwatch solve``.

    Parameters
    ----------
    run_dir : path
    fmt : {"qgc", "wpl", "nav2", "rosbag", "geojson", "csv"}
    out : path, optional
        The file (a bag: its directory); default :func:`default_out`.
    origin : "LAT,LON" or (lat, lon), optional
        The site's origin, where the scenario has no ``[site]`` or to override it
        (the scenario's altitude and CRS are kept).
    tolerance : float, optional
        Largest distance of the flown polyline from the plan, metres (default 0.1).
    altitude : float, optional
        Flight height above the ground, metres (missions, GeoJSON, and the CSV's
        ``alt`` column, written only when given; default 10 for missions).
    laps : int, optional
        A periodic run's laps (default: enough to cover its scenario's horizon).

    Raises
    ------
    InputError
        An unknown format, not a run directory, no origin for a format that needs
        one, a tolerance <= 0, a bad output path. Nothing is written then.
    """
    from ..runs import load_run
    from .plan import build_plan

    if fmt not in FORMATS:
        raise invalid("--format", f"must be one of {', '.join(FORMATS)}; got {fmt!r}")
    run = load_run(run_dir)
    site = run.scenario.site
    if origin is not None:
        lat, lon = parse_origin(origin) if isinstance(origin, str) else origin
        site = site.with_origin(lat, lon) if site is not None else Site(lat=lat, lon=lon)
    plan = build_plan(run, site=site, tolerance=tolerance, altitude=altitude, laps=laps)
    if fmt in NEEDS_ORIGIN:
        plan.need_site(fmt)
    target = FilePath(out).resolve() if out is not None else default_out(run_dir, fmt)
    paths = _robot_paths(target, run.robots, fmt)
    for path in paths:
        _check_target(path, fmt)
    if fmt == "rosbag":
        _write_bag_dir(plan, paths[0])
        return Exported(files=paths, plan=plan, fmt=fmt)
    texts = _render(plan, fmt, with_altitude=altitude is not None)
    for path, text in zip(paths, texts, strict=True):
        _write_text(path, text)
    return Exported(files=paths, plan=plan, fmt=fmt)


def _render(plan: Any, fmt: str, with_altitude: bool) -> list[str]:
    """Every file's text, before anything is written."""
    robots = range(len(plan.robots))
    if fmt == "qgc":
        from .mavlink import qgc_text

        return [qgc_text(plan, j) for j in robots]
    if fmt == "wpl":
        from .mavlink import wpl_text

        return [wpl_text(plan, j) for j in robots]
    if fmt == "nav2":
        from .nav2 import nav2_text

        return [nav2_text(plan, j) for j in robots]
    if fmt == "geojson":
        from .geojson import geojson_text

        return [geojson_text(plan)]
    from .table import csv_text

    return [csv_text(plan, with_altitude)]
