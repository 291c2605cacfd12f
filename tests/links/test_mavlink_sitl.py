"""Integration: MavlinkVehicleLink flying sitl_fake vehicles over real UDP on 127.0.0.1."""

from __future__ import annotations

import os

import pytest

from links.errors import CommandTimeout, LinkNotReady
from links.mavlink import LinkConfig, MavlinkConnection
from planner.types import Setpoint
from sitl_fake import FakeSwarm, FaultConfig, free_udp_ports
from tests.polling import wait_until

_wait = wait_until


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_fly_takeoff_velocity_land(flavour: str) -> None:
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], autopilot=flavour, speedup=4.0, seed=1) as swarm, \
            MavlinkConnection.open(f"udpout:127.0.0.1:{ports[0]}") as conn:
        link = conn.vehicle(1)
        link.wait_ready(15.0)
        assert link.flavour == flavour
        link.arm()
        assert swarm.truth(0).armed
        link.takeoff(3.0, timeout_s=30.0)
        assert -swarm.truth(0).position_ned_m[2] > 2.5
        link.start_offboard()
        assert link.mode == ("OFFBOARD" if flavour == "px4" else "GUIDED")
        assert swarm.truth(0).mode == link.mode
        start = swarm.truth(0)
        link.stream(Setpoint(time_s=0.0, velocity_ned_m_s=(2.0, 0.0, 0.0)))
        assert swarm.wait_sim_time(start.time_s + 3.0, timeout_s=30.0)
        moved = swarm.truth(0)
        link.stream(Setpoint(time_s=0.0, velocity_ned_m_s=(0.0, 0.0, 0.0)))
        dt_s = moved.time_s - start.time_s
        north_m = moved.position_ned_m[0] - start.position_ned_m[0]
        east_m = moved.position_ned_m[1] - start.position_ned_m[1]
        # 2 m/s north: never more than commanded, less only by the acceleration ramp
        assert dt_s >= 3.0
        assert 2.0 * dt_s - 2.0 < north_m <= 2.0 * dt_s + 0.2, (north_m, dt_s)
        assert moved.velocity_ned_m_s[0] == pytest.approx(2.0, abs=0.3)
        assert abs(east_m) < 0.5
        # the link's telemetry agrees with ground truth (noise is centimetres)
        seen = link.telemetry()
        assert _wait(lambda: abs(link.telemetry().position_ned_m[0]
                                 - swarm.truth(0).position_ned_m[0]) < 0.5, 5.0), seen
        stats = link.stream_stats()
        assert stats["sent"] > 10 and stats["send_errors"] == 0
        link.land()
        assert link.mode == "LAND"
        link.wait_landed(60.0)
        assert swarm.truth(0).landed
        assert _wait(lambda: not swarm.truth(0).armed, 30.0)  # auto-disarm after touchdown


def test_presence_lost_during_a_link_cut_and_found_after() -> None:
    """The cut is scheduled once the link is up, on the vehicle's simulated clock (so
    however long the set-up took, it comes after it): presence is lost during the cut,
    never before it begins, and found again only once it has ended (simulated time
    read when each presence event is raised, so never earlier than the event)."""
    ports = free_udp_ports(1)
    events: list[tuple[bool, float]] = []
    config = LinkConfig(presence_timeout_s=1.0)
    with FakeSwarm(n=1, base_port=ports[0], autopilot="px4", speedup=1.0) as swarm, \
            MavlinkConnection.open(f"udpout:127.0.0.1:{ports[0]}") as conn:
        link = conn.vehicle(1, config=config)
        link.add_presence_listener(
            lambda _l, present: events.append((present, swarm.sim_time_s)))
        link.wait_ready(15.0)
        cut_from_s = swarm.sim_time_s + 0.5
        cut_until_s = cut_from_s + 3.0
        swarm.vehicles[0].fault.config = FaultConfig(cut=(cut_from_s, cut_until_s))
        assert _wait(lambda: not link.present, 10.0)
        assert _wait(lambda: link.present, 10.0)
        assert [present for present, _ in events[:3]] == [True, False, True]
        (_, found_s), (_, lost_s), (_, back_s) = events[:3]
        assert found_s < cut_from_s <= lost_s <= back_s and cut_until_s <= back_s
        assert link.presence_lost_count == 1
        counters = swarm.counters(0)
        assert counters["cut_in"] > 0 and counters["cut_out"] > 0
        link.arm()  # the link works again after the cut
        assert swarm.truth(0).armed


