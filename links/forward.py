"""The swarm's telemetry forwarded to another ground station, as mavlink-router does.

``swarm run --forward udpout:127.0.0.1:14550`` sends every MAVLink packet any vehicle
sends, byte for byte (its system id, sequence and signature untouched), to one UDP
address, so QGroundControl or MAVProxy listening there shows the whole swarm moving.

What comes back from that address is refused: the other ground station watches, it does
not fly the vehicles this one flies (two GCSs commanding one vehicle fight over it).
Each refused packet is counted, and its message type is logged once. With
``allow_commands`` (``--forward-allow-commands``) the packets it sends are passed on to
the vehicle they target (byte for byte; to every vehicle when they target none), and
the vehicle's own rules apply (signing, its other-GCS handling).

Only datagrams from the forward address itself are read; anything else reaching the
socket is dropped and counted as ``foreign_source``.
"""

from __future__ import annotations

import logging
import os
import select
import threading
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from links.errors import LinkError
from links.lifetime import Closing
from links.transport import UdpTransport, open_transport
from planner.errors import ConfigError

log = logging.getLogger(__name__)

_POLL_S = 0.2


class RawSender(Protocol):
    """What the forwarder needs of a connection: send packed bytes to a vehicle."""

    def send_raw(self, buf: bytes, *, sysid: int | None = None) -> None: ...


def forward_problem(url: object) -> str | None:
    """Why ``url`` cannot be a forward address (None when it can): ``udpout:HOST:PORT``."""
    if not isinstance(url, str) or not url.startswith("udpout:"):
        return (f"--forward {url!r}: use udpout:HOST:PORT, the address the other ground "
                "station listens on (QGroundControl: udpout:127.0.0.1:14550)")
    host, sep, port = url[len("udpout:"):].rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        return f"--forward {url!r}: expected udpout:HOST:PORT with a port 1..65535"
    return None


class TelemetryForward(Closing):
    """One UDP socket towards another ground station (see the module docstring)."""

    def __init__(self, url: str, *, allow_commands: bool = False) -> None:
        problem = forward_problem(url)
        if problem:
            raise ConfigError(problem)
        transport = open_transport(url)
        assert isinstance(transport, UdpTransport) and transport.dest is not None
        self.url = url
        self.allow_commands = allow_commands
        self._transport = transport
        self._dest = transport.dest
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self._routes: dict[int, RawSender] = {}
        self._lock = threading.Lock()
        self._refused_logged: set[str] = set()
        self.counters = {"forwarded": 0, "inbound": 0, "refused": 0, "passed": 0,
                         "unrouted": 0, "foreign_source": 0, "bad_data": 0}
        """``forwarded``: vehicle packets sent on; ``inbound``: packets the other ground
        station sent; ``refused``/``passed``: those dropped / passed to a vehicle."""
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._run, name="forward", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ outbound
    def vehicle_packet(self, raw: bytes, sysid: int, via: RawSender) -> None:
        """A packet vehicle ``sysid`` sent (called by its connection's receive thread)."""
        with self._lock:
            self._routes.setdefault(sysid, via)
            self.counters["forwarded"] += 1
        try:
            self._transport.send(raw, None)
        except OSError:  # the other ground station is not our flight: never fail on it
            pass

    # ------------------------------------------------------------------ inbound
    def _run(self) -> None:
        fds = [self._transport.fileno(), self._wake_r]
        while not self._stop.is_set():
            try:
                readable, _, _ = select.select(fds, [], [], _POLL_S)
            except (OSError, ValueError):
                break
            if self._stop.is_set() or fds[0] not in readable:
                continue
            for data, peer in self._transport.recv():
                if peer != self._dest:
                    self.counters["foreign_source"] += 1
                    continue
                try:
                    self._inbound(data)
                except Exception:  # one odd datagram must never stop the forwarder
                    self.counters["bad_data"] += 1
                    log.exception("%s: inbound datagram handling failed", self.url)

    def _inbound(self, data: bytes) -> None:
        p = self._parser
        p.buf, p.buf_index = bytearray(), 0  # one datagram holds whole packets
        p.expected_length = mavlink2.HEADER_LEN_V1 + 2
        for msg in p.parse_buffer(data) or []:
            mtype = msg.get_type()
            if mtype == "BAD_DATA" or isinstance(msg, mavlink2.MAVLink_unknown):
                self.counters["bad_data"] += 1
                continue
            self.counters["inbound"] += 1
            if not self.allow_commands:
                self.counters["refused"] += 1
                if mtype not in self._refused_logged and len(self._refused_logged) < 32:
                    self._refused_logged.add(mtype)
                    log.warning("%s: refusing %s from the forward address (it may watch, not "
                                "command; --forward-allow-commands lets it)", self.url, mtype)
                continue
            self._pass_on(msg, bytes(msg.get_msgbuf()))

    def _pass_on(self, msg: Any, raw: bytes) -> None:
        target = getattr(msg, "target_system", 0) or 0
        with self._lock:
            routes = dict(self._routes)
        if target:
            via = routes.get(int(target))
            pairs = [(int(target), via)] if via is not None else []
        else:
            pairs = list(routes.items())
        if not pairs:
            self.counters["unrouted"] += 1
            return
        for sysid, via in pairs:
            try:
                via.send_raw(raw, sysid=sysid)
            except LinkError as exc:
                log.warning("%s: passing %s to vehicle %d failed: %s", self.url,
                            msg.get_type(), sysid, exc)
                continue
            self.counters["passed"] += 1

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Stop the receive thread and close the socket; idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2.0)
        self._transport.close()
        os.close(self._wake_r)
        os.close(self._wake_w)
