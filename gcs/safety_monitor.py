"""Ground-truth safety counters shared by ``swarm sim`` and ``swarm run``.

A :class:`SafetyMonitor` is fed the true positions of every vehicle (and of the moving
obstacles) once per physics step and counts four kinds of contact:

* ``separation``: two vehicle discs overlap (3-D centre distance below ``r1 + r2``);
* ``static``: a vehicle disc overlaps a blocked square of the map
  (:func:`static_clearance_m` below the radius);
* ``dynamic``: a vehicle disc overlaps a moving obstacle's disc (horizontal distance
  below ``r + r_obstacle``);
* ``geofence``: a vehicle disc crosses the map's edge (:func:`edge_distance_m` below the
  radius): the map is the geofence.

It counts *events*: a vehicle (or pair) entering contact counts once however long it
stays, and counts again only after it has left and come back. Per kind it records the
count, the first event's time and vehicles, every vehicle involved and the worst depth
(how far inside the limit a vehicle ever got, in metres).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.errors import ConfigError
from planner.types import Grid

logger = logging.getLogger(__name__)

KINDS = ("separation", "static", "dynamic", "geofence")
"""The contact kinds a :class:`SafetyMonitor` counts, in report order."""

CONTACT_TOLERANCE_M = 1e-9
"""A contact is a distance more than this below its limit (absorbs float round-off of a
vehicle flown exactly at the limit)."""

MAX_EVENTS = 1000
"""Events kept one by one (:attr:`SafetyMonitor.events`); the counts go on beyond."""


def edge_distance_m(grid: Grid, xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Signed distance from each point to the map's edge: positive inside the map."""
    pts = np.atleast_2d(xy)
    w, h = grid.size_m
    x0, y0 = grid.origin_m
    return np.minimum(np.minimum(pts[:, 0] - x0, pts[:, 1] - y0),
                      np.minimum(x0 + w - pts[:, 0], y0 + h - pts[:, 1]))


def static_clearance_m(grid: Grid, xy: NDArray[np.float64], search_m: float) -> NDArray[np.float64]:
    """Exact distance from each point to the nearest blocked square (the map's edge is
    the geofence, measured apart by :func:`edge_distance_m`), computed only up to
    ``search_m`` (larger values are returned as ``search_m``)."""
    out = np.full(len(xy), search_m)
    res = grid.resolution_m
    k = int(math.ceil(search_m / res)) + 1
    for i, (px, py) in enumerate(xy):
        best = search_m
        cx, cy = grid.world_to_cell((px, py))
        x0, x1 = max(cx - k, 0), min(cx + k + 1, grid.width)
        y0, y1 = max(cy - k, 0), min(cy + k + 1, grid.height)
        if x0 < x1 and y0 < y1:
            sub = grid.occupancy[y0:y1, x0:x1]
            ys, xs = np.nonzero(sub)
            if len(xs):
                lx = grid.origin_m[0] + (xs + x0) * res
                ly = grid.origin_m[1] + (ys + y0) * res
                dx = np.maximum(np.maximum(lx - px, px - (lx + res)), 0.0)
                dy = np.maximum(np.maximum(ly - py, py - (ly + res)), 0.0)
                best = min(best, float(np.min(np.hypot(dx, dy))))
        out[i] = best
    return out


@dataclass(frozen=True)
class SafetyEvent:
    """One entry into contact: its kind, when, who, with what, and how deep at entry."""

    kind: str
    time_s: float
    vehicles: tuple[int, ...]
    other: str
    depth_m: float


@dataclass(frozen=True)
class CounterSummary:
    """One kind's counter: events, the first one, everyone involved, the worst depth."""

    kind: str
    count: int
    first_time_s: float | None
    first_vehicles: tuple[int, ...]
    vehicles: tuple[int, ...]
    worst_depth_m: float

    def to_json(self) -> dict[str, Any]:
        return {"count": self.count,
                "first_time_s": None if self.first_time_s is None
                else round(self.first_time_s, 3),
                "first_vehicles": list(self.first_vehicles),
                "vehicles": list(self.vehicles),
                "worst_depth_m": round(self.worst_depth_m, 4)}


