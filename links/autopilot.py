"""One class per autopilot firmware: how modes are named and encoded, and how arm, takeoff,
offboard/guided, hold, land and RTL are carried out on PX4 and on ArduPilot (Copter).

The link provides the primitives (commands with ACK, mode switching, waiting on observed
state, the setpoint streamer), as :class:`VehicleControl` names them; the classes here only
decide the order and the encoding, which is where the two firmwares differ. This module
imports no link: ``links.vehicle_link.MavlinkVehicleLink`` is one ``VehicleControl``.
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from typing import ClassVar, Protocol

from links.errors import LinkError

log = logging.getLogger(__name__)

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

MAV_CMD_NAV_TAKEOFF = 22


class _WarmupConfig(Protocol):
    @property
    def offboard_warmup_s(self) -> float: ...


class VehicleControl(Protocol):
    """The primitives of a vehicle link that the firmware classes drive."""

    @property
    def sysid(self) -> int: ...

    @property
    def config(self) -> _WarmupConfig: ...

    @property
    def mode(self) -> str: ...

    @property
    def home_amsl_m(self) -> float | None: ...

    def command(self, command: int, *, param1: float = 0.0, param2: float = 0.0,
                param3: float = 0.0, param4: float = 0.0, param5: float = 0.0,
                param6: float = 0.0, param7: float = 0.0, timeout_s: float | None = None,
                retries: int | None = None) -> None: ...

    def set_mode(self, name: str) -> None: ...

    def set_armed(self, armed: bool, *, force: bool = False) -> None: ...

    def wait_altitude(self, alt_m: float, timeout_s: float) -> None: ...

    def wait_setpoints_sent(self, duration_s: float) -> None: ...

    def ensure_streaming(self) -> None: ...

    def stream_zero_velocity(self) -> None: ...

    def stop_streaming(self) -> None: ...


class Autopilot(ABC):
    """Firmware-specific behaviour behind one interface (Skybrush-style driver split)."""

    flavour: ClassVar[str]
    offboard_mode: ClassVar[str]
    hold_mode: ClassVar[str]
    land_mode: ClassVar[str]
    rtl_mode: ClassVar[str]

    @abstractmethod
    def mode_name(self, base_mode: int, custom_mode: int) -> str:
        """Human-readable mode from a HEARTBEAT's ``base_mode`` and ``custom_mode``."""

    @abstractmethod
    def custom_mode(self, name: str) -> int:
        """The HEARTBEAT ``custom_mode`` value of mode ``name`` (raises LinkError if unknown)."""

    @abstractmethod
    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        """MAV_CMD_DO_SET_MODE param1..param3 selecting mode ``name``."""

    @property
    def mode_names(self) -> list[str]:
        return sorted(self._modes())

    @abstractmethod
    def _modes(self) -> dict[str, int]: ...

    # -- behaviours -------------------------------------------------------------------------
    def arm(self, link: VehicleControl) -> None:
        link.set_armed(True)

    @abstractmethod
    def takeoff(self, link: VehicleControl, alt_m: float, timeout_s: float) -> None: ...

    @abstractmethod
    def start_offboard(self, link: VehicleControl) -> None: ...

    def hold(self, link: VehicleControl) -> None:
        link.stop_streaming()
        link.set_mode(self.hold_mode)

    def land(self, link: VehicleControl) -> None:
        link.stop_streaming()
        link.set_mode(self.land_mode)

    def rtl(self, link: VehicleControl) -> None:
        link.stop_streaming()
        link.set_mode(self.rtl_mode)

    def _unknown(self, name: str) -> LinkError:
        known = ", ".join(self.mode_names)
        return LinkError(f"{self.flavour}: unknown mode {name!r}; known: {known}")


# PX4: custom_mode = main_mode << 16 | sub_mode << 24 (px4_custom_mode.h).
_PX4_MAIN = {
    "MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
    "STABILIZED": 7, "RATTITUDE": 8,
}
# AUTO sub modes, named as MAVSDK and QGroundControl show them (AUTO.LOITER is "HOLD").
_PX4_AUTO_SUB = {
    "READY": 1, "TAKEOFF": 2, "HOLD": 3, "MISSION": 4, "RTL": 5, "LAND": 6,
    "FOLLOW_ME": 8, "PRECISION_LAND": 9,
}


def _px4_modes() -> dict[str, int]:
    modes = {name: main << 16 for name, main in _PX4_MAIN.items() if name != "AUTO"}
    for sub_name, sub in _PX4_AUTO_SUB.items():
        modes[sub_name] = (_PX4_MAIN["AUTO"] << 16) | (sub << 24)
    return modes


