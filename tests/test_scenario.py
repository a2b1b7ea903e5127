"""Scenario files: the built-ins, round trips, every bad-input path, and fuzzing."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fieldwatch.app import toml_io
from fieldwatch.app.scenario import (
    Ellipse,
    Guess,
    builtin_names,
    load_scenario,
    parse_scenario,
    scenario_to_dict,
    scenario_to_toml,
)
from fieldwatch.errors import ScenarioError

BUILTINS = ["paper-a", "paper-b", "paper-c"]


def test_builtin_names():
    # the periodic one: test_periodic; the team: test_team
    assert builtin_names() == [*BUILTINS, "paper-c-periodic", "site", "team-3"]


def test_builtins_are_the_papers_cases():
    """The table in docs/model.md."""
    a, b, c = (load_scenario(name).problem for name in BUILTINS)
    for pr in (a, b, c):
        assert pr.t0 == 0.0 and pr.R == 10.0 and pr.basis.sigma == 6.0 and pr.cost == "running"
        np.testing.assert_array_equal(pr.A, -0.99 * np.eye(pr.n))
        np.testing.assert_array_equal(pr.Q, 5.0 * np.eye(pr.n))
        np.testing.assert_array_equal(pr.Sigma0, 3.0 * np.eye(pr.n))
        assert pr.control_weight == 1.0 and not pr.has_constraints
    assert a.domain.x == (0.0, 35.0) and a.domain.y == (0.0, 35.0)
    assert b.domain.x == c.domain.x == (10.0, 50.0) and b.domain.y == c.domain.y == (0.0, 35.0)
    assert (a.tf, b.tf, c.tf) == (10.0, 10.0, 200.0)
    assert a.basis.centres.tolist() == [[20.0, 25.0]]
    assert b.basis.centres.tolist() == [[20.0, 25.0], [40.0, 25.0]]
    assert c.basis.centres.tolist() == [[20.0, 10.0], [40.0, 10.0], [30.0, 25.0]]
    assert (a.basis.K, b.basis.K, c.basis.K) == (1.0, 1.0, 30.0)
    assert (a.p0.tolist(), b.p0.tolist(), c.p0.tolist()) == ([0, 0], [25, 25], [40, 18])
    assert a.estimation_weight == b.estimation_weight == 1.0
    assert c.estimation_weight == pytest.approx(1 / 900, rel=1e-15)
    assert round(float(a.M[0, 0]), 4) == 112.0327


def test_builtin_guesses_and_plot_times():
    a, b, c = (load_scenario(name) for name in BUILTINS)
    np.testing.assert_array_equal(a.guess.p, [8.0, 10.0])
    np.testing.assert_array_equal(a.guess.lam, [0.1, 0.1])
    np.testing.assert_array_equal(a.guess.Sigma, [[200.0]])
    np.testing.assert_array_equal(b.guess.Lam, np.full((2, 2), 0.1))
    assert isinstance(c.guess.p, Ellipse)
    t = np.array([0.0, 1.0, 2.5])
    expected = np.stack([30 + 10 * np.cos(t), 18 + 8 * np.sin(t)], axis=-1)
    np.testing.assert_allclose(c.guess.position(t), expected, rtol=1e-15)
    np.testing.assert_allclose(
        c.guess.p.velocity(t), np.stack([-10 * np.sin(t), 8 * np.cos(t)], axis=-1), rtol=1e-15
    )
    np.testing.assert_array_equal(c.guess.Sigma, np.full((3, 3), 0.5) + 19.5 * np.eye(3))
    np.testing.assert_array_equal(a.guess.position(t), np.tile([8.0, 10.0], (3, 1)))
    assert a.plot_times == (0.01, 0.4, 0.6, 1.0, 2.0, 10.0)
    assert c.plot_times[-1] == 200.0
    assert a.name == "paper-a" and "case A" in a.description


@pytest.mark.parametrize("name", BUILTINS)
def test_round_trip(name, tmp_path):
    sc = load_scenario(name)
    text = scenario_to_toml(sc)
    back = parse_scenario(text)
    assert scenario_to_dict(back) == scenario_to_dict(sc)
    f = tmp_path / "copy.toml"
    f.write_text(text, encoding="utf-8")
    assert scenario_to_dict(load_scenario(f)) == scenario_to_dict(sc)
    np.testing.assert_array_equal(back.problem.M, sc.problem.M)


def test_round_trip_with_constraints_terminal_cost_and_full_matrices():
    doc = _doc("paper-b")
    doc["cost"] = {"kind": "terminal", "control_weight": 0.5, "estimation_weight": 2.0}
    doc["constraints"] = {"u_max": 3.0, "stay_in_domain": True}
    doc["dynamics"]["A"] = [[-1.0, 0.2], [0.0, -0.5]]
    doc["initial"]["Sigma0"] = [[3.0, 0.5], [0.5, 2.0]]
    doc["solver"] = {"max_nodes": 20000, "initial_nodes": 50, "tol": 1e-6}
    doc["guess"] = {"p": {"centre": [30.0, 20.0], "radii": [5.0, 3.0], "omega": 0.5, "phase": 1}}
    sc = parse_scenario(toml_io.dumps(doc))
    assert sc.problem.u_max == 3.0 and sc.problem.stay_in_domain
    assert sc.problem.cost == "terminal"
    assert scenario_to_dict(parse_scenario(scenario_to_toml(sc))) == scenario_to_dict(sc)


def test_defaults_when_optional_tables_are_absent():
    doc = _doc("paper-a")
    for key in ("name", "description", "cost", "guess", "plot", "solver"):
        doc.pop(key, None)
    del doc["horizon"]["t0"]
    del doc["basis"]["K"]
    sc = parse_scenario(toml_io.dumps(doc), default_name="fallback")
    assert sc.name == "fallback" and sc.description == ""
    assert sc.guess is None and sc.plot_times == () and sc.solver == {}
    assert sc.problem.cost == "running" and sc.problem.t0 == 0.0 and sc.problem.basis.K == 1.0


def test_load_scenario_files(tmp_path):
    doc = _doc("paper-a")
    del doc["name"]
    f = tmp_path / "my-case.toml"
    f.write_text(toml_io.dumps(doc), encoding="utf-8")
    assert load_scenario(f).name == "my-case"
    assert load_scenario(str(f)).name == "my-case"
    with pytest.raises(
        ScenarioError,
        match=r"^scenario 'nope': no built-in scenario or file of that name "
        r"\(built-ins: paper-a, paper-b, paper-c, paper-c-periodic, site, team-3\)",
    ):
        load_scenario("nope")
    with pytest.raises(ScenarioError, match=r"no built-in scenario or file"):
        load_scenario(tmp_path)  # a directory
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match=r"^scenario '.*latin1\.toml': cannot read the file"):
        load_scenario(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("[domain\nx = 1", encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"^.*broken\.toml: not valid TOML: "):
        load_scenario(broken)


# ------------------------------------------------------------------ bad input


def _doc(name="paper-b"):
    return copy.deepcopy(scenario_to_dict(load_scenario(name)))


def _set(doc, key, value):
    *path, last = key.split(".")
    table = doc
    for p in path:
        table = table.setdefault(p, {})
    table[last] = value


def _delete(doc, key):
    *path, last = key.split(".")
    table = doc
    for p in path:
        table = table[p]
    del table[last]


DELETE = object()

BAD = [
    # (key, new value or DELETE, expected message after "s.toml: ")
    (
        "dynamics.Q",
        [[5.0, 1.0], [0.0, 5.0]],
        r"dynamics\.Q must be symmetric positive definite; it is not symmetric .*"
        r"\[\[5\.0, 1\.0\], \[0\.0, 5\.0\]\]",
    ),
    ("dynamics.Q", -5.0, r"dynamics\.Q must be symmetric positive definite; .*eigenvalue is -5"),
    ("dynamics.Q", [[1.0, 2.0], [2.0, 1.0]], r"dynamics\.Q .*eigenvalue is -1: \[\[1\.0, 2\.0\]"),
    ("dynamics.A", [1.0, 2.0], r"dynamics\.A must be a scalar or have shape \(2, 2\); .*\(2,\)"),
    ("dynamics.A", "fast", r"dynamics\.A must hold only numbers; got 'fast'"),
    (
        "initial.Sigma0",
        [[3.0, 1.0], [0.0, 3.0]],
        r"initial\.Sigma0 must be symmetric positive definite; it is not symmetric",
    ),
    ("initial.Sigma0", 0.0, r"initial\.Sigma0 must be symmetric positive definite; .*is 0"),
    ("sensor.R", 0.0, r"sensor\.R must be > 0; got 0\.0"),
    ("sensor.R", -10, r"sensor\.R must be > 0; got -10"),
    ("sensor.R", "10", r"sensor\.R must be a number; got '10'"),
    ("sensor.R", True, r"sensor\.R must be a number; got True"),
    ("sensor.R", 10**400, r"sensor\.R must be finite; got 1000"),
    ("sensor.R", math.inf, r"sensor\.R must be finite; got inf"),
    ("basis.sigma", -6.0, r"basis\.sigma must be finite and > 0; got -6\.0"),
    ("basis.sigma", 0, r"basis\.sigma must be finite and > 0; got 0"),
    ("basis.K", [1.0], r"basis\.K must be a number; got \[1\.0\]"),
    (
        "basis.centres",
        [[20.0, 25.0], [20.0, 25.0]],
        r"basis\.centres must be distinct; centres 0 and 1 are both \[20\.0, 25\.0\]",
    ),
    ("basis.centres", [[20.0, 25.0, 1.0]], r"basis\.centres must have shape \(n, 2\)"),
    ("basis.centres", [[20.0, 25.0], [1.0]], r"basis\.centres must be a rectangular array"),
    ("horizon.tf", 0.0, r"horizon\.tf must be > t0 = 0\.0; got 0\.0"),
    ("horizon.tf", -3, r"horizon\.tf must be > t0 = 0\.0; got -3"),
    ("horizon.t0", "zero", r"horizon\.t0 must be a number; got 'zero'"),
    (
        "initial.p0",
        [0.0, 0.0],
        r"initial\.p0 must lie inside the domain x in \[10\.0, 50\.0\], y in \[0\.0, 35\.0\]; "
        r"got \[0\.0, 0\.0\]",
    ),
    ("initial.p0", [25.0], r"initial\.p0 must have shape \(2,\); got shape \(1,\) \(\[25\.0\]\)"),
    (
        "domain.x",
        [50.0, 10.0],
        r"domain\.x must be finite with lower < upper; got \[50\.0, 10\.0\]",
    ),
    ("domain.y", [0.0, 1.0, 2.0], r"domain\.y must have shape \(2,\); got shape \(3,\)"),
    ("domain.z", 1.0, r"domain\.z is not a known key of \[domain\] \(polygon, x, y\)"),
    ("sensor.noise", 1.0, r"sensor\.noise is not a known key of \[sensor\] \(R\)"),
    ("extra", {"a": 1}, r"extra is not a known key \(known: basis, constraints, cost, "),
    ("color", "red", r"color is not a known key"),
    ("horizon.tf", DELETE, r"horizon\.tf is missing: the key is required"),
    ("basis.centres", DELETE, r"basis\.centres is missing: the key is required"),
    ("sensor", DELETE, r"sensor is missing: the table is required"),
    ("dynamics", 5, r"dynamics must be a table \[dynamics\]; got 5"),
    ("name", 5, r"name must be a string; got 5"),
    ("name", "", r"name must be a non-empty string; got ''"),
    ("description", ["x"], r"description must be a string; got \['x'\]"),
    ("cost.kind", "final", r"cost\.kind must be one of \['running', 'terminal'\]; got 'final'"),
    ("cost.kind", 4, r"cost\.kind must be a string; got 4"),
    ("cost.control_weight", 0, r"cost\.control_weight must be > 0; got 0"),
    ("cost.estimation_weight", -1.0, r"cost\.estimation_weight must be > 0; got -1\.0"),
    ("constraints", {"u_max": -1.0}, r"constraints\.u_max must be > 0; got -1\.0"),
    (
        "constraints",
        {"stay_in_domain": "yes"},
        r"constraints\.stay_in_domain must be true or false; got 'yes'",
    ),
    ("guess.p", [1.0, 2.0, 3.0], r"guess\.p must have shape \(2,\); got shape \(3,\)"),
    ("guess.p", "here", r"guess\.p must hold only numbers; got 'here'"),
    ("guess.p", {"centre": [1.0, 2.0]}, r"guess\.p\.radii is missing: an ellipse needs"),
    (
        "guess.p",
        {"centre": [1.0, 2.0], "radii": [1.0, 1.0], "speed": 2},
        r"guess\.p\.speed is not a known key \(centre, omega, phase, radii\)",
    ),
    (
        "guess.p",
        {"centre": [1.0, 2.0], "radii": [1.0, 1.0], "omega": "fast"},
        r"guess\.p\.omega must be a number; got 'fast'",
    ),
    ("guess.p", DELETE, r"guess\.p is missing: the key is required"),
    ("guess.lam", [0.0], r"guess\.lam must have shape \(2,\); got shape \(1,\)"),
    (
        "guess.Sigma",
        [[1.0, 2.0], [3.0, 4.0]],
        r"guess\.Sigma must be symmetric; got \[\[1\.0, 2\.0\], \[3\.0, 4\.0\]\]",
    ),
    ("guess.Lam", [[1.0]], r"guess\.Lam must be a scalar or have shape \(2, 2\)"),
    ("guess.x", 1, r"guess\.x is not a known key of \[guess\] \(Lam, Sigma, lam, p\)"),
    (
        "plot.times",
        [1.0, 11.0, -1.0],
        r"plot\.times must lie in \[t0, tf\] = \[0\.0, 10\.0\]; got \[11\.0, -1\.0\]",
    ),
    ("plot.times", [[1.0]], r"plot\.times must be a list of times; got \[\[1\.0\]\]"),
    ("plot.times", ["soon"], r"plot\.times must hold only numbers; got 'soon'"),
    ("solver.max_nodes", 5, r"solver\.max_nodes must be >= 10; got 5"),
    ("solver.initial_nodes", 2.5, r"solver\.initial_nodes must be a whole number; got 2\.5"),
    ("solver.tol", 0.0, r"solver\.tol must be > 0; got 0\.0"),
    ("solver.method", "x", r"solver\.method is not a known key of \[solver\]"),
]


@pytest.mark.parametrize(("key", "value", "match"), BAD, ids=[f"{k}" for k, _, _ in BAD])
def test_bad_scenarios_name_the_key_and_value(key, value, match):
    doc = _doc("paper-b")
    if value is DELETE:
        _delete(doc, key)
    else:
        _set(doc, key, value)
    with pytest.raises(ScenarioError, match="^s\\.toml: " + match) as info:
        parse_scenario(toml_io.dumps(doc), source="s.toml")
    assert "\n" not in str(info.value)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    "text",
    ["[domain", "x = ", "a = 1\na = 2", "[domain]\nx = [0, 1\n", "\x00", "= 3", "[basis]]"],
)
def test_not_toml(text):
    where = r"\(at (line \d+, column \d+|end of document)\)"
    with pytest.raises(ScenarioError, match=r"^s\.toml: not valid TOML: .*" + where):
        parse_scenario(text, source="s.toml")


def test_unknown_keys_with_odd_names_stay_on_one_line():
    doc = _doc("paper-a")
    doc["domain"]["x\ny"] = 1
    with pytest.raises(
        ScenarioError, match=r'^<scenario>: domain\."x\\ny" is not a known key'
    ) as info:
        parse_scenario(toml_io.dumps(doc))
    assert "\n" not in str(info.value)
    doc = _doc("paper-a")
    doc["bad\rkey"] = 1
    with pytest.raises(ScenarioError, match=r"is not a known key") as info:
        parse_scenario(toml_io.dumps(doc))
    assert "\n" not in str(info.value) and "\r" not in str(info.value)


def test_guess_dataclass_defaults():
    g = Guess(p=np.array([1.0, 2.0]))
    assert g.lam is None and g.Sigma is None and g.Lam is None
    assert g.position(np.zeros(3)).shape == (3, 2)


# ------------------------------------------------------------------ fuzzing

_junk_scalars = (
    st.booleans()
    | st.integers(min_value=-(10**6), max_value=10**6)
    | st.sampled_from([0, -1, 2, 10**19, -(10**400), 10**400, 1e308, -1e308, 5e-324, -0.0])
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=6)
)
_junk = st.recursive(
    _junk_scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=12,
)
_keys = st.sampled_from(
    ["x", "y", "K", "A", "Q", "R", "p0", "Sigma0", "tf", "t0", "kind", "p", "times", "tol"]
) | st.text(min_size=1, max_size=6)


def _paths(doc):
    """Every path into the document: keys of its tables, indices of its arrays."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc)
    for k, v in items:
        out.append((k,))
        if isinstance(v, (dict, list)):
            out.extend((k,) + rest for rest in _paths(v))
    return out


