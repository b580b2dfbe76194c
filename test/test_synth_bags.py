"""
The bundled bags (bags/*.mcap): independent read-back, regeneration, physical consistency.

Every bag is read with the independent ``rosbags`` reader (schemas from the
file itself) and every message is deserialized with rclpy; regenerating a
bag from the preset, seed, duration and configuration in its metadata gives
the same CDR bytes on every topic; the coefficients reduced from each
flight bag's accelerometer, gyro and air data match truth/coefficients
within what the sensor noise explains; the wind-tunnel bags run the
motions their presets specify.
"""

import array
from collections import defaultdict
import functools
import hashlib
import math
from pathlib import Path

from aerostate_ros import records
from aerostate_ros.bag import BagReader, message_class
from aerostate_ros.bag.start_time import (
    nanoseconds_to_seconds_since_start,
    recorded_start_time_s,
)
from aerostate_ros.inputs import resolve_name
from aerostate_ros.model.aircraft import COEFFICIENTS
from aerostate_ros.model.config import build_model
from aerostate_ros.sim import consistency
from aerostate_ros.sim.presets import (
    AIRFOIL_RAMPS,
    DEFAULT_START_TIME_S,
    DELTA_PITCH_OSCILLATIONS,
    DELTA_ROLL_OSCILLATIONS,
    FREE_PITCH_RIG,
    PRESETS,
    resolve_config,
    synthesize,
)
from aerostate_ros.sim.sensors import FLIGHT_SENSORS
from aerostate_ros.wire.messages import (
    air_data_from_msg,
    coefficients_from_msg,
    controls_from_msg,
    dynamic_pressure_from_msg,
    flow_state_from_msg,
    imu_from_msg,
)
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from scipy.optimize import curve_fit
import yaml

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

BAG_DIR = Path(__file__).resolve().parent.parent / 'bags'
BAGS = sorted(BAG_DIR.glob('*.mcap'))
MAX_TOTAL_BYTES = 30e6
DEG = math.pi / 180.0
# The pitch-up maneuvers: α_max ≈ 60° and ≈ 90° (Fig. 7).
PITCH_UP_ALPHA_MAX = {'pitch_up_60': 60.0 * DEG, 'pitch_up_90': 90.0 * DEG}
# Samples this close to either end are left out of filtered comparisons (the
# Savitzky-Golay window's edges).
EDGE_S = 0.1


