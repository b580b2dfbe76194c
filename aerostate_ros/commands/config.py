"""
Build an aircraft model configuration from a table of coefficients against alpha (CSV).

The CSV (a tunnel database or a handbook table) has a header row and one
row per angle of attack: a column alpha_deg (or alpha_rad), and either the
model's envelope tables themselves (C_Z1, C_Z2, C_m1, C_m2: attached, x = 1,
and separated, x = 0; Goman & Khrabrov 1994, Eq. 14) or the static
coefficients C_Z and C_m, from which --envelopes static derives them
(below). Optional columns: C_X0, C_l_beta, C_n_beta, dCl_vor_dx (zero when
absent, as every lateral derivative and the roll vortex: a longitudinal
study gives only what it uses), and x0 (the static separation point,
0..1, tabulated) instead of --a1-per-rad and --alpha-star-deg. --columns
maps the model's names to the CSV's (C_Z=CN_neg,alpha_deg=AOA). Reference
geometry, mass and inertia, the flow-state time constants (c/V) and the
longitudinal derivatives come from the options. The configuration is
written atomically with a header naming the source table (path and
SHA-256) and loaded back once to check it.

--envelopes static: the attached envelope C1 is the straight line fitted to
the static coefficient where x0 >= 0.95 (linear, as attached flow), the
separated one C2 = (C_static - g(x0) C1) / (1 - g(x0)) where 1 - g(x0) >= 0.5,
held at its nearest such value elsewhere (g the blend of Eq. 14, with
--blend-a). It assumes the static table spans both regimes.
"""

from __future__ import annotations

import csv
import hashlib
import math
from pathlib import Path

from aerostate_ros.errors import AerostateError

NAME = 'config'
HELP = 'build an aircraft model configuration from a CSV of coefficients against alpha'
# The arguments naming input and output files (checked, then committed, by aerostate_ros.cli).
INPUTS = ('table',)
OUTPUTS = ('out',)
ENVELOPE_KINDS = ('tables', 'static')
# The model's names (aerostate_ros.model.config), spelled here so that --help loads no numpy.
AIRCRAFT_TABLES = ('C_Z1', 'C_Z2', 'C_m1', 'C_m2', 'C_X0', 'C_l_beta', 'C_n_beta', 'dCl_vor_dx')
REQUIRED_AIRCRAFT_TABLES = ('C_Z1', 'C_Z2', 'C_m1', 'C_m2')
LONGITUDINAL_DERIVATIVES = ('C_Xq', 'C_Xde', 'C_Zq', 'C_Zalpha_dot', 'C_Zde', 'C_mq',
                            'C_malpha_dot', 'C_mde')
ATTACHED_X0 = 0.95
SEPARATED_SHARE = 0.5


def add_arguments(parser):
    parser.add_argument('table', metavar='TABLE.csv', help='coefficients against alpha')
    parser.add_argument('--out', required=True, metavar='MODEL.yaml',
                        help='model configuration (written atomically)')
    parser.add_argument('--name', help='model name (default: the CSV file name)')
    parser.add_argument('--envelopes', choices=ENVELOPE_KINDS, default='tables',
                        help='tables: the CSV has C_Z1, C_Z2, C_m1, C_m2; static: it has the '
                             'static C_Z, C_m and the envelopes are derived (default: tables)')
    parser.add_argument('--columns', metavar='NAME=COLUMN,...', default='',
                        help="the CSV's column for a model name, e.g. C_Z=CZ,alpha_deg=AOA")
    for option, what in (('chord-m', 'mean aerodynamic chord'), ('span-m', 'wing span'),
                         ('area-m2', 'wing reference area'), ('mass-kg', 'mass')):
        parser.add_argument(f'--{option}', type=float, required=True, help=what)
    parser.add_argument('--inertia-kgm2', required=True, metavar='IXX,IYY,IZZ[,IXZ]',
                        help='inertia about the CG, body axes')
    parser.add_argument('--tau1', type=float, required=True, help='relaxation time, c/V (Eq. 3)')
    parser.add_argument('--tau2', type=float, required=True, help='time delay, c/V (Eq. 3)')
    parser.add_argument('--a1-per-rad', type=float,
                        help='x0 = (1 - tanh(a1 (alpha - alpha*)))/2: a1 (without an x0 column)')
    parser.add_argument('--alpha-star-deg', type=float, help='x0: alpha* (without an x0 column)')
    parser.add_argument('--blend-a', type=float, default=0.0,
                        help='blend g(x) = x + a x (x - 1) (Eq. 14; default 0)')
    parser.add_argument('--derivatives', metavar='NAME=VALUE,...', default='',
                        help='derivatives (per rad, rates normalized as in the paper); the '
                             'longitudinal ones are required: '
                             + ', '.join(LONGITUDINAL_DERIVATIVES))


