"""
Estimator benchmarks: throughput (``make bench``) and the accuracy report.

Throughput, registered in :mod:`benchmarks.registry` (single thread):

* ``filter_step`` -- one step of the flow-state EKF as the estimator runs
  it per IMU sample (:class:`~aerostate_ros.estimation.filter.FlowStateFilter`:
  ``predict`` -- process noise, the model's exact step and its Jacobian,
  filterpy's predict; ``update`` -- the coefficients and their Jacobian,
  gating, filterpy's Joseph-form update; ``divergence``) on a 200 Hz pitch
  oscillation 10°..50° with noisy C_Z and C_l; target 20,000 per second.
* ``filterpy_step`` -- the reference for ``filter_step``: filterpy's
  ``ExtendedKalmanFilter`` predict + update alone, the estimator's sizes
  (its states with the table corrections, its fused coefficients),
  constant matrices, nothing else; ``filter_step`` minus it is the
  estimator's own per-sample work (model step, process noise, coefficients,
  gating, health).
* ``core_vs_filterpy`` -- the CPU time per IMU step of the whole core
  (input pipeline and :class:`FlowStateEstimator` over every record of the
  bundled ``pitch_up_60`` bag: air data, dynamic pressure, controls and
  IMU) over that of ``filterpy_step``, the two alternating in one run;
  target at most 4.
* ``estimator_imu`` -- :meth:`FlowStateEstimator.process` over every record
  of the bundled ``pitch_up_90`` bag (air data, dynamic pressure, controls,
  IMU: tracker, angular-acceleration fit, coefficient extraction, EKF,
  estimate with quasi-steady baseline), per IMU sample: the end-to-end cost.

Accuracy, ``python -m benchmarks.estimation``: the accuracy figures
(x RMSE of filter, smoother and quasi-steady baseline, 2σ coverage, NEES,
smallest x_std, dynamic-segment C_Z and C_m ratios, x RMSE with τ1 and τ2
30 % off) on every bundled flight bag and on fresh seeds of the same
presets, synthesized with ``aerostate synth`` into a temporary directory.
"""

from __future__ import annotations

import argparse
from dataclasses import astuple
from functools import lru_cache
import math
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

from aerostate_ros.errors import AerostateError
from aerostate_ros.model import Inputs
from benchmarks.model import config_model, manoeuvre_inputs
from benchmarks.registry import benchmark
import numpy as np

BAGS_DIR = Path(__file__).resolve().parent.parent / 'bags'
FLIGHT_PRESETS = ('pitch_up_60', 'pitch_up_90', 'stall_approach_35', 'roll_oscillation_35',
                  'elevator_doublet', 'aileron_doublet')
DEFAULT_FRESH_SEEDS = (101, 202)
TAU_SCALES = (0.7, 1.3)


def _filter_workload(samples: int):
    """(estimator, inputs, measurements, their variances, dt) for ``samples`` steps at 200 Hz."""
    from aerostate_ros.estimation.estimator import FlowStateEstimator
    from aerostate_ros.estimation.settings import EstimatorSettings

    model = config_model('generic_fighter')
    estimator = FlowStateEstimator(model, EstimatorSettings.default())
    dt = 0.005
    # Python floats, as the estimator's air-data tracker produces them.
    inputs = [Inputs(*(float(v) for v in astuple(u)))
              for u in manoeuvre_inputs(100.0, samples, dt)]
    states, outputs = model.simulate(np.arange(samples + 1) * dt, inputs)
    rng = np.random.default_rng(0)
    z = np.column_stack([outputs['C_Z'] + rng.normal(0.0, 0.01, samples + 1),
                         outputs['C_l'] + rng.normal(0.0, 0.001, samples + 1)]).tolist()
    return estimator, inputs, z, [0.02 ** 2, 0.001 ** 2], dt


@benchmark('filter_step', unit='steps/s', target=20_000)
def filter_step(runner) -> float:
    """Flow-state EKF predict + update (model's exact step, filterpy), 2 coefficients fused."""
    steps = runner.count(20_000, quick=500)
    estimator, inputs, z, variances, dt = _filter_workload(steps)
    filt = estimator.flow_filter
    start = estimator.model.steady_state(inputs[0])

    def batch():
        filt.initialize(start, [0.05, 0.01], [0.01, 0.001])
        for k in range(1, steps + 1):       # FlowStateEstimator's calls per IMU sample
            filt.predict(inputs[k - 1], inputs[k], dt)
            filt.update(inputs[k], z[k], variances)
            filt.divergence()

    return runner.rate(batch, steps)


def _filterpy_reference(dim_x: int, dim_z: int, steps: int):
    """
    Return a batch of ``steps`` bare filterpy EKF predict + update calls of these sizes.

    Constant F, Q, H, R: filterpy's own cost alone, the reference of the core's.
    """
    from filterpy.kalman import ExtendedKalmanFilter

    kf = ExtendedKalmanFilter(dim_x=dim_x, dim_z=dim_z)
    kf.F = np.eye(dim_x) * 0.99
    kf.Q = np.eye(dim_x) * 1e-7
    kf.R = np.eye(dim_z) * 1e-4
    H = np.zeros((dim_z, dim_x))
    H[:, :dim_z] = np.eye(dim_z)
    H[:, dim_z:2 * dim_z] = np.eye(dim_z)
    z = np.linspace(-1.0, 0.01, dim_z)

    def batch():
        kf.x = np.zeros(dim_x)
        kf.P = np.eye(dim_x) * 0.01
        for _ in range(steps):
            kf.predict()
            kf.update(z, lambda _x: H, lambda _x: z)

    return batch


