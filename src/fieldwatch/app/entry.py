"""The ``fieldwatch`` console script: signals handled before the command line is imported.

The command line's own modules are light (:mod:`fieldwatch.app.cli`: each
command imports its numerics when it runs, inside the command's signal
handling); a Ctrl-C or SIGTERM while they load ends the program with exit 130
or 143 and one line, as it does once the command runs
(:mod:`fieldwatch.interrupts`), never with a traceback. Nothing has been
written by then, so there is nothing to clean up.
"""

from __future__ import annotations

import os
import signal
import sys

from .. import interrupts


def _quit_while_importing(signum: int, frame) -> None:
    sys.stderr.write(f"fieldwatch: {interrupts.SIGNALS.get(signum, f'signal {signum}')}\n")
    sys.stderr.flush()
    os._exit(128 + signum)


def entry() -> None:
    """Handle SIGINT and SIGTERM, import the command line, run it (``cli.entry``)."""
    for sig in interrupts.SIGNALS:
        signal.signal(sig, _quit_while_importing)
    from .cli import entry as run

    run()
