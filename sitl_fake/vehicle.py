"""One emulated vehicle: MAVLink protocol handling and the autopilot's mode logic.

The vehicle owns its UDP socket, its pymavlink codec (no I/O in the codec: the vehicle reads
and writes the socket itself), its parameters and its mode state machine. Its dynamics live in
one row of the shared ``physics.Fleet`` arrays, which the swarm steps for all vehicles at once;
each tick the vehicle writes its control targets into that row.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake.faults import Address, FaultLink
from sitl_fake.flavours import Flavour, ModeInfo
from sitl_fake.params import Parameters
from sitl_fake.peers import MAX_PEERS, SIGNING_EPOCH_S, PeerTable, SignatureCheck
from sitl_fake.physics import YAW_HOLD, YAW_RATE, YAW_TARGET, Fleet

log = logging.getLogger(__name__)

M = mavlink2
EARTH_RADIUS_M = 6378137.0
CLIENT_TIMEOUT_S = 5.0  # wall seconds a peer stays a telemetry destination after its last packet
BATTERY_ENDURANCE_S = 1200.0  # a full battery hovers this long
MIN_ARM_BATTERY = 0.15
RETRY_WINDOW_S = 5.0  # a COMMAND_LONG retry (confirmation > 0) this soon is not re-executed
# with a key, the one message MAVLink 2 lets through unsigned (a radio modem's own status)
UNSIGNED_ALLOWED = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS})

# message id -> default rate (Hz) of the streams every vehicle sends; 0 = only on request
DEFAULT_STREAM_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 0.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 0.0,
}
STREAM_IDS: tuple[int, ...] = tuple(DEFAULT_STREAM_HZ)

_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)
_MOTORS = M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS


def _same_params(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Equal command parameters, NaN equal to NaN (MAVLink's "unused")."""
    return all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True))


def _int(x: float, default: int = -1) -> int:
    """A command parameter as an int; NaN (``unused`` in MAVLink) becomes ``default``."""
    return int(round(x)) if math.isfinite(x) else default


@dataclass
class Snapshot:
    """Per-tick Python copies of the fleet arrays (reported values, with position noise)."""

    pos: list[list[float]] = field(default_factory=list)
    vel: list[list[float]] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    yaw_rate: list[float] = field(default_factory=list)
    roll: list[float] = field(default_factory=list)
    pitch: list[float] = field(default_factory=list)


@dataclass
class Setpoint:
    """The latest SET_POSITION_TARGET_LOCAL_NED, already converted to the local NED frame."""

    time_s: float
    pos_mask: tuple[bool, bool, bool]
    pos: tuple[float, float, float]
    vel_mask: tuple[bool, bool, bool]
    vel: tuple[float, float, float]
    yaw_rad: float | None
    yaw_rate_rad_s: float | None


