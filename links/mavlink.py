"""MAVLink vehicle links over pymavlink's codec: one connection per URL, one link per vehicle.

A :class:`MavlinkConnection` owns a transport (UDP in/out, TCP, serial), one receive thread
and ONE dispatch table for inbound messages; it routes each message by source system id
to the :class:`MavlinkVehicleLink` of that vehicle, drops messages addressed to another
``target_system``, sends the GCS heartbeat, and records a ``.tlog``. Several vehicles may
share one connection. pymavlink is used as a codec only (``MAVLink.pack`` /
``parse_buffer``), so no module-global dialect or environment variable is involved.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import re
import select
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from links.autopilot import Autopilot, autopilot_for
from links.clock import Clock, MonotonicClock
from links.errors import (
    MAV_RESULT_NAMES,
    CommandRejected,
    CommandTimeout,
    CommandUnsupported,
    GcsConflict,
    LinkConnectError,
    LinkError,
    LinkLost,
    LinkNotReady,
    SigningError,
    StateTimeout,
)
from links.lifetime import Closing
from links.streamer import SetpointStreamer, StreamScheduler
from links.tlog import TlogWriter
from planner.errors import ConfigError
from planner.types import Setpoint, VehicleState

log = logging.getLogger(__name__)

MAVMessage = Any  # pymavlink's generated message classes are not usefully typed

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (POSITION_TARGET_TYPEMASK).
_IGNORE_POS = 1 | 2 | 4
_IGNORE_ACC = 64 | 128 | 256
_IGNORE_YAW = 1024
_IGNORE_YAW_RATE = 2048
TYPE_MASK_VELOCITY = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW | _IGNORE_YAW_RATE  # 3527
TYPE_MASK_VELOCITY_YAW_RATE = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW  # 1479
TYPE_MASK_VELOCITY_YAW = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW_RATE  # 2503

MAV_FRAME_LOCAL_NED = 1
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_IN_PROGRESS = 5
MAV_LANDED_STATE_UNDEFINED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511

MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_EXTENDED_SYS_STATE = 245

_SIGNING_EPOCH_S = 1420070400  # MAVLink 2 signing timestamps count 10 us from 2015-01-01
_SIGNING_NEW_STREAM_SLACK = 6_000_000  # a new stream may start at most 60 s (in 10 us) back
_FOREIGN_LOG_LIMIT = 16  # distinct foreign addresses / other GCSs logged per connection
_POLL_S = 0.05
# sitl_fake's STATUSTEXT when a second GCS commands it (MAVLink has no message for this)
_GCS_CONFLICT_TEXT = re.compile(r"GCS conflict: (?P<sysid>\d+)/(?P<compid>\d+) at "
                                r"(?P<address>\S+)")


def _address_text(peer: object) -> str:
    if isinstance(peer, tuple) and len(peer) == 2:
        return f"{peer[0]}:{peer[1]}"
    return "this link's stream" if peer is None else str(peer)


@dataclass(frozen=True)
class OtherGcs:
    """Another ground station seen commanding a vehicle (``address`` as far as known)."""

    system_id: int
    component_id: int
    address: str

    def __str__(self) -> str:
        return f"system {self.system_id}, component {self.component_id}, address {self.address}"


def _command_name(command: int) -> str:
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)


@dataclass(frozen=True)
class LinkConfig:
    """Per-vehicle link parameters (rates in Hz, times in seconds)."""

    setpoint_rate_hz: float = 20.0
    presence_timeout_s: float = 3.0
    command_timeout_s: float = 1.0
    command_retries: int = 3
    telemetry_rate_hz: float = 20.0
    """Requested rate of LOCAL_POSITION_NED and ATTITUDE (what the controller consumes)."""
    status_rate_hz: float = 2.0
    """Requested rate of SYS_STATUS, EXTENDED_SYS_STATE and GLOBAL_POSITION_INT."""
    heartbeat_rate_hz: float = 4.0
    """Requested HEARTBEAT rate: mode and arming changes are confirmed from heartbeats, so
    this bounds how long a confirmed command takes (the firmware default is 1 Hz)."""
    mode_timeout_s: float = 3.0
    arm_timeout_s: float = 3.0
    takeoff_timeout_s: float = 30.0
    takeoff_tolerance_m: float = 0.3
    offboard_warmup_s: float = 0.5
    setpoint_stale_s: float | None = 1.0
    """A setpoint not renewed for this long (wall clock) is streamed as zero velocity."""
    target_component: int = 1
    require_prearm_healthy: bool = True

    def __post_init__(self) -> None:
        positive = (
            "setpoint_rate_hz", "presence_timeout_s", "command_timeout_s", "telemetry_rate_hz",
            "status_rate_hz", "heartbeat_rate_hz", "mode_timeout_s", "arm_timeout_s",
            "takeoff_timeout_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"LinkConfig.{name} must be a finite number > 0, got {value!r}")
        for name in ("takeoff_tolerance_m", "offboard_warmup_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"LinkConfig.{name} must be a finite number >= 0, got {value!r}")
        if not (isinstance(self.command_retries, int) and 0 <= self.command_retries <= 20):
            raise ConfigError(
                f"LinkConfig.command_retries must be 0..20, got {self.command_retries!r}"
            )
        if not (isinstance(self.target_component, int) and 0 <= self.target_component <= 255):
            raise ConfigError(
                f"LinkConfig.target_component must be 0..255, got {self.target_component!r}"
            )


# -- transports -------------------------------------------------------------------------------


class TransportClosed(LinkError):
    """The byte stream under a connection ended (TCP peer closed, serial device gone)."""


class _Transport:
    """Raw byte transport; ``recv`` returns (data, peer key) chunks available right now."""

    def fileno(self) -> int:
        raise NotImplementedError

    def recv(self) -> list[tuple[bytes, object]]:
        raise NotImplementedError

    def send(self, data: bytes, peer: object | None) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class _UdpTransport(_Transport):
    """``udpout`` sends to the configured destination, full stop, whatever ``peer`` says;
    ``udpin`` sends to the ``peer`` the connection names (the one it locked for a vehicle).

    ``recv`` returns every datagram with its source address; the connection drops what does
    not come from the destination (udpout) or from a vehicle's locked peer (udpin)."""

    def __init__(self, *, bind: tuple[str, int] | None, dest: tuple[str, int] | None) -> None:
        self.dest = dest
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if bind is None and dest is not None:
                bind = (_local_ip_towards(dest), 0)  # 127.0.0.1 for a loopback target
            elif bind is not None:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if bind is not None:
                self._sock.bind(bind)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self._sock.setblocking(False)
        except OSError as exc:
            self._sock.close()
            raise LinkConnectError(f"cannot bind UDP {bind}: {exc}") from exc

    @property
    def local_address(self) -> tuple[str, int]:
        addr = self._sock.getsockname()
        return (str(addr[0]), int(addr[1]))

    def fileno(self) -> int:
        return self._sock.fileno()

    def recv(self) -> list[tuple[bytes, object]]:
        out: list[tuple[bytes, object]] = []
        for _ in range(256):  # bounded drain, so sending is never starved
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue  # ICMP port unreachable from a peer that is not up yet
            out.append((data, (str(addr[0]), int(addr[1]))))
        return out

    def send(self, data: bytes, peer: object | None) -> None:
        target = self.dest if self.dest is not None else peer
        if target is None:
            return  # udpin before the vehicle's first accepted packet: nobody to talk to yet
        try:
            self._sock.sendto(data, target)  # type: ignore[call-overload]
        except (ConnectionRefusedError, BlockingIOError):
            pass  # UDP: a missing peer or a full buffer is a lost datagram, not an error

    def close(self) -> None:
        self._sock.close()


