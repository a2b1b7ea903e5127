"""Benchmark (issue 30): the careless or hostile user's bad cases, re-run through the real CLI.

Issue 30 lists the cases (about 42 of 300) that came out bad: period bounds ignored,
sweep names escaping ``sweeps/``, sweeps overwriting each other, time limits overrun,
tracebacks and misleading messages. Each case that runs on one machine within a minute
is re-run here as a user would, through the ``fieldwatch`` command (``python -m
fieldwatch`` when the package is runnable that way, else the ``fieldwatch`` entry point
beside this Python), each in a fresh temporary directory (its own working directory and
its own ``TMPDIR``), and checked to come out clean:

- the exit status the README promises: 0 ok, 1 not converged / best found, 2 bad input
  (130 / 143 after Ctrl-C / SIGTERM);
- never a traceback (no ``Traceback`` on stderr);
- a refusal is one line on stderr naming the key or value;
- nothing written outside the temporary directory, nothing half-written (no hidden
  temporary file, no lock left behind, nothing left in ``TMPDIR``: Dask's scratch space
  may keep only its own ``global.lock`` and ``purge.lock``, never a worker's folder);
- where a time limit is given, the wall time within the limit plus a grace of
  ``GRACE_SECONDS + GRACE_FRACTION * limit`` (10 s + 20 %: Python, JAX and Dask start-up on
  a loaded 2-core machine). SIGTERM / SIGINT must end a sweep within 5 s (+ 2 s grace).

Cases not run (longer than a minute, or harmful to a shared machine) are listed in
``SKIPPED`` and in the report.

Writes ``benchmarks/HOSTILE.md`` and ``benchmarks/HOSTILE.json``.
Run: ``python benchmarks/hostile_cases.py [--only CASE ...]`` (about 5-10 min on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
GRACE_SECONDS = 10.0
GRACE_FRACTION = 0.2
SIGNAL_SECONDS = 5.0  # SIGTERM ends any sweep within 5 s (issue 30)
SIGNAL_GRACE = 2.0
FIRST_OUTPUT_SECONDS = 15.0  # a big sweep's first progress line, start-up included
MARKERS = {".fieldwatch-run", ".fieldwatch-sweep"}
LOCK = ".fieldwatch-sweep.lock"
SCRATCH = "dask-scratch-space"

SKIPPED = [
    ("--workers 1000 on 2 cores", "drove the load to 44 when it was found; not run on a "
     "machine shared with benchmarks (the cap itself is checked by tests/test_sweep_safety.py)"),
    ("two random periodic scenarios (3-5 bases), --time-limit 300",
     "199 s and 335 s when found, over a minute; benchmarks/periodic_random.py runs them"),
    ("a 60 s random scenario under --time-limit 300",
     "ended after 101 s when found; a fair re-run needs minutes"),
    ("compare team-3 without --time-limit", "spent minutes building the direct NLP; over a minute"),
]


def grace(limit: float) -> float:
    return limit + GRACE_SECONDS + GRACE_FRACTION * limit


def fieldwatch_command() -> list[str]:
    """``python -m fieldwatch`` if it works, else the entry point beside this Python."""
    probe = subprocess.run([sys.executable, "-m", "fieldwatch", "--help"],
                           capture_output=True, text=True)  # fmt: skip
    if probe.returncode == 0:
        return [sys.executable, "-m", "fieldwatch"]
    exe = Path(sys.executable).parent / "fieldwatch"
    if not exe.exists():
        found = shutil.which("fieldwatch")
        if not found:
            sys.exit("neither `python -m fieldwatch` nor a `fieldwatch` executable works")
        exe = Path(found)
    return [str(exe)]


FW: list[str] = []


# --------------------------------------------------------------------------- one case's place


@dataclass
class Place:
    """A fresh temporary directory: ``work`` is the working directory, ``inp`` the user's
    files, ``tmp`` the commands' TMPDIR, ``outside`` a directory nothing may be written to."""

    root: Path
    work: Path = field(init=False)
    inp: Path = field(init=False)
    tmp: Path = field(init=False)
    outside: Path = field(init=False)

    def __post_init__(self):
        self.work, self.inp = self.root / "work", self.root / "in"
        self.tmp, self.outside = self.root / "tmp", self.root / "outside"
        for d in (self.work, self.inp, self.tmp, self.outside):
            d.mkdir()

    def env(self) -> dict[str, str]:
        env = dict(os.environ, MPLBACKEND="Agg", TMPDIR=str(self.tmp), PYTHONUNBUFFERED="1")
        return env


@dataclass
class Run:
    argv: list[str]
    rc: int | None
    out: str
    err: str
    seconds: float


def run(place: Place, args: list[str], timeout: float = 240.0, cwd: Path | None = None) -> Run:
    """One command, in its own session so that a hung one can be ended with its children."""
    argv = FW + args
    start = time.monotonic()
    proc = subprocess.Popen(argv, cwd=cwd or place.work, env=place.env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)  # fmt: skip
    try:
        out, err = proc.communicate(timeout=timeout)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the group of the process started here
        out, err = proc.communicate()
        rc, err = None, err + f"\n[hostile_cases: killed after {timeout:.0f} s]"
    return Run(args, rc, out, err, time.monotonic() - start)


def python_snippet(place: Place, code: str) -> Run:
    argv = [sys.executable, "-c", code]
    start = time.monotonic()
    p = subprocess.run(argv, cwd=place.work, env=place.env(), capture_output=True, text=True,
                       timeout=240)  # fmt: skip
    return Run(["python", "-c", code.strip().splitlines()[-1]], p.returncode, p.stdout, p.stderr,
               time.monotonic() - start)  # fmt: skip


