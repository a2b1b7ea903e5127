"""One budget for a solve: deadlines that stop every stage, memory refused before allocating.

The scenarios of issue 11: a stiff one (R = 1e-9, sigma = 0.01, Sigma0 = 1e6·I,
otherwise paper-a), whose collocation mesh has 350k intervals and whose
verification ran past 15 min; and 500 centres on a grid over paper-c's domain
(a Riccati state of 125,250 entries).
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest

from fieldwatch import budget as B  # noqa: N812
from fieldwatch.app.scenario import load_scenario
from fieldwatch.app.solve import solve_scenario as solve
from fieldwatch.budget import Budget, OutOfTimeError, TooLargeError
from fieldwatch.methods import Status
from fieldwatch.methods import collocation as Co  # noqa: N812
from fieldwatch.methods import direct as D  # noqa: N812
from fieldwatch.methods.indirect import solve_indirect
from fieldwatch.model.judge import evaluate

PAPER_A = load_scenario("paper-a")
STILL_GUESS = """
[guess]
p = [8.0, 10.0]
"""


def _toml(name: str, base: str, **subs: str) -> str:
    from fieldwatch.app.scenario import scenario_to_toml

    text = scenario_to_toml(load_scenario(base))
    lines = []
    for line in text.splitlines():
        key = line.split("=")[0].strip()
        if key == "name":
            line = f'name = "{name}"'
        elif key in subs:
            line = f"{key} = {subs[key]}"
        lines.append(line)
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def stiff(tmp_path_factory):
    path = tmp_path_factory.mktemp("stiff") / "stiff.toml"
    path.write_text(
        _toml("stiff", "paper-a", R="1e-9", sigma="0.01", Sigma0="1000000.0"), encoding="utf-8"
    )
    return load_scenario(str(path))


@pytest.fixture(scope="module")
def grid500(tmp_path_factory):
    xs, ys = np.linspace(11, 49, 25), np.linspace(1, 34, 20)
    centres = [[float(x), float(y)] for x in xs for y in ys]
    path = tmp_path_factory.mktemp("grid") / "grid500.toml"
    text = _toml("grid500", "paper-c", centres=str(centres))
    path.write_text(text.split("[guess]")[0], encoding="utf-8")  # paper-c's guess is 3x3
    return str(path)


@pytest.fixture(scope="module", autouse=True)
def imported():
    """JAX and CasADi loaded before any clock starts: a process imports them once (1-12 s
    on a loaded 2-core machine), and no time limit can stop an import."""
    import fieldwatch.methods.collocation  # noqa: F401  (CasADi)
    import fieldwatch.methods.gradient_cost  # noqa: F401  (JAX)


@pytest.fixture()
def plenty_of_memory(monkeypatch):
    """The time limit, not this machine's memory, decides (as on a large machine)."""
    monkeypatch.setattr(B, "memory_limit", lambda: 1e15)


# --------------------------------------------------------------------------- the Budget


def test_budget_deadline_grace_and_slack():
    b = Budget(30.0, start=100.0)
    assert b.deadline == 130.0
    assert b.grace == pytest.approx(0.1 * 30 + B.GRACE_SECONDS)
    assert b.final == pytest.approx(130.0 + b.grace)
    assert b.slack == pytest.approx(0.1 * 30 + 5.0) and b.slack >= b.grace + B.SAVE_SECONDS
    assert Budget.of(b) is b and Budget.of(None).limit is None
    unlimited = Budget.of(None)
    assert not unlimited.expired() and unlimited.left() == float("inf")
    unlimited.check("anything")  # never raises


def test_budget_check_and_guard_raise_past_the_deadline():
    b = Budget(1.0, start=time.perf_counter() - 2.0)  # the clock has run out
    assert b.expired() and b.left() < 0 and not b.expired(final=True)
    with pytest.raises(OutOfTimeError, match="building the NLP stopped by the time limit of 1 s"):
        b.check("building the NLP")
    calls = []
    guarded = b.guard(calls.append, "solve_bvp")
    with pytest.raises(OutOfTimeError, match="solve_bvp stopped by the time limit"):
        guarded(1)
    assert calls == []  # not called once the deadline has passed
    b.guard(calls.append, "verification", final=True)(2)  # the grace still allows it
    assert calls == [2]


def test_check_memory_names_the_estimate(monkeypatch):
    monkeypatch.setattr(B, "memory_limit", lambda: 2.0**30)
    B.check_memory(2.0**29, "half")
    with pytest.raises(TooLargeError, match=r"X would need about 117 GiB.*more than the 1 GiB"):
        B.check_memory(117 * 2.0**30, "X")


def test_memory_limit_is_a_fraction_of_the_machine():
    assert 0 < B.memory_limit() <= B.MEMORY_FRACTION * B.machine_memory()


