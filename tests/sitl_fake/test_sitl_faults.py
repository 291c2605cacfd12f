"""Fault injection measured over real UDP: loss each way, latency, a link cut, muted commands."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake import FakeSwarm, FaultConfig, SitlConfigError, free_udp_ports
from sitl_fake.faults import FaultLink
from tests.polling import wait_until
from tests.sitl_fake.mavclient import MavClient

M = mavlink2


def _swarm(n: int, faults: dict[int, FaultConfig], speedup: float = 2.0) -> FakeSwarm:
    ports = free_udp_ports(n)
    return FakeSwarm(n=n, base_port=ports[0], autopilot="px4", speedup=speedup, faults=faults,
                     seed=7)


def test_fault_config_is_validated() -> None:
    with pytest.raises(SitlConfigError):
        FaultConfig(loss_in=1.5)
    with pytest.raises(SitlConfigError):
        FaultConfig(latency_s=-1.0)
    with pytest.raises(SitlConfigError):
        FaultConfig(cut=(5.0, 2.0))


def test_loss_draws_are_deterministic_per_seed_and_vehicle() -> None:
    cfg = FaultConfig(loss_out=0.5)
    addr = ("127.0.0.1", 1)

    def fates(seed: int, index: int) -> list[str]:
        link = FaultLink(cfg, seed, index)
        return [link.outbound(0.0, b"x", addr) for _ in range(200)]

    assert fates(3, 0) == fates(3, 0)
    assert fates(3, 0) != fates(4, 0)
    assert fates(3, 0) != fates(3, 1)
    lost = fates(3, 0).count("lost")
    assert 70 <= lost <= 130


def test_outbound_loss_is_measured() -> None:
    with _swarm(2, {0: FaultConfig(loss_out=0.3)}, speedup=4.0) as sw, \
            MavClient(sw.ports[0]) as c0, MavClient(sw.ports[1]) as c1:
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            c0.heartbeat()
            c1.heartbeat()
            c0.poll(0.05)
            c1.poll(0.05)
        k0, k1 = sw.counters(0), sw.counters(1)
        loss = k0["dropped_out"] / (k0["dropped_out"] + k0["tx_packets"])
        assert 0.2 <= loss <= 0.4
        assert k1["dropped_out"] == 0  # the other vehicle's link is clean
        # what the client got matches what was actually sent (nothing else lost on loopback)
        assert c0.raw_count <= k0["tx_packets"]
        assert c0.raw_count >= 0.9 * k0["tx_packets"] - 20


def test_inbound_loss_is_measured() -> None:
    with _swarm(1, {0: FaultConfig(loss_in=0.5)}, speedup=2.0) as sw, MavClient(sw.ports[0]) as c:
        # heartbeats until the vehicle knows us (some of them are lost too)
        assert c.recv_match("HEARTBEAT", 5.0) is not None
        pongs = set()
        for seq in range(200):
            c.send(c.mav.ping_encode(1000 + seq, seq, 0, 0))
            for m in c.poll(0.005):
                if m.get_type() == "PING":
                    pongs.add(m.seq)
        for m in c.poll(0.5):
            if m.get_type() == "PING":
                pongs.add(m.seq)
        assert 60 <= len(pongs) <= 140
        assert sw.counters(0)["dropped_in"] >= 60


def test_latency_delays_both_directions() -> None:
    """TIMESYNC round trips timed on the simulated clock: the vehicle stamps the request
    with its time when it handles it (tc1), the test reads the clock before sending and
    after the answer arrives. The slow link handles the request no earlier than
    latency_s after it was sent and its answer arrives no earlier than latency_s after
    that; the clean link has handled its request before the slow one handles its own."""
    latency_s = 1.0
    with _swarm(2, {0: FaultConfig(latency_s=latency_s)}, speedup=1.0) as sw, \
            MavClient(sw.ports[0]) as slow, MavClient(sw.ports[1]) as fast:
        for c in (slow, fast):
            assert c.recv_match("HEARTBEAT", 5.0) is not None  # they know us now
        sent_ns = int(sw.sim_time_s * 1e9)
        fast.send(fast.mav.timesync_encode(0, sent_ns))
        slow.send(slow.mav.timesync_encode(0, sent_ns))

        def answer(c: MavClient) -> tuple[int, float]:
            m = c.recv_match("TIMESYNC", 10.0, keepalive=False,
                             cond=lambda m: m.ts1 == sent_ns and m.tc1 != 0)
            assert m is not None
            return int(m.tc1), sw.sim_time_s

        handled_fast_ns, _ = answer(fast)
        handled_slow_ns, arrived_slow_s = answer(slow)
        assert handled_slow_ns - sent_ns >= latency_s * 1e9  # inbound delay
        # outbound delay (the clock the test reads moves at the end of the physics tick
        # in which the answer went out, so it may show one tick less)
        assert arrived_slow_s - handled_slow_ns / 1e9 >= latency_s - sw.dt_s - 1e-6
        assert handled_fast_ns < handled_slow_ns
        assert sw.counters(0)["dropped_in"] == 0 and sw.counters(1)["dropped_in"] == 0


def test_link_cut_drops_everything_then_recovers() -> None:
    cut = FaultConfig(cut=(2.0, 4.0))
    with _swarm(1, {0: cut}, speedup=2.0) as sw, MavClient(sw.ports[0]) as c:
        stamps: list[int] = []
        end = time.monotonic() + 10.0
        while time.monotonic() < end and sw.sim_time_s < 6.0:
            c.heartbeat()
            stamps += [m.time_boot_ms for m in c.poll(0.1) if m.get_type() == "ATTITUDE"]
        assert sw.sim_time_s >= 6.0
        before = [t for t in stamps if t < 2000]
        during = [t for t in stamps if 2000 <= t < 4000]
        after = [t for t in stamps if t >= 4000]
        assert before and after and not during
        k = sw.counters(0)
        assert k["cut_out"] > 0 and k["cut_in"] > 0
        # commands work again after the cut
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED


def test_muted_vehicle_streams_but_ignores_commands() -> None:
    with _swarm(2, {1: FaultConfig(mute_commands=True)}) as sw, MavClient(sw.ports[1]) as c:
        assert c.heartbeat_of(2) is not None
        assert c.command(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=1.5) is None
        assert not sw.truth(1).armed
        assert c.recv_match("LOCAL_POSITION_NED", 3.0) is not None
        assert sw.counters(1)["muted_commands"] >= 1
        assert wait_until(lambda: sw.counters(1)["tx_packets"] > 10, 3.0)