def _local_ip_towards(dest: tuple[str, int]) -> str:
    """The address of the interface that routes to ``dest`` (no packet is sent)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect(dest)
        return str(probe.getsockname()[0])
    except OSError as exc:
        raise LinkConnectError(f"no route to UDP {dest[0]}:{dest[1]}: {exc}") from exc
    finally:
        probe.close()


def _resolve_udp(host: str, port: int, url: str) -> tuple[str, int]:
    """``host`` as the IPv4 address datagrams from it will carry (so sources compare equal)."""
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except OSError as exc:
        raise LinkConnectError(f"cannot resolve {url!r}: {exc}") from exc
    addr = infos[0][4]
    return (str(addr[0]), int(addr[1]))


class _StreamTransport(_Transport):
    """A byte stream (TCP socket or serial port); the parser keeps state across reads."""

    def __init__(self, *, fd_owner: Any, read: Callable[[], bytes], write: Callable[[bytes], Any],
                 close: Callable[[], None], eof_on_empty: bool) -> None:
        self._fd_owner = fd_owner
        self._read = read
        self._write = write
        self._close = close
        self._eof_on_empty = eof_on_empty  # a readable TCP socket with no data was closed

    def fileno(self) -> int:
        return int(self._fd_owner.fileno())

    def recv(self) -> list[tuple[bytes, object]]:
        try:
            data = self._read()
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as exc:
            raise TransportClosed(f"stream read failed: {exc}") from exc
        if not data and self._eof_on_empty:
            raise TransportClosed("the peer closed the connection")
        return [(data, None)] if data else []

    def send(self, data: bytes, peer: object | None) -> None:
        self._write(data)

    def close(self) -> None:
        self._close()


def _split_host_port(rest: str, url: str, default_host: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"connection URL {url!r}: expected HOST:PORT (port 0..65535) after "
                          "the scheme")
    return (host or default_host, int(port))


def open_transport(url: str) -> _Transport:
    """Open the transport named by a pymavlink-style URL (see :meth:`MavlinkConnection.open`)."""
    scheme, sep, rest = url.partition(":")
    if sep and scheme in ("udpout", "udpin", "udp", "tcp"):
        host, port = _split_host_port(rest, url, "127.0.0.1" if scheme == "udpout"
                                      else "0.0.0.0")
        if scheme == "udpout":
            return _UdpTransport(bind=None, dest=_resolve_udp(host, port, url))
        if scheme in ("udpin", "udp"):
            return _UdpTransport(bind=(host, port), dest=None)
        try:
            sock = socket.create_connection((host, port), timeout=5.0)
        except OSError as exc:
            raise LinkConnectError(f"cannot connect to {url!r}: {exc}") from exc
        sock.settimeout(2.0)  # reads follow select(); a write may wait for buffer space
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return _StreamTransport(fd_owner=sock, read=lambda: sock.recv(65536),
                                write=sock.sendall, close=sock.close, eof_on_empty=True)
    device = rest if scheme == "serial" else url
    if device.startswith("/dev/") or device.upper().startswith("COM"):
        name, _, baud = device.replace(",", ":").partition(":")
        try:
            import serial  # pyserial comes with pymavlink / MAVProxy

            port = serial.Serial(name, int(baud or 57600), timeout=0, write_timeout=1.0)
        except Exception as exc:  # serial raises its own SerialException and ValueError
            raise LinkConnectError(f"cannot open serial port {url!r}: {exc}") from exc
        return _StreamTransport(fd_owner=port, read=lambda: port.read(4096),
                                write=port.write, close=port.close, eof_on_empty=False)
    raise ConfigError(
        f"connection URL {url!r}: use udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT "
        "or /dev/DEVICE:BAUD"
    )


# -- the connection -----------------------------------------------------------------------------


class MavlinkConnection(Closing):
    """One MAVLink transport shared by the vehicle links created with :meth:`vehicle`."""

    def __init__(self, transport: _Transport, *, url: str = "", clock: Clock | None = None,
                 tlog_path: str | Path | None = None, signing_key: bytes | None = None,
                 signing_link_id: int = 0, source_system: int = 255, source_component: int = 190,
                 heartbeat_hz: float = 1.0, scheduler: StreamScheduler | None = None) -> None:
        if not (1 <= source_system <= 255 and 0 <= source_component <= 255):
            raise ConfigError("source_system must be 1..255 and source_component 0..255")
        if not (heartbeat_hz > 0 and math.isfinite(heartbeat_hz)):
            raise ConfigError(f"heartbeat_hz must be > 0, got {heartbeat_hz!r}")
        if signing_key is not None and (
            not isinstance(signing_key, bytes) or len(signing_key) != 32
        ):
            raise ConfigError("signing_key must be 32 bytes")
        if not 0 <= signing_link_id <= 255:
            raise ConfigError("signing_link_id must be 0..255")
        self.url = url
        self.source_system = source_system
        self.source_component = source_component
        self.heartbeat_period_s = 1.0 / heartbeat_hz
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.scheduler = scheduler
        self._transport = transport
        self._signing_key = signing_key
        self._signing_link_id = signing_link_id
        self._mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        if signing_key is not None:
            self._setup_signing(self._mav, sign_outgoing=True)
        # ONE parser for the one peer: its signing state (the per-stream timestamps that
        # detect replays) is shared by every datagram, whichever socket address sent it
        self._parser = mavlink2.MAVLink(None, srcSystem=source_system,
                                        srcComponent=source_component)
        self._parser.robust_parsing = True
        if signing_key is not None:
            self._setup_signing(self._parser, sign_outgoing=False)
            self._parser.check_signature = self._check_signature
        self._send_lock = threading.Lock()
        self._links: dict[int, MavlinkVehicleLink] = {}
        self._seen_heartbeats: dict[int, float] = {}
        # udpin: the peer locked for each system id by its first accepted (signed when keyed)
        # packet; nothing received afterwards moves it
        self._peer_of_sysid: dict[int, tuple[str, int]] = {}
        self._foreign_logged: set[object] = set()
        self._other_gcs_logged: set[tuple[int, int, str]] = set()
        self.tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        self._epoch_s = time.monotonic()
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()  # lets close() interrupt select() at once
        self._thread: threading.Thread | None = None
        self.transport_closed = False
        self.counters = {
            "packets_sent": 0, "packets_received": 0, "bad_data": 0, "bad_signature": 0,
            "replayed": 0, "foreign_source": 0, "unknown_messages": 0, "foreign_target": 0,
            "unrouted": 0, "other_component": 0, "handler_errors": 0, "non_finite_telemetry": 0,
            "other_gcs": 0,
        }
        """Packet counts; ``foreign_source`` = datagrams from an address that is not this
        link's peer (dropped unread), ``replayed`` = signed packets whose timestamp did not
        advance their stream, ``non_finite_telemetry`` = samples dropped for NaN/inf."""

    @classmethod
    def open(cls, url: str, *, clock: Clock | None = None, tlog_path: str | Path | None = None,
             signing_key: bytes | None = None, signing_link_id: int = 0,
             source_system: int = 255, source_component: int = 190, heartbeat_hz: float = 1.0,
             scheduler: StreamScheduler | None = None) -> MavlinkConnection:
        """Open ``url`` (``udpout:127.0.0.1:14541``, ``udpin:0.0.0.0:14550``,
        ``tcp:HOST:PORT``, ``/dev/ttyACM0:57600``) and start the receive thread."""
        transport = open_transport(url)
        try:
            conn = cls(transport, url=url, clock=clock, tlog_path=tlog_path,
                       signing_key=signing_key, signing_link_id=signing_link_id,
                       source_system=source_system, source_component=source_component,
                       heartbeat_hz=heartbeat_hz, scheduler=scheduler)
        except BaseException:
            transport.close()
            raise
        conn.start()
        return conn

    def _setup_signing(self, mav: Any, *, sign_outgoing: bool) -> None:
        mav.signing.secret_key = self._signing_key
        mav.signing.link_id = self._signing_link_id
        mav.signing.timestamp = int((time.time() - _SIGNING_EPOCH_S) * 100_000)
        mav.signing.sign_outgoing = sign_outgoing

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """pymavlink's check in the safe order: the signature first, and a stream's
        timestamp recorded only once it holds (pymavlink records it first, so a sender with
        a wrong key could push a real stream's timestamp forward and have it rejected)."""
        signing = self._parser.signing
        link_id = msgbuf[-13]
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()
        if digest[:6] != bytes(msgbuf[-6:]):
            return False
        key = (link_id, src_system, src_component)
        last = signing.stream_timestamps.get(key)
        if (last is not None and timestamp <= last) or (
            last is None and timestamp + _SIGNING_NEW_STREAM_SLACK < signing.timestamp
        ):
            self.counters["replayed"] += 1
            return False
        signing.stream_timestamps[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    @property
    def signed(self) -> bool:
        return self._signing_key is not None

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound UDP address (useful with ``udpin:127.0.0.1:0``); None for streams."""
        if isinstance(self._transport, _UdpTransport):
            return self._transport.local_address
        return None

    def start(self) -> None:
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name=f"mavlink-rx {self.url}",
                                        daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop every link's streamer, the receive thread, the transport and the tlog."""
        for link in list(self._links.values()):
            link.close()
        if self._stop.is_set():
            return
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._transport.close()
        os.close(self._wake_r)
        os.close(self._wake_w)
        if self.tlog is not None:
            self.tlog.close()

    def vehicle(self, sysid: int, *, config: LinkConfig | None = None,
                tlog_path: str | Path | None = None) -> MavlinkVehicleLink:
        """The link to vehicle ``sysid`` on this connection (created once per sysid)."""
        if not 1 <= sysid <= 254:
            raise ConfigError(f"vehicle system id must be 1..254, got {sysid}")
        if sysid in self._links:
            raise ConfigError(f"vehicle {sysid} already has a link on {self.url}")
        link = MavlinkVehicleLink(self, sysid, config or LinkConfig(), tlog_path=tlog_path)
        self._links[sysid] = link
        return link

    def seen_systems(self) -> dict[int, float]:
        """System ids heard (HEARTBEAT) on this connection, with the clock time last heard."""
        return dict(self._seen_heartbeats)

    # -- sending ----------------------------------------------------------------------------
    def time_boot_ms(self) -> int:
        return int((time.monotonic() - self._epoch_s) * 1000) & 0xFFFFFFFF

    def send(self, msg: MAVMessage, *, sysid: int | None = None) -> None:
        """Pack and send one message: over udpout to the configured address, over udpin to
        vehicle ``sysid``'s locked peer (no sysid: every linked vehicle's), over a stream
        to the stream. A route never changes once set, whatever is received later."""
        with self._send_lock:
            buf = msg.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256
            try:
                for peer in self._peers_for(sysid):
                    self._transport.send(buf, peer)
            except OSError as exc:
                raise LinkError(f"{self.url}: send failed: {exc}") from exc
            self.counters["packets_sent"] += 1
        stamp = int(time.time() * 1e6)
        if self.tlog is not None:
            self.tlog.write(buf, stamp)
        if sysid is not None:
            link = self._links.get(sysid)
            if link is not None and link.tlog is not None:
                link.tlog.write(buf, stamp)
        else:
            for link in list(self._links.values()):
                if link.tlog is not None:
                    link.tlog.write(buf, stamp)

    def _peers_for(self, sysid: int | None) -> list[tuple[str, int] | None]:
        if not (isinstance(self._transport, _UdpTransport) and self._transport.dest is None):
            return [None]
        if sysid is not None:
            peer = self._peer_of_sysid.get(sysid)
            return [peer] if peer is not None else []
        peers = {self._peer_of_sysid[s] for s in self._links if s in self._peer_of_sysid}
        return [*sorted(peers)]

    def _send_heartbeat(self) -> None:
        msg = mavlink2.MAVLink_heartbeat_message(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0,
                                                 MAV_STATE_ACTIVE, 3)
        try:
            self.send(msg)
        except LinkError as exc:
            log.warning("heartbeat not sent: %s", exc)

    # -- receiving --------------------------------------------------------------------------

    def _run(self) -> None:
        fds = [self._transport.fileno(), self._wake_r]
        next_heartbeat = time.monotonic()
        next_housekeeping = next_heartbeat
        next_flush = next_heartbeat + 1.0
        while not self._stop.is_set():
            now = time.monotonic()
            wait_s = max(0.0, min(_POLL_S, next_heartbeat - now))
            try:
                readable, _, _ = select.select(fds, [], [], wait_s)
            except (OSError, ValueError):
                if self._stop.is_set():
                    break
                raise
            if self._stop.is_set():
                break
            if readable and fds[0] in readable:
                try:
                    chunks = self._transport.recv()
                except TransportClosed as exc:
                    # Stop reading; presence then times out and commands raise LinkLost.
                    log.error("%s: %s", self.url, exc)
                    self.transport_closed = True
                    fds = [self._wake_r]
                    chunks = []
                for data, peer in chunks:
                    try:
                        self._on_bytes(data, peer)
                    except Exception:  # one odd packet must never stop the link
                        self.counters["handler_errors"] += 1
                        log.exception("%s: inbound packet handling failed", self.url)
            now = time.monotonic()
            if now >= next_heartbeat and not self.transport_closed:
                self._send_heartbeat()
                next_heartbeat = max(next_heartbeat + self.heartbeat_period_s, now)
            if now >= next_housekeeping:
                next_housekeeping = now + 0.1
                for link in list(self._links.values()):
                    link._check_presence()
            if now >= next_flush:
                next_flush = now + 1.0
                if self.tlog is not None:
                    self.tlog.flush()
                for link in list(self._links.values()):
                    if link.tlog is not None:
                        link.tlog.flush()

    def _on_bytes(self, data: bytes, peer: object) -> None:
        udp = self._transport if isinstance(self._transport, _UdpTransport) else None
        parser = self._parser
        udpin = udp is not None and udp.dest is None
        if udp is not None:
            if udp.dest is not None and peer != udp.dest:
                self._on_foreign(peer)
                return
            # one datagram holds whole packets: a truncated one must not swallow the next
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
        msgs = parser.parse_buffer(data)
        if not msgs:
            return
        stamp = int(time.time() * 1e6)
        for msg in msgs:
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                self.counters["bad_data"] += 1
                if "signature" in str(getattr(msg, "reason", "")).lower():
                    self.counters["bad_signature"] += 1
                continue
            if isinstance(msg, mavlink2.MAVLink_unknown):
                # pymavlink returns unknown ids before any signature check: never trust them
                self.counters["unknown_messages"] += 1
                continue
            if udpin and isinstance(peer, tuple):
                src = msg.get_srcSystem()
                owner = self._peer_of_sysid.get(src)
                if owner is None:
                    self._peer_of_sysid[src] = peer
                    log.info("%s: system %d is at %s:%d (its first %s packet); locked", self.url,
                             src, peer[0], peer[1], "signed" if self.signed else "valid")
                elif owner != peer:
                    self._on_foreign(peer)
                    continue
            self.counters["packets_received"] += 1
            raw = msg.get_msgbuf()
            if self.tlog is not None:
                self.tlog.write(raw, stamp)
            self._route(msg, mtype, peer, raw, stamp)

    def _on_foreign(self, peer: object) -> None:
        """A datagram (udpout) or packet (udpin) from an address that is not the peer of
        its vehicle: dropped unread, counted, the address logged once."""
        self.counters["foreign_source"] += 1
        if peer not in self._foreign_logged and len(self._foreign_logged) < _FOREIGN_LOG_LIMIT:
            self._foreign_logged.add(peer)
            log.warning("%s: ignoring datagrams from %s, not this link's peer", self.url,
                        _address_text(peer))

    def note_other_gcs(self, other: OtherGcs, *, vehicle: int | None, commanding: bool,
                       how: str) -> None:
        """Another GCS showed up: say so once, in one line naming it. When it commands one
        of our vehicles, that vehicle's link remembers it and refuses to command on
        (:class:`GcsConflict`): two GCSs flying one vehicle fight over it."""
        self.counters["other_gcs"] += 1
        if commanding and vehicle in self._links:
            self._links[vehicle].other_gcs = other
        key = (other.system_id, other.component_id, other.address)
        if key in self._other_gcs_logged or len(self._other_gcs_logged) >= _FOREIGN_LOG_LIMIT:
            return
        self._other_gcs_logged.add(key)
        us = f"we are system {self.source_system}, component {self.source_component}"
        if commanding:
            log.error("%s: another GCS (%s) is commanding vehicle %s (%s); %s", self.url, other,
                      vehicle, how, us)
        else:
            log.warning("%s: another GCS (%s) is on this link (%s); %s", self.url, other, how, us)

    def _route(self, msg: MAVMessage, mtype: str, peer: object, raw: bytes, stamp: int) -> None:
        target = getattr(msg, "target_system", None)
        src = msg.get_srcSystem()
        if target not in (None, 0, self.source_system):
            self.counters["foreign_target"] += 1
            if mtype == "COMMAND_ACK" and src in self._links:
                other = OtherGcs(int(target), int(msg.target_component),
                                 "unknown (seen in the vehicle's COMMAND_ACK)")
                self.note_other_gcs(other, vehicle=src, commanding=True,
                                    how=f"the vehicle acknowledged its "
                                        f"{_command_name(msg.command)}")
            return
        if mtype == "HEARTBEAT":
            if msg.type == MAV_TYPE_GCS and (src, msg.get_srcComponent()) != (
                    self.source_system, self.source_component):
                other = OtherGcs(src, msg.get_srcComponent(), _address_text(peer))
                self.note_other_gcs(other, vehicle=None, commanding=False,
                                    how="its heartbeat reached this link")
                return
            self._seen_heartbeats[src] = self.clock.now()
        link = self._links.get(src)
        if link is None:
            self.counters["unrouted"] += 1
            return
        if link.tlog is not None:
            link.tlog.write(raw, stamp)
        if raw[0] == 0xFD and raw[2] & 0x01:
            link.peer_signs = True
        if msg.get_srcComponent() != link.config.target_component and mtype != "STATUSTEXT":
            self.counters["other_component"] += 1
            return
        handler = DISPATCH.get(mtype)
        if handler is not None:
            handler(link, msg)


# -- one vehicle -----------------------------------------------------------------------------


class _PendingCommand:
    """A COMMAND_ACK matcher, registered before the COMMAND_LONG goes out."""

    def __init__(self, command: int) -> None:
        self.command = command
        self.result: int | None = None
        self.progress = 0


class MavlinkVehicleLink(Closing):
    """Commands, telemetry and setpoint streaming for one vehicle (``sysid``)."""

    def __init__(self, conn: MavlinkConnection, sysid: int, config: LinkConfig, *,
                 tlog_path: str | Path | None = None) -> None:
        self.conn = conn
        self.sysid = sysid
        self.config = config
        self.tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        self._clock = conn.clock
        self._cond = threading.Condition()
        self._command_lock = threading.Lock()
        self._pending: dict[int, _PendingCommand] = {}
        self._autopilot: Autopilot | None = None
        self._heartbeat_s: float | None = None
        self._was_present = False
        self._base_mode = 0
        self._custom_mode = 0
        self._system_status = 0
        self._position_ned_m: tuple[float, float, float] | None = None
        self._velocity_ned_m_s = (0.0, 0.0, 0.0)
        self._position_s = 0.0
        self._yaw_rad: float | None = None
        self._yaw_rate_rad_s = 0.0
        self._landed_state = MAV_LANDED_STATE_UNDEFINED
        self._sys_status: tuple[int, int, int] | None = None  # present, enabled, health
        self._battery_remaining: float | None = None
        self._home_amsl_m: float | None = None
        self._presence_listeners: list[Callable[[MavlinkVehicleLink, bool], None]] = []
        self.presence_lost_count = 0
        self.peer_signs = False  # the vehicle's packets carry MAVLink 2 signatures
        self.unsupported_autopilot: int | None = None
        self.status_texts: list[str] = []
        self.other_gcs: OtherGcs | None = None
        """Set when another GCS is seen commanding this vehicle; commands then raise."""
        self.non_finite_samples = 0
        """Telemetry samples dropped because a value was NaN or infinite."""
        self.streamer = SetpointStreamer(self._send_setpoint, config.setpoint_rate_hz,
                                         name=f"vehicle-{sysid}",
                                         stale_after_s=config.setpoint_stale_s)

    # -- inbound (called on the receive thread through DISPATCH) ---------------------------
    def _on_heartbeat(self, msg: MAVMessage) -> None:
        if msg.autopilot == MAV_AUTOPILOT_INVALID:
            return  # another GCS or a peripheral speaking for this sysid
        with self._cond:
            if self._autopilot is None and msg.autopilot != self.unsupported_autopilot:
                self._autopilot = autopilot_for(msg.autopilot)
                if self._autopilot is None:
                    self.unsupported_autopilot = msg.autopilot
                    log.error("vehicle %d: unsupported autopilot %d", self.sysid, msg.autopilot)
            self._heartbeat_s = self._clock.now()
            self._base_mode = msg.base_mode
            self._custom_mode = msg.custom_mode
            self._system_status = msg.system_status
            self._cond.notify_all()
        if not self._was_present:
            self._set_presence(True)

    def _finite(self, mtype: str, values: tuple[float, ...]) -> bool:
        """False (and the sample counted, never stored) when a value is NaN or infinite."""
        if all(math.isfinite(v) for v in values):
            return True
        self.non_finite_samples += 1
        self.conn.counters["non_finite_telemetry"] += 1
        if self.non_finite_samples == 1:
            log.warning("vehicle %d: %s with a non-finite value dropped (further ones are "
                        "counted only)", self.sysid, mtype)
        return False

    def _on_local_position(self, msg: MAVMessage) -> None:
        values = tuple(float(v) for v in (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
        if not self._finite("LOCAL_POSITION_NED", values):
            return
        with self._cond:
            self._position_ned_m = (values[0], values[1], values[2])
            self._velocity_ned_m_s = (values[3], values[4], values[5])
            self._position_s = self._clock.now()
            self._cond.notify_all()

    def _on_attitude(self, msg: MAVMessage) -> None:
        yaw_rad, yaw_rate_rad_s = float(msg.yaw), float(msg.yawspeed)
        if not self._finite("ATTITUDE", (yaw_rad, yaw_rate_rad_s)):
            return
        with self._cond:
            self._yaw_rad = yaw_rad
            self._yaw_rate_rad_s = yaw_rate_rad_s
            self._cond.notify_all()

    def _on_sys_status(self, msg: MAVMessage) -> None:
        with self._cond:
            self._sys_status = (msg.onboard_control_sensors_present,
                                msg.onboard_control_sensors_enabled,
                                msg.onboard_control_sensors_health)
            if msg.battery_remaining >= 0:
                self._battery_remaining = msg.battery_remaining / 100.0
            self._cond.notify_all()

    def _on_extended_sys_state(self, msg: MAVMessage) -> None:
        with self._cond:
            self._landed_state = msg.landed_state
            self._cond.notify_all()

    def _on_global_position(self, msg: MAVMessage) -> None:
        with self._cond:
            self._home_amsl_m = (msg.alt - msg.relative_alt) / 1000.0
            self._cond.notify_all()

    def _on_command_ack(self, msg: MAVMessage) -> None:
        with self._cond:
            pending = self._pending.get(msg.command)
            if pending is not None:
                pending.result = msg.result
                pending.progress = getattr(msg, "progress", 0)
                self._cond.notify_all()

    def _on_statustext(self, msg: MAVMessage) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        text = text.rstrip("\x00")
        log.info("vehicle %d says: %s", self.sysid, text)
        self.status_texts = (self.status_texts + [text])[-50:]
        conflict = _GCS_CONFLICT_TEXT.match(text)
        if conflict is not None:
            other = OtherGcs(int(conflict["sysid"]), int(conflict["compid"]), conflict["address"])
            self.conn.note_other_gcs(other, vehicle=self.sysid, commanding=True,
                                     how="the vehicle reports it")

    # -- presence -----------------------------------------------------------------------------
    @property
    def present(self) -> bool:
        """True while heartbeats arrive within ``presence_timeout_s`` of each other."""
        hb = self._heartbeat_s
        return hb is not None and self._clock.now() - hb < self.config.presence_timeout_s

    def add_presence_listener(self, listener: Callable[[MavlinkVehicleLink, bool], None]) -> None:
        """Call ``listener(link, present)`` on the receive thread at each lost/found change."""
        self._presence_listeners.append(listener)

    def _check_presence(self) -> None:
        if self._was_present and not self.present:
            self._set_presence(False)

    def _set_presence(self, present: bool) -> None:
        self._was_present = present
        if present:
            log.info("vehicle %d present on %s", self.sysid, self.conn.url)
        else:
            self.presence_lost_count += 1
            log.warning("vehicle %d lost: no heartbeat for %.1f s", self.sysid,
                        self.config.presence_timeout_s)
        for listener in list(self._presence_listeners):
            try:
                listener(self, present)
            except Exception:
                log.exception("presence listener failed")

    # -- state ----------------------------------------------------------------------------------
    @property
    def flavour(self) -> str:
        """``"px4"`` or ``"ardupilot"``; raises LinkNotReady before the first heartbeat."""
        return self.autopilot.flavour

    @property
    def autopilot(self) -> Autopilot:
        if self._autopilot is None:
            raise LinkNotReady(f"vehicle {self.sysid}: no autopilot heartbeat yet")
        return self._autopilot

    @property
    def armed(self) -> bool:
        return bool(self._base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        if self._autopilot is None:
            return ""
        return self._autopilot.mode_name(self._base_mode, self._custom_mode)

    @property
    def home_amsl_m(self) -> float | None:
        return self._home_amsl_m

    @property
    def landed(self) -> bool:
        if self._landed_state != MAV_LANDED_STATE_UNDEFINED:
            return self._landed_state == MAV_LANDED_STATE_ON_GROUND
        return not self.armed

    @property
    def prearm_healthy(self) -> bool:
        status = self._sys_status
        if status is None:
            return False
        present, enabled, health = status
        if present & MAV_SYS_STATUS_PREARM_CHECK:
            return bool(health & MAV_SYS_STATUS_PREARM_CHECK)
        return (enabled & ~health) == 0

    def telemetry(self) -> VehicleState:
        """The latest LOCAL_NED state; ``time_s`` is the clock time it was received."""
        with self._cond:
            if self._position_ned_m is None:
                raise LinkNotReady(f"vehicle {self.sysid}: no LOCAL_POSITION_NED received yet")
            return VehicleState(
                vehicle_id=self.sysid,
                time_s=self._position_s,
                position_ned_m=self._position_ned_m,
                velocity_ned_m_s=self._velocity_ned_m_s,
                yaw_rad=self._yaw_rad if self._yaw_rad is not None else 0.0,
                yaw_rate_rad_s=self._yaw_rate_rad_s,
                armed=self.armed,
                mode=self.mode,
                landed=self.landed,
                battery_remaining=self._battery_remaining,
            )

    # -- waiting ---------------------------------------------------------------------------------
    def _wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until ``predicate()`` holds or ``timeout_s`` of clock time have passed.

        On the monotonic clock the wait wakes on every state change; any other (virtual)
        clock is polled through its own ``sleep``, so a ManualClock times out at once in
        real terms. Either way the wait ends after ``max(60, 10 * timeout_s)`` real seconds."""
        deadline = self._clock.now() + timeout_s
        real_deadline = time.monotonic() + max(60.0, 10.0 * timeout_s)
        virtual = not isinstance(self._clock, MonotonicClock)
        while True:
            with self._cond:
                if predicate():
                    return True
                remaining = deadline - self._clock.now()
                if remaining <= 0 or time.monotonic() >= real_deadline:
                    return False
                if not virtual:
                    self._cond.wait(min(remaining, _POLL_S))
                    continue
            self._clock.sleep(min(remaining, _POLL_S))

    def wait_ready(self, timeout_s: float = 15.0) -> None:
        """Return once a heartbeat was seen, the firmware is known, message intervals are
        requested, position and attitude flow and pre-arm checks pass; else LinkNotReady."""
        deadline = self._clock.now() + timeout_s
        if not self._wait(lambda: self._heartbeat_s is not None, timeout_s):
            if self.conn.counters["bad_signature"] > 0:
                raise SigningError(
                    f"vehicle {self.sysid} on {self.conn.url}: packets arrive but fail the "
                    f"MAVLink 2 signature check ({self.conn.counters['bad_signature']} rejected): "
                    "wrong signing key, or the vehicle does not sign"
                )
            hint = ("with the signing key of this link" if self.conn.signed else
                    "unsigned (a vehicle with a signing key answers only signed peers)")
            raise LinkNotReady(
                f"vehicle {self.sysid}: no heartbeat on {self.conn.url} within {timeout_s:g} s, "
                f"{hint}"
            )
        if self._autopilot is None:
            raise LinkNotReady(f"vehicle {self.sysid}: autopilot type "
                               f"{self.unsupported_autopilot} not supported (PX4 or ArduPilot "
                               "only)")
        if self.peer_signs and not self.conn.signed:
            raise SigningError(f"vehicle {self.sysid} signs its packets (MAVLink 2 signing) but "
                               "this connection has no signing key; it would refuse our commands")
        self.request_message_intervals()

        def missing() -> list[str]:
            what = []
            if self._position_ned_m is None:
                what.append("LOCAL_POSITION_NED")
            if self._yaw_rad is None:
                what.append("ATTITUDE")
            if self.config.require_prearm_healthy and not self.prearm_healthy:
                what.append("pre-arm checks (SYS_STATUS)")
            return what

        remaining = max(0.0, deadline - self._clock.now())
        if not self._wait(lambda: not missing(), remaining):
            raise LinkNotReady(f"vehicle {self.sysid}: not ready within {timeout_s:g} s, "
                               f"missing: {', '.join(missing())}")
        log.info("vehicle %d ready (%s, mode %s)", self.sysid, self.flavour, self.mode)

    def request_message_intervals(self) -> None:
        """Ask for the telemetry the controller needs at the configured rates; a vehicle
        that refuses keeps its default rates (logged, not fatal)."""
        rates = {
            MSG_HEARTBEAT: self.config.heartbeat_rate_hz,
            MSG_LOCAL_POSITION_NED: self.config.telemetry_rate_hz,
            MSG_ATTITUDE: self.config.telemetry_rate_hz,
            MSG_SYS_STATUS: self.config.status_rate_hz,
            MSG_EXTENDED_SYS_STATE: self.config.status_rate_hz,
            MSG_GLOBAL_POSITION_INT: self.config.status_rate_hz,
        }
        for msg_id, rate_hz in rates.items():
            try:
                self.command(MAV_CMD_SET_MESSAGE_INTERVAL, param1=msg_id, param2=1e6 / rate_hz)
            except (CommandRejected, CommandTimeout) as exc:
                log.warning("vehicle %d: message interval for %d not set: %s", self.sysid,
                            msg_id, exc)

    def wait_altitude(self, alt_m: float, timeout_s: float) -> None:
        """Wait until the vehicle is within the takeoff tolerance of ``alt_m`` (up)."""
        target = alt_m - self.config.takeoff_tolerance_m

        def high_enough() -> bool:
            pos = self._position_ned_m
            return pos is not None and -pos[2] >= target

        if not self._wait(high_enough, timeout_s):
            pos = self._position_ned_m
            now_alt = -pos[2] if pos is not None else float("nan")
            raise StateTimeout(f"vehicle {self.sysid}: altitude {now_alt:.2f} m, did not reach "
                               f"{alt_m:g} m within {timeout_s:g} s")

    def wait_landed(self, timeout_s: float = 60.0) -> None:
        if not self._wait(lambda: self.landed, timeout_s):
            raise StateTimeout(f"vehicle {self.sysid}: not landed within {timeout_s:g} s")

    def wait_setpoints_sent(self, duration_s: float) -> None:
        """Let the streamer run ``duration_s`` and at least a few ticks (PX4 OFFBOARD entry)."""
        start_sent = self.streamer.sent
        needed = max(3, int(duration_s * self.streamer.rate_hz))
        limit_s = max(2.0, 4 * duration_s)
        self._clock.sleep(duration_s)
        if not self._wait(lambda: self.streamer.sent - start_sent >= needed, limit_s):
            raise StateTimeout(f"vehicle {self.sysid}: setpoint stream did not start "
                               f"({self.streamer.sent - start_sent} sent)")

    # -- commands -------------------------------------------------------------------------------
    def command(self, command: int, *, param1: float = 0.0, param2: float = 0.0,
                param3: float = 0.0, param4: float = 0.0, param5: float = 0.0,
                param6: float = 0.0, param7: float = 0.0, timeout_s: float | None = None,
                retries: int | None = None) -> None:
        """Send COMMAND_LONG and wait for its COMMAND_ACK; the matcher is registered before
        the first send, each retry increments ``confirmation``. Raises CommandTimeout,
        CommandRejected(result), CommandUnsupported or LinkLost."""
        timeout_s = self.config.command_timeout_s if timeout_s is None else timeout_s
        retries = self.config.command_retries if retries is None else retries
        name = _command_name(command)
        if self.other_gcs is not None:
            raise GcsConflict(f"vehicle {self.sysid}: another GCS ({self.other_gcs}) is "
                              f"commanding this vehicle; {name} not sent")
        if not self.present:
            raise LinkLost(f"vehicle {self.sysid}: not present, {name} not sent")
        with self._command_lock:
            pending = _PendingCommand(command)
            with self._cond:
                self._pending[command] = pending
            try:
                self._command_attempts(pending, name, (param1, param2, param3, param4, param5,
                                                       param6, param7), timeout_s, retries)
            finally:
                with self._cond:
                    self._pending.pop(command, None)

    def _command_attempts(self, pending: _PendingCommand, name: str,
                          params: tuple[float, ...], timeout_s: float, retries: int) -> None:
        for attempt in range(retries + 1):
            with self._cond:
                pending.result = None
            msg = mavlink2.MAVLink_command_long_message(
                self.sysid, self.config.target_component, pending.command, min(attempt, 255),
                *params)
            self.conn.send(msg, sysid=self.sysid)
            wait_s = timeout_s
            while self._wait(lambda: pending.result is not None, wait_s):
                with self._cond:
                    result = pending.result
                    pending.result = None
                if result == MAV_RESULT_ACCEPTED:
                    return
                if result == MAV_RESULT_IN_PROGRESS:
                    wait_s = 3 * timeout_s  # still working: keep listening, do not resend
                    continue
                result_name = MAV_RESULT_NAMES.get(int(result or 0), str(result))
                text = f"vehicle {self.sysid}: {name} refused ({result_name})"
                if result == MAV_RESULT_UNSUPPORTED:
                    raise CommandUnsupported(text, sysid=self.sysid, command=pending.command,
                                             result=int(result))
                raise CommandRejected(text, sysid=self.sysid, command=pending.command,
                                      result=int(result or 0))
            log.debug("vehicle %d: no ACK for %s (attempt %d)", self.sysid, name, attempt + 1)
        if not self.present:
            raise LinkLost(f"vehicle {self.sysid}: lost while waiting for the ACK of {name}")
        raise CommandTimeout(f"vehicle {self.sysid}: no COMMAND_ACK for {name} after "
                             f"{retries + 1} attempts of {timeout_s:g} s",
                             sysid=self.sysid, command=pending.command)

    def set_mode(self, name: str) -> None:
        """Switch to mode ``name`` (firmware naming) and wait until heartbeats show it."""
        autopilot = self.autopilot
        p1, p2, p3 = autopilot.set_mode_params(name)
        self.command(MAV_CMD_DO_SET_MODE, param1=p1, param2=p2, param3=p3)
        if not self._wait(lambda: self.mode == name, self.config.mode_timeout_s):
            raise StateTimeout(f"vehicle {self.sysid}: mode {name} acknowledged but the vehicle "
                               f"reports {self.mode} after {self.config.mode_timeout_s:g} s")

    def set_armed(self, armed: bool, *, force: bool = False) -> None:
        """Arm or disarm (MAV_CMD_COMPONENT_ARM_DISARM) and wait for the heartbeat to agree."""
        self.command(MAV_CMD_COMPONENT_ARM_DISARM, param1=1.0 if armed else 0.0,
                     param2=21196.0 if force else 0.0)
        if not self._wait(lambda: self.armed == armed, self.config.arm_timeout_s):
            what = "arm" if armed else "disarm"
            raise StateTimeout(f"vehicle {self.sysid}: {what} acknowledged but not reported "
                               f"within {self.config.arm_timeout_s:g} s")

    def arm(self) -> None:
        self.autopilot.arm(self)

    def disarm(self, *, force: bool = False) -> None:
        self.stop_streaming()
        self.set_armed(False, force=force)

    def takeoff(self, alt_m: float, *, timeout_s: float | None = None) -> None:
        """Climb to ``alt_m`` above home and return once there (within the tolerance)."""
        if not (math.isfinite(alt_m) and alt_m > 0):
            raise ConfigError(f"takeoff altitude must be > 0 m, got {alt_m!r}")
        self.autopilot.takeoff(self, alt_m, timeout_s or self.config.takeoff_timeout_s)

    def start_offboard(self) -> None:
        """Hand control to the setpoint stream: PX4 OFFBOARD (after streaming), ArduPilot
        GUIDED. With no setpoint yet, a zero velocity is streamed (hover)."""
        self.autopilot.start_offboard(self)

    def hold(self) -> None:
        """Stop and hold position (PX4 HOLD = AUTO.LOITER; ArduPilot zero velocity in GUIDED,
        else BRAKE)."""
        self.autopilot.hold(self)

    def land(self) -> None:
        self.autopilot.land(self)

    def rtl(self) -> None:
        self.autopilot.rtl(self)

    # -- setpoints -------------------------------------------------------------------------------
    def stream(self, setpoint: Setpoint) -> None:
        """Make ``setpoint`` the one the streamer sends from its next tick on."""
        self.streamer.set(setpoint)
        if not self.streamer.running:
            self.streamer.start(self.conn.scheduler)

    def stream_zero_velocity(self) -> None:
        self.stream(Setpoint(time_s=self._clock.now(), velocity_ned_m_s=(0.0, 0.0, 0.0)))

    def ensure_streaming(self) -> None:
        """Stream the latest setpoint, or a zero velocity when there is none."""
        if self.streamer.latest is None:
            self.stream_zero_velocity()
        elif not self.streamer.running:
            self.streamer.start(self.conn.scheduler)

    def stop_streaming(self) -> None:
        self.streamer.stop()

    def stream_stats(self) -> dict[str, float | int]:
        """The streamer's rate and jitter, plus ``non_finite_telemetry`` (dropped samples)."""
        return {**self.streamer.stats(), "non_finite_telemetry": self.non_finite_samples}

    def _send_setpoint(self, sp: Setpoint) -> None:
        vn, ve, vd = sp.velocity_ned_m_s
        yaw = yaw_rate = 0.0
        if sp.yaw_rate_rad_s is not None:
            mask, yaw_rate = TYPE_MASK_VELOCITY_YAW_RATE, sp.yaw_rate_rad_s
        elif sp.yaw_rad is not None:
            mask, yaw = TYPE_MASK_VELOCITY_YAW, sp.yaw_rad
        else:
            mask = TYPE_MASK_VELOCITY
        msg = mavlink2.MAVLink_set_position_target_local_ned_message(
            self.conn.time_boot_ms(), self.sysid, self.config.target_component,
            MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, yaw, yaw_rate)
        self.conn.send(msg, sysid=self.sysid)

    def close(self) -> None:
        """Stop streaming and close this link's own tlog (the connection stays open)."""
        self.streamer.stop()
        if self.tlog is not None:
            self.tlog.close()


DISPATCH: dict[str, Callable[[MavlinkVehicleLink, MAVMessage], None]] = {
    "HEARTBEAT": MavlinkVehicleLink._on_heartbeat,
    "LOCAL_POSITION_NED": MavlinkVehicleLink._on_local_position,
    "ATTITUDE": MavlinkVehicleLink._on_attitude,
    "SYS_STATUS": MavlinkVehicleLink._on_sys_status,
    "EXTENDED_SYS_STATE": MavlinkVehicleLink._on_extended_sys_state,
    "GLOBAL_POSITION_INT": MavlinkVehicleLink._on_global_position,
    "COMMAND_ACK": MavlinkVehicleLink._on_command_ack,
    "STATUSTEXT": MavlinkVehicleLink._on_statustext,
}
"""The one inbound dispatch table: message type -> handler of the source vehicle's link."""
