"""Figures (matplotlib, Agg backend): kept out of the algorithms, imported only when drawing.

One convention for every figure (``swarm run``'s trajectories.png, ``swarm sim``'s PNG
and GIF, ``swarm plan``'s PNG): map-frame metres, x east to the right, y north up,
axes labelled "x east (m)" / "y north (m)"; the legend outside the map (to its right) so
that it never covers a start or a goal. A fleet figure draws per vehicle its planned
route (dashed), its flown track (solid), its start (a ring, so that a goal on it still
shows), its goal (a star) and its id at the start, and marks the closest approach with
a red cross. Figures are saved without a "tight" bounding box, so that a point's pixel
is where ``ax.transData`` puts it (the tests read the images there).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from planner.types import Grid, Path

CLOSEST_COLOUR = (1.0, 0.0, 0.0)
"""The closest-approach cross (pure red: no vehicle colour is)."""
LEGEND_WIDTH_IN = 1.9
"""Room to the right of the map for the legend (inches)."""


def vehicle_colour(k: int) -> tuple[float, float, float]:
    """The colour of the k-th vehicle (0-based) in every figure: matplotlib's tab10."""
    import matplotlib

    return tuple(matplotlib.colormaps["tab10"](k % 10)[:3])  # type: ignore[return-value]


@dataclass(frozen=True)
class FleetTrack:
    """What a fleet figure draws of one vehicle (map-frame metres)."""

    vehicle_id: int
    goal_m: tuple[float, float]
    start_m: tuple[float, float] | None = None  # None: not known (start = "current")
    route_m: np.ndarray | None = None  # k x 2, planned
    track_m: np.ndarray | None = None  # k x 2, flown


@dataclass(frozen=True)
class Closest:
    """The closest approach of two vehicles: where, how close, who, when."""

    at_m: tuple[float, float]
    distance_m: float
    vehicles: tuple[int, int]
    t_s: float


def map_axes(grid: Grid, title: str, *, width_in: float = 7.0) -> tuple[Any, Any]:
    """A figure with the map drawn (obstacles grey, y north up) and room for a legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w_m, h_m = grid.size_m
    map_w_in = width_in - 0.8
    map_h_in = map_w_in * h_m / max(w_m, 1e-9)
    if map_h_in > 9.0:  # a tall map: keep the figure on a screen
        map_w_in, map_h_in = map_w_in * 9.0 / map_h_in, 9.0
    fig = plt.figure(figsize=(map_w_in + 0.8 + LEGEND_WIDTH_IN, map_h_in + 0.9), dpi=100)
    # axes in figure fractions: the map on the left, the legend's room on the right
    fw, fh = fig.get_size_inches()
    ax = fig.add_axes((0.7 / fw, 0.5 / fh, map_w_in / fw, map_h_in / fh))
    draw_map(ax, grid)
    ax.set_title(title, fontsize=9)
    return fig, ax


def draw_map(ax: Any, grid: Grid) -> None:
    """The occupancy grid, row 0 at the bottom (y north up), with labelled axes."""
    w_m, h_m = grid.size_m
    ox, oy = grid.origin_m
    ax.imshow(grid.occupancy, cmap="Greys", origin="lower", interpolation="nearest",
              extent=(ox, ox + w_m, oy, oy + h_m), vmin=0, vmax=1.6)
    ax.set_xlim(ox, ox + w_m)
    ax.set_ylim(oy, oy + h_m)
    ax.set_aspect("equal", adjustable="box", anchor="W")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")


def legend(ax: Any, extra: Sequence[tuple[Any, str]] = ()) -> None:
    """The legend of a fleet figure (start, goal, route, track, closest approach, and
    ``extra`` (handle, label) pairs), outside the map on its right."""
    from matplotlib.lines import Line2D

    grey = "0.3"
    handles = [
        (Line2D([], [], ls="none", marker="o", mfc="none", mec=grey, mew=1.5, ms=7), "start"),
        (Line2D([], [], ls="none", marker="*", mfc=grey, mec="k", ms=11), "goal"),
        (Line2D([], [], ls="--", c=grey, lw=1.0), "planned route"),
        (Line2D([], [], ls="-", c=grey, lw=1.6), "flown track"),
        (Line2D([], [], ls="none", marker="x", c=CLOSEST_COLOUR, ms=10, mew=2),
         "closest approach"),
        *extra,
    ]
    ax.legend([h for h, _ in handles], [t for _, t in handles], loc="upper left",
              bbox_to_anchor=(1.02, 1.0), fontsize=8, borderaxespad=0.0)


def draw_fleet(ax: Any, tracks: Sequence[FleetTrack], closest: Closest | None = None) -> None:
    """Routes, tracks, starts, goals and ids of ``tracks``, and the closest approach."""
    for k, v in enumerate(tracks):
        c = vehicle_colour(k)
        if v.route_m is not None and len(v.route_m):
            ax.plot(v.route_m[:, 0], v.route_m[:, 1], "--", c=c, lw=1.0, alpha=0.8, zorder=2)
        if v.track_m is not None and len(v.track_m):
            ax.plot(v.track_m[:, 0], v.track_m[:, 1], "-", c=c, lw=1.6, zorder=3)
        draw_start_goal(ax, k, v)
    if closest is not None:
        mark_closest(ax, closest)


def draw_start_goal(ax: Any, k: int, v: FleetTrack) -> list[Any]:
    """Vehicle k's start ring, goal star and id label (the artists drawn)."""
    c = vehicle_colour(k)
    drawn = [ax.plot(*v.goal_m, "*", mfc=c, mec="k", mew=0.6, ms=13, zorder=5)[0]]
    if v.start_m is not None:
        drawn.append(ax.plot(*v.start_m, "o", mfc="none", mec=c, mew=1.8, ms=8, zorder=4)[0])
        drawn.append(ax.annotate(str(v.vehicle_id), v.start_m, textcoords="offset points",
                                 xytext=(5, 5), fontsize=8, color=c, fontweight="bold",
                                 zorder=6))
    return drawn


