"""MavlinkConnection / MavlinkVehicleLink against a scripted pymavlink vehicle on 127.0.0.1."""

from __future__ import annotations

import math
import os
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2

from links.errors import (
    CommandRejected,
    CommandTimeout,
    CommandUnsupported,
    LinkLost,
    LinkNotReady,
    SigningError,
)
from links.mavlink import (
    TYPE_MASK_VELOCITY,
    TYPE_MASK_VELOCITY_YAW,
    TYPE_MASK_VELOCITY_YAW_RATE,
    LinkConfig,
    MavlinkConnection,
)
from planner.errors import ConfigError
from planner.types import Setpoint
from tests.links.test_mavlink_peer import (
    COPTER_GUIDED,
    HOME_AMSL_M,
    PX4_OFFBOARD,
    PeerVehicle,
    ScriptedPeer,
    ardupilot,
    px4,
    wait_until,
)

FAST = LinkConfig(command_timeout_s=0.3, command_retries=2, presence_timeout_s=1.0)


def test_type_masks_ignore_exactly_the_unused_fields() -> None:
    # bits: 1,2,4 position; 8,16,32 velocity; 64,128,256 accel; 1024 yaw; 2048 yaw rate
    assert TYPE_MASK_VELOCITY == 3527
    assert TYPE_MASK_VELOCITY_YAW == 2503
    assert TYPE_MASK_VELOCITY_YAW_RATE == 1479
    for mask in (TYPE_MASK_VELOCITY, TYPE_MASK_VELOCITY_YAW, TYPE_MASK_VELOCITY_YAW_RATE):
        assert mask & (8 | 16 | 32) == 0  # velocity used
        assert mask & 7 == 7 and mask & 448 == 448  # position and acceleration ignored
    assert TYPE_MASK_VELOCITY_YAW_RATE & 2048 == 0 and TYPE_MASK_VELOCITY_YAW_RATE & 1024
    assert TYPE_MASK_VELOCITY_YAW & 1024 == 0 and TYPE_MASK_VELOCITY_YAW & 2048


@pytest.mark.parametrize("kwargs", [
    {"setpoint_rate_hz": 0.0}, {"command_retries": -1}, {"presence_timeout_s": float("nan")},
    {"target_component": 300}, {"offboard_warmup_s": -1.0},
])
def test_link_config_rejects_bad_values(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        LinkConfig(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("url", ["udpout:127.0.0.1", "carrier-pigeon:1:2", "tcp:host:port"])
def test_bad_urls_raise_config_error(url: str) -> None:
    with pytest.raises(ConfigError):
        MavlinkConnection.open(url)


def test_wait_ready_detects_px4_requests_intervals_and_decodes_telemetry() -> None:
    with ScriptedPeer([px4(1)]) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=LinkConfig(telemetry_rate_hz=25.0))
        link.wait_ready(10.0)
        assert link.flavour == "px4" and link.present
        assert link.mode == "POSCTL"
        state = link.telemetry()
        assert state.vehicle_id == 1
        assert state.position_ned_m == pytest.approx((1.0, 2.0, 0.0))
        assert state.yaw_rad == pytest.approx(0.25)
        assert state.armed is False and state.landed is True
        assert state.battery_remaining == pytest.approx(0.77)
        intervals = {int(c.param1): c.param2
                     for c in peer.commands(m2.MAV_CMD_SET_MESSAGE_INTERVAL)}
        assert intervals[m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == pytest.approx(40_000)
        assert intervals[m2.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(40_000)
        assert intervals[m2.MAVLINK_MSG_ID_HEARTBEAT] == pytest.approx(250_000)
        assert wait_until(lambda: len(peer.messages("HEARTBEAT")) >= 1)
        hb = peer.messages("HEARTBEAT")[0]
        assert hb.type == m2.MAV_TYPE_GCS
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (255, 190)


def test_wait_ready_fails_clearly_without_a_vehicle() -> None:
    with ScriptedPeer([px4(1)]) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(9)  # nobody answers as system 9
        with pytest.raises(LinkNotReady, match="no heartbeat"):
            link.wait_ready(0.5)


def test_unsupported_autopilot_is_refused_clearly() -> None:
    generic = PeerVehicle(sysid=1, autopilot=m2.MAV_AUTOPILOT_GENERIC, custom_mode=0)
    with ScriptedPeer([generic]) as peer, MavlinkConnection.open(peer.url) as conn, \
            conn.vehicle(1) as link:
        with pytest.raises(LinkNotReady, match="autopilot type 0 not supported"):
            link.wait_ready(5.0)


def test_wait_ready_waits_for_prearm_health() -> None:
    vehicle = px4(1)
    vehicle.healthy = False
    with ScriptedPeer([vehicle]) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=FAST)
        with pytest.raises(LinkNotReady, match="pre-arm"):
            link.wait_ready(1.5)
        vehicle.healthy = True
        link.wait_ready(5.0)
        assert link.prearm_healthy


def test_arm_waits_for_ack_and_heartbeat() -> None:
    with ScriptedPeer([px4(1)]) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=FAST)
        link.wait_ready(10.0)
        link.arm()
        assert peer.vehicle(1).armed and link.armed
        link.disarm()
        assert not peer.vehicle(1).armed and not link.armed


def test_retry_increments_confirmation_until_acked() -> None:
    script = {m2.MAV_CMD_COMPONENT_ARM_DISARM: "ignore:2"}
    with ScriptedPeer([px4(1)], script=script) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=FAST)
        link.wait_ready(10.0)
        link.arm()
        sent = peer.commands(m2.MAV_CMD_COMPONENT_ARM_DISARM)
        assert [c.confirmation for c in sent] == [0, 1, 2]
        assert link.armed


