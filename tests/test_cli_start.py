"""The command line's start: the parser loads before the numerics, each command imports its own.

Asserted on the modules a fresh interpreter has loaded, never on time.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys

import pytest

from fieldwatch.app.cli import HANDLERS, build_parser, main

#: loaded by any command that computes; none of them by ``--help``
NUMERICS = (
    "numpy", "scipy", "jax", "casadi", "matplotlib", "fieldwatch.model", "fieldwatch.methods"
)

#: run in a fresh interpreter: the command line, then the heavy modules it had loaded
PROBE = """
import json, sys
from fieldwatch.app.cli import main
try:
    status = main(sys.argv[1:])
except SystemExit as exc:
    status = exc.code
heavy = sorted({m.split(".")[0] if not m.startswith("fieldwatch") else ".".join(m.split(".")[:2])
                for m in sys.modules if m.startswith(NUMERICS)})
print(json.dumps({"status": status, "heavy": heavy}), file=sys.stderr)
"""


def _fresh(*argv: str) -> dict:
    """Run ``fieldwatch argv`` in a new interpreter; its status and the heavy modules it loaded."""
    code = f"NUMERICS = {NUMERICS!r}\n" + PROBE
    proc = subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120
    )
    return json.loads(proc.stderr.strip().splitlines()[-1])


def _subcommands() -> list[str]:
    (sub,) = (a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return list(sub.choices)


def test_importing_the_parser_loads_no_numerics():
    code = (
        "import sys, fieldwatch.app.cli.parser, fieldwatch.app.cli;"
        f"print(sorted(m for m in sys.modules if m.startswith({NUMERICS!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["solve", "--help"]])
def test_help_loads_no_numerics(argv):
    got = _fresh(*argv)
    assert got == {"status": 0, "heavy": []}


def test_every_subcommands_help_loads_no_numerics():
    code = (
        "import sys, contextlib, io\nfrom fieldwatch.app.cli import main\n"
        f"for name in {_subcommands()!r}:\n"
        "    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "        main([name, '--help'])\n"
        f"print(sorted(m for m in sys.modules if m.startswith({NUMERICS!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_a_command_that_computes_does_load_them():
    # the probe can see a load: `show` builds the scenario's Problem (NumPy, the model)
    got = _fresh("show", "paper-a")
    assert got["status"] == 0 and {"numpy", "fieldwatch.model"} <= set(got["heavy"])


def test_every_subcommand_has_a_handler():
    assert _subcommands() == list(HANDLERS)


def test_an_unknown_method_is_refused_with_the_choices(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["solve", "paper-a", "--method", "newton"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "argument --method: invalid choice: 'newton'" in err
    assert "'auto', 'gradient', 'direct', 'indirect', 'periodic'" in err
    assert "'greedy'" not in err  # baselines are compare's, not solve's
    assert "Traceback" not in err


#: SIGINT sent to itself when the command first imports NumPy: a Ctrl-C during the imports
INTERRUPT_ON_IMPORT = """
import importlib.abc, os, signal, sys

class Interrupt(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            sys.meta_path.remove(self)
            os.kill(os.getpid(), signal.SIGINT)
        return None

sys.meta_path.insert(0, Interrupt())
from fieldwatch.app.entry import entry
sys.argv[1:] = ["solve", "paper-a", "--quiet", "--out", sys.argv[1]]
entry()
"""


def test_a_ctrl_c_while_a_command_imports_gives_one_line_and_130(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-c", INTERRUPT_ON_IMPORT, str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 128 + signal.SIGINT, proc.stderr
    assert proc.stderr == "fieldwatch: interrupted\n" and proc.stdout == ""
    assert not out.exists()
