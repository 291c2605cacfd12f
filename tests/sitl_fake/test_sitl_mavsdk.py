"""MAVSDK (an independent, real client) flies three sitl_fake vehicles, for both flavours.

The installed ``mavsdk`` is the native binding (v4+: the C++ library through ctypes, no
``mavsdk_server`` process), used through its blocking API. One ``Mavsdk`` instance with one
``udpout://`` connection per vehicle discovers all three systems.
"""

from __future__ import annotations

import math
import time

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk  # a declared dependency
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.telemetry import Telemetry

from sitl_fake import FakeSwarm, free_udp_ports
from tests.polling import wait_until

N = 3
SPEEDUP = 2.0
HOME = (47.397742, 8.545594, 488.0)
# commanded velocity of vehicle k (north, east, down), m/s
VELOCITIES = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-0.8, 0.6, 0.0)]
FLY_SIM_S = 4.0
# ground truth must move by v * t within this (m): the first-order lag is measured out by
# starting the clock after the velocity has settled, what remains is tracking noise
TOLERANCE_M = 0.25


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_discovers_arms_flies_offboard_and_lands(autopilot: str) -> None:
    ports = free_udp_ports(N)
    with FakeSwarm(n=N, base_port=ports[0], autopilot=autopilot, speedup=SPEEDUP, home=HOME,
                   spacing_m=3.0) as sw:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            for p in ports:
                sdk.add_any_connection(f"udpout://127.0.0.1:{p}")
            assert wait_until(lambda: sdk.system_count() >= N, 15.0, 0.1)
            systems = {s.get_system_id(): s for s in sdk.get_systems()}
            assert set(systems) == {1, 2, 3}
            assert all(s.has_autopilot() for s in systems.values())
            tel = {k: Telemetry(systems[k + 1]) for k in range(N)}
            act = {k: Action(systems[k + 1]) for k in range(N)}
            off = {k: Offboard(systems[k + 1]) for k in range(N)}

            # telemetry: health (incl. home and global position) and positions in the frame
            for k in range(N):
                assert wait_until(lambda k=k: tel[k].health_all_ok(), 15.0, 0.1), tel[k].health()
            for k in range(N):
                pos = tel[k].position()
                east_m = (math.radians(pos.longitude_deg - HOME[1]) * 6378137.0
                          * math.cos(math.radians(HOME[0])))
                assert east_m == pytest.approx(3.0 * k, abs=0.2)
                assert pos.absolute_altitude_m == pytest.approx(HOME[2], abs=0.2)

            for k in range(N):
                act[k].arm()
                act[k].takeoff()
            for k in range(N):
                assert wait_until(lambda k=k: sw.truth(k).armed and tel[k].in_air(), 20.0, 0.1)
            # climb to the takeoff altitude (PX4: MIS_TAKEOFF_ALT; MAVSDK asks ArduPilot
            # for its own default takeoff altitude)
            assert wait_until(
                lambda: all(
                    sw.truth(k).position_ned_m[2] < -1.5
                    and abs(sw.truth(k).velocity_ned_m_s[2]) < 0.05 for k in range(N)
                ), 30.0, 0.1)

            for k in range(N):
                off[k].set_velocity_ned(VelocityNedYaw(*VELOCITIES[k], 0.0))
                off[k].start()
            assert all(off[k].is_active() for k in range(N))
            want_mode = "OFFBOARD" if autopilot == "px4" else "GUIDED"
            assert all(sw.truth(k).mode == want_mode for k in range(N))
            # let the velocity settle, then measure displacement over FLY_SIM_S of sim time
            assert sw.wait_sim_time(sw.sim_time_s + 1.5, 10.0)
            t0 = [sw.truth(k) for k in range(N)]
            assert sw.wait_sim_time(t0[0].time_s + FLY_SIM_S, 20.0)
            t1 = [sw.truth(k) for k in range(N)]
            for k in range(N):
                dt_s = t1[k].time_s - t0[k].time_s
                for axis in range(3):
                    moved = t1[k].position_ned_m[axis] - t0[k].position_ned_m[axis]
                    assert moved == pytest.approx(VELOCITIES[k][axis] * dt_s, abs=TOLERANCE_M), (
                        k, axis, moved, dt_s)

            for k in range(N):
                off[k].stop()
                act[k].land()
            for k in range(N):
                assert wait_until(lambda k=k: sw.truth(k).landed, 40.0, 0.1)
                assert wait_until(lambda k=k: not tel[k].in_air(), 10.0, 0.1)
            for k in range(N):
                assert sw.truth(k).position_ned_m[2] == 0.0
        finally:
            sdk.destroy()
            time.sleep(0.1)
