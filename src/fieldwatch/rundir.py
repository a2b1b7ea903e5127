"""Run directories: what may be replaced by a save, checked before any work; the atomic swap.

A run directory is marked by the file ``.fieldwatch-run`` (written by
:meth:`fieldwatch.Solution.save`). One written before the marker existed is
recognised by its files: ``solution.json`` and ``solution.npz``, with nothing
besides the other run files and the figures of ``fieldwatch plot``. A save
replaces a run directory, or an empty directory, as a whole; it never
replaces a file, a directory holding anything else, the current directory or
one of its parents.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import unicodedata
from collections.abc import Callable, Iterable
from pathlib import Path as FilePath

from . import interrupts
from .errors import InputError, invalid

MARKER = ".fieldwatch-run"
MARKER_TEXT = "This directory was written by fieldwatch solve; a new solve may replace it.\n"
RUN_FILES = frozenset({"solution.json", "trajectory.csv", "solution.npz", "scenario.toml"})
FIGURE_FILES = frozenset({"maps.png", "field.png", "diagnostics.png"})
LEGACY_REQUIRED = frozenset({"solution.json", "solution.npz"})

#: characters a save's temporary names add to the run directory's name
TEMP_AFFIX = 16

#: longest scenario name, in UTF-8 bytes (file names are at most 255; a save adds ~20)
MAX_NAME_BYTES = 200


def check_run_name(name: str, param: str = "name") -> str:
    """``name`` if it is a safe single path component, for ``runs/<name>``.

    Raises
    ------
    InputError
        Empty, ``.`` or ``..``, a leading dot, a ``/`` or ``\\``, a NUL or other
        control character, or longer than ``MAX_NAME_BYTES``.
    """
    if not isinstance(name, str) or not name:
        raise invalid(param, f"must be a non-empty string; got {name!r}")
    problem = None
    if name in (".", ".."):
        problem = "must not be '.' or '..'"
    elif name.startswith("."):
        problem = "must not start with '.'"
    elif "/" in name or "\\" in name:
        problem = "must not contain '/' or '\\'"
    elif any(unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp") for c in name):
        problem = "must not contain control characters"
    elif len(name.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        problem = f"must be at most {MAX_NAME_BYTES} bytes long"
    if problem is not None:
        raise invalid(param, f"{problem} (it names the run directory runs/<name>); got {name!r}")
    return name


def is_run_dir(path: str | os.PathLike) -> bool:
    """True for a directory (not a link) with the marker, or a legacy run directory."""
    d = FilePath(path)
    if d.is_symlink() or not d.is_dir():
        return False
    marker = d / MARKER
    if marker.is_file() and not marker.is_symlink():
        return True
    names = set()
    for entry in os.scandir(d):
        if not entry.is_file(follow_symlinks=False):
            return False
        names.add(entry.name)
    return LEGACY_REQUIRED <= names <= RUN_FILES | FIGURE_FILES


def _contains(outer: FilePath, inner: FilePath) -> bool:
    return outer == inner or outer in inner.parents


def _refuse(out: str, why: str) -> InputError:
    return invalid("out", f"{out!r} {why}")


def check_replaceable(target: FilePath, shown: str | None = None) -> None:
    """Refuse (InputError) unless ``target`` is absent, an empty directory or a run directory."""
    shown = str(target) if shown is None else shown
    if not os.path.lexists(target):
        return
    if target.is_symlink() or not target.is_dir():
        raise _refuse(shown, "exists and is not a directory; it is not replaced")
    if is_run_dir(target):
        return
    entries = sorted(os.listdir(target))
    if entries:
        listed = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        raise _refuse(
            shown,
            f"holds files that are not a fieldwatch run ({listed}); it is not replaced: "
            "give a new or empty directory",
        )


def check_output(out: str | os.PathLike, protect: Iterable[str | os.PathLike] = ()) -> FilePath:
    """Resolve and check a run directory to write, before any work; returns the absolute path.

    Parameters
    ----------
    out : path
        ``--out``.
    protect : paths
        Files the command reads (the scenario file): their directories, and
        those directories' parents, are refused.

    Raises
    ------
    InputError
        The path is the current directory or a parent of it, a protected
        directory or a parent of one, an existing file, a directory holding
        anything but a run, or cannot be written (a file in the way, no
        permission, read-only).
    """
    shown = str(out)
    try:
        target = FilePath(out).resolve()
        cwd = FilePath.cwd().resolve()
    except (OSError, ValueError, RuntimeError) as exc:
        raise _refuse(shown, f"is not a usable path: {exc}") from None
    if _contains(target, cwd):
        raise _refuse(shown, "is the current directory or one of its parents; it is not replaced")
    for path in protect:
        home = FilePath(path).resolve().parent
        if _contains(target, home):
            raise _refuse(
                shown, f"would replace {str(home)!r}, which holds the scenario file; give another"
            )
    check_replaceable(target, shown)
    _check_writable(target, shown)
    return target


def _check_writable(target: FilePath, shown: str) -> None:
    """The nearest existing ancestor must be a directory where a folder can be made."""
    base = target.parent
    while not os.path.lexists(base):
        base = base.parent
    if not base.is_dir():
        raise _refuse(shown, f"cannot be created: {str(base)!r} is not a directory")
    try:
        name_max = os.pathconf(base, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    new_parts = target.relative_to(base).parts
    # the save's temporary names add ".", ".old." and 8 characters to the last
    if any(len(os.fsencode(p)) > name_max for p in new_parts) or (
        len(os.fsencode(target.name)) + TEMP_AFFIX > name_max
    ):
        raise _refuse(shown, f"cannot be written: a name is longer than {name_max - TEMP_AFFIX}")
    if os.path.exists(target) and not os.access(target, os.W_OK | os.X_OK):
        raise _refuse(shown, "is a run directory without write permission")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".fieldwatch-probe.", dir=base))
    except OSError as exc:
        raise _refuse(shown, f"cannot be written: {exc.strerror or exc}") from None


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: temporary directories of saves in progress (removed by :func:`remove_temporaries`)
_temporaries: set[FilePath] = set()


def remove_temporaries() -> None:
    """Remove what interrupted saves left (the last line of defence of the CLI)."""
    with interrupts.deferred():
        for tmp in list(_temporaries):
            shutil.rmtree(tmp, ignore_errors=True)
            _temporaries.discard(tmp)


def write_run_dir(target: str | os.PathLike, fill: Callable[[FilePath], None]) -> FilePath:
    """Write a run directory atomically: ``fill(tmp)`` in a fresh folder, then swap it in.

    The folder is made beside the target (``.NAME.XXXX``), marked, given the
    permissions of the umask, and renamed into place. An old run directory
    is first renamed aside, then deleted once the new one is in place; if the
    rename in fails it is put back. Signals are held over the swap and the
    clean-up, so an interrupt leaves either the old run or the new one, and
    no temporary folder.

    Raises
    ------
    InputError
        ``target`` is something other than a run directory or an empty one.
    OSError
        Writing failed (the old run, if any, is left as it was).
    """
    target = FilePath(target).resolve()
    check_replaceable(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp: FilePath | None = None
    try:
        with interrupts.deferred():
            tmp = FilePath(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
            _temporaries.add(tmp)
        os.chmod(tmp, 0o777 & ~_umask())
        (tmp / MARKER).write_text(MARKER_TEXT, encoding="utf-8")
        fill(tmp)
        with interrupts.deferred():
            _swap_in(tmp, target)
            _temporaries.discard(tmp)
            tmp = None
    finally:
        with interrupts.deferred():
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
                _temporaries.discard(tmp)
    return target


def _swap_in(tmp: FilePath, target: FilePath) -> None:
    check_replaceable(target)  # again: it may have changed during the solve
    if not os.path.lexists(target):
        os.rename(tmp, target)
        return
    aside = FilePath(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
    try:
        os.rename(target, aside)  # a directory may replace an empty one
    except BaseException:
        os.rmdir(aside)
        raise
    try:
        os.rename(tmp, target)
    except BaseException:
        os.rename(aside, target)
        raise
    shutil.rmtree(aside, ignore_errors=True)


def replace_file(path: str | os.PathLike, write: Callable[[FilePath], None]) -> FilePath:
    """Write a file whole: ``write(tmp)`` to a uniquely named temporary beside ``path``
    (``.NAME.XXXX.tmp``, keeping NAME's suffix for writers that read it), then renamed
    over it; the temporary is removed if anything fails. Two writers never share a name."""
    path = FilePath(path)
    fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}",
                                dir=path.parent)  # fmt: skip
    os.close(fd)
    tmp = FilePath(name)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with interrupts.deferred():
            tmp.unlink(missing_ok=True)
        raise
    return path


@contextlib.contextmanager
def default_out(default: bool, where: str):
    """Where ``--out`` was not given, an error about it names the default directory
    (``where``, e.g. ``runs/<name>``), not the flag the user did not type."""
    try:
        yield
    except InputError as exc:
        if not default or exc.param not in ("out", "--out"):
            raise
        raise InputError(f"the default directory {exc.detail} ({where}, as no --out was given)",
                         param="default directory") from None  # fmt: skip
