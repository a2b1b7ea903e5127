"""The command line: scenarios, show, evaluate, and one-line errors with status 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fieldwatch import __version__, toml_io
from fieldwatch.cli import main
from fieldwatch.riccati import evaluate
from fieldwatch.scenario import load_scenario, parse_scenario, scenario_to_dict
from fieldwatch.trajectory import path_from_samples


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
    assert [line.split()[0] for line in lines] == ["paper-a", "paper-b", "paper-c"]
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
