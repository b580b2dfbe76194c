"""Sensor models (aerostate_ros.sim.sensors): statistics, boom, stamps, covariance, spec."""

from dataclasses import replace
import math

from aerostate_ros import records
from aerostate_ros.errors import AerostateError
from aerostate_ros.sim.sensors import (
    air_data_jacobian,
    FLIGHT_SENSORS,
    SensorSpec,
    synthesize_sensors,
)
from aerostate_ros.sim.truth import TruthHistory
import numpy as np
import pytest

DEG = math.pi / 180.0
DURATION = 20.0
ALPHA, V, Q, RHO = 10.0 * DEG, 100.0, 0.2, 0.9
EARTH_RATE = np.array([3e-5, 0.0, -6e-5])
UNSYNTHESIZED = (records.TOPIC_THRUST, records.TOPIC_STATIC_PRESSURE,
                 records.TOPIC_TEMPERATURE)


def steady_truth(duration=DURATION, rate_hz=400.0):
    """Straight flight at α = 10°, V = 100 m/s with a steady pitch rate q (a sensor test bed)."""
    t = np.arange(int(duration * rate_hz) + 1) / rate_hz
    n = len(t)
    ones = np.ones(n)
    velocity = V * np.array([math.cos(ALPHA), 0.0, math.sin(ALPHA)]) * ones[:, None]
    return TruthHistory(
        t=t, velocity=velocity, alpha=ALPHA * ones, beta=0 * ones, airspeed=V * ones,
        alpha_dot=0 * ones, beta_dot=0 * ones, rates=np.array([0.0, Q, 0.0]) * ones[:, None],
        earth_rate=EARTH_RATE * ones[:, None], angular_acceleration=np.zeros((n, 3)),
        euler=np.zeros((n, 3)), specific_force=np.array([1.0, 0.0, -9.8]) * ones[:, None],
        controls=np.array([-0.05, 0.01, 0.0]) * ones[:, None],
        dynamic_pressure=0.5 * RHO * V ** 2 * ones, density=RHO * ones,
        flow_state=0.9 * ones[:, None], flow_state_rate=0 * ones[:, None],
        coefficients=np.array([0.01, 0.0, -0.6, 0.0, -0.02, 0.0]) * ones[:, None],
        thrust=np.zeros((n, 3)), flow_state_names=('x',))


@pytest.fixture(scope='module')
def truth():
    return steady_truth()


@pytest.fixture(scope='module')
def streams(truth):
    return synthesize_sensors(truth, FLIGHT_SENSORS, seed=7)


def times(items):
    return np.array([r.t for r in items])


def test_same_seed_same_samples_other_seed_other_samples(truth, streams):
    again = synthesize_sensors(truth, FLIGHT_SENSORS, seed=7)
    other = synthesize_sensors(truth, FLIGHT_SENSORS, seed=8)

    def samples(s):
        return (np.column_stack((times(s.imu), [r.angular_velocity for r in s.imu],
                                 [r.linear_acceleration for r in s.imu])),
                np.array([[r.t, *r.velocity] for r in s.air_data]),
                np.array([[r.t, r.elevator] for r in s.controls]))
    for a, b, c in zip(samples(streams), samples(again), samples(other)):
        assert np.array_equal(a, b)
        assert not np.any(a == c)
    assert streams.errors == again.errors != other.errors


@pytest.mark.parametrize('name, rate', [('air_data', 'air_data_rate_hz'), ('imu', 'imu_rate_hz'),
                                        ('controls', 'controls_rate_hz')])
def test_stamps_strictly_increasing_with_bounded_jitter(streams, name, rate):
    f = getattr(FLIGHT_SENSORS, rate)
    t = times(getattr(streams, name))
    assert np.all(np.diff(t) > 0.0)
    k = np.arange(1, len(t) + 1)
    jitter = t - k / f
    assert np.max(np.abs(jitter)) <= FLIGHT_SENSORS.stamp_jitter_s
    assert np.std(jitter) > 0.5 * FLIGHT_SENSORS.stamp_jitter_s / math.sqrt(3)   # really jittered
    assert len(t) == math.floor((DURATION - FLIGHT_SENSORS.stamp_jitter_s) * f)
    assert 0.0 < t[0] and t[-1] <= DURATION


