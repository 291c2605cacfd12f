"""Attacks on a vehicle link over UDP on 127.0.0.1: a forger using the vehicle's system id and
a replayer of the vehicle's own signed datagrams, both from their own port.

Neither may receive a datagram of the vehicle's traffic, and every setpoint the GCS streams
during the attack must reach the vehicle (counted, not timed). A forged NaN position never
reaches ``telemetry()``.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Callable, Iterable

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2

from links.errors import CommandTimeout, GcsConflict
from links.mavlink import LinkConfig, MavlinkConnection, MavlinkVehicleLink
from planner.types import Setpoint
from sitl_fake import FakeSwarm, free_udp_ports
from tests.links.test_mavlink_peer import PX4_POSCTL, ScriptedPeer, px4, wait_until

KEY = bytes(range(32))
CONFIG = LinkConfig(command_timeout_s=0.3, command_retries=2, setpoint_stale_s=None)
ATTACK_ROUNDS = 100  # x 10 ms; the streamer sends ~20 setpoints/s meanwhile


class Attacker:
    """A process on loopback with its own UDP port: sends to the GCS, counts what it gets."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.received = 0

    def __enter__(self) -> Attacker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.sock.close()

    def drain(self) -> None:
        while True:
            try:
                self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                return
            self.received += 1

    def attack(self, to: tuple[str, int], datagrams: Callable[[], Iterable[bytes]],
               during: Callable[[], None] = lambda: None) -> None:
        """``ATTACK_ROUNDS`` rounds of sending ``datagrams()`` to ``to``, then draining."""
        for _ in range(ATTACK_ROUNDS):
            for data in datagrams():
                self.sock.sendto(data, to)
            during()
            self.drain()  # waits up to 10 ms


def forged_vehicle_packets(sysid: int = 1) -> Callable[[], list[bytes]]:
    """Unsigned HEARTBEAT, NaN LOCAL_POSITION_NED and ATTITUDE claiming to be ``sysid``."""
    mav = m2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    nan = math.nan

    def packets() -> list[bytes]:
        msgs = [
            m2.MAVLink_heartbeat_message(m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_PX4,
                                         m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_POSCTL,
                                         m2.MAV_STATE_STANDBY, 3),
            m2.MAVLink_local_position_ned_message(0, nan, nan, nan, nan, 0.0, 0.0),
            m2.MAVLink_attitude_message(0, 0.0, 0.0, nan, 0.0, 0.0, nan),
        ]
        out = []
        for msg in msgs:
            out.append(msg.pack(mav))
            mav.seq = (mav.seq + 1) % 256
        return out

    return packets


def _setpoints_at(peer: ScriptedPeer) -> int:
    return len(peer.messages("SET_POSITION_TARGET_LOCAL_NED"))


def _stream_through(link: MavlinkVehicleLink, attack: Callable[[], None]) -> int:
    """Stream a velocity during ``attack()``, then stop; the number of setpoints sent."""
    link.stream(Setpoint(time_s=0.0, velocity_ned_m_s=(0.375, 0.0, 0.0)))
    attack()
    link.stop_streaming()
    return link.streamer.sent


def test_udpout_binds_loopback_for_a_loopback_target() -> None:
    with ScriptedPeer([px4(1)]) as peer, MavlinkConnection.open(peer.url) as conn:
        addr = conn.local_address
        assert addr is not None and addr[0] == "127.0.0.1"


def test_forger_with_the_vehicles_sysid_gets_nothing_and_setpoints_keep_flowing() -> None:
    with ScriptedPeer([px4(1)]) as peer, MavlinkConnection.open(peer.url) as conn, \
            Attacker() as attacker:
        link = conn.vehicle(1, config=CONFIG)
        link.wait_ready(10.0)
        gcs = conn.local_address
        assert gcs is not None
        sent = _stream_through(link, lambda: attacker.attack(gcs, forged_vehicle_packets(1)))
        assert sent >= 20
        assert wait_until(lambda: _setpoints_at(peer) >= link.streamer.sent, 3.0)
        assert _setpoints_at(peer) == link.streamer.sent  # every one reached the vehicle
        assert attacker.received == 0
        assert conn.counters["foreign_source"] >= ATTACK_ROUNDS  # the attack did arrive
        state = link.telemetry()
        assert state.position_ned_m == pytest.approx((1.0, 2.0, 0.0))
        assert all(math.isfinite(v) for v in (*state.position_ned_m, state.yaw_rad,
                                              state.yaw_rate_rad_s))
        assert link.present


