"""
The input path: registry, instrument description, topics, remapping, mounting, thrust.

Recorded-style bags are written here from a bundled bag as a flight-test recorder
would have them: absolute topic names, no project metadata, no dynamic-pressure
topic, the IMU in its own frame ``imu_link`` turned and moved away from the CG
(its accelerometer then reads f + dw/dt x r + w x (w x r)), extra joints. The
estimates on such a bag are compared with those on the bundled bag itself: a
consistency check of the input path (the same data, laid out otherwise), not
evidence of the estimator's accuracy.
"""

import math

from aerostate_ros import inputs, records
from aerostate_ros.bag import BagReader, BagWriter
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import EstimatorSettings
from aerostate_ros.estimation.kinematics import cross
from aerostate_ros.estimation.settings import load_parameters, NODE_NAME
from aerostate_ros.estimation.validation import InputValidator
from aerostate_ros.replay.direct import run_direct
from aerostate_ros.wire.fields import Mounting, rotation_from_rpy
from aerostate_ros.wire.messages import (
    controls_to_msg,
    imu_from_msg,
    imu_to_msg,
    stamp_to_seconds,
    thrust_to_msg,
)
import numpy as np
import pytest
from scipy.signal import savgol_filter
import yaml

BAG = 'pitch_up_60'
# the IMU's mounting in the recorded-style bags: rotation of imu_link's axes in FRD, and
# its position from the CG (FRD)
IMU_RPY_DEG = (180.0, 3.0, 90.0)
IMU_ARM_M = (1.2, 0.35, 0.25)


def _rotation():
    return rotation_from_rpy(*(math.radians(a) for a in IMU_RPY_DEG))


def _stamp(msg) -> float:
    return stamp_to_seconds(msg.header.stamp)


def write_recorded(source, path, imu_every: int = 1, joints_extra: bool = True,
                   thrust=None):
    """
    Write ``source`` as a recorder would.

    ``imu_every``: keep every n-th IMU sample (200 Hz / n). ``thrust``:
    (force, moment) at the CG, FRD, written on /thrust at the IMU stamps and
    added to the accelerometer's reading (m f = aerodynamic force + thrust).
    """
    reader = BagReader(source)
    messages = list(reader.messages([records.TOPIC_AIR_DATA, records.TOPIC_IMU,
                                     records.TOPIC_CONTROLS]))
    imu = [m for topic, _, m in messages if topic == '/' + records.TOPIC_IMU]
    t = np.array([_stamp(m) for m in imu])
    w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                  for m in imu])
    # the rates' derivative, smoothed as the true one is (the bag's gyro is noisy)
    w_dot = savgol_filter(w, 21, 2, deriv=1, delta=float(np.median(np.diff(t))), axis=0)
    R = _rotation()
    mass = None
    if thrust is not None:
        from aerostate_ros.replay.direct import load_estimator_model
        mass = load_estimator_model(EstimatorSettings.default()).mass.mass_kg
    k = 0
    with BagWriter(path, None) as writer:
        for topic, log_ns, msg in messages:
            if topic == '/' + records.TOPIC_IMU:
                index, k = k, k + 1
                if index % imu_every:
                    continue
                sample = imu_from_msg(msg)
                f = sample.linear_acceleration
                if thrust is not None:
                    f = f + np.asarray(thrust[0]) / mass
                tangential = cross(w_dot[index], IMU_ARM_M)
                centripetal = cross(w[index], cross(w[index], IMU_ARM_M))
                f_imu = np.asarray(f) + tangential + centripetal
                out = imu_to_msg(records.ImuSample(
                    sample.t, R.T @ sample.angular_velocity, R.T @ f_imu), records.FRAME_FRD)
                out.header.frame_id = 'imu_link'
                writer.write('/imu', out, log_ns)
                if thrust is not None:
                    writer.write('/thrust', thrust_to_msg(records.Thrust(
                        sample.t, np.asarray(thrust[0], float), np.asarray(thrust[1], float))),
                        log_ns)
            elif topic == '/' + records.TOPIC_CONTROLS:
                if joints_extra:
                    msg.name = ['flaps', *msg.name, 'elevator_trim_tab']
                    msg.position = [0.1, *msg.position, -0.02]
                writer.write('/control_surfaces', msg, log_ns)
            else:
                writer.write(topic, msg, log_ns)
    return path


# the air density of the bundled pitch_up_60 (2 q̄/V² of its air data): the recorded-style
# bags have no dynamic-pressure topic, their parameter file gives the density
DENSITY_KGPM3 = 0.905


