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
from numba import njit
from numpy.typing import NDArray

from planner.errors import ConfigError


def window(s_m: NDArray[np.float64], w_dt_m: NDArray[np.float64], cap: NDArray[np.float64]
           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """How many reports to average (at most ``cap``, at least 1) for a position jitter
    ``s_m`` and a velocity jitter times the step ``w_dt_m`` (arrays alike), and the
    standard deviation of the mean's error per axis (module docstring)."""
    s, w_dt, c = np.broadcast_arrays(np.asarray(s_m, dtype=float),
                                     np.asarray(w_dt_m, dtype=float),
                                     np.asarray(cap, dtype=float))
    n, err = np.empty(s.shape), np.empty(s.shape)
    for k in np.ndindex(s.shape):
        n[k], err[k] = _window(float(s[k]), float(w_dt[k]), float(c[k]))
    return n, err


@njit(cache=True)
def _window(s: float, w_dt: float, cap: float) -> tuple[float, float]:
    """:func:`window` of one vehicle."""
    # the variance's minimum over a real n is at sqrt(3 s^2 / (w dt)^2 + 1/2); the best
    # whole n is on one side of it or the other
    ratio = s / max(w_dt, 1e-12)
    best = math.sqrt(3.0 * min(ratio, 1e6) ** 2 + 0.5)
    lo = max(min(float(math.floor(best)), cap), 1.0)
    hi = max(min(lo + 1.0, cap), 1.0)
    e_lo = math.sqrt(s * s / lo + w_dt * w_dt * (lo - 1.0) * (2.0 * lo - 1.0) / (6.0 * lo))
    e_hi = math.sqrt(s * s / hi + w_dt * w_dt * (hi - 1.0) * (2.0 * hi - 1.0) / (6.0 * hi))
    if e_hi < e_lo:
        return hi, e_hi
    return lo, e_lo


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
        t = np.ascontiguousarray(time_s, dtype=float).reshape(-1)
        z = np.ascontiguousarray(xy_m, dtype=float).reshape(-1, 2)
        v = np.ascontiguousarray(velocity_m_s, dtype=float).reshape(-1, 2)
        if not (len(t) == len(z) == len(v) == len(i)):
            raise ValueError("ReportSmoother.update: ids, times, positions and velocities "
                             "differ in length")
        out, sigma = np.empty((len(i), 2)), np.empty(len(i))
        prm = np.array([self.gap_s, self.jitter_window_s, self.window_s,
                        float(self.max_reports), float(self.min_samples), self.prior_m,
                        self.min_jitter_m])
        _update(i, t, z, v, self._t, self._xy, self._v, self._dv, self._dt, self._pos_sq,
                self._pos_n, self._vel_sq, self._vel_n, self._ring, self._count, self._est,
                self._sigma, prm, out, sigma)
        return out, sigma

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


@njit(cache=True)
def _update(slots: NDArray[np.int64], t: NDArray[np.float64], z: NDArray[np.float64],
            v: NDArray[np.float64], last_t: NDArray[np.float64], last_xy: NDArray[np.float64],
            last_v: NDArray[np.float64], last_dv: NDArray[np.float64],
            last_dt: NDArray[np.float64], pos_sq: NDArray[np.float64],
            pos_n: NDArray[np.float64], vel_sq: NDArray[np.float64],
            vel_n: NDArray[np.float64], ring: NDArray[np.float64],
            count: NDArray[np.float64], est: NDArray[np.float64],
            sigma: NDArray[np.float64], prm: NDArray[np.float64],
            out: NDArray[np.float64], sigma_out: NDArray[np.float64]) -> None:
    """:meth:`ReportSmoother.update`, one vehicle after the other (``slots``: their rows
    in the smoother's arrays; ``prm``: gap_s, jitter_window_s, window_s, max_reports,
    min_samples, prior_m, min_jitter_m); the estimates into ``out`` and ``sigma_out``."""
    gap_s, jitter_w, window_s = prm[0], prm[1], prm[2]
    max_reports, min_samples, prior, min_jitter = int(prm[3]), prm[4], prm[5], prm[6]
    for q in range(len(slots)):
        j = slots[q]
        zx, zy, vx, vy = z[q, 0], z[q, 1], v[q, 0], v[q, 1]
        if not (math.isfinite(t[q]) and math.isfinite(zx) and math.isfinite(zy)
                and math.isfinite(vx) and math.isfinite(vy)):
            out[q, 0], out[q, 1], sigma_out[q] = zx, zy, prior  # never believed
            continue
        dt = t[q] - last_t[j]  # nan for a vehicle's first report
        if dt > 0.0 and dt <= gap_s:  # a step: residuals, and the window moves on
            dx = 0.5 * (vx + last_v[j, 0]) * dt
            dy = 0.5 * (vy + last_v[j, 1]) * dt
            rx, ry = zx - last_xy[j, 0] - dx, zy - last_xy[j, 1] - dy
            pos_n[j] += 1.0
            w = max(min(dt / jitter_w, 1.0), 1.0 / pos_n[j])
            pos_sq[j] += w * (rx * rx + ry * ry - pos_sq[j])
            # the velocity's second difference: dv - dv_prev * rho has the variance
            # w^2 (1 + (1 + rho)^2 + rho^2) for white noise w (rho: this step over the last)
            dvx, dvy = vx - last_v[j, 0], vy - last_v[j, 1]
            if math.isfinite(last_dt[j]):
                rho = dt / last_dt[j]
                px = last_dv[j, 0] if math.isfinite(last_dv[j, 0]) else 0.0
                py = last_dv[j, 1] if math.isfinite(last_dv[j, 1]) else 0.0
                d2x, d2y = dvx - px * rho, dvy - py * rho
                gain = 1.0 + (1.0 + rho) ** 2 + rho ** 2
                vel_n[j] += 1.0
                wv = max(min(dt / jitter_w, 1.0), 1.0 / vel_n[j])
                vel_sq[j] += wv * ((d2x * d2x + d2y * d2y) / (2.0 * gain) - vel_sq[j])
            last_dv[j, 0], last_dv[j, 1], last_dt[j] = dvx, dvy, dt
            # every report in the window moves on with the vehicle; the new one comes first
            for r in range(max_reports - 1, 0, -1):
                ring[j, r, 0] = ring[j, r - 1, 0] + dx
                ring[j, r, 1] = ring[j, r - 1, 1] + dy
            ring[j, 0, 0], ring[j, 0, 1] = zx, zy
            count[j] = min(count[j] + 1.0, max_reports)
            step_dt = dt
        elif dt == 0.0:  # the same report again: nothing changes
            out[q, 0], out[q, 1], sigma_out[q] = est[j, 0], est[j, 1], sigma[j]
            continue
        else:  # the first report, after a gap, or time going back: afresh
            ring[j, 0, 0], ring[j, 0, 1] = zx, zy
            count[j] = 1.0
            last_dv[j, 0], last_dv[j, 1], last_dt[j] = math.nan, math.nan, math.nan
            step_dt = 0.0
        last_t[j], last_xy[j, 0], last_xy[j, 1], last_v[j, 0], last_v[j, 1] = \
            t[q], zx, zy, vx, vy
        # the estimate: below ``min_jitter_m`` the reports are passed as they are (an
        # autopilot's estimate, or the noise-free simulation, where integrating the
        # reported velocities over a period is off by up to 3.3 mm in manoeuvres, which
        # a mean of such reports would turn into a lag)
        known = pos_n[j] >= min_samples
        s = math.sqrt(pos_sq[j] / 4.0) if known else prior
        w_dt = math.sqrt(vel_sq[j]) * step_dt
        cap = 1.0
        if known and vel_n[j] >= min_samples and step_dt > 0.0 and s >= min_jitter:
            cap = min(float(math.floor(window_s / step_dt)), count[j], float(max_reports))
        n, sigma[j] = _window(s, w_dt, cap)
        sx = sy = 0.0
        for r in range(int(n)):
            sx += ring[j, r, 0]
            sy += ring[j, r, 1]
        est[j, 0], est[j, 1] = sx / n, sy / n
        out[q, 0], out[q, 1], sigma_out[q] = est[j, 0], est[j, 1], sigma[j]