def _estimator_sizes():
    """(states, fused measurements) of the flow-state filter with the packaged settings."""
    from aerostate_ros.estimation.estimator import FlowStateEstimator
    from aerostate_ros.estimation.settings import EstimatorSettings

    settings = EstimatorSettings.default()
    estimator = FlowStateEstimator(config_model('generic_fighter'), settings)
    return estimator.flow_filter.dim, len(settings.fused_coefficients)


@benchmark('filterpy_step', unit='steps/s', target=None)
def filterpy_step(runner) -> float:
    """Time the reference: bare filterpy EKF predict + update, the estimator's sizes."""
    steps = runner.count(20_000, quick=500)
    return runner.rate(_filterpy_reference(*_estimator_sizes(), steps), steps)


@benchmark('core_vs_filterpy', unit='x', target=4.0, lower_is_better=True)
def core_vs_filterpy(runner) -> float:
    """CPU per IMU step of the core (pitch_up_60, all inputs) over a bare filterpy step."""
    from aerostate_ros import records
    from aerostate_ros.estimation.estimator import FlowStateEstimator
    from aerostate_ros.estimation.settings import EstimatorSettings
    from aerostate_ros.estimation.validation import InputPipeline

    inputs = _bag_records('pitch_up_60')
    if runner.quick:
        inputs = _first_second(inputs, 'pitch_up_60')
    imu = sum(1 for r in inputs if isinstance(r, records.ImuSample))
    settings = EstimatorSettings.default()
    model = config_model('generic_fighter')
    reference = _filterpy_reference(*_estimator_sizes(), imu)

    def core():
        pipeline = InputPipeline(FlowStateEstimator(model, settings), settings)
        for record in inputs:
            pipeline.push(record)
        pipeline.finish()

    core_cpu, reference_cpu = [], []
    for _ in range(runner.repeats):            # alternating, so both see the same load
        for batch, cpu in ((core, core_cpu), (reference, reference_cpu)):
            start = time.process_time()
            batch()
            cpu.append(time.process_time() - start)
    core_us = 1e6 * statistics.median(core_cpu) / imu
    reference_us = 1e6 * statistics.median(reference_cpu) / imu
    print(f'  core_vs_filterpy: core {core_us:.0f} us CPU per IMU step ({imu} IMU steps, '
          f'{len(inputs)} records of pitch_up_60 through the input pipeline), bare filterpy '
          f'predict + update {reference_us:.1f} us (medians of {runner.repeats}, alternating); '
          f'load average {os.getloadavg()[0]:.1f}')
    return core_us / reference_us


def _first_second(inputs, name: str) -> list:
    """Return the records of the bag's first second (counted from the bag's start)."""
    from aerostate_ros.bag import BagReader, seconds_since_start
    start_ns = BagReader(BAGS_DIR / f'{name}.mcap').start_time_ns()
    return [r for r in inputs if seconds_since_start(r.t, start_ns) < 1.0]


@lru_cache(maxsize=1)
def _bag_records(name: str):
    from aerostate_ros.replay.direct import read_bag
    path = BAGS_DIR / f'{name}.mcap'
    if not path.is_file():
        raise AerostateError(f'{path}: bundled bag missing')
    inputs, _ = read_bag(path)
    return inputs


@benchmark('estimator_imu', unit='IMU/s', target=None)
def estimator_imu(runner) -> float:
    """FlowStateEstimator.process end to end on pitch_up_90 (all topics), per IMU sample."""
    from aerostate_ros import records
    from aerostate_ros.estimation.estimator import FlowStateEstimator
    from aerostate_ros.estimation.settings import EstimatorSettings

    inputs = _bag_records('pitch_up_90')
    if runner.quick:
        inputs = _first_second(inputs, 'pitch_up_90')
    imu = sum(1 for r in inputs if isinstance(r, records.ImuSample))
    model = config_model('generic_fighter')
    settings = EstimatorSettings.default()

    def batch():
        estimator = FlowStateEstimator(model, settings)
        for record in inputs:
            estimator.process(record)

    return runner.rate(batch, imu)


# -- accuracy report -------------------------------------------------------------------

