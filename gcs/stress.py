"""``swarm stress``: random instances in hard families, flown in ``swarm sim``, with a table.

Each family draws instances from a seed (the same seed gives the same instance):

* ``corridor``: two rooms joined by one straight corridor (1.6-3 m wide, 10-20 m long,
  with or without a passing bay), 1-4 vehicles a side, each bound for the other room;
* ``bottleneck``: one wall with one gap (1.4-3 m); 10-60 vehicles cross it, from one
  side or from both;
* ``pillars``: N = 8-64 vehicles swap places across a circle among random pillars;
* ``gridmap``: random starts and goals on a crop of a MovingAI map (rooms, random 20 %,
  dao) at 0.25-1 m cells;
* ``overtaking``: a chain of vehicles on one line, some with goals on the line itself,
  so that the others must pass vehicles that stop there;
* ``intruders``: a crossing swarm with non-cooperative discs aimed at the vehicles at up
  to 0.9 of their top speed.

Options add perception noise (position and velocity) and bus loss. An instance in which
some goal cannot be reached on the planning grid is *infeasible*: reported apart, not
counted as a failure. Every other instance must end with no static contact, no geofence
exit, no separation violation, and every vehicle arrived.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path as FsPath

import numpy as np

from gcs.controller import ControllerParams
from gcs.mission import ObstacleSpec
from gcs.safety_monitor import static_clearance_m
from gcs.sim import Scenario, SimResult, SimVehicle, plan_routes, simulate
from planner.conflict import ConflictParams
from planner.dwa import DwaParams
from planner.errors import ConfigError, PlanningError
from planner.grid import grid_from_polygons, load_movingai
from planner.jitter import ReportSmoother
from planner.safety import ShieldParams
from planner.types import Grid

logger = logging.getLogger(__name__)

DATA = FsPath(__file__).resolve().parents[1] / "tests" / "data" / "movingai"
GRID_MAPS = ("8room_000", "random512-20-0", "den520d", "arena")


@dataclass(frozen=True)
class StressOptions:
    """What every instance shares: speed, radius, noise, bus loss, mode."""

    mode: str = "conflict"
    max_speed_m_s: float = 1.5
    radius_m: float = 0.4
    position_noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    bus_loss: float = 0.0
    max_vehicles: int = 64
    """Caps the fleet of the families that draw large ones (a quick sample for tests)."""


def _params(opt: StressOptions) -> ControllerParams:
    """The controller every instance flies with. With perception noise the margins grow
    with it, as they must on a real vehicle: the shield's to five standard deviations of
    the error of the position it works on (the controller's smoothed one,
    :meth:`planner.jitter.ReportSmoother.steady_sigma_m`; three are crossed a few times
    a flight), the DWA's by six of the reported position's (two vehicles, each in
    error); the lag compensation ignores three standard deviations of the velocity's."""
    v = opt.max_speed_m_s
    sigma = opt.position_noise_m
    dwa = DwaParams(max_speed_m_s=v, max_accel_m_s2=2.0, brake_accel_m_s2=2.0,
                    safety_margin_m=0.3 + 6.0 * sigma)
    smoothed = ReportSmoother().steady_sigma_m(sigma, opt.velocity_noise_m_s,
                                               dwa.control_dt_s)
    return ControllerParams(mode=opt.mode, lag_deadband_m_s=3.0 * opt.velocity_noise_m_s,
                            dwa=dwa, conflict=ConflictParams(fleet_max_speed_m_s=v),
                            safety=ShieldParams(margin_m=max(0.05, 5.0 * smoothed)))


