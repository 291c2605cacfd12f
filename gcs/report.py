"""The mission report: `report.json`, `trajectories.png` (tlogs are written by the links).

A report is built from a :class:`RunView`, what a run saw: the records of its vehicles
(:class:`VehicleRecord`, filled in by `gcs.runner.MissionRunner`), its routes, its
controller and its counters. This module knows nothing of how the run was flown, so
the runner imports it and not the other way round.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any, Protocol

import numpy as np

from gcs.controller import SwarmController
from gcs.mission import Mission
from gcs.perception import NeighbourGate
from gcs.safety_monitor import KINDS, CounterSummary, SafetyMonitor
from planner.types import Path

logger = logging.getLogger(__name__)

REPORT_VERSION = 1


@dataclass
class VehicleRecord:
    """What the runner saw of one vehicle (telemetry samples in mission time)."""

    vehicle_id: int
    phase: str = "connecting"
    t: list[float] = field(default_factory=list)
    xyz: list[tuple[float, float, float]] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)
    truth_xyz: list[tuple[float, float, float]] = field(default_factory=list)
    enroute_s: float | None = None
    arrived_s: float | None = None
    landed_s: float | None = None
    min_separation_m: float = math.inf
    non_finite_samples: int = 0
    never_heard_from: bool = False
    error: str | None = None


class RunView(Protocol):
    """What a report is built from (`gcs.runner.MissionRunner` is one)."""

    @property
    def mission(self) -> Mission: ...
    @property
    def records(self) -> Mapping[int, VehicleRecord]: ...
    @property
    def routes(self) -> Mapping[int, Path]: ...
    @property
    def controller(self) -> SwarmController | None: ...
    @property
    def gate(self) -> NeighbourGate | None: ...
    @property
    def bus_counters(self) -> Mapping[str, int]: ...
    @property
    def link_stats(self) -> Mapping[int, Mapping[str, Any]]: ...
    @property
    def autopilot(self) -> str | None: ...
    @property
    def min_separation_m(self) -> float: ...
    @property
    def min_separation_at(self) -> tuple[float, int, int, tuple[float, ...]] | None: ...
    @property
    def violation_events(self) -> int: ...
    @property
    def safety(self) -> SafetyMonitor | None: ...
    @property
    def safety_source(self) -> str: ...
    @property
    def planning_time_s(self) -> float: ...
    @property
    def mission_time_s(self) -> float: ...
    @property
    def reengagements(self) -> int: ...
    @property
    def abort_reason(self) -> str | None: ...
    @property
    def preflight(self) -> Mapping[str, Any] | None: ...
    @property
    def clock_used(self) -> str: ...
    @property
    def speedup_reached(self) -> float | None: ...
    @property
    def forward(self) -> Mapping[str, Any] | None: ...
    @property
    def world(self) -> Mission: ...


def _flown_length(xyz: list[tuple[float, float, float]], t: list[float],
                  t0: float | None, t1: float | None) -> float:
    if not xyz or t0 is None:
        return 0.0
    ts = np.asarray(t)
    pts = np.asarray(xyz)[:, :2]
    sel = (ts >= t0) & (ts <= (t1 if t1 is not None else math.inf))
    pts = pts[sel]
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))) if len(pts) > 1 else 0.0


def _finite(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 4)


def utc_stamp(epoch_s: float | None = None) -> str:
    """An ISO 8601 UTC time stamp to the second (``2026-12-15T07:20:00Z``)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(epoch_s))


def separation_threshold_m(radii_m: Sequence[float]) -> float | None:
    """The smallest separation that counts as a violation for some pair, min r_i + r_j
    (the threshold of every pair when all radii are equal); None for one vehicle."""
    r = sorted(float(x) for x in radii_m)
    return round(r[0] + r[1], 4) if len(r) >= 2 else None


def _xy(p: Sequence[float] | None) -> list[float] | None:
    return [round(float(c), 3) for c in p[:2]] if p is not None else None


def _geo(origin: tuple[float, float] | None, p: Sequence[float] | None) -> list[float] | None:
    from gcs.geo import map_to_geo

    if origin is None or p is None:
        return None
    return [round(c, 8) for c in map_to_geo(origin, float(p[0]), float(p[1]))]


def vehicle_geometry(vehicle_id: int, radius_m: float, altitude_m: float,
                     start_m: Sequence[float] | None, goal_m: Sequence[float],
                     geo_origin: tuple[float, float] | None = None) -> dict[str, Any]:
    """A vehicle's size and mission points as the reports give them: map-frame metres
    (x east, y north; ``start_m`` None for a start = "current" not yet known) and, for a
    mission pinned to the Earth (``geo_origin``), WGS84 [lat_deg, lon_deg] too."""
    return {"id": vehicle_id, "radius_m": round(float(radius_m), 4),
            "altitude_m": round(float(altitude_m), 3), "start_m": _xy(start_m),
            "goal_m": _xy(goal_m), "start_geo": _geo(geo_origin, start_m),
            "goal_geo": _geo(geo_origin, goal_m)}


