"""sitl_fake as a target: no amplification, parameter ranges, exact ARM values, and a second GCS
commanding the vehicle named to both. Everything is counted (datagrams, peers), not timed."""

from __future__ import annotations

import math
import socket
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake import FakeSwarm, free_udp_ports
from tests.sitl_fake.mavclient import MavClient

M = mavlink2
SOURCES = 300


@contextmanager
def _swarm(autopilot: str = "px4", **kw: object) -> Iterator[FakeSwarm]:
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], autopilot=autopilot, **kw) as sw:  # type: ignore[arg-type]
        yield sw


def _sources(stack: ExitStack, n: int) -> list[socket.socket]:
    out = []
    for _ in range(n):
        s = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        out.append(s)
    return out


def _received(sock: socket.socket) -> int:
    count = 0
    while True:
        try:
            sock.recvfrom(65535)
        except BlockingIOError:
            return count
        count += 1


def _one_packet_each(sw: FakeSwarm, socks: list[socket.socket], build: object) -> None:
    mav = M.MAVLink(None, srcSystem=200, srcComponent=190)
    for s in socks:
        s.sendto(build(mav).pack(mav), ("127.0.0.1", sw.ports[0]))  # type: ignore[operator]


def _settle(sw: FakeSwarm, sim_s: float = 2.0) -> None:
    assert sw.wait_sim_time(sw.sim_time_s + sim_s, timeout_s=10.0)


@pytest.mark.parametrize("request_name", ["ping", "param_request_list", "request_message"])
def test_a_source_without_a_heartbeat_gets_nothing_back(request_name: str) -> None:
    builders = {
        "ping": lambda mav: mav.ping_encode(1, 1, 0, 0),
        "param_request_list": lambda mav: mav.param_request_list_encode(1, 1),
        "request_message": lambda mav: mav.command_long_encode(
            1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0,
            0),
    }
    with _swarm() as sw, ExitStack() as stack:
        socks = _sources(stack, SOURCES)
        _one_packet_each(sw, socks, builders[request_name])
        _settle(sw)
        assert sum(_received(s) for s in socks) == 0
        assert sw.counters(0)["rx_packets"] >= SOURCES * 0.9  # they did arrive
        assert sw.counters(0)["tx_packets"] == 0


def test_heartbeats_from_many_sources_admit_at_most_max_peers() -> None:
    with ExitStack() as stack:
        socks = _sources(stack, SOURCES)
        with _swarm(max_peers=4) as sw:
            _one_packet_each(sw, socks, lambda mav: mav.heartbeat_encode(
                M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            _settle(sw)
        # stopped: everything it sent is in the sources' buffers (loopback delivers on send)
        counts = [_received(s) for s in socks]
        served = [c for c in counts if c > 0]
        assert 1 <= len(served) <= 4
        assert sw.counters(0)["refused_peers"] >= SOURCES * 0.9 - 4
        # what the vehicle sent is what 4 peers get over the window, not SOURCES times that
        assert sw.counters(0)["tx_packets"] == sum(counts)


@pytest.mark.parametrize(("autopilot", "name", "default", "bad"), [
    ("px4", "MPC_XY_VEL_MAX", 12.0, -5.0),
    ("px4", "MPC_XY_VEL_MAX", 12.0, 1e6),
    ("px4", "COM_OF_LOSS_T", 1.0, math.inf),
    ("ardupilot", "WPNAV_SPEED", 1000.0, -500.0),
    ("ardupilot", "GUID_TIMEOUT", 3.0, math.nan),
])
def test_out_of_range_param_set_is_refused_with_the_current_value(
        autopilot: str, name: str, default: float, bad: float) -> None:
    with _swarm(autopilot) as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        pv = c.param_set(1, name, bad)
        assert pv is not None and pv.param_value == pytest.approx(default)
        assert sw.param(0, name) == pytest.approx(default)
        assert sw.counters(0)["refused_params"] == 1
        pv = c.param_set(1, name, default / 2)  # in range: taken
        assert pv is not None and pv.param_value == pytest.approx(default / 2)


@pytest.mark.parametrize(("autopilot", "refused"), [
    ("px4", M.MAV_RESULT_DENIED), ("ardupilot", M.MAV_RESULT_FAILED)])
def test_arm_takes_exactly_one_and_disarm_exactly_zero(autopilot: str, refused: int) -> None:
    with _swarm(autopilot) as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        if autopilot == "ardupilot":
            ack = c.set_mode_apm(1, 4)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        for p1 in (math.inf, math.nan, 0.5, 2.0, -1.0):
            ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, p1)
            assert ack is not None and ack.result == refused, p1
            assert not sw.truth(0).armed
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert sw.truth(0).armed
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, math.inf)
        assert ack is not None and ack.result == refused
        assert sw.truth(0).armed  # inf does not disarm either
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert not sw.truth(0).armed


def _conflict_texts(c: MavClient) -> list[str]:
    return [m.text for m in c.received
            if m.get_type() == "STATUSTEXT" and m.text.startswith("GCS conflict")]


def test_a_second_gcs_commanding_is_named_to_both() -> None:
    with _swarm() as sw, MavClient(sw.ports[0]) as first, MavClient(sw.ports[0]) as second:
        port_a = first.sock.getsockname()[1]
        port_b = second.sock.getsockname()[1]
        assert first.heartbeat_of(1) is not None and second.heartbeat_of(1) is not None
        for c in (first, second, first, second):
            assert c.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        first.poll(0.3)
        second.poll(0.3)
        assert _conflict_texts(first) == [f"GCS conflict: 255/190 at 127.0.0.1:{port_b}"]
        assert _conflict_texts(second) == [f"GCS conflict: 255/190 at 127.0.0.1:{port_a}"]
        assert sw.counters(0)["gcs_conflicts"] == 1  # once per pair, however often they alternate


def test_a_hand_over_after_the_first_gcs_left_is_no_conflict() -> None:
    with _swarm(client_timeout_s=0.5) as sw, MavClient(sw.ports[0]) as first, \
            MavClient(sw.ports[0]) as second:
        assert first.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        second.poll(1.0)  # the first GCS falls silent past client_timeout_s
        assert second.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        second.poll(0.3)
        assert _conflict_texts(second) == []
        assert sw.counters(0)["gcs_conflicts"] == 0