class Bag:
    """One bag read with rosbags (raw CDR per topic) and decoded with rclpy into records."""

    def __init__(self, path: Path):
        self.path = path
        reader = BagReader(path)
        self.metadata = reader.metadata()
        self.start_ns = reader.start_time_ns()          # what times() count from
        self.message_count = reader.message_count
        self.topics = {}
        self.raw = defaultdict(list)            # topic -> [(log time ns, CDR bytes)]
        self.records = defaultdict(list)
        self.stamps = defaultdict(list)         # topic -> [header stamp ns]
        self.mismatches = []
        converters = {resolve_name(topic): convert for topic, convert in {
            records.TOPIC_AIR_DATA: air_data_from_msg,
            records.TOPIC_DYNAMIC_PRESSURE: dynamic_pressure_from_msg,
            records.TOPIC_IMU: imu_from_msg,
            records.TOPIC_CONTROLS: controls_from_msg,
            records.TOPIC_TUNNEL_BALANCE: coefficients_from_msg,
            records.TOPIC_TRUTH_AIR_DATA: air_data_from_msg,
            records.TOPIC_TRUTH_FLOW_STATE: flow_state_from_msg,
            records.TOPIC_TRUTH_COEFFICIENTS: coefficients_from_msg,
        }.items()}
        with AnyReader([path]) as rosbags_reader:
            self.first_log_ns = rosbags_reader.start_time
            for connection in rosbags_reader.connections:
                self.topics[connection.topic] = connection.msgtype
            for connection, log_time, raw in rosbags_reader.messages():
                raw = bytes(raw)
                self.raw[connection.topic].append((log_time, raw))
                independent = rosbags_reader.deserialize(raw, connection.msgtype)
                msg = deserialize_message(raw, message_class(connection.msgtype))
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                other = (independent.header.stamp.sec * 1_000_000_000
                         + independent.header.stamp.nanosec)
                if not (type(msg) is message_class(connection.msgtype) and stamp == other
                        == log_time and independent.header.frame_id == msg.header.frame_id):
                    self.mismatches.append((connection.topic, log_time))
                self.records[connection.topic].append(converters[connection.topic](msg))
                self.stamps[connection.topic].append(stamp)
        # every reader below looks topics up by the contract's (relative) names
        self.records = defaultdict(list, {name.lstrip('/'): items
                                          for name, items in self.records.items()})
        self.stamps = {name.lstrip('/'): items for name, items in self.stamps.items()}

    @property
    def preset(self):
        return PRESETS[self.metadata['preset']]

    @functools.cached_property
    def model(self):
        return build_model(yaml.safe_load(self.metadata['config_yaml']), source=str(self.path))

    @functools.cached_property
    def regenerated(self):
        m = self.metadata
        return synthesize(m['preset'], seed=int(m['seed']), duration=float(m['duration_s']),
                          config=m['config'], model_error=m.get('model_error'),
                          start_time_s=recorded_start_time_s(m))

    def times(self, topic):
        """Return the topic's header stamps in seconds since the bag's start (t of the run)."""
        return nanoseconds_to_seconds_since_start(self.stamps[topic], self.start_ns)

    def values(self, topic, attribute):
        return np.array([getattr(r, attribute) for r in self.records[topic]])


@functools.lru_cache(maxsize=None)
def load(name: str) -> Bag:
    return Bag(BAG_DIR / f'{name}.mcap')


UNSYNTHESIZED = (records.TOPIC_THRUST, records.TOPIC_STATIC_PRESSURE,
                 records.TOPIC_TEMPERATURE)


def names(kind=None):
    return [p.stem for p in BAGS
            if kind is None or PRESETS.get(p.stem) is not None and PRESETS[p.stem].kind == kind]


def test_bundled_bags_cover_every_preset_within_the_size_budget():
    """Every exact-model preset has a bag; of the model-error presets, the main ones."""
    bundled = {p.stem for p in BAGS}
    assert bundled <= set(PRESETS)
    assert {name for name, p in PRESETS.items() if p.model_error is None} <= bundled
    assert {'pitch_up_60_env10', 'pitch_up_90_env10', 'pitch_up_60_env20', 'stall_sweep_env20',
            'pitch_up_60_tau_reattach', 'pitch_up_60_buffet'} <= bundled
    assert sum(p.stat().st_size for p in BAGS) <= MAX_TOTAL_BYTES


@pytest.mark.parametrize('name', names())
def test_bag_reads_back_with_rosbags_and_rclpy(name):
    bag = load(name)
    # not synthesized in the project layout: the optional thrust input (a real aircraft does
    # not measure it), static pressure and temperature (the bag has the dynamic pressure)
    expected = {t: v for t, v in records.TOPIC_TYPES.items() if t not in UNSYNTHESIZED}
    if bag.preset.kind == 'tunnel':
        expected.update(records.TUNNEL_TOPIC_TYPES)
    # stored fully qualified, as ros2 bag record stores them (and ros2 bag play --topics expects)
    assert bag.topics == {resolve_name(t): type_name for t, type_name in expected.items()}
    assert sum(len(v) for v in bag.raw.values()) == bag.message_count
    assert bag.mismatches == []                 # type, log time = header stamp, both readers agree
    for topic, items in bag.raw.items():
        stamps = [t for t, _ in items]
        assert all(b > a for a, b in zip(stamps, stamps[1:])), topic
    assert bag.metadata['preset'] == name
    assert bag.metadata['package_version']


