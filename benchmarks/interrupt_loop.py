"""Interrupt ``fieldwatch solve paper-a --method direct --out DIR`` N times (50 must pass).

Each round puts a previous run in DIR, starts the solve, and sends SIGINT or
SIGTERM (alternately) at a random moment: a delay of 0–1.8 s after the direct
method's first start (the command's handlers are up by then), a short delay
into the last start's verification (then choosing and saving), or, with the save slowed
down and announced, while the files are written or the run is swapped in. Every round is checked as
in ``tests/test_signals.py``: exit 130/143 (or 0 if the solve finished first),
one line on stderr and no traceback, no temporary folder, the previous run
intact or completely replaced.

    python benchmarks/interrupt_loop.py [N] [SEED]
"""

from __future__ import annotations

import signal
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from fieldwatch.app.scenario import load_scenario  # noqa: E402
from test_output_safety import fake_solution  # noqa: E402
from test_signals import check_interrupted_run, interrupt_solve  # noqa: E402


def main(rounds: int = 50, seed: int = 0) -> int:
    rng = np.random.default_rng(seed)
    problem = load_scenario("paper-a").problem
    outcomes: Counter = Counter()
    failures = 0
    for i in range(rounds):
        sig = (signal.SIGINT, signal.SIGTERM)[i % 2]
        slow, x = False, rng.random()
        if x < 0.15:
            moment, delay = "line-0: verifying", float(rng.uniform(0.1, 0.4))
        elif x < 0.4:  # the save, slowed down and announced (see tests/test_signals.py)
            slow, moment = True, str(rng.choice(["[test] saving", "[test] renaming"]))
            delay = float(rng.uniform(0.0, 0.3 if moment.endswith("saving") else 0.15))
        else:
            moment, delay = "direct: start stay", float(rng.uniform(0.0, 1.8))
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run"
            fake_solution(problem, tag="old").save(out)
            old_json = (out / "solution.json").read_bytes()
            rc, err, took = interrupt_solve(out, sig, moment, delay, slow_save=slow)
            try:
                outcome = check_interrupted_run(out, old_json, sig, rc, err)
                ok = took is not None and took < 10
            except AssertionError as exc:
                outcome, ok = f"FAILED {exc}", False
        failures += not ok
        outcomes[(signal.Signals(sig).name, rc, outcome if ok else "FAILED")] += 1
        latency = "-" if took is None else f"{took:.2f} s"
        print(
            f"{i + 1:3d} {signal.Signals(sig).name:7s} {moment!r:18s} +{delay:.2f} s: "
            f"exit {rc}, {outcome}, exited {latency} after the signal",
            flush=True,
        )
    print(f"{rounds - failures}/{rounds} passed; outcomes {dict(outcomes)}")
    return 1 if failures else 0


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:3]]
    sys.exit(main(*args))
