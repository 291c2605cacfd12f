"""One swarm, several ground stations (issue 15): a `swarm bus` router process, one
`swarm sitl --mission` process and two or three `swarm run --vehicles ...` processes, all
on 127.0.0.1 over real UDP MAVLink and real zenoh; plus the pure parts (the vehicle
list, re-timing on receipt, the bounded wait before arming)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from gcs.fleetsplit import (
    NeighboursNotHeard,
    ReceiptTimes,
    VehicleListError,
    parse_vehicle_list,
    wait_for_neighbours,
)
from links.busconfig import free_local_endpoint
from links.clock import MonotonicClock
from links.statebus import MemoryStateBus
from planner.types import Intent, VehicleState
from sitl_fake import free_udp_ports
from tests.gcs.test_run import SWARM
from tests.sitl_fake.mavclient import MavClient, px4_mode

SPEEDUP = 2.0


# ------------------------------------------------------------------ pure parts
def test_vehicle_list_reads_ids_and_ranges() -> None:
    assert parse_vehicle_list("1-3,7, 5", range(1, 9)) == (1, 2, 3, 5, 7)
    assert parse_vehicle_list("4-4", [4, 9]) == (4,)


@pytest.mark.parametrize(("text", "says"), [
    ("1-3,x", "'x' is not an id or a range"),
    ("", "'' is not an id"),
    ("3-1", "range 3-1 is reversed (write 1-3)"),
    ("1,9-10", "9-10 not in the mission (the mission's vehicles are 1-4)"),
    ("0", "0 not in the mission"),
    ("2-999999999999", "5-9, ... not in the mission"),  # answered at once
])
def test_a_bad_vehicle_list_says_what_and_how(text: str, says: str) -> None:
    with pytest.raises(VehicleListError, match=None) as err:
        parse_vehicle_list(text, [1, 2, 3, 4])
    assert says in str(err.value)


def _state(vid: int, t: float) -> VehicleState:
    return VehicleState(vehicle_id=vid, time_s=t, position_ned_m=(1.0, 2.0, -3.0),
                        velocity_ned_m_s=(0.0, 1.0, 0.0), landed=False)


class _ManualClock:
    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t


def test_remote_states_are_retimed_to_their_receipt_on_our_mission_clock() -> None:
    clock = _ManualClock()
    bus = MemoryStateBus(clock)
    times = ReceiptTimes([1], clock)
    times.bus = bus
    times.start(epoch_s=90.0, speedup=2.0)  # our mission time is (clock - 90) * 2
    remote = _state(2, 5000.0)  # another GCS's mission clock: meaningless here
    intent = Intent(vehicle_id=2, time_s=5000.25, dt_s=0.1,
                    trajectory_ned_m=[[1.0, 2.0, -3.0], [1.0, 2.1, -3.0]], speed_m_s=1.0,
                    radius_m=0.5)
    bus.publish(remote, intent)
    times.hook(remote, intent, 100.5)  # received at clock 100.5: mission time 21.0
    own = _state(1, 20.0)
    bus.publish(own)
    clock.t = 101.0
    nbs = {nb.state.vehicle_id: nb for nb in times.neighbours(-1)}
    assert nbs[1].state is own  # ours unchanged
    assert nbs[2].state.time_s == pytest.approx(21.0)
    assert nbs[2].intent is not None and nbs[2].intent.time_s == pytest.approx(21.25)
    # the same sample is re-timed once (the gate judges it once): the same objects again
    again = {nb.state.vehicle_id: nb for nb in times.neighbours(-1)}
    assert again[2].state is nbs[2].state and again[2].intent is nbs[2].intent
    assert times.heard_ids() == {2}


def test_the_wait_before_arming_ends_when_everyone_is_heard_or_times_out() -> None:
    heard: set[int] = set()
    published = []
    lines: list[str] = []

    def publish() -> None:
        published.append(1)
        if len(published) == 8:  # the other GCS shows up a little later
            heard.update({3, 4})

    waited = wait_for_neighbours(lambda: heard, [3, 4], publish, MonotonicClock(), 5.0,
                                 threading.Event(), lines.append, period_s=0.1)
    assert 0.6 <= waited < 5.0 and len(published) == 8
    assert lines[0].startswith("waiting (at most 5 s) to hear vehicles 3-4")
    assert "after" in lines[-1]
    with pytest.raises(NeighboursNotHeard, match="vehicles 4 were not heard on the state "
                       "bus within 1 s"):
        wait_for_neighbours(lambda: {3}, [3, 4], lambda: None, MonotonicClock(), 1.0,
                            threading.Event(), lines.append, period_s=0.05)


# ------------------------------------------------------------------ processes
def mission_text(name: str, vehicles: list[tuple[int, int, tuple[float, float],
                                                 tuple[float, float]]],
                 size_m: float = 24.0, bus: str = "") -> str:
    half = size_m / 2
    text = (f'[mission]\nname = "{name}"\ntime_limit_s = 90\n'
            f"[map]\nsize_m = [{size_m}, {size_m}]\norigin_m = [{-half}, {-half}]\n"
            f"resolution_m = 0.25\n[sitl]\nspeedup = {SPEEDUP}\n")
    for vid, port, start, goal in vehicles:
        text += (f"\n[[vehicles]]\nid = {vid}\nconnection = \"udpout:127.0.0.1:{port}\"\n"
                 f"start = [{start[0]}, {start[1]}]\ngoal = [{goal[0]}, {goal[1]}]\n"
                 "altitude_m = 3\n")
    return text + bus


def crossing(n_pairs: int = 2) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Vehicles flying west-east and south-north through one intersection."""
    out = []
    for k in range(n_pairs):
        off = 3.0 * k - 1.5 * (n_pairs - 1)
        out.append(((-9.0, off), (9.0, off)))
        out.append(((off + 0.7, -9.0), (off + 0.7, 9.0)))
    return out


