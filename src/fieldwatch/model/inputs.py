"""Values from a user, as the model takes them: finite numbers, arrays, vectors, matrices.

Each conversion raises :func:`~fieldwatch.errors.invalid` naming the parameter and the value
(a bool, a string, NaN, inf, a ragged list, a wrong shape, a matrix that is not symmetric
positive definite). :mod:`fieldwatch.model.problem` and :mod:`fieldwatch.model.site` build on
them; neither imports the other for them.
"""

from __future__ import annotations

from numbers import Real
from typing import Any

import numpy as np

from ..errors import invalid


def is_number(v: Any) -> bool:
    return isinstance(v, (Real, np.number)) and not isinstance(v, (bool, np.bool_))


def as_float(value: Any, param: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """A finite real number (not a bool or a string), optionally > 0 or >= 0."""
    if not is_number(value):
        raise invalid(param, f"must be a number; got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # an int beyond float range
        v = np.inf
    if not np.isfinite(v):
        raise invalid(param, f"must be finite; got {value!r}")
    if positive and not v > 0:
        raise invalid(param, f"must be > 0; got {value!r}")
    if nonneg and not v >= 0:
        raise invalid(param, f"must be >= 0; got {value!r}")
    return v


#: a message shows a value in full up to this many numbers, else its shape and its ends
SHOWN_NUMBERS = 12


def brief(value: Any) -> str:
    """``value`` as an error message shows it: in full when small, else its shape and its
    first and last entries (a 2,001-sample path is not printed whole)."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        a = None
    if a is None or a.dtype.kind not in "iuf":  # not numbers: as Python shows it, cut short
        text = repr(value)
        return text if len(text) <= 200 else text[:200] + " ..."
    a = a.astype(float)
    if a.size <= SHOWN_NUMBERS:
        return str(a.tolist())
    body = np.array2string(a, threshold=SHOWN_NUMBERS, edgeitems=2, separator=", ")
    return f"an array of shape {a.shape}: " + " ".join(body.split())


def as_array(value: Any, param: str) -> np.ndarray:
    """A finite float array from nested lists or an ndarray of numbers."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise invalid(param, f"must hold numbers; got an array of dtype {value.dtype}")
        a = value.astype(float)
    else:
        _check_nested_numbers(value, param)
        try:
            a = np.array(value, dtype=float)
        except OverflowError:  # an int beyond float range
            raise invalid(param, f"must be finite; got {brief(value)}") from None
        except (TypeError, ValueError):
            raise invalid(
                param, f"must be a rectangular array of numbers; got {brief(value)}"
            ) from None
    if not np.all(np.isfinite(a)):
        if a.size <= SHOWN_NUMBERS:
            raise invalid(param, f"must be finite; got {brief(a)}")
        where = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        raise invalid(param, f"must be finite; entry {list(where)} is {a[where]} ({brief(a)})")
    return a


def _check_nested_numbers(value: Any, param: str) -> None:
    if isinstance(value, (list, tuple)):
        for v in value:
            _check_nested_numbers(v, param)
    elif isinstance(value, np.ndarray):  # e.g. a list of position arrays
        if value.dtype.kind not in "iuf":
            raise invalid(param, f"must hold only numbers; got {brief(value)}")
    elif not is_number(value):
        raise invalid(param, f"must hold only numbers; got {value!r}")


def as_vector(value: Any, size: int, param: str) -> np.ndarray:
    """A finite vector of the given size."""
    a = as_array(value, param)
    if a.shape != (size,):
        raise invalid(param, f"must have shape ({size},); got shape {a.shape} ({brief(a)})")
    return a


def as_matrix(value: Any, n: int, param: str, *, spd: bool = False) -> np.ndarray:
    """An (n, n) matrix; a scalar ``s`` broadcasts to ``s·I``.

    With ``spd=True`` the matrix must be symmetric (to 1e-10 relative) and
    positive definite; it is then returned exactly symmetric.
    """
    a = as_array(value, param)
    if a.ndim == 0:
        a = float(a) * np.eye(n)
    if a.shape != (n, n):
        raise invalid(param, f"must be a scalar or have shape ({n}, {n}); got shape {a.shape}")
    if spd:
        scale = max(float(np.max(np.abs(a))), np.finfo(float).tiny)
        asym = float(np.max(np.abs(a - a.T)))
        if asym > 1e-10 * scale:
            raise invalid(
                param,
                f"must be symmetric positive definite; it is not symmetric "
                f"(max |{param} - {param}ᵀ| = {asym:.3g}): {brief(a)}",
            )
        a = 0.5 * a + 0.5 * a.T  # not 0.5 (a + aᵀ), which overflows near the float limit
        eigmin = float(np.linalg.eigvalsh(a)[0])
        if not eigmin > 0:
            raise invalid(
                param,
                f"must be symmetric positive definite; its smallest eigenvalue is "
                f"{eigmin:.6g}: {brief(a)}",
            )
    return a
