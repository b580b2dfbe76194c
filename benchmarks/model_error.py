"""
The estimator under model error: fresh seeds per case, the tables it is given wrong.

Test bed (until the synthesis presets with model error exist): each seed's
bag is synthesized with the packaged configuration (the truth), and the
estimator is given a PERTURBED copy of it, written to a temporary directory:

* ``env10``/``env20``: each static envelope (C_Z1, C_Z2, C_m1, C_m2) multiplied
  by 1 + A·s(α), s a seeded sum of three sinusoids in α normalized to
  max |s| = 1 over the table grid, A = 0.1 or 0.2 (a basis unlike the
  estimator's hat-function corrections);
* ``tau``: τ1 and τ2 each off by a seeded ±30 %;
* ``buffet``: exact tables, a band-limited (2–12 Hz) C_Z load of standard
  deviation 0.05 times the separation 1 − x_true added to the IMU's specific
  force (through q̄S/m) before the estimator sees it;
* ``exact``: the packaged configuration itself.

With ``--testbed`` the truth itself flies the model error instead (the
synthesis presets ``<maneuver>_<case>`` of doc/model-error.md: env10,
env20, tau_reattach, x0_skew, buffet; ``exact`` the maneuver itself) and the
estimator is given the packaged configuration.

``python -m benchmarks --long --only model_error_env10_x_rmse`` (``make
bench`` with ``--long``) runs the ±10 % case as one figure. Usage:
``python -m benchmarks.model_error [--testbed] [--cases env10,env20]
[--seeds 101-110] [--presets pitch_up_60,pitch_up_90] [--settings KEY=VALUE ...]``;
prints one row per (case, preset, seed) and the mean per case against the
targets. Bags are cached in ``$AEROSTATE_BENCH_CACHE`` (default: a folder
in the temporary directory).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path
import sys
import tempfile
import time

from aerostate_ros import records
from aerostate_ros.bag import BagWriter
from aerostate_ros.config_files import resolve_config
from aerostate_ros.estimation.estimator import FlowStateEstimator
from aerostate_ros.estimation.validation import InputPipeline
from aerostate_ros.model import load_model
from aerostate_ros.model.config import build_model, read_yaml
from aerostate_ros.replay import report
from aerostate_ros.replay.direct import load_settings, read_bag, ReplayResult
from aerostate_ros.sim.presets import synthesize
from benchmarks.registry import benchmark
import numpy as np
from scipy.signal import butter, sosfiltfilt
import yaml

ENVELOPES = ('C_Z1', 'C_Z2', 'C_m1', 'C_m2')
BUFFET_C_Z_STD = 0.05
CASES = ('exact', 'env10', 'env20', 'tau', 'buffet')
TARGETS = {'exact': {},
           'env10': {'x_rmse': 0.05, 'coverage': 0.9, 'nees': (0.3, 3.0), 'ratio': 3.0},
           'env20': {'x_rmse': 0.08, 'coverage': 0.85}, 'tau': {'x_rmse': 0.03},
           'tau_reattach': {'x_rmse': 0.03, 'smoother <= filter': True},
           'buffet': {'x_rmse': 0.05, 'coverage': 0.9}}
CACHE = Path(os.environ.get('AEROSTATE_BENCH_CACHE', Path(tempfile.gettempdir())
                            / 'aerostate_model_error_bags'))


def bag_for(preset: str, seed: int) -> Path:
    """Return the bag of (preset, seed) synthesized with the packaged configuration (cached)."""
    CACHE.mkdir(parents=True, exist_ok=True)
    path = CACHE / f'{preset}_{seed}.mcap'
    if not path.is_file():
        synthesis = synthesize(preset, seed=seed)
        with BagWriter(str(path), synthesis.metadata) as writer:     # atomic itself
            for _, topic, msg in synthesis.messages():
                writer.write(topic, msg)
    return path


def envelope_factor(alpha_deg, amplitude: float, rng) -> np.ndarray:
    """1 + A·s(α), s a sum of three sinusoids with seeded amplitudes, periods and phases."""
    alpha = np.asarray(alpha_deg, dtype=float)
    s = np.zeros_like(alpha)
    for _ in range(3):
        period = rng.uniform(40.0, 160.0)
        s += rng.uniform(0.3, 1.0) * np.sin(2.0 * np.pi * alpha / period + rng.uniform(0, 6.3))
    return 1.0 + amplitude * s / np.max(np.abs(s))


def perturbed_config(case: str, seed: int, directory: Path) -> Path:
    """Write the configuration the estimator is given in ``case`` to ``directory``."""
    source = resolve_config('generic_fighter.yaml')
    data = read_yaml(source)
    rng = np.random.default_rng([seed, CASES.index(case)])
    if case in ('env10', 'env20'):
        amplitude = 0.1 if case == 'env10' else 0.2
        alpha = data['tables']['alpha_deg']
        for name in ENVELOPES:
            factor = envelope_factor(alpha, amplitude, rng)
            data['tables'][name] = [float(v) for v in np.asarray(data['tables'][name]) * factor]
    elif case == 'tau':
        for key in ('tau1', 'tau2'):
            data['flow_state'][key] *= float(1.0 + 0.3 * rng.choice([-1.0, 1.0]))
    path = directory / f'{case}_{seed}.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    build_model(read_yaml(path), source=str(path))      # fails here if it is not loadable
    return path


def buffeted(inputs, truth, model, seed: int):
    """
    Return the inputs with a band-limited C_Z load of 1σ 0.05·(1 − x_true) added.

    It enters the IMU's specific force (z) through q̄S/m, with the bag's dynamic pressure.
    """
    imu = [i for i, r in enumerate(inputs) if isinstance(r, records.ImuSample)]
    t = np.array([inputs[i].t for i in imu])
    pressure = [r for r in inputs if isinstance(r, records.DynamicPressure)]
    qbar = np.interp(t, [r.t for r in pressure], [r.pascal for r in pressure])
    rng = np.random.default_rng([seed, 77])
    sos = butter(4, [2.0, 12.0], btype='bandpass', fs=1.0 / np.median(np.diff(t)), output='sos')
    shape = sosfiltfilt(sos, rng.standard_normal(len(t)))
    load = BUFFET_C_Z_STD * (1.0 - truth.at(t)['x']) * shape / np.std(shape)
    out = list(inputs)
    scale = model.geometry.area_m2 / model.mass.mass_kg
    for k, i in enumerate(imu):
        record = inputs[i]
        out[i] = dataclasses.replace(record, linear_acceleration=record.linear_acceleration
                                     + np.array([0.0, 0.0, load[k] * qbar[k] * scale]))
    return out


def run_case(case, preset, seed, settings, directory, testbed=False):
    """Return the replay summary of one (case, preset, seed)."""
    if testbed:        # the truth flies the model error; the estimator has the configuration
        bag = bag_for(preset if case == 'exact' else f'{preset}_{case}', seed)
        model = load_model(resolve_config('generic_fighter.yaml'))
        return _replay(bag, model, settings, None)
    bag = bag_for(preset, seed)
    model = load_model(perturbed_config(case, seed, directory))
    if case != 'buffet':
        return _replay(bag, model, settings, None)
    nominal = load_model(resolve_config('generic_fighter.yaml'))
    return _replay(bag, model, settings,
                   lambda inputs, truth: buffeted(inputs, truth, nominal, seed))


def _replay(bag, model, settings, transform):
    estimator = FlowStateEstimator(model, settings, keep_history=True)
    pipeline = InputPipeline(estimator, settings)
    inputs, truth = read_bag(bag, validator=pipeline.validator)
    if transform is not None:
        inputs = transform(inputs, truth)
    start = time.perf_counter()
    estimates = []
    for record in inputs:
        estimates.extend(pipeline.push(record))
    estimates.extend(pipeline.finish())
    elapsed = time.perf_counter() - start
    result = ReplayResult(bag=str(bag), model=model, settings=settings, estimates=estimates,
                          health=estimator.health, elapsed_s=elapsed, records=len(inputs),
                          duration_s=inputs[-1].t - inputs[0].t, truth=truth)
    _, result.smoothed_state, result.smoothed_std = estimator.smoothed()
    return report.summary(result)


@benchmark('model_error_env10_x_rmse', unit='x RMSE', target=0.05, lower_is_better=True,
           long=True)
def env10_x_rmse(runner):
    """Online x RMSE, envelopes +-10 %, pitch_up_60, mean of seeds 101-110 (perturbed bed)."""
    settings = load_settings()
    with tempfile.TemporaryDirectory() as tmp:
        return float(np.mean([run_case('env10', 'pitch_up_60', seed, settings, Path(tmp))
                              ['x_rmse_filter'] for seed in range(101, 111)]))


def parse_seeds(text):
    if '-' in text:
        low, high = text.split('-')
        return list(range(int(low), int(high) + 1))
    return [int(s) for s in text.split(',')]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cases', default='exact,env10,env20,tau,buffet')
    parser.add_argument('--presets', default='pitch_up_60,pitch_up_90')
    parser.add_argument('--seeds', default='101-110')
    parser.add_argument('--settings', nargs='*', default=[], metavar='KEY=VALUE')
    parser.add_argument('--testbed', action='store_true',
                        help="the synthesis presets' model errors (the truth flies them: "
                             '<preset>_<case>, cases env10, env20, tau_reattach, x0_skew, '
                             'buffet, exact) instead of a perturbed configuration')
    args = parser.parse_args(argv)
    changes = {}
    for item in args.settings:
        key, value = item.split('=', 1)
        changes[key] = yaml.safe_load(value)
    settings = load_settings().with_changes(**changes) if changes else load_settings()
    keys = ('x_rmse_filter', 'x_rmse_smoother', 'x_rmse_quasi_steady', 'coverage_2sigma',
            'coverage_2sigma_smoother', 'x_nees', 'C_Z_ratio_dynamic', 'C_m_ratio_dynamic')
    short = ('x_filt', 'x_smoo', 'x_qs', 'cov', 'cov_sm', 'nees', 'CZ_rat', 'Cm_rat')
    print(f"{'case':7} {'preset':12} {'seed':>4} " + ' '.join(f'{k:>7}' for k in short))
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases.split(','):
            rows = []
            for preset in args.presets.split(','):
                for seed in parse_seeds(args.seeds):
                    f = run_case(case, preset, seed, settings, Path(tmp), args.testbed)
                    rows.append([f[k] for k in keys])
                    print(f'{case:7} {preset:12} {seed:4d} '
                          + ' '.join(f'{v:7.4f}' for v in rows[-1]), flush=True)
            mean = np.nanmean(np.array(rows), axis=0)
            worst_ratio = np.nanmax(np.array(rows)[:, 1] / np.array(rows)[:, 0])
            print(f'{case:7} {"MEAN":12} {"":4} ' + ' '.join(f'{v:7.4f}' for v in mean)
                  + f'   worst smoother/filter {worst_ratio:.3f}   '
                  + f'targets {TARGETS.get(case, {})}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
