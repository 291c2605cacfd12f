"""Who a vehicle talks to, and who commands it.

A vehicle answers and streams telemetry only to *peers*: addresses that sent it a valid
HEARTBEAT (signed, when the vehicle has a key) within ``timeout_s`` wall seconds, at most
``max_peers`` of them, plus the configured push addresses. So a packet from a new source costs
the vehicle nothing it sends back (no amplification), and an unsigned sender hears nothing.

The *commander* is the last peer that sent a command (COMMAND_LONG/INT, SET_MODE, a setpoint,
PARAM_SET). When another address commands while the commander is still a live peer, the two
GCSs fight over the vehicle: :meth:`PeerTable.commanded` reports that conflict once per pair.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass
from typing import Any

from sitl_fake.faults import Address

MAX_PEERS = 8
SIGNING_EPOCH_S = 1420070400  # MAVLink signing timestamps count 10 us from 2015-01-01
_NEW_STREAM_SLACK = 6000 * 1000  # a new signing stream may start at most 60 s in the past


@dataclass(frozen=True)
class Commander:
    """A GCS that commanded the vehicle: its MAVLink ids and its UDP address."""

    system_id: int
    component_id: int
    address: Address

    def __str__(self) -> str:
        return f"{self.system_id}/{self.component_id} at {self.address[0]}:{self.address[1]}"


class PeerTable:
    """The peers of one vehicle (see the module docstring); times are wall seconds."""

    def __init__(self, outs: tuple[Address, ...], timeout_s: float,
                 max_peers: int = MAX_PEERS) -> None:
        self.outs = outs
        self.timeout_s = timeout_s
        self.max_peers = max_peers
        self.last_heard_s: dict[Address, float] = {}
        self.refused = 0
        self.commander: Commander | None = None
        self._conflicts: set[tuple[Address, Address]] = set()

    def heartbeat(self, addr: Address, wall_s: float) -> bool:
        """A valid HEARTBEAT from ``addr``: (re)admit it as a peer if there is room."""
        if addr not in self.last_heard_s:
            self.expire(wall_s)
            if len(self.last_heard_s) >= self.max_peers:
                self.refused += 1
                return False
        self.last_heard_s[addr] = wall_s
        return True

    def heard(self, addr: Address, wall_s: float) -> None:
        """Any other accepted packet keeps an existing peer alive (it never admits one)."""
        if addr in self.last_heard_s:
            self.last_heard_s[addr] = wall_s

    def expire(self, wall_s: float) -> None:
        stale = [a for a, t in self.last_heard_s.items() if wall_s - t > self.timeout_s]
        for a in stale:
            del self.last_heard_s[a]

    def destinations(self, wall_s: float) -> list[Address]:
        """Live peers, then the push addresses that are not peers already."""
        if self.last_heard_s:
            self.expire(wall_s)
        peers = list(self.last_heard_s)
        return peers + [a for a in self.outs if a not in self.last_heard_s]

    def __bool__(self) -> bool:
        return bool(self.last_heard_s) or bool(self.outs)

    def may_reply(self, addr: Address) -> bool:
        return addr in self.last_heard_s or addr in self.outs

    def commanded(self, system_id: int, component_id: int, addr: Address,
                  wall_s: float) -> Commander | None:
        """Note a command from ``addr``; the previous commander when this is a new conflict
        (it is still a live peer and has not been reported against ``addr`` before)."""
        previous = self.commander
        self.commander = Commander(system_id, component_id, addr)
        if previous is None or previous.address == addr:
            return None
        self.expire(wall_s)
        if previous.address not in self.last_heard_s:
            return None  # the previous GCS went away: a hand-over, not a conflict
        pair = (min(previous.address, addr), max(previous.address, addr))
        if pair in self._conflicts or len(self._conflicts) >= 64:
            return None
        self._conflicts.add(pair)
        return previous


class SignatureCheck:
    """pymavlink's MAVLink 2 signature check in the safe order: the signature first, and a
    stream's timestamp recorded only once it holds (pymavlink records it first, so a sender
    with a wrong key could push a real stream's timestamp forward and get it rejected)."""

    def __init__(self, signing: Any) -> None:
        self.signing = signing
        self.replays = 0

    def __call__(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        signing = self.signing
        link_id = msgbuf[-13]
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        if hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6] != bytes(
                msgbuf[-6:]):
            return False
        key = (link_id, src_system, src_component)
        last = signing.stream_timestamps.get(key)
        if (last is not None and timestamp <= last) or (
                last is None and timestamp + _NEW_STREAM_SLACK < signing.timestamp):
            self.replays += 1
            return False
        signing.stream_timestamps[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True