class _Counter:
    """Event bookkeeping of one kind over a fixed set of (vehicle, other) slots."""

    def __init__(self, kind: str, shape: tuple[int, ...]) -> None:
        self.kind = kind
        self.inside = np.zeros(shape, dtype=bool)
        self.count = 0
        self.first_time_s: float | None = None
        self.first_vehicles: tuple[int, ...] = ()
        self.vehicles: set[int] = set()
        self.worst_depth_m = 0.0

    def update(self, touching: NDArray[np.bool_], depth_m: NDArray[np.float64],
               frozen: NDArray[np.bool_] | None) -> NDArray[np.int64]:
        """New contact state; returns the indices of the slots that just entered."""
        live = touching
        if frozen is not None:  # inactive slots keep their state: no event either way
            live = touching & ~frozen
            touching = np.where(frozen, self.inside, touching)
        entered = np.argwhere(touching & ~self.inside)
        self.inside = touching
        if np.any(live):
            self.worst_depth_m = max(self.worst_depth_m, float(np.max(depth_m[live])))
        self.count += len(entered)
        return entered

    def summary(self) -> CounterSummary:
        return CounterSummary(self.kind, self.count, self.first_time_s, self.first_vehicles,
                              tuple(sorted(self.vehicles)), self.worst_depth_m)


