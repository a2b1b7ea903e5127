"""The package's layout: rings that import only inward, and one contract for every method."""

from __future__ import annotations

import ast
from pathlib import Path as FilePath

import pytest

import fieldwatch
from fieldwatch.methods import REGISTRY, Solution, Status, baseline_names, solver_names
from fieldwatch.methods.contract import CandidateRecord

SRC = FilePath(fieldwatch.__file__).parent
#: below the rings, importable from every ring
BASE = {"fieldwatch.errors", "fieldwatch.budget", "fieldwatch.interrupts", "fieldwatch.rundir"}


def _module_name(path: FilePath) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


class _RunTimeOnly(ast.NodeTransformer):
    """Drops the bodies of ``if TYPE_CHECKING:`` (imports for annotations, never run)."""

    def visit_If(self, node: ast.If):
        test = node.test
        if getattr(test, "id", getattr(test, "attr", None)) == "TYPE_CHECKING":
            return node.orelse or None
        return self.generic_visit(node)


def _imports(path: FilePath, run_time_only: bool = False) -> set[str]:
    """Every fieldwatch module ``path`` imports, at the top or inside functions (with
    ``run_time_only``, not those under ``if TYPE_CHECKING:``)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    if run_time_only:
        tree = _RunTimeOnly().visit(tree)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("fieldwatch")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("fieldwatch"):
                if node.module:  # not "from . import module", which imports only the module
                    found.add(target)
                found |= {f"{target}.{a.name}" for a in node.names}  # from pkg import module
    return found


def _ring(module: str) -> str:
    if module in BASE:
        return "base"
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in ("model", "methods", "app") else "top"


ALLOWED = {
    "base": {"base"},
    "model": {"base", "model"},
    "methods": {"base", "model", "methods"},
    "app": {"base", "model", "methods", "app", "top"},
}


def _known(module: str) -> bool:
    """A module (not a name imported from one)."""
    rel = module.split(".")[1:]
    here = SRC.joinpath(*rel)
    return here.with_suffix(".py").exists() or (here / "__init__.py").exists()


def _import_graph() -> dict[str, set[str]]:
    """module -> the fieldwatch modules it imports when it runs (a name imported from a
    module counts as the module)."""
    graph = {}
    for path in sorted(SRC.rglob("*.py")):
        here = _module_name(path)
        graph[here] = {t for t in _imports(path, run_time_only=True)
                       if t != here and (t == "fieldwatch" or _known(t))}  # fmt: skip
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1:
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_there_are_no_import_cycles():
    """Not between rings, not inside a package: imports inside functions count (only those
    under ``if TYPE_CHECKING:`` do not, as they never run)."""
    graph = _import_graph()
    found = _cycles(graph)
    assert not found, "\n".join(
        " <-> ".join(c) + ": " + "; ".join(f"{a} -> {sorted(graph[a] & set(c))}" for a in c)
        for c in found
    )


def test_the_cycle_check_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_every_ring_imports_only_inward():
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        here = _module_name(path)
        ring = _ring(here)
        if ring == "top":  # the package's own __init__: the public names of every ring
            continue
        for target in _imports(path):
            if target != "fieldwatch" and not _known(target):
                continue
            there = _ring(target) if target != "fieldwatch" else "top"
            if there not in ALLOWED[ring]:
                bad.append(f"{here} ({ring}) imports {target} ({there})")
    assert not bad, "\n".join(bad)


def test_the_walker_sees_relative_and_lazy_imports(tmp_path):
    # the test above would pass vacuously if it found nothing: it finds the known edges
    edges = _imports(SRC / "app" / "cli" / "commands.py")
    assert "fieldwatch.app.scenario" in edges and "fieldwatch.model.trajectory" in edges
    lazy = _imports(SRC / "app" / "plot" / "field.py")
    assert "fieldwatch.model.simulation" in lazy  # imported inside a function


def test_the_registry_lists_solvers_then_baselines():
    assert solver_names()[0] == "auto"
    assert set(solver_names()) >= {"auto", "gradient", "direct", "indirect"}
    assert set(baseline_names()) == {"stay", "best-spot", "loop", "lawnmower", "greedy",
                                     "random-loops"}  # fmt: skip
    for name in REGISTRY:
        method = REGISTRY[name]
        assert method.name == name and method.summary and method.kind == REGISTRY.kind(name)


def test_an_unknown_option_or_method_is_refused_before_any_work(paper_a):
    with pytest.raises(fieldwatch.InputError, match="unknown option 'tolerance'") as e:
        REGISTRY["gradient"].solve(paper_a.problem, tolerance=1e-3)
    assert e.value.param == "tolerance"
    with pytest.raises(fieldwatch.InputError, match="time_limit must be a number > 0"):
        REGISTRY["indirect"].solve(paper_a.problem, time_limit=-1)
    with pytest.raises(fieldwatch.InputError, match="method must be one of"):
        fieldwatch.solve(paper_a, method="newton")


@pytest.mark.parametrize("name", list(REGISTRY))
def test_every_registered_method_keeps_the_contract_on_paper_a(paper_a, paper_b, name):
    # a periodic method needs the running cost and two bases or more: paper-b's field
    problem = paper_b.problem if REGISTRY.kind(name) == "periodic" else paper_a.problem
    sol = REGISTRY[name].solve(problem, time_limit=60)
    assert isinstance(sol, Solution) and isinstance(sol.status, Status)
    assert sol.method == name and sol.success == (sol.status is Status.VERIFIED)
    assert sol.t.shape[0] == sol.p.shape[0] == sol.Sigma.shape[0] >= 2
    if sol.success and REGISTRY.kind(name) != "periodic":  # a loop's cost is its average
        assert sol.cost == pytest.approx(
            fieldwatch.evaluate(problem, sol.t, sol.p, sol.u).cost, rel=1e-6
        )
    fields = set(CandidateRecord.__dataclass_fields__)
    for rec in sol.diagnostics.get("candidates", []):
        assert set(rec) == fields, rec
        CandidateRecord(**rec)  # the outcome is one the contract knows
    if REGISTRY.kind(name) != "baseline":
        assert sol.diagnostics["candidates"], "a solver lists the starts it tried"
