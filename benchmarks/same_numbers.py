"""Do two commits give the same J? The check a refactor of methods/ must pass.

    python benchmarks/same_numbers.py BASE [HEAD] [--cases paper-a,paper-b,...] [--rtol 1e-9]

Each commit is checked out into a temporary ``git worktree`` (HEAD defaults to the
working tree as it is) and every case is run in a fresh interpreter with that tree's
``src`` first on ``sys.path``, so both sides run the same scenarios through their own
code. A case is one default solve (``fieldwatch.solve(scenario, method=...)``), one
baseline, or the judge on a fixed path (``evaluate``: a figure-eight over the domain
at n from 1 to 100, a team's too). It prints, for every case, both J and their relative
difference, and exits 1 when one differs by more than ``--rtol``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: name -> (kind, scenario, method); scenarios by built-in name or path under ROOT
CASES = {
    "paper-a": ("solve", "paper-a", "auto"),
    "paper-b": ("solve", "paper-b", "auto"),
    "paper-b-gradient": ("solve", "paper-b", "gradient"),
    "paper-b-indirect": ("solve", "paper-b", "indirect"),
    "paper-a-direct": ("solve", "paper-a", "direct"),
    "team-3": ("solve", "team-3", "gradient"),
    "grid-3x3": ("solve", "benchmarks/scenarios/grid-3x3.toml", "gradient"),
    "paper-c-periodic": ("solve", "paper-c-periodic", "periodic"),
    "paper-c": ("solve", "paper-c", "auto"),
    "baselines-paper-b": ("baselines", "paper-b", ""),
    "baselines-grid-5x5": ("baselines", "benchmarks/scenarios/grid-5x5.toml", ""),
    "evaluate-paper-a": ("evaluate", "paper-a", ""),
    "evaluate-team-3": ("evaluate", "team-3", ""),
    "evaluate-grid-5x5": ("evaluate", "benchmarks/scenarios/grid-5x5.toml", ""),
    "evaluate-grid-10x10": ("evaluate", "benchmarks/scenarios/grid-10x10.toml", ""),
}
#: the default set: everything but paper-c (about 90 s on its own)
DEFAULT = [c for c in CASES if c != "paper-c"]

CHILD = r"""
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
kind, scenario, method = sys.argv[2:5]
import fieldwatch as fw
from fieldwatch.app.scenario import load_scenario
sc = load_scenario(scenario)
pr = sc.problem
out = {}
if kind == "solve":
    sol = fw.solve(sc, method=method)
    out = {"J": float(sol.cost), "status": sol.status.name}
elif kind == "baselines":
    from fieldwatch.methods import REGISTRY, baseline_names
    for name in baseline_names():
        if pr.m > 1 and name == "random-loops":
            continue
        out[name] = float(REGISTRY[name].solve(pr).cost)
else:  # the judge on a fixed figure-eight (each robot its own phase)
    t = np.linspace(pr.t0, pr.tf, 2001)
    (x0, x1), (y0, y1) = pr.domain.x, pr.domain.y
    s = 2 * np.pi * (t - pr.t0) / pr.duration
    def eight(q, k):
        a = s + k
        c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        r = 0.3 * np.array([x1 - x0, y1 - y0])
        p = c + r * np.stack([np.sin(a), np.sin(2 * a) / 2], -1)
        return p - p[0] + q
    p0 = np.atleast_2d(pr.p0)
    p = np.stack([eight(q, k) for k, q in enumerate(p0)], 1)
    p = p[:, 0] if pr.m == 1 else p
    out = {"J": float(fw.evaluate(pr, t, p).cost)}
print(json.dumps(out))
"""


def run_case(src: Path, case: str) -> dict:
    kind, scenario, method = CASES[case]
    if scenario.startswith("benchmarks/"):
        scenario = str(ROOT / scenario)
    env = {**os.environ, "PYTHONPATH": str(src), "MPLBACKEND": "Agg"}
    got = subprocess.run(
        [sys.executable, "-c", CHILD, str(src), kind, scenario, method],
        capture_output=True, text=True, env=env, cwd=tempfile.gettempdir(),
    )  # fmt: skip
    if got.returncode != 0:
        return {"error": got.stderr.strip().splitlines()[-1] if got.stderr else "failed"}
    return json.loads(got.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", help="the commit to compare against")
    ap.add_argument("head", nargs="?", help="default: the working tree")
    ap.add_argument("--cases", default=",".join(DEFAULT), help=f"of {', '.join(CASES)}")
    ap.add_argument("--rtol", type=float, default=1e-9)
    args = ap.parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        ap.error(f"unknown case {unknown[0]!r}")
    with tempfile.TemporaryDirectory() as tmp:
        trees = {}
        for label, rev in (("base", args.base), ("head", args.head)):
            if rev is None:
                trees[label] = ROOT / "src"
                continue
            where = Path(tmp) / label
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(where),
                            rev], check=True, capture_output=True)  # fmt: skip
            trees[label] = where / "src"
        worst = 0.0
        try:
            for case in cases:
                a, b = run_case(trees["base"], case), run_case(trees["head"], case)
                for key in sorted(set(a) | set(b)):
                    if key in ("status", "error"):
                        continue
                    ja, jb = a.get(key), b.get(key)
                    if ja is None or jb is None:
                        print(f"{case:22s} {key:12s} base {ja} head {jb}  MISSING")
                        worst = float("inf")
                        continue
                    rel = abs(ja - jb) / max(abs(ja), 1e-300)
                    worst = max(worst, rel)
                    print(f"{case:22s} {key:12s} {ja:.12g} {jb:.12g}  rel {rel:.1e}", flush=True)
                for side, got in (("base", a), ("head", b)):
                    if "error" in got:
                        print(f"{case:22s} {side} failed: {got['error']}")
                        worst = float("inf")
        finally:
            for label, rev in (("base", args.base), ("head", args.head)):
                if rev is not None:
                    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                    str(Path(tmp) / label)], capture_output=True)  # fmt: skip
    print(f"largest relative difference {worst:.1e} (tolerance {args.rtol:g})")
    return 0 if worst <= args.rtol else 1


if __name__ == "__main__":
    sys.exit(main())
