"""A MAVLink connection: one transport, one receive thread, the routing of inbound packets to
vehicle links, MAVLink 2 signing, the GCS heartbeat and the connection's ``.tlog``.

Routing is the security boundary: a packet's claimed system id never moves where a vehicle's
commands go. Over udpout they go to the configured address and datagrams from any other
source are dropped unread; over udpin each vehicle's peer is locked by its first accepted
(signed, when keyed) packet. One parser holds the signing state, so a replayed datagram is
rejected whichever address it comes from. Messages addressed to another ``target_system`` are
dropped; another GCS on the link is named in one log line.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import select
import struct
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from links.clock import Clock, MonotonicClock, stepped
from links.errors import LinkError
from links.forward import TelemetryForward
from links.lifetime import Closing
from links.mavconst import (
    MAV_AUTOPILOT_INVALID,
    MAV_STATE_ACTIVE,
    MAV_TYPE_GCS,
    MAVMessage,
    command_name,
)
from links.streamer import ClockScheduler, StreamScheduler
from links.tlog import TlogWriter
from links.transport import Transport, TransportClosed, UdpTransport, open_transport
from links.vehicle_link import DISPATCH, LinkConfig, MavlinkVehicleLink, OtherGcs
from planner.errors import ConfigError

log = logging.getLogger(__name__)

_SIGNING_EPOCH_S = 1420070400  # MAVLink 2 signing timestamps count 10 us from 2015-01-01
_SIGNING_NEW_STREAM_SLACK = 6_000_000  # a new stream may start at most 60 s (in 10 us) back
_FOREIGN_LOG_LIMIT = 16  # distinct foreign addresses / other GCSs logged per connection
_POLL_S = 0.05


def _address_text(peer: object) -> str:
    if isinstance(peer, tuple) and len(peer) == 2:
        return f"{peer[0]}:{peer[1]}"
    return "this link's stream" if peer is None else str(peer)


class MavlinkConnection(Closing):
    """One MAVLink transport shared by the vehicle links created with :meth:`vehicle`."""

    def __init__(self, transport: Transport, *, url: str = "", clock: Clock | None = None,
                 tlog_path: str | Path | None = None, signing_key: bytes | None = None,
                 signing_link_id: int = 0, source_system: int = 255, source_component: int = 190,
                 heartbeat_hz: float = 1.0,
                 scheduler: StreamScheduler | ClockScheduler | None = None) -> None:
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
        # on a lockstep clock the heartbeat and the setpoint streams are the clock's timers
        # and every datagram is counted (see links.clock.SteppedClock)
        self._stepped = stepped(self.clock)
        self._counted: tuple[str, int] | None = None
        self._heartbeat_timer: Any = None
        if self._stepped is not None and scheduler is None:
            scheduler = ClockScheduler(self._stepped)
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
        self.forward: TelemetryForward | None = None
        """Where every accepted packet is also sent (``swarm run --forward``)."""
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
             scheduler: StreamScheduler | ClockScheduler | None = None) -> MavlinkConnection:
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
        if isinstance(self._transport, UdpTransport):
            return self._transport.local_address
        return None

    def start(self) -> None:
        if self._thread is not None:
            return
        if self._stepped is not None:
            if isinstance(self._transport, UdpTransport):
                self._counted = self._transport.local_address
                self._stepped.attach(self._counted)
            self._heartbeat_timer = self._stepped.every(self.heartbeat_period_s,
                                                        self._send_heartbeat)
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
        if self._heartbeat_timer is not None:
            self._heartbeat_timer.cancel()
        if self._stepped is not None and self._counted is not None:
            self._stepped.detach(self._counted)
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
            self._transmit(buf, sysid)

    def send_raw(self, buf: bytes, *, sysid: int | None = None) -> None:
        """Send an already packed packet (another ground station's, passed on byte for
        byte by `links.forward`) the way :meth:`send` would."""
        with self._send_lock:
            self._transmit(buf, sysid)

    def _transmit(self, buf: bytes, sysid: int | None) -> None:
        try:
            for peer in self._peers_for(sysid):
                self._transport.send(buf, peer)
                if self._stepped is not None and self._counted is not None:
                    self._stepped.note_gcs_sent(self._counted)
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
        if not (isinstance(self._transport, UdpTransport) and self._transport.dest is None):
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
                if chunks and self._stepped is not None and self._counted is not None:
                    # handled, not just read: the simulation wakes the GCS after this
                    self._stepped.note_gcs_received(self._counted, len(chunks))
            now = time.monotonic()
            if self._heartbeat_timer is not None:
                next_heartbeat = now + _POLL_S  # the clock's timer sends it
            elif now >= next_heartbeat and not self.transport_closed:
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
        udp = self._transport if isinstance(self._transport, UdpTransport) else None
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
            if self.forward is not None:
                self.forward.vehicle_packet(bytes(raw), msg.get_srcSystem(), self)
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
            # (an ACK to another component of the vehicle's own system, e.g. its companion
            # computer, is not another GCS)
            if mtype == "COMMAND_ACK" and src in self._links and target != src:
                other = OtherGcs(int(target), int(msg.target_component),
                                 "unknown (seen in the vehicle's COMMAND_ACK)")
                self.note_other_gcs(other, vehicle=src, commanding=True,
                                    how=f"the vehicle acknowledged its "
                                        f"{command_name(msg.command)}")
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
