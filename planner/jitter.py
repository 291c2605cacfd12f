"""How far a vehicle's reported position can be trusted: its measured jitter.

A position estimate that jumps about the way its own velocity says the vehicle moved is
noisy by that much, and a shield that keeps a fixed margin from the walls on such an
estimate keeps it only on average. :class:`PositionJitter` measures, per vehicle, the
residual of every reported position against the previous one moved on by the mean of
the two reported velocities (exact for a constant acceleration), and keeps a running
mean of its square. With white noise of standard deviation ``s`` per axis on the
position, the residual's mean square is ``4 s^2`` over the two axes (two samples'
noise each), so ``sqrt(mean / 4)`` estimates ``s``; a smooth estimate (an autopilot's
filter, the noise-free simulation) gives about zero.

Pure: no clock (the states' own times), no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.errors import ConfigError


@dataclass
class _Track:
    time_s: float
    x_m: float
    y_m: float
    vx_m_s: float
    vy_m_s: float
    mean_sq_m2: float
    samples: int


class PositionJitter:
    """Per vehicle, the standard deviation (m, per axis) of its reported position about
    its reported motion, averaged over about ``window_s``. A gap longer than ``gap_s``
    between two reports (or time going back) starts the residuals afresh but keeps the
    estimate; until ``min_samples`` residuals are in, the estimate is ``prior_m``."""

    def __init__(self, window_s: float = 2.0, gap_s: float = 1.0,
                 min_samples: int = 5, prior_m: float = 0.0) -> None:
        if not (window_s > 0 and gap_s > 0 and min_samples >= 1 and prior_m >= 0):
            raise ConfigError("PositionJitter: window_s and gap_s must be > 0, "
                              "min_samples >= 1, prior_m >= 0")
        self.window_s, self.gap_s = window_s, gap_s
        self.min_samples, self.prior_m = min_samples, prior_m
        self._tracks: dict[int, _Track] = {}

    def update(self, vehicle_id: int, time_s: float, x_m: float, y_m: float,
               vx_m_s: float, vy_m_s: float) -> float:
        """Take one report (map frame); the vehicle's jitter estimate after it."""
        tr = self._tracks.get(vehicle_id)
        if tr is None:
            self._tracks[vehicle_id] = _Track(time_s, x_m, y_m, vx_m_s, vy_m_s, 0.0, 0)
            return self.prior_m
        dt = time_s - tr.time_s
        if 0.0 < dt <= self.gap_s:
            rx = x_m - tr.x_m - 0.5 * (vx_m_s + tr.vx_m_s) * dt
            ry = y_m - tr.y_m - 0.5 * (vy_m_s + tr.vy_m_s) * dt
            sq = rx * rx + ry * ry
            if math.isfinite(sq):
                tr.samples += 1
                weight = max(min(dt / self.window_s, 1.0), 1.0 / tr.samples)
                tr.mean_sq_m2 += weight * (sq - tr.mean_sq_m2)
        if dt != 0.0:
            tr.time_s, tr.x_m, tr.y_m, tr.vx_m_s, tr.vy_m_s = time_s, x_m, y_m, vx_m_s, vy_m_s
        return self.sigma_m(vehicle_id)

    def sigma_m(self, vehicle_id: int) -> float:
        """The current estimate (``prior_m`` for a vehicle not yet seen enough)."""
        tr = self._tracks.get(vehicle_id)
        if tr is None or tr.samples < self.min_samples:
            return self.prior_m
        return math.sqrt(tr.mean_sq_m2 / 4.0)
