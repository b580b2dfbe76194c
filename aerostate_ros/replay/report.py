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
from aerostate_ros.estimation.self_check import FLAG_COLUMNS
from aerostate_ros.model.aircraft import COEFFICIENTS
from aerostate_ros.output_files import atomic_path
from aerostate_ros.output_files import write_csv_chunks
from aerostate_ros.replay.table import REPORTED_COEFFICIENTS
import numpy as np

DYNAMIC_ALPHA_RATE = math.radians(10.0)
# The CSV's times to the nanosecond (a time of day in 12 digits would keep only 10 ms).
TIME_FORMATS = {'t_s': '%.9f', 't_since_start_s': '%.9f'}
# The accuracy targets, printed beside the figures (doc/benchmarks.md).
TARGET_X_RMSE = 0.05
TARGET_X_RMSE_PITCH_UP = 0.03
TARGET_RATIO = 3.0
TARGET_COVERAGE = 0.90


def _csv_columns(chunk, result, smoothed=None, truth=None) -> dict:
    """CSV columns of a chunk of the estimate table (degrees only in *_deg columns)."""
    table = result.estimate_table()
    names = table.state_names
    out = {
        't_s': chunk['t'],
        't_since_start_s': result.seconds_since_start(chunk['t']),
        'alpha_deg': np.degrees(chunk['alpha']),
        'beta_deg': np.degrees(chunk['beta']),
        'airspeed_mps': chunk['airspeed'],
        'qbar_pa': chunk['qbar'],
        'alpha_dot_deg_s': np.degrees(chunk['alpha_dot']),
        'beta_dot_deg_s': np.degrees(chunk['beta_dot']),
    }
    skip = set(out) | {'t', 'alpha', 'beta', 'airspeed', 'qbar', 'alpha_dot', 'beta_dot'}
    fused = result.settings.fused_coefficients
    for name in table.names:
        if name in skip or name.endswith(('_innovation', '_test_ratio', '_bias')):
            continue
        if name in FLAG_COLUMNS:
            continue
        out[name] = chunk[name]
    gate2 = result.settings.gate ** 2
    for name in fused:
        out[f'{name}_innovation'] = chunk[f'{name}_innovation']
        out[f'{name}_test_ratio'] = chunk[f'{name}_test_ratio']
        out[f'{name}_nis'] = out[f'{name}_test_ratio'] * gate2
    for name in FLAG_COLUMNS:
        out[name] = chunk[name]
    if smoothed is not None:
        state, std = smoothed
        for i, name in enumerate(names):
            out[f'{name}_smoothed'] = state[:, i]
            out[f'{name}_smoothed_std'] = std[:, i]
    if truth is not None:
        true = truth.at(chunk['t'])
        out['alpha_true_deg'] = np.degrees(true['alpha'])
        out['alpha_dot_true_deg_s'] = np.degrees(true['alpha_dot'])
        for name in names:
            if name in true:
                out[f'{name}_true'] = true[name]
        for name in REPORTED_COEFFICIENTS:
            out[f'{name}_true'] = true['coefficients'][:, COEFFICIENTS.index(name)]
    return out


def _csv_chunks(result):
    start = 0
    for chunk in result.estimate_table().chunks():
        rows = len(chunk['t'])
        smoothed = None if result.smoothed_state is None else (
            result.smoothed_state[start:start + rows], result.smoothed_std[start:start + rows])
        yield _csv_columns(chunk, result, smoothed, result.truth)
        start += rows


def columns(result) -> dict:
    """CSV columns, name → array, one row per estimate (degrees only in *_deg columns)."""
    pieces = list(_csv_chunks(result))
    return {name: np.concatenate([p[name] for p in pieces]) for name in pieces[0]}


def write_csv(path, result) -> None:
    """
    Write the CSV of :func:`columns`, header row first, atomically, a chunk of rows at a time.

    A salvaged bag's damage in a ``#`` comment line before it.
    """
    comment = None if result.damage is None else (
        f'salvaged: {result.bag} was read up to the damage ({result.damage})')
    write_csv_chunks(path, _csv_chunks(result), comment=comment, formats=TIME_FORMATS)


def _rmse(a, b, mask=None):
    d = np.asarray(a) - np.asarray(b)
    if mask is not None:
        d = d[mask]
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d * d))) if d.size else math.nan


def summary(result) -> dict:
    """Return the figures of the module docstring (NaN where the bag has no truth)."""
    table = result.estimate_table()
    steps = len(table)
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
    state_name = table.state_names[0]
    t = table['t']
    x = table[state_name]
    x_std = table[f'{state_name}_std']
    out['x_std_min'] = float(x_std.min())
    out['x_std_median'] = float(np.median(x_std))
    out.update(self_check.figures(table, result.settings.fused_coefficients,
                                  result.settings.gate, state_name))
    truth = result.truth
    if truth is None or state_name not in truth.flow_names:
        return out
    true = truth.at(t)
    x_true = true[state_name]
    alpha = table['alpha']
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
    for name in ('C_Z', 'C_m'):
        c_true = true['coefficients'][:, COEFFICIENTS.index(name)]
        filt = _rmse(table[name], c_true, dynamic) if dynamic.any() else math.nan
        qs = _rmse(table[f'{name}_qs'], c_true, dynamic) if dynamic.any() else math.nan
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


def tunnel_note(bag, result):
    """
    Return the one line on a wind-tunnel run replayed through the flight estimator, or None.

    The estimator measures the coefficients of a flying aircraft from its
    IMU; a tunnel rig's IMU measures the rig, which takes the loads.
    """
    if result.metadata.get('kind') != 'tunnel':
        return None
    return (f"note: {bag} is a wind-tunnel run ({result.metadata.get('config', '?')}); "
            'the estimator measures the coefficients of a flying aircraft from its IMU, and '
            'this IMU sits on the rig, which takes the loads (tunnel/balance): the estimates '
            f'({result.model.name}) say nothing about this run; `aerostate plot` shows it')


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
    table = result.estimate_table()
    name = table.state_names[0]
    t = table['t']
    alpha_deg = np.degrees(table['alpha'])
    x = table[name]
    x_std = table[f'{name}_std']
    true = result.truth.at(t) if result.truth is not None else None

    fig, axes = plt.subplots(3, 1, figsize=(8, 10), constrained_layout=True)
    ax = axes[0]
    since = result.seconds_since_start(t)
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
    ax.set_xlabel("t [s] since the bag's start")
    ax.set_ylabel(name)
    ax.set_title(result.bag.rsplit('/', 1)[-1])
    ax.legend(loc='best', fontsize=8)
    for ax, cname in zip(axes[1:], ('C_Z', 'C_m')):
        ax.plot(alpha_deg, table[f'{cname}_meas'], '.', color='0.75', ms=1.5, label='measured')
        ax.plot(alpha_deg, table[f'{cname}_qs'], color='C1', lw=1.0, label='quasi-steady')
        ax.plot(alpha_deg, table[cname], color='C0', lw=1.2, label='estimate (GK model)')
        if true is not None:
            ax.plot(np.degrees(true['alpha']), true['coefficients'][:, COEFFICIENTS.index(cname)],
                    color='k', lw=0.8, label='truth')
        ax.set_xlabel('α [deg]')
        ax.set_ylabel(cname)
        ax.legend(loc='best', fontsize=8)
    with atomic_path(path) as temporary:
        fig.savefig(temporary, format='png', dpi=110)
    plt.close(fig)


__all__ = ['columns', 'format_summary', 'plot', 'summary', 'tunnel_note', 'write_csv']
