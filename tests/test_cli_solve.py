"""`fieldwatch solve`: exit statuses, the run directory and its files."""

import csv
import json

import numpy as np
import pytest

from fieldwatch.app.cli import main
from fieldwatch.app.scenario import load_scenario, scenario_to_toml
from fieldwatch.methods.result import load_solution
from fieldwatch.model.judge import evaluate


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
    assert "no verified solution" in err and "--max-nodes" in err  # in the CLI's words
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
    from fieldwatch.app.cli import _ProgressPrinter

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
    from fieldwatch.app.cli import ITERATION_LINE_EVERY, _ProgressPrinter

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
    from fieldwatch.app.cli import _ITERATION
    from fieldwatch.methods.direct import solve_direct

    messages = []
    solve_direct(paper_a.problem, starts=["line-0"], progress=messages.append)
    iterations = [m for m in messages if _ITERATION.search(m)]
    others = [m for m in messages if not _ITERATION.search(m)]
    assert len(iterations) >= 3 and all("objective" in m for m in iterations)
    assert others and not any("objective" in m for m in others)


# --------------------------------------------------------------------------- issue 14: reporting


def _fake(problem, **changes):
    """A small solution of ``problem`` (a straight flight, re-costed by the evaluator)."""
    import dataclasses

    from fieldwatch.methods import Solution, Status
    from fieldwatch.model.trajectory import path_from_samples

    t = np.linspace(problem.t0, problem.tf, 21)
    p = problem.p0 + np.outer(t - problem.t0, [0.5, 0.25])
    ev = evaluate(problem, path_from_samples(t, p))
    sol = Solution.from_evaluation(
        problem,
        "gradient",
        Status.VERIFIED,
        "fake",
        ev,
        kind="first-order",
        verification={"min_eig_Sigma": ev.min_eig_Sigma},
    )
    return dataclasses.replace(sol, **changes)


#: the gradient method's candidate records: one never descended (no cost), two descended
GRADIENT_CANDIDATES = [
    {"candidate": "stay", "start_cost": 3000.0, "descended": False},
    {
        "candidate": "line-0",
        "start_cost": 2900.0,
        "descended": True,
        "cost": 2800.0,
        "converged": False,
        "verified": False,
        "gradient_norm": 3.0,
        "iterations": 150,
        "seconds": 0.4,
        "end_position": [20.0, 25.0],
    },
    {
        "candidate": "spot-1",
        "start_cost": 2950.0,
        "descended": True,
        "cost": 2856.0,
        "converged": True,
        "verified": False,
        "gradient_norm": 1e-9,
        "iterations": 40,
        "seconds": 0.2,
        "end_position": [0.0, 0.0],
    },
]

UNVERIFIED_FIRST_ORDER = {
    "kind": "first-order",
    "cost_solver": 2800.1,
    "discretisation_error": 4.0e-5,
    "refinement_change": float("inf"),
    "gradient_relative": 1.3e-3,
    "steps": 200,
}


def _use_solver(monkeypatch, make):
    """``fieldwatch solve`` gets ``make(problem)`` instead of solving."""
    import fieldwatch.app.solve

    monkeypatch.setattr(
        fieldwatch.app.solve, "solve_scenario", lambda scenario, **kw: make(scenario.problem)
    )


