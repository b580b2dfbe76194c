"""
The estimator node on real rclpy / Fast DDS, in-process, launch-free.

Each test gets a fresh rclpy Context (``ros_context``, conftest.py), runs the
node and a test node in one executor and talks to the node over topics,
services and the parameter services only. Waits are for matching and for
delivery (counters), never fixed sleeps. Inputs are a steady pull-up
written with the records module: α oscillating 8°..16° at 100 m/s, IMU at
200 Hz, air data at 100 Hz.
"""

import math
import signal
import subprocess
import sys

from aerostate_ros import records
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import (
    EstimatorSettings,
    FlowStateEstimator,
    ReorderBuffer,
    resolve_config,
)
from aerostate_ros.model import load_model
from aerostate_ros.ros.estimator_node import EstimatorNode
from aerostate_ros.wire.messages import (
    air_data_from_msg,
    air_data_to_msg,
    coefficients_from_msg,
    imu_from_msg,
    imu_to_msg,
    stamp_to_seconds,
)
from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros


def stream(t0, seconds, frame=records.FRAME_FRD):
    """(topic, message) in stamp order: IMU at 200 Hz, air data at 100 Hz."""
    out = []
    for k in range(int(round(seconds / 0.005))):
        t = t0 + 0.005 * k
        alpha = math.radians(12.0 + 4.0 * math.sin(2.0 * math.pi * 0.5 * t))
        q = math.radians(4.0) * math.pi * math.cos(2.0 * math.pi * 0.5 * t)
        if k % 2 == 0:
            air = records.AirData.from_angles(t, 100.0, alpha, math.radians(1.0),
                                              np.diag([0.25, 0.25, 0.25]))
            out.append((records.TOPIC_AIR_DATA, air_data_to_msg(air, frame)))
        imu = records.ImuSample(t, np.array([0.01, q, 0.0]),
                                np.array([0.5, 0.1, -9.81 * (1.0 + 2.0 * (alpha - 0.1))]))
        out.append((records.TOPIC_IMU, imu_to_msg(imu, frame)))
    return out


def values(diagnostic_status):
    return {kv.key: kv.value for kv in diagnostic_status.values}


# -- parameters -------------------------------------------------------------------

def _client(h):
    client = AsyncParameterClient(h.tester, h.node.get_fully_qualified_name())
    h.spin_until(lambda: client.services_are_ready(), 'parameter services')
    return client


def _call(h, future):
    h.spin_until(future.done, 'parameter service reply')
    return future.result()


def test_parameters_are_declared_from_the_settings_metadata(harness):
    h = harness()
    client = _client(h)
    listed = _call(h, client.list_parameters()).result.names
    keys = EstimatorSettings.keys()
    assert set(keys) <= set(listed)
    descriptors = {d.name: d for d in _call(h, client.describe_parameters(list(keys))).descriptors}
    defaults = EstimatorSettings.default().to_dict()
    got_values = _call(h, client.get_parameters(list(keys))).values
    for (name, meta), value in zip(EstimatorSettings.parameters(), got_values):
        d = descriptors[name]
        assert d.description.startswith(meta['description']), name
        assert d.read_only == (not meta['runtime']), name
        low, high = meta['range']
        if isinstance(defaults[name], float):
            assert value.double_value == defaults[name], name
            ranges = [(r.from_value, r.to_value) for r in d.floating_point_range]
            assert ranges == [(low, high)], name
        elif isinstance(defaults[name], int):
            assert value.integer_value == defaults[name], name
            assert [(r.from_value, r.to_value) for r in d.integer_range] == [(low, high)], name
        elif meta['choices']:
            assert 'one of: ' + ', '.join(meta['choices']) in d.additional_constraints, name
    # spot checks against the packaged file, independent of the metadata walk above
    assert descriptors['gate'].floating_point_range[0].from_value == 1.0
    assert descriptors['model_config'].read_only
    assert not descriptors['x_process_noise'].read_only


