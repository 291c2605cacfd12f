"""The mission file (TOML): map, vehicles, limits, planner parameters, output.

A mission is loaded and validated in one go; every problem raises `MissionError` naming
the file, the line where we could find it, the table and the field, so the CLI prints
one line such as::

    examples/bad.toml:14: [[vehicles]] #2 field 'start': cell 3,4 is blocked on the map

`load_mission` is the one validation path of ``swarm check``, ``swarm run`` and
``swarm sim``: besides reading the file it builds everything ``swarm run`` builds from it
without opening a socket (the controller, DWA and conflict parameters, the sitl_fake
configuration, the zenoh bus configuration, the vehicles' connection URLs), so a file
that ``swarm check`` calls ok is one that ``swarm run`` accepts.

Coordinates in the file are map-frame metres (x grows with the grid column, y with the
row; see `planner.types`). Minimal example::

    [mission]
    name = "cross"

    [map]
    size_m = [30, 30]
    resolution_m = 0.5
    obstacles = [ { box = [12, 12, 18, 18] } ]

    [[vehicles]]
    id = 1
    start = [2, 15]
    goal = [28, 15]

Plausible ranges
----------------
Every number of the file must lie in its range (``[a, b]`` closed, ``(a, b]`` open at
``a``); anything else, NaN and infinity included, is refused. The same table, with what
each field means, is in ``docs/missions.md``; `RANGES` is the code's copy.

============================================  ==========================
field                                         range
============================================  ==========================
mission.time_limit_s                          [1, 86400] s
mission.arrival_radius_m                      [0.01, 100] m
mission.ready_timeout_s                       [0.1, 3600] s
mission.start_tolerance_m                     [0.01, 100] m
map.resolution_m                              [0.01, 100] m
map.size_m                                    (0, 100000] m
map.origin_m                                  [-1e+06, 1e+06] m
map.obstacles.coordinate_m                    [-1e+06, 1e+06] m
map.obstacles.radius_m                        (0, 100000] m
map.geo_origin.lat_deg                        (-90, 90) deg
map.geo_origin.lon_deg                        [-180, 180] deg
limits.max_speed_m_s                          [0.01, 50] m/s
limits.max_accel_m_s2                         [0.01, 50] m/s^2
limits.max_yaw_rate_rad_s                     [0.01, 10] rad/s
limits.max_climb_m_s                          [0.01, 20] m/s
planner.margin_m                              [0, 10] m
vehicles.start                                [-1e+06, 1e+06] m
vehicles.goal                                 [-1e+06, 1e+06] m
vehicles.altitude_m                           [0.5, 500] m
vehicles.radius_m                             [0.01, 50] m
vehicles.priority                             [-1000, 1000] (whole number)
vehicles.connection.port                      [1, 65535] (whole number)
vehicles.connection.baud                      [50, 4e+06] (whole number)
obstacles.start                               [-1e+06, 1e+06] m
obstacles.velocity_m_s                        [-100, 100] m/s
obstacles.radius_m                            (0, 1000] m
obstacles.waypoints                           [-1e+06, 1e+06] m
obstacles.speed_m_s                           [0, 100] m/s
sitl.speedup                                  [0.01, 100]
sitl.home.lat_deg                             (-90, 90) deg
sitl.home.lon_deg                             [-180, 180] deg
sitl.home.alt_m                               [-500, 9000] m
sitl.faults.loss_in                           [0, 1]
sitl.faults.loss_out                          [0, 1]
sitl.faults.latency_s                         [0, 10] s
sitl.faults.cut                               [0, 86400] s
local_planner.stall_time_s                    [0.1, 3600] s
local_planner.stall_progress_m                (0, 100] m
local_planner.replan_cooldown_s               [0.1, 3600] s
local_planner.block_radius_m                  (0, 100] m
local_planner.max_obstacles                   [1, 1000] (whole number)
local_planner.intent_speed_factor             (0, 1]
local_planner.velocity_lag_s                  [0, 10] s
local_planner.lag_headroom                    [0, 10]
local_planner.unstick_after_s                 [0, 60] s
local_planner.unstick_speed_factor            (0, 1]
local_planner.make_way_m                      [0, 50] m
local_planner.detour_after_s                  [0.1, 3600] s
dwa.max_yaw_accel_rad_s2                      (0, 100] rad/s^2
dwa.brake_accel_m_s2                          (0, 100] m/s^2
dwa.brake_yaw_accel_rad_s2                    (0, 100] rad/s^2
dwa.control_dt_s                              [0.005, 1] s
dwa.horizon_s                                 (0, 60] s
dwa.predict_dt_s                              [0.005, 1] s
dwa.v_samples                                 [2, 101] (whole number)
dwa.omega_samples                             [2, 101] (whole number)
dwa.heading_weight                            [0, 1000]
dwa.clearance_weight                          [0, 1000]
dwa.velocity_weight                           [0, 1000]
dwa.progress_weight                           [0, 1000]
dwa.side_weight                               [0, 1000]
dwa.clearance_cap_m                           (0, 100] m
dwa.safety_margin_m                           [0, 10] m
dwa.veto_time_s                               [0, 60] s
dwa.lookahead_m                               (0, 1000] m
dwa.goal_tolerance_m                          (0, 100] m
dwa.altitude_gain_1_s                         (0, 100] 1/s
conflict.horizon_s                            (0, 60] s
conflict.fleet_max_speed_m_s                  (0, 50] m/s
conflict.safety_margin_m                      [0, 10] m
conflict.give_way_speed_factor                (0, 1]
conflict.climb_m                              [0, 100] m
conflict.vertical_separation_m                (0, 100] m
conflict.tie_offset_m                         [0, 10] m
conflict.starboard_band_m                     [0, 100] m
conflict.flip_offset_m                        [0, 100] m
conflict.avoid_angle_rad                      [0, 1.5708] rad
safety.margin_m                               [0, 2] m
safety.response_tau_s                         (0, 5] s
safety.latency_s                              [0, 2] s
safety.rollout_dt_s                           [0.005, 0.5] s
safety.escape_speed_m_s                       (0, 10] m/s
safety.return_speed_m_s                       (0, 10] m/s
passages.pass_width_m                         [0, 50] m
passages.pass_slack_m                         [0, 50] m
passages.sample_m                             [0.05, 1] m
passages.approach_m                           [0, 200] m
passages.approach_speed_m_s                   (0, 50] m/s
passages.slot_spacing_m                       [0, 10] m
passages.turn_s                               [0, 60] s
passages.max_wait_s                           [0, 3600] s
============================================  ==========================

A vehicle's ``start`` may be ``"current"``: ``swarm run`` then plans its route from the
position the vehicle reports after connecting (`gcs.preflight`), with the checks a
written start gets; every written start must match the reported position within
``[mission] start_tolerance_m`` (default 1 m) or nothing arms. ``[map] geo_origin =
[lat_deg, lon_deg]`` pins the map's 0, 0 to the Earth (a geographic mission): every
vehicle's LOCAL_NED origin must then lie there.

Beyond single numbers: a map has at most `planner.grid.MAX_GRID_CELLS` (16 M) cells;
a vehicle's ``radius_m + margin_m`` spans at most `MAX_INFLATION_CELLS` cells; a vehicle
must fit in the map (2 x radius_m <= the map's smaller side); two vehicles' starts (and
goals) are at least r1 + r2 apart; ``[dwa]`` horizon_s / predict_dt_s is at most
`MAX_DWA_STEPS`; strings are at most `MAX_STRING` characters. ``[dwa] closest_ds``
(boolean, default false) selects the paper's DS in Eq. 6 (see `planner.dwa`);
``[local_planner] name`` is ``dwa``, ``dwa-jps`` (the paper's baseline) or
``dwa-jps-coop``.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

from planner.errors import ConfigError, MapError, SwarmError
from planner.grid import (
    MAX_GRID_CELLS,
    grid_from_ascii,
    grid_from_polygons,
    load_geojson,
    load_map,
    read_text_file,
)
from planner.types import Cell, Grid

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

MAX_STRING = 4096
"""Longest string field (names, paths, URLs) a mission may hold."""
MAX_NAME = 64
"""Longest mission name and obstacle id (they are zenoh key chunks and report keys)."""
MAX_INFLATION_CELLS = 50
"""Largest ``(radius_m + margin_m) / resolution_m``: the inflation kernel's half-width."""
MAX_DWA_STEPS = 1000
"""Largest number of DWA prediction steps (horizon_s / predict_dt_s)."""
MAX_POLYGON_POINTS = 10_000


