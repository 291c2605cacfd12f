"""Property: any TOML document gives a Mission or one located MissionError, never another
exception, a warning or a multi-line message.

The documents are shaped like missions (the tables and fields `gcs.mission` knows, in
their places) so that most of them get deep into the loader, with values drawn from
plausible ones and from the hostile ones of issue 10: NaN, +-inf, 1e308, 1e-300,
negative, huge integers and strings, wrong types, unknown fields, missing tables.

CI runs the derandomized profile ``mission-fuzz`` (300 examples, the same every run);
set ``SWARM_FUZZ_PROFILE=mission-fuzz-explore`` for a longer random search.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path
from typing import Any

import pytest
import tomllib
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs.mission import (
    BUS_KEYS,
    FAULT_KEYS,
    LIMIT_KEYS,
    MISSION_KEYS,
    OBSTACLE_KEYS,
    SITL_KEYS,
    VEHICLE_KEYS,
    Mission,
    MissionError,
    load_mission,
    param_fields,
)

settings.register_profile(
    "mission-fuzz", derandomize=True, max_examples=300, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile(
    "mission-fuzz-explore", max_examples=3000, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
PROFILE = settings.get_profile(os.environ.get("SWARM_FUZZ_PROFILE", "mission-fuzz"))

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with the files the generated maps may name."""
    d = tmp_path_factory.mktemp("mission-fuzz")
    (d / "small.map").write_text("type octile\nheight 4\nwidth 6\nmap\n......\n..@@..\n"
                                 "......\n......\n")
    (d / "small.txt").write_text("......\n..##..\n......\n")
    (d / "obstacles.geojson").write_text(
        '{"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": '
        '{"type": "Polygon", "coordinates": [[[1, 1], [2, 1], [2, 2], [1, 1]]]}}]}')
    creds = d / "bus.credentials"
    creds.write_text("gcs:secret\nagent:other\n")
    creds.chmod(0o600)
    load_mission(REPO / "examples" / "crossing3.toml")  # imports done outside the property
    return d

# ------------------------------------------------------------------ a TOML writer

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else _string(k)


def _string(s: str) -> str:
    out = []
    for c in s:
        if c in '"\\':
            out.append("\\" + c)
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict[str, Any]) -> str:
    """Top-level tables as [table], lists of tables as [[table]], the rest inline."""
    lines: list[str] = []
    scalars = {k: v for k, v in doc.items() if not isinstance(v, (dict, list))
               or (isinstance(v, list) and not (v and all(isinstance(x, dict) for x in v)))}
    for k, v in scalars.items():
        lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in doc.items():
        if k in scalars:
            continue
        if isinstance(v, dict):
            lines.append(f"\n[{_key(k)}]")
            lines += [f"{_key(f)} = {_value(x)}" for f, x in v.items()]
        else:
            for item in v:
                lines.append(f"\n[[{_key(k)}]]")
                lines += [f"{_key(f)} = {_value(x)}" for f, x in item.items()]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ strategies

HOSTILE_FLOATS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-300, 1e155, -1.0, 0.0,
                  -0.0, 5e-324, 1e6, 1e7]
HOSTILE_INTS = [0, -1, 2**63 - 1, -(2**63), 65536, 99999, 255, 10**9]

scalar = st.one_of(
    st.sampled_from(HOSTILE_FLOATS), st.sampled_from(HOSTILE_INTS),
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-(2**63), 2**63 - 1),
    st.booleans(), st.text(max_size=12),
    st.integers(0, 200_000).map(lambda n: "x" * n),
)
weird = st.recursive(scalar, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)


def number(lo: float, hi: float) -> st.SearchStrategy[Any]:
    """Mostly a plausible number, sometimes a hostile one or another type."""
    return st.one_of(st.floats(lo, hi), st.floats(lo, hi), st.integers(int(lo), int(hi)),
                     st.sampled_from(HOSTILE_FLOATS), weird)


def point(lo: float, hi: float) -> st.SearchStrategy[Any]:
    return st.one_of(st.lists(number(lo, hi), min_size=2, max_size=2),
                     st.lists(number(lo, hi), max_size=3), weird)


def table(fields: dict[str, st.SearchStrategy[Any]]) -> st.SearchStrategy[dict[str, Any]]:
    """A table with some of ``fields``, now and then an unknown one."""
    return st.fixed_dictionaries({}, optional={**fields, "bogus_field": weird})


def param_table(name: str) -> st.SearchStrategy[dict[str, Any]]:
    fields: dict[str, st.SearchStrategy[Any]] = {}
    for key, f in param_fields(name).items():
        kind = str(f.type)
        fields[key] = (st.one_of(st.text(max_size=10), st.sampled_from(["starboard"]), weird)
                       if kind == "str" else number(-2, 20))
    if name == "local_planner":
        fields["name"] = st.one_of(st.sampled_from(["dwa", "dwa-jps"]), weird)
    return table(fields)


