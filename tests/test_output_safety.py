"""Output safety (issue 11): `solve` replaces only a run directory, checked before any work.

The solver is replaced by a fake that records its calls and returns a small
verified-looking solution at once, so every check here is about the output
path, not the numerics (those are in test_cli_solve.py).
"""

from __future__ import annotations

import json
import os
import stat
import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fieldwatch.app.solve
from fieldwatch import rundir
from fieldwatch.app.cli import main
from fieldwatch.app.scenario import load_scenario, scenario_to_toml
from fieldwatch.errors import InputError
from fieldwatch.methods import Status
from fieldwatch.methods.result import Solution, load_solution
from fieldwatch.model.judge import evaluate
from fieldwatch.model.trajectory import path_from_samples

RUN_NAMES = [".fieldwatch-run", "scenario.toml", "solution.json", "solution.npz", "trajectory.csv"]


def fake_solution(problem, tag: str = "new") -> Solution:
    """A small solution of ``problem`` (a straight path), made once per problem and tag."""
    key = (id(problem), tag)
    if key not in _FAKES:
        _FAKES[key] = (problem, _fake_solution(problem, tag))  # keeps problem alive: id unique
    return _FAKES[key][1]


_FAKES: dict = {}


def _fake_solution(problem, tag: str) -> Solution:
    t = np.linspace(problem.t0, problem.tf, 6)
    p = problem.p0 + np.outer(t - problem.t0, [0.5, 0.25])
    ev = evaluate(problem, path_from_samples(t, p))
    verification = dict(cost_relative_error=0.0, u_tf_norm=0.0, min_eig_Sigma=1.0, max_speed=0.6)
    return Solution.from_evaluation(
        problem, tag, Status.VERIFIED, "fake", ev, kind="pmp", verification=verification
    )


@pytest.fixture
def solves(monkeypatch):
    """Replace the solver by a fake; the list records the scenarios it was asked to solve."""
    return fake_solver(monkeypatch)


def fake_solver(monkeypatch) -> list[str]:
    """Replace the solver by a fake; returns the list of scenarios it was asked to solve."""
    calls: list[str] = []

    def solve(scenario, **kwargs):
        calls.append(scenario.name)
        return fake_solution(scenario.problem)

    monkeypatch.setattr(fieldwatch.app.solve, "solve_scenario", solve)
    return calls


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every file and directory under ``root``: contents (None for directories)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            out[os.path.relpath(os.path.join(dirpath, d), root)] = None
        for f in filenames:
            out[os.path.relpath(os.path.join(dirpath, f), root)] = Path(dirpath, f).read_bytes()
    return out