def test_replayer_of_the_vehicles_signed_datagrams_gets_nothing() -> None:
    with ScriptedPeer([px4(1)], signing_key=KEY) as peer, \
            MavlinkConnection.open(peer.url, signing_key=KEY) as conn, Attacker() as attacker:
        link = conn.vehicle(1, config=CONFIG)
        link.wait_ready(10.0)
        gcs = conn.local_address
        assert gcs is not None
        assert wait_until(lambda: len(peer.sent_datagrams) >= 40, 5.0)
        captured = list(peer.sent_datagrams)  # an eavesdropper's copy of the signed traffic
        rounds = iter(range(10**6))

        def replay() -> list[bytes]:
            k = next(rounds)
            return captured[(5 * k) % len(captured):][:5]

        sent = _stream_through(link, lambda: attacker.attack(gcs, replay))
        assert sent >= 20
        assert wait_until(lambda: _setpoints_at(peer) >= link.streamer.sent, 3.0)
        assert _setpoints_at(peer) == link.streamer.sent
        assert attacker.received == 0
        assert conn.counters["foreign_source"] >= ATTACK_ROUNDS
        assert link.present


def test_replay_from_the_vehicles_own_address_is_rejected_by_timestamp() -> None:
    with ScriptedPeer([px4(1)], signing_key=KEY) as peer, \
            MavlinkConnection.open(peer.url, signing_key=KEY) as conn:
        link = conn.vehicle(1, config=CONFIG)
        link.wait_ready(10.0)
        old = list(peer.sent_datagrams)[:10]
        for data in old:
            peer.send_raw(data)
        assert wait_until(lambda: conn.counters["replayed"] >= len(old), 3.0)
        assert conn.counters["foreign_source"] == 0


def test_udpin_locks_each_vehicles_first_peer() -> None:
    with MavlinkConnection.open("udpin:127.0.0.1:0") as conn, Attacker() as attacker:
        gcs = conn.local_address
        assert gcs is not None
        ports = free_udp_ports(1)
        with FakeSwarm(n=1, base_port=ports[0], autopilot="px4", outs=[gcs]) as swarm:
            link = conn.vehicle(1, config=CONFIG)
            link.wait_ready(15.0)
            before = swarm.counters(0)["setpoints"]
            sent = _stream_through(link, lambda: attacker.attack(gcs, forged_vehicle_packets(1)))
            assert sent >= 20

            def received() -> int:
                return swarm.counters(0)["setpoints"] - before

            assert wait_until(lambda: received() >= link.streamer.sent, 3.0)
            assert received() == link.streamer.sent
            assert attacker.received == 0
            assert conn.counters["foreign_source"] >= ATTACK_ROUNDS
            assert all(math.isfinite(v) for v in link.telemetry().position_ned_m)


def test_non_finite_telemetry_is_dropped_and_counted() -> None:
    vehicle = px4(1)
    with ScriptedPeer([vehicle]) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=CONFIG)
        link.wait_ready(10.0)
        vehicle.position_ned_m = (math.nan, math.inf, 0.0)
        vehicle.yaw_rad = math.nan
        assert wait_until(lambda: link.non_finite_samples >= 10, 3.0)
        state = link.telemetry()
        assert state.position_ned_m == pytest.approx((1.0, 2.0, 0.0))  # the last good sample
        assert state.yaw_rad == pytest.approx(0.25)
        assert link.stream_stats()["non_finite_telemetry"] >= 10
        assert conn.counters["non_finite_telemetry"] >= 10


