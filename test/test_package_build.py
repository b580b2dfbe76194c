"""
The package builds with colcon into the layout `ros2 run` expects.

One colcon build (module-scoped fixture) of a copy of this source tree in a
temporary workspace, then checks of the install tree:

* the executables are in install/aerostate_ros/lib/aerostate_ros/, which is
  where `ros2 run aerostate_ros <exe>` looks (ros2run resolves the package
  prefix through the ament index, then lists executable files in
  <prefix>/lib/<package>/);
* the ament index marker and package.xml are in share/;
* every Python module of the source package is installed;
* the installed `aerostate` runs from the install tree alone, in the
  environment that `source install/setup.bash` gives;
* the installed `estimator` answers --help, and starts (its ~/reset service
  appears on the graph) and stops on Ctrl-C without a traceback.
"""

import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PKG = 'aerostate_ros'

# Not copied into the workspace: venvs, outputs, VCS data, build products.
IGNORED = shutil.ignore_patterns(
    '.git', '.venv', '.venv_*', 'out', 'build', 'install', 'log',
    '__pycache__', '*.pyc', '.pytest_cache', '.hypothesis', '*.egg-info',
)

# colcon run with this interpreter explicitly (not through the .venv/bin/colcon
# script, whose shebang may name another venv). colcon then runs setup.py with
# the same interpreter (sys.executable), so installed scripts point at it.
COLCON = [
    sys.executable, '-c',
    "import sys; from colcon_core.command import main; sys.argv[0] = 'colcon'; sys.exit(main())",
]


def _source_version(repo_root):
    text = (repo_root / PKG / '__init__.py').read_text(encoding='utf-8')
    return re.search(r'^__version__\s*=\s*[\'"]([^\'"]+)[\'"]', text, re.M).group(1)


@pytest.fixture(scope='module')
def workspace(repo_root, tmp_path_factory):
    """Return a colcon workspace with this package built (isolated install layout)."""
    ws = tmp_path_factory.mktemp('colcon_ws')
    shutil.copytree(repo_root, ws / 'src' / PKG, ignore=IGNORED, symlinks=True)
    env = dict(os.environ)
    env['COLCON_HOME'] = str(ws / '.colcon')  # no user-level colcon defaults
    for var in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH'):
        env.pop(var, None)
    start = time.monotonic()
    proc = subprocess.run(
        COLCON + [
            '--log-base', str(ws / 'log'),
            'build',
            '--base-paths', str(ws / 'src'),
            '--build-base', str(ws / 'build'),
            '--install-base', str(ws / 'install'),
            '--event-handlers', 'console_cohesion+', 'desktop_notification-',
            'status-', 'terminal_title-',
        ],
        cwd=str(ws), env=env, stdin=subprocess.DEVNULL,
        capture_output=True, text=True, timeout=600,
    )
    elapsed = time.monotonic() - start
    assert proc.returncode == 0, (
        f'colcon build failed ({proc.returncode}) after {elapsed:.1f} s\n'
        f'--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}'
    )
    print(f'colcon build: {elapsed:.1f} s')
    return ws


@pytest.fixture(scope='module')
def prefix(workspace):
    """install/aerostate_ros, the package prefix."""
    return workspace / 'install' / PKG


@pytest.fixture(scope='module')
def site_packages(prefix):
    found = sorted(prefix.glob('lib/python3*/site-packages'))
    assert len(found) == 1, f'expected one site-packages under {prefix}/lib, found {found}'
    return found[0]


@pytest.fixture(scope='module')
def sourced_env(workspace, prefix, site_packages):
    """Return the environment after `source install/setup.bash` (run in bash, for real)."""
    proc = subprocess.run(
        ['bash', '-c', 'source "$1" && env -0', 'bash', str(workspace / 'install' / 'setup.bash')],
        cwd=str(workspace), stdin=subprocess.DEVNULL, capture_output=True, timeout=60,
    )
    assert proc.returncode == 0, proc.stderr.decode(errors='replace')
    env = dict(item.split('=', 1) for item in proc.stdout.decode().split('\0') if '=' in item)
    assert env['PYTHONPATH'].split(os.pathsep)[0] == str(site_packages)
    assert str(prefix) in env['AMENT_PREFIX_PATH'].split(os.pathsep)
    return env


