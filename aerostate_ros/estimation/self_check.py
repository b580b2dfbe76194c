"""
How well a replay fits its own data: figures that need no truth.

A real recording has no truth topics; these figures judge the estimator
from the measurements alone, from the :class:`~aerostate_ros.estimation.estimator.Estimate`
records of a run.

* Normalized innovation squared, per fused measurement (the fused
  coefficients and the air-data airspeed, α and β): NIS = y²/S, with y the
  innovation and S its predicted variance, recovered from the test ratio
  y²/(gate²·S) as NIS = test ratio·gate². With an honest S the NIS of
  each sample is χ²(1): the mean of N of them lies within
  [χ²₀.₀₂₅(N)/N, χ²₀.₉₇₅(N)/N] (95 %, independent samples), and 5 % of
  samples exceed χ²₀.₉₅(1) = 3.84. Rejected samples count (they are part of
  the innovation sequence). An air-data update is counted once, though the
  estimates after it repeat its figures until the next one.
* Whiteness: the autocorrelation of the normalized innovations
  y/√S = sign(y)·√NIS at lags 1…:data:`WHITENESS_LAGS` (of that
  measurement's own sequence), against the 95 % band ±1.96/√N of a white
  sequence. A filter that leaves model error in its innovations shows
  autocorrelation near 1 at lag 1.
* One-step-ahead prediction: for a fused coefficient the RMS of its
  innovation (measured − predicted from the previous step's estimate,
  bias included); for an unfused one (C_m by default; C_Y, C_n) the RMS of
  measured − estimated, a prediction of a measurement the filter never
  used. Beside each, on the same samples, the RMS of the quasi-steady
  model's residual (x = x0(α), C_l^vor steady; for a fused coefficient
  with the same estimated bias). On the whole run and on the dynamic
  segments, |α̇| > :data:`DYNAMIC_ALPHA_RATE` with the estimated α̇.
* Flow regime: the share of estimates with x ≥ :data:`ATTACHED_X`
  (attached), x ≤ :data:`SEPARATED_X` (separated) and between
  (transitional).
* Per-row flags (:func:`row_flags`): predict-only, α or β clamped, a fused
  measurement rejected, an input stale.
"""

from __future__ import annotations

import math

from aerostate_ros.estimation.kinematics import AIR_DATA_NAMES
from aerostate_ros.model.aircraft import COEFFICIENTS
import numpy as np
from scipy.stats import chi2

AIR_DATA_MEASUREMENTS = AIR_DATA_NAMES
DYNAMIC_ALPHA_RATE = math.radians(10.0)
WHITENESS_LAGS = 3
ATTACHED_X = 0.8
SEPARATED_X = 0.2
NIS_EXCEEDANCE = float(chi2.ppf(0.95, 1))
FLAG_COLUMNS = ('predict_only', 'clamped', 'rejected', 'stale')
PREDICTED_COEFFICIENTS = ('C_Y', 'C_Z', 'C_l', 'C_m', 'C_n')


def nis_sequences(estimates, fused, gate: float) -> dict:
    """Measurement name → (stamps, innovations, NIS) of each sample once, in run order."""
    names = tuple(fused) + AIR_DATA_MEASUREMENTS
    out = {name: ([], [], []) for name in names}
    last = {}
    gate2 = gate * gate
    for e in estimates:
        for name in names:
            y = e.innovations.get(name)
            ratio = e.test_ratios.get(name)
            if y is None or ratio is None or not (math.isfinite(y) and math.isfinite(ratio)):
                continue
            if name in AIR_DATA_MEASUREMENTS:
                if last.get(name) == (y, ratio):
                    continue               # the same air-data update, repeated
                last[name] = (y, ratio)
            t, ys, nis = out[name]
            t.append(e.t)
            ys.append(y)
            nis.append(ratio * gate2)
    return {name: tuple(np.asarray(v, dtype=float) for v in seq) for name, seq in out.items()
            if seq[0]}


def autocorrelation(values, lags: int) -> np.ndarray:
    """Sample autocorrelation r_k = Σ(v_i − v̄)(v_{i+k} − v̄)/Σ(v_i − v̄)², k = 1…lags."""
    v = np.asarray(values, dtype=float) - np.mean(values)
    denominator = float(np.dot(v, v))
    if len(v) <= lags or denominator == 0.0:
        return np.full(lags, math.nan)
    return np.array([float(np.dot(v[:-k], v[k:])) / denominator for k in range(1, lags + 1)])