def recorded_params(write_yaml, **extra):
    """Write a parameter file describing the recorded-style bags' IMU and air density."""
    values = {'imu_frame_id': 'imu_link', 'imu_rotation_rpy_deg': list(IMU_RPY_DEG),
              'imu_lever_arm_m': list(IMU_ARM_M), 'density_kgpm3': DENSITY_KGPM3, **extra}
    name = 'recorded' + ''.join(f'_{k}' for k in sorted(extra)) + '.yaml'
    return write_yaml({NODE_NAME: {'ros__parameters': values}}, name=name)


@pytest.fixture(scope='module')
def bundled(repo_root):
    return repo_root / 'bags' / f'{BAG}.mcap'


@pytest.fixture(scope='module')
def reference(bundled):
    """Return the estimates of the bundled bag (packaged settings)."""
    return run_direct(bundled, EstimatorSettings.default(), smooth=False)


def _x(result):
    return np.array([e.t for e in result.estimates]), np.array([e.state[0]
                                                               for e in result.estimates])


# -- the registry ---------------------------------------------------------------------------

def test_every_input_is_one_entry_with_its_packaged_topic_and_timeout():
    settings = EstimatorSettings.default()
    for entry in inputs.INPUTS:
        assert entry.topic(settings) == entry.default_topic, entry.name
        assert entry.timeout_s(settings) > 0.0
        assert entry.type_name == records.TOPIC_TYPES[entry.default_topic]
    assert [e.name for e in inputs.INPUTS if e.required] == ['air_data', 'imu']
    assert set(inputs.NAMES) == set(InputValidator(settings).rejections)


def test_cdr_and_message_converters_agree_in_a_mounted_frame():
    from rclpy.serialization import serialize_message
    settings = EstimatorSettings.default().with_changes(imu_rotation_rpy_deg=list(IMU_RPY_DEG))
    mounting = Mounting.from_settings(settings)
    body = records.ImuSample(2.5, np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, -9.0]))
    R = _rotation()
    msg = imu_to_msg(records.ImuSample(body.t, R.T @ body.angular_velocity,
                                       R.T @ body.linear_acceleration))
    msg.header.frame_id = 'imu_link'
    entry = inputs.BY_NAME['imu']
    for record in (entry.from_msg(msg, mounting), entry.from_cdr(serialize_message(msg),
                                                                 mounting)):
        np.testing.assert_allclose(record.angular_velocity, body.angular_velocity, atol=1e-12)
        np.testing.assert_allclose(record.linear_acceleration, body.linear_acceleration,
                                   atol=1e-12)
    # the default imu_link is base_link's axes (FLU)
    flu = imu_to_msg(body, records.FRAME_FLU)
    flu.header.frame_id = 'imu_link'
    np.testing.assert_allclose(entry.from_msg(flu, Mounting.from_settings(
        EstimatorSettings.default())).linear_acceleration, body.linear_acceleration)
    # a frame no parameter describes is refused; thrust and joint names through the registry
    msg.header.frame_id = 'imu_mount'
    v = InputValidator(settings)
    assert v.convert(entry, msg) is None
    assert v.counts()['imu'] == {'unknown_frame': 1}
    thrust = thrust_to_msg(records.Thrust(1.0, np.array([5e3, 0.0, -1e2]),
                                          np.array([0.0, 2e3, 0.0])))
    record = inputs.BY_NAME['thrust'].from_cdr(serialize_message(thrust))
    np.testing.assert_allclose(record.force, [5e3, 0.0, -1e2])
    np.testing.assert_allclose(record.moment, [0.0, 2e3, 0.0])
    joints = Mounting.from_settings(settings.with_changes(elevator_joint='stab'))
    controls = controls_to_msg(records.Controls(1.0, 0.1, 0.2, 0.3))
    controls.name = ['stab', 'aileron', 'rudder', 'flaps']
    controls.position = [0.1, 0.2, 0.3, 0.4]
    got = inputs.BY_NAME['controls'].from_cdr(serialize_message(controls), joints)
    assert (got.elevator, got.aileron, got.rudder) == (0.1, 0.2, 0.3)


# -- topic names ------------------------------------------------------------------------------