def test_run_time_parameter_change_is_applied_and_invalid_values_are_refused(harness):
    h = harness()
    client = _client(h)

    def set_one(name, value):
        return _call(h, client.set_parameters([Parameter(name, value=value)])).results[0]

    assert set_one('gate', 3.0).successful
    assert h.node.estimator.settings.gate == 3.0
    assert h.node.get_parameter('gate').value == 3.0
    assert set_one('air_data_lever_arm_m', [7.0, 0.0, 0.1]).successful   # a double array
    assert h.node.estimator.settings.air_data_lever_arm_m == (7.0, 0.0, 0.1)

    refused = {
        'gate': -1.0,                       # outside the declared range (rclpy checks)
        'margin_error': 0.9,                # in range, but above margin_warn (EstimatorSettings)
        'model_config': 'naca0015.yaml',    # structure: start-up only (read-only)
    }
    for name, value in refused.items():
        result = set_one(name, value)
        assert not result.successful, name
        assert name in result.reason, (name, result.reason)
    # ROS parameters are statically typed: rclpy refuses an integer for a double
    # before the node sees it (its reason names the types; the result is per parameter)
    result = set_one('x_process_noise', 1)
    assert not result.successful and 'type' in result.reason
    assert h.node.estimator.settings.gate == 3.0
    assert h.node.estimator.settings.margin_error == EstimatorSettings.default().margin_error


def test_a_params_file_in_the_format_of_config_estimator_yaml_sets_the_parameters(
        repo_root, write_yaml):
    from rclpy.context import Context
    import yaml

    data = yaml.safe_load((repo_root / 'config' / 'estimator.yaml').read_text())
    data['/**']['ros__parameters'].update(gate=4.5, reorder_window_s=0.05)
    path = write_yaml(data, name='estimator.yaml')
    context = Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context)
    try:
        node = EstimatorNode(context=context)
        assert node.settings.gate == 4.5 and node.estimator.settings.gate == 4.5
        assert node.reorder.window_s == 0.05
        assert node.get_parameter('gate').value == 4.5
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_invalid_start_up_parameter_is_an_error_naming_it(ros_context):
    with pytest.raises(AerostateError, match=r'^parameter gate: .*out of range'):
        EstimatorNode(context=ros_context, parameter_overrides=[Parameter('gate', value=500.0)])
    with pytest.raises(AerostateError, match=r'margin_error'):
        EstimatorNode(context=ros_context, parameter_overrides=[
            Parameter('margin_error', value=0.6), Parameter('margin_warn', value=0.4)])
    # every problem at once
    with pytest.raises(AerostateError) as raised:
        EstimatorNode(context=ros_context, parameter_overrides=[
            Parameter('gate', value=0.1), Parameter('imu_timeout_s', value='fast'),
            Parameter('margin_error', value=0.9)])
    message = str(raised.value)
    assert '\n' not in message
    for name in ('gate', 'imu_timeout_s', 'margin_error'):
        assert f'{name}:' in message, message


# -- service --------------------------------------------------------------------

def core_pipeline(messages, reset_before=None):
    """Return what the node should compute, without ROS: records -> ReorderBuffer -> estimator."""
    settings = EstimatorSettings.default()
    estimator = FlowStateEstimator(load_model(resolve_config(settings.model_config)), settings)
    reorder = ReorderBuffer(settings.reorder_window_s, clock=records.ImuSample,
                            hold_s=settings.max_stamp_jump_s)
    convert = {records.TOPIC_AIR_DATA: air_data_from_msg,
               records.TOPIC_IMU: imu_from_msg}
    out = []
    for i, (topic, msg) in enumerate(messages):
        if i == reset_before:
            estimator.reset()
        for record in reorder.push(convert[topic](msg)):
            out.extend(estimator.process(record))
    return out


