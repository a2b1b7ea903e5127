"""The contract every method keeps: what it is given, what it returns, how it says how it went.

A method is a :class:`Method`: a name, a kind (``"solver"``, ``"baseline"`` or
``"periodic"``), a one-line summary, the :class:`Options` fields it reads
(``needs``), what problems it takes (``teams``, and :meth:`Method.accepts`) and a
``run(problem, options)`` that returns a :class:`~fieldwatch.methods.result.Solution`.
The registry (:data:`fieldwatch.methods.REGISTRY`) lists them by name; the command line,
``compare``, ``team-size``, sweeps and the benchmarks read it and ask a method what it
accepts, so a new method is one :class:`Method` given to
:func:`fieldwatch.methods.register` (or named by an entry point in the group
``fieldwatch.methods``); :func:`passing` makes one for an entry point that takes the
options it needs as keywords of the same names.

Every result carries

- a :class:`Status` (``Solution.status``): verified, not converged, not
  verified, or stopped by the time limit;
- its verification's kind (``Solution.verification["kind"]``, one of
  :data:`VERIFICATION_KINDS` or a method's own), read back as a :class:`Verification`;
- its candidates (``diagnostics["candidates"]``) as :class:`CandidateRecord`
  dictionaries with the same fields for every method, so that pictures and
  reports read them without per-method fallbacks.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from enum import IntEnum
from typing import TYPE_CHECKING, Any

from ..budget import Budget
from ..errors import InputError
from ..model.problem import Problem
from .guess import Guess

if TYPE_CHECKING:
    from .result import Solution

#: where a method reports what it is doing: one short line at a time
Progress = Callable[[str], None]


class Status(IntEnum):
    """``Solution.status``: how a solve ended (an integer in ``solution.json``)."""

    #: the answer passed its verification (``success`` is True)
    VERIFIED = 0
    #: no start converged; the result holds the best trajectory found, if any
    NOT_CONVERGED = 1
    #: a trajectory converged or was found, but did not pass verification
    NOT_VERIFIED = 2
    #: the time limit stopped the solve; the result holds the best found so far
    TIME_LIMIT = 3


@dataclass(frozen=True)
class Options:
    """What a caller may set for any method; each method reads the fields it ``needs``.

    Attributes
    ----------
    guess : Guess, optional
        An initial guess in the paper's form (a scenario's ``[guess]``).
    tol : float, optional
        The method's own tolerance (default: the method's).
    max_nodes, initial_nodes : int, optional
        Mesh sizes of a collocation BVP (indirect method and polish).
    time_limit : float or Budget, optional
        Seconds (or a :class:`~fieldwatch.budget.Budget`) for everything from
        the call on, verification included, within the budget's slack.
    verbose : bool
        Print the underlying solver's own log (IPOPT).
    progress : callable, optional
        Receives one line per step of the method.
    seed : int, optional
        Seed of a method's random starts (the gradient method's random loops,
        :func:`fieldwatch.methods.starts.start_library`; auto passes it on);
        default the method's (0). A sweep's seeded starts come through here.
    period_bounds : (float, float), optional
        ``(T_min, T_max)``: the bounds on the period of a periodic method's
        loop (a scenario's ``[horizon] period_min, period_max``).
    """

    guess: Guess | None = None
    tol: float | None = None
    max_nodes: int | None = None
    initial_nodes: int | None = None
    time_limit: float | Budget | None = None
    verbose: bool = False
    progress: Progress | None = None
    seed: int | None = None
    period_bounds: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        bounds = self.period_bounds
        if bounds is not None:
            try:
                lo, hi = (float(b) for b in bounds)
            except (TypeError, ValueError):
                raise InputError(
                    f"period_bounds must be two numbers (T_min, T_max); got {bounds!r}",
                    param="period_bounds",
                ) from None
            if not (0 < lo <= hi < math.inf):
                raise InputError(
                    f"period_bounds must satisfy 0 < T_min <= T_max < inf; got {bounds!r}",
                    param="period_bounds",
                )
            object.__setattr__(self, "period_bounds", (lo, hi))
        seed = self.seed
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise InputError(f"seed must be a whole number >= 0; got {seed!r}", param="seed")
        for key in ("tol", "max_nodes", "initial_nodes", "time_limit"):
            value = getattr(self, key)
            if value is None or isinstance(value, Budget):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise InputError(f"{key} must be a number > 0; got {value!r}", param=key)
        for key in ("max_nodes", "initial_nodes"):
            value = getattr(self, key)
            if value is not None and int(value) != value:
                raise InputError(f"{key} must be an integer; got {value!r}", param=key)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def get(self, key: str, default: Any = None) -> Any:
        """The option, or ``default`` where it was left unset (None)."""
        value = getattr(self, key)
        return default if value is None else value


@dataclass(frozen=True)
class Method:
    """One method behind the contract.

    Attributes
    ----------
    name : str
        As the command line and ``compare`` name it (``--method NAME``).
    kind : {"solver", "baseline", "periodic"}
        A solver searches for an optimum; a baseline is a simple patrol, costed;
        a periodic method finds the loop of least average cost (periodic scenarios).
    summary : str
        One line for ``--help`` and the README.
    needs : tuple of str
        The :class:`Options` fields ``run`` reads; the others are ignored.
    run : callable
        ``run(problem, options) -> Solution``.
    teams : bool
        It plans for a team of robots (``p0`` of shape (m, 2), m > 1) as well as for one.
    refuses : callable, optional
        ``refuses(problem) -> str | None``: a reason it does not take this problem
        beyond the team rule (None: it does).
    """

    name: str
    kind: str
    summary: str
    needs: tuple[str, ...]
    run: Callable[[Problem, Options], Solution]
    teams: bool = False
    refuses: Callable[[Problem], str | None] | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Method {self.name!r}: kind must be one of {', '.join(KINDS)}")
        unknown = set(self.needs) - set(Options.names())
        if unknown:
            raise ValueError(f"Method {self.name!r}: needs unknown options {sorted(unknown)}")

    def accepts(self, problem: Problem) -> str | None:
        """None if this method takes ``problem``, else the reason it does not (one line)."""
        if problem.m > 1 and not self.teams:
            return f"p0 holds {problem.m} robots; method {self.name!r} plans for one robot only"
        return None if self.refuses is None else self.refuses(problem)

    def solve(self, problem: Problem, **options: Any) -> Solution:
        """Run the method on ``problem`` with the given :class:`Options` fields.

        Raises
        ------
        InputError
            An option that no method takes, or a value out of range; a problem the
            method does not accept (:meth:`accepts`: a team given to a method for one
            robot names ``p0``).
        """
        unknown = sorted(set(options) - set(Options.names()))
        if unknown:
            raise InputError(
                f"unknown option {unknown[0]!r} (options: {', '.join(Options.names())})",
                param=unknown[0],
            )
        refused = self.refusal(problem)
        if refused is not None:
            raise refused
        return self.run(problem, Options(**options))

    def refusal(self, problem: Problem) -> InputError | None:
        """The InputError :meth:`solve` raises for ``problem`` (None: it accepts it).

        Its ``param`` is ``"p0"`` for a team given to a method for one robot, else
        ``"method"``.
        """
        reason = self.accepts(problem)
        if reason is None:
            return None
        return InputError(reason, param="p0" if problem.m > 1 and not self.teams else "method")


#: the kinds of method
KINDS = ("solver", "baseline", "periodic")


@dataclass(frozen=True, eq=False)
class Passes:
    """A :class:`Method`'s ``run`` for an entry point that takes the :class:`Options` fields it
    needs as keywords of the same names: ``solve(problem, name=options.get(name, default))``
    for every name of ``needs``, the default from ``defaults`` (else None)."""

    solve: Callable[..., Solution]
    needs: tuple[str, ...]
    defaults: Mapping[str, Any] = field(default_factory=dict)

    def __call__(self, problem: Problem, options: Options) -> Solution:
        kwargs = {name: options.get(name, self.defaults.get(name)) for name in self.needs}
        return self.solve(problem, **kwargs)


def passing(
    solve: Callable[..., Solution],
    *,
    name: str,
    kind: str,
    summary: str,
    needs: tuple[str, ...],
    defaults: Mapping[str, Any] | None = None,
    teams: bool = False,
) -> Method:
    """The :class:`Method` ``name`` whose ``run`` passes the options it ``needs`` to ``solve``
    (:class:`Passes`; an option left unset as ``defaults`` gives it, else None)."""
    run = Passes(solve, needs, dict(defaults or {}))
    return Method(name=name, kind=kind, summary=summary, needs=needs, run=run, teams=teams)


def require_one_robot(problem: Problem, method: str) -> None:
    """Refuse a team in a method's own entry point, for callers that bypass :class:`Method`."""
    if problem.m > 1:
        raise InputError(
            f"p0 holds {problem.m} robots; method {method!r} plans for one robot only",
            param="p0",
        )


# --------------------------------------------------------------------------- verification

#: the kinds of verification fieldwatch's methods give, and what each one establishes
VERIFICATION_KINDS: dict[str, str] = {
    "pmp": "PMP-verified (the necessary conditions (16) solved: BVP or shooting residual, "
    "Hamiltonian drift)",
    "first-order": "first-order (projected gradient of J_Δ ~ 0, Δt refined until J settles)",
    "ipopt": "IPOPT converged (the KKT conditions of the collocation NLP); cost re-checked by "
    "the evaluator",
    "evaluated": "costed by the evaluator (a patrol: no optimality is claimed)",
    "none": "no check passed",
}


@dataclass(frozen=True)
class Verification:
    """A result's verification, typed: what kind of check, its figures, what failed.

    Attributes
    ----------
    kind : str
        One of :data:`VERIFICATION_KINDS`, or a method's own (a plugin's); ``"undeclared"``
        for a result that does not say (a run saved before kinds were recorded).
    figures : dict of str to float
        The check's numbers (residuals, drift, ``‖u(tf)‖``, the evaluator's J...).
    failures : tuple of str
        Why it did not pass, one line each (empty when it did, or did not say).
    """

    kind: str
    figures: dict[str, float]
    failures: tuple[str, ...] = ()

    @property
    def description(self) -> str:
        """What this kind of check establishes, in one line."""
        return VERIFICATION_KINDS.get(self.kind, f"the method's own check ({self.kind})")

    @classmethod
    def of(cls, verification: Mapping[str, Any] | None) -> Verification:
        """The typed view of a ``Solution.verification`` dictionary."""
        v = dict(verification or {})
        figures = {
            k: float(x) for k, x in v.items()
            if isinstance(x, (int, float)) and not isinstance(x, bool)
        }  # fmt: skip
        failures = [*(v.get("failures") or []), *(v.get("bound_failures") or [])]
        return cls(str(v.get("kind", "undeclared")), figures, tuple(map(str, failures)))


# --------------------------------------------------------------------------- candidate records


@dataclass
class CandidateRecord:
    """One start a method tried, as ``diagnostics["candidates"]`` lists it (every method).

    Attributes
    ----------
    start : str
        The start's name (``"stay"``, ``"line-2"``, ``"ellipse"``...).
    outcome : str
        ``"verified"``, ``"converged"`` (not verified), ``"not converged"``,
        ``"failed"`` (an error), ``"screened"`` (costed as a start, not
        descended) or ``"not tried"``.
    cost : float or None
        J of where the start ended (the evaluator's where it re-costed it,
        else the method's own measure); None where it has none.
    verified : bool
        This candidate's answer passed verification.
    seconds : float
        Time spent on it.
    start_cost : float or None
        J of the start itself, where the method costed it.
    iterations : int or None
    end_position : list of float or None
        Where the robot is at tf.
    notes : list of str
        Why it failed or was not tried, or other remarks.
    extra : dict
        Method-specific figures (IPOPT status, horizon, gradient norm...).
    """

    start: str
    outcome: str
    cost: float | None = None
    verified: bool = False
    seconds: float = 0.0
    start_cost: float | None = None
    iterations: int | None = None
    end_position: list[float] | None = None
    notes: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    OUTCOMES = ("verified", "converged", "not converged", "failed", "screened", "not tried")

    def __post_init__(self) -> None:
        if self.outcome not in self.OUTCOMES:
            raise ValueError(f"outcome must be one of {self.OUTCOMES}; got {self.outcome!r}")
        if self.cost is not None and not math.isfinite(self.cost):
            self.cost = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CandidateRecord:
        """A record from ``solution.json``; runs saved before the contract are read too."""
        if "outcome" in d:
            known = {f.name for f in fields(cls)}
            return cls(**{k: v for k, v in d.items() if k in known})
        # before the contract: indirect/gradient named the start "candidate", direct "start"
        start = str(d.get("candidate", d.get("start", "?")))
        verified = bool(d.get("verified"))
        cost = d.get("cost")
        outcome = "verified" if verified else ("converged" if cost is not None else "failed")
        return cls(
            start=start,
            outcome=outcome,
            cost=None if cost is None else float(cost),
            verified=verified,
            seconds=float(d.get("seconds", d.get("time", 0.0)) or 0.0),
            start_cost=d.get("start_cost"),
            iterations=d.get("iterations"),
            end_position=d.get("end_position"),
            notes=list(d.get("failures", [])),
        )


def candidate_record(
    raw: Mapping[str, Any],
    *,
    start_key: str,
    outcome: str,
    seconds_key: str = "seconds",
    notes_key: str = "failures",
) -> dict[str, Any]:
    """A method's own record of one start as a :class:`CandidateRecord` dictionary.

    The common fields are read from ``raw`` (``cost``, ``verified``,
    ``start_cost``, ``iterations``, ``end_position``, the start's name from
    ``start_key``, the time from ``seconds_key``, the notes from
    ``notes_key``); every other key goes to ``extra``.
    """
    known = {start_key, seconds_key, notes_key, "cost", "verified", "start_cost", "iterations",
             "end_position"}  # fmt: skip
    return CandidateRecord(
        start=str(raw[start_key]),
        outcome=outcome,
        cost=None if raw.get("cost") is None else float(raw["cost"]),
        verified=bool(raw.get("verified")),
        seconds=float(raw.get(seconds_key) or 0.0),
        start_cost=raw.get("start_cost"),
        iterations=raw.get("iterations"),
        end_position=raw.get("end_position"),
        notes=list(raw.get(notes_key) or []),
        extra={k: v for k, v in raw.items() if k not in known},
    ).as_dict()


def candidate_records(diagnostics: Mapping[str, Any] | None) -> list[CandidateRecord]:
    """The candidates of a result's diagnostics, typed (old runs' records included)."""
    return [CandidateRecord.from_dict(r) for r in (diagnostics or {}).get("candidates", [])]