def test_timeout_after_all_retries() -> None:
    script = {m2.MAV_CMD_COMPONENT_ARM_DISARM: "ignore"}
    with ScriptedPeer([px4(1)], script=script) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=FAST)
        link.wait_ready(10.0)
        with pytest.raises(CommandTimeout) as err:
            link.arm()
        assert err.value.command == m2.MAV_CMD_COMPONENT_ARM_DISARM and err.value.sysid == 1
        assert "COMPONENT_ARM_DISARM" in str(err.value)
        sent = peer.commands(m2.MAV_CMD_COMPONENT_ARM_DISARM)
        assert [c.confirmation for c in sent] == [0, 1, 2]
        assert not peer.vehicle(1).armed


@pytest.mark.parametrize(("action", "error", "result"), [
    ("reject", CommandRejected, m2.MAV_RESULT_DENIED),
    ("unsupported", CommandUnsupported, m2.MAV_RESULT_UNSUPPORTED),
])
def test_refusals_are_typed(action: str, error: type[CommandRejected], result: int) -> None:
    script = {m2.MAV_CMD_COMPONENT_ARM_DISARM: action}
    with ScriptedPeer([px4(1)], script=script) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=FAST)
        link.wait_ready(10.0)
        with pytest.raises(error) as err:
            link.arm()
        assert err.value.result == result
        assert len(peer.commands(m2.MAV_CMD_COMPONENT_ARM_DISARM)) == 1  # a refusal is final


def test_acks_for_another_gcs_are_ignored() -> None:
    with ScriptedPeer([px4(1)], ack_target_system=77) as peer, \
            MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=LinkConfig(command_timeout_s=0.2, command_retries=1))
        assert wait_until(lambda: link.present, 5.0)
        with pytest.raises(CommandTimeout):
            link.set_armed(True)
        assert conn.counters["foreign_target"] >= 1


def test_presence_lost_and_found() -> None:
    vehicle = px4(1)
    events: list[bool] = []
    config = LinkConfig(presence_timeout_s=0.5, command_timeout_s=0.2, command_retries=0)
    with ScriptedPeer([vehicle]) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=config)
        link.add_presence_listener(lambda _link, present: events.append(present))
        link.wait_ready(10.0)
        vehicle.heartbeats_on = False
        assert wait_until(lambda: not link.present, 5.0)
        assert wait_until(lambda: events == [True, False], 2.0)
        with pytest.raises(LinkLost):
            link.arm()
        vehicle.heartbeats_on = True
        assert wait_until(lambda: link.present, 5.0)
        assert wait_until(lambda: events == [True, False, True], 2.0)
        assert link.presence_lost_count == 1


def test_shared_connection_routes_by_system_id() -> None:
    a, b = px4(1), ardupilot(2)
    b.position_ned_m = (-5.0, 7.0, -3.0)
    with ScriptedPeer([a, b]) as peer, MavlinkConnection.open(peer.url) as conn:
        link_a = conn.vehicle(1, config=FAST)
        link_b = conn.vehicle(2, config=FAST)
        link_a.wait_ready(10.0)
        link_b.wait_ready(10.0)
        assert (link_a.flavour, link_b.flavour) == ("px4", "ardupilot")
        assert link_b.telemetry().position_ned_m == pytest.approx((-5.0, 7.0, -3.0))
        assert link_a.telemetry().position_ned_m == pytest.approx((1.0, 2.0, 0.0))
        link_b.set_armed(True)
        assert b.armed and not a.armed
        assert all(c.target_system == 2 for c in peer.commands(m2.MAV_CMD_COMPONENT_ARM_DISARM))
        with pytest.raises(ConfigError):
            conn.vehicle(2)


