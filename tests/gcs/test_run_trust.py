"""`swarm run` against what it must not trust: a NaN in the telemetry, a spoofing zenoh
peer on its bus, a vehicle never heard from. Real pieces only: UDP MAVLink to sitl_fake
on 127.0.0.1 (through a relay that corrupts samples), real zenoh sessions, the CLI in a
subprocess; every wait bounded, assertions on the report's counts."""

from __future__ import annotations

import json
import os
import selectors
import shutil
import socket
import struct
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from pymavlink import mavutil
from pymavlink.generator.mavcrc import x25crc

from gcs.mission import load_mission
from gcs.runner import MissionRunner, RunOptions
from links.busconfig import BusConfig, alive_key, free_local_endpoint, state_key
from links.statebus import ZenohStateBus
from links.statecodec import encode
from planner.types import Intent, VehicleState
from sitl_fake import FakeSwarm, free_udp_ports

REPO = Path(__file__).resolve().parents[2]
SWARM = shutil.which("swarm", path=str(Path(sys.executable).parent)) or "swarm"
LOCAL_POSITION_NED = 32
CRC_EXTRA = mavutil.mavlink.mavlink_map[LOCAL_POSITION_NED].crc_extra


def strict_json(text: str) -> Any:
    """json.loads that refuses NaN and +-Infinity (which Python's json accepts)."""

    def refuse(name: str) -> Any:
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def swarm_run(mission: Path, out: Path, *extra: str, timeout: float = 180
              ) -> tuple[subprocess.CompletedProcess[str], dict[str, Any]]:
    proc = subprocess.run([SWARM, "run", str(mission), "--out", str(out), "--json", *extra],
                          capture_output=True, text=True, timeout=timeout)
    for line in proc.stdout.splitlines():
        if line.startswith("{"):
            strict_json(line)  # every line printed is valid JSON too
    report = strict_json((out / "report.json").read_text())
    return proc, report


def two_vehicle_mission(tmp_path: Path, urls: list[str], extra: str = "") -> Path:
    text = ('[mission]\nname = "trust"\nready_timeout_s = 5\n'
            '[map]\nsize_m = [20, 10]\nresolution_m = 0.5\n' + extra)
    for k, (url, start, goal) in enumerate(zip(urls, [(2.0, 2.0), (2.0, 8.0)],
                                               [(18.0, 8.0), (18.0, 2.0)], strict=True)):
        text += (f'[[vehicles]]\nid = {k + 1}\nconnection = "{url}"\n'
                 f"start = [{start[0]}, {start[1]}]\ngoal = [{goal[0]}, {goal[1]}]\n"
                 "altitude_m = 4\n")
    path = tmp_path / "trust.toml"
    path.write_text(text)
    return path


STARTS_NED = [(2.0, 2.0), (8.0, 2.0)]


# --------------------------------------------------------------------------- NaN


class CorruptingRelay:
    """A UDP relay between the GCS and one sitl_fake vehicle on 127.0.0.1 that turns the
    x (north) of the first ``count`` LOCAL_POSITION_NED samples with x beyond
    ``north_m`` (in flight, by construction) into NaN, re-checksummed so that the GCS's
    parser takes them. Bounded: stops on close()."""

    def __init__(self, vehicle_port: int, north_m: float, count: int) -> None:
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the GCS
        self.down.bind(("127.0.0.1", 0))
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the vehicle
        self.up.bind(("127.0.0.1", 0))
        self.port = self.down.getsockname()[1]
        self.north_m, self.count = north_m, count
        self.corrupted = 0
        self.gcs: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="nan-relay", daemon=True)
        self._thread.start()

    def _corrupt(self, data: bytes) -> bytes:
        if len(data) < 12 or data[0] != 0xFD or data[2] != 0:  # MAVLink 2, unsigned only
            return data
        length = data[1]
        msgid = data[7] | data[8] << 8 | data[9] << 16
        if msgid != LOCAL_POSITION_NED or len(data) != 10 + length + 2 or length < 8:
            return data
        payload = bytearray(data[10:10 + length])
        (north,) = struct.unpack_from("<f", payload, 4)
        if self.corrupted >= self.count or not north > self.north_m:
            return data
        payload[4:8] = struct.pack("<f", float("nan"))
        crc = x25crc(data[1:10] + bytes(payload))
        crc.accumulate(bytes([CRC_EXTRA]))
        self.corrupted += 1
        return data[:10] + bytes(payload) + struct.pack("<H", crc.crc)

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.down, selectors.EVENT_READ)
        sel.register(self.up, selectors.EVENT_READ)
        while not self._stop.is_set():
            for key, _ in sel.select(timeout=0.1):
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                try:
                    data, addr = sock.recvfrom(65535)
                    if sock is self.down:
                        self.gcs = addr
                        self.up.sendto(data, self.vehicle)
                    elif self.gcs is not None:
                        self.down.sendto(self._corrupt(data), self.gcs)
                except OSError:
                    continue
        sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.down.close()
        self.up.close()