obstacle_shape = st.one_of(
    st.fixed_dictionaries({"box": st.lists(number(-5, 40), min_size=4, max_size=4)}),
    st.fixed_dictionaries({"polygon": st.lists(point(-5, 40), max_size=5)}),
    st.fixed_dictionaries({"center": point(-5, 40)}, optional={"radius_m": number(-1, 10)}),
    weird,
)
connection = st.one_of(
    st.just("fake"), st.just("fake"),
    st.builds("udpout:127.0.0.1:{}".format, st.integers(-10, 70000)),
    st.builds("udpin:0.0.0.0:{}".format, st.integers(0, 70000)),
    st.sampled_from(["tcp:localhost:5760", "/dev/ttyUSB0,57600", "/dev/ttyACM0:0",
                     "serial please", "udpbcast:1.2.3.4:5", "tcp::1", ""]),
    weird,
)
VEHICLE_FIELDS: dict[str, st.SearchStrategy[Any]] = {
    "id": st.one_of(st.integers(1, 6), weird),
    "connection": connection,
    "start": st.one_of(point(-2, 40), st.sampled_from(["current", "Current"])),
    "goal": point(-2, 40),
    "altitude_m": number(-1, 600), "radius_m": number(-1, 60),
    "priority": st.one_of(st.integers(-5, 5), weird),
    "start_geo": st.one_of(point(-100, 100), weird), "goal_geo": st.one_of(point(-100, 100), weird),
    "max_speed_m_s": number(-1, 60), "max_accel_m_s2": number(-1, 60),
    "max_climb_m_s": number(-1, 30),
}
vehicle = table(VEHICLE_FIELDS)
endpoint = st.one_of(
    st.sampled_from(["tcp/127.0.0.1:7447", "udp/127.0.0.2:7447", "tcp/[::1]:7447",
                     "tcp/127.0.0.1:0", "tcp/host:99999", "garbage", "tcp/:1", ""]),
    st.text(max_size=20))
FAULT_FIELDS: dict[str, st.SearchStrategy[Any]] = {
    "vehicle": st.one_of(st.integers(0, 7), weird),
    "loss_in": number(-1, 2), "loss_out": number(-1, 2), "latency_s": number(-1, 20),
    "cut": point(-5, 50), "mute_commands": st.one_of(st.booleans(), weird),
    "no_gps": st.one_of(st.booleans(), weird),
}
fault = table(FAULT_FIELDS)
MISSION_FIELDS: dict[str, st.SearchStrategy[Any]] = {
    "name": st.one_of(st.sampled_from(["fuzz", "a-b_c", "bad name", ""]), weird),
    "time_limit_s": number(-1, 1e5), "arrival_radius_m": number(-1, 200),
    "ready_timeout_s": number(-1, 4000), "start_tolerance_m": number(-1, 200),
    "output_dir": st.one_of(st.sampled_from(["out", "a\x00b"]), weird),
    "signing_key": st.one_of(st.just("ab" * 32), st.text(max_size=70), weird),
}
SITL_FIELDS: dict[str, st.SearchStrategy[Any]] = {
    "autopilot": st.one_of(st.sampled_from(["px4", "ardupilot", "betaflight"]), weird),
    "speedup": number(-1, 200), "home": st.one_of(
        st.tuples(number(-100, 100), number(-200, 200), number(-600, 10000)).map(list),
        weird),
    "faults": st.one_of(st.lists(fault, max_size=3), weird),
    "signing_key": st.one_of(st.just("cd" * 32), weird),
}
BUS_FIELDS: dict[str, st.SearchStrategy[Any]] = {
    "mode": st.one_of(st.sampled_from(["peer", "client", "router"]), weird),
    "connect": st.one_of(st.lists(endpoint, max_size=2), weird),
    "listen": st.one_of(st.lists(endpoint, max_size=2), weird),
    "credentials_file": st.one_of(st.sampled_from(["bus.credentials", "missing", "",
                                                   "a\x00b"]), weird),
    "user": st.one_of(st.sampled_from(["gcs", "agent", "", "a:b"]), weird),
    "access_control": st.one_of(st.booleans(), weird),
}
OBSTACLE_FIELDS: dict[str, st.SearchStrategy[Any]] = {
    "id": st.one_of(st.text(max_size=8), weird), "start": point(-5, 40),
    "velocity_m_s": point(-3, 3), "radius_m": number(-1, 5),
    "waypoints": st.one_of(st.lists(point(-5, 40), max_size=3), weird),
    "speed_m_s": number(-1, 5), "loop": st.one_of(st.booleans(), weird),
}
map_table = st.one_of(
    st.fixed_dictionaries(
        {"size_m": point(-1, 60)},
        optional={"resolution_m": number(-0.5, 5), "origin_m": point(-10, 10),
                  "obstacles": st.one_of(st.lists(obstacle_shape, max_size=4), weird),
                  "geojson": st.sampled_from(["obstacles.geojson", "missing.geojson"]),
                  "geo_origin": point(-200, 200), "bogus_field": weird}),
    st.fixed_dictionaries({"ascii": st.one_of(
        st.sampled_from(["......\n..##..\n......", "", "?", "#"]), st.text(max_size=30))},
        optional={"resolution_m": number(-0.5, 5), "obstacles": weird}),
    st.fixed_dictionaries({"file": st.one_of(
        st.sampled_from(["small.map", "small.txt", "missing.map", "x.png", "", "\x00.map"]),
        st.text(max_size=10))}, optional={"resolution_m": number(-0.5, 5),
                                          "origin_m": point(-10, 10)}),
    weird,
)
TABLES: dict[str, st.SearchStrategy[Any]] = {
    "mission": table(MISSION_FIELDS),
    "map": map_table,
    "limits": table({k: number(-1, 60) for k in LIMIT_KEYS}),
    "planner": table({"name": st.one_of(st.sampled_from(["astar", "jps", "jps-los", "rrt"]),
                                        weird),
                      "margin_m": number(-1, 12)}),
    "local_planner": param_table("local_planner"),
    "dwa": param_table("dwa"),
    "conflict": param_table("conflict"),
    "safety": param_table("safety"),
    "passages": param_table("passages"),
    "sitl": table(SITL_FIELDS),
    "bus": table(BUS_FIELDS),
    "vehicles": st.one_of(st.lists(vehicle, min_size=1, max_size=4), st.just([]), weird),
    "obstacles": st.one_of(st.lists(table(OBSTACLE_FIELDS), max_size=2), weird),
}