def test_one_connection_serves_several_vehicles() -> None:
    with MavlinkConnection.open("udpin:127.0.0.1:0") as conn:
        addr = conn.local_address
        assert addr is not None
        ports = free_udp_ports(3)
        with FakeSwarm(n=3, base_port=ports[0], autopilot="ardupilot", outs=[addr]) as swarm:
            links = [conn.vehicle(sysid) for sysid in (1, 2, 3)]
            for link in links:
                link.wait_ready(15.0)
            assert [swarm.truth(i).position_ned_m[1] for i in range(3)] == pytest.approx(
                [link.telemetry().position_ned_m[1] for link in links], abs=0.2)
            links[1].arm()
            assert [swarm.truth(i).armed for i in range(3)] == [False, True, False]
            assert links[1].mode == "GUIDED" and links[0].mode == "STABILIZE"


def test_muted_vehicle_times_out() -> None:
    ports = free_udp_ports(1)
    faults = {0: FaultConfig(mute_commands=True)}
    config = LinkConfig(command_timeout_s=0.3, command_retries=1, require_prearm_healthy=True)
    with FakeSwarm(n=1, base_port=ports[0], autopilot="px4", faults=faults) as swarm, \
            MavlinkConnection.open(f"udpout:127.0.0.1:{ports[0]}") as conn:
        link = conn.vehicle(1, config=config)
        link.wait_ready(15.0)  # interval requests time out, default streams still flow
        with pytest.raises(CommandTimeout):
            link.arm()
        assert not swarm.truth(0).armed
        assert swarm.counters(0)["muted_commands"] >= 2 + 5 * 2


def test_signed_vehicles_need_the_right_key() -> None:
    key = os.urandom(32)
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], autopilot="px4", signing_key=key) as swarm:
        url = f"udpout:127.0.0.1:{ports[0]}"
        with MavlinkConnection.open(url, signing_key=key) as conn:
            link = conn.vehicle(1)
            link.wait_ready(15.0)
            link.arm()
            assert swarm.truth(0).armed
        # a vehicle with a key answers signed peers only: a wrong key or none hears nothing
        with MavlinkConnection.open(url, signing_key=bytes(range(32))) as conn:
            with pytest.raises(LinkNotReady, match="signing key"):
                conn.vehicle(1).wait_ready(3.0)
            assert conn.counters["packets_received"] == 0
        with MavlinkConnection.open(url) as conn:
            with pytest.raises(LinkNotReady, match="answers only signed peers"):
                conn.vehicle(1).wait_ready(3.0)
            assert conn.counters["packets_received"] == 0
        assert swarm.counters(0)["rejected_unsigned"] > 0


def test_commands_get_through_a_lossy_link_by_retrying() -> None:
    ports = free_udp_ports(1)
    faults = {0: FaultConfig(loss_in=0.2, loss_out=0.2, latency_s=0.05)}
    # 9 attempts: a round trip fails with p = 0.36, all nine with p < 1e-4
    config = LinkConfig(command_retries=8, command_timeout_s=0.5)
    with FakeSwarm(n=1, base_port=ports[0], autopilot="ardupilot", speedup=2.0,
                   faults=faults, seed=3) as swarm, \
            MavlinkConnection.open(f"udpout:127.0.0.1:{ports[0]}") as conn:
        link = conn.vehicle(1, config=config)
        link.wait_ready(30.0)
        link.arm()
        link.takeoff(2.0, timeout_s=30.0)
        assert swarm.truth(0).armed and -swarm.truth(0).position_ned_m[2] > 1.5
        link.land()
        assert swarm.truth(0).mode == "LAND"
        counters = swarm.counters(0)
        assert counters["dropped_in"] > 0 and counters["dropped_out"] > 0