def test_a_nan_position_is_dropped_and_the_mission_flies_on(tmp_path: Path) -> None:
    """Issue 10.3: one non-finite LOCAL_POSITION_NED aborted every vehicle ("cannot
    encode state") and left NaN in report.json."""
    ports = free_udp_ports(2)
    relay = CorruptingRelay(ports[0], north_m=4.0, count=3)  # it flies from 2 to 8 m north
    try:
        mission = two_vehicle_mission(
            tmp_path, [f"udpout:127.0.0.1:{relay.port}", f"udpout:127.0.0.1:{ports[1]}"])
        with FakeSwarm(n=2, base_port=ports[0], autopilot="px4", speedup=2.0,
                       starts_ned=STARTS_NED):
            proc, report = swarm_run(mission, tmp_path / "out")
    finally:
        relay.close()
    assert relay.corrupted == 3
    swarm = report["swarm"]
    assert swarm["aborted"] is None, proc.stderr[-2000:]
    assert swarm["all_arrived"] and swarm["ok"] and proc.returncode == 0
    # dropped by the link or by the runner, but dropped and counted, all three
    assert report["vehicles"][0]["telemetry_non_finite"] == 3
    assert report["vehicles"][1]["telemetry_non_finite"] == 0


# --------------------------------------------------------------------------- spoofing


class Spoofer:
    """A zenoh peer on the GCS's bus (no credentials) that, until stopped, publishes a
    fake vehicle on each goal (ids not in the mission), a vehicle-2 state 500 m off the
    map, and declares then withdraws a liveliness token for vehicle 1, every 10 ms
    (the token every 50 ms). It connects to ``endpoint``, or with ``listen`` listens
    there for the GCS to connect to it: then it is on the bus from the moment the GCS
    opens it (a lockstep flight is over in a second or two of wall time)."""

    PERIOD_S = 0.01

    def __init__(self, endpoint: str, mission: str, goals_xy: list[tuple[float, float]],
                 *, listen: bool = False):
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
        else:
            conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
            conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        self.mission = mission
        self.goals = goals_xy
        self.rounds = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="spoofer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t = 0.0
        while not self._stop.wait(self.PERIOD_S):
            t += self.PERIOD_S
            for k, (gx, gy) in enumerate(self.goals):
                vid = 90 + k
                st = VehicleState(vid, t, (gy, gx, -5.0), mode="FAKE")
                it = Intent(vid, t, 0.1, np.array([[gy, gx, -5.0]] * 2), radius_m=1.5,
                            stalled=True)
                self.session.put(state_key(self.mission, vid), encode(st, it))
            far = VehicleState(2, t, (5.0, 500.0, -5.0), (0.0, -1.0, 0.0), mode="FAKE")
            self.session.put(state_key(self.mission, 2), encode(far))
            if self.rounds % 5 == 0:
                token = self.session.liveliness().declare_token(alive_key(self.mission, 1))
                token.undeclare()
            self.rounds += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.session.close()


@pytest.fixture
def spoofed_mission(tmp_path: Path) -> Iterator[tuple[Path, Spoofer]]:
    endpoint = free_local_endpoint()
    mission = tmp_path / "spoofed.toml"
    text = ((REPO / "examples" / "crossing3.toml").read_text()
            + f'\n[bus]\nconnect = ["{endpoint}"]\n')
    mission.write_text(text)
    goals = [(27.5, 14.5), (14.5, 27.5), (1.5, 16.0)]  # crossing3's goals
    spoofer = Spoofer(endpoint, "crossing3", goals, listen=True)
    try:
        yield mission, spoofer
    finally:
        spoofer.close()


