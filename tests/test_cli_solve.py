"""`fieldwatch solve`: exit statuses, the run directory and its files."""

import csv
import json

import numpy as np
import pytest

from fieldwatch.cli import main
from fieldwatch.riccati import evaluate
from fieldwatch.scenario import load_scenario, scenario_to_toml
from fieldwatch.solution import load_solution


def test_solve_paper_a_writes_a_verified_run(tmp_path, capsys):
    out = tmp_path / "run-a"
    assert main(["solve", "paper-a", "--method", "indirect", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "J            = 2791.47" in captured.out
    assert "candidate" in captured.err  # progress on stderr
    summary = json.loads((out / "solution.json").read_text())
    for key in (
        "scenario",
        "method",
        "success",
        "status",
        "message",
        "cost",
        "control_cost",
        "estimation_cost",
        "terminal_cost",
        "diagnostics",
        "wall_time",
    ):
        assert key in summary
    assert summary["success"] is True and summary["method"] == "indirect"
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "x", "y", "ux", "uy", "trace_MSigma"]
    data = np.array(rows[1:], dtype=float)
    assert data[0, 0] == 0.0 and data[-1, 0] == 10.0
    # the CSV alone re-costs to the reported J
    problem = load_scenario(str(out / "scenario.toml")).problem
    ev = evaluate(problem, data[:, 0], data[:, 1:3], data[:, 3:5])
    assert ev.cost == pytest.approx(summary["cost"], rel=1e-9)
    sol = load_solution(out)
    assert sol.Lam.shape == (sol.t.size, 1, 1) and sol.cost == summary["cost"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp dirs left


def test_solve_bad_scenario_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[domain\nx = [0, 1]\n")
    assert main(["solve", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not valid TOML" in err[0]
    assert not (tmp_path / "x").exists()


def test_solve_mesh_limit_exits_1_with_message(tmp_path, capsys):
    text = scenario_to_toml(load_scenario("paper-a")).replace("tf = 10.0", "tf = 400.0")
    assert "tf = 400.0" in text
    scen = tmp_path / "long.toml"
    scen.write_text(text)
    out = tmp_path / "run"
    args = ["solve", str(scen), "--method", "indirect", "--max-nodes", "60", "--quiet"]
    assert main(args + ["--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "no verified solution" in err and "max_nodes" in err
    assert "Traceback" not in err
    assert not out.exists()


def test_solve_default_is_auto_gradient_then_polish(tmp_path, capsys):
    out = tmp_path / "run-auto"
    assert main(["solve", "paper-a", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "solution.json").read_text())
    assert summary["method"] == "auto" and summary["success"] is True
    diag = summary["diagnostics"]
    assert diag["path"] == "gradient -> indirect polish"
    assert diag["gradient"]["success"] and diag["polish"]["success"]
    # gradient and indirect agree on J (measured ~2e-10)
    assert abs(diag["gradient"]["cost"] - summary["cost"]) <= 1e-6 * summary["cost"]
    assert summary["cost"] == pytest.approx(2791.4712, rel=1e-6)


class _Stream:
    """A stand-in for stderr: records what is written, says whether it is a terminal."""

    def __init__(self, tty: bool):
        self.tty, self.text = tty, ""

    def isatty(self) -> bool:
        return self.tty

    def write(self, s: str) -> None:
        self.text += s

    def flush(self) -> None:
        pass


def _feed(printer, clock_values):
    times = iter(clock_values)
    printer._clock = lambda: next(times)
    printer.start = 0.0
    printer("direct: start loop (1/1)")
    for k in range(4):
        printer(f"direct loop: iter {k:4d}  objective 1.0  infeasibility 1e-3")
    printer("direct loop: verifying")
    printer.close()


def test_ipopt_iterations_share_one_updating_line_on_a_terminal():
    from fieldwatch.cli import _ProgressPrinter

    stream = _Stream(tty=True)
    _feed(_ProgressPrinter(False, stream), [0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    lines = stream.text.split("\n")
    assert lines[0].endswith("direct: start loop (1/1)")
    # the four iterations on one line, each overwriting the last (\r, clear to end)
    assert lines[1].count("\r") == 4 and lines[1].count("iter") == 4
    assert lines[1].endswith("iter    3  objective 1.0  infeasibility 1e-3\x1b[K")
    assert lines[2].endswith("direct loop: verifying")
    assert lines[3] == ""


def test_ipopt_iterations_are_thinned_in_a_log_and_quiet_prints_nothing():
    from fieldwatch.cli import ITERATION_LINE_EVERY, _ProgressPrinter

    stream = _Stream(tty=False)
    step = 0.4 * ITERATION_LINE_EVERY
    _feed(_ProgressPrinter(False, stream), [k * step for k in range(6)])
    lines = stream.text.splitlines()
    assert "\r" not in stream.text
    # iterations at 0.4, 0.8, 1.2, 1.6 intervals: the first, then the first a whole interval on
    assert [line.split("iter")[1].split()[0] for line in lines if "iter" in line] == ["0", "3"]
    assert lines[-1].endswith("direct loop: verifying")
    quiet = _Stream(tty=False)
    _feed(_ProgressPrinter(True, quiet), [0.0] * 6)
    assert quiet.text == ""


def test_the_printer_knows_the_direct_solvers_iteration_messages(paper_a):
    """The messages the real direct solver sends: iterations match, the others do not."""
    from fieldwatch.cli import _ITERATION
    from fieldwatch.solvers.direct import solve_direct

    messages = []
    solve_direct(paper_a.problem, starts=["line-0"], progress=messages.append)
    iterations = [m for m in messages if _ITERATION.search(m)]
    others = [m for m in messages if not _ITERATION.search(m)]
    assert len(iterations) >= 3 and all("objective" in m for m in iterations)
    assert others and not any("objective" in m for m in others)
