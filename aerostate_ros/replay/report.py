"""
CSV, summary table and plot of a replay (direct or through the node).

All three take a :class:`~aerostate_ros.replay.direct.ReplayResult`.
Figures from the data alone, for every bag
(:mod:`aerostate_ros.estimation.self_check`): per fused measurement the
mean normalized innovation squared against its 95 % χ² bounds, the share
above χ²₀.₉₅(1) and the autocorrelation of the normalized innovations at
the first lags; per coefficient the one-step-ahead prediction RMS beside
the quasi-steady model's residual on the same samples, on the whole run and
where the estimated |α̇| > 10°/s; the share of time attached, transitional
and separated (estimated x); the share of rows flagged predict-only,
clamped, rejected and stale (also per row in the CSV).

Figures against truth (when the bag has it; estimates and truth are
compared at the estimate stamps, truth linearly interpolated):

* x RMSE of the filter, the RTS smoother and the quasi-steady x0(α̂);
* 2σ coverage: the fraction of samples with |x − x_true| ≤ 2·x_std (of the
  filter, and of the smoother with its own σ), and
  the normalized estimation error squared NEES = mean((x − x_true)²/x_std²)
  (≈ 1 when the filter's σ is honest, ≫ 1 when it is overconfident);
* dynamic segments, |α̇_true| > 10°/s: RMSE of the predicted C_Z and C_m
  against truth, of the quasi-steady baseline's, and their ratio;
* throughput: IMU steps (predict + update) per second of estimator wall
  time and the real-time factor;
* what was not measured: the air density's source per estimate (a
  WARNING row when ``density_kgpm3`` was assumed), and without a thrust
  input C_X and the thrust moment in C_m;
* robustness: inputs rejected per input and reason, predict-only steps per
  reason, sustained shifts accepted, divergences, steps with α or β
  clamped, new input time lines, and for a salvaged bag what the damage was
  (also the first line of the CSV, as a ``#`` comment).
"""

from __future__ import annotations

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import self_check
from aerostate_ros.model.aircraft import COEFFICIENTS
from aerostate_ros.output_files import atomic_path
from aerostate_ros.output_files import write_csv as _write_columns
import numpy as np

DYNAMIC_ALPHA_RATE = math.radians(10.0)
REPORTED_COEFFICIENTS = ('C_Y', 'C_Z', 'C_l', 'C_m', 'C_n')
# The accuracy targets, printed beside the figures (doc/benchmarks.md).
TARGET_X_RMSE = 0.05
TARGET_X_RMSE_PITCH_UP = 0.03
TARGET_RATIO = 3.0
TARGET_COVERAGE = 0.90


def _column(estimates, attribute):
    return np.array([getattr(e, attribute) for e in estimates], dtype=float)


