"""The ``fieldwatch`` command line.

Exit status: 0 on success, 1 when a solver found no verified solution (``solve``
still writes its best-found trajectory when the evaluator re-costed one), 2 on
bad input (with a one-line message on stderr, never a traceback), 130 and 143
on SIGINT and SIGTERM.

- :mod:`.parser`: the arguments (argparse and the standard library only, so that
  ``fieldwatch --help`` answers at once);
- :mod:`.commands`: one handler per subcommand, importing what it needs when it runs;
- :mod:`.report`: progress on stderr and ``solve``'s summary and verification.

None of them imports NumPy, SciPy or the methods at import time (a test checks).
"""

from __future__ import annotations

import signal
import sys
import warnings
from collections.abc import Sequence

from ... import interrupts
from ...errors import InputError
from ...rundir import remove_temporaries
from .commands import HANDLERS, json_text
from .parser import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    FLAGS,
    build_parser,
    cli_words,
    error_words,
)
from .report import (
    _ITERATION,
    ITERATION_LINE_EVERY,
    OPTIMA_SHOWN,
    STARTS_SHOWN,
    ProgressPrinter,
    optima_lines,
    periodic_lines,
    solve_summary,
    verification_kind,
)

#: the names tests and scripts imported from the single-module command line
_json = json_text
_ProgressPrinter = ProgressPrinter

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_FAILED",
    "EXIT_OK",
    "FLAGS",
    "HANDLERS",
    "ITERATION_LINE_EVERY",
    "OPTIMA_SHOWN",
    "STARTS_SHOWN",
    "ProgressPrinter",
    "build_parser",
    "cli_words",
    "entry",
    "error_words",
    "json_text",
    "main",
    "optima_lines",
    "periodic_lines",
    "solve_summary",
    "verification_kind",
    "_ITERATION",
]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    SIGINT and SIGTERM end any command with 130 and 143 (``128 + signum``) and
    one line, also while a command imports its numerics or runs inside IPOPT
    (:mod:`fieldwatch.interrupts`); what an interrupted save had written is removed.
    """
    with interrupts.handling(), warnings.catch_warnings():
        warnings.showwarning = _warning_line
        try:
            args = build_parser().parse_args(argv)
            return HANDLERS[args.command](args)
        except BaseException as exc:
            signum = interrupts.received()
            if signum is None and not isinstance(exc, KeyboardInterrupt):
                return _failure(exc)
            interrupts.ending()
            remove_temporaries()
            signum = signal.SIGINT if signum is None else signum
            print(f"fieldwatch: {interrupts.SIGNALS[signum]}", file=sys.stderr)
            return 128 + signum


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    """fieldwatch's own warnings (a site's, :class:`~fieldwatch.app.scenario.LayoutWarning`)
    as one line on stderr; any other as Python shows it."""
    if category.__module__.startswith("fieldwatch"):
        print(f"fieldwatch: warning: {message}", file=sys.stderr)
        return
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def _failure(exc: BaseException) -> int:
    """Exit status and one line for an exception that is not an interrupt."""
    if isinstance(exc, SystemExit):
        raise exc
    if isinstance(exc, InputError):
        print(f"fieldwatch: error: {error_words(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if isinstance(exc, (RuntimeError, OSError)):  # a numerical failure, or the disk
        print(f"fieldwatch: failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    raise exc


def entry() -> None:
    """Console-script entry point.

    Signals stay handled until the command's work is done; then they are
    ignored, since Python's shutdown (a few tenths of a second with CasADi
    loaded) would otherwise meet them with the default action.
    """
    interrupts.install()
    try:
        try:
            status = main()
        finally:
            interrupts.ignore()
    except KeyboardInterrupt as exc:  # a signal just after main() returned
        interrupts.ignore()
        status = getattr(exc, "exit_status", 130)
        print(f"fieldwatch: {exc or 'interrupted'}", file=sys.stderr)
    sys.exit(status)