def test_reset_service_reinitialises_the_filter(harness):
    h = harness()
    before, after = stream(0.0, 0.5), stream(0.5, 0.3)
    h.send_all(before)
    assert h.node.estimator.health.initialized
    client = h.tester.create_client(Trigger, '/aerostate_estimator/reset')
    h.spin_until(client.service_is_ready, '~/reset service')
    response = _call(h, client.call_async(Trigger.Request()))
    assert response.success, response.message
    health = h.node.estimator.health
    assert health.resets == 1 and not health.initialized
    h.send_all(after)
    assert h.node.estimator.health.initialized
    # the same as the core reset at that point of the stream, and not as no reset
    expected = core_pipeline(before + after, reset_before=len(before))
    without_reset = core_pipeline(before + after)
    assert len(h.estimates) == len(expected)
    assert [e.t for e in h.estimates] == [e.t for e in expected]
    np.testing.assert_array_equal([e.state for e in h.estimates], [e.state for e in expected])
    assert not np.array_equal([e.state for e in h.estimates], [e.state for e in without_reset])


# -- frames ---------------------------------------------------------------------

def test_flu_and_frd_inputs_give_the_same_estimates_and_other_frames_are_dropped(harness):
    frd = harness(namespace='frd', name='tester_frd')
    flu = harness(namespace='flu', name='tester_flu')
    frd.send_all(stream(0.0, 0.4, records.FRAME_FRD))
    flu.send_all(stream(0.0, 0.4, records.FRAME_FLU))
    assert len(frd.estimates) > 50
    assert len(flu.estimates) == len(frd.estimates)
    for a, b in zip(frd.estimates, flu.estimates):
        assert a.t == b.t
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.coefficients, b.coefficients)
        np.testing.assert_array_equal(a.measured, b.measured)
    # the published messages are the estimates
    frd.spin_until(lambda: len(frd.coefficients) == len(frd.estimates), 'coefficients received')
    last = frd.coefficients[-1]
    assert last.header.frame_id == records.FRAME_FRD
    assert coefficients_from_msg(last).values.tolist() == \
        frd.estimates[-1].coefficients.tolist()

    flu.close()       # from here on /diagnostics comes from frd's node only
    count = len(frd.estimates)
    topic, msg = stream(0.4, 0.005)[-1]          # an IMU message
    msg.header.frame_id = 'imu_mount'      # no mounting parameter describes it
    frd.send(topic, msg)
    assert len(frd.estimates) == count
    imu_status = frd.statuses()['input imu']
    assert imu_status.level == DiagnosticStatus.WARN
    assert values(imu_status)['dropped_unknown_frame'] == '1'
    assert 'imu_mount' in imu_status.message


def test_online_time_constants_are_published_on_flow_state(harness):
    h = harness(Parameter('tau_online_std', value=0.3))
    h.send_all(stream(0.0, 0.2))
    h.spin_until(lambda: h.flow_states and len(h.flow_states) == len(h.estimates),
                 'flow states received')
    msg, estimate = h.flow_states[-1], h.estimates[-1]
    assert list(msg.name) == list(estimate.state_names) + ['tau1', 'tau2']
    n = len(estimate.state_names)
    assert list(msg.position[n:]) == list(estimate.time_constants.values())
    assert list(msg.effort[n:]) == list(estimate.time_constant_std.values())
    assert all(e > 0.0 for e in msg.effort[n:])


# -- time: sim time, staleness, reorder window ------------------------------------

