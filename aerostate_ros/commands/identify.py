"""
Fit the flow-state parameters of an aircraft configuration to recorded maneuvers (output error).

Reads the sensor topics of each bag (IMU, air data, control surfaces and,
when the bag has them, dynamic pressure or static pressure and
temperature; truth topics are ignored), reduces them to measured C_Z, C_m
and C_l with the configuration's mass and geometry, drives the model
(Goman & Khrabrov 1994, Eqs. 3, 9–14) along the measured motion and fits
the --free parameters (default tau1, tau2, a1, alpha_star, blend_a,
K_beta, tau3, those that move a --fit coefficient) plus, per bag, the vane
biases of alpha and beta and the accelerometer's z bias by least squares,
on the coefficients of --fit (default C_Z,C_m,C_l). The instruments
(topics, IMU frame, rotation and lever arm, air-data head position, joint
names, density) are those of the estimator parameter file --params
(default: the packaged one; --remap renames an input topic); no bag metadata
is needed. Rates are measured
from the stamps; a note says when a smoothing window is widened for a low
rate or the fit runs at a rate below the data's. Writes the start
configuration with the fitted values, loadable as it is; an
`identification:` block (ignored by the loader) holds the start values,
estimates, standard errors, correlations, sensor biases, warnings and the
bags with their rates and notes.

Several bags, a folder of bags or a glob pattern (quoted) make a campaign on
Dask distributed (as replay's): an in-process local cluster with one worker
process per core (--workers N) or a running scheduler (--scheduler ADDRESS).
Each bag is read and reduced on a worker; a bag that cannot be read is
reported ("BAG: failed: ...") and the fit runs on the others (exit status 1);
the global stage's grid points and the local fits from its candidates run on
the workers too, with the same results as in one process.

Envelope values at alpha nodes can be freed as env_<table>@<deg>,
env_<table>@* or env@*; a global stage over alpha_star, tau1 and a1 comes
first (--no-global skips it). Parameters the data do not excite are held at
their start (and named), channels no parameter moves are left out. Every fit
is checked (alpha_star near the data, x varying, no parameter at a bound,
finite standard errors); a fit failing a check exits 2 naming it and writes
nothing, unless --accept-failed-checks.
"""

from __future__ import annotations

import math
import sys

from aerostate_ros.errors import AerostateError

NAME = 'identify'
HELP = 'output-error fit of tau1, tau2, x0, blend_a, K_beta, tau3 to recorded bags'
# The arguments naming input and output files (checked, then committed, by aerostate_ros.cli).
INPUTS = ('bags', 'config', 'params')
OUTPUTS = ('out', 'plot')


def add_arguments(parser):
    parser.add_argument('bags', nargs='+', metavar='BAG',
                        help='recorded maneuvers (MCAP); several bags, a folder or a glob '
                             'pattern make a campaign on Dask')
    parser.add_argument('--out', required=True, metavar='FIT.yaml',
                        help='fitted configuration (written atomically)')
    parser.add_argument('--config', metavar='START.yaml',
                        help='start configuration (default: the one the first bag names)')
    parser.add_argument('--free', metavar='LIST',
                        help='parameters to fit, comma-separated (default: those of tau1, tau2, '
                             'a1, alpha_star, blend_a, K_beta, tau3 that move a --fit '
                             'coefficient); envelope nodes as env_C_Z1@30, env_C_Z1@* (its '
                             'nodes the data cover) or env@* (those of C_Z1, C_Z2, C_m1, C_m2)')
    parser.add_argument('--accept-failed-checks', action='store_true',
                        help='write the fit even when a check fails (the failures are recorded '
                             'in its identification: block)')
    parser.add_argument('--no-global', action='store_true',
                        help='skip the global stage (grid over alpha_star, tau1, a1)')
    parser.add_argument('--fit', default='C_Z,C_m,C_l', metavar='LIST',
                        help='coefficients in the cost, comma-separated (default: %(default)s)')
    parser.add_argument('--window-s', type=float, metavar='S',
                        help="the reduction's smoothing window (default 0.1 s, widened with a "
                             'note where a rate is too low for it)')
    from aerostate_ros.commands.instruments import add_input_arguments
    add_input_arguments(parser)
    parser.add_argument('--plot', metavar='OUT.png',
                        help='measured, start and fitted C_Z, C_m, C_l per bag')
    campaign = parser.add_argument_group('campaign (several bags)')
    campaign.add_argument('--scheduler', metavar='ADDRESS',
                          help='run on this Dask scheduler (default: a local cluster)')
    campaign.add_argument('--workers', type=int, metavar='N',
                          help='worker processes of the local cluster (default: one per core)')


