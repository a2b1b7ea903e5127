"""`fieldwatch estimate` warns, with their count, of readings the scenario does not expect
(issue 30): after tf, outside the domain, absurdly far from the prior."""

from __future__ import annotations

import numpy as np

from fieldwatch.app.scenario import load_scenario
from fieldwatch.app.simulate import reading_warnings
from fieldwatch.model.kalman import Readings


def _readings(rows):
    a = np.asarray(rows, dtype=float)
    return Readings(t=a[:, 0], p=a[:, 1:3], y=a[:, 3])


def test_plain_readings_get_no_warning():
    pr = load_scenario("paper-a").problem
    rng = np.random.default_rng(0)
    rows = [(0.1 * k, 20.0, 25.0, rng.normal()) for k in range(1, 100)]
    assert reading_warnings(pr, _readings(rows)) == []


def test_readings_outside_the_horizon_the_domain_and_the_prior_are_counted():
    pr = load_scenario("paper-a").problem  # tf = 10, domain [0, 35]^2, K = 1, R = 10
    rows = [(0.1, 20, 25, 1.0), (0.2, 1e9, 25, 1.0), (0.3, -1, 40, 1.0),
            (50, 20, 25, 1e308), (60, 20, 25, 2.0)]  # fmt: skip
    lines = reading_warnings(pr, _readings(rows))
    assert len(lines) == 3
    assert lines[0].startswith("2 of 5 readings lie after the horizon's tf = 10 (the last at t")
    assert lines[1].startswith("2 of 5 readings were taken outside the domain [0, 35] x [0, 35]")
    assert "(1e+09, 25), t = 0.2" in lines[1]
    # sqrt(C Σ0 Cᵀ + R) <= sqrt(3 + 10): 1e308 is flagged, 2.0 is not
    assert lines[2].startswith("1 of 5 readings are more than 1e+06 prior standard deviations")


def test_the_cli_prints_them_on_stderr(tmp_path, capsys):
    from fieldwatch.app.cli import main

    path = tmp_path / "r.csv"
    path.write_text("t,x,y,reading\n0.1,20,25,1.0\n0.2,20,25,1.0\n11,20,25,1.0\n")
    assert main(["estimate", "paper-a", "--readings", str(path), "--out",
                 str(tmp_path / "est")]) == 0  # fmt: skip
    err = [e for e in capsys.readouterr().err.splitlines() if e.startswith("fieldwatch:")]
    assert err == ["fieldwatch: warning: 1 of 3 readings lie after the horizon's tf = 10 "
                   "(the last at t = 11)"]  # fmt: skip


def test_a_robot_number_of_1e20_is_bad_input_naming_the_line(tmp_path, capsys):
    """It had wrapped to 2**63 - 1 as an int: an IndexError deep in the team's update."""
    from fieldwatch.app.cli import main

    path = tmp_path / "r.csv"
    path.write_text("t,x,y,reading,robot\n0.1,20,25,1.0,1\n0.2,20,25,1.0,1e20\n")
    assert main(["estimate", "team-3", "--readings", str(path), "--out",
                 str(tmp_path / "e")]) == 2  # fmt: skip
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "column robot must hold robot numbers 1, 2, ...; line 3 has 1e+20" in line
