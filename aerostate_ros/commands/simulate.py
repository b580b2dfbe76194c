"""
Run a model configuration through a prescribed motion and write its response as CSV.

Motions: 'harmonic' pitch oscillation α = α0 + D·sin ωt with q = α̇ (reduced
frequency k = ω·c/V, c = the configuration's reference.chord_m); 'ramp' from
one angle to another at the nondimensional rate R = α̇·c/V (negative for a
down-ramp), held for one relaxation time before and five after; and, for the
delta wing with a roll block only, 'roll-harmonic': a rolling-sting
oscillation φ = Φ·sin ωt at fixed incidence α0, with β = φ·sin α, p = φ̇ and
k = ω·b/V (b = reference.span_m). The model starts in its steady state. The
CSV has t_s, alpha_deg, the motion's rates, the flow states (x; x_l, x_r for
the roll model) and every output coefficient of the model.
"""

from __future__ import annotations

import math

from aerostate_ros.errors import AerostateError

NAME = 'simulate'
HELP = 'simulate a model through a harmonic, ramp or roll motion; write CSV and plot'
# The arguments naming input and output files (checked, then committed, by aerostate_ros.cli).
INPUTS = ('config',)
OUTPUTS = ('csv', 'plot')

MOTIONS = ('harmonic', 'ramp', 'roll-harmonic')
# Airspeed for a configuration without a tunnel block (the aircraft, in flight).
DEFAULT_FLIGHT_AIRSPEED_MPS = 100.0
# Default sampling: this many samples per reference time c/V, and per cycle.
SAMPLES_PER_REFERENCE_TIME = 50
SAMPLES_PER_CYCLE = 200
# Ramp holds, in units of the slowest relaxation time of the model.
RAMP_HOLD_BEFORE = 1.0
RAMP_HOLD_AFTER = 5.0

# Flags that only a given motion uses (dest → motions).
MOTION_FLAGS = {
    'alpha0_deg': ('harmonic', 'roll-harmonic'),
    'amplitude_deg': ('harmonic', 'roll-harmonic'),
    'reduced_frequency': ('harmonic', 'roll-harmonic'),
    'cycles': ('harmonic', 'roll-harmonic'),
    'alpha_start_deg': ('ramp',),
    'alpha_end_deg': ('ramp',),
    'rate': ('ramp',),
}
RAMP_DEFAULTS = {'alpha_start_deg': 0.0, 'alpha_end_deg': 30.0, 'rate': 0.02}
HARMONIC_DEFAULTS = {'cycles': 3.0}


def add_arguments(parser):
    parser.add_argument('config', help='model configuration YAML (e.g. config/naca0015.yaml)')
    parser.add_argument('--motion', choices=MOTIONS, default='harmonic',
                        help='prescribed motion (default: harmonic); roll-harmonic needs the '
                             'delta-wing roll model')
    parser.add_argument('--alpha0-deg', type=float, metavar='A',
                        help='harmonic: mean angle of attack; roll-harmonic: the fixed incidence '
                             '[deg] (required for both)')
    parser.add_argument('--amplitude-deg', type=float, metavar='D',
                        help='harmonic: pitch amplitude D; roll-harmonic: roll amplitude Φ [deg] '
                             '(required)')
    parser.add_argument('--reduced-frequency', type=float, metavar='K',
                        help='harmonic: k = ω·c/V with c = reference.chord_m; roll-harmonic: '
                             'k = ω·b/V with b = reference.span_m (required)')
    parser.add_argument('--cycles', type=float, metavar='N',
                        help=f'harmonic motions: number of periods (default '
                             f"{HARMONIC_DEFAULTS['cycles']:g})")
    parser.add_argument('--alpha-start-deg', type=float, metavar='A',
                        help='ramp: initial angle [deg] (default '
                             f"{RAMP_DEFAULTS['alpha_start_deg']:g})")
    parser.add_argument('--alpha-end-deg', type=float, metavar='B',
                        help='ramp: final angle [deg] (default '
                             f"{RAMP_DEFAULTS['alpha_end_deg']:g})")
    parser.add_argument('--rate', type=float, metavar='R',
                        help='ramp: R = α̇·c/V, nondimensional, negative for a down-ramp '
                             f"(default ±{RAMP_DEFAULTS['rate']:g}, signed by the ramp's "
                             'direction)')
    parser.add_argument('--airspeed', type=float, metavar='MPS',
                        help="airspeed V [m/s] (default: the configuration's tunnel.airspeed_mps, "
                             f'or {DEFAULT_FLIGHT_AIRSPEED_MPS:g} m/s without one)')
    parser.add_argument('--sample-rate', type=float, metavar='HZ',
                        help=f'sample rate [Hz] (default: {SAMPLES_PER_REFERENCE_TIME} '
                             f'samples per c/V, and at least {SAMPLES_PER_CYCLE} per cycle)')
    parser.add_argument('--csv', required=True, metavar='OUT',
                        help='output CSV (written atomically)')
    parser.add_argument('--plot', metavar='OUT.png',
                        help='also plot coefficients and flow state versus angle, with the '
                             'static curves')


