"""SIGINT and SIGTERM (issue 11): exit 130/143 with one line, from anywhere, losing nothing.

In-process tests send the real signal to this process at a chosen point (an
IPOPT iteration, the evaluator, writing a run, swapping it in) with the
command's handlers installed. Subprocess tests interrupt a real
``fieldwatch solve paper-a --out DIR`` at moments read from its progress, over
a previous run in DIR: that run must be intact or completely replaced, and no
temporary folder left. ``benchmarks/interrupt_loop.py`` runs the subprocess
check 50 times in a row.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fieldwatch import interrupts, rundir
from fieldwatch.app.cli import main
from fieldwatch.methods.result import load_solution

sys.path.insert(0, str(Path(__file__).parent))
from test_output_safety import fake_solution, fake_solver, hidden  # noqa: E402

EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}
LINE = {signal.SIGINT: "fieldwatch: interrupted", signal.SIGTERM: "fieldwatch: terminated"}


def _kill_self(sig):
    os.kill(os.getpid(), sig)
    time.sleep(0.01)  # the handler runs here, at the latest


# --------------------------------------------------------------------------- the helpers


def test_the_handler_raises_and_records(capsys):
    with interrupts.handling():
        with pytest.raises(interrupts.Interrupted) as info:
            _kill_self(signal.SIGTERM)
        assert interrupts.received() == signal.SIGTERM
    assert info.value.exit_status == 143 and isinstance(info.value, KeyboardInterrupt)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # restored


def test_guard_re_raises_a_signal_the_block_swallowed(capsys):
    """What CasADi does: the KeyboardInterrupt is caught inside, IPOPT 'returns'."""
    with interrupts.handling():
        for swallow in (lambda: None, lambda: (_ for _ in ()).throw(RuntimeError("IPOPT"))):
            interrupts._received = None
            with pytest.raises(interrupts.Interrupted):
                with interrupts.guard():
                    try:
                        _kill_self(signal.SIGINT)
                    except KeyboardInterrupt:
                        sys.stderr.write('CasADi WARNING("KeyboardInterruptException")\n')
                        swallow()
                    sys.stderr.write("other warnings pass\n")
    assert capsys.readouterr().err == "other warnings pass\n"  # only the first block gets there


def test_guard_without_a_signal_changes_nothing():
    with interrupts.handling():
        with interrupts.guard():
            x = 1
        with pytest.raises(RuntimeError), interrupts.guard():
            raise RuntimeError("a real failure")
    assert x == 1


def test_deferred_holds_a_signal_to_its_end():
    done = []
    with interrupts.handling():
        with pytest.raises(interrupts.Interrupted):
            with interrupts.deferred():
                with interrupts.deferred():
                    _kill_self(signal.SIGINT)
                    done.append("inner")
                done.append("outer")
        assert done == ["inner", "outer"]
        with pytest.raises(OSError):  # the block's own error goes on
            with interrupts.deferred():
                _kill_self(signal.SIGTERM)
                raise OSError("disk full")


# --------------------------------------------------------------------------- in-process: IPOPT


def test_sigint_inside_ipopt_ends_the_whole_direct_solve(paper_a):
    """Before: the start was reported as finished, the other starts ran, exit 0."""
    from fieldwatch.app.solve import solve_scenario as solve

    seen = []

    def progress(message):
        seen.append(message)
        if "iter" in message and not interrupts.received():
            _kill_self(signal.SIGINT)  # from IPOPT's iteration callback

    with interrupts.handling(), pytest.raises(interrupts.Interrupted):
        solve(paper_a, method="direct", progress=progress)
    first = next(i for i, m in enumerate(seen) if "iter" in m)
    assert seen[first + 1 :] == [], seen  # nothing verified, no other start


def test_sigterm_in_the_evaluator_ends_the_solve(paper_a):
    from fieldwatch.app.solve import solve_scenario as solve

    seen = []

    def progress(message):
        seen.append(message)
        if "verifying" in message:
            _kill_self(signal.SIGTERM)

    with interrupts.handling(), pytest.raises(interrupts.Interrupted) as info:
        solve(paper_a, method="direct", progress=progress)
    assert info.value.signum == signal.SIGTERM and "verifying" in seen[-1]


# --------------------------------------------------------------------------- in-process: saving


@pytest.fixture
def solves(monkeypatch):
    return fake_solver(monkeypatch)


@pytest.fixture
def old_run(tmp_path, paper_a):
    run = fake_solution(paper_a.problem, tag="old").save(tmp_path / "r")
    return run, (run / "solution.json").read_bytes()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_writing_keeps_the_old_run(old_run, solves, monkeypatch, capsys, sig):
    run, before = old_run
    real = np.savez_compressed

    def savez(*args, **kwargs):
        _kill_self(sig)
        real(*args, **kwargs)

    monkeypatch.setattr(np, "savez_compressed", savez)
    assert main(["solve", "paper-a", "--out", str(run), "--quiet"]) == EXIT[sig]
    assert capsys.readouterr().err.splitlines() == [LINE[sig]]
    assert (run / "solution.json").read_bytes() == before
    assert hidden(run.parent) == [] and solves == ["paper-a"]


def test_a_signal_while_swapping_in_completes_the_swap(old_run, solves, monkeypatch, capsys):
    run, before = old_run
    real = os.rename

    def rename(src, dst):
        if Path(src) == run:  # the old run is being moved aside
            _kill_self(signal.SIGTERM)
        real(src, dst)

    monkeypatch.setattr(rundir.os, "rename", rename)
    assert main(["solve", "paper-a", "--out", str(run), "--quiet"]) == 143
    assert capsys.readouterr().err.splitlines() == [LINE[signal.SIGTERM]]
    assert load_solution(run).method == "new" and rundir.is_run_dir(run)
    assert hidden(run.parent) == []


def test_a_second_signal_during_the_clean_up_changes_nothing(old_run, solves, monkeypatch, capsys):
    run, before = old_run
    real_rmtree = rundir.shutil.rmtree

    def savez(*args, **kwargs):
        _kill_self(signal.SIGTERM)

    def rmtree(path, **kwargs):
        _kill_self(signal.SIGINT)
        real_rmtree(path, **kwargs)

    monkeypatch.setattr(np, "savez_compressed", savez)
    monkeypatch.setattr(rundir.shutil, "rmtree", rmtree)
    assert main(["solve", "paper-a", "--out", str(run), "--quiet"]) == 143
    assert capsys.readouterr().err.splitlines() == [LINE[signal.SIGTERM]]
    assert (run / "solution.json").read_bytes() == before and hidden(run.parent) == []


def test_a_failed_swap_puts_the_old_run_back(old_run, paper_a, monkeypatch):
    run, before = old_run
    real = os.rename

    def rename(src, dst):
        if Path(dst) == run and Path(src).name.startswith(".r.") and ".old." not in src.name:
            raise OSError("no space left")  # the new run's rename in; not the restore
        real(src, dst)

    monkeypatch.setattr(rundir.os, "rename", rename)
    with pytest.raises(OSError, match="no space"):
        fake_solution(paper_a.problem).save(run)
    monkeypatch.undo()
    assert (run / "solution.json").read_bytes() == before and hidden(run.parent) == []


# --------------------------------------------------------------------------- subprocess

ENTRY = "from fieldwatch.app.cli import entry; entry()"

#: the same command with its save slowed down and announced, so that a signal can be
#: sent while the run is written ("[test] saving") or swapped in ("[test] renaming")
SLOW_SAVE = """
import os, sys, time
import numpy as np
def slow(name, real, pause):
    def call(*args, **kwargs):
        print("[test] " + name, file=sys.stderr, flush=True)
        time.sleep(pause)
        return real(*args, **kwargs)
    return call