def _box(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def _scenario(name: str, grid: Grid, vehicles: list[SimVehicle], opt: StressOptions,
              obstacles: tuple[ObstacleSpec, ...] = (), seed: int = 0,
              time_limit_s: float | None = None) -> Scenario:
    longest = max(math.hypot(v.goal_xy_m[0] - v.start_xy_m[0],
                             v.goal_xy_m[1] - v.start_xy_m[1]) for v in vehicles)
    limit = time_limit_s if time_limit_s is not None else \
        max(60.0, 6.0 * longest / opt.max_speed_m_s + 2.0 * len(vehicles))
    # where the map leaves room, routes keep five standard deviations of the reported
    # position's noise from the walls (the DWA's margin grows with it too: a route along
    # a wall at the shield's margin only, under noise, had the DWA crawl down corridors)
    return Scenario(name=name, grid=grid, vehicles=tuple(vehicles), controller=_params(opt),
                    route_clearance_m=max(0.05, 5.0 * opt.position_noise_m),
                    obstacles=obstacles, planner="jps-los", time_limit_s=limit,
                    position_noise_m=opt.position_noise_m,
                    velocity_noise_m_s=opt.velocity_noise_m_s, bus_loss=opt.bus_loss,
                    seed=seed)


def _free_points(grid: Grid, clearance_m: float, count: int, rng: np.random.Generator,
                 spacing_m: float, region: tuple[float, float, float, float] | None = None,
                 avoid: list[tuple[float, float]] | None = None,
                 allowed: np.ndarray | None = None) -> list[tuple[float, float]]:
    """``count`` points with ``clearance_m`` to the map and ``spacing_m`` between them
    (and from ``avoid``), drawn in ``region`` (x0, y0, x1, y1) and, given a cell mask
    ``allowed``, in its cells; fewer when none fit."""
    w, h = grid.size_m
    x0, y0, x1, y1 = region if region is not None else (0.0, 0.0, w, h)
    pts: list[tuple[float, float]] = []
    taken = list(avoid or [])
    for _ in range(200 * count):
        if len(pts) == count:
            break
        p = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
        if grid.clearance_m(np.array([p]))[0] < clearance_m:
            continue
        # and the exact clearance of the point (the distance field is per cell: on 1 m
        # cells a point of a clear cell may stand closer to a wall than its centre)
        if static_clearance_m(grid, np.array([p]), clearance_m + 0.01)[0] < clearance_m:
            continue
        if allowed is not None:
            cx, cy = grid.world_to_cell(p)
            if not allowed[cy, cx]:
                continue
        if any(math.hypot(p[0] - q[0], p[1] - q[1]) < spacing_m for q in taken):
            continue
        pts.append(p)
        taken.append(p)
    return pts


# --------------------------------------------------------------------------- families

def corridor(seed: int, opt: StressOptions) -> Scenario:
    rng = np.random.default_rng(seed)
    width = float(rng.uniform(1.6, 3.0))
    length = float(rng.uniform(10.0, 20.0))
    room = 8.0
    res = 0.25
    total_w = 2 * room + length
    h = room
    cy = h / 2
    walls = [_box(room, 0, room + length, cy - width / 2),
             _box(room, cy + width / 2, room + length, h)]
    bays = bool(rng.integers(0, 2))
    if bays:
        # a passing bay: the lower wall is cut back over 3 m in the middle of the corridor
        mid = room + length / 2
        walls = [_box(room, 0, mid - 1.5, cy - width / 2), _box(mid + 1.5, 0, room + length,
                                                                cy - width / 2),
                 _box(mid - 1.5, 0, mid + 1.5, cy - width / 2 - 1.5),
                 walls[1]]
    grid = grid_from_polygons(walls, (total_w, h), res, name=f"corridor-{seed}")
    n_left, n_right = int(rng.integers(1, 5)), int(rng.integers(1, 5))
    left = _free_points(grid, opt.radius_m + 0.4, n_left, rng, 2 * opt.radius_m + 0.8,
                        (0.5, 0.5, room - 1.0, h - 0.5))
    right = _free_points(grid, opt.radius_m + 0.4, n_right, rng, 2 * opt.radius_m + 0.8,
                         (room + length + 1.0, 0.5, total_w - 0.5, h - 0.5))
    goals_r = _free_points(grid, opt.radius_m + 0.4, len(left), rng, 2 * opt.radius_m + 0.8,
                           (room + length + 1.0, 0.5, total_w - 0.5, h - 0.5), avoid=right)
    goals_l = _free_points(grid, opt.radius_m + 0.4, len(right), rng, 2 * opt.radius_m + 0.8,
                           (0.5, 0.5, room - 1.0, h - 0.5), avoid=left)
    vehicles = [SimVehicle(k + 1, s, g, 5.0, opt.radius_m)
                for k, (s, g) in enumerate(zip(left + right, goals_r + goals_l, strict=False))]
    return _scenario(f"corridor-{seed}-w{width:.1f}{'-bay' if bays else ''}", grid, vehicles,
                     opt, seed=seed)


def bottleneck(seed: int, opt: StressOptions) -> Scenario:
    rng = np.random.default_rng(seed)
    n = min(int(rng.integers(10, 61)), opt.max_vehicles)
    gap = float(rng.uniform(1.4, 3.0))
    both = bool(rng.integers(0, 2))
    side = max(16.0, 2.2 * math.sqrt(n) * 2.5)
    w, h = side, side
    wall_x0, wall_x1 = w / 2 - 0.5, w / 2 + 0.5
    gy = float(rng.uniform(0.35 * h, 0.65 * h))
    walls = [_box(wall_x0, 0, wall_x1, gy - gap / 2), _box(wall_x0, gy + gap / 2, wall_x1, h)]
    grid = grid_from_polygons(walls, (w, h), 0.25, name=f"bottleneck-{seed}")
    sp = 2 * opt.radius_m + 0.6
    n_left = n if not both else n // 2
    left = _free_points(grid, opt.radius_m + 0.3, n_left, rng, sp, (0.5, 0.5, wall_x0 - 1, h - .5))
    right = _free_points(grid, opt.radius_m + 0.3, n - n_left, rng, sp,
                         (wall_x1 + 1, 0.5, w - 0.5, h - 0.5))
    g_right = _free_points(grid, opt.radius_m + 0.3, len(left), rng, sp,
                           (wall_x1 + 1, 0.5, w - 0.5, h - 0.5), avoid=right)
    g_left = _free_points(grid, opt.radius_m + 0.3, len(right), rng, sp,
                          (0.5, 0.5, wall_x0 - 1, h - 0.5), avoid=left)
    pairs = list(zip(left, g_right, strict=False)) + list(zip(right, g_left, strict=False))
    vehicles = [SimVehicle(k + 1, s, g, 5.0, opt.radius_m) for k, (s, g) in enumerate(pairs)]
    return _scenario(f"bottleneck-{seed}-n{len(vehicles)}-g{gap:.1f}{'-both' if both else ''}",
                     grid, vehicles, opt, seed=seed)


def pillars(seed: int, opt: StressOptions) -> Scenario:
    rng = np.random.default_rng(seed)
    n = min(int(rng.choice([8, 12, 16, 24, 32, 48, 64])), opt.max_vehicles)
    ring = max(8.0, n * (2 * opt.radius_m + 0.9) / (2 * math.pi))
    size = 2 * ring + 4.0
    c = size / 2
    polys = []
    for _ in range(int(rng.integers(2, 7))):
        r_ = float(rng.uniform(0.2, 0.7)) * ring
        a = float(rng.uniform(0, 2 * math.pi))
        side = float(rng.uniform(0.8, 2.0))
        px, py = c + r_ * math.cos(a), c + r_ * math.sin(a)
        polys.append(_box(px - side / 2, py - side / 2, px + side / 2, py + side / 2))
    grid = grid_from_polygons(polys, (size, size), 0.25, name=f"pillars-{seed}")
    phase = float(rng.uniform(0, 2 * math.pi))
    vehicles = []
    for k in range(n):
        a = phase + 2 * math.pi * k / n
        start = (c + ring * math.cos(a), c + ring * math.sin(a))
        goal = (c - ring * math.cos(a), c - ring * math.sin(a))
        vehicles.append(SimVehicle(k + 1, start, goal, 5.0, opt.radius_m))
    return _scenario(f"pillars-{seed}-n{n}", grid, vehicles, opt, seed=seed)


def gridmap(seed: int, opt: StressOptions) -> Scenario:
    rng = np.random.default_rng(seed)
    name = GRID_MAPS[int(rng.integers(0, len(GRID_MAPS)))]
    res = float(rng.choice([0.25, 0.5, 1.0]))
    full = load_movingai(DATA / f"{name}.map", 1.0)
    n = min(int(rng.integers(4, 17)), opt.max_vehicles)
    sp = 2 * opt.radius_m + 0.8
    vehicles: list[SimVehicle] = []
    # at a fine resolution a map's doors and corridors can be too narrow for any vehicle
    # (8room_000 at 0.25 m cells: a door is 0.25 m wide): then the next coarser one
    for res in [r for r in (0.25, 0.5, 1.0) if r >= res]:
        side = int(min(full.width, full.height, round(40.0 / res)))
        for _ in range(20):  # crops until one has room for two vehicles at least
            ox = int(rng.integers(0, full.width - side + 1))
            oy = int(rng.integers(0, full.height - side + 1))
            occ = np.asarray(full.occupancy)[oy:oy + side, ox:ox + side]
            grid = Grid(occ, res, (0.0, 0.0), f"{name}-crop-{seed}")
            # starts and goals in the largest region the vehicles can fly in (a crop cuts
            # maps into pieces; a start and a goal in different pieces make no instance)
            region = _largest_region(grid.inflated(opt.radius_m + 0.1))
            starts = _free_points(grid, opt.radius_m + 0.3, n, rng, sp, allowed=region)
            goals = _free_points(grid, opt.radius_m + 0.3, len(starts), rng, sp,
                                 allowed=region)
            vehicles = [SimVehicle(i + 1, starts[i], goals[i], 5.0, opt.radius_m)
                        for i in range(min(len(starts), len(goals)))
                        if math.dist(starts[i], goals[i]) > 1.0]
            if len(vehicles) >= 2:
                break
        if len(vehicles) >= 2:
            break
    if not vehicles:
        raise ConfigError(f"gridmap {seed}: no crop of {name} has room for a vehicle")
    vehicles = [replace(v, vehicle_id=k + 1) for k, v in enumerate(vehicles)]
    return _scenario(f"gridmap-{seed}-{name}-{res:g}m-n{len(vehicles)}", grid, vehicles, opt,
                     seed=seed)


def _largest_region(grid: Grid) -> np.ndarray:
    """The cells of the largest 4-connected free region of ``grid``."""
    from scipy.ndimage import label

    labels, count = label(~np.asarray(grid.occupancy))  # 4-connected: no corner cutting
    if count == 0:
        return np.zeros(labels.shape, dtype=bool)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return np.asarray(labels == int(np.argmax(sizes)))


def overtaking(seed: int, opt: StressOptions) -> Scenario:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 9))
    length = 30.0
    w, h = length + 6.0, 12.0
    y = h / 2
    grid = grid_from_polygons([], (w, h), 0.25, name=f"overtaking-{seed}")
    gap = 2 * opt.radius_m + 0.8
    vehicles = []
    for k in range(n):
        sx = 2.0 + k * gap
        # every other vehicle stops on the line, the rest fly to its far end
        if k % 2 == 1 and rng.random() < 0.7:
            gx = float(rng.uniform(10.0, length - 4.0))
        else:
            gx = length + 2.0 - (n - 1 - k) * gap
        vehicles.append(SimVehicle(k + 1, (sx, y), (gx, y), 5.0, opt.radius_m))
    # goals on the line must not coincide
    goals = sorted({round(v.goal_xy_m[0] / gap) for v in vehicles})
    if len(goals) < n:
        vehicles = [replace(v, goal_xy_m=(length + 2.0 - (n - 1 - k) * gap, y))
                    for k, v in enumerate(vehicles)]
    return _scenario(f"overtaking-{seed}-n{n}", grid, vehicles, opt, seed=seed)


