"""Exceptions raised by fieldwatch.

``InputError`` is a ``ValueError``: user code may catch either. The command
line turns it into a one-line message on stderr and exit status 2.
"""

from __future__ import annotations


class InputError(ValueError):
    """A parameter, array or file given to fieldwatch is invalid.

    Parameters
    ----------
    message : str
        The whole message; it names the parameter and the offending value.
    param : str, optional
        The parameter's name (``"Q"``, ``"domain.x"``), when one is at fault.
    detail : str, optional
        The message without the parameter's name, so that a caller that knows
        the parameter under another name (a scenario key) can re-word it.
    """

    def __init__(self, message: str, param: str | None = None, detail: str | None = None):
        super().__init__(message)
        self.param = param
        self.detail = detail if detail is not None else message


def invalid(param: str, detail: str) -> InputError:
    """An ``InputError`` reading ``"{param} {detail}"``."""
    return InputError(f"{param} {detail}", param=param, detail=detail)


class ScenarioError(InputError):
    """A scenario file is malformed: bad TOML, unknown or missing keys, bad values."""


class NonFiniteError(RuntimeError):
    """A computed number overflowed (is infinite or NaN); the message says which.

    A failure of the computation, not bad input: the command line exits with
    status 1. Raised rather than printing or writing a number that is not finite.
    """


class SolverError(RuntimeError):
    """A solver did not reach a verified solution and was asked to raise."""