def test_sim_time_and_stale_air_data_make_the_filter_predict_only(harness):
    h = harness(Parameter('use_sim_time', value=True))
    messages = stream(0.5, 0.4)
    for topic, msg in messages:               # /clock follows the data, 100 Hz
        t = stamp_to_seconds(msg.header.stamp)
        if round(t * 1000) % 10 == 0:
            h.set_clock(t)
        h.send(topic, msg)
    assert not h.estimates[-1].stale
    # air data stops; the IMU goes on past air_data_timeout_s (0.1 s)
    imu_only = [(topic, msg) for topic, msg in stream(0.9, 0.3) if topic == records.TOPIC_IMU]
    predict_only_before = h.node.estimator.health.predict_only.total
    for topic, msg in imu_only:
        h.set_clock(stamp_to_seconds(msg.header.stamp))
        h.send(topic, msg)
    assert h.estimates[-1].stale == ('air_data',)
    assert h.node.estimator.health.predict_only.total > predict_only_before
    # the diagnostics timer runs on /clock: it fired at 1 s of sim time
    statuses = h.wait_for_diagnostics(1.0)
    stamp = stamp_to_seconds(h.diagnostics[-1].header.stamp)
    assert 1.0 <= stamp < 1.2
    h.set_clock(2.0)
    statuses = h.wait_for_diagnostics(2.0)
    assert statuses['input air_data'].level == DiagnosticStatus.STALE
    assert 'no data for' in statuses['input air_data'].message
    assert statuses['input imu'].level == DiagnosticStatus.STALE   # 0.8 s without IMU by now
    assert statuses['filter'].level == DiagnosticStatus.STALE
    assert statuses['input air_data/dynamic_pressure'].level == DiagnosticStatus.OK  # optional


def test_reorder_window_sorts_late_inputs_and_drops_older_ones(harness):
    h = harness()                             # reorder_window_s 0.02 (packaged default)
    messages = stream(0.0, 0.3)
    imu = [i for i, (topic, _) in enumerate(messages) if topic == records.TOPIC_IMU]
    # swap two IMU samples 5 ms apart: the later one arrives first
    a, b = imu[30], imu[31]
    messages[a], messages[b] = messages[b], messages[a]
    h.send_all(messages)
    times = [e.t for e in h.estimates]
    assert times == sorted(times)
    assert len(times) < len(imu)              # the last 20 ms are still in the window
    assert h.node.reorder.dropped == 0
    # 50 ms old: beyond the window, dropped and counted
    late_topic, late_msg = stream(0.25, 0.005)[-1]
    h.send(late_topic, late_msg)
    assert h.node.reorder.dropped == 1
    h.node.finish()
    assert [e.t for e in h.estimates] == sorted(e.t for e in h.estimates)
    assert len(h.estimates) == len(imu)
    assert values(h.statuses()['filter'])['dropped_reorder_window'] == '1'


# -- the executable -----------------------------------------------------------------

def _run_module(*args, **kwargs):
    return subprocess.Popen(
        [sys.executable, '-c', 'import sys; from aerostate_ros.ros.estimator_node import main; '
                               'sys.exit(main())', *args],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        **kwargs)


def test_main_stops_cleanly_on_ctrl_c(ros_context):
    proc = _run_module()
    try:
        probe = rclpy.create_node('aerostate_probe', context=ros_context)
        client = probe.create_client(Trigger, '/aerostate_estimator/reset')
        assert client.wait_for_service(timeout_sec=30.0), 'the node did not come up'
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and 'Traceback' not in out, err


def test_main_reports_a_bad_parameter_in_one_line(repo_root, write_yaml):
    import yaml

    data = yaml.safe_load((repo_root / 'config' / 'estimator.yaml').read_text())
    data['/**']['ros__parameters']['imu_timeout_s'] = -1.0
    path = write_yaml(data, name='estimator.yaml')
    for args in (('-p', 'gate:=500.0'), ('--params-file', str(path))):
        proc = _run_module('--ros-args', *args)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 2, err
        lines = err.strip().splitlines()
        name = 'gate' if args[0] == '-p' else 'imu_timeout_s'
        assert len(lines) == 1 and lines[0].startswith(f'estimator: error: parameter {name}'), err
        assert 'Traceback' not in err


def test_main_help_lists_the_parameters():
    proc = _run_module('--help')
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert out.startswith('usage: estimator')
    for name, meta in EstimatorSettings.parameters():
        assert name in out and meta['description'] in out.replace('\n      ', ' ')
