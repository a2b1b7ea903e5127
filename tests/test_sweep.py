"""Tests for sweeps (:mod:`fieldwatch.app.sweep`) and the seed of a method's random starts."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from fieldwatch.app import sweep_results
from fieldwatch.app.scenario import parse_scenario
from fieldwatch.app.sweep import check_sweep_dir, load_sweep, parse_sweep, run_sweep
from fieldwatch.errors import InputError
from fieldwatch.methods import Options, get_method
from fieldwatch.methods.contract import candidate_records
from fieldwatch.methods.starts import start_library

# --------------------------------------------------------------------------- seeds (Options.seed)


def test_options_seed_is_checked():
    assert Options(seed=3).seed == 3
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(InputError, match="seed") as info:
            Options(seed=bad)
        assert info.value.param == "seed"


def test_start_library_random_loops_follow_the_seed(paper_b):
    t = np.linspace(paper_b.problem.t0, paper_b.problem.tf, 101)
    a, b, c = (dict(start_library(paper_b.problem, t, seed=s)) for s in (0, 0, 1))
    randoms = [k for k in a if k.startswith("random-")]
    assert randoms
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert any(not np.array_equal(a[k], c[k]) for k in randoms)
    # another seed also moves the spots, circles and tours (a global search starts elsewhere);
    # the stay and the flights to the centres are the same for every seed
    moved = {"spot", "circle", "tour"}
    for k in a:
        kind = k.split("-")[0]
        if kind in moved:
            assert not np.allclose(a[k], c[k]), k
        elif kind in ("stay", "line"):
            assert np.array_equal(a[k], c[k]), k


@pytest.mark.parametrize("method", ["gradient", "auto"])
def test_seed_reaches_the_gradient_starts(paper_b, method):
    """Options.seed seeds the random loops: same seed, same result; another, other starts."""
    solve = get_method(method).solve

    def run(seed):
        sol = solve(paper_b.problem, seed=seed, time_limit=60)
        records = candidate_records(sol.diagnostics)
        starts = {r.start: r.start_cost for r in records if r.start.startswith("random-")}
        return sol, starts

    s0, starts0 = run(0)
    s1, starts1 = run(1)
    assert starts0 and starts0 != starts1
    if method == "gradient":  # auto's determinism is its gradient stage's
        s0b, starts0b = run(0)
        assert starts0 == starts0b and s0.cost == s0b.cost


# --------------------------------------------------------------------------- sweep files

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sweep-paper-b.toml"


def _sweep(text: str, **kw):
    return parse_sweep(textwrap.dedent(text), source="test.toml", **kw)


def test_example_sweep_file_is_twelve_runs():
    sweep = load_sweep(EXAMPLE)
    assert sweep.method == "gradient" and sweep.options == {"time_limit": 60.0}
    assert sweep.axes == {"sensor.R": [1.0, 10.0, 100.0]}
    assert sweep.seeds == (0, 1, 2, 3)
    assert len(sweep.runs) == 12 and len({r.key for r in sweep.runs}) == 12
    assert [p["sensor.R"] for p in sweep.points] == [1.0, 10.0, 100.0]
    # the point's scenario has the value put in, and nothing else changed
    sc = parse_scenario(sweep.runs[4].scenario_toml)
    assert sc.problem.R == 10.0 and sc.problem.tf == 10.0 and sweep.runs[4].seed == 0


def test_run_keys_hash_the_settings():
    a = _sweep('scenario = "paper-b"\nseeds = [3]\n[method]\nname = "gradient"\n'
               "[axes]\nsensor.R = [10]\n")
    b = _sweep('scenario = "paper-b"\nseeds = [3]\n[method]\nname = "gradient"\n'
               '[axes]\n"sensor.R" = [10.0]\n')
    assert a.runs[0].key == b.runs[0].key  # the same scenario, however written
    c = _sweep('scenario = "paper-b"\nseeds = [4]\n[method]\nname = "gradient"\n')
    d = _sweep('scenario = "paper-b"\nseeds = [4]\n[method]\nname = "gradient"\ntime_limit = 5\n')
    assert a.runs[0].key != c.runs[0].key != d.runs[0].key  # seed, options
    assert c.runs[0].key == _sweep('scenario = "paper-b"\nseeds = [4]\n[method]\n'
                                   'name = "gradient"\n[axes]\nsensor.R = [10.0]\n').runs[0].key


def test_axes_product_and_changed_horizon():
    sweep = _sweep("""
        scenario = "paper-b"
        [method]
        name = "stay"
        [axes]
        horizon.tf = [5.0, 20.0]
        constraints.u_max = [2.0, 4.0, 8.0]
        """)
    assert len(sweep.runs) == 6 and sweep.seeds is None
    sc = parse_scenario(sweep.runs[0].scenario_toml)
    assert sc.problem.tf == 5.0 and sc.problem.u_max == 2.0
    assert max(sc.plot_times) <= 5.0  # panel times past a shortened horizon dropped


@pytest.mark.parametrize(
    ("text", "param"),
    [
        ('scenaro = "paper-b"', "scenaro"),
        ("seeds = 2", "scenario"),
        ('scenario = "no-such"', "scenario"),
        ('scenario = "paper-b"\nseeds = 0', "seeds"),
        ('scenario = "paper-b"\nseeds = [1, 1]', "seeds"),
        ('scenario = "paper-b"\nseeds = 2.5', "seeds"),
        ('scenario = "paper-b"\nseeds = 3\n[method]\nname = "best-spot"', "seeds"),
        ('scenario = "paper-b"\noptima_rtol = 2', "optima_rtol"),
        ('scenario = "paper-b"\n[method]\nname = "nope"', "method.name"),
        ('scenario = "paper-b"\n[method]\nname = "best-spot"\ntol = 1e-3', "method.tol"),
        ('scenario = "paper-b"\n[method]\ntime_limit = -1', "method.time_limit"),
        ('scenario = "paper-b"\n[method]\nmax_nodes = 2.5', "method.max_nodes"),
        ('scenario = "paper-b"\n[method]\nseed = 1', "method.seed"),
        ('scenario = "paper-b"\n[axes]\nsensor.R = []', "axes.sensor.R"),
        ('scenario = "paper-b"\n[axes]\nsensor.R = 10', "axes.sensor.R"),
        ('scenario = "paper-b"\n[axes]\nsensor.R = [1, 1]', "axes.sensor.R"),
        ('scenario = "paper-b"\n[axes]\nsensor.R = [1, -1]', "axes.sensor.R"),
        ('scenario = "paper-b"\n[axes]\nsensor.Rx = [1]', "axes.sensor.Rx"),
        ('scenario = "paper-b"\n[axes]\nsensor.R.x = [1]', "axes.sensor.R.x"),
        ('scenario = "paper-b"\n[axes]\nplot.times = [[1.0]]', "axes.plot.times"),
        ('scenario = "paper-b"\n[axes]\nhorizon.tf = [-5.0]', "axes.horizon.tf"),
        ('scenario = "paper-b"\n[axes]\nbasis.centres = [[[20.0, 25.0]]]', "axes"),
        ('scenario = "paper-b"\n[axes', "sweep"),
    ],
)
def test_malformed_sweep_files_name_the_key(text, param):
    with pytest.raises(InputError, match="test.toml") as info:
        _sweep(text)
    assert info.value.param == param
    assert param in str(info.value) or param in ("sweep", "axes")


def test_relative_scenario_path_is_read_beside_the_sweep_file(tmp_path, paper_b):
    from fieldwatch.app.scenario import scenario_to_toml

    (tmp_path / "mine.toml").write_text(scenario_to_toml(paper_b))
    (tmp_path / "s.toml").write_text('scenario = "mine.toml"\n[method]\nname = "stay"\n')
    assert parse_scenario(load_sweep(tmp_path / "s.toml").runs[0].scenario_toml).problem.R == 10


def test_sweep_directory_is_checked(tmp_path):
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    (tmp_path / "file").write_text("x")
    for bad in ("other", "file"):
        with pytest.raises(InputError, match="--out") as info:
            check_sweep_dir(tmp_path / bad)
        assert info.value.param == "--out"
    assert check_sweep_dir(tmp_path / "new") == (tmp_path / "new").resolve()


def test_optima_are_costs_within_the_tolerance():
    rows = [{"status": "verified", "J": j, "seed": i} for i, j in
            enumerate([10.0, 10.0002, 12.0, 10.00005, 12.00000001])]
    rows += [{"status": "not verified", "J": 9.0, "seed": 9}, {"status": "failed",
                                                                "J": float("nan"), "seed": 8}]
    groups = sweep_results.cluster(rows, 1e-5)
    assert [len(g) for g in groups] == [2, 1, 2]  # 10.0002 is 2e-5 above 10: another optimum
    assert [g[0]["J"] for g in groups] == [10.0, 10.0002, 12.0]


# --------------------------------------------------------------------------- sweeps on a cluster


@pytest.fixture(scope="module")
def client():
    """A local Dask cluster of 2 process workers, one thread each (as the default)."""
    from fieldwatch.app.sweep import local_client

    c = local_client(2)
    yield c
    cluster = c.cluster
    c.close()
    cluster.close()


def _write(tmp_path, text: str) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(textwrap.dedent(text))
    return path


def _solved(out: Path) -> dict[str, int]:
    """Run directory -> mtime of its solution.json, for every run written."""
    return {p.parent.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*/solution.json")}


def _csv(path: Path) -> list[dict[str, str]]:
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_paper_b_twelve_runs_on_two_workers(client, tmp_path, paper_b):
    """The README's example: 3 values of R x 4 seeds of the gradient method, 2 workers."""
    from fieldwatch.methods.result import load_solution

    out = tmp_path / "sweep"
    result = run_sweep(EXAMPLE, out, client=client, progress=False)
    assert result.complete and result.computed == 12 and result.skipped == 0
    rows = _csv(out / "results.csv")
    assert len(rows) == 12 and {r["status"] for r in rows} == {"verified"}
    assert sorted({r["seed"] for r in rows}) == ["0", "1", "2", "3"]
    for r in rows:
        sol = load_solution(out / r["run"])
        assert sol.cost == pytest.approx(float(r["J"]), rel=1e-12)
        assert sol.diagnostics["sweep"]["seed"] == int(r["seed"])
    best = _csv(out / "best.csv")
    J = [float(b["J"]) for b in best]
    assert [float(b["sensor.R"]) for b in best] == [1.0, 10.0, 100.0]
    assert J[0] < J[1] < J[2]  # a noisier sensor estimates worse
    # R = 10 is paper-b itself: the gradient method's answer there, run alone
    alone = get_method("gradient").solve(paper_b.problem, seed=0, time_limit=60)
    assert J[1] == pytest.approx(alone.cost, rel=1e-8)
    optima = _csv(out / "optima.csv")
    assert sum(int(o["count"]) for o in optima) == 12  # every verified run is in one optimum
    assert (out / "summary.png").stat().st_size > 10_000
    again = run_sweep(EXAMPLE, out, client=client, progress=False)
    assert again.computed == 0 and again.skipped == 12


