"""A scripted MAVLink vehicle on 127.0.0.1 for the link's unit tests (real UDP, pymavlink
codec), plus checks of the peer itself so a broken peer cannot make link tests pass.

The peer answers COMMAND_LONG according to a per-command script ("accept", "ignore",
"reject", "unsupported", "ignore:N" = ignore the first N attempts), applies arm, mode and
takeoff commands to its own state, streams telemetry, and records what it received.
"""

from __future__ import annotations

import functools
import math
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as m2

from tests import polling

PX4 = m2.MAV_AUTOPILOT_PX4
ARDUPILOT = m2.MAV_AUTOPILOT_ARDUPILOTMEGA
PX4_OFFBOARD = 6 << 16
PX4_POSCTL = 3 << 16
PX4_TAKEOFF = (4 << 16) | (2 << 24)
PX4_LOITER = (4 << 16) | (3 << 24)
COPTER_STABILIZE = 0
COPTER_GUIDED = 4
HOME_AMSL_M = 488.0


@dataclass
class PeerVehicle:
    """State of one scripted vehicle (one system id)."""

    sysid: int
    autopilot: int
    custom_mode: int
    armed: bool = False
    position_ned_m: tuple[float, float, float] = (1.0, 2.0, -0.0)
    velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.25
    heartbeats_on: bool = True
    healthy: bool = True


@dataclass
class Received:
    """One message the peer received, with the peer's monotonic receive time."""

    time_s: float
    msg: Any


@dataclass
class ScriptedPeer:
    """Serves one UDP port for one or several system ids (a shared link)."""

    vehicles: list[PeerVehicle]
    script: dict[int, str] = field(default_factory=dict)
    signing_key: bytes | None = None
    ack_target_system: int | None = None  # override COMMAND_ACK.target_system (foreign ACKs)
    telemetry_hz: float = 20.0

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.port = int(self.sock.getsockname()[1])
        self.client: tuple[str, int] | None = None
        self.received: list[Received] = []
        self.attempts: dict[int, int] = {}
        self.lock = threading.Lock()
        self.parser = m2.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True
        self.codecs = {v.sysid: m2.MAVLink(None, v.sysid, 1) for v in self.vehicles}
        if self.signing_key is not None:
            for mav in [self.parser, *self.codecs.values()]:
                mav.signing.secret_key = self.signing_key
                mav.signing.link_id = 7
                mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
                mav.signing.sign_outgoing = True
        self.bad_signatures = 0
        self.sent_datagrams: deque[bytes] = deque(maxlen=2000)  # what an eavesdropper saw
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="scripted-peer", daemon=True)

    def __enter__(self) -> ScriptedPeer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def vehicle(self, sysid: int) -> PeerVehicle:
        return next(v for v in self.vehicles if v.sysid == sysid)

    def messages(self, mtype: str) -> list[Any]:
        with self.lock:
            return [r.msg for r in self.received if r.msg.get_type() == mtype]

    def commands(self, command: int) -> list[Any]:
        return [m for m in self.messages("COMMAND_LONG") if m.command == command]

    # -- internals --------------------------------------------------------------------------
    def _send(self, sysid: int, msg: Any) -> None:
        if self.client is None:
            return
        mav = self.codecs[sysid]
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        self.send_raw(buf)

    def send_raw(self, data: bytes) -> None:
        """Send ``data`` as it is, from the vehicle's own address (e.g. a replay)."""
        if self.client is None:
            return
        self.sent_datagrams.append(bytes(data))
        try:
            self.sock.sendto(data, self.client)
        except OSError:
            pass

    def _run(self) -> None:
        period = 1.0 / self.telemetry_hz
        next_tel = time.monotonic()
        next_hb = next_tel
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                data = b""
            except OSError:
                break
            if data:
                self.client = addr
                for msg in self.parser.parse_buffer(data) or []:
                    if msg.get_type() == "BAD_DATA":
                        self.bad_signatures += 1
                        continue
                    with self.lock:
                        self.received.append(Received(time.monotonic(), msg))
                    self._handle(msg)
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.1
                for v in self.vehicles:
                    if v.heartbeats_on:
                        self._heartbeat(v)
            if now >= next_tel:
                next_tel = now + period
                for v in self.vehicles:
                    self._telemetry(v)

    def _heartbeat(self, v: PeerVehicle) -> None:
        base = m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            m2.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0)
        self._send(v.sysid, m2.MAVLink_heartbeat_message(
            m2.MAV_TYPE_QUADROTOR, v.autopilot, base, v.custom_mode, m2.MAV_STATE_STANDBY, 3))

    def _telemetry(self, v: PeerVehicle) -> None:
        x, y, z = v.position_ned_m
        vx, vy, vz = v.velocity_ned_m_s
        boot_ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        self._send(v.sysid, m2.MAVLink_local_position_ned_message(boot_ms, x, y, z, vx, vy, vz))
        self._send(v.sysid, m2.MAVLink_attitude_message(boot_ms, 0.0, 0.0, v.yaw_rad, 0.0, 0.0,
                                                        0.1))
        prearm = m2.MAV_SYS_STATUS_PREARM_CHECK
        self._send(v.sysid, m2.MAVLink_sys_status_message(
            prearm, prearm, prearm if v.healthy else 0, 0, 12000, 0, 77, 0, 0, 0, 0, 0, 0))
        self._send(v.sysid, m2.MAVLink_global_position_int_message(
            boot_ms, 0, 0, int((HOME_AMSL_M - z) * 1000), int(-z * 1000), 0, 0, 0, 0))
        landed = m2.MAV_LANDED_STATE_IN_AIR if -z > 0.1 else m2.MAV_LANDED_STATE_ON_GROUND
        self._send(v.sysid, m2.MAVLink_extended_sys_state_message(0, landed))

    def _handle(self, msg: Any) -> None:
        if msg.get_type() != "COMMAND_LONG":
            return
        v = next((v for v in self.vehicles if v.sysid == msg.target_system), None)
        if v is None:
            return
        key = (msg.target_system << 16) | msg.command
        attempt = self.attempts.get(key, 0)
        self.attempts[key] = attempt + 1
        action = self.script.get(msg.command, "accept")
        if action == "ignore":
            return
        if action.startswith("ignore:") and attempt < int(action.split(":")[1]):
            return
        result = {"reject": m2.MAV_RESULT_DENIED,
                  "unsupported": m2.MAV_RESULT_UNSUPPORTED}.get(action, m2.MAV_RESULT_ACCEPTED)
        if result == m2.MAV_RESULT_ACCEPTED:
            self._apply(v, msg)
        target = self.ack_target_system if self.ack_target_system is not None else 255
        self._send(v.sysid, m2.MAVLink_command_ack_message(msg.command, result, 0, 0, target,
                                                           msg.get_srcComponent()))

    def _apply(self, v: PeerVehicle, msg: Any) -> None:
        if msg.command == m2.MAV_CMD_COMPONENT_ARM_DISARM:
            v.armed = msg.param1 > 0.5
        elif msg.command == m2.MAV_CMD_DO_SET_MODE:
            if v.autopilot == PX4:
                v.custom_mode = (int(msg.param2) << 16) | (int(msg.param3) << 24)
            else:
                v.custom_mode = int(msg.param2)
        elif msg.command == m2.MAV_CMD_NAV_TAKEOFF:
            alt = msg.param7 - HOME_AMSL_M if v.autopilot == PX4 else msg.param7
            if math.isfinite(alt):
                x, y, _ = v.position_ned_m
                v.position_ned_m = (x, y, -alt)
            if v.autopilot == PX4:
                v.custom_mode = PX4_LOITER


