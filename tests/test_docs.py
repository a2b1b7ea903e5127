"""The documentation: every ```python block of README.md and docs/ runs, the README stays short,
the test command it shows is the one CI runs, and the site builds with ``mkdocs build --strict``.

Each page's blocks run in order in one namespace (a later block may use an earlier block's
names), in a fresh temporary working directory, so that what they write (``runs/...``) goes
there.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
MAX_README_LINES = 250
#: the README's test command; .ci/run runs it as it stands
TEST_COMMAND = "pip install -e '.[dev]' && pytest"

_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def python_blocks(text: str) -> list[str]:
    """The bodies of the ```python fenced blocks of a markdown text, in order."""
    return [m.group(1) for m in _BLOCK.finditer(text)]


def pages() -> list[Path]:
    return [README, *sorted(DOCS.rglob("*.md"))]


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT))


RUNNABLE = [p for p in pages() if python_blocks(p.read_text("utf-8"))]


def test_python_blocks_are_found():
    text = "a\n```python\nx = 1\n```\n\n```text\nnot code\n```\n```python\ny = x\n```\n"
    assert python_blocks(text) == ["x = 1\n", "y = x\n"]
    assert README in RUNNABLE


@pytest.mark.parametrize("page", RUNNABLE, ids=_name)
def test_page_examples_run(page: Path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__main__"}  # as a script: its `if __name__` blocks run
    for i, block in enumerate(python_blocks(page.read_text("utf-8")), start=1):
        code = compile(block, f"{_name(page)} (python block {i})", "exec")
        exec(code, namespace)  # noqa: S102 - the documentation's own examples


def test_readme_is_short():
    lines = README.read_text("utf-8").splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines"


def test_readme_shows_the_ci_test_command():
    assert TEST_COMMAND in README.read_text("utf-8")
    assert TEST_COMMAND in (ROOT / ".ci" / "run").read_text("utf-8")


def test_no_page_links_outside_the_site():
    """Pages under docs/ link only to pages and images of the site (mkdocs --strict
    rejects others); the README links into docs/ by path."""
    link = re.compile(r"\]\(([^)#\s]+)")
    for page in sorted(DOCS.rglob("*.md")):
        for target in link.findall(page.read_text("utf-8")):
            if re.match(r"[a-z]+://", target):
                continue
            assert (page.parent / target).resolve().is_file(), f"{_name(page)} -> {target}"
    for target in link.findall(README.read_text("utf-8")):
        if not re.match(r"[a-z]+://", target):
            assert (ROOT / target).is_file(), f"README.md -> {target}"


def test_site_builds_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("material")  # mkdocs-material: the docs extra
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "site" / "index.html").is_file()
