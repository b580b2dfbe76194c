"""
Short-period eigenvalues with and without the flow state, at trims over angle of attack.

For each angle of attack the aircraft is trimmed at the given airspeed (q = 0,
x = x0(alpha), elevator for C_m = 0) and the coupled short-period + flow-state
system (alpha, q, x) is linearized about it; its eigenvalues are printed next
to those of the quasi-steady model (x = x0(alpha) at once, no flow lag).
Damping ratio zeta = -Re/|lambda| (+1/-1 for a real decaying/diverging root),
natural frequency w_n = |lambda|. The trim holds the flight path level: n is
the load factor (lift/weight) the trim implies at that airspeed.
"""

import csv
import math


NAME = 'stability'
HELP = 'short-period + flow-state eigenvalues at trims over alpha (aircraft configurations)'
# The arguments naming input and output files (checked, then committed, by aerostate_ros.cli).
INPUTS = ('config',)
OUTPUTS = ('csv',)


def add_arguments(parser):
    parser.add_argument(
        'config', help='aircraft configuration file, e.g. config/generic_fighter.yaml')
    parser.add_argument('--alpha-deg', required=True, metavar='LIST',
                        help='trim angles of attack, deg, comma-separated (e.g. 5,10,20,30)')
    parser.add_argument('--airspeed', type=float, default=100.0, metavar='V',
                        help='true airspeed, m/s (default 100)')
    parser.add_argument('--air-density', type=float, metavar='RHO',
                        help='air density, kg/m^3 (default: ISA sea level)')
    parser.add_argument('--csv', metavar='OUT',
                        help='also write the table to this CSV file (written atomically)')


def run(args) -> int:
    from aerostate_ros.commands.derivatives import parse_list
    from aerostate_ros.model import load_model
    from aerostate_ros.model.stability import (
        format_stability_table,
        SEA_LEVEL_DENSITY,
        STABILITY_COLUMNS,
        stability_table,
    )
    from aerostate_ros.output_files import atomic_path
    density = SEA_LEVEL_DENSITY if args.air_density is None else args.air_density
    alphas = [math.radians(a) for a in parse_list(args.alpha_deg, '--alpha-deg')]
    model = load_model(args.config)
    rows = stability_table(model, alphas, args.airspeed, density)
    print(f'{model.name}: short period at V = {args.airspeed:g} m/s, '
          f'rho = {density:g} kg/m^3; flow_state = (alpha, q, x), '
          f'quasi_steady = (alpha, q) with x = x0(alpha)')
    print(format_stability_table(rows))
    if args.csv:
        with atomic_path(args.csv) as temporary, temporary.open('w', newline='') as f:
            writer = csv.DictWriter(f, fieldnames=STABILITY_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        print(f'wrote {args.csv}')
    return 0
