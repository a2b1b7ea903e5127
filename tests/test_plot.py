"""Pictures: every figure kind drawn from a real solved run (paper-a), and its content checked."""

from __future__ import annotations

import dataclasses
import importlib.util
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402
from PIL import Image  # noqa: E402

from fieldwatch.app.cli import main  # noqa: E402
from fieldwatch.app.plot import (  # noqa: E402
    MAX_FRAMES,
    Run,
    animate,
    candidate_costs,
    detail_window,
    load_run,
    motion_period,
    plot_candidates,
    plot_diagnostics,
    plot_estimate,
    plot_field,
    plot_fields,
    plot_speed,
    plot_uncertainty,
    plot_uncertainty_panels,
    sample_field,
    uncertainty,
)
from fieldwatch.errors import InputError  # noqa: E402
from fieldwatch.model.field import pointwise_variance  # noqa: E402
from fieldwatch.model.kalman import estimate  # noqa: E402
from fieldwatch.model.simulation import simulate  # noqa: E402

GALLERY_SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "make_gallery.py"


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """``fieldwatch solve paper-a --plot`` into RUNS/paper-a: (run directory, exit status)."""
    runs = tmp_path_factory.mktemp("runs")
    run_dir = runs / "paper-a"
    status = main(["solve", "paper-a", "--out", str(run_dir), "--quiet", "--plot"])
    return run_dir, status


@pytest.fixture(scope="module")
def run(solved):
    return load_run(solved[0])


def _by_gid(ax, gid):
    found = [a for a in ax.get_children() if a.get_gid() == gid]
    assert len(found) == 1, f"{len(found)} artists with gid {gid!r}"
    return found[0]


def _map_axes(fig):
    return [ax for ax in fig.axes if any(a.get_gid() == "robot" for a in ax.get_children())]


def _png_size(fig, dpi):
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    buf.seek(0)
    return Image.open(buf).size


def _expected_pixels(fig, dpi):
    w, h = fig.get_size_inches()
    return round(w * dpi), round(h * dpi)


# --------------------------------------------------------------------------- solve --plot


def test_solve_plot_writes_the_figures_into_the_run_directory(solved, run):
    run_dir, status = solved
    assert status == 0
    for name in ("maps.png", "field.png", "diagnostics.png"):
        with Image.open(run_dir / name) as im:
            assert im.format == "PNG" and im.size[0] > 500 and im.size[1] > 300
    # the default maps are the paper's six times, in a 3-by-2 panel figure at 100 dpi
    fig = plot_uncertainty_panels(run)
    with Image.open(run_dir / "maps.png") as im:
        assert im.size == _expected_pixels(fig, 100)


# --------------------------------------------------------------------------- uncertainty maps


def test_single_map_at_a_mesh_time_matches_the_solvers_covariance(run):
    sol, pr = run.solution, run.problem
    k = int(np.argmin(np.abs(sol.t - 2.0)))
    t = float(sol.t[k])
    art = plot_uncertainty(run, t)
    assert art.values.shape == (50, 50)  # the paper's 50 × 50 grid
    # independent truth: C(q) Σ C(q)ᵀ from the solver's own Σ at that mesh time
    ref = pr.estimation_weight * pointwise_variance(pr.basis.C(pr.domain.grid(50)), sol.Sigma[k])
    np.testing.assert_allclose(art.values, ref, rtol=1e-13)
    # the colour scale is the map's range, and the colour bar shows all of it
    assert art.fill.get_clim() == (art.values.min(), art.values.max())
    assert art.fill.get_clim() == pytest.approx((ref.min(), ref.max()), rel=1e-6)
    assert art.colorbar.mappable is art.fill
    assert art.colorbar.ax.get_ylim() == pytest.approx(art.fill.get_clim())
    # the trajectory so far: exactly the solution's samples up to t (t is a sample)
    np.testing.assert_array_equal(art.trajectory.get_xydata(), sol.p[: k + 1])
    assert to_rgba(art.trajectory.get_color()) == to_rgba("black")
    # the robot: a yellow circle at p(t)
    np.testing.assert_allclose(art.robot.get_xydata(), sol.p[k : k + 1], atol=1e-9)
    assert art.robot.get_marker() == "o"
    assert to_rgba(art.robot.get_markerfacecolor()) == to_rgba("yellow")
    np.testing.assert_array_equal(art.centres.get_xydata(), pr.basis.centres)
    assert art.ax.get_xlim() == pr.domain.x and art.ax.get_ylim() == pr.domain.y
    assert f"t = {t:.4g}" in art.ax.get_title()


