"""The emulated autopilot's flight logic: arming, takeoff, modes, failsafes, and each tick's
control targets for the vehicle's row of the shared ``physics.Fleet`` arrays.

:class:`FlightLogic` holds the flight state; the protocol side (``vehicle.Vehicle``) calls
``arm``, ``disarm``, ``takeoff`` and ``set_mode`` for commands and ``update`` every physics
tick, and provides ``statustext`` for what the autopilot says.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake.faults import Address, FaultLink
from sitl_fake.flavours import Flavour, ModeInfo
from sitl_fake.params import Parameters
from sitl_fake.physics import YAW_HOLD, YAW_RATE, YAW_TARGET, Fleet

M = mavlink2
BATTERY_ENDURANCE_S = 1200.0  # a full battery hovers this long
MIN_ARM_BATTERY = 0.15


@dataclass
class Setpoint:
    """The latest SET_POSITION_TARGET_LOCAL_NED, already converted to the local NED frame."""

    time_s: float
    pos_mask: tuple[bool, bool, bool]
    pos: tuple[float, float, float]
    vel_mask: tuple[bool, bool, bool]
    vel: tuple[float, float, float]
    yaw_rad: float | None
    yaw_rate_rad_s: float | None


class FlightLogic(ABC):
    """One vehicle's autopilot behaviour (PX4 or ArduCopter, as its ``flavour`` says)."""

    def __init__(self, *, index: int, flavour: Flavour, fleet: Fleet, fault: FaultLink,
                 home: tuple[float, float, float], spawn_ne_m: tuple[float, float]) -> None:
        self.index = index
        self.flavour = flavour
        self.fleet = fleet
        self.fault = fault
        self.home = home
        self.spawn_ne_m = spawn_ne_m
        self.params = Parameters(flavour.params.values())
        self.now_s = 0.0
        self.mode: ModeInfo = flavour.mode(flavour.default_mode)
        self.mode_entered_s = 0.0
        self.armed = False
        self.airborne = False
        self.landed = True
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self._landed_since: float | None = None
        self.battery = 1.0
        self.setpoint: Setpoint | None = None
        self.last_gcs_heartbeat_s: float | None = None
        self.gcs_failsafe_active = False
        self.failsafe = False
        self._hold_pos: tuple[float, float, float] | None = None
        self._land_ne: tuple[float, float] | None = None
        self._takeoff_alt_m: float | None = None
        self._takeoff_ne: tuple[float, float] | None = None
        self._rtl_phase = "climb"
        self._ctrl_key: tuple[Any, ...] | None = None
        self._apply_limits()

    @abstractmethod
    def statustext(self, severity: int, text: str, addr: Address | None = None) -> None:
        """Say ``text`` to the GCS (STATUSTEXT)."""

    def _apply_limits(self) -> None:
        f, p, i = self.flavour, self.params, self.index
        self.fleet.max_xy[i] = max(0.0, f.max_xy_speed_m_s(p))
        self.fleet.max_up[i] = max(0.0, f.max_up_m_s(p))
        self.fleet.max_dn[i] = max(0.0, f.max_down_m_s(p))
        self.fleet.accel[i] = max(0.1, f.accel_m_s2(p))

    def _prearm_failure(self) -> str | None:
        if self.fault.config.no_gps:
            return "no GPS fix"
        if self.battery < MIN_ARM_BATTERY:
            return "battery low"
        if not self.mode.armable:
            return f"mode {self.mode.name} not armable"
        if not self.landed:
            return "not landed"
        return None

    def arm(self, force: bool) -> int:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        reason = self._prearm_failure()
        if reason is not None and not force:
            prefix = "Arming denied: " if self.flavour.name == "px4" else "PreArm: "
            self.statustext(M.MAV_SEVERITY_CRITICAL, prefix + reason)
            return self.flavour.refused_result
        self.armed = True
        self.airborne = False
        self._landed_since = None
        self._hold_pos = None
        self.fleet.armed[self.index] = True
        self.statustext(M.MAV_SEVERITY_INFO, "Armed")
        return M.MAV_RESULT_ACCEPTED

    def disarm(self, force: bool, reason: str = "") -> int:
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return self.flavour.refused_result
        self.armed = False
        self.airborne = False
        self.failsafe = False
        self._takeoff_alt_m = None
        self.fleet.armed[self.index] = False
        self.statustext(M.MAV_SEVERITY_INFO, "Disarmed" + (f" ({reason})" if reason else ""))
        return M.MAV_RESULT_ACCEPTED

    def takeoff(self, alt_param: float, frame: int | None) -> int:
        f = self.flavour
        if not self.armed:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return f.refused_result
        if not self.landed:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: already flying")
            return f.refused_result
        relative = f.name == "ardupilot" or frame in (
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        )
        if f.name == "px4":
            min_alt = float(self.params["MIS_TAKEOFF_ALT"])
            if not math.isfinite(alt_param):
                alt = min_alt
            else:
                alt = alt_param if relative else alt_param - self.home[2]
                alt = max(alt, min_alt)
        else:
            if self.mode.name != f.external_mode:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: mode not GUIDED")
                return f.refused_result
            if not math.isfinite(alt_param) or alt_param <= 0.0:
                return M.MAV_RESULT_DENIED
            alt = alt_param
        i = self.index
        self._takeoff_alt_m = alt
        self._takeoff_ne = (float(self.fleet.pos[i, 0]), float(self.fleet.pos[i, 1]))
        if f.takeoff_mode is not None:
            self._enter_mode(f.mode(f.takeoff_mode))
            self._takeoff_alt_m = alt
        self.statustext(M.MAV_SEVERITY_INFO, f"Takeoff to {alt:.1f} m")
        return M.MAV_RESULT_ACCEPTED

    def setpoint_fresh(self) -> bool:
        sp = self.setpoint
        if sp is None:
            return False
        return self.now_s - sp.time_s <= self.flavour.setpoint_timeout_s(self.params)

    def set_mode(self, info: ModeInfo) -> int:
        """Switch mode on request; refuses OFFBOARD without fresh setpoints (PX4)."""
        if info.name == self.mode.name:
            return M.MAV_RESULT_ACCEPTED
        f = self.flavour
        if f.name == "px4" and info.behaviour == "external" and not self.setpoint_fresh():
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Offboard denied: no fresh setpoints")
            return f.refused_result
        if info.behaviour == "takeoff":
            if not self.armed:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
                return f.refused_result
            return self.takeoff(math.nan, None)
        if self.fault.config.no_gps and info.behaviour in ("external", "rtl"):
            self.statustext(M.MAV_SEVERITY_CRITICAL, f"{info.name} denied: no GPS fix")
            return f.refused_result
        self._enter_mode(info)
        return M.MAV_RESULT_ACCEPTED

    def _enter_mode(self, info: ModeInfo, announce: bool = True) -> None:
        self.mode = info
        self.mode_entered_s = self.now_s
        self._hold_pos = None
        self._land_ne = None
        self._takeoff_alt_m = None
        self._rtl_phase = "climb"
        self._apply_limits()
        if announce:
            self.statustext(M.MAV_SEVERITY_INFO, f"Mode {info.name}")

    def _failsafe_to(self, mode_name: str, why: str) -> None:
        self.failsafe = True
        self._enter_mode(self.flavour.mode(mode_name), announce=False)
        self.statustext(M.MAV_SEVERITY_WARNING, f"Failsafe: {why}, {mode_name}")

    def _ctrl(
        self,
        mask: tuple[bool, bool, bool],
        tgt: tuple[float, float, float],
        vel: tuple[float, float, float],
        yaw_mode: int = YAW_HOLD,
        yaw_value: float = 0.0,
    ) -> None:
        key = (mask, tgt, vel, yaw_mode, yaw_value)
        if key == self._ctrl_key:
            return
        self._ctrl_key = key
        f, i = self.fleet, self.index
        f.pos_mask[i] = mask
        f.pos_tgt[i] = tgt
        f.vel_cmd[i] = vel
        f.yaw_mode[i] = yaw_mode
        if yaw_mode == YAW_TARGET:
            f.yaw_tgt[i] = yaw_value
        elif yaw_mode == YAW_RATE:
            f.yaw_rate_cmd[i] = yaw_value

    def _do_hold(self, pos: list[float], vel: list[float]) -> None:
        if self._hold_pos is None:
            speed = math.sqrt(vel[0] ** 2 + vel[1] ** 2 + vel[2] ** 2)
            if self.landed or speed < 0.3:
                self._hold_pos = (pos[0], pos[1], min(0.0, pos[2]))
            else:  # brake first, then hold where the vehicle stopped
                self._ctrl((False, False, False), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
                return
        self._ctrl((True, True, True), self._hold_pos, (0.0, 0.0, 0.0))

    def _do_land(self, pos: list[float]) -> None:
        if self._land_ne is None:
            self._land_ne = (pos[0], pos[1])
        height = -pos[2]
        f = self.flavour
        speed = f.land_speed_m_s(self.params) if height < 10.0 else f.max_down_m_s(self.params)
        self._ctrl(
            (True, True, False), (self._land_ne[0], self._land_ne[1], 0.0), (0.0, 0.0, speed)
        )

    def _do_takeoff(self, pos: list[float]) -> bool:
        """Climb to the takeoff altitude; True once it is reached."""
        alt = self._takeoff_alt_m
        assert alt is not None
        if self._takeoff_ne is None:
            self._takeoff_ne = (pos[0], pos[1])
        self.fleet.max_up[self.index] = self.flavour.takeoff_speed_m_s(self.params)
        self._ctrl(
            (True, True, True), (self._takeoff_ne[0], self._takeoff_ne[1], -alt), (0.0, 0.0, 0.0)
        )
        if abs(pos[2] + alt) < 0.15:
            self._apply_limits()
            return True
        return False

    def _takeoff_target(self) -> tuple[float, float, float]:
        assert self._takeoff_ne is not None and self._takeoff_alt_m is not None
        return (self._takeoff_ne[0], self._takeoff_ne[1], -self._takeoff_alt_m)

    def _do_rtl(self, pos: list[float]) -> None:
        if self.landed and not self.airborne:  # RTL on the ground: stay there
            self._do_land(pos)
            return
        home_n, home_e = self.spawn_ne_m
        rtl_alt = self.flavour.rtl_alt_m(self.params)
        dist = math.hypot(pos[0] - home_n, pos[1] - home_e)
        if self._rtl_phase == "climb":
            if dist < 1.0 or -pos[2] >= rtl_alt - 0.3:
                self._rtl_phase = "return"
                self._hold_pos = (pos[0], pos[1], min(pos[2], -rtl_alt) if dist >= 1.0 else pos[2])
            else:
                if self._hold_pos is None:
                    self._hold_pos = (pos[0], pos[1], -rtl_alt)
                self._ctrl((True, True, True), self._hold_pos, (0.0, 0.0, 0.0))
                return
        if self._rtl_phase == "return":
            assert self._hold_pos is not None
            alt_d = self._hold_pos[2]
            self._ctrl((True, True, True), (home_n, home_e, alt_d), (0.0, 0.0, 0.0))
            if dist < 0.5:
                self._rtl_phase = "land"
                self._land_ne = (home_n, home_e)
            return
        self._do_land(pos)

    def _apply_setpoint(self, sp: Setpoint, pos: list[float]) -> None:
        tgt = tuple(sp.pos[k] if sp.pos_mask[k] else pos[k] for k in range(3))
        vel = tuple(sp.vel[k] if sp.vel_mask[k] else 0.0 for k in range(3))
        if sp.yaw_rad is not None:
            self._ctrl(sp.pos_mask, tgt, vel, YAW_TARGET, sp.yaw_rad)  # type: ignore[arg-type]
        elif sp.yaw_rate_rad_s is not None:
            self._ctrl(sp.pos_mask, tgt, vel, YAW_RATE, sp.yaw_rate_rad_s)  # type: ignore[arg-type]
        else:
            self._ctrl(sp.pos_mask, tgt, vel)  # type: ignore[arg-type]

    def _do_external(self, pos: list[float], vel: list[float]) -> None:
        f = self.flavour
        sp = self.setpoint
        if f.name == "px4":
            if not self.setpoint_fresh():
                self._failsafe_to(f.hold_mode, "offboard setpoints lost")
                self._do_hold(pos, vel)
                return
            assert sp is not None
            self._apply_setpoint(sp, pos)
            return
        # ArduCopter GUIDED
        if self._takeoff_alt_m is not None:
            if self._do_takeoff(pos):
                self._hold_pos = self._takeoff_target()
                self._takeoff_alt_m = None
            return
        usable = sp is not None and sp.time_s >= self.mode_entered_s and not self.landed
        if usable:
            assert sp is not None
            uses_velocity = any(sp.vel_mask) and not all(sp.pos_mask)
            if uses_velocity and self.now_s - sp.time_s > f.setpoint_timeout_s(self.params):
                self._do_hold(pos, vel)  # GUID_TIMEOUT: stop and hold
                return
            self._hold_pos = None
            self._apply_setpoint(sp, pos)
            return
        self._do_hold(pos, vel)

    def update(self, pos: list[float], vel: list[float], on_ground: bool, dt_s: float) -> None:
        """One autopilot tick: landed detection, failsafes, and the mode's control targets."""
        now = self.now_s
        self.landed = on_ground and abs(vel[2]) < 0.3
        if self.armed:
            self.battery = max(0.0, self.battery - dt_s / BATTERY_ENDURANCE_S)
            if -pos[2] > 0.5:
                self.airborne = True
            if self.airborne and self.landed:
                if self._landed_since is None:
                    self._landed_since = now
                elif now - self._landed_since >= self.flavour.disarm_delay_s(
                    self.params, self.mode.name
                ):
                    self.disarm(False, "landed")
            else:
                self._landed_since = None
            action, timeout_s = self.flavour.gcs_failsafe(self.params)
            if (
                action is not None
                and not self.gcs_failsafe_active
                and self.last_gcs_heartbeat_s is not None
                and not self.landed
                and now - self.last_gcs_heartbeat_s > timeout_s
            ):
                self.gcs_failsafe_active = True
                self._failsafe_to(action, "GCS heartbeat lost")
        if not self.armed:
            self._ctrl((False, False, False), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            self.landed_state = (
                M.MAV_LANDED_STATE_ON_GROUND if on_ground else M.MAV_LANDED_STATE_IN_AIR
            )
            return
        b = self.mode.behaviour
        if b == "hold":
            self._do_hold(pos, vel)
        elif b == "external":
            self._do_external(pos, vel)
        elif b == "takeoff":
            if self._takeoff_alt_m is None:
                self._takeoff_alt_m = float(self.params.get("MIS_TAKEOFF_ALT", 2.5))
            if self._do_takeoff(pos):
                target = self._takeoff_target()
                self._enter_mode(self.flavour.mode(self.flavour.hold_mode))
                self._hold_pos = target
        elif b == "land":
            self._do_land(pos)
        elif b == "rtl":
            self._do_rtl(pos)
        if self.landed:
            self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        elif b == "land" or (b == "rtl" and self._rtl_phase == "land"):
            self.landed_state = M.MAV_LANDED_STATE_LANDING
        elif self._takeoff_alt_m is not None:
            self.landed_state = M.MAV_LANDED_STATE_TAKEOFF
        else:
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR
