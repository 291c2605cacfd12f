"""A reported position's jitter and its smoothing (planner.jitter.ReportSmoother)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.errors import ConfigError
from planner.jitter import ReportSmoother, window


def _truth(t: float) -> tuple[float, float, float, float]:
    """A vehicle accelerating along a curve: x, y, vx, vy."""
    return 0.2 * t * t, 3.0 * math.sin(0.3 * t), 0.4 * t, 0.9 * math.cos(0.3 * t)


def _fly(sm: ReportSmoother, noise_m: float, vel_noise_m_s: float = 0.05,
         seconds: float = 30.0, dt: float = 0.1, seed: int = 0, vid: int = 1,
         bias_m_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reports at ``dt`` with white noise; per report after the first 3 s, the smoothed
    position's error, the raw report's error and the stated sigma."""
    rng = np.random.default_rng(seed)
    errs, raws, sigmas = [], [], []
    for k in range(int(seconds / dt)):
        t = k * dt
        x, y, vx, vy = _truth(t)
        z = np.array([[x + rng.normal(0, noise_m), y + rng.normal(0, noise_m)]])
        v = np.array([[vx + bias_m_s + rng.normal(0, vel_noise_m_s),
                       vy + rng.normal(0, vel_noise_m_s)]])
        est, sigma = sm.update([vid], np.array([t]), z, v)
        if t >= 3.0:
            errs.append(est[0] - (x, y))
            raws.append(z[0] - (x, y))
            sigmas.append(sigma[0])
    return np.array(errs), np.array(raws), np.array(sigmas)


@pytest.mark.parametrize("noise_m", [0.02, 0.05, 0.1])
def test_white_noise_on_the_position_is_measured(noise_m: float) -> None:
    sm = ReportSmoother()
    _fly(sm, noise_m)
    assert sm.jitter_m(1) == pytest.approx(noise_m, rel=0.3)


@pytest.mark.parametrize("noise_m", [0.02, 0.05, 0.1])
def test_the_smoothed_position_is_closer_and_its_stated_error_is_its_error(
        noise_m: float) -> None:
    """Averaged reports carried forward along the velocities scatter about the truth by
    about half the raw noise or less, and by what the smoother says (within 25 %), without
    trailing the accelerating, turning vehicle (over 2 minutes, the mean error under a
    fifth of it)."""
    errs, raws, sigmas = _fly(ReportSmoother(), noise_m, seconds=120.0)
    spread = float(errs.std(axis=0).mean())
    assert spread < 0.55 * float(raws.std(axis=0).mean())
    assert float(np.median(sigmas)) == pytest.approx(spread, rel=0.25)
    assert np.all(np.abs(errs.mean(axis=0)) < 0.2 * spread)


def test_a_smooth_estimate_is_passed_as_it_is() -> None:
    """Without noise on the position (the velocity reported 1 cm/s off at random) the
    report comes back unchanged and its stated error is next to none."""
    rng = np.random.default_rng(1)
    sm = ReportSmoother()
    for k in range(200):
        t = k * 0.1
        x, y, vx, vy = _truth(t)
        est, sigma = sm.update([1], np.array([t]), np.array([[x, y]]),
                               np.array([[vx + rng.normal(0, 0.01), vy]]))
        assert est[0].tolist() == [x, y]
    assert sigma[0] < 0.002


def test_a_biased_velocity_puts_the_mean_behind_by_a_bounded_amount() -> None:
    """A velocity 0.05 m/s off for 60 s: the window (at most 10 reports) trails by
    b dt (N - 1) / 2 = 2.25 cm at most, and no more at the end than after 10 s."""
    errs, _, _ = _fly(ReportSmoother(), 0.05, seconds=60.0, bias_m_s=0.05)
    early, late = errs[70:170, 0].mean(), errs[-100:, 0].mean()
    assert 0.005 < early < 0.0225 + 0.01
    assert 0.005 < late < 0.0225 + 0.01


def test_each_vehicle_has_its_own_estimate_and_the_prior_holds_until_enough_samples() -> None:
    sm = ReportSmoother(min_samples=5, prior_m=0.3)
    assert sm.jitter_m(7) == 0.3 and sm.sigma_m(7) == 0.3
    _fly(sm, 0.05, vid=1)
    for k in range(5):  # the first report and four residuals: still the prior
        est, sigma = sm.update([2], np.array([0.1 * k]), np.array([[1.0, 1.0]]),
                               np.zeros((1, 2)))
        assert sigma[0] == 0.3 and est[0].tolist() == [1.0, 1.0]
    sm.update([2], np.array([0.5]), np.array([[1.0, 1.0]]), np.zeros((1, 2)))
    assert sm.jitter_m(2) == 0.0
    assert sm.jitter_m(1) == pytest.approx(0.05, rel=0.3)


