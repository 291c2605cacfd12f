"""How far a vehicle's reported position can be trusted, and a steadier one.

A position estimate that jumps about the way its own velocity says the vehicle moved is
noisy by that much, and a shield that keeps a fixed margin from the walls on such an
estimate keeps it only on average: every report that reads the vehicle farther out than
it is lets it close in a little. :class:`ReportSmoother` measures, per vehicle, how its
reports scatter and gives back a position that scatters less.

* **The position's jitter** ``s``: the residual of every reported position against the
  previous one moved on by the mean of the two reported velocities (exact for a
  constant acceleration), its square averaged over about ``jitter_window_s``. With white
  noise of standard deviation ``s`` per axis the residual's mean square is ``4 s^2`` over
  the two axes (two samples' noise each). A smooth estimate (an autopilot's filter, the
  noise-free simulation) gives about zero.
* **The velocity's jitter** ``w``: the change of the reported velocity against the change
  before it (the second difference, scaled for uneven steps). It overestimates ``w``
  while the vehicle manoeuvres, which only makes the smoothing below more cautious.
* **The smoothed position**: the mean of the last ``N`` reports, each carried forward
  to now along the reported velocities. Its error per axis has the variance
  ``s^2 / N + (w dt)^2 (N - 1)(2N - 1) / (6N)`` (the reports' noise averaged, the
  velocities' noise summed on the way forward), least near ``N = sqrt(3) s / (w dt)``;
  ``N`` is the best whole number within ``1 .. max_reports`` and ``window_s``. Below
  ``min_jitter_m`` of jitter (an autopilot's estimate, the noise-free simulation) ``N``
  is 1: the report is passed as it is. A bias ``b`` of the reported velocity puts the
  mean ``b dt (N - 1) / 2`` behind, bounded by the window (a filter with memory would
  carry it on for ever).

The standard deviation of that error (its square root) is what a margin must keep on top
of itself: the shield's jitter allowance (:mod:`gcs.controller`).

Pure: no clock (the reports' own times), no I/O. All of a tick's vehicles in one call.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.errors import ConfigError


def window(s_m: NDArray[np.float64], w_dt_m: NDArray[np.float64], cap: NDArray[np.float64]
           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """How many reports to average (at most ``cap``, at least 1) for a position jitter
    ``s_m`` and a velocity jitter times the step ``w_dt_m`` (arrays alike), and the
    standard deviation of the mean's error per axis (module docstring)."""
    s = np.asarray(s_m, dtype=float)
    w_dt = np.asarray(w_dt_m, dtype=float)

    def error(n: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.sqrt(s * s / n + w_dt * w_dt * (n - 1.0) * (2.0 * n - 1.0) / (6.0 * n))

    # the variance's minimum over a real n is at sqrt(3 s^2 / (w dt)^2 + 1/2); the best
    # whole n is on one side of it or the other
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ratio = s / np.maximum(w_dt, 1e-12)
        best = np.sqrt(3.0 * np.minimum(ratio, 1e6) ** 2 + 0.5)
    lo = np.clip(np.minimum(np.floor(best), cap), 1.0, None)
    hi = np.clip(np.minimum(lo + 1.0, cap), 1.0, None)
    e_lo, e_hi = error(lo), error(hi)
    take_hi = e_hi < e_lo
    return np.where(take_hi, hi, lo), np.where(take_hi, e_hi, e_lo)


class ReportSmoother:
    """Per vehicle, the jitter of its reports and a smoothed position (see the module
    docstring). A report after a gap longer than ``gap_s``, or older than the last one,
    starts the vehicle's window afresh (its jitter estimates stay); a report at the same
    time as the last changes nothing. Until ``min_samples`` residuals are in, the
    position's jitter is ``prior_m`` and nothing is smoothed; nor is anything while the
    jitter is below ``min_jitter_m``."""

    def __init__(self, window_s: float = 1.0, max_reports: int = 10,
                 jitter_window_s: float = 2.0, gap_s: float = 1.0, min_samples: int = 5,
                 prior_m: float = 0.0, min_jitter_m: float = 0.005) -> None:
        if not (window_s > 0 and jitter_window_s > 0 and gap_s > 0 and max_reports >= 1
                and min_samples >= 1 and prior_m >= 0 and min_jitter_m >= 0):
            raise ConfigError("ReportSmoother: window_s, jitter_window_s and gap_s must be "
                              "> 0, max_reports and min_samples >= 1, prior_m and "
                              "min_jitter_m >= 0")
        self.min_jitter_m = min_jitter_m
        self.window_s, self.max_reports = window_s, int(max_reports)
        self.jitter_window_s, self.gap_s = jitter_window_s, gap_s
        self.min_samples, self.prior_m = int(min_samples), prior_m
        self._slot: dict[int, int] = {}
        cap, m = 8, self.max_reports
        nan = math.nan
        self._t = np.full(cap, nan)             # time of the last report
        self._xy = np.zeros((cap, 2))           # last reported position
        self._v = np.zeros((cap, 2))            # last reported velocity
        self._dv = np.full((cap, 2), nan)       # last velocity change (nan: none this run)
        self._dt = np.full(cap, nan)            # the step of that change
        self._pos_sq = np.zeros(cap)            # mean square position residual (two axes)
        self._pos_n = np.zeros(cap)
        self._vel_sq = np.zeros(cap)            # mean square velocity jitter (per axis)
        self._vel_n = np.zeros(cap)
        self._ring = np.zeros((cap, m, 2))      # reports carried to now, newest first
        self._count = np.zeros(cap)             # reports in the window
        self._est = np.zeros((cap, 2))          # the last estimate
        self._sigma = np.full(cap, prior_m)
        self._fill = {"_t": nan, "_dv": nan, "_dt": nan, "_sigma": prior_m}

    def _grow(self) -> None:
        """Twice the rows in every per-vehicle array (the new ones: never seen)."""
        for name in ("_t", "_xy", "_v", "_dv", "_dt", "_pos_sq", "_pos_n", "_vel_sq",
                     "_vel_n", "_ring", "_count", "_est", "_sigma"):
            old = getattr(self, name)
            new = np.full((2 * len(old), *old.shape[1:]), self._fill.get(name, 0.0))
            new[:len(old)] = old
            setattr(self, name, new)

    def _slots(self, ids: list[int]) -> NDArray[np.int64]:
        for vid in ids:
            if vid not in self._slot:
                if len(self._slot) == len(self._t):
                    self._grow()
                self._slot[vid] = len(self._slot)
        return np.array([self._slot[v] for v in ids], dtype=np.int64)

    def update(self, ids: list[int], time_s: NDArray[np.float64], xy_m: NDArray[np.float64],
               velocity_m_s: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Take one report per vehicle (``ids``; times, positions and velocities in the
        map frame, N x 2). Returns the smoothed positions (N x 2) and the standard
        deviation of their error per axis (N; the position's jitter for a vehicle whose
        reports are passed as they are)."""
        i = self._slots(list(ids))
        t = np.asarray(time_s, dtype=float).reshape(-1)
        z = np.asarray(xy_m, dtype=float).reshape(-1, 2)
        v = np.asarray(velocity_m_s, dtype=float).reshape(-1, 2)
        if not (len(t) == len(z) == len(v) == len(i)):
            raise ValueError("ReportSmoother.update: ids, times, positions and velocities "
                             "differ in length")
        finite = np.isfinite(t) & np.isfinite(z).all(axis=1) & np.isfinite(v).all(axis=1)
        dt = t - self._t[i]
        with np.errstate(invalid="ignore"):
            step = finite & (dt > 0.0) & (dt <= self.gap_s)
            fresh = finite & ~step & ~(dt == 0.0)     # first, after a gap, or time back
        self._step(i[step], dt[step], z[step], v[step])
        self._restart(i[fresh], z[fresh])
        moved = step | fresh
        self._t[i[moved]], self._xy[i[moved]], self._v[i[moved]] = t[moved], z[moved], v[moved]
        self._estimate(i[moved], np.where(step, dt, 0.0)[moved])
        out = np.where(finite[:, None], self._est[i], z)
        return out, np.where(finite, self._sigma[i], self.prior_m)

    def _step(self, i: NDArray[np.int64], dt: NDArray[np.float64], z: NDArray[np.float64],
              v: NDArray[np.float64]) -> None:
        disp = 0.5 * (v + self._v[i]) * dt[:, None]
        res = z - self._xy[i] - disp
        self._pos_n[i] += 1.0
        w = np.maximum(np.minimum(dt / self.jitter_window_s, 1.0), 1.0 / self._pos_n[i])
        self._pos_sq[i] += w * ((res * res).sum(axis=1) - self._pos_sq[i])
        # the velocity's second difference: dv - dv_prev * rho has the variance
        # w^2 (1 + (1 + rho)^2 + rho^2) for white noise w (rho: this step over the last)
        dv = v - self._v[i]
        prev, pdt = self._dv[i], self._dt[i]
        have = np.isfinite(pdt)
        rho = np.where(have, dt / np.where(have, pdt, 1.0), 0.0)
        d2 = dv - np.nan_to_num(prev) * rho[:, None]
        gain = 1.0 + (1.0 + rho) ** 2 + rho ** 2
        iv = i[have]
        self._vel_n[iv] += 1.0
        wv = np.maximum(np.minimum(dt[have] / self.jitter_window_s, 1.0), 1.0 / self._vel_n[iv])
        sq = (d2[have] ** 2).sum(axis=1) / (2.0 * gain[have])
        self._vel_sq[iv] += wv * (sq - self._vel_sq[iv])
        self._dv[i], self._dt[i] = dv, dt
        # every report in the window moves on with the vehicle; the new one comes first
        ring = self._ring[i] + disp[:, None, :]
        ring[:, 1:] = ring[:, :-1].copy()
        ring[:, 0] = z
        self._ring[i] = ring
        self._count[i] = np.minimum(self._count[i] + 1.0, self.max_reports)

    def _restart(self, i: NDArray[np.int64], z: NDArray[np.float64]) -> None:
        self._ring[i, 0] = z
        self._count[i] = 1.0
        self._dv[i], self._dt[i] = math.nan, math.nan

    def _estimate(self, i: NDArray[np.int64], dt: NDArray[np.float64]) -> None:
        known = self._pos_n[i] >= self.min_samples
        s = np.where(known, np.sqrt(self._pos_sq[i] / 4.0), self.prior_m)
        w_dt = np.sqrt(self._vel_sq[i]) * dt
        # below ``min_jitter_m`` the reports are passed as they are: an autopilot's
        # estimate, or the noise-free simulation (where integrating the reported
        # velocities over a period is off by up to 3.3 mm in manoeuvres, which a mean of
        # such reports would turn into a lag)
        smooth = known & (self._vel_n[i] >= self.min_samples) & (dt > 0.0) \
            & (s >= self.min_jitter_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            cap = np.where(dt > 0.0, np.floor(self.window_s / np.where(dt > 0, dt, 1.0)), 1.0)
        cap = np.where(smooth, np.minimum(np.minimum(cap, self._count[i]), self.max_reports),
                       1.0)
        n, self._sigma[i] = window(s, w_dt, cap)
        mask = np.arange(self.max_reports)[None, :] < n[:, None]
        self._est[i] = (self._ring[i] * mask[:, :, None]).sum(axis=1) / n[:, None]

    def steady_sigma_m(self, jitter_m: float, velocity_jitter_m_s: float,
                       step_s: float) -> float:
        """The standard deviation of the smoothed position's error per axis for steady
        reports every ``step_s`` with white noise of ``jitter_m`` on the position and
        ``velocity_jitter_m_s`` on the velocity (a margin's budget, known in advance)."""
        cap = min(float(self.max_reports), math.floor(self.window_s / step_s)) \
            if step_s > 0 else 1.0
        _, sigma = window(np.array([jitter_m]), np.array([velocity_jitter_m_s * step_s]),
                          np.array([cap]))
        return float(sigma[0])

    def jitter_m(self, vehicle_id: int) -> float:
        """The position's jitter ``s`` of a vehicle (``prior_m`` until enough samples)."""
        k = self._slot.get(vehicle_id)
        if k is None or self._pos_n[k] < self.min_samples:
            return self.prior_m
        return float(math.sqrt(self._pos_sq[k] / 4.0))

    def sigma_m(self, vehicle_id: int) -> float:
        """The standard deviation of the last smoothed position's error, per axis."""
        k = self._slot.get(vehicle_id)
        return self.prior_m if k is None else float(self._sigma[k])
