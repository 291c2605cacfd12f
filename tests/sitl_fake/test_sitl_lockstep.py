"""sitl_fake's lockstep clock: time moves only while the GCS waits, after both sides have
read each other's datagrams; every wait ends in bounded real time. Real UDP MAVLink."""

from __future__ import annotations

import threading
import time

import pytest

from links.errors import LinkError
from links.mavlink import MavlinkConnection
from planner.types import Setpoint
from sitl_fake import FakeSwarm, free_udp_ports
from sitl_fake.lockstep import LockstepError

DT_S = 0.02  # sitl_fake's default 50 Hz physics


def test_time_stands_still_while_a_participant_is_busy() -> None:
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], lockstep=True) as swarm:
        clock = swarm.clock
        assert clock is not None
        with clock.participant():
            t0 = clock.now()
            time.sleep(0.3)  # busy, not waiting on the clock: no step may be taken
            assert clock.now() == t0 == swarm.sim_time_s
            clock.sleep(0.1)
            # woken at the first step at or after 0.1 s: 5 steps of 20 ms exactly
            assert clock.now() == pytest.approx(t0 + 0.1, abs=1e-9)
            assert swarm.ticks == round((t0 + 0.1) / DT_S)
            clock.sleep(0.05)  # not a multiple of the step: the next step after it
            assert clock.now() == pytest.approx(t0 + 0.16, abs=1e-9)


def test_a_sleeper_raises_at_once_when_the_simulation_stops() -> None:
    ports = free_udp_ports(1)
    swarm = FakeSwarm(n=1, base_port=ports[0], lockstep=True)
    swarm.start()
    clock = swarm.clock
    assert clock is not None
    caught: list[BaseException] = []

    def sleeper() -> None:
        try:
            clock.sleep(1e9)
        except BaseException as exc:
            caught.append(exc)

    th = threading.Thread(target=sleeper)
    th.start()
    assert swarm.wait_sim_time(1.0, timeout_s=30.0)  # it does step for the sleeper
    swarm.close()
    th.join(timeout=5.0)  # far less than the 30 s stall timeout
    assert not th.is_alive()
    assert len(caught) == 1 and isinstance(caught[0], LockstepError)
    assert "stopped" in str(caught[0])


def test_a_participant_that_never_waits_stops_the_simulation_with_a_clear_error() -> None:
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], lockstep=True) as swarm:
        clock = swarm.clock
        assert clock is not None
        clock.stall_timeout_s = 0.5
        clock.error_type = LinkError  # what the GCS's waits raise
        share = clock.participant()  # busy from here on, and never waits
        deadline = time.monotonic() + 10.0
        while swarm.running and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not swarm.running
        assert isinstance(swarm.error, LockstepError)
        assert "stayed busy" in str(swarm.error)
        with pytest.raises(LinkError, match="simulation stopped"):
            clock.sleep(0.1)
        share.leave()


def fly_up_and_forward(autopilot: str) -> tuple[float, tuple[float, float, float], int]:
    """Ready, arm, take off to 2 m, 1 s north at 1 m/s, all over real UDP on the lockstep
    clock; the simulated time this took, the true position then, the setpoints sent."""
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], autopilot=autopilot, lockstep=True) as swarm:
        clock = swarm.clock
        assert clock is not None
        with MavlinkConnection.open(f"udpout:127.0.0.1:{ports[0]}", clock=clock) as conn, \
                clock.participant():
            link = conn.vehicle(1)
            link.wait_ready(15.0)
            link.arm()
            link.takeoff(2.0, timeout_s=30.0)
            link.start_offboard()
            link.stream(Setpoint(time_s=clock.now(), velocity_ned_m_s=(1.0, 0.0, 0.0)))
            for _ in range(20):
                clock.sleep(0.05)
                # the simulation stepped only after reading all the GCS had sent
                assert swarm.counters(0)["rx_datagrams"] == conn.counters["packets_sent"]
            truth = swarm.truth(0)
            return clock.now(), truth.position_ned_m, link.streamer.sent


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_command_exchange_and_flight_repeat_exactly(autopilot: str) -> None:
    """COMMAND_LONG/ACK round trips, mode changes and a setpoint stream: two sessions
    end at the same simulated time, in the same place, having sent the same setpoints."""
    first = fly_up_and_forward(autopilot)
    second = fly_up_and_forward(autopilot)
    assert first == second
    t_s, (north_m, _east_m, down_m), _sent = first
    assert -down_m > 1.5 and 0.3 < north_m < 1.2
    assert t_s > 1.0
