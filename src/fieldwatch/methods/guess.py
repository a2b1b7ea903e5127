"""An initial guess in the paper's form: constant states, or an ellipse for the path.

The paper starts its solver from such guesses (case C's is an ellipse,
Section IV); a scenario file may carry one (``[guess]``), and the indirect
method (:mod:`fieldwatch.methods.indirect`) starts from it when given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class Ellipse:
    """Guess path ``p(t) = centre + radii ⊙ (cos(ωt + φ), sin(ωt + φ))`` (case C's guess)."""

    centre: np.ndarray
    radii: np.ndarray
    omega: float = 1.0
    phase: float = 0.0

    def __call__(self, t: np.ndarray) -> np.ndarray:
        a = self.omega * np.asarray(t, dtype=float)[..., None] + self.phase
        return self.centre + self.radii * np.concatenate([np.cos(a), np.sin(a)], axis=-1)

    def velocity(self, t: np.ndarray) -> np.ndarray:
        a = self.omega * np.asarray(t, dtype=float)[..., None] + self.phase
        return self.omega * self.radii * np.concatenate([-np.sin(a), np.cos(a)], axis=-1)


@dataclass(frozen=True, eq=False)
class Guess:
    """An initial guess for the indirect solver (the paper's guesses are of this form).

    Each entry is constant over time except ``p``, which may be an
    :class:`Ellipse`. Entries left as None are for the solver to choose.

    Attributes
    ----------
    p : ndarray, shape (2,), or Ellipse
    lam : ndarray, shape (2,), optional
    Sigma, Lam : ndarray, shape (n, n), optional
    """

    p: Any
    lam: np.ndarray | None = None
    Sigma: np.ndarray | None = None
    Lam: np.ndarray | None = None

    def position(self, t: np.ndarray) -> np.ndarray:
        """Guessed positions at times ``t``, shape (N,) -> (N, 2)."""
        t = np.asarray(t, dtype=float)
        if isinstance(self.p, Ellipse):
            return self.p(t)
        return np.broadcast_to(self.p, t.shape + (2,)).copy()
