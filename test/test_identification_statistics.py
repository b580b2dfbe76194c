"""
Standard errors from the Jacobian: white residuals and the Newey–West sandwich.

A fit y = a + b·sin(2πt) through correlated noise (white noise averaged
over 5 samples, like the reduction's 0.1 s smoothing at the 50 Hz fit rate)
over many independent records: the white-noise standard error is too
narrow, the Newey–West one covers the truth about as often as a 2σ
interval should.
"""

from aerostate_ros.identification.statistics import (
    estimate_from_jacobian,
    newey_west_lags,
    newey_west_meat,
)
import numpy as np
import pytest

RECORDS = 300
SAMPLES = 400
WIDTH = 5


def _smoothed_noise(rng, n):
    return np.convolve(rng.normal(size=n + WIDTH - 1), np.ones(WIDTH) / WIDTH, mode='valid')


def _coverage(series_of):
    rng = np.random.default_rng(20261212)
    t = np.linspace(0.0, 1.0, SAMPLES)
    jacobian = np.column_stack((np.ones(SAMPLES), np.sin(2.0 * np.pi * t)))
    truth = np.array([0.3, -1.2])
    covered = {'white': [], 'newey_west': []}
    for _ in range(RECORDS):
        y = jacobian @ truth + 0.05 * _smoothed_noise(rng, SAMPLES)
        values, *_ = np.linalg.lstsq(jacobian, y, rcond=None)
        residuals = y - jacobian @ values
        for kind, series in (('white', None), ('newey_west', series_of(SAMPLES))):
            est = estimate_from_jacobian(('a', 'b'), truth, values, jacobian, residuals,
                                         series=series)
            covered[kind].append(np.abs(values - truth) <= 2.0 * est.standard_errors)
    return {kind: np.mean(c, axis=0) for kind, c in covered.items()}


def test_newey_west_covers_where_white_noise_standard_errors_do_not():
    coverage = _coverage(lambda n: [np.arange(n)[:, None]])
    # a 5-sample mean has a long-run variance 5 times its variance: 2 white σ are 0.9 true σ
    assert np.all(coverage['white'] < 0.75), coverage
    assert np.all(coverage['newey_west'] > 0.85), coverage
    assert np.all(coverage['newey_west'] < 0.99), coverage


def test_channels_at_one_instant_are_one_score():
    """Two channels carrying the same error: summed per time step, they count once."""
    rng = np.random.default_rng(3)
    n = 200
    scores = rng.normal(size=(n, 1))
    twice = np.vstack((scores, scores))
    as_one_instant = [np.column_stack((np.arange(n), n + np.arange(n)))]
    as_independent = [np.arange(2 * n)[:, None]]
    joint = newey_west_meat(twice, as_one_instant)
    separate = newey_west_meat(twice, as_independent)
    # (g + g)² = 4g² against 2·g² (plus lag terms) if the copies were independent
    single = newey_west_meat(scores, [np.arange(n)[:, None]])
    assert joint[0, 0] == pytest.approx(4.0 * single[0, 0])
    assert joint[0, 0] > 1.5 * separate[0, 0]


def test_lag_rule():
    assert newey_west_lags(100) == 4
    assert newey_west_lags(740) == 6
    assert newey_west_lags(2190) == 7
