"""What every picture over the domain is drawn with: colour scales, contours, markers, panels.

Shared by the modules of :mod:`fieldwatch.app.plot` (not re-exported): one look for
the robot (yellow circle), its path (black line), the basis centres (white
crosses) and a site's geofence and obstacles (:func:`draw_site`) on every map, one
colour scale per figure, one panel grid.
"""

from __future__ import annotations

import numpy as np
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ...model.problem import Problem

#: colour maps: uncertainty (sequential, dark where it is low) and field (diverging about 0)
UNCERTAINTY_CMAP = "viridis"
FIELD_CMAP = "RdBu_r"
#: filled-contour bands and contour lines per map
FILL_LEVELS = 24
LINE_LEVELS = 8

ROBOT = dict(marker="o", ms=9, mfc="yellow", mec="k", mew=1.2, ls="none", zorder=5, clip_on=False)
CENTRES = dict(marker="x", ms=8, color="white", mew=2.0, ls="none", zorder=4)
TRAIL = dict(color="k", lw=1.3, zorder=3)
#: a site (issue 25): the obstacles grey with a black edge, their clearance dashed, what the
#: geofence cuts off the rectangle veiled white, the fence a black line; under the path
OBSTACLE = dict(facecolor="0.55", edgecolor="k", lw=1.0, zorder=2.6)
CLEARANCE = dict(color="k", lw=0.7, ls=(0, (3, 2)), zorder=2.6)
OUTSIDE = dict(facecolor="white", edgecolor="none", alpha=0.75, zorder=2.5)
FENCE = dict(color="k", lw=1.6, zorder=2.7)
#: a team's robots, one colour each (paths and markers), in robot order
TEAM_COLOURS = ("#e41a1c", "#ff7f00", "#ffff33", "#4daf4a", "#f781bf", "#a65628", "#984ea3",
                "#377eb8", "#999999", "#ffffff")


def colour_scale(values: np.ndarray, symmetric: bool = False) -> Normalize:
    """One colour scale over all of ``values``: their min and max (or ±max|v|)."""
    if symmetric:
        top = float(np.max(np.abs(values)))
        lo, hi = -top, top
    else:
        lo, hi = float(np.min(values)), float(np.max(values))
    if not hi > lo:  # a constant map: widen so that the levels increase
        pad = max(abs(hi), 1.0) * 1e-9
        lo, hi = lo - pad, hi + pad
    return Normalize(lo, hi)


def contours(ax, grid, values, norm, cmap):
    """Filled contours on the norm's range and thin contour lines between; both shared-scale."""
    X, Y = grid[..., 0], grid[..., 1]
    levels = np.linspace(norm.vmin, norm.vmax, FILL_LEVELS + 1)
    fill = ax.contourf(X, Y, values, levels=levels, norm=norm, cmap=cmap)
    line_levels = np.linspace(norm.vmin, norm.vmax, LINE_LEVELS + 2)[1:-1]
    lines = ax.contour(X, Y, values, levels=line_levels, colors="k", linewidths=0.5, alpha=0.45)
    return fill, lines


def image(ax, grid: np.ndarray, values: np.ndarray, norm: Normalize, cmap):
    """``values`` on the points of ``Domain.grid`` as an image, one cell centred on each."""
    x, y = grid[0, :, 0], grid[:, 0, 1]
    dx, dy = (x[-1] - x[0]) / max(x.size - 1, 1), (y[-1] - y[0]) / max(y.size - 1, 1)
    extent = (x[0] - dx / 2, x[-1] + dx / 2, y[0] - dy / 2, y[-1] + dy / 2)
    return ax.imshow(
        values, origin="lower", extent=extent, interpolation="nearest", norm=norm, cmap=cmap
    )


