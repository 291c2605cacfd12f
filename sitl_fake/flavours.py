"""Firmware flavours: how PX4 and ArduCopter encode flight modes, and their parameter sets.

Each flavour maps its own mode names to an internal *behaviour* ("hold", "external",
"takeoff", "land", "rtl") that the shared autopilot logic in ``vehicle.py`` implements, and
owns a small set of real parameters (``sitl_fake.params``: names, types, defaults and ranges as
in the firmware) whose values the behaviour reads.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake.params import ARDUCOPTER_PARAMS, INT32, PX4_PARAMS, ParamSpec


@dataclass(frozen=True)
class ModeInfo:
    """One flight mode: its name, its custom_mode encoding and the behaviour it runs."""

    name: str
    custom_mode: int
    behaviour: str
    armable: bool
    base_flags: int


def _px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


_F = mavlink2
_AUTO_FLAGS = _F.MAV_MODE_FLAG_AUTO_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
_STAB = _F.MAV_MODE_FLAG_STABILIZE_ENABLED


class Flavour:
    """Base of the two firmware flavours."""

    name: str = ""
    autopilot: int = 0
    modes: tuple[ModeInfo, ...] = ()
    default_mode: str = ""
    hold_mode: str = ""
    external_mode: str = ""
    takeoff_mode: str | None = None
    land_mode: str = "LAND"
    rtl_mode: str = "RTL"
    # result code for a command refused because of the vehicle's state
    refused_result: int = mavlink2.MAV_RESULT_DENIED
    params: dict[str, ParamSpec] = {}
    # result of ARM_DISARM with a param1 that is neither exactly 1 (arm) nor 0 (disarm)
    bad_arm_param_result: int = mavlink2.MAV_RESULT_DENIED
    capabilities: int = 0
    flight_sw_version: int = 0

    def __init__(self) -> None:
        self._by_name = {m.name: m for m in self.modes}
        self._by_custom = {m.custom_mode: m for m in self.modes}

    def mode(self, name: str) -> ModeInfo:
        return self._by_name[name]

    def mode_from_custom(self, custom_mode: int) -> ModeInfo | None:
        """The mode with this exact custom_mode encoding, or None if it is not emulated."""
        return self._by_custom.get(custom_mode)

    def mode_from_do_set_mode(self, param2: float, param3: float) -> ModeInfo | None:
        """Decode MAV_CMD_DO_SET_MODE's custom-mode parameters."""
        raise NotImplementedError

    # parameter encoding in PARAM_VALUE / PARAM_SET
    def encode_param(self, value: float | int, ptype: int) -> float:
        return float(value)

    def decode_param(self, wire_value: float, ptype: int) -> float | int:
        if ptype == INT32 and math.isfinite(wire_value):
            return int(round(wire_value))
        return float(wire_value)  # a non-finite value is refused by the parameter's range

    # what the behaviour reads from the parameters (all SI)
    def max_xy_speed_m_s(self, p: Mapping[str, float | int]) -> float:
        raise NotImplementedError

    def max_up_m_s(self, p: Mapping[str, float | int]) -> float:
        raise NotImplementedError

    def max_down_m_s(self, p: Mapping[str, float | int]) -> float:
        raise NotImplementedError

    def accel_m_s2(self, p: Mapping[str, float | int]) -> float:
        raise NotImplementedError

    def land_speed_m_s(self, p: Mapping[str, float | int]) -> float:
        raise NotImplementedError

    def takeoff_speed_m_s(self, p: Mapping[str, float | int]) -> float:
        raise NotImplementedError

    def rtl_alt_m(self, p: Mapping[str, float | int]) -> float:
        raise NotImplementedError

    def setpoint_timeout_s(self, p: Mapping[str, float | int]) -> float:
        raise NotImplementedError

    def gcs_failsafe(self, p: Mapping[str, float | int]) -> tuple[str | None, float]:
        """(mode to switch to on GCS heartbeat loss or None if disabled, timeout in seconds)."""
        raise NotImplementedError

    def disarm_delay_s(self, p: Mapping[str, float | int], mode: str) -> float:
        raise NotImplementedError