def flight_limits(own: Sequence[float | None], fleet: Sequence[float]) -> dict[str, float]:
    """A vehicle's limits as flown (its own where it has one, else the fleet's):
    ``speed_limit_m_s``, ``accel_limit_m_s2``, ``climb_limit_m_s``."""
    names = ("speed_limit_m_s", "accel_limit_m_s2", "climb_limit_m_s")
    return {n: round(float(o if o is not None else f), 4)
            for n, o, f in zip(names, own, fleet, strict=True)}


def build_report(runner: RunView) -> dict[str, Any]:
    m = runner.mission
    ctl = runner.controller
    vehicles: list[dict[str, Any]] = []
    for v in m.vehicles:
        rec = runner.records[v.vehicle_id]
        route = runner.routes.get(v.vehicle_id)
        track = rec.truth_xyz or rec.xyz
        end = track[-1] if track else None
        flown = _flown_length(track, rec.t, rec.enroute_s, rec.arrived_s)
        planned = route.length_m if route is not None else None
        status = ctl.status.get(v.vehicle_id) if ctl is not None else None
        stats = runner.link_stats.get(v.vehicle_id, {})
        vehicles.append({
            **vehicle_geometry(v.vehicle_id, v.radius_m, v.altitude_m, v.start_m, v.goal_m,
                               m.geo_origin),
            **flight_limits((v.max_speed_m_s, v.max_accel_m_s2, v.max_climb_m_s),
                            (m.limits.max_speed_m_s, m.limits.max_accel_m_s2,
                             m.limits.max_climb_m_s)),
            "arrived": rec.arrived_s is not None,
            "landed": rec.landed_s is not None,
            "phase": rec.phase,
            "flight_time_s": (_finite(rec.arrived_s - rec.enroute_s)
                              if rec.arrived_s is not None and rec.enroute_s is not None
                              else None),
            "arrival_time_s": _finite(rec.arrived_s) if rec.arrived_s is not None else None,
            "path_length_flown_m": round(flown, 3),
            "path_length_planned_m": round(planned, 3) if planned is not None else None,
            "route_start_m": ([round(float(c), 3) for c in route.waypoints_m[0][:2]]
                              if route is not None else None),
            "flown_over_planned": (round(flown / planned, 4)
                                   if planned and rec.arrived_s is not None else None),
            "min_separation_m": _finite(rec.min_separation_m),
            "max_speed_m_s": round(max(rec.speed), 3) if rec.speed else 0.0,
            "final_distance_to_goal_m": (round(math.hypot(end[0] - v.goal_m[0],
                                                          end[1] - v.goal_m[1]), 3)
                                         if end is not None else None),
            "replans": status.replans if status is not None else 0,
            # dropped by the runner, plus those its link dropped before (if it counts them)
            "telemetry_non_finite": rec.non_finite_samples
            + int(stats.get("non_finite_telemetry", 0)),
            "never_heard_from": rec.never_heard_from,
            "setpoints": {k: round(stats[k], 6) if isinstance(stats[k], float) else stats[k]
                          for k in ("sent", "rate_hz", "jitter_p50_s", "jitter_p99_s")
                          if k in stats},
            "error": rec.error,
        })
    arrived = [v for v in vehicles if v["arrived"]]
    arrival_times = [runner.records[v.vehicle_id].arrived_s for v in m.vehicles]
    makespan = (max(t for t in arrival_times if t is not None)
                if arrived and len(arrived) == len(vehicles) else None)
    ticks = np.asarray(ctl.tick_compute_s) if ctl is not None and ctl.tick_compute_s else None
    closest = runner.min_separation_at
    # the closest pair may hold a vehicle another ground station flies (--vehicles)
    radius = {v.vehicle_id: v.radius_m for v in runner.world.vehicles}
    swarm = {
        "all_arrived": len(arrived) == len(vehicles),
        "arrived": len(arrived),
        "vehicles": len(vehicles),
        "min_separation_m": _finite(runner.min_separation_m),
        "min_separation_source": runner.safety_source,
        # closer than r_i + r_j is a violation; this is the smallest such sum
        "separation_threshold_m": separation_threshold_m(list(radius.values())),
        "closest_approach": ({"t_s": round(closest[0], 2), "vehicles": [closest[1], closest[2]],
                              "at_xyz_m": [round(c, 3) for c in closest[3]],
                              "threshold_m": round(radius[closest[1]] + radius[closest[2]], 4)}
                             if closest else None),
        "separation_violations": runner.violation_events,
        "static_contacts": _count(runner, "static"),
        "obstacle_contacts": _count(runner, "dynamic"),
        "geofence_exits": _count(runner, "geofence"),
        "safety": _safety(runner),
        "makespan_s": _finite(makespan) if makespan is not None else None,
        "planning_time_s": round(runner.planning_time_s, 6),
        "mission_time_s": round(runner.mission_time_s, 3),
        "control_tick_ms_median": round(float(np.median(ticks)) * 1e3, 3) if ticks is not None
        else None,
        "control_tick_ms_p95": round(float(np.percentile(ticks, 95)) * 1e3, 3)
        if ticks is not None else None,
        "reengagements": runner.reengagements,
        "telemetry_non_finite": sum(int(v["telemetry_non_finite"]) for v in vehicles),
        "never_heard_from": sorted(vid for vid, r in runner.records.items()
                                   if r.never_heard_from),
        "perception": _perception(runner),
        "aborted": runner.abort_reason,
    }
    swarm["ok"] = bool(swarm["all_arrived"] and not unsafe(swarm) and not runner.abort_reason)
    return json_safe({
        "version": REPORT_VERSION, "created_utc": utc_stamp(),
        "mission": m.name, "mission_file": str(m.path),
        "geo_origin": list(m.geo_origin) if m.geo_origin is not None else None,
        "planner": m.planner, "local_planner": m.local_planner,
        "autopilot": runner.autopilot or m.sitl.autopilot if m.all_fake else None,
        # "real-time" (the wall clock, K x with --speedup) or "lockstep" (sitl_fake's
        # simulated clock); speedup = mission seconds flown per wall second
        "clock": runner.clock_used,
        "speedup": round(runner.speedup_reached, 2) if runner.speedup_reached else None,
        "preflight": runner.preflight, "forward": runner.forward, "swarm": swarm,
        "vehicles": vehicles})


