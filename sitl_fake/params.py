"""The emulated autopilots' parameters: names, types, defaults and ranges as the firmware has them.

A PARAM_SET outside a parameter's range (or not finite) is refused and the parameter keeps
its value; the vehicle answers with PARAM_VALUE carrying the unchanged value, as PX4 does, so a
GCS waiting for the echo learns at once that its value did not take. Ranges follow the
firmware's parameter metadata (PX4 ``@min``/``@max``, ArduPilot ``@Range``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake.errors import SitlConfigError

INT32 = mavlink2.MAV_PARAM_TYPE_INT32
REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ``default`` within ``[min_value, max_value]``, of MAV_PARAM_TYPE ``ptype``."""

    name: str
    default: float | int
    ptype: int
    min_value: float
    max_value: float
    unit: str = ""

    def __post_init__(self) -> None:
        if not 1 <= len(self.name) <= 16:
            raise SitlConfigError(f"parameter name {self.name!r} must be 1..16 characters")
        if self.ptype not in (INT32, REAL32):
            raise SitlConfigError(f"{self.name}: type must be INT32 or REAL32")
        if not self.min_value <= self.default <= self.max_value:
            raise SitlConfigError(f"{self.name}: default {self.default} outside "
                                  f"[{self.min_value}, {self.max_value}]")

    def refusal(self, value: float | int) -> str | None:
        """Why ``value`` is refused, or None when it is accepted."""
        if not math.isfinite(value):
            return "not a finite number"
        if not self.min_value <= value <= self.max_value:
            return f"{value:g} outside [{self.min_value:g}, {self.max_value:g}]{self.unit}"
        return None


class Parameters(Mapping[str, float | int]):
    """A vehicle's parameter values, in a fixed order (PARAM_VALUE's ``param_index``)."""

    def __init__(self, specs: Iterable[ParamSpec]) -> None:
        self.specs = {s.name: s for s in specs}
        self.names = list(self.specs)
        self._values: dict[str, float | int] = {s.name: s.default for s in self.specs.values()}

    def __getitem__(self, name: str) -> float | int:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def set(self, name: str, value: float | int) -> str | None:
        """Set ``name`` to ``value`` unless it is out of range; the refusal reason, or None."""
        reason = self.specs[name].refusal(value)
        if reason is None:
            self._values[name] = value
        return reason


def _specs(*rows: tuple[str, float | int, int, float, float, str]) -> dict[str, ParamSpec]:
    return {r[0]: ParamSpec(*r) for r in rows}


PX4_PARAMS = _specs(
    ("COM_OF_LOSS_T", 1.0, REAL32, 0.0, 60.0, " s"),
    ("COM_DL_LOSS_T", 10, INT32, 5, 300, " s"),
    ("NAV_DLL_ACT", 0, INT32, 0, 6, ""),
    ("COM_DISARM_LAND", 2.0, REAL32, -1.0, 20.0, " s"),
    ("MPC_XY_VEL_MAX", 12.0, REAL32, 0.0, 20.0, " m/s"),
    ("MPC_Z_VEL_MAX_UP", 3.0, REAL32, 0.5, 8.0, " m/s"),
    ("MPC_Z_VEL_MAX_DN", 1.5, REAL32, 0.5, 4.0, " m/s"),
    ("MPC_ACC_HOR", 3.0, REAL32, 2.0, 15.0, " m/s^2"),
    ("MPC_LAND_SPEED", 0.7, REAL32, 0.6, 4.0, " m/s"),
    ("MPC_TKO_SPEED", 1.5, REAL32, 1.0, 5.0, " m/s"),
    ("MIS_TAKEOFF_ALT", 2.5, REAL32, 0.0, 80.0, " m"),
    ("RTL_RETURN_ALT", 30.0, REAL32, 0.0, 150.0, " m"),
    ("SYS_AUTOSTART", 4001, INT32, 0, 9999999, ""),
)
"""PX4 v1.14 (units in the firmware's own: seconds, metres, m/s)."""

ARDUCOPTER_PARAMS = _specs(
    ("GUID_TIMEOUT", 3.0, REAL32, 0.1, 5.0, " s"),
    ("FS_GCS_ENABLE", 0, INT32, 0, 7, ""),
    ("FS_GCS_TIMEOUT", 5.0, REAL32, 2.0, 120.0, " s"),
    ("DISARM_DELAY", 10, INT32, 0, 127, " s"),
    ("WPNAV_SPEED", 1000.0, REAL32, 10.0, 2000.0, " cm/s"),
    ("WPNAV_SPEED_UP", 250.0, REAL32, 10.0, 1000.0, " cm/s"),
    ("WPNAV_SPEED_DN", 150.0, REAL32, 10.0, 500.0, " cm/s"),
    ("WPNAV_ACCEL", 250.0, REAL32, 50.0, 500.0, " cm/s^2"),
    ("LAND_SPEED", 50.0, REAL32, 30.0, 200.0, " cm/s"),
    ("PILOT_TKOFF_ALT", 0.0, REAL32, 0.0, 1000.0, " cm"),
    ("RTL_ALT", 1500.0, REAL32, 200.0, 300000.0, " cm"),
    ("FRAME_CLASS", 1, INT32, 0, 15, ""),
)
"""ArduCopter 4.5 (centimetres and cm/s where the firmware uses them)."""