def intruders(seed: int, opt: StressOptions) -> Scenario:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    size = 30.0
    grid = grid_from_polygons([], (size, size), 0.5, name=f"intruders-{seed}")
    sp = 2 * opt.radius_m + 1.0
    starts = _free_points(grid, 1.5, n, rng, sp, (2, 2, 10, size - 2))
    goals = _free_points(grid, 1.5, len(starts), rng, sp, (size - 10, 2, size - 2, size - 2))
    vehicles = [SimVehicle(k + 1, s, g, 5.0, opt.radius_m)
                for k, (s, g) in enumerate(zip(starts, goals, strict=False))]
    obstacles = []
    for k in range(int(rng.integers(1, 4))):
        target = vehicles[int(rng.integers(0, len(vehicles)))]
        # aim at where the target will be mid-route, from the map's top or bottom edge
        mid = ((target.start_xy_m[0] + target.goal_xy_m[0]) / 2,
               (target.start_xy_m[1] + target.goal_xy_m[1]) / 2)
        src = (float(rng.uniform(8, size - 8)), 1.0 if rng.random() < 0.5 else size - 1.0)
        speed = float(rng.uniform(0.3, 0.9)) * opt.max_speed_m_s
        d = math.hypot(mid[0] - src[0], mid[1] - src[1])
        t_meet = 0.5 * math.hypot(target.goal_xy_m[0] - target.start_xy_m[0],
                                  target.goal_xy_m[1] - target.start_xy_m[1]) \
            / opt.max_speed_m_s
        # start early enough (outside the map) that it reaches the meeting point on time
        back = speed * t_meet - d
        ux, uy = (mid[0] - src[0]) / d, (mid[1] - src[1]) / d
        start = (src[0] - ux * back, src[1] - uy * back) if back > 0 else src
        obstacles.append(ObstacleSpec(f"intruder{k}", start, (ux * speed, uy * speed),
                                      radius_m=float(rng.uniform(0.3, 0.6))))
    return _scenario(f"intruders-{seed}-n{n}", grid, vehicles, opt, tuple(obstacles),
                     seed=seed)


