"""What the control loop takes its own vehicles to be, each tick.

:class:`OwnFleet` turns the states the caller feeds :class:`gcs.controller.SwarmController`
(the simulator's kinematics, ``swarm run``'s MAVLink telemetry) into what the loop plans
on: each vehicle's position smoothed by :class:`planner.jitter.ReportSmoother` (the report
itself when it does not jitter) and the shield's allowance for the error left, the
planner's heading and the DWA window's centre (the last command where the vehicle
follows it, else the measurement), and each vehicle's speed, acceleration and climb
limits. It owns the smoother's memory and the limits' cache; the commands' memory is the
vehicles' :class:`gcs.controller_types.VehicleStatus`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from gcs.controller_types import VehicleSpec, VehicleStatus
from planner.dwa import DwaParams
from planner.jitter import ReportSmoother
from planner.motion import heading_from_state, wrap_angle
from planner.types import VehicleState


class OwnFleet:
    """The fleet's own vehicles as the loop sees them (module docstring)."""

    def __init__(self, specs: Mapping[int, VehicleSpec], dwa: DwaParams,
                 jitter_sigmas: float) -> None:
        self.specs = specs
        self.dwa = dwa
        self.jitter_sigmas = jitter_sigmas
        # a noisy position is smoothed, and the shield keeps its remaining error on top of
        # its margin (on the exact field, noise of 0.05 m put discs 1-2 mm into walls: 4
        # in swarm stress's 120; twice the raw noise kept shut the doors of 1 m maps)
        self.smoother = ReportSmoother()
        self.allowance_m: dict[int, float] = {}
        """vehicle -> what the shield keeps on top of its margin (``jitter_sigmas`` times
        the error left in its smoothed position)"""
        self._limits_cache: tuple[tuple[int, ...], tuple[NDArray[np.float64], ...]] | None = None

    def limits(self, ids: Sequence[int]) -> tuple[NDArray[np.float64], ...]:
        """Each vehicle's speed, acceleration and climb limits: its own where it has one
        below the fleet's (the DWA's), else the fleet's."""
        p = self.dwa
        fleet = (p.max_speed_m_s, p.max_accel_m_s2, p.max_climb_rate_m_s)
        names = ("max_speed_m_s", "max_accel_m_s2", "max_climb_m_s")
        key = tuple(ids)
        cached = self._limits_cache
        if cached is None or cached[0] != key:  # the same vehicles as last tick, mostly
            out = np.array([[min(f, getattr(self.specs[v], n) or f)
                             for n, f in zip(names, fleet, strict=True)]
                            for v in ids], dtype=float).reshape(len(ids), 3)
            out.setflags(write=False)
            cached = self._limits_cache = (key, (out[:, 0], out[:, 1], out[:, 2]))
        return cached[1]

    def smoothed(self, ids: list[int], states: Mapping[int, VehicleState]
                 ) -> Mapping[int, VehicleState]:
        """The states with each position as :class:`planner.jitter.ReportSmoother`
        smooths it (the same states when nothing jitters); updates each vehicle's
        :attr:`allowance_m`."""
        sts = [states[v] for v in ids]
        raw = np.array([(st.time_s, st.position_ned_m[1], st.position_ned_m[0],
                         st.velocity_ned_m_s[1], st.velocity_ned_m_s[0]) for st in sts],
                       dtype=float).reshape(len(ids), 5)
        est, sigma = self.smoother.update(ids, raw[:, 0], raw[:, 1:3], raw[:, 3:5])
        out: dict[int, VehicleState] | None = None
        for k, vid in enumerate(ids):
            self.allowance_m[vid] = self.jitter_sigmas * float(sigma[k])
            east, north = float(est[k, 0]), float(est[k, 1])
            if east != raw[k, 1] or north != raw[k, 2]:
                if out is None:
                    out = dict(states)
                out[vid] = sts[k].moved_to((north, east, sts[k].position_ned_m[2]))
        return states if out is None else out

    def kinematics(self, ids: list[int], states: Mapping[int, VehicleState],
                   status: Mapping[int, VehicleStatus]) -> tuple[NDArray[np.float64], ...]:
        """Positions, planner heading, window centre speed and omega, altitude."""
        p = self.dwa
        n = len(ids)
        own_v, own_a, _ = self.limits(ids)
        own_v_l, own_a_l = own_v.tolist(), own_a.tolist()
        rows: list[tuple[float, float, float, float, float, float]] = []
        for k, vid in enumerate(ids):
            st = states[vid]
            s = status[vid]
            north, east, down = st.position_ned_m
            speed = st.speed_m_s
            measured = heading_from_state(st)
            if s.theta_cmd_rad is None or (
                    speed >= 0.3 and abs(wrap_angle(measured - s.theta_cmd_rad)) > math.pi / 3):
                # no command yet, or the vehicle does not follow it: trust the measurement
                rows.append((east, north, measured, min(speed, own_v_l[k]), 0.0, -down))
            else:
                dv = own_a_l[k] * p.control_dt_s
                rows.append((east, north, s.theta_cmd_rad,
                             min(max(s.speed_cmd_m_s, speed - dv), speed + dv, own_v_l[k]),
                             s.omega_cmd_rad_s, -down))
        cols = np.ascontiguousarray(np.array(rows, dtype=float).reshape(n, 6).T)
        return cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