class Px4Autopilot(Autopilot):
    """PX4: setpoints must already stream before OFFBOARD is accepted; takeoff altitude
    in MAV_CMD_NAV_TAKEOFF is AMSL (home altitude + the requested height)."""

    flavour = "px4"
    offboard_mode = "OFFBOARD"
    hold_mode = "HOLD"
    land_mode = "LAND"
    rtl_mode = "RTL"
    _MODES: ClassVar[dict[str, int]] = _px4_modes()
    _BY_VALUE: ClassVar[dict[int, str]] = {v: k for k, v in _MODES.items()}

    def _modes(self) -> dict[str, int]:
        return self._MODES

    def mode_name(self, base_mode: int, custom_mode: int) -> str:
        if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return "UNKNOWN"
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        if main != _PX4_MAIN["AUTO"]:
            sub = 0  # sub mode is meaningful for AUTO only
        return self._BY_VALUE.get((main << 16) | (sub << 24), f"PX4({main},{sub})")

    def custom_mode(self, name: str) -> int:
        try:
            return self._MODES[name]
        except KeyError:
            raise self._unknown(name) from None

    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        value = self.custom_mode(name)
        main = (value >> 16) & 0xFF
        sub = (value >> 24) & 0xFF
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))

    def takeoff(self, link: VehicleControl, alt_m: float, timeout_s: float) -> None:
        home_amsl_m = link.home_amsl_m
        # Without a global position PX4 would need AMSL we cannot compute; NaN means
        # "use MIS_TAKEOFF_ALT", which is wrong for us, so refuse loudly instead.
        if home_amsl_m is None:
            raise LinkError(
                f"vehicle {link.sysid}: no GLOBAL_POSITION_INT yet, cannot compute the AMSL "
                "takeoff altitude PX4 expects"
            )
        # NaN = "unchanged" for yaw (param4) and "here" for latitude/longitude (5, 6), as
        # MAVSDK and QGroundControl send it; a 0 would mean north and the 0,0 position.
        nan = math.nan
        link.command(MAV_CMD_NAV_TAKEOFF, param4=nan, param5=nan, param6=nan,
                     param7=home_amsl_m + alt_m)
        link.wait_altitude(alt_m, timeout_s)

    def start_offboard(self, link: VehicleControl) -> None:
        # PX4 rejects OFFBOARD unless a setpoint stream (> 2 Hz) is already flowing.
        link.ensure_streaming()
        link.wait_setpoints_sent(link.config.offboard_warmup_s)
        link.set_mode(self.offboard_mode)


# ArduCopter flight modes (ArduCopter/mode.h).
_COPTER_MODES = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5,
    "RTL": 6, "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14,
    "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17, "THROW": 18, "AVOID_ADSB": 19,
    "GUIDED_NOGPS": 20, "SMART_RTL": 21,
}


class ArduPilotAutopilot(Autopilot):
    """ArduCopter: arm and take off in GUIDED (NAV_TAKEOFF altitude is relative); velocity
    setpoints are obeyed only in GUIDED and for GUID_TIMEOUT (3 s) each."""

    flavour = "ardupilot"
    offboard_mode = "GUIDED"
    hold_mode = "BRAKE"
    land_mode = "LAND"
    rtl_mode = "RTL"
    _BY_VALUE: ClassVar[dict[int, str]] = {v: k for k, v in _COPTER_MODES.items()}

    def _modes(self) -> dict[str, int]:
        return _COPTER_MODES

    def mode_name(self, base_mode: int, custom_mode: int) -> str:
        return self._BY_VALUE.get(custom_mode, f"MODE({custom_mode})")

    def custom_mode(self, name: str) -> int:
        try:
            return _COPTER_MODES[name]
        except KeyError:
            raise self._unknown(name) from None

    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(self.custom_mode(name)), 0.0)

    def arm(self, link: VehicleControl) -> None:
        if link.mode != self.offboard_mode:
            link.set_mode(self.offboard_mode)
        link.set_armed(True)

    def takeoff(self, link: VehicleControl, alt_m: float, timeout_s: float) -> None:
        if link.mode != self.offboard_mode:
            link.set_mode(self.offboard_mode)
        link.command(MAV_CMD_NAV_TAKEOFF, param7=alt_m)
        link.wait_altitude(alt_m, timeout_s)

    def start_offboard(self, link: VehicleControl) -> None:
        if link.mode != self.offboard_mode:
            link.set_mode(self.offboard_mode)
        link.ensure_streaming()

    def hold(self, link: VehicleControl) -> None:
        # In GUIDED a zero velocity holds position and keeps the GCS in control.
        if link.mode == self.offboard_mode:
            link.stream_zero_velocity()
        else:
            super().hold(link)


def autopilot_for(heartbeat_autopilot: int) -> Autopilot | None:
    """The firmware class for a HEARTBEAT ``autopilot`` field, None if unsupported."""
    if heartbeat_autopilot == MAV_AUTOPILOT_PX4:
        return Px4Autopilot()
    if heartbeat_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilotAutopilot()
    return None
