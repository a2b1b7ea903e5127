"""The command line: scenarios, show, evaluate, and one-line errors with status 2."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from fieldwatch import __version__
from fieldwatch.app import toml_io
from fieldwatch.app.cli import main
from fieldwatch.app.scenario import load_scenario, parse_scenario, scenario_to_dict
from fieldwatch.model.judge import evaluate
from fieldwatch.model.trajectory import path_from_samples


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _assert_one_line_error(code, out, err, match):
    assert code == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("fieldwatch: error: ")
    assert "Traceback" not in err
    assert match in lines[0], lines[0]


def _write_csv(path, t, p, u=None):
    cols, header = [t, p], "t,x,y"
    if u is not None:
        cols.append(u)
        header += ",ux,uy"
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=header, comments="", fmt="%.17g")
    return path


@pytest.fixture()
def short_b(tmp_path):
    """paper-b with tf = 2, as a scenario file."""
    doc = scenario_to_dict(load_scenario("paper-b"))
    doc["name"] = "short-b"
    doc["horizon"]["tf"] = 2.0
    doc["plot"]["times"] = [0.4, 2.0]
    f = tmp_path / "short-b.toml"
    f.write_text(toml_io.dumps(doc), encoding="utf-8")
    return f


def _line_samples(problem, N=21):
    t = np.linspace(problem.t0, problem.tf, N)
    p = problem.p0 + np.outer(t - problem.t0, [2.0, -1.5])
    return t, p


def test_scenarios(capsys):
    code, out, err = _run(capsys, "scenarios")
    assert code == 0 and err == ""
    lines = out.splitlines()
    names = ["paper-a", "paper-b", "paper-c", "paper-c-periodic", "site", "team-3"]
    assert [line.split()[0] for line in lines] == names
    assert "case C" in lines[2]


@pytest.mark.parametrize("name", ["paper-a", "paper-b", "paper-c"])
def test_show_parses_back(capsys, name):
    code, out, err = _run(capsys, "show", name)
    assert code == 0 and err == ""
    assert scenario_to_dict(parse_scenario(out)) == scenario_to_dict(load_scenario(name))


def test_show_a_file(capsys, short_b):
    code, out, _ = _run(capsys, "show", str(short_b))
    assert code == 0
    assert parse_scenario(out).problem.tf == 2.0


def test_evaluate_json_matches_evaluate(capsys, short_b, tmp_path):
    pr = load_scenario(short_b).problem
    t, p = _line_samples(pr)
    csv = _write_csv(tmp_path / "line.csv", t, p)
    code, out, err = _run(capsys, "evaluate", str(short_b), "--trajectory", str(csv), "--json")
    assert code == 0 and err == ""
    got = json.loads(out)
    assert {"cost", "control_cost", "estimation_cost", "terminal_cost"} <= set(got)
    assert got["scenario"] == "short-b" and got["samples"] == 21
    ref = evaluate(pr, path_from_samples(t, p))
    for key, value in ref.parts().items():
        assert got[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
    assert got["cost"] == pytest.approx(
        got["control_cost"] + got["estimation_cost"] + got["terminal_cost"], rel=1e-14
    )
    # ½|v|²T for the straight line
    assert got["control_cost"] == pytest.approx(0.5 * (2.0**2 + 1.5**2) * 2.0, rel=1e-12)


def test_evaluate_builtin_with_u_column_and_text_output(capsys, tmp_path):
    pr = load_scenario("paper-a").problem
    t, p = _line_samples(pr, N=6)
    u = np.tile([2.0, -1.5], (t.size, 1))
    csv = _write_csv(tmp_path / "line.csv", t, p, u)
    code, out, err = _run(capsys, "evaluate", "paper-a", "--trajectory", str(csv))
    assert code == 0 and err == ""
    ref = evaluate(pr, path_from_samples(t, p, u))
    assert out.splitlines()[0] == f"scenario paper-a, trajectory {csv} (6 samples)"
    assert f"J            = {ref.cost:.10g}" in out
    assert f"control      = {ref.control_cost:.10g}" in out


def test_bad_input_missing_scenario_file(capsys, tmp_path):
    _assert_one_line_error(
        *_run(capsys, "show", str(tmp_path / "nope.toml")),
        "no built-in scenario or file of that name",
    )


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[domain\n", "not valid TOML"),
        ('name = "x"\n[domain]\nx = [0, 1]\ny = [0, 1]\n', "basis is missing"),
    ],
)
def test_bad_input_bad_scenario_file(capsys, tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text, encoding="utf-8")
    _assert_one_line_error(*_run(capsys, "show", str(f)), match)


def test_bad_input_bad_value_names_the_key(capsys, tmp_path):
    doc = scenario_to_dict(load_scenario("paper-a"))
    doc["dynamics"]["Q"] = -5.0
    f = tmp_path / "bad.toml"
    f.write_text(toml_io.dumps(doc), encoding="utf-8")
    csv = _write_csv(tmp_path / "t.csv", [0.0, 10.0], [[0.0, 0.0], [1.0, 1.0]])
    code, out, err = _run(capsys, "evaluate", str(f), "--trajectory", str(csv))
    _assert_one_line_error(code, out, err, "dynamics.Q must be symmetric positive definite")
    assert "-5" in err


def test_bad_input_missing_csv(capsys, tmp_path):
    missing = tmp_path / "nope.csv"
    _assert_one_line_error(
        *_run(capsys, "evaluate", "paper-a", "--trajectory", str(missing)),
        f"trajectory cannot read {str(missing)!r}",
    )


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,x\n0,1\n10,2\n", "must have columns t,x,y; missing y"),
        ("t,x,y\n0,0,0\n10,abc,1\n", "line 3, column x: 'abc' is not a number"),
        ("t,x,y\n0,0,0\n10,1\n", "line 3 has 2 values"),
        ("t,x,y\n10,0,0\n0,1,1\n", "column t must be strictly increasing"),
        ("", "is empty"),
    ],
)
def test_bad_input_bad_csv(capsys, tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text, encoding="utf-8")
    _assert_one_line_error(*_run(capsys, "evaluate", "paper-a", "--trajectory", str(f)), match)


def test_bad_input_trajectory_not_at_p0_or_not_spanning(capsys, tmp_path):
    f = _write_csv(tmp_path / "a.csv", [0.0, 10.0], [[5.0, 5.0], [1.0, 1.0]])
    _assert_one_line_error(
        *_run(capsys, "evaluate", "paper-a", "--trajectory", str(f)),
        "trajectory must start at p0 = [0.0, 0.0]; it starts at [5.0, 5.0]",
    )
    f = _write_csv(tmp_path / "b.csv", [0.0, 3.0], [[0.0, 0.0], [1.0, 1.0]])
    _assert_one_line_error(
        *_run(capsys, "evaluate", "paper-a", "--trajectory", str(f), "--json"),
        "trajectory must span the horizon [t0, tf] = [0.0, 10.0]",
    )


def test_usage_errors_exit_2_with_one_line(capsys):
    with pytest.raises(SystemExit) as info:
        main(["evaluate", "paper-a"])  # --trajectory is required
    assert info.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1
    assert "--trajectory" in err and err.startswith("fieldwatch evaluate: error: ")
    with pytest.raises(SystemExit) as info:
        main(["no-such-command"])
    assert info.value.code == 2
    assert len(capsys.readouterr().err.splitlines()) == 1


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"fieldwatch {__version__}"


def test_console_script_returns_2_on_bad_input(tmp_path):
    script = Path(sys.executable).with_name("fieldwatch")
    assert script.exists(), "install the project: pip install -e '.[dev]'"
    res = subprocess.run(
        [str(script), "show", str(tmp_path / "nope.toml")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert res.stdout == ""
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fieldwatch: error: ")
    assert "no built-in scenario or file of that name" in lines[0]


# ------------------------------------------------------------------ issue 11: finite or refused


def _one_line(code, out, err, status, prefix):
    assert code == status, (code, out, err)
    assert out == ""
    assert err.count("\n") == 1 and err.startswith(prefix), err
    assert "Traceback" not in err


def test_evaluate_json_of_an_overflowing_trajectory_fails_in_one_line(capsys, tmp_path):
    """Issue 11: x = 1e200 gave J = inf and --json wrote Infinity."""
    pr = load_scenario("paper-b").problem
    t = np.linspace(pr.t0, pr.tf, 21)
    p = np.tile(pr.p0, (21, 1))
    p[10, 0] = 1e200
    f = _write_csv(tmp_path / "big.csv", t, p)
    for extra in (["--json"], []):
        code, out, err = _run(capsys, "evaluate", "paper-b", "--trajectory", str(f), *extra)
        _one_line(code, out, err, 2, "fieldwatch: error: p is too large")
        assert "Infinity" not in out + err


def test_json_is_written_with_finite_numbers_only():
    from fieldwatch.app.cli import _json
    from fieldwatch.errors import NonFiniteError

    assert json.loads(_json({"J": 1.5})) == {"J": 1.5}
    for bad in (math.inf, math.nan):
        with pytest.raises(NonFiniteError, match="not finite, so not written as JSON"):
            _json({"J": bad})


def test_evaluate_knots_just_outside_the_horizon(capsys, tmp_path):
    """Issue 11: knots 1e-6 outside [t0, tf] gave a SciPy traceback."""
    pr = load_scenario("paper-b").problem
    t = np.concatenate([[-2e-6, -1e-6], np.linspace(0.1, pr.tf - 0.1, 19), [pr.tf + 1e-6]])
    f = _write_csv(tmp_path / "edge.csv", t, np.tile(pr.p0, (t.size, 1)))
    code, out, err = _run(capsys, "evaluate", "paper-b", "--trajectory", str(f), "--json")
    assert code == 0, err
    assert math.isfinite(json.loads(out)["cost"])


@pytest.mark.parametrize(
    ("text", "status", "match"),
    [
        ("\ufefft,x,y\n0,0,0\n10,0,0\n", 0, ""),  # a BOM: accepted
        ("t,x,y,t\n0,0,0,0\n10,0,0,10\n", 2, "column 't' appears twice"),
        ("t,x,y,ux\n0,0,0,0\n10,0,0,0\n", 2, "columns ux,uy go together"),
        ("t,x,y\n0,0," + "2" * 200_000 + "\n", 2, "field larger than field limit"),
    ],
)
def test_odd_trajectory_csvs(capsys, tmp_path, text, status, match):
    f = tmp_path / "odd.csv"
    f.write_text(text, encoding="utf-8")
    code, out, err = _run(capsys, "evaluate", "paper-a", "--trajectory", str(f))
    if status == 0:
        assert code == 0 and err == "" and "J            =" in out
    else:
        _assert_one_line_error(code, out, err, match)
        assert len(err) < 500


def test_unrepresentable_scenario_values_exit_2(capsys, tmp_path):
    doc = scenario_to_dict(load_scenario("paper-a"))
    doc["basis"]["K"] = 1e100
    f = tmp_path / "k.toml"
    f.write_text(toml_io.dumps(doc), encoding="utf-8")
    t, p = _line_samples(load_scenario("paper-a").problem)
    csv = _write_csv(tmp_path / "t.csv", t, p)
    code, out, err = _run(capsys, "evaluate", str(f), "--trajectory", str(csv))
    _assert_one_line_error(code, out, err, "basis.K makes the sensor's rate")


# ------------------------------------------------------------------ issue 11: fuzzing CSVs

_CELLS = st.sampled_from(
    ["0", "1", "-1", "10", "25", "1e200", "-1e200", "1e308", "1e400", "nan", "inf", "-inf",
     "", " ", "abc", "1,5", '"2"', "0x10", "1e-320", "5e-324", "1_0", "\x00", "٣"]
)  # fmt: skip
_HEADERS = st.sampled_from(
    ["t,x,y", "t,x,y,ux,uy", "t,x,y,ux", "t,x,y,t", "\ufefft,x,y", "x,y", "t, x ,y,extra", ""]
)


def _cli(argv):
    """Exit status, stdout and stderr of main(argv), run in-process."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def _check_outcome(code, out, err):
    """A success prints only finite numbers; a failure is one line, exit 1 or 2."""
    assert "Traceback" not in err
    if code == 0:
        assert not re.search(r"\b(nan|inf|Infinity|NaN)\b", out), out
    else:
        assert code in (1, 2), (code, err)
        assert out == "" or code == 1
        assert err.count("\n") == 1, err
        prefix = "fieldwatch: error: " if code == 2 else "fieldwatch: failed: "
        assert err.startswith(prefix), err


