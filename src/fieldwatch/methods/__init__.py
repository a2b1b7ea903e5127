"""Methods: one module per method, each behind the contract of :mod:`.contract`.

Solvers:

- :mod:`.auto`: gradient for the basin, indirect to polish (the default)
- :mod:`.gradient`: L-BFGS on the controls, adjoint gradient in JAX (any size)
- :mod:`.direct`: Radau collocation NLP (CasADi + IPOPT)
- :mod:`.indirect`: the necessary conditions (16) as a BVP (``scipy.integrate.solve_bvp``)

Baselines (:mod:`.baselines`): simple patrols, costed exactly.

Periodic (kind ``"periodic"``, for periodic scenarios): :mod:`.periodic_gradient`,
the loop of least average cost by gradient descent on the periodic problem,
polished by Newton on (16) with periodic boundary conditions (:mod:`.periodic`).

Also here: :mod:`.periodic` (the periodic loop of least average cost),
:mod:`.verify` (verification shared by every method), :mod:`.starts` and
:mod:`.guess` (starting paths), :mod:`.result` (the result type).

:data:`REGISTRY` names every method and the module that defines it; a
module is imported only when one of its methods is first used (JAX and
CasADi take a second or two to load).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import Any

from ..errors import InputError
from ..model.problem import Problem
from .contract import CandidateRecord, Method, Options, Progress, Status
from .result import Solution

__all__ = [
    "REGISTRY",
    "CandidateRecord",
    "Method",
    "Options",
    "Progress",
    "Solution",
    "Status",
    "baseline_names",
    "get_method",
    "solve",
    "solver_names",
]

#: every method: name -> (module defining it in ``METHODS``, kind); the order of listings
_ENTRIES: dict[str, tuple[str, str]] = {
    "auto": (".auto", "solver"),
    "gradient": (".gradient", "solver"),
    "direct": (".direct", "solver"),
    "indirect": (".indirect", "solver"),
    "periodic": (".periodic_gradient", "periodic"),
    "stay": (".baselines", "baseline"),
    "best-spot": (".baselines", "baseline"),
    "loop": (".baselines", "baseline"),
    "lawnmower": (".baselines", "baseline"),
    "greedy": (".baselines", "baseline"),
    "random-loops": (".baselines", "baseline"),
}


class _Registry(Mapping[str, Method]):
    """``{name: Method}``, importing a method's module when it is first looked up."""

    def __getitem__(self, name: str) -> Method:
        if name not in _ENTRIES:
            raise KeyError(name)
        module, kind = _ENTRIES[name]
        method = importlib.import_module(module, __name__).METHODS[name]
        if method.name != name or method.kind != kind:
            raise RuntimeError(f"registry entry {name!r} does not match {module}.METHODS")
        return method

    def __iter__(self) -> Iterator[str]:
        return iter(_ENTRIES)

    def __len__(self) -> int:
        return len(_ENTRIES)

    def kind(self, name: str) -> str:
        """``"solver"``, ``"baseline"`` or ``"periodic"``, without importing the module."""
        return _ENTRIES[name][1]


#: every method by name
REGISTRY = _Registry()


def solver_names() -> tuple[str, ...]:
    """The solvers, default first (the choices of ``--method``)."""
    return tuple(n for n in REGISTRY if REGISTRY.kind(n) == "solver")


def baseline_names() -> tuple[str, ...]:
    """The baseline patrols, in the order reports list them."""
    return tuple(n for n in REGISTRY if REGISTRY.kind(n) == "baseline")


#: the solver methods (``--method``), default first
METHODS = solver_names()


def get_method(name: str) -> Method:
    """The method of that name.

    Raises
    ------
    InputError
        No such method (the message lists them).
    """
    if name not in _ENTRIES:
        raise InputError(
            f"method must be one of {list(REGISTRY)}; got {name!r}", param="method"
        )
    return REGISTRY[name]


def solve(problem: Problem, method: str = "auto", **options: Any) -> Solution:
    """Solve ``problem`` with the named method; ``options`` are :class:`Options` fields.

    Raises
    ------
    InputError
        Unknown method or option, or an option out of range (before any work).
    """
    return get_method(method).solve(problem, **options)