def test_bad_alloc_from_casadi_is_one_line():
    exc = RuntimeError("Error in Function::call\n" * 8 + "std::bad_alloc\n" * 8)
    assert B.is_out_of_memory(exc) and B.is_out_of_memory(MemoryError())
    assert not B.is_out_of_memory(RuntimeError("Riccati integration failed"))

    @B.one_line_out_of_memory("IPOPT")
    def fails():
        raise exc

    with pytest.raises(TooLargeError) as info:
        fails()
    assert str(info.value) == "IPOPT ran out of memory (std::bad_alloc); try a smaller problem"


# --------------------------------------------------------------------------- the evaluator


def test_evaluate_stops_at_its_deadline():
    pr = load_scenario("paper-c").problem
    path = dict(D.plain_starts(pr))["loop"]  # about 100 s at the default rtol
    start = time.perf_counter()
    with pytest.raises(OutOfTimeError, match=r"Riccati integration stopped by the time limit at t"):
        evaluate(pr, path, deadline=start + 0.2)
    assert time.perf_counter() - start < 20.0  # a fifth of the whole integration, at most


def test_evaluate_with_a_deadline_passed_stops_at_once():
    pr = PAPER_A.problem
    path = dict(D.plain_starts(pr))["line-0"]
    with pytest.raises(OutOfTimeError, match=r"at t = 0 of \[0, 10\]"):
        evaluate(pr, path, deadline=time.perf_counter())
    assert evaluate(pr, path, deadline=time.perf_counter() + 60).cost > 0  # in time: as before


def test_evaluate_refuses_500_centres_before_allocating(grid500):
    """Radau on the packed Σ would need the 125,251² Jacobian; it is refused before
    allocating (``"auto"`` takes the scalable evaluator at this n, with no such matrix)."""
    pr = load_scenario(grid500).problem
    t = np.linspace(pr.t0, pr.tf, 11)
    p = np.tile(pr.p0, (t.size, 1))
    tracemalloc.start()
    start = time.perf_counter()
    try:
        with pytest.raises(TooLargeError, match=r"n = 500: 125,251 states.*GiB of memory"):
            evaluate(pr, t, p, integrator="radau")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - start < 20.0
    assert peak < 50e6  # the 125,251² Jacobian (117 GiB) was never allocated


# --------------------------------------------------------------------------- the NLP's size


@pytest.mark.parametrize("name, exact", [("paper-a", True), ("paper-c", False)])
def test_nlp_size_estimate_matches_casadi(name, exact):
    pr = load_scenario(name).problem.replace(tf=2.0)
    N = 12
    size = Co.nlp_size(pr, N, 3)
    tr = Co.transcribe(
        pr, np.linspace(pr.t0, pr.tf, N + 1), Co.radau_scheme(3), obj_scale=1.0, ipopt={}
    )
    jac = tr.solver.get_function("nlp_jac_g").sparsity_out(1).nnz()
    hess = tr.solver.get_function("nlp_hess_l").sparsity_out(0).nnz()
    assert size.variables == tr.lbx.size and size.constraints == tr.lbg.size
    if exact:
        assert (size.jacobian_nonzeros, size.hessian_nonzeros) == (jac, hess)
    else:  # an upper bound, close
        assert jac <= size.jacobian_nonzeros <= 1.15 * jac
        assert hess <= size.hessian_nonzeros <= 1.15 * hess


def test_the_500_centre_nlp_is_refused_without_building(grid500, monkeypatch):
    pr = load_scenario(grid500).problem

    def never(*args, **kwargs):
        raise AssertionError("the NLP must not be built")

    monkeypatch.setattr(Co, "_transcribe", never)
    start = time.perf_counter()
    with pytest.raises(TooLargeError, match=r"collocation NLP \(1 interval, .* GiB of memory"):
        D.solve_direct(pr, time_limit=30)
    assert time.perf_counter() - start < 30.0


def test_an_nlp_over_memory_is_refused_with_its_estimate(monkeypatch):
    monkeypatch.setattr(B, "memory_limit", lambda: 2.0**30)  # a 1 GiB machine
    with pytest.raises(TooLargeError, match=r"100,000 intervals.*about 6.\d+ GiB"):
        Co.check_nlp(PAPER_A.problem, 100_000, 3, None)


def test_an_nlp_that_cannot_be_built_in_time_is_not_built(plenty_of_memory):
    b = Budget(5.0)
    with pytest.raises(OutOfTimeError, match=r"would take about 1\d\d s to build.*not built"):
        Co.check_nlp(PAPER_A.problem, 100_000, 3, b)
    Co.check_nlp(PAPER_A.problem, 50, 3, b)  # a small one is


# --------------------------------------------------------------------------- whole solves


def test_stiff_direct_returns_within_its_time_limit(stiff, plenty_of_memory):
    limit = 3.0
    start = time.perf_counter()
    sol = solve(stiff, method="direct", time_limit=limit)
    elapsed = time.perf_counter() - start
    assert elapsed < limit + Budget(limit).slack
    assert not sol.success and sol.status == Status.TIME_LIMIT
    assert "time limit" in sol.message and "not built" in sol.message