def run(args) -> int:
    from aerostate_ros.model.config import load_model
    from aerostate_ros.output_files import write_csv
    import numpy as np
    model = load_model(args.config)
    _check_flags(args)
    airspeed = _airspeed(args, model)
    if args.motion == 'ramp':
        times, inputs = _ramp(args, model, airspeed)
    elif args.motion == 'harmonic':
        times, inputs = _harmonic_pitch(args, model, airspeed)
    else:
        times, inputs, roll = _harmonic_roll(args, model, airspeed)
    states, outputs = model.simulate(times, inputs)
    columns = {'t_s': times, 'alpha_deg': np.degrees([u.alpha for u in inputs])}
    if args.motion == 'roll-harmonic':
        columns['phi_deg'] = np.degrees(roll)
        columns['beta_deg'] = np.degrees([u.beta for u in inputs])
        columns['p_deg_s'] = np.degrees([u.p for u in inputs])
    else:
        columns['alpha_dot_deg_s'] = np.degrees([u.alpha_dot for u in inputs])
    for i, name in enumerate(model.state_names):
        columns[name] = states[:, i]
    columns.update(outputs)
    write_csv(args.csv, columns)
    if args.plot:
        _plot(args, model, columns, states, outputs, airspeed)
    print(f'{args.csv}: {len(times)} samples over {times[-1]:.4g} s at V = {airspeed:g} m/s')
    return 0


def _check_flags(args):
    for dest, motions in MOTION_FLAGS.items():
        if getattr(args, dest) is not None and args.motion not in motions:
            flag = '--' + dest.replace('_', '-')
            raise AerostateError(f'{flag}: does not apply to --motion {args.motion}')
    if args.plot is not None and not args.plot.lower().endswith('.png'):
        raise AerostateError(f'--plot: must name a .png file, got {args.plot}')
    for dest in ('amplitude_deg', 'reduced_frequency', 'cycles', 'airspeed', 'sample_rate'):
        value = getattr(args, dest)
        if value is not None and not (math.isfinite(value) and value > 0.0):
            raise AerostateError(f"--{dest.replace('_', '-')}: must be positive, got {value:g}")


def _airspeed(args, model) -> float:
    if args.airspeed is not None:
        return args.airspeed
    return model.tunnel_airspeed_mps or DEFAULT_FLIGHT_AIRSPEED_MPS


def _check_alpha(model, flag: str, *angles_deg):
    low, high = model.alpha_range
    for angle in angles_deg:
        if not (math.isfinite(angle) and low - 1e-12 <= math.radians(angle) <= high + 1e-12):
            raise AerostateError(
                f"{flag}: {angle:g} deg is outside the configuration's tables "
                f'[{math.degrees(low):g}, {math.degrees(high):g}] deg')


def _sample_interval(args, model, airspeed: float, period: float | None = None) -> float:
    if args.sample_rate is not None:
        return 1.0 / args.sample_rate
    interval = model.reference_length_m / airspeed / SAMPLES_PER_REFERENCE_TIME
    return interval if period is None else min(interval, period / SAMPLES_PER_CYCLE)


def _require(args, *dests):
    for dest in dests:
        if getattr(args, dest) is None:
            raise AerostateError(
                f"--{dest.replace('_', '-')}: required with --motion {args.motion}")


def _harmonic_setup(args, model, airspeed, length_m):
    """(cycles, mean angle, amplitude, ω, sample interval) of a harmonic motion."""
    from aerostate_ros.model.motions import angular_frequency
    _require(args, 'alpha0_deg', 'amplitude_deg', 'reduced_frequency')
    cycles = args.cycles if args.cycles is not None else HARMONIC_DEFAULTS['cycles']
    omega = angular_frequency(args.reduced_frequency, airspeed, length_m)
    interval = _sample_interval(args, model, airspeed, 2.0 * math.pi / omega)
    return (cycles, math.radians(args.alpha0_deg), math.radians(args.amplitude_deg), omega,
            interval)


def _harmonic_pitch(args, model, airspeed):
    from aerostate_ros.model.motions import harmonic_pitch
    cycles, alpha0, amplitude, omega, interval = _harmonic_setup(
        args, model, airspeed, model.reference_length_m)
    _check_alpha(model, '--alpha0-deg/--amplitude-deg',
                 args.alpha0_deg - args.amplitude_deg, args.alpha0_deg + args.amplitude_deg)
    return harmonic_pitch(alpha0, amplitude, omega, airspeed, cycles, interval)


