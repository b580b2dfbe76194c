"""
Parameter files the ROS way: the packaged file under any namespace, unknown names refused.

Real rclpy contexts initialised with ``--params-file`` (as ``ros2 run ...
--ros-args --params-file`` does), values read back through a parameter
client over Fast DDS; the executable itself for the one-line refusal.
"""

import subprocess
import sys
import time

from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import EstimatorSettings
from aerostate_ros.ros.estimator_node import EstimatorNode, make_executor
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter_client import AsyncParameterClient
import yaml

pytestmark = pytest.mark.ros


@pytest.fixture
def packaged(repo_root) -> dict:
    return yaml.safe_load((repo_root / 'config' / 'estimator.yaml').read_text())


def _context(*args) -> Context:
    context = Context()
    rclpy.init(args=['--ros-args', *args], context=context)
    return context


def _read_back(context, node, names) -> dict:
    """Read ``names`` of ``node`` through a parameter client (another node, over DDS)."""
    executor = make_executor(context)
    reader = rclpy.create_node('params_reader', context=context)
    for n in (node, reader):
        executor.add_node(n)
    try:
        client = AsyncParameterClient(reader, node.get_fully_qualified_name())
        deadline = time.monotonic() + 30.0
        while not client.services_are_ready():
            assert time.monotonic() < deadline, 'parameter services'
            executor.spin_once(timeout_sec=0.05)
        future = client.get_parameters(list(names))
        while not future.done():
            assert time.monotonic() < deadline, 'parameter reply'
            executor.spin_once(timeout_sec=0.05)
        return dict(zip(names, future.result().values))
    finally:
        for n in (node, reader):
            executor.remove_node(n)
        reader.destroy_node()
        executor.shutdown()


def test_the_packaged_file_is_keyed_for_any_node_and_holds_every_setting(packaged):
    assert list(packaged) == ['/**']
    assert set(packaged['/**']['ros__parameters']) == set(EstimatorSettings.keys())


@pytest.mark.parametrize('namespace', ['/ac1', '/fleet/ac2'])
def test_a_namespaced_node_started_with_the_packaged_file_uses_its_values(
        packaged, write_yaml, namespace):
    """The packaged file's layout, values changed (the packaged ones are the defaults)."""
    parameters = packaged['/**']['ros__parameters']
    parameters.update(gate=4.0, reorder_window_s=0.05, fused_coefficients=['C_Z'])
    path = write_yaml(packaged, name='estimator.yaml')
    context = _context('--params-file', str(path), '-r', f'__ns:={namespace}')
    try:
        node = EstimatorNode(context=context)
        assert node.get_fully_qualified_name() == f'{namespace}/aerostate_estimator'
        values = _read_back(context, node, ['gate', 'reorder_window_s', 'fused_coefficients'])
        assert values['gate'].double_value == 4.0
        assert values['reorder_window_s'].double_value == 0.05
        assert list(values['fused_coefficients'].string_array_value) == ['C_Z']
        assert node.estimator.settings.gate == 4.0 and node.reorder.window_s == 0.05
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_the_same_file_is_read_by_replay_config(packaged, write_yaml):
    packaged['/**']['ros__parameters']['gate'] = 4.0
    settings = EstimatorSettings.from_yaml(write_yaml(packaged, name='estimator.yaml'))
    assert settings.gate == 4.0


def test_a_parameter_the_node_does_not_declare_is_refused_with_a_did_you_mean(write_yaml):
    path = write_yaml('/**:\n  ros__parameters:\n    gaet: 4.0\n    gate: 4.5\n',
                      name='typo.yaml')
    context = _context('--params-file', str(path))
    try:
        with pytest.raises(AerostateError) as raised:
            EstimatorNode(context=context)
    finally:
        rclpy.try_shutdown(context=context)
    assert str(raised.value) == ('parameter gaet: not a parameter of aerostate_estimator '
                                 '(did you mean gate?)')
    # a QoS policy rclpy does not let override (durability) is refused the same way
    context = _context('-p', 'qos_overrides./imu.subscription.durability:=transient_local',
                       '-p', 'hardwareid:=ac1')
    try:
        with pytest.raises(AerostateError) as raised:
            EstimatorNode(context=context)
    finally:
        rclpy.try_shutdown(context=context)
    message = str(raised.value)
    assert 'parameter qos_overrides./imu.subscription.durability: not a parameter' in message
    assert 'parameter hardwareid: not a parameter of aerostate_estimator (did you mean ' \
           'hardware_id?)' in message


def test_the_executable_refuses_an_undeclared_parameter_in_one_line(write_yaml):
    path = write_yaml('/**:\n  ros__parameters:\n    gaet: 4.0\n', name='typo.yaml')
    proc = subprocess.run(
        [sys.executable, '-c', 'import sys; from aerostate_ros.ros import estimator_main; '
                               'sys.exit(estimator_main())', '--ros-args', '--params-file',
         str(path)], capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines == ['estimator: error: parameter gaet: not a parameter of aerostate_estimator '
                     '(did you mean gate?)'], proc.stderr
