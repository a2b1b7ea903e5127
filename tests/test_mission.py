"""fieldwatch mission (app/mission): the world against closed forms, the robot's side, the
comparison, resuming after an interruption, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fieldwatch.app.mission import (
    Mission,
    World,
    check_truth,
    fly_fixed,
    mission_settings,
    plan_once,
    run_mission,
)
from fieldwatch.errors import InputError
from fieldwatch.model.field import Domain, RBFBasis
from fieldwatch.model.judge import evaluate
from fieldwatch.model.problem import Problem


def _small(**kw) -> Problem:
    base = dict(
        domain=Domain((0.0, 10.0), (0.0, 10.0)),
        basis=RBFBasis(centres=[[5.0, 5.0], [7.0, 3.0]], sigma=2.0, K=1.0),
        A=-0.5, Q=1.0, R=0.5, Sigma0=2.0, p0=[3.0, 3.0], tf=3.0, name="small",
    )  # fmt: skip
    base.update(kw)
    return Problem(**base)


#: generous compute for each re-plan: the tests' numbers must not depend on the machine
SLOW_MACHINE = 120.0


def test_the_world_samples_the_stationary_field_and_the_readings_noise():
    # n = 1 in its stationary state: Var x = Q / (2|a|) at every time; a reading's noise R/h
    pr = Problem(domain=Domain((0.0, 10.0), (0.0, 10.0)),
                 basis=RBFBasis(centres=[[5.0, 5.0]], sigma=2.0, K=1.0),
                 A=-0.5, Q=1.0, R=0.5, Sigma0=1.0, p0=[5.0, 5.0], tf=2.0)  # fmt: skip
    x = np.concatenate([World(pr, 0.1, seed).x_mid[:, 0] for seed in range(400)])
    assert np.var(x) == pytest.approx(1.0, rel=0.06)  # 8,000 samples, correlated in time
    w = World(pr, 0.1, 0)
    q = np.tile([5.0, 5.0], (w.N, 1, 1))
    noise = w.readings(0, w.N, q)[:, 0] - w.x_mid[:, 0]  # C(centre) = K = 1
    assert np.allclose(noise, np.sqrt(0.5 / 0.1) * w.eps[:, 0])


def test_the_measured_error_averages_to_the_estimation_cost():
    # Theorem 1: E ∫ eᵀGe dt = ∫ tr(GΣ) dt along the path, for the filter on the true model
    pr = _small(estimation_weight=1.0)
    t = np.linspace(pr.t0, pr.tf, 61)
    p = pr.p0 + np.stack([t, 0.5 * t], axis=1)
    u = np.tile([1.0, 0.5], (t.size, 1))
    from fieldwatch.model.trajectory import path_from_samples

    path = path_from_samples(t, p, u)
    totals = [fly_fixed("oracle", path, pr, World(pr, 0.01, s)).total for s in range(300)]
    expected = evaluate(pr, t, p, u).estimation_cost
    mean, se = np.mean(totals), np.std(totals, ddof=1) / np.sqrt(len(totals))
    assert abs(mean - expected) < 3 * se + 1e-3 * expected, (mean, se, expected)


def test_a_mission_from_python_replans_from_where_the_robot_is():
    pr = _small()
    st = mission_settings(pr, replan_every=1.0, horizon=2.0, plan_seconds=SLOW_MACHINE)
    mission = Mission(pr, st)
    plan = mission.replan(pr.t0, pr.p0)
    assert plan.t0 == pytest.approx(0.0) and plan.tf == pytest.approx(2.0)
    np.testing.assert_allclose(plan.p(0.0), pr.p0, atol=1e-12)
    # fly a second, give it readings, re-plan from the position reached
    world = World(pr, st.step, 0)
    k = int(round(1.0 / st.step))
    q = np.asarray(plan.p(world.t_mid[:k])).reshape(k, 1, 2)
    mission.add_readings(world.t_mid[:k], q[:, 0], world.readings(0, k, q)[:, 0])
    here = plan.p(1.0)
    plan2 = mission.replan(1.0, here)
    np.testing.assert_allclose(plan2.p(1.0), here, atol=1e-12)
    assert plan2.tf == pytest.approx(3.0)  # the rest of the horizon
    # the window starts from the filter's covariance, which the readings lowered
    assert (
        np.trace(mission.window(1.0, here).Sigma0)
        < np.trace(dataclasses.replace(pr, t0=0.0).Sigma0) + 1.0
    )
    assert len(mission.plans) == 2 and mission.plans[1].time == 1.0


def test_with_the_truth_equal_to_the_prior_the_mission_is_no_worse_than_the_open_loop_plan():
    pr = _small()
    st = mission_settings(pr, replan_every=1.0, horizon=3.0, plan_seconds=SLOW_MACHINE)
    doc = run_mission(pr, pr, st, seeds=[0, 1, 2, 3])
    s = doc["summary"]
    d = s["adaptive_minus_open_loop"]
    # no worse within the noise: the paired difference at most 2 standard errors above 0
    assert d["mean"] <= 2 * d["se"] + 1e-3 * s["open_loop"]["error_mean"], d
    assert s["oracle"]["error_mean"] == pytest.approx(s["open_loop"]["error_mean"], rel=1e-9)
    for key in ("adaptive", "open_loop", "oracle", "baseline"):
        assert s[key]["error_mean"] > 0 and s[key]["error_se"] > 0
    assert s["replan_seconds_max"] > 0
    # with the truth the prior, no fit is adopted (the readings do not reject it)
    fits = [f for r in doc["per_seed"] for f in r["fits"] if f.get("status") == "converged"]
    assert all(not f["adopted"] for f in fits)


def test_bad_settings_name_the_field():
    pr = _small()
    with pytest.raises(InputError, match="replan_every") as e:
        mission_settings(pr, replan_every=0.0)
    assert e.value.param == "replan_every"
    with pytest.raises(InputError, match="replan_every.*at most the horizon"):
        mission_settings(pr, replan_every=5.0)
    with pytest.raises(InputError, match="horizon.*at least replan_every"):
        mission_settings(pr, replan_every=1.0, horizon=0.5)
    with pytest.raises(InputError, match="too short to plan"):
        mission_settings(pr, replan_every=1.0, horizon=1.0, step=1.0)
    other = _small(basis=RBFBasis(centres=[[5.0, 5.0], [7.0, 3.0]], sigma=3.0, K=1.0))
    with pytest.raises(InputError, match="truth: the basis must be the scenario's") as e:
        check_truth(pr, other)
    assert e.value.param == "truth"


def test_the_cli_refuses_bad_input_and_writes_nothing(tmp_path, capsys):
    from fieldwatch.app.cli import main
    from fieldwatch.app.scenario import load_scenario, scenario_to_toml

    truth = tmp_path / "truth.toml"  # paper-b's two bases against paper-a's one
    truth.write_text(scenario_to_toml(load_scenario("paper-b")))
    out = tmp_path / "run"
    assert main(["mission", "paper-a", "--truth", str(truth), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--truth" in err and "basis" in err and len(err.strip().splitlines()) == 1
    assert main(["mission", "paper-a", "--replan-every", "-1", "--out", str(out)]) == 2
    assert "--replan-every" in capsys.readouterr().err
    assert main(["mission", "paper-a", "--replan-every", "20", "--out", str(out)]) == 2
    assert not out.exists() and not list(tmp_path.glob(".run*"))


def test_plan_once_is_the_default_solve():
    pr = _small()
    path = plan_once(pr)
    held = evaluate(pr, np.linspace(0, 3, 5), np.tile(pr.p0, (5, 1)), np.zeros((5, 2)))
    assert evaluate(pr, path).cost < held.cost
