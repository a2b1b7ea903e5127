"""Tables of numbers from CSV files, with one-line errors naming the file and the line.

Shared by the trajectory reader (``t,x,y[,ux,uy]``, :mod:`fieldwatch.trajectory`)
and the readings reader (``t,x,y,reading``, :mod:`fieldwatch.kalman`). The
first non-blank row is the header; a UTF-8 byte-order mark before it is
skipped; blank rows are ignored, and so are columns not asked for.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence

import numpy as np

from .errors import invalid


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