def _mutate(data, doc):
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        paths = _paths(doc)
        op = data.draw(st.sampled_from(["delete", "add", "replace", "replace"]), label="op")
        if op == "add" or not paths:
            tables = [()] + [p for p in paths if isinstance(_get(doc, p), dict)]
            where = data.draw(st.sampled_from(tables), label="table")
            _get(doc, where)[data.draw(_keys, label="key")] = data.draw(_junk, label="value")
            continue
        path = data.draw(st.sampled_from(paths), label="path")
        parent = _get(doc, path[:-1])
        if op == "delete":
            del parent[path[-1]]
        else:
            parent[path[-1]] = data.draw(_junk, label="value")
    return doc


def _get(doc, path):
    for k in path:
        doc = doc[k]
    return doc


def _check(text):
    """Parsing either gives a scenario that round-trips, or a one-line ScenarioError."""
    try:
        sc = parse_scenario(text, source="fuzz.toml")
    except ScenarioError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.toml: ") or msg.startswith("scenario ")
        assert "\n" not in msg and "\r" not in msg
        return
    assert scenario_to_dict(parse_scenario(scenario_to_toml(sc))) == scenario_to_dict(sc)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), name=st.sampled_from(BUILTINS))
def test_fuzz_mutated_scenarios_raise_only_scenario_errors(data, name):
    doc = _mutate(data, _doc(name))
    _check(toml_io.dumps(doc))


