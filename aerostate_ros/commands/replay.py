"""
Replay a bag through the flow-state estimator and write its estimates as CSV.

With --direct the estimator core runs on the bag's sensor topics without
ROS (aerostate_ros.replay.direct.run_direct), in the bag's order
through the node's reorder window, and the offline RTS smoother runs after
it. The CSV has one row per estimate (per IMU sample): motion (t_s,
alpha_deg, beta_deg, airspeed_mps, ...), the flow states with 1-sigma and
rate, the predicted, measured (_meas) and quasi-steady (_qs) coefficients,
innovations and test ratios, the smoothed flow states, and, when the bag
has truth topics, x_true, C_Z_true, C_m_true, C_l_true, .... --plot draws
x(t) with its 2-sigma band against truth and C_Z, C_m against alpha. The
run ends with a summary table (x RMSE of filter, smoother and quasi-steady
baseline, dynamic-segment C_Z/C_m errors, 2-sigma coverage, throughput).

Without --direct the bag goes through the estimator node over real ROS 2
pub/sub, in this process (aerostate_ros.replay.through_node): a player publishes the
sensor topics and /clock, the node runs with use_sim_time, a recorder
writes every output topic to --out (a rosbag2 MCAP bag); messages are
handed over one at a time, so none is dropped, and the estimates equal those
of --direct. --rate R paces the player at R times the bag's speed. The CSV,
plot and summary are those of --direct.

--write-config OUT.yaml (with --direct) writes the aircraft configuration
with its static envelopes corrected where the flight taught the estimator
(table_corrections: learn), with their 1-sigma as table_std, for the next
flight.

--salvage replays what a truncated or corrupt bag holds before the damage;
the summary's first line, a '#' comment line at the top of the CSV and
(through the node) a metadata record of the output bag say so.

Campaign: several bags, a folder of bags or a glob pattern (quoted) run the
estimator core on every bag (--direct) as a Dask distributed campaign
(aerostate_ros.replay.campaign): on an in-process local cluster with one worker
process per core (--workers N), or on a running scheduler (--scheduler
ADDRESS). --csv is then the campaign table, one row per bag with its
summary figures (a bag that fails has its error in its row and does not
stop the others), --plot the x errors across bags, and --csv-dir DIR writes
each bag's estimates as DIR/<bag>.csv. The exit status is 1 when a bag
failed.
"""

from __future__ import annotations

import math
from pathlib import Path
import sys

from aerostate_ros.commands.instruments import add_input_arguments
from aerostate_ros.errors import AerostateError
from aerostate_ros.replay.campaign import expand_bags, is_pattern_or_folder

NAME = 'replay'
HELP = ('run the flow-state estimator over a bag, through the ROS node (--direct: without '
        'ROS); CSV, plot, summary')
# The arguments naming input and output files (checked, then committed, by aerostate_ros.cli).
INPUTS = ('bag', 'params')
OUTPUTS = ('csv', 'plot', 'out', 'write_config')


def add_arguments(parser):
    parser.add_argument('bag', metavar='BAG', nargs='+',
                        help='input bag (.mcap) with the sensor topics; several bags, a folder '
                             'or a glob pattern make a campaign')
    parser.add_argument('--direct', action='store_true',
                        help='run the estimator core directly, without ROS')
    parser.add_argument('--csv', metavar='OUT.csv', required=True,
                        help='estimates, one row per IMU sample (written atomically)')
    add_input_arguments(parser)
    parser.add_argument('--plot', metavar='OUT.png',
                        help='x(t) with its 2-sigma band vs truth; C_Z and C_m vs alpha')
    parser.add_argument('--out', metavar='OUT.mcap',
                        help='through the node: record its output topics to this bag '
                             '(required without --direct)')
    parser.add_argument('--salvage', action='store_true',
                        help='read a truncated or corrupt bag up to the damage (the output '
                             'says so)')
    parser.add_argument('--write-config', metavar='OUT.yaml',
                        help='with --direct: write the aircraft configuration with its static '
                             'envelopes corrected by what the flight taught the estimator and '
                             'their 1-sigma (table_std), for the next flight (needs '
                             'table_corrections: learn)')
    parser.add_argument('--rate', type=float, metavar='R',
                        help="through the node: publish at R times the bag's speed (1: real "
                             'time; default: as fast as the node keeps up without a drop)')
    campaign = parser.add_argument_group('campaign (several bags)')
    campaign.add_argument('--csv-dir', metavar='DIR',
                          help="write each bag's estimates to DIR/<bag>.csv")
    campaign.add_argument('--scheduler', metavar='ADDRESS',
                          help='run on this Dask scheduler (default: a local cluster)')
    campaign.add_argument('--workers', type=int, metavar='N',
                          help='worker processes of the local cluster (default: one per core)')


