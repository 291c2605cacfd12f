"""One emulated vehicle: its MAVLink protocol endpoint (datagrams in, handlers, commands, ACKs).

The vehicle owns its UDP socket, its pymavlink codec (no I/O in the codec: the vehicle reads
and writes the socket itself) and its peers (``peers``); it is a ``flight.FlightLogic`` (modes,
failsafes, control targets) and a ``telemetry.Telemetry`` (the messages it sends). Its dynamics
live in one row of the shared ``physics.Fleet`` arrays, which the swarm steps for all vehicles
at once; each tick the vehicle writes its control targets into that row.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake import ftp
from sitl_fake.faults import Address, FaultLink
from sitl_fake.flavours import Flavour
from sitl_fake.flight import FlightLogic, Setpoint
from sitl_fake.peers import MAX_PEERS, SIGNING_EPOCH_S, PeerTable, SignatureCheck
from sitl_fake.physics import Fleet
from sitl_fake.telemetry import Snapshot, Telemetry

__all__ = ["DEFAULT_STREAM_HZ", "STREAM_IDS", "Snapshot", "Vehicle"]

log = logging.getLogger(__name__)

M = mavlink2
CLIENT_TIMEOUT_S = 5.0  # wall seconds a peer stays a telemetry destination after its last packet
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


def _same_params(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Equal command parameters, NaN equal to NaN (MAVLink's "unused")."""
    return all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True))


def _int(x: float, default: int = -1) -> int:
    """A command parameter as an int; NaN (``unused`` in MAVLink) becomes ``default``."""
    return int(round(x)) if math.isfinite(x) else default


class Vehicle(FlightLogic, Telemetry):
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
        sysid: int | None = None,
        wall_clock: Callable[[], float] = time.monotonic,
        on_sent: Callable[[Address], None] | None = None,
    ) -> None:
        FlightLogic.__init__(self, index=index, flavour=flavour, fleet=fleet, fault=fault,
                             home=home, spawn_ne_m=spawn_ne_m)
        self.client_timeout_s = client_timeout_s
        self.peers = PeerTable(outs, client_timeout_s, max_peers)
        self.sysid = index + 1 if sysid is None else sysid
        self.sock = sock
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
        self._wall_s = 0.0  # wall time of the datagram being handled
        # what peer expiry counts in (simulated time under lockstep), and who hears of
        # every datagram sent (the lockstep's packet count)
        self.wall_clock = wall_clock
        self.on_sent = on_sent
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
        self._statustext_id = 0
        # (sender sysid, compid, command) -> (params, result, sim time) of the last execution
        self._last_commands: dict[tuple[int, int, int], tuple[tuple[float, ...], int, float]] = {}
        self._builders = self._telemetry_builders()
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
            M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: self._on_ftp,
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
        dests = [addr] if addr is not None else self.destinations(self.wall_clock())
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
            if self.on_sent is not None:
                self.on_sent(d)
        except OSError as e:  # e.g. ECONNREFUSED from an earlier send, or a full buffer
            log.debug("vehicle %d: send to %s failed: %s", self.sysid, d, e)

    def flush_delayed(self) -> None:
        for data, d in self.fault.due_outbound(self.now_s):
            self._sendto(data, d)
        for data, addr in self.fault.due_inbound(self.now_s):
            self.handle_datagram(data, addr, self.wall_clock())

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

    def _on_ftp(self, m: Any, addr: Address) -> None:
        """MAVLink FTP: a NAK at once (see `sitl_fake.ftp`), to the sender."""
        if m.target_system not in (0, self.sysid):
            self.counters["ignored_other_target"] += 1
            return
        answer = ftp.reply(m.payload)
        if answer is not None:
            hdr = m.get_header()
            self._reply(self.mav.file_transfer_protocol_encode(
                0, hdr.srcSystem, hdr.srcComponent, list(answer)), addr)

    def _on_timesync(self, m: Any, addr: Address) -> None:
        if m.tc1 == 0:
            self._reply(self.mav.timesync_encode(int(self.now_s * 1e9) + 1, m.ts1), addr)

