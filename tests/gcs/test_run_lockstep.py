"""`swarm run --lockstep`: the same mission gives the same report, whatever the load.

Real parts throughout: `swarm` subprocesses, real UDP MAVLink to the in-process sitl_fake,
a real zenoh bus; only the clock is shared between the GCS and the simulation."""

from __future__ import annotations

import json
import subprocess

import pytest

from tests.gcs.test_run import FAULTS, REPO, SWARM, swarm_run

# what "the same report" means: every figure the flight produced (not the wall-clock
# ones: planning time, control-tick compute time, the speedup reached)
VEHICLE_FIGURES = ("arrived", "landed", "phase", "flight_time_s", "arrival_time_s",
                   "path_length_flown_m", "flown_over_planned", "min_separation_m",
                   "max_speed_m_s", "final_distance_to_goal_m", "replans")
SWARM_FIGURES = ("all_arrived", "arrived", "min_separation_m", "closest_approach",
                 "separation_violations", "static_contacts", "geofence_exits", "makespan_s",
                 "mission_time_s", "reengagements", "safety")


def figures(report: dict) -> dict:
    return {"swarm": {k: report["swarm"][k] for k in SWARM_FIGURES},
            "vehicles": [{k: v[k] for k in VEHICLE_FIGURES} for v in report["vehicles"]],
            "setpoints_sent": [v["setpoints"]["sent"] for v in report["vehicles"]]}


@pytest.mark.parametrize(("example", "faults", "autopilot"),
                         [("swap8", False, "px4"), ("swap8", False, "ardupilot"),
                          ("crossing3", True, "px4")],
                         ids=["swap8-px4", "swap8-ardupilot", "crossing3-link-faults"])
def test_two_lockstep_runs_of_a_mission_give_identical_figures(tmp_path, example, faults,
                                                               autopilot):
    """A mission flown twice at the same time, so the two runs compete for the CPU and
    are scheduled differently: every figure of the two reports agrees, to the last
    digit. swap8: eight vehicles meeting in the middle, the most interactive example;
    crossing3 with the link faults of test_run (loss, latency and a cut, on simulated
    time with seeded draws), which make vehicle 3 fall back to HOLD and be re-engaged."""
    mission = tmp_path / f"{example}.toml"
    mission.write_text((REPO / "examples" / f"{example}.toml").read_text()
                       + (FAULTS if faults else ""))
    procs = [subprocess.Popen([SWARM, "run", str(mission), "--out", str(tmp_path / f"r{k}"),
                               "--quiet", "--lockstep", "--autopilot", autopilot],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
    a, b = (json.loads((tmp_path / f"r{k}" / "report.json").read_text()) for k in range(2))
    assert a["clock"] == b["clock"] == "lockstep"
    assert a["swarm"]["all_arrived"]
    assert a["swarm"]["reengagements"] == (1 if faults else 0)
    assert figures(a) == figures(b)
    for r in (a, b):
        assert isinstance(r["speedup"], float) and r["speedup"] > 0


def test_lockstep_with_a_real_autopilot_is_refused(tmp_path):
    """A vehicle on a URL keeps its own clock: one line naming it, exit 2, nothing
    written into the output folder."""
    text = (REPO / "examples" / "single.toml").read_text()
    assert "connection" not in text
    text = text.replace("[[vehicles]]\n", '[[vehicles]]\nconnection = "udpout:127.0.0.1:14541"\n')
    mission = tmp_path / "real.toml"
    mission.write_text(text)
    out = tmp_path / "out"
    proc = subprocess.run([SWARM, "run", str(mission), "--out", str(out), "--lockstep"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "--lockstep" in lines[0] and "udpout:127.0.0.1:14541" in lines[0]
    assert not out.exists() or [p.name for p in out.iterdir()] == []


def test_lockstep_with_a_speedup_is_refused(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([SWARM, "run", str(REPO / "examples" / "single.toml"), "--out",
                           str(out), "--lockstep", "--speedup", "4"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--speedup" in lines[0] and "Traceback" not in proc.stderr


def test_without_lockstep_the_report_says_real_time(tmp_path):
    """The default is unchanged: the wall clock, K x with --speedup (the report's speedup
    is mission seconds per wall second, so K)."""
    proc, report, _ = swarm_run(REPO / "examples" / "single.toml", tmp_path, "--speedup", "4")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert report["clock"] == "real-time"
    assert report["speedup"] == pytest.approx(4.0, rel=0.01)
