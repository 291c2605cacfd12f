"""Unicycle motion model used by the DWA and by the shared intents (the paper's Eq. 9-10).

The horizontal channel is a unicycle in the map frame: heading ``theta`` is measured
counter-clockwise from +x (east), so a *right* (starboard) turn has ``omega < 0``.
Holding ``(v, omega)`` constant from pose ``(x, y, theta)`` gives a circular arc of
radius ``r = |v / omega|`` (a straight line when ``omega = 0``)::

    x(t) = x + v/omega * (sin(theta + omega t) - sin(theta))
    y(t) = y - v/omega * (cos(theta + omega t) - cos(theta))
    theta(t) = theta + omega t

The vertical channel (altitude) is separate and handled by the controller.
Conversions to LOCAL_NED: ``yaw_ned = pi/2 - theta`` and ``yaw_rate_ned = -omega``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.types import Setpoint, VehicleState

_OMEGA_EPS = 1e-9


def arc_poses(
    x_m: float,
    y_m: float,
    theta_rad: float,
    speed_m_s: float,
    omega_rad_s: float,
    times_s: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Closed-form poses (len(times) x 3: x, y, theta) for constant ``(v, omega)``."""
    t = np.asarray(times_s, dtype=float)
    th = theta_rad + omega_rad_s * t
    if abs(omega_rad_s) > _OMEGA_EPS:
        r = speed_m_s / omega_rad_s
        x = x_m + r * (np.sin(th) - math.sin(theta_rad))
        y = y_m - r * (np.cos(th) - math.cos(theta_rad))
    else:
        x = x_m + speed_m_s * t * math.cos(theta_rad)
        y = y_m + speed_m_s * t * math.sin(theta_rad)
    return np.stack([x, y, th], axis=1)


def arc_positions_batch(
    x_m: NDArray[np.float64],
    y_m: NDArray[np.float64],
    theta_rad: NDArray[np.float64],
    speed_m_s: NDArray[np.float64],
    omega_rad_s: NDArray[np.float64],
    times_s: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Positions (N x len(times) x 2) of N unicycles holding their own ``(v, omega)``."""
    t = np.asarray(times_s, dtype=float)[None, :]
    th0 = np.asarray(theta_rad, dtype=float)[:, None]
    v = np.asarray(speed_m_s, dtype=float)[:, None]
    w = np.asarray(omega_rad_s, dtype=float)[:, None]
    x0 = np.asarray(x_m, dtype=float)[:, None]
    y0 = np.asarray(y_m, dtype=float)[:, None]
    turning = np.abs(w) > _OMEGA_EPS
    w_safe = np.where(turning, w, 1.0)
    th = th0 + w * t
    r = v / w_safe
    x_arc = x0 + r * (np.sin(th) - np.sin(th0))
    y_arc = y0 - r * (np.cos(th) - np.cos(th0))
    x_line = x0 + v * t * np.cos(th0)
    y_line = y0 + v * t * np.sin(th0)
    x = np.where(turning, x_arc, x_line)
    y = np.where(turning, y_arc, y_line)
    return np.stack([x, y], axis=2)


def wrap_angle(angle_rad: float) -> float:
    """Angle wrapped into ``[-pi, pi)``."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def theta_to_yaw_ned(theta_rad: float) -> float:
    """Map-frame heading (CCW from east) to NED yaw (clockwise from north)."""
    return wrap_angle(math.pi / 2.0 - theta_rad)


def yaw_ned_to_theta(yaw_rad: float) -> float:
    """NED yaw (clockwise from north) to map-frame heading (CCW from east)."""
    return wrap_angle(math.pi / 2.0 - yaw_rad)


def command_velocity(theta_rad: float, speed_m_s: float, omega_rad_s: float,
                     control_dt_s: float) -> tuple[float, float, float]:
    """The heading the vehicle will have after one control period of ``(v, omega)``, and
    the horizontal velocity along it: (heading, north, east)."""
    heading = theta_rad + omega_rad_s * control_dt_s
    return heading, speed_m_s * math.sin(heading), speed_m_s * math.cos(heading)


def command_to_setpoint(time_s: float, theta_rad: float, speed_m_s: float, omega_rad_s: float,
                        climb_m_s: float, control_dt_s: float) -> Setpoint:
    """A LOCAL_NED velocity setpoint for ``(v, omega)``: velocity along the heading the
    vehicle will have after one control period, yaw rate ``-omega`` (NED is clockwise)."""
    heading, north, east = command_velocity(theta_rad, speed_m_s, omega_rad_s, control_dt_s)
    return Setpoint(time_s=time_s, velocity_ned_m_s=(north, east, -climb_m_s),
                    yaw_rate_rad_s=-omega_rad_s, yaw_rad=theta_to_yaw_ned(heading))


def heading_from_state(state: VehicleState, min_speed_m_s: float = 0.2) -> float:
    """Map-frame heading: the velocity direction when moving, else the yaw."""
    vn, ve = state.velocity_ned_m_s[0], state.velocity_ned_m_s[1]
    if math.hypot(vn, ve) >= min_speed_m_s:
        return math.atan2(vn, ve)
    return yaw_ned_to_theta(state.yaw_rad)
