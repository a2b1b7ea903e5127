"""SIGINT and SIGTERM: end the whole command, even from inside IPOPT, and never mid-rename.

:func:`handling` installs a handler that records the signal and raises
:class:`Interrupted` (a ``KeyboardInterrupt``) in the main thread. Native code
may swallow that exception: CasADi turns it into an IPOPT return status
(``User_Requested_Stop`` from an iteration callback, ``NonIpopt_Exception_Thrown``
elsewhere) and logs a ``KeyboardInterruptException`` warning. :func:`guard`
around such a call raises :class:`Interrupted` again when a signal arrived
during it, whatever the call returned or raised, and drops that warning.
:func:`deferred` holds signals back over a few statements that must not be
cut in two (swapping a run directory into place); they take effect at its end.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Iterator

#: the signals handled, and what the command line prints for each
SIGNALS = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}

_received: int | None = None  # the first signal since handling() began
_pending = False  # a signal arrived inside deferred() and has not been raised yet
_defer_depth = 0


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM was received; ``exit_status`` is ``128 + signum`` (130, 143)."""

    def __init__(self, signum: int):
        super().__init__(SIGNALS.get(signum, f"signal {signum}"))
        self.signum = signum
        self.exit_status = 128 + signum


def received() -> int | None:
    """The first signal received since :func:`handling` began, or None."""
    return _received


def check() -> None:
    """Raise :class:`Interrupted` if a signal has been received (for long loops, and at the
    safe points after native code that may have swallowed one); a no-op while the command
    is ending (:func:`ending`) or inside :class:`deferred`."""
    global _pending
    if _received is not None and not _defer_depth:
        _pending = False
        raise Interrupted(_received)


def _handler(signum: int, frame) -> None:
    global _received, _pending
    if _received is None:
        _received = signum
    if _defer_depth:
        _pending = True
    elif _in_gc_callback(frame):  # its exception would be printed and ignored: keep it
        _pending = True  # for check() (the solve's next safe point) to raise
    else:
        raise Interrupted(signum)


def _in_gc_callback(frame) -> bool:
    """The signal arrived inside a garbage-collector callback (JAX registers one), where
    an exception is printed ("Exception ignored in ...") and dropped."""
    import gc

    codes = {getattr(cb, "__code__", None) for cb in gc.callbacks}
    return frame is not None and frame.f_code in codes


def install() -> dict:
    """Handle SIGINT and SIGTERM from now on (main thread only); returns the old handlers."""
    previous = {}
    try:
        for sig in SIGNALS:
            previous[sig] = signal.signal(sig, _handler)
    except ValueError:  # not the main thread: leave the handlers alone
        pass
    return previous


@contextlib.contextmanager
def handling() -> Iterator[None]:
    """Handle SIGINT and SIGTERM for the duration, counting afresh; restore after."""
    global _received, _pending, _defer_depth
    _received, _pending, _defer_depth = None, False, 0
    previous = install()
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        _defer_depth = 0


def ignore() -> None:
    """Ignore SIGINT and SIGTERM from now on (the process is exiting)."""
    with contextlib.suppress(ValueError):
        for sig in SIGNALS:
            signal.signal(sig, signal.SIG_IGN)


def ending() -> None:
    """The command is ending on a signal: further ones are only recorded (no second raise)."""
    global _defer_depth
    _defer_depth += 1


class deferred(contextlib.AbstractContextManager):  # noqa: N801  (used as a statement)
    """A critical section: a signal inside it is raised at its end, not in its middle.

    When the block already ends with an exception, that exception goes on
    (:func:`received` still tells that a signal came).
    """

    def __enter__(self) -> deferred:
        global _defer_depth
        _defer_depth += 1
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        global _defer_depth, _pending
        _defer_depth -= 1
        if _defer_depth == 0 and _pending:
            _pending = False
            if exc_type is None:
                raise Interrupted(_received if _received is not None else signal.SIGINT)
        return False


class _DropInterruptWarnings:
    """A text stream passing everything on except CasADi's KeyboardInterruptException lines."""

    def __init__(self, stream):
        self._stream = stream
        self._line = ""

    def write(self, text: str) -> int:
        self._line += text
        *lines, self._line = self._line.split("\n")
        for line in lines:
            if "KeyboardInterruptException" not in line:
                self._stream.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        self._stream.flush()

    def close_line(self) -> None:
        if self._line and "KeyboardInterruptException" not in self._line:
            self._stream.write(self._line)
        self._line = ""

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextlib.contextmanager
def guard() -> Iterator[None]:
    """Around a native call that may swallow a signal: re-raise it afterwards.

    Raises
    ------
    Interrupted
        A signal arrived during the block (the block's own result or
        exception, such as IPOPT stopped by the interrupt, is discarded).
    """
    filtered = _DropInterruptWarnings(sys.stderr)
    try:
        with contextlib.redirect_stderr(filtered):
            yield
    except BaseException:
        if _received is not None:
            raise Interrupted(_received) from None
        raise
    finally:
        filtered.close_line()
    check()
