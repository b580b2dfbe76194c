"""
Recorded-style synthesis (`aerostate synth --recorded`): a bag laid out as a recorder writes it.

The recorded layout is compared with the same run (preset, seed, duration)
in the project's own layout: the sensor models draw the same noise, so the
IMU rotated back into the body axes, the air data converted from FLU and the
controls must equal the project layout's values, the accelerometer differing
by the lever-arm terms of the truth's rates.
"""

import math

from aerostate_ros import records
from aerostate_ros.bag import BagReader
from aerostate_ros.wire.messages import air_data_from_msg, stamp_to_seconds
import numpy as np
import pytest

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]
PRESET = 'pitch_up_60'
SEED = 5151
DURATION = 3.0
TOPICS = {'/imu', '/air_data', '/control_surfaces', '/air_data/static_pressure',
          '/air_data/temperature'}


@pytest.fixture(scope='module')
def runs():
    """Synthesize one run with the recorded layout's IMU position and one without."""
    from aerostate_ros.sim.presets import synthesize
    from aerostate_ros.sim.recorded import RECORDED_LAYOUT
    position = [float(v) for v in RECORDED_LAYOUT.imu_position_frd]
    recorded = synthesize(PRESET, seed=SEED, duration=DURATION,
                          sensors={'imu_position_m': position})
    plain = synthesize(PRESET, seed=SEED, duration=DURATION)
    return recorded, plain


@pytest.fixture(scope='module')
def recorded_bag(tmp_path_factory):
    from aerostate_ros.cli import main
    path = tmp_path_factory.mktemp('recorded') / 'recorded.mcap'
    assert main(['synth', PRESET, '--recorded', '--seed', str(SEED), '--duration',
                 str(DURATION), '--out', str(path)]) == 0
    return path


def test_recorded_bag_has_absolute_topics_and_no_metadata(recorded_bag):
    with BagReader(recorded_bag) as reader:
        assert set(reader.topics()) == TOPICS
        assert set(reader.metadata_records()) == {'rosbag2'}    # no aerostate record
        frames = {topic: msg.header.frame_id for topic, _, msg in reader.messages()}
        log_after_stamp = all(
            0.0 < log_ns - (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            <= 2.0e6 + 1 for _, log_ns, msg in reader.messages())
        log_times = [log_ns for _, log_ns, _ in reader.messages()]
    assert frames['/imu'] == 'imu_link'
    assert frames['/air_data'] == records.FRAME_FLU
    assert log_after_stamp                       # receive time: stamp + 0.2 to 2 ms
    assert log_times == sorted(log_times)


def test_recorded_imu_is_the_body_imu_rotated_and_moved_by_its_lever_arm(runs):
    from aerostate_ros.sim.recorded import RECORDED_LAYOUT, recorded_messages
    recorded, plain = runs
    messages = [m for _, topic, m in recorded_messages(recorded, SEED) if topic == '/imu']
    rotation = RECORDED_LAYOUT.imu_rotation_frd
    gyro = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                     for m in messages]) @ rotation.T
    accel = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                       m.linear_acceleration.z] for m in messages]) @ rotation.T
    body = plain.streams.imu
    assert len(messages) == len(body)
    np.testing.assert_allclose(gyro, [s.angular_velocity for s in body], atol=1e-12)
    truth = plain.truth
    t = np.array([s.t for s in body])
    rates = np.column_stack([np.interp(t, truth.t, truth.rates[:, i]) for i in range(3)])
    rates_dot = np.column_stack([np.interp(t, truth.t, truth.angular_acceleration[:, i])
                                 for i in range(3)])
    r = RECORDED_LAYOUT.imu_position_frd
    lever = np.cross(rates_dot, r) + np.cross(rates, np.cross(rates, r))
    difference = accel - np.array([s.linear_acceleration for s in body])
    assert np.sqrt(np.mean(lever ** 2)) > 0.05                 # the lever arm matters here
    np.testing.assert_allclose(difference, lever, atol=2e-3)   # linear vs PCHIP resampling


def test_recorded_air_data_controls_and_density(runs):
    from aerostate_ros.sim.recorded import recorded_messages, SPECIFIC_GAS_CONSTANT
    recorded, plain = runs
    by_topic = {}
    for _, topic, msg in recorded_messages(recorded, SEED):
        by_topic.setdefault(topic, []).append(msg)
    assert set(by_topic) == TOPICS
    velocity = [air_data_from_msg(m).velocity for m in by_topic['/air_data']]
    np.testing.assert_allclose(velocity, [a.velocity for a in plain.streams.air_data],
                               atol=1e-9)
    joints = by_topic['/control_surfaces'][0].name
    assert set(joints) == {'flaps', 'elevator', 'elevator_trim_tab', 'aileron', 'rudder'}
    elevator = [dict(zip(m.name, m.position))['elevator'] for m in by_topic['/control_surfaces']]
    np.testing.assert_allclose(elevator, [c.elevator for c in plain.streams.controls],
                               atol=1e-12)
    pressure = np.array([m.fluid_pressure for m in by_topic['/air_data/static_pressure']])
    kelvin = np.array([m.temperature + 273.15 for m in by_topic['/air_data/temperature']])
    t = [a.t for a in plain.streams.air_data]
    density = np.interp(t, plain.truth.t, plain.truth.density)
    np.testing.assert_allclose(pressure / (SPECIFIC_GAS_CONSTANT * kelvin), density, rtol=1e-9)
    assert 200.0 < kelvin.min() and kelvin.max() < 300.0


@pytest.mark.parametrize('rate', [25.0, 50.0, 400.0])
def test_recorded_imu_rate_option(tmp_path, rate):
    from aerostate_ros.cli import main
    path = tmp_path / 'rate.mcap'
    assert main(['synth', PRESET, '--recorded', '--truth', '--imu-rate-hz', str(rate),
                 '--seed', '3', '--duration', '1', '--out', str(path)]) == 0
    with BagReader(path) as reader:
        assert {'/truth/air_data', '/truth/flow_state',
                '/truth/coefficients'} <= set(reader.topics())
        stamps = [stamp_to_seconds(m.header.stamp)
                  for _, _, m in reader.messages(['/imu'])]
    assert math.isclose((len(stamps) - 1) / (stamps[-1] - stamps[0]), rate, rel_tol=1e-3)


@pytest.mark.parametrize('args,message', [
    (('--truth',), '--truth: only with --recorded'),
    (('--recorded', '--imu-rate-hz', '0'), '--imu-rate-hz: must be a positive rate'),
    (('--air-data-rate-hz', 'nan'), '--air-data-rate-hz: must be a positive rate'),
])
def test_recorded_option_errors_are_one_line(run_aerostate, tmp_path, args, message):
    result = run_aerostate('synth', PRESET, '--out', 'x.mcap', *args)
    assert result.returncode == 2
    assert result.stderr.strip().count('\n') == 0 and message in result.stderr
    assert not (tmp_path / 'x.mcap').exists()