FAMILIES: dict[str, Callable[[int, StressOptions], Scenario]] = {
    "corridor": corridor, "bottleneck": bottleneck, "pillars": pillars,
    "gridmap": gridmap, "overtaking": overtaking, "intruders": intruders,
}


# --------------------------------------------------------------------------- running

@dataclass(frozen=True)
class Outcome:
    """One instance, measured from ground truth."""

    family: str
    seed: int
    name: str
    n_vehicles: int
    feasible: bool
    arrived: int
    static_contacts: int
    geofence_exits: int
    violations: int
    obstacle_contacts: int
    deadlocked: int
    makespan_s: float | None
    ideal_s: float
    wall_s: float
    flown_over_planned: float | None = None
    """Median over the arrived vehicles of flown / planned path length."""

    @property
    def ok(self) -> bool:
        safe = (self.static_contacts == 0 and self.geofence_exits == 0
                and self.violations == 0 and self.obstacle_contacts == 0)
        return safe and (not self.feasible or self.arrived == self.n_vehicles)


def feasible(scenario: Scenario) -> bool:
    """Every vehicle's goal reachable on the planning grid (routes exist)."""
    try:
        plan_routes(scenario)
    except PlanningError:
        return False
    return True


def run_instance(family: str, seed: int, opt: StressOptions) -> tuple[Outcome, SimResult | None]:
    scenario = FAMILIES[family](seed, opt)
    t0 = time.perf_counter()
    ideal = max(math.hypot(v.goal_xy_m[0] - v.start_xy_m[0], v.goal_xy_m[1] - v.start_xy_m[1])
                for v in scenario.vehicles) / opt.max_speed_m_s
    try:
        # a goal no route reaches makes the instance infeasible (replans in flight never
        # raise); the time limit allows six times the longest route at full speed, not
        # only the straight line (in a maze of rooms a route is several times as long:
        # gridmap-30 with noise, a vehicle on a 69 m route still short of its goal at the
        # straight lines' limit of 127 s)
        routes, _, _ = plan_routes(scenario)
        longest = max(p.length_m for p in routes.values())
        scenario = replace(scenario, time_limit_s=max(
            scenario.time_limit_s,
            6.0 * longest / opt.max_speed_m_s + 2.0 * len(scenario.vehicles)))
        res = simulate(scenario, record_every=2)
    except PlanningError:
        return Outcome(family, seed, scenario.name, len(scenario.vehicles), False, 0, 0, 0, 0,
                       0, 0, None, ideal, time.perf_counter() - t0), None
    ratios = [res.path_length_m[v] / res.planned_length_m[v] for v, ok in res.arrived.items()
              if ok and res.planned_length_m.get(v, 0.0) > 0]
    return Outcome(family, seed, scenario.name, res.n_vehicles, True,
                   sum(res.arrived.values()), res.static_contacts, res.geofence_exits,
                   len(res.violation_pairs), res.obstacle_contacts, len(res.deadlocked),
                   res.makespan_s, ideal, time.perf_counter() - t0,
                   float(np.median(ratios)) if ratios else None), res