def mark_closest(ax: Any, closest: Closest) -> None:
    a, b = closest.vehicles
    ax.plot(*closest.at_m, "x", c=CLOSEST_COLOUR, ms=12, mew=2.2, zorder=7)
    ax.annotate(f"closest {closest.distance_m:.2f} m\n(v{a}-v{b}, t={closest.t_s:.1f} s)",
                closest.at_m, textcoords="offset points", xytext=(8, -22), fontsize=8,
                color=CLOSEST_COLOUR, zorder=7)


def closest_of(times_s: np.ndarray, ids: Sequence[int],
               positions_m: np.ndarray) -> Closest | None:
    """The closest horizontal approach in a T x N x 2+ array of positions (None for
    fewer than two vehicles or no samples)."""
    n = positions_m.shape[1] if positions_m.ndim == 3 else 0
    if n < 2 or not len(times_s):
        return None
    best: tuple[float, int, int, int] | None = None
    for i in range(n):
        d = np.linalg.norm(positions_m[:, i + 1:, :2] - positions_m[:, i:i + 1, :2], axis=2)
        if d.size == 0:
            continue
        ti, ji = (int(x) for x in np.unravel_index(int(np.argmin(d)), d.shape))
        if best is None or d[ti, ji] < best[0]:
            best = (float(d[ti, ji]), ti, i, i + 1 + ji)
    assert best is not None
    dist, t, a, b = best
    mid = (positions_m[t, a, :2] + positions_m[t, b, :2]) / 2
    return Closest((float(mid[0]), float(mid[1])), dist, (ids[a], ids[b]), float(times_s[t]))