def columns(result) -> dict:
    """CSV columns, name → array, one row per estimate (degrees only in *_deg columns)."""
    est = result.estimates
    names = est[0].state_names
    t = _column(est, 't')
    state = np.array([e.state for e in est])
    std = np.array([e.state_std for e in est])
    rate = np.array([e.state_rate for e in est])
    coeff = np.array([e.coefficients for e in est])
    measured = np.array([e.measured for e in est])
    quasi = np.array([e.quasi_steady for e in est])
    out = {
        't_s': t,
        'alpha_deg': np.degrees(_column(est, 'alpha')),
        'beta_deg': np.degrees(_column(est, 'beta')),
        'airspeed_mps': _column(est, 'airspeed'),
        'qbar_pa': _column(est, 'qbar'),
        'alpha_dot_deg_s': np.degrees(_column(est, 'alpha_dot')),
        'beta_dot_deg_s': np.degrees(_column(est, 'beta_dot')),
    }
    for i, name in enumerate(names):
        out[name] = state[:, i]
        out[f'{name}_std'] = std[:, i]
        out[f'{name}_rate'] = rate[:, i]
    out['margin'] = _column(est, 'margin')
    for name in est[0].time_constants:            # tau_online_std > 0
        out[name] = np.array([e.time_constants[name] for e in est])
        out[f'{name}_std'] = np.array([e.time_constant_std[name] for e in est])
    for name in est[0].table_corrections:         # table_corrections: learn
        out[name] = np.array([e.table_corrections[name] for e in est])
        out[f'{name}_std'] = np.array([e.table_correction_std[name] for e in est])
    for name in est[0].buffet_std:
        out[f'{name}_buffet_std'] = np.array([e.buffet_std.get(name, math.nan) for e in est])
    for suffix, values in (('', coeff), ('_meas', measured), ('_qs', quasi)):
        for name in REPORTED_COEFFICIENTS:
            out[f'{name}{suffix}'] = values[:, COEFFICIENTS.index(name)]
    gate2 = result.settings.gate ** 2
    for name in result.settings.fused_coefficients:
        out[f'{name}_innovation'] = np.array([e.innovations.get(name, math.nan) for e in est])
        out[f'{name}_test_ratio'] = np.array([e.test_ratios.get(name, math.nan) for e in est])
        out[f'{name}_nis'] = out[f'{name}_test_ratio'] * gate2
    out.update(self_check.row_flags(est))
    if result.smoothed_state is not None:
        for i, name in enumerate(names):
            out[f'{name}_smoothed'] = result.smoothed_state[:, i]
            out[f'{name}_smoothed_std'] = result.smoothed_std[:, i]
    if result.truth is not None:
        truth = result.truth.at(t)
        out['alpha_true_deg'] = np.degrees(truth['alpha'])
        out['alpha_dot_true_deg_s'] = np.degrees(truth['alpha_dot'])
        for name in names:
            if name in truth:
                out[f'{name}_true'] = truth[name]
        for name in REPORTED_COEFFICIENTS:
            out[f'{name}_true'] = truth['coefficients'][:, COEFFICIENTS.index(name)]
    return out


def write_csv(path, result) -> None:
    """
    Write the CSV of :func:`columns`, header row first, atomically.

    A salvaged bag's damage in a ``#`` comment line before it.
    """
    comment = None if result.damage is None else (
        f'salvaged: {result.bag} was read up to the damage ({result.damage})')
    _write_columns(path, columns(result), comment=comment)


def _rmse(a, b, mask=None):
    d = np.asarray(a) - np.asarray(b)
    if mask is not None:
        d = d[mask]
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d * d))) if d.size else math.nan


