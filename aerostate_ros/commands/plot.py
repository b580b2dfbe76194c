"""
Plot a synthesized bag: α(t), the flow states x(t), and the coefficient loop against α.

Reads the truth topics (truth/air_data, truth/flow_state,
truth/coefficients) of a bag written by `aerostate synth` and draws, in
degrees: the true α(t) with the α vane's reading (at the boom) when the bag
has air_data; the flow states x(t); and the hysteresis loop of the model's
primary coefficient against α (C_Z for an aircraft, C_L = C_X·sin α −
C_Z·cos α for an airfoil or delta wing) with the static curve C^st(α) of
the configuration recorded in the bag's metadata (Goman & Khrabrov 1994,
Figs. 6-7). When the run varies β by more than a degree (roll
oscillations, aileron inputs) a fourth panel shows C_l against β with its
static curve at the mean α of the sideslip (weighted by |β|). --salvage
plots what a truncated or corrupt bag holds before the damage, and says
so in the title and on stdout.
"""

from __future__ import annotations

import math

from aerostate_ros.commands.instruments import add_input_arguments
from aerostate_ros.errors import AerostateError

NAME = 'plot'
HELP = 'plot a synthesized bag: alpha(t), x(t) and the coefficient loop with the static curve'
# The arguments naming input and output files (checked, then committed, by aerostate_ros.cli).
INPUTS = ('bag', 'params')
OUTPUTS = ('out',)


def _truth_topics() -> dict:
    """Return the truth topics the plot reads, with their types."""
    from aerostate_ros import records
    return {name: records.TOPIC_TYPES[name] for name in (
        records.TOPIC_TRUTH_AIR_DATA, records.TOPIC_TRUTH_FLOW_STATE,
        records.TOPIC_TRUTH_COEFFICIENTS)}


# Below this β range the lateral panel is left out.
LATERAL_PANEL_MIN_BETA = math.radians(1.0)


def add_arguments(parser):
    parser.add_argument('bag', metavar='BAG.mcap', help='bag written by `aerostate synth`')
    parser.add_argument('--out', required=True, metavar='PNG', help='output image (.png)')
    parser.add_argument('--salvage', action='store_true',
                        help='read a truncated or corrupt bag up to the damage')
    add_input_arguments(parser)


def run(args) -> int:
    from aerostate_ros.bag import BagReader
    from aerostate_ros.commands.instruments import input_settings
    from aerostate_ros.estimation.validation import InputValidator
    from aerostate_ros.inputs import match_topics
    if not args.out.lower().endswith('.png'):
        raise AerostateError(f'--out: must name a .png file, got {args.out}')
    settings, remaps = input_settings(args, args.bag)
    reader = BagReader(args.bag, salvage=args.salvage)
    reader.require(_truth_topics())
    # the air data (optional) as the estimator reads them: topic, frame, type checked
    air = [topic for topic, entry in match_topics(reader.topics(), settings, remaps,
                                                  source=args.bag, needed=()).items()
           if entry.name == 'air_data']
    data = _read(reader, air, InputValidator(settings))
    data['start_time_ns'] = reader.start_time_ns()
    metadata = reader.metadata()
    model = _model(metadata, args.bag)
    _draw(args, data, model, metadata, reader.damage)
    salvaged = f'; salvaged: read up to the damage ({reader.damage})' if reader.damage else ''
    print(f"{args.out}: {metadata.get('preset', args.bag)}, {len(data['t'])} truth samples"
          + salvaged)
    return 0


def _read(reader, air_topics, validator) -> dict:
    """
    Read the truth topics and the air data's α (at the head).

    From their CDR bytes, with the estimator's converters.
    """
    from aerostate_ros.inputs import BY_NAME, resolve_name
    from aerostate_ros.wire.cdr import (
        air_data_from_cdr,
        coefficients_from_cdr,
        flow_state_from_cdr,
    )
    import numpy as np
    columns = {'truth_t': [], 'velocity': [], 'flow_t': [], 'flow': [], 'coeff_t': [],
               'coefficients': [], 'vane_t': [], 'vane': []}
    names = None
    air_entry = BY_NAME['air_data']
    truth_air, truth_flow, truth_coefficients = (resolve_name(topic) for topic in _truth_topics())
    for topic, _, data in reader.messages(list(_truth_topics()) + air_topics, raw=True):
        if topic == truth_air:
            record = air_data_from_cdr(data)
            columns['truth_t'].append(record.t)
            columns['velocity'].append(record.velocity)
        elif topic == truth_flow:
            record = flow_state_from_cdr(data)
            names = record.names if names is None else names
            columns['flow_t'].append(record.t)
            columns['flow'].append(record.values)
        elif topic == truth_coefficients:
            record = coefficients_from_cdr(data)
            columns['coeff_t'].append(record.t)
            columns['coefficients'].append(record.values)
        else:
            record = validator.convert_cdr(air_entry, data, air_entry.deserialize)
            if record is not None:
                columns['vane_t'].append(record.t)
                columns['vane'].append(record.alpha)
    if not columns['truth_t'] or not columns['coeff_t'] or not columns['flow_t']:
        raise AerostateError(f'{reader.path}: the truth topics hold no messages')
    velocity = np.array(columns['velocity'])
    t = np.array(columns['truth_t'])
    coeff_t = np.array(columns['coeff_t'])
    coefficients = np.array(columns['coefficients'])
    return {
        't': t,
        'alpha': np.arctan2(velocity[:, 2], velocity[:, 0]),
        'beta': np.arcsin(np.clip(velocity[:, 1] / np.linalg.norm(velocity, axis=1), -1, 1)),
        'airspeed': np.linalg.norm(velocity, axis=1),
        'flow_t': np.array(columns['flow_t']),
        'flow': np.array(columns['flow']),
        'flow_names': names,
        # on the truth air-data times (both topics share the truth grid)
        'coefficients': np.column_stack([np.interp(t, coeff_t, coefficients[:, i])
                                         for i in range(6)]),
        'vane_t': np.array(columns['vane_t']),
        'vane': np.array(columns['vane']),
    }