def hidden(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


# --------------------------------------------------------------------------- refusals


def test_an_existing_file_is_refused_before_solving(tmp_path, solves, capsys):
    f = tmp_path / "notes.txt"
    f.write_text("keep me")
    assert main(["solve", "paper-a", "--out", str(f)]) == 2
    line = one_error_line(capsys)
    assert line.startswith("fieldwatch: error: --out ") and "not a directory" in line
    assert f.read_text() == "keep me" and solves == []


def test_a_foreign_directory_is_refused_and_kept(tmp_path, solves, capsys):
    d = tmp_path / "photos"
    d.mkdir()
    (d / "a.jpg").write_bytes(b"\xff\xd8")
    (d / "solution.json").write_text("{}")  # a run file name alone does not make a run
    before = snapshot(tmp_path)
    assert main(["solve", "paper-a", "--out", str(d)]) == 2
    line = one_error_line(capsys)
    assert "not a fieldwatch run" in line and "a.jpg" in line
    assert snapshot(tmp_path) == before and solves == []


@pytest.mark.parametrize("out", [".", "", "..", "./", "sub/..", "sub/../.."])
def test_the_cwd_and_its_parents_are_refused(tmp_path, monkeypatch, solves, capsys, out):
    work = tmp_path / "work"
    (work / "sub").mkdir(parents=True)
    (work / "mine.toml").write_text("x")
    monkeypatch.chdir(work)
    before = snapshot(tmp_path)
    assert main(["solve", "paper-a", "--out", out]) == 2
    assert "current directory or one of its parents" in one_error_line(capsys)
    assert snapshot(tmp_path) == before and solves == []


def test_the_cwd_is_refused_even_when_it_is_a_run(tmp_path, monkeypatch, solves, capsys):
    run = fake_solution(load_scenario("paper-a").problem).save(tmp_path / "r")
    monkeypatch.chdir(run)
    assert main(["solve", "paper-a", "--out", "."]) == 2
    assert "current directory" in one_error_line(capsys)
    assert solves == []


def test_the_scenario_files_directory_is_refused(tmp_path, paper_a, solves, capsys):
    home = tmp_path / "project" / "scenarios"
    home.mkdir(parents=True)
    sc = home / "mine.toml"
    sc.write_text(scenario_to_toml(paper_a))
    before = snapshot(tmp_path)
    for out in (home, home.parent):
        assert main(["solve", str(sc), "--out", str(out)]) == 2
        assert "holds the scenario file" in one_error_line(capsys)
    assert snapshot(tmp_path) == before and solves == []


def test_a_run_directory_holding_the_scenario_is_refused(tmp_path, solves, capsys):
    run = fake_solution(load_scenario("paper-a").problem).save(
        tmp_path / "r", scenario_toml=scenario_to_toml(load_scenario("paper-a"))
    )
    assert main(["solve", str(run / "scenario.toml"), "--out", str(run)]) == 2
    assert "holds the scenario file" in one_error_line(capsys)
    assert solves == []


@pytest.mark.parametrize(
    "out, why",
    [
        ("file/run", "is not a directory"),
        ("file/deeper/run", "is not a directory"),
        ("/sys/fieldwatch-run", "cannot be written"),
        ("bad\0name", "not a usable path"),
        ("x" * 300, "cannot be written"),
    ],
)
def test_an_unwritable_out_is_refused_before_solving(
    tmp_path, monkeypatch, solves, capsys, out, why
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("in the way")
    assert main(["solve", "paper-a", "--out", out]) == 2
    assert why in one_error_line(capsys)
    assert solves == [] and hidden(tmp_path) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


# --------------------------------------------------------------------------- what may be replaced


def test_an_empty_directory_is_used(tmp_path, solves, capsys):
    d = tmp_path / "empty"
    d.mkdir()
    assert main(["solve", "paper-a", "--out", str(d), "--quiet"]) == 0
    assert sorted(p.name for p in d.iterdir()) == RUN_NAMES
    assert load_solution(d).method == "new" and hidden(tmp_path) == []


def test_a_run_directory_is_replaced_whole(tmp_path, paper_a, solves, capsys):
    old = fake_solution(paper_a.problem, tag="old").save(tmp_path / "r")
    (old / "maps.png").write_bytes(b"png")
    assert main(["solve", "paper-a", "--out", str(old), "--quiet"]) == 0
    assert sorted(p.name for p in old.iterdir()) == RUN_NAMES
    assert load_solution(old).method == "new" and hidden(tmp_path) == []


def test_a_legacy_run_directory_without_the_marker_is_replaced(tmp_path, paper_a, solves):
    old = fake_solution(paper_a.problem, tag="old").save(tmp_path / "r")
    (old / rundir.MARKER).unlink()
    (old / "diagnostics.png").write_bytes(b"png")
    assert rundir.is_run_dir(old)
    assert main(["solve", "paper-a", "--out", str(old), "--quiet"]) == 0
    assert load_solution(old).method == "new"


@pytest.mark.parametrize("extra", ["notes.txt", "sub/"])
def test_a_legacy_run_directory_with_other_things_is_refused(
    tmp_path, paper_a, solves, capsys, extra
):
    old = fake_solution(paper_a.problem, tag="old").save(tmp_path / "r")
    (old / rundir.MARKER).unlink()
    if extra.endswith("/"):
        (old / extra).mkdir()
    else:
        (old / extra).write_text("mine")
    assert not rundir.is_run_dir(old)
    assert main(["solve", "paper-a", "--out", str(old)]) == 2
    assert "not a fieldwatch run" in one_error_line(capsys)
    assert load_solution(old).method == "old" and solves == []


def test_a_symlink_to_a_foreign_directory_is_refused(tmp_path, solves, capsys):
    d = tmp_path / "real"
    d.mkdir()
    (d / "keep").write_text("x")
    (tmp_path / "link").symlink_to(d)
    assert main(["solve", "paper-a", "--out", str(tmp_path / "link")]) == 2
    one_error_line(capsys)
    assert (d / "keep").read_text() == "x" and (tmp_path / "link").is_symlink()


def test_save_itself_refuses_what_is_not_a_run(tmp_path, paper_a):
    """The API too: a directory that became foreign during the solve is kept."""
    sol = fake_solution(paper_a.problem)
    f = tmp_path / "f"
    f.write_text("x")
    d = tmp_path / "d"
    d.mkdir()
    (d / "x").write_text("y")
    for target in (f, d):
        with pytest.raises(InputError, match="^out .* it is not replaced"):
            sol.save(target)
    assert f.read_text() == "x" and (d / "x").read_text() == "y"
    assert hidden(tmp_path) == []


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077])
def test_run_directories_follow_the_umask(tmp_path, paper_a, mask):
    old = os.umask(mask)
    try:
        run = fake_solution(paper_a.problem).save(tmp_path / "r")
        replaced = fake_solution(paper_a.problem).save(run)
    finally:
        os.umask(old)
    for d in (run, replaced):
        assert stat.S_IMODE(d.stat().st_mode) == 0o777 & ~mask