def test_a_best_found_unverified_answer_is_written_and_plotted_exit_1(
    tmp_path, monkeypatch, capsys
):
    message = "stopped by the time limit; best found, optimality not verified: the gradient ..."

    def make(problem):
        diagnostics = {"candidates": GRADIENT_CANDIDATES, "chosen": "line-0", "levels": []}
        verification = dict(UNVERIFIED_FIRST_ORDER, min_eig_Sigma=1.0)
        return _fake(
            problem,
            success=False,
            status=3,
            message=message,
            verification=verification,
            diagnostics=diagnostics,
        )

    _use_solver(monkeypatch, make)
    out = tmp_path / "run"
    assert main(["solve", "paper-a", "--quiet", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    first = captured.out.splitlines()[0]
    assert first == f"paper-a: {message}"
    assert "verification: NOT verified (status 3; figures of the first-order check)" in captured.out
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "not verified" in err[0] and str(out) in err[0]
    summary = json.loads((out / "solution.json").read_text())
    assert summary["success"] is False and summary["status"] == 3
    assert summary["message"] == message
    assert np.isfinite(summary["cost"])
    # the picture of an unverified run, with the gradient's candidate records
    assert main(["plot", str(out)]) == 0
    assert "NOT verified" in capsys.readouterr().out
    for name in ("maps.png", "field.png", "diagnostics.png"):
        assert (out / name).stat().st_size > 0
    assert main(["simulate", str(out), "--runs", "2", "--out", str(tmp_path / "sim")]) == 0
    assert "NOT verified" in capsys.readouterr().out


def test_an_unverified_message_without_the_words_gets_them_first(tmp_path, monkeypatch, capsys):
    _use_solver(monkeypatch, lambda pr: _fake(pr, success=False, status=2, message="IPOPT said"))
    assert main(["solve", "paper-a", "--quiet", "--out", str(tmp_path / "run")]) == 1
    first = capsys.readouterr().out.splitlines()[0]
    assert first == "paper-a: best found, optimality not verified: IPOPT said"


@pytest.mark.parametrize(
    "changes, said",
    [
        ({"t": np.empty(0), "p": np.empty((0, 2)), "u": np.empty((0, 2))}, "IPOPT gave up"),
        ({"verification": {"cost_solver": 2801.5}}, "the solver's own J = 2801.5,"),
        ({"verification": {"kind": "none", "cost_solver": 2801.5}}, "own J = 2801.5,"),
    ],
)
def test_no_recosted_trajectory_writes_nothing(tmp_path, monkeypatch, capsys, changes, said):
    nan = float("nan")

    def make(problem):
        return _fake(
            problem,
            success=False,
            status=3,
            message="IPOPT gave up",
            cost=nan,
            control_cost=nan,
            estimation_cost=nan,
            terminal_cost=nan,
            **changes,
        )

    _use_solver(monkeypatch, make)
    out = tmp_path / "run"
    assert main(["solve", "paper-a", "--quiet", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fieldwatch: no verified solution: IPOPT gave up")
    assert said in err[0] and "nothing written" in err[0]
    assert captured.out == "" and not out.exists()


def test_the_summary_says_which_verification_and_prints_its_figures(tmp_path, paper_a):
    from fieldwatch.app.cli import solve_summary

    pr = paper_a.problem
    pmp = {
        "kind": "pmp",
        "cost_relative_error": 3.9e-13,
        "bvp_max_rms_residual": 1.0e-6,
        "hamiltonian_relative_drift": 1.4e-10,
        "u_tf_norm": 0.0,
        "min_eig_Sigma": 2.27,
    }
    lines = solve_summary("paper-a", _fake(pr, method="auto", verification=pmp), tmp_path)
    text = "\n".join(lines)
    assert lines[0] == "paper-a: fake"
    assert "verification: PMP-verified" in text
    assert "BVP max rms residual         1.00e-06" in text
    assert "Hamiltonian drift            1.40e-10 relative" in text
    assert "solver vs evaluator cost     3.90e-13 relative" in text
    # first order, with some of its keys missing: only those present are printed
    first = {"kind": "first-order", "gradient_relative": 5.8e-10, "refinement_change": 3.4e-9}
    text = "\n".join(solve_summary("paper-a", _fake(pr, verification=first), tmp_path))
    assert "verification: first-order" in text and "PMP" not in text
    assert "projected |grad J_Δ| / |J|   5.80e-10" in text
    assert "J moved on last Δt halving   3.40e-09 relative" in text
    for absent in ("discretisation", "solver vs evaluator", "time steps", "|u(tf)|", "Sigma"):
        assert absent not in text
    # the gradient's cost_solver is J_Δ: its disagreement is labelled the discretisation error
    full = dict(UNVERIFIED_FIRST_ORDER, cost_relative_error=4.0e-5, u_tf_norm=1e-6)
    lines = solve_summary("paper-a", _fake(pr, verification=full), tmp_path)
    text = "\n".join(lines)
    assert "J_Δ vs evaluator J           4.00e-05 relative (discretisation)" in text
    assert "J moved on last Δt halving   not measured (one grid only)" in text
    assert "time steps                   200" in text and "solver vs evaluator" not in text
    assert not any(w in text for w in ("nan", "inf"))
    # the direct method: IPOPT's convergence; nothing at all: no figures, no crash
    direct = {
        "kind": "ipopt",
        "cost_relative_error": 3.5e-11,
        "ipopt_iterations": 5,
        "ipopt_status": "Solve_Succeeded",
    }
    direct["hamiltonian_drift"] = 6.9e-5
    text = "\n".join(solve_summary("paper-a", _fake(pr, method="direct", verification=direct), "d"))
    assert "verification: IPOPT converged (the KKT" in text and "IPOPT iterations" in text
    # the kind is the method's word, never guessed from keys: a plug-in's own kind, and none
    own = {"kind": "toy-check", "cost_relative_error": 1e-12, "ipopt_iterations": 5}
    text = "\n".join(solve_summary("paper-a", _fake(pr, verification=own), "d"))
    assert "verification: the method's own check (toy-check)" in text
    assert "solver vs evaluator cost" in text and "IPOPT" not in text
    lines = solve_summary("paper-a", _fake(pr, verification={}), "d")
    assert lines[5] == "  verification: the method's own check (undeclared)"
    assert lines[6].startswith("  ends at")
    # not verified: says so, with the figures of the check it was put to
    unverified = _fake(pr, success=False, status=2, message="x", verification=pmp)
    text = "\n".join(solve_summary("paper-a", unverified, "d"))
    assert (
        "NOT verified (status 2; figures of the PMP check)" in text and "PMP-verified" not in text
    )


OPTIMA = [
    {
        "cost": 2791.605337,
        "count": 2,
        "starts": ["spot-21", "line-0"],
        "end_position": [20.0, 25.0],
    },
    {"cost": 2855.99, "count": 1, "starts": ["stay"], "end_position": [1e-12, 2e-12]},
]


def test_optima_lines():
    from fieldwatch.app.cli import OPTIMA_SHOWN, STARTS_SHOWN, optima_lines

    assert optima_lines({}) == [] and optima_lines({"optima": []}) == []
    assert optima_lines(None) == [] and optima_lines({"candidates": GRADIENT_CANDIDATES}) == []
    assert optima_lines({"optima": OPTIMA}) == [
        "  local optima met: 2",
        "    J = 2791.605337 (2 starts: spot-21, line-0), ends at (20, 25)",
        "    J = 2855.99 (1 start: stay), ends at (0, 0)",
    ]
    many = [
        {"cost": 100.0 + k, "count": 6, "starts": [f"s{i}" for i in range(6)]}
        for k in range(OPTIMA_SHOWN + 3)
    ]
    many.insert(1, {"cost": "bad"})  # a malformed entry is skipped, not a crash
    lines = optima_lines({"optima": many})
    assert len(lines) == OPTIMA_SHOWN + 2
    assert lines[0] == f"  local optima met: {OPTIMA_SHOWN + 3}"
    shown = ", ".join(f"s{i}" for i in range(STARTS_SHOWN))
    assert lines[1] == f"    J = 100 (6 starts: {shown}, ...)"
    assert lines[-1] == "    ... and 3 more (solution.json)"


def test_the_optima_are_printed_after_the_summary(tmp_path, monkeypatch, capsys):
    _use_solver(monkeypatch, lambda pr: _fake(pr, diagnostics={"optima": OPTIMA}))
    out = tmp_path / "run"
    assert main(["solve", "paper-a", "--quiet", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    at = lines.index("  local optima met: 2")
    assert lines[at - 1].startswith("  wall time") and len(lines) == at + 3
    assert json.loads((out / "solution.json").read_text())["diagnostics"]["optima"] == OPTIMA


@pytest.mark.slow
def test_a_time_limit_that_cuts_the_gradient_solve_writes_its_best(tmp_path, capsys, paper_b):
    """A real cut: 8 s of paper-b's gradient solve stretched to tf = 1000 s.

    2-4 s of set-up (JAX compiling, the starts costed) before the first
    descent, which the limit covers twice over; the whole solve of tf = 120 s
    takes about 8 s on a quiet machine, so tf = 1000 s (10,000 steps) is cut
    well before it ends.
    """
    from fieldwatch.budget import Budget
    from fieldwatch.methods.baselines import stay

    text = scenario_to_toml(paper_b).replace("tf = 10.0", "tf = 1000.0")
    assert "tf = 1000.0" in text
    scen = tmp_path / "long.toml"
    scen.write_text(text)
    out = tmp_path / "run"
    args = ["solve", str(scen), "--method", "gradient", "--time-limit", "8", "--quiet"]
    assert main(args + ["--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert "optimality not verified" in captured.out.splitlines()[0]
    summary = json.loads((out / "solution.json").read_text())
    assert summary["success"] is False and "not verified" in summary["message"]
    assert summary["status"] == 3  # the time limit
    assert summary["wall_time"] <= 8.0 + Budget(8.0).slack
    problem = load_scenario(str(out / "scenario.toml")).problem
    sol = load_solution(out)
    ev = evaluate(problem, sol.t, sol.p, sol.u)
    assert ev.cost == pytest.approx(summary["cost"], rel=1e-8)
    assert summary["cost"] < stay(problem).cost  # better than never moving
    assert main(["plot", str(out), "--what", "diagnostics"]) == 0