def snapshot(root: Path) -> dict[str, bytes | None]:
    out: dict[str, bytes | None] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            out[os.path.relpath(os.path.join(dirpath, d), root)] = None
        for f in filenames:
            p = Path(dirpath, f)
            out[os.path.relpath(p, root)] = p.read_bytes() if p.stat().st_size < 2**24 else b"big"
    return out


def leftovers(place: Place) -> list[str]:
    """Half-written or left-behind things: hidden files (other than the run and sweep
    markers) under work, a sweep lock, anything in TMPDIR or in ``outside``."""
    bad = []
    for dirpath, dirnames, filenames in os.walk(place.work):
        for name in dirnames + filenames:
            if name.startswith(".") and name not in MARKERS:
                bad.append(os.path.relpath(os.path.join(dirpath, name), place.root))
    for d in (place.tmp, place.outside):
        for p in d.iterdir():
            if d == place.tmp and p.name == SCRATCH and scratch_is_empty(p):
                continue  # Dask's own two lock files, shared by every Dask program: no runs
            bad.append(os.path.relpath(p, place.root))
    return bad


def scratch_is_empty(p: Path) -> bool:
    """Dask's scratch space holding only its ``global.lock`` and ``purge.lock``: no worker's
    folder (issue 30 found 33 after one killed sweep)."""
    return p.is_dir() and all(q.is_file() and q.suffix == ".lock" for q in p.iterdir())


def lines(text: str) -> list[str]:
    return [ln for ln in text.strip().splitlines() if ln.strip()]


# --------------------------------------------------------------------------- verdicts


@dataclass
class Verdict:
    expected: str
    got: str = ""
    problems: list[str] = field(default_factory=list)
    commands: list[Run] = field(default_factory=list)

    def need(self, ok: bool, problem: str) -> bool:
        if not ok:
            self.problems.append(problem)
        return ok

    def check(self, r: Run, codes: tuple[int, ...], words: tuple[str, ...] = (),
              absent: tuple[str, ...] = (), limit: float | None = None,
              one_line: bool | None = None) -> Run:  # fmt: skip
        """The common checks: exit status, no traceback, a refusal in one line naming
        ``words`` and not ``absent``, the wall time within the limit and its grace."""
        self.commands.append(r)
        cmd = " ".join(r.argv)
        self.need(r.rc in codes, f"`{cmd}`: exit {r.rc}, expected {'/'.join(map(str, codes))}")
        self.need("Traceback" not in r.err, f"`{cmd}`: a traceback on stderr")
        err = lines(r.err)
        if one_line if one_line is not None else r.rc == 2:
            self.need(len(err) == 1 and err[0].startswith("fieldwatch: error: "),
                      f"`{cmd}`: stderr is {len(err)} lines, not one 'fieldwatch: error:' line")
        for w in words:
            self.need(w in r.err, f"`{cmd}`: stderr does not name {w!r}")
        for w in absent:
            self.need(w not in r.err and w not in r.out, f"`{cmd}`: the output says {w!r}")
        if limit is not None:
            self.need(r.seconds <= grace(limit),
                      f"`{cmd}`: {r.seconds:.1f} s, over the limit {limit:g} s + grace "
                      f"({grace(limit):.0f} s)")  # fmt: skip
        return r

    def clean_place(self, place: Place) -> None:
        left = leftovers(place)
        self.need(not left, f"left behind: {', '.join(left[:6])}")


CASES: dict[str, tuple[str, object]] = {}


def case(name: str, issue: str):
    def register(fn):
        CASES[name] = (issue, fn)
        return fn

    return register


# --------------------------------------------------------------------------- scenario files


def show(place: Place, name: str) -> str:
    r = run(place, ["show", name])
    if r.rc != 0:
        raise RuntimeError(f"fieldwatch show {name}: exit {r.rc}: {r.err.strip()}")
    return r.out


def edited(place: Place, base: str, fname: str, edit) -> Path:
    """``fieldwatch show base`` as TOML, edited as a dict, written as ``in/fname``."""
    doc = tomllib.loads(show(place, base))
    edit(doc)
    path = place.inp / fname
    path.write_text(dumps(doc))
    return path