def test_topics_match_absolute_and_relative_names_and_remaps():
    settings = EstimatorSettings.default()
    twist = 'geometry_msgs/msg/TwistWithCovarianceStamped'
    bag = {'/imu': 'sensor_msgs/msg/Imu', 'air_data': twist,
           '/gps/fix': 'sensor_msgs/msg/NavSatFix'}
    matched = inputs.match_topics(bag, settings)
    assert {t: e.name for t, e in matched.items()} == {'/imu': 'imu', 'air_data': 'air_data'}
    bag = {'/fmu/imu': 'sensor_msgs/msg/Imu',
           '/air_data': 'geometry_msgs/msg/TwistWithCovarianceStamped'}
    remaps = inputs.parse_remaps(['imu:=/fmu/imu'])
    assert {t: e.name for t, e in inputs.match_topics(bag, settings, remaps).items()} == {
        '/fmu/imu': 'imu', '/air_data': 'air_data'}
    with pytest.raises(AerostateError, match=r'no imu \(/imu, sensor_msgs/msg/Imu\)'):
        inputs.match_topics(bag, settings)
    for bad in ('imu=/fmu/imu', ':=/x', 'imu:='):
        with pytest.raises(AerostateError, match='expected FROM:=TO'):
            inputs.parse_remaps([bad])
    with pytest.raises(AerostateError, match='/imus is no input topic'):
        inputs.match_topics(bag, settings, inputs.parse_remaps(['imus:=/fmu/imu']))
    with pytest.raises(AerostateError, match='has type sensor_msgs/msg/Imu, expected'):
        inputs.match_topics({'/imu': 'sensor_msgs/msg/Imu', 'air_data': 'sensor_msgs/msg/Imu'},
                            settings)


# -- the instrument description --------------------------------------------------------------

def test_bag_metadata_fills_defaults_and_a_conflict_is_one_line(bundled, write_yaml):
    metadata = BagReader(bundled).metadata()
    assert 'sensor_spec' in metadata
    spec = yaml.safe_load(metadata['sensor_spec'])
    settings, note = load_parameters(None, {'sensor_spec': yaml.safe_dump(
        {**spec, 'boom_position_m': [5.0, 0.0, -0.3]})})
    assert settings.air_data_lever_arm_m == (5.0, 0.0, -0.3) and note is None
    path = write_yaml({'air_data_lever_arm_m': [6.0, 0.0, 0.0]}, name='p.yaml')
    settings, note = load_parameters(path, metadata, source='b.mcap')
    assert settings.air_data_lever_arm_m == (6.0, 0.0, 0.0)
    assert note.count('\n') == 0 and 'b.mcap' in note and 'air_data_lever_arm_m [7.5, 0, 0]' \
        in note and str(path) in note
    assert load_parameters(path, {})[1] is None                # no metadata: nothing to say


# -- recorded-style bags ----------------------------------------------------------------------

@pytest.fixture(scope='module')
def recorded_bag(bundled, tmp_path_factory):
    return write_recorded(bundled, tmp_path_factory.mktemp('recorded') / 'recorded.mcap')


@pytest.mark.slow
def test_recorded_style_bag_gives_the_estimates_of_the_bundled_one(recorded_bag, reference,
                                                                   write_yaml):
    """Absolute names, no metadata, no q̄ topic, a turned and offset IMU, extra joints."""
    with BagReader(recorded_bag) as reader:
        assert reader.metadata() == {} and '/air_data/dynamic_pressure' not in reader.topics()
    settings, _ = load_parameters(recorded_params(write_yaml))
    result = run_direct(recorded_bag, settings, smooth=False)
    assert sum(sum(r.values()) for r in result.rejected.values()) == 0
    t_ref, x_ref = _x(reference)
    t, x = _x(result)
    x_on_ref = np.interp(t_ref, t, x)
    # apart: the reference's measured density against a constant one (0.0065 alone), and
    # the lever-arm correction's angular acceleration against the one the bag was made with
    assert np.sqrt(np.mean((x_on_ref - x_ref) ** 2)) < 0.025
    truth = reference.truth.at(t)['x']
    assert np.sqrt(np.mean((x - truth) ** 2)) < 0.05
    # without the lever arm the accelerometer's extra terms go into the coefficients: x moves
    # well beyond the agreement bound above (the table corrections take up part of it)
    plain, _ = load_parameters(recorded_params(write_yaml, imu_lever_arm_m=[0.0, 0.0, 0.0]))
    off = run_direct(recorded_bag, plain, smooth=False)
    t_off, x_off = _x(off)
    assert np.sqrt(np.mean((np.interp(t_ref, t_off, x_off) - x_ref) ** 2)) > 0.05


