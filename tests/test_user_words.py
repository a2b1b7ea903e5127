"""Messages in the user's words (issue 30): TOML keys in a file's errors, flags in the flags'
errors, and the default directory named as such when --out was not given."""

from __future__ import annotations

import pytest

from fieldwatch.app.cli import main
from fieldwatch.app.scenario import load_scenario, scenario_to_toml


def _err(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


def test_a_scenario_files_unknown_key_is_answered_in_toml_keys(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(scenario_to_toml(load_scenario("paper-a")) + "\n[solver]\nmaxnodes = 5\n")
    assert main(["solve", str(path), "--out", str(tmp_path / "o")]) == 2
    (line,) = _err(capsys)
    assert "solver.maxnodes is not a known key of [solver] (initial_nodes, max_nodes, tol)" in line
    assert "--max-nodes" not in line and "--tol" not in line


def test_a_flags_error_names_the_flag(capsys):
    assert main(["solve", "paper-a", "--max-nodes", "0"]) == 2
    assert _err(capsys) == ["fieldwatch: error: --max-nodes must be a number > 0; got 0"]


@pytest.mark.parametrize(
    ("argv", "where", "marker"),
    [(["solve", "paper-a"], "runs/paper-a", "runs/<name>"),
     (["sweep", "s.toml"], "sweeps/s", "sweeps/<name>")],
)  # fmt: skip
def test_without_out_the_default_directory_is_named(tmp_path, monkeypatch, capsys, argv, where,
                                                    marker):  # fmt: skip
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text('scenario = "paper-a"\n[method]\nname = "stay"\n')
    (tmp_path / where).mkdir(parents=True)
    (tmp_path / where / "mine.txt").write_text("keep")
    assert main(argv) == 2
    (line,) = _err(capsys)
    assert line.startswith(f"fieldwatch: error: the default directory '{where}' holds files")
    assert f"({marker}, as no --out was given)" in line and "--out '" not in line
    assert (tmp_path / where / "mine.txt").read_text() == "keep"


def test_the_python_api_names_the_argument_not_an_internal_function():
    """Issue 30: ``fw.evaluate(None, ...)`` was an AttributeError, ``fw.solve(problem,
    bogus=1)`` a TypeError naming solve_scenario."""
    import fieldwatch as fw
    from fieldwatch.app.scenario import load_scenario
    from fieldwatch.errors import InputError

    with pytest.raises(InputError, match=r"^problem must be a fieldwatch.Problem; got NoneType"):
        fw.evaluate(None, [0.0, 10.0], [[0.0, 0.0], [1.0, 1.0]])
    problem = load_scenario("paper-a").problem
    with pytest.raises(InputError, match=r"^fieldwatch.solve: unknown option 'bogus'; the options"
                       r" are tol, max_nodes, time_limit, verbose, progress, seed$") as info:
        fw.solve(problem, bogus=1)
    assert info.value.param == "bogus" and "solve_scenario" not in str(info.value)