def _pairs(text: str, option: str) -> dict:
    out = {}
    for item in (part.strip() for part in text.split(',') if part.strip()):
        name, sep, value = item.partition('=')
        if not sep or not name.strip() or not value.strip():
            raise AerostateError(f'{option}: expected NAME=VALUE pairs, got {item!r}')
        if name.strip() in out:
            raise AerostateError(f'{option}: {name.strip()} given twice')
        out[name.strip()] = value.strip()
    return out


def _number(value, what: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise AerostateError(f'{what}: not a number: {value!r}') from None
    if not math.isfinite(number):
        raise AerostateError(f'{what}: must be finite, got {value!r}')
    return number


def read_table(path: Path, columns: dict) -> dict:
    """Read the CSV's columns (model name → array), rows sorted by alpha, in radians."""
    from aerostate_ros.output_files import note_input
    import numpy as np
    note_input(path)
    if not path.is_file():
        raise AerostateError(f'{path}: table not found')
    try:
        with open(path, newline='', encoding='utf-8') as f:
            rows = [row for row in csv.reader(f) if row and not row[0].lstrip().startswith('#')]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise AerostateError(f'{path}: cannot read the table ({exc})') from None
    if len(rows) < 3:
        raise AerostateError(f'{path}: needs a header row and at least 2 rows of values')
    header = [name.strip() for name in rows[0]]
    spelled = {model: columns.get(model, model) for model in
               ('alpha_deg', 'alpha_rad', 'C_Z', 'C_m', 'x0') + AIRCRAFT_TABLES}
    unknown = sorted(set(columns) - set(spelled))
    if unknown:
        raise AerostateError(f"--columns: unknown model name {', '.join(unknown)} "
                             f"(known: {', '.join(spelled)})")
    missing = [column for column in columns.values() if column not in header]
    if missing:
        raise AerostateError(f"--columns: {path} has no column {', '.join(missing)} "
                             f"(it has {', '.join(header)})")
    out = {}
    for model, column in spelled.items():
        if column not in header:
            continue
        i = header.index(column)
        values = []
        for line, row in enumerate(rows[1:], start=2):
            if len(row) != len(header):
                raise AerostateError(f'{path}: line {line} has {len(row)} fields, the header '
                                     f'{len(header)}')
            values.append(_number(row[i], f'{path}: line {line}, column {column}'))
        out[model] = np.array(values)
    if 'alpha_deg' in out:
        alpha = np.radians(out.pop('alpha_deg'))
        out.pop('alpha_rad', None)
    elif 'alpha_rad' in out:
        alpha = out.pop('alpha_rad')
    else:
        raise AerostateError(f'{path}: no alpha_deg or alpha_rad column (--columns names '
                             'another)')
    order = np.argsort(alpha)
    if np.any(np.diff(alpha[order]) <= 0.0):
        raise AerostateError(f'{path}: an angle of attack appears twice')
    out = {name: values[order] for name, values in out.items()}
    out['alpha'] = alpha[order]
    return out


def blend(x, a: float):
    """g(x) = x + a·x·(x − 1) (Goman & Khrabrov 1994, Eq. 14)."""
    return x + a * x * (x - 1.0)


def envelopes_from_static(alpha, static, x0, blend_a: float, name: str, source: str) -> tuple:
    """Derive the (attached, separated) envelopes of a static coefficient (module docstring)."""
    import numpy as np
    attached = x0 >= ATTACHED_X0
    if attached.sum() < 2:
        raise AerostateError(f'{source}: --envelopes static: fewer than 2 rows with x0 >= '
                             f'{ATTACHED_X0:g} to fit the attached {name} to')
    slope, offset = np.polyfit(alpha[attached], static[attached], 1)
    c1 = offset + slope * alpha
    separated_share = 1.0 - blend(x0, blend_a)
    usable = separated_share >= SEPARATED_SHARE
    if not usable.any():
        raise AerostateError(f'{source}: --envelopes static: no row with 1 - g(x0) >= '
                             f'{SEPARATED_SHARE:g} to derive the separated {name} from')
    c2 = np.full_like(static, np.nan)
    c2[usable] = (static[usable] - (1.0 - separated_share[usable]) * c1[usable]) / (
        separated_share[usable])
    rows = np.flatnonzero(usable)
    nearest = rows[np.abs(np.arange(len(alpha))[:, None] - rows[None, :]).argmin(axis=1)]
    c2 = c2[nearest]
    return c1, c2


def _x0(table, args, source: str):
    """Return the x0 section of the configuration and x0 at the table's alpha."""
    import numpy as np
    if 'x0' in table:
        if args.a1_per_rad is not None or args.alpha_star_deg is not None:
            raise AerostateError(f'{source}: has an x0 column; give no --a1-per-rad or '
                                 '--alpha-star-deg')
        values = table['x0']
        return {'form': 'table', 'alpha_deg': _list(np.degrees(table['alpha'])),
                'values': _list(values)}, values
    if args.a1_per_rad is None or args.alpha_star_deg is None:
        raise AerostateError(f'{source}: no x0 column: --a1-per-rad and --alpha-star-deg are '
                             'needed (x0 = (1 - tanh(a1 (alpha - alpha*)))/2)')
    a1 = _number(args.a1_per_rad, '--a1-per-rad')
    alpha_star_deg = _number(args.alpha_star_deg, '--alpha-star-deg')
    if a1 <= 0.0:
        raise AerostateError(f'--a1-per-rad: must be > 0 (x0 falls as alpha grows), got {a1:g}')
    # x0 is a stall: its alpha* lies where an angle of attack can be
    if not -90.0 < alpha_star_deg < 90.0:
        raise AerostateError('--alpha-star-deg: must lie between -90 and 90, '
                             f'got {alpha_star_deg:g}')
    values = 0.5 * (1.0 - np.tanh(a1 * (table['alpha'] - math.radians(alpha_star_deg))))
    return {'form': 'smooth', 'a1_per_rad': a1, 'alpha_star_deg': alpha_star_deg}, values


def _list(values) -> list:
    return [float(f'{v:.6g}') for v in values]


def build_configuration(args) -> tuple:
    """Return the configuration mapping and its header comment for the command's arguments."""
    from aerostate_ros.model.config import AIRCRAFT_DERIVATIVES
    import numpy as np
    path = Path(args.table)
    table = read_table(path, _pairs(args.columns, '--columns'))
    derivatives = {name: _number(value, f'--derivatives {name}')
                   for name, value in _pairs(args.derivatives, '--derivatives').items()}
    unknown = sorted(set(derivatives) - set(AIRCRAFT_DERIVATIVES))
    if unknown:
        raise AerostateError(f"--derivatives: unknown {', '.join(unknown)} "
                             f"(known: {', '.join(AIRCRAFT_DERIVATIVES)})")
    missing = [d for d in LONGITUDINAL_DERIVATIVES if d not in derivatives]
    if missing:
        raise AerostateError(f"--derivatives: missing {', '.join(missing)} (the longitudinal "
                             'ones are needed; lateral ones default to 0)')
    inertia = [_number(v, '--inertia-kgm2') for v in args.inertia_kgm2.split(',')]
    if len(inertia) not in (3, 4):
        raise AerostateError('--inertia-kgm2: expected IXX,IYY,IZZ or IXX,IYY,IZZ,IXZ')
    x0_section, x0 = _x0(table, args, str(path))
    tables = {'alpha_deg': _list(np.degrees(table['alpha']))}
    if args.envelopes == 'static':
        for name in ('C_Z', 'C_m'):
            if name not in table:
                raise AerostateError(f'{path}: --envelopes static needs a {name} column')
            c1, c2 = envelopes_from_static(table['alpha'], table[name], x0, args.blend_a, name,
                                           str(path))
            tables[f'{name}1'], tables[f'{name}2'] = _list(c1), _list(c2)
    else:
        absent = [name for name in REQUIRED_AIRCRAFT_TABLES if name not in table]
        if absent:
            raise AerostateError(f"{path}: no column {', '.join(absent)} (the attached and "
                                 'separated envelopes; --envelopes static derives them from '
                                 'the static C_Z and C_m)')
        for name in REQUIRED_AIRCRAFT_TABLES:
            tables[name] = _list(table[name])
    for name in AIRCRAFT_TABLES:
        if name not in REQUIRED_AIRCRAFT_TABLES and name in table:
            tables[name] = _list(table[name])
    mass = {'mass_kg': float(args.mass_kg), 'Ixx': inertia[0], 'Iyy': inertia[1],
            'Izz': inertia[2]}
    if len(inertia) == 4:
        mass['Ixz'] = inertia[3]
    data = {
        'name': args.name or path.stem,
        'model': 'aircraft',
        'reference': {'area_m2': float(args.area_m2), 'chord_m': float(args.chord_m),
                      'span_m': float(args.span_m)},
        'mass': mass,
        'flow_state': {'tau1': float(args.tau1), 'tau2': float(args.tau2), 'x0': x0_section},
        'blend_a': float(args.blend_a),
        'tables': tables,
        'derivatives': derivatives,
    }
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    header = (f'# Aircraft model configuration built by `aerostate config` from {path}\n'
              f'# (sha256 {digest}); envelopes: {args.envelopes}. Absent tables, lateral '
              'derivatives and the roll vortex are zero.\n')
    return data, header


def run(args) -> int:
    from aerostate_ros.model.config import build_model, read_yaml
    from aerostate_ros.output_files import atomic_path
    import yaml
    data, header = build_configuration(args)
    build_model(data, source=f'{args.table} (as a configuration)')
    with atomic_path(args.out, protect=[args.table]) as temporary:
        text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=99)
        temporary.write_text(header + text, encoding='utf-8')
        model = build_model(read_yaml(temporary), source=args.out)     # loads as written
    low, high = (math.degrees(a) for a in model.alpha_range)
    print(f'wrote {args.out}: {model.name}, alpha {low:g} to {high:g} deg, '
          f"{len(data['tables']) - 1} tables, {len(data['derivatives'])} derivatives")
    return 0
