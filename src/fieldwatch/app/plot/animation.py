"""Robot and uncertainty map over the horizon: a GIF (Pillow) or an MP4 (ffmpeg) of bounded size."""

from __future__ import annotations

import os
from pathlib import Path as FilePath

import numpy as np
from matplotlib import animation
from matplotlib.figure import Figure

from ...errors import invalid
from ..runs import Run
from .drawing import (
    UNCERTAINTY_CMAP,
    add_colorbar,
    aspect,
    colour_scale,
    contours,
    draw_map,
    team_overlay,
)
from .maps import map_title, uncertainty, uncertainty_label

#: the artists of a team's robots, drawn anew each frame
TEAM_GIDS = ("trajectory", "trajectory-edge", "robot")

#: largest frame count :func:`animate` accepts (bounds the file size for any horizon)
MAX_FRAMES = 1000


def animate(
    run: Run,
    filename: str | os.PathLike,
    *,
    frames: int = 100,
    duration: float = 10.0,
    span: tuple[float, float] | None = None,
    trail: float | None = None,
    nx: int = 40,
    width: float = 5.0,
    dpi: int = 80,
) -> FilePath:
    """Robot and uncertainty map over the horizon, as a GIF (Pillow) or an MP4 (ffmpeg).

    The file's size is bounded whatever the horizon: ``frames`` evenly spaced
    times (at most :data:`MAX_FRAMES`) on a figure of fixed pixel size
    (``width × dpi`` pixels wide). One colour scale for all frames.

    Parameters
    ----------
    run : Run
    filename : path
        Ends in ``.gif`` or ``.mp4`` (MP4 needs ``ffmpeg`` on PATH).
    frames : int
        Number of frames, 2 to :data:`MAX_FRAMES`.
    duration : float
        Playing time in seconds (frame rate ``frames / duration``).
    span : (float, float), optional
        Part of the horizon to animate (default ``[t0, tf]``).
    trail : float, optional
        Seconds of path shown behind the robot, finite and > 0 (default all;
        a few periods help on long horizons).
    nx : int
        Grid points per axis.
    width : float
        Figure width in inches.
    dpi : int

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        Bad options, an unknown suffix, or MP4 without ffmpeg.
    """
    out = FilePath(filename)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise invalid("animate", f"must name a .gif or .mp4 file; got {str(out)!r}")
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)):
        raise invalid("frames", f"must be a whole number; got {frames!r}")
    if not 2 <= frames <= MAX_FRAMES:
        raise invalid("frames", f"must be in [2, {MAX_FRAMES}]; got {frames}")
    if not (np.isfinite(duration) and duration > 0):
        raise invalid("duration", f"must be > 0 seconds; got {duration!r}")
    if trail is not None and not (np.isfinite(trail) and trail > 0):
        raise invalid("trail", f"must be > 0 seconds (omit it for the whole path); got {trail!r}")
    pr = run.problem
    a, b = (run.t0, run.tf) if span is None else (float(span[0]), float(span[1]))
    if not run.t0 <= a < b <= run.tf:
        raise invalid("span", f"must satisfy t0 <= start < end <= tf = {run.tf:g}; got {[a, b]}")
    fps = frames / duration
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise invalid("animate", f"{str(out)!r}: an .mp4 needs ffmpeg, not on PATH; use .gif")
        writer = animation.FFMpegWriter(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])
    else:
        writer = animation.PillowWriter(fps=fps)

    tau = np.linspace(a, b, frames)
    Sigmas = run.covariance(tau)
    grid, values = uncertainty(pr, Sigmas, nx)
    pos = run.position(tau)
    norm = colour_scale(values)
    height = width * aspect(pr) * 0.8 + 0.6
    fig = Figure(figsize=(width, height), dpi=dpi, layout="constrained")
    ax = fig.add_subplot()
    spacing = (b - a) / (frames - 1)

    since = None if trail is None else a - trail
    title = f"{run.name}   {map_title(run, a, Sigmas[0], spacing)}"
    fill, lines, traj, robot, _ = draw_map(
        ax, pr, grid, values[0], norm, UNCERTAINTY_CMAP, run.trail(a, since), pos[0], title
    )
    add_colorbar(fig, fill, ax, f"{uncertainty_label(pr)} (one scale)")
    fig.draw_without_rendering()
    fig.set_layout_engine("none")  # keep the first frame's layout: no re-layout per frame
    out.parent.mkdir(parents=True, exist_ok=True)
    with writer.saving(fig, str(out), dpi):
        writer.grab_frame()
        for k in range(1, frames):
            # redraw the contours on the fixed scale; move the path and the robot
            fill.remove()
            lines.remove()
            fill, lines = contours(ax, grid, values[k], norm, UNCERTAINTY_CMAP)
            since = None if trail is None else tau[k] - trail
            path_k = run.trail(tau[k], since)
            if pr.m > 1:  # a team: every robot's path and marker drawn anew, one colour each
                for line in [ln for ln in ax.get_lines() if ln.get_gid() in TEAM_GIDS]:
                    line.remove()
                team_overlay(ax, path_k, pos[k])
            else:
                traj.set_data(path_k[:, 0], path_k[:, 1])
                robot.set_data([pos[k, 0]], [pos[k, 1]])
            ax.set_title(
                f"{run.name}   {map_title(run, tau[k], Sigmas[k], spacing)}", fontsize="medium"
            )
            writer.grab_frame()
    return out
