"""
The estimator under model error: the test bed's truths, fresh seeds per case.

Each (case, maneuver, seed) bag is synthesized by the model-error test bed
(:mod:`aerostate_ros.sim.model_error`): its truth flies the preset
``<maneuver>_<case>`` (doc/model-error.md: env10, env20, tau_reattach,
x0_skew, buffet; ``exact`` is the maneuver itself), and the estimator is
given the nominal configuration, the one the bag's metadata carries. The
error shapes and the buffet noise are seeded by the run's seed, so each seed
is another truth as well as other sensor noise.

Cases (CASES): exact, env10 and env20 on pitch_up_60 and pitch_up_90;
tau_reattach, buffet and x0_skew on pitch_up_60. The targets (TARGETS, from
the issue's table) are checked on the mean over the seeds of each case;
"smoother <= filter" on every run. x0_skew has no accuracy target of its own.

``python -m benchmarks --long --only model_error_env10_x_rmse`` (``make
bench`` with ``--long``) runs the ±10 % case as one figure. Usage:
``python -m benchmarks.model_error [--cases exact,env10] [--seeds 401-410]
[--settings KEY=VALUE ...]``; prints one row per (case, maneuver, seed), the
mean per case and the targets table with pass/fail. Bags are cached in
``$AEROSTATE_BENCH_CACHE`` (default: a folder in the temporary directory).
Seeds: those given with ``--seeds`` only; tune on some and report on others.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import tempfile
import time

from aerostate_ros.bag import BagReader, BagWriter
from aerostate_ros.config_files import resolve_config
from aerostate_ros.estimation.estimator import FlowStateEstimator
from aerostate_ros.estimation.validation import InputPipeline
from aerostate_ros.model import load_model
from aerostate_ros.replay import report
from aerostate_ros.replay.direct import load_settings, read_bag, ReplayResult
from aerostate_ros.sim.presets import synthesize
from benchmarks.registry import benchmark
import numpy as np
import yaml

# (case, maneuver) pairs, in the order printed.
CASES = (('exact', 'pitch_up_60'), ('exact', 'pitch_up_90'),
         ('env10', 'pitch_up_60'), ('env10', 'pitch_up_90'),
         ('env20', 'pitch_up_60'), ('env20', 'pitch_up_90'),
         ('tau_reattach', 'pitch_up_60'), ('buffet', 'pitch_up_60'),
         ('x0_skew', 'pitch_up_60'))
# The exact model's x RMSE before the model-error work, pitch_up_60 seeds 101-110
# (doc/design.md): the exact-model target is no worse than 1.5 times it.
EXACT_X_RMSE_BEFORE = 0.003
TARGETS = {'exact': {'x_rmse': 1.5 * EXACT_X_RMSE_BEFORE, 'coverage': 0.9},
           'env10': {'x_rmse': 0.05, 'coverage': 0.9, 'nees': (0.3, 3.0), 'ratio': 3.0},
           'env20': {'x_rmse': 0.08, 'coverage': 0.85},
           'tau_reattach': {'x_rmse': 0.03},
           'buffet': {'x_rmse': 0.05, 'coverage': 0.9},
           'x0_skew': {}}
KEYS = ('x_rmse_filter', 'x_rmse_smoother', 'x_rmse_quasi_steady', 'coverage_2sigma',
        'coverage_2sigma_smoother', 'x_nees', 'C_Z_ratio_dynamic', 'C_m_ratio_dynamic')
SHORT = ('x_filt', 'x_smoo', 'x_qs', 'cov', 'cov_sm', 'nees', 'CZ_rat', 'Cm_rat')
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


def run_case(case, preset, seed, settings):
    """Return the replay summary of one (case, maneuver, seed): the truth flies the case."""
    bag = bag_for(preset if case == 'exact' else f'{preset}_{case}', seed)
    return _replay(bag, load_model(resolve_config('generic_fighter.yaml')), settings)


def _replay(bag, model, settings):
    estimator = FlowStateEstimator(model, settings, keep_history=True)
    pipeline = InputPipeline(estimator, settings)
    inputs, truth = read_bag(bag, validator=pipeline.validator)
    start = time.perf_counter()
    estimates = []
    for record in inputs:
        estimates.extend(pipeline.push(record))
    estimates.extend(pipeline.finish())
    elapsed = time.perf_counter() - start
    result = ReplayResult(bag=str(bag), model=model, settings=settings, estimates=estimates,
                          health=estimator.health, elapsed_s=elapsed, records=len(inputs),
                          duration_s=inputs[-1].t - inputs[0].t,
                          start_time_ns=BagReader(bag).start_time_ns(), truth=truth)
    _, result.smoothed_state, result.smoothed_std = estimator.smoothed()
    return report.summary(result)


@benchmark('model_error_env10_x_rmse', unit='x RMSE', target=0.05, lower_is_better=True,
           long=True)
def env10_x_rmse(runner):
    """Online x RMSE, the test bed's envelopes +-10 %, pitch_up_60, mean of seeds 401-410."""
    settings = load_settings()
    return float(np.mean([run_case('env10', 'pitch_up_60', seed, settings)['x_rmse_filter']
                          for seed in range(401, 411)]))


