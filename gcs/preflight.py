"""Pre-flight: fly from where the vehicles really are, or refuse (before anything arms).

After every vehicle is healthy and before any arms, `swarm run` compares what each
vehicle reports with what the mission assumes:

- **Frame.** The map frame is the vehicles' LOCAL_NED frame, so they must share one
  LOCAL_NED origin. Each vehicle's origin follows from a geographic point it reports
  with its local coordinates: GPS_GLOBAL_ORIGIN (the origin itself), else HOME_POSITION
  (home and its x/y/z), else a GLOBAL_POSITION_INT with the LOCAL_POSITION_NED of the
  same moment (`links.vehicle_link.GeoSample`). A vehicle whose origin lies more than
  ``[mission] start_tolerance_m`` from the one most others share, or that reports no
  geographic point at all (with two or more vehicles), is refused. A geographic mission
  (``[map] geo_origin``, the map's 0, 0 on the Earth) is the reference instead: every
  vehicle's origin must lie within the tolerance of it, and its position is read from
  GLOBAL_POSITION_INT. The report names the alignment: "shared LOCAL_NED origin",
  "geographic", or "mixed" / "unknown" when refused.
- **Starts.** A written start must be within ``start_tolerance_m`` of the reported
  position; a vehicle reported outside the map, inside an obstacle or closer to one than
  its radius plus the planner margin (`gcs.mission.placement_problem`, the check a
  written start gets) is always refused. A ``start = "current"`` vehicle starts where it
  is: the same placement check, the other starts at least r1 + r2 away, and a route
  from there to its goal, else it is refused.

A refusal is one line per offending vehicle (`PreflightRefused.lines`); nothing arms.
The outcome (frame alignment, each vehicle's reported and expected start) goes into
``report.json`` under ``preflight``. The comparison (`frame_alignment`, `check_starts`)
is pure; `run_preflight` reads the links.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from gcs.geo import EARTH_RADIUS_M, geo_to_map_m
from gcs.mission import Mission, MissionError, placement_problem
from gcs.routes import plan_routes
from links.clock import Clock, MonotonicClock
from links.vehicle_link import GeoSample
from planner.errors import SwarmError
from planner.types import Grid, Path

"""Earth radius (WGS 84 equatorial) of the flat-earth conversions, as sitl_fake's."""
GEO_SOURCES = ("GPS_GLOBAL_ORIGIN", "HOME_POSITION", "GLOBAL_POSITION_INT")
"""Where a vehicle's LOCAL_NED origin is read from, best first."""
SHARED_FRAME = "shared LOCAL_NED origin"
GEOGRAPHIC = "geographic"


class PreflightRefused(SwarmError):
    """The vehicles are not where the mission can fly them from; one line each."""

    def __init__(self, lines: list[str], report: dict[str, Any] | None = None) -> None:
        super().__init__("; ".join(lines))
        self.lines = lines
        self.report = report or {}
        """The report's ``preflight`` section as far as it was checked."""


