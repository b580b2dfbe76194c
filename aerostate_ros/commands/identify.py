"""Fit the flow-state parameters of an aircraft configuration to recorded maneuvers (output error).

Reads the input topics of each bag (air data, IMU, control surfaces and,
if recorded, dynamic pressure; truth topics are ignored) with the
instruments of the estimator parameter file (--params: topics, mounting,
lever arms, joint names, density; --remap renames a topic), reduces them to measured
C_Z, C_m and C_l with the configuration's mass and geometry, drives the
model (Goman & Khrabrov 1994, Eqs. 3, 9–14) along the measured motion and
fits the --free parameters (default tau1, tau2, a1, alpha_star, blend_a,
K_beta, tau3) plus, per bag, the vane biases of alpha and beta and the
accelerometer's z bias by least squares. Writes the start configuration
with the fitted values, loadable as it is; an `identification:` block
(ignored by the loader) holds the start values, estimates, standard errors,
correlations, sensor biases, warnings and the bags.
"""

from __future__ import annotations

import sys

from aerostate_ros.bag import BagReader
from aerostate_ros.commands.instruments import add_input_arguments, input_settings
from aerostate_ros.errors import AerostateError
from aerostate_ros.identification.output_error import (
    DEFAULT_FREE,
    fit_output_error,
    identification_block,
    NUISANCE,
    PARAMETERS,
    parse_free,
    read_maneuver,
)
from aerostate_ros.model.aircraft import Aircraft
from aerostate_ros.model.config import build_model, read_yaml
from aerostate_ros.output_files import atomic_path, check_not_input
from aerostate_ros.sim.presets import resolve_config
from tqdm import tqdm
import yaml

NAME = 'identify'
HELP = 'output-error fit of tau1, tau2, x0, blend_a, K_beta, tau3 to recorded bags'


def add_arguments(parser):
    parser.add_argument('bags', nargs='+', metavar='BAG', help='recorded maneuvers (MCAP)')
    parser.add_argument('--out', required=True, metavar='FIT.yaml',
                        help='fitted configuration (written atomically)')
    parser.add_argument('--config', metavar='START.yaml',
                        help="start configuration (default: --params' model_config, else the "
                             "one the first bag names, else the packaged parameters' "
                             'model_config)')
    add_input_arguments(parser)
    parser.add_argument('--free', default=','.join(DEFAULT_FREE), metavar='LIST',
                        help='parameters to fit, comma-separated (default: %(default)s)')
    parser.add_argument('--plot', metavar='OUT.png',
                        help='measured, start and fitted C_Z, C_m, C_l per bag')


def _start_config(args, settings):
    if args.config is not None:
        return args.config
    if args.params is None:
        with BagReader(args.bags[0]) as reader:
            named = reader.metadata().get('config')
        if named is not None:
            return str(resolve_config(named))
    return str(resolve_config(settings.model_config))


def _plot(path, fit):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    bags = len(fit.maneuvers)
    figure, axes = plt.subplots(3, bags, figsize=(5 * bags, 7), sharex='col', squeeze=False)
    for b, maneuver in enumerate(fit.maneuvers):
        t = maneuver.t - maneuver.t[0]
        for c, name in enumerate(('C_Z', 'C_m', 'C_l')):
            ax = axes[c, b]
            ax.plot(t, maneuver.measured[:, c], color='0.6', lw=0.8, label='measured')
            ax.plot(t, fit.start_prediction[b][:, c], '--', lw=1.0, label='start')
            ax.plot(t, fit.fitted_prediction[b][:, c], lw=1.0, label='fitted')
            ax.set_ylabel(name)
        axes[0, b].set_title(maneuver.description or maneuver.source, fontsize=9)
        axes[-1, b].set_xlabel('t [s]')
    axes[0, 0].legend(fontsize=8)
    figure.tight_layout()
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=110, format='png')
    plt.close(figure)


def run(args) -> int:
    free = parse_free(args.free)
    instruments = [input_settings(args, path) for path in args.bags]
    start_path = _start_config(args, instruments[0][0])
    check_not_input(args.out, [start_path, *args.bags])     # before the fit, not after it
    start = read_yaml(start_path)
    model = build_model(start, source=str(start_path))
    if not isinstance(model, Aircraft):
        raise AerostateError(f'{start_path}: identify fits aircraft configurations '
                             f"(model: aircraft), not {start.get('model')!r}")
    maneuvers = [read_maneuver(path, model, settings=settings, remaps=remaps)
                 for path, (settings, remaps) in zip(args.bags, instruments)]
    with tqdm(desc='identify: model runs', unit='run', file=sys.stderr, delay=1.0) as bar:
        fit = fit_output_error(start, maneuvers, free, source=str(start_path),
                               on_evaluation=bar.update)
    document = dict(fit.config)
    block = identification_block(fit)
    block['start_config'] = str(start_path)
    document['identification'] = block
    header = ('# Configuration fitted by `aerostate identify` (output error) to '
              + ', '.join(args.bags) + f'\n# start: {start_path}; see identification: below for '
              'standard errors, correlations and warnings\n')
    with atomic_path(args.out, protect=[start_path, *args.bags]) as temporary:
        temporary.write_text(header + yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
    build_model(read_yaml(args.out), source=args.out)     # what was written loads as it is

    estimate = fit.estimate
    scale = {name: (PARAMETERS[name].file_scale,
                    f'{name} [{PARAMETERS[name].unit}]' if PARAMETERS[name].unit else name)
             for name in free}
    for nuisance in NUISANCE:
        scale.update({f'{nuisance.name}[{b}]': (nuisance.file_scale,
                                                  f'{nuisance.name}[{b}] [{nuisance.unit}]')
                      for b in range(1, len(maneuvers) + 1)})
    print(estimate.table(scale))
    print('residual std per bag (C_Z, C_m, C_l): '
          + '; '.join(', '.join(f'{v:.3g}' for v in row) for row in fit.residual_std))
    print('variance inflation for correlated residuals: '
          + ', '.join(f'{name} {v:.3g}' for name, v in zip(free, estimate.variance_inflation)))
    for warning in estimate.warnings:
        print(f'warning: {warning}')
    if args.plot:
        _plot(args.plot, fit)
        print(f'wrote {args.plot}')
    print(f'wrote {args.out}')
    return 0