@pytest.mark.parametrize('exe', ['aerostate', 'estimator'])
def test_executables_installed_where_ros2_run_looks(prefix, exe):
    path = prefix / 'lib' / PKG / exe
    installed = sorted(p.name for p in path.parent.glob('*'))
    assert path.is_file(), f'{path} missing; installed: {installed}'
    assert os.access(path, os.X_OK), f'{path} is not executable'
    # ros2 run executes the file itself, so its shebang must name a real
    # interpreter (colcon writes the one it built with).
    first_line = path.read_text(encoding='utf-8').splitlines()[0]
    assert first_line.startswith('#!/'), first_line
    interpreter = first_line[2:].split()[0]
    assert os.access(
        interpreter, os.X_OK), f'{exe}: shebang interpreter {interpreter} not executable'


def test_ros2_run_resolution_through_ament_index(prefix, sourced_env, tmp_path):
    """
    What `ros2 run aerostate_ros aerostate` does to find the file.

    ros2run: prefix = ament_index_python.get_package_prefix(pkg), then the
    executable files under <prefix>/lib/<pkg>/.
    """
    code = (
        'import os, sys\n'
        'from ament_index_python.packages import get_package_prefix\n'
        f'p = get_package_prefix({PKG!r})\n'
        f"base = os.path.join(p, 'lib', {PKG!r})\n"
        'print(p)\n'
        "print(' '.join(sorted(f for f in os.listdir(base)"
        ' if os.access(os.path.join(base, f), os.X_OK))))\n'
    )
    proc = subprocess.run(
        [sys.executable, '-c', code], cwd=str(tmp_path), env=sourced_env,
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    found_prefix, executables = proc.stdout.splitlines()
    assert Path(found_prefix) == prefix
    assert executables.split() == ['aerostate', 'estimator']


def test_ament_index_marker_and_share_files(prefix, repo_root):
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG).is_file()
    installed_xml = prefix / 'share' / PKG / 'package.xml'
    assert installed_xml.is_file()
    assert installed_xml.read_bytes() == (repo_root / 'package.xml').read_bytes()
    for patterns, dest in ((('config/*.yaml', 'config/*.json'), 'config'),
                           (('bags/*.mcap',), 'bags'), (('launch/*.launch.py',), 'launch')):
        expected = sorted(p.name for pattern in patterns for p in repo_root.glob(pattern))
        installed = sorted(p.name for p in (prefix / 'share' / PKG / dest).glob('*'))
        assert installed == expected, f'share/{PKG}/{dest}'
    assert (prefix / 'share' / PKG / 'config' / 'foxglove_layout.json').is_file()


def test_versions_agree(repo_root, site_packages):
    """package.xml, the installed metadata and __version__ carry one version."""
    version = _source_version(repo_root)
    xml = (repo_root / 'package.xml').read_text(encoding='utf-8')
    assert re.search(r'<version>([^<]+)</version>', xml).group(1) == version
    assert (site_packages / f'{PKG}-{version}-py{sys.version_info.major}.'
            f'{sys.version_info.minor}.egg-info').is_dir()


def test_every_source_module_is_installed(repo_root, site_packages):
    """find_packages() only finds directories with an __init__.py."""
    src = repo_root / PKG
    expected = sorted(str(p.relative_to(src)) for p in src.rglob('*.py')
                      if '__pycache__' not in p.parts)
    installed = sorted(str(p.relative_to(site_packages / PKG))
                       for p in (site_packages / PKG).rglob('*.py'))
    missing = sorted(set(expected) - set(installed))
    no_init = sorted({str(Path(m).parent) for m in missing
                      if not (src / Path(m).parent / '__init__.py').exists()})
    assert not missing, (
        f'not installed by colcon build: {missing}'
        + (f'; these directories lack an __init__.py: {no_init}' if no_init else '')
    )


def test_aircraft_definitions_are_package_data(repo_root, site_packages):
    src = repo_root / PKG
    expected = sorted(str(p.relative_to(src)) for p in (src / 'sim' / 'aircraft').rglob('*.xml'))
    installed = sorted(str(p.relative_to(site_packages / PKG))
                       for p in (site_packages / PKG / 'sim' / 'aircraft').rglob('*.xml'))
    assert installed == expected