def test_panels_at_the_paper_times_share_one_colour_scale(run):
    sol, pr = run.solution, run.problem
    times = np.array(run.scenario.plot_times)
    assert times.tolist() == [0.01, 0.4, 0.6, 1.0, 2.0, 10.0]  # docs/model.md, Fig. 2
    fig = plot_uncertainty_panels(run)
    axes = _map_axes(fig)
    assert len(axes) == times.size
    _, values = uncertainty(pr, run.covariance(times))
    lo, hi = values.min(), values.max()
    # independent truth: Σ(t) integrated anew along the path (Riccati equation (6))
    _, exact = uncertainty(pr, run.covariance(times, exact=True))
    assert (lo, hi) == pytest.approx((exact.min(), exact.max()), rel=1e-7)
    for ax, t in zip(axes, times, strict=True):
        assert ax.collections[0].get_clim() == (lo, hi)  # one scale for every panel
        assert ax.get_title().startswith(f"t = {t:.4g}")
        line = _by_gid(ax, "trajectory").get_xydata()
        upto = sol.t <= t
        np.testing.assert_array_equal(line[: upto.sum()], sol.p[upto])
        assert len(line) == upto.sum() + (t not in sol.t)  # then p(t), unless t is a sample
        robot = _by_gid(ax, "robot").get_xydata()[0]
        np.testing.assert_allclose(line[-1], robot, rtol=0, atol=1e-12)
        rough_p = [np.interp(t, sol.t, sol.p[:, i]) for i in range(2)]
        np.testing.assert_allclose(robot, rough_p, atol=1e-3 * pr.domain.size)
    bars = [ax for ax in fig.axes if "one colour scale for all panels" in ax.get_ylabel()]
    assert len(bars) == 1
    assert _png_size(fig, 30) == _expected_pixels(fig, 30)


def test_covariance_between_samples_matches_the_riccati_integration(run):
    sol = run.solution
    k = np.arange(0, sol.t.size, 9)
    np.testing.assert_array_equal(run.covariance(sol.t[k]), sol.Sigma[k])  # exact at samples
    mid = 0.5 * (sol.t[k] + sol.t[k + 1])
    np.testing.assert_allclose(run.covariance(mid), run.covariance(mid, exact=True), rtol=1e-7)


def test_panel_times_are_checked(run):
    with pytest.raises(InputError, match=r"times must be .* \[0, 10\]; got \[1.0, 11.0\]"):
        plot_uncertainty_panels(run, [1.0, 11.0])
    with pytest.raises(InputError, match="times must be one or more"):
        plot_uncertainty_panels(run, [])


# --------------------------------------------------------------------------- the field


def test_field_panels_show_one_seeded_realisation(run):
    pr = run.problem
    times = [0.0, 1.0, 2.0]
    fig = plot_field(run, times, seed=5, nx=30)
    axes = _map_axes(fig)
    assert len(axes) == 3
    t_used, x = sample_field(pr, times, seed=5)
    np.testing.assert_allclose(t_used, times, atol=1e-3)
    phi = np.einsum("abi,ki->kab", pr.basis.C(pr.domain.grid(30)), x)
    top = np.abs(phi).max()
    for ax in axes:
        assert ax.collections[0].get_clim() == pytest.approx((-top, top), rel=1e-12)
    # seeded: the same seed gives the same field, another seed another
    np.testing.assert_array_equal(sample_field(pr, times, seed=5)[1], x)
    assert not np.allclose(sample_field(pr, times, seed=6)[1], x)
    assert _png_size(fig, 20) == _expected_pixels(fig, 20)


# --------------------------------------------------------------------------- diagnostics


