"""Replay a bag through the flow-state estimator and write its estimates as CSV.

With --direct the estimator core runs on the bag's sensor topics without
ROS (aerostate_ros.estimation.replay.run_direct), in the bag's order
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
pub/sub, in this process (aerostate_ros.ros.replay): a player publishes the
sensor topics and /clock, the node runs with use_sim_time, a recorder
writes every output topic to --out (a rosbag2 MCAP bag); messages are
handed over one at a time, so none is dropped, and the estimates equal those
of --direct. --rate R paces the player at R times the bag's speed. The CSV,
plot and summary are those of --direct.

--salvage replays what a truncated or corrupt bag holds before the damage;
the summary's first line, a '#' comment line at the top of the CSV and
(through the node) a metadata record of the output bag say so.
"""

from __future__ import annotations

import sys

from aerostate_ros.commands.instruments import add_input_arguments, input_settings
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import report
from aerostate_ros.estimation.replay import run_direct
from tqdm import tqdm

NAME = 'replay'
HELP = ('run the flow-state estimator over a bag, through the ROS node (--direct: without '
        'ROS); CSV, plot, summary')


def add_arguments(parser):
    parser.add_argument('bag', metavar='BAG', help='input bag (.mcap) with the sensor topics')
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
    parser.add_argument('--rate', type=float, metavar='R',
                        help="through the node: publish at R times the bag's speed (1: real "
                             'time; default: as fast as the node keeps up without a drop)')


def _check_outputs(args) -> None:
    if not args.csv.endswith('.csv'):
        raise AerostateError(f'--csv: must name a .csv file, got {args.csv}')
    if args.plot is not None and not args.plot.endswith('.png'):
        raise AerostateError(f'--plot: must name a .png file, got {args.plot}')


def _progress(bag):
    return lambda records: tqdm(records, desc=f'{bag}: estimate', unit='msg', file=sys.stderr,
                                mininterval=0.5)


def run(args) -> int:
    _check_outputs(args)
    settings, remaps = input_settings(args, args.bag)
    if args.direct:
        if args.out is not None or args.rate is not None:
            raise AerostateError('--out and --rate are for the replay through the node, '
                                 'not --direct')
        result = run_direct(args.bag, settings, progress=_progress(args.bag),
                            salvage=args.salvage, remaps=remaps)
    else:
        from aerostate_ros.ros.replay import run_command  # rclpy only for this mode
        result = run_command(args, settings, remaps)
    return finish(result, args)


def finish(result, args) -> int:
    """Outputs shared by every replay mode: CSV, plot, summary table."""
    report.write_csv(args.csv, result)
    if args.plot is not None:
        report.plot(args.plot, result)
    pitch_up = result.metadata.get('preset', '').startswith('pitch_up')
    print(report.format_summary(report.summary(result), title=f'{args.bag}: {result.model.name}, '
                                f'{result.settings.filter}', pitch_up=pitch_up))
    if result.metadata.get('kind') == 'tunnel':
        print(f"note: {args.bag} is a wind-tunnel run ({result.metadata.get('config', '?')}); "
              f'the estimator measures the coefficients of a flying aircraft from its IMU, and '
              f'this IMU sits on the rig, which takes the loads (tunnel/balance): the estimates '
              f'({result.model.name}) say nothing about this run; `aerostate plot` shows it',
              file=sys.stderr)
    return 0