# --------------------------------------------------------------------------- scenario names


@pytest.mark.parametrize(
    "name, why",
    [
        ("..", "'.' or '..'"),
        (".", "'.' or '..'"),
        ("a/b/c", "'/'"),
        ("a\\\\b", "'/' or '\\'"),
        (".hidden", "start with '.'"),
        ("tab\\there", "control characters"),
        ("nul\\u0000", "control characters"),
        ("x" * 201, "at most 200 bytes"),
    ],
)
def test_unsafe_scenario_names_are_refused_at_load(
    tmp_path, monkeypatch, paper_a, solves, capsys, name, why
):
    text = scenario_to_toml(paper_a).replace('name = "paper-a"', f'name = "{name}"')
    sc = tmp_path / "s.toml"
    sc.write_text(text)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["solve", str(sc)]) == 2
    line = one_error_line(capsys)
    assert line.startswith(f"fieldwatch: error: {sc}: name must") and why in line
    assert solves == [] and list(work.iterdir()) == []


def test_a_file_stem_is_checked_like_a_name(tmp_path, paper_a, capsys):
    text = scenario_to_toml(paper_a).replace('name = "paper-a"\n', "")
    sc = tmp_path / ".secret.toml"
    sc.write_text(text)
    assert main(["show", str(sc)]) == 2
    assert "name must not start with '.'" in one_error_line(capsys)
    ok = tmp_path / "plain name.toml"
    ok.write_text(text)
    assert load_scenario(ok).name == "plain name"