def summary(result) -> dict:
    """Return the figures of the module docstring (NaN where the bag has no truth)."""
    est = result.estimates
    steps = len(est)
    health = result.health
    out = {
        'estimates': steps,
        'duration_s': result.duration_s,
        'imu_steps_per_s': steps / result.elapsed_s if result.elapsed_s > 0 else math.inf,
        'real_time_factor': (result.duration_s / result.elapsed_s
                             if result.elapsed_s > 0 else math.inf),
        'rejected': {name: s.rejected_count for name, s in health.aid_sources.items()},
        'predict_only': health.predict_only.total,
        'predict_only_reasons': health.predict_only.by_reason(),
        'rejected_inputs': {name: dict(reasons) for name, reasons in result.rejected.items()
                            if reasons},
        'shifts_accepted': {name: s.shifts_accepted for name, s in health.aid_sources.items()
                            if s.shifts_accepted},
        'divergences': health.divergences,
        'last_divergence': health.last_divergence,
        'clamped': {'alpha': health.clamped_alpha, 'beta': health.clamped_beta},
        'new_timelines': result.new_timelines,
        'damage': result.damage,
        'density_kgpm3': result.settings.density_kgpm3,
        **_unmeasured(result.health),
    }
    t = _column(est, 't')
    x = np.array([e.state[0] for e in est])
    x_std = np.array([e.state_std[0] for e in est])
    out['x_std_min'] = float(x_std.min())
    out['x_std_median'] = float(np.median(x_std))
    out.update(self_check.figures(est, result.settings.fused_coefficients,
                                  result.settings.gate))
    truth = result.truth
    state_name = est[0].state_names[0]
    if truth is None or state_name not in truth.flow_names:
        return out
    true = truth.at(t)
    x_true = true[state_name]
    alpha = _column(est, 'alpha')
    x_static = np.asarray(result.model.flow.x0(alpha), dtype=float)
    error = x - x_true
    out['x_rmse_filter'] = _rmse(x, x_true)
    out['x_rmse_quasi_steady'] = _rmse(x_static, x_true)
    if result.smoothed_state is not None:
        out['x_rmse_smoother'] = _rmse(result.smoothed_state[:, 0], x_true)
        out['coverage_2sigma_smoother'] = float(np.mean(
            np.abs(result.smoothed_state[:, 0] - x_true) <= 2.0 * result.smoothed_std[:, 0]))
    out['coverage_2sigma'] = float(np.mean(np.abs(error) <= 2.0 * x_std))
    out['x_nees'] = float(np.mean((error / x_std) ** 2))
    dynamic = np.abs(true['alpha_dot']) > DYNAMIC_ALPHA_RATE
    out['dynamic_fraction'] = float(np.mean(dynamic))
    coeff = np.array([e.coefficients for e in est])
    quasi = np.array([e.quasi_steady for e in est])
    for name in ('C_Z', 'C_m'):
        i = COEFFICIENTS.index(name)
        c_true = true['coefficients'][:, i]
        filt = _rmse(coeff[:, i], c_true, dynamic) if dynamic.any() else math.nan
        qs = _rmse(quasi[:, i], c_true, dynamic) if dynamic.any() else math.nan
        out[f'{name}_rmse_dynamic'] = filt
        out[f'{name}_rmse_dynamic_quasi_steady'] = qs
        out[f'{name}_ratio_dynamic'] = qs / filt if filt > 0 else math.nan
    return out


def _unmeasured(health) -> dict:
    """
    Figures of what the inputs did not measure.

    ``density_sources``: estimates per source of the density (text);
    ``density_assumed_estimates``: those made with the parameter
    ``density_kgpm3`` (no measured density); ``without_thrust``: estimates
    whose coefficients had no thrust input (C_X not measured, C_m with the
    thrust moment in it).
    """
    sources = health.density_source
    return {'density_sources': _counts(sources.by_source()),
            'density_assumed_estimates': sources.density_kgpm3,
            'without_thrust': health.without_thrust}


def unmeasured_rows(figures: dict) -> list:
    """Summary rows naming what was not measured: the density, C_X and the thrust moment."""
    rows = [('air density from (estimates)', figures['density_sources'], '')]
    assumed = figures['density_assumed_estimates']
    if assumed:
        rows.append(('WARNING: density not measured',
                     f"density_kgpm3 {figures['density_kgpm3']:g} kg/m^3 assumed in {assumed} of "
                     f"{figures['estimates']} estimates (no dynamic pressure, no static pressure "
                     'and temperature)', ''))
    if figures['without_thrust']:
        rows.append(('not measured without a thrust input',
                     f"C_X; C_m carries the thrust moment ({figures['without_thrust']} of "
                     f"{figures['estimates']} estimates)", ''))
    return rows


def _fmt(value, digits=4):
    if isinstance(value, float):
        if math.isnan(value):
            return 'n/a'
        return f'{value:.{digits}g}'
    return str(value)


def _counts(counts: dict, total=None) -> str:
    """'name n, ...' of the non-zero counts ('none' without), after ``total`` if given."""
    text = ', '.join(f'{k} {v}' for k, v in counts.items() if v)
    if total is None:
        return text or 'none'
    return f'{total} ({text})' if text else str(total)


