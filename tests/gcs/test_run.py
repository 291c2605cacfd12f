"""`swarm run` end to end: real UDP MAVLink to sitl_fake, a real zenoh bus, real reports."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from sitl_fake import FakeSwarm, free_udp_ports

REPO = Path(__file__).resolve().parents[2]
SWARM = shutil.which("swarm", path=str(Path(sys.executable).parent)) or "swarm"
SPEEDUP = "4"
# flown / planned length: alone a vehicle tracks its route closely; in the antipodal
# swap all eight meet in the middle and give way, which costs detours.
MAX_DETOUR = {"single": 1.15, "crossing3": 1.6, "swap8": 2.5}


def swarm_run(mission: Path, out: Path, *extra: str, timeout: float = 240):
    proc = subprocess.run([SWARM, "run", str(mission), "--out", str(out), "--json", *extra],
                          capture_output=True, text=True, timeout=timeout)
    lines = [json.loads(x) for x in proc.stdout.splitlines() if x.startswith("{")]
    reports = [x for x in lines if x.get("event") == "report"]
    assert reports, f"no report printed; rc={proc.returncode}\n{proc.stderr[-3000:]}"
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk["swarm"] == reports[-1]["swarm"]
    return proc, on_disk, lines


def tlog_types(path: Path) -> set[str]:
    log = mavutil.mavlink_connection(str(path))
    types = set()
    while (msg := log.recv_match()) is not None:
        types.add(msg.get_type())
    return types


@pytest.mark.parametrize(
    ("example", "autopilot"),
    [("single", "px4"), ("single", "ardupilot"), ("crossing3", "px4"),
     ("crossing3", "ardupilot"), ("swap8", "px4"), ("swap8", "ardupilot")],
)
def test_examples_fly_to_their_goals(tmp_path, example, autopilot):
    """In lockstep, so that the figures asserted do not depend on the machine's load
    (swap8 on ardupilot fell behind and left the geofence on a busy machine)."""
    mission = REPO / "examples" / f"{example}.toml"
    proc, report, lines = swarm_run(mission, tmp_path, "--lockstep", "--autopilot", autopilot)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert report["clock"] == "lockstep"
    swarm = report["swarm"]
    assert swarm["all_arrived"] and swarm["ok"] and swarm["aborted"] is None
    assert swarm["separation_violations"] == 0
    assert report["autopilot"] == autopilot
    n = swarm["vehicles"]
    if n > 1:
        radius_sum = 2 * 0.5
        assert swarm["min_separation_m"] >= radius_sum
        assert min(v["min_separation_m"] for v in report["vehicles"]) == pytest.approx(
            swarm["min_separation_m"], abs=1e-3)
    assert swarm["makespan_s"] == pytest.approx(
        max(v["arrival_time_s"] for v in report["vehicles"]), abs=1e-3)
    for v in report["vehicles"]:
        assert v["landed"] and v["final_distance_to_goal_m"] <= 0.8
        # never much shorter than the shortest safe route; detours only where others are
        assert 0.95 <= v["flown_over_planned"] <= MAX_DETOUR[example]
        assert 0 < v["max_speed_m_s"] <= 2.0 * 1.1
        assert v["setpoints"]["sent"] > 0
        tlog = tmp_path / f"vehicle{v['id']}.tlog"
        types = tlog_types(tlog)
        assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED",
                "COMMAND_LONG", "COMMAND_ACK"} <= types
    assert (tmp_path / "trajectories.png").read_bytes()[:4] == b"\x89PNG"
    progress = [x for x in lines if x.get("event") == "progress"]
    assert progress and {"id", "phase", "to_goal_m", "speed_m_s"} <= set(progress[-1]["vehicles"][0])


def test_report_agrees_with_independent_ground_truth(tmp_path):
    """sitl_fake runs in this test process, the GCS in another: the report's arrival
    claims are checked against the simulator's ground truth, which the GCS never sees."""
    starts = [(2.0, 2.0), (2.0, 8.0)]
    goals = [(18.0, 8.0), (18.0, 2.0)]
    ports = free_udp_ports(2)
    text = '[mission]\nname = "truth"\n[map]\nsize_m = [20, 10]\nresolution_m = 0.5\n'
    for k, ((sx, sy), (gx, gy)) in enumerate(zip(starts, goals, strict=True)):
        text += (f"[[vehicles]]\nid = {k + 1}\nconnection = \"udpout:127.0.0.1:{ports[k]}\"\n"
                 f"start = [{sx}, {sy}]\ngoal = [{gx}, {gy}]\naltitude_m = 4\n")
    mission = tmp_path / "truth.toml"
    mission.write_text(text)
    with FakeSwarm(n=2, base_port=ports[0], autopilot="px4", speedup=2.0,
                   starts_ned=[(y, x) for x, y in starts]) as sim:
        proc, report, _ = swarm_run(mission, tmp_path / "out")
        truth = [sim.truth(i) for i in range(2)]
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert report["swarm"]["min_separation_source"] == "telemetry"
    for k, v in enumerate(report["vehicles"]):
        north, east, down = truth[k].position_ned_m
        true_miss = ((east - goals[k][0]) ** 2 + (north - goals[k][1]) ** 2) ** 0.5
        assert truth[k].landed
        assert true_miss <= 0.8
        assert v["final_distance_to_goal_m"] == pytest.approx(true_miss, abs=0.3)
    # the two crossed diagonally; the report's closest approach is a real distance
    assert report["swarm"]["min_separation_m"] >= 1.0