def test_many_vehicles_in_one_call_match_one_at_a_time() -> None:
    """Vehicles in one call (and more than the first allocation) are smoothed as each
    alone would be."""
    rng = np.random.default_rng(4)
    ids = list(range(20, 40))
    together, alone = ReportSmoother(), {v: ReportSmoother() for v in ids}
    for k in range(60):
        t = np.full(len(ids), 0.1 * k)
        z = rng.normal(0, 0.05, (len(ids), 2)) + np.arange(len(ids))[:, None]
        v = rng.normal(0, 0.05, (len(ids), 2))
        est, sig = together.update(ids, t, z, v)
        for j, vid in enumerate(ids):
            e1, s1 = alone[vid].update([vid], t[j:j + 1], z[j:j + 1], v[j:j + 1])
            assert est[j] == pytest.approx(e1[0], abs=1e-12)
            assert sig[j] == pytest.approx(s1[0], abs=1e-12)


def test_a_gap_or_time_going_back_starts_the_window_afresh() -> None:
    """After a long gap the vehicle is far from where its old velocity said: the new
    report is taken as it is (no old report carried over the gap), and that is no
    jitter. So is a report older than the last; a repeated report changes nothing."""
    sm = ReportSmoother(gap_s=1.0)
    rng = np.random.default_rng(2)
    for k in range(30):
        sm.update([1], np.array([0.1 * k]), rng.normal(0, 0.05, (1, 2)), np.zeros((1, 2)))
    s_before = sm.jitter_m(1)
    assert s_before > 0.02
    est, _ = sm.update([1], np.array([10.0]), np.array([[25.0, 0.0]]), np.zeros((1, 2)))
    assert est[0].tolist() == [25.0, 0.0] and sm.jitter_m(1) == s_before
    est, _ = sm.update([1], np.array([9.0]), np.array([[-25.0, 0.0]]), np.zeros((1, 2)))
    assert est[0].tolist() == [-25.0, 0.0] and sm.jitter_m(1) == s_before
    est, _ = sm.update([1], np.array([9.0]), np.array([[5.0, 5.0]]), np.zeros((1, 2)))
    assert est[0].tolist() == [-25.0, 0.0]
    sm.update([1], np.array([9.1]), np.array([[-24.0, 0.0]]), np.zeros((1, 2)))
    assert sm.jitter_m(1) > s_before  # a step just inside the gap is a residual


def test_a_non_finite_report_is_returned_as_it_is_and_forgotten() -> None:
    sm = ReportSmoother()
    for k in range(20):
        sm.update([1], np.array([0.1 * k]), np.array([[1.0, 2.0]]), np.zeros((1, 2)))
    est, _ = sm.update([1], np.array([2.0]), np.array([[math.nan, 2.0]]), np.zeros((1, 2)))
    assert math.isnan(est[0, 0])
    est, sigma = sm.update([1], np.array([2.1]), np.array([[1.0, 2.0]]), np.zeros((1, 2)))
    assert est[0].tolist() == [1.0, 2.0] and math.isfinite(sigma[0])


def test_the_window_is_where_the_error_is_least() -> None:
    """No jitter: one report. Otherwise the chosen window's error is the least of every
    window up to the cap, and the cap holds."""
    n, sigma = window(np.array([0.0, 0.05]), np.array([0.005, 0.0]), np.array([10.0, 10.0]))
    assert n.tolist() == [1.0, 10.0]
    assert sigma[0] == 0.0 and sigma[1] == pytest.approx(0.05 / math.sqrt(10))
    for s, w_dt in ((0.05, 0.005), (0.05, 0.02), (0.02, 0.005), (0.1, 0.001), (0.01, 0.05)):
        for cap in (1.0, 4.0, 10.0, 1000.0):
            n, sig = window(np.array([s]), np.array([w_dt]), np.array([cap]))
            every = np.arange(1.0, cap + 1.0)
            errors = np.sqrt(s * s / every + w_dt * w_dt * (every - 1) * (2 * every - 1)
                             / (6 * every))
            assert 1.0 <= n[0] <= cap
            assert sig[0] == pytest.approx(errors.min(), abs=1e-12)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ConfigError):
        ReportSmoother(window_s=0.0)
    with pytest.raises(ConfigError):
        ReportSmoother(min_samples=0)
    with pytest.raises(ConfigError):
        ReportSmoother(max_reports=0)
    with pytest.raises(ValueError):
        ReportSmoother().update([1, 2], np.zeros(1), np.zeros((1, 2)), np.zeros((1, 2)))