def _patch(geometry, **style):
    """A shapely polygon (holes included) as one matplotlib patch."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path

    rings = [geometry.exterior, *geometry.interiors]
    verts = [np.asarray(r.coords) for r in rings]
    codes = [np.r_[Path.MOVETO, np.full(len(v) - 2, Path.LINETO), Path.CLOSEPOLY] for v in verts]
    return PathPatch(Path(np.vstack(verts), np.concatenate(codes)), **style)


def draw_site(ax, problem: Problem) -> list:
    """A site's geofence and obstacles on a map (nothing for a plain rectangle).

    The obstacles filled grey (``gid`` ``"obstacle"``), each one's clearance dashed round it
    (``"clearance"``), what the geofence polygon cuts off the rectangle veiled
    (``"outside-fence"``) and the fence's outline (``"geofence"``). Returns the artists.
    """
    import shapely

    lay = problem.layout
    if lay is None:
        return []
    out = []
    d = problem.domain
    if lay.polygon is not None:
        fence = lay.fence(d)
        rest = shapely.box(d.x[0], d.y[0], d.x[1], d.y[1]).difference(fence)
        for g in getattr(rest, "geoms", [rest]):
            if g.geom_type == "Polygon" and g.area > 0:
                out.append(ax.add_patch(_patch(g, gid="outside-fence", **OUTSIDE)))
        xy = np.asarray(fence.exterior.coords)
        (line,) = ax.plot(xy[:, 0], xy[:, 1], gid="geofence", **FENCE)
        out.append(line)
    for ob in lay.obstacles:
        out.append(ax.add_patch(_patch(ob.geometry, gid="obstacle", **OBSTACLE)))
        if lay.clearance > 0:
            xy = np.asarray(ob.geometry.buffer(lay.clearance, quad_segs=16).exterior.coords)
            (line,) = ax.plot(xy[:, 0], xy[:, 1], gid="clearance", **CLEARANCE)
            out.append(line)
    return out


def overlay(ax, problem: Problem, trail, robot, title: str):
    """Trajectory so far, robot and basis centres on a map of the domain (and a site's
    geofence and obstacles, :func:`draw_site`); axes in domain units.

    Parameters
    ----------
    trail : ndarray, shape (k, 2) (a team's (k, m, 2)), or None
    robot : ndarray, shape (2,) (a team's (m, 2)), or None

    Returns
    -------
    trajectory, robot, centres : Line2D (the first two None when not drawn)
        With ``gid`` ``"trajectory"``, ``"robot"``, ``"centres"``. A team's robots
        are drawn one colour each (``TEAM_COLOURS``), every path with ``gid``
        ``"trajectory"`` and every marker ``"robot"``; the first robot's are returned.
    """
    draw_site(ax, problem)
    c = problem.basis.centres
    (centres,) = ax.plot(c[:, 0], c[:, 1], **CENTRES)
    centres.set_gid("centres")
    team = np.ndim(trail) == 3 if trail is not None else np.ndim(robot) == 2
    if team:
        traj, dot = team_overlay(ax, trail, robot)
        _frame(ax, problem, title)
        return traj, dot, centres
    artists = [None, None]
    if trail is not None:
        (artists[0],) = ax.plot(trail[:, 0], trail[:, 1], **TRAIL)
        artists[0].set_gid("trajectory")
    if robot is not None:
        (artists[1],) = ax.plot([robot[0]], [robot[1]], **ROBOT)
        artists[1].set_gid("robot")
    _frame(ax, problem, title)
    return artists[0], artists[1], centres


def _frame(ax, problem: Problem, title: str) -> None:
    """Axes in domain units, equal aspect, the title."""
    d = problem.domain
    ax.set_xlim(*d.x)
    ax.set_ylim(*d.y)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(title, fontsize="medium")


def team_overlay(ax, trail, robot):
    """A team's paths and markers, one colour per robot; the first robot's artists."""
    first = [None, None]
    m = (np.shape(trail) if trail is not None else np.shape(robot))[-2]
    for j in range(m):
        colour = TEAM_COLOURS[j % len(TEAM_COLOURS)]
        if trail is not None:
            # a dark line under the coloured one keeps light colours visible on any map
            ax.plot(trail[:, j, 0], trail[:, j, 1], color="k", lw=2.6, zorder=3,
                    gid="trajectory-edge")
            (line,) = ax.plot(trail[:, j, 0], trail[:, j, 1], color=colour, lw=1.4, zorder=3,
                              label=f"robot {j + 1}")
            line.set_gid("trajectory")
            first[0] = first[0] or line
        if robot is not None:
            (dot,) = ax.plot([robot[j, 0]], [robot[j, 1]], **{**ROBOT, "mfc": colour})
            dot.set_gid("robot")
            first[1] = first[1] or dot
    return first[0], first[1]


def draw_map(ax, problem: Problem, grid, values, norm, cmap, trail, robot, title):
    """Filled contours + contour lines + :func:`overlay`; returns all five artists."""
    fill, lines = contours(ax, grid, values, norm, cmap)
    return (fill, lines, *overlay(ax, problem, trail, robot, title))


def add_colorbar(fig, mappable, ax, label: str):
    """A colour bar over the mappable's whole scale, with round ticks (not one per level)."""
    cbar = fig.colorbar(mappable, ax=ax, shrink=0.9, label=label)
    lo, hi = mappable.get_clim()
    ticks = MaxNLocator(7).tick_values(lo, hi)
    cbar.set_ticks(ticks[(ticks >= lo) & (ticks <= hi)])
    return cbar


def time_text(t: float, spacing: float | None = None) -> str:
    """``t`` with enough decimals to tell frames ``spacing`` apart."""
    if spacing is None or spacing <= 0:
        return f"{t:.4g}"
    decimals = max(0, int(np.ceil(-np.log10(spacing)))) + 1
    return f"{t:.{decimals}f}"


def aspect(problem: Problem) -> float:
    """Height over width of the domain."""
    d = problem.domain
    return (d.y[1] - d.y[0]) / (d.x[1] - d.x[0])


def panel_figure(problem: Problem, k: int, columns: int | None, fig):
    """A figure with ``k`` map axes in rows of ``columns`` (default up to 3), 3.3 inches each."""
    columns = min(k, 3) if columns is None else max(1, min(int(columns), k))
    rows = int(np.ceil(k / columns))
    if fig is None:
        size = (3.3 * columns + 1.3, 3.3 * aspect(problem) * rows + 0.9)
        fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False, sharex=True, sharey=True).ravel()
    for ax in axes[k:]:
        ax.set_visible(False)
    return fig, axes[:k]
