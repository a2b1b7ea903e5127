"""Methods: one module per method, each behind the contract of :mod:`.contract`.

Solvers:

- :mod:`.auto`: gradient for the basin, indirect to polish (the default)
- :mod:`.gradient`: L-BFGS on the controls, adjoint gradient in JAX (any size)
- :mod:`.direct`: Radau collocation NLP (CasADi + IPOPT)
- :mod:`.indirect`: the necessary conditions (16) as a BVP (``scipy.integrate.solve_bvp``)

Baselines (:mod:`.baselines`): simple patrols, costed exactly; by name through
:mod:`.patrols`, which on a site with obstacles takes their routed versions (:mod:`.routes`).

Periodic (kind ``"periodic"``, for periodic scenarios): :mod:`.periodic_gradient`,
the loop of least average cost by gradient descent on the periodic problem,
polished by Newton on (16) with periodic boundary conditions (:mod:`.periodic`).

Also here: :mod:`.contract` (what a method is given and returns), :mod:`.result` (the
result type), :mod:`.verify` (verification shared by every method), :mod:`.starts`,
:mod:`.paths` and :mod:`.guess` (starting paths), :mod:`.gradient_cost` (the gradient
method's discrete cost and adjoint), :mod:`.collocation` (the direct method's NLP),
:mod:`.shooting` (multiple shooting of (16)), :mod:`.turnpike` (long horizons through
their turnpike), :mod:`.obstacles` (a site's keep-out regions in the solvers), :mod:`.tours`
(the shortest closed tour).

:data:`REGISTRY` names every method and the module that defines it; a
module is imported only when one of its methods is first used (JAX and
CasADi take a second or two to load). A method from elsewhere joins it with one call,
:func:`register`, or by an entry point in the group ``fieldwatch.methods`` (the way
pytest and Dask find plugins) naming a :class:`Method`, which is loaded when the registry
is first listed or the name first looked up.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Iterator, Mapping
from typing import Any

from ..errors import InputError
from ..model.problem import Problem
from .contract import CandidateRecord, Method, Options, Progress, Status, Verification
from .result import Solution

__all__ = [
    "REGISTRY",
    "CandidateRecord",
    "Method",
    "Options",
    "Progress",
    "Solution",
    "Status",
    "Verification",
    "accepted",
    "baseline_names",
    "get_method",
    "register",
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
    "stay": (".patrols", "baseline"),
    "best-spot": (".patrols", "baseline"),
    "loop": (".patrols", "baseline"),
    "lawnmower": (".patrols", "baseline"),
    "greedy": (".patrols", "baseline"),
    "random-loops": (".patrols", "baseline"),
}


#: the entry-point group of methods from other packages
ENTRY_POINT_GROUP = "fieldwatch.methods"


class _Registry(Mapping[str, Method]):
    """``{name: Method}``, importing a method's module when it is first looked up.

    Built-in methods first (:data:`_ENTRIES`), then those given to :func:`register`, then
    those of entry points (loaded once, on the first listing or unknown name).
    """

    def __init__(self) -> None:
        self._added: dict[str, Method] = {}
        self._plugins_loaded = False

    def _load_plugins(self) -> None:
        if self._plugins_loaded:
            return
        self._plugins_loaded = True
        for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            if entry.name in _ENTRIES or entry.name in self._added:
                continue  # a built-in or registered name is never replaced by a plugin
            method = entry.load()
            if not isinstance(method, Method) or method.name != entry.name:
                raise RuntimeError(
                    f"entry point {entry.name!r} = {entry.value} in {ENTRY_POINT_GROUP!r} must "
                    f"name a fieldwatch Method called {entry.name!r}"
                )
            self._added[entry.name] = method

    def add(self, method: Method, replace: bool = False) -> None:
        if not isinstance(method, Method):
            raise TypeError(f"register takes a fieldwatch Method; got {type(method).__name__}")
        taken = method.name in _ENTRIES or (method.name in self._added and not replace)
        if taken:
            raise ValueError(f"a method named {method.name!r} is registered already")
        self._added[method.name] = method

    def __getitem__(self, name: str) -> Method:
        if name in _ENTRIES:
            module, kind = _ENTRIES[name]
            method = importlib.import_module(module, __name__).METHODS[name]
            if method.name != name or method.kind != kind:
                raise RuntimeError(f"registry entry {name!r} does not match {module}.METHODS")
            return method
        if name not in self._added:
            self._load_plugins()
        return self._added[name]

    def __iter__(self) -> Iterator[str]:
        self._load_plugins()
        return iter([*_ENTRIES, *self._added])

    def __len__(self) -> int:
        self._load_plugins()
        return len(_ENTRIES) + len(self._added)

    def __contains__(self, name: object) -> bool:
        if name in _ENTRIES or name in self._added:
            return True
        self._load_plugins()
        return name in self._added

    def kind(self, name: str) -> str:
        """``"solver"``, ``"baseline"`` or ``"periodic"`` (a built-in's without importing it)."""
        return _ENTRIES[name][1] if name in _ENTRIES else self[name].kind

    def accepting(self, problem: Problem, kind: str | None = None) -> tuple[str, ...]:
        """The methods (of ``kind``, if given) that take ``problem``, in listing order."""
        return tuple(
            n for n in self
            if (kind is None or self.kind(n) == kind) and self[n].accepts(problem) is None
        )  # fmt: skip


#: every method by name
REGISTRY = _Registry()


def register(method: Method, *, replace: bool = False) -> Method:
    """Add a method to :data:`REGISTRY` (for this process); returns it.

    Raises
    ------
    ValueError
        The name is a built-in method's, or registered already (unless ``replace``).
    TypeError
        ``method`` is not a :class:`Method`.
    """
    REGISTRY.add(method, replace=replace)
    return method


def solver_names() -> tuple[str, ...]:
    """The solvers, default first (the choices of ``--method``)."""
    return tuple(n for n in REGISTRY if REGISTRY.kind(n) == "solver")


def baseline_names() -> tuple[str, ...]:
    """The baseline patrols, in the order reports list them."""
    return tuple(n for n in REGISTRY if REGISTRY.kind(n) == "baseline")



def get_method(name: str) -> Method:
    """The method of that name.

    Raises
    ------
    InputError
        No such method (the message lists them).
    """
    if name not in REGISTRY:
        raise InputError(
            f"method must be one of {list(REGISTRY)}; got {name!r}", param="method"
        )
    return REGISTRY[name]


def accepted(problem: Problem, method: str) -> Method:
    """The named method, if it accepts ``problem``.

    Raises
    ------
    InputError
        Unknown method; or it does not accept the problem (the message gives its reason
        and the methods that do take it).
    """
    chosen = get_method(method)
    refused = chosen.refusal(problem)
    if refused is not None:
        takers = ", ".join(REGISTRY.accepting(problem))
        raise InputError(f"{refused}. Methods that take it: {takers}", param=refused.param)
    return chosen


def solve(problem: Problem, method: str = "auto", **options: Any) -> Solution:
    """Solve ``problem`` with the named method; ``options`` are :class:`Options` fields.

    Raises
    ------
    InputError
        Unknown method or option, an option out of range, or a problem the method does
        not accept (:meth:`Method.accepts`), before any work.
    """
    return accepted(problem, method).solve(problem, **options)
