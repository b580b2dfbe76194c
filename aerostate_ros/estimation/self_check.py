"""
How well a replay fits its own data: figures that need no truth.

A real recording has no truth topics; these figures judge the estimator
from the measurements alone, from the columns of a run's estimates
(name → array, one row per estimate, as
:class:`~aerostate_ros.replay.table.EstimateTable` holds them: ``t``,
``alpha_dot``, the first flow state, ``<C>_meas``, ``<C>``, ``<C>_qs``,
``<name>_innovation``, ``<name>_test_ratio``, ``<C>_bias``).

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


def nis_sequences(table, fused, gate: float) -> dict:
    """Measurement name → (stamps, innovations, NIS) of each sample once, in run order."""
    out = {}
    t = np.asarray(table['t'], dtype=float)
    for name in tuple(fused) + AIR_DATA_MEASUREMENTS:
        if f'{name}_innovation' not in table:
            continue
        y = np.asarray(table[f'{name}_innovation'], dtype=float)
        ratio = np.asarray(table[f'{name}_test_ratio'], dtype=float)
        keep = np.isfinite(y) & np.isfinite(ratio)
        if name in AIR_DATA_MEASUREMENTS:
            # the same air-data update, repeated: equal to the sample kept before it
            rows = np.flatnonzero(keep)
            repeated = np.zeros(len(rows), dtype=bool)
            repeated[1:] = (y[rows[1:]] == y[rows[:-1]]) & (ratio[rows[1:]] == ratio[rows[:-1]])
            keep[rows[repeated]] = False
        if keep.any():
            out[name] = (t[keep], y[keep], ratio[keep] * (gate * gate))
    return out


def autocorrelation(values, lags: int) -> np.ndarray:
    """Sample autocorrelation r_k = Σ(v_i − v̄)(v_{i+k} − v̄)/Σ(v_i − v̄)², k = 1…lags."""
    v = np.asarray(values, dtype=float) - np.mean(values)
    denominator = float(np.dot(v, v))
    if len(v) <= lags or denominator == 0.0:
        return np.full(lags, math.nan)
    return np.array([float(np.dot(v[:-k], v[k:])) / denominator for k in range(1, lags + 1)])


def nis_figures(table, fused, gate: float) -> dict:
    """
    Compute the NIS and whiteness figures of each fused measurement.

    Per measurement: samples, mean NIS and its 95 % χ² bounds, the share above
    χ²₀.₉₅(1), the autocorrelation of the normalized innovations at the first lags and
    its white-noise band, and the interval of lag 1 (s).
    """
    out = {}
    for name, (t, y, nis) in nis_sequences(table, fused, gate).items():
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


def prediction_figures(table, fused) -> dict:
    """
    Compute the prediction figures of each coefficient.

    Per coefficient: the one-step-ahead prediction RMS and the quasi-steady residual RMS
    on the same samples, on the whole run and on the dynamic segments (module docstring).
    """
    dynamic = np.abs(np.asarray(table['alpha_dot'], dtype=float)) > DYNAMIC_ALPHA_RATE
    out = {}
    for name in PREDICTED_COEFFICIENTS:
        measured = np.asarray(table[f'{name}_meas'], dtype=float)
        quasi = np.asarray(table[f'{name}_qs'], dtype=float)
        if name in fused:
            prediction = np.asarray(table[f'{name}_innovation'], dtype=float)
            quasi_residual = measured - quasi - np.asarray(table[f'{name}_bias'], dtype=float)
        else:
            prediction = measured - np.asarray(table[name], dtype=float)
            quasi_residual = measured - quasi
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


def regime_shares(x) -> dict:
    """Share of estimates attached, transitional and separated by their estimated x."""
    x = np.asarray(x, dtype=float)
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


def figures(table, fused, gate: float, state_name: str) -> dict:
    """Every figure of the module docstring, keyed as the replay summary reports them."""
    alpha_dot = np.asarray(table['alpha_dot'], dtype=float)
    return {
        'nis': nis_figures(table, fused, gate),
        'prediction': prediction_figures(table, fused),
        'regimes': regime_shares(table[state_name]),
        'dynamic_fraction_estimated': float(np.mean(np.abs(alpha_dot) > DYNAMIC_ALPHA_RATE)),
        'flagged_share': {name: float(np.mean(table[name])) for name in FLAG_COLUMNS},
    }


__all__ = ['AIR_DATA_MEASUREMENTS', 'ATTACHED_X', 'DYNAMIC_ALPHA_RATE', 'FLAG_COLUMNS',
           'SEPARATED_X', 'WHITENESS_LAGS', 'autocorrelation', 'figures', 'nis_figures',
           'nis_sequences', 'prediction_figures', 'regime_shares', 'row_flags']
