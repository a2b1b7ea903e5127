"""fieldwatch mission, the longer flights (app/mission): resuming after an interruption,
the run directory the command line writes, a team, a fit the held-out readings refuse.
Split from test_mission.py so that pytest-xdist runs the two files on two workers."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from fieldwatch.app.mission import mission_settings, run_mission
from test_mission import SLOW_MACHINE, _small


@pytest.mark.slow
def test_an_interrupted_mission_resumes_and_repeats_nothing(tmp_path):
    pr = _small()
    truth = dataclasses.replace(pr, Q=4.0)
    st = mission_settings(pr, replan_every=1.0, horizon=2.0, plan_seconds=SLOW_MACHINE,
                          refit=False)  # fmt: skip
    whole = run_mission(pr, truth, st, seeds=[0, 1])
    ck = tmp_path / "ck.json"
    said = []

    def stop_in_seed_1(line):
        said.append(line)
        if line.startswith("mission: t = 1 s") and "seed 1" in " ".join(said[-8:]):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_mission(pr, truth, st, seeds=[0, 1], checkpoint=ck, progress=stop_in_seed_1)
    saved = json.loads(ck.read_text())
    assert list(saved["seeds"]) == ["0"] and saved["partial"]["seed"] == 1
    assert len(saved["partial"]["segments"]) == 1  # the flown part of seed 1 is kept
    again = []
    resumed = run_mission(pr, truth, st, seeds=[0, 1], checkpoint=ck, progress=again.append)
    assert any("resuming: 1 seeds done, seed 1 after 1 segments" in s for s in again)
    assert sum("re-planned" in s for s in again) == 2  # seed 1's t = 1 and 2: nothing repeated
    for key in ("adaptive", "open_loop", "oracle", "baseline"):
        assert resumed["summary"][key]["error_mean"] == pytest.approx(
            whole["summary"][key]["error_mean"], rel=1e-9
        )


@pytest.mark.slow
def test_the_cli_writes_the_run_directory(tmp_path, capsys):
    from PIL import Image

    from fieldwatch.app.cli import main

    out = tmp_path / "run"
    argv = ["mission", "paper-a", "--replan-every", "5", "--seeds", "2", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "measured field error" in text and "adaptive − open loop" in text
    summary = json.loads((out / "summary.json").read_text())
    for key in ("adaptive", "open_loop", "oracle", "baseline"):
        assert set(summary[key]) == {"error_mean", "error_se"}
    assert set(summary["adaptive_minus_open_loop"]) == {"mean", "se"}
    assert summary["replan_seconds_max"] > 0
    plans = json.loads((out / "plans.json").read_text())
    assert [p["time"] for p in plans["0"]] == [0.0, 5.0]
    rows = (out / "flown.csv").read_text().splitlines()
    assert rows[0] == "seed,t,x,y" and len(rows) > 10
    with Image.open(out / "mission.gif") as gif:
        assert gif.n_frames > 10
    assert (out / "error.png").stat().st_size > 0
    assert not list(tmp_path.glob(".run.mission*"))  # the checkpoint is gone once written


@pytest.mark.slow
def test_a_team_flies_a_mission_with_one_shared_filter():
    pr = _small(p0=[[2.0, 2.0], [8.0, 8.0]], name="team")
    truth = dataclasses.replace(pr, Q=np.diag([4.0, 1.0]))
    st = mission_settings(pr, replan_every=1.0, plan_seconds=SLOW_MACHINE)
    doc = run_mission(pr, truth, st, seeds=[0])
    row = doc["per_seed"][0]
    assert np.asarray(row["flown_p"]).shape[1] == 4  # two robots' x, y
    assert [p["time"] for p in row["plans"]] == [0.0, 1.0, 2.0]
    assert all(row[k] > 0 for k in ("adaptive", "open_loop", "oracle", "baseline"))


@pytest.mark.slow
def test_a_fit_that_predicts_the_next_readings_worse_is_not_adopted():
    # paper-a with the truth the prior, seed 0: 100 readings gave A = -24, Q = 1.3e6 with a
    # likelihood ratio of 18 (> 7.8); adopted, the field error had risen 26-fold
    from fieldwatch.app.scenario import load_scenario

    pr = load_scenario("paper-a").problem
    st = mission_settings(pr, replan_every=2.5, plan_seconds=SLOW_MACHINE)
    doc = run_mission(pr, pr, st, seeds=[0])
    s = doc["summary"]
    assert s["adaptive"]["error_mean"] <= s["open_loop"]["error_mean"] * (1 + 1e-3)
    fits = [f for f in doc["per_seed"][0]["fits"] if "adopted" in f]
    assert fits and not any(f["adopted"] for f in fits)
    assert any(f["lr_statistic"] > f["lr_threshold"] for f in fits)  # the χ² alone would