BEST_SPOT_SIX = """
    name = "six"
    scenario = "paper-b"
    [method]
    name = "best-spot"
    [axes]
    sensor.R = [1.0, 10.0, 100.0]
    horizon.tf = [5.0, 10.0]
    """


def test_interrupted_sweep_runs_only_what_is_missing(client, tmp_path):
    sweep = load_sweep(_write(tmp_path, BEST_SPOT_SIX))
    out = tmp_path / "out"
    seen = []

    def stop_after_two(run, row):
        seen.append(run.key)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(sweep, out, client=client, progress=False, on_run=stop_after_two)
    before = _solved(out)
    assert set(before) == set(seen)  # written before counted: exactly the two reported
    rows = _csv(out / "results.csv")  # the results of what was written, also when stopped
    assert sorted(r["status"] for r in rows) == ["missing"] * 4 + ["verified"] * 2
    rerun = []
    result = run_sweep(sweep, out, client=client, progress=False,
                       on_run=lambda run, row: rerun.append(run.key))
    assert result.complete and result.computed == 4 and result.skipped == 2
    assert not set(rerun) & set(seen) and len(rerun) == 4
    after = _solved(out)
    assert len(after) == 6 and all(after[k] == before[k] for k in before)  # not redone


def test_killed_worker_loses_no_finished_run(client, tmp_path):
    import os
    import signal

    sweep = load_sweep(_write(tmp_path, BEST_SPOT_SIX))
    out = tmp_path / "out"
    killed = {}

    def kill_a_busy_worker(run, row):
        if killed:
            return
        killed["first"] = run.key
        killed["mtime"] = _solved(out)[run.key]
        pids = client.run(os.getpid)
        busy = [addr for addr, keys in client.processing().items() if keys]
        killed["busy"] = bool(busy)  # it was running (or holding) a run
        victim = (busy or list(pids))[0]
        os.kill(pids[victim], signal.SIGKILL)
        killed["pid"] = pids[victim]

    result = run_sweep(sweep, out, client=client, progress=False, on_run=kill_a_busy_worker)
    assert killed["busy"] and killed["pid"] not in client.run(os.getpid).values()  # it died
    assert result.complete and result.computed == 6
    assert [r["status"] for r in result.rows] == ["verified"] * 6
    assert _solved(out)[killed["first"]] == killed["mtime"]  # the finished run is untouched
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it


