"""Tables of numbers from CSV files, with one-line errors naming the file and the line.

Shared by the trajectory reader (``t,x,y[,ux,uy]``, :func:`read_trajectory_csv`)
and the readings reader (``t,x,y,reading``, a team's with a ``robot`` column,
:func:`read_readings_csv`). The
first non-blank row is the header; a UTF-8 byte-order mark before it is
skipped; blank rows are ignored, and so are columns not asked for.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence

import numpy as np

from ..errors import InputError, invalid
from ..model.kalman import MAX_ROBOT, Readings
from ..model.trajectory import check_times

#: the header of a readings file (``fieldwatch estimate``)
READINGS_COLUMNS = ("t", "x", "y", "reading")
#: the header of a team's readings file: which robot (1 … m) took each reading
TEAM_READINGS_COLUMNS = ("t", "robot", "x", "y", "reading")


def read_columns(
    path,
    param: str,
    required: Sequence[str],
    together: Sequence[str] = (),
) -> dict[str, np.ndarray]:
    """The named columns of a CSV file, as finite floats.

    Parameters
    ----------
    path : path-like
    param : str
        What the file is (``"trajectory"``, ``"readings"``): the errors' parameter.
    required : sequence of str
        Columns that must be in the header.
    together : sequence of str
        Optional columns that come all together or not at all (``ux, uy``).

    Returns
    -------
    dict
        Column name -> ndarray of shape (rows,), for ``required`` and, when
        present, ``together``.

    Raises
    ------
    InputError
        The file is missing, unreadable or not CSV (a field beyond the csv
        module's size limit, a NUL byte); the header lacks a column, names one
        twice, or has only some of ``together``; a row has the wrong number of
        values, or a value is not a finite number.
    """
    name = str(path)
    rows: list[list[str]] = []
    lines: list[int] = []  # file line of each row (its last line, for a quoted newline)
    try:
        # utf-8-sig: a byte-order mark (spreadsheets write one) is not part of the first name
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            try:
                for row in reader:
                    if any(cell.strip() for cell in row):
                        rows.append(row)
                        lines.append(reader.line_num)
            except csv.Error as exc:
                raise invalid(param, f"{name!r} line {reader.line_num}: not CSV: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise invalid(param, f"cannot read {name!r}: {exc}") from None
    want = ",".join(required)
    if not rows:
        raise invalid(param, f"{name!r} is empty; expected a header {want}")
    header = [h.strip() for h in rows[0]]
    seen: set[str] = set()
    for h in header:
        if h and h in seen:
            raise invalid(param, f"{name!r}: column {h!r} appears twice in the header {header}")
        seen.add(h)
    missing = [c for c in required if c not in header]
    if missing:
        raise invalid(
            param,
            f"{name!r} must have columns {want}; missing {','.join(missing)} in header {header}",
        )
    present = [c for c in together if c in header]
    if present and len(present) != len(together):
        absent = [c for c in together if c not in header]
        raise invalid(
            param,
            f"{name!r}: columns {','.join(together)} go together; the header has "
            f"{','.join(present)} without {','.join(absent)}",
        )
    cols = list(required) + present
    idx = [header.index(c) for c in cols]
    data = np.empty((len(rows) - 1, len(cols)))
    for r, row in enumerate(rows[1:]):
        line = lines[r + 1]
        if len(row) != len(header):
            raise invalid(
                param, f"{name!r} line {line} has {len(row)} values; the header has {len(header)}"
            )
        for c, k in enumerate(idx):
            try:
                v = float(row[k])
            except ValueError:
                raise invalid(
                    param,
                    f"{name!r} line {line}, column {cols[c]}: {_short(row[k])} is not a number",
                ) from None
            if not np.isfinite(v):
                raise invalid(
                    param, f"{name!r} line {line}, column {cols[c]}: {_short(row[k])} is not finite"
                )
            data[r, c] = v
    return {c: data[:, j] for j, c in enumerate(cols)}


def _short(cell: str, limit: int = 40) -> str:
    """A cell for a message: quoted, cut to ``limit`` characters."""
    return (
        repr(cell) if len(cell) <= limit else repr(cell[:limit]) + f"... ({len(cell)} characters)"
    )


def _team_size(path) -> int:
    """Robots in a trajectory file: m for a header with ``x1, y1, …, xm, ym``, else 1."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            for row in csv.reader(fh):
                if any(cell.strip() for cell in row):
                    header = {h.strip() for h in row}
                    break
            else:
                return 1
    except (OSError, UnicodeDecodeError, csv.Error):
        return 1  # read_columns words the error
    if "x" in header or "x1" not in header:
        return 1
    m = 1
    while f"x{m + 1}" in header or f"y{m + 1}" in header:
        m += 1
    return m


def read_trajectory_csv(path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Samples from a CSV file with header ``t,x,y`` (and optionally ``ux,uy``).

    Other columns (``trace_MSigma`` in a solver's ``trajectory.csv``) are
    ignored. Returns ``t`` (N,), ``p`` (N, 2) and ``u`` (N, 2) or None.

    A team of m robots has the header ``t,x1,y1,…,xm,ym`` (and optionally
    ``ux1,uy1,…,uxm,uym``, all together), as a team's ``trajectory.csv``; then
    ``p`` and ``u`` have shape (N, m, 2).

    Raises
    ------
    InputError
        The file is missing or unreadable, lacks a column or names one twice,
        has ``ux`` without ``uy`` (or the reverse), holds a value that is not a
        finite number, or its times are not strictly increasing (see
        :func:`fieldwatch.app.csv_io.read_columns`).
    """
    name = str(path)
    m = _team_size(path)
    if m > 1:
        pos = [f"{c}{j}" for j in range(1, m + 1) for c in ("x", "y")]
        vel = [f"{c}{j}" for j in range(1, m + 1) for c in ("ux", "uy")]
        cols = read_columns(path, "trajectory", ("t", *pos), together=vel)
    else:
        cols = read_columns(path, "trajectory", ("t", "x", "y"), together=("ux", "uy"))
    t = cols["t"]
    if t.size < 2:
        raise invalid("trajectory", f"{name!r} needs at least 2 rows; it has {t.size}")
    try:
        check_times(t)
    except InputError as exc:
        raise invalid("trajectory", f"{name!r}: column t {exc.detail}") from None
    if m > 1:
        p = np.column_stack([cols[c] for c in pos]).reshape(t.size, m, 2)
        u = np.column_stack([cols[c] for c in vel]).reshape(t.size, m, 2) if "ux1" in cols else None
        return t, p, u
    p = np.column_stack([cols["x"], cols["y"]])
    u = np.column_stack([cols["ux"], cols["uy"]]) if "ux" in cols else None
    return t, p, u


def read_readings_csv(path) -> Readings:
    """Readings from a CSV file with header ``t,x,y,reading`` (a team's: and ``robot``).

    One row per reading: time, robot position ``(x, y)``, sensor value. A
    team's file has a ``robot`` column, the robot (1 … m) that took the
    reading; its rows are in time order, at most one per robot at a time (the
    readings of one time are one update of the filter). Without a ``robot``
    column every reading is robot 1's, and times are strictly increasing, as
    before teams. Other columns are ignored.

    Raises
    ------
    InputError
        The file is missing or unreadable, lacks a column or names one twice,
        holds a value that is not a finite number, its times are not strictly
        increasing (a team's: not in order, or a robot twice at one time), or
        a robot number is not a whole number >= 1 (see
        :func:`fieldwatch.app.csv_io.read_columns`).
    """
    name = str(path)
    cols = read_columns(path, "readings", READINGS_COLUMNS, together=("robot",))
    data = np.column_stack([cols[c] for c in READINGS_COLUMNS])
    if data.shape[0] < 1:
        raise invalid("readings", f"{name!r} has a header but no readings")
    t = data[:, 0]
    robot = cols.get("robot")
    if robot is not None:
        bad = np.flatnonzero((robot != np.round(robot)) | (robot < 1) | (robot > MAX_ROBOT))
        if bad.size:
            k = int(bad[0])
            raise invalid(
                "readings",
                f"{name!r}: column robot must hold robot numbers 1, 2, ...; line {k + 2} has "
                f"{robot[k]:g}",
            )
    late = np.diff(t) < 0 if robot is not None else np.diff(t) <= 0
    bad = np.flatnonzero(late)
    if bad.size:
        k = int(bad[0])
        order = "in time order" if robot is not None else "strictly increasing"
        raise invalid(
            "readings",
            f"{name!r}: times must be {order}; line {k + 3} has t = "
            f"{data[k + 1, 0]} after t = {data[k, 0]}",
        )
    if robot is not None:
        order = np.lexsort((robot, t))
        twice = np.flatnonzero((np.diff(t[order]) == 0) & (np.diff(robot[order]) == 0))
        if twice.size:
            a, b = sorted(order[twice[0] : twice[0] + 2])
            raise invalid(
                "readings",
                f"{name!r}: robot {robot[a]:g} has two readings at t = {t[a]} "
                f"(lines {a + 2}, {b + 2}); one reading per robot at a time",
            )
    return Readings(t=t, p=data[:, 1:3], y=data[:, 3], robot=robot)


def write_readings_csv(path, readings: Readings) -> None:
    """Write readings as CSV with header ``t,x,y,reading`` (full precision); a team's
    (readings with robot numbers) as ``t,robot,x,y,reading``."""
    if readings.robot is None:
        data = np.column_stack([readings.t, readings.p, readings.y])
        header, fmt = READINGS_COLUMNS, "%.17g"
    else:
        data = np.column_stack([readings.t, readings.robot, readings.p, readings.y])
        header, fmt = TEAM_READINGS_COLUMNS, ["%.17g", "%d", "%.17g", "%.17g", "%.17g"]
    np.savetxt(path, data, delimiter=",", header=",".join(header), comments="", fmt=fmt)