@dataclass(frozen=True)
class Origin:
    """A vehicle's LOCAL_NED origin (degrees, metres AMSL) and the message it came from."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    source: str


def origin_of(sample: GeoSample) -> Origin:
    """The LOCAL_NED origin implied by a geographic sample (flat earth: exact to far
    below a centimetre over the few kilometres a mission spans)."""
    lat0 = sample.lat_deg - math.degrees(sample.north_m / EARTH_RADIUS_M)
    lon0 = sample.lon_deg - math.degrees(
        sample.east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return Origin(lat0, lon0, sample.alt_m + sample.down_m, sample.source)


def best_origin(samples: Mapping[str, GeoSample]) -> Origin | None:
    """The origin from the best source a vehicle reported (`GEO_SOURCES`), or None."""
    for source in GEO_SOURCES:
        if source in samples:
            return origin_of(samples[source])
    return None


def origin_offset_m(a: Origin, b: Origin) -> float:
    """Horizontal distance between two origins (m)."""
    return math.hypot(*geo_to_map_m((a.lat_deg, a.lon_deg), b.lat_deg, b.lon_deg))


def frame_alignment(origins: Mapping[int, Origin | None], tolerance_m: float,
                    geo_origin: tuple[float, float] | None = None,
                    ) -> tuple[dict[str, Any], list[str]]:
    """The frame the vehicles share (for the report) and one line per vehicle that does
    not share it: an origin more than ``tolerance_m`` from the one most vehicles share
    (ties: the lowest id's), or no origin at all when there are two or more vehicles.
    A geographic mission (``geo_origin``, the map's 0, 0) is the reference itself: every
    vehicle's origin must lie within ``tolerance_m`` of it, and must be known."""
    known = {vid: o for vid, o in sorted(origins.items()) if o is not None}
    lines = []
    if len(origins) > 1 or geo_origin is not None:
        lines += [f"vehicle {vid} reports no geographic position (none of "
                  f"{', '.join(GEO_SOURCES)}), so its LOCAL_NED origin cannot be matched "
                  f"with {'the map' if geo_origin else 'the others'}'s"
                  for vid, o in sorted(origins.items()) if o is None]
    if not known:
        return {"alignment": "unknown", "origin": None, "sources": {}}, lines

    def sharing(ref: Origin) -> list[int]:
        return [vid for vid, o in known.items() if origin_offset_m(ref, o) <= tolerance_m]

    if geo_origin is not None:
        ref = Origin(geo_origin[0], geo_origin[1], math.nan, "[map] geo_origin")
        shared_by = f"[map] geo_origin ({geo_origin[0]:.7f}, {geo_origin[1]:.7f})"
        fix = "set its EKF origin there"
    else:
        ref = known[max(known, key=lambda vid: (len(sharing(known[vid])), -vid))]
        shared_by = f"the one vehicles {', '.join(map(str, sharing(ref)))} share"
        fix = "give every vehicle the same EKF origin"
    members = sharing(ref)
    for vid, o in known.items():
        if vid not in members:
            lines.append(
                f"vehicle {vid}'s LOCAL_NED origin ({o.lat_deg:.7f}, {o.lon_deg:.7f}, from "
                f"{o.source}) is {origin_offset_m(ref, o):.2f} m from {shared_by} (more than "
                f"start_tolerance_m {tolerance_m:g} m); {fix}")
    if lines:
        alignment = "mixed"
    else:
        alignment = GEOGRAPHIC if geo_origin is not None else SHARED_FRAME
    frame = {"alignment": alignment,
             "origin": {"lat_deg": round(ref.lat_deg, 8), "lon_deg": round(ref.lon_deg, 8),
                        "alt_m": round(ref.alt_m, 3) if math.isfinite(ref.alt_m) else None},
             "sources": {str(vid): o.source for vid, o in known.items()},
             "spread_m": round(max(origin_offset_m(ref, o) for o in known.values()), 3)}
    return frame, lines


def _xy(p: tuple[float, float]) -> str:
    return f"x={p[0]:.2f}, y={p[1]:.2f} m"


@dataclass
class StartCheck:
    """What `check_starts` found: the resolved starts, one line per refused vehicle, and
    per vehicle what the report shows."""

    starts_m: dict[int, tuple[float, float]] = field(default_factory=dict)
    lines: list[str] = field(default_factory=list)
    vehicles: list[dict[str, Any]] = field(default_factory=list)


def check_starts(mission: Mission, reported_m: Mapping[int, tuple[float, float]],
                 tolerance_m: float | None = None) -> StartCheck:
    """Compare each vehicle's reported map position (x = east, y = north) with its start
    (see the module docstring); routes are not planned here (`run_preflight` does)."""
    tol = mission.start_tolerance_m if tolerance_m is None else tolerance_m
    out = StartCheck()
    inflated: dict[float, Grid] = {}
    for v in mission.vehicles:
        at = reported_m[v.vehicle_id]
        clearance = v.radius_m + mission.planner_margin_m
        key = round(clearance, 9)
        if key not in inflated:
            inflated[key] = mission.grid.inflated(clearance)
        problems = []
        placement = placement_problem(mission.grid, inflated[key], at, clearance)
        if placement:
            problems.append(f"which {placement}")
        dist = math.dist(at, v.start_m) if v.start_m is not None else None
        if dist is not None and dist > tol:
            assert v.start_m is not None
            problems.append(f"{dist:.2f} m from its mission start {_xy(v.start_m)} (more than "
                            f"start_tolerance_m {tol:g} m)")
        if v.start_m is None:
            for o in mission.vehicles:
                other = o.start_m if o.start_m is not None else (
                    reported_m[o.vehicle_id] if o.vehicle_id < v.vehicle_id else None)
                if o is v or other is None:
                    continue
                gap = math.dist(at, other)
                if gap < v.radius_m + o.radius_m:
                    problems.append(f"{gap:.2f} m from vehicle {o.vehicle_id}'s start, closer "
                                    f"than their radii ({v.radius_m + o.radius_m:g} m)")
        if problems:
            out.lines.append(f"vehicle {v.vehicle_id} is at {_xy(at)}, "
                             + ", and ".join(problems))
        out.starts_m[v.vehicle_id] = v.start_m if v.start_m is not None else at
        out.vehicles.append({
            "id": v.vehicle_id, "start": "mission" if v.start_m is not None else "current",
            "reported_m": [round(at[0], 3), round(at[1], 3)],
            "mission_start_m": list(v.start_m) if v.start_m is not None else None,
            "distance_m": round(dist, 3) if dist is not None else None,
            "ok": not problems})
    return out


@dataclass(frozen=True)
class Preflight:
    """A passed pre-flight: the mission with every start known, the routes of the
    ``"current"`` vehicles, and the report's ``preflight`` section."""

    mission: Mission
    routes: dict[int, Path]
    report: dict[str, Any]


def run_preflight(mission: Mission, links: Mapping[int, Any],
                  geo_wait_s: float = 3.0, clock: Clock | None = None) -> Preflight:
    """Read every vehicle's position and geographic reference from its (ready) link,
    check them, and plan the ``"current"`` vehicles' routes; PreflightRefused (with the
    partial report as ``.report``) when anything does not hold. Nothing is commanded.
    The wait for geographic samples is on ``clock`` (the links' clock: simulated time in
    lockstep, where the vehicles send nothing while the ground station waits on the
    wall clock)."""
    clock = clock if clock is not None else MonotonicClock()
    deadline = clock.now() + geo_wait_s
    while clock.now() < deadline and not all(k.geo_samples() for k in links.values()):
        clock.sleep(0.05)  # bounded: GLOBAL_POSITION_INT comes at the status rate
    reported: dict[int, tuple[float, float]] = {}
    for vid, link in links.items():
        north, east, _ = link.telemetry().position_ned_m
        fix = link.geo_samples().get("GLOBAL_POSITION_INT")
        # a geographic mission places a vehicle by where it is on the Earth
        reported[vid] = (geo_to_map_m(mission.geo_origin, fix.lat_deg, fix.lon_deg)
                         if mission.geo_origin is not None and fix is not None
                         else (east, north))
    tol = mission.start_tolerance_m
    frame, frame_lines = frame_alignment(
        {vid: best_origin(link.geo_samples()) for vid, link in links.items()}, tol,
        mission.geo_origin)
    starts = check_starts(mission, reported)
    lines = frame_lines + starts.lines
    resolved = mission.with_starts(starts.starts_m)
    routes: dict[int, Path] = {}
    if not starts.lines:
        for vid in mission.current_starts:
            try:
                routes.update(plan_routes(resolved, ids={vid}))
            except MissionError as exc:
                lines.append(f"vehicle {vid} is at {_xy(starts.starts_m[vid])}, from where "
                             f"there is no route to its goal ({exc})")
    report = {"frame": frame, "start_tolerance_m": tol, "vehicles": starts.vehicles,
              "refused": lines}
    if lines:
        raise PreflightRefused(lines, report)
    return Preflight(resolved, routes, report)