def test_a_failing_point_is_a_row_and_the_rest_finish(client, tmp_path):
    path = _write(tmp_path, """
        scenario = "paper-b"
        [method]
        name = "stay"
        [axes]
        dynamics.A = [-0.99, 20.0]
        sensor.R = [1.0, 10.0]
        """)
    out = tmp_path / "out"
    result = run_sweep(path, out, client=client, progress=False)
    assert result.complete and result.computed == 4 and result.failed == 2
    rows = _csv(out / "results.csv")
    failed = [r for r in rows if r["status"] == "failed"]
    assert {r["dynamics.A"] for r in failed} == {"20.0"}
    assert all("Riccati" in r["message"] and r["J"] == "" for r in failed)
    assert all((out / r["run"] / "failure.json").is_file() for r in failed)
    assert [r["status"] for r in rows if r["dynamics.A"] == "-0.99"] == ["verified"] * 2
    best = _csv(out / "best.csv")
    assert [b["status"] for b in best] == ["verified", "verified", "none verified",
                                           "none verified"]
    assert run_sweep(path, out, client=client, progress=False).computed == 0  # failures kept
    retried = run_sweep(path, out, client=client, progress=False, retry_failed=True)
    assert retried.computed == 2 and retried.failed == 2


def test_cli_sweep_on_a_running_scheduler(client, tmp_path, capsys):
    from fieldwatch.app.cli import main

    path = _write(tmp_path, """
        scenario = "paper-a"
        [method]
        name = "stay"
        [axes]
        sensor.R = [1.0, 10.0]
        """)
    out = tmp_path / "out"
    address = client.scheduler.address
    assert main(["sweep", str(path), "--out", str(out), "--scheduler", address]) == 0
    captured = capsys.readouterr()
    assert "2 runs (2 points), stay on paper-a" in captured.out
    assert "sensor.R = 1.0: best J = " in captured.out
    assert "sweep: 2/2 done, 0 failed" in captured.err
    assert len(_csv(out / "results.csv")) == 2
    assert main(["sweep", str(path), "--out", str(out), "--scheduler", address, "--quiet"]) == 0
    assert "0 run now, 2 already written" in capsys.readouterr().out
    (tmp_path / "bad.toml").write_text('scenario = "paper-a"\nseeds = 0\n')
    assert main(["sweep", str(tmp_path / "bad.toml"), "--out", str(out)]) == 2
    assert "seeds must be >= 1" in capsys.readouterr().err
    assert main(["sweep", str(path), "--workers", "1", "--scheduler", address]) == 2