@pytest.mark.parametrize('name', names())
def test_bag_regenerates_from_its_metadata(name):
    bag = load(name)
    config = resolve_config(bag.metadata['config'])
    assert hashlib.sha256(config.read_bytes()).hexdigest() == bag.metadata['config_sha256'], (
        f'{config} changed since {name}.mcap was made; regenerate it (bags/README.md)')
    # on the default epoch: t = 0 of the run stamped 2025-01-01T00:00:00Z, as synth does
    assert recorded_start_time_s(bag.metadata) == DEFAULT_START_TIME_S
    assert bag.first_log_ns == DEFAULT_START_TIME_S * 10 ** 9     # the truth's first sample
    assert bag.regenerated.metadata == bag.metadata
    regenerated = defaultdict(list)
    for stamp, topic, msg in bag.regenerated.messages():
        regenerated[resolve_name(topic)].append((stamp, canonical(msg)))
    assert sorted(regenerated) == sorted(bag.raw)
    for topic, items in bag.raw.items():
        cls = message_class(bag.topics[topic])
        recorded = [(stamp, canonical(deserialize_message(raw, cls))) for stamp, raw in items]
        assert len(regenerated[topic]) == len(recorded), f'{name}: {topic} message count differs'
        for (stamp_new, new), (stamp_old, old) in zip(regenerated[topic], recorded):
            assert stamp_new == stamp_old, f'{name}: {topic} stamps differ'
            assert same_message(new, old), f'{name}: {topic} differs at {stamp_old} ns'


# Regeneration must give the same messages: same topics, counts, stamps, names
# and integers exactly, floats to REGENERATION_RTOL. Bit-identity is too strict
# a criterion: a refactoring that reorders floating-point operations in the
# model (e.g. a scalar fast path) moves values by a few ulps (measured ≤ 1e-13
# relative after the JSBSim closed loop), while a changed seed, preset or
# configuration moves them by orders of magnitude more than this tolerance.
REGENERATION_RTOL = 1e-9