class Vehicle:
    """One vehicle's protocol endpoint and autopilot logic (driven by ``FakeSwarm``'s thread)."""

    def __init__(
        self,
        *,
        index: int,
        flavour: Flavour,
        fleet: Fleet,
        sock: socket.socket,
        home: tuple[float, float, float],
        spawn_ne_m: tuple[float, float],
        fault: FaultLink,
        outs: tuple[Address, ...],
        signing_key: bytes | None,
        snapshot: Callable[[], Snapshot],
        set_interval: Callable[[int, int, float], bool],
        get_interval: Callable[[int, int], float],
        client_timeout_s: float = CLIENT_TIMEOUT_S,
        max_peers: int = MAX_PEERS,
    ) -> None:
        self.index = index
        self.client_timeout_s = client_timeout_s
        self.peers = PeerTable(outs, client_timeout_s, max_peers)
        self.sysid = index + 1
        self.flavour = flavour
        self.fleet = fleet
        self.sock = sock
        self.home = home
        self.spawn_ne_m = spawn_ne_m
        self.fault = fault
        self.outs = outs
        self._snapshot = snapshot
        self._set_interval = set_interval
        self._get_interval = get_interval
        self.mav = M.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.signed = signing_key is not None
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_S) * 100000)
            self.mav.signing.allow_unsigned_callback = self._allow_unsigned
            self.mav.check_signature = SignatureCheck(self.mav.signing)
        self.params = Parameters(flavour.params.values())
        self._wall_s = 0.0  # wall time of the datagram being handled
        self.counters: dict[str, int] = {
            k: 0
            for k in (
                "rx_datagrams",
                "rx_packets",
                "bad_packets",
                "rejected_unsigned",
                "unanswered",
                "refused_peers",
                "gcs_conflicts",
                "refused_params",
                "unknown_messages",
                "ignored_other_target",
                "dropped_in",
                "cut_in",
                "dropped_out",
                "cut_out",
                "tx_packets",
                "commands",
                "muted_commands",
                "command_retries",
                "setpoints",
            )
        }
        self.now_s = 0.0
        self.mode: ModeInfo = flavour.mode(flavour.default_mode)
        self.mode_entered_s = 0.0
        self.armed = False
        self.airborne = False
        self.landed = True
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self._landed_since: float | None = None
        self.battery = 1.0
        self.setpoint: Setpoint | None = None
        self.last_gcs_heartbeat_s: float | None = None
        self.gcs_failsafe_active = False
        self.failsafe = False
        self._hold_pos: tuple[float, float, float] | None = None
        self._land_ne: tuple[float, float] | None = None
        self._takeoff_alt_m: float | None = None
        self._takeoff_ne: tuple[float, float] | None = None
        self._rtl_phase = "climb"
        self._ctrl_key: tuple[Any, ...] | None = None
        self._statustext_id = 0
        # (sender sysid, compid, command) -> (params, result, sim time) of the last execution
        self._last_commands: dict[tuple[int, int, int], tuple[tuple[float, ...], int, float]] = {}
        self._apply_limits()
        self._handlers: dict[int, Callable[[Any, Address], None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            M.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            M.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            M.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_setpoint,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            M.MAVLINK_MSG_ID_PING: self._on_ping,
            M.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
        }
        self._builders: dict[int, Callable[[], Any]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            M.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }

    # ------------------------------------------------------------------ I/O
    @staticmethod
    def _allow_unsigned(_mav: Any, msg_id: int) -> bool:
        return msg_id in UNSIGNED_ALLOWED

    def destinations(self, wall_s: float) -> list[Address]:
        """Live peers (a valid HEARTBEAT within ``client_timeout_s``) and the push addresses."""
        return self.peers.destinations(wall_s)

    def has_destinations(self) -> bool:
        return bool(self.peers)

    def _reply(self, msg: Any, addr: Address) -> None:
        """Answer ``addr`` only if it is a peer: a packet from anyone else gets nothing back."""
        if self.peers.may_reply(addr):
            self.emit(msg, addr)
        else:
            self.counters["unanswered"] += 1

    def emit(self, msg: Any, addr: Address | None = None) -> None:
        """Encode ``msg`` once and send it to ``addr`` or to every current destination."""
        dests = [addr] if addr is not None else self.destinations(time.monotonic())
        if not dests:
            return
        data = msg.pack(self.mav)
        # pack() does not advance the sequence number (only MAVLink.send does); clients
        # count gaps in it as packet loss
        self.mav.seq = (self.mav.seq + 1) % 256
        self.send_bytes(data, dests)

    def send_bytes(self, data: bytes, dests: list[Address]) -> None:
        fault = self.fault
        active = fault.config.active
        for d in dests:
            if active:
                fate = fault.outbound(self.now_s, data, d)
                if fate != "send":
                    if fate == "lost":
                        self.counters["dropped_out"] += 1
                    elif fate == "cut":
                        self.counters["cut_out"] += 1
                    continue
            self._sendto(data, d)

    def _sendto(self, data: bytes, d: Address) -> None:
        try:
            self.sock.sendto(data, d)
            self.counters["tx_packets"] += 1
        except OSError as e:  # e.g. ECONNREFUSED from an earlier send, or a full buffer
            log.debug("vehicle %d: send to %s failed: %s", self.sysid, d, e)

    def flush_delayed(self) -> None:
        for data, d in self.fault.due_outbound(self.now_s):
            self._sendto(data, d)
        for data, addr in self.fault.due_inbound(self.now_s):
            self.handle_datagram(data, addr, time.monotonic())

    def receive(self, data: bytes, addr: Address, wall_s: float) -> None:
        """A datagram arrived on the socket: apply inbound faults, then handle it."""
        self.counters["rx_datagrams"] += 1
        if self.fault.config.active:
            fate = self.fault.inbound(self.now_s, data, addr)
            if fate != "deliver":
                if fate == "lost":
                    self.counters["dropped_in"] += 1
                elif fate == "cut":
                    self.counters["cut_in"] += 1
                return
        self.handle_datagram(data, addr, wall_s)

    def handle_datagram(self, data: bytes, addr: Address, wall_s: float) -> None:
        self._wall_s = wall_s
        mav = self.mav
        # one UDP datagram holds whole packets: never let a truncated one swallow the next
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = M.HEADER_LEN_V1 + 2
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception as e:  # robust_parsing should prevent this; never crash a vehicle
            log.debug("vehicle %d: parse error %s", self.sysid, e)
            self.counters["bad_packets"] += 1
            return
        for m in msgs:
            mid = m.get_msgId()
            if mid == M.MAVLINK_MSG_ID_BAD_DATA:
                reason = str(getattr(m, "reason", ""))
                if "signature" in reason:
                    self.counters["rejected_unsigned"] += 1
                else:
                    self.counters["bad_packets"] += 1
                continue
            if mid < 0:
                self.counters["unknown_messages"] += 1
                continue
            self.counters["rx_packets"] += 1
            if not self.signed or m._signed:  # an unsigned RADIO_STATUS keeps no peer alive
                self.peers.heard(addr, wall_s)
            handler = self._handlers.get(mid)
            if handler is None:
                continue
            try:
                handler(m, addr)
            except Exception:  # a malformed field must not stop the vehicle
                log.exception("vehicle %d: handler for %s failed", self.sysid, m.get_type())
                self.counters["bad_packets"] += 1

    def _for_me(self, m: Any) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        if ts not in (0, self.sysid) or tc not in (0, 1):
            self.counters["ignored_other_target"] += 1
            return False
        return True

    def statustext(self, severity: int, text: str, addr: Address | None = None) -> None:
        """Send STATUSTEXT (50 characters at most) to ``addr``, or to every destination."""
        log.info("vehicle %d: %s", self.sysid, text)
        self.emit(self.mav.statustext_encode(severity, text[:50].encode("ascii", "replace")), addr)

    def _note_command(self, m: Any, addr: Address) -> None:
        """Track the commanding GCS; a second one commanding at once is told, and so is the
        first, each naming the other (MAVLink has no message for this, so STATUSTEXT)."""
        hdr = m.get_header()
        previous = self.peers.commanded(hdr.srcSystem, hdr.srcComponent, addr, self._wall_s)
        current = self.peers.commander
        if previous is None or current is None:
            return
        self.counters["gcs_conflicts"] += 1
        log.warning("vehicle %d: GCS %s commands while GCS %s is connected", self.sysid,
                    current, previous)
        self.statustext(M.MAV_SEVERITY_CRITICAL, f"GCS conflict: {current}", previous.address)
        self.statustext(M.MAV_SEVERITY_CRITICAL, f"GCS conflict: {previous}", current.address)

    # -------------------------------------------------------------- handlers
    def _on_heartbeat(self, m: Any, addr: Address) -> None:
        if not self.peers.heartbeat(addr, self._wall_s):
            self.counters["refused_peers"] += 1
            return
        if m.type == M.MAV_TYPE_GCS:
            self.last_gcs_heartbeat_s = self.now_s
            self.gcs_failsafe_active = False

    def _on_command_long(self, m: Any, addr: Address) -> None:
        if not self._for_me(m):
            return
        self._note_command(m, addr)
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        hdr = m.get_header()
        key = (hdr.srcSystem, hdr.srcComponent, m.command)
        cached = self._last_commands.get(key)
        if (
            m.confirmation > 0
            and cached is not None
            and self.now_s - cached[2] <= RETRY_WINDOW_S
            and _same_params(cached[0], params)
        ):
            # a retransmission of a command already executed (its ACK was lost): answer
            # again with the same result instead of running it twice
            self.counters["commands"] += 1
            self.counters["command_retries"] += 1
            if self.fault.config.mute_commands:
                self.counters["muted_commands"] += 1
                return
            self._ack(m, addr, m.command, cached[1])
            return
        result = self._command(m, addr, m.command, params, frame=None)
        if result is not None:
            self._last_commands[key] = (params, result, self.now_s)

    def _on_command_int(self, m: Any, addr: Address) -> None:
        if not self._for_me(m):
            return
        self._note_command(m, addr)
        params = (m.param1, m.param2, m.param3, m.param4, m.x / 1e7, m.y / 1e7, m.z)
        self._command(m, addr, m.command, params, frame=m.frame)

    def _ack(self, m: Any, addr: Address, command: int, result: int) -> None:
        hdr = m.get_header()
        ack = self.mav.command_ack_encode(command, result, 0, 0, hdr.srcSystem, hdr.srcComponent)
        self._reply(ack, addr)

    def _command(
        self, m: Any, addr: Address, command: int, p: tuple[float, ...], frame: int | None
    ) -> int | None:
        """Execute a command and ACK it to the sender; its result (None when muted)."""
        self.counters["commands"] += 1
        if self.fault.config.mute_commands:
            self.counters["muted_commands"] += 1
            return None
        follow_up: Any = None
        result = M.MAV_RESULT_UNSUPPORTED
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = p[1] == 21196.0
            if p[0] == 1.0:
                result = self.arm(force)
            elif p[0] == 0.0:
                result = self.disarm(force)
            else:  # only exactly 1 arms and exactly 0 disarms (inf, NaN, 0.7 do neither)
                self.statustext(M.MAV_SEVERITY_CRITICAL, f"Unsupported ARM_DISARM param: {p[0]}")
                result = self.flavour.bad_arm_param_result
        elif command == M.MAV_CMD_NAV_TAKEOFF:
            result = self.takeoff(p[6], frame)
        elif command == M.MAV_CMD_NAV_LAND:
            result = self.set_mode(self.flavour.mode(self.flavour.land_mode))
        elif command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = self.set_mode(self.flavour.mode(self.flavour.rtl_mode))
        elif command == M.MAV_CMD_DO_SET_MODE:
            if _int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                info = self.flavour.mode_from_do_set_mode(p[1], p[2])
                result = M.MAV_RESULT_UNSUPPORTED if info is None else self.set_mode(info)
            else:
                result = M.MAV_RESULT_DENIED
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = _int(p[0]), p[1]
            if not math.isfinite(interval_us):
                interval_s = -1.0
            elif interval_us < 0:
                interval_s = math.inf
            elif interval_us == 0:
                hz = DEFAULT_STREAM_HZ.get(msg_id, 0.0)
                interval_s = 1.0 / hz if hz > 0 else math.inf
            else:
                interval_s = interval_us / 1e6
            ok = interval_s != -1.0 and self._set_interval(self.index, msg_id, interval_s)
            result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
        elif command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _int(p[0])
            if msg_id in DEFAULT_STREAM_HZ:
                iv = self._get_interval(self.index, msg_id)
                us = -1 if math.isinf(iv) else int(iv * 1e6)
                follow_up = self.mav.message_interval_encode(msg_id, us)
                result = M.MAV_RESULT_ACCEPTED
            else:
                result = M.MAV_RESULT_DENIED
        elif command in (
            M.MAV_CMD_REQUEST_MESSAGE,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            M.MAV_CMD_GET_HOME_POSITION,
        ):
            if command == M.MAV_CMD_REQUEST_MESSAGE:
                msg_id = _int(p[0])
            elif command == M.MAV_CMD_GET_HOME_POSITION:
                msg_id = M.MAVLINK_MSG_ID_HOME_POSITION
            else:
                msg_id = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            builder = self._builders.get(msg_id)
            if builder is None:
                result = M.MAV_RESULT_DENIED
            else:
                follow_up = builder()
                result = M.MAV_RESULT_ACCEPTED
        log.debug("vehicle %d: command %d %s -> %d", self.sysid, command, p, result)
        self._ack(m, addr, command, result)
        if follow_up is not None:
            self.emit(follow_up)
        return result

    def _on_set_mode(self, m: Any, addr: Address) -> None:
        if m.target_system not in (0, self.sysid):
            self.counters["ignored_other_target"] += 1
            return
        self._note_command(m, addr)
        self.counters["commands"] += 1
        if self.fault.config.mute_commands:
            self.counters["muted_commands"] += 1
            return
        info = None
        if m.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            info = self.flavour.mode_from_custom(m.custom_mode)
        result = M.MAV_RESULT_UNSUPPORTED if info is None else self.set_mode(info)
        self._ack(m, addr, M.MAVLINK_MSG_ID_SET_MODE, result)

    def _on_setpoint(self, m: Any, addr: Address) -> None:
        if not self._for_me(m):
            return
        self._note_command(m, addr)
        tm = m.type_mask
        frame = m.coordinate_frame
        i = self.index
        yaw_now = float(self.fleet.yaw[i])
        pos_now = self.fleet.pos[i]
        pos_mask = (not tm & 1, not tm & 2, not tm & 4)
        vel_mask = (not tm & 8, not tm & 16, not tm & 32)
        px, py, pz = m.x, m.y, m.z
        vx, vy, vz = m.vx, m.vy, m.vz
        if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD):
            c, s = math.cos(yaw_now), math.sin(yaw_now)
            vx, vy = c * vx - s * vy, s * vx + c * vy
            if frame == M.MAV_FRAME_BODY_OFFSET_NED:
                px, py = c * px - s * py, s * px + c * py
        if frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            px, py, pz = px + pos_now[0], py + pos_now[1], pz + pos_now[2]
        elif frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_FRD):
            self.counters["bad_packets"] += 1
            return
        values = (px, py, pz, vx, vy, vz)
        used = pos_mask + vel_mask
        if not all(math.isfinite(v) for v, u in zip(values, used, strict=True) if u):
            self.counters["bad_packets"] += 1
            return
        yaw = None if tm & 1024 or not math.isfinite(m.yaw) else float(m.yaw)
        yaw_rate = None if tm & 2048 or not math.isfinite(m.yaw_rate) else float(m.yaw_rate)
        self.setpoint = Setpoint(
            self.now_s,
            pos_mask,
            (float(px), float(py), float(pz)),
            vel_mask,
            (float(vx), float(vy), float(vz)),
            yaw,
            yaw_rate,
        )
        self.counters["setpoints"] += 1

    def _param_value(self, name: str) -> Any:
        ptype = self.params.specs[name].ptype
        wire = self.flavour.encode_param(self.params[name], ptype)
        return self.mav.param_value_encode(
            name.encode("ascii"), wire, ptype, len(self.params), self.params.index(name)
        )

    def _on_param_request_list(self, m: Any, _addr: Address) -> None:
        if not self._for_me(m):
            return
        for name in self.params.names:
            self.emit(self._param_value(name))

    def _on_param_request_read(self, m: Any, _addr: Address) -> None:
        if not self._for_me(m):
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "ignore")
        if m.param_index >= 0:
            if m.param_index >= len(self.params):
                return
            name = self.params.names[m.param_index]
        if name in self.params:
            self.emit(self._param_value(name))

    def _on_param_set(self, m: Any, addr: Address) -> None:
        if not self._for_me(m):
            return
        self._note_command(m, addr)
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "ignore")
        if name not in self.params:
            self.statustext(M.MAV_SEVERITY_WARNING, f"Unknown parameter {name}")
            return
        value = self.flavour.decode_param(m.param_value, self.params.specs[name].ptype)
        refusal = self.params.set(name, value)
        if refusal is not None:  # kept unchanged; the PARAM_VALUE below says so
            self.counters["refused_params"] += 1
            self.statustext(M.MAV_SEVERITY_WARNING, f"{name}: {refusal}")
        else:
            self._apply_limits()
        self.emit(self._param_value(name))

    def _on_ping(self, m: Any, addr: Address) -> None:
        if m.target_system == 0 and m.target_component == 0:
            hdr = m.get_header()
            self._reply(
                self.mav.ping_encode(m.time_usec, m.seq, hdr.srcSystem, hdr.srcComponent), addr
            )

    def _on_timesync(self, m: Any, addr: Address) -> None:
        if m.tc1 == 0:
            self._reply(self.mav.timesync_encode(int(self.now_s * 1e9) + 1, m.ts1), addr)

    # --------------------------------------------------------- autopilot
    def _apply_limits(self) -> None:
        f, p, i = self.flavour, self.params, self.index
        self.fleet.max_xy[i] = max(0.0, f.max_xy_speed_m_s(p))
        self.fleet.max_up[i] = max(0.0, f.max_up_m_s(p))
        self.fleet.max_dn[i] = max(0.0, f.max_down_m_s(p))
        self.fleet.accel[i] = max(0.1, f.accel_m_s2(p))

    def _prearm_failure(self) -> str | None:
        if self.fault.config.no_gps:
            return "no GPS fix"
        if self.battery < MIN_ARM_BATTERY:
            return "battery low"
        if not self.mode.armable:
            return f"mode {self.mode.name} not armable"
        if not self.landed:
            return "not landed"
        return None

    def arm(self, force: bool) -> int:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        reason = self._prearm_failure()
        if reason is not None and not force:
            prefix = "Arming denied: " if self.flavour.name == "px4" else "PreArm: "
            self.statustext(M.MAV_SEVERITY_CRITICAL, prefix + reason)
            return self.flavour.refused_result
        self.armed = True
        self.airborne = False
        self._landed_since = None
        self._hold_pos = None
        self.fleet.armed[self.index] = True
        self.statustext(M.MAV_SEVERITY_INFO, "Armed")
        return M.MAV_RESULT_ACCEPTED

    def disarm(self, force: bool, reason: str = "") -> int:
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return self.flavour.refused_result
        self.armed = False
        self.airborne = False
        self.failsafe = False
        self._takeoff_alt_m = None
        self.fleet.armed[self.index] = False
        self.statustext(M.MAV_SEVERITY_INFO, "Disarmed" + (f" ({reason})" if reason else ""))
        return M.MAV_RESULT_ACCEPTED

    def takeoff(self, alt_param: float, frame: int | None) -> int:
        f = self.flavour
        if not self.armed:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return f.refused_result
        if not self.landed:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: already flying")
            return f.refused_result
        relative = f.name == "ardupilot" or frame in (
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        )
        if f.name == "px4":
            min_alt = float(self.params["MIS_TAKEOFF_ALT"])
            if not math.isfinite(alt_param):
                alt = min_alt
            else:
                alt = alt_param if relative else alt_param - self.home[2]
                alt = max(alt, min_alt)
        else:
            if self.mode.name != f.external_mode:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: mode not GUIDED")
                return f.refused_result
            if not math.isfinite(alt_param) or alt_param <= 0.0:
                return M.MAV_RESULT_DENIED
            alt = alt_param
        i = self.index
        self._takeoff_alt_m = alt
        self._takeoff_ne = (float(self.fleet.pos[i, 0]), float(self.fleet.pos[i, 1]))
        if f.takeoff_mode is not None:
            self._enter_mode(f.mode(f.takeoff_mode))
            self._takeoff_alt_m = alt
        self.statustext(M.MAV_SEVERITY_INFO, f"Takeoff to {alt:.1f} m")
        return M.MAV_RESULT_ACCEPTED

    def setpoint_fresh(self) -> bool:
        sp = self.setpoint
        if sp is None:
            return False
        return self.now_s - sp.time_s <= self.flavour.setpoint_timeout_s(self.params)

    def set_mode(self, info: ModeInfo) -> int:
        """Switch mode on request; refuses OFFBOARD without fresh setpoints (PX4)."""
        if info.name == self.mode.name:
            return M.MAV_RESULT_ACCEPTED
        f = self.flavour
        if f.name == "px4" and info.behaviour == "external" and not self.setpoint_fresh():
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Offboard denied: no fresh setpoints")
            return f.refused_result
        if info.behaviour == "takeoff":
            if not self.armed:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
                return f.refused_result
            return self.takeoff(math.nan, None)
        if self.fault.config.no_gps and info.behaviour in ("external", "rtl"):
            self.statustext(M.MAV_SEVERITY_CRITICAL, f"{info.name} denied: no GPS fix")
            return f.refused_result
        self._enter_mode(info)
        return M.MAV_RESULT_ACCEPTED

    def _enter_mode(self, info: ModeInfo, announce: bool = True) -> None:
        self.mode = info
        self.mode_entered_s = self.now_s
        self._hold_pos = None
        self._land_ne = None
        self._takeoff_alt_m = None
        self._rtl_phase = "climb"
        self._apply_limits()
        if announce:
            self.statustext(M.MAV_SEVERITY_INFO, f"Mode {info.name}")

    def _failsafe_to(self, mode_name: str, why: str) -> None:
        self.failsafe = True
        self._enter_mode(self.flavour.mode(mode_name), announce=False)
        self.statustext(M.MAV_SEVERITY_WARNING, f"Failsafe: {why}, {mode_name}")

    def _ctrl(
        self,
        mask: tuple[bool, bool, bool],
        tgt: tuple[float, float, float],
        vel: tuple[float, float, float],
        yaw_mode: int = YAW_HOLD,
        yaw_value: float = 0.0,
    ) -> None:
        key = (mask, tgt, vel, yaw_mode, yaw_value)
        if key == self._ctrl_key:
            return
        self._ctrl_key = key
        f, i = self.fleet, self.index
        f.pos_mask[i] = mask
        f.pos_tgt[i] = tgt
        f.vel_cmd[i] = vel
        f.yaw_mode[i] = yaw_mode
        if yaw_mode == YAW_TARGET:
            f.yaw_tgt[i] = yaw_value
        elif yaw_mode == YAW_RATE:
            f.yaw_rate_cmd[i] = yaw_value

    def _do_hold(self, pos: list[float], vel: list[float]) -> None:
        if self._hold_pos is None:
            speed = math.sqrt(vel[0] ** 2 + vel[1] ** 2 + vel[2] ** 2)
            if self.landed or speed < 0.3:
                self._hold_pos = (pos[0], pos[1], min(0.0, pos[2]))
            else:  # brake first, then hold where the vehicle stopped
                self._ctrl((False, False, False), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
                return
        self._ctrl((True, True, True), self._hold_pos, (0.0, 0.0, 0.0))

    def _do_land(self, pos: list[float]) -> None:
        if self._land_ne is None:
            self._land_ne = (pos[0], pos[1])
        height = -pos[2]
        f = self.flavour
        speed = f.land_speed_m_s(self.params) if height < 10.0 else f.max_down_m_s(self.params)
        self._ctrl(
            (True, True, False), (self._land_ne[0], self._land_ne[1], 0.0), (0.0, 0.0, speed)
        )

    def _do_takeoff(self, pos: list[float]) -> bool:
        """Climb to the takeoff altitude; True once it is reached."""
        alt = self._takeoff_alt_m
        assert alt is not None
        if self._takeoff_ne is None:
            self._takeoff_ne = (pos[0], pos[1])
        self.fleet.max_up[self.index] = self.flavour.takeoff_speed_m_s(self.params)
        self._ctrl(
            (True, True, True), (self._takeoff_ne[0], self._takeoff_ne[1], -alt), (0.0, 0.0, 0.0)
        )
        if abs(pos[2] + alt) < 0.15:
            self._apply_limits()
            return True
        return False

    def _takeoff_target(self) -> tuple[float, float, float]:
        assert self._takeoff_ne is not None and self._takeoff_alt_m is not None
        return (self._takeoff_ne[0], self._takeoff_ne[1], -self._takeoff_alt_m)

    def _do_rtl(self, pos: list[float]) -> None:
        if self.landed and not self.airborne:  # RTL on the ground: stay there
            self._do_land(pos)
            return
        home_n, home_e = self.spawn_ne_m
        rtl_alt = self.flavour.rtl_alt_m(self.params)
        dist = math.hypot(pos[0] - home_n, pos[1] - home_e)
        if self._rtl_phase == "climb":
            if dist < 1.0 or -pos[2] >= rtl_alt - 0.3:
                self._rtl_phase = "return"
                self._hold_pos = (pos[0], pos[1], min(pos[2], -rtl_alt) if dist >= 1.0 else pos[2])
            else:
                if self._hold_pos is None:
                    self._hold_pos = (pos[0], pos[1], -rtl_alt)
                self._ctrl((True, True, True), self._hold_pos, (0.0, 0.0, 0.0))
                return
        if self._rtl_phase == "return":
            assert self._hold_pos is not None
            alt_d = self._hold_pos[2]
            self._ctrl((True, True, True), (home_n, home_e, alt_d), (0.0, 0.0, 0.0))
            if dist < 0.5:
                self._rtl_phase = "land"
                self._land_ne = (home_n, home_e)
            return
        self._do_land(pos)

    def _apply_setpoint(self, sp: Setpoint, pos: list[float]) -> None:
        tgt = tuple(sp.pos[k] if sp.pos_mask[k] else pos[k] for k in range(3))
        vel = tuple(sp.vel[k] if sp.vel_mask[k] else 0.0 for k in range(3))
        if sp.yaw_rad is not None:
            self._ctrl(sp.pos_mask, tgt, vel, YAW_TARGET, sp.yaw_rad)  # type: ignore[arg-type]
        elif sp.yaw_rate_rad_s is not None:
            self._ctrl(sp.pos_mask, tgt, vel, YAW_RATE, sp.yaw_rate_rad_s)  # type: ignore[arg-type]
        else:
            self._ctrl(sp.pos_mask, tgt, vel)  # type: ignore[arg-type]

    def _do_external(self, pos: list[float], vel: list[float]) -> None:
        f = self.flavour
        sp = self.setpoint
        if f.name == "px4":
            if not self.setpoint_fresh():
                self._failsafe_to(f.hold_mode, "offboard setpoints lost")
                self._do_hold(pos, vel)
                return
            assert sp is not None
            self._apply_setpoint(sp, pos)
            return
        # ArduCopter GUIDED
        if self._takeoff_alt_m is not None:
            if self._do_takeoff(pos):
                self._hold_pos = self._takeoff_target()
                self._takeoff_alt_m = None
            return
        usable = sp is not None and sp.time_s >= self.mode_entered_s and not self.landed
        if usable:
            assert sp is not None
            uses_velocity = any(sp.vel_mask) and not all(sp.pos_mask)
            if uses_velocity and self.now_s - sp.time_s > f.setpoint_timeout_s(self.params):
                self._do_hold(pos, vel)  # GUID_TIMEOUT: stop and hold
                return
            self._hold_pos = None
            self._apply_setpoint(sp, pos)
            return
        self._do_hold(pos, vel)

    def update(self, pos: list[float], vel: list[float], on_ground: bool, dt_s: float) -> None:
        """One autopilot tick: landed detection, failsafes, and the mode's control targets."""
        now = self.now_s
        self.landed = on_ground and abs(vel[2]) < 0.3
        if self.armed:
            self.battery = max(0.0, self.battery - dt_s / BATTERY_ENDURANCE_S)
            if -pos[2] > 0.5:
                self.airborne = True
            if self.airborne and self.landed:
                if self._landed_since is None:
                    self._landed_since = now
                elif now - self._landed_since >= self.flavour.disarm_delay_s(
                    self.params, self.mode.name
                ):
                    self.disarm(False, "landed")
            else:
                self._landed_since = None
            action, timeout_s = self.flavour.gcs_failsafe(self.params)
            if (
                action is not None
                and not self.gcs_failsafe_active
                and self.last_gcs_heartbeat_s is not None
                and not self.landed
                and now - self.last_gcs_heartbeat_s > timeout_s
            ):
                self.gcs_failsafe_active = True
                self._failsafe_to(action, "GCS heartbeat lost")
        if not self.armed:
            self._ctrl((False, False, False), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            self.landed_state = (
                M.MAV_LANDED_STATE_ON_GROUND if on_ground else M.MAV_LANDED_STATE_IN_AIR
            )
            return
        b = self.mode.behaviour
        if b == "hold":
            self._do_hold(pos, vel)
        elif b == "external":
            self._do_external(pos, vel)
        elif b == "takeoff":
            if self._takeoff_alt_m is None:
                self._takeoff_alt_m = float(self.params.get("MIS_TAKEOFF_ALT", 2.5))
            if self._do_takeoff(pos):
                target = self._takeoff_target()
                self._enter_mode(self.flavour.mode(self.flavour.hold_mode))
                self._hold_pos = target
        elif b == "land":
            self._do_land(pos)
        elif b == "rtl":
            self._do_rtl(pos)
        if self.landed:
            self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        elif b == "land" or (b == "rtl" and self._rtl_phase == "land"):
            self.landed_state = M.MAV_LANDED_STATE_LANDING
        elif self._takeoff_alt_m is not None:
            self.landed_state = M.MAV_LANDED_STATE_TAKEOFF
        else:
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR

    # ------------------------------------------------------------ telemetry
    def build(self, msg_id: int) -> Any:
        return self._builders[msg_id]()

    def _boot_ms(self) -> int:
        return int(self.now_s * 1000.0) & 0xFFFFFFFF

    def _latlon_e7(self, north_m: float, east_m: float) -> tuple[int, int]:
        lat0, lon0, _ = self.home
        lat = lat0 + math.degrees(north_m / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def _heartbeat(self) -> Any:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.mode.base_flags
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.failsafe:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR, self.flavour.autopilot, base, self.mode.custom_mode, status, 3
        )

    def _sys_status(self) -> Any:
        present = _SENSORS | _MOTORS
        enabled = _SENSORS | (_MOTORS if self.armed else 0)
        health = present
        if self.fault.config.no_gps:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        if self._prearm_failure() is not None and not self.armed:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        volts_mv = int((14.0 + 2.8 * self.battery) * 1000)
        current_ca = 1500 if self.armed else 50
        return self.mav.sys_status_encode(
            present,
            enabled,
            health,
            200,
            volts_mv,
            current_ca,
            int(self.battery * 100),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _gps_raw_int(self) -> Any:
        s = self._snapshot()
        i = self.index
        n, e, d = s.pos[i]
        lat, lon = self._latlon_e7(n, e)
        vn, ve, _ = s.vel[i]
        gs = math.hypot(vn, ve)
        cog = int(math.degrees(math.atan2(ve, vn)) % 360 * 100) if gs > 0.2 else 65535
        if self.fault.config.no_gps:
            return self.mav.gps_raw_int_encode(
                int(self.now_s * 1e6), 1, 0, 0, 0, 65535, 65535, 65535, 65535, 0
            )
        alt_mm = int((self.home[2] - d) * 1000)
        return self.mav.gps_raw_int_encode(
            int(self.now_s * 1e6), 3, lat, lon, alt_mm, 80, 120, int(gs * 100), cog, 12
        )

    def _attitude(self) -> Any:
        s = self._snapshot()
        i = self.index
        return self.mav.attitude_encode(
            self._boot_ms(), s.roll[i], s.pitch[i], s.yaw[i], 0.0, 0.0, s.yaw_rate[i]
        )

    def _attitude_quaternion(self) -> Any:
        s = self._snapshot()
        i = self.index
        cr, sr = math.cos(s.roll[i] / 2), math.sin(s.roll[i] / 2)
        cp, sp = math.cos(s.pitch[i] / 2), math.sin(s.pitch[i] / 2)
        cy, sy = math.cos(s.yaw[i] / 2), math.sin(s.yaw[i] / 2)
        q1 = cr * cp * cy + sr * sp * sy
        q2 = sr * cp * cy - cr * sp * sy
        q3 = cr * sp * cy + sr * cp * sy
        q4 = cr * cp * sy - sr * sp * cy
        return self.mav.attitude_quaternion_encode(
            self._boot_ms(), q1, q2, q3, q4, 0.0, 0.0, s.yaw_rate[i], [0.0, 0.0, 0.0, 0.0]
        )

    def _local_position_ned(self) -> Any:
        s = self._snapshot()
        i = self.index
        n, e, d = s.pos[i]
        vn, ve, vd = s.vel[i]
        return self.mav.local_position_ned_encode(self._boot_ms(), n, e, d, vn, ve, vd)

    def _global_position_int(self) -> Any:
        s = self._snapshot()
        i = self.index
        n, e, d = s.pos[i]
        vn, ve, vd = s.vel[i]
        lat, lon = self._latlon_e7(n, e)
        hdg = int(math.degrees(s.yaw[i]) % 360.0 * 100) % 36000
        return self.mav.global_position_int_encode(
            self._boot_ms(),
            lat,
            lon,
            int((self.home[2] - d) * 1000),
            int(-d * 1000),
            int(vn * 100),
            int(ve * 100),
            int(vd * 100),
            hdg,
        )

    def _extended_sys_state(self) -> Any:
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, self.landed_state)

    def _home_position(self) -> Any:
        n, e = self.spawn_ne_m
        lat, lon = self._latlon_e7(n, e)
        return self.mav.home_position_encode(
            lat,
            lon,
            int(self.home[2] * 1000),
            n,
            e,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(self.now_s * 1e6),
        )

    def _battery_status(self) -> Any:
        cell_mv = int((3.5 + 0.7 * self.battery) * 1000)
        voltages = [cell_mv] * 4 + [65535] * 6
        consumed_mah = int((1.0 - self.battery) * 5000)
        return self.mav.battery_status_encode(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            32767,
            voltages,
            1500 if self.armed else 50,
            consumed_mah,
            -1,
            int(self.battery * 100),
        )

    def _vfr_hud(self) -> Any:
        s = self._snapshot()
        i = self.index
        vn, ve, vd = s.vel[i]
        gs = math.hypot(vn, ve)
        hdg = int(math.degrees(s.yaw[i]) % 360.0)
        alt = self.home[2] - s.pos[i][2]
        return self.mav.vfr_hud_encode(gs, gs, hdg, 50 if self.armed else 0, alt, -vd)

    def _system_time(self) -> Any:
        return self.mav.system_time_encode(int(time.time() * 1e6), self._boot_ms())

    def _autopilot_version(self) -> Any:
        f = self.flavour
        return self.mav.autopilot_version_encode(
            f.capabilities,
            f.flight_sw_version,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            self.sysid,
            [0] * 18,
        )