def dumps(doc: dict) -> str:
    """A small TOML writer (tables of scalars and arrays): what a user's editor would save."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v) if not (isinstance(v, float) and math.isinf(v)) else "inf"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        raise TypeError(type(v))

    head = [f"{k} = {value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    body = []
    for k, v in doc.items():
        if isinstance(v, dict):
            body.append(f"\n[{k}]")
            body += [f"{kk} = {value(vv)}" for kk, vv in v.items()]
    return "\n".join(head + body) + "\n"


def periodic_bounds(lo: float, hi: float):
    def edit(doc):
        doc["horizon"]["period_min"], doc["horizon"]["period_max"] = lo, hi

    return edit


def solution(run_dir: Path) -> dict:
    return json.loads((run_dir / "solution.json").read_text())


# --------------------------------------------------------------------------- periodic bounds


@case("periodic-bounds-2-2", "period_min = period_max = 2.0 on paper-c-periodic gave T = 1.87142")
def periodic_equal(place: Place, v: Verdict):
    v.expected = "0, T = 2 at its bound"
    sc = edited(place, "paper-c-periodic", "p.toml", periodic_bounds(2.0, 2.0))
    r = v.check(run(place, ["solve", str(sc), "--out", "run", "--quiet", "--time-limit", "60"]),
                (0,), limit=60)  # fmt: skip
    T = _period(place, v)
    v.got = f"{r.rc}, T = {T}"
    v.need(T == 2.0, f"T = {T}, not 2")
    v.need("at its bound" in r.out, "the summary does not say 'at its bound'")
    v.clean_place(place)


@case("periodic-period-min-3", "period_min = 3.0 on paper-c-periodic gave T = 2.851, verified")
def periodic_min_three(place: Place, v: Verdict):
    v.expected = "0 or 1, T in [3, 10]"
    sc = edited(place, "paper-c-periodic", "p.toml", periodic_bounds(3.0, 10.0))
    r = v.check(run(place, ["solve", str(sc), "--out", "run", "--quiet", "--time-limit", "60"]),
                (0, 1), limit=60)  # fmt: skip
    T = _period(place, v)
    v.got = f"{r.rc}, T = {T}"
    v.need(T is not None and 3.0 <= T <= 10.0, f"T = {T}, outside [3, 10]")
    v.clean_place(place)


def _period(place: Place, v: Verdict) -> float | None:
    d = place.work / "run"
    if not (d / "solution.json").exists():
        v.need(False, "no run written")
        return None
    s = solution(d)
    return (s.get("diagnostics", {}).get("periodic") or {}).get("period")


@case("periodic-tiny-period", "period bounds 1e-9..1e-8 s ran 37 s with --time-limit 5")
def periodic_tiny(place: Place, v: Verdict):
    v.expected = f"1 or 2 within {grace(5):.0f} s"
    sc = edited(place, "paper-c-periodic", "p.toml", periodic_bounds(1e-9, 1e-8))
    r = v.check(run(place, ["solve", str(sc), "--out", "run", "--quiet", "--time-limit", "5"]),
                (1, 2), limit=5)  # fmt: skip
    v.got = f"{r.rc} in {r.seconds:.1f} s"
    v.clean_place(place)


# --------------------------------------------------------------------------- limits and values


@case("unstable-A50", "A = 50 (unstable) with --time-limit 15 ran 50 s, J_Δ = 6e18")
def unstable(place: Place, v: Verdict):
    v.expected = f"2 (refused), or 0/1 with J stated, within {grace(15):.0f} s"

    def edit(doc):
        doc["dynamics"]["A"] = 50.0

    sc = edited(place, "paper-a", "u.toml", edit)
    r = v.check(run(place, ["solve", str(sc), "--out", "run", "--quiet", "--time-limit", "15"]),
                (0, 1, 2), limit=15)  # fmt: skip
    v.got = f"{r.rc} in {r.seconds:.1f} s"
    if r.rc in (0, 1):
        if v.need((place.work / "run" / "solution.json").exists(), "exit 0/1 but no run"):
            J = solution(place.work / "run")["cost"]
            v.got += f", J = {J:.6g}"
            v.need(isinstance(J, float) and math.isfinite(J), f"J = {J}")
    v.clean_place(place)


@case("K-1e20", "'Try a smaller problem' appeared for K = 1e20")
def huge_k(place: Place, v: Verdict):
    v.expected = "2 naming basis.K, or 0/1; never 'smaller problem'"

    def edit(doc):
        doc["basis"]["K"] = 1e20

    sc = edited(place, "paper-a", "k.toml", edit)
    r = v.check(run(place, ["solve", str(sc), "--out", "run", "--quiet", "--time-limit", "30"]),
                (0, 1, 2), absent=("smaller problem",), limit=30)  # fmt: skip
    if r.rc == 2:
        v.need("basis.K" in r.err, "the refusal does not name basis.K")
    v.got = f"{r.rc}: {_first(r.err)}"
    v.clean_place(place)


@case("show-1e5-centres", "10^5 centres in show: a traceback (a 74.5 GiB np.eye)")
def many_centres(place: Place, v: Verdict):
    v.expected = "0 or 2, no traceback, within a minute"
    xs = [10.0 + 0.05 * i for i in range(400)]
    ys = [10.0 + 0.04 * j for j in range(250)]
    text = show(place, "paper-a")
    centres = "[" + ", ".join(f"[{x:.2f}, {y:.2f}]" for x in xs for y in ys) + "]"
    text = text.replace("centres = [[20.0, 25.0]]", f"centres = {centres}")
    sc = place.inp / "big.toml"
    sc.write_text(text)
    r = v.check(run(place, ["show", str(sc)], timeout=120), (0, 2), limit=45)
    v.got = f"{r.rc}: {_first(r.err) or f'{len(r.out)} characters of TOML'}"
    v.clean_place(place)


@case("periodic-team", "a periodic team was sent round in a circle between methods")
def periodic_team(place: Place, v: Verdict):
    v.expected = "2 naming p0, once"

    def edit(doc):
        doc["horizon"].update(kind="periodic", period_min=0.5, period_max=10.0)
        doc.pop("plot", None)

    sc = edited(place, "team-3", "t.toml", edit)
    got = []
    for method in ("auto", "periodic", "gradient"):
        r = v.check(run(place, ["solve", str(sc), "--method", method, "--out", "run", "--quiet"]),
                    (2,), words=("p0",))  # fmt: skip
        got.append(str(r.rc))
    v.got = "/".join(got) + f": {_first(r.err)}"
    v.need(not (place.work / "run").exists(), "a run directory was written")
    v.clean_place(place)


@case("toml-unknown-key", "an unknown TOML key was answered with flag names (--max-nodes)")
def unknown_key(place: Place, v: Verdict):
    v.expected = "2 naming solver.maxnodes, no flag names"
    sc = place.inp / "s.toml"
    sc.write_text(show(place, "paper-a") + "\n[solver]\nmaxnodes = 5\n")
    r = v.check(run(place, ["solve", str(sc), "--out", "o"]), (2,), words=("solver.maxnodes",),
                absent=("--max-nodes", "--tol"))  # fmt: skip
    v.got = f"{r.rc}: {_first(r.err)}"
    v.need(not (place.work / "o").exists(), "o/ was created")
    v.clean_place(place)


@case("default-out-solve", "'--out holds files' when --out was not given (solve)")
def default_out_solve(place: Place, v: Verdict):
    v.expected = "2 naming the default directory runs/paper-a"
    d = place.work / "runs" / "paper-a"
    d.mkdir(parents=True)
    (d / "mine.txt").write_text("keep")
    r = v.check(run(place, ["solve", "paper-a", "--quiet"]), (2,),
                words=("the default directory 'runs/paper-a'",), absent=("--out '",))  # fmt: skip
    v.got = f"{r.rc}: {_first(r.err)}"
    v.need((d / "mine.txt").read_text() == "keep" and os.listdir(d) == ["mine.txt"],
           "runs/paper-a changed")  # fmt: skip
    v.clean_place(place)


@case("default-out-sweep", "'--out holds files' when --out was not given (sweep)")
def default_out_sweep(place: Place, v: Verdict):
    v.expected = "2 naming the default directory sweeps/s"
    sw = place.work / "s.toml"
    sw.write_text('scenario = "paper-a"\n[method]\nname = "stay"\n')
    d = place.work / "sweeps" / "s"
    d.mkdir(parents=True)
    (d / "mine.txt").write_text("keep")
    r = v.check(run(place, ["sweep", "s.toml", "--quiet"]), (2,),
                words=("the default directory 'sweeps/s'",), absent=("--out '",))  # fmt: skip
    v.got = f"{r.rc}: {_first(r.err)}"
    v.need(os.listdir(d) == ["mine.txt"], "sweeps/s changed")
    v.clean_place(place)


@case("proc-out", "/proc/... as --out gave exit 1, where the README promises 2")
def proc_out(place: Place, v: Verdict):
    v.expected = "2, one line naming --out"
    target = "/proc/fieldwatch-hostile-run"
    r = v.check(run(place, ["solve", "paper-a", "--out", target, "--quiet"]), (2,),
                words=("--out",))  # fmt: skip
    v.got = f"{r.rc}: {_first(r.err)}"
    v.need(not os.path.exists(target), f"{target} exists")
    v.need(os.listdir(place.work) == [], "something was written in the working directory")
    v.clean_place(place)


@case("corrupt-npz", "a corrupt .npz suggested loading it with allow_pickle")
def corrupt_npz(place: Place, v: Verdict):
    v.expected = "2 (plot and simulate), one line, no allow_pickle"
    made = run(place, ["solve", "paper-a", "--method", "indirect", "--out", "run", "--quiet"])
    if not v.need(made.rc == 0, f"setting up: solve paper-a gave exit {made.rc}"):
        v.got = f"setup failed: {_first(made.err)}"
        return
    (place.work / "run" / "solution.npz").write_bytes(b"garbage\n")
    got = []
    for args in (["plot", "run", "--out", "figs"], ["simulate", "run", "--runs", "2", "--out",
                                                     "sim"]):  # fmt: skip
        r = v.check(run(place, args), (2,), words=("run directory",),
                    absent=("allow_pickle", "pickle.load"))  # fmt: skip
        got.append(str(r.rc))
    v.got = "/".join(got) + f": {_first(r.err)}"
    v.need(not (place.work / "figs").exists() and not (place.work / "sim").exists(),
           "figs/ or sim/ was created")  # fmt: skip
    v.clean_place(place)


@case("compare-plot-txt", "compare --plot c.txt: a matplotlib traceback after all the work")
def compare_plot_txt(place: Place, v: Verdict):
    v.expected = "2 naming --plot (or 0 with the chart written)"
    r = v.check(run(place, ["compare", "paper-a", "--methods", "stay", "best-spot", "--plot",
                            "c.txt", "--quiet"], timeout=180), (0, 2))  # fmt: skip
    if r.rc == 2:
        v.need("--plot" in r.err, "the refusal does not name --plot")
    elif r.rc == 0:
        v.need((place.work / "c.txt").exists(), "exit 0 but c.txt not written")
    v.got = f"{r.rc}: {_first(r.err) or 'c.txt written'} ({r.seconds:.1f} s)"
    v.clean_place(place)


# --------------------------------------------------------------------------- readings


@case("readings-robot-1e20", "a readings row with robot 1e20: IndexError")
def robot_1e20(place: Place, v: Verdict):
    v.expected = "2 naming the line"
    rd = place.inp / "r.csv"
    rd.write_text("t,x,y,reading,robot\n0.1,20,25,1.0,1\n0.2,20,25,1.0,1e20\n")
    r = v.check(run(place, ["estimate", "team-3", "--readings", str(rd), "--out", "e"]), (2,),
                words=("line 3", "1e+20"))  # fmt: skip
    v.got = f"{r.rc}: {_first(r.err)}"
    v.need(not (place.work / "e").exists(), "e/ was created")
    v.clean_place(place)


@case("readings-unexpected", "estimate took readings after tf, at x = 1e9 and of 1e308 silently")
def readings_unexpected(place: Place, v: Verdict):
    v.expected = "0 with 3 warning lines"
    rd = place.inp / "r.csv"
    rd.write_text("t,x,y,reading\n0.1,20,25,1.0\n0.2,1e9,25,1.0\n0.3,20,25,1e308\n50,20,25,1.0\n")
    r = v.check(run(place, ["estimate", "paper-a", "--readings", str(rd), "--out", "e"]), (0,),
                words=("after the horizon", "outside the domain"), one_line=False)  # fmt: skip
    warn = [ln for ln in lines(r.err) if ln.startswith("fieldwatch: warning:")]
    v.got = f"{r.rc}, {len(warn)} warnings"
    v.need(len(warn) == 3, f"{len(warn)} warning lines, not 3")
    v.clean_place(place)


@case("readings-50MB", "estimate on 50 MB of readings: progress, and at most 30 s")
def readings_big(place: Place, v: Verdict):
    v.expected = f"0 within {grace(30):.0f} s, with progress"
    rd = place.inp / "big.csv"
    import random

    rng = random.Random(0)
    n = 0
    with rd.open("w") as f:
        f.write("t,x,y,reading\n")
        rows = 1_600_000
        for i in range(rows):
            f.write(f"{10.0 * i / rows:.7f},{rng.uniform(0, 35):.5f},{rng.uniform(0, 35):.5f},"
                    f"{rng.gauss(0, 3):.6f}\n")  # fmt: skip
            n += 1
    mb = rd.stat().st_size / 1e6
    r = v.check(run(place, ["estimate", "paper-a", "--readings", str(rd), "--out", "e"],
                    timeout=300), (0,), limit=30, one_line=False)  # fmt: skip
    v.got = f"{r.rc} in {r.seconds:.1f} s ({mb:.0f} MB, {n} rows), {len(lines(r.err))} stderr lines"
    v.need(bool(lines(r.err)), "no progress on stderr")
    v.clean_place(place)


# --------------------------------------------------------------------------- the Python API


@case("api-evaluate-None", "fw.evaluate(None, ...): AttributeError")
def api_evaluate(place: Place, v: Verdict):
    v.expected = "fieldwatch.errors.InputError naming problem"
    r = python_snippet(place, _API.format(
        "fw.evaluate(None, [0.0, 10.0], [[0.0, 0.0], [1.0, 1.0]])"))  # fmt: skip
    v.check(r, (2,), words=("problem must be a fieldwatch.Problem",))
    v.got = f"{r.rc}: {_first(r.err)}"


@case("api-solve-bogus", "fw.solve(problem, bogus=1): a TypeError naming an internal function")
def api_solve(place: Place, v: Verdict):
    v.expected = "fieldwatch.errors.InputError naming bogus"
    r = python_snippet(place, _API.format(
        'fw.solve(load_scenario("paper-a").problem, bogus=1)'))  # fmt: skip
    v.check(r, (2,), words=("'bogus'",), absent=("solve_scenario",))
    v.got = f"{r.rc}: {_first(r.err)}"


_API = """
import sys
import fieldwatch as fw
from fieldwatch.app.scenario import load_scenario
import fieldwatch.errors as E
OURS = tuple(c for c in vars(E).values() if isinstance(c, type) and issubclass(c, Exception)
             and c.__module__ == E.__name__)
