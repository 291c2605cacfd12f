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
Pure: numpy and numba.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray


@dataclass(frozen=True)
class Response:
    """How the vehicle takes a new velocity command: its velocity now (map frame) and
    the autopilot's first-order response (time constant ``tau_s``) with the acceleration
    capped at ``accel_m_s2``, as :mod:`planner.safety` models it. ``None`` in place of one
    models a vehicle that flies the command at once from rest (a modest move from
    hovering, where that is close enough)."""

    velocity_m_s: tuple[float, float]
    accel_m_s2: float
    tau_s: float

    def course(self, x_m: float, y_m: float, ux: float, uy: float, speed_m_s: float,
               stop_m: float, steps: int, dt_s: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions every ``dt_s`` (``steps`` of them, the first now) flying the command
        ``speed_m_s`` along ``(ux, uy)``, braking (command zero) once ``stop_m`` along it."""
        vx, vy = self.velocity_m_s
        return _response_course(float(x_m), float(y_m), float(vx), float(vy), float(ux),
                                float(uy), float(speed_m_s), float(stop_m), int(steps),
                                float(dt_s), max(float(self.tau_s), 1e-6),
                                float(self.accel_m_s2))


@njit(cache=True)
def _response_course(x_m: float, y_m: float, vx: float, vy: float, ux: float, uy: float,
                     speed_m_s: float, stop_m: float, steps: int, dt_s: float, tau: float,
                     accel_m_s2: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:meth:`Response.course` (four sub-steps a step)."""
    sub = 4
    h = dt_s / sub
    px, py = np.empty(steps), np.empty(steps)
    x, y = x_m, y_m
    for k in range(steps):
        px[k], py[k] = x, y
        for _ in range(sub):
            on = (x - x_m) * ux + (y - y_m) * uy < stop_m
            cx, cy = (ux * speed_m_s, uy * speed_m_s) if on else (0.0, 0.0)
            ax, ay = (cx - vx) / tau, (cy - vy) / tau
            an = math.hypot(ax, ay)
            if an > accel_m_s2:
                ax, ay = ax * accel_m_s2 / an, ay * accel_m_s2 / an
            vx, vy = vx + ax * h, vy + ay * h
            x, y = x + vx * h, y + vy * h
    return px, py


@njit(cache=True)
def _course_clear(px: NDArray[np.float64], py: NDArray[np.float64],
                  obs: NDArray[np.float64], need: NDArray[np.float64]) -> bool:
    """Whether a course (one point a step) keeps every obstacle's prediction (M x steps x
    2) ``need[m]`` away at each step, or one already closer now no closer than that."""
    for m in range(obs.shape[0]):
        now = math.hypot(obs[m, 0, 0] - px[0], obs[m, 0, 1] - py[0])
        least = min(need[m], now - 1e-6)
        for k in range(obs.shape[1]):
            if not math.hypot(obs[m, k, 0] - px[k], obs[m, k, 1] - py[k]) >= least:
                return False
    return True


def _course(x_m: float, y_m: float, ux: float, uy: float, speed_m_s: float, stop_m: float,
            steps: int, dt_s: float, response: Response | None
            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if response is None:  # at the command's speed at once, stopping at ``stop_m``
        return _plain_course(float(x_m), float(y_m), float(ux), float(uy), float(speed_m_s),
                             float(stop_m), int(steps), float(dt_s))
    return response.course(x_m, y_m, ux, uy, speed_m_s, stop_m, steps, dt_s)


@njit(cache=True)
def _plain_course(x_m: float, y_m: float, ux: float, uy: float, speed_m_s: float,
                  stop_m: float, steps: int, dt_s: float
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    px, py = np.empty(steps), np.empty(steps)
    for k in range(steps):
        run = min(speed_m_s * k * dt_s, stop_m)
        px[k], py[k] = x_m + ux * run, y_m + uy * run
    return px, py


def straight_escape(x_m: float, y_m: float, target_x_m: float, target_y_m: float,
                    speed_m_s: float, radius_m: float, obstacle_xy_m: NDArray[np.float64],
                    obstacle_radius_m: NDArray[np.float64], dt_s: float,
                    margin_m: float, ignore_behind: bool = False,
                    response: Response | None = None) -> tuple[float, float]:
    """A velocity (map frame) straight at the target that keeps clear of the obstacles'
    predictions (``obstacle_xy_m``: M x (steps + 1) x 2, one row per ``dt_s``), or zero.
    With ``ignore_behind``, obstacles now behind the vehicle (on the far side of the
    line through it across the move) do not count: in a queue through a passage the one
    behind keeps its distance, and its prediction must not stop the one in front. The
    vehicle's way there is its ``response`` to the command (at once, from rest, without
    one)."""
    dx, dy = target_x_m - x_m, target_y_m - y_m
    d = math.hypot(dx, dy)
    if d < 1e-6 or speed_m_s <= 0:
        return 0.0, 0.0
    ux, uy = dx / d, dy / d
    obs = np.ascontiguousarray(obstacle_xy_m, dtype=np.float64)
    steps = obs.shape[1] if obs.ndim == 3 and len(obs) else 0
    if ignore_behind and steps:
        ahead = (obs[:, 0, 0] - x_m) * ux + (obs[:, 0, 1] - y_m) * uy >= 0.0
        obs = obs[ahead]
        obstacle_radius_m = np.asarray(obstacle_radius_m, dtype=np.float64)[ahead]
        steps = obs.shape[1] if len(obs) else 0
    need = radius_m + np.asarray(obstacle_radius_m, dtype=np.float64).reshape(-1) + margin_m
    speed = min(speed_m_s, d)
    for _ in range(3):
        if steps == 0:
            return ux * speed, uy * speed
        # the vehicle stops at the target, it does not fly past it
        px, py = _course(x_m, y_m, ux, uy, speed, d, steps, dt_s, response)
        # an obstacle already closer than the limit may stay so, as long as the move
        # does not bring the two closer still
        if _course_clear(px, py, obs, need):
            return ux * speed, uy * speed
        speed *= 0.5
    return 0.0, 0.0


def escape_fan(x_m: float, y_m: float, ux: float, uy: float, speed_m_s: float,
               radius_m: float, obstacle_xy_m: NDArray[np.float64],
               obstacle_radius_m: NDArray[np.float64], dt_s: float, margin_m: float,
               reach_m: float = 1.0,
               accept: Callable[[float, float], bool] | None = None,
               response: Response | None = None) -> tuple[float, float]:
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
                                 radius_m, obstacle_xy_m, obstacle_radius_m, dt_s, margin_m,
                                 response=response)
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


def dodge(x_m: float, y_m: float, speed_m_s: float, radius_m: float,
          obstacle_xy_m: NDArray[np.float64], obstacle_radius_m: NDArray[np.float64],
          moving: NDArray[np.bool_], dt_s: float, margin_m: float, horizon_s: float,
          accept: Callable[[float, float], bool] | None = None,
          min_speed_m_s: float = 0.3, response: Response | None = None
          ) -> tuple[float, float]:
    """A velocity (map frame) out of the way of a moving obstacle that will run into the
    vehicle where it is held (its prediction closes in and comes within both radii plus
    ``margin_m`` within ``horizon_s``); zero when none will. Only the ``moving``
    ones count (those that do not cooperate: an intruder keeps its course whatever the
    vehicle does), and only at ``min_speed_m_s`` or more (one waiting beside the
    vehicle, its prediction drifting with the sensors' noise, is no threat).

    Across the soonest one's track, on the side of its line the vehicle is on, or the
    next of :func:`escape_fan`'s directions that keeps clear of every prediction; when
    none does (caught between two), the one of 16 directions that keeps the most room
    from every obstacle's prediction, if that is more than holding still leaves (room
    from the soonest one alone sent a vehicle caught between two intruders into the
    other: intruders-66 of swarm stress).

    Given the vehicle's ``response`` (its velocity now and how it takes a command), every
    way out is judged along the course the vehicle can fly, and "the side it is on" is
    the side where it would come to rest braking now: a vehicle crossing in front of an
    intruder at speed carries on across, where turning back to the side it had come
    from took it, still braking, into the intruder (intruders-73, 0.020 m deep)."""
    obs = np.asarray(obstacle_xy_m, dtype=np.float64)
    rad = np.asarray(obstacle_radius_m, dtype=np.float64)
    mov = np.asarray(moving, dtype=bool)
    if obs.ndim != 3 or not len(obs) or not mov.any() or speed_m_s <= 0:
        return 0.0, 0.0
    steps = max(2, min(obs.shape[1], int(round(horizon_s / dt_s)) + 1))
    track = obs[mov, :steps]
    need = radius_m + rad[mov] + margin_m
    # where the vehicle is held: braking now, along the course it can fly
    hold_x, hold_y = _course(x_m, y_m, 1.0, 0.0, 0.0, 0.0, steps, dt_s, response)
    gap = np.hypot(track[:, :, 0] - hold_x[None, :], track[:, :, 1] - hold_y[None, :]) \
        - need[:, None]
    fast = np.hypot(*(track[:, 1] - track[:, 0]).T) >= min_speed_m_s * dt_s
    closing = gap.min(axis=1) < gap[:, 0] - 1e-3
    hits = (gap < 0.0) & (fast & closing)[:, None]
    if not hits.any():
        return 0.0, 0.0
    first = np.where(hits.any(axis=1), hits.argmax(axis=1), steps)
    j = int(np.argmin(first))
    vx, vy = (track[j, 1] - track[j, 0]) / dt_s
    v = math.hypot(vx, vy)
    if v < 1e-6:
        return 0.0, 0.0
    nx, ny = -vy / v, vx / v
    rest_x, rest_y = x_m, y_m
    if response is not None:  # where braking now would leave it
        bx, by = response.course(x_m, y_m, 1.0, 0.0, 0.0, 0.0, 2 * steps, dt_s)
        rest_x, rest_y = float(bx[-1]), float(by[-1])
    ox, oy = rest_x - track[j, 0, 0], rest_y - track[j, 0, 1]
    if nx * ox + ny * oy < 0.0:
        nx, ny = -nx, -ny
    reach = max(1.0, speed_m_s * horizon_s)
    ex, ey = escape_fan(x_m, y_m, nx, ny, speed_m_s, radius_m, obs, rad, dt_s, margin_m,
                        reach_m=reach, accept=accept, response=response)
    if ex != 0.0 or ey != 0.0:
        return ex, ey
    # no way clear of everything: the most room from all of them, if more than braking
    every = obs[:, :steps]
    need_all = (radius_m + rad + margin_m)[:, None]
    best = (0.0, 0.0)
    best_gap = float((np.hypot(every[:, :, 0] - hold_x[None, :],
                               every[:, :, 1] - hold_y[None, :]) - need_all).min())
    for step in range(16):
        c, s = math.cos(step * 0.125 * math.pi), math.sin(step * 0.125 * math.pi)
        dx, dy = c * nx - s * ny, s * nx + c * ny
        px, py = _course(x_m, y_m, dx, dy, speed_m_s, reach, steps, dt_s, response)
        g = float((np.hypot(every[:, :, 0] - px[None, :],
                            every[:, :, 1] - py[None, :]) - need_all).min())
        if g > best_gap + 1e-6 and (accept is None or accept(dx * speed_m_s,
                                                             dy * speed_m_s)):
            best, best_gap = (dx * speed_m_s, dy * speed_m_s), g
    return best