def px4(sysid: int = 1) -> PeerVehicle:
    return PeerVehicle(sysid=sysid, autopilot=PX4, custom_mode=PX4_POSCTL)


def ardupilot(sysid: int = 1) -> PeerVehicle:
    return PeerVehicle(sysid=sysid, autopilot=ARDUPILOT, custom_mode=COPTER_STABILIZE)


wait_until = functools.partial(polling.wait_until, step_s=0.01)


# -- checks of the peer itself ------------------------------------------------------------------


def test_peer_answers_a_plain_pymavlink_client() -> None:
    with ScriptedPeer([px4(3)]) as peer:
        client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        client.settimeout(0.2)
        mav = m2.MAVLink(None, 255, 190)
        cmd = m2.MAVLink_command_long_message(3, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                              1, 0, 0, 0, 0, 0, 0)
        client.sendto(cmd.pack(mav), ("127.0.0.1", peer.port))
        parser = m2.MAVLink(None, 0, 0)
        acks: list[Any] = []
        deadline = time.monotonic() + 5.0
        while not acks and time.monotonic() < deadline:
            try:
                data = client.recv(65535)
            except TimeoutError:
                continue
            acks += [m for m in parser.parse_buffer(data) or [] if m.get_type() == "COMMAND_ACK"]
        client.close()
        assert acks and acks[0].result == m2.MAV_RESULT_ACCEPTED
        assert acks[0].get_srcSystem() == 3
        assert peer.vehicle(3).armed
