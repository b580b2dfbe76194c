"""
launch/estimator.launch.py, checked without ROS 2 launch (not installable here).

The file is read with ``ast``: its launch arguments, their defaults, and the
one Node action with what it passes. The command line that Node stands for
(what launch_ros's Node action runs: the executable, ``-r __node:=`` and
``-r __ns:=``, each parameter file as ``--params-file``, a parameter
dictionary written to a file of its own keyed ``/**``) is then run with the
real ``estimator`` executable, and what the node got is read back through
its parameter services.
"""

import ast
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from aerostate_ros.estimation.settings import NODE_NAME
import pytest
import rclpy
from rclpy.parameter_client import AsyncParameterClient
import yaml

pytestmark = pytest.mark.ros    # imports rclpy; the last test starts the node

REPO = Path(__file__).resolve().parent.parent
LAUNCH = REPO / 'launch' / 'estimator.launch.py'


def _calls(tree, name):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, 'id', getattr(n.func, 'attr', None)) == name]


def _launch_configuration(node) -> str | None:
    if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'LaunchConfiguration':
        return node.args[0].value
    return None


def _evaluate(node, assignments, share_dir):
    """Evaluate a default value: constants, os.path.join, get_package_share_directory."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        return _evaluate(assignments[node.id], assignments, share_dir)
    if isinstance(node, ast.Call):
        func = ast.unparse(node.func)
        args = [_evaluate(a, assignments, share_dir) for a in node.args]
        if func == 'os.path.join':
            return os.path.join(*args)
        if func == 'get_package_share_directory':
            assert args == ['aerostate_ros']
            return str(share_dir)
    raise AssertionError(f'cannot evaluate {ast.unparse(node)}')


@pytest.fixture(scope='module')
def launch():
    tree = ast.parse(LAUNCH.read_text(encoding='utf-8'))
    [function] = [n for n in tree.body if isinstance(n, ast.FunctionDef)
                  and n.name == 'generate_launch_description']
    assignments = {t.id: n.value for n in ast.walk(function) if isinstance(n, ast.Assign)
                   for t in n.targets}
    arguments = {}
    for call in _calls(function, 'DeclareLaunchArgument'):
        kwargs = {k.arg: k.value for k in call.keywords}
        arguments[call.args[0].value] = (kwargs['default_value'], kwargs['description'].value)
    [node] = _calls(function, 'Node')
    return assignments, arguments, {k.arg: k.value for k in node.keywords}


def test_the_launch_file_declares_its_three_arguments_with_defaults(launch):
    assignments, arguments, _ = launch
    assert set(arguments) == {'params_file', 'namespace', 'use_sim_time'}
    assert all(description for _, description in arguments.values())
    # the packaged parameter file, where setup.py installs config/ (share/aerostate_ros/
    # config/; the source tree has the same layout)
    default = _evaluate(arguments['params_file'][0], assignments, REPO)
    assert Path(default) == REPO / 'config' / 'estimator.yaml' and Path(default).is_file()
    assert _evaluate(arguments['namespace'][0], assignments, REPO) == ''
    assert _evaluate(arguments['use_sim_time'][0], assignments, REPO) == 'false'


def test_the_node_action_runs_the_estimator_with_every_argument(launch):
    _, arguments, node = launch
    assert node['package'].value == 'aerostate_ros'
    assert node['name'].value == NODE_NAME
    # the executable is one of the package's console scripts (setup.cfg / setup.py)
    setup = (REPO / 'setup.py').read_text()
    assert f"'{node['executable'].value} = aerostate_ros" in setup \
        or f'"{node["executable"].value} = aerostate_ros' in setup
    assert _launch_configuration(node['namespace']) == 'namespace'
    params_file, overrides = node['parameters'].elts
    assert _launch_configuration(params_file) == 'params_file'
    given = zip(overrides.keys, overrides.values)
    assert {k.value: _launch_configuration(v) for k, v in given} == \
        {'use_sim_time': 'use_sim_time'}
    used = {_launch_configuration(n) for n in ast.walk(ast.Module(body=[
        ast.Expr(v) for v in node.values()], type_ignores=[]))} - {None}
    assert used == set(arguments)


def _command_line(executable, namespace, params_file, use_sim_time, tmp_path) -> list:
    """Return what launch_ros's Node action runs for these launch arguments."""
    overrides = tmp_path / 'launch_params.yaml'
    overrides.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'use_sim_time': yaml.safe_load(use_sim_time)}}}))
    return [executable, '--ros-args', '-r', f'__node:={NODE_NAME}', '-r', f'__ns:={namespace}',
            '--params-file', str(params_file), '--params-file', str(overrides)]


def test_the_command_line_the_launch_file_stands_for_starts_the_node_so(
        launch, tmp_path, ros_context):
    params = yaml.safe_load((REPO / 'config' / 'estimator.yaml').read_text())
    params['/**']['ros__parameters']['gate'] = 4.0
    params_file = tmp_path / 'my_estimator.yaml'
    params_file.write_text(yaml.safe_dump(params))
    namespace = f'/launch{os.getpid()}'
    executable = Path(sys.executable).with_name('estimator')
    assert executable.exists(), 'the estimator console script (pip install -e .)'
    proc = subprocess.Popen(_command_line(str(executable), namespace, params_file, 'true',
                                          tmp_path),
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    reader = rclpy.create_node('launch_reader', context=ros_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(reader)
    try:
        client = AsyncParameterClient(reader, f'{namespace}/{NODE_NAME}')
        deadline = time.monotonic() + 60.0
        while not client.services_are_ready():
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, 'the node did not come up'
            executor.spin_once(timeout_sec=0.1)
        future = client.get_parameters(['use_sim_time', 'gate'])
        while not future.done():
            assert time.monotonic() < deadline
            executor.spin_once(timeout_sec=0.1)
        use_sim_time, gate = future.result().values
        assert use_sim_time.bool_value is True and gate.double_value == 4.0
    finally:
        executor.remove_node(reader)
        executor.shutdown()
        reader.destroy_node()
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    assert proc.returncode == 0 and 'Traceback' not in err, err