def _one_line(text: str, limit: int | None = None) -> str:
    """``text`` with every non-printable character escaped (an error is one line)."""
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    if limit is not None and len(out) > limit:
        out = out[: limit - 3] + "..."
    return out


def _short(value: Any) -> str:
    """A value for an error message: its repr, at most 40 characters."""
    return _one_line(repr(value), 40)


class MissionError(SwarmError):
    """A mission file is invalid; the message names file, line, table and field."""

    def __init__(self, message: str, *, path: str, line: int | None = None,
                 table: str | None = None, field_name: str | None = None) -> None:
        where = f"{_one_line(path)}:{line}: " if line else f"{_one_line(path)}: "
        what = ""
        if table:
            t = _one_line(table, 60)
            what = f"[{t}] " if not t.startswith("[") else f"{t} "
        if field_name:
            what += f"field '{_one_line(field_name, 60)}': "
        super().__init__(f"{where}{what}{_one_line(message)}")
        self.path = path
        self.line = line
        self.table = table
        self.field_name = field_name


@dataclass(frozen=True)
class Bound:
    """The plausible range of one number in a mission file."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def admits(self, value: float) -> bool:
        lo_ok = value > self.lo if self.lo_open else value >= self.lo
        hi_ok = value < self.hi if self.hi_open else value <= self.hi
        return bool(lo_ok and hi_ok)

    def text(self) -> str:
        """``(0, 50] m/s``: the range as the docs write it."""
        rng = (f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
               f"{')' if self.hi_open else ']'}")
        if self.unit:
            rng += f" {self.unit}"
        if self.integer:
            rng += " (whole number)"
        return rng

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not a number in range, or None when it is."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"must be a number, got {_short(value)}"
        if self.integer and not isinstance(value, int):
            return f"must be a whole number in {self.text()}, got {_short(value)}"
        if not self.admits(value):  # NaN and +-inf fail here too
            return f"must be in {self.text()}, got {_short(value)}"
        return None


def _pos(hi: float, unit: str = "") -> Bound:
    return Bound(0.0, hi, unit, lo_open=True)


def _nonneg(hi: float, unit: str = "") -> Bound:
    return Bound(0.0, hi, unit)


COORD = Bound(-1e6, 1e6, "m")
"""Any map-frame coordinate: within 1000 km of the map frame's origin."""

RANGES: dict[str, Bound] = {
    "mission.time_limit_s": Bound(1, 86400, "s"),
    "mission.arrival_radius_m": Bound(0.01, 100, "m"),
    "mission.ready_timeout_s": Bound(0.1, 3600, "s"),
    "mission.start_tolerance_m": Bound(0.01, 100, "m"),
    "map.resolution_m": Bound(0.01, 100, "m"),
    "map.size_m": _pos(1e5, "m"),
    "map.origin_m": COORD,
    "map.obstacles.coordinate_m": COORD,
    "map.obstacles.radius_m": _pos(1e5, "m"),
    "map.geo_origin.lat_deg": Bound(-90, 90, "deg", lo_open=True, hi_open=True),
    "map.geo_origin.lon_deg": Bound(-180, 180, "deg"),
    "limits.max_speed_m_s": Bound(0.01, 50, "m/s"),
    "limits.max_accel_m_s2": Bound(0.01, 50, "m/s^2"),
    "limits.max_yaw_rate_rad_s": Bound(0.01, 10, "rad/s"),
    "limits.max_climb_m_s": Bound(0.01, 20, "m/s"),
    "planner.margin_m": _nonneg(10, "m"),
    "vehicles.start": COORD,
    "vehicles.goal": COORD,
    "vehicles.altitude_m": Bound(0.5, 500, "m"),
    "vehicles.radius_m": Bound(0.01, 50, "m"),
    "vehicles.priority": Bound(-1000, 1000, integer=True),
    "vehicles.connection.port": Bound(1, 65535, integer=True),
    "vehicles.connection.baud": Bound(50, 4_000_000, integer=True),
    "obstacles.start": COORD,
    "obstacles.velocity_m_s": Bound(-100, 100, "m/s"),
    "obstacles.radius_m": _pos(1000, "m"),
    "obstacles.waypoints": COORD,
    "obstacles.speed_m_s": _nonneg(100, "m/s"),
    "sitl.speedup": Bound(0.01, 100),
    "sitl.home.lat_deg": Bound(-90, 90, "deg", lo_open=True, hi_open=True),
    "sitl.home.lon_deg": Bound(-180, 180, "deg"),
    "sitl.home.alt_m": Bound(-500, 9000, "m"),
    "sitl.faults.loss_in": _nonneg(1),
    "sitl.faults.loss_out": _nonneg(1),
    "sitl.faults.latency_s": _nonneg(10, "s"),
    "sitl.faults.cut": _nonneg(86400, "s"),
    "local_planner.stall_time_s": Bound(0.1, 3600, "s"),
    "local_planner.stall_progress_m": _pos(100, "m"),
    "local_planner.replan_cooldown_s": Bound(0.1, 3600, "s"),
    "local_planner.block_radius_m": _pos(100, "m"),
    "local_planner.max_obstacles": Bound(1, 1000, integer=True),
    "local_planner.intent_speed_factor": _pos(1),
    "local_planner.velocity_lag_s": _nonneg(10, "s"),
    "local_planner.lag_headroom": _nonneg(10),
    "local_planner.unstick_after_s": _nonneg(60, "s"),
    "local_planner.unstick_speed_factor": _pos(1),
    "local_planner.make_way_m": _nonneg(50, "m"),
    "local_planner.detour_after_s": Bound(0.1, 3600, "s"),
    "dwa.max_yaw_accel_rad_s2": _pos(100, "rad/s^2"),
    "dwa.brake_accel_m_s2": _pos(100, "m/s^2"),
    "dwa.brake_yaw_accel_rad_s2": _pos(100, "rad/s^2"),
    "dwa.control_dt_s": Bound(0.005, 1, "s"),
    "dwa.horizon_s": _pos(60, "s"),
    "dwa.predict_dt_s": Bound(0.005, 1, "s"),
    "dwa.v_samples": Bound(2, 101, integer=True),
    "dwa.omega_samples": Bound(2, 101, integer=True),
    "dwa.heading_weight": _nonneg(1000),
    "dwa.clearance_weight": _nonneg(1000),
    "dwa.velocity_weight": _nonneg(1000),
    "dwa.progress_weight": _nonneg(1000),
    "dwa.side_weight": _nonneg(1000),
    "dwa.clearance_cap_m": _pos(100, "m"),
    "dwa.safety_margin_m": _nonneg(10, "m"),
    "dwa.veto_time_s": _nonneg(60, "s"),
    "dwa.lookahead_m": _pos(1000, "m"),
    "dwa.goal_tolerance_m": _pos(100, "m"),
    "dwa.altitude_gain_1_s": _pos(100, "1/s"),
    "conflict.horizon_s": _pos(60, "s"),
    "conflict.fleet_max_speed_m_s": _pos(50, "m/s"),
    "conflict.safety_margin_m": _nonneg(10, "m"),
    "conflict.give_way_speed_factor": _pos(1),
    "conflict.climb_m": _nonneg(100, "m"),
    "conflict.vertical_separation_m": _pos(100, "m"),
    "conflict.tie_offset_m": _nonneg(10, "m"),
    "conflict.starboard_band_m": _nonneg(100, "m"),
    "conflict.flip_offset_m": _nonneg(100, "m"),
    "conflict.avoid_angle_rad": Bound(0, math.pi / 2, "rad"),
    "safety.margin_m": _nonneg(2, "m"),
    "safety.response_tau_s": _pos(5, "s"),
    "safety.latency_s": _nonneg(2, "s"),
    "safety.rollout_dt_s": Bound(0.005, 0.5, "s"),
    "safety.escape_speed_m_s": _pos(10, "m/s"),
    "safety.return_speed_m_s": _pos(10, "m/s"),
    "passages.pass_width_m": _nonneg(50, "m"),
    "passages.pass_slack_m": _nonneg(50, "m"),
    "passages.sample_m": Bound(0.05, 1, "m"),
    "passages.approach_m": _nonneg(200, "m"),
    "passages.approach_speed_m_s": _pos(50, "m/s"),
    "passages.slot_spacing_m": _nonneg(10, "m"),
    "passages.turn_s": _nonneg(60, "s"),
    "passages.max_wait_s": _nonneg(3600, "s"),
}
"""The plausible range of every number a mission file may hold (see the module docstring)."""

