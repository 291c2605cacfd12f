"""The last word on every setpoint: a static-obstacle and geofence shield.

Whatever the DWA, the conflict rules, the neighbours or the feed-forward asked for, a
horizontal velocity command leaves the ground station only when the vehicle can follow
it for one command period (plus link latency) and *then still brake to a stop* with its
disc at least ``margin_m`` clear of every blocked square and of the map's edge (the map
is the geofence). A vehicle already inside the margin may move as long as it loses at
most a quarter of it and keeps a quarter of it (so it can slide along a wall or out of a
corner); one closer still is pushed away (when that keeps clear of the neighbours), else
it may only keep its distance. The vehicle is modelled as the autopilots' velocity loops behave, and
as ``sitl_fake`` and ``swarm sim`` fly: the velocity follows the command to first order
(time constant ``response_tau_s``) with its acceleration capped at ``brake_accel_m_s2``.

The clearance comes from a distance field that never overestimates (a fine one: the
controller gives the shield its own, finer than the DWA's), less the distance flown
between two samples of the rollout (the field is 1-Lipschitz), so a rollout that passes
the check never touches an obstacle between samples either.

When the command fails the check the shield takes, of a fixed set of candidates, the safe
one closest to it: the command scaled down; the command with its component towards the
nearest obstacle removed (slide along the wall); braking (command zero); a gentle push
away from the obstacle. A candidate that turns the command (the slide, the push) must
also keep clear of the neighbours' constant-velocity predictions; the command scaled
down and braking keep to what the local planner chose against them. Braking is safe
whenever the previous command was, so once a vehicle is safe it stays safe (up to
model error, which ``margin_m`` absorbs). Should no candidate pass (a vehicle pushed
inside the margin by a gust or a sensor jump), the one whose rollout keeps the most
clearance wins: it never flies towards the wall. A vehicle outside the map is sent
straight back in.

Pure: numpy and numba, no clock, no I/O. One compiled call covers the whole fleet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.errors import ConfigError
from planner.fields import node_bound

#: status per vehicle returned by :func:`shield`
PASSED = 0
MODIFIED = 1
BEST_EFFORT = 2
RETURNING = 3


@dataclass(frozen=True)
class ShieldParams:
    """Vehicle response model and clearance kept (TOML table ``[safety]``)."""

    margin_m: float = 0.05
    response_tau_s: float = 0.25
    brake_accel_m_s2: float | None = None
    """None: the flight limits' braking (the DWA's ``brake_accel_m_s2``)."""
    latency_s: float = 0.25
    """How long a command may go on acting before the next one lands: link latency plus
    a few lost setpoints (at 20 Hz, 0.25 s is the command period and three lost in a
    row); a radio link that loses more needs more."""
    command_period_s: float = 0.1
    rollout_dt_s: float = 0.05
    escape_speed_m_s: float = 0.3
    return_speed_m_s: float = 0.5
    jitter_sigmas: float = 2.0
    """Kept on top of ``margin_m``: this many times the standard deviation of the error
    left in the position the controller flies on (the reported one smoothed by
    :class:`planner.jitter.ReportSmoother`; zero for a smooth estimate), by the
    controller."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name == "brake_accel_m_s2":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ConfigError(f"[safety] {f.name} must be a finite number, got {value!r}")
        for name in ("response_tau_s", "brake_accel_m_s2", "command_period_s",
                     "rollout_dt_s", "escape_speed_m_s", "return_speed_m_s"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ConfigError(f"[safety] {name} must be > 0, got {value!r}")
        for name in ("margin_m", "latency_s", "jitter_sigmas"):
            if getattr(self, name) < 0:
                raise ConfigError(f"[safety] {name} must be >= 0, got {getattr(self, name)!r}")
        if (self.margin_m > 2.0 or self.latency_s > 2.0 or self.response_tau_s > 5.0
                or self.jitter_sigmas > 10.0):
            raise ConfigError("[safety] margin_m and latency_s must be <= 2, "
                              "response_tau_s <= 5, jitter_sigmas <= 10")

    @property
    def brake_m_s2(self) -> float:
        if self.brake_accel_m_s2 is None:
            raise ConfigError("[safety] brake_accel_m_s2 is not resolved")
        return float(self.brake_accel_m_s2)

    def steps(self, max_speed_m_s: float) -> tuple[int, int]:
        """Rollout steps: while the command is held, and in all (hold, then brake to a
        stop from ``max_speed_m_s``, with the exponential tail)."""
        hold = max(1, int(math.ceil((self.command_period_s + self.latency_s)
                                    / self.rollout_dt_s)))
        brake_s = max_speed_m_s / self.brake_m_s2 + 5.0 * self.response_tau_s
        return hold, hold + int(math.ceil(brake_s / self.rollout_dt_s))


@njit(cache=True)
def _clearance(px: float, py: float, dfield: NDArray[np.float64], res: float,
               ox: float, oy: float) -> float:
    """:func:`planner.fields.lookup_clearance`, but -1 outside the map."""
    u = (px - ox) / res
    v = (py - oy) / res
    if not (0.0 <= u <= dfield.shape[1] - 1 and 0.0 <= v <= dfield.shape[0] - 1):
        return -1.0
    return node_bound(dfield, res, u, v)


@njit(cache=True)
def _gradient(px: float, py: float, dfield: NDArray[np.float64], res: float,
              ox: float, oy: float) -> tuple[float, float]:
    """Unit vector in which the clearance grows (away from the nearest obstacle)."""
    h = 2.0 * res
    gx = (_clearance(px + h, py, dfield, res, ox, oy)
          - _clearance(px - h, py, dfield, res, ox, oy))
    gy = (_clearance(px, py + h, dfield, res, ox, oy)
          - _clearance(px, py - h, dfield, res, ox, oy))
    n = math.hypot(gx, gy)
    if n < 1e-12:
        return 0.0, 0.0
    return gx / n, gy / n


@njit(cache=True, inline="always")
def _respond(vx: float, vy: float, cx: float, cy: float, tau: float, amax: float,
             dt: float) -> tuple[float, float]:
    """The velocity after ``dt`` of a first-order response to command ``c``, its
    acceleration capped at ``amax`` (the vehicle model of the module docstring)."""
    ax = (cx - vx) / tau
    ay = (cy - vy) / tau
    an = math.hypot(ax, ay)
    if an > amax:
        ax *= amax / an
        ay *= amax / an
    return vx + ax * dt, vy + ay * dt


@njit(cache=True)
def _rollout(x: float, y: float, vx: float, vy: float, ux: float, uy: float,
             hold: int, total: int, dt: float, tau: float, amax: float,
             dfield: NDArray[np.float64], res: float, ox: float, oy: float) -> float:
    """Smallest clearance (m, to the disc's centre) along hold-then-brake."""
    worst = _clearance(x, y, dfield, res, ox, oy)
    for k in range(total):
        vx, vy = _respond(vx, vy, ux if k < hold else 0.0, uy if k < hold else 0.0, tau,
                          amax, dt)
        step = math.hypot(vx, vy) * dt
        x += vx * dt
        y += vy * dt
        # between two samples the disc moves at most `step`: half of it either side
        c = _clearance(x, y, dfield, res, ox, oy) - 0.5 * step
        if c < worst:
            worst = c
        if k >= hold and step < 1e-5:
            break
    # what the exponential tail still flies after the rollout
    tail = math.hypot(vx, vy) * tau
    c_end = _clearance(x, y, dfield, res, ox, oy) - tail
    return min(worst, c_end)


@njit(cache=True)
def _pairs_ok(x: float, y: float, vx: float, vy: float, ux: float, uy: float, r: float,
              hold: int, total: int, dt: float, tau: float, amax: float,
              nb_xy: NDArray[np.float64], nb_v: NDArray[np.float64],
              nb_r: NDArray[np.float64], idx: NDArray[np.int64], lo: int, hi: int,
              pair_margin: float) -> bool:
    """Whether hold-then-brake keeps clear of every neighbour's constant-velocity
    prediction: the radii plus ``pair_margin`` apart, or at least no closer than now."""
    if hi <= lo:
        return True
    t = 0.0
    px, py = x, y
    for k in range(total):
        vx, vy = _respond(vx, vy, ux if k < hold else 0.0, uy if k < hold else 0.0, tau,
                          amax, dt)
        px += vx * dt
        py += vy * dt
        t += dt
        for q in range(lo, hi):
            j = idx[q]
            d0 = math.hypot(x - nb_xy[j, 0], y - nb_xy[j, 1])
            need = min(r + nb_r[j] + pair_margin, d0 - 1e-3)
            d = math.hypot(px - nb_xy[j, 0] - nb_v[j, 0] * t,
                           py - nb_xy[j, 1] - nb_v[j, 1] * t)
            if d < need:
                return False
    return True


@njit(cache=True)
def _shield(x: NDArray[np.float64], y: NDArray[np.float64], vx: NDArray[np.float64],
            vy: NDArray[np.float64], ux: NDArray[np.float64], uy: NDArray[np.float64],
            radius: NDArray[np.float64], margin: float, hold: int, total: int, dt: float,
            tau: float, amax: float, escape: float, ret: float,
            x0: float, y0: float, x1: float, y1: float,
            dfield: NDArray[np.float64], res: float, ox: float, oy: float,
            nb_xy: NDArray[np.float64], nb_v: NDArray[np.float64],
            nb_r: NDArray[np.float64], ptr: NDArray[np.int64], idx: NDArray[np.int64],
            pair_margin: float, out: NDArray[np.float64]) -> None:
    n = x.shape[0]
    cand = np.zeros((12, 2))
    for i in range(n):
        need = radius[i] + margin
        if x[i] < x0 or x[i] > x1 or y[i] < y0 or y[i] > y1:
            # outside the map: straight back towards the nearest point well inside
            tx = min(max(x[i], x0 + need), x1 - need)
            ty = min(max(y[i], y0 + need), y1 - need)
            dx, dy = tx - x[i], ty - y[i]
            d = math.hypot(dx, dy)
            s = min(ret, d) / max(d, 1e-9)
            out[i, 0] = dx * s
            out[i, 1] = dy * s
            out[i, 2] = 3.0
            out[i, 3] = -1.0
            continue
        c0 = _clearance(x[i], y[i], dfield, res, ox, oy)
        # inside the margin, or less than a quarter of it outside, a vehicle may still
        # move (along a wall, out of a corner) as long as it loses at most a quarter of
        # the margin and keeps a quarter of it; closer than that (pushed there) it moves
        # away when it can, else keeps its distance or opens it. (With the whole margin
        # required just outside it, every move but straight away dips below it between
        # two samples: a vehicle that had come to rest there, measured in the pillars
        # family, hovered at a pillar's corner for good. With a floor of a quarter
        # margin and no push away, a vehicle under perception noise crept along the
        # floor into a pillar: every noisy sample that put it further out let it close
        # in, and none pushed it back.)
        req = need
        floor = radius[i] + 0.25 * margin
        below = c0 < floor
        if c0 < need + 0.25 * margin:
            req = c0 - 1e-3 if below else min(need, max(floor, c0 - 0.25 * margin))
        gx, gy = _gradient(x[i], y[i], dfield, res, ox, oy)
        u0x, u0y = ux[i], uy[i]
        into = u0x * gx + u0y * gy
        tux, tuy = u0x, u0y
        if into < 0.0:
            tux, tuy = u0x - into * gx, u0y - into * gy
        m = 0
        cand[m, 0], cand[m, 1] = u0x, u0y
        m += 1
        for s in (0.75, 0.5, 0.25):
            cand[m, 0], cand[m, 1] = s * u0x, s * u0y
            m += 1
        for s in (1.0, 0.5):
            cand[m, 0], cand[m, 1] = s * tux, s * tuy
            m += 1
        cand[m, 0], cand[m, 1] = 0.0, 0.0
        m += 1
        cand[m, 0], cand[m, 1] = escape * gx, escape * gy
        m += 1
        cand[m, 0], cand[m, 1] = escape * gx + 0.5 * tux, escape * gy + 0.5 * tuy
        m += 1
        best_safe = -1
        best_dev = np.inf
        best_any = 6  # braking
        best_clear = -np.inf
        lo, hi = ptr[i], ptr[i + 1]
        # below the floor (and with a way out): away first, the others only if no way
        # away passes
        away_first = below and (gx != 0.0 or gy != 0.0)
        for attempt in range(2 if away_first else 1):
            for k in range(m):
                if away_first and (k >= 7) != (attempt == 0):
                    continue
                if below and cand[k, 0] * gx + cand[k, 1] * gy < -1e-9:
                    # below the floor nothing heads in, however little: within one cell
                    # of the field a small move in looks free, and under perception
                    # noise such moves crept a vehicle into a pillar
                    continue
                # the command scaled down and braking keep to what the local planner
                # chose against the other vehicles; a candidate that turns (along the
                # wall, away from it) must keep clear of them itself
                if k in (4, 5, 7, 8) and not _pairs_ok(
                        x[i], y[i], vx[i], vy[i], cand[k, 0], cand[k, 1], radius[i], hold,
                        total, dt, tau, amax, nb_xy, nb_v, nb_r, idx, lo, hi, pair_margin):
                    continue
                c = _rollout(x[i], y[i], vx[i], vy[i], cand[k, 0], cand[k, 1], hold, total,
                             dt, tau, amax, dfield, res, ox, oy)
                if c > best_clear:
                    best_clear = c
                    best_any = k
                # a way away is judged without the rollout's between-samples allowance
                # (on a fine field, a first step within one cell would refuse it)
                slack = 0.5 * math.hypot(cand[k, 0], cand[k, 1]) * dt if away_first \
                    and attempt == 0 else 0.0
                if c + slack >= req:
                    dev = math.hypot(cand[k, 0] - u0x, cand[k, 1] - u0y)
                    if dev < best_dev - 1e-12:
                        best_dev = dev
                        best_safe = k
                    if k == 0:
                        break  # the command itself is safe: keep it as it is
            if best_safe >= 0:
                break
        if best_safe >= 0:
            out[i, 0] = cand[best_safe, 0]
            out[i, 1] = cand[best_safe, 1]
            out[i, 2] = 0.0 if best_safe == 0 else 1.0
        else:
            out[i, 0] = cand[best_any, 0]
            out[i, 1] = cand[best_any, 1]
            out[i, 2] = 2.0
        out[i, 3] = c0 - radius[i]


@dataclass(frozen=True)
class StaticField:
    """A distance field (m) that never overestimates the clearance to the static map
    and the map's edge (the node field of :func:`planner.fields.fine_distance_field`),
    with its cell size and origin, and the map's extent."""

    field_m: NDArray[np.float64]
    cell_m: float
    origin_m: tuple[float, float]
    size_m: tuple[float, float]


@dataclass(frozen=True)
class Neighbours:
    """Moving obstacles (positions, velocities, radii; M of them) and, per vehicle, which
    of them are near (``index[ptr[i]:ptr[i + 1]]``, CSR as the DWA's lists)."""

    xy_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    radius_m: NDArray[np.float64]
    ptr: NDArray[np.int64]
    index: NDArray[np.int64]
    margin_m: float = 0.1

    @staticmethod
    def none(n: int) -> Neighbours:
        return Neighbours(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0),
                          np.zeros(n + 1, dtype=np.int64), np.zeros(0, dtype=np.int64))


