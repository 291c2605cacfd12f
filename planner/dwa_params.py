"""The DWA's parameters (TOML table ``[dwa]``) and the order in which the compiled
kernel of :mod:`planner.dwa` reads them (:meth:`DwaParams.packed`, the ``_*`` indices).

Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from planner.errors import ConfigError


@dataclass(frozen=True)
class DwaParams:
    """DWA limits, window resolution, horizon and critic weights (TOML table ``[dwa]``)."""

    max_speed_m_s: float = 1.5
    max_yaw_rate_rad_s: float = 1.5
    max_accel_m_s2: float = 2.0
    max_yaw_accel_rad_s2: float = 4.0
    brake_accel_m_s2: float = 2.0
    brake_yaw_accel_rad_s2: float = 4.0
    control_dt_s: float = 0.1
    horizon_s: float = 2.0
    predict_dt_s: float = 0.1
    v_samples: int = 7
    omega_samples: int = 11
    heading_weight: float = 1.0
    clearance_weight: float = 0.25
    velocity_weight: float = 0.4
    progress_weight: float = 1.0
    side_weight: float = 0.4
    clearance_cap_m: float = 1.0
    safety_margin_m: float = 0.3
    veto_time_s: float = 1.0
    lookahead_m: float = 3.0
    goal_tolerance_m: float = 0.3
    max_climb_rate_m_s: float = 1.0
    altitude_gain_1_s: float = 1.0
    closest_ds: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ConfigError(f"[dwa] {f.name} must be a finite number, got {value!r}")
        positive = [
            "max_speed_m_s", "max_yaw_rate_rad_s", "max_accel_m_s2", "max_yaw_accel_rad_s2",
            "brake_accel_m_s2", "brake_yaw_accel_rad_s2", "control_dt_s", "horizon_s",
            "predict_dt_s", "clearance_cap_m", "lookahead_m", "goal_tolerance_m",
            "max_climb_rate_m_s", "altitude_gain_1_s",
        ]
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"[dwa] {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("heading_weight", "clearance_weight", "velocity_weight",
                     "progress_weight", "side_weight", "safety_margin_m", "veto_time_s"):
            if getattr(self, name) < 0:
                raise ConfigError(f"[dwa] {name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("v_samples", "omega_samples"):
            value = getattr(self, name)
            if int(value) != value or value < 2:
                raise ConfigError(f"[dwa] {name} must be an integer >= 2, got {value!r}")
        if self.predict_dt_s > self.horizon_s:
            raise ConfigError("[dwa] predict_dt_s must not exceed horizon_s")

    @property
    def steps(self) -> int:
        """Prediction steps over the horizon."""
        return max(1, int(round(self.horizon_s / self.predict_dt_s)))

    def packed(self) -> NDArray[np.float64]:
        """The numeric parameters in the order the compiled kernel reads them."""
        return np.array([
            self.max_speed_m_s, self.max_yaw_rate_rad_s, self.max_accel_m_s2,
            self.max_yaw_accel_rad_s2, self.brake_accel_m_s2, self.brake_yaw_accel_rad_s2,
            self.control_dt_s, self.predict_dt_s, self.heading_weight, self.clearance_weight,
            self.velocity_weight, self.progress_weight, self.side_weight,
            self.clearance_cap_m, self.safety_margin_m, self.veto_time_s,
            self.goal_tolerance_m, float(self.closest_ds),
        ], dtype=np.float64)


# Indices into ``DwaParams.packed()``.
_VMAX, _WMAX, _ACC, _WACC, _BRK, _WBRK, _DT, _PDT = 0, 1, 2, 3, 4, 5, 6, 7
_WH, _WC, _WV, _WP, _WS, _CCAP, _MARGIN, _VETO, _TOL = 8, 9, 10, 11, 12, 13, 14, 15, 16
_CDS = 17