FAULTS = """
[[sitl.faults]]
vehicle = 1
loss_in = 0.2
loss_out = 0.2

[[sitl.faults]]
vehicle = 2
latency_s = 0.1

[[sitl.faults]]
vehicle = 3
cut = [13.0, 15.0]
"""


def test_link_faults_are_flown_through_to_the_goals(tmp_path):
    """20 % loss both ways on vehicle 1, 100 ms latency on vehicle 2 and a 2 s cut of
    vehicle 3's link: the mission completes. The cut (mid-flight) outlasts PX4's 1 s
    offboard-loss timeout: vehicle 3 falls back to HOLD and the GCS hands control back;
    it is shorter than the 3 s the GCS waits before calling a link lost. In lockstep,
    so all of it is on one simulated clock and the outcome does not depend on the load
    (the loss draws are seeded: the same run every time)."""
    mission = tmp_path / "faults.toml"
    mission.write_text((REPO / "examples" / "crossing3.toml").read_text() + FAULTS)
    proc, report, _ = swarm_run(mission, tmp_path / "out", "--lockstep")
    swarm = report["swarm"]
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert swarm["aborted"] is None and swarm["ok"]
    assert len(report["vehicles"]) == 3
    assert swarm["all_arrived"] and swarm["separation_violations"] == 0
    assert swarm["static_contacts"] == swarm["geofence_exits"] == 0
    assert swarm["reengagements"] >= 1
    assert "vehicle 3 fell back to HOLD" in proc.stderr
    assert "vehicle 1 fell back" not in proc.stderr and "vehicle 2 fell back" not in proc.stderr
    for v in report["vehicles"]:
        assert v["landed"] and v["phase"] == "landed" and v["error"] is None
        assert (tmp_path / "out" / f"vehicle{v['id']}.tlog").stat().st_size > 0


SIGNED = '\nsigning_key = "{key}"\n'


