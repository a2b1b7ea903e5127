"""Sweeps own their directory (issue 30): a safe name, one sweep per directory, one writer at a
time, everything checked before anything is created, sweep files that mean one thing."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from fieldwatch.app.sweep import (
    LOCK_FILE,
    SWEEP_MARKER,
    SweepLock,
    available_cores,
    check_sweep_dir,
    check_workers,
    load_sweep,
    parse_sweep,
    run_sweep,
    sweep_hash,
)
from fieldwatch.errors import InputError
from fieldwatch.rundir import replace_file

STAY = """
    scenario = "paper-a"
    [method]
    name = "stay"
    [axes]
    sensor.R = {values}
    """


def _file(tmp_path: Path, values: str = "[1.0, 10.0]", name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(STAY.format(values=values)))
    return path


def _rows(out: Path) -> list[str]:
    return (out / "results.csv").read_text().splitlines()[1:]


@pytest.fixture(scope="module")
def client():
    from fieldwatch.app.sweep import local_client

    c = local_client(1)
    yield c
    cluster = c.cluster
    c.close()
    cluster.close()


# --------------------------------------------------------------------------- sweep files


@pytest.mark.parametrize(
    ("name", "why"),
    [
        ("../escape", "must not start with '.'"),
        ("/tmp/abs", "must not contain '/'"),
        ("a\\u0000b", "control characters"),
        ("..", "must not be '.' or '..'"),
        ("x" * 300, "at most 200 bytes"),
    ],
)
def test_a_sweep_name_is_one_safe_path_component(name, why):
    text = f'name = "{name}"\nscenario = "paper-a"\n[method]\nname = "stay"\n'
    with pytest.raises(InputError, match="sweeps/<name>") as info:
        parse_sweep(text, source="s.toml")
    assert info.value.param == "name" and why in str(info.value)


@pytest.mark.parametrize(
    ("axes", "param", "words"),
    [
        ('"sensor.R" = [1.0]\nsensor.R = [2.0]', "axes.sensor.R", "given twice"),
        ("sensor.R = [1.0, 1]", "axes.sensor.R", "has 1.0 and 1, one value"),
        ("horizon.tf = [10, 10.0]\nsensor.R = [1.0, 2.0]", "axes.horizon.tf", "has 10 and 10.0"),
        ('sensor.R = [1.0, "x"]', "axes.sensor.R", "must be a number"),
    ],
)
def test_sweep_files_mean_one_thing(axes, param, words):
    text = f'scenario = "paper-a"\n[method]\nname = "stay"\n[axes]\n{axes}\n'
    with pytest.raises(InputError) as info:
        parse_sweep(text, source="s.toml")
    assert info.value.param == param and words in str(info.value)


# --------------------------------------------------------------------------- before any work


def test_bad_workers_leave_nothing(tmp_path, monkeypatch, capsys):
    from fieldwatch.app.cli import main

    monkeypatch.chdir(tmp_path)
    path = _file(tmp_path)
    for bad in ("0", "-3"):
        assert main(["sweep", str(path), "--workers", bad]) == 2
        assert main(["sweep", str(path), "--out", "o", "--workers", bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all("--workers must be a whole number >= 1" in e for e in err)
    assert sorted(os.listdir(tmp_path)) == ["sweep.toml"]  # no sweeps/, no o/


def test_workers_are_capped_at_the_cores():
    assert check_workers(None) is None
    assert check_workers(10_000) == available_cores() >= 1
    with pytest.raises(InputError, match="--scheduler"):
        check_workers(2, "tcp://x:8786")


def test_a_runs_file_fails_before_any_work(client, tmp_path):
    path = _file(tmp_path)
    out = tmp_path / "out"
    run_sweep(path, out, client=client, progress=False)
    for d in (out / "runs").iterdir():
        for f in d.iterdir():
            f.unlink()
        d.rmdir()
    (out / "runs").rmdir()
    (out / "runs").write_text("in the way")
    seen = []
    with pytest.raises(InputError, match="runs is not a directory"):
        run_sweep(path, out, client=client, progress=False, on_run=lambda r, row: seen.append(r))
    assert seen == [] and not (out / LOCK_FILE).exists()


# --------------------------------------------------------------------------- one sweep, one writer


def test_another_sweep_is_refused_and_force_replaces_it(client, tmp_path, capsys):
    from fieldwatch.app.cli import main

    out = tmp_path / "out"
    first = _file(tmp_path, "[1.0, 10.0]", "a.toml")
    result = run_sweep(first, out, client=client, progress=False)
    assert result.computed == 2 and len(_rows(out)) == 2
    marker = (out / SWEEP_MARKER).read_text()
    assert f"sweep = {sweep_hash(load_sweep(first))}" in marker
    # the same sweep, reworded (a comment): the same runs, resumed
    first.write_text("# the same\n" + first.read_text())
    assert run_sweep(first, out, client=client, progress=False).skipped == 2
    other = _file(tmp_path, "[100.0]", "b.toml")
    address = client.scheduler.address
    assert main(["sweep", str(other), "--out", str(out), "--scheduler", address]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another sweep's results" in err[0] and "--force" in err[0]
    assert len(_rows(out)) == 2 and len(list((out / "runs").iterdir())) == 2  # untouched
    args = ["sweep", str(other), "--out", str(out), "--scheduler", address, "--quiet", "--force"]
    assert main(args) == 0
    rows = _rows(out)
    assert len(rows) == 1 and rows[0].startswith("100.0,")
    assert len(list((out / "runs").iterdir())) == 1  # the old runs went with it
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [SWEEP_MARKER]


def test_a_second_writer_is_refused_and_a_crashed_ones_lock_is_cleaned(client, tmp_path):
    """A process holding the lock (another sweep) refuses this one at once; killed
    (SIGKILL: no clean-up), its lock is stale and the next sweep takes it over."""
    path = _file(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from pathlib import Path
            from fieldwatch.app.sweep import SweepLock
            with SweepLock(Path({str(out)!r}), "out"):
                print("locked", flush=True)
                time.sleep(600)
            """)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        owner = json.loads((out / LOCK_FILE).read_text())
        assert owner["pid"] == holder.pid
        with pytest.raises(InputError, match=f"another sweep \\(process {holder.pid} "):
            run_sweep(path, out, client=client, progress=False)
        assert not (out / "results.csv").exists() and not (out / "runs").exists()
    finally:
        holder.kill()
        holder.wait()
    assert (out / LOCK_FILE).exists()  # left by the crash
    result = run_sweep(path, out, client=client, progress=False)
    assert result.computed == 2 and len(_rows(out)) == 2
    assert not (out / LOCK_FILE).exists()