def _start_config(args):
    from aerostate_ros.bag import BagReader
    from aerostate_ros.sim.presets import resolve_config
    if args.config is not None:
        return str(resolve_config(args.config))
    with BagReader(args.bags[0]) as reader:
        named = reader.metadata().get('config')
    if named is None:
        raise AerostateError(f'{args.bags[0]}: names no configuration; give --config')
    return str(resolve_config(named))


def _instruments(args) -> dict:
    """
    Return bag -> the instruments of ``--params`` and that bag's metadata.

    Their topics are those after ``--remap``; each bag's ``sensor_spec`` that
    differs from the parameter file is one line on stderr.
    """
    from dataclasses import replace

    from aerostate_ros.commands.instruments import input_settings, require_density
    from aerostate_ros.identification.maneuver import Instruments
    from aerostate_ros.inputs import input_topics
    out = {}
    for bag in args.bags:
        settings, remaps = input_settings(args, bag)
        require_density(bag, settings, remaps, args.params)
        instruments = Instruments.from_settings(settings, source=args.params or 'the packaged '
                                                'parameter file')
        topics = dict(instruments.topics)
        topics.update({name: topic for name, topic in input_topics(settings, remaps).items()
                       if name in topics})
        out[bag] = replace(instruments, topics=topics)
    return out


def _plot(path, fit):
    from aerostate_ros.output_files import atomic_path
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    bags = len(fit.maneuvers)
    figure, axes = plt.subplots(3, bags, figsize=(5 * bags, 7), sharex='col', squeeze=False)
    for b, maneuver in enumerate(fit.maneuvers):
        t = maneuver.t              # seconds since the bag's start
        for c, name in enumerate(('C_Z', 'C_m', 'C_l')):
            ax = axes[c, b]
            ax.plot(t, maneuver.measured[:, c], color='0.6', lw=0.8, label='measured')
            ax.plot(t, fit.start_prediction[b][:, c], '--', lw=1.0, label='start')
            ax.plot(t, fit.fitted_prediction[b][:, c], lw=1.0, label='fitted')
            ax.set_ylabel(name if name in fit.fit else f'{name} (not fitted)')
        axes[0, b].set_title(maneuver.description or maneuver.source, fontsize=9)
        axes[-1, b].set_xlabel("t [s] since the bag's start")
    axes[0, 0].legend(fontsize=8)
    figure.tight_layout()
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=110, format='png')
    plt.close(figure)


def _read_one(bag, model, instruments, window_s):
    """Read and reduce one bag on a campaign worker."""
    from aerostate_ros.identification.maneuver import read_maneuver
    return read_maneuver(bag, model, instruments, window_s=window_s)


def _read_campaign(engine, bags, model, instruments, window_s):
    """
    Return (maneuvers, bags read, {bag: error}) of the bags read on the engine's workers.

    ``instruments``: bag -> its :class:`~aerostate_ros.identification.maneuver.Instruments`.
    """
    from tqdm import tqdm
    failed = {}
    with tqdm(total=len(bags), desc='identify: read', unit='bag', file=sys.stderr) as bar:
        def progress(outcome):
            bar.update(1)
            if outcome.error:
                failed[outcome.bag] = outcome.error
                tqdm.write(f'{outcome.bag}: failed: {outcome.error}', file=sys.stderr)
        outcomes = engine.run_all(_read_one, bags, {'model': model, 'window_s': window_s},
                                  progress=progress,
                                  per_bag={bag: {'instruments': instruments[bag]} for bag in bags})
    read = [o for o in outcomes if not o.error]
    if not read:
        raise AerostateError(f'identify: none of the {len(bags)} bags could be read')
    return [o.figures for o in read], [o.bag for o in read], failed