def nis_figures(estimates, fused, gate: float) -> dict:
    """
    Compute the NIS and whiteness figures of each fused measurement.

    Per measurement: samples, mean NIS and its 95 % χ² bounds, the share above
    χ²₀.₉₅(1), the autocorrelation of the normalized innovations at the first lags and
    its white-noise band, and the interval of lag 1 (s).
    """
    out = {}
    for name, (t, y, nis) in nis_sequences(estimates, fused, gate).items():
        n = len(nis)
        normalized = np.sign(y) * np.sqrt(nis)
        out[name] = {
            'samples': n,
            'mean_nis': float(np.mean(nis)),
            'nis_bounds': (float(chi2.ppf(0.025, n) / n), float(chi2.ppf(0.975, n) / n)),
            'share_above_chi2_95': float(np.mean(nis > NIS_EXCEEDANCE)),
            'autocorrelation': [float(r) for r in autocorrelation(normalized, WHITENESS_LAGS)],
            'white_band': 1.96 / math.sqrt(n),
            'lag_s': float(np.median(np.diff(t))) if n > 1 else math.nan,
        }
    return out


def _rms(values) -> float:
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values * values))) if values.size else math.nan


def prediction_figures(estimates, fused) -> dict:
    """
    Compute the prediction figures of each coefficient.

    Per coefficient: the one-step-ahead prediction RMS and the quasi-steady residual RMS
    on the same samples, on the whole run and on the dynamic segments (module docstring).
    """
    alpha_dot = np.array([e.alpha_dot for e in estimates], dtype=float)
    dynamic = np.abs(alpha_dot) > DYNAMIC_ALPHA_RATE
    measured = np.array([e.measured for e in estimates], dtype=float)
    estimated = np.array([e.coefficients for e in estimates], dtype=float)
    quasi = np.array([e.quasi_steady for e in estimates], dtype=float)
    out = {}
    for name in PREDICTED_COEFFICIENTS:
        i = COEFFICIENTS.index(name)
        if name in fused:
            prediction = np.array([e.innovations.get(name, math.nan) for e in estimates])
            bias = np.array([e.biases.get(name, 0.0) for e in estimates])
            quasi_residual = measured[:, i] - quasi[:, i] - bias
        else:
            prediction = measured[:, i] - estimated[:, i]
            quasi_residual = measured[:, i] - quasi[:, i]
        usable = np.isfinite(prediction) & np.isfinite(quasi_residual)
        if not usable.any():
            continue
        figures = {'fused': name in fused, 'samples': int(usable.sum()),
                   'prediction_rms': _rms(prediction[usable]),
                   'quasi_steady_rms': _rms(quasi_residual[usable])}
        segment = usable & dynamic
        figures['dynamic_samples'] = int(segment.sum())
        figures['prediction_rms_dynamic'] = _rms(prediction[segment])
        figures['quasi_steady_rms_dynamic'] = _rms(quasi_residual[segment])
        out[name] = figures
    return out


def regime_shares(estimates) -> dict:
    """Share of estimates attached, transitional and separated by the estimated x."""
    x = np.array([e.state[0] for e in estimates], dtype=float)
    attached = x >= ATTACHED_X
    separated = x <= SEPARATED_X
    return {'attached': float(np.mean(attached)), 'separated': float(np.mean(separated)),
            'transitional': float(np.mean(~attached & ~separated))}


def row_flags(estimates) -> dict:
    """
    Flag each estimate.

    Per estimate, 0/1: predict_only, clamped (α or β), rejected (a fused coefficient or the
    air-data update it carries), stale (an input older than its timeout).
    """
    flags = {name: np.zeros(len(estimates), dtype=int) for name in FLAG_COLUMNS}
    for k, e in enumerate(estimates):
        flags['predict_only'][k] = 'predict_only' in e.flags
        flags['clamped'][k] = 'alpha_clamped' in e.flags or 'beta_clamped' in e.flags
        flags['rejected'][k] = any(e.rejected.values())
        flags['stale'][k] = bool(e.stale)
    return flags


def figures(estimates, fused, gate: float) -> dict:
    """Every figure of the module docstring, keyed as the replay summary reports them."""
    flags = row_flags(estimates)
    alpha_dot = np.array([e.alpha_dot for e in estimates], dtype=float)
    return {
        'nis': nis_figures(estimates, fused, gate),
        'prediction': prediction_figures(estimates, fused),
        'regimes': regime_shares(estimates),
        'dynamic_fraction_estimated': float(np.mean(np.abs(alpha_dot) > DYNAMIC_ALPHA_RATE)),
        'flagged_share': {name: float(np.mean(values)) for name, values in flags.items()},
    }


__all__ = ['AIR_DATA_MEASUREMENTS', 'ATTACHED_X', 'DYNAMIC_ALPHA_RATE', 'FLAG_COLUMNS',
           'SEPARATED_X', 'WHITENESS_LAGS', 'autocorrelation', 'figures', 'nis_figures',
           'nis_sequences', 'prediction_figures', 'regime_shares', 'row_flags']