def test_vanes_see_the_flow_at_the_boom(streams):
    """α_vane = atan2(w − q·L, u) + bias + noise: the boom offset shows with q (not corrected)."""
    L = FLIGHT_SENSORS.boom_position[0]
    u, w = V * math.cos(ALPHA), V * math.sin(ALPHA)
    alpha_boom = math.atan2(w - Q * L, u)
    assert abs(alpha_boom - ALPHA) > 5 * FLIGHT_SENSORS.vane_noise        # the effect is visible
    alpha = np.array([r.alpha for r in streams.air_data])
    beta = np.array([r.beta for r in streams.air_data])
    n = len(alpha)
    bias_alpha, bias_beta = streams.errors.vane_bias
    tolerance = 4 * FLIGHT_SENSORS.vane_noise / math.sqrt(n)
    assert np.mean(alpha) - alpha_boom == pytest.approx(bias_alpha, abs=tolerance)
    assert np.mean(beta) == pytest.approx(bias_beta, abs=tolerance)
    assert np.std(alpha) == pytest.approx(FLIGHT_SENSORS.vane_noise, rel=0.1)
    assert np.std(beta) == pytest.approx(FLIGHT_SENSORS.vane_noise, rel=0.1)


def test_air_data_speed_is_the_pitot_dynamic_pressure(streams):
    """One pitot-static: |air_data| = √(2·q̄/ρ) sample by sample, q̄ noise as specified."""
    L = FLIGHT_SENSORS.boom_position[0]
    speed_boom = math.hypot(V * math.cos(ALPHA), V * math.sin(ALPHA) - Q * L)
    qbar = np.array([r.pascal for r in streams.dynamic_pressure])
    speed = np.array([r.airspeed for r in streams.air_data])
    assert np.allclose(speed, np.sqrt(2 * qbar / RHO), rtol=1e-12)
    assert np.mean(qbar) == pytest.approx(0.5 * RHO * speed_boom ** 2,
                                          abs=4 * FLIGHT_SENSORS.dynamic_pressure_noise / 40)
    assert np.std(qbar) == pytest.approx(FLIGHT_SENSORS.dynamic_pressure_noise, rel=0.1)
    assert all(r.variance == FLIGHT_SENSORS.dynamic_pressure_noise ** 2
               for r in streams.dynamic_pressure)


def test_air_data_covariance_describes_the_white_noise(truth):
    """With the biases off, the normalized velocity errors eᵀΣ⁻¹e average 3 (3 dof)."""
    spec = replace(FLIGHT_SENSORS, vane_bias_sigma=0.0)
    streams = synthesize_sensors(truth, spec, seed=3)
    L = spec.boom_position[0]
    v_boom = np.array([V * math.cos(ALPHA), 0.0, V * math.sin(ALPHA) - Q * L])
    nees = [float((r.velocity - v_boom) @ np.linalg.solve(r.covariance, r.velocity - v_boom))
            for r in streams.air_data]
    assert np.mean(nees) == pytest.approx(3.0, abs=3 * math.sqrt(6.0 / len(nees)))


def test_air_data_jacobian_is_the_derivative():
    x = np.array([80.0, 0.5, -0.2])

    def velocity(V_, a, b):
        return V_ * np.array([math.cos(a) * math.cos(b), math.sin(b), math.sin(a) * math.cos(b)])
    J = air_data_jacobian(*x)
    for i in range(3):
        step = np.zeros(3)
        step[i] = 1e-6
        numeric = (velocity(*(x + step)) - velocity(*(x - step))) / 2e-6
        assert np.allclose(J[:, i], numeric, atol=1e-6)


def test_imu_noise_bias_and_earth_rate(streams):
    spec = FLIGHT_SENSORS
    t = times(streams.imu)
    gyro = np.array([r.angular_velocity for r in streams.imu])
    accel = np.array([r.linear_acceleration for r in streams.imu])
    n = len(t)
    walk = 3 * spec.gyro_bias_random_walk * math.sqrt(DURATION)
    expected_gyro = np.array([0.0, Q, 0.0]) + EARTH_RATE + np.array(streams.errors.gyro_bias)
    assert np.allclose(gyro.mean(axis=0), expected_gyro,
                       atol=4 * spec.gyro_noise / math.sqrt(n) + walk)
    expected_accel = np.array([1.0, 0.0, -9.8]) + np.array(streams.errors.accel_bias)
    assert np.allclose(accel.mean(axis=0), expected_accel,
                       atol=4 * spec.accel_noise / math.sqrt(n))
    assert np.allclose(np.diff(gyro, axis=0).std(axis=0) / math.sqrt(2), spec.gyro_noise, rtol=0.1)
    assert np.allclose(accel.std(axis=0), spec.accel_noise, rtol=0.1)
    assert spec.gyro_noise == pytest.approx(spec.gyro_noise_density * math.sqrt(spec.imu_rate_hz))