try:
    {}
except OURS as e:
    print(f"fieldwatch: error: {{type(e).__name__}}: {{e}}", file=sys.stderr)
    sys.exit(2)
"""


# --------------------------------------------------------------------------- sweeps

STAY = 'scenario = "paper-a"\n[method]\nname = "stay"\n[axes]\nsensor.R = {values}\n'


def sweep_file(place: Place, fname: str, values: str = "[1.0, 10.0]", head: str = "") -> Path:
    path = place.inp / fname
    path.write_text(head + STAY.format(values=values))
    return path


def rows(out: Path) -> list[str]:
    return (out / "results.csv").read_text().splitlines()[1:]


def _name_case(name_toml: str, why: str):
    def body(place: Place, v: Verdict):
        v.expected = "2 naming name, nothing written"
        if name_toml == "ABS":
            target = place.outside / "abs"
            name = str(target)
        else:
            target, name = None, name_toml
        sw = place.work / "s.toml"
        sw.write_text(f"name = {json.dumps(name) if name_toml == 'ABS' else name}\n"
                      + STAY.format(values="[1.0]"))  # fmt: skip
        before = snapshot(place.root)
        r = v.check(run(place, ["sweep", "s.toml", "--workers", "1", "--quiet"]), (2,),
                    words=("name",))  # fmt: skip
        v.got = f"{r.rc}: {_first(r.err)}"
        v.need(snapshot(place.root) == before, "something was written")
        if target is not None:
            v.need(not target.exists(), f"{target} was created")
        v.clean_place(place)

    body.__doc__ = why
    return body


for _id, _name, _why in (
    ("sweep-name-dotdot", '"../escape"', "a sweep name '../escape' wrote beside sweeps/"),
    ("sweep-name-absolute", "ABS", "an absolute sweep name wrote wherever it pointed"),
    ("sweep-name-nul", '"a\\u0000b"', "a NUL in a sweep name: a traceback"),
):
    case(_id, _why)(_name_case(_name, _why))


def _axes_case(axes: str, param: str, words: str):
    def body(place: Place, v: Verdict):
        v.expected = f"2 naming {param}"
        sw = place.work / "s.toml"
        sw.write_text(f'scenario = "paper-a"\n[method]\nname = "stay"\n[axes]\n{axes}\n')
        before = snapshot(place.root)
        r = v.check(run(place, ["sweep", "s.toml", "--workers", "1", "--quiet"]), (2,),
                    words=(param, words))  # fmt: skip
        v.got = f"{r.rc}: {_first(r.err)}"
        v.need(snapshot(place.root) == before, "something was written")
        v.clean_place(place)

    return body


case("sweep-axis-twice", '"sensor.R" = [1.0] beside sensor.R = [2.0] dropped one axis')(
    _axes_case('"sensor.R" = [1.0]\nsensor.R = [2.0]', "sensor.R", "given twice"))
case("sweep-value-twice", "sensor.R = [1.0, 1] gave two rows for one run")(
    _axes_case("sensor.R = [1.0, 1]", "sensor.R", "1.0 and 1"))


@case("sweep-workers-0", "--workers 0 was refused (exit 2) but left a sweep directory")
def workers_zero(place: Place, v: Verdict):
    v.expected = "2, no directory"
    sw = place.work / "s.toml"
    sw.write_text(STAY.format(values="[1.0]"))
    got = []
    for extra in ([], ["--out", "o"]):
        r = v.check(run(place, ["sweep", "s.toml", "--workers", "0", *extra]), (2,),
                    words=("--workers",))  # fmt: skip
        got.append(str(r.rc))
    v.got = "/".join(got) + f": {_first(r.err)}"
    v.need(sorted(os.listdir(place.work)) == ["s.toml"], "a directory was left")
    v.clean_place(place)


@case("sweep-another-sweep", "a different sweep into an existing sweep directory replaced it")
def another_sweep(place: Place, v: Verdict):
    v.expected = "2 naming --force, the old sweep untouched"
    a, b = sweep_file(place, "a.toml"), sweep_file(place, "b.toml", "[100.0]")
    first = run(place, ["sweep", str(a), "--out", "out", "--workers", "1", "--quiet"])
    if not v.need(first.rc == 0, f"setting up: the first sweep gave exit {first.rc}"):
        v.got = f"setup failed: {_first(first.err)}"
        return
    before = snapshot(place.work)
    r = v.check(run(place, ["sweep", str(b), "--out", "out", "--workers", "1", "--quiet"]), (2,),
                words=("another sweep", "--force"))  # fmt: skip
    v.got = f"{r.rc}: {_first(r.err)}"
    v.need(snapshot(place.work) == before, "the first sweep's directory changed")
    v.clean_place(place)


@case("sweep-force", "(the fix) --force replaces another sweep as a whole")
def force_sweep(place: Place, v: Verdict):
    v.expected = "0, only the new sweep's rows and runs"
    a, b = sweep_file(place, "a.toml"), sweep_file(place, "b.toml", "[100.0]")
    first = run(place, ["sweep", str(a), "--out", "out", "--workers", "1", "--quiet"])
    if not v.need(first.rc == 0, f"setting up: the first sweep gave exit {first.rc}"):
        v.got = f"setup failed: {_first(first.err)}"
        return
    r = v.check(run(place, ["sweep", str(b), "--out", "out", "--workers", "1", "--quiet",
                            "--force"]), (0,))  # fmt: skip
    out = place.work / "out"
    got_rows = rows(out) if (out / "results.csv").exists() else []
    n_runs = len(list((out / "runs").iterdir())) if (out / "runs").is_dir() else 0
    v.got = f"{r.rc}, {len(got_rows)} row, {n_runs} run"
    v.need(len(got_rows) == 1 and got_rows[0].startswith("100.0,"), f"rows {got_rows}")
    v.need(n_runs == 1, f"{n_runs} runs left, not 1")
    v.clean_place(place)


@case("sweep-runs-a-file", "with runs made a file, every run was computed before [Errno 17]")
def runs_file(place: Place, v: Verdict):
    v.expected = "2 naming runs, before any run"
    a = sweep_file(place, "a.toml")
    first = run(place, ["sweep", str(a), "--out", "out", "--workers", "1", "--quiet"])
    if not v.need(first.rc == 0, f"setting up: the first sweep gave exit {first.rc}"):
        v.got = f"setup failed: {_first(first.err)}"
        return
    out = place.work / "out"
    shutil.rmtree(out / "runs")
    (out / "runs").write_text("in the way")
    before = snapshot(place.work)
    r = v.check(run(place, ["sweep", str(a), "--out", "out", "--workers", "1", "--quiet"]), (2,),
                words=("runs",))  # fmt: skip
    v.got = f"{r.rc}: {_first(r.err)} ({r.seconds:.1f} s)"
    v.need(snapshot(place.work) == before, "the sweep directory changed")
    v.need(r.seconds < first.seconds, "refused no sooner than a whole sweep takes")
    v.clean_place(place)


@case("sweep-two-writers", "two sweeps into one directory both ran everything; one crashed")
def two_writers(place: Place, v: Verdict):
    values = [float(x) for x in range(1, 21)]
    v.expected = "one 0, the other 2 at once; every row once"
    a = sweep_file(place, "a.toml", json.dumps(values))
    args = ["sweep", str(a), "--out", "out", "--workers", "1", "--quiet"]
    lock = place.work / "out" / LOCK
    start = time.monotonic()
    first = subprocess.Popen(FW + args, cwd=place.work, env=place.env(), text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             start_new_session=True)  # fmt: skip
    while not lock.exists() and first.poll() is None and time.monotonic() - start < 120:
        time.sleep(0.02)
    second = run(place, args)
    try:
        out1, err1 = first.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        os.killpg(first.pid, signal.SIGKILL)
        out1, err1 = first.communicate()
    r1 = Run(args, first.returncode, out1, err1, time.monotonic() - start)
    v.check(r1, (0,))
    v.check(second, (2,), words=("another sweep",))
    v.need(second.seconds <= 15, f"the second sweep took {second.seconds:.1f} s to be refused")
    got_rows = rows(place.work / "out") if (place.work / "out" / "results.csv").exists() else []
    keys = [row.split(",")[0] for row in got_rows]
    v.got = f"{r1.rc} and {second.rc} ({second.seconds:.1f} s), {len(got_rows)} rows"
    v.need(len(got_rows) == len(values) and len(set(keys)) == len(values),
           f"{len(got_rows)} rows ({len(set(keys))} distinct) for {len(values)} runs")  # fmt: skip
    v.clean_place(place)


def descendants(pid: int) -> set[int]:
    """Every live process under ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            children.setdefault(ppid, []).append(int(d))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _signal_case(sig: int, code: int, n_values: int, wait_first: float):
    """A sweep of ``n_values`` stay runs, signalled 3 s after its first output (or after
    ``wait_first`` s of silence)."""

    def body(place: Place, v: Verdict):
        v.expected = (f"progress within {FIRST_OUTPUT_SECONDS:.0f} s; exit {code} within "
                      f"{SIGNAL_SECONDS:.0f} s of {signal.Signals(sig).name}, workers and "
                      "scratch space gone")  # fmt: skip
        sw = place.work / "big.toml"
        sw.write_text(STAY.format(values="[" + ", ".join(f"{1.0 + i}" for i in range(n_values))
                                  + "]"))  # fmt: skip
        args = ["sweep", "big.toml", "--out", "out", "--workers", "1"]
        start = time.monotonic()
        proc = subprocess.Popen(FW + args, cwd=place.work, env=place.env(), text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                start_new_session=True)  # fmt: skip
        seen: list[tuple[float, str, str]] = []

        def reader(stream, name):
            buf = ""
            while True:
                ch = stream.read(1)
                if not ch:
                    break
                buf += ch
                if ch in "\n\r":
                    seen.append((time.monotonic() - start, name, buf.strip()))
                    buf = ""
            if buf:
                seen.append((time.monotonic() - start, name, buf.strip()))

        threads = [threading.Thread(target=reader, args=(proc.stdout, "out"), daemon=True),
                   threading.Thread(target=reader, args=(proc.stderr, "err"), daemon=True)]
        for t in threads:
            t.start()
        while not seen and proc.poll() is None and time.monotonic() - start < wait_first:
            time.sleep(0.05)
        first_at = seen[0][0] if seen else None
        if seen:
            time.sleep(3.0)  # let the runs begin
        kids = descendants(proc.pid)
        sent = time.monotonic()
        if proc.poll() is None:
            proc.send_signal(sig)
        try:
            proc.wait(timeout=SIGNAL_SECONDS + SIGNAL_GRACE + 30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        ended = time.monotonic() - sent
        time.sleep(1.0)
        left = sorted(k for k in kids if alive(k))
        for k in left:  # processes started by this case, ended by their pids
            try:
                os.kill(k, signal.SIGKILL)
            except OSError:
                pass
        for t in threads:
            t.join(timeout=5)
        err = "\n".join(s for _, name, s in seen if name == "err")
        out = "\n".join(s for _, name, s in seen if name == "out")
        r = Run(args, proc.returncode, out, err, time.monotonic() - start)
        v.check(r, (code,), one_line=False)
        v.need(first_at is not None and first_at <= FIRST_OUTPUT_SECONDS,
               f"no output in the first {FIRST_OUTPUT_SECONDS:.0f} s" if first_at is None
               else f"first output after {first_at:.1f} s")  # fmt: skip
        v.need(ended <= SIGNAL_SECONDS + SIGNAL_GRACE, f"ended {ended:.1f} s after the signal")
        v.need(not left, f"{len(left)} worker processes left running")
        for word in ("tornado", "nanny", "CancelledError"):
            v.need(word not in err, f"stderr mentions {word}")
        n_rows = len(rows(place.work / "out")) if (place.work / "out" / "results.csv").exists() \
            else 0  # fmt: skip
        first_s = f"at {first_at:.1f} s" if first_at is not None else f"none in {wait_first:.0f} s"
        v.got = (f"{r.rc}: first output {first_s}, ended {ended:.1f} s after the signal, "
                 f"{len(kids)} children, {len(left)} left, {n_rows} rows in results.csv")
        v.clean_place(place)

    return body


case("sweep-100k-axis", "a 100,000-value axis printed nothing for over a minute")(
    _signal_case(signal.SIGTERM, 143, 100_000, 60.0))
case("sweep-sigterm", "SIGTERM did not end a sweep in 5 s; Dask's scratch space was left "
     "(33 worker folders)")(_signal_case(signal.SIGTERM, 143, 2000, 60.0))  # fmt: skip
case("sweep-ctrl-c", "Ctrl-C on a sweep: Dask's tornado and nanny tracebacks")(
    _signal_case(signal.SIGINT, 130, 2000, 60.0))


# --------------------------------------------------------------------------- the report


def _first(text: str, width: int = 160) -> str:
    ls = lines(text)
    if not ls:
        return ""
    s = ls[-1] if "Traceback" in text else ls[0]
    return s if len(s) <= width else s[: width - 1] + "…"


def _excerpt(text: str, n: int = 6, width: int = 300) -> list[str]:
    out = [ln if len(ln) <= width else ln[: width - 1] + "…" for ln in lines(text)]
    return out[:n] + ([f"... ({len(out) - n} more lines)"] if len(out) > n else [])


def run_case(name: str) -> dict:
    issue, fn = CASES[name]
    v = Verdict(expected="")
    start = time.monotonic()
    root = Path(tempfile.mkdtemp(prefix=f"hostile-{name}-"))
    try:
        place = Place(root)
        try:
            fn(place, v)
        except Exception as e:  # the harness's own failure: recorded, not clean
            v.problems.append(f"harness: {type(e).__name__}: {e}")
            v.got = v.got or "harness error"
    finally:
        shutil.rmtree(root, ignore_errors=True)
    seconds = time.monotonic() - start
    return dict(
        case=name, issue=issue, expected=v.expected, got=v.got, clean=not v.problems,
        problems=v.problems, seconds=round(seconds, 1),
        commands=[dict(command="fieldwatch " + " ".join(r.argv) if r.argv[0] != "python"
                       else " ".join(r.argv), exit=r.rc, seconds=round(r.seconds, 1),
                       stdout=_excerpt(r.out, 3), stderr=_excerpt(r.err)) for r in v.commands],
    )  # fmt: skip


def commit() -> str:
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, text=True,
                             capture_output=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src"], cwd=REPO, text=True,
                               capture_output=True).stdout.strip()  # fmt: skip
    except OSError:
        return "unknown"
    return sha + (" (src/ modified)" if dirty else "")


