"""FakeSwarm argument checks and start-up errors."""

from __future__ import annotations

import socket

import pytest

from sitl_fake import FakeSwarm, FaultConfig, SitlConfigError, SitlRuntimeError, free_udp_ports
from tests.sitl_fake.mavclient import MavClient


@pytest.mark.parametrize("kwargs", [
    {"n": 0},
    {"n": 2, "starts_ned": [(0.0, 0.0)]},
    {"n": 1, "faults": {1: FaultConfig()}},
    {"n": 1, "speedup": 0.0},
    {"n": 1, "autopilot": "inav"},
    {"n": 1, "home": (95.0, 0.0, 0.0)},
    {"n": 1, "base_port": 70000},
    {"n": 2, "ports": [20000, 20000]},
    {"n": 2, "ports": [20000]},
    {"n": 1, "ports": [70000]},
    {"n": 2, "system_ids": [3, 3]},
    {"n": 1, "system_ids": [255]},
])
def test_bad_arguments_raise_config_error(kwargs: dict[str, object]) -> None:
    kwargs.setdefault("base_port", 20000)
    with pytest.raises(SitlConfigError):
        FakeSwarm(**kwargs)  # type: ignore[arg-type]


def test_free_udp_ports_are_consecutive_and_bindable() -> None:
    ports = free_udp_ports(5)
    assert ports == list(range(ports[0], ports[0] + 5))
    socks = []
    try:
        for p in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", p))
    finally:
        for s in socks:
            s.close()


def test_taken_port_is_a_clear_runtime_error() -> None:
    ports = free_udp_ports(2)
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", ports[1]))
    try:
        swarm = FakeSwarm(n=2, base_port=ports[0])
        with pytest.raises(SitlRuntimeError, match=str(ports[1])):
            swarm.start()
        assert not swarm.running
    finally:
        blocker.close()


def test_given_ports_and_system_ids_are_the_ones_served() -> None:
    """Vehicle k listens on ports[k] and speaks as system_ids[k] (swarm sitl --mission)."""
    ports = free_udp_ports(3)
    with FakeSwarm(n=2, ports=[ports[2], ports[0]], system_ids=[9, 4], speedup=4.0) as swarm:
        assert [swarm.truth(i).system_id for i in range(2)] == [9, 4]
        for port, sysid in ((ports[2], 9), (ports[0], 4)):
            with MavClient(port) as client:
                client.heartbeat()
                assert client.heartbeat_of(sysid) is not None
