"""sitl_fake over real UDP with a pymavlink client: identity, streams, commands, modes, params."""

from __future__ import annotations

import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake import FakeSwarm, FaultConfig, free_udp_ports
from tests.polling import wait_until
from tests.sitl_fake.mavclient import MavClient, dist, px4_mode

M = mavlink2
HOME = (47.397742, 8.545594, 488.0)
STREAMS = [
    "HEARTBEAT", "SYS_STATUS", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
    "GPS_RAW_INT", "EXTENDED_SYS_STATE", "HOME_POSITION", "BATTERY_STATUS",
]


def _swarm(n: int = 1, **kw: object) -> FakeSwarm:
    ports = free_udp_ports(n)
    kw.setdefault("speedup", 4.0)
    return FakeSwarm(n=n, base_port=ports[0], **kw)  # type: ignore[arg-type]


def _px4_int(value: int) -> float:
    """PX4 sends INT32 parameters bytewise in the float field."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_identity_streams_and_shared_frame(autopilot: str) -> None:
    with _swarm(3, autopilot=autopilot, spacing_m=2.0, position_noise_m=0.0) as sw, \
            MavClient(sw.ports[1]) as c:
        hb = c.heartbeat_of(2)
        assert hb is not None
        assert hb.get_srcComponent() == 1
        assert hb.type == M.MAV_TYPE_QUADROTOR
        want = M.MAV_AUTOPILOT_PX4 if autopilot == "px4" else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb.autopilot == want
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        seen: dict[str, object] = {}
        end = time.monotonic() + 10.0
        while time.monotonic() < end and len(seen) < len(STREAMS):
            c.heartbeat()
            for m in c.poll(0.2):
                if m.get_srcSystem() == 2:
                    seen[m.get_type()] = m
        assert set(STREAMS) <= set(seen), f"missing {set(STREAMS) - set(seen)}"
        # vehicle 1 spawned at east = 2 m in the SHARED local frame
        lp = seen["LOCAL_POSITION_NED"]
        assert abs(lp.x) < 0.01 and abs(lp.y - 2.0) < 0.01 and abs(lp.z) < 0.01  # type: ignore[attr-defined]
        home = seen["HOME_POSITION"]
        assert abs(home.y - 2.0) < 1e-3 and abs(home.x) < 1e-3  # type: ignore[attr-defined]
        gp = seen["GLOBAL_POSITION_INT"]
        # GLOBAL = home + local NED: 2 m east of the origin
        east_m = (gp.lon / 1e7 - HOME[1]) * math.radians(1) * 6378137.0 * math.cos(  # type: ignore[attr-defined]
            math.radians(HOME[0]))
        assert abs(east_m - 2.0) < 0.05
        assert abs(gp.lat / 1e7 - HOME[0]) < 1e-6  # type: ignore[attr-defined]
        assert abs(gp.alt / 1000.0 - HOME[2]) < 0.01  # type: ignore[attr-defined]
        assert abs(home.longitude - gp.lon) <= 1  # type: ignore[attr-defined]
        ss = seen["SYS_STATUS"]
        assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK  # type: ignore[attr-defined]
        assert seen["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_ON_GROUND  # type: ignore[attr-defined]
        assert seen["GPS_RAW_INT"].fix_type == 3  # type: ignore[attr-defined]
        assert sw.truth(1).position_ned_m == pytest.approx((0.0, 2.0, 0.0), abs=1e-9)


def test_px4_commands_modes_and_landing() -> None:
    with _swarm(2, autopilot="px4") as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        ack = c.command(1, M.MAV_CMD_DO_SET_SERVO, 1, 1500)
        assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
        ack = c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert ack is not None and ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED  # disarmed
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert ack.target_system == 255 and ack.target_component == 190
        hb = c.heartbeat_of(1, cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None
        ack = c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert c.heartbeat_of(1, cond=lambda m: px4_mode(m.custom_mode) == (4, 2)) is not None
        # reaches MIS_TAKEOFF_ALT (2.5 m) and switches to HOLD, visible in the heartbeat
        assert c.heartbeat_of(1, 15.0, cond=lambda m: px4_mode(m.custom_mode) == (4, 3))
        assert sw.truth(0).position_ned_m[2] == pytest.approx(-2.5, abs=0.2)
        assert sw.truth(1).armed is False  # the other vehicle did not move
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack is not None and ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED  # flying
        ack = c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert ack is not None and ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED  # flying
        # OFFBOARD without fresh setpoints is refused, with a reason
        ack = c.set_mode_px4(1, 6)
        assert ack is not None and ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
        st = c.recv_match("STATUSTEXT", 3.0, cond=lambda m: "Offboard" in m.text, history=True)
        assert st is not None
        ack = c.set_mode_px4(1, 9)  # no such PX4 main mode
        assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
        ack = c.set_mode_px4(1, 3)  # POSCTL
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert c.heartbeat_of(1, cond=lambda m: px4_mode(m.custom_mode) == (3, 0))
        # SET_MODE (the message) is acknowledged too
        c.send(c.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (3 << 24)))
        ack = c.recv_match("COMMAND_ACK", cond=lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert wait_until(lambda: sw.truth(0).mode == "HOLD", 5.0)
        # COMMAND_INT land
        ack = c.command_int(1, M.MAV_CMD_NAV_LAND, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert c.heartbeat_of(1, cond=lambda m: px4_mode(m.custom_mode) == (4, 6)) is not None
        assert wait_until(lambda: sw.truth(0).landed and not sw.truth(0).armed, 20.0)
        t = sw.truth(0)
        assert t.position_ned_m[2] == 0.0  # on the ground, never below
        c.poll(0.5)  # drop what was queued while flying
        ess = c.recv_match("EXTENDED_SYS_STATE", cond=lambda m: m.get_srcSystem() == 1)
        assert ess is not None and ess.landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_message_interval_request_message_and_autopilot_version() -> None:
    with _swarm(1, autopilot="px4", speedup=2.0) as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        ack = c.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 250000)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        c.poll(0.3)
        stamps: list[int] = []
        end = time.monotonic() + 2.5
        while time.monotonic() < end:
            c.heartbeat()
            stamps += [m.time_boot_ms for m in c.poll(0.25) if m.get_type() == "ATTITUDE"]
        span_s = (stamps[-1] - stamps[0]) / 1000.0
        rate_hz = (len(stamps) - 1) / span_s
        assert 3.0 <= rate_hz <= 5.0, rate_hz  # 4 Hz in simulated time
        ack = c.command(1, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        mi = c.recv_match("MESSAGE_INTERVAL")
        assert mi is not None and mi.interval_us == 250000
        ack = c.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        c.poll(0.3)
        c.heartbeat()
        later = c.poll(1.0)
        assert not [m for m in later if m.get_type() == "ATTITUDE"]
        assert [m for m in later if m.get_type() == "LOCAL_POSITION_NED"]  # others unchanged
        ack = c.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        av = c.recv_match("AUTOPILOT_VERSION")
        assert av is not None
        assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        ack = c.command(1, M.MAV_CMD_REQUEST_MESSAGE, 12345)
        assert ack is not None and ack.result == M.MAV_RESULT_DENIED


def test_offboard_needs_fresh_setpoints_and_fails_safe_to_hold() -> None:
    with _swarm(1, autopilot="px4", speedup=2.0) as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        pv = c.param_set(1, "COM_OF_LOSS_T", 2.0)
        assert pv is not None and pv.param_value == pytest.approx(2.0)
        assert sw.param(0, "COM_OF_LOSS_T") == pytest.approx(2.0)
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        for _ in range(10):  # stream setpoints first, as PX4 requires
            c.velocity(1, 0.0, 0.0, -1.0)
            c.poll(0.05)
        ack = c.set_mode_px4(1, 6)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            c.velocity(1, 0.0, 0.0, -1.0)
            c.poll(0.05)
        assert sw.truth(0).mode == "OFFBOARD"
        assert sw.truth(0).position_ned_m[2] < -1.0  # climbed on the setpoints
        assert wait_until(lambda: sw.truth(0).mode == "HOLD", 10.0)
        # COM_OF_LOSS_T as set, on the vehicle's own clock: the failsafe's mode change
        # comes in the first physics tick more than 2 s after the last setpoint arrived
        # (however late the test saw it)
        vehicle = sw.vehicles[0]
        assert vehicle.setpoint is not None
        silence_s = vehicle.mode_entered_s - vehicle.setpoint.time_s
        assert 2.0 < silence_s <= 2.0 + sw.dt_s + 1e-9
        st = c.recv_match("STATUSTEXT", 3.0, cond=lambda m: "Failsafe" in m.text, history=True)
        assert st is not None
        assert c.heartbeat_of(1, cond=lambda m: px4_mode(m.custom_mode) == (4, 3)) is not None
        assert wait_until(lambda: max(map(abs, sw.truth(0).velocity_ned_m_s)) < 0.05, 10.0)


def test_offboard_yaw_body_frame_and_position_targets() -> None:
    with _swarm(1, autopilot="px4", speedup=8.0, position_noise_m=0.0) as sw, \
            MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        # a test thread held up on a busy machine must not look like lost setpoints
        assert c.param_set(1, "COM_OF_LOSS_T", 30.0) is not None
        c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        c.position(1, 0.0, 0.0, -3.0)
        c.poll(0.05)
        ack = c.set_mode_px4(1, 6)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED

        def hold_for(send: object, sim_s: float) -> None:
            """Keep sending for ``sim_s`` simulated seconds (bounded on the wall clock)."""
            until_s = sw.sim_time_s + sim_s
            end = time.monotonic() + 30.0
            while sw.sim_time_s < until_s and time.monotonic() < end:
                send()  # type: ignore[operator]
                c.poll(0.02)
            assert sw.sim_time_s >= until_s

        hold_for(lambda: c.position(1, 3.0, 1.0, -3.0), 12.0)
        assert dist(sw.truth(0).position_ned_m, (3.0, 1.0, -3.0)) < 0.2
        # velocity + yaw (type_mask 2503): turn to face east
        hold_for(lambda: c.velocity(1, 0.0, 0.0, 0.0, type_mask=2503, yaw=math.pi / 2), 6.0)
        assert sw.truth(0).yaw_rad == pytest.approx(math.pi / 2, abs=0.05)
        assert sw.truth(0).mode == "OFFBOARD"
        # BODY_NED velocity "forward" now means east
        p0 = sw.truth(0).position_ned_m
        hold_for(lambda: c.velocity(1, 1.0, 0.0, 0.0, type_mask=2503, yaw=math.pi / 2,
                                    frame=M.MAV_FRAME_BODY_NED), 3.0)
        p1 = sw.truth(0).position_ned_m
        assert sw.truth(0).mode == "OFFBOARD"
        assert p1[1] - p0[1] > 1.0 and abs(p1[0] - p0[0]) < 0.2


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_speed_limit_parameter_is_honoured(autopilot: str) -> None:
    with _swarm(1, autopilot=autopilot, speedup=4.0) as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        if autopilot == "px4":
            assert c.param_set(1, "MPC_XY_VEL_MAX", 2.0) is not None
            # a test thread held up on a busy machine must not look like lost setpoints
            assert c.param_set(1, "COM_OF_LOSS_T", 30.0) is not None
            c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            c.velocity(1, 0.0, 0.0, -0.5)
            c.poll(0.05)
            assert c.set_mode_px4(1, 6).result == M.MAV_RESULT_ACCEPTED
        else:
            assert c.param_set(1, "WPNAV_SPEED", 200.0) is not None  # cm/s
            assert c.set_mode_apm(1, 4).result == M.MAV_RESULT_ACCEPTED
            c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0).result == 0
            assert wait_until(lambda: sw.truth(0).position_ned_m[2] < -1.8, 10.0)
        peak = 0.0
        until_s = sw.sim_time_s + 10.0  # simulated seconds, bounded on the wall clock
        end = time.monotonic() + 30.0
        while sw.sim_time_s < until_s and time.monotonic() < end:
            c.velocity(1, 8.0, 0.0, -0.5)  # climbing, so it is off the ground
            c.poll(0.05)
            v = sw.truth(0).velocity_ned_m_s
            peak = max(peak, math.hypot(v[0], v[1]))
        assert sw.sim_time_s >= until_s
        assert 1.8 < peak <= 2.0 + 1e-6


def test_param_protocol_list_and_types() -> None:
    with _swarm(1, autopilot="px4") as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        c.send(c.mav.param_request_list_encode(1, 1))
        values: dict[str, object] = {}
        end = time.monotonic() + 5.0
        count = None
        while time.monotonic() < end and (count is None or len(values) < count):
            for m in c.poll(0.1):
                if m.get_type() == "PARAM_VALUE":
                    values[m.param_id] = m
                    count = m.param_count
        assert count is not None and len(values) == count
        assert {"COM_OF_LOSS_T", "MPC_XY_VEL_MAX", "NAV_DLL_ACT", "COM_DL_LOSS_T"} <= set(values)
        dl = values["COM_DL_LOSS_T"]
        assert dl.param_type == M.MAV_PARAM_TYPE_INT32  # type: ignore[attr-defined]
        assert dl.param_value == _px4_int(10)  # type: ignore[attr-defined]
        c.send(c.mav.param_request_read_encode(1, 1, b"MPC_XY_VEL_MAX", -1))
        pv = c.recv_match("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_XY_VEL_MAX")
        assert pv is not None and pv.param_value == pytest.approx(12.0)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_gcs_heartbeat_failsafe(autopilot: str) -> None:
    with _swarm(1, autopilot=autopilot, speedup=4.0) as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        if autopilot == "px4":
            assert c.param_set(1, "NAV_DLL_ACT", _px4_int(3), M.MAV_PARAM_TYPE_INT32)
            assert c.param_set(1, "COM_DL_LOSS_T", _px4_int(5), M.MAV_PARAM_TYPE_INT32)  # PX4 min
            assert sw.param(0, "NAV_DLL_ACT") == 3
            c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            ack = c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                            HOME[2] + 5.0)
            want = "LAND"
        else:
            assert c.param_set(1, "FS_GCS_ENABLE", 5, M.MAV_PARAM_TYPE_INT32)
            assert c.param_set(1, "FS_GCS_TIMEOUT", 2.0)
            assert sw.param(0, "FS_GCS_ENABLE") == 5
            c.set_mode_apm(1, 4)
            c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            ack = c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
            want = "LAND"
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        # keep the GCS heartbeat going while climbing: no failsafe
        assert wait_until(lambda: (c.heartbeat(), sw.truth(0).position_ned_m[2] < -4.8)[1], 20.0)
        assert sw.truth(0).mode != want
        t_quiet = sw.sim_time_s
        assert wait_until(lambda: sw.truth(0).mode == want, 10.0)
        assert sw.truth(0).time_s - t_quiet >= (5.0 if autopilot == "px4" else 2.0) - 0.1
        # and it lands
        assert wait_until(lambda: sw.truth(0).landed, 30.0)


def test_ardupilot_guided_timeout_and_setpoints_ignored_outside_guided() -> None:
    with _swarm(1, autopilot="ardupilot", speedup=4.0, position_noise_m=0.0) as sw, \
            MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        # takeoff outside GUIDED is refused; arming in LAND is refused
        ack = c.set_mode_apm(1, 9)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_FAILED
        st = c.recv_match("STATUSTEXT", cond=lambda m: "not armable" in m.text, history=True)
        assert st is not None
        assert c.set_mode_apm(1, 99).result == M.MAV_RESULT_UNSUPPORTED
        assert c.set_mode_apm(1, 4).result == M.MAV_RESULT_ACCEPTED
        assert c.heartbeat_of(1, cond=lambda m: m.custom_mode == 4) is not None
        assert c.param_set(1, "GUID_TIMEOUT", 1.5)
        c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        ack = c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert wait_until(lambda: abs(sw.truth(0).position_ned_m[2] + 3.0) < 0.15, 20.0)
        assert sw.truth(0).mode == "GUIDED"
        end = time.monotonic() + 1.0
        t_last = 0.0
        while time.monotonic() < end:
            c.velocity(1, 1.0, 0.0, 0.0)
            t_last = sw.sim_time_s
            c.poll(0.05)
        assert sw.truth(0).velocity_ned_m_s[0] > 0.8
        # still moving before GUID_TIMEOUT ...
        assert sw.wait_sim_time(t_last + 1.0, 10.0)
        assert sw.truth(0).velocity_ned_m_s[0] > 0.8
        # ... and stopped (holding) after it, still in GUIDED
        assert sw.wait_sim_time(t_last + 1.5 + 2.0, 10.0)
        assert abs(sw.truth(0).velocity_ned_m_s[0]) < 0.1
        assert sw.truth(0).mode == "GUIDED"
        # setpoints in LOITER are ignored
        assert c.set_mode_apm(1, 5).result == M.MAV_RESULT_ACCEPTED
        p0 = sw.truth(0).position_ned_m
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            c.velocity(1, 2.0, 0.0, 0.0)
            c.poll(0.05)
        assert dist(sw.truth(0).position_ned_m, p0) < 0.1


def test_rtl_returns_to_own_spawn_point_and_lands() -> None:
    with _swarm(2, autopilot="px4", speedup=5.0, starts_ned=[(0.0, 0.0), (5.0, -3.0)]) as sw, \
            MavClient(sw.ports[1]) as c:
        assert c.heartbeat_of(2) is not None
        assert c.param_set(2, "RTL_RETURN_ALT", 4.0)
        c.command(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        c.position(2, 5.0, -3.0, -2.0)
        c.poll(0.05)
        assert c.set_mode_px4(2, 6).result == M.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            c.position(2, 9.0, 1.0, -2.0)
            c.poll(0.05)
        assert dist(sw.truth(1).position_ned_m[:2], (5.0, -3.0)) > 4.0
        ack = c.command(2, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        peak_up = 0.0

        def back() -> bool:
            nonlocal peak_up
            c.heartbeat()
            t = sw.truth(1)
            peak_up = max(peak_up, -t.position_ned_m[2])
            return t.landed and not t.armed

        assert wait_until(back, 40.0)
        assert peak_up >= 3.7  # climbed to RTL_RETURN_ALT first
        assert dist(sw.truth(1).position_ned_m[:2], (5.0, -3.0)) < 0.3


def test_arming_refused_when_unflyable() -> None:
    with _swarm(2, autopilot="px4", faults={0: FaultConfig(no_gps=True)}) as sw, \
            MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        ss = c.recv_match("SYS_STATUS")
        assert ss is not None
        assert not ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
        assert not ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
        st = c.recv_match("STATUSTEXT", cond=lambda m: "GPS" in m.text, history=True)
        assert st is not None and st.severity <= M.MAV_SEVERITY_CRITICAL
        assert sw.truth(0).armed is False


def test_target_filtering_garbage_ping_and_timesync() -> None:
    with _swarm(2, autopilot="px4") as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        # a command for system 2 sent to vehicle 1's port is not for vehicle 1
        assert c.command(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=1.0) is None
        assert not sw.truth(0).armed and not sw.truth(1).armed
        assert sw.counters(0)["ignored_other_target"] >= 1
        # garbage, truncated and corrupted packets never crash the vehicle
        good = c.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                         1, 0, 0, 0, 0, 0, 0).pack(c.mav)
        corrupted = bytearray(good)
        corrupted[-1] ^= 0xFF
        for junk in (b"\x00" * 10, bytes(range(256)), good[:7], bytes(corrupted), b"\xfd" * 300):
            c.send_raw(junk)
        c.poll(0.3)
        assert sw.counters(0)["bad_packets"] >= 3
        assert not sw.truth(0).armed  # the corrupted arm command was not applied
        c.send(c.mav.ping_encode(123456, 7, 0, 0))
        pong = c.recv_match("PING", cond=lambda m: m.seq == 7)
        assert pong is not None and pong.time_usec == 123456 and pong.target_system == 255
        c.send(c.mav.timesync_encode(0, 424242))
        ts = c.recv_match("TIMESYNC", cond=lambda m: m.ts1 == 424242)
        assert ts is not None and ts.tc1 > 0
        ack = c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED  # still alive


def test_speedup_scales_simulated_time() -> None:
    with _swarm(1, autopilot="px4", speedup=10.0) as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        a0 = c.recv_match("ATTITUDE")
        w0 = time.monotonic()
        assert a0 is not None
        c.poll(1.0)
        c.heartbeat()
        a1 = c.recv_match("ATTITUDE")
        w1 = time.monotonic()
        assert a1 is not None
        ratio = (a1.time_boot_ms - a0.time_boot_ms) / 1000.0 / (w1 - w0)
        assert 3.0 < ratio <= 10.5  # time_boot_ms follows simulated time, ~10x the wall clock
        # and is the simulation's own time: never ahead of it (how far behind depends on
        # how long the datagram waited in the socket, i.e. on the machine's load)
        assert a1.time_boot_ms / 1000.0 <= sw.sim_time_s + 1e-3


def test_command_retransmission_is_answered_not_re_executed() -> None:
    with _swarm(1, autopilot="ardupilot", speedup=4.0) as sw, MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1) is not None
        assert c.set_mode_apm(1, 4).result == M.MAV_RESULT_ACCEPTED
        assert c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0).result == 0
        assert wait_until(lambda: sw.truth(0).position_ned_m[2] < -1.0, 10.0)

        def takeoff(confirmation: int) -> object:
            c.send(c.mav.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, confirmation,
                                             0, 0, 0, 0, 0, 0, 3.0))
            return c.recv_match("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_NAV_TAKEOFF)

        # a retry of the executed takeoff (its ACK "lost") gets the same answer again ...
        ack = takeoff(confirmation=1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED  # type: ignore[attr-defined]
        assert sw.counters(0)["command_retries"] == 1
        # ... while a new takeoff in the air is refused, as ArduCopter does
        ack = takeoff(confirmation=0)
        assert ack is not None and ack.result == M.MAV_RESULT_FAILED  # type: ignore[attr-defined]


def test_several_clients_at_once_and_silent_clients_expire() -> None:
    with _swarm(1, autopilot="px4", speedup=1.0, client_timeout_s=1.0) as sw, \
            MavClient(sw.ports[0]) as gcs, MavClient(sw.ports[0], sysid=254) as other:
        assert gcs.heartbeat_of(1) is not None
        assert other.heartbeat_of(1) is not None  # both are served at the same time
        # an ACK goes to the sender only
        ack = gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        other.poll(0.3)
        assert not [m for m in other.received if m.get_type() == "COMMAND_ACK"]
        # 'other' falls silent: after client_timeout_s it gets nothing more, gcs still does
        other.poll(1.5)
        n_other = other.raw_count
        gcs.heartbeat()
        assert gcs.recv_match("ATTITUDE", 3.0) is not None
        other.poll(1.0)
        assert other.raw_count == n_other
