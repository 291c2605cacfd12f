"""What a mission is, once read: the typed specs (`Mission`, `VehicleSpec`, ...), the
range of every number a mission may set (`RANGES`), and what a mission builds (the
controller's parameters, the state bus's configuration, where a vehicle may stand).

The file format and its reading are `gcs.mission` and `gcs.mission_reader`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

from planner.errors import ConfigError, SwarmError
from planner.types import Cell, Grid

MAX_STRING = 4096
"""Longest string field (names, paths, URLs) a mission may hold."""
MAX_NAME = 64
"""Longest mission name and obstacle id (they are zenoh key chunks and report keys)."""
MAX_INFLATION_CELLS = 50
"""Largest ``(radius_m + margin_m) / resolution_m``: the inflation kernel's half-width."""
MAX_DWA_STEPS = 1000
"""Largest number of DWA prediction steps (horizon_s / predict_dt_s)."""
MAX_POLYGON_POINTS = 10_000


def one_line(text: str, limit: int | None = None) -> str:
    """``text`` with every non-printable character escaped (an error is one line)."""
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    if limit is not None and len(out) > limit:
        out = out[: limit - 3] + "..."
    return out


def short_value(value: Any) -> str:
    """A value for an error message: its repr, at most 40 characters."""
    return one_line(repr(value), 40)


class MissionError(SwarmError):
    """A mission file is invalid; the message names file, line, table and field."""

    def __init__(self, message: str, *, path: str, line: int | None = None,
                 table: str | None = None, field_name: str | None = None) -> None:
        where = f"{one_line(path)}:{line}: " if line else f"{one_line(path)}: "
        what = ""
        if table:
            t = one_line(table, 60)
            what = f"[{t}] " if not t.startswith("[") else f"{t} "
        if field_name:
            what += f"field '{one_line(field_name, 60)}': "
        super().__init__(f"{where}{what}{one_line(message)}")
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
            return f"must be a number, got {short_value(value)}"
        if self.integer and not isinstance(value, int):
            return f"must be a whole number in {self.text()}, got {short_value(value)}"
        if not self.admits(value):  # NaN and +-inf fail here too
            return f"must be in {self.text()}, got {short_value(value)}"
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
    "vehicles.max_speed_m_s": Bound(0.01, 50, "m/s"),
    "vehicles.max_accel_m_s2": Bound(0.01, 50, "m/s^2"),
    "vehicles.max_climb_m_s": Bound(0.01, 20, "m/s"),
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
    "local_planner.lag_deadband_m_s": _nonneg(10, "m/s"),
    "local_planner.unstick_after_s": _nonneg(60, "s"),
    "local_planner.unstick_speed_factor": _pos(1),
    "local_planner.make_way_m": _nonneg(50, "m"),
    "local_planner.landing_m": _nonneg(50, "m"),
    "local_planner.detour_after_s": Bound(0.1, 3600, "s"),
    "local_planner.unloop_s": Bound(0.1, 3600, "s"),
    "local_planner.around_hovering_m": _nonneg(1000, "m"),
    "local_planner.around_detour_m": _nonneg(1000, "m"),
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
    "safety.jitter_sigmas": _nonneg(10, ""),
    "passages.pass_width_m": _nonneg(50, "m"),
    "passages.pass_slack_m": _nonneg(50, "m"),
    "passages.two_way_slack_m": _nonneg(50, "m"),
    "passages.two_way_length_m": _nonneg(1000, "m"),
    "passages.sample_m": Bound(0.05, 1, "m"),
    "passages.approach_m": _nonneg(200, "m"),
    "passages.approach_speed_m_s": _pos(50, "m/s"),
    "passages.slot_spacing_m": _nonneg(10, "m"),
    "passages.turn_s": _nonneg(60, "s"),
    "passages.max_wait_s": _nonneg(3600, "s"),
    "passages.lane_before_m": _nonneg(50, "m"),
    "passages.exit_lane_m": _nonneg(50, "m"),
    "passages.lane_clear_m": _nonneg(10, "m"),
    "passages.corner_speed_m_s": _pos(50, "m/s"),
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
    max_speed_m_s: float | None = None
    """The vehicle's own flight limits, at most the fleet's [limits] (None: those)."""
    max_accel_m_s2: float | None = None
    max_climb_m_s: float | None = None

    def own_limits(self) -> dict[str, float | None]:
        """Its own limits as `gcs.controller.VehicleSpec` takes them (None: the fleet's)."""
        return {"max_speed_m_s": self.max_speed_m_s, "max_accel_m_s2": self.max_accel_m_s2,
                "max_climb_m_s": self.max_climb_m_s}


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


LOCAL_PLANNERS = {"dwa": "conflict", "dwa-jps": "dwa-jps", "dwa-jps-coop": "dwa-jps-coop"}
LIMITS_TO_DWA = {"max_speed_m_s": "max_speed_m_s", "max_accel_m_s2": "max_accel_m_s2",
                 "max_yaw_rate_rad_s": "max_yaw_rate_rad_s",
                 "max_climb_m_s": "max_climb_rate_m_s"}
# [table] -> (module, dataclass, fields the table may not set)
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


def build_bus_config(mission: Mission, connect: Sequence[str] = (),
                     mode: str | None = None) -> Any:
    """The `links.busconfig.BusConfig` of a mission; ConfigError (or TypeError,
    ValueError) when it is invalid (`bus_config` says it as a MissionError)."""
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
        return build_bus_config(mission, connect, mode)
    except (ConfigError, TypeError, ValueError) as exc:
        raise MissionError(str(exc), path=str(mission.path), table="bus") from None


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
    # the route may start with the segment from the point to its cell's centre
    x_m, y_m = point_m[0] - grid.origin_m[0], point_m[1] - grid.origin_m[1]
    to_edge_m = min(x_m, y_m, grid.size_m[0] - x_m, grid.size_m[1] - y_m)
    if to_edge_m < clearance_m - 1e-9:
        return (f"is closer than radius_m + margin ({clearance_m:g} m) to the map's edge "
                f"({to_edge_m:.3g} m; the map is the geofence)")
    if not (inflated.is_free(cell) and inflated.segment_clear_m(point_m, grid.cell_to_world(cell))):
        return f"is closer than radius_m + margin ({clearance_m:g} m) to an obstacle"
    return None


