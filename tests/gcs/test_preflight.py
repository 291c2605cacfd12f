"""Pre-flight (issue 17): fly from where the vehicles really are, or refuse before arming.

Unit tests check the comparison itself (origins, tolerances, placement); the integration
tests run real UDP MAVLink to sitl_fake vehicles started here or by ``swarm sitl``, and
``swarm run`` as a user runs it."""

from __future__ import annotations

import contextlib
import json
import math
import re
import signal
import subprocess
import textwrap
from pathlib import Path

import pytest

from gcs.mission import MissionError, load_mission
from gcs.preflight import (
    SHARED_FRAME,
    Origin,
    PreflightRefused,
    check_starts,
    frame_alignment,
    origin_of,
    run_preflight,
)
from gcs.routes import plan_routes
from links.mavlink import MavlinkConnection
from links.vehicle_link import GeoSample
from sitl_fake import FakeSwarm, free_udp_ports
from tests.gcs.test_run import SWARM, swarm_run

HOME = (47.397742, 8.545594, 488.0)
R_EARTH_M = 6378137.0  # sitl_fake's flat-earth radius


def shifted(origin: tuple[float, float, float], north_m: float, east_m: float) -> Origin:
    lat = origin[0] + math.degrees(north_m / R_EARTH_M)
    lon = origin[1] + math.degrees(east_m / (R_EARTH_M * math.cos(math.radians(origin[0]))))
    return Origin(lat, lon, origin[2], "HOME_POSITION")


def mission_text(vehicles: list[dict], *, extra_map: str = "", tolerance_m: float | None = None,
                 speedup: float = 4.0) -> str:
    """A 20 x 12 m map whose origin is at (-5, -5): sitl_fake's default spawn line
    (north 0, east 2 k) lies well inside it."""
    text = textwrap.dedent(f"""
        [mission]
        name = "pre"
        time_limit_s = 120
        {f'start_tolerance_m = {tolerance_m}' if tolerance_m is not None else ''}
        [map]
        size_m = [20, 12]
        origin_m = [-5, -5]
        resolution_m = 0.25
        {extra_map}
        [sitl]
        speedup = {speedup}
        """)
    for v in vehicles:
        start = '"current"' if v["start"] == "current" else f"[{v['start'][0]}, {v['start'][1]}]"
        text += (f"\n[[vehicles]]\nid = {v['id']}\nconnection = \"{v['connection']}\"\n"
                 f"start = {start}\ngoal = [{v['goal'][0]}, {v['goal'][1]}]\naltitude_m = 3\n")
    return text