def run(args) -> int:
    from aerostate_ros.identification.maneuver import read_maneuver
    from aerostate_ros.identification.output_error import (
        check_free,
        default_free,
        fit_output_error,
        identification_block,
        NUISANCE,
        parse_fit,
        parse_free,
    )
    from aerostate_ros.model.aircraft import Aircraft
    from aerostate_ros.model.config import build_model, read_yaml
    from aerostate_ros.output_files import atomic_path
    from aerostate_ros.replay.campaign import Engine, expand_bags, is_pattern_or_folder
    from tqdm import tqdm
    import yaml
    campaign = (len(args.bags) > 1 or is_pattern_or_folder(args.bags[0])
                or args.scheduler is not None or args.workers is not None)
    args.bags = expand_bags(args.bags)
    fit_names = parse_fit(args.fit)
    instruments = _instruments(args)
    start_path = _start_config(args)
    start = read_yaml(start_path)
    free, covered_only = ((default_free(fit_names), frozenset()) if args.free is None
                          else parse_free(args.free, start))
    check_free(free, fit_names)
    model = build_model(start, source=str(start_path))
    if not isinstance(model, Aircraft):
        raise AerostateError(f'{start_path}: identify fits aircraft configurations '
                             f"(model: aircraft), not {start.get('model')!r}")
    if args.window_s is not None and not (math.isfinite(args.window_s) and args.window_s > 0.0):
        raise AerostateError(f'--window-s: must be a positive number of seconds, '
                             f'got {args.window_s:g}')
    failed_bags = {}
    if campaign:
        with Engine(scheduler=args.scheduler, workers=args.workers) as engine:
            print(f'identify: {len(args.bags)} bags on {engine.description}', file=sys.stderr)
            maneuvers, args.bags, failed_bags = _read_campaign(engine, args.bags, model,
                                                               instruments, args.window_s)
            _print_notes(maneuvers)
            with tqdm(desc='identify: model runs and worker tasks', unit='run',
                      file=sys.stderr, delay=1.0) as bar:

                def mapper(function, shared, items):
                    return engine.map_shared(function, shared, items, progress=bar.update)

                fit = fit_output_error(start, maneuvers, free, source=str(start_path),
                                       on_evaluation=bar.update, fit=fit_names,
                                       covered_only=covered_only,
                                       global_stage=not args.no_global, mapper=mapper)
    else:
        maneuvers = [read_maneuver(path, model, instruments[path], window_s=args.window_s)
                     for path in args.bags]
        _print_notes(maneuvers)
        with tqdm(desc='identify: model runs', unit='run', file=sys.stderr, delay=1.0) as bar:
            fit = fit_output_error(start, maneuvers, free, source=str(start_path),
                                   on_evaluation=bar.update, fit=fit_names,
                                   covered_only=covered_only, global_stage=not args.no_global)
    failed = fit.failed_checks
    if failed and not args.accept_failed_checks:
        raise AerostateError('identify: the fit fails check ' + '; '.join(
            f'{c.name} ({c.detail})' for c in failed) + '; nothing written '
            '(--accept-failed-checks writes it anyway)')
    free = fit.free
    document = dict(fit.config)
    block = identification_block(fit)
    block['start_config'] = str(start_path)
    if failed_bags:
        block['failed_bags'] = dict(failed_bags)
    document['identification'] = block
    header = ('# Configuration fitted by `aerostate identify` (output error) to '
              + ', '.join(args.bags) + f'\n# start: {start_path}; see identification: below for '
              'standard errors, correlations and warnings\n')
    with atomic_path(args.out) as temporary:
        temporary.write_text(header + yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
        build_model(read_yaml(temporary), source=args.out)     # what is written loads as it is

    estimate = fit.estimate
    scale = {p.name: (p.file_scale, f'{p.name} [{p.unit}]' if p.unit else p.name)
             for p in fit.parameters}
    for nuisance in NUISANCE:
        scale.update({f'{nuisance.name}[{b}]': (nuisance.file_scale,
                                                f'{nuisance.name}[{b}] [{nuisance.unit}]')
                      for b in range(1, len(maneuvers) + 1)})
    print(estimate.table(scale))
    print(f"fitted to {', '.join(fit.fit)}; residual std per bag (C_Z, C_m, C_l): "
          + '; '.join(', '.join(f'{v:.3g}' for v in row) for row in fit.residual_std))
    print('variance inflation for correlated residuals: '
          + ', '.join(f'{name} {v:.3g}' for name, v in zip(free, estimate.variance_inflation)))
    for warning in estimate.warnings:
        print(f'warning: {warning}')
    for check in failed:
        print(f'warning: accepted a fit failing check {check.name}: {check.detail}')
    if args.plot:
        _plot(args.plot, fit)
        print(f'wrote {args.plot}')
    print(f'wrote {args.out}')
    for bag, error in failed_bags.items():
        print(f'{bag}: failed: {error}')
    if failed_bags:
        print(f'identify: fitted to {len(args.bags)} of {len(args.bags) + len(failed_bags)} '
              f'bags; {len(failed_bags)} could not be read')
    return 1 if failed_bags else 0


def _print_notes(maneuvers) -> None:
    for maneuver in maneuvers:
        for note in maneuver.notes:
            print(f'note: {note}')
