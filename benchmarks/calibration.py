"""
Calibration of the output-error fit over seeds (benchmark-sized; not in the tests).

For each seed: synthesize pitch_up_60 and roll_oscillation_35 with the
default sensor noise, fit all parameters from 40% off, and record the
relative error and whether the ±2-standard-error interval covers the truth
(targets: τ1, τ2 within 5%, a1, α* within 3%, K_β, τ3 within 10%; the
interval covers the truth for ≥ 85% of the seeds, per parameter). The
table also gives z = (estimate − truth)/standard error: for honest standard
errors its mean is near 0 and its RMS near 1.

With ``--prediction`` each seed also gets a held-out pitch_up_90 bag, and
the estimator (:func:`aerostate_ros.replay.direct.run_direct`, default
settings) runs on it once with the true configuration and once with the
fitted one; the target is an x RMSE of the fitted run within 10% of the
true run's.

    python -m benchmarks.calibration --seeds 20 [--first 1000]
        [--bags DIR] [--prediction]

``--bags`` keeps the synthesized bags (named preset_seed.mcap) and reuses
those already there; without it they go to a temporary directory.
"""

from __future__ import annotations

import argparse
import datetime
import os
from pathlib import Path
import platform
import sys
import tempfile

from aerostate_ros.cli import main as aerostate_main
from aerostate_ros.identification.output_error import (
    config_value,
    fit_output_error,
    PARAMETERS,
    read_maneuver,
    set_config_value,
)
from aerostate_ros.model.config import build_model, read_yaml
from aerostate_ros.sim.presets import resolve_config
import numpy as np

CONFIG = 'generic_fighter.yaml'
PRESETS = ('pitch_up_60', 'roll_oscillation_35')
HELD_OUT_PRESET = 'pitch_up_90'
START_FACTORS = {'tau1': 1.4, 'tau2': 1 / 1.4, 'a1': 1.4, 'alpha_star': 1 / 1.4,
                 'blend_a': 1.4, 'K_beta': 1 / 1.4, 'tau3': 1.4}
# Issue 6: relative accuracy, coverage of the ±2-standard-error interval,
# x RMSE of the estimator with the fitted configuration over the true one's.
TOLERANCE = {'tau1': 0.05, 'tau2': 0.05, 'a1': 0.03, 'alpha_star': 0.03, 'K_beta': 0.10,
             'tau3': 0.10}
MIN_COVERAGE = 0.85
MAX_RMSE_RATIO = 1.10


def bag(directory: Path, preset: str, seed: int) -> Path:
    """``directory``/preset_seed.mcap, synthesized unless it is there already."""
    path = directory / f'{preset}_{seed}.mcap'
    if not path.is_file():
        if aerostate_main(['synth', preset, '--seed', str(seed), '--out', str(path)]) != 0:
            raise RuntimeError(f'aerostate synth {preset} --seed {seed} failed')
    return path


def start_config() -> dict:
    """Return the true configuration with every parameter of :data:`START_FACTORS` 40% off."""
    start = read_yaml(resolve_config(CONFIG))
    for name, factor in START_FACTORS.items():
        key = PARAMETERS[name].key
        set_config_value(start, key, float(config_value(start, key)) * factor)
    return start


def x_rmse(path: Path, model) -> float:
    """Return the x RMSE of the estimator's filter on the bag, with ``model``."""
    from aerostate_ros.replay import direct, report
    result = direct.run_direct(path, direct.load_settings(), model=model, smooth=False)
    return float(report.summary(result)['x_rmse_filter'])


def run_seed(seed: int, truth: dict, directory: Path, prediction: bool) -> dict:
    model = build_model(truth)
    maneuvers = [read_maneuver(bag(directory, preset, seed), model) for preset in PRESETS]
    fit = fit_output_error(start_config(), maneuvers)
    out = {'estimate': fit.estimate}
    if prediction:
        held_out = bag(directory, HELD_OUT_PRESET, seed)
        out['x_rmse_true'] = x_rmse(held_out, model)
        out['x_rmse_fitted'] = x_rmse(held_out, build_model(fit.config))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=20)
    parser.add_argument('--first', type=int, default=1000)
    parser.add_argument('--bags', type=Path, help='keep (and reuse) the synthesized bags here')
    parser.add_argument('--prediction', action='store_true',
                        help=f'also run the estimator on a held-out {HELD_OUT_PRESET} per seed')
    args = parser.parse_args(argv)
    truth = read_yaml(resolve_config(CONFIG))
    true_values = {name: float(config_value(truth, p.key)) / p.file_scale
                   for name, p in PARAMETERS.items()}
    errors = {name: [] for name in PARAMETERS}
    z = {name: [] for name in PARAMETERS}
    ratios = []
    with tempfile.TemporaryDirectory() as scratch:
        directory = args.bags or Path(scratch)
        directory.mkdir(parents=True, exist_ok=True)
        for seed in range(args.first, args.first + args.seeds):
            result = run_seed(seed, truth, directory, args.prediction)
            estimate = result['estimate']
            for name in PARAMETERS:
                value, se = estimate.value(name), estimate.standard_error(name)
                errors[name].append(value / true_values[name] - 1.0)
                z[name].append((value - true_values[name]) / se)
            line = f'seed {seed}: ' + ', '.join(f'{n} {100 * errors[n][-1]:+.2f}%'
                                                for n in PARAMETERS)
            if args.prediction:
                ratios.append(result['x_rmse_fitted'] / result['x_rmse_true'])
                line += (f"; x RMSE on {HELD_OUT_PRESET}: true {result['x_rmse_true']:.5f}, "
                         f"fitted {result['x_rmse_fitted']:.5f} ({ratios[-1]:.3f})")
            print(line, flush=True)
    print(f'\n{args.seeds} seeds from {args.first}, {datetime.date.today().isoformat()}, '
          f'{platform.node()} ({os.cpu_count()} cores, load {os.getloadavg()[0]:.1f})')
    print(f"{'parameter':<12} {'coverage':>9} {'max |err|':>10} {'rms err':>9} {'mean z':>7} "
          f"{'rms z':>6}  target")
    met = True
    for name in PARAMETERS:
        e, zz = np.array(errors[name]), np.array(z[name])
        coverage = float(np.mean(np.abs(zz) <= 2.0))
        target = f'coverage >= {MIN_COVERAGE:.0%}'
        ok = coverage >= MIN_COVERAGE
        if name in TOLERANCE:
            target += f', |err| < {TOLERANCE[name]:.0%}'
            ok = ok and float(np.max(np.abs(e))) < TOLERANCE[name]
        met = met and ok
        print(f'{name:<12} {coverage:9.0%} {np.max(np.abs(e)):10.2%} '
              f'{np.sqrt(np.mean(e * e)):9.2%} {np.mean(zz):+7.2f} '
              f"{np.sqrt(np.mean(zz * zz)):6.2f}  {target}: {'met' if ok else 'NOT met'}")
    if args.prediction:
        r = np.array(ratios)
        ok = bool(np.all(r <= MAX_RMSE_RATIO))
        met = met and ok
        print(f'x RMSE on {HELD_OUT_PRESET}, fitted over true configuration: median '
              f'{np.median(r):.3f}, max {np.max(r):.3f}, within {MAX_RMSE_RATIO - 1:.0%} for '
              f"{np.sum(r <= MAX_RMSE_RATIO)}/{len(r)} seeds: {'met' if ok else 'NOT met'}")
    print('all targets met' if met else 'some targets NOT met')
    return 0


if __name__ == '__main__':
    sys.exit(main())
