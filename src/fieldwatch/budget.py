"""One budget for a whole solve: a deadline every stage checks, and memory refused up front.

A :class:`Budget` is made once from ``--time-limit`` and handed down to every
stage of a solve (building an NLP, IPOPT, solve_bvp, the evaluator's
verification, saving):

- ``deadline`` (``start + limit``): no new work starts after it, and running
  work that can be stopped (IPOPT's iterations, solve_bvp's and the
  evaluator's right-hand sides) is stopped at it;
- ``final`` (``deadline + grace``): answers found before the deadline may
  still be verified (re-costed by the evaluator) until then. The grace is
  ``GRACE_FRACTION · limit + GRACE_SECONDS``; with ``SAVE_SECONDS`` more for
  returning and saving, a solve ends within ``limit + SLACK_FRACTION · limit +
  SLACK_SECONDS`` (:meth:`Budget.slack`).

Work past a deadline raises :class:`OutOfTimeError`; work that would need
more memory than the machine has (:func:`memory_limit`) raises
:class:`TooLargeError` before allocating, with the estimate in its message.
Both are ``RuntimeError``: the command line reports them in one line, exit 1.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

#: the promised slack past the time limit: a solve returns within
#: ``limit · (1 + SLACK_FRACTION) + SLACK_SECONDS``
SLACK_FRACTION = 0.1
SLACK_SECONDS = 5.0
#: of the slack, what is left for returning and saving after verification
SAVE_SECONDS = 2.0
GRACE_FRACTION = SLACK_FRACTION
GRACE_SECONDS = SLACK_SECONDS - SAVE_SECONDS

#: fraction of the machine's memory (or of the address-space limit, if lower)
#: a single computation may plan to use
MEMORY_FRACTION = 0.75


class OutOfTimeError(RuntimeError):
    """A computation was stopped because its budget's deadline passed."""


class TooLargeError(RuntimeError):
    """A computation would need more memory than allowed; refused before allocating.

    Attributes
    ----------
    needed, allowed : float
        Bytes: the estimate, and :func:`memory_limit`.
    """

    def __init__(self, message: str, needed: float = float("nan"), allowed: float = float("nan")):
        super().__init__(message)
        self.needed = needed
        self.allowed = allowed


@dataclass(frozen=True, eq=False)
class Budget:
    """Wall-clock budget of one solve.

    Parameters
    ----------
    limit : float or None
        Seconds from ``start``; None: no limit (every check passes).
    start : float
        ``time.perf_counter()`` when the budget began (default: now).

    Examples
    --------
    ::

        budget = Budget.of(30.0)          # or Budget.of(None); a Budget passes through
        budget.check("building the NLP")  # raises OutOfTimeError past the deadline
        rhs = budget.guard(rhs, "solve_bvp")            # raises inside a callback
        evaluate(problem, path, deadline=budget.final)  # verification: the grace too
    """

    limit: float | None = None
    start: float = field(default_factory=time.perf_counter)

    @classmethod
    def of(cls, time_limit: float | Budget | None) -> Budget:
        """A budget from seconds (starting now) or None; a Budget is returned as it is."""
        if isinstance(time_limit, Budget):
            return time_limit
        return cls(None if time_limit is None else float(time_limit))

    # ----------------------------------------------------------------- times

    @property
    def deadline(self) -> float | None:
        """``time.perf_counter()`` value after which no work starts or continues; None: none."""
        return None if self.limit is None else self.start + self.limit

    @property
    def grace(self) -> float:
        """Seconds after the deadline in which answers already found are still verified."""
        return 0.0 if self.limit is None else GRACE_FRACTION * self.limit + GRACE_SECONDS

    @property
    def final(self) -> float | None:
        """``time.perf_counter()`` value by which verification must end; None: none."""
        return None if self.limit is None else self.start + self.limit + self.grace

    @property
    def slack(self) -> float:
        """Seconds past the limit within which a solve returns (verification and saving)."""
        return 0.0 if self.limit is None else SLACK_FRACTION * self.limit + SLACK_SECONDS

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def left(self, *, final: bool = False) -> float:
        """Seconds until the deadline (or ``final``); ``inf`` without a limit; may be < 0."""
        end = self.final if final else self.deadline
        return float("inf") if end is None else end - time.perf_counter()

    def expired(self, *, final: bool = False) -> bool:
        """Whether the deadline (or ``final``) has passed."""
        return self.left(final=final) <= 0

    # ----------------------------------------------------------------- checks

    def stopped(self, what: str) -> str:
        """``"{what} stopped by the time limit of L s"``: the one wording of a stop."""
        return f"{what} stopped by the time limit of {self.limit:g} s"

    def check(self, what: str, *, final: bool = False) -> None:
        """Raise :class:`OutOfTimeError` if the deadline (or ``final``) has passed."""
        if self.expired(final=final):
            raise OutOfTimeError(self.stopped(what))

    def guard(self, fun: Callable, what: str, *, final: bool = False) -> Callable:
        """``fun``, raising :class:`OutOfTimeError` when called past the deadline.

        For callbacks of integrators (solve_bvp, solve_ivp): they stop within
        one evaluation of the right-hand side.
        """
        return until(fun, self.final if final else self.deadline, lambda: self.stopped(what))