def test_controls_and_truth_topics(truth, streams):
    surfaces = np.array([[r.elevator, r.aileron, r.rudder] for r in streams.controls])
    assert np.allclose(surfaces.mean(axis=0), [-0.05, 0.01, 0.0],
                       atol=4 * FLIGHT_SENSORS.control_noise / math.sqrt(len(surfaces)))
    assert np.std(surfaces[:, 0]) == pytest.approx(FLIGHT_SENSORS.control_noise, rel=0.1)
    t = times(streams.truth_coefficients)
    assert np.allclose(t, np.arange(len(t)) / FLIGHT_SENSORS.truth_rate_hz)
    assert t[-1] == pytest.approx(DURATION)
    assert all(np.array_equal(r.values, truth.coefficients[0]) for r in streams.truth_coefficients)
    assert all(np.allclose(r.velocity, truth.velocity[0]) for r in streams.truth_air_data)
    assert streams.truth_flow_state[0].names == ('x',)
    assert streams.balance == []


def test_balance_keeps_undescribed_components_nan(truth):
    nan_truth = steady_truth(duration=2.0)
    nan_truth.coefficients[:, [1, 3, 5]] = np.nan
    streams = synthesize_sensors(nan_truth, FLIGHT_SENSORS, seed=1, balance=True)
    values = np.array([r.values for r in streams.balance])
    assert np.all(np.isnan(values[:, [1, 3, 5]]))
    assert np.std(values[:, 2]) == pytest.approx(FLIGHT_SENSORS.balance_force_noise, rel=0.15)
    partial = steady_truth(duration=2.0)
    partial.coefficients[:10, 1] = np.nan
    with pytest.raises(AerostateError, match='NaN only in part'):
        synthesize_sensors(partial, FLIGHT_SENSORS, seed=1)


@pytest.mark.slow
def test_messages_are_in_stamp_order_with_the_contract_types(streams):
    messages = streams.messages()
    stamps = [stamp for stamp, _, _ in messages]
    assert stamps == sorted(stamps)
    types = {}
    for stamp, topic, msg in messages:
        types.setdefault(topic, type(msg).__module__.split('.')[0] + '/msg/' + type(msg).__name__)
        assert stamp == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    # not synthesized in the project layout: the optional thrust input (a real aircraft does
    # not measure it), static pressure and temperature (the bag has the dynamic pressure)
    assert types == {t: v for t, v in records.TOPIC_TYPES.items() if t not in UNSYNTHESIZED}
    first_air = next(msg for _, topic, msg in messages if topic == records.TOPIC_AIR_DATA)
    assert first_air.header.frame_id == records.FRAME_FRD
    assert np.count_nonzero(np.asarray(first_air.twist.covariance).reshape(6, 6)[:3, :3]) >= 3


def test_spec_yaml_round_trip_and_units():
    spec = FLIGHT_SENSORS.with_mapping({'vane_noise_deg': 0.3, 'boom_position_m': [5, 0, -0.5],
                                        'gyro_noise_density_deg_s_rthz': 0.01})
    assert spec.vane_noise == pytest.approx(0.3 * DEG)
    assert spec.boom_position == (5.0, 0.0, -0.5)
    assert spec.gyro_noise_density == pytest.approx(0.01 * DEG)
    assert FLIGHT_SENSORS.with_mapping(spec.to_mapping()) == spec
    assert FLIGHT_SENSORS.with_mapping(None) is FLIGHT_SENSORS


@pytest.mark.parametrize('mapping, message', [
    ({'vane_noise': 0.1}, 'unknown key vane_noise'),
    ({'vane_noise_deg': 'small'}, 'sensors.vane_noise_deg: must be a number'),
    ({'vane_noise_deg': -1.0}, 'sensors.vane_noise_deg: must be a non-negative number'),
    ({'imu_rate_hz': 0.0}, 'sensors.imu_rate_hz: must be positive'),
    ({'boom_position_m': [1, 2]}, 'sensors.boom_position_m: must be a list of 3 numbers'),
    ({'stamp_jitter_s': 0.01}, 'sensors.stamp_jitter_s: must be below half'),
    ([1, 2], 'sensors: expected a mapping'),
])
def test_spec_errors_name_the_key(mapping, message):
    with pytest.raises(AerostateError, match=message) as info:
        FLIGHT_SENSORS.with_mapping(mapping, source='cfg.yaml')
    assert str(info.value).startswith('cfg.yaml: ') and '\n' not in str(info.value)


def test_spec_defaults_are_valid():
    assert SensorSpec() == FLIGHT_SENSORS
    assert FLIGHT_SENSORS.boom_position[0] > 0.0                  # a nose boom, ahead of the CG