def test_streamer_sends_velocity_setpoints_with_the_right_mask() -> None:
    with ScriptedPeer([px4(1), px4(2)]) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=LinkConfig(setpoint_rate_hz=50.0))
        other = conn.vehicle(2, config=LinkConfig(setpoint_rate_hz=50.0))
        link.wait_ready(10.0)
        other.wait_ready(10.0)
        link.stream(Setpoint(time_s=0.0, velocity_ned_m_s=(1.5, -0.5, 0.0)))
        assert wait_until(lambda: len(peer.messages("SET_POSITION_TARGET_LOCAL_NED")) >= 5)
        sp = peer.messages("SET_POSITION_TARGET_LOCAL_NED")[0]
        assert (sp.target_system, sp.target_component) == (1, 1)
        assert sp.coordinate_frame == m2.MAV_FRAME_LOCAL_NED
        assert sp.type_mask == 3527
        assert (sp.vx, sp.vy, sp.vz) == pytest.approx((1.5, -0.5, 0.0))
        link.stream(Setpoint(time_s=0.1, velocity_ned_m_s=(0.0, 1.0, 0.0), yaw_rate_rad_s=0.3))
        assert wait_until(lambda: any(
            m.type_mask == 1479 for m in peer.messages("SET_POSITION_TARGET_LOCAL_NED")))
        latest = [m for m in peer.messages("SET_POSITION_TARGET_LOCAL_NED")
                  if m.type_mask == 1479][0]
        assert latest.yaw_rate == pytest.approx(0.3) and latest.vy == pytest.approx(1.0)
        link.stop_streaming()
        stats = link.stream_stats()
        assert stats["sent"] >= 5 and stats["achieved_rate_hz"] > 0
        # percentiles of measured intervals (not the 0.0 reported when there are none)
        assert stats["intervals"] >= 4
        assert 0.0 <= stats["jitter_p50_s"] <= stats["jitter_p99_s"] <= stats["jitter_max_s"]
        assert math.isfinite(stats["jitter_max_s"])

        def to(sysid: int) -> list[Any]:
            return [m for m in peer.messages("SET_POSITION_TARGET_LOCAL_NED")
                    if m.target_system == sysid]

        # vehicle 2's streamer beats on the same thread and socket: once ten of its
        # setpoints have arrived, vehicle 1's would have been among them had it gone on;
        # at most the one tick in flight at the stop went out after it
        other.stream(Setpoint(time_s=0.0, velocity_ned_m_s=(0.0, 0.0, 0.0)))
        assert wait_until(lambda: len(to(2)) >= 10)
        other.stop_streaming()
        assert link.stream_stats()["sent"] <= stats["sent"] + 1
        assert len(to(1)) <= stats["sent"] + 1


def test_px4_offboard_streams_before_switching_and_takeoff_uses_amsl() -> None:
    with ScriptedPeer([px4(1)]) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1, config=LinkConfig(offboard_warmup_s=0.2))
        link.wait_ready(10.0)
        link.arm()
        link.takeoff(2.5)
        takeoff = peer.commands(m2.MAV_CMD_NAV_TAKEOFF)[-1]
        assert takeoff.param7 == pytest.approx(HOME_AMSL_M + 2.5)
        assert link.telemetry().position_ned_m[2] == pytest.approx(-2.5)
        link.start_offboard()
        assert peer.vehicle(1).custom_mode == PX4_OFFBOARD and link.mode == "OFFBOARD"
        with peer.lock:
            received = list(peer.received)
        switch_t = next(r.time_s for r in received if r.msg.get_type() == "COMMAND_LONG"
                        and r.msg.command == m2.MAV_CMD_DO_SET_MODE)
        before = [r for r in received if r.msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
                  and r.time_s < switch_t]
        assert len(before) >= 3
        link.land()
        assert link.mode == "LAND" and not link.streamer.running