UNSAFE = ("separation_violations", "static_contacts", "obstacle_contacts",
          "geofence_exits")
"""The report's counters of which any one makes a run fail (``swarm run`` exits 1)."""


def unsafe(swarm: Mapping[str, Any]) -> list[str]:
    """The :data:`UNSAFE` counters of a report's ``swarm`` that are not zero, as
    "N name" phrases (empty when the run was safe)."""
    return [f"{swarm[k]} {k.replace('_', ' ')}" for k in UNSAFE if swarm.get(k)]


def _count(runner: RunView, kind: str) -> int:
    return runner.safety.count(kind) if runner.safety is not None else 0


def _safety(runner: RunView) -> dict[str, Any]:
    """Each ground-truth counter (gcs.safety_monitor) with its first time and vehicles,
    and which positions fed them."""
    mon = runner.safety
    counters = mon.to_json() if mon is not None else {  # nothing flew: nothing counted
        k: CounterSummary(k, 0, None, (), (), 0.0).to_json() for k in KINDS}
    return {"source": runner.safety_source, **counters}


BUS_COUNTERS = ("received", "malformed", "own_remote_state", "own_remote_presence",
                "foreign_id", "bad_agreements", "claimed_elsewhere")
"""The state bus's counters copied into the report (see links.statebus.ZenohStateBus)."""


def _perception(runner: RunView) -> dict[str, Any]:
    """What the neighbour gate and the bus refused to believe (gcs.perception)."""
    gate = runner.gate.counters if runner.gate is not None else {}
    bus = {k: runner.bus_counters[k] for k in BUS_COUNTERS if k in runner.bus_counters}
    return {**gate, "bus": bus}


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN), tuples
    as lists and numpy scalars as Python numbers, so ``json.dumps(allow_nan=False)``
    never fails on a report."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_report(runner: RunView, report: dict[str, Any], out: FsPath) -> None:
    """Write report.json (atomically) and trajectories.png into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "report.json.tmp"
    tmp.write_text(json.dumps(json_safe(report), indent=2, allow_nan=False) + "\n")
    tmp.replace(out / "report.json")
    try:
        plot_trajectories(runner, out / "trajectories.png")
    except Exception:  # a failed figure must not lose the report
        logger.exception("could not draw trajectories.png")


def trajectories_figure(runner: RunView) -> tuple[Any, Any]:
    """Planned routes, flown tracks (ground truth when there is one), starts, goals, ids
    and the closest approach, in gcs.plot's convention; moving obstacles' starts dotted."""
    from gcs.plot import Closest, FleetTrack, fleet_figure

    m = runner.mission
    tracks = []
    for v in m.vehicles:
        route = runner.routes.get(v.vehicle_id)
        rec = runner.records[v.vehicle_id]
        flown = np.asarray(rec.truth_xyz or rec.xyz, dtype=float).reshape(-1, 3)
        start = v.start_m if v.start_m is not None else (
            tuple(route.waypoints_m[0][:2]) if route is not None else None)
        tracks.append(FleetTrack(v.vehicle_id, v.goal_m, start,
                                 route.waypoints_m[:, :2] if route is not None else None,
                                 flown[:, :2] if len(flown) else None))
    closest = None
    if runner.min_separation_at is not None:
        t, a, b, at = runner.min_separation_at
        closest = Closest((at[0], at[1]), runner.min_separation_m, (a, b), t)

    def obstacles(ax: Any) -> list[tuple[Any, str]]:
        from matplotlib.patches import Circle

        patches = [ax.add_patch(Circle(o.start_m, o.radius_m, fill=False, ls=":", ec="k"))
                   for o in m.obstacles]
        return [(patches[0], "moving obstacle (start)")] if patches else []

    return fleet_figure(m.grid, f"{m.name}: planned routes and flown tracks", tracks,
                        closest, obstacles)


def plot_trajectories(runner: RunView, path: FsPath) -> None:
    from gcs.plot import save

    save(trajectories_figure(runner)[0], path)
