"""
Synthesize a flight-test or wind-tunnel run and record it as a rosbag2-compatible MCAP bag.

A preset names the truth simulation (JSBSim flight maneuver flown by a
scripted pilot, or a wind-tunnel rig) and its instrumentation; --seed
fixes the sensor noise and biases, so preset, seed, duration and
configuration determine every message. The bag holds the sensor topics
(air_data, air_data/dynamic_pressure, imu, control_surfaces; tunnel runs
also tunnel/balance) and the truth topics (truth/air_data,
truth/flow_state, truth/coefficients), each message logged at its header
stamp, and a metadata record 'aerostate' with the preset, seed, duration,
start time, configuration (path, SHA-256 and text), package version and
sensor specification. Stamps count from --start-time (seconds since the
Unix epoch, default 2025-01-01T00:00:00Z), as a recorder's time of day.
`aerostate synth --list` lists the presets.

--recorded writes the run as a flight-test recorder would instead
(aerostate_ros.sim.recorded): absolute topic names, no metadata record,
the IMU in imu_link with a lever arm and a rotation, the air data in
base_link, static pressure and temperature instead of a dynamic-pressure
topic, extra control joints, receive-time log times; truth topics only with
--truth. --imu-rate-hz, --air-data-rate-hz and --controls-rate-hz set the
sensor rates of either layout.

--model-error SPEC flies a truth that differs from the configuration
written into the bag (envelope errors, time constants, reattachment, x0
shape, buffet; doc/model-error.md); the metadata records 'model_error'
(the specification) and 'model_error_truth' (exactly what differs).
"""

from __future__ import annotations

import math
import sys

from aerostate_ros.errors import AerostateError

NAME = 'synth'
HELP = 'synthesize a flight or wind-tunnel preset into an MCAP bag (--list lists them)'
# The arguments naming input and output files (checked, then committed, by aerostate_ros.cli).
INPUTS = ('config',)
OUTPUTS = ('out',)


def add_arguments(parser):
    parser.add_argument('preset', nargs='?', help='preset name (see --list)')
    parser.add_argument('--list', action='store_true',
                        help='list the presets (name, kind, default duration, description)')
    parser.add_argument('--out', metavar='BAG.mcap', help='output bag (written atomically)')
    parser.add_argument('--seed', type=int, default=0,
                        help='seed of the sensor noise and biases (default 0)')
    parser.add_argument('--duration', type=float, metavar='S',
                        help="duration [s] (default: the preset's)")
    parser.add_argument('--config', metavar='FILE',
                        help="configuration YAML (default: the preset's); an optional "
                             "'sensors:' section overrides the instrumentation")
    parser.add_argument('--model-error', metavar='SPEC',
                        help='fly a truth that differs from the configuration: key=value '
                             'pairs, e.g. envelopes=10%%,tau1=+30%%,reattach=2,x0_skew=3,'
                             "buffet=0.05 (replaces a preset's own; 'none': exact model; "
                             'doc/model-error.md)')
    parser.add_argument('--recorded', action='store_true',
                        help='write the bag as a flight-test recorder would (absolute names, no '
                             'metadata, IMU in imu_link, no dynamic-pressure topic, extra joints)')
    parser.add_argument('--truth', action='store_true',
                        help='with --recorded: add the truth topics (always in the default '
                             'layout)')
    parser.add_argument('--start-time', type=int, metavar='S',
                        help="stamp of the run's t = 0, whole seconds since the Unix epoch (UTC; "
                             'default 1735689600, 2025-01-01T00:00:00Z; 0: stamps from 0 s)')
    for name, what in (('imu', 'IMU'), ('air-data', 'air data (vanes, pitot)'),
                       ('controls', 'control-surface positions')):
        parser.add_argument(f'--{name}-rate-hz', type=float, metavar='HZ',
                            help=f"{what} sample rate (default: the preset's)")