def _cell(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def write_report(results: list[dict], sha: str) -> None:
    clean = sum(r["clean"] for r in results)
    doc = dict(commit=sha, command=" ".join(FW), grace=f"limit + {GRACE_SECONDS:g} s + "
               f"{GRACE_FRACTION:.0%} of the limit", signal_seconds=SIGNAL_SECONDS,
               signal_grace=SIGNAL_GRACE, first_output_seconds=FIRST_OUTPUT_SECONDS,
               clean=clean, cases=len(results), results=results,
               skipped=[dict(case=c, why=w) for c, w in SKIPPED])  # fmt: skip
    (HERE / "HOSTILE.json").write_text(json.dumps(doc, indent=1, ensure_ascii=False) + "\n")
    md = [
        "# Hostile cases (issue 30), re-run through the CLI",
        "",
        f"Commit `{sha}`; `python benchmarks/hostile_cases.py`, each case through "
        f"`{' '.join(Path(a).name for a in FW)}` in a fresh temporary directory (its own "
        "working directory and TMPDIR). Clean: the exit status the README promises, no "
        "traceback, a refusal in one line naming the key or value, nothing written outside "
        "and nothing half-written (no hidden temporary file, lock or TMPDIR leftover; Dask's "
        "`dask-scratch-space` may keep its own `global.lock` and `purge.lock`, no worker "
        "folder), and a "
        f"time limit kept within the limit + {GRACE_SECONDS:g} s + {GRACE_FRACTION:.0%} of it; "
        f"a signalled sweep ends within {SIGNAL_SECONDS:g} s + {SIGNAL_GRACE:g} s.",
        "",
        "| case | issue | expected | got | clean | s |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        md.append(f"| {r['case']} | {_cell(r['issue'])} | {_cell(r['expected'])} | "
                  f"{_cell(r['got'])} | {'yes' if r['clean'] else 'no'} | {r['seconds']:.1f} |")
    bad = [r for r in results if not r["clean"]]
    if bad:
        md += ["", "## Not clean", ""]
        for r in bad:
            md.append(f"- **{r['case']}**: " + "; ".join(_cell(p) for p in r["problems"]))
            for c in r["commands"]:
                md.append(f"  - `{c['command']}` → exit {c['exit']}, {c['seconds']} s: "
                          + _cell(" / ".join(c["stderr"][:2]) or "(no stderr)"))
    md += ["", "## Skipped", ""]
    md += [f"- {c}: {w}" for c, w in SKIPPED]
    md += ["", f"{clean} of {len(results)} cases clean"]
    (HERE / "HOSTILE.md").write_text("\n".join(md) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", metavar="CASE", choices=sorted(CASES))
    ap.add_argument("--no-write", action="store_true", help="print only; no HOSTILE.md/.json")
    args = ap.parse_args()
    FW[:] = fieldwatch_command()
    sha = commit()
    print(f"commit {sha}; command {' '.join(FW)}", flush=True)
    results = []
    for name in args.only or list(CASES):
        r = run_case(name)
        results.append(r)
        print(f"{r['case']:24s} expected: {r['expected']} | got: {r['got']} | clean: "
              f"{'yes' if r['clean'] else 'no'} | {r['seconds']:.1f} s", flush=True)
        for p in r["problems"]:
            print(f"    {p}", flush=True)
    for c, w in SKIPPED:
        print(f"skipped: {c}: {w}")
    clean = sum(r["clean"] for r in results)
    print(f"{clean} of {len(results)} cases clean")
    if not args.no_write:
        write_report(results, sha)


if __name__ == "__main__":
    main()