def test_a_lock_of_a_reused_pid_is_stale(tmp_path):
    """The owner's pid runs, but started at another time: another process, the lock stale."""
    (tmp_path / LOCK_FILE).write_text(
        json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "start": -1})
    )
    with SweepLock(tmp_path, "x"):
        assert json.loads((tmp_path / LOCK_FILE).read_text())["start"] != -1
    assert not (tmp_path / LOCK_FILE).exists()
    with SweepLock(tmp_path, "x"), pytest.raises(InputError, match="being written"):
        SweepLock(tmp_path, "x").__enter__()


def test_a_crashed_sweeps_lock_alone_is_a_sweep_directory(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / LOCK_FILE).write_text("{}")
    assert check_sweep_dir(tmp_path / "out") == (tmp_path / "out").resolve()


def test_temporary_names_are_unique_and_never_left(tmp_path):
    names = []

    def write(tmp):
        names.append(tmp.name)
        tmp.write_text("x")

    replace_file(tmp_path / "results.csv", write)
    replace_file(tmp_path / "results.csv", write)
    assert names[0] != names[1] and all(n.startswith(".results.") for n in names)

    def fail(tmp):
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        replace_file(tmp_path / "summary.png", fail)
    assert sorted(os.listdir(tmp_path)) == ["results.csv"]
