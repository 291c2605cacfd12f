"""A small pymavlink client over a real UDP socket, for the sitl_fake tests.

It is a GCS (sysid 255, comp 190) that talks to one vehicle port; every wait is bounded. Like
any GCS it sends a HEARTBEAT before a request (sitl_fake answers only peers that sent one).
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2


class MavClient:
    """One UDP client of one vehicle endpoint (like pymavlink's ``udpout:127.0.0.1:P``)."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190,
                 signing_key: bytes | None = None, link_id: int = 1) -> None:
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
        self.received: list[Any] = []
        self.raw_count = 0

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> MavClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def poll(self, duration_s: float) -> list[Any]:
        """Receive for ``duration_s`` wall seconds; returns the decoded messages."""
        out: list[Any] = []
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            out.extend(self._recv_once())
        return out

    def _recv_once(self) -> list[Any]:
        try:
            data, _ = self.sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            return []
        self.raw_count += 1
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        msgs = [m for m in (self.mav.parse_buffer(data) or []) if m.get_msgId() >= 0]
        self.received.extend(msgs)
        return msgs

    def recv_match(self, mtype: str, timeout_s: float = 5.0,
                   cond: Callable[[Any], bool] | None = None,
                   keepalive: bool = True, history: bool = False) -> Any | None:
        """The first message of type ``mtype`` (satisfying ``cond``) within ``timeout_s``.

        With ``history``, messages already received (e.g. while waiting for an ACK) count too.
        """
        if history:
            for m in self.received:
                if m.get_type() == mtype and (cond is None or cond(m)):
                    return m
        end = time.monotonic() + timeout_s
        next_hb = 0.0
        while time.monotonic() < end:
            if keepalive and time.monotonic() >= next_hb:
                self.heartbeat()
                next_hb = time.monotonic() + 0.5
            for m in self._recv_once():
                if m.get_type() == mtype and (cond is None or cond(m)):
                    return m
        return None

    def command(self, target: int, command: int, *params: float,
                timeout_s: float = 5.0) -> Any | None:
        """Send COMMAND_LONG and wait for its COMMAND_ACK (one try, bounded)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.heartbeat()
        self.send(self.mav.command_long_encode(target, 1, command, 0, *p))
        return self.recv_match(
            "COMMAND_ACK", timeout_s,
            cond=lambda m: m.command == command and m.get_srcSystem() == target,
        )

    def command_int(self, target: int, command: int, frame: int, p1: float = 0.0,
                    p2: float = 0.0, p3: float = 0.0, p4: float = 0.0, x: int = 0, y: int = 0,
                    z: float = 0.0, timeout_s: float = 5.0) -> Any | None:
        self.heartbeat()
        self.send(self.mav.command_int_encode(target, 1, frame, command, 0, 0,
                                              p1, p2, p3, p4, x, y, z))
        return self.recv_match(
            "COMMAND_ACK", timeout_s,
            cond=lambda m: m.command == command and m.get_srcSystem() == target,
        )

    def heartbeat_of(self, target: int, timeout_s: float = 5.0,
                     cond: Callable[[Any], bool] | None = None) -> Any | None:
        def ok(m: Any) -> bool:
            return m.get_srcSystem() == target and (cond is None or cond(m))
        return self.recv_match("HEARTBEAT", timeout_s, cond=ok)

    def velocity(self, target: int, vn: float, ve: float, vd: float,
                 type_mask: int = 3527, yaw: float = 0.0, yaw_rate: float = 0.0,
                 frame: int = M.MAV_FRAME_LOCAL_NED) -> None:
        self.send(self.mav.set_position_target_local_ned_encode(
            0, target, 1, frame, type_mask, 0, 0, 0, vn, ve, vd, 0, 0, 0, yaw, yaw_rate))

    def position(self, target: int, n: float, e: float, d: float) -> None:
        self.send(self.mav.set_position_target_local_ned_encode(
            0, target, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, n, e, d,
            0, 0, 0, 0, 0, 0, 0, 0))

    def set_mode_px4(self, target: int, main: int, sub: int = 0) -> Any | None:
        return self.command(target, M.MAV_CMD_DO_SET_MODE,
                            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def set_mode_apm(self, target: int, mode: int) -> Any | None:
        return self.command(target, M.MAV_CMD_DO_SET_MODE,
                            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def param_set(self, target: int, name: str, value: float,
                  ptype: int = M.MAV_PARAM_TYPE_REAL32, timeout_s: float = 5.0) -> Any | None:
        self.heartbeat()
        self.send(self.mav.param_set_encode(target, 1, name.encode(), value, ptype))
        return self.recv_match("PARAM_VALUE", timeout_s, cond=lambda m: m.param_id == name)


def px4_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF




def dist(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b, strict=True)))
