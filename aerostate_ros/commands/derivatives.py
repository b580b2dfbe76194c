"""
Tabulate the linearized forced-oscillation derivatives of a model configuration.

For each mean angle α and reduced frequency k, the in-phase and out-of-phase
derivatives of a small oscillation about α (Goman & Khrabrov 1994: Eq. 4 for
the airfoil, Eq. 8 for the delta wing and the aircraft's C_Z and C_m, Eq. 12
for the delta wing's roll damping). Pitch: α = α1 + αs·sin ωt with q = α̇,
k = ω·c/V where c is the configuration's reference.chord_m; in_phase is per
rad of α, out_of_phase per unit α̇·c/V. Roll (--coefficient C_l on the
delta-wing roll model): rolling-sting oscillation with β = φ·sin α, p = φ̇,
k = ω·b/V where b is reference.span_m; in_phase is per rad of φ (C_lβ·sin α),
out_of_phase per unit p·b/V ((C_lp + C_lβ̇·sin α)^fo).
"""

from __future__ import annotations

import math

from aerostate_ros.errors import AerostateError

NAME = 'derivatives'
HELP = 'linearized in-phase/out-of-phase derivatives (Eqs. 4, 8, 12) per angle and frequency'
# The arguments naming input and output files (checked, then committed, by aerostate_ros.cli).
INPUTS = ('config',)
OUTPUTS = ('csv',)
COLUMNS = ('alpha_deg', 'reduced_frequency', 'in_phase', 'out_of_phase')
# Beyond it the derivatives' (k·τ)² terms overflow; tunnel and flight data stay below 1.
MAX_REDUCED_FREQUENCY = 100.0


def add_arguments(parser):
    parser.add_argument(
        'config', help='model configuration YAML (e.g. config/delta_wing_a15_wind.yaml)')
    parser.add_argument('--alpha-deg', required=True, metavar='LIST',
                        help='mean angles of attack [deg], comma-separated (e.g. 20,25,30)')
    parser.add_argument('--reduced-frequency', required=True, metavar='LIST',
                        help='reduced frequencies, comma-separated: k = ω·c/V with c = '
                             'reference.chord_m (for --coefficient C_l on the roll model, '
                             'k = ω·b/V with b = reference.span_m)')
    parser.add_argument('--coefficient', metavar='NAME',
                        help="coefficient to linearize (default: the model's primary output, "
                             'C_L for the airfoil and delta wing, C_Z for the aircraft; also C_m '
                             'for the aircraft and C_l for the delta-wing roll model)')
    parser.add_argument('--csv', required=True, metavar='OUT',
                        help='output CSV with columns ' + ', '.join(COLUMNS)
                        + ' (written atomically)')


def parse_list(text: str, flag: str) -> list[float]:
    """Comma-separated finite numbers."""
    values = []
    for item in text.split(','):
        try:
            value = float(item)
        except ValueError:
            raise AerostateError(f'{flag}: {item.strip()!r} is not a number') from None
        if not math.isfinite(value):
            raise AerostateError(f'{flag}: {item.strip()!r} is not a finite number')
        values.append(value)
    return values


def run(args) -> int:
    from aerostate_ros.model.config import load_model
    from aerostate_ros.output_files import write_csv
    model = load_model(args.config)
    angles = parse_list(args.alpha_deg, '--alpha-deg')
    frequencies = parse_list(args.reduced_frequency, '--reduced-frequency')
    coefficient = args.coefficient or model.primary_output
    if coefficient not in model.output_names:
        outputs = ', '.join(model.output_names)
        raise AerostateError(f'--coefficient: {model.name} outputs {outputs}, not {coefficient}')
    low, high = model.alpha_range
    for angle in angles:
        if not low - 1e-12 <= math.radians(angle) <= high + 1e-12:
            raise AerostateError(f'--alpha-deg: {angle:g} deg is outside the '
                                 f"configuration's tables "
                                 f'[{math.degrees(low):g}, {math.degrees(high):g}] deg')
    for k in frequencies:
        if not 0.0 <= k <= MAX_REDUCED_FREQUENCY:
            raise AerostateError(f'--reduced-frequency: must lie in [0, {MAX_REDUCED_FREQUENCY:g}]'
                                 f', got {k:g}')
    roll = (coefficient == getattr(model, 'lateral_output', None)
            and hasattr(model, 'roll_forced_oscillation_derivatives'))
    rows = []
    for angle in angles:
        for k in frequencies:
            if roll:
                pair = model.roll_forced_oscillation_derivatives(math.radians(angle), k)
            else:
                pair = model.forced_oscillation_derivatives(
                    math.radians(angle), k, output=coefficient)
            rows.append((angle, k, float(pair[0]), float(pair[1])))
    write_csv(args.csv, {name: [row[i] for row in rows] for i, name in enumerate(COLUMNS)})
    print(f'{model.name}: {coefficient} forced-oscillation derivatives '
          f"({'per rad of φ, per unit pb/V' if roll else 'per rad, per unit α̇c/V'})")
    print(f"{'alpha_deg':>10} {'k':>8} {'in_phase':>12} {'out_of_phase':>13}")
    for angle, k, in_phase, out_of_phase in rows:
        print(f'{angle:10.3g} {k:8.4g} {in_phase:12.5g} {out_of_phase:13.5g}')
    print(f'wrote {args.csv}')
    return 0