def test_diagnostics_draw_the_solutions_arrays(run):
    sol = run.solution
    fig = plot_diagnostics(run)
    lines = {a.get_gid(): a for ax in fig.axes for a in ax.get_lines() if a.get_gid()}
    np.testing.assert_array_equal(lines["trace_MSigma"].get_ydata(), sol.trace_MSigma)
    np.testing.assert_array_equal(lines["speed"].get_ydata(), np.linalg.norm(sol.u, axis=1))
    np.testing.assert_array_equal(lines["hamiltonian"].get_ydata(), sol.H)
    lo, hi = lines["hamiltonian"].axes.get_ylim()
    assert lo < sol.H.min() and sol.H.max() < hi
    assert "relative drift" in lines["hamiltonian"].axes.get_title()
    np.testing.assert_array_equal(lines["lam0"].get_ydata(), sol.lam[:, 0])
    np.testing.assert_array_equal(lines["lam1"].get_ydata(), sol.lam[:, 1])
    np.testing.assert_array_equal(lines["Lam00"].get_ydata(), sol.Lam[:, 0, 0])
    for gid, line in lines.items():
        if gid == "path":
            np.testing.assert_array_equal(line.get_xydata(), sol.p)
        else:
            np.testing.assert_array_equal(line.get_xdata(), sol.t)
    # paper-a's solve tries several candidates: a bar per cost, the chosen one highlighted
    records = [r for r in sol.diagnostics["candidates"] if r.get("cost") is not None]
    assert len(records) > 1
    bars = [p for ax in fig.axes for p in ax.patches if p.get_gid() == "candidates"]
    widths = sorted(p.get_width() for p in bars)
    assert widths == pytest.approx(sorted(r["cost"] for r in records), rel=1e-12)
    chosen = [c for c in candidate_costs(run) if c["chosen"]]
    # the gradient method's candidates carry J_Δ on its coarsest grid: the chosen one is
    # the answer's J up to that grid's discretisation error (about 1e-4 here)
    assert len(chosen) == 1 and chosen[0]["cost"] == pytest.approx(sol.cost, rel=1e-3)
    assert _png_size(fig, 20) == _expected_pixels(fig, 20)


def test_diagnostics_without_several_candidates_has_no_bar_chart(run):
    one = dataclasses.replace(run.solution, diagnostics={"candidates": []})
    single = Run(run.scenario, one)
    fig = plot_diagnostics(single)
    assert not [p for ax in fig.axes for p in ax.patches if p.get_gid() == "candidates"]
    ax = plot_candidates(single)
    assert "no candidate costs" in ax.texts[0].get_text()


def _looping(run, periods: int, period: float = 1.5, knots: int = 60) -> Run:
    """``run``'s scenario over ``periods × period`` seconds, the robot circling every ``period`` s.

    Synthetic arrays, ``knots`` samples a period: ``p`` a circle of radius 3
    about (25, 25), ``u = ṗ``, ``λ = −u`` (as at an optimum), ``tr(MΣ)``, ``Λ``
    and a flat ``H`` with the motion's period.
    """
    pr = run.problem.replace(tf=run.problem.t0 + periods * period)
    t = np.linspace(pr.t0, pr.tf, periods * knots + 1)
    w = 2 * np.pi / period
    c, s = np.cos(w * (t - pr.t0)), np.sin(w * (t - pr.t0))
    p = 25.0 + 3.0 * np.column_stack([c, s])
    u = 3.0 * w * np.column_stack([-s, c])
    n = pr.n
    sol = dataclasses.replace(
        run.solution,
        t=t,
        p=p,
        u=u,
        Sigma=np.broadcast_to(pr.Sigma0, (t.size, n, n)).copy(),
        trace_MSigma=100.0 + 10.0 * s,
        lam=-u,
        Lam=(1.0 + 0.5 * c)[:, None, None] * np.eye(n),
        H=5.0 + 1e-9 * c,
        diagnostics={},
    )
    return Run(dataclasses.replace(run.scenario, problem=pr), sol)


def test_motion_period_and_detail_window_follow_the_rule(run):
    loop = _looping(run, periods=40)
    # independent truth: the circle's period; mid-horizon, 4 periods wide
    assert motion_period(loop) == pytest.approx(1.5, rel=1e-3)
    a, b = detail_window(loop)
    assert (a + b) / 2 == pytest.approx(30.0, abs=1e-9)
    assert b - a == pytest.approx(4 * 1.5, rel=1e-3)
    assert detail_window(loop, periods=2)[1] - detail_window(loop, periods=2)[0] == pytest.approx(
        3.0, rel=1e-3
    )
    # 12 periods or fewer: the whole horizon is readable, no window
    assert detail_window(_looping(run, periods=10)) is None
    # paper-a flies to the basis and parks: it hardly turns (numerical noise is no turn)
    assert detail_window(run) is None
    with pytest.raises(InputError, match="periods must satisfy"):
        detail_window(loop, periods=0)


