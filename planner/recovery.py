"""Holonomic recovery: a multirotor stuck in the unicycle's local minimum slides out.

The paper's DWA steers a unicycle: forward speed and turn rate. Beside a wall, at a
corridor's mouth or pressed into a corner by an avoidance manoeuvre, every forward arc
can be vetoed while the way on is plainly open sideways or behind: the unicycle then
turns on the spot forever. A multirotor is not a unicycle, so a vehicle that the DWA
holds still for a while (while nothing asks it to stop) flies straight at its look-ahead
point (which it sees: the route tracker pulls that point back into line of sight) at a
modest speed, its nose turned the same way, until the DWA finds a forward arc again.

The straight move is checked against every nearby moving obstacle's prediction (the
DWA's own obstacle lists): at each step of the horizon the discs must keep their radii
plus ``margin_m`` apart, else the speed is halved, and at last zero. Static safety is
the shield's (:mod:`planner.safety`), which every command passes afterwards.
Pure: numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray


def straight_escape(x_m: float, y_m: float, target_x_m: float, target_y_m: float,
                    speed_m_s: float, radius_m: float, obstacle_xy_m: NDArray[np.float64],
                    obstacle_radius_m: NDArray[np.float64], dt_s: float,
                    margin_m: float, ignore_behind: bool = False) -> tuple[float, float]:
    """A velocity (map frame) straight at the target that keeps clear of the obstacles'
    predictions (``obstacle_xy_m``: M x (steps + 1) x 2, one row per ``dt_s``), or zero.
    With ``ignore_behind``, obstacles now behind the vehicle (on the far side of the
    line through it across the move) do not count: in a queue through a passage the one
    behind keeps its distance, and its prediction must not stop the one in front."""
    dx, dy = target_x_m - x_m, target_y_m - y_m
    d = math.hypot(dx, dy)
    if d < 1e-6 or speed_m_s <= 0:
        return 0.0, 0.0
    ux, uy = dx / d, dy / d
    obs = np.asarray(obstacle_xy_m, dtype=np.float64)
    steps = obs.shape[1] if obs.ndim == 3 and len(obs) else 0
    if ignore_behind and steps:
        ahead = (obs[:, 0, 0] - x_m) * ux + (obs[:, 0, 1] - y_m) * uy >= 0.0
        obs = obs[ahead]
        obstacle_radius_m = np.asarray(obstacle_radius_m, dtype=np.float64)[ahead]
        steps = obs.shape[1] if len(obs) else 0
    speed = min(speed_m_s, d)
    for _ in range(3):
        if steps == 0:
            return ux * speed, uy * speed
        t = np.arange(steps) * dt_s
        # the vehicle stops at the target, it does not fly past it
        run = np.minimum(speed * t, d)
        px = x_m + ux * run
        py = y_m + uy * run
        gap = np.hypot(obs[:, :, 0] - px[None, :], obs[:, :, 1] - py[None, :])
        need = radius_m + np.asarray(obstacle_radius_m, dtype=np.float64)[:, None] + margin_m
        # an obstacle already closer than the limit may stay so, as long as the move
        # does not bring the two closer still
        now = gap[:, :1]
        ok = (gap >= np.minimum(need, now - 1e-6)).all()
        if ok:
            return ux * speed, uy * speed
        speed *= 0.5
    return 0.0, 0.0


def escape_fan(x_m: float, y_m: float, ux: float, uy: float, speed_m_s: float,
               radius_m: float, obstacle_xy_m: NDArray[np.float64],
               obstacle_radius_m: NDArray[np.float64], dt_s: float, margin_m: float,
               reach_m: float = 1.0,
               accept: Callable[[float, float], bool] | None = None) -> tuple[float, float]:
    """:func:`straight_escape` in the direction ``(ux, uy)``, or else, in turn, 22.5, 45,
    67.5 and 90 degrees either side of it: the first of them that the obstacles'
    predictions leave free (a vehicle stepping out of someone's way must not step into
    another's) and that ``accept`` (e.g. the static shield) lets through. Zero when none
    is."""
    n = math.hypot(ux, uy)
    if n < 1e-12:
        return 0.0, 0.0
    ux, uy = ux / n, uy / n
    for step in (0, 1, -1, 2, -2, 3, -3, 4, -4):
        turn = step * 0.125 * math.pi
        c, s = math.cos(turn), math.sin(turn)
        dx, dy = c * ux - s * uy, s * ux + c * uy
        ex, ey = straight_escape(x_m, y_m, x_m + reach_m * dx, y_m + reach_m * dy, speed_m_s,
                                 radius_m, obstacle_xy_m, obstacle_radius_m, dt_s, margin_m)
        if (ex != 0.0 or ey != 0.0) and (accept is None or accept(ex, ey)):
            return ex, ey
    return 0.0, 0.0


def pair_blocker(k: int, stuck: list[int], ids: list[int], x_m: NDArray[np.float64],
                 y_m: NDArray[np.float64], radius_m: NDArray[np.float64],
                 reach_m: float = 1.0) -> int | None:
    """Of the vehicles held still (``stuck``, indices), the nearest one with a lower id
    than vehicle ``k`` that stands within ``reach_m`` of its disc, or None. Two vehicles
    held still against each other would each wait for the other for good; the one with
    the higher id backs away from that one."""
    best, best_d = None, math.inf
    for j in stuck:
        if j == k or ids[j] > ids[k]:
            continue
        d = math.hypot(float(x_m[k] - x_m[j]), float(y_m[k] - y_m[j]))
        if d < radius_m[k] + radius_m[j] + reach_m and d < best_d:
            best, best_d = j, d
    return best