def write_mission(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "pre.toml"
    p.write_text(text)
    return p


# ------------------------------------------------------------------ the comparison, pure

def test_origin_of_undoes_the_local_offset_of_a_sample() -> None:
    # a HOME_POSITION 30 m north and 40 m east of the origin, as sitl_fake encodes it
    home = shifted(HOME, 30.0, 40.0)
    sample = GeoSample("HOME_POSITION", home.lat_deg, home.lon_deg, HOME[2], 30.0, 40.0, 0.0)
    o = origin_of(sample)
    assert o.source == "HOME_POSITION"
    assert (o.lat_deg, o.lon_deg) == pytest.approx(HOME[:2], abs=1e-9)  # < 0.1 mm
    assert o.alt_m == pytest.approx(HOME[2])


@pytest.mark.parametrize(("offset_m", "refused"), [(0.99, False), (1.01, True)])
def test_an_origin_just_inside_the_tolerance_is_shared_just_outside_refused(offset_m, refused):
    origins = {1: shifted(HOME, 0, 0), 2: shifted(HOME, 0.2, 0), 3: shifted(HOME, 0, offset_m)}
    frame, lines = frame_alignment(origins, 1.0)
    if refused:
        assert len(lines) == 1
        assert lines[0].startswith("vehicle 3's LOCAL_NED origin")
        assert f"is {offset_m:.2f} m from the one vehicles 1, 2 share" in lines[0]
        assert frame["alignment"] == "mixed"
    else:
        assert lines == []
        assert frame["alignment"] == SHARED_FRAME
        assert frame["spread_m"] == pytest.approx(offset_m, abs=1e-3)


def test_the_origin_most_vehicles_share_is_the_reference() -> None:
    # vehicle 1 is the odd one out: it is the one named, not the two that agree
    origins = {1: shifted(HOME, 50, 0), 2: shifted(HOME, 0, 0), 3: shifted(HOME, 0, 0.5)}
    _, lines = frame_alignment(origins, 1.0)
    assert [ln.split("'")[0] for ln in lines] == ["vehicle 1"]
    assert "is 50.00 m from the one vehicles 2, 3 share" in lines[0]


@pytest.mark.parametrize(("offset_m", "refused"), [(0.99, False), (1.01, True)])
def test_a_geographic_mission_is_the_reference_for_every_origin(offset_m, refused):
    # both vehicles agree with each other, but not with the map's geo_origin when refused
    origins = {1: shifted(HOME, offset_m, 0), 2: shifted(HOME, offset_m, 0.0)}
    frame, lines = frame_alignment(origins, 1.0, geo_origin=HOME[:2])
    if refused:
        assert [ln.split("'")[0] for ln in lines] == ["vehicle 1", "vehicle 2"]
        assert f"is {offset_m:.2f} m from [map] geo_origin (47.3977420, 8.5455940)" in lines[0]
        assert frame["alignment"] == "mixed"
    else:
        assert lines == [] and frame["alignment"] == "geographic"
    _, lines = frame_alignment({1: None}, 1.0, geo_origin=HOME[:2])  # one vehicle, unknown
    assert len(lines) == 1 and "cannot be matched with the map's" in lines[0]


def test_an_unknown_origin_is_refused_with_two_vehicles_not_with_one() -> None:
    _, lines = frame_alignment({1: shifted(HOME, 0, 0), 2: None}, 1.0)
    assert len(lines) == 1 and lines[0].startswith("vehicle 2 reports no geographic position")
    frame, lines = frame_alignment({1: None}, 1.0)
    assert lines == [] and frame["alignment"] == "unknown"


def unit_mission(tmp_path: Path, starts: list) -> object:
    vehicles = [{"id": k + 1, "connection": f"udpout:127.0.0.1:{15000 + k}", "start": s,
                 "goal": [12, 5 - 3 * k]} for k, s in enumerate(starts)]
    return load_mission(write_mission(tmp_path, mission_text(
        vehicles, extra_map="obstacles = [ { box = [4, -3, 6, -1] } ]")))


@pytest.mark.parametrize(("offset_m", "refused"), [(0.99, False), (1.01, True)])
def test_a_start_just_inside_the_tolerance_passes_just_outside_is_refused(
        tmp_path, offset_m, refused):
    m = unit_mission(tmp_path, [[0, 0], [0, 3]])
    got = check_starts(m, {1: (0.0, 0.0), 2: (offset_m, 3.0)})
    if refused:
        assert got.lines == [f"vehicle 2 is at x={offset_m:.2f}, y=3.00 m, {offset_m:.2f} m from "
                             "its mission start x=0.00, y=3.00 m (more than start_tolerance_m "
                             "1 m)"]
    else:
        assert got.lines == []
    assert [v["ok"] for v in got.vehicles] == [True, not refused]
    assert got.vehicles[1]["distance_m"] == pytest.approx(offset_m)
    assert got.starts_m == {1: (0.0, 0.0), 2: (0.0, 3.0)}  # a written start stays written


@pytest.mark.parametrize(("at", "why"), [
    ((5.0, -2.0), "which is inside an obstacle"),
    ((3.6, -2.0), "which is closer than radius_m + margin (0.6 m) to an obstacle"),
    ((-5.5, 0.0), "which is outside the 20 x 12 m map"),
])
def test_a_current_start_inside_an_obstacle_or_off_the_map_is_refused(tmp_path, at, why):
    m = unit_mission(tmp_path, [[0, 0], "current"])
    got = check_starts(m, {1: (0.0, 0.0), 2: at})
    assert got.lines == [f"vehicle 2 is at x={at[0]:.2f}, y={at[1]:.2f} m, {why}"]


def test_a_vehicle_inside_an_obstacle_is_refused_even_within_the_tolerance(tmp_path):
    m = unit_mission(tmp_path, [[3.5, 0.0]])  # 1 m above the box's top edge (y = -1)
    got = check_starts(m, {1: (3.5, -0.9)}, tolerance_m=1.0)  # 0.9 m: within tolerance
    assert got.lines == ["vehicle 1 is at x=3.50, y=-0.90 m, which is closer than radius_m + "
                         "margin (0.6 m) to an obstacle"]


def test_a_current_start_is_resolved_and_kept_apart_from_the_others(tmp_path):
    m = unit_mission(tmp_path, [[0, 0], "current", "current"])
    got = check_starts(m, {1: (0.0, 0.0), 2: (2.0, 0.0), 3: (2.9, 0.0)})
    # vehicle 3 is 0.9 m from vehicle 2 (radii 0.5 + 0.5): refused, vehicle 2 is not
    assert got.lines == ["vehicle 3 is at x=2.90, y=0.00 m, 0.90 m from vehicle 2's start, "
                         "closer than their radii (1 m)"]
    got = check_starts(m, {1: (0.0, 0.0), 2: (2.0, 0.0), 3: (2.0, 3.0)})
    assert got.lines == []
    resolved = m.with_starts(got.starts_m)
    assert resolved.current_starts == ()
    routes = plan_routes(resolved)
    assert tuple(routes[3].waypoints_m[0]) == (2.0, 3.0)  # its route starts where it is


def test_mission_start_current_is_read_and_planned_later(tmp_path):
    m = unit_mission(tmp_path, [[0, 0], "current"])
    assert m.current_starts == (2,) and m.start_tolerance_m == 1.0
    assert set(plan_routes(m)) == {1}  # no route for a start not known yet
    # fake vehicles with a current start spawn where swarm sitl puts vehicle k by default
    assert m.sitl_starts_ned() == [(0.0, 0.0), (0.0, 2.0)]


@pytest.mark.parametrize(("field", "value", "error"), [
    ("start", '"here"', "field 'start': must be [x, y] in metres or \"current\", got 'here'"),
    ("start_tolerance_m", "0.005", "field 'start_tolerance_m': must be in [0.01, 100] m"),
    ("start_tolerance_m", "100.5", "field 'start_tolerance_m': must be in [0.01, 100] m"),
    ("geo_origin", "[91, 8]", "[map] field 'geo_origin': [lat_deg, lon_deg]: lat_deg must be "
     "in (-90, 90) deg, got 91"),
    ("geo_origin", "[47]", "[map] field 'geo_origin': must be [lat_deg, lon_deg], got [47]"),
])
def test_bad_start_or_tolerance_is_one_located_line(tmp_path, field, value, error):
    text = mission_text([{"id": 1, "connection": "fake", "start": [0, 0], "goal": [10, 0]}],
                        tolerance_m=1.0)
    if field == "start":
        text = text.replace("start = [0, 0]", f"start = {value}")
    elif field == "geo_origin":
        text = text.replace("[map]", f"[map]\ngeo_origin = {value}")
    else:
        text = text.replace("start_tolerance_m = 1.0", f"start_tolerance_m = {value}")
    with pytest.raises(MissionError, match=re.escape(error)):
        load_mission(write_mission(tmp_path, text))
    for ok in ("0.01", "100"):
        if field == "start_tolerance_m":
            load_mission(write_mission(tmp_path, text.replace(
                f"start_tolerance_m = {value}", f"start_tolerance_m = {ok}")))


def test_check_says_a_current_start_is_known_only_after_connecting(tmp_path):
    m = write_mission(tmp_path, mission_text(
        [{"id": 1, "connection": "udpout:127.0.0.1:15000", "start": "current", "goal": [12, 5]},
         {"id": 2, "connection": "udpout:127.0.0.1:15001", "start": [0, 3], "goal": [12, 2]}]))
    proc = subprocess.run([SWARM, "check", str(m), "--json"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    v1, v2 = summary["vehicles"]
    assert v1["start"] == "current" and v1["route_length_m"] is None
    assert v2["start"] == [0, 3] and v2["route_length_m"] > 0
    proc = subprocess.run([SWARM, "check", str(m)], capture_output=True, text=True, timeout=120)
    assert "vehicle 1: goal 12,5 m ok; start = current: known only after connecting" in proc.stdout
    # a goal in an obstacle is still refused with a current start
    bad = m.read_text().replace("goal = [12, 5]", "goal = [5, -2]").replace(
        "[map]", "[map]\nobstacles = [ { box = [4, -3, 6, -1] } ]")
    proc = subprocess.run([SWARM, "check", str(write_mission(tmp_path, bad))],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "field 'goal': point 5,-2 m is inside an obstacle" in proc.stderr


def test_sim_refuses_a_current_start(tmp_path):
    from gcs.sim import scenario_from_mission

    m = unit_mission(tmp_path, [[0, 0], "current"])
    with pytest.raises(MissionError, match="vehicles 2: start = \"current\" needs real vehicles"):
        scenario_from_mission(m)


# ------------------------------------------------------------------ real UDP, real links

@contextlib.contextmanager
def ready_links(ports: list[int], sysids: list[int]):
    with contextlib.ExitStack() as stack:
        links = {}
        for port, sysid in zip(ports, sysids, strict=True):
            conn = stack.enter_context(MavlinkConnection.open(f"udpout:127.0.0.1:{port}"))
            links[sysid] = conn.vehicle(sysid)
            links[sysid].wait_ready(15.0)
        yield links


@pytest.mark.parametrize(("offset_m", "refused"), [(0.95, False), (1.05, True)])
def test_preflight_over_udp_just_inside_and_just_outside(tmp_path, offset_m, refused):
    ports = free_udp_ports(2)
    vehicles = [{"id": k + 1, "connection": f"udpout:127.0.0.1:{ports[k]}",
                 "start": [2 * k, 0], "goal": [2 * k, 5]} for k in range(2)]
    m = load_mission(write_mission(tmp_path, mission_text(vehicles)))
    # vehicle 2 spawns offset_m north of its start; no position noise: the distance is exact
    with FakeSwarm(n=2, base_port=ports[0], speedup=4.0, position_noise_m=0.0,
                   starts_ned=[(0.0, 0.0), (offset_m, 2.0)]) as sim, \
            ready_links(ports, [1, 2]) as links:
        if refused:
            with pytest.raises(PreflightRefused) as exc:
                run_preflight(m, links)
            assert exc.value.lines == [
                f"vehicle 2 is at x=2.00, y={offset_m:.2f} m, {offset_m:.2f} m from its mission "
                "start x=2.00, y=0.00 m (more than start_tolerance_m 1 m)"]
        else:
            pre = run_preflight(m, links)
            assert pre.report["refused"] == []
            assert pre.report["vehicles"][1]["distance_m"] == pytest.approx(offset_m, abs=1e-4)
            assert pre.report["frame"]["alignment"] == SHARED_FRAME
            o = pre.report["frame"]["origin"]
            assert (o["lat_deg"], o["lon_deg"]) == pytest.approx(HOME[:2], abs=1e-7)  # ~1 cm
        assert not any(sim.truth(i).armed for i in range(2))


def test_every_geographic_source_a_link_records_gives_the_simulators_origin():
    """HOME_POSITION (home 5 m north, 7 m east of the origin) and GLOBAL_POSITION_INT (with
    the local position of its arrival) as the link records them from sitl_fake: both
    lead back to its LOCAL_NED origin."""
    from tests.polling import wait_until

    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], speedup=4.0, home=HOME, starts_ned=[(5.0, 7.0)],
                   position_noise_m=0.0), ready_links(ports, [1]) as links:
        link = links[1]
        assert wait_until(lambda: {"HOME_POSITION", "GLOBAL_POSITION_INT"}
                          <= set(link.geo_samples()), 10.0), link.geo_samples()
        samples = link.geo_samples()
    home = samples["HOME_POSITION"]
    assert (home.north_m, home.east_m) == pytest.approx((5.0, 7.0), abs=1e-3)
    for sample in samples.values():
        o = origin_of(sample)
        # 1e-7 degrees (the messages' resolution) is about 1 cm
        assert (o.lat_deg, o.lon_deg) == pytest.approx(HOME[:2], abs=2e-7), sample
        assert o.alt_m == pytest.approx(HOME[2], abs=0.01)


def test_preflight_over_udp_refuses_mixed_origins(tmp_path):
    """Two simulators, each with its own LOCAL_NED origin 40 m apart: every vehicle is at its
    start in its own frame, but the frames do not agree."""
    ports = free_udp_ports(2)
    vehicles = [{"id": k + 1, "connection": f"udpout:127.0.0.1:{ports[k]}",
                 "start": [2 * k, 0], "goal": [2 * k, 5]} for k in range(2)]
    m = load_mission(write_mission(tmp_path, mission_text(vehicles)))
    other = shifted(HOME, 40.0, 0.0)
    with FakeSwarm(n=1, base_port=ports[0], speedup=4.0, home=HOME), \
            FakeSwarm(n=1, ports=[ports[1]], system_ids=[2], speedup=4.0,
                      home=(other.lat_deg, other.lon_deg, HOME[2]), starts_ned=[(0.0, 2.0)]), \
            ready_links(ports, [1, 2]) as links:
        with pytest.raises(PreflightRefused) as exc:
            run_preflight(m, links)
    assert len(exc.value.lines) == 1
    assert exc.value.lines[0].startswith("vehicle 2's LOCAL_NED origin")
    assert re.search(r"is 40\.0\d m from the one vehicles 1 share", exc.value.lines[0])
    assert exc.value.report["frame"]["alignment"] == "mixed"


def test_preflight_over_udp_refuses_vehicles_away_from_the_geographic_origin(tmp_path):
    """The map is pinned 30 m north of where the simulator's LOCAL_NED origin is: the
    vehicles stand at their starts in their own frame, but not on the map's Earth."""
    ports = free_udp_ports(1)
    geo = shifted(HOME, 30.0, 0.0)
    m = load_mission(write_mission(tmp_path, mission_text(
        [{"id": 1, "connection": f"udpout:127.0.0.1:{ports[0]}", "start": [0, 0],
          "goal": [0, 5]}], extra_map=f"geo_origin = [{geo.lat_deg!r}, {geo.lon_deg!r}]")))
    with FakeSwarm(n=1, base_port=ports[0], speedup=4.0, home=HOME, position_noise_m=0.0), \
            ready_links(ports, [1]) as links:
        with pytest.raises(PreflightRefused) as exc:
            run_preflight(m, links)
    origin_line, start_line = exc.value.lines
    assert origin_line.startswith("vehicle 1's LOCAL_NED origin")
    assert re.search(r"is 30\.0\d m from \[map\] geo_origin", origin_line)
    # on the Earth it stands 30 m south of the map's 0, 0, where its start is: off the map
    assert re.fullmatch(r"vehicle 1 is at x=-?0\.0\d, y=-30\.0\d m, which is outside the 20 x 12 "
                        r"m map, and 30\.0\d m from its mission start x=0\.00, y=0\.00 m "
                        r"\(more than start_tolerance_m 1 m\)", start_line), start_line


def test_preflight_over_udp_refuses_a_vehicle_inside_an_obstacle(tmp_path):
    ports = free_udp_ports(2)
    vehicles = [{"id": 1, "connection": f"udpout:127.0.0.1:{ports[0]}", "start": [0, 0],
                 "goal": [0, 5]},
                {"id": 2, "connection": f"udpout:127.0.0.1:{ports[1]}", "start": "current",
                 "goal": [8, 5]}]
    m = load_mission(write_mission(tmp_path, mission_text(
        vehicles, extra_map="obstacles = [ { box = [1, -1, 3, 1] } ]")))
    with FakeSwarm(n=2, base_port=ports[0], speedup=4.0, position_noise_m=0.0) as sim, \
            ready_links(ports, [1, 2]) as links:
        with pytest.raises(PreflightRefused) as exc:
            run_preflight(m, links)
        assert not sim.truth(1).armed
    assert exc.value.lines == ["vehicle 2 is at x=2.00, y=0.00 m, which is inside an obstacle"]


# ------------------------------------------------------------------ swarm run, end to end

def test_run_against_a_default_sitl_line_is_refused_and_nothing_arms(tmp_path):
    """The issue's case: `swarm sitl --vehicles 3` spawns on a line (east = 2 i), the
    mission expects its vehicles elsewhere; one line per vehicle, exit 2, none armed."""
    ports = free_udp_ports(3)
    starts = [(0.0, 0.0), (8.0, 4.0), (4.0, 3.0)]  # vehicle 1 is where it spawns
    vehicles = [{"id": k + 1, "connection": f"udpout:127.0.0.1:{ports[k]}",
                 "start": list(s), "goal": [12, 6 - 2 * k]} for k, s in enumerate(starts)]
    mission = write_mission(tmp_path, mission_text(vehicles))
    with FakeSwarm(n=3, base_port=ports[0], speedup=4.0, position_noise_m=0.0) as sim:
        proc = subprocess.run([SWARM, "run", str(mission), "--out", str(tmp_path / "out"),
                               "--speedup", "4"], capture_output=True, text=True, timeout=120)
        armed = [sim.truth(i).armed for i in range(3)]
        modes = [sim.truth(i).mode for i in range(3)]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert armed == [False, False, False] and len(set(modes)) == 1
    errors = [ln for ln in proc.stderr.splitlines() if "pre-flight:" in ln]
    d2, d3 = math.dist((2, 0), (8, 4)), math.dist((4, 0), (4, 3))
    assert errors == [
        f"swarm run: error: pre-flight: vehicle 2 is at x=2.00, y=0.00 m, {d2:.2f} m from its "
        "mission start x=8.00, y=4.00 m (more than start_tolerance_m 1 m)",
        f"swarm run: error: pre-flight: vehicle 3 is at x=4.00, y=0.00 m, {d3:.2f} m from its "
        "mission start x=4.00, y=3.00 m (more than start_tolerance_m 1 m)"]
    # nothing else on stderr: no warning, no traceback, one closing line with the fix
    assert proc.stderr.splitlines()[:-1] == errors
    assert "refused before arming, nothing armed" in proc.stderr.splitlines()[-1]
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["preflight"]["refused"] == [e.split("pre-flight: ")[1] for e in errors]
    assert [v["ok"] for v in report["preflight"]["vehicles"]] == [True, False, False]


@pytest.fixture
def sitl_process():
    """Start `swarm sitl ...` and stop it (SIGINT, by its PID) after the test."""
    procs: list[subprocess.Popen] = []

    def start(*args: str) -> subprocess.Popen:
        proc = subprocess.Popen([SWARM, "sitl", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        assert proc.stdout is not None
        first = proc.stdout.readline()  # printed once every socket is bound
        assert "vehicles on udp 127.0.0.1:" in first, proc.stderr.read() if proc.poll() else first
        return proc

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def test_sitl_with_the_mission_spawns_at_the_starts_and_the_run_flies(tmp_path, sitl_process):
    ports = free_udp_ports(3)
    # ids and ports are the mission's, not 1..N on consecutive ports
    vehicles = [{"id": 3, "connection": f"udpout:127.0.0.1:{ports[0]}", "start": [0, 4],
                 "goal": [10, 4]},
                {"id": 7, "connection": f"udpout:127.0.0.1:{ports[2]}", "start": [0, 0],
                 "goal": [10, 0]}]
    # a geographic mission: swarm sitl puts its origin at geo_origin (not at --home)
    geo = shifted(HOME, -200.0, 300.0)
    mission = write_mission(tmp_path, mission_text(
        vehicles, extra_map=f"geo_origin = [{geo.lat_deg!r}, {geo.lon_deg!r}]"))
    sitl = sitl_process("--mission", str(mission), "--speedup", "4")
    proc, report, _ = swarm_run(mission, tmp_path / "out", "--speedup", "4")
    assert proc.returncode == 0, proc.stderr[-3000:]
    pre = report["preflight"]
    assert pre["refused"] == [] and pre["frame"]["alignment"] == "geographic"
    assert [v["id"] for v in pre["vehicles"]] == [3, 7]
    assert all(v["distance_m"] < 0.15 for v in pre["vehicles"])  # 0.02 m position noise
    assert report["swarm"]["all_arrived"] and report["swarm"]["ok"]
    sitl.send_signal(signal.SIGINT)
    out, _ = sitl.communicate(timeout=10)
    assert f"sysid 3 port {ports[0]}" in out and f"sysid 7 port {ports[2]}" in out


def test_sitl_with_a_mission_refuses_what_it_cannot_serve(tmp_path):
    mission = write_mission(tmp_path, mission_text(
        [{"id": 1, "connection": "udpout:127.0.0.1:15000", "start": [0, 0], "goal": [8, 0]},
         {"id": 2, "connection": "udpin:0.0.0.0:15001", "start": [0, 3], "goal": [8, 3]}]))
    proc = subprocess.run([SWARM, "sitl", "--mission", str(mission)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1
    assert "vehicle 2: swarm sitl --mission serves vehicles the GCS reaches as " \
           "udpout:127.0.0.1:PORT, not 'udpin:0.0.0.0:15001'" in proc.stderr
    proc = subprocess.run([SWARM, "sitl", "--mission", str(mission), "--vehicles", "2"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1


def test_current_start_flies_from_where_the_vehicles_spawned(tmp_path, sitl_process):
    """`swarm sitl --vehicles 2` (default spacing: east 0 and 2) and a mission that does not
    know where they are (start = "current"): their routes start at the spawn points."""
    ports = free_udp_ports(2)
    vehicles = [{"id": k + 1, "connection": f"udpout:127.0.0.1:{ports[k]}",
                 "start": "current", "goal": [10, 5 - 4 * k]} for k in range(2)]
    mission = write_mission(tmp_path, mission_text(vehicles))
    sitl_process("--vehicles", "2", "--port", str(ports[0]), "--speedup", "4")
    proc, report, _ = swarm_run(mission, tmp_path / "out", "--speedup", "4")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert report["swarm"]["all_arrived"] and report["swarm"]["ok"]
    for k, v in enumerate(report["vehicles"]):
        assert v["route_start_m"] == pytest.approx([2.0 * k, 0.0], abs=0.1)
        assert v["path_length_planned_m"] > 8.0
    assert [v["start"] for v in report["preflight"]["vehicles"]] == ["current", "current"]


def test_from_current_plans_from_the_reported_positions_with_the_same_checks(tmp_path):
    """--from-current makes every start "current": the written starts are no longer
    compared, but a vehicle standing in a building is still refused."""
    found = []
    for k, flag in enumerate([[], ["--from-current"]]):  # a fresh simulator (and GCS) each
        ports = free_udp_ports(2)
        vehicles = [{"id": j + 1, "connection": f"udpout:127.0.0.1:{ports[j]}",
                     "start": [6, 4 - 3 * j], "goal": [12, 4 - 3 * j]} for j in range(2)]
        mission = write_mission(tmp_path, mission_text(
            vehicles, extra_map="obstacles = [ { box = [1, -1, 3, 1] } ]"))
        with FakeSwarm(n=2, base_port=ports[0], speedup=4.0, position_noise_m=0.0) as sim:
            run = subprocess.run([SWARM, "run", str(mission), "--out", str(tmp_path / f"o{k}"),
                                  "--speedup", "4", *flag], capture_output=True, text=True,
                                 timeout=120)
            assert not any(sim.truth(i).armed for i in range(2))
        assert run.returncode == 2, run.stderr[-2000:]
        found.append([ln.split("pre-flight: ")[1] for ln in run.stderr.splitlines()
                      if "pre-flight:" in ln])
    written, current = found
    assert [ln.split(" is at")[0] for ln in written] == ["vehicle 1", "vehicle 2"]
    assert current == ["vehicle 2 is at x=2.00, y=0.00 m, which is inside an obstacle"]


def test_fake_vehicles_pass_the_preflight_at_their_spawns(tmp_path):
    """connection = "fake": sitl_fake spawns at the starts, and the check still runs (a
    "current" vehicle spawns where swarm sitl puts vehicle k: east = 2 k). The mission is
    geographic: sitl_fake's origin is put at its geo_origin, positions come from
    GLOBAL_POSITION_INT."""
    geo = shifted(HOME, 100.0, -50.0)
    mission = write_mission(tmp_path, mission_text(
        [{"id": 1, "connection": "fake", "start": [0, 4], "goal": [3, 4]},
         {"id": 2, "connection": "fake", "start": "current", "goal": [5, 0]}],
        extra_map=f"geo_origin = [{geo.lat_deg!r}, {geo.lon_deg!r}]"))
    proc, report, _ = swarm_run(mission, tmp_path / "out", "--speedup", "4")
    assert proc.returncode == 0, proc.stderr[-3000:]
    pre = report["preflight"]
    assert pre["refused"] == [] and pre["frame"]["alignment"] == "geographic"
    assert pre["frame"]["origin"]["lat_deg"] == pytest.approx(geo.lat_deg, abs=1e-8)
    assert pre["vehicles"][0]["distance_m"] < 0.15  # 0.02 m position noise
    assert pre["vehicles"][1]["reported_m"] == pytest.approx([2.0, 0.0], abs=0.1)
    assert report["vehicles"][1]["route_start_m"] == pytest.approx([2.0, 0.0], abs=0.1)
