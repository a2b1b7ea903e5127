"""The sweep's progress line on stderr: done, failed, running, waiting, elapsed, ETA."""

from __future__ import annotations

import sys
import time


class SweepProgress:
    """``sweep: 5/12 done, 1 failed, 2 running, 4 waiting, 0:12 elapsed, ETA 0:20`` on stderr.

    On a terminal one line, rewritten; elsewhere a line per finished run. The
    ETA is the time per run finished so far in this call times the runs left;
    "running" is the runs outstanding, capped by the workers' threads.
    """

    def __init__(self, progress, total: int, skipped: int):
        self.stream = sys.stderr if progress is True else (progress or None)
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.total, self.done, self.failed, self.lost, self.new = total, skipped, 0, 0, 0
        self.start = time.perf_counter()
        self._last = ""
        if self.stream is not None and skipped:
            self.stream.write(f"sweep: {skipped} of {total} runs already written, skipped\n")

    def finished(self, failed: bool, seconds: float) -> None:
        self.done += 1
        self.new += 1
        self.failed += failed

    def show(self, running: int, waiting: int) -> None:
        if self.stream is None:
            return
        elapsed = time.perf_counter() - self.start
        eta = _clock(elapsed / self.new * waiting) if self.new else "?"
        line = (
            f"sweep: {self.done}/{self.total} done, {self.failed} failed, "
            f"{min(running, waiting)} running, {max(waiting - running, 0)} waiting"
            + (f", {self.lost} lost" if self.lost else "")
            + f", {_clock(elapsed)} elapsed, ETA {eta}"
        )
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
        elif line.split(", ")[:2] != self._last.split(", ")[:2]:
            self.stream.write(line + "\n")
        self._last = line
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None and self.tty and self._last:
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    """``m:ss``, or ``h:mm:ss`` from an hour on."""
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"