def _synthesize(preset: str, seed: int, directory: Path) -> Path:
    out = directory / f'{preset}_seed{seed}.mcap'
    proc = subprocess.run([sys.executable, '-m', 'aerostate_ros.cli', 'synth', preset,
                           '--out', str(out), '--seed', str(seed)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise AerostateError(f'synth {preset} --seed {seed}: {proc.stderr.strip()}')
    return out


def accuracy_row(bag: Path, settings, model, perturbed: dict) -> dict:
    from aerostate_ros.replay import report
    from aerostate_ros.replay.direct import run_direct

    row = report.summary(run_direct(bag, settings, model))
    for scale, wrong in perturbed.items():
        row[f'x_rmse_tau_x{scale:g}'] = report.summary(
            run_direct(bag, settings, wrong, smooth=False))['x_rmse_filter']
    return row


def _marks(name: str, row: dict) -> list:
    """Return the accuracy targets this row misses."""
    from aerostate_ros.replay import report
    misses = []
    limit = report.TARGET_X_RMSE_PITCH_UP if name.startswith('pitch_up') else report.TARGET_X_RMSE
    if not row['x_rmse_filter'] <= limit:
        misses.append(f'x RMSE > {limit:g}')
    if not row['x_rmse_smoother'] < row['x_rmse_filter']:
        misses.append('smoother not below filter')
    if not row['coverage_2sigma'] >= report.TARGET_COVERAGE:
        misses.append('2-sigma coverage')
    for c in ('C_Z', 'C_m'):
        ratio = row[f'{c}_ratio_dynamic']
        if not math.isnan(ratio) and not ratio >= report.TARGET_RATIO:
            misses.append(f'{c} ratio < {report.TARGET_RATIO:g}')
    for key in (k for k in row if k.startswith('x_rmse_tau_x')):
        if not row[key] <= 0.06:
            misses.append(f'{key} > 0.06')
    return misses


def _format(rows) -> str:
    head = (f"{'bag':<29} {'x filt':>8} {'smooth':>8} {'s cov':>6} {'qs':>6} {'cov2s':>6} "
            f"{'NEES':>5} "
            f"{'std min':>7} {'C_Z r':>6} {'C_m r':>6} "
            + ' '.join(f"{'tau x' + format(s, 'g'):>8}" for s in TAU_SCALES) + '  misses')
    lines = [head, '-' * len(head)]
    for name, row in rows:
        taus = ' '.join(f"{row[f'x_rmse_tau_x{s:g}']:8.5f}" for s in TAU_SCALES)
        misses = _marks(name, row)
        lines.append(
            f"{name:<29} {row['x_rmse_filter']:8.5f} {row['x_rmse_smoother']:8.5f} "
            f"{row['coverage_2sigma_smoother']:6.3f} "
            f"{row['x_rmse_quasi_steady']:6.3f} {row['coverage_2sigma']:6.3f} "
            f"{row['x_nees']:5.2f} {row['x_std_min']:7.4f} "
            f"{row['C_Z_ratio_dynamic']:6.1f} {row['C_m_ratio_dynamic']:6.1f} {taus}  "
            + ('; '.join(misses) if misses else 'all met'))
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m benchmarks.estimation',
        description='Estimator accuracy (against its targets) on the bundled flight bags and on '
                    'fresh seeds synthesized with `aerostate synth`.')
    parser.add_argument('--seeds', type=int, nargs='*', default=list(DEFAULT_FRESH_SEEDS),
                        help='fresh sensor seeds (default '
                             f"{' '.join(map(str, DEFAULT_FRESH_SEEDS))}; "
                             'none: bundled bags only)')
    parser.add_argument('--presets', nargs='*', default=list(FLIGHT_PRESETS),
                        help='flight presets (default: all six)')
    args = parser.parse_args(argv)
    from benchmarks.registry import machine_description
    from aerostate_ros.replay.direct import (
        load_estimator_model,
        load_settings,
        perturbed_model,
    )
    from aerostate_ros.estimation.settings import resolve_config

    try:
        settings = load_settings()
        model = load_estimator_model(settings)
        perturbed = {s: perturbed_model(resolve_config(settings.model_config), s)
                     for s in TAU_SCALES}
        print('\n'.join(machine_description()))
        print("x: flow state vs truth/flow_state; s cov: the smoother's 2-sigma coverage; qs: "
              'x0(alpha) quasi-steady; cov2s: share of '
              '|x - x_true| <= 2 x_std; C_Z r, C_m r: quasi-steady/filter RMSE where '
              '|alpha_dot| > 10 deg/s; tau xS: filter x RMSE with tau1, tau2 scaled by S\n')
        rows = []
        for preset in args.presets:
            bag = BAGS_DIR / f'{preset}.mcap'
            if not bag.is_file():
                raise AerostateError(f'{bag}: bundled bag missing')
            rows.append((f'{preset} (bundled)', accuracy_row(bag, settings, model, perturbed)))
        with tempfile.TemporaryDirectory(prefix='aerostate-bench-') as tmp:
            for seed in args.seeds:
                for preset in args.presets:
                    bag = _synthesize(preset, seed, Path(tmp))
                    rows.append((f'{preset} seed {seed}',
                                 accuracy_row(bag, settings, model, perturbed)))
        print(_format(rows))
        missed = [(name, _marks(name, row)) for name, row in rows if _marks(name, row)]
        print(f'\n{len(rows) - len(missed)} of {len(rows)} runs meet every target')
        return 0
    except AerostateError as exc:
        print(f'estimation bench: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
