"""The figure files of a run directory: ``maps.png``, ``field.png``, ``diagnostics.png``."""

from __future__ import annotations

import os
from pathlib import Path as FilePath
from typing import Any

from ...errors import invalid
from ..runs import Run
from .diagnostics import plot_diagnostics
from .field import plot_field
from .maps import plot_uncertainty_panels

#: file names written by :func:`write_figures`
FIGURE_FILES = {"maps": "maps.png", "field": "field.png", "diagnostics": "diagnostics.png"}
WHAT_CHOICES = ("maps", "field", "diagnostics", "all")


def write_figures(
    run: Run,
    out_dir: str | os.PathLike,
    what: str = "all",
    *,
    times: Any = None,
    field_at: Any = None,
    seed: int = 0,
    dpi: int = 100,
) -> list[FilePath]:
    """Write ``maps.png``, ``field.png`` and/or ``diagnostics.png`` into ``out_dir``.

    Parameters
    ----------
    run : Run
    out_dir : path
    what : {"maps", "field", "diagnostics", "all"}
    times : array_like, optional
        Times of the uncertainty maps (default the scenario's plot times).
    field_at : array_like, optional
        Times of the field panels (default ``times`` if given, else :func:`field_times`).
    seed : int
        Seed of the field realisation.
    dpi : int

    Returns
    -------
    list of pathlib.Path
    """
    if what not in WHAT_CHOICES:
        raise invalid("what", f"must be one of {list(WHAT_CHOICES)}; got {what!r}")
    kinds = list(FIGURE_FILES) if what == "all" else [what]
    out = FilePath(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise invalid("out", f"cannot create {str(out)!r}: {exc}") from None
    field_at = times if field_at is None else field_at
    makers = {
        "maps": lambda: plot_uncertainty_panels(run, times),
        "field": lambda: plot_field(run, field_at, seed=seed),
        "diagnostics": lambda: plot_diagnostics(run),
    }
    files = []
    for kind in kinds:
        fig = makers[kind]()
        path = out / FIGURE_FILES[kind]
        fig.savefig(path, dpi=dpi)
        files.append(path)
    return files