def test_stiff_auto_returns_an_answer_within_its_time_limit(stiff):
    """The gradient method's cost does not grow with the stiffness: an answer in time.

    The baselines' screening does (20,000 steps here: best-spot alone took 16 s at load 4);
    auto stops them at half the limit (:func:`test_every_baseline_stops_at_its_deadline`)."""
    limit = 8.0
    start = time.perf_counter()
    sol = solve(stiff, method="auto", time_limit=limit)
    assert time.perf_counter() - start < limit + Budget(limit).slack
    assert sol.t.size > 2 and np.isfinite(sol.cost)
    assert sol.success or "time limit" in sol.message


@pytest.mark.parametrize(
    "name", ["stay", "best-spot", "loop", "lawnmower", "greedy", "random-loops"]
)
def test_every_baseline_stops_at_its_deadline(stiff, name):
    from fieldwatch.methods.patrols import run_baseline

    with pytest.raises(OutOfTimeError, match="stopped by the time limit"):
        run_baseline(stiff.problem, name, deadline=time.perf_counter())


def test_stiff_direct_on_this_machine_is_refused_or_stopped(stiff):
    """Here (24 GB) the stiff NLP's 21.7 GiB exceed the memory allowed; on a larger
    machine the time limit stops it. Either way: quickly, and saying why."""
    start = time.perf_counter()
    try:
        sol = solve(stiff, method="direct", time_limit=3.0)
    except TooLargeError as exc:
        assert "refused before allocating" in str(exc)
    else:
        assert not sol.success and "time limit" in sol.message
    assert time.perf_counter() - start < 3.0 + Budget(3.0).slack


def test_stiff_indirect_returns_within_its_time_limit(stiff):
    limit = 3.0
    start = time.perf_counter()
    sol = solve_indirect(stiff.problem, time_limit=limit)
    elapsed = time.perf_counter() - start
    assert elapsed < limit + Budget(limit).slack
    assert "time limit" in sol.message
    if not sol.success:
        assert sol.status == Status.TIME_LIMIT


def _stopped_ipopt(monkeypatch):
    """IPOPT stopped at its first iteration, then the clock run out: the fake returns once
    the deadline it was given has passed, however fast the work before it was."""
    real = D.solve_nlp

    def fake(tr, w0, *, label="", deadline=None):
        res = real(tr, w0, label=label, deadline=time.perf_counter())
        time.sleep(max(deadline - time.perf_counter(), 0.0) + 0.05)
        return res

    monkeypatch.setattr(D, "solve_nlp", fake)


#: time for the NLP's transcription and the start's Σ before IPOPT, on a busy machine
IPOPT_LIMIT = 4.0


def test_direct_stopped_by_the_time_limit_returns_its_last_iterate_re_costed(monkeypatch):
    _stopped_ipopt(monkeypatch)
    pr = PAPER_A.problem
    sol = D.solve_direct(pr, starts=["line-0"], time_limit=IPOPT_LIMIT)
    assert not sol.success and sol.status == Status.TIME_LIMIT
    assert sol.verification["ipopt_status"] == "User_Requested_Stop"
    assert "stopped by the time limit of 4 s" in sol.message
    assert "last iterate re-costed by the evaluator" in sol.message
    assert sol.cost == pytest.approx(evaluate(pr, sol.t, sol.p, sol.u).cost, rel=1e-6)


def test_direct_says_when_its_last_iterate_could_not_be_re_costed(monkeypatch):
    _stopped_ipopt(monkeypatch)
    monkeypatch.setattr(B, "GRACE_FRACTION", 0.0)
    monkeypatch.setattr(B, "GRACE_SECONDS", 0.0)  # no time left to verify
    sol = D.solve_direct(PAPER_A.problem, starts=["line-0"], time_limit=IPOPT_LIMIT)
    assert not sol.success and sol.status == Status.TIME_LIMIT
    assert "not re-costed" in sol.message and "the NLP's own J" in sol.message
    assert np.isnan(sol.cost) and sol.p.shape[0] == sol.t.size  # the trajectory is there


def test_cli_direct_refuses_500_centres_in_one_line(grid500, tmp_path, capsys):
    from fieldwatch.app.cli import main

    start = time.perf_counter()
    args = ["solve", grid500, "--method", "direct", "--time-limit", "30", "--quiet"]
    code = main(args + ["--out", str(tmp_path / "r")])
    assert code == 1 and time.perf_counter() - start < 40
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "refused before allocating" in err


@pytest.mark.slow
def test_cli_auto_on_500_centres_ends_within_its_time_limit(grid500, tmp_path, capsys):
    """The gradient method runs at n = 500 (O(n²) per step) but not in 20 s: one line, exit 1."""
    from fieldwatch.app.cli import main

    start = time.perf_counter()
    code = main(["solve", grid500, "--time-limit", "20", "--quiet", "--out", str(tmp_path / "r")])
    # the budget starts once the scenario is loaded (500 centres: a few seconds here), and
    # one evaluation at n = 500 (several seconds) may end past the grace
    assert time.perf_counter() - start < 20 + Budget(20).slack + 10
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1 and "Traceback" not in err