def parse_seeds(text):
    if '-' in text:
        low, high = text.split('-')
        return list(range(int(low), int(high) + 1))
    return [int(s) for s in text.split(',')]


def verdicts(case, mean, rows) -> list:
    """Return (target, figure, met) of ``case``: its TARGETS on the mean, smoother <= filter."""
    figures = dict(zip(KEYS, mean))
    out = []
    target = TARGETS[case]
    if 'x_rmse' in target:
        out.append((f"x RMSE <= {target['x_rmse']:g}", figures['x_rmse_filter'],
                    figures['x_rmse_filter'] <= target['x_rmse']))
    if 'coverage' in target:
        out.append((f"coverage >= {target['coverage']:g}", figures['coverage_2sigma'],
                    figures['coverage_2sigma'] >= target['coverage']))
    if 'nees' in target:
        low, high = target['nees']
        out.append((f'NEES in [{low:g}, {high:g}]', figures['x_nees'],
                    low <= figures['x_nees'] <= high))
    for name in ('C_Z', 'C_m') if 'ratio' in target else ():
        ratio = figures[f'{name}_ratio_dynamic']
        out.append((f"{name} dynamic ratio >= {target['ratio']:g}", ratio,
                    ratio >= target['ratio']))
    worst = max(r[1] / r[0] for r in rows)
    out.append(('smoother <= filter (worst run)', worst, worst <= 1.0))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    names = [case for case, _ in CASES]
    parser.add_argument('--cases', default=','.join(sorted(set(names), key=names.index)))
    parser.add_argument('--presets', default='pitch_up_60,pitch_up_90',
                        help='maneuvers to fly (each case on those of CASES among them)')
    parser.add_argument('--seeds', default='401-410')
    parser.add_argument('--settings', nargs='*', default=[], metavar='KEY=VALUE')
    args = parser.parse_args(argv)
    changes = {}
    for item in args.settings:
        key, value = item.split('=', 1)
        changes[key] = yaml.safe_load(value)
    settings = load_settings().with_changes(**changes) if changes else load_settings()
    cases, presets = args.cases.split(','), args.presets.split(',')
    seeds = parse_seeds(args.seeds)
    started = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    print(f'seeds {args.seeds}; {started}; load {os.getloadavg()[0]:.1f}', flush=True)
    print(f"{'case':12} {'preset':12} {'seed':>4} " + ' '.join(f'{k:>7}' for k in SHORT))
    table = []
    for case, preset in CASES:
        if case not in cases or preset not in presets:
            continue
        rows = []
        for seed in seeds:
            f = run_case(case, preset, seed, settings)
            rows.append([f[k] for k in KEYS])
            print(f'{case:12} {preset:12} {seed:4d} '
                  + ' '.join(f'{v:7.4f}' for v in rows[-1]), flush=True)
        mean = np.nanmean(np.array(rows), axis=0)
        print(f'{case:12} {preset:12} {"mean":4} ' + ' '.join(f'{v:7.4f}' for v in mean),
              flush=True)
        table.append((case, preset, verdicts(case, mean, rows)))
    print(f'\ntargets (mean over seeds {args.seeds}; load {os.getloadavg()[0]:.1f} at the end)')
    print(f"{'case':12} {'preset':12} {'target':32} {'figure':>8}  result")
    for case, preset, checks in table:
        for target, figure, met in checks:
            print(f"{case:12} {preset:12} {target:32} {figure:8.4f}  {'pass' if met else 'FAIL'}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
