"""Core value types shared by every layer: grids, paths, vehicle states, intents, setpoints.

Frames and units
----------------
* Map frame: ``x_m`` grows with the grid column, ``y_m`` with the grid row (MovingAI
  convention: row 0 is the first line of the file). Cell ``(x, y)`` is the square
  ``[x, x+1] x [y, y+1]`` in cell units; its centre is ``(x + 0.5, y + 0.5)``.
  World metres are ``origin_m + cell_units * resolution_m``.
* Vehicle frame: MAVLink LOCAL_NED. The map frame maps onto it as
  ``north_m = y_m`` and ``east_m = x_m`` (see :func:`map_to_ned`), so a mission's
  ``start = [x, y]`` is a point on the map and altitude is ``-down_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from planner.errors import ConfigError, GoalOccupied, OutsideMap, StartOccupied

Cell = tuple[int, int]
"""A grid cell as ``(x, y)`` = ``(column, row)``."""


@dataclass(frozen=True, eq=False)
class Grid:
    """An occupancy grid: ``occupancy[row, col]`` is True where the cell is blocked.

    A configuration space (:meth:`inflated`) also keeps the map's own blocked squares
    (``clearance_obstacles``) and the clearance it was built for (``clearance_radius_m``),
    so that a segment off the grid moves can be checked against the true clearance
    (:meth:`segment_clear_cells`); on a plain map they are None and 0.
    """

    occupancy: NDArray[np.bool_]
    resolution_m: float = 1.0
    origin_m: tuple[float, float] = (0.0, 0.0)
    name: str = ""
    clearance_obstacles: NDArray[np.bool_] | None = None
    clearance_radius_m: float = 0.0

    def __post_init__(self) -> None:
        occ = np.ascontiguousarray(self.occupancy, dtype=np.bool_)
        if occ.ndim != 2 or occ.shape[0] == 0 or occ.shape[1] == 0:
            raise ConfigError(f"grid {self.name!r}: occupancy must be a non-empty 2-D array")
        if not (self.resolution_m > 0 and math.isfinite(self.resolution_m)):
            raise ConfigError(f"grid {self.name!r}: resolution_m must be a finite number > 0")
        if len(self.origin_m) != 2 or not all(math.isfinite(c) for c in self.origin_m):
            raise ConfigError(f"grid {self.name!r}: origin_m must be two finite numbers")
        occ.setflags(write=False)
        object.__setattr__(self, "occupancy", occ)
        if self.clearance_obstacles is not None:
            obst = np.ascontiguousarray(self.clearance_obstacles, dtype=np.bool_)
            if obst.shape != occ.shape:
                raise ConfigError(f"grid {self.name!r}: clearance_obstacles must have the "
                                  "occupancy's shape")
            obst.setflags(write=False)
            object.__setattr__(self, "clearance_obstacles", obst)
        if not (self.clearance_radius_m >= 0 and math.isfinite(self.clearance_radius_m)):
            raise ConfigError(f"grid {self.name!r}: clearance_radius_m must be finite and >= 0")
        object.__setattr__(self, "origin_m", (float(self.origin_m[0]), float(self.origin_m[1])))

    @property
    def width(self) -> int:
        return int(self.occupancy.shape[1])

    @property
    def height(self) -> int:
        return int(self.occupancy.shape[0])

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.width * self.resolution_m, self.height * self.resolution_m)

    def in_bounds(self, cell: Cell) -> bool:
        x, y = cell
        return 0 <= x < self.width and 0 <= y < self.height

    def is_free(self, cell: Cell) -> bool:
        return self.in_bounds(cell) and not bool(self.occupancy[cell[1], cell[0]])

    def cell_to_world(self, cell: Cell) -> tuple[float, float]:
        """Centre of ``cell`` in map-frame metres."""
        return (
            self.origin_m[0] + (cell[0] + 0.5) * self.resolution_m,
            self.origin_m[1] + (cell[1] + 0.5) * self.resolution_m,
        )

    def world_to_cell(self, point_m: tuple[float, float]) -> Cell:
        """The cell whose square contains ``point_m`` (it may lie outside the map)."""
        return (
            math.floor((point_m[0] - self.origin_m[0]) / self.resolution_m),
            math.floor((point_m[1] - self.origin_m[1]) / self.resolution_m),
        )

    def cells_to_world(self, cells_xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Cell-unit coordinates (N x 2, x then y) to map-frame metres."""
        return np.asarray(self.origin_m) + np.asarray(cells_xy, dtype=float) * self.resolution_m

    def world_to_cells(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Map-frame metres (N x 2) to continuous cell units."""
        return (np.asarray(points_m, dtype=float) - np.asarray(self.origin_m)) / self.resolution_m

    def check_endpoints(self, start: Cell, goal: Cell) -> None:
        """Raise the typed error when start or goal is outside the map or blocked."""
        for label, cell in (("start", start), ("goal", goal)):
            if not self.in_bounds(cell):
                raise OutsideMap(
                    f"{label} cell {cell[0]},{cell[1]} is outside the {self.width} x "
                    f"{self.height} map {self.name!r}"
                )
        if not self.is_free(start):
            raise StartOccupied(f"start cell {start[0]},{start[1]} is blocked on {self.name!r}")
        if not self.is_free(goal):
            raise GoalOccupied(f"goal cell {goal[0]},{goal[1]} is blocked on {self.name!r}")

    def inflated(self, radius_m: float) -> Grid:
        """The configuration space of a disc of ``radius_m``: a copy where every cell whose
        *centre* is closer than ``radius_m`` to a blocked square is blocked too, so grid
        moves between its free cells keep the disc clear (see `planner.cspace`). It
        remembers this grid's blocked squares for exact segment checks. Inflating a
        configuration space again measures from its blocked cells (conservative)."""
        from planner.cspace import cspace_occupancy

        if not (radius_m >= 0 and math.isfinite(radius_m)):
            raise ConfigError("inflation radius must be finite and >= 0")
        if radius_m == 0:
            return self
        occ = cspace_occupancy(self.occupancy, radius_m / self.resolution_m, edge=True)
        return Grid(occ, self.resolution_m, self.origin_m, f"{self.name}+{radius_m:g}m",
                    clearance_obstacles=self.occupancy, clearance_radius_m=radius_m)

    @cached_property
    def sight_occupancy(self) -> NDArray[np.bool_]:
        """What a segment may not cross besides the clearance: the occupancy without the
        cells a configuration space blocked only for their centre's clearance (a segment
        through them is judged by the exact clearance instead), so cells marked blocked
        later (e.g. around other vehicles) still stop it. The occupancy on a plain map."""
        from planner.cspace import cspace_occupancy

        if self.clearance_obstacles is None or self.clearance_radius_m <= 0:
            return self.occupancy
        obst = self.clearance_obstacles
        occ = self.occupancy & ~(cspace_occupancy(obst, self.clearance_radius_cells, edge=True)
                                 & ~obst)
        occ.setflags(write=False)
        return occ

    @cached_property
    def square_gap_grid(self) -> Grid | None:
        """On a configuration space, a coarser copy in which every free square keeps the
        clearance from the map (`planner.cspace.square_gap_occupancy`, plus whatever was
        marked blocked here): the plain any-angle rules on it imply the clearance, so the
        taut corner search of jps-los runs on it. None on a plain map."""
        from planner.cspace import square_gap_occupancy

        if self.clearance_obstacles is None or self.clearance_radius_m <= 0:
            return None
        occ = square_gap_occupancy(self.clearance_obstacles, self.clearance_radius_cells,
                                   edge=True)
        return Grid(occ | self.occupancy, self.resolution_m, self.origin_m,
                    f"{self.name}/square-gap")

    @property
    def clearance_radius_cells(self) -> float:
        return self.clearance_radius_m / self.resolution_m

    def segment_clear_cells(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        """Line of sight from (x0, y0) to (x1, y1) in cell units: the exact any-angle test
        on ``occupancy`` (`planner.los.segment_free`) and, on a configuration space, the
        disc's true clearance to the map's blocked squares all along the segment."""
        from planner.cspace import segment_clear
        from planner.los import segment_free

        if not segment_free(self.sight_occupancy, x0, y0, x1, y1):
            return False
        if self.clearance_obstacles is None or self.clearance_radius_m <= 0:
            return True
        return bool(segment_clear(self.clearance_obstacles, self.clearance_radius_cells,
                                  x0, y0, x1, y1, True))

    def segment_clear_m(self, a_m: tuple[float, float], b_m: tuple[float, float]) -> bool:
        """:meth:`segment_clear_cells` for two map-frame points (metres)."""
        (x0, y0), (x1, y1) = self.world_to_cells(np.array([a_m, b_m], dtype=float))
        return self.segment_clear_cells(float(x0), float(y0), float(x1), float(y1))

    @cached_property
    def distance_field_m(self) -> NDArray[np.float64]:
        """Per cell, a lower bound on the distance (m) from its centre to the nearest
        blocked square or the map edge (0 on blocked cells)."""
        from scipy.ndimage import distance_transform_edt

        padded = np.pad(self.occupancy, 1, constant_values=True)
        edt = distance_transform_edt(~padded)[1:-1, 1:-1]
        field_m = np.clip(edt - math.sqrt(0.5), 0.0, None) * self.resolution_m
        field_m[self.occupancy] = 0.0
        field_m.setflags(write=False)
        return field_m

    def clearance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Distance-field look-up (nearest cell) for map-frame points (N x 2); 0 outside."""
        cells = np.floor(self.world_to_cells(np.atleast_2d(points_m))).astype(np.int64)
        x, y = cells[:, 0], cells[:, 1]
        inside = (x >= 0) & (x < self.width) & (y >= 0) & (y < self.height)
        out = np.zeros(len(cells))
        out[inside] = self.distance_field_m[y[inside], x[inside]]
        return out