FALLBACK_RANGE = Bound(-1e6, 1e6)
"""For a parameter a dataclass gains before `RANGES` lists it (a test flags that)."""


@dataclass(frozen=True)
class Limits:
    """Flight limits shared by every vehicle (SI units)."""

    max_speed_m_s: float = 2.0
    max_accel_m_s2: float = 2.0
    max_yaw_rate_rad_s: float = 1.5
    max_climb_m_s: float = 1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            problem = RANGES[f"limits.{f.name}"].problem(getattr(self, f.name))
            if problem:
                raise ConfigError(f"{f.name} {problem}")


@dataclass(frozen=True)
class VehicleSpec:
    vehicle_id: int
    connection: str
    start_m: tuple[float, float] | None
    """None for ``start = "current"``: known only once the vehicle reports its position
    (`gcs.preflight` resolves it, `Mission.with_starts`)."""
    goal_m: tuple[float, float]
    altitude_m: float = 5.0
    radius_m: float = 0.5
    priority: int = 0


@dataclass(frozen=True)
class ObstacleSpec:
    """A dynamic obstacle: a disc moving at constant velocity, or along waypoints."""

    obstacle_id: str
    start_m: tuple[float, float]
    velocity_m_s: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.5
    waypoints_m: tuple[tuple[float, float], ...] = ()
    speed_m_s: float = 0.0
    loop: bool = False


@dataclass(frozen=True)
class SitlSpec:
    autopilot: str = "px4"
    speedup: float = 1.0
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)
    faults: tuple[tuple[int, Any], ...] = ()
    """(vehicle id, sitl_fake.FaultConfig) pairs."""
    signing_key: bytes | None = None
    """The simulated vehicles' key when it differs from the mission's (tests a wrong key)."""


@dataclass(frozen=True)
class BusSpec:
    """The ``[bus]`` table (see `links.busconfig.BusConfig`)."""

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    credentials_file: str | None = None
    """zenoh's usrpwd file; a relative path in the file is resolved against its folder."""
    user: str | None = None
    access_control: bool = True


@dataclass(frozen=True, eq=False)
class Mission:
    name: str
    path: FsPath
    grid: Grid
    vehicles: tuple[VehicleSpec, ...]
    limits: Limits = field(default_factory=Limits)
    planner: str = "jps-los"
    planner_margin_m: float = 0.1
    local_planner: str = "dwa"
    controller: Mapping[str, Any] = field(default_factory=dict)
    dwa: Mapping[str, Any] = field(default_factory=dict)
    conflict: Mapping[str, Any] = field(default_factory=dict)
    safety: Mapping[str, Any] = field(default_factory=dict)
    passages: Mapping[str, Any] = field(default_factory=dict)
    obstacles: tuple[ObstacleSpec, ...] = ()
    sitl: SitlSpec = field(default_factory=SitlSpec)
    bus: BusSpec = field(default_factory=BusSpec)
    output_dir: FsPath | None = None
    signing_key: bytes | None = None
    time_limit_s: float = 300.0
    arrival_radius_m: float = 0.5
    ready_timeout_s: float = 30.0
    start_tolerance_m: float = 1.0
    geo_origin: tuple[float, float] | None = None
    """``[map] geo_origin``: the (lat_deg, lon_deg) of the map frame's 0, 0, which must be
    every vehicle's LOCAL_NED origin (a geographic mission, see `gcs.preflight`)."""

    @property
    def sitl_home(self) -> tuple[float, float, float]:
        """The simulated vehicles' shared origin: ``[map] geo_origin`` when the mission is
        geographic (at ``[sitl] home``'s altitude), else ``[sitl] home``."""
        if self.geo_origin is None:
            return self.sitl.home
        return (self.geo_origin[0], self.geo_origin[1], self.sitl.home[2])

    @property
    def all_fake(self) -> bool:
        return all(v.connection == "fake" for v in self.vehicles)

    @property
    def current_starts(self) -> tuple[int, ...]:
        """The ids of the vehicles whose start is ``"current"`` (not yet resolved)."""
        return tuple(v.vehicle_id for v in self.vehicles if v.start_m is None)

    def with_starts(self, starts_m: Mapping[int, tuple[float, float] | None]) -> Mission:
        """A copy whose vehicles in ``starts_m`` start there (None: ``"current"``)."""
        return dataclasses.replace(self, vehicles=tuple(
            dataclasses.replace(v, start_m=starts_m[v.vehicle_id])
            if v.vehicle_id in starts_m else v for v in self.vehicles))

    def sitl_starts_ned(self, spacing_m: float = 2.0) -> list[tuple[float, float]]:
        """Where simulated vehicles spawn (north_m, east_m): at their mission starts; a
        ``"current"`` one where ``swarm sitl`` puts vehicle k by default (east = k x
        ``spacing_m``), so that ``swarm run`` finds it there."""
        return [(v.start_m[1], v.start_m[0]) if v.start_m is not None else (0.0, k * spacing_m)
                for k, v in enumerate(self.vehicles)]

    def planning_grid(self, radius_m: float) -> Grid:
        """The map inflated by a vehicle's radius plus the planner margin."""
        return self.grid.inflated(radius_m + self.planner_margin_m)

    def cell_of(self, point_m: tuple[float, float]) -> Cell:
        return self.grid.world_to_cell(point_m)


class _Locator:
    """Finds the line of a table or field in the TOML text, for error messages."""

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()

    def _headers(self, table: str) -> list[int]:
        pattern = re.compile(r"^\s*\[\[?\s*" + re.escape(table) + r"\s*\]\]?\s*(#.*)?$")
        return [i for i, ln in enumerate(self.lines) if pattern.match(ln)]

    def line(self, table: str | None, field_name: str | None = None, index: int = 0) -> int | None:
        start = 0
        if table and field_name:
            # an array of tables under a field: [[sitl.faults]]
            sub = self._headers(f"{table}.{field_name}")
            if sub:
                return sub[min(index, len(sub) - 1)] + 1
        if table:
            hits = self._headers(table)
            if hits:
                start = hits[min(index, len(hits) - 1)]
            elif field_name is None:
                return None
        if field_name is None:
            return start + 1
        fpat = re.compile(r"^\s*" + re.escape(field_name) + r"\s*=")
        for i in range(start, len(self.lines)):
            if i > start and table and re.match(r"^\s*\[", self.lines[i]):
                break
            if fpat.match(self.lines[i]):
                return i + 1
        return start + 1 if table else None


