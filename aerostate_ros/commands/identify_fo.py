"""
Fit τ1 and K(α) to a forced-oscillation derivative table (Goman & Khrabrov 1994, Eqs. 8, 12).

The table has the columns alpha_deg, reduced_frequency, in_phase,
out_of_phase (what `aerostate derivatives` writes, or tunnel data in the
same form) at two or more reduced frequencies. Pitch (the default; C_L,
C_Z or C_m): both columns are fitted with Eq. 8, one τ1 in c/V for all
angles, one K(α) and one static slope per angle. Roll (--coefficient C_l):
the out-of-phase column with Eq. 12 and K_p(α); k is then in V/b and
--config gives c/b so that τ1 comes out in c/V. The attached-flow damping
is fitted unless --attached gives it. Writes YAML with τ1, the K(α) table,
their standard errors, and the table it came from.
"""

from __future__ import annotations

import math

from aerostate_ros.errors import AerostateError

NAME = 'identify-fo'
HELP = 'fit tau1 and K(alpha) to forced-oscillation derivative tables (Eqs. 8, 12)'
# The arguments naming input and output files (checked, then committed, by aerostate_ros.cli).
INPUTS = ('table', 'config')
OUTPUTS = ('out',)
ROLL_COEFFICIENT = 'C_l'


def add_arguments(parser):
    parser.add_argument('table', metavar='TABLE.csv',
                        help='CSV with columns alpha_deg, reduced_frequency, in_phase, '
                             'out_of_phase')
    parser.add_argument('--out', required=True, metavar='FIT.yaml', help='output YAML (atomic)')
    parser.add_argument('--coefficient', default='C_L', metavar='NAME',
                        help='the tabulated coefficient: C_L, C_Z or C_m (pitch, Eq. 8) or '
                             'C_l (roll, Eq. 12); default C_L')
    parser.add_argument('--attached', default='fitted', metavar='VALUE|fitted',
                        help='attached-flow damping C_q+C_alpha_dot (pitch) or C_lp (roll) '
                             "per unit rate; 'fitted' (default) estimates it")
    parser.add_argument('--config', metavar='CONFIG.yaml',
                        help='model configuration whose reference.chord_m / reference.span_m '
                             'convert roll frequencies (V/b) to tau1 in c/V; needed for C_l')


def _attached(text: str):
    if text == 'fitted':
        return None
    try:
        value = float(text)
    except ValueError:
        raise AerostateError(f"--attached: must be a number or 'fitted', got {text!r}") from None
    from aerostate_ros.identification.forced_oscillation import TABLE_LIMITS
    limit = TABLE_LIMITS['out_of_phase']
    if not (math.isfinite(value) and abs(value) <= limit):
        raise AerostateError(f'--attached: must be finite, at most {limit:g} in size, '
                             f'got {text!r}')
    return value


def _roll_time_scale(config_path) -> float:
    from aerostate_ros.model.config import read_yaml
    if config_path is None:
        raise AerostateError(
            '--coefficient C_l: needs --config for c/b (k is in V/b, tau1 in c/V)')
    data = read_yaml(config_path)
    reference = data.get('reference') if isinstance(data.get('reference'), dict) else {}
    chord, span = reference.get('chord_m'), reference.get('span_m')
    for key, value in (('reference.chord_m', chord), ('reference.span_m', span)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0.0:
            raise AerostateError(f'{config_path}: {key}: must be a positive number, got {value!r}')
    return float(chord) / float(span)


def run(args) -> int:
    from aerostate_ros.identification.forced_oscillation import (
        fit_forced_oscillation,
        fit_to_mapping,
        ForcedOscillationTable,
    )
    from aerostate_ros.output_files import atomic_path
    import yaml
    attached = _attached(args.attached)
    table = ForcedOscillationTable.read_csv(args.table)
    roll = args.coefficient == ROLL_COEFFICIENT
    time_scale = _roll_time_scale(args.config) if roll else 1.0
    fit = fit_forced_oscillation(table, 'roll' if roll else 'pitch', attached, time_scale)
    document = fit_to_mapping(fit, args.coefficient, table, 'c/V')
    if args.config:
        document['identification']['config'] = str(args.config)
    header = (f"# Forced-oscillation fit (Goman & Khrabrov 1994, Eq. {'12' if roll else '8'}) "
              f'of {args.coefficient} from {args.table}\n'
              f'# tau1 = {fit.tau1:.5g} +/- {fit.tau1_standard_error:.3g} c/V '
              '(1 standard error)\n')
    with atomic_path(args.out) as temporary:
        temporary.write_text(header + yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
    print(f'{args.coefficient}: {len(table.alpha)} rows, {len(fit.alpha)} angles, '
          f'{len(set(table.reduced_frequency.tolist()))} frequencies')
    print(f'tau1 = {fit.tau1:.5g} +/- {fit.tau1_standard_error:.3g} c/V')
    for name, (value, se) in fit.attached.items():
        print(f'{name} = {value:.5g}' + (' (given)' if se is None else f' +/- {se:.3g}'))
    print(f"{'alpha_deg':>10} {'K':>12} {'std error':>12}")
    for alpha, gain, se in zip(fit.alpha, fit.gain, fit.gain_standard_error):
        print(f'{math.degrees(alpha):10.4g} {gain:12.5g} {se:12.4g}')
    for warning in fit.estimate.warnings:
        print(f'warning: {warning}')
    print(f'wrote {args.out}')
    return 0