def test_an_undescribed_imu_frame_is_dropped_and_counted(recorded_bag, write_yaml):
    settings, _ = load_parameters(recorded_params(write_yaml, imu_frame_id='imu_other'))
    with pytest.raises(AerostateError, match='no estimate'):
        run_direct(recorded_bag, settings, smooth=False)
    validator = InputValidator(settings)
    from aerostate_ros.replay.direct import read_bag
    records_in, _ = read_bag(recorded_bag, validator=validator)
    assert not any(isinstance(r, records.ImuSample) for r in records_in)
    with BagReader(recorded_bag) as reader:
        imu_messages = sum(1 for _ in reader.messages(['/imu'], raw=True))
    assert validator.counts()['imu'] == {'unknown_frame': imu_messages}


@pytest.mark.slow
def test_cli_takes_params_and_remap_and_refuses_in_one_line(recorded_bag, write_yaml,
                                                            run_aerostate, tmp_path):
    params = recorded_params(write_yaml)
    csv = tmp_path / 'out.csv'
    done = run_aerostate('replay', recorded_bag, '--direct', '--csv', csv, '--params', params)
    assert done.returncode == 0, done.stderr
    assert csv.is_file()
    remapped = recorded_params(write_yaml, imu_topic='fmu/imu_raw')
    done = run_aerostate('replay', recorded_bag, '--direct', '--csv', tmp_path / 'r.csv',
                         '--params', remapped, '--remap', 'fmu/imu_raw:=/imu')
    assert done.returncode == 0, done.stderr
    assert (tmp_path / 'r.csv').read_text() == csv.read_text()
    bad = write_yaml({'imu_lever_arm_m': [1.0, 2.0], 'no_such': 1}, name='bad.yaml')
    for args, words in (
            (('--params', bad), ('imu_lever_arm_m', 'no_such')),
            (('--remap', 'imu=/imu'), ('FROM:=TO',)),
            (('--remap', 'imus:=/imu'), ('no input topic',)),
            (('--params', params, '--remap', 'imu:=/fmu/imu'), ('no imu (/fmu/imu',))):
        done = run_aerostate('replay', recorded_bag, '--direct', '--csv', tmp_path / 'x.csv',
                             *args)
        assert done.returncode == 2, (args, done.stderr)
        lines = [line for line in done.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and 'Traceback' not in done.stderr, done.stderr
        assert all(w in lines[0] for w in words), lines
        assert not (tmp_path / 'x.csv').exists()


def test_node_takes_the_parameter_file_and_ros_overrides_win(write_yaml):
    import rclpy
    from rclpy.context import Context
    from aerostate_ros.ros.estimator_node import EstimatorNode
    from aerostate_ros.ros.parameters import with_parameter_file
    params = write_yaml({'gate': 4.0, 'imu_topic': 'fmu/imu', 'vane_noise_deg': 0.2},
                        name='node.yaml')
    argv = with_parameter_file(['estimator', '--params', str(params), '--ros-args', '-p',
                                'gate:=3.0'], params)
    context = Context()
    rclpy.init(args=argv, context=context)
    try:
        node = EstimatorNode(context=context)
        try:
            assert node.settings.gate == 3.0                     # -p after the file
            assert node.settings.vane_noise_deg == 0.2           # from the file
            assert 'fmu/imu' in node.inputs                     # subscribed there
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_node_refuses_a_bad_parameter_file_in_one_line(write_yaml, repo_root):
    import subprocess
    import sys
    bad = write_yaml({'gate': -1.0}, name='bad.yaml')
    done = subprocess.run([sys.executable, '-c', 'import sys; from aerostate_ros.ros import '
                           'estimator_main; sys.exit(estimator_main())', '--params', str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'gate' in lines[0] and 'Traceback' not in done.stderr


@pytest.mark.parametrize('imu_hz, refused', [(24.9, False), (25.0, False), (25.1, False),
                                             (23.5, True), (20.0, True), (200.0, False)])
def test_the_angular_acceleration_window_may_stretch_a_quarter_to_take_its_samples(
        imu_hz, refused):
    # the packaged 0.1 s at 25 Hz: the fit's 4 samples span 0.12 s, whether the stamps are a
    # hair under or over 0.04 s apart; below 24 Hz they would span more than 1.25x
    settings = EstimatorSettings.default()
    problems = inputs.rate_problems({'imu': imu_hz}, settings, {'imu': '/imu'})
    assert ('imu' in problems) == refused
    if refused:
        assert problems['imu'].startswith(f'/imu at its measured {imu_hz:g} Hz: '
                                          'angular_accel_window_s 0.1 s holds 3 samples')