def test_installed_aerostate_help(prefix, site_packages, sourced_env, tmp_path):
    """The installed console script runs from the install tree, not the source."""
    where = subprocess.run(
        [sys.executable, '-c', f'import {PKG}; print({PKG}.__file__)'],
        cwd=str(tmp_path), env=sourced_env, stdin=subprocess.DEVNULL,
        capture_output=True, text=True, timeout=60,
    )
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(site_packages)

    proc = subprocess.run(
        [str(prefix / 'lib' / PKG / 'aerostate'), '--help'],
        cwd=str(tmp_path), env=sourced_env, stdin=subprocess.DEVNULL,
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, f'stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}'
    assert proc.stdout.startswith('usage: aerostate'), proc.stdout


def test_installed_estimator_help(prefix, sourced_env, tmp_path):
    proc = subprocess.run(
        [str(prefix / 'lib' / PKG / 'estimator'), '--help'],
        cwd=str(tmp_path), env=sourced_env, stdin=subprocess.DEVNULL,
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, f'stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}'
    assert proc.stdout.startswith('usage: estimator'), proc.stdout
    assert 'reorder_window_s' in proc.stdout   # the parameter list, from the installed config


def test_installed_estimator_starts_and_stops_on_ctrl_c(prefix, sourced_env, tmp_path,
                                                        ros_context):
    import rclpy
    from std_srvs.srv import Trigger

    # A namespace of its own: another estimator on this domain (an earlier test's, still
    # shutting down) must not answer for this one.
    namespace = f'/build_test_{os.getpid()}'
    probe = rclpy.create_node('aerostate_build_probe', context=ros_context)
    client = probe.create_client(Trigger, f'{namespace}/aerostate_estimator/reset')
    status, up, out, err = _installed_estimator_interrupted(
        prefix, sourced_env, tmp_path, lambda _: client.wait_for_service(timeout_sec=60.0),
        '--ros-args', '-r', f'__ns:={namespace}')
    assert up, f'the installed estimator did not come up; stderr:\n{err}'
    assert status == 0, err
    assert 'Traceback' not in out + err, err


@pytest.mark.parametrize('delay_s', [0.0, 0.3, 0.6])
def test_installed_estimator_stopped_while_it_starts_exits_quietly(prefix, sourced_env,
                                                                   tmp_path, delay_s):
    """
    A Ctrl-C while rclpy, numpy and scipy load: exit status 0 and no traceback.

    Sent ``delay_s`` after the executable reported that its own code runs
    (``AEROSTATE_ANNOUNCE_START``: a line on stderr), never earlier, however
    loaded the machine: before that line the interpreter and the
    console-script wrapper run, whose Ctrl-C is Python's (the promise starts
    at the package's first line).
    """
    from aerostate_ros.ros import ANNOUNCE_START, STARTING_LINE

    env = dict(sourced_env, **{ANNOUNCE_START: '1'})
    started = []

    def wait_for_start(proc):
        started.append(proc.stderr.readline().strip())
        time.sleep(delay_s)

    status, _, out, err = _installed_estimator_interrupted(prefix, env, tmp_path,
                                                           wait_for_start)
    assert started == [STARTING_LINE], (started, err)
    assert status == 0 and 'Traceback' not in out + err, err


def _installed_estimator_interrupted(prefix, sourced_env, cwd, wait, *args):
    """
    Start the installed ``estimator ARGS``, send it Ctrl-C once ``wait(process)`` returned.

    Return (exit status, what wait() returned, stdout, stderr).
    """
    import signal

    # Ctrl-C as a terminal delivers it: a suite run as a background job (SIGINT ignored, which
    # children inherit) must not make the estimator ignore it too
    proc = subprocess.Popen([str(prefix / 'lib' / PKG / 'estimator'), *args], cwd=str(cwd),
                            env=sourced_env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        waited = wait(proc)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, waited, out, err


def test_benchmarks_and_tests_are_not_installed(site_packages):
    """benchmarks/ and test/ live in the repository only (setup.py excludes them)."""
    assert not (site_packages / 'benchmarks').exists()
    assert not (site_packages / 'test').exists()
