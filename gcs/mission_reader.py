"""Reading a mission file: each TOML table checked against its keys and the ranges of
`gcs.mission_model`, every problem one `MissionError` that names the file, the line, the
table and the key. `load_mission` is the only validation path.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import re
import sys
from collections.abc import Mapping
from pathlib import Path as FsPath
from typing import Any

from gcs.geo import geo_to_map_m
from gcs.mission_model import (
    COORD,
    CURRENT,
    FALLBACK_RANGE,
    LIMITS_TO_DWA,
    LOCAL_PLANNERS,
    MAX_DWA_STEPS,
    MAX_INFLATION_CELLS,
    MAX_NAME,
    MAX_POLYGON_POINTS,
    MAX_STRING,
    RANGES,
    Bound,
    BusSpec,
    Limits,
    Mission,
    MissionError,
    ObstacleSpec,
    SitlSpec,
    VehicleSpec,
    build_bus_config,
    controller_params,
    one_line,
    placement_problem,
    short_value,
)
from gcs.toml_reader import TableReader
from planner.errors import ConfigError, MapError, SwarmError
from planner.grid import (
    MAX_GRID_CELLS,
    grid_from_ascii,
    grid_from_polygons,
    load_geojson,
    load_map,
    read_text_file,
)
from planner.types import Grid

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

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
OWN_LIMITS = ("max_speed_m_s", "max_accel_m_s2", "max_climb_m_s")
"""The [limits] a [[vehicles]] table may tighten for that vehicle (a mixed fleet)."""
VEHICLE_KEYS = {"id", "connection", "start", "goal", "start_geo", "goal_geo", "altitude_m",
                "radius_m", "priority", *OWN_LIMITS}
OBSTACLE_KEYS = {"id", "start", "velocity_m_s", "radius_m", "waypoints", "speed_m_s", "loop"}
TOP_KEYS = {"mission", "map", "limits", "planner", "local_planner", "dwa", "conflict", "sitl",
            "bus", "vehicles", "obstacles", "safety", "passages"}


def _load_grid(r: TableReader, doc: Mapping[str, Any]
               ) -> tuple[Grid, tuple[float, float] | None]:
    """The map, and where its 0, 0 is on the Earth (``geo_origin``, or None)."""
    if "map" not in doc:
        raise r.fail("the mission has no [map] table (give file = ..., or size_m = [w, h])")
    t = r.table(doc, "map", MAP_KEYS)
    geo_origin = _geo_origin(r, t)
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
                # RFC 7946: [longitude, latitude] in WGS84 when the map is pinned to the
                # Earth; map-frame metres [x, y] otherwise
                to_map = None if geo_origin is None else (
                    lambda lon, lat: geo_to_map_m(geo_origin, lat, lon))
                extra = load_geojson(base / r.string(t, "geojson", "map"), size, res, origin,
                                     to_map)
                grid = Grid(grid.occupancy | extra.occupancy, res, origin, r.path.name)
    except (MapError, ConfigError) as exc:
        raise r.fail(str(exc), "map") from None
    return grid, geo_origin


def _parts(r: TableReader, raw: Any, table: str, key: str, parts: tuple[str, ...]) -> list[float]:
    """``raw`` as one number per part, each in ``RANGES['table.key.part']``."""
    names = ", ".join(parts)
    if not isinstance(raw, list) or len(raw) != len(parts):
        raise r.fail(f"must be [{names}], got {short_value(raw)}", table, key)
    for part, value in zip(parts, raw, strict=True):
        problem = RANGES[f"{table}.{key}.{part}"].problem(value)
        if problem:
            raise r.fail(f"[{names}]: {part} {problem}", table, key)
    return [float(v) for v in raw]


def _geo_origin(r: TableReader, map_table: Mapping[str, Any]) -> tuple[float, float] | None:
    raw = map_table.get("geo_origin")
    if raw is None:
        return None
    lat, lon = _parts(r, raw, "map", "geo_origin", ("lat_deg", "lon_deg"))
    return (lat, lon)


def _numbers(v: Any, n: int, bound: Bound) -> list[float] | None:
    """``v`` as ``n`` numbers within ``bound``, or None."""
    if not isinstance(v, list) or len(v) != n or any(bound.problem(c) for c in v):
        return None
    return [float(c) for c in v]


def _obstacle_polygon(r: TableReader, ob: Any, k: int) -> Any:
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
        raise r.fail(f"obstacle {k}: unknown key {short_value(extra[0])} for a {kinds[0]}",
                     "map", "obstacles")
    if "box" in ob:
        b = _numbers(ob["box"], 4, coord)
        if b is None or b[0] >= b[2] or b[1] >= b[3]:
            raise r.fail(f"obstacle {k}: box must be [xmin, ymin, xmax, ymax] with "
                         f"xmin < xmax, ymin < ymax, each in {coord.text()}; got "
                         f"{short_value(ob['box'])}", "map", "obstacles")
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
    r = TableReader(p, text)
    unknown = sorted(set(doc) - TOP_KEYS)
    if unknown:
        raise r.fail(f"unknown table '{one_line(unknown[0], 60)}' (known: "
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

    grid, geo_origin = _load_grid(r, doc)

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

    vehicles = _vehicles(r, doc, grid, margin, limits, geo_origin)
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


def _build_run_config(r: TableReader, mission: Mission) -> None:
    """Build what ``swarm run`` builds from the mission, without opening a socket, so
    that a combination it would refuse is refused here (by check and run alike)."""
    controller_params(mission)  # DWA, conflict and controller parameters together
    try:
        build_bus_config(mission)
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


def _bus(r: TableReader, doc: Mapping[str, Any]) -> BusSpec:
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


def _sitl(r: TableReader, doc: Mapping[str, Any], vehicles: tuple[VehicleSpec, ...]) -> SitlSpec:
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


def _signing_key(r: TableReader, t: Mapping[str, Any], table: str) -> bytes:
    hexkey = r.string(t, "signing_key", table)
    try:
        key = bytes.fromhex(hexkey)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise r.fail("must be 64 hex digits (a 32-byte MAVLink 2 signing key)", table,
                     "signing_key")
    return key


def _faults(r: TableReader, st: Mapping[str, Any],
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
            raise bad(f"unknown field {short_value(unknown[0])} (known: "
                      f"{', '.join(sorted(FAULT_KEYS))})")
        vid = f.get("vehicle")
        if isinstance(vid, bool) or not isinstance(vid, int) or vid not in ids:
            raise bad(f"'vehicle' must be the id of a vehicle of this mission "
                      f"({', '.join(str(i) for i in sorted(ids))}), got {short_value(vid)}")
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
                    raise bad(f"{key} must be true or false, got {short_value(f[key])}")
                kw[key] = f[key]
        if "cut" in f:
            cut = _numbers(f["cut"], 2, RANGES["sitl.faults.cut"])
            if cut is None or not cut[0] < cut[1]:
                raise bad(f"cut must be [t1_s, t2_s] with t1 < t2, each in "
                          f"{RANGES['sitl.faults.cut'].text()}; got {short_value(f['cut'])}")
            kw["cut"] = (cut[0], cut[1])
        try:
            out.append((vid, FaultConfig(**kw)))
        except (TypeError, ValueError) as exc:
            raise bad(str(exc)) from None
    return tuple(out)


def _str_list(r: TableReader, t: Mapping[str, Any], key: str, table: str) -> list[str]:
    v = t.get(key, [])
    if (not isinstance(v, list) or not all(isinstance(s, str) and len(s) <= MAX_STRING
                                           for s in v)):
        raise r.fail("must be a list of strings", table, key)
    return v


_TYPE_CHECKS: dict[str, tuple[str, Any]] = {
    "str": ("a string", lambda v: isinstance(v, str)),
    "bool": ("true or false", lambda v: isinstance(v, bool)),
}


def _param_table(r: TableReader, t: Any, name: str) -> dict[str, Any]:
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
                raise r.fail(f"must be {what}, got {short_value(value)}", name, key)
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


def _own_limits(r: TableReader, v: Mapping[str, Any], limits: Limits, k: int,
                label: str) -> dict[str, float]:
    """A vehicle's own limits: each in its range and at most the fleet's [limits] value
    (which stays the fastest vehicle's: the conflict rules size their field by it)."""
    own: dict[str, float] = {}
    for key in OWN_LIMITS:
        if key not in v:
            continue
        value = r.number(v, key, "vehicles", index=k, label=label)
        fleet = getattr(limits, key)
        if value > fleet:
            raise r.fail(f"{value:g} is above the fleet's [limits] {key} = {fleet:g}; raise "
                         "[limits] (the fastest vehicle's) or lower this one", "vehicles", key,
                         k, label)
        own[key] = value
    return own


def _geo_point(r: TableReader, v: Mapping[str, Any], key: str,
               geo_origin: tuple[float, float] | None, k: int,
               label: str) -> tuple[float, float]:
    """``start_geo``/``goal_geo`` = [lat_deg, lon_deg] as map metres (x east, y north)."""
    if geo_origin is None:
        raise r.fail("a point in latitude and longitude needs [map] geo_origin = [lat_deg, "
                     "lon_deg], the map's 0, 0 on the Earth", "vehicles", key, k, label)
    raw = v[key]
    lat_b, lon_b = RANGES["map.geo_origin.lat_deg"], RANGES["map.geo_origin.lon_deg"]
    if (not isinstance(raw, list) or len(raw) != 2 or lat_b.problem(raw[0])
            or lon_b.problem(raw[1])):
        raise r.fail(f"must be [lat_deg, lon_deg] with lat_deg in {lat_b.text()} and lon_deg in "
                     f"{lon_b.text()}, got {short_value(raw)}", "vehicles", key, k, label)
    x, y = geo_to_map_m(geo_origin, float(raw[0]), float(raw[1]))
    if COORD.problem(x) or COORD.problem(y):
        raise r.fail(f"{short_value(raw)} is farther than 1000 km from [map] geo_origin",
                     "vehicles", key, k, label)
    return (x, y)


def _vehicles(r: TableReader, doc: Mapping[str, Any], grid: Grid,
              margin_m: float, limits: Limits,
              geo_origin: tuple[float, float] | None = None) -> tuple[VehicleSpec, ...]:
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
        label = r.entry(v, "vehicles", k, VEHICLE_KEYS)
        vid = v.get("id")
        if isinstance(vid, bool) or not isinstance(vid, int) or not 1 <= vid <= 254:
            raise r.fail(f"must be a whole number 1..254 (the MAVLink system ID), got "
                         f"{short_value(vid)}", "vehicles", "id", k, label)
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
        for which in ("start", "goal"):
            if which in v and f"{which}_geo" in v:
                raise r.fail(f"give {which} (map metres) or {which}_geo (latitude, longitude), "
                             "not both", "vehicles", f"{which}_geo", k, label)
        if isinstance(v.get("start"), str) and v["start"] != CURRENT:
            raise r.fail(f'must be [x, y] in metres or "{CURRENT}", got {short_value(v["start"])}',
                         "vehicles", "start", k, label)
        start = (None if v.get("start") == CURRENT
                 else _geo_point(r, v, "start_geo", geo_origin, k, label) if "start_geo" in v
                 else r.point(v, "start", "vehicles", index=k, label=label))
        goal = (_geo_point(r, v, "goal_geo", geo_origin, k, label) if "goal_geo" in v
                else r.point(v, "goal", "vehicles", index=k, label=label))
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
        out.append(VehicleSpec(vid, conn, start, goal, alt, radius, prio,
                               **_own_limits(r, v, limits, k, label)))
    return tuple(out)


_URL_NET = re.compile(r"(udpout|udpin|udp|tcp):(.*):(\d+)")
_URL_SERIAL = re.compile(r"(?:serial:)?(/dev/[^:,\s]+|COM\d+)(?:[:,](\d+))?", re.IGNORECASE)
_URL_HOST = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?|[0-9A-Fa-f:.]*:[0-9A-Fa-f:.]*")


def _url_endpoint(url: str) -> tuple[str, str | None]:
    """The endpoint a vehicle URL binds or reaches ("udp:14550", "tcp:5760",
    "/dev/ttyACM0") and None, or ("", why the URL is not one ``swarm run`` can open)."""
    usage = (f"{short_value(url)} is not a connection URL; use 'fake', 'udpout:HOST:PORT', "
             "'udpin:HOST:PORT', 'tcp:HOST:PORT' or '/dev/DEVICE:BAUD'")
    m = _URL_NET.fullmatch(url)
    if m:
        scheme, host, port_text = m.groups()
        if not (host == "" and scheme in ("udpin", "udp")) and not _URL_HOST.fullmatch(host):
            return "", f"{usage} (bad host {short_value(host)})"
        problem = RANGES["vehicles.connection.port"].problem(int(port_text))
        if problem:
            return "", f"{short_value(url)}: port {problem}"
        return f"{'tcp' if scheme == 'tcp' else 'udp'}:{int(port_text)}", None
    m = _URL_SERIAL.fullmatch(url)
    if m:
        if m.group(2) is not None:
            problem = RANGES["vehicles.connection.baud"].problem(int(m.group(2)))
            if problem:
                return "", f"{short_value(url)}: baud rate {problem}"
        return m.group(1), None
    return "", usage


def _obstacles(r: TableReader, doc: Mapping[str, Any]) -> tuple[ObstacleSpec, ...]:
    raw = doc.get("obstacles", [])
    if not isinstance(raw, list):
        raise r.fail("must be a list of [[obstacles]] tables", "obstacles")
    out = []
    for k, o in enumerate(raw):
        label = r.entry(o, "obstacles", k, OBSTACLE_KEYS)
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
                             f", got {short_value(w)}", "obstacles", "waypoints", k, label)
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