def _check_outputs(args) -> None:
    if not args.csv.endswith('.csv'):
        raise AerostateError(f'--csv: must name a .csv file, got {args.csv}')
    if args.plot is not None and not args.plot.endswith('.png'):
        raise AerostateError(f'--plot: must name a .png file, got {args.plot}')


def _check_write_config(args, settings) -> None:
    """--write-config: with --direct, a .yaml that is no input, corrections learned."""
    from aerostate_ros.config_files import resolve_config
    from aerostate_ros.output_files import check_output
    if args.write_config is not None:
        if not args.direct:
            raise AerostateError('--write-config: needs --direct')
        if not args.write_config.endswith(('.yaml', '.yml')):
            raise AerostateError(f'--write-config: must name a .yaml file, '
                                 f'got {args.write_config}')
        if settings.table_corrections != 'learn':
            raise AerostateError('--write-config: the estimator learns no table corrections '
                                 f'(table_corrections: {settings.table_corrections})')
        check_output(args.write_config, [resolve_config(settings.model_config), args.bag]
                     + ([args.params] if args.params else []))


def _progress(bag):
    from tqdm import tqdm
    return lambda records: tqdm(records, desc=f'{bag}: estimate', unit='msg', file=sys.stderr,
                                mininterval=0.5)


def run(args) -> int:
    from aerostate_ros.commands.instruments import input_settings, require_density
    from aerostate_ros.replay.direct import run_direct
    _check_outputs(args)
    bags = expand_bags(args.bag)
    if len(args.bag) > 1 or is_pattern_or_folder(args.bag[0]):
        if args.write_config is not None:
            raise AerostateError('--write-config: replay one bag (the flight whose tables it '
                                 'writes), not a campaign')
        return run_campaign(args, bags)
    if args.csv_dir is not None or args.scheduler is not None or args.workers is not None:
        raise AerostateError('--csv-dir, --scheduler and --workers are for a campaign '
                             '(several bags, a folder or a pattern)')
    args.bag = bags[0]
    settings, remaps = input_settings(args, args.bag)
    require_density(args.bag, settings, remaps, args.params)
    _check_write_config(args, settings)
    if args.direct:
        if args.out is not None or args.rate is not None:
            raise AerostateError('--out and --rate are for the replay through the node, '
                                 'not --direct')
        result = run_direct(args.bag, settings, progress=_progress(args.bag),
                            salvage=args.salvage, remaps=remaps, bounded=True)
    else:
        from aerostate_ros.replay.through_node import run_command  # rclpy only for this mode
        result = run_command(args, settings, remaps)
    return finish(result, args)


def _write_config(path, result) -> None:
    """Write the model configuration with the learned envelope corrections, atomically."""
    from aerostate_ros.estimation.corrections import corrected_configuration
    from aerostate_ros.config_files import resolve_config
    from aerostate_ros.model.config import read_yaml
    from aerostate_ros.output_files import atomic_path
    import yaml
    learned = result.table_corrections
    if learned is None:
        raise AerostateError('--write-config: the estimator learned no table corrections '
                             '(no x-dependent coefficient fused)')
    source = resolve_config(result.settings.model_config)
    data = corrected_configuration(read_yaml(source), *learned)
    text = (f'# {source.name} with its static envelopes corrected by the flight '
            f'{result.bag} (aerostate replay --write-config); table_std: their 1-sigma\n'
            + yaml.safe_dump(data, sort_keys=False))
    with atomic_path(path, protect=(source,)) as temporary:
        temporary.write_text(text, encoding='utf-8')


