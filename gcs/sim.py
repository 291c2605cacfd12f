"""In-process kinematic swarm simulation: ``swarm sim SCENARIO.toml [--png] [--gif]``.

The very same :class:`gcs.controller.SwarmController` that ``swarm run`` uses is fed
by a kinematic multicopter model instead of MAVLink telemetry: each vehicle's
horizontal and vertical velocity follow the setpoint with a first-order response
(time constant ``velocity_tau_s``) limited to ``max_accel_m_s2``; yaw follows the
commanded yaw. Vehicles exchange states and intents through a real state bus
(:class:`links.statebus.MemoryStateBus` on the simulation's virtual clock by default,
or any bus passed in, e.g. a ``ZenohStateBus``). Time is virtual, so a run is as fast
as the computer allows.

Metrics come from ground truth, never from what the controller believed: arrival (the
true position within the goal tolerance, widened by three standard deviations of the
perception noise, since no controller can do better than its sensor), separation
violations (pairs closer than ``r1 + r2``), minimum separation, static, moving-obstacle
and geofence contacts (all four counted as events by
:class:`gcs.safety_monitor.SafetyMonitor`, each with its first time and vehicles),
deadlocks (the true position makes no progress along the vehicle's current route for
``deadlock_time_s``), makespan (the last true arrival), path lengths against planned
lengths (summed over the vehicles that arrived; those that did not are summed apart),
the global planner's expanded nodes per vehicle (every route it flew: the first and
each replan), tracking error and compute time per control tick.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gcs.controller import Bus, ControllerParams, SwarmController, VehicleSpec
from gcs.controller_types import publish_all
from gcs.mission import ObstacleSpec
from gcs.mission_model import placement_problem
from gcs.obstacles import ObstacleTrack, obstacles_at
from gcs.routes import exact_ends, widest_route
from gcs.safety_monitor import (  # noqa: F401  (edge_distance_m, static_clearance_m: API)
    CounterSummary,
    SafetyMonitor,
    edge_distance_m,
    static_clearance_m,
)
from gcs.table_store import DiskTableStore
from links.clock import ManualClock
from planner.errors import ConfigError, GoalOccupied, StartOccupied
from planner.motion import theta_to_yaw_ned
from planner.tracking import track_routes
from planner.types import DynamicObstacle, GlobalPlanner, Grid, Path, VehicleState, path_length

if TYPE_CHECKING:
    from gcs.plot import FleetTrack

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimVehicle:
    vehicle_id: int
    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]
    altitude_m: float = 2.0
    radius_m: float = 0.5
    max_speed_m_s: float | None = None  # its own limits (None: the fleet's, the DWA's)
    max_accel_m_s2: float | None = None
    max_climb_m_s: float | None = None


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything a simulation run needs (built from a mission file or in code)."""

    name: str
    grid: Grid
    vehicles: tuple[SimVehicle, ...]
    controller: ControllerParams = field(default_factory=ControllerParams)
    obstacles: tuple[ObstacleSpec, ...] = ()
    planner: str = "jps"
    time_limit_s: float = 120.0
    physics_dt_s: float = 0.05
    velocity_tau_s: float = 0.25
    max_accel_m_s2: float = 3.0
    deadlock_time_s: float = 10.0
    route_margin_m: float = 0.1
    route_clearance_m: float | None = None
    """What a route keeps from the walls beyond the radius where the map leaves room
    (:func:`plan_routes`); None: the shield's margin."""
    position_noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    bus_loss: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise ConfigError(f"scenario {self.name!r} has no vehicles")
        ids = [v.vehicle_id for v in self.vehicles]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"scenario {self.name!r}: duplicate vehicle ids")
        for name in ("time_limit_s", "physics_dt_s", "velocity_tau_s", "max_accel_m_s2",
                     "deadlock_time_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"scenario {self.name!r}: {name} must be > 0")
        if self.route_clearance_m is not None and not 0 <= self.route_clearance_m <= 5:
            raise ConfigError(f"scenario {self.name!r}: route_clearance_m must be in [0, 5]")
        if not (self.position_noise_m >= 0 and self.velocity_noise_m_s >= 0):
            raise ConfigError(f"scenario {self.name!r}: noise must be >= 0")
        if not 0.0 <= self.bus_loss < 1.0:
            raise ConfigError(f"scenario {self.name!r}: bus_loss must be in [0, 1)")
        ratio = self.controller.dwa.control_dt_s / self.physics_dt_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ConfigError("control_dt_s must be a whole multiple of physics_dt_s")

    def with_mode(self, mode: str) -> Scenario:
        """The same scenario under another controller mode (``conflict`` / ``dwa-jps``)."""
        from dataclasses import replace
        return replace(self, controller=replace(self.controller, mode=mode))


@dataclass
class SimResult:
    """Ground-truth outcome of one run (see the module docstring for each metric)."""

    name: str
    mode: str
    n_vehicles: int
    arrived: dict[int, bool]
    arrival_time_s: dict[int, float | None]
    violation_pairs: list[tuple[int, int]]
    min_separation_m: float
    obstacle_contacts: int
    static_contacts: int
    geofence_exits: int
    deadlocked: list[int]
    makespan_s: float | None
    path_length_m: dict[int, float]
    planned_length_m: dict[int, float]
    replans: int
    no_admissible_ticks: int
    tick_ms: list[float]
    duration_s: float
    wall_s: float
    times_s: NDArray[np.float64]
    positions: NDArray[np.float64]  # T x N x 3 (map x, map y, altitude)
    obstacle_positions: NDArray[np.float64]  # T x M x 2
    tracking_error: NDArray[np.float64]  # T x N x 3 (x, y, z)
    routes: dict[int, NDArray[np.float64]]
    vehicle_ids: list[int]
    expanded_nodes: dict[int, int] = field(default_factory=dict)  # every route flown
    perception: dict[str, Any] = field(default_factory=dict)  # gcs.perception counters
    safety: dict[str, CounterSummary] = field(default_factory=dict)  # by kind

    @property
    def arrival_rate(self) -> float:
        return sum(self.arrived.values()) / max(1, len(self.arrived))

    @property
    def violations(self) -> int:
        """Separation violation events (a pair entering r1 + r2; again after leaving)."""
        c = self.safety.get("separation")
        return c.count if c is not None else len(self.violation_pairs)

    @property
    def ok(self) -> bool:
        """All arrived, no separation violation, contact (with a building or a moving
        obstacle) or geofence exit (what ``swarm sim`` exits 0 on)."""
        return (self.arrival_rate == 1.0 and self.violations == 0
                and self.static_contacts == 0 and self.obstacle_contacts == 0
                and self.geofence_exits == 0)

    @property
    def sum_path_length_m(self) -> float:
        """Flown path lengths summed over the vehicles that arrived."""
        return float(sum(v for k, v in self.path_length_m.items() if self.arrived[k]))

    @property
    def unarrived_path_length_m(self) -> float:
        """What the vehicles that did not arrive flew, summed apart."""
        return float(sum(v for k, v in self.path_length_m.items() if not self.arrived[k]))

    @property
    def length_ratio(self) -> float:
        """Flown over planned length, over the vehicles that arrived."""
        planned = sum(v for k, v in self.planned_length_m.items() if self.arrived[k])
        return self.sum_path_length_m / planned if planned > 0 else math.nan

    @property
    def tick_ms_median(self) -> float:
        return float(np.median(self.tick_ms)) if self.tick_ms else math.nan

    def summary(self) -> dict[str, Any]:
        """The scalar metrics, JSON-ready."""
        return {
            "scenario": self.name, "mode": self.mode, "vehicles": self.n_vehicles,
            "arrival_rate": round(self.arrival_rate, 4), "violations": self.violations,
            "min_separation_m": round(self.min_separation_m, 3),
            "obstacle_contacts": self.obstacle_contacts,
            "static_contacts": self.static_contacts, "geofence_exits": self.geofence_exits,
            "deadlocked": len(self.deadlocked),
            "makespan_s": None if self.makespan_s is None else round(self.makespan_s, 2),
            "sum_path_length_m": round(self.sum_path_length_m, 2),
            "unarrived_path_length_m": round(self.unarrived_path_length_m, 2),
            "length_ratio": round(self.length_ratio, 4), "replans": self.replans,
            "no_admissible_ticks": self.no_admissible_ticks,
            "tick_ms_median": round(self.tick_ms_median, 3),
            "sim_time_s": round(self.duration_s, 2), "wall_s": round(self.wall_s, 2),
            "neighbours_dropped": self.perception.get("dropped_total", 0),
            "own_states_ignored": self.perception.get("own_ignored_total", 0),
            "safety": {k: c.to_json() for k, c in self.safety.items()},
        }


# --------------------------------------------------------------------------- planning

def make_global_planner(name: str, table_store: DiskTableStore | None = None) -> GlobalPlanner:
    """The global planner registered as ``name`` (``jps-los``, ``jps``, ``astar``), keeping
    its per-map tables in ``table_store`` when given."""
    from gcs.table_store import planner_with_tables

    return planner_with_tables(name, table_store)


def plan_routes(scenario: Scenario, planner: GlobalPlanner | None = None
                ) -> tuple[dict[int, Path], GlobalPlanner, Grid]:
    """Global routes on the map inflated by the largest radius plus the route margin;
    each route runs from the exact start to the exact goal. Where the map leaves room, a
    route keeps ``route_clearance_m`` (by default the shield's margin) instead when that
    is larger, as ``swarm run``'s (:func:`gcs.routes.widest_route`)."""
    planner = planner if planner is not None else make_global_planner(scenario.planner)
    r_max = max(v.radius_m for v in scenario.vehicles)
    r = r_max + scenario.route_margin_m
    plan_grid = scenario.grid.inflated(r)
    r_wide = r_max + (scenario.route_clearance_m if scenario.route_clearance_m is not None
                      else scenario.controller.safety.margin_m)
    wide = scenario.grid.inflated(r_wide) if r_wide > r else None
    routes: dict[int, Path] = {}
    for v in scenario.vehicles:
        # a disc that already touches a building, or whose way to its cell's centre does,
        # has no safe route: refused, as a mission file's start or goal would be
        for point, what, error in ((v.start_xy_m, "start", StartOccupied),
                                   (v.goal_xy_m, "goal", GoalOccupied)):
            problem = placement_problem(scenario.grid, plan_grid, point, r)
            if problem:
                raise error(f"vehicle {v.vehicle_id}'s {what} ({point[0]:g}, {point[1]:g}) "
                            f"{problem}")
        grids = [plan_grid]
        if wide is not None and not any(placement_problem(scenario.grid, wide, point, r_wide)
                                        for point in (v.start_xy_m, v.goal_xy_m)):
            grids.insert(0, wide)
        path, grid = widest_route(planner, grids, v.start_xy_m, v.goal_xy_m)
        wp = exact_ends(grid, np.asarray(path.waypoints_m, dtype=float)[:, :2],
                        v.start_xy_m, v.goal_xy_m)
        routes[v.vehicle_id] = Path(wp, path.expanded_nodes, path.planning_time_s,
                                    path.algorithm)
    return routes, planner, plan_grid


# --------------------------------------------------------------------------- physics

class _Obstacles:
    """Ground-truth motion of the scenario's moving obstacles (the same closed-form
    tracks :mod:`gcs.obstacles` gives ``swarm run``)."""

    def __init__(self, specs: Sequence[ObstacleSpec]) -> None:
        self.tracks = [ObstacleTrack(s) for s in specs]
        self.pos = np.zeros((len(specs), 2))
        self.at(0.0)

    def at(self, time_s: float) -> list[DynamicObstacle]:
        obs = obstacles_at(self.tracks, time_s)
        for k, o in enumerate(obs):
            self.pos[k] = o.position_m
        return obs


class LossyBus:
    """A bus that loses a fraction of the published messages (the receivers then see an
    older state, and after the lease none): radio loss for the simulator."""

    def __init__(self, bus: Bus, loss: float, rng: np.random.Generator) -> None:
        self.bus, self.loss, self.rng = bus, loss, rng

    def publish(self, state: VehicleState, intent: Any = None) -> None:
        self.publish_many(((state, intent),))

    def publish_many(self, items: Iterable[tuple[VehicleState, Any]]) -> None:
        publish_all(self.bus, [item for item in items if self.rng.random() >= self.loss])

    def neighbours(self, own_id: int) -> list[Any]:
        return self.bus.neighbours(own_id)

    def close(self) -> None:
        close = getattr(self.bus, "close", None)
        if callable(close):
            close()


def _project(route: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Closest point of a polyline to ``p``."""
    a, b = route[:-1], route[1:]
    if len(a) == 0:
        return route[0]
    e = b - a
    ll = np.maximum(np.sum(e * e, axis=1), 1e-12)
    t = np.clip(np.sum((p - a) * e, axis=1) / ll, 0.0, 1.0)
    q = a + t[:, None] * e
    return q[int(np.argmin(np.hypot(*(q - p).T)))]


def simulate(scenario: Scenario, bus: Bus | None = None, record_every: int = 1,
             routes: dict[int, Path] | None = None, sense_obstacles: bool = True,
             table_store: DiskTableStore | None = None) -> SimResult:
    """Run ``scenario`` to arrival or its time limit and measure it from ground truth.

    ``sense_obstacles=False`` hides the moving obstacles from the controller (they still
    move and count), to show that a scenario's obstacles really are in the way.
    ``table_store`` keeps the global planner's per-map tables (`gcs.table_store`)."""
    wall0 = time.perf_counter()
    params = scenario.controller
    dwa = params.dwa
    planned, planner, plan_grid = plan_routes(
        scenario, make_global_planner(scenario.planner, table_store))
    if routes is not None:
        planned = routes
    clock = ManualClock(0.0)
    own_bus = bus is None
    if bus is None:
        from links.statebus import MemoryStateBus
        bus = MemoryStateBus(clock, lease_s=1.0)
    if scenario.bus_loss > 0:
        bus = LossyBus(bus, scenario.bus_loss, np.random.default_rng(scenario.seed + 1))
    specs = [VehicleSpec(v.vehicle_id, v.goal_xy_m, v.altitude_m, v.radius_m, v.max_speed_m_s,
                         v.max_accel_m_s2, v.max_climb_m_s) for v in scenario.vehicles]
    from gcs.perception import NeighbourGate  # what the controller may believe

    gate = NeighbourGate.for_fleet(
        bus, scenario.grid, {v.vehicle_id: (v.radius_m, v.altitude_m) for v in scenario.vehicles},
        dwa.max_speed_m_s, clock)
    ctl = SwarmController(scenario.grid, planned, specs, params, gate, planner=planner,
                          plan_grid=plan_grid)
    ids = [v.vehicle_id for v in scenario.vehicles]
    n = len(ids)
    pos = np.array([[*v.start_xy_m, v.altitude_m] for v in scenario.vehicles], dtype=float)
    vel = np.zeros((n, 3))
    yaw = np.zeros(n)
    for k, v in enumerate(scenario.vehicles):
        wp = planned[v.vehicle_id].waypoints_m
        d = wp[1] - wp[0] if len(wp) > 1 else np.array([1.0, 0.0])
        yaw[k] = theta_to_yaw_ned(math.atan2(d[1], d[0]))
    yaw_rate = np.zeros(n)
    radius = np.array([v.radius_m for v in scenario.vehicles])
    obst = _Obstacles(scenario.obstacles)
    obst_r = np.array([o.radius_m for o in scenario.obstacles])
    # ground truth: every physics step's true positions, counted as contact events
    monitor = SafetyMonitor(scenario.grid, ids, radius, obst_r,
                            [o.obstacle_id for o in scenario.obstacles])
    rng = np.random.default_rng(scenario.seed)
    substeps = int(round(dwa.control_dt_s / scenario.physics_dt_s))
    dt = scenario.physics_dt_s
    tau = scenario.velocity_tau_s
    path_len = np.zeros(n)
    best_remaining = np.full(n, math.inf)
    last_progress = np.zeros(n)
    longest_stall = np.zeros(n)
    goals = np.array([v.goal_xy_m for v in scenario.vehicles], dtype=float)
    arrive_tol = dwa.goal_tolerance_m + 3.0 * scenario.position_noise_m + 1e-9
    true_arrival: list[float | None] = [None] * n
    truth_segment = np.zeros(n, dtype=np.int64)
    truth_route: list[Path | None] = [None] * n
    expanded = [int(planned[vid].expanded_nodes) for vid in ids]
    times: list[float] = []
    traj: list[NDArray[np.float64]] = []
    obs_traj: list[NDArray[np.float64]] = []
    track_err: list[NDArray[np.float64]] = []
    t = 0.0
    tick = 0
    setpoints: dict[int, Any] = {}
    try:
        while t < scenario.time_limit_s - 1e-9:
            states: dict[int, VehicleState] = {}
            for k, vid in enumerate(ids):
                px, py = pos[k, 0], pos[k, 1]
                vx, vy = vel[k, 0], vel[k, 1]
                if scenario.position_noise_m > 0:
                    px += rng.normal(0.0, scenario.position_noise_m)
                    py += rng.normal(0.0, scenario.position_noise_m)
                if scenario.velocity_noise_m_s > 0:
                    vx += rng.normal(0.0, scenario.velocity_noise_m_s)
                    vy += rng.normal(0.0, scenario.velocity_noise_m_s)
                states[vid] = VehicleState(
                    vehicle_id=vid, time_s=t, position_ned_m=(py, px, -pos[k, 2]),
                    velocity_ned_m_s=(vy, vx, -vel[k, 2]), yaw_rad=float(yaw[k]),
                    yaw_rate_rad_s=float(yaw_rate[k]), armed=True, mode="SIM", landed=False)
            seen_obstacles = obst.at(t)
            setpoints = ctl.tick(states, t, seen_obstacles if sense_obstacles else [])
            if tick % record_every == 0:
                times.append(t)
                traj.append(pos.copy())
                obs_traj.append(obst.pos.copy())
                err = np.zeros((n, 3))
                for k, vid in enumerate(ids):
                    q = _project(np.asarray(ctl.status[vid].route.waypoints_m)[:, :2],
                                 pos[k, :2])
                    err[k, :2] = pos[k, :2] - q
                    err[k, 2] = pos[k, 2] - scenario.vehicles[k].altitude_m
                track_err.append(err)
            # deadlock bookkeeping: true progress along each vehicle's current route
            # (a replan is not progress: the new route's remaining length becomes the
            # mark to beat, the clock keeps running)
            routes_now = [ctl.status[v].route for v in ids]
            replanned = np.zeros(n, dtype=bool)
            for k in range(n):
                if routes_now[k] is not truth_route[k]:
                    if truth_route[k] is not None:  # a replan: its search counts too
                        expanded[k] += int(routes_now[k].expanded_nodes)
                    truth_route[k], truth_segment[k] = routes_now[k], 0
                    replanned[k] = True
            track = track_routes([r.waypoints_m for r in routes_now], truth_segment,
                                 pos[:, 0], pos[:, 1], dwa.lookahead_m)
            truth_segment[:] = track[:, 2].astype(np.int64)
            for k in range(n):
                if true_arrival[k] is not None:
                    last_progress[k] = t
                    continue
                rem = float(track[k, 3])
                if replanned[k] and math.isfinite(best_remaining[k]):
                    best_remaining[k] = rem
                elif rem < best_remaining[k] - 0.3:
                    best_remaining[k] = rem
                    last_progress[k] = t
                longest_stall[k] = max(longest_stall[k], t - last_progress[k])
            if ctl.all_arrived:
                break
            cmd = np.zeros((n, 3))
            for k, vid in enumerate(ids):
                sp = setpoints.get(vid)
                if sp is not None:
                    vn, ve, vd = sp.velocity_ned_m_s
                    cmd[k] = (ve, vn, -vd)
                    if sp.yaw_rad is not None:
                        yaw_rate[k] = 0.0
                        yaw[k] = sp.yaw_rad
                    elif sp.yaw_rate_rad_s is not None:
                        yaw_rate[k] = sp.yaw_rate_rad_s
            for _ in range(substeps):
                acc = (cmd - vel) / tau
                a_xy = np.hypot(acc[:, 0], acc[:, 1])
                scale = np.minimum(1.0, scenario.max_accel_m_s2 / np.maximum(a_xy, 1e-12))
                acc[:, :2] *= scale[:, None]
                acc[:, 2] = np.clip(acc[:, 2], -scenario.max_accel_m_s2,
                                    scenario.max_accel_m_s2)
                vel += acc * dt
                step = vel * dt
                pos += step
                yaw += yaw_rate * dt
                arrived_mask = np.array([a is not None for a in true_arrival])
                path_len += np.where(arrived_mask, 0.0, np.hypot(step[:, 0], step[:, 1]))
                t += dt
                at_goal = np.hypot(pos[:, 0] - goals[:, 0], pos[:, 1] - goals[:, 1]) \
                    <= arrive_tol
                for reached in np.nonzero(at_goal & ~arrived_mask)[0].tolist():
                    true_arrival[reached] = round(t, 9)
                obst.at(t)
                monitor.step(t, pos, obst.pos)
            clock.advance(substeps * dt)
            tick += 1
    finally:
        if own_bus and hasattr(bus, "close"):
            bus.close()
    arrival = {vid: true_arrival[k] for k, vid in enumerate(ids)}
    arrived = {vid: true_arrival[k] is not None for k, vid in enumerate(ids)}
    makespan = max((a for a in arrival.values() if a is not None), default=None) \
        if all(arrived.values()) else None
    deadlocked = [vid for k, vid in enumerate(ids)
                  if not arrived[vid] and longest_stall[k] >= scenario.deadlock_time_s]
    return SimResult(
        name=scenario.name, mode=params.mode, n_vehicles=n, arrived=arrived,
        arrival_time_s=arrival, violation_pairs=sorted(monitor.separation_pairs),
        min_separation_m=monitor.min_separation_m,
        obstacle_contacts=monitor.count("dynamic"), static_contacts=monitor.count("static"),
        geofence_exits=monitor.count("geofence"),
        deadlocked=deadlocked, makespan_s=makespan,
        path_length_m={vid: float(path_len[k]) for k, vid in enumerate(ids)},
        planned_length_m={vid: path_length(planned[vid].waypoints_m) for vid in ids},
        replans=sum(ctl.status[v].replans for v in ids),
        no_admissible_ticks=sum(ctl.status[v].no_admissible_ticks for v in ids),
        tick_ms=[1e3 * s for s in ctl.tick_compute_s], duration_s=t,
        wall_s=time.perf_counter() - wall0, times_s=np.array(times),
        positions=np.array(traj), obstacle_positions=np.array(obs_traj).reshape(
            len(obs_traj), len(obst_r), 2),
        tracking_error=np.array(track_err),
        routes={vid: np.asarray(planned[vid].waypoints_m) for vid in ids}, vehicle_ids=ids,
        expanded_nodes=dict(zip(ids, expanded, strict=True)),
        perception=gate.counters, safety=monitor.counters,
    )


# --------------------------------------------------------------------------- plots

def fleet_tracks(result: SimResult, scenario: Scenario) -> list[FleetTrack]:
    """What the figures draw of each simulated vehicle (gcs.plot)."""
    from gcs.plot import FleetTrack

    spec = {v.vehicle_id: v for v in scenario.vehicles}
    return [FleetTrack(vid, spec[vid].goal_xy_m, spec[vid].start_xy_m, result.routes[vid],
                       result.positions[:, k, :2] if len(result.positions) else None)
            for k, vid in enumerate(result.vehicle_ids)]


def png_figure(result: SimResult, scenario: Scenario,
               marks: Sequence[tuple[float, float]] = ()) -> tuple[Any, Any]:
    """The run over the map (gcs.plot's convention): routes dashed, tracks solid, starts,
    goals, ids, the closest approach; moving obstacles' paths dotted red; ``marks`` (map
    points, e.g. conflict points) as black pluses."""
    from gcs.plot import closest_of, fleet_figure

    def extra(ax: Any) -> list[tuple[Any, str]]:
        entries = []
        obstacles = (result.obstacle_positions.shape[1]
                     if result.obstacle_positions.ndim == 3 else 0)
        for m in range(obstacles):
            line = ax.plot(result.obstacle_positions[:, m, 0], result.obstacle_positions[:, m, 1],
                           ":", color="red", lw=1.0)[0]
        if obstacles:
            entries.append((line, "moving obstacle"))
        for mx, my in marks:
            mark = ax.plot(mx, my, "P", color="black", ms=8)[0]
        if len(marks):
            entries.append((mark, "conflict point"))
        return entries

    s = result.summary()
    title = (f"{result.name} [{result.mode}]: arrival {s['arrival_rate']:.0%}, "
             f"violations {s['violations']}, min sep {s['min_separation_m']} m")
    closest = closest_of(result.times_s, result.vehicle_ids, result.positions)
    return fleet_figure(scenario.grid, title, fleet_tracks(result, scenario), closest, extra)


def plot_png(result: SimResult, scenario: Scenario, path: str | FsPath,
             marks: Sequence[tuple[float, float]] = ()) -> None:
    """:func:`png_figure`, written to ``path``."""
    from gcs.plot import save

    save(png_figure(result, scenario, marks)[0], path)


def plot_gif(result: SimResult, scenario: Scenario, path: str | FsPath,
             frame_dt_s: float = 0.5) -> None:
    """An animation of the run (gcs.plot.fleet_animation): vehicles as discs of their
    radius with their ids and trails, starts, goals, moving obstacles in red."""
    from gcs.plot import fleet_animation

    fleet_animation(scenario.grid, lambda t: f"{result.name} [{result.mode}] t = {t:.1f} s",
                    fleet_tracks(result, scenario), result.times_s, result.positions,
                    [v.radius_m for v in scenario.vehicles], result.obstacle_positions,
                    [o.radius_m for o in scenario.obstacles], path, frame_dt_s)


# --------------------------------------------------------------------------- missions

def scenario_from_mission(mission: Any, mode: str | None = None) -> Scenario:
    """A :class:`Scenario` from a :class:`gcs.mission.Mission`, with the same controller
    parameters ``swarm run`` derives (:func:`gcs.mission.controller_params`); ``mode``
    (``conflict`` / ``dwa-jps``) overrides the file's ``[local_planner]``."""
    from dataclasses import replace

    from gcs.mission import MissionError, controller_params

    if mission.current_starts:
        raise MissionError(f"vehicles {', '.join(map(str, mission.current_starts))}: start = "
                           "\"current\" needs real vehicles (swarm run); a simulation needs "
                           "every start written", path=str(mission.path), table="vehicles",
                           field_name="start")
    ctl = controller_params(mission)
    if mode is not None:
        ctl = replace(ctl, mode=mode)
    vehicles = tuple(
        SimVehicle(int(v.vehicle_id), (float(v.start_m[0]), float(v.start_m[1])),
                   (float(v.goal_m[0]), float(v.goal_m[1])), float(v.altitude_m),
                   float(v.radius_m), **v.own_limits())
        for v in mission.vehicles)
    return Scenario(name=str(mission.name), grid=mission.grid, vehicles=vehicles,
                    controller=ctl, obstacles=tuple(mission.obstacles),
                    planner=str(mission.planner), time_limit_s=float(mission.time_limit_s),
                    route_margin_m=float(mission.planner_margin_m))


def load_scenario(path: str | FsPath, mode: str | None = None) -> Scenario:
    """Load a scenario TOML (the mission format of :mod:`gcs.mission`)."""
    from gcs.mission import load_mission

    return scenario_from_mission(load_mission(path), mode)


# --------------------------------------------------------------------------- CLI

def sim_report(result: SimResult, scenario: Scenario) -> dict[str, Any]:
    """What ``swarm sim`` writes to ``SCENARIO-MODE.json``: the metrics
    (:meth:`SimResult.summary`), when, the separation threshold, and per vehicle its
    size, start, goal and outcome (the ``sim`` part of docs/report.schema.json)."""
    from gcs.report import (
        flight_limits,
        json_safe,
        separation_threshold_m,
        utc_stamp,
        vehicle_geometry,
    )

    dwa = scenario.controller.dwa

    per_vehicle = []
    for v in scenario.vehicles:
        vid = v.vehicle_id
        t = result.arrival_time_s.get(vid)
        per_vehicle.append({
            **vehicle_geometry(vid, v.radius_m, v.altitude_m, v.start_xy_m, v.goal_xy_m),
            **flight_limits((v.max_speed_m_s, v.max_accel_m_s2, v.max_climb_m_s),
                            (dwa.max_speed_m_s, dwa.max_accel_m_s2, dwa.max_climb_rate_m_s)),
            "arrived": bool(result.arrived.get(vid, False)),
            "arrival_time_s": round(t, 2) if t is not None else None,
            "path_length_m": round(result.path_length_m.get(vid, 0.0), 3),
            "planned_length_m": round(result.planned_length_m.get(vid, 0.0), 3)})
    return json_safe({"created_utc": utc_stamp(), **result.summary(),
                      "separation_threshold_m": separation_threshold_m(
                          [v.radius_m for v in scenario.vehicles]),
                      "per_vehicle": per_vehicle})