def test_fast_loop_diagnostics_add_a_detail_window_with_the_solutions_data(run):
    loop = _looping(run, periods=40)
    sol = loop.solution
    fig = plot_diagnostics(loop)
    a, b = detail_window(loop)
    inside = (sol.t >= a) & (sol.t <= b)
    lines = {x.get_gid(): x for ax in fig.axes for x in ax.get_lines() if x.get_gid()}
    expected = {
        "trace_MSigma": sol.trace_MSigma,
        "speed": np.linalg.norm(sol.u, axis=1),
        "hamiltonian": sol.H,
        "lam0": sol.lam[:, 0],
        "lam1": sol.lam[:, 1],
        "Lam00": sol.Lam[:, 0, 0],
    }
    for gid, y in expected.items():
        # the whole horizon as before, and the same quantity over the window only
        np.testing.assert_array_equal(lines[gid].get_xdata(), sol.t)
        np.testing.assert_array_equal(lines[gid].get_ydata(), y)
        detail = lines[gid + "_detail"]
        np.testing.assert_array_equal(detail.get_xdata(), sol.t[inside])
        np.testing.assert_array_equal(detail.get_ydata(), y[inside])
        assert detail.axes.get_xlim() == pytest.approx((a, b))
        assert lines[gid].axes.get_xlim() == pytest.approx((sol.t[0], sol.t[-1]))
    np.testing.assert_array_equal(lines["path_detail"].get_xydata(), sol.p[inside])
    # about 4 periods × 60 samples in the window
    assert 4 * 60 - 2 <= inside.sum() <= 4 * 60 + 2
    # the window is shaded on the five whole-horizon time series
    spans = [x for ax in fig.axes for x in ax.patches if x.get_gid() == "detail_window"]
    assert len(spans) == 5
    for span in spans:
        assert (span.get_x(), span.get_x() + span.get_width()) == pytest.approx((a, b))
    titles = [sf._suptitle.get_text() for sf in fig.subfigs if sf._suptitle]
    assert any("4 periods of the motion (T ≈ 1.5 s)" in text for text in titles)
    assert _png_size(fig, 20) == _expected_pixels(fig, 20)


def test_detail_window_can_be_chosen_or_refused(run):
    sol = run.solution
    # paper-a: none by default; one on request
    fig = plot_diagnostics(run)
    assert not [
        x for ax in fig.axes for x in ax.get_lines() if str(x.get_gid()).endswith("_detail")
    ]
    fig = plot_diagnostics(run, detail=(1.0, 2.0))
    lines = {x.get_gid(): x for ax in fig.axes for x in ax.get_lines() if x.get_gid()}
    inside = (sol.t >= 1.0) & (sol.t <= 2.0)
    np.testing.assert_array_equal(lines["speed_detail"].get_xdata(), sol.t[inside])
    # a fast loop without the window: only the whole horizon, nothing shaded
    fig = plot_diagnostics(_looping(run, 40), detail=None)
    gids = [str(x.get_gid()) for ax in fig.axes for x in [*ax.get_lines(), *ax.patches]]
    assert "speed" in gids and not [g for g in gids if "detail" in g]
    for bad in ((2.0, 1.0), (-1.0, 1.0), "some", (1.0,), (1.0, 1.0 + 1e-9)):
        with pytest.raises(InputError, match="detail must"):
            plot_diagnostics(run, detail=bad)
    with pytest.raises(InputError, match="window must satisfy t0 <= start < end"):
        plot_speed(run, window=(2.0, 1.0))


# --------------------------------------------------------------------------- animation