def test_global_search_without_axes_counts_the_optima(client, tmp_path):
    path = _write(tmp_path, """
        scenario = "paper-b"
        seeds = [0, 5]
        [method]
        name = "gradient"
        time_limit = 60
        """)
    out = tmp_path / "out"
    result = run_sweep(path, out, client=client, progress=False)
    assert result.complete and [r["status"] for r in result.rows] == ["verified"] * 2
    optima = _csv(out / "optima.csv")
    assert sum(int(o["count"]) for o in optima) == 2
    assert {s for o in optima for s in o["seeds"].split()} == {"0", "5"}
    J = sorted(r["J"] for r in result.rows)
    assert len(optima) == (1 if J[1] - J[0] <= 1e-5 * J[0] else 2)
    assert (out / "summary.png").stat().st_size > 5_000


def test_a_big_sweep_says_it_is_checking_its_points(tmp_path, monkeypatch):
    """Issue 30: a 100,000-value axis printed nothing for over a minute while every point's
    scenario was built and checked. Above PROGRESS_POINTS points the check says so first and
    then how far it has got (every PROGRESS_SECONDS; here every point, and three points are
    'big'), and without ``progress`` it says nothing."""
    import fieldwatch.app.sweep_spec as spec

    monkeypatch.setattr(spec, "PROGRESS_POINTS", 2)
    monkeypatch.setattr(spec, "PROGRESS_SECONDS", -1.0)
    lines = []
    path = _write(tmp_path, """
        name = "three"
        scenario = "paper-b"
        [method]
        name = "stay"
        [axes]
        sensor.R = [1.0, 10.0, 100.0]
        """)
    sweep = load_sweep(path, progress=lines.append)
    assert len(sweep.runs) == 3
    assert lines == ["sweep three: checking the scenarios of its 3 points",
                     "sweep three: 0 of 3 points checked", "sweep three: 1 of 3 points checked",
                     "sweep three: 2 of 3 points checked"]
    assert len(load_sweep(path).runs) == 3  # no progress given: silent