free_form = st.fixed_dictionaries(
    {"map": TABLES["map"], "vehicles": TABLES["vehicles"]},
    optional={**{k: v for k, v in TABLES.items() if k not in ("map", "vehicles")},
              "unknown_table": weird},
).flatmap(lambda doc: st.sets(st.sampled_from(sorted(doc)), max_size=2).map(
    lambda drop: {k: v for k, v in doc.items() if k not in drop}))  # missing tables


@st.composite
def plausible(draw: st.DrawFn) -> dict[str, Any]:
    """A mission that should load: a walled map, 1-3 vehicles crossing it, and some of
    the optional tables with ordinary values."""
    w, h = draw(st.integers(8, 40)), draw(st.integers(8, 40))
    doc: dict[str, Any] = {
        "mission": {"name": "fuzz", "time_limit_s": 120},
        "map": {"size_m": [w, h], "resolution_m": draw(st.sampled_from([0.25, 0.5, 1.0])),
                "obstacles": [{"box": [w * 0.4, h * 0.3, w * 0.6, h * 0.7]},
                              {"center": [w * 0.5, h * 0.85], "radius_m": 0.5}]},
    }
    n = draw(st.integers(1, 3))
    doc["vehicles"] = [{"id": k + 1, "start": [1.5, 1.5 + k * (h - 3) / max(n - 1, 1)],
                        "goal": [w - 1.5, 1.5 + k * (h - 3) / max(n - 1, 1)],
                        "radius_m": 0.4, "altitude_m": 5, "connection": "fake"}
                       for k in range(n)]
    optional = {
        "limits": {"max_speed_m_s": 2.0, "max_accel_m_s2": 2.0, "max_yaw_rate_rad_s": 1.5,
                   "max_climb_m_s": 1.0},
        "planner": {"name": "jps-los", "margin_m": 0.1},
        "local_planner": {"name": "dwa", "stall_time_s": 5.0, "max_obstacles": 12},
        "dwa": {"horizon_s": 2.0, "predict_dt_s": 0.1, "v_samples": 7},
        "conflict": {"horizon_s": 4.0, "side_policy": "starboard"},
        "sitl": {"speedup": 2.0, "home": [47.4, 8.5, 400.0],
                 "faults": [{"vehicle": 1, "loss_in": 0.1, "cut": [1.0, 2.0]}]},
        "bus": {"mode": "peer", "connect": ["tcp/127.0.0.1:7447"],
                "listen": ["tcp/127.0.0.1:0"], "credentials_file": "bus.credentials",
                "user": "gcs"},
        "obstacles": [{"id": "o1", "start": [w / 2, 1.0], "velocity_m_s": [0.0, 0.5],
                       "radius_m": 0.5},
                      {"start": [2.0, h / 2], "waypoints": [[2.0, h / 2], [w - 2.0, h / 2]],
                       "speed_m_s": 0.8, "loop": True}],
    }
    for name in draw(st.sets(st.sampled_from(sorted(optional)))):
        doc[name] = optional[name]
    return doc