def until(fun: Callable, deadline: float | None, message: Any = "stopped by the time limit"):
    """``fun``, raising :class:`OutOfTimeError` when called after ``deadline`` (perf_counter).

    ``message`` is a string or a callable returning one (built only on a stop).
    """
    if deadline is None:
        return fun

    @functools.wraps(fun)
    def timed(*args, **kwargs):
        if time.perf_counter() > deadline:
            raise OutOfTimeError(message() if callable(message) else message)
        return fun(*args, **kwargs)

    return timed


# --------------------------------------------------------------------------- memory


def machine_memory() -> float:
    """Physical memory in bytes (``SC_PHYS_PAGES · SC_PAGE_SIZE``); inf if unknown."""
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return float("inf")


def memory_limit() -> float:
    """Bytes one computation may plan to use: ``MEMORY_FRACTION`` of the machine's
    memory or of the process's address-space limit (``RLIMIT_AS``), whichever is lower."""
    total = machine_memory()
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft not in (resource.RLIM_INFINITY, -1) and soft > 0:
            total = min(total, float(soft))
    except (ImportError, ValueError, OSError):
        pass
    return MEMORY_FRACTION * total


def gib(nbytes: float) -> str:
    """Bytes as a short human figure: ``"117 GiB"``, ``"1.5 GiB"``, ``"820 MiB"``."""
    if nbytes >= 2**30:
        x = nbytes / 2**30
        return f"{x:.3g} GiB" if x < 1000 else f"{x:,.0f} GiB"
    return f"{nbytes / 2**20:.3g} MiB"


def check_memory(needed: float, what: str, advice: str = "") -> None:
    """Raise :class:`TooLargeError` if ``needed`` bytes exceed :func:`memory_limit`.

    Parameters
    ----------
    needed : float
        Estimated bytes.
    what : str
        What would need them, with its size (``"the collocation NLP (…)"``).
    advice : str
        What to try instead, appended to the message.
    """
    allowed = memory_limit()
    if needed > allowed:
        raise TooLargeError(
            f"{what} would need about {gib(needed)} of memory, more than the {gib(allowed)} "
            f"allowed ({MEMORY_FRACTION:.0%} of this machine's {gib(allowed / MEMORY_FRACTION)}); "
            f"refused before allocating" + (f"; {advice}" if advice else ""),
            needed=needed,
            allowed=allowed,
        )


def is_out_of_memory(exc: BaseException) -> bool:
    """Whether ``exc`` is a failed allocation: MemoryError, or C++'s ``std::bad_alloc``
    as CasADi re-raises it (a RuntimeError of many lines)."""
    return isinstance(exc, MemoryError) or (
        isinstance(exc, RuntimeError) and "bad_alloc" in str(exc)
    )


def out_of_memory(exc: BaseException, what: str) -> TooLargeError:
    """One-line :class:`TooLargeError` for a failed allocation inside ``what``."""
    kind = "std::bad_alloc" if "bad_alloc" in str(exc) else type(exc).__name__
    return TooLargeError(f"{what} ran out of memory ({kind}); try a smaller problem")


def one_line_out_of_memory(what: str) -> Callable:
    """Decorator: a failed allocation inside the function becomes :func:`out_of_memory`."""

    def decorate(fun: Callable) -> Callable:
        @functools.wraps(fun)
        def wrapped(*args, **kwargs):
            try:
                return fun(*args, **kwargs)
            except (MemoryError, RuntimeError) as exc:
                if is_out_of_memory(exc):
                    raise out_of_memory(exc, what) from None
                raise

        return wrapped

    return decorate