def test_a_second_gcs_commanding_the_vehicle_is_named_on_both(
        caplog: pytest.LogCaptureFixture) -> None:
    ports = free_udp_ports(1)
    url = f"udpout:127.0.0.1:{ports[0]}"
    with FakeSwarm(n=1, base_port=ports[0], autopilot="px4") as swarm, \
            MavlinkConnection.open(url) as first, MavlinkConnection.open(url) as second:
        a = first.vehicle(1, config=CONFIG)
        b = second.vehicle(1, config=CONFIG)
        addr_a, addr_b = first.local_address, second.local_address
        assert addr_a is not None and addr_b is not None
        a.wait_ready(15.0)  # commands (message intervals) from the first GCS
        # ... then from the second, while the first is connected: the vehicle names each to
        # the other before it answers, so the second GCS's next command is refused already
        with pytest.raises(GcsConflict, match=f"address 127.0.0.1:{addr_a[1]}"):
            b.wait_ready(15.0)
        assert wait_until(lambda: a.other_gcs is not None, 5.0)
        assert a.other_gcs is not None and b.other_gcs is not None
        assert (a.other_gcs.system_id, a.other_gcs.component_id) == (255, 190)
        assert a.other_gcs.address == f"127.0.0.1:{addr_b[1]}"
        assert b.other_gcs.address == f"127.0.0.1:{addr_a[1]}"
        with pytest.raises(GcsConflict, match=f"address 127.0.0.1:{addr_b[1]}"):
            a.arm()
        assert not swarm.truth(0).armed
        lines = [r.getMessage() for r in caplog.records
                 if r.levelname == "ERROR" and "another GCS" in r.getMessage()]
        assert len([t for t in lines if f"127.0.0.1:{addr_b[1]}" in t]) == 1
        assert len([t for t in lines if f"127.0.0.1:{addr_a[1]}" in t]) == 1


def test_udpin_with_a_key_locks_only_on_a_signed_packet() -> None:
    with MavlinkConnection.open("udpin:127.0.0.1:0", signing_key=KEY) as conn, \
            Attacker() as attacker:
        gcs = conn.local_address
        assert gcs is not None
        link = conn.vehicle(1, config=CONFIG)
        forged = forged_vehicle_packets(1)
        # the forger is first on the port, before the vehicle exists
        for _ in range(20):
            for data in forged():
                attacker.sock.sendto(data, gcs)
        assert wait_until(lambda: conn.counters["bad_signature"] >= 60, 3.0)
        ports = free_udp_ports(1)
        with FakeSwarm(n=1, base_port=ports[0], autopilot="px4", outs=[gcs],
                       signing_key=KEY) as swarm:
            link.wait_ready(15.0)
            sent = _stream_through(link, lambda: attacker.attack(gcs, forged))
            assert sent >= 20

            def received() -> int:  # since the vehicle started: all of them this stream's
                return swarm.counters(0)["setpoints"]

            assert wait_until(lambda: received() >= link.streamer.sent, 3.0)
            assert received() == link.streamer.sent
        assert attacker.received == 0
        assert conn.counters["bad_signature"] >= 60 + ATTACK_ROUNDS * 3


@pytest.mark.parametrize(("ack_target", "other"), [(254, True), (1, False)])
def test_acks_to_another_gcs_name_it_but_not_acks_to_the_vehicles_own_components(
        ack_target: int, other: bool, caplog: pytest.LogCaptureFixture) -> None:
    with ScriptedPeer([px4(1)], ack_target_system=ack_target) as peer, \
            MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=CONFIG)
        assert wait_until(lambda: link.present, 5.0)
        with pytest.raises(CommandTimeout):  # the ACK is not ours
            link.set_armed(True)
        if not other:
            assert link.other_gcs is None
            return
        assert link.other_gcs is not None and link.other_gcs.system_id == 254
        with pytest.raises(GcsConflict, match="system 254"):
            link.set_armed(True)
        lines = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
        assert len([t for t in lines if "another GCS (system 254" in t]) == 1
