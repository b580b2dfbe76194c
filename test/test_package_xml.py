"""package.xml declares every package the code imports, with the rosdep key that installs it."""

import ast
from pathlib import Path
import sys
import xml.etree.ElementTree as ET

REPO = Path(__file__).resolve().parent.parent

# Top-level module -> the rosdep key (ROS package or ros/rosdistro rosdep/python.yaml key)
# that installs it. mcap, zstandard and lz4 have no key of their own: mcap-ros2-support's pip
# package pulls in mcap, which pulls in zstandard and lz4. jsbsim, dask and distributed have no key
# (package.xml says so).
ROSDEP_KEY = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'matplotlib': 'python3-matplotlib',
    'yaml': 'python3-yaml',
    'tqdm': 'python3-tqdm',
    'filterpy': 'python3-filterpy-pip',
    'mcap': 'mcap-ros2-support',
    'mcap_ros2': 'mcap-ros2-support',
    'zstandard': 'mcap-ros2-support',
    'lz4': 'mcap-ros2-support',
    'rosbags': 'python3-rosbags-pip',
    'hypothesis': 'python3-hypothesis',
    'pytest': 'python3-pytest',
    'jsbsim': None,
    'dask': None,
    'distributed': None,
}
ROS_PACKAGES = {'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'rosidl_parser',
                'ament_index_python', 'sensor_msgs', 'geometry_msgs', 'std_msgs', 'std_srvs',
                'diagnostic_msgs', 'rosgraph_msgs', 'ament_flake8', 'ament_pep257', 'launch',
                'launch_ros'}
LOCAL = {'aerostate_ros', 'benchmarks', 'robustness_helpers', 'conftest'}
# Used at run time without an import: the bag schemas hold std_msgs/Header's .msg text,
# read from the installed share/std_msgs/msg/ (aerostate_ros.bag.msgdefs).
USED_WITHOUT_IMPORT = {'std_msgs'}


def _imports(root: Path) -> set:
    """Return the top-level modules imported by the .py files under ``root``."""
    found = set()
    for path in root.rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                found.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                found.add(node.module.split('.')[0])
    return found - set(sys.stdlib_module_names) - LOCAL - {'__future__'}


def _declared() -> dict:
    """Return dependency tag -> set of keys of package.xml."""
    tree = ET.parse(REPO / 'package.xml')
    out = {}
    for tag in ('exec_depend', 'test_depend', 'depend', 'build_depend'):
        out[tag] = {e.text.strip() for e in tree.getroot().iter(tag)}
    return out


def _key(module: str):
    if module in ROS_PACKAGES:
        return module
    assert module in ROSDEP_KEY, f'{module}: imported, but no rosdep key is known for it'
    return ROSDEP_KEY[module]


def test_every_import_of_the_package_is_an_exec_depend():
    exec_keys = _declared()['exec_depend'] | _declared()['depend']
    for module in sorted(_imports(REPO / 'aerostate_ros') | _imports(REPO / 'launch')):
        key = _key(module)
        if key is not None:
            assert key in exec_keys, f'{module} is imported by the package; add {key}'


def test_every_import_of_the_tests_is_declared():
    declared = _declared()
    keys = declared['exec_depend'] | declared['test_depend'] | declared['depend']
    for module in sorted(_imports(REPO / 'test')):
        key = _key(module)
        if key is not None:
            assert key in keys, f'{module} is imported by the tests; add {key}'


def test_every_declared_key_is_used_and_test_only_ones_are_test_depends():
    declared = _declared()
    package = {_key(m) for m in _imports(REPO / 'aerostate_ros') | _imports(REPO / 'launch')}
    package |= USED_WITHOUT_IMPORT
    tests = {_key(m) for m in _imports(REPO / 'test')}
    assert declared['exec_depend'] - package == set(), 'exec_depend the package never imports'
    assert declared['test_depend'] - tests == set(), 'test_depend the tests never import'
    assert declared['test_depend'] & package == set(), 'a test_depend the package imports'
    assert declared['build_depend'] == set() and declared['depend'] == set()