def _harmonic_roll(args, model, airspeed):
    """Return the rolling-sting motion and its roll angle φ(t)."""
    from aerostate_ros.model.delta_wing import DeltaWingRoll
    from aerostate_ros.model.motions import harmonic_roll, harmonic_signal
    if not isinstance(model, DeltaWingRoll):
        raise AerostateError('--motion roll-harmonic: needs a delta-wing configuration '
                             'with a roll block')
    cycles, alpha0, amplitude, omega, interval = _harmonic_setup(args, model, airspeed,
                                                                 model.span_m)
    _check_alpha(model, '--alpha0-deg', args.alpha0_deg)
    times, inputs = harmonic_roll(alpha0, amplitude, omega, airspeed, cycles, interval)
    roll, _ = harmonic_signal(times, 0.0, amplitude, omega)
    return times, inputs, roll


def _ramp(args, model, airspeed):
    from aerostate_ros.model.base import Inputs
    from aerostate_ros.model.motions import alpha_rate, pitch_ramp
    import numpy as np
    start = (RAMP_DEFAULTS['alpha_start_deg'] if args.alpha_start_deg is None
             else args.alpha_start_deg)
    end = RAMP_DEFAULTS['alpha_end_deg'] if args.alpha_end_deg is None else args.alpha_end_deg
    _check_alpha(model, '--alpha-start-deg/--alpha-end-deg', start, end)
    if start == end:
        raise AerostateError(
            '--alpha-start-deg/--alpha-end-deg: the ramp needs two different angles')
    rate = (args.rate if args.rate is not None
            else math.copysign(RAMP_DEFAULTS['rate'], end - start))
    if not math.isfinite(rate) or rate == 0.0 or (rate > 0.0) != (end > start):
        raise AerostateError(f'--rate: must be non-zero with the sign of the ramp '
                             f'(end − start), got {rate:g}')
    tau = float(np.max(model.time_constants(Inputs(alpha=math.radians(start), airspeed=airspeed))))
    return pitch_ramp(math.radians(start), math.radians(end),
                      alpha_rate(rate, airspeed, model.reference_length_m), airspeed,
                      _sample_interval(args, model, airspeed),
                      hold_before=RAMP_HOLD_BEFORE * tau, hold_after=RAMP_HOLD_AFTER * tau)


def _plot(args, model, columns, states, outputs, airspeed):
    from aerostate_ros.model.base import Inputs
    from aerostate_ros.output_files import atomic_path
    import numpy as np
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    roll = args.motion == 'roll-harmonic'
    if roll:
        alpha = math.radians(columns['alpha_deg'][0])
        angle = columns['phi_deg']
        grid = np.linspace(angle.min(), angle.max(), 200)
        static_inputs = Inputs(alpha=alpha, airspeed=airspeed,
                               beta=np.radians(grid) * math.sin(alpha))
        names = [model.lateral_output]
        state_names = list(model.state_names)
        angle_label = 'roll angle φ [deg]'
    else:
        angle = columns['alpha_deg']
        grid = np.linspace(angle.min(), angle.max(), 400)
        static_inputs = Inputs(alpha=np.radians(grid), airspeed=airspeed)
        names = list(model.static_outputs(static_inputs.alpha))
        state_names = [model.state_names[0]]
        angle_label = 'angle of attack α [deg]'
    # The static curves: the steady state at each angle, rates zero.
    static_states = model.steady_state(static_inputs)
    static_outputs = model.outputs(static_states, static_inputs)

    figure, axes = plt.subplots(len(names) + 1, 1, sharex=True,
                                figsize=(7.0, 2.6 * (len(names) + 1)))
    for ax, name in zip(axes, names):
        ax.plot(angle, outputs[name], label=f'{name}, {args.motion}')
        ax.plot(grid, np.broadcast_to(static_outputs[name], grid.shape), 'k--', label='static')
        ax.set_ylabel(name)
        ax.legend(loc='best', fontsize='small')
        ax.grid(True, alpha=0.3)
    state_axis = axes[-1]
    for name in state_names:
        i = model.state_names.index(name)
        state_axis.plot(angle, states[:, i], label=f'{name}, {args.motion}')
        state_axis.plot(grid, np.broadcast_to(static_states[i], grid.shape), '--',
                        label=f'{name} static (x0)')
    state_axis.set_ylabel('flow state')
    state_axis.set_xlabel(angle_label)
    state_axis.legend(loc='best', fontsize='small')
    state_axis.grid(True, alpha=0.3)
    axes[0].set_title(f'{model.name}: {args.motion}, V = {airspeed:g} m/s')
    figure.tight_layout()
    with atomic_path(args.plot) as temporary:
        figure.savefig(temporary, dpi=110, format='png')
    plt.close(figure)
