"""
Identification under model error, over fresh seeds (benchmark-sized; not in the tests).

Two cases, each seed flying one stall sweep and one pitch-up to 60 deg with
the same truth (the model error's shapes are seeded by the run seed, so both
bags of a seed share one truth aircraft):

``envelopes``: the truth's static envelopes are off by a smooth ±20 %
(presets stall_sweep_env20, pitch_up_60_env20); the fit starts from the
configuration in the bags (the "tunnel database") and frees τ1, τ2, a1, α*,
blend_a and the envelope nodes the data cover (``env@*``). Reported: the
relative error of each fitted envelope at the nodes the data cover (at least
:data:`COVER_SAMPLES` fit samples within half a node spacing whose envelope
weight, g(x) for C_Z1, C_m1 and 1 − g(x) for C_Z2, C_m2 with the fitted x,
is at least :data:`COVER_WEIGHT`), relative to max(|truth|, 10 % of the
table's largest |truth|) so that C_m's zero crossing does not divide by
zero, and the relative errors of τ1, τ2. Targets: envelopes within 3 %,
τ1 and τ2 within 10 %.

``basin``: the exact model (presets stall_sweep, pitch_up_60); the fit starts
40 % off in τ1, τ2, a1, α*, blend_a, each up (×1.4) or down (/1.4) as the
seed draws it. A fit is in the right basin when α* is within 2 deg and τ1,
a1 within 20 % of the truth; a fit outside it must be refused by a check.
Target: ≥ 19 of 20 seeds in the right basin, the others refused.

    python -m benchmarks.identification_tables --case envelopes|basin
        [--seeds 20] [--first 2001] [--bags DIR] [--fit-rate HZ]

Seeds: the bundled bags (seeds 7, 17, 27) were used while developing the
fit; the benchmark's default seeds start at 2001 and were not looked at
before the recorded runs.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
from pathlib import Path
import platform
import sys
import tempfile
import time

from aerostate_ros.bag import BagReader
from aerostate_ros.errors import AerostateError
from aerostate_ros.identification.output_error import (
    config_value,
    fit_output_error,
    FIT_RATE_HZ,
    PARAMETERS,
    parse_free,
    read_maneuver,
    set_config_value,
    simulate_states,
)
from aerostate_ros.model.aircraft import blend
from aerostate_ros.model.config import build_model, read_yaml
from aerostate_ros.sim.presets import resolve_config
from benchmarks.calibration import bag
import numpy as np
import yaml

CONFIG = 'generic_fighter.yaml'
FLOW_FREE = ('tau1', 'tau2', 'a1', 'alpha_star', 'blend_a')
CASES = {'envelopes': ('stall_sweep_env20', 'pitch_up_60_env20'),
         'basin': ('stall_sweep', 'pitch_up_60')}
COVER_SAMPLES = 50
COVER_WEIGHT = 0.5
ENVELOPE_TOLERANCE = 0.03
TAU_TOLERANCE = 0.10
BASIN = {'alpha_star': 2.0 * math.pi / 180.0, 'tau1': 0.2, 'a1': 0.2}
OFF = 1.4


def truth_values(config: dict) -> dict:
    return {name: float(config_value(config, PARAMETERS[name].key)) / PARAMETERS[name].file_scale
            for name in FLOW_FREE}


def envelope_errors(fit, start: dict, truth_tables: dict) -> list:
    """Return (name, relative error, covered) of every fitted envelope node."""
    model = build_model(fit.config)
    grid = np.radians([float(a) for a in start['tables']['alpha_deg']])
    alpha, weight = [], []
    for b, m in enumerate(fit.maneuvers):
        biases = {n: fit.estimate.value(f'{n}[{b + 1}]')
                  for n in ('alpha_bias', 'beta_bias', 'accel_bias_z')}
        x = simulate_states(model, m, biases)[:, 0]
        alpha.append(m.inputs['alpha'] - biases['alpha_bias'])
        weight.append(blend(x, model.blend_a))
    alpha, weight = np.concatenate(alpha), np.concatenate(weight)
    out = []
    for p in fit.parameters:
        if p.index is None:
            continue
        table = p.key.split('.')[-1]
        spacing = np.diff(grid)
        half = 0.5 * min(spacing[max(p.index - 1, 0)], spacing[min(p.index, len(spacing) - 1)])
        near = np.abs(alpha - grid[p.index]) <= half
        share = weight if table.endswith('1') else 1.0 - weight
        covered = int(np.sum(near & (share >= COVER_WEIGHT))) >= COVER_SAMPLES
        true_table = np.asarray(truth_tables[table])
        true = float(np.interp(math.degrees(grid[p.index]), truth_tables['alpha_deg'],
                               true_table))
        scale = max(abs(true), 0.1 * float(np.max(np.abs(true_table))))
        out.append((p.name, (fit.estimate.value(p.name) - true) / scale, covered))
    return out


def run_envelopes(seed: int, directory: Path, fit_rate_hz: float) -> dict:
    paths = [bag(directory, preset, seed) for preset in CASES['envelopes']]
    with BagReader(paths[0]) as reader:
        metadata = reader.metadata()
    start = yaml.safe_load(metadata['config_yaml'])
    truth_tables = yaml.safe_load(metadata['model_error_truth'])['truth_tables']
    model = build_model(start)
    maneuvers = [read_maneuver(p, model, fit_rate_hz=fit_rate_hz) for p in paths]
    names, covered = parse_free(','.join(FLOW_FREE) + ',env@*', start)
    fit = fit_output_error(start, maneuvers, names, covered_only=covered)
    truth = truth_values(start)             # the envelope error leaves τ, x0 as configured
    errors = envelope_errors(fit, start, truth_tables)
    return {'fit': fit, 'errors': errors,
            'tau': {n: fit.estimate.value(n) / truth[n] - 1.0 for n in ('tau1', 'tau2')}}


def run_basin(seed: int, directory: Path, fit_rate_hz: float) -> dict:
    paths = [bag(directory, preset, seed) for preset in CASES['basin']]
    truth_config = read_yaml(resolve_config(CONFIG))
    truth = truth_values(truth_config)
    start = read_yaml(resolve_config(CONFIG))
    rng = np.random.default_rng([seed, 0xBA5])
    factors = {}
    for name in FLOW_FREE:
        factors[name] = OFF if rng.uniform() < 0.5 else 1.0 / OFF
        p = PARAMETERS[name]
        value = min(float(config_value(start, p.key)) * factors[name], 0.99) \
            if name == 'blend_a' else float(config_value(start, p.key)) * factors[name]
        set_config_value(start, p.key, value)
    model = build_model(truth_config)
    maneuvers = [read_maneuver(p, model, fit_rate_hz=fit_rate_hz) for p in paths]
    fit = fit_output_error(start, maneuvers, FLOW_FREE)
    values = {n: fit.estimate.value(n) for n in FLOW_FREE}
    right = (abs(values['alpha_star'] - truth['alpha_star']) <= BASIN['alpha_star']
             and all(abs(values[n] / truth[n] - 1.0) <= BASIN[n] for n in ('tau1', 'a1')))
    return {'fit': fit, 'right': right, 'factors': factors,
            'errors': {n: values[n] / truth[n] - 1.0 if n != 'alpha_star'
                       else math.degrees(values[n] - truth[n]) for n in FLOW_FREE}}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--case', choices=sorted(CASES), required=True)
    parser.add_argument('--seeds', type=int, default=20)
    parser.add_argument('--first', type=int, default=2001)
    parser.add_argument('--bags', type=Path, help='keep (and reuse) the synthesized bags here')
    parser.add_argument('--fit-rate', type=float, default=FIT_RATE_HZ,
                        help="fit samples per second (default %(default)g, identify's)")
    args = parser.parse_args(argv)
    began = time.time()
    results = []
    with tempfile.TemporaryDirectory() as scratch:
        directory = args.bags or Path(scratch)
        directory.mkdir(parents=True, exist_ok=True)
        for seed in range(args.first, args.first + args.seeds):
            run = run_envelopes if args.case == 'envelopes' else run_basin
            try:
                result = run(seed, directory, args.fit_rate)
            except AerostateError as exc:
                print(f'seed {seed}: error: {exc}', flush=True)
                continue
            fit = result['fit']
            failed = [c.name for c in fit.failed_checks]
            result['refused'] = bool(failed)
            results.append(result)
            if args.case == 'envelopes':
                covered = [abs(e) for _, e, c in result['errors'] if c]
                print(f'seed {seed}: {len(covered)} covered nodes of {len(result["errors"])} '
                      f'fitted, max |err| {max(covered):.2%}, median {np.median(covered):.2%}; '
                      f"tau1 {result['tau']['tau1']:+.2%}, tau2 {result['tau']['tau2']:+.2%}; "
                      f"checks failed: {', '.join(failed) or 'none'}", flush=True)
            else:
                errs = ', '.join(f'{n} {v:+.3g}' + ('deg' if n == 'alpha_star' else '')
                                 for n, v in result['errors'].items())
                print(f"seed {seed}: {'right' if result['right'] else 'WRONG'} basin, "
                      f"{'refused (' + ', '.join(failed) + ')' if failed else 'accepted'}; "
                      f'{errs}', flush=True)
    print(f'\n{len(results)} seeds from {args.first}, {datetime.date.today().isoformat()}, '
          f'{platform.node()} ({os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}), '
          f'{time.time() - began:.0f} s')
    if not results:
        return 1
    if args.case == 'envelopes':
        worst = [max(abs(e) for _, e, c in r['errors'] if c) for r in results]
        tau = np.array([[abs(r['tau']['tau1']), abs(r['tau']['tau2'])] for r in results])
        print(f'envelopes at covered nodes: worst per seed median {np.median(worst):.2%}, max '
              f'{max(worst):.2%}; within {ENVELOPE_TOLERANCE:.0%} for '
              f'{sum(w <= ENVELOPE_TOLERANCE for w in worst)}/{len(worst)} seeds')
        print(f'tau1 max |err| {tau[:, 0].max():.2%}, tau2 max |err| {tau[:, 1].max():.2%}; '
              f'both within {TAU_TOLERANCE:.0%} for '
              f'{int(np.sum(np.all(tau <= TAU_TOLERANCE, axis=1)))}/{len(tau)} seeds')
        print(f"refused by a check: {sum(r['refused'] for r in results)}/{len(results)}")
    else:
        right = sum(r['right'] and not r['refused'] for r in results)
        wrong_accepted = sum((not r['right']) and not r['refused'] for r in results)
        right_refused = sum(r['right'] and r['refused'] for r in results)
        print(f'right basin and accepted {right}/{len(results)}; wrong basin accepted '
              f'{wrong_accepted} (must be 0); right basin but refused {right_refused}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