def save(fig: Any, out: FsPath | str) -> None:
    """Write ``fig`` (PNG by the suffix) and close it."""
    import matplotlib.pyplot as plt

    FsPath(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def fleet_figure(grid: Grid, title: str, tracks: Sequence[FleetTrack],
                 closest: Closest | None = None,
                 extra: Callable[[Any], Sequence[tuple[Any, str]]] | None = None
                 ) -> tuple[Any, Any]:
    """The map with a fleet drawn on it and the legend; ``extra(ax)`` draws more and
    returns its legend entries."""
    fig, ax = map_axes(grid, title)
    draw_fleet(ax, tracks, closest)
    legend(ax, extra(ax) if extra is not None else ())
    return fig, ax


def plan_figure(grid: Grid, path: Path, expanded_cells: np.ndarray,
                title: str = "") -> tuple[Any, Any]:
    """Map, expanded cells (dots), the route, its start and goal, the legend outside."""
    fig, ax = map_axes(grid, title)
    if len(expanded_cells):
        pts = grid.cells_to_world(np.asarray(expanded_cells) + 0.5)
        ax.scatter(pts[:, 0], pts[:, 1], s=4, c="tab:orange", alpha=0.6, label="expanded",
                   linewidths=0)
    wp = path.waypoints_m
    ax.plot(wp[:, 0], wp[:, 1], "-", c="tab:blue", lw=1.6, label=f"path ({len(wp)} waypoints)")
    ax.plot(wp[0, 0], wp[0, 1], "o", c="tab:green", ms=8, label="start", zorder=5)
    ax.plot(wp[-1, 0], wp[-1, 1], "*", c="tab:red", ms=14, label="goal", zorder=5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, borderaxespad=0.0)
    return fig, ax


def plot_plan(grid: Grid, path: Path, expanded_cells: np.ndarray, out: FsPath,
              title: str = "") -> None:
    """:func:`plan_figure`, written to ``out`` (PNG)."""
    fig, _ = plan_figure(grid, path, expanded_cells, title)
    save(fig, out)


def fleet_animation(grid: Grid, title: Callable[[float], str], tracks: Sequence[FleetTrack],
                    times_s: np.ndarray, positions_m: np.ndarray, radii_m: Sequence[float],
                    obstacle_positions_m: np.ndarray, obstacle_radii_m: Sequence[float],
                    out: FsPath | str, frame_dt_s: float = 0.5) -> None:
    """An animated GIF: each vehicle a disc of its radius with its id, the trail it has
    flown so far, its start and goal; moving obstacles as red discs; the legend."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle

    fig, ax = map_axes(grid, title(0.0), width_in=5.5)
    n = len(tracks)
    trails, discs, labels = [], [], []
    for k, v in enumerate(tracks):
        c = vehicle_colour(k)
        if v.route_m is not None and len(v.route_m):
            ax.plot(v.route_m[:, 0], v.route_m[:, 1], "--", c=c, lw=0.8, alpha=0.6, zorder=2)
        draw_start_goal(ax, k, v)
        trails.append(ax.plot([], [], "-", c=c, lw=1.4, zorder=3)[0])
        discs.append(ax.add_patch(Circle((0, 0), radii_m[k], color=c, alpha=0.8, zorder=6)))
        labels.append(ax.text(0, 0, str(v.vehicle_id), fontsize=7, color="k", zorder=8,
                              ha="center", va="center"))
    obs = [ax.add_patch(Circle((0, 0), r, color="red", alpha=0.6, zorder=6))
           for r in obstacle_radii_m]
    legend(ax)
    dt = float(times_s[1] - times_s[0]) if len(times_s) > 1 else frame_dt_s
    step = max(1, int(round(frame_dt_s / dt)))
    frames = list(range(0, len(times_s), step)) or [0]
    if len(times_s) and frames[-1] != len(times_s) - 1:
        frames.append(len(times_s) - 1)  # the last frame shows the whole flight

    def draw(f: int) -> list[Any]:
        if not len(times_s):
            return []
        for k in range(n):
            xy = positions_m[: f + 1, k, :2]
            trails[k].set_data(xy[:, 0], xy[:, 1])
            discs[k].center = tuple(xy[-1])
            labels[k].set_position(tuple(xy[-1]))
        for m, c in enumerate(obs):
            c.center = tuple(obstacle_positions_m[f, m, :2])
        ax.set_title(title(float(times_s[f])), fontsize=9)
        return [*trails, *discs, *labels, *obs]

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    anim.save(str(out), writer=PillowWriter(fps=max(1, int(round(1 / frame_dt_s)))))
    import matplotlib.pyplot as plt

    plt.close(fig)