class SafetyMonitor:
    """Counts contact events from true positions (see the module docstring).

    ``radii_m`` are the vehicles' radii in the order of ``vehicle_ids``;
    ``obstacle_radii_m`` those of the moving obstacles, in the order their positions are
    given to :meth:`step`."""

    def __init__(self, grid: Grid, vehicle_ids: Sequence[int],
                 radii_m: Sequence[float] | NDArray[np.float64],
                 obstacle_radii_m: Sequence[float] | NDArray[np.float64] = (),
                 obstacle_ids: Sequence[str] | None = None,
                 tolerance_m: float = CONTACT_TOLERANCE_M) -> None:
        if len(vehicle_ids) != len(radii_m):
            raise ConfigError("SafetyMonitor: one radius per vehicle")
        if len(set(vehicle_ids)) != len(vehicle_ids):
            raise ConfigError("SafetyMonitor: duplicate vehicle ids")
        if not (math.isfinite(tolerance_m) and tolerance_m >= 0):
            raise ConfigError("SafetyMonitor: tolerance_m must be finite and >= 0")
        self.grid = grid
        self.ids = [int(v) for v in vehicle_ids]
        self.radius_m = np.asarray(radii_m, dtype=float)
        self.obstacle_radius_m = np.asarray(obstacle_radii_m, dtype=float)
        self.obstacle_ids = (list(obstacle_ids) if obstacle_ids is not None
                             else [str(k) for k in range(len(self.obstacle_radius_m))])
        self.tolerance_m = tolerance_m
        n, m = len(self.ids), len(self.obstacle_radius_m)
        self._iu, self._ju = np.triu_indices(n, k=1)
        self._sep_limit = self.radius_m[self._iu] + self.radius_m[self._ju]
        self._search_m = float(np.max(self.radius_m)) + 0.5 if n else 0.5
        self._counters = {
            "separation": _Counter("separation", (len(self._iu),)),
            "static": _Counter("static", (n,)),
            "dynamic": _Counter("dynamic", (n, m)),
            "geofence": _Counter("geofence", (n,)),
        }
        self.events: list[SafetyEvent] = []
        self.separation_pairs: set[tuple[int, int]] = set()
        self.min_separation_m = math.inf
        self.steps = 0

    # ------------------------------------------------------------------ feeding
    def step(self, time_s: float, xyz_m: NDArray[np.float64],
             obstacle_xy_m: NDArray[np.float64] | None = None,
             active: NDArray[np.bool_] | None = None) -> None:
        """One physics step: ``xyz_m`` (N x 3, map x, map y, altitude) in the order of
        the vehicle ids, ``obstacle_xy_m`` (M x 2). Vehicles not ``active`` (on the
        ground, not yet seen) are left out: their contacts neither start nor end."""
        pos = np.asarray(xyz_m, dtype=float).reshape(len(self.ids), 3)
        idle = None if active is None else ~np.asarray(active, dtype=bool)
        tol = self.tolerance_m
        self.steps += 1
        # vehicle pairs, in 3-D
        if len(self._iu):
            d = np.linalg.norm(pos[self._iu] - pos[self._ju], axis=1)
            pair_idle = None if idle is None else idle[self._iu] | idle[self._ju]
            live = d if pair_idle is None else d[~pair_idle]
            if len(live):
                self.min_separation_m = min(self.min_separation_m, float(np.min(live)))
            depth = self._sep_limit - d
            for (p,) in self._counters["separation"].update(depth > tol, depth, pair_idle):
                pair = (self.ids[self._iu[p]], self.ids[self._ju[p]])
                self.separation_pairs.add(pair)
                self._event("separation", time_s, pair, "each other", float(depth[p]))
        # moving obstacles, horizontally
        m = len(self.obstacle_radius_m)
        if m and obstacle_xy_m is not None:
            ob = np.asarray(obstacle_xy_m, dtype=float).reshape(m, 2)
            dd = np.hypot(pos[:, None, 0] - ob[None, :, 0], pos[:, None, 1] - ob[None, :, 1])
            depth = self.radius_m[:, None] + self.obstacle_radius_m[None, :] - dd
            frozen = None if idle is None else np.repeat(idle[:, None], m, axis=1)
            for k, j in self._counters["dynamic"].update(depth > tol, depth, frozen):
                self._event("dynamic", time_s, (self.ids[k],),
                            f"obstacle {self.obstacle_ids[j]}", float(depth[k, j]))
        # blocked squares (exact clearance, only for vehicles near one)
        xy = pos[:, :2]
        clear = np.full(len(self.ids), self._search_m)
        near = self.grid.clearance_m(xy) < self._search_m + self.grid.resolution_m
        if np.any(near):
            clear[near] = static_clearance_m(self.grid, xy[near], self._search_m)
        depth = self.radius_m - clear
        for (k,) in self._counters["static"].update(depth > tol, depth, idle):
            self._event("static", time_s, (self.ids[k],), "blocked square", float(depth[k]))
        # the map's edge is the geofence
        depth = self.radius_m - edge_distance_m(self.grid, xy)
        for (k,) in self._counters["geofence"].update(depth > tol, depth, idle):
            self._event("geofence", time_s, (self.ids[k],), "map edge", float(depth[k]))

    def _event(self, kind: str, time_s: float, vehicles: tuple[int, ...], other: str,
               depth_m: float) -> None:
        c = self._counters[kind]
        if c.first_time_s is None:
            c.first_time_s, c.first_vehicles = float(time_s), vehicles
        c.vehicles.update(vehicles)
        if len(self.events) < MAX_EVENTS:
            self.events.append(SafetyEvent(kind, float(time_s), vehicles, other, depth_m))
        logger.warning("%s contact at t=%.2f s: vehicle(s) %s with %s, %.3f m deep", kind,
                       time_s, ", ".join(map(str, vehicles)), other, depth_m)

    # ------------------------------------------------------------------ reading
    def counter(self, kind: str) -> CounterSummary:
        """The counter of ``kind`` (one of :data:`KINDS`)."""
        return self._counters[kind].summary()

    def count(self, kind: str) -> int:
        return self._counters[kind].count

    @property
    def counters(self) -> dict[str, CounterSummary]:
        return {k: self.counter(k) for k in KINDS}

    def to_json(self) -> dict[str, dict[str, Any]]:
        """Every counter, JSON-ready (report.json's and the sim summary's ``safety``)."""
        return {k: c.to_json() for k, c in self.counters.items()}