class _Reader:
    """Typed access to TOML tables with errors that say where."""

    def __init__(self, path: FsPath, text: str) -> None:
        self.path = path
        self.loc = _Locator(text)

    def fail(self, message: str, table: str | None = None, field_name: str | None = None,
             index: int = 0, label: str | None = None) -> MissionError:
        return MissionError(message, path=str(self.path),
                            line=self.loc.line(table, field_name, index),
                            table=label or table, field_name=field_name)

    def table(self, doc: Mapping[str, Any], name: str, known: set[str]) -> Mapping[str, Any]:
        t = doc.get(name, {})
        if not isinstance(t, dict):
            raise self.fail(f"must be a table, got {type(t).__name__}", name)
        unknown = sorted(set(t) - known)
        if unknown:
            raise self.fail(f"unknown field (known: {', '.join(sorted(known))})", name, unknown[0])
        return t

    def number(self, t: Mapping[str, Any], key: str, table: str, default: float | None = None,
               *, index: int = 0, label: str | None = None, bound: Bound | None = None) -> float:
        """``t[key]`` (or ``default``), which must lie in ``RANGES['table.key']``."""
        if key not in t:
            if default is None:
                raise self.fail("is required", table, key, index, label)
            return default
        problem = (bound or RANGES[f"{table}.{key}"]).problem(t[key])
        if problem:
            raise self.fail(problem, table, key, index, label)
        return float(t[key])

    def point(self, t: Mapping[str, Any], key: str, table: str, *, index: int = 0,
              label: str | None = None, required: bool = True,
              bound: Bound | None = None) -> tuple[float, float] | None:
        if key not in t:
            if required:
                raise self.fail("is required (write [x, y] in metres)", table, key, index, label)
            return None
        b = bound or RANGES.get(f"{table}.{key}", COORD)
        v = t[key]
        if not isinstance(v, list) or len(v) != 2:
            raise self.fail(f"must be [x, y] in metres, got {_short(v)}", table, key, index,
                            label)
        if any(b.problem(c) for c in v):
            raise self.fail(f"must be [x, y] with each coordinate in {b.text()}, got "
                            f"{_short(v)}", table, key, index, label)
        return (float(v[0]), float(v[1]))

    def string(self, t: Mapping[str, Any], key: str, table: str, default: str | None = None,
               *, choices: tuple[str, ...] | None = None, index: int = 0,
               label: str | None = None, max_len: int = MAX_STRING) -> str:
        if key not in t:
            if default is None:
                raise self.fail("is required", table, key, index, label)
            return default
        v = t[key]
        if not isinstance(v, str):
            raise self.fail(f"must be a string, got {_short(v)}", table, key, index, label)
        if choices and v not in choices:
            raise self.fail(f"must be one of {', '.join(choices)}; got {_short(v)}", table, key,
                            index, label)
        if len(v) > max_len:
            raise self.fail(f"must be at most {max_len} characters, got {len(v)}", table, key,
                            index, label)
        if "\x00" in v:
            raise self.fail("must not contain a NUL character", table, key, index, label)
        return v

    def boolean(self, t: Mapping[str, Any], key: str, table: str, default: bool, *,
                index: int = 0, label: str | None = None) -> bool:
        v = t.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(f"must be true or false, got {_short(v)}", table, key, index, label)
        return v


MISSION_KEYS = {"name", "output_dir", "time_limit_s", "arrival_radius_m", "signing_key",
                "ready_timeout_s", "start_tolerance_m"}
MAP_KEYS = {"file", "resolution_m", "size_m", "origin_m", "ascii", "obstacles", "geojson",
            "geo_origin"}
LIMIT_KEYS = {f.name for f in dataclasses.fields(Limits)}
PLANNER_KEYS = {"name", "margin_m"}
LOCAL_KEYS = {"name"}
# [local_planner] name -> controller mode: the DWA with the conflict rules; the paper's
# "dwa-jps" baseline (no information exchange: the others are moving obstacles known from
# their measured position and velocity); or "dwa-jps-coop", the DWA without the rules
# but with our shared intents, cooperative braking and recovery (see gcs.controller).
LOCAL_PLANNERS = {"dwa": "conflict", "dwa-jps": "dwa-jps", "dwa-jps-coop": "dwa-jps-coop"}
LIMITS_TO_DWA = {"max_speed_m_s": "max_speed_m_s", "max_accel_m_s2": "max_accel_m_s2",
                 "max_yaw_rate_rad_s": "max_yaw_rate_rad_s",
                 "max_climb_m_s": "max_climb_rate_m_s"}
# [table] -> (module, dataclass, fields the table may not set)
PARAM_TABLES: dict[str, tuple[str, str, frozenset[str]]] = {
    "local_planner": ("gcs.controller", "ControllerParams",
                      frozenset({"mode", "dwa", "conflict", "safety", "passages"})),
    # the DWA's limits come from [limits] (see controller_params)
    "dwa": ("planner.dwa", "DwaParams", frozenset(LIMITS_TO_DWA.values())),
    "conflict": ("planner.conflict", "ConflictParams", frozenset()),
    # the shield's command period is the DWA's control period, its braking the limits'
    "safety": ("planner.safety", "ShieldParams", frozenset({"command_period_s"})),
    "passages": ("planner.passages", "PassageParams", frozenset()),
}


def _param_class(table: str) -> Any:
    module, cls_name, _ = PARAM_TABLES[table]
    return getattr(importlib.import_module(module), cls_name)


SCALAR_TYPES = ("float", "int", "str", "bool")


def param_fields(table: str) -> dict[str, dataclasses.Field[Any]]:
    """The fields a parameter table ([local_planner], [dwa], [conflict]) may set: the
    dataclass's numbers, strings and flags (nested parameter sets are not in the file)."""
    skip = PARAM_TABLES[table][2]
    return {f.name: f for f in dataclasses.fields(_param_class(table))
            if f.name not in skip and str(f.type) in SCALAR_TYPES}


def _controller_keys() -> set[str]:
    return set(param_fields("local_planner"))


SITL_KEYS = {"autopilot", "speedup", "home", "faults", "signing_key"}
FAULT_KEYS = {"vehicle", "loss_in", "loss_out", "latency_s", "cut", "mute_commands", "no_gps"}
BUS_KEYS = {"mode", "connect", "listen", "credentials_file", "user", "access_control"}
VEHICLE_KEYS = {"id", "connection", "start", "goal", "altitude_m", "radius_m", "priority"}
OBSTACLE_KEYS = {"id", "start", "velocity_m_s", "radius_m", "waypoints", "speed_m_s", "loop"}
TOP_KEYS = {"mission", "map", "limits", "planner", "local_planner", "dwa", "conflict", "sitl",
            "bus", "vehicles", "obstacles", "safety", "passages"}