def test_signed_mission_flies_and_wrong_key_fails_clearly(tmp_path):
    key = "ab" * 32
    base = (REPO / "examples" / "single.toml").read_text()
    signed = base.replace('name = "single"', 'name = "single"' + SIGNED.format(key=key))
    mission = tmp_path / "signed.toml"
    mission.write_text(signed)
    proc, report, _ = swarm_run(mission, tmp_path / "ok", "--speedup", SPEEDUP)
    assert proc.returncode == 0 and report["swarm"]["all_arrived"], proc.stderr[-2000:]

    wrong = signed.replace('name = "single"', 'name = "single"\nready_timeout_s = 4') + \
        f'\n[sitl]\nsigning_key = "{"cd" * 32}"\n'
    mission.write_text(wrong)
    proc, report, _ = swarm_run(mission, tmp_path / "bad", "--speedup", SPEEDUP)
    assert proc.returncode == 1
    assert not report["swarm"]["all_arrived"]
    err = proc.stderr.strip().splitlines()[-1]
    assert err.startswith("swarm run: error: mission stopped: vehicle 1:")
    assert report["vehicles"][0]["phase"] == "failed"
    # nothing flew, nothing was counted; the counters are in the report all the same
    safety = report["swarm"]["safety"]
    assert safety["source"] == "ground truth (sitl_fake)"
    assert all(safety[k]["count"] == 0 and safety[k]["first_time_s"] is None
               for k in ("separation", "static", "dynamic", "geofence"))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupt_holds_lands_and_still_writes_the_report(tmp_path, sig):
    out = tmp_path / "out"
    # real time (a 17 s flight): the signal lands mid-flight even on a loaded machine
    proc = subprocess.Popen([SWARM, "run", str(REPO / "examples" / "crossing3.toml"), "--out",
                             str(out), "--json", "--speedup", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        assert proc.stdout is not None
        for line in proc.stdout:  # wait until the vehicles are on their way
            if '"phase": "enroute"' in line and '"speed_m_s": 0.0' not in line:
                break
            assert time.monotonic() < deadline, "no vehicle got under way"
        proc.send_signal(sig)
        rest, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == (130 if sig == signal.SIGINT else 1), err[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert report["swarm"]["aborted"]
    assert not report["swarm"]["all_arrived"]
    assert all(v["phase"] in ("landed", "holding") for v in report["vehicles"])
    assert "mission stopped" in err.strip().splitlines()[-1]
    for v in report["vehicles"]:
        assert (out / f"vehicle{v['id']}.tlog").stat().st_size > 0


def test_a_vehicle_failing_at_takeoff_brings_the_others_down(tmp_path):
    """Vehicle 2 ignores commands: its arming times out while 1 and 3 are already taking
    off. The mission stops, and the two airborne vehicles are landed, not left hovering."""
    mission = tmp_path / "mute.toml"
    mission.write_text((REPO / "examples" / "crossing3.toml").read_text()
                       + "\n[[sitl.faults]]\nvehicle = 2\nmute_commands = true\n")
    proc, report, _ = swarm_run(mission, tmp_path / "out", "--speedup", SPEEDUP)
    assert proc.returncode == 1
    assert "vehicle 2" in report["swarm"]["aborted"]
    phases = {v["id"]: v["phase"] for v in report["vehicles"]}
    assert phases[2] == "failed" and report["vehicles"][1]["error"]
    assert phases[1] == "landed" and phases[3] == "landed"


NEAR_MISS = """
[mission]
name = "nearmiss"
time_limit_s = 200

[map]
size_m = [14, 10]
resolution_m = 0.5

[limits]
max_speed_m_s = 0.5

[conflict]
vertical_separation_m = 0.5

[[vehicles]]
id = 1
start = [2, 5]
goal = [12, 5]
altitude_m = 4.0
radius_m = 0.5

[[vehicles]]
id = 2
start = [12, 5]
goal = [2, 5]
altitude_m = {alt2}
radius_m = 0.5
"""


def fly_near_miss(tmp_path, dz_m, external):
    """The NEAR_MISS mission, vehicle 2 ``dz_m`` above vehicle 1: on in-process sitl_fake
    in lockstep (ground truth; its 2 cm position noise moves the true heights by a few
    mm), or on a noise-free sitl_fake in this process reached over UDP, in real time
    (the GCS counts from telemetry)."""
    text = NEAR_MISS.replace("{alt2}", f"{4.0 + dz_m:.2f}")
    mission = tmp_path / "nearmiss.toml"
    if not external:
        mission.write_text(text)
        return swarm_run(mission, tmp_path / "out", "--lockstep")
    ports = free_udp_ports(2)
    for k in (1, 2):
        text = text.replace(f"id = {k}\n", f'id = {k}\nconnection = "udpout:127.0.0.1:'
                            f'{ports[k - 1]}"\n')
    mission.write_text(text)
    with FakeSwarm(n=2, base_port=ports[0], autopilot="px4", speedup=float(SPEEDUP),
                   starts_ned=[(5.0, 2.0), (5.0, 12.0)], position_noise_m=0.0):
        # the GCS paces its loop at the vehicles' speed-up
        return swarm_run(mission, tmp_path / "out", "--speedup", SPEEDUP)


@pytest.mark.parametrize(
    ("external", "dz_m", "expected"),
    [(False, 0.95, 1), (False, 1.05, 0), (True, 0.98, 1), (True, 1.02, 0)],
    ids=["truth-just-inside", "truth-just-outside", "telemetry-just-inside",
         "telemetry-just-outside"])
def test_run_counts_a_near_miss_pass_exactly(tmp_path, external, dz_m, expected):
    """Two vehicles fly head-on along the same line, one dz above the other: the
    controller treats vehicles 0.5 m or more apart vertically as no obstacle
    ([conflict] vertical_separation_m), so they pass right over each other, their
    centres dz apart, with r1 + r2 = 1 m. Just inside that is exactly one separation
    violation (and a failed run, exit 1); just outside none (exit 0).

    Noise-free, the heights are exact and the two keep the same line, so 2 cm either
    side is clear-cut (the closest sampled pass is within 2 mm of dz). On in-process
    sitl_fake the GCS flies on 2 cm position noise and the true gap comes out about
    a centimetre short of dz, hence 5 cm there."""
    proc, report, _ = fly_near_miss(tmp_path, dz_m, external)
    swarm = report["swarm"]
    assert swarm["all_arrived"] and swarm["aborted"] is None, proc.stderr[-3000:]
    source = "telemetry" if external else "ground truth (sitl_fake)"
    safety = swarm["safety"]
    assert swarm["min_separation_source"] == safety["source"] == source
    # they did pass over each other: the closest approach is the vertical gap
    assert swarm["min_separation_m"] == pytest.approx(dz_m, abs=0.03)
    assert swarm["separation_violations"] == expected
    assert safety["separation"]["count"] == expected
    for kind in ("static", "dynamic", "geofence"):
        assert safety[kind]["count"] == 0
    assert swarm["static_contacts"] == swarm["geofence_exits"] == 0
    if expected:
        assert safety["separation"]["vehicles"] == [1, 2]
        assert safety["separation"]["first_vehicles"] == [1, 2]
        assert safety["separation"]["first_time_s"] > 0
        assert 0 < safety["separation"]["worst_depth_m"] < 2 * (1.0 - dz_m)
        assert not swarm["ok"] and proc.returncode == 1
        assert "unsafe flight: 1 separation violations" in proc.stderr
    else:
        assert swarm["ok"] and proc.returncode == 0, proc.stderr[-3000:]
        assert swarm["min_separation_m"] > 1.0