def _self_check_rows(figures: dict) -> list:
    """Summary rows of the figures from the data alone (:mod:`self_check`)."""
    if 'nis' not in figures:
        return []
    rows = []
    for name, f in figures['nis'].items():
        low, high = f['nis_bounds']
        rows.append((f'{name}: mean NIS (95% chi2 bounds)', f"{_fmt(f['mean_nis'], 3)} "
                     f'({low:.3g} .. {high:.3g}), {f["share_above_chi2_95"]:.1%} > 3.84',
                     '~1, 5%'))
        lags = ', '.join(_fmt(r, 2) for r in f['autocorrelation'])
        rows.append((f'{name}: innovation autocorrelation, lags 1-{len(f["autocorrelation"])}',
                     f"{lags} (white: |r| < {f['white_band']:.2g}; lag "
                     f"{_fmt(f['lag_s'] * 1e3, 3)} ms)", ''))
    share = figures['dynamic_fraction_estimated']
    for name, f in figures['prediction'].items():
        kind = 'innovation' if f['fused'] else 'unfused'
        rows.append((f'{name} one-step RMS ({kind}) / quasi-steady',
                     f"{_fmt(f['prediction_rms'], 3)} / {_fmt(f['quasi_steady_rms'], 3)}; "
                     f'|alpha_dot|>10 deg/s ({share:.0%}): '
                     f"{_fmt(f['prediction_rms_dynamic'], 3)} / "
                     f"{_fmt(f['quasi_steady_rms_dynamic'], 3)}", ''))
    regimes = figures['regimes']
    rows.append((f'time attached / transitional / separated (x >= {self_check.ATTACHED_X:g}, '
                 f'x <= {self_check.SEPARATED_X:g})',
                 f"{regimes['attached']:.1%} / {regimes['transitional']:.1%} / "
                 f"{regimes['separated']:.1%}", ''))
    flagged = figures['flagged_share']
    rows.append(('rows flagged ' + ' / '.join(flagged),
                 ' / '.join(f'{v:.1%}' for v in flagged.values()), ''))
    return rows


def format_summary(figures: dict, title: str = '', pitch_up: bool = False) -> str:
    """Return a plain-text table of :func:`summary`, with the targets beside the figures."""
    x_target = TARGET_X_RMSE_PITCH_UP if pitch_up else TARGET_X_RMSE
    rows = [('salvaged: read up to the damage', figures['damage'], '')] if figures.get(
        'damage') else []
    rows += [('estimates (IMU steps)', figures['estimates'], ''),
             ('bag time [s]', figures['duration_s'], '')]
    rows += _self_check_rows(figures)
    if 'x_rmse_filter' in figures:
        rows += [
            ('x RMSE, filter', figures['x_rmse_filter'], f'<= {x_target:g}'),
            ('x RMSE, RTS smoother', figures.get('x_rmse_smoother', math.nan),
             '< filter'),
            ('x RMSE, quasi-steady x0(alpha)', figures['x_rmse_quasi_steady'], ''),
            ('2-sigma coverage of x', figures['coverage_2sigma'], f'>= {TARGET_COVERAGE:g}'),
            ('2-sigma coverage of x, smoother', figures.get('coverage_2sigma_smoother', math.nan),
             ''),
            ('x NEES (1 = honest sigma)', figures['x_nees'], ''),
        ]
        share = figures['dynamic_fraction']
        for name in ('C_Z', 'C_m'):
            rows += [
                (f'{name} RMSE |alpha_dot|>10 deg/s, filter', figures[f'{name}_rmse_dynamic'], ''),
                (f'{name} RMSE |alpha_dot|>10 deg/s, quasi-steady',
                 figures[f'{name}_rmse_dynamic_quasi_steady'], ''),
                (f'{name} quasi-steady/filter ratio ({share:.0%} dynamic)',
                 figures[f'{name}_ratio_dynamic'], f'>= {TARGET_RATIO:g}'),
            ]
    rows += unmeasured_rows(figures)
    rows += [
        ('x std min / median', f"{_fmt(figures['x_std_min'])} / {_fmt(figures['x_std_median'])}",
         ''),
        ('rejected measurements', ', '.join(f'{k} {v}' for k, v in figures['rejected'].items()),
         ''),
        ('predict-only steps', _counts(figures['predict_only_reasons'], figures['predict_only']),
         ''),
        ('rejected inputs', ', '.join(f'{name} {reason} {n}' for name, reasons in
                                      figures['rejected_inputs'].items()
                                      for reason, n in reasons.items()) or 'none', ''),
        ('sustained shifts accepted', _counts(figures['shifts_accepted']), ''),
        ('divergences (filter restarted)', f"{figures['divergences']}" + (
            f" (last {figures['last_divergence']})" if figures['divergences'] else ''), ''),
        ('steps with alpha / beta clamped',
         f"{figures['clamped']['alpha']} / {figures['clamped']['beta']}", ''),
        ('new input time lines', figures['new_timelines'], ''),
        ('throughput [IMU steps/s]', figures['imu_steps_per_s'], ''),
        ('real-time factor', figures['real_time_factor'], ''),
    ]
    width = max(len(r[0]) for r in rows)
    vwidth = max(len(_fmt(r[1])) for r in rows if not isinstance(r[1], str))
    lines = [title] if title else []
    for name, value, target in rows:
        text = value if isinstance(value, str) else f'{_fmt(value):>{vwidth}}'
        lines.append(f'  {name:<{width}}  {text}  {target}'.rstrip())
    return '\n'.join(lines)


