"""Byte transports under a MAVLink connection, opened from a pymavlink-style URL.

``udpout:HOST:PORT`` talks to that address only, from a socket bound on the interface that
reaches it; ``udpin:HOST:PORT`` listens, and the connection names the peer of each vehicle;
``tcp:HOST:PORT`` and ``/dev/DEVICE:BAUD`` are byte streams.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from typing import Any

from links.errors import LinkConnectError, LinkError
from planner.errors import ConfigError


class TransportClosed(LinkError):
    """The byte stream under a connection ended (TCP peer closed, serial device gone)."""


class Transport:
    """Raw byte transport; ``recv`` returns (data, peer key) chunks available right now."""

    def fileno(self) -> int:
        raise NotImplementedError

    def recv(self) -> list[tuple[bytes, object]]:
        raise NotImplementedError

    def send(self, data: bytes, peer: object | None) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class UdpTransport(Transport):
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


class StreamTransport(Transport):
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


def open_transport(url: str) -> Transport:
    """Open the transport named by a pymavlink-style URL (see :meth:`MavlinkConnection.open`)."""
    scheme, sep, rest = url.partition(":")
    if sep and scheme in ("udpout", "udpin", "udp", "tcp"):
        host, port = _split_host_port(rest, url, "127.0.0.1" if scheme == "udpout"
                                      else "0.0.0.0")
        if scheme == "udpout":
            return UdpTransport(bind=None, dest=_resolve_udp(host, port, url))
        if scheme in ("udpin", "udp"):
            return UdpTransport(bind=(host, port), dest=None)
        try:
            sock = socket.create_connection((host, port), timeout=5.0)
        except OSError as exc:
            raise LinkConnectError(f"cannot connect to {url!r}: {exc}") from exc
        sock.settimeout(2.0)  # reads follow select(); a write may wait for buffer space
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return StreamTransport(fd_owner=sock, read=lambda: sock.recv(65536),
                                write=sock.sendall, close=sock.close, eof_on_empty=True)
    device = rest if scheme == "serial" else url
    if device.startswith("/dev/") or device.upper().startswith("COM"):
        name, _, baud = device.replace(",", ":").partition(":")
        try:
            import serial  # pyserial comes with pymavlink / MAVProxy

            port = serial.Serial(name, int(baud or 57600), timeout=0, write_timeout=1.0)
        except Exception as exc:  # serial raises its own SerialException and ValueError
            raise LinkConnectError(f"cannot open serial port {url!r}: {exc}") from exc
        return StreamTransport(fd_owner=port, read=lambda: port.read(4096),
                                write=port.write, close=port.close, eof_on_empty=False)
    raise ConfigError(
        f"connection URL {url!r}: use udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT "
        "or /dev/DEVICE:BAUD"
    )