def test_gif_has_the_requested_frames_and_timing(run, tmp_path):
    out = animate(run, tmp_path / "a.gif", frames=4, duration=2.0, nx=15, width=3.0, dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == 4
        assert im.info["duration"] == 500  # ms per frame: duration / frames
        assert im.size[0] == 120  # width × dpi, whatever the horizon
    part = animate(run, tmp_path / "b.gif", frames=3, span=(1.0, 2.0), trail=0.5, nx=10, dpi=30)
    with Image.open(part) as im:
        assert im.n_frames == 3


def test_animation_options_are_checked(run, tmp_path, monkeypatch):
    with pytest.raises(InputError, match="frames must be in"):
        animate(run, tmp_path / "a.gif", frames=MAX_FRAMES + 1)
    with pytest.raises(InputError, match="frames must be in"):
        animate(run, tmp_path / "a.gif", frames=1)
    with pytest.raises(InputError, match="duration must be > 0"):
        animate(run, tmp_path / "a.gif", duration=0.0)
    with pytest.raises(InputError, match=r"\.gif or \.mp4"):
        animate(run, tmp_path / "a.avi")
    with pytest.raises(InputError, match="span must satisfy"):
        animate(run, tmp_path / "a.gif", span=(2.0, 1.0))
    for trail in (-1.0, 0.0, float("nan")):  # issue 11: --trail -1 was accepted
        with pytest.raises(InputError, match=r"^trail must be > 0 seconds"):
            animate(run, tmp_path / "a.gif", trail=trail)
    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    with pytest.raises(InputError, match="needs ffmpeg"):
        animate(run, tmp_path / "a.mp4")
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(not animation.writers.is_available("ffmpeg"), reason="no ffmpeg on PATH")
def test_mp4_with_ffmpeg(run, tmp_path):
    out = animate(run, tmp_path / "a.mp4", frames=3, nx=10, dpi=30)
    assert out.stat().st_size > 0


# --------------------------------------------------------------------------- simulation pictures


@pytest.fixture(scope="module")
def sim_a(run):
    """3 seeded Monte Carlo runs of paper-a along its solved path, the first kept."""
    return simulate(run.problem, run.path, runs=3, keep=1, seed=11, dt=0.05, predict=True)


def test_simulated_fields_are_the_true_and_estimated_weights_on_the_grid(run, sim_a):
    pr, sim = run.problem, sim_a
    fig = plot_fields(pr, sim, [1.0, 5.0], nx=30)
    axes = _map_axes(fig)
    assert len(axes) == 4  # true (top) and estimate (bottom) at two times
    k = sim.index([1.0, 5.0])
    Cq = pr.C(pr.domain.grid(30))
    truth = [Cq @ sim.x[kk, 0] for kk in k] + [Cq @ sim.xhat[kk, 0] for kk in k]
    top = max(float(np.max(np.abs(f))) for f in truth)
    for ax, kk, field in zip(axes, [*k, *k], truth, strict=True):
        (im,) = ax.images
        np.testing.assert_allclose(im.get_array(), field, rtol=1e-12, atol=1e-12)
        assert im.get_clim() == pytest.approx((-top, top))  # one symmetric scale for all
        np.testing.assert_array_equal(_by_gid(ax, "trajectory").get_xydata(), sim.p[: kk + 1])
        np.testing.assert_array_equal(_by_gid(ax, "robot").get_xydata(), sim.p[kk : kk + 1])
        np.testing.assert_array_equal(_by_gid(ax, "centres").get_xydata(), pr.basis.centres)
    assert _png_size(fig, 20) == _expected_pixels(fig, 20)
    with pytest.raises(InputError, match="run must be one of the 1 kept runs"):
        plot_fields(pr, sim, [1.0], run=1)


def test_estimate_pictures_show_the_estimate_and_its_standard_deviation(run, sim_a):
    pr = run.problem
    est = estimate(pr, sim_a.sample(0))
    fig = plot_estimate(pr, est, [2.0, 8.0], nx=20)
    axes = _map_axes(fig)
    assert len(axes) == 4
    grid, phi, var = est.field([2.0, 8.0], 20)
    std = np.sqrt(var)
    for ax, values, lo_hi in zip(
        axes,
        [phi[0], phi[1], std[0], std[1]],
        [(-np.abs(phi).max(), np.abs(phi).max())] * 2 + [(0.0, std.max())] * 2,
        strict=True,
    ):
        (im,) = ax.images
        np.testing.assert_allclose(im.get_array(), values, rtol=1e-12, atol=1e-12)
        assert im.get_clim() == pytest.approx(lo_hi)
    upto = est.t <= 8.0
    np.testing.assert_array_equal(_by_gid(axes[1], "trajectory").get_xydata(), est.p[upto])
    np.testing.assert_array_equal(_by_gid(axes[3], "robot").get_xydata(), est.p[upto][-1:])


# --------------------------------------------------------------------------- run directories


def test_bad_run_directories(run, tmp_path):
    with pytest.raises(InputError, match="no such directory"):
        load_run(tmp_path / "nope")
    with pytest.raises(InputError, match="missing scenario.toml"):
        load_run(tmp_path)
    empty = dataclasses.replace(
        run.solution,
        t=np.empty(0),
        p=np.empty((0, 2)),
        u=np.empty((0, 2)),
        Sigma=np.empty((0, 1, 1)),
        message="did not converge",
    )
    with pytest.raises(InputError, match="holds no trajectory .*did not converge"):
        Run(run.scenario, empty)


# --------------------------------------------------------------------------- the command line


def test_cli_plot_writes_the_requested_figures(solved, tmp_path, capsys):
    run_dir, _ = solved
    out = tmp_path / "figs"
    args = ["plot", str(run_dir), "--out", str(out), "--what", "maps", "--times", "1", "5"]
    assert main(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["maps.png"]
    assert "wrote" in capsys.readouterr().out
    gif = tmp_path / "anim" / "robot.gif"
    assert main(["plot", str(run_dir), "--animate", str(gif), "--frames", "3"]) == 0
    with Image.open(gif) as im:
        assert im.n_frames == 3
    assert not (tmp_path / "anim" / "maps.png").exists()  # --animate alone: only the animation


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--times", "99"], "times must be"),
        (["--animate", "x.mp3"], ".gif or .mp4"),
    ],
)
def test_cli_plot_bad_input_exits_2(solved, tmp_path, capsys, extra, message):
    assert main(["plot", str(solved[0]), "--out", str(tmp_path), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_cli_plot_unknown_figure_kind_exits_2(solved, capsys):
    with pytest.raises(SystemExit) as info:
        main(["plot", str(solved[0]), "--what", "everything"])
    assert info.value.code == 2
    assert "invalid choice: 'everything'" in capsys.readouterr().err


def test_cli_plot_bad_run_directory_exits_2(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "no such directory" in err and "Traceback" not in err


# --------------------------------------------------------------------------- the gallery


def test_gallery_draws_what_is_solved_and_says_what_is_not(solved, tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("make_gallery", GALLERY_SCRIPT)
    gallery = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gallery)
    runs = solved[0].parent
    out = tmp_path / "gallery"
    args = ["paper-a", "paper-c", "--runs", str(runs), "--out", str(out), "--solve", "never"]
    assert gallery.main(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["paper-a.png"]
    assert (out / "paper-a.png").stat().st_size < gallery.MAX_BYTES
    said = capsys.readouterr().out
    assert "paper-c: not drawn" in said and "drew 1 of 2" in said


def test_a_run_shorter_than_its_horizon_is_drawn_only_where_it_has_samples(paper_b):
    """A periodic loop's run holds one lap (T < the scenario's tf): pictures stay on the lap,
    never extrapolating the path or Σ past its last sample."""
    from fieldwatch.app.runs import Run, check_times
    from fieldwatch.methods import Solution, Status
    from fieldwatch.model.judge import evaluate

    pr = paper_b.problem
    lap = pr.replace(tf=pr.t0 + 0.3 * pr.duration)
    t = np.linspace(lap.t0, lap.tf, 31)
    p = pr.p0 + np.column_stack([5 * np.sin(t - lap.t0), 0 * t])
    ev = evaluate(lap, t, p)
    sol = Solution.from_evaluation(pr, "test", Status.VERIFIED, "one lap", ev, kind="pmp")
    run = Run(paper_b, sol, "lap")
    assert run.tf == pytest.approx(lap.tf) and run.t0 == pr.t0
    for default in ("plot", "field"):
        tau = check_times(run, default=default)
        assert tau.max() <= lap.tf + 1e-12
    with pytest.raises(InputError, match="times must be"):
        check_times(run, [pr.tf])
    full = Run(paper_b, Solution.from_evaluation(pr, "test", Status.VERIFIED, "", evaluate(
        pr, np.linspace(pr.t0, pr.tf, 11), np.tile(pr.p0, (11, 1))), kind="pmp"), "full")
    assert full.tf == pr.tf  # a whole-horizon run keeps the scenario's times