def _load_grid(r: _Reader, doc: Mapping[str, Any]) -> Grid:
    if "map" not in doc:
        raise r.fail("the mission has no [map] table (give file = ..., or size_m = [w, h])")
    t = r.table(doc, "map", MAP_KEYS)
    res = r.number(t, "resolution_m", "map", 1.0)
    origin = r.point(t, "origin_m", "map", required=False) or (0.0, 0.0)
    sources = [k for k in ("file", "ascii", "size_m") if k in t]
    if len(sources) != 1:
        raise r.fail("give exactly one of file, ascii or size_m", "map")
    for key in ("obstacles", "geojson"):
        if key in t and "size_m" not in t:
            raise r.fail("applies only with size_m (a map drawn from obstacles)", "map", key)
    base = r.path.parent
    try:
        if "file" in t:
            f = r.string(t, "file", "map")
            grid = load_map(base / f, res)
            if origin != (0.0, 0.0):
                grid = Grid(grid.occupancy, res, origin, grid.name)
        elif "ascii" in t:
            grid = grid_from_ascii(r.string(t, "ascii", "map"), res, origin, name=r.path.name)
        else:
            size = r.point(t, "size_m", "map")
            assert size is not None
            cells = math.ceil(size[0] / res - 1e-9) * math.ceil(size[1] / res - 1e-9)
            if cells > MAX_GRID_CELLS:
                raise r.fail(f"{size[0]:g} x {size[1]:g} m at {res:g} m is {cells:.3g} cells, "
                             f"more than the {MAX_GRID_CELLS} a map may have; use a coarser "
                             "resolution_m", "map", "size_m")
            obstacles = t.get("obstacles", [])
            if not isinstance(obstacles, list):
                raise r.fail("must be a list of {box = [...]}, {polygon = [...]} or "
                             "{center = [x, y], radius_m = r}", "map", "obstacles")
            polys = [_obstacle_polygon(r, ob, k) for k, ob in enumerate(obstacles)]
            grid = grid_from_polygons(polys, size, res, origin, name=r.path.name)
            if "geojson" in t:
                extra = load_geojson(base / r.string(t, "geojson", "map"), size, res, origin)
                grid = Grid(grid.occupancy | extra.occupancy, res, origin, r.path.name)
    except (MapError, ConfigError) as exc:
        raise r.fail(str(exc), "map") from None
    return grid


def _parts(r: _Reader, raw: Any, table: str, key: str, parts: tuple[str, ...]) -> list[float]:
    """``raw`` as one number per part, each in ``RANGES['table.key.part']``."""
    names = ", ".join(parts)
    if not isinstance(raw, list) or len(raw) != len(parts):
        raise r.fail(f"must be [{names}], got {_short(raw)}", table, key)
    for part, value in zip(parts, raw, strict=True):
        problem = RANGES[f"{table}.{key}.{part}"].problem(value)
        if problem:
            raise r.fail(f"[{names}]: {part} {problem}", table, key)
    return [float(v) for v in raw]


def _geo_origin(r: _Reader, doc: Mapping[str, Any]) -> tuple[float, float] | None:
    raw = doc["map"].get("geo_origin")
    if raw is None:
        return None
    lat, lon = _parts(r, raw, "map", "geo_origin", ("lat_deg", "lon_deg"))
    return (lat, lon)


def _numbers(v: Any, n: int, bound: Bound) -> list[float] | None:
    """``v`` as ``n`` numbers within ``bound``, or None."""
    if not isinstance(v, list) or len(v) != n or any(bound.problem(c) for c in v):
        return None
    return [float(c) for c in v]


def _obstacle_polygon(r: _Reader, ob: Any, k: int) -> Any:
    from shapely.geometry import Point, Polygon, box

    coord = RANGES["map.obstacles.coordinate_m"]
    if not isinstance(ob, dict):
        raise r.fail(f"obstacle {k} must be a table", "map", "obstacles")
    kinds = [key for key in ("box", "polygon", "center") if key in ob]
    known = {"box": {"box"}, "polygon": {"polygon"}, "center": {"center", "radius_m"}}
    if len(kinds) != 1:
        raise r.fail(f"obstacle {k} needs exactly one of box, polygon or center/radius_m",
                     "map", "obstacles")
    extra = sorted(set(ob) - known[kinds[0]], key=str)
    if extra:
        raise r.fail(f"obstacle {k}: unknown key {_short(extra[0])} for a {kinds[0]}",
                     "map", "obstacles")
    if "box" in ob:
        b = _numbers(ob["box"], 4, coord)
        if b is None or b[0] >= b[2] or b[1] >= b[3]:
            raise r.fail(f"obstacle {k}: box must be [xmin, ymin, xmax, ymax] with "
                         f"xmin < xmax, ymin < ymax, each in {coord.text()}; got "
                         f"{_short(ob['box'])}", "map", "obstacles")
        return box(*b)
    if "polygon" in ob:
        raw = ob["polygon"]
        pts = ([_numbers(p, 2, coord) for p in raw]
               if isinstance(raw, list) and 3 <= len(raw) <= MAX_POLYGON_POINTS else None)
        poly = Polygon(pts) if pts is not None and all(p is not None for p in pts) else None
        if poly is None or not poly.is_valid or poly.area <= 0:
            raise r.fail(f"obstacle {k}: polygon must be 3..{MAX_POLYGON_POINTS} [x, y] points "
                         f"in {coord.text()}, not self-crossing", "map", "obstacles")
        return poly
    c = _numbers(ob["center"], 2, coord)
    rad: Any = ob.get("radius_m")
    if c is None or RANGES["map.obstacles.radius_m"].problem(rad):
        raise r.fail(f"obstacle {k}: circle needs center = [x, y] in {coord.text()} and "
                     f"radius_m in {RANGES['map.obstacles.radius_m'].text()}", "map",
                     "obstacles")
    return Point(*c).buffer(float(rad), quad_segs=16)


def controller_params(mission: Mission) -> Any:
    """The `gcs.controller.ControllerParams` of a mission: [limits] set the DWA's speed,
    acceleration (also its braking), yaw-rate and climb limits and the conflict rules'
    fleet maximum speed, and [mission] arrival_radius_m its goal tolerance; [dwa],
    [conflict] and [local_planner] add the rest. `load_mission` has built these once
    already, so a loaded mission's parameters are valid."""
    from gcs.controller import ControllerParams
    from planner.conflict import ConflictParams
    from planner.dwa import DwaParams
    from planner.passages import PassageParams
    from planner.safety import ShieldParams

    lim = mission.limits
    dwa_kw: dict[str, Any] = {dst: getattr(lim, src) for src, dst in LIMITS_TO_DWA.items()}
    dwa_kw.setdefault("brake_accel_m_s2", lim.max_accel_m_s2)
    dwa_kw["goal_tolerance_m"] = mission.arrival_radius_m
    dwa_kw.update(mission.dwa)
    conflict_kw: dict[str, Any] = dict(mission.conflict)
    # r_rule uses the fleet's maximum speed: never less than the flight limit
    conflict_kw["fleet_max_speed_m_s"] = max(lim.max_speed_m_s,
                                             conflict_kw.get("fleet_max_speed_m_s", 0.0))
    try:
        return ControllerParams(mode=LOCAL_PLANNERS[mission.local_planner],
                                dwa=DwaParams(**dwa_kw), conflict=ConflictParams(**conflict_kw),
                                safety=ShieldParams(**mission.safety),
                                passages=PassageParams(**mission.passages),
                                **mission.controller)
    except (ConfigError, TypeError, ValueError, OverflowError) as exc:
        raise MissionError(f"inconsistent parameters: {exc}", path=str(mission.path)) from None