def run_campaign(args, bags) -> int:
    """Replay every bag on the campaign engine; campaign table, plot, one line per bag."""
    from aerostate_ros.output_files import active
    from aerostate_ros.replay.campaign import (
        campaign_csv_paths, Engine, plot_campaign, replay_figures, write_campaign_csv)
    from aerostate_ros.replay.direct import load_settings
    from tqdm import tqdm
    if not args.direct or args.out is not None or args.rate is not None:
        raise AerostateError('a campaign runs the estimator core on each bag: give --direct '
                             '(and no --out or --rate)')
    if args.salvage:
        raise AerostateError('--salvage: replay a damaged bag on its own')
    if args.remap:
        raise AerostateError('--remap: not for a campaign; give the topics in --params '
                             '(imu_topic, air_data_topic, ...)')
    protect = list(bags) + ([args.params] if args.params else [])
    if args.csv_dir is not None and not Path(args.csv_dir).is_dir():
        raise AerostateError(f'--csv-dir: {args.csv_dir} is not a folder')
    load_settings(args.params)          # a bad parameter file fails here, not in every worker
    # the command's outputs (aerostate_ros.cli): the bags' CSVs are committed with the table
    outputs = active()
    csv_paths = {} if args.csv_dir is None else campaign_csv_paths(outputs, bags, args.csv_dir)
    with Engine(scheduler=args.scheduler, workers=args.workers) as engine:
        print(f'campaign: {len(bags)} bags on {engine.description}', file=sys.stderr)
        with tqdm(total=len(bags), desc='campaign', unit='bag', file=sys.stderr) as bar:
            def progress(outcome):
                bar.update(1)
                if outcome.bag in csv_paths and outcome.error:   # its CSV is not committed
                    outputs.drop(csv_paths[outcome.bag][0])
                elif outcome.bag in csv_paths:
                    outputs.written(csv_paths[outcome.bag][0])
                if outcome.error:
                    tqdm.write(f'{outcome.bag}: failed: {outcome.error}', file=sys.stderr)
            outcomes = engine.run_all(
                replay_figures, bags, {'config': args.params}, progress=progress,
                per_bag={bag: {'csv_path': str(paths[1])} for bag, paths in csv_paths.items()})
    write_campaign_csv(args.csv, outcomes, protect=protect)
    if args.plot is not None:
        plot_campaign(args.plot, outcomes, protect=protect)
    for outcome in outcomes:
        figures = outcome.figures or {}
        if outcome.error:
            print(f'{outcome.bag}: failed: {outcome.error}')
        else:
            print(f"{outcome.bag}: x RMSE filter {figures.get('x_rmse_filter', math.nan):.4g}, "
                  f"smoother {figures.get('x_rmse_smoother', math.nan):.4g}, "
                  f"quasi-steady {figures.get('x_rmse_quasi_steady', math.nan):.4g}, "
                  f'{outcome.seconds:.1f} s')
            if figures.get('note'):
                print(figures['note'], file=sys.stderr)
    failed = sum(1 for o in outcomes if o.error)
    print(f'campaign: {len(bags) - failed} of {len(bags)} bags replayed; table {args.csv}')
    return 1 if failed else 0


def finish(result, args) -> int:
    """Write the outputs shared by every replay mode: CSV, plot, summary table."""
    from aerostate_ros.replay import report
    report.write_csv(args.csv, result)
    if args.plot is not None:
        report.plot(args.plot, result)
    if getattr(args, 'write_config', None) is not None:
        _write_config(args.write_config, result)
    pitch_up = result.metadata.get('preset', '').startswith('pitch_up')
    print(report.format_summary(report.summary(result), title=f'{args.bag}: {result.model.name}, '
                                f'{result.settings.filter}', pitch_up=pitch_up))
    note = report.tunnel_note(args.bag, result)
    if note:
        print(note, file=sys.stderr)
    return 0