def run(args) -> int:
    from aerostate_ros.bag import BagWriter
    from aerostate_ros.sim.model_error import ModelError
    from aerostate_ros.sim.presets import get_preset, synthesize
    from aerostate_ros.sim.recorded import RECORDED_LAYOUT, recorded_messages
    from tqdm import tqdm
    if args.list:
        if args.preset is not None or args.out is not None:
            raise AerostateError('--list: takes no preset and no --out')
        _print_list()
        return 0
    if args.preset is None:
        raise AerostateError('a preset name is needed (see `aerostate synth --list`)')
    get_preset(args.preset)
    if args.model_error is not None and args.model_error.strip() != 'none':
        ModelError.parse(args.model_error)
    if args.out is None:
        raise AerostateError('--out: required (the bag to write, BAG.mcap)')
    if not args.out.endswith('.mcap'):
        raise AerostateError(f'--out: must name a .mcap file, got {args.out}')
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0.0):
        raise AerostateError(f'--duration: must be a positive number of seconds, '
                             f'got {args.duration:g}')
    if args.seed < 0:
        raise AerostateError(f'--seed: must be a non-negative integer, got {args.seed}')
    if args.truth and not args.recorded:
        raise AerostateError('--truth: only with --recorded (the default layout always has '
                             'the truth topics)')
    sensors = {}
    for option in ('imu_rate_hz', 'air_data_rate_hz', 'controls_rate_hz'):
        rate = getattr(args, option)
        if rate is not None:
            if not (math.isfinite(rate) and rate > 0.0):
                raise AerostateError(f"--{option.replace('_', '-')}: must be a positive rate, "
                                     f'got {rate:g}')
            sensors[option] = rate
    if args.recorded:
        sensors['imu_position_m'] = [float(v) for v in RECORDED_LAYOUT.imu_position_frd]

    with tqdm(total=100, desc=f'{args.preset}: simulate', unit='%', file=sys.stderr,
              bar_format='{desc} {bar} {n:.0f}% [{elapsed}]') as bar:
        def progress(fraction):
            bar.update(100.0 * fraction - bar.n)
        start = {} if args.start_time is None else {'start_time_s': args.start_time}
        synthesis = synthesize(args.preset, seed=args.seed, duration=args.duration,
                               config=args.config, progress=progress,
                               model_error=args.model_error, sensors=sensors, **start)
        bar.update(100 - bar.n)
    if args.recorded:
        messages = recorded_messages(synthesis, args.seed, truth=args.truth)
        metadata = None
    else:
        messages = [(None, topic, msg) for _, topic, msg in synthesis.messages()]
        metadata = synthesis.metadata
    with BagWriter(args.out, metadata, protect=(synthesis.config_path,)) as writer:
        for log_ns, topic, msg in tqdm(messages, desc=f'{args.preset}: write', unit='msg',
                                       file=sys.stderr):
            writer.write(topic, msg, log_ns)
    size = writer.size
    print(f'{args.out}: {args.preset}, seed {args.seed}, {synthesis.duration:g} s, '
          f'{len(messages)} messages, {size / 1e6:.2f} MB')
    if args.recorded:
        layout = RECORDED_LAYOUT
        spec = synthesis.streams.spec
        print(f'recorded layout: IMU in {layout.imu_frame} at {spec.imu_rate_hz:g} Hz, '
              f'translation {list(layout.imu_translation_m)} m and rpy '
              f'{list(layout.imu_rpy_deg)} deg in base_link; air data in '
              f'{layout.air_data_frame} at {spec.air_data_rate_hz:g} Hz, boom '
              f'{list(spec.boom_position)} m (body FRD); controls at '
              f'{spec.controls_rate_hz:g} Hz')
    return 0


def _print_list():
    from aerostate_ros.sim.presets import PRESETS
    rows = [(p.name, p.kind, f'{p.default_duration_s:g} s', p.description)
            for p in PRESETS.values()]
    widths = [max(len(row[i]) for row in rows + [('preset', 'kind', 'duration', '')])
              for i in range(3)]
    print(
        f"{'preset':<{widths[0]}}  {'kind':<{widths[1]}}  {'duration':>{widths[2]}}  description")
    for name, kind, duration, description in rows:
        print(f'{name:<{widths[0]}}  {kind:<{widths[1]}}  {duration:>{widths[2]}}  {description}')