def test_ardupilot_arms_in_guided_and_takes_off_relative() -> None:
    with ScriptedPeer([ardupilot(1)]) as peer, MavlinkConnection.open(peer.url) as conn:
        link = conn.vehicle(1)
        link.wait_ready(10.0)
        assert link.flavour == "ardupilot" and link.mode == "STABILIZE"
        link.arm()
        cmds = [c.command for c in peer.messages("COMMAND_LONG")
                if c.command != m2.MAV_CMD_SET_MESSAGE_INTERVAL]
        assert cmds[:2] == [m2.MAV_CMD_DO_SET_MODE, m2.MAV_CMD_COMPONENT_ARM_DISARM]
        assert peer.vehicle(1).custom_mode == COPTER_GUIDED
        link.takeoff(3.0)
        assert peer.commands(m2.MAV_CMD_NAV_TAKEOFF)[-1].param7 == pytest.approx(3.0)
        link.start_offboard()
        assert link.streamer.running and link.mode == "GUIDED"
        link.rtl()
        assert link.mode == "RTL"


def test_signed_peer_accepts_signed_gcs_and_wrong_key_fails_clearly() -> None:
    key = os.urandom(32)
    with ScriptedPeer([px4(1)], signing_key=key) as peer:
        with MavlinkConnection.open(peer.url, signing_key=key) as conn:
            link = conn.vehicle(1, config=FAST)
            link.wait_ready(10.0)
            link.arm()
            assert peer.vehicle(1).armed
            # every packet we sent carried a signature the peer verified
            assert peer.parser.signing.goodsig_count > 0
        bad_before = peer.bad_signatures
        with MavlinkConnection.open(peer.url, signing_key=bytes(32)) as conn:
            link = conn.vehicle(1, config=FAST)
            with pytest.raises(SigningError, match="signature"):
                link.wait_ready(1.5)
        assert wait_until(lambda: peer.bad_signatures > bad_before)


def test_autopilot_mode_encodings_round_trip() -> None:
    from links.autopilot import ArduPilotAutopilot, Px4Autopilot, autopilot_for

    px4_ap, apm = Px4Autopilot(), ArduPilotAutopilot()
    assert px4_ap.custom_mode("OFFBOARD") == 6 << 16
    assert px4_ap.custom_mode("HOLD") == (4 << 16) | (3 << 24)
    assert px4_ap.set_mode_params("LAND") == (1.0, 4.0, 6.0)
    assert apm.custom_mode("GUIDED") == 4 and apm.set_mode_params("GUIDED") == (1.0, 4.0, 0.0)
    for name in px4_ap.mode_names:
        assert px4_ap.mode_name(1, px4_ap.custom_mode(name)) == name
    for name in apm.mode_names:
        assert apm.mode_name(1, apm.custom_mode(name)) == name
    # a sub mode outside AUTO is noise, not a different mode
    assert px4_ap.mode_name(1, (6 << 16) | (3 << 24)) == "OFFBOARD"
    assert isinstance(autopilot_for(12), Px4Autopilot)
    assert isinstance(autopilot_for(3), ArduPilotAutopilot)
    assert autopilot_for(8) is None


def test_tcp_transport_carries_both_directions() -> None:
    import socket
    import threading

    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(5.0)
    port = server.getsockname()[1]
    got: list[str] = []
    stop = threading.Event()

    def vehicle() -> None:
        conn, _ = server.accept()
        conn.settimeout(0.05)
        mav, parser = m2.MAVLink(None, 4, 1), m2.MAVLink(None, 0, 0)
        while not stop.is_set():
            hb = m2.MAVLink_heartbeat_message(2, m2.MAV_AUTOPILOT_PX4, 1, 3 << 16, 3, 3)
            pos = m2.MAVLink_local_position_ned_message(0, 4.0, 5.0, -6.0, 0, 0, 0)
            # one TCP write holding a packet and a half: the stream parser must reassemble
            data = hb.pack(mav) + pos.pack(mav)
            conn.sendall(data[:20])
            conn.sendall(data[20:])
            try:
                for msg in parser.parse_buffer(conn.recv(4096)) or []:
                    got.append(msg.get_type())
            except (TimeoutError, OSError):
                pass
        conn.close()

    th = threading.Thread(target=vehicle, daemon=True)
    th.start()
    try:
        with MavlinkConnection.open(f"tcp:127.0.0.1:{port}") as conn:
            link = conn.vehicle(4, config=LinkConfig(presence_timeout_s=0.5))
            assert wait_until(lambda: link.present and link.flavour == "px4", 5.0)
            assert wait_until(lambda: conn.counters["packets_received"] > 4, 5.0)
            assert link.telemetry().position_ned_m == pytest.approx((4.0, 5.0, -6.0))
            assert wait_until(lambda: "HEARTBEAT" in got, 5.0)
            assert conn.counters["bad_data"] == 0
            stop.set()  # the vehicle hangs up: reading stops, presence is lost
            th.join(timeout=2.0)
            assert wait_until(lambda: conn.transport_closed and not link.present, 5.0)
            with pytest.raises(LinkLost):
                link.arm()
    finally:
        stop.set()
        th.join(timeout=2.0)
        server.close()