def same_message(a, b) -> bool:
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(same_message(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        return a.shape == b.shape and bool(np.all(
            np.isclose(a, b, rtol=REGENERATION_RTOL, atol=REGENERATION_RTOL, equal_nan=True)))
    return a == b


def canonical(msg):
    """
    Every field of a message as a comparable tree; floats as float64 arrays (NaN-safe).

    Not the CDR bytes themselves: rclpy leaves the alignment padding after a
    string uninitialized, so two serializations of one message can differ there.
    """
    if hasattr(msg, 'get_fields_and_field_types'):
        return tuple(canonical(getattr(msg, name)) for name in msg.get_fields_and_field_types())
    if isinstance(msg, np.ndarray):
        return np.asarray(msg, dtype=float) if msg.dtype.kind == 'f' else msg.tobytes()
    if isinstance(msg, float):
        return np.array([msg])
    if isinstance(msg, (list, tuple)):
        if msg and all(isinstance(v, float) for v in msg):
            return np.array(msg, dtype=float)
        return tuple(canonical(v) for v in msg)
    if isinstance(msg, array.array) and msg.typecode in 'fd':
        return np.array(msg, dtype=float)
    return msg


def sensor_spec(bag):
    return FLIGHT_SENSORS.with_mapping(yaml.safe_load(bag.metadata['sensor_spec']))


def measured(bag):
    """Return the coefficients reduced from the bag's sensors, and the truth at the same times."""
    spec = sensor_spec(bag)
    t_imu = bag.times(records.TOPIC_IMU)
    truth = bag.regenerated.truth             # for the thrust, which the bag does not carry
    thrust = np.column_stack([np.interp(t_imu, truth.t, truth.thrust[:, i]) for i in range(3)])
    result = consistency.measured_coefficients(
        t_imu, bag.values(records.TOPIC_IMU, 'angular_velocity'),
        bag.values(records.TOPIC_IMU, 'linear_acceleration'),
        bag.times(records.TOPIC_AIR_DATA), bag.values(records.TOPIC_AIR_DATA, 'velocity'),
        bag.values(records.TOPIC_DYNAMIC_PRESSURE, 'pascal'), bag.model.geometry,
        bag.model.mass, spec.boom_position, thrust)
    t_truth = bag.times(records.TOPIC_TRUTH_COEFFICIENTS)
    c_truth = bag.values(records.TOPIC_TRUTH_COEFFICIENTS, 'values')
    truth_at_imu = np.column_stack([np.interp(t_imu, t_truth, c_truth[:, i]) for i in range(6)])
    inside = (t_imu > t_imu[0] + EDGE_S) & (t_imu < t_imu[-1] - EDGE_S)
    return spec, result, truth_at_imu, inside


@pytest.mark.parametrize('name', names('flight'))
def test_flight_coefficients_from_sensors_match_truth_within_the_noise(name):
    """
    C from (m·f − T)/(q̄S) and the Euler equations match truth/coefficients.

    The RMS error is at most 3× the one the sensor specification predicts;
    the mean error is the run's accelerometer bias (recorded in the
    metadata), m·b_a/(q̄S), to within a fifth of the predicted RMS.
    """
    bag = load(name)
    spec, result, truth, inside = measured(bag)
    sigma = consistency.predicted_error(result, spec, bag.model.geometry, bag.model.mass)
    residual = (result.coefficients - truth)[inside]
    rms = np.sqrt(np.mean(residual ** 2, axis=0))
    predicted = np.sqrt(np.mean(sigma[inside] ** 2, axis=0))
    assert np.all(rms <= 3.0 * predicted), dict(zip(COEFFICIENTS, rms / predicted))
    accel_bias = np.array(yaml.safe_load(bag.metadata['sensor_errors'])['accel_bias_mps2'])
    bias = np.zeros_like(residual)
    bias[:, :3] = (bag.model.mass.mass_kg * accel_bias
                   / (result.dynamic_pressure[inside] * bag.model.geometry.area_m2)[:, None])
    unexplained = np.abs(np.mean(residual - bias, axis=0))
    assert np.all(unexplained <= 0.2 * predicted), dict(zip(COEFFICIENTS, unexplained / predicted))


@pytest.mark.parametrize('name', names('flight'))
def test_flight_alpha_beta_from_air_data_match_truth(name):
    """α, β at the CG (boom-corrected) match truth/air_data; uncorrected α is worse with q."""
    bag = load(name)
    spec, result, _, inside = measured(bag)
    t_truth = bag.times(records.TOPIC_TRUTH_AIR_DATA)
    alpha_truth, beta_truth, _ = consistency.flow_angles(
        bag.values(records.TOPIC_TRUTH_AIR_DATA, 'velocity'))
    predicted = consistency.predicted_angle_error(spec)
    corrected = []
    for angle, truth in ((result.alpha, alpha_truth), (result.beta, beta_truth)):
        error = angle - np.interp(result.t, t_truth, truth)
        corrected.append(np.sqrt(np.mean(error[inside] ** 2)))
        assert corrected[-1] <= 3.0 * predicted
    # where q·L/V is well above the vane noise, skipping the boom correction shows
    boom_effect = np.sqrt(np.mean((result.rates[:, 1] * spec.boom_position[0]
                                   / result.airspeed) ** 2))
    if boom_effect > 3.0 * predicted:
        t_air = bag.times(records.TOPIC_AIR_DATA)
        alpha_boom = np.array([r.alpha for r in bag.records[records.TOPIC_AIR_DATA]])
        uncorrected = alpha_boom - np.interp(t_air, t_truth, alpha_truth)
        assert np.sqrt(np.mean(uncorrected ** 2)) > 2.0 * corrected[0]


@pytest.mark.parametrize('name', sorted(PITCH_UP_ALPHA_MAX))
def test_pitch_up_bags_reach_their_alpha_max(name):
    bag = load(name)
    alpha, _, _ = consistency.flow_angles(bag.values(records.TOPIC_TRUTH_AIR_DATA, 'velocity'))
    assert np.max(alpha) == pytest.approx(PITCH_UP_ALPHA_MAX[name], abs=5.0 * DEG)
    x = bag.values(records.TOPIC_TRUTH_FLOW_STATE, 'values')[:, 0]
    assert x.min() < 0.2 < 0.95 < x[0]          # the flow separates and was attached


def fit_sinusoid(t, signal, omega_guess):
    """(ω, amplitude, mean) of signal ≈ m + a·sin ωt + b·cos ωt, ω fitted."""
    def model(t, m, a, b, omega):
        return m + a * np.sin(omega * t) + b * np.cos(omega * t)
    (m, a, b, omega), _ = curve_fit(model, t, signal, p0=[np.mean(signal), np.ptp(signal) / 2,
                                                          0.0, omega_guess])
    return omega, math.hypot(a, b), m


def mean_airspeed(bag):
    return float(np.mean([r.airspeed for r in bag.records[records.TOPIC_AIR_DATA]]))


@pytest.mark.parametrize('name', sorted(DELTA_PITCH_OSCILLATIONS))
def test_tunnel_pitch_oscillations_run_at_their_frequency_and_amplitude(name):
    bag = load(name)
    motion, _ = DELTA_PITCH_OSCILLATIONS[name]
    t = bag.times(records.TOPIC_AIR_DATA)
    alpha = np.array([r.alpha for r in bag.records[records.TOPIC_AIR_DATA]])
    expected = motion.reduced_frequency * mean_airspeed(bag) / bag.model.reference_length_m
    omega, amplitude, mean = fit_sinusoid(t, alpha, expected)
    assert omega == pytest.approx(expected, rel=2e-3)
    assert amplitude == pytest.approx(motion.amplitude, abs=0.05 * DEG)
    assert mean == pytest.approx(motion.mean_alpha, abs=0.1 * DEG)


@pytest.mark.parametrize('name', sorted(DELTA_ROLL_OSCILLATIONS))
def test_tunnel_roll_oscillations_run_at_their_frequency_with_beta_phi_sin_alpha(name):
    bag = load(name)
    motion, _ = DELTA_ROLL_OSCILLATIONS[name]
    t = bag.times(records.TOPIC_AIR_DATA)
    beta = np.array([r.beta for r in bag.records[records.TOPIC_AIR_DATA]])
    alpha = np.array([r.alpha for r in bag.records[records.TOPIC_AIR_DATA]])
    expected = motion.reduced_frequency * mean_airspeed(bag) / bag.model.span_m
    omega, amplitude, _ = fit_sinusoid(t, beta, expected)
    assert omega == pytest.approx(expected, rel=2e-3)
    assert amplitude == pytest.approx(math.sin(motion.incidence) * motion.roll_amplitude, rel=0.01)
    # roll angle from the IMU's gravity reaction, f = −g_body: φ = atan2(−f_y, −f_z)
    f = bag.values(records.TOPIC_IMU, 'linear_acceleration')
    phi = np.interp(t, bag.times(records.TOPIC_IMU), np.arctan2(-f[:, 1], -f[:, 2]))
    slope = np.sum(beta * phi) / np.sum(phi * phi)
    assert slope == pytest.approx(math.sin(np.mean(alpha)), rel=0.02)        # β = φ·sin α


def test_tunnel_airfoil_ramps_run_at_four_distinct_rates():
    bag = load('tunnel_airfoil_ramps')
    t = bag.times(records.TOPIC_AIR_DATA)
    alpha = np.array([r.alpha for r in bag.records[records.TOPIC_AIR_DATA]])
    length_over_speed = bag.model.reference_length_m / mean_airspeed(bag)
    middle = (alpha > 5.0 * DEG) & (alpha < 25.0 * DEG)
    starts = np.flatnonzero(np.diff(middle.astype(int)) == 1) + 1
    ends = np.flatnonzero(np.diff(middle.astype(int)) == -1) + 1
    rates = [np.polyfit(t[a:b], alpha[a:b], 1)[0] * length_over_speed
             for a, b in zip(starts, ends)]
    expected = [sign * r for r in AIRFOIL_RAMPS.reduced_rates for sign in (1, -1)]
    assert rates == pytest.approx(expected, rel=0.02)


def test_tunnel_free_pitch_release_reaches_its_trim_after_an_overshoot():
    bag = load('tunnel_free_pitch')
    t = bag.times(records.TOPIC_AIR_DATA)
    alpha = np.array([r.alpha for r in bag.records[records.TOPIC_AIR_DATA]])
    held = t < FREE_PITCH_RIG.release_s
    assert np.mean(alpha[held]) == pytest.approx(FREE_PITCH_RIG.hold_alpha, abs=0.1 * DEG)
    assert np.mean(alpha[t > t[-1] - 0.5]) == pytest.approx(FREE_PITCH_RIG.trim_alpha,
                                                            abs=0.2 * DEG)
    assert np.max(alpha) > FREE_PITCH_RIG.trim_alpha + 10.0 * DEG


@pytest.mark.parametrize('name', names('tunnel'))
def test_tunnel_balance_is_truth_plus_its_noise(name):
    bag = load(name)
    spec = sensor_spec(bag)
    t = bag.times(records.TOPIC_TUNNEL_BALANCE)
    balance = bag.values(records.TOPIC_TUNNEL_BALANCE, 'values')
    t_truth = bag.times(records.TOPIC_TRUTH_COEFFICIENTS)
    c_truth = bag.values(records.TOPIC_TRUTH_COEFFICIENTS, 'values')
    noise = [spec.balance_force_noise] * 3 + [spec.balance_moment_noise] * 3
    for i in range(6):
        if np.all(np.isnan(c_truth[:, i])):
            assert np.all(np.isnan(balance[:, i]))
            continue
        error = balance[:, i] - np.interp(t, t_truth, c_truth[:, i])
        assert np.std(error) == pytest.approx(noise[i], rel=0.15)
        assert abs(np.mean(error)) < 4 * noise[i] / math.sqrt(len(t))


def test_synth_list_names_every_preset(run_aerostate):
    result = run_aerostate('synth', '--list')
    assert result.returncode == 0, result.stderr
    listed = [line.split()[0] for line in result.stdout.splitlines()[1:]]
    assert listed == list(PRESETS)


@pytest.mark.parametrize('args, message', [
    (('synth', 'no_such_preset', '--out', 'x.mcap'), "unknown preset 'no_such_preset'"),
    (('synth', 'pitch_up_60'), '--out: required'),
    (('synth', 'pitch_up_60', '--out', 'x.mcap', '--duration', '-1'), '--duration: must be'),
    (('plot', 'missing.mcap', '--out', 'x.png'), 'missing.mcap: no such file'),
])
def test_cli_errors_are_one_line(run_aerostate, args, message):
    result = run_aerostate(*args)
    assert result.returncode == 2
    last = result.stderr.strip().splitlines()[-1]
    assert message in last and 'Traceback' not in result.stderr


def test_synth_then_plot(run_aerostate, tmp_path):
    bag = tmp_path / 'roll.mcap'
    result = run_aerostate('synth', 'tunnel_delta_roll_k122', '--seed', '3', '--duration', '1',
                           '--out', bag)
    assert result.returncode == 0, result.stderr
    assert BagReader(bag).metadata()['seed'] == '3'
    png = tmp_path / 'roll.png'
    result = run_aerostate('plot', bag, '--out', png)
    assert result.returncode == 0, result.stderr
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # a bag without the truth topics is refused with a one-line error
    sensor_only = tmp_path / 'sensors.mcap'
    from aerostate_ros.bag import BagWriter
    reader = BagReader(bag)
    with BagWriter(sensor_only, {}) as writer:
        for topic, _, msg in reader.messages([records.TOPIC_IMU]):
            writer.write(topic, msg)
    result = run_aerostate('plot', sensor_only, '--out', png)
    assert result.returncode == 2
    assert 'missing topics truth/air_data' in result.stderr.strip().splitlines()[-1]
