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

import numpy as np
from numpy.typing import NDArray


def straight_escape(x_m: float, y_m: float, target_x_m: float, target_y_m: float,
                    speed_m_s: float, radius_m: float, obstacle_xy_m: NDArray[np.float64],
                    obstacle_radius_m: NDArray[np.float64], dt_s: float,
                    margin_m: float) -> tuple[float, float]:
    """A velocity (map frame) straight at the target that keeps clear of the obstacles'
    predictions (``obstacle_xy_m``: M x (steps + 1) x 2, one row per ``dt_s``), or zero."""
    dx, dy = target_x_m - x_m, target_y_m - y_m
    d = math.hypot(dx, dy)
    if d < 1e-6 or speed_m_s <= 0:
        return 0.0, 0.0
    ux, uy = dx / d, dy / d
    obs = np.asarray(obstacle_xy_m, dtype=np.float64)
    steps = obs.shape[1] if obs.ndim == 3 and len(obs) else 0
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