def _model(metadata: dict, source: str):
    """Return the model of the configuration in the metadata, or None when the bag has none."""
    from aerostate_ros.model.config import build_model
    from aerostate_ros.yaml_files import load_text
    text = metadata.get('config_yaml')
    if text is None:
        return None
    config = load_text(text, f'{source}: metadata config_yaml')
    if not isinstance(config, dict):
        raise AerostateError(f'{source}: metadata config_yaml is not a mapping')
    return build_model(config, source=f'{source} (metadata config_yaml)')


def _draw(args, data, model, metadata, damage=None):
    from aerostate_ros.bag import seconds_since_start
    from aerostate_ros.model.base import Inputs
    from aerostate_ros.output_files import atomic_path
    from aerostate_ros.sim.tunnel import lift_coefficient
    import numpy as np
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    lateral = np.ptp(data['beta']) > LATERAL_PANEL_MIN_BETA
    panels = 4 if lateral else 3
    figure, axes = plt.subplots(panels, 1, figsize=(7.5, 2.9 * panels))
    alpha_deg = np.degrees(data['alpha'])

    ax = axes[0]
    start = data['start_time_ns']
    if len(data['vane_t']):
        ax.plot(seconds_since_start(data['vane_t'], start), np.degrees(data['vane']),
                color='0.6', lw=0.7, label='α vane (air_data, at the boom)')
    ax.plot(seconds_since_start(data['t'], start), alpha_deg, color='C0', label='α truth (CG)')
    ax.set_xlabel("t [s] since the bag's start")
    ax.set_ylabel('α [deg]')
    ax.legend(loc='best', fontsize=8)

    ax = axes[1]
    for i, name in enumerate(data['flow_names']):
        ax.plot(seconds_since_start(data['flow_t'], start), data['flow'][:, i], label=name)
    ax.set_xlabel("t [s] since the bag's start")
    ax.set_ylabel('flow state (truth)')
    ax.legend(loc='best', fontsize=8)

    ax = axes[2]
    primary = getattr(model, 'primary_output', 'C_Z')
    if primary == 'C_L':
        measured = lift_coefficient(data['coefficients'], data['alpha'])
    else:
        measured = data['coefficients'][:, 2]
    ax.plot(alpha_deg, measured, color='C0', label=f'{primary} truth')
    grid = np.linspace(data['alpha'].min(), data['alpha'].max(), 300)
    if model is not None:
        static = np.broadcast_to(model.static_outputs(grid)[primary], grid.shape)
        ax.plot(np.degrees(grid), static, 'k--', label=f'{primary} static')
    ax.set_xlabel('α [deg]')
    ax.set_ylabel(primary)
    ax.legend(loc='best', fontsize=8)

    if lateral:
        ax = axes[3]
        ax.plot(np.degrees(data['beta']), data['coefficients'][:, 3], color='C1',
                label='C_l truth')
        if model is not None and 'C_l' in model.output_names:
            beta = np.linspace(data['beta'].min(), data['beta'].max(), 200)
            # the α where the sideslip happens
            mean_alpha = float(np.average(data['alpha'], weights=np.abs(data['beta'])))
            u = Inputs(alpha=np.full_like(beta, mean_alpha),
                       airspeed=float(np.mean(data['airspeed'])), beta=beta)
            static = model.outputs(model.steady_state(u), u)['C_l']
            ax.plot(np.degrees(beta), np.broadcast_to(static, beta.shape), 'k--',
                    label=f'C_l static at α = {math.degrees(mean_alpha):.1f} deg')
        ax.set_xlabel('β [deg]')
        ax.set_ylabel('C_l')
        ax.legend(loc='best', fontsize=8)

    for ax in axes:
        ax.grid(True, alpha=0.3)
    title = metadata.get('preset', args.bag)
    if 'seed' in metadata:
        title += f" (seed {metadata['seed']})"
    if model is None:
        title += ': no configuration in the bag, static curve omitted'
    if damage:
        title += '\n(salvaged: the bag is damaged, only what precedes the damage)'
    axes[0].set_title(title)
    figure.tight_layout()
    with atomic_path(args.out) as temporary:
        figure.savefig(temporary, dpi=100, format='png')
    plt.close(figure)