def plot(path, result) -> None:
    """
    x(t) with its ±2σ band against truth.

    C_Z and C_m against α (estimate, quasi-steady, measured, truth). Written atomically
    as PNG.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    if not str(path).endswith('.png'):
        raise AerostateError(f'--plot: must name a .png file, got {path}')
    est = result.estimates
    t = _column(est, 't')
    alpha_deg = np.degrees(_column(est, 'alpha'))
    x = np.array([e.state[0] for e in est])
    x_std = np.array([e.state_std[0] for e in est])
    coeff = np.array([e.coefficients for e in est])
    measured = np.array([e.measured for e in est])
    quasi = np.array([e.quasi_steady for e in est])
    true = result.truth.at(t) if result.truth is not None else None
    name = est[0].state_names[0]

    fig, axes = plt.subplots(3, 1, figsize=(8, 10), constrained_layout=True)
    ax = axes[0]
    since = t - t[0]        # stamps are seconds since the Unix epoch
    ax.fill_between(since, x - 2 * x_std, x + 2 * x_std, color='C0', alpha=0.25,
                    label='filter ±2σ')
    ax.plot(since, x, color='C0', lw=1.2, label='filter')
    if result.smoothed_state is not None:
        ax.plot(since, result.smoothed_state[:, 0], color='C2', lw=1.0, ls='--',
                label='RTS smoother')
    ax.plot(since, np.asarray(result.model.flow.x0(np.radians(alpha_deg))), color='C1', lw=0.8,
            ls=':', label='quasi-steady x0(α)')
    if true is not None and name in true:
        ax.plot(since, true[name], color='k', lw=1.0, label='truth')
    ax.set_xlabel('t [s] from the first estimate')
    ax.set_ylabel(name)
    ax.set_title(result.bag.rsplit('/', 1)[-1])
    ax.legend(loc='best', fontsize=8)
    for ax, cname in zip(axes[1:], ('C_Z', 'C_m')):
        i = COEFFICIENTS.index(cname)
        ax.plot(alpha_deg, measured[:, i], '.', color='0.75', ms=1.5, label='measured')
        ax.plot(alpha_deg, quasi[:, i], color='C1', lw=1.0, label='quasi-steady')
        ax.plot(alpha_deg, coeff[:, i], color='C0', lw=1.2, label='estimate (GK model)')
        if true is not None:
            ax.plot(np.degrees(true['alpha']), true['coefficients'][:, i], color='k', lw=0.8,
                    label='truth')
        ax.set_xlabel('α [deg]')
        ax.set_ylabel(cname)
        ax.legend(loc='best', fontsize=8)
    with atomic_path(path) as temporary:
        fig.savefig(temporary, format='png', dpi=110)
    plt.close(fig)


__all__ = ['columns', 'format_summary', 'plot', 'summary', 'write_csv']