def load_mission(path: str | FsPath) -> Mission:
    """Read and validate a mission file; raises MissionError on the first problem.

    This is the only validation path: what it returns, ``swarm run`` can build and fly
    (see the module docstring)."""
    p = FsPath(path)
    text = read_text_file(p, "mission file", error=MissionError)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise MissionError(f"not valid TOML: {exc}", path=str(p),
                           line=int(m.group(1)) if m else None) from None
    r = _Reader(p, text)
    unknown = sorted(set(doc) - TOP_KEYS)
    if unknown:
        raise r.fail(f"unknown table '{_one_line(unknown[0], 60)}' (known: "
                     f"{', '.join(sorted(TOP_KEYS))})", unknown[0])

    mt = r.table(doc, "mission", MISSION_KEYS)
    name = r.string(mt, "name", "mission", p.stem, max_len=MAX_NAME)
    if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
        raise r.fail("may hold only letters, digits, '-' and '_' (it is a zenoh key)",
                     "mission", "name")
    out_dir = r.string(mt, "output_dir", "mission", "") or None
    signing_key = _signing_key(r, mt, "mission") if "signing_key" in mt else None
    time_limit_s = r.number(mt, "time_limit_s", "mission", 300.0)
    arrival_radius_m = r.number(mt, "arrival_radius_m", "mission", 0.5)
    ready_timeout_s = r.number(mt, "ready_timeout_s", "mission", 30.0)
    start_tolerance_m = r.number(mt, "start_tolerance_m", "mission", 1.0)

    grid = _load_grid(r, doc)
    geo_origin = _geo_origin(r, doc)

    lt = r.table(doc, "limits", LIMIT_KEYS)
    limits = Limits(**{k: r.number(lt, k, "limits", getattr(Limits, k)) for k in LIMIT_KEYS})

    from planner.global_planners import PLANNERS

    pt = r.table(doc, "planner", PLANNER_KEYS)
    planner = r.string(pt, "name", "planner", "jps-los", choices=tuple(PLANNERS.names()))
    margin = r.number(pt, "margin_m", "planner", 0.1)
    lpt = r.table(doc, "local_planner", LOCAL_KEYS | _controller_keys())
    local = r.string(lpt, "name", "local_planner", "dwa", choices=tuple(LOCAL_PLANNERS))
    controller = _param_table(r, {k: v for k, v in lpt.items() if k != "name"},
                              "local_planner")

    dwa_t = doc.get("dwa", {})
    if isinstance(dwa_t, dict):
        moved = sorted(set(dwa_t) & set(LIMITS_TO_DWA.values()))
        if moved:
            raise r.fail("set the flight limits in [limits] (max_speed_m_s, max_accel_m_s2, "
                         "max_yaw_rate_rad_s, max_climb_m_s), not in [dwa]", "dwa", moved[0])
    dwa = _param_table(r, dwa_t, "dwa")
    conflict = _param_table(r, doc.get("conflict", {}), "conflict")
    safety = _param_table(r, doc.get("safety", {}), "safety")
    passages = _param_table(r, doc.get("passages", {}), "passages")

    vehicles = _vehicles(r, doc, grid, margin)
    sitl = _sitl(r, doc, vehicles)
    bus = _bus(r, doc)
    obstacles = _obstacles(r, doc)

    mission = Mission(
        name=name, path=p, grid=grid, vehicles=vehicles, limits=limits, planner=planner,
        planner_margin_m=margin, local_planner=local, controller=controller, dwa=dwa,
        conflict=conflict, safety=safety, passages=passages,
        obstacles=obstacles, sitl=sitl, bus=bus,
        output_dir=(p.parent / out_dir) if out_dir else None, signing_key=signing_key,
        time_limit_s=time_limit_s, arrival_radius_m=arrival_radius_m,
        ready_timeout_s=ready_timeout_s, start_tolerance_m=start_tolerance_m,
        geo_origin=geo_origin,
    )
    _build_run_config(r, mission)
    return mission


def _build_run_config(r: _Reader, mission: Mission) -> None:
    """Build what ``swarm run`` builds from the mission, without opening a socket, so
    that a combination it would refuse is refused here (by check and run alike)."""
    controller_params(mission)  # DWA, conflict and controller parameters together
    try:
        _bus_config(mission)
    except (ConfigError, TypeError, ValueError) as exc:
        text = str(exc)
        culprit = next((k for k in ("credentials_file", "user", "connect", "listen", "mode")
                        if k in text or k.split("_")[0] in text), None)
        raise r.fail(text, "bus", culprit) from None
    if mission.all_fake:
        from sitl_fake import FakeSwarm, SitlConfigError

        try:
            FakeSwarm(n=len(mission.vehicles), autopilot=mission.sitl.autopilot,
                      speedup=mission.sitl.speedup, home=mission.sitl_home,
                      starts_ned=mission.sitl_starts_ned(),
                      signing_key=mission.sitl.signing_key or mission.signing_key,
                      faults={k: fc for k, v in enumerate(mission.vehicles)
                              for vid, fc in mission.sitl.faults if vid == v.vehicle_id})
        except (SitlConfigError, SwarmError) as exc:
            raise r.fail(f"the simulated vehicles cannot be set up: {exc}", "sitl") from None


def _bus_config(mission: Mission, connect: Sequence[str] = (), mode: str | None = None) -> Any:
    from links.busconfig import BusConfig, load_credentials

    b = mission.bus
    config = BusConfig(mission=mission.name, mode=mode or b.mode,  # type: ignore[arg-type]
                       connect=tuple(connect) or b.connect,
                       listen=b.listen or ("tcp/127.0.0.1:0",),
                       credentials_file=b.credentials_file, user=b.user,
                       access_control=b.access_control)
    if config.credentials_file is not None:
        load_credentials(config.credentials_file, config.user)  # reads the file only
    return config


def bus_config(mission: Mission, *, connect: Sequence[str] = (),
               mode: str | None = None) -> Any:
    """The `links.busconfig.BusConfig` ``swarm run`` opens for ``mission`` (``connect`` and
    ``mode`` are the ``--bus``/``--bus-mode`` overrides); MissionError when it is invalid.
    Nothing is opened: the credentials file, if any, is only read and checked."""
    try:
        return _bus_config(mission, connect, mode)
    except (ConfigError, TypeError, ValueError) as exc:
        raise MissionError(str(exc), path=str(mission.path), table="bus") from None


def _bus(r: _Reader, doc: Mapping[str, Any]) -> BusSpec:
    from links.busconfig import endpoint_problem

    bt = r.table(doc, "bus", BUS_KEYS)
    mode = r.string(bt, "mode", "bus", "peer", choices=("peer", "client"))
    endpoints = {key: tuple(_str_list(r, bt, key, "bus")) for key in ("connect", "listen")}
    for key, eps in endpoints.items():
        for ep in eps:
            problem = endpoint_problem(ep, listen=key == "listen")
            if problem:
                raise r.fail(problem, "bus", key)
    if mode == "client" and not endpoints["connect"]:
        raise r.fail("mode 'client' needs at least one connect endpoint (a zenoh router)",
                     "bus", "mode")
    creds = r.string(bt, "credentials_file", "bus", "") or None
    if creds is not None:
        creds = str(r.path.parent / creds)  # an absolute path stays as it is
    user = r.string(bt, "user", "bus", "", max_len=MAX_NAME) if "user" in bt else None
    if user is not None and creds is None:
        raise r.fail("needs a credentials_file (the user's password is read from it)",
                     "bus", "user")
    return BusSpec(mode=mode, connect=endpoints["connect"], listen=endpoints["listen"],
                   credentials_file=creds, user=user,
                   access_control=r.boolean(bt, "access_control", "bus", True))


def _sitl(r: _Reader, doc: Mapping[str, Any], vehicles: tuple[VehicleSpec, ...]) -> SitlSpec:
    st = r.table(doc, "sitl", SITL_KEYS)
    lat, lon, alt = _parts(r, st.get("home", list(SitlSpec.home)), "sitl", "home",
                           ("lat_deg", "lon_deg", "alt_m"))
    home = (lat, lon, alt)
    faults = _faults(r, st, vehicles)
    sitl_key = _signing_key(r, st, "sitl") if "signing_key" in st else None
    return SitlSpec(
        autopilot=r.string(st, "autopilot", "sitl", "px4", choices=("px4", "ardupilot")),
        speedup=r.number(st, "speedup", "sitl", 1.0),
        home=home,
        faults=faults,
        signing_key=sitl_key,
    )


