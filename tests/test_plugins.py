"""A method from outside fieldwatch: registered with one call, or found by an entry point.

The toy method (``tests/plugins/toy_method.py``) is not in ``src/``. It must run through
``fieldwatch.solve``, ``fieldwatch solve --method toy`` (which prints its verification
kind), ``compare`` and a sweep, and be refused, with its reason, where it does not apply.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fieldwatch as fw
from fieldwatch.errors import InputError
from fieldwatch.methods import REGISTRY, register

PLUGINS = Path(__file__).parent / "plugins"
sys.path.insert(0, str(PLUGINS))
from toy_method import TOY  # noqa: E402


@pytest.fixture
def toy():
    """The toy method registered in this process, and unregistered after the test."""
    register(TOY, replace=True)
    yield TOY
    REGISTRY._added.pop("toy", None)


@pytest.fixture
def plugin_env(tmp_path):
    """An environment whose Python finds the toy method by its entry point (no install)."""
    site = tmp_path / "site"
    info = site / "fieldwatch_toy-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fieldwatch-toy\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[fieldwatch.methods]\ntoy = toy_method:TOY\n")
    import os

    path = os.pathsep.join([str(site), str(PLUGINS), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, "MPLBACKEND": "Agg"}


def _fieldwatch(env, *argv, cwd):
    code = "import sys; from fieldwatch.app.entry import entry; sys.argv[0] = 'fieldwatch'; entry()"
    return subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env, cwd=cwd,
        timeout=600,
    )  # fmt: skip


def test_a_registered_method_solves_and_is_asked_what_it_accepts(toy, paper_a):
    sol = fw.solve(paper_a, method="toy")
    assert sol.success and sol.method == "toy" and sol.checked.kind == "toy"
    t = np.asarray(sol.t)
    assert sol.cost == pytest.approx(fw.evaluate(paper_a.problem, t, sol.p).cost, rel=1e-9)
    assert "toy" in REGISTRY and REGISTRY.kind("toy") == "solver"
    # a team: the toy plans for one robot; the registry's own list says who does
    team = paper_a.problem.replace(p0=[[1.0, 1.0], [30.0, 30.0]])
    assert "toy" not in REGISTRY.accepting(team)
    with pytest.raises(InputError, match="'toy' plans for one robot only. Methods that take it"):
        fw.methods.solve(team, "toy")
    # its own refusal, before any work
    terminal = paper_a.problem.replace(cost="terminal")
    assert TOY.accepts(terminal) == "the toy method plans the running cost (4) only"
    with pytest.raises(InputError, match="running cost \\(4\\) only. Methods that take it: auto"):
        fw.methods.solve(terminal, "toy")


def test_register_refuses_a_builtin_name_and_a_non_method(toy):
    import dataclasses

    with pytest.raises(ValueError, match="'gradient' is registered already"):
        register(dataclasses.replace(TOY, name="gradient"))
    with pytest.raises(ValueError, match="'toy' is registered already"):
        register(TOY)
    with pytest.raises(TypeError, match="takes a fieldwatch Method"):
        register(lambda problem, options: None)


def test_compare_runs_a_registered_method(toy, paper_a):
    from fieldwatch.app.compare import compare

    rows = {r.method: r for r in compare(paper_a, ["stay", "toy"], time_limit=60)}
    assert rows["toy"].success and rows["toy"].kind == "solver"
    assert rows["toy"].cost == pytest.approx(fw.solve(paper_a, method="toy").cost, rel=1e-12)
    assert rows["toy"].cost < rows["stay"].cost  # paper-a: flying to the basis pays


def test_an_entry_point_method_runs_through_the_command_line(plugin_env, tmp_path):
    out = tmp_path / "run"
    got = _fieldwatch(plugin_env, "solve", "paper-a", "--method", "toy", "--quiet",
                      "--out", str(out), cwd=tmp_path)  # fmt: skip
    assert got.returncode == 0, got.stderr
    assert "verification: the method's own check (toy)" in got.stdout
    saved = json.loads((out / "solution.json").read_text())
    assert saved["method"] == "toy" and saved["verification"]["kind"] == "toy"
    # compare, with a baseline beside it
    got = _fieldwatch(plugin_env, "compare", "paper-a", "--methods", "stay", "toy", "--json",
                      "--quiet", cwd=tmp_path)  # fmt: skip
    assert got.returncode == 0, got.stderr
    rows = {r["method"]: r for r in json.loads(got.stdout)["rows"]}
    assert rows["toy"]["success"] and rows["toy"]["cost"] < rows["stay"]["cost"]


def test_an_entry_point_method_runs_in_a_sweep(plugin_env, tmp_path):
    sweep = tmp_path / "toy.toml"
    sweep.write_text(
        'name = "toy-R"\nscenario = "paper-a"\nseeds = 1\n\n[method]\nname = "toy"\n\n'
        "[axes]\nsensor.R = [1.0, 10.0]\n"
    )
    out = tmp_path / "sw"
    got = _fieldwatch(plugin_env, "sweep", str(sweep), "--out", str(out), "--workers", "1",
                      "--quiet", cwd=tmp_path)  # fmt: skip
    assert got.returncode == 0, got.stderr
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and {r["verification"] for r in rows} == {"toy"}
    assert {r["status"] for r in rows} == {"verified"}
    J = {float(r["sensor.R"]): float(r["J"]) for r in rows}
    assert J[1.0] < J[10.0]  # the same path reads the field better with less noise