# where a mutation may write: every field the loader knows, in its table
ADDABLE: list[tuple[Any, ...]] = [
    *(("mission", k) for k in MISSION_FIELDS), *(("limits", k) for k in LIMIT_KEYS),
    *(("map", k) for k in ("size_m", "resolution_m", "origin_m", "obstacles", "geojson",
                           "file", "ascii", "geo_origin")),
    ("map", "obstacles", 0, "box", 0), ("map", "obstacles", 1, "radius_m"),
    ("planner", "name"), ("planner", "margin_m"),
    *((t, k) for t in ("local_planner", "dwa", "conflict", "safety", "passages")
      for k in param_fields(t)),
    *(("sitl", k) for k in SITL_FIELDS), *(("sitl", "faults", 0, k) for k in FAULT_FIELDS),
    *(("bus", k) for k in BUS_FIELDS), ("bus", "connect", 0),
    *(("vehicles", i, k) for i in (0, 1) for k in VEHICLE_FIELDS),
    *(("obstacles", i, k) for i in (0, 1) for k in OBSTACLE_FIELDS),
    ("obstacles", 1, "waypoints", 1, 0), ("sitl", "home", 2), ("vehicles", 1, "start", 0),
]
DELETE = object()
hostile = st.one_of(st.sampled_from(HOSTILE_FLOATS), st.sampled_from(HOSTILE_INTS),
                    number(-2, 100), weird, st.just(DELETE))


def mutate(doc: dict[str, Any], path: tuple[Any, ...], value: Any) -> None:
    """Set (or delete) ``doc[path]`` where the containers on the way exist."""
    node: Any = doc
    for step, after in zip(path[:-1], path[1:], strict=True):
        if isinstance(node, dict) and isinstance(step, str):
            if step not in node:  # a missing table (or list of tables) is created
                node[step] = [{}] if isinstance(after, int) else {}
            node = node[step]
        elif isinstance(node, list) and isinstance(step, int) and step < len(node):
            node = node[step]
        else:
            return
    last = path[-1]
    if isinstance(node, dict) and isinstance(last, str):
        if value is DELETE:
            node.pop(last, None)
        else:
            node[last] = value
    elif isinstance(node, list) and isinstance(last, int) and last < len(node):
        if value is DELETE:
            del node[last]
        else:
            node[last] = value


@st.composite
def mutated(draw: st.DrawFn) -> dict[str, Any]:
    """A plausible mission with one to three fields set to hostile values or removed."""
    doc = draw(plausible())
    for _ in range(draw(st.integers(1, 3))):
        mutate(doc, draw(st.sampled_from(ADDABLE)), draw(hostile))
    return doc


missions = st.one_of(mutated(), mutated(), mutated(), free_form)


def outcome(doc: dict[str, Any], work: Path) -> str:
    """'mission', 'error' (one MissionError, one line) or what else happened."""
    path = work / "fuzz.toml"
    path.write_text(to_toml(doc), encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            result = load_mission(path)
        except MissionError as exc:
            text = str(exc)
            return "error" if "\n" not in text and text.startswith(str(path)) else \
                f"badly formed MissionError: {text!r}"
        except BaseException as exc:  # noqa: BLE001 - the property is about these
            return f"{type(exc).__name__}: {exc}"
    return "mission" if isinstance(result, Mission) else f"returned {result!r}"


@PROFILE
@given(doc=missions)
def test_any_mission_document_loads_or_gives_one_mission_error(doc, work):
    assert outcome(doc, work) in ("mission", "error")


@settings(PROFILE, max_examples=100)
@given(doc=plausible())
def test_plausible_missions_load(doc, work):
    assert outcome(doc, work) == "mission"


@settings(PROFILE, max_examples=100)
@given(doc=missions)
def test_the_generator_writes_valid_toml(doc):
    assert isinstance(tomllib.loads(to_toml(doc)), dict)


@pytest.mark.parametrize(("fields", "known"), [
    (MISSION_FIELDS, MISSION_KEYS), (SITL_FIELDS, SITL_KEYS), (BUS_FIELDS, BUS_KEYS),
    (FAULT_FIELDS, FAULT_KEYS), (VEHICLE_FIELDS, VEHICLE_KEYS),
    (OBSTACLE_FIELDS, OBSTACLE_KEYS), ({k: None for k in LIMIT_KEYS}, LIMIT_KEYS),
], ids=["mission", "sitl", "bus", "faults", "vehicles", "obstacles", "limits"])
def test_the_generator_fuzzes_every_field_the_loader_knows(fields, known):
    assert set(fields) == known