def test_the_default_out_is_runs_name_under_the_cwd(tmp_path, monkeypatch, solves, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["solve", "paper-a", "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "runs" / "paper-a").iterdir()) == RUN_NAMES
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]


# ----------------------------------------------------------------- corrupt run directories


def _corrupt(run: Path, kind: str) -> None:
    npz, js = run / "solution.npz", run / "solution.json"
    if kind == "truncated npz":
        npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])
    elif kind == "empty npz":
        npz.write_bytes(b"")
    elif kind == "text as npz":  # np.load takes it for a pickle and suggests allow_pickle
        npz.write_bytes(b"garbage\n")
    elif kind == "npz bit flip":
        data = bytearray(npz.read_bytes())
        data[len(data) // 2] ^= 0xFF
        npz.write_bytes(bytes(data))
    elif kind == "object array":
        np.savez(npz, t=np.array([{"a": 1}], dtype=object))
    elif kind == "truncated json":
        js.write_text(js.read_text()[:40])
    elif kind == "json list":
        js.write_text("[1, 2]")
    elif kind == "json bad cost":
        doc = json.loads(js.read_text())
        doc["cost"] = "lots"
        js.write_text(json.dumps(doc))
    elif kind == "json not utf-8":
        js.write_bytes(b"\xff\xfe{")
    elif kind == "deep json":
        js.write_text("[" * 100000 + "]" * 100000)


CORRUPTIONS = [
    "truncated npz",
    "empty npz",
    "text as npz",
    "npz bit flip",
    "object array",
    "truncated json",
    "json list",
    "json bad cost",
    "json not utf-8",
    "deep json",
]


@pytest.mark.parametrize("kind", CORRUPTIONS)
def test_a_corrupt_run_is_one_line_in_plot_and_simulate(tmp_path, paper_a, capsys, kind):
    run = fake_solution(paper_a.problem).save(
        tmp_path / "r", scenario_toml=scenario_to_toml(paper_a)
    )
    _corrupt(run, kind)
    for argv in (
        ["plot", str(run), "--out", str(tmp_path / "figs")],
        ["simulate", str(run), "--runs", "2", "--out", str(tmp_path / "sim")],
    ):
        assert main(argv) == 2, argv
        line = one_error_line(capsys)
        assert line.startswith(f"fieldwatch: error: run directory '{run}'"), line
        assert "allow_pickle" not in line and "pickle.load" not in line, line  # issue 30
    assert not (tmp_path / "figs").exists() and not (tmp_path / "sim").exists()


# --------------------------------------------------------------------------- fuzzing --out

PATH_CHARS = string.ascii_letters[:4] + "./\\~ -\t\n\0" + "é"
SEGMENTS = st.sampled_from(["", ".", "..", "a", "run", "file", "runs", "keep", "~", "sub"])


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    out=st.one_of(
        st.lists(SEGMENTS, min_size=1, max_size=4).map("/".join),
        st.text(PATH_CHARS, max_size=12),
    )
)
def test_fuzzed_out_paths_never_delete_anything(tmp_path_factory, paper_a, out):
    """Whatever --out is: exit 0 or 2 with one line; nothing outside a run directory is lost."""
    root = tmp_path_factory.mktemp("fuzz")
    work = root / "work"
    (work / "keep").mkdir(parents=True)
    (work / "keep" / "data.txt").write_text("precious")
    (work / "file").write_text("a file")
    (work / "sub").mkdir()
    fake_solution(paper_a.problem, tag="old").save(work / "run")
    before = snapshot(root)
    cwd = os.getcwd()
    os.chdir(work)
    calls = []
    original = fieldwatch.app.solve.solve_scenario
    fieldwatch.app.solve.solve_scenario = lambda scenario, **kw: (
        calls.append(1) or fake_solution(scenario.problem)
    )
    try:
        from contextlib import redirect_stderr, redirect_stdout
        from io import StringIO

        err = StringIO()
        with redirect_stderr(err), redirect_stdout(StringIO()):
            status = main(["solve", "paper-a", "--quiet", f"--out={out}"])
    finally:
        fieldwatch.app.solve.solve_scenario = original
        os.chdir(cwd)
    after = snapshot(root)
    lines = err.getvalue().strip().splitlines()
    assert status in (0, 2), (out, lines)
    if status == 2:
        assert len(lines) == 1 and lines[0].startswith("fieldwatch: error: --out "), lines
        assert calls == [] and after == before
    else:
        lost = [k for k in before if k not in after]
        # only the old run's own files may go, when the old run itself was the target
        assert all(k.startswith(os.path.join("work", "run")) for k in lost), (out, lost)
    assert not [k for k in after if os.path.basename(k).startswith(".fieldwatch-probe")]
    new_hidden = [k for k in after if k not in before and os.path.basename(k).startswith(".")]
    # hidden only if asked for (--out .x/.y): never a save's temporary folder
    if status == 0:
        target = (work / out).resolve()
        asked = {target, *target.parents}
        assert all((root / k) in asked or target in (root / k).parents for k in new_hidden), (
            out,
            new_hidden,
        )