@st.composite
def _trajectory_csv(draw):
    """Near-valid trajectories of paper-a (p0 = (0, 0), tf = 10) with hostile edits."""
    header = draw(_HEADERS)
    ncol = max(1, len(header.split(",")))
    rows = draw(st.integers(0, 6))
    t = np.linspace(0.0, 10.0, max(rows, 1))
    lines = [header]
    for k in range(rows):
        cells = [repr(float(t[k])), "0", "0"] + ["0"] * (ncol - 3)
        cells = cells[:ncol]
        for _ in range(draw(st.integers(0, 2))):  # hostile edits
            j = draw(st.integers(0, ncol))
            if j == ncol:
                cells.append(draw(_CELLS))  # an extra value
            else:
                cells[j] = draw(_CELLS)
        lines.append(",".join(cells))
    return "\n".join(lines) + draw(st.sampled_from(["\n", "", "\n\n"]))


@settings(max_examples=60, deadline=None)
@given(text=_trajectory_csv())
def test_fuzz_trajectory_csvs_give_a_finite_answer_or_one_line(text):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "t.csv"
        f.write_text(text, encoding="utf-8")
        _check_outcome(*_cli(["evaluate", "paper-a", "--trajectory", str(f), "--json"]))


@st.composite
def _readings_csv(draw):
    header = draw(
        st.sampled_from(["t,x,y,reading", "t,x,y", "t,x,y,reading,t", "\ufefft,x,y,reading"])
    )
    ncol = len(header.split(","))
    lines = [header]
    times = draw(st.lists(st.sampled_from(["0.5", "1", "2", "700", "1e300", "1.7e308", "-1", "9"]),
                          max_size=4))  # fmt: skip
    for tk in times:
        cells = [tk, "0", "0", draw(st.sampled_from(["0.5", "-3", "1e300", "1e308"]))]
        cells = (cells + ["0"] * ncol)[:ncol]
        if draw(st.booleans()):
            cells[draw(st.integers(0, ncol - 1))] = draw(_CELLS)
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


@settings(max_examples=25, deadline=None)  # a success draws field.png: ~0.3 s each
@given(text=_readings_csv())
@example(text="t,x,y,reading\n1.7e308,0,0,0.5\n")  # had warned (after tf), then refused
def test_fuzz_readings_csvs_give_a_finite_answer_or_one_line(text):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "r.csv"
        f.write_text(text, encoding="utf-8")
        argv = ["estimate", "paper-a", "--readings", str(f), "--out", str(Path(d) / "out")]
        code, out, err = _cli(argv)
        _check_outcome(code, "" if code else out.split("wrote")[0], err)
        if code == 0:
            table = np.loadtxt(Path(d) / "out" / "estimate.csv", delimiter=",", skiprows=1, ndmin=2)
            assert np.all(np.isfinite(table))