@settings(max_examples=100, deadline=None)
@given(text=st.text(max_size=200))
def test_fuzz_random_text_raises_only_scenario_errors(text):
    _check(text)


@settings(max_examples=100, deadline=None)
@given(name=st.sampled_from(BUILTINS), cut=st.floats(0, 1), extra=st.text(max_size=20))
def test_fuzz_truncated_scenarios_raise_only_scenario_errors(name, cut, extra):
    text = scenario_to_toml(load_scenario(name))
    _check(text[: int(cut * len(text))] + extra)


# ------------------------------------------------------------------ issue 11: limits, nesting


@pytest.mark.parametrize(
    "text",
    [
        "a = " + "[" * 500 + "]" * 500 + "\n",
        "a = " + "{b = " * 500 + "1" + "}" * 500 + "\n",
    ],
)
def test_deeply_nested_toml_is_a_malformed_file_not_a_numerical_failure(text, tmp_path, capsys):
    with pytest.raises(ScenarioError, match=r"^deep\.toml: malformed: .* nested too deeply"):
        parse_scenario(text, source="deep.toml")
    f = tmp_path / "deep.toml"
    f.write_text(text)
    from fieldwatch.app.cli import main

    assert main(["show", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fieldwatch: error: ") and err.count("\n") == 1


@pytest.mark.parametrize(
    ("section", "key", "value", "match"),
    [
        ("basis", "K", 1e100, r"basis\.K makes the sensor's rate"),
        ("basis", "sigma", 1e-300, r"basis\.sigma = 1e-300 is .* times the domain's diagonal"),
        ("sensor", "R", 1e-300, r"sensor\.R is too small: 1e-300"),
        ("dynamics", "Q", 1e200, r"dynamics\.Q is too large"),
        ("horizon", "tf", 1e300, r"horizon\.tf is too large"),
        ("initial", "Sigma0", 1e99, r"initial\.Sigma0 makes the sensor's rate .* = 9e\+100"),
        ("cost", "estimation_weight", 1e99, r"cost\.estimation_weight makes the cost's scale"),
        ("guess", "lam", [1e200, 0.0], r"guess\.lam is too large"),
        ("guess", "p", {"centre": [30, 18], "radii": [1e101, 1]}, r"guess\.p\.radii is too large"),
    ],
)
def test_values_the_model_cannot_represent_are_refused_naming_the_key(section, key, value, match):
    """Issue 11: these overflowed inside the evaluator with a traceback."""
    doc = scenario_to_dict(load_scenario("paper-c"))
    doc[section][key] = value
    with pytest.raises(ScenarioError, match=f"^<scenario>: {match}") as info:
        parse_scenario(toml_io.dumps(doc))
    assert info.value.param.startswith(f"{section}.{key}") and "\n" not in str(info.value)


def test_benchmark_scenarios_load_within_the_limits():
    from pathlib import Path

    files = sorted((Path(__file__).parents[1] / "benchmarks" / "scenarios").glob("*.toml"))
    assert files
    for f in files:
        assert load_scenario(f).problem.n >= 9
