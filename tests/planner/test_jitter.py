"""The measured jitter of a reported position (planner.jitter.PositionJitter)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.errors import ConfigError
from planner.jitter import PositionJitter


def _feed(jitter: PositionJitter, noise_m: float, seconds: float = 20.0, dt: float = 0.1,
          seed: int = 0, vid: int = 1) -> float:
    """A vehicle accelerating along a curve, reported at ``dt`` with white noise of
    ``noise_m`` per axis on the position and 0.05 m/s on the velocity."""
    rng = np.random.default_rng(seed)
    sigma = math.nan
    for k in range(int(seconds / dt)):
        t = k * dt
        x, y = 0.2 * t * t, 3.0 * math.sin(0.3 * t)
        vx, vy = 0.4 * t, 0.9 * math.cos(0.3 * t)
        sigma = jitter.update(vid, t, x + rng.normal(0, noise_m), y + rng.normal(0, noise_m),
                              vx + rng.normal(0, 0.05), vy + rng.normal(0, 0.05))
    return sigma


@pytest.mark.parametrize("noise_m", [0.02, 0.05, 0.1])
def test_white_noise_on_the_position_is_measured(noise_m: float) -> None:
    assert _feed(PositionJitter(), noise_m) == pytest.approx(noise_m, rel=0.3)


def test_a_smooth_estimate_has_next_to_no_jitter() -> None:
    """An accelerating, turning vehicle whose velocity is reported 1 cm/s off at random."""
    rng = np.random.default_rng(1)
    jitter = PositionJitter()
    sigma = 1.0
    for k in range(200):
        t = k * 0.1
        sigma = jitter.update(1, t, 0.2 * t * t, 3.0 * math.sin(0.3 * t),
                              0.4 * t + rng.normal(0, 0.01), 0.9 * math.cos(0.3 * t))
    assert sigma < 0.002


def test_each_vehicle_has_its_own_estimate_and_the_prior_holds_until_enough_samples() -> None:
    jitter = PositionJitter(min_samples=5, prior_m=0.3)
    assert jitter.sigma_m(7) == 0.3
    _feed(jitter, 0.05, vid=1)
    for k in range(5):  # the first report and four residuals: still the prior
        assert jitter.update(2, 0.1 * k, 1.0, 1.0, 0.0, 0.0) == 0.3
    assert jitter.update(2, 0.5, 1.0, 1.0, 0.0, 0.0) == 0.0
    assert jitter.sigma_m(1) == pytest.approx(0.05, rel=0.3)


def test_a_gap_or_time_going_back_is_no_residual() -> None:
    """After a long gap the vehicle is far from where its old velocity said: that is no
    jitter. Nor is a report older than the last; a step just inside the gap is."""
    jitter = PositionJitter(gap_s=1.0)
    for k in range(30):
        jitter.update(1, 0.1 * k, 0.0, 0.0, 0.0, 0.0)
    assert jitter.update(1, 10.0, 25.0, 0.0, 0.0, 0.0) == 0.0
    assert jitter.update(1, 9.0, -25.0, 0.0, 0.0, 0.0) == 0.0
    assert jitter.update(1, 9.1, -25.0, 0.0, 0.0, 0.0) == 0.0
    assert jitter.update(1, 10.05, -24.0, 0.0, 0.0, 0.0) > 0.0


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ConfigError):
        PositionJitter(window_s=0.0)
    with pytest.raises(ConfigError):
        PositionJitter(min_samples=0)