@dataclass(frozen=True, eq=False)
class Path:
    """A global route: waypoints in map-frame metres plus the paper's three metrics."""

    waypoints_m: NDArray[np.float64]
    expanded_nodes: int
    planning_time_s: float
    algorithm: str = ""

    def __post_init__(self) -> None:
        wp = np.array(self.waypoints_m, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] not in (2, 3) or len(wp) == 0:
            raise ValueError("waypoints_m must be an N x 2 or N x 3 array with N >= 1")
        wp.setflags(write=False)
        object.__setattr__(self, "waypoints_m", wp)

    @cached_property
    def length_m(self) -> float:
        return path_length(self.waypoints_m)  # the waypoints are read-only


def path_length(points: NDArray[np.float64]) -> float:
    """Sum of segment lengths of a polyline (N x 2 or N x 3)."""
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def map_to_ned(x_m: float, y_m: float, altitude_m: float = 0.0) -> tuple[float, float, float]:
    """Map frame (x = column, y = row) to LOCAL_NED: north = y, east = x, down = -alt."""
    return (y_m, x_m, -altitude_m)


def ned_to_map(north_m: float, east_m: float) -> tuple[float, float]:
    return (east_m, north_m)


@dataclass(frozen=True)
class VehicleState:
    """What is known of one vehicle at ``time_s``: LOCAL_NED position and velocity."""

    vehicle_id: int
    time_s: float
    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    armed: bool = False
    mode: str = ""
    landed: bool = True
    battery_remaining: float | None = None

    @property
    def speed_m_s(self) -> float:
        return math.hypot(self.velocity_ned_m_s[0], self.velocity_ned_m_s[1])

    def moved_to(self, position_ned_m: tuple[float, float, float]) -> VehicleState:
        """This state at another position: what ``dataclasses.replace`` gives, at a third
        of its cost (the control loop moves every vehicle's smoothed state each tick)."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        object.__setattr__(new, "position_ned_m", position_ned_m)
        return new


@dataclass(frozen=True)
class PairAgreement:
    """What the conflict rules agreed for one pair (``lo_id < hi_id``): each vehicle's role
    (``planner.conflict.Role`` values: 0 keep, 1 avoid, 2 give way), its turn side (-1
    right, +1 left, 0 none) and whether the higher id climbs over the lower one.

    The station that flies ``lo_id`` is the pair's authority: it shares the agreement in
    ``lo_id``'s intent, and a station that flies only ``hi_id`` adopts it (see
    ``gcs.controller``), so that two ground stations cannot take conflicting roles."""

    lo_id: int
    hi_id: int
    role_lo: int
    role_hi: int
    side_lo: int
    side_hi: int
    climb: bool = False

    def __post_init__(self) -> None:
        problem = agreement_problem(self.lo_id, self.hi_id, self.role_lo, self.role_hi,
                                    self.side_lo, self.side_hi)
        if problem:
            raise ConfigError(f"pair agreement: {problem}")


ROLE_VALUES = (0, 1, 2)
SIDE_VALUES = (-1, 0, 1)


def agreement_problem(lo_id: int, hi_id: int, role_lo: int, role_hi: int, side_lo: int,
                      side_hi: int) -> str | None:
    """Why these numbers are not a valid :class:`PairAgreement`, or None."""
    if not 0 <= lo_id < hi_id:
        return f"pair ({lo_id}, {hi_id}) is not (lower id, higher id)"
    if role_lo not in ROLE_VALUES or role_hi not in ROLE_VALUES:
        return f"roles ({role_lo}, {role_hi}) not in {ROLE_VALUES}"
    if side_lo not in SIDE_VALUES or side_hi not in SIDE_VALUES:
        return f"sides ({side_lo}, {side_hi}) not in {SIDE_VALUES}"
    return None


@dataclass(frozen=True, eq=False)
class Intent:
    """A vehicle's predicted trajectory over the conflict horizon, shared with the others.

    ``trajectory_ned_m[k]`` is the predicted position at ``time_s + k * dt_s``.
    ``agreements`` are the pair agreements this vehicle's station decided as the pairs'
    authority (this vehicle is each pair's lower id; see :class:`PairAgreement`).
    """

    vehicle_id: int
    time_s: float
    dt_s: float
    trajectory_ned_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    speed_m_s: float = 0.0
    radius_m: float = 0.5
    priority: int = 0
    stalled: bool = False
    agreements: tuple[PairAgreement, ...] = ()


@dataclass(frozen=True)
class Setpoint:
    """A velocity command in LOCAL_NED with an optional yaw rate or yaw."""

    time_s: float
    velocity_ned_m_s: tuple[float, float, float]
    yaw_rate_rad_s: float | None = None
    yaw_rad: float | None = None


@dataclass(frozen=True)
class Neighbour:
    """Another vehicle as *perceived* through the state bus (not ground truth)."""

    state: VehicleState
    intent: Intent | None = None
    stale: bool = False


@dataclass(frozen=True, eq=False)
class DynamicObstacle:
    """A moving disc obstacle: position at ``time_s`` and constant velocity (map frame)."""

    obstacle_id: str
    time_s: float
    position_m: tuple[float, float]
    velocity_m_s: tuple[float, float]
    radius_m: float

    def position_at(self, time_s: float) -> tuple[float, float]:
        """Where it is at ``time_s`` (constant velocity from ``position_m``)."""
        dt = time_s - self.time_s
        return (self.position_m[0] + self.velocity_m_s[0] * dt,
                self.position_m[1] + self.velocity_m_s[1] * dt)


class GlobalPlanner(Protocol):
    """Plans a route between two free cells; raises a PlanningError otherwise."""

    name: str

    def plan(self, grid: Grid, start: Cell, goal: Cell) -> Path: ...


class LocalPlanner(Protocol):
    """Turns a route into one velocity setpoint per control tick."""

    def step(
        self,
        state: VehicleState,
        route: Path,
        neighbours: list[Neighbour],
        obstacles: list[DynamicObstacle],
    ) -> Setpoint: ...