def _signing_key(r: _Reader, t: Mapping[str, Any], table: str) -> bytes:
    hexkey = r.string(t, "signing_key", table)
    try:
        key = bytes.fromhex(hexkey)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise r.fail("must be 64 hex digits (a 32-byte MAVLink 2 signing key)", table,
                     "signing_key")
    return key


def _faults(r: _Reader, st: Mapping[str, Any],
            vehicles: tuple[VehicleSpec, ...]) -> tuple[tuple[int, Any], ...]:
    """[[sitl.faults]] tables: vehicle = id, then sitl_fake.FaultConfig fields."""
    from sitl_fake import FaultConfig

    raw = st.get("faults", [])
    if not isinstance(raw, list) or not all(isinstance(f, dict) for f in raw):
        raise r.fail("must be a list of tables (vehicle = id, loss_in, loss_out, latency_s, "
                     "cut = [t1, t2], mute_commands, no_gps)", "sitl", "faults")
    if raw and not all(v.connection == "fake" for v in vehicles):
        raise r.fail("faults are simulated by sitl_fake: they apply only when every vehicle "
                     "is connection = 'fake'", "sitl", "faults")
    ids = {v.vehicle_id for v in vehicles}
    out: list[tuple[int, Any]] = []
    for k, f in enumerate(raw):
        def bad(message: str, k: int = k) -> MissionError:
            return r.fail(f"fault {k + 1}: {message}", "sitl", "faults", index=k)

        unknown = sorted(set(f) - FAULT_KEYS)
        if unknown:
            raise bad(f"unknown field {_short(unknown[0])} (known: "
                      f"{', '.join(sorted(FAULT_KEYS))})")
        vid = f.get("vehicle")
        if isinstance(vid, bool) or not isinstance(vid, int) or vid not in ids:
            raise bad(f"'vehicle' must be the id of a vehicle of this mission "
                      f"({', '.join(str(i) for i in sorted(ids))}), got {_short(vid)}")
        if any(other == vid for other, _ in out):
            raise bad(f"vehicle {vid} already has a fault table; put its faults in one")
        kw: dict[str, Any] = {}
        for key in ("loss_in", "loss_out", "latency_s"):
            if key in f:
                problem = RANGES[f"sitl.faults.{key}"].problem(f[key])
                if problem:
                    raise bad(f"{key} {problem}")
                kw[key] = float(f[key])
        for key in ("mute_commands", "no_gps"):
            if key in f:
                if not isinstance(f[key], bool):
                    raise bad(f"{key} must be true or false, got {_short(f[key])}")
                kw[key] = f[key]
        if "cut" in f:
            cut = _numbers(f["cut"], 2, RANGES["sitl.faults.cut"])
            if cut is None or not cut[0] < cut[1]:
                raise bad(f"cut must be [t1_s, t2_s] with t1 < t2, each in "
                          f"{RANGES['sitl.faults.cut'].text()}; got {_short(f['cut'])}")
            kw["cut"] = (cut[0], cut[1])
        try:
            out.append((vid, FaultConfig(**kw)))
        except (TypeError, ValueError) as exc:
            raise bad(str(exc)) from None
    return tuple(out)


def _str_list(r: _Reader, t: Mapping[str, Any], key: str, table: str) -> list[str]:
    v = t.get(key, [])
    if (not isinstance(v, list) or not all(isinstance(s, str) and len(s) <= MAX_STRING
                                           for s in v)):
        raise r.fail("must be a list of strings", table, key)
    return v


_TYPE_CHECKS: dict[str, tuple[str, Any]] = {
    "str": ("a string", lambda v: isinstance(v, str)),
    "bool": ("true or false", lambda v: isinstance(v, bool)),
}


def _param_table(r: _Reader, t: Any, name: str) -> dict[str, Any]:
    """Validate a parameter table against its dataclass: known fields, each of its type
    and in its range (`RANGES`), and the dataclass's own checks."""
    if not isinstance(t, dict):
        raise r.fail(f"must be a table, got {type(t).__name__}", name)
    fields = param_fields(name)
    unknown = sorted(set(t) - set(fields))
    if unknown:
        raise r.fail(f"unknown parameter (known: {', '.join(sorted(fields))})", name,
                     unknown[0])
    for key, value in t.items():
        kind = str(fields[key].type)
        if kind in _TYPE_CHECKS:
            what, ok = _TYPE_CHECKS[kind]
            if not ok(value):
                raise r.fail(f"must be {what}, got {_short(value)}", name, key)
            if isinstance(value, str) and len(value) > MAX_STRING:
                raise r.fail(f"must be at most {MAX_STRING} characters", name, key)
            continue
        problem = RANGES.get(f"{name}.{key}", FALLBACK_RANGE).problem(value)
        if problem:
            raise r.fail(problem, name, key)
    try:
        params = _param_class(name)(**t)
    except (ConfigError, TypeError, ValueError, OverflowError) as exc:
        culprit = next((k for k in t if k in str(exc)), None)
        raise r.fail(str(exc), name, culprit) from None
    if name == "dwa":
        steps = params.horizon_s / params.predict_dt_s
        if steps > MAX_DWA_STEPS:
            raise r.fail(f"horizon_s / predict_dt_s is {steps:.0f} prediction steps, more "
                         f"than {MAX_DWA_STEPS}", name, "horizon_s" if "horizon_s" in t
                         else "predict_dt_s")
    return dict(t)


