"""
Shared test set-up for aerostate_ros.

Runs before any test module is imported, so the ROS environment below is in
place before anything imports rclpy:

* ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST keeps DDS discovery on this machine;
* ROS_DOMAIN_ID is a per-session number in 1..100 (derived from the pid), so
  two test sessions on one machine do not see each other's nodes;
* ROS_LOG_DIR points at a per-session temporary directory, not ~/.ros/log;
* MPLBACKEND=Agg: plots render without a display.

Fixtures: ``repo_root``, ``out_dir``, ``write_yaml``, ``run_aerostate`` and
``ros_context``.
"""

import atexit
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile

import pytest

ROS_DOMAIN_ID = 1 + os.getpid() % 100

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(ROS_DOMAIN_ID)
os.environ['MPLBACKEND'] = 'Agg'
if 'ROS_LOG_DIR' not in os.environ:
    _ros_log_dir = tempfile.mkdtemp(prefix='aerostate_ros-test-roslog-')
    atexit.register(shutil.rmtree, _ros_log_dir, ignore_errors=True)
    os.environ['ROS_LOG_DIR'] = _ros_log_dir

REPO_ROOT = Path(__file__).resolve().parent.parent


def pytest_report_header(config):
    return (
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
    )


@pytest.fixture(scope='session')
def repo_root():
    """Return the repository root (the directory holding package.xml)."""
    return REPO_ROOT


@pytest.fixture
def out_dir(tmp_path):
    """Return an empty per-test output directory (tmp_path/out)."""
    path = tmp_path / 'out'
    path.mkdir()
    return path


@pytest.fixture
def write_yaml(tmp_path):
    """
    Write a mapping (or YAML text) to a file under tmp_path; return its Path.

    ``write_yaml({"a": 1})`` writes tmp_path/config.yaml;
    ``write_yaml(text, name="bad.yaml")`` writes the text verbatim.
    """
    import yaml

    def write(content, name='config.yaml'):
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, str):
            path.write_text(content, encoding='utf-8')
        else:
            path.write_text(yaml.safe_dump(content, sort_keys=False), encoding='utf-8')
        return path

    return write


@pytest.fixture
def run_aerostate(tmp_path):
    """
    Run the ``aerostate`` CLI in a subprocess of this venv's Python.

    ``run_aerostate("simulate", "cfg.yaml", cwd=...)`` returns the
    CompletedProcess (text output captured, no exception on non-zero exit).
    It runs ``python -m aerostate_ros.cli`` from this source tree; the cwd
    defaults to tmp_path.
    """

    def run(*args, cwd=None, timeout=300, env=None):
        full_env = dict(os.environ)
        full_env['PYTHONPATH'] = os.pathsep.join(
            [str(REPO_ROOT)] + [p for p in full_env.get('PYTHONPATH', '').split(os.pathsep) if p]
        )
        if env:
            full_env.update(env)
        return subprocess.run(
            [sys.executable, '-m', 'aerostate_ros.cli', *map(str, args)],
            cwd=str(cwd or tmp_path),
            env=full_env,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=timeout,
        )

    return run


@pytest.fixture
def ros_context():
    """
    Yield a fresh, initialised rclpy Context for one test; shut down afterwards.

    Destroy any node created on it before the test ends (or let the node
    fixture that uses it do so).
    """
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(args=[], context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