def away_from_obstacles(field: StaticField, x_m: float, y_m: float
                        ) -> tuple[float, float, float]:
    """The unit direction in which the clearance grows at a point, and the clearance
    there (m, to the disc's centre; -1 outside the map)."""
    ox, oy = field.origin_m
    gx, gy = _gradient(float(x_m), float(y_m), field.field_m, float(field.cell_m), ox, oy)
    return gx, gy, float(_clearance(float(x_m), float(y_m), field.field_m,
                                    float(field.cell_m), ox, oy))


def shield(field: StaticField, params: ShieldParams, max_speed_m_s: float,
           xy_m: NDArray[np.float64], velocity_xy_m_s: NDArray[np.float64],
           command_xy_m_s: NDArray[np.float64], radius_m: NDArray[np.float64],
           neighbours: Neighbours | None = None,
           ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Safe horizontal commands for N vehicles (map frame: x east, y north).

    ``neighbours`` are the moving obstacles near each vehicle: a replacement that turns
    the command (along a wall, away from it) is taken only when it keeps clear of them.

    Returns the commands (N x 2), a status per vehicle (:data:`PASSED`,
    :data:`MODIFIED`, :data:`BEST_EFFORT`, :data:`RETURNING`) and each vehicle's
    clearance now (m, between its disc and the nearest obstacle or edge; -1 outside).
    """
    xy = np.ascontiguousarray(xy_m, dtype=np.float64).reshape(-1, 2)
    vel = np.ascontiguousarray(velocity_xy_m_s, dtype=np.float64).reshape(-1, 2)
    cmd = np.ascontiguousarray(command_xy_m_s, dtype=np.float64).reshape(-1, 2)
    rad = np.ascontiguousarray(radius_m, dtype=np.float64).reshape(-1)
    n = len(xy)
    if not (len(vel) == len(cmd) == len(rad) == n):
        raise ValueError("shield: positions, velocities, commands and radii differ in length")
    out = np.zeros((n, 4))
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64), np.zeros(0)
    vmax = max(float(max_speed_m_s), float(np.max(np.hypot(vel[:, 0], vel[:, 1]))),
               float(np.max(np.hypot(cmd[:, 0], cmd[:, 1]))))
    hold, total = params.steps(vmax)
    nb = neighbours if neighbours is not None else Neighbours.none(n)
    ox, oy = field.origin_m
    w, h = field.size_m
    _shield(np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]),
            np.ascontiguousarray(vel[:, 0]), np.ascontiguousarray(vel[:, 1]),
            np.ascontiguousarray(cmd[:, 0]), np.ascontiguousarray(cmd[:, 1]), rad,
            float(params.margin_m), hold, total, float(params.rollout_dt_s),
            float(params.response_tau_s), params.brake_m_s2,
            float(params.escape_speed_m_s), float(params.return_speed_m_s),
            ox, oy, ox + w, oy + h, field.field_m, float(field.cell_m), ox, oy,
            np.ascontiguousarray(nb.xy_m, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(nb.velocity_m_s, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(nb.radius_m, dtype=np.float64).reshape(-1),
            np.ascontiguousarray(nb.ptr, dtype=np.int64),
            np.ascontiguousarray(nb.index, dtype=np.int64), float(nb.margin_m), out)
    return out[:, :2].copy(), out[:, 2].astype(np.int64), out[:, 3].copy()