def _vehicles(r: _Reader, doc: Mapping[str, Any], grid: Grid,
              margin_m: float) -> tuple[VehicleSpec, ...]:
    raw = doc.get("vehicles")
    if not isinstance(raw, list) or not raw:
        raise r.fail("the mission needs at least one [[vehicles]] table", "vehicles")
    if len(raw) > 254:
        raise r.fail(f"at most 254 vehicles (MAVLink system IDs), got {len(raw)}", "vehicles")
    out: list[VehicleSpec] = []
    seen_ids: dict[int, int] = {}
    seen_conn: dict[str, int] = {}  # endpoint -> first vehicle index
    inflated_by: dict[float, Grid] = {}
    for k, v in enumerate(raw):
        label = f"[[vehicles]] #{k + 1}"
        if not isinstance(v, dict):
            raise r.fail("must be a table", "vehicles", index=k, label=label)
        unknown = sorted(set(v) - VEHICLE_KEYS)
        if unknown:
            raise r.fail(f"unknown field (known: {', '.join(sorted(VEHICLE_KEYS))})",
                         "vehicles", unknown[0], k, label)
        vid = v.get("id")
        if isinstance(vid, bool) or not isinstance(vid, int) or not 1 <= vid <= 254:
            raise r.fail(f"must be a whole number 1..254 (the MAVLink system ID), got "
                         f"{_short(vid)}", "vehicles", "id", k, label)
        if vid in seen_ids:
            raise r.fail(f"duplicate vehicle id {vid} (also vehicle #{seen_ids[vid] + 1})",
                         "vehicles", "id", k, label)
        seen_ids[vid] = k
        conn = r.string(v, "connection", "vehicles", "fake", index=k, label=label)
        if conn != "fake":
            port, problem = _url_endpoint(conn)
            if problem:
                raise r.fail(problem, "vehicles", "connection", k, label)
            other = seen_conn.get(port)
            if other is not None and raw[other].get("connection") != conn:
                raise r.fail(f"port {port} is already used by vehicle #{other + 1} with another "
                             "URL; vehicles sharing a link must use the same URL",
                             "vehicles", "connection", k, label)
            seen_conn.setdefault(port, k)
        if out and (conn == "fake") != (out[0].connection == "fake"):
            raise r.fail("mixing 'fake' and real vehicle connections is not supported; make "
                         "them all fake or all real", "vehicles", "connection", k, label)
        if isinstance(v.get("start"), str) and v["start"] != CURRENT:
            raise r.fail(f'must be [x, y] in metres or "{CURRENT}", got {_short(v["start"])}',
                         "vehicles", "start", k, label)
        start = (None if v.get("start") == CURRENT
                 else r.point(v, "start", "vehicles", index=k, label=label))
        goal = r.point(v, "goal", "vehicles", index=k, label=label)
        assert goal is not None
        radius = r.number(v, "radius_m", "vehicles", 0.5, index=k, label=label)
        alt = r.number(v, "altitude_m", "vehicles", 5.0, index=k, label=label)
        prio = int(r.number(v, "priority", "vehicles", 0, index=k, label=label))
        if 2 * radius > min(grid.size_m):
            raise r.fail(f"a vehicle of radius {radius:g} m does not fit in the "
                         f"{grid.size_m[0]:g} x {grid.size_m[1]:g} m map", "vehicles",
                         "radius_m", k, label)
        span = (radius + margin_m) / grid.resolution_m
        if span > MAX_INFLATION_CELLS:
            raise r.fail(f"radius_m + [planner] margin_m = {radius + margin_m:g} m spans "
                         f"{span:.0f} cells of {grid.resolution_m:g} m, more than "
                         f"{MAX_INFLATION_CELLS}; use a coarser [map] resolution_m",
                         "vehicles", "radius_m", k, label)
        key = round(radius + margin_m, 9)
        if key not in inflated_by:
            inflated_by[key] = grid.inflated(radius + margin_m)
        inflated = inflated_by[key]
        for which, pt in (("start", start), ("goal", goal)):
            if pt is None:  # "current": checked once the vehicle reports (gcs.preflight)
                continue
            problem = placement_problem(grid, inflated, pt, radius + margin_m)
            if problem:
                raise r.fail(f"point {pt[0]:g},{pt[1]:g} m {problem}", "vehicles", which,
                             k, label)
            for j, o in enumerate(out):
                other_pt = o.start_m if which == "start" else o.goal_m
                if other_pt is None:
                    continue
                gap = math.dist(pt, other_pt)
                if gap < radius + o.radius_m:
                    raise r.fail(f"point {pt[0]:g},{pt[1]:g} m is {gap:g} m from vehicle "
                                 f"#{j + 1}'s {which}, closer than their radii "
                                 f"({radius + o.radius_m:g} m)", "vehicles", which, k, label)
        out.append(VehicleSpec(vid, conn, start, goal, alt, radius, prio))
    return tuple(out)


CURRENT = "current"
"""``start = "current"``: fly from where the vehicle reports itself (see `gcs.preflight`)."""


def placement_problem(grid: Grid, inflated: Grid, point_m: tuple[float, float],
                      clearance_m: float) -> str | None:
    """Why a vehicle's disc cannot stand at ``point_m`` ("is outside the 20 x 10 m map",
    "is inside an obstacle", "is closer than ..."), or None: the check every start and
    goal gets, on ``inflated`` = ``grid`` inflated by ``clearance_m``."""
    cell = grid.world_to_cell(point_m)
    if not grid.in_bounds(cell):
        return f"is outside the {grid.size_m[0]:g} x {grid.size_m[1]:g} m map"
    if not grid.is_free(cell):
        return "is inside an obstacle"
    if not inflated.is_free(cell):
        return f"is closer than radius_m + margin ({clearance_m:g} m) to an obstacle"
    return None


_URL_NET = re.compile(r"(udpout|udpin|udp|tcp):(.*):(\d+)")
_URL_SERIAL = re.compile(r"(?:serial:)?(/dev/[^:,\s]+|COM\d+)(?:[:,](\d+))?", re.IGNORECASE)
_URL_HOST = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?|[0-9A-Fa-f:.]*:[0-9A-Fa-f:.]*")


def _url_endpoint(url: str) -> tuple[str, str | None]:
    """The endpoint a vehicle URL binds or reaches ("udp:14550", "tcp:5760",
    "/dev/ttyACM0") and None, or ("", why the URL is not one ``swarm run`` can open)."""
    usage = (f"{_short(url)} is not a connection URL; use 'fake', 'udpout:HOST:PORT', "
             "'udpin:HOST:PORT', 'tcp:HOST:PORT' or '/dev/DEVICE:BAUD'")
    m = _URL_NET.fullmatch(url)
    if m:
        scheme, host, port_text = m.groups()
        if not (host == "" and scheme in ("udpin", "udp")) and not _URL_HOST.fullmatch(host):
            return "", f"{usage} (bad host {_short(host)})"
        problem = RANGES["vehicles.connection.port"].problem(int(port_text))
        if problem:
            return "", f"{_short(url)}: port {problem}"
        return f"{'tcp' if scheme == 'tcp' else 'udp'}:{int(port_text)}", None
    m = _URL_SERIAL.fullmatch(url)
    if m:
        if m.group(2) is not None:
            problem = RANGES["vehicles.connection.baud"].problem(int(m.group(2)))
            if problem:
                return "", f"{_short(url)}: baud rate {problem}"
        return m.group(1), None
    return "", usage


def _obstacles(r: _Reader, doc: Mapping[str, Any]) -> tuple[ObstacleSpec, ...]:
    raw = doc.get("obstacles", [])
    if not isinstance(raw, list):
        raise r.fail("must be a list of [[obstacles]] tables", "obstacles")
    out = []
    for k, o in enumerate(raw):
        label = f"[[obstacles]] #{k + 1}"
        if not isinstance(o, dict):
            raise r.fail("must be a table", "obstacles", index=k, label=label)
        unknown = sorted(set(o) - OBSTACLE_KEYS)
        if unknown:
            raise r.fail(f"unknown field (known: {', '.join(sorted(OBSTACLE_KEYS))})",
                         "obstacles", unknown[0], k, label)
        oid = o.get("id", f"obstacle{k + 1}")
        if isinstance(oid, int) and not isinstance(oid, bool):
            oid = str(oid)
        oid = r.string({"id": oid}, "id", "obstacles", index=k, label=label, max_len=MAX_NAME)
        start = r.point(o, "start", "obstacles", index=k, label=label)
        assert start is not None
        vel = r.point(o, "velocity_m_s", "obstacles", index=k, label=label, required=False)
        wps_raw = o.get("waypoints", [])
        if not isinstance(wps_raw, list) or len(wps_raw) > MAX_POLYGON_POINTS:
            raise r.fail(f"must be a list of at most {MAX_POLYGON_POINTS} [x, y]", "obstacles",
                         "waypoints", k, label)
        wps = []
        for w in wps_raw:
            xy = _numbers(w, 2, RANGES["obstacles.waypoints"])
            if xy is None:
                raise r.fail(f"must be a list of [x, y] in {RANGES['obstacles.waypoints'].text()}"
                             f", got {_short(w)}", "obstacles", "waypoints", k, label)
            wps.append((xy[0], xy[1]))
        speed = r.number(o, "speed_m_s", "obstacles", 0.0, index=k, label=label)
        if wps and speed <= 0:
            raise r.fail("a scripted obstacle (waypoints) needs speed_m_s > 0", "obstacles",
                         "speed_m_s", k, label)
        out.append(ObstacleSpec(
            obstacle_id=oid, start_m=start, velocity_m_s=vel or (0.0, 0.0),
            radius_m=r.number(o, "radius_m", "obstacles", 0.5, index=k, label=label),
            waypoints_m=tuple(wps), speed_m_s=speed,
            loop=r.boolean(o, "loop", "obstacles", False, index=k, label=label),
        ))
    return tuple(out)