class _InstantAckTransport:
    """In-memory transport whose vehicle answers inside ``send``: the ACK reaches the
    connection before ``send`` returns, so only a matcher registered first can see it."""

    def __init__(self, results: list[int]) -> None:
        import socket

        self._pair = socket.socketpair()
        self.conn: MavlinkConnection | None = None
        self.results = results
        self.sent: list[object] = []
        self._mav = m2.MAVLink(None, 1, 1)
        self._parser = m2.MAVLink(None, 0, 0)

    def fileno(self) -> int:
        return self._pair[0].fileno()

    def recv(self) -> list[tuple[bytes, object]]:
        return []

    def deliver(self, msg: object) -> None:
        assert self.conn is not None
        self.conn._on_bytes(msg.pack(self._mav), None)  # type: ignore[attr-defined]

    def send(self, data: bytes, peer: object | None) -> None:
        for msg in self._parser.parse_buffer(data) or []:
            self.sent.append(msg)
            if msg.get_type() == "COMMAND_LONG" and self.results:
                for result in self.results.pop(0):  # type: ignore[attr-defined]
                    self.deliver(m2.MAVLink_command_ack_message(msg.command, result, 0, 0,
                                                                255, 190))

    def close(self) -> None:
        for s in self._pair:
            s.close()


@pytest.mark.parametrize(("answers", "attempts"), [
    ([[m2.MAV_RESULT_ACCEPTED]], 1),
    ([[m2.MAV_RESULT_IN_PROGRESS, m2.MAV_RESULT_ACCEPTED]], 1),
    ([[], [m2.MAV_RESULT_ACCEPTED]], 2),
])
def test_ack_arriving_before_send_returns_is_matched(answers: list[list[int]],
                                                     attempts: int) -> None:
    transport = _InstantAckTransport(answers)  # type: ignore[arg-type]
    conn = MavlinkConnection(transport, url="memory")  # type: ignore[arg-type]
    transport.conn = conn
    try:
        link = conn.vehicle(1, config=LinkConfig(command_timeout_s=0.2, command_retries=2))
        transport.deliver(m2.MAVLink_heartbeat_message(2, m2.MAV_AUTOPILOT_PX4, 1, 0, 3, 3))
        assert link.present
        link.command(m2.MAV_CMD_DO_SET_HOME, param1=1.0)
        commands = [m for m in transport.sent if m.get_type() == "COMMAND_LONG"]
        assert len(commands) == attempts
        assert [c.confirmation for c in commands] == list(range(attempts))
    finally:
        conn.close()


def test_presence_and_timeouts_follow_the_injected_clock() -> None:
    from links.clock import ManualClock

    clock = ManualClock(100.0)
    transport = _InstantAckTransport([])  # never acknowledges
    conn = MavlinkConnection(transport, url="memory", clock=clock)  # type: ignore[arg-type]
    transport.conn = conn
    try:
        link = conn.vehicle(1, config=LinkConfig(presence_timeout_s=3.0, command_timeout_s=0.5,
                                                 command_retries=2))
        transport.deliver(m2.MAVLink_heartbeat_message(2, m2.MAV_AUTOPILOT_PX4, 1, 0, 3, 3))
        clock.advance(0.5)
        assert link.present
        with pytest.raises(CommandTimeout):
            link.command(m2.MAV_CMD_DO_SET_HOME)  # waits on the virtual clock: instant
        assert clock.now() == pytest.approx(100.5 + 3 * 0.5, abs=0.1)
        assert [m.confirmation for m in transport.sent if m.get_type() == "COMMAND_LONG"] \
            == [0, 1, 2]
        assert link.present  # the heartbeat is 2 s old
        clock.advance(1.1)
        assert not link.present
        with pytest.raises(LinkLost):
            link.command(m2.MAV_CMD_DO_SET_HOME)
        transport.deliver(m2.MAVLink_heartbeat_message(2, m2.MAV_AUTOPILOT_PX4, 1, 0, 3, 3))
        assert link.present
    finally:
        conn.close()