np.savez_compressed = slow("saving", np.savez_compressed, 0.4)
os.rename = slow("renaming", os.rename, 0.2)
"""


def interrupt_solve(
    out: Path,
    sig: int,
    moment: str,
    delay: float = 0.0,
    timeout: float = 120,
    slow_save: bool = False,
    method: str = "direct",
):
    """Run ``fieldwatch solve paper-a --method method --out out``; send ``sig``
    ``delay`` s after the first progress line containing ``moment``. Returns
    ``(returncode, stderr lines, seconds from the signal to the exit or None)``."""
    code = (SLOW_SAVE if slow_save else "") + ENTRY
    argv = ["solve", "paper-a", "--method", method, "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: queue.Queue = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(x) for x in proc.stderr], daemon=True)
    reader.start()
    got, sent = [], None
    deadline = time.monotonic() + timeout
    while sent is None and proc.poll() is None and time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.05)
        except queue.Empty:
            continue
        got.append(line.rstrip("\n"))
        if moment in line:
            time.sleep(delay)
            sent = time.monotonic()
            proc.send_signal(sig)
    proc.wait(timeout=max(deadline - time.monotonic(), 1))
    took = None if sent is None else time.monotonic() - sent
    reader.join(timeout=5)
    while not lines.empty():
        got.append(lines.get().rstrip("\n"))
    return proc.returncode, got, took


def check_interrupted_run(
    out: Path, old_json: bytes, sig: int, rc: int, err: list[str], method: str = "direct"
):
    """The invariants of one interrupted solve; returns 'old', 'new' (or raises)."""
    assert not [x for x in err if "Traceback" in x or "KeyboardInterrupt" in x], err
    others = [x for x in err if not x.startswith("[")]  # not a progress line
    if rc == 0:  # finished before the signal
        assert others == [], err
    else:
        assert rc == EXIT[sig], (rc, err)
        assert others == [LINE[sig]], err
    assert hidden(out.parent) == [], hidden(out.parent)
    assert rundir.is_run_dir(out)
    if (out / "solution.json").read_bytes() == old_json:
        assert load_solution(out).method == "old"
        return "old"
    new = load_solution(out)  # complete: every file there and readable
    assert new.method == method and new.success
    assert sorted(p.name for p in out.iterdir()) == sorted([rundir.MARKER, *rundir.RUN_FILES])
    assert json.loads((out / "solution.json").read_text())["scenario"] == "paper-a"
    return "new"


MOMENTS = [
    (signal.SIGINT, "direct", "direct: start stay", 0.0),  # building the NLP
    (signal.SIGTERM, "direct", "direct stay: iter", 0.0),  # inside IPOPT
    (signal.SIGINT, "direct", "direct line-0: iter", 0.0),
    (signal.SIGTERM, "direct", "verifying", 0.0),  # the evaluator
    (signal.SIGTERM, "direct", "direct: start line-0", 0.0),  # its NLP (done ~0.1 s later)
    (signal.SIGINT, "auto", "polishing", 0.0),  # solve_bvp (done ~0.1 s later on paper-a)
    (signal.SIGTERM, "direct", "line-0: verifying", 0.15),  # verifying, choosing, saving
    (signal.SIGINT, "direct", "line-0: verifying", 0.25),
    # the second-order check: JAX's compiler, and its garbage-collector callback, where an
    # exception raised by the handler would be printed and dropped
    (signal.SIGTERM, "direct", "second order:", 0.05),
    (signal.SIGINT, "direct", "second order:", 0.4),
]
NEAR_THE_END = "line-0: verifying"


@pytest.mark.parametrize(
    "sig, moment, outcome",
    [(signal.SIGTERM, "[test] saving", "old"), (signal.SIGINT, "[test] renaming", "new")],
)
def test_interrupting_a_real_save(tmp_path, paper_a, sig, moment, outcome):
    """While the files are written the old run stays; once the swap began it completes."""
    out = tmp_path / "run"
    fake_solution(paper_a.problem, tag="old").save(out)
    old_json = (out / "solution.json").read_bytes()
    rc, err, took = interrupt_solve(out, sig, moment, delay=0.05, slow_save=True)
    assert took is not None, f"never saw {moment!r}: {err}"
    assert check_interrupted_run(out, old_json, sig, rc, err) == outcome
    assert rc == EXIT[sig]


@pytest.mark.parametrize("sig, method, moment, delay", MOMENTS)
def test_interrupting_a_real_solve(tmp_path, paper_a, sig, method, moment, delay):
    out = tmp_path / "run"
    fake_solution(paper_a.problem, tag="old").save(out)
    old_json = (out / "solution.json").read_bytes()
    rc, err, took = interrupt_solve(out, sig, moment, delay, method=method)
    assert took is not None, f"never saw {moment!r}: {err}"
    outcome = check_interrupted_run(out, old_json, sig, rc, err, method)
    if moment != NEAR_THE_END:  # well before the save: nothing new may appear
        assert rc == EXIT[sig] and outcome == "old", (rc, err)
    assert took < 10, took  # promptly (on a loaded 2-core machine)


def _wait_for_handlers(pid: int, timeout: float = 60.0) -> None:
    """Until process ``pid`` catches SIGINT and SIGTERM (Linux: ``SigCgt`` in
    ``/proc/PID/status``); elsewhere a fixed half second. Before that no program can answer
    a signal itself: the interpreter is still starting, however fast the machine."""
    status = Path(f"/proc/{pid}/status")
    if not status.exists():
        time.sleep(0.5)
        return
    wanted = (1 << (signal.SIGINT - 1)) | (1 << (signal.SIGTERM - 1))
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            caught = next(line for line in status.read_text().splitlines()
                          if line.startswith("SigCgt:"))  # fmt: skip
        except (OSError, StopIteration):
            return  # the process has ended
        if int(caught.split()[1], 16) & wanted == wanted:
            return
        time.sleep(0.002)
    raise AssertionError(f"process {pid} did not install its signal handlers in {timeout} s")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("delay", [0.0, 0.2])
def test_a_signal_while_the_command_line_is_imported_gives_one_line(tmp_path, sig, delay):
    """The console script handles signals before NumPy, SciPy and the methods are imported:
    a signal as soon as its handlers are in place (then during those imports), or a little
    later, ends it with one line. (A fixed delay from the process's start had failed on a
    loaded machine: at 0.1 s the interpreter had not reached fieldwatch yet.)"""
    script = Path(sys.executable).with_name("fieldwatch")
    proc = subprocess.Popen(
        [str(script), "solve", "paper-a", "--quiet", "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for_handlers(proc.pid)
    time.sleep(delay)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert err == f"fieldwatch: {interrupts.SIGNALS[sig]}\n" and out == ""
    assert not (tmp_path / "run").exists()