def antipodal(n: int, radius_m: float = 9.0
              ) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Vehicles on a circle, each flying to the opposite point."""
    out = []
    for k in range(n):
        a = 2 * math.pi * k / n
        s = (round(radius_m * math.cos(a), 2), round(radius_m * math.sin(a), 2))
        out.append((s, (-s[0], -s[1])))
    return out


class Processes:
    """Every process a test starts, stopped by its PID (SIGINT, then SIGKILL)."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str, ready: str | None = None) -> subprocess.Popen:
        proc = subprocess.Popen([SWARM, *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        self.procs.append(proc)
        if ready is not None:
            assert proc.stdout is not None
            first = proc.stdout.readline()  # printed once it listens
            assert ready in first, proc.stderr.read() if proc.poll() is not None else first
        return proc

    def stop_all(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.procs:
            try:
                proc.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate(timeout=10)


@pytest.fixture
def procs():
    p = Processes()
    yield p
    p.stop_all()


def setup_world(tmp_path: Path, procs: Processes, name: str,
                legs: list[tuple[tuple[float, float], tuple[float, float]]],
                bus: str = "", router_args: tuple[str, ...] = (), size_m: float = 24.0
                ) -> tuple[Path, str, list[int]]:
    ports = free_udp_ports(len(legs))
    mission = tmp_path / f"{name}.toml"
    mission.write_text(mission_text(name, [(k + 1, ports[k], s, g)
                                           for k, (s, g) in enumerate(legs)], size_m=size_m,
                                    bus=bus))
    endpoint = free_local_endpoint()
    procs.start("bus", "--listen", endpoint, *router_args, ready="zenoh router listening")
    procs.start("sitl", "--mission", str(mission), "--speedup", str(SPEEDUP),
                ready="vehicles on udp 127.0.0.1:")
    return mission, endpoint, ports


def start_gcs(procs: Processes, mission: Path, endpoint: str, ids: str, out: Path,
              *extra: str) -> subprocess.Popen:
    return procs.start("run", str(mission), "--vehicles", ids, "--bus", endpoint, "--out",
                       str(out), "--speedup", str(SPEEDUP), "--quiet", *extra)


def finish(proc: subprocess.Popen, out: Path, timeout: float = 150.0
           ) -> tuple[int, str, dict]:
    _, err = proc.communicate(timeout=timeout)
    report = out / "report.json"
    assert report.exists(), f"exit {proc.returncode} and no report: {err[-2000:]}"
    return proc.returncode, err, json.loads(report.read_text())


def fly_split(tmp_path: Path, procs: Processes, name: str, legs, splits: list[str]
              ) -> list[tuple[int, str, dict]]:
    mission, endpoint, _ = setup_world(tmp_path, procs, name, legs)
    gcss = []
    for k, ids in enumerate(splits):
        gcss.append((start_gcs(procs, mission, endpoint, ids, tmp_path / f"gcs{k}"),
                     tmp_path / f"gcs{k}"))
        if k == 0:
            time.sleep(2.0)  # the others join late: the first waits for them
    return [finish(p, out) for p, out in gcss]


def check_split_flight(results: list[tuple[int, str, dict]], n: int) -> list[float]:
    """Every GCS: exit 0, its own vehicles all arrived, no violation counted (its own from
    telemetry, the others as perceived); the arrival times of all n vehicles."""
    arrivals: dict[int, float] = {}
    for rc, err, report in results:
        assert rc == 0, err[-3000:]
        swarm = report["swarm"]
        assert swarm["all_arrived"] and swarm["ok"]
        assert swarm["separation_violations"] == 0 and swarm["static_contacts"] == 0
        assert swarm["safety"]["source"].startswith("telemetry (vehicles flown by other")
        gs = report["ground_station"]
        assert sorted(gs["vehicles"] + gs["flown_elsewhere"]) == list(range(1, n + 1))
        for v in report["vehicles"]:
            arrivals[v["id"]] = v["flight_time_s"]
    assert sorted(arrivals) == list(range(1, n + 1))
    # the first GCS waited for the late ones, and said so
    assert "waiting (at most 60 s) to hear vehicles" in results[0][1]
    return [arrivals[k] for k in range(1, n + 1)]


def check_agreements(results: list[tuple[int, str, dict]]) -> int:
    """Every pair split between stations: each agreement the station flying its higher id
    adopted is one the station flying its lower id (the pair's authority) published, and
    nothing was flown against a fresh agreement or dropped as a bad one; every report
    holds to the documented schema. The pair-ticks adopted, over all stations."""
    from tests.gcs.test_report_schema import errors

    reports = [report for _, _, report in results]
    flies = {v: k for k, r in enumerate(reports) for v in r["ground_station"]["vehicles"]}
    adopted = 0
    for report in reports:
        assert errors("run", report) == []
        shared = report["ground_station"]["agreements"]
        assert shared["disagreed"] == 0 and shared["truncated"] == 0, shared
        assert report["swarm"]["perception"]["bus"]["bad_agreements"] == 0
        adopted += shared["adopted"]
        for key, roles in shared["pairs"].items():
            lo = int(key.split("-")[0])
            authority = reports[flies[lo]]["ground_station"]["agreements"]["pairs"]
            for value in roles["adopted"]:
                assert value in authority[key]["published"], (key, value, authority[key])
    return adopted


def test_two_ground_stations_fly_a_crossing_like_one(tmp_path, procs) -> None:
    legs = crossing(2)
    results = fly_split(tmp_path, procs, "cross", legs, ["1,3", "2,4"])
    split = check_split_flight(results, 4)
    # the crossing's pairs are all split: one decision each, the lower id's station's
    assert check_agreements(results) > 0
    procs.stop_all()
    # the same mission flown by one GCS (a fresh simulator): the same figures within noise
    procs.procs.clear()
    one = tmp_path / "one"
    one.mkdir()
    mission, endpoint, _ = setup_world(one, procs, "cross", legs)
    rc, err, report = finish(start_gcs(procs, mission, endpoint, "1-4", one / "gcs"),
                             one / "gcs")
    assert rc == 0 and report["swarm"]["ok"], err[-3000:]
    single = [v["flight_time_s"] for v in report["vehicles"]]
    for a, b in zip(split, single, strict=True):
        assert abs(a - b) <= 0.25 * b + 1.0, (split, single)


def test_three_ground_stations_fly_an_antipodal_swap(tmp_path, procs) -> None:
    results = fly_split(tmp_path, procs, "anti", antipodal(6), ["1,4", "2,5", "3,6"])
    check_split_flight(results, 6)
    check_agreements(results)
    # the opposite vehicles were flown by the same GCS, the neighbours by others:
    # each GCS perceived the others' vehicles (believed samples, none dropped)
    for _, _, report in results:
        perception = report["swarm"]["perception"]
        assert perception["accepted"] > 0 and perception["dropped_total"] == 0


def heartbeat_mode(port: int, sysid: int) -> tuple[int, int, bool]:
    """(PX4 main mode, sub mode, armed) of a vehicle, asked as a GCS of our own."""
    with MavClient(port) as client:
        client.heartbeat()
        hb = client.heartbeat_of(sysid, timeout_s=5.0)
        assert hb is not None, f"no heartbeat from vehicle {sysid}"
        main, sub = px4_mode(hb.custom_mode)
        return main, sub, bool(hb.base_mode & 128)


def test_a_killed_ground_station_leaves_its_vehicles_to_their_failsafe(tmp_path, procs
                                                                        ) -> None:
    # 1 (killed) flies head-on into 2 (survives), whose goal lies beyond where 1 starts
    # (1 is killed as soon as it flies, from x = 7 westwards; where it is left hovering
    # depends on its turn and the load, so it is not asserted); 3 (killed) and 4
    # (survives) fly lanes of their own
    legs = [((7.0, 0.0), (-9.0, 0.0)), ((-9.0, 0.3), (10.5, 0.3)),
            ((-9.0, 8.0), (9.0, 8.0)), ((9.0, -8.0), (-9.0, -8.0))]
    mission, endpoint, ports = setup_world(tmp_path, procs, "kill", legs)
    victim = start_gcs(procs, mission, endpoint, "1,3", tmp_path / "victim")
    survivor = start_gcs(procs, mission, endpoint, "2,4", tmp_path / "survivor")
    # kill the first once its vehicles fly (it logs nothing with --quiet: watch the sim)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        main, _, armed = heartbeat_mode(ports[0], 1)
        if armed and main == 6:  # OFFBOARD: the GCS flies it
            break
        time.sleep(0.2)
    else:
        pytest.fail("vehicle 1 never went OFFBOARD")
    time.sleep(0.3)
    os.kill(victim.pid, signal.SIGKILL)
    victim.communicate(timeout=10)
    rc, err, report = finish(survivor, tmp_path / "survivor")
    assert rc == 0, err[-3000:]
    assert report["swarm"]["all_arrived"] and report["swarm"]["separation_violations"] == 0
    # the survivor saw the killed GCS's vehicles (and only those) go stale, within the
    # 1 s lease of the last fresh sample (its session ended: at once, in fact)
    stale = report["ground_station"]["went_stale"]
    assert sorted(stale) == ["1", "3"]
    assert all(0 < v["after_last_fresh_s"] <= 1.0 + 0.2 for v in stale.values()), stale
    # the killed GCS's vehicles left OFFBOARD by their own failsafe: PX4 holds (AUTO
    # LOITER, main 4 sub 3) on setpoint loss, or lands (main 4 sub 6)
    for k in (0, 2):
        main, sub, _ = heartbeat_mode(ports[k], k + 1)
        assert (main, sub) in ((4, 3), (4, 6)), (k + 1, main, sub)


def test_a_second_station_claiming_a_flown_vehicle_refuses_and_the_first_flies_on(
        tmp_path, procs) -> None:
    from tests.gcs.test_report_schema import errors

    # vehicle 1's long leg keeps the first station flying (and claiming 1 and 2) well
    # past the second's start-up, however loaded the machine
    legs = [((-35.0, 0.0), (35.0, 0.0)), ((0.7, -9.0), (0.7, 9.0))]
    mission, endpoint, ports = setup_world(tmp_path, procs, "dup", legs, size_m=80.0)
    first = start_gcs(procs, mission, endpoint, "1-2", tmp_path / "first")
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:  # the first flies vehicle 2
        main, _, armed = heartbeat_mode(ports[1], 2)
        if armed and main == 6:
            break
        time.sleep(0.2)
    else:
        pytest.fail("vehicle 2 never went OFFBOARD")
    rc, err, report = finish(start_gcs(procs, mission, endpoint, "2", tmp_path / "second",
                                       "--join-timeout", "5"), tmp_path / "second", 60)
    assert first.poll() is None  # the first still flies (and claims its vehicles)
    # one error line; on a loaded machine the first's commands can reach the second's
    # link before its claim reaches the second's bus query: then the link's one log line
    # of it comes first, and the outcome is the same (refused, nothing stopped)
    lines = err.splitlines()
    assert rc == 2 and lines[-1].startswith("swarm run: error: "), err
    assert all(" links.connection: " in line and "another GCS" in line
               for line in lines[:-1]) and len(lines) <= 2, err
    assert "stopping safely" not in err and "safe stop" not in err, err
    assert (f"swarm run: error: vehicle 2 is already flown by another ground station on "
            f"{endpoint}: give each station its own --vehicles") in err
    assert report["ground_station"]["not_armed"].startswith("vehicle 2 is already flown")
    assert [v["phase"] for v in report["vehicles"]] == ["connecting"]  # never armed
    assert errors("run", report) == []
    rc, err, report = finish(first, tmp_path / "first")
    assert rc == 0 and report["swarm"]["all_arrived"] and report["swarm"]["ok"], err[-3000:]
    # the first saw the second's claim in flight: counted (once: one claim), logged
    # once, flew on
    assert report["swarm"]["perception"]["bus"]["claimed_elsewhere"] == 1
    assert err.count("vehicles [2], which this station flies, are claimed by another "
                     "ground station") == 1, err[-3000:]
    assert errors("run", report) == []


def test_a_ground_station_without_credentials_cannot_join(tmp_path, procs) -> None:
    creds = tmp_path / "bus.credentials"
    creds.write_text("gcs:open-sesame\n")
    creds.chmod(0o600)
    mission, endpoint, _ = setup_world(tmp_path, procs, "auth", crossing(1),
                                       router_args=("--credentials", str(creds)))
    rc, err, report = finish(start_gcs(procs, mission, endpoint, "1", tmp_path / "no",
                                       "--join-timeout", "2"), tmp_path / "no", 60)
    assert rc == 2
    assert err.count("\n") == 1 and "cannot open a zenoh client session" in err, err
    assert "nothing was armed" in err
    assert report["ground_station"]["not_armed"] and report["swarm"]["arrived"] == 0
    # the same GCS with the file's credentials joins (and then waits for vehicle 2,
    # whom nobody flies: refused after the join timeout, nothing armed)
    with_creds = tmp_path / "auth-creds.toml"
    with_creds.write_text(mission.read_text()
                          + f'\n[bus]\ncredentials_file = "{creds.name}"\n')
    rc, err, report = finish(start_gcs(procs, with_creds, endpoint, "1", tmp_path / "yes",
                                       "--join-timeout", "2"), tmp_path / "yes", 60)
    assert rc == 2 and "vehicles 2 were not heard on the state bus within 2 s" in err, err
    assert err.strip().splitlines()[-1].startswith("swarm run: error: vehicles 2")


def test_a_bad_vehicle_list_is_one_line_and_exit_2(tmp_path) -> None:
    mission = tmp_path / "m.toml"
    mission.write_text(mission_text("bad", [(1, 15001, (0, 0), (5, 0)),
                                            (2, 15002, (0, 3), (5, 3))]))
    proc = subprocess.run([SWARM, "run", str(mission), "--vehicles", "1,7", "--bus",
                           "tcp/127.0.0.1:7447", "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "--vehicles '1,7': 7 not in the mission (the mission's vehicles are 1-2)" \
        in proc.stderr
    assert not (tmp_path / "o").exists()  # refused before the output folder was made
    proc = subprocess.run([SWARM, "run", str(mission), "--vehicles", "1", "--lockstep",
                           "--out", str(tmp_path / "o")], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and "--lockstep cannot be shared" in proc.stderr


def test_the_router_command_refuses_a_bad_endpoint() -> None:
    proc = subprocess.run([SWARM, "bus", "--listen", "tcp/127.0.0.1:0"], capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "port 0 is not in 1..65535" in proc.stderr


def test_the_gate_follows_the_loop_time_once_ours_are_no_longer_published() -> None:
    """A GCS whose vehicles have all landed publishes nothing; the others' samples keep
    arriving, re-timed later and later: judged against the loop's time, not the last
    publish, they are not from the future."""
    from gcs.perception import NeighbourGate, PlausibilityLimits

    clock = _ManualClock()
    bus = MemoryStateBus(clock)
    limits = PlausibilityLimits(frozenset({1, 2}), (-10.0, -10.0, 10.0, 10.0), 6.0,
                                (0.1, 2.0))
    gate = NeighbourGate(bus, limits, [1], clock)
    gate.publish(_state(1, 1.0))
    bus.publish(_state(2, 1.6))  # 0.6 s ahead of our last publish: beyond the tolerance
    assert [nb.state.vehicle_id for nb in gate.neighbours(-1)] == [1]
    assert gate.dropped["future_time"] == 1
    gate.observe_time(1.2)  # the loop's time, just inside the tolerance
    bus.publish(_state(2, 1.7))
    assert [nb.state.vehicle_id for nb in gate.neighbours(-1)] == [1, 2]
    assert gate.dropped["future_time"] == 1 and gate.accepted == 1


def test_through_a_secured_router_a_station_cannot_speak_for_anothers_vehicles(tmp_path
                                                                             ) -> None:
    """Two stations' sessions as `swarm run --vehicles` opens them (client of a router
    with credentials; access control for their own ids): the second's put in the name of
    the first's vehicle never reaches the first, its own vehicle's state does."""
    from links.busconfig import BusConfig
    from links.statebus import ZenohRouter, ZenohStateBus
    from tests.polling import wait_until

    creds = tmp_path / "bus.credentials"
    creds.write_text("gcs:open-sesame\n")
    creds.chmod(0o600)
    endpoint = free_local_endpoint()

    def station(own: int) -> ZenohStateBus:
        cfg = BusConfig("acl", mode="client", connect=(endpoint,),
                        credentials_file=str(creds))
        return ZenohStateBus(cfg, [own], accept_ids=[1, 2])

    with ZenohRouter((endpoint,), credentials_file=str(creds)), station(1) as a, \
            station(2) as b:
        ours = _state(1, 1.0)
        a.publish(ours)
        b.publish(_state(2, 1.0))
        assert wait_until(lambda: any(nb.state.vehicle_id == 2 for nb in a.neighbours(1)))
        for k in range(20):  # b speaks for a's vehicle 1
            b.publish(_state(1, 2.0 + k))
            time.sleep(0.01)
        b.publish(_state(2, 3.0))  # a later legitimate state, as a marker
        assert wait_until(lambda: any(nb.state.vehicle_id == 2 and nb.state.time_s == 3.0
                                      for nb in a.neighbours(-1)))
        mine = [nb for nb in a.neighbours(-1) if nb.state.vehicle_id == 1]
        assert [nb.state for nb in mine] == [ours]
        # denied by zenoh's access control before the bus saw it, not merely ignored
        assert a.counters["own_remote_state"] == 0
        # but b claimed vehicle 1 by publishing for it: that claim is heard, access
        # control or not, so that a station would refuse to arm a vehicle flown twice
        assert a.claimed_elsewhere(1.0) == {1} and a.counters["claimed_elsewhere"] == 1
        assert b.claimed_elsewhere(1.0) == {1}  # and b sees a's claim of it
        assert a.claimed_elsewhere(1.0) == {1} and a.counters["claimed_elsewhere"] == 1
