"""The emulated vehicle's telemetry: one builder per MAVLink message it streams or is asked for.

:class:`Telemetry` encodes the vehicle's state (``FlightLogic``'s, plus the per-tick
``Snapshot`` of the fleet arrays with position noise) with the vehicle's codec.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake.faults import FaultLink
from sitl_fake.flavours import Flavour, ModeInfo

M = mavlink2
EARTH_RADIUS_M = 6378137.0

_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)
_MOTORS = M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS



@dataclass
class Snapshot:
    """Per-tick Python copies of the fleet arrays (reported values, with position noise)."""

    pos: list[list[float]] = field(default_factory=list)
    vel: list[list[float]] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    yaw_rate: list[float] = field(default_factory=list)
    roll: list[float] = field(default_factory=list)
    pitch: list[float] = field(default_factory=list)


class Telemetry(ABC):
    """Message builders over the vehicle's state; ``build(msg_id)`` encodes one message."""

    mav: Any
    sysid: int
    index: int
    flavour: Flavour
    fault: FaultLink
    home: tuple[float, float, float]
    spawn_ne_m: tuple[float, float]
    now_s: float
    mode: ModeInfo
    armed: bool
    failsafe: bool
    battery: float
    landed_state: int
    _snapshot: Callable[[], Snapshot]
    _builders: dict[int, Callable[[], Any]]  # set from _telemetry_builders() by the vehicle

    @abstractmethod
    def _prearm_failure(self) -> str | None:
        """Why arming would be refused now (SYS_STATUS reports it), or None."""

    def _telemetry_builders(self) -> dict[int, Callable[[], Any]]:
        return {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            M.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }

    def build(self, msg_id: int) -> Any:
        return self._builders[msg_id]()

    def _boot_ms(self) -> int:
        return int(self.now_s * 1000.0) & 0xFFFFFFFF

    def _latlon_e7(self, north_m: float, east_m: float) -> tuple[int, int]:
        lat0, lon0, _ = self.home
        lat = lat0 + math.degrees(north_m / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def _heartbeat(self) -> Any:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.mode.base_flags
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.failsafe:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR, self.flavour.autopilot, base, self.mode.custom_mode, status, 3
        )

    def _sys_status(self) -> Any:
        present = _SENSORS | _MOTORS
        enabled = _SENSORS | (_MOTORS if self.armed else 0)
        # GEOFENCE healthy, as ArduPilot reports it while no fence is breached (a client
        # such as MAVProxy says "fence breach" when the health bit is missing)
        health = present | M.MAV_SYS_STATUS_GEOFENCE
        if self.fault.config.no_gps:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        if self._prearm_failure() is not None and not self.armed:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        volts_mv = int((14.0 + 2.8 * self.battery) * 1000)
        current_ca = 1500 if self.armed else 50
        return self.mav.sys_status_encode(
            present,
            enabled,
            health,
            200,
            volts_mv,
            current_ca,
            int(self.battery * 100),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _gps_raw_int(self) -> Any:
        s = self._snapshot()
        i = self.index
        n, e, d = s.pos[i]
        lat, lon = self._latlon_e7(n, e)
        vn, ve, _ = s.vel[i]
        gs = math.hypot(vn, ve)
        cog = int(math.degrees(math.atan2(ve, vn)) % 360 * 100) if gs > 0.2 else 65535
        if self.fault.config.no_gps:
            return self.mav.gps_raw_int_encode(
                int(self.now_s * 1e6), 1, 0, 0, 0, 65535, 65535, 65535, 65535, 0
            )
        alt_mm = int((self.home[2] - d) * 1000)
        return self.mav.gps_raw_int_encode(
            int(self.now_s * 1e6), 3, lat, lon, alt_mm, 80, 120, int(gs * 100), cog, 12
        )

    def _attitude(self) -> Any:
        s = self._snapshot()
        i = self.index
        return self.mav.attitude_encode(
            self._boot_ms(), s.roll[i], s.pitch[i], s.yaw[i], 0.0, 0.0, s.yaw_rate[i]
        )

    def _attitude_quaternion(self) -> Any:
        s = self._snapshot()
        i = self.index
        cr, sr = math.cos(s.roll[i] / 2), math.sin(s.roll[i] / 2)
        cp, sp = math.cos(s.pitch[i] / 2), math.sin(s.pitch[i] / 2)
        cy, sy = math.cos(s.yaw[i] / 2), math.sin(s.yaw[i] / 2)
        q1 = cr * cp * cy + sr * sp * sy
        q2 = sr * cp * cy - cr * sp * sy
        q3 = cr * sp * cy + sr * cp * sy
        q4 = cr * cp * sy - sr * sp * cy
        return self.mav.attitude_quaternion_encode(
            self._boot_ms(), q1, q2, q3, q4, 0.0, 0.0, s.yaw_rate[i], [0.0, 0.0, 0.0, 0.0]
        )

    def _local_position_ned(self) -> Any:
        s = self._snapshot()
        i = self.index
        n, e, d = s.pos[i]
        vn, ve, vd = s.vel[i]
        return self.mav.local_position_ned_encode(self._boot_ms(), n, e, d, vn, ve, vd)

    def _global_position_int(self) -> Any:
        s = self._snapshot()
        i = self.index
        n, e, d = s.pos[i]
        vn, ve, vd = s.vel[i]
        lat, lon = self._latlon_e7(n, e)
        hdg = int(math.degrees(s.yaw[i]) % 360.0 * 100) % 36000
        return self.mav.global_position_int_encode(
            self._boot_ms(),
            lat,
            lon,
            int((self.home[2] - d) * 1000),
            int(-d * 1000),
            int(vn * 100),
            int(ve * 100),
            int(vd * 100),
            hdg,
        )

    def _extended_sys_state(self) -> Any:
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, self.landed_state)

    def _home_position(self) -> Any:
        n, e = self.spawn_ne_m
        lat, lon = self._latlon_e7(n, e)
        return self.mav.home_position_encode(
            lat,
            lon,
            int(self.home[2] * 1000),
            n,
            e,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(self.now_s * 1e6),
        )

    def _battery_status(self) -> Any:
        cell_mv = int((3.5 + 0.7 * self.battery) * 1000)
        voltages = [cell_mv] * 4 + [65535] * 6
        consumed_mah = int((1.0 - self.battery) * 5000)
        return self.mav.battery_status_encode(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            32767,
            voltages,
            1500 if self.armed else 50,
            consumed_mah,
            -1,
            int(self.battery * 100),
        )

    def _vfr_hud(self) -> Any:
        s = self._snapshot()
        i = self.index
        vn, ve, vd = s.vel[i]
        gs = math.hypot(vn, ve)
        hdg = int(math.degrees(s.yaw[i]) % 360.0)
        alt = self.home[2] - s.pos[i][2]
        return self.mav.vfr_hud_encode(gs, gs, hdg, 50 if self.armed else 0, alt, -vd)

    def _system_time(self) -> Any:
        return self.mav.system_time_encode(int(time.time() * 1e6), self._boot_ms())

    def _autopilot_version(self) -> Any:
        f = self.flavour
        return self.mav.autopilot_version_encode(
            f.capabilities,
            f.flight_sw_version,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            self.sysid,
            [0] * 18,
        )