def instances(families: list[str], seeds: int, first_seed: int) -> Iterator[tuple[str, int]]:
    for seed in range(first_seed, first_seed + seeds):
        for fam in families:
            yield fam, seed


def table(outcomes: list[Outcome]) -> str:
    """Per family: instances, feasible, arrival, contacts, violations, exits, deadlocks,
    makespan over the full-speed time (median), flown over planned length (median of the
    instances' medians)."""
    rows = ["| family | instances | infeasible | arrived | static contacts | geofence exits "
            "| violations | obstacle contacts | deadlocked | makespan / full-speed (median) "
            "| flown / planned (median) | failed |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for fam in sorted({o.family for o in outcomes}):
        fo = [o for o in outcomes if o.family == fam]
        feas = [o for o in fo if o.feasible]
        n_v = sum(o.n_vehicles for o in feas)
        arr = sum(o.arrived for o in feas)
        ratios = [o.makespan_s / o.ideal_s for o in feas if o.makespan_s and o.ideal_s > 0]
        med = f"{float(np.median(ratios)):.2f}" if ratios else "-"
        flown = [o.flown_over_planned for o in feas if o.flown_over_planned is not None]
        fmed = f"{float(np.median(flown)):.2f}" if flown else "-"
        rows.append(
            f"| {fam} | {len(fo)} | {len(fo) - len(feas)} | {arr}/{n_v} "
            f"| {sum(o.static_contacts for o in feas)} | {sum(o.geofence_exits for o in feas)} "
            f"| {sum(o.violations for o in feas)} | {sum(o.obstacle_contacts for o in feas)} "
            f"| {sum(o.deadlocked for o in feas)} | {med} | {fmed} "
            f"| {sum(not o.ok for o in fo)} |")
    return "\n".join(rows)