class Px4(Flavour):
    """PX4: custom_mode = main_mode << 16 | sub_mode << 24; offboard = main mode 6."""

    name = "px4"
    autopilot = mavlink2.MAV_AUTOPILOT_PX4
    modes = (
        ModeInfo(
            "POSCTL", _px4_mode(3), "hold", True, _STAB | _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        ),
        ModeInfo("HOLD", _px4_mode(4, 3), "hold", True, _STAB | _AUTO_FLAGS),
        ModeInfo("TAKEOFF", _px4_mode(4, 2), "takeoff", True, _STAB | _AUTO_FLAGS),
        ModeInfo("RTL", _px4_mode(4, 5), "rtl", False, _STAB | _AUTO_FLAGS),
        ModeInfo("LAND", _px4_mode(4, 6), "land", True, _STAB | _AUTO_FLAGS),
        ModeInfo(
            "OFFBOARD", _px4_mode(6), "external", True, _STAB | _F.MAV_MODE_FLAG_GUIDED_ENABLED
        ),
    )
    default_mode = "HOLD"
    hold_mode = "HOLD"
    external_mode = "OFFBOARD"
    takeoff_mode = "TAKEOFF"
    refused_result = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    params = PX4_PARAMS
    capabilities = (
        mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    )
    flight_sw_version = (1 << 24) | (14 << 16) | (0 << 8) | 255

    def mode_from_do_set_mode(self, param2: float, param3: float) -> ModeInfo | None:
        main = int(param2) if math.isfinite(param2) else -1
        sub = int(param3) if math.isfinite(param3) else 0
        if main != 4:
            sub = 0
        return self.mode_from_custom(_px4_mode(main, sub))

    def encode_param(self, value: float | int, ptype: int) -> float:
        if ptype == INT32:  # PX4 sends int32 values bytewise in the float field
            return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
        return float(value)

    def decode_param(self, wire_value: float, ptype: int) -> float | int:
        if ptype == INT32:
            return int(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return float(wire_value)

    def max_xy_speed_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["MPC_XY_VEL_MAX"])

    def max_up_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["MPC_Z_VEL_MAX_UP"])

    def max_down_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["MPC_Z_VEL_MAX_DN"])

    def accel_m_s2(self, p: Mapping[str, float | int]) -> float:
        return float(p["MPC_ACC_HOR"])

    def land_speed_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["MPC_LAND_SPEED"])

    def takeoff_speed_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["MPC_TKO_SPEED"])

    def rtl_alt_m(self, p: Mapping[str, float | int]) -> float:
        return float(p["RTL_RETURN_ALT"])

    def setpoint_timeout_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["COM_OF_LOSS_T"])

    def gcs_failsafe(self, p: Mapping[str, float | int]) -> tuple[str | None, float]:
        action = {1: "HOLD", 2: "RTL", 3: "LAND"}.get(int(p["NAV_DLL_ACT"]))
        return action, float(p["COM_DL_LOSS_T"])

    def disarm_delay_s(self, p: Mapping[str, float | int], mode: str) -> float:
        delay_s = float(p["COM_DISARM_LAND"])
        return math.inf if delay_s < 0 else delay_s  # negative: never disarm on landing


class ArduCopter(Flavour):
    """ArduCopter: custom_mode is the mode number (GUIDED = 4)."""

    name = "ardupilot"
    autopilot = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    modes = (
        ModeInfo("STABILIZE", 0, "hold", True, _STAB | _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED),
        ModeInfo("GUIDED", 4, "external", True, _STAB | _F.MAV_MODE_FLAG_GUIDED_ENABLED),
        ModeInfo("LOITER", 5, "hold", True, _STAB | _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED),
        ModeInfo("RTL", 6, "rtl", False, _STAB | _AUTO_FLAGS),
        ModeInfo("LAND", 9, "land", False, _STAB | _AUTO_FLAGS),
        ModeInfo("BRAKE", 17, "hold", True, _STAB | _F.MAV_MODE_FLAG_GUIDED_ENABLED),
    )
    default_mode = "STABILIZE"
    hold_mode = "LOITER"
    external_mode = "GUIDED"
    takeoff_mode = None
    refused_result = mavlink2.MAV_RESULT_FAILED
    bad_arm_param_result = mavlink2.MAV_RESULT_FAILED
    params = ARDUCOPTER_PARAMS
    capabilities = (
        mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    )
    flight_sw_version = (4 << 24) | (5 << 16) | (0 << 8) | 255

    def mode_from_do_set_mode(self, param2: float, param3: float) -> ModeInfo | None:
        return self.mode_from_custom(int(param2)) if math.isfinite(param2) else None

    def max_xy_speed_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["WPNAV_SPEED"]) / 100.0

    def max_up_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["WPNAV_SPEED_UP"]) / 100.0

    def max_down_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["WPNAV_SPEED_DN"]) / 100.0

    def accel_m_s2(self, p: Mapping[str, float | int]) -> float:
        return float(p["WPNAV_ACCEL"]) / 100.0

    def land_speed_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["LAND_SPEED"]) / 100.0

    def takeoff_speed_m_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["WPNAV_SPEED_UP"]) / 100.0

    def rtl_alt_m(self, p: Mapping[str, float | int]) -> float:
        return float(p["RTL_ALT"]) / 100.0

    def setpoint_timeout_s(self, p: Mapping[str, float | int]) -> float:
        return float(p["GUID_TIMEOUT"])

    def gcs_failsafe(self, p: Mapping[str, float | int]) -> tuple[str | None, float]:
        enable = int(p["FS_GCS_ENABLE"])
        action = None if enable == 0 else ("LAND" if enable == 5 else "RTL")
        return action, float(p["FS_GCS_TIMEOUT"])

    def disarm_delay_s(self, p: Mapping[str, float | int], mode: str) -> float:
        # LAND and RTL disarm right after touchdown; other modes wait DISARM_DELAY.
        return 1.0 if mode in ("LAND", "RTL") else float(p["DISARM_DELAY"])


def make_flavour(name: str) -> Flavour:
    """The flavour called ``name`` ("px4" or "ardupilot")."""
    if name == "px4":
        return Px4()
    if name in ("ardupilot", "arducopter", "apm"):
        return ArduCopter()
    from sitl_fake.errors import SitlConfigError

    raise SitlConfigError(f"unknown autopilot {name!r} (expected 'px4' or 'ardupilot')")