def test_a_spoofing_peer_on_the_bus_changes_nothing(
        tmp_path: Path, spoofed_mission: tuple[Path, Spoofer]) -> None:
    """Issue 10.2: fake vehicles on the goals, a fake vehicle 2 far away, a fake
    liveliness withdrawal of vehicle 1: each is ignored or dropped, and counted. The
    flight is in lockstep (its figures then do not depend on the load); the spoofer
    publishes on the wall clock, as an outsider would."""
    mission, spoofer = spoofed_mission
    proc, report = swarm_run(mission, tmp_path / "out", "--lockstep")
    swarm = report["swarm"]
    assert swarm["aborted"] is None, proc.stderr[-2000:]
    assert swarm["all_arrived"] and swarm["separation_violations"] == 0
    assert spoofer.rounds > 20
    perception = swarm["perception"]
    # the zenoh bus itself refuses states and presence changes for vehicles it
    # publishes, and drops the fake vehicles (ids not in the mission) on arrival
    assert perception["bus"]["own_remote_state"] > 0
    assert perception["bus"]["own_remote_presence"] > 0
    assert perception["bus"]["foreign_id"] >= 3
    assert perception["accepted"] == 0 and perception["dropped_total"] == 0


# --------------------------------------------------------------------------- never heard


def test_a_vehicle_never_heard_from_is_reported_not_waited_for(tmp_path: Path) -> None:
    """Issue 10.6: the safe stop waited 60 s for a vehicle that never answered."""
    ports = free_udp_ports(3)
    silent = ports[2]  # nothing listens there
    mission = two_vehicle_mission(
        tmp_path, [f"udpout:127.0.0.1:{ports[0]}", f"udpout:127.0.0.1:{silent}"])
    with FakeSwarm(n=1, base_port=ports[0], autopilot="px4", speedup=2.0,
                   starts_ned=STARTS_NED[:1]):
        proc, report = swarm_run(mission, tmp_path / "out", timeout=150)
    assert proc.returncode == 1
    swarm = report["swarm"]
    assert swarm["aborted"] and "vehicle 2" in swarm["aborted"]
    assert swarm["never_heard_from"] == [2]
    v2 = report["vehicles"][1]
    assert v2["never_heard_from"] and "never heard from" in v2["error"]
    assert "not reachable for the safe stop" not in v2["error"]
    v1 = report["vehicles"][0]
    assert not v1["never_heard_from"] and v1["phase"] != "failed"


# --------------------------------------------------------------------------- authenticated


def test_swarm_run_on_an_authenticated_bus_refuses_an_unauthenticated_peer(
        tmp_path: Path) -> None:
    """The GCS flies crossing3 on a bus with credentials: the spoofer (no credentials)
    publishes all along and is never heard; a member with credentials (listening only,
    it declares no vehicle) hears the fleet."""
    creds = tmp_path / "bus.credentials"
    creds.write_text("gcs:gcs-Pw-1\nagent:agent-Pw-2\n")
    os.chmod(creds, 0o600)
    endpoint = free_local_endpoint()
    path = tmp_path / "secured.toml"
    path.write_text((REPO / "examples" / "crossing3.toml").read_text()
                    + f'\n[bus]\nlisten = ["{endpoint}"]\ncredentials_file = "bus.credentials"'
                    '\nuser = "gcs"\n')
    mission = load_mission(path)
    member = ZenohStateBus(BusConfig("crossing3", connect=(endpoint,),
                                     credentials_file=str(creds), user="agent"))
    heard: set[int] = set()
    spoofer = Spoofer(endpoint, "crossing3", [(27.5, 14.5), (14.5, 27.5), (1.5, 16.0)])

    def progress(event: dict[str, Any]) -> None:  # on the control loop: keep it short
        heard.update(n.state.vehicle_id for n in member.neighbours(-1) if not n.stale)

    try:
        runner = MissionRunner(mission, RunOptions(out_dir=tmp_path / "out", speedup=4.0),
                               progress=progress)
        report = runner.run()
    finally:
        spoofer.close()
        member.close()
    swarm = report["swarm"]
    assert swarm["aborted"] is None and swarm["all_arrived"]
    assert spoofer.rounds > 20
    assert heard == {1, 2, 3}  # the positive control: members do hear the fleet
    perception = swarm["perception"]
    # nothing of the spoofer's came in: not even to be refused by the bus or the gate
    assert perception["bus"]["own_remote_state"] == 0
    assert perception["bus"]["own_remote_presence"] == 0
    assert perception["bus"]["foreign_id"] == 0
    assert perception["dropped_total"] == 0 and perception["accepted"] == 0
    assert strict_json((tmp_path / "out" / "report.json").read_text())["swarm"] == swarm
