"""
Shared test set-up for aerostate_ros.

Runs before any test module is imported, so the ROS environment below is in
place before anything imports rclpy:

* ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST keeps DDS discovery on this machine;
* ROS_DOMAIN_ID is a per-session number in 1..100 (derived from the pid), so
  two test sessions on one machine do not see each other's nodes;
* ROS_LOG_DIR points at a per-session temporary directory, not ~/.ros/log;
* MPLBACKEND=Agg: plots render without a display.

Fixtures: ``repo_root``, ``out_dir``, ``write_yaml``, ``run_aerostate``,
``ros_context`` and ``harness`` (:class:`NodeHarness`: the estimator node and
a test node on one context, the one ROS test harness). Tests that use
``ros_context`` or ``harness`` are marked ``ros`` here; the markers are
registered in pytest.ini.
"""

import atexit
import os
from pathlib import Path
import re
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


# A test module that imports one of these (or something defined in one) starts nodes:
# rclpy's serialization alone, as the bag tests use it, does not.
NODE_MODULES = ('rclpy', 'rclpy.node', 'rclpy.context', 'aerostate_ros.ros.estimator_node',
                'aerostate_ros.replay.through_node')


def starts_nodes(module) -> bool:
    """Tell whether a test module imports rclpy's nodes or the estimator node at its top."""
    for value in vars(module).values():
        name = value.__name__ if isinstance(value, type(os)) else getattr(value, '__module__', '')
        if name in NODE_MODULES:
            return True
    return False


def pytest_collection_modifyitems(config, items):
    """
    Mark ``ros`` every test that can start DDS nodes, ``slow`` every CLI subprocess.

    ``ros``: those that get an rclpy context (``ros_context``, ``harness``) and
    those of a module that imports nodes (:func:`starts_nodes`), so that
    ``make test-fast`` (``-m 'not ros ...'``) starts none, whoever adds them.
    ``slow``: those that run the CLI as a subprocess (``run_aerostate``: 1-2 s
    of interpreter and import start-up each).
    """
    verdicts = {}
    for item in items:
        module = getattr(item, 'module', None)
        if module is not None and module not in verdicts:
            verdicts[module] = starts_nodes(module)
        fixtures = set(getattr(item, 'fixturenames', ()))
        if {'ros_context', 'harness'} & fixtures or verdicts.get(module):
            item.add_marker(pytest.mark.ros)
        if 'run_aerostate' in fixtures:
            item.add_marker(pytest.mark.slow)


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


# tqdm's status, "[elapsed<remaining, rate]" or "[elapsed, rate]", or synth's "N% [elapsed]": a
# progress bar's line, not an error line that quotes a '%' or a '|'
_TQDM_STATUS = re.compile(r'\[\d+:\d\d(:\d\d)?(<[\d:?]+)?, [^\]]*(/s|s/\w+|\?)[^\]]*\]'
                          r'|\d% \[\d+:\d\d(:\d\d)?\]$')


@pytest.fixture
def aerostate_cli(capsys):
    """
    Run the ``aerostate`` CLI in this process.

    ``aerostate_cli("replay", bag, ...)`` returns (exit status, stdout, stderr lines without
    progress bars).
    """
    from aerostate_ros import cli

    def run(*args):
        status = cli.main([str(a) for a in args])
        out, err = capsys.readouterr()
        return status, out, [line for line in err.splitlines()
                             if line.strip() and not _TQDM_STATUS.search(line)]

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


class NodeHarness:
    """
    An EstimatorNode and a test node sharing one rclpy context and executor.

    Inputs go in over DDS (:meth:`send`: published on the node's topics,
    waiting until the node has taken each) or straight into the node's raw
    subscription callbacks (:meth:`feed`: CDR bytes, as the middleware hands
    them over); outputs come back over DDS into :attr:`received` (per output
    topic, also as :attr:`coefficients`, :attr:`flow_states`,
    :attr:`diagnostics`), estimates into :attr:`estimates`. Waits are for
    matching and delivery counters, never fixed sleeps. ``topics=False``
    connects only ``/diagnostics`` (for tests that set the node's QoS
    themselves: a publisher or subscriber of the harness with other QoS would
    not match); ``executor``: an executor class instead of the node's own.
    """

    TIMEOUT_S = 30.0

    def __init__(self, context, parameters=(), namespace=None, name='aerostate_test',
                 executor=None, topics=True):
        from aerostate_ros import records
        from aerostate_ros.ros.estimator_node import (
            EstimatorNode,
            make_executor,
            OUTPUT_TOPICS,
            TOPIC_COEFFICIENTS,
            TOPIC_DIAGNOSTICS,
            TOPIC_FLOW_STATE,
        )
        from aerostate_ros.wire import messages
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import TwistWithCovarianceStamped
        import rclpy
        from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu

        self._messages, self._clock_type = messages, Clock
        self._topics = (TOPIC_COEFFICIENTS, TOPIC_FLOW_STATE, TOPIC_DIAGNOSTICS)
        self.context = context
        self.executor = make_executor(context) if executor is None else executor(context=context)
        self.estimates = []
        self.node = EstimatorNode(context=context, namespace=namespace,
                                  parameter_overrides=list(parameters),
                                  on_estimate=self.estimates.append)
        self.tester = rclpy.create_node(name, context=context, namespace=namespace)
        self.pubs = {} if not topics else {
            records.TOPIC_AIR_DATA: self.tester.create_publisher(
                TwistWithCovarianceStamped, records.TOPIC_AIR_DATA, qos_profile_sensor_data),
            records.TOPIC_IMU: self.tester.create_publisher(
                Imu, records.TOPIC_IMU, qos_profile_sensor_data),
        }
        self.clock_pub = self.tester.create_publisher(
            Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        output_types = dict(OUTPUT_TOPICS)      # every output of the node's contract
        if not topics:
            output_types = {TOPIC_DIAGNOSTICS: DiagnosticArray}
        self.received = {topic: [] for topic in output_types}
        deep = QoSProfile(depth=10_000)    # nothing lost between two spins
        self.subs = [self.tester.create_subscription(kind, topic, self.received[topic].append,
                                                     deep)
                     for topic, kind in output_types.items()]
        for node in (self.node, self.tester):
            self.executor.add_node(node)
        self.spin_until(lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values())
                        and all(s.get_publisher_count() > 0 for s in self.subs),
                        'inputs and outputs matched')
        prefix = len(self.node.get_namespace().rstrip('/')) + 1
        self.callbacks = {s.topic_name[prefix:]: s.callback for s in self.node.subscriptions}

    @property
    def coefficients(self) -> list:
        return self.received.get(self._topics[0], [])

    @property
    def flow_states(self) -> list:
        return self.received.get(self._topics[1], [])

    @property
    def diagnostics(self) -> list:
        return self.received[self._topics[2]]

    def spin_until(self, done, what, timeout_s=None):
        """Spin the executor until ``done()``; fail naming ``what`` after ``timeout_s``."""
        import time
        deadline = time.monotonic() + (self.TIMEOUT_S if timeout_s is None else timeout_s)
        while not done():
            assert time.monotonic() < deadline, f'timed out waiting for: {what}'
            self.executor.spin_once(timeout_sec=0.02)

    def send(self, topic, msg):
        """Publish one input and wait until the node has taken it."""
        monitor = self.node.inputs[topic]
        before = monitor.received
        self.pubs[topic].publish(msg)
        self.spin_until(lambda: monitor.received > before, f'{topic} delivered')

    def send_all(self, messages):
        for topic, msg in messages:
            self.send(topic, msg)

    def feed(self, messages):
        """Call the node's raw subscription callbacks with each message's CDR bytes."""
        from rclpy.serialization import serialize_message
        for i, (topic, msg) in enumerate(messages):
            self.callbacks[topic](serialize_message(msg))
            if i % 8 == 7:
                self.drain()
        self.drain()

    def drain(self):
        """Spin until every coefficient message the node published has been received."""
        from aerostate_ros.ros.estimator_node import (
            TOPIC_COEFFICIENTS,
            TOPIC_COEFFICIENTS_MEASURED,
        )
        published = self.node.published
        self.spin_until(lambda: all(len(self.received[t]) == published[t]
                                    for t in (TOPIC_COEFFICIENTS, TOPIC_COEFFICIENTS_MEASURED)),
                        'outputs')

    def set_clock(self, t):
        """Publish ``/clock`` at ``t`` seconds and wait until the node's clock has it."""
        msg = self._clock_type()
        msg.clock = self._messages.seconds_to_stamp(t)
        self.clock_pub.publish(msg)
        self.spin_until(lambda: self.node.get_clock().now().nanoseconds >= int(round(t * 1e9)),
                        f'/clock at {t} s')

    def wait_for_diagnostics(self, after_stamp_s):
        """Return the statuses of the first /diagnostics stamped at or after ``after_stamp_s``."""
        def latest_is_late_enough():
            return self.diagnostics and self._messages.stamp_to_seconds(
                self.diagnostics[-1].header.stamp) >= after_stamp_s
        self.spin_until(latest_is_late_enough, f'/diagnostics stamped at {after_stamp_s} s')
        return {s.name.split(': ', 1)[1]: s for s in self.diagnostics[-1].status}

    def statuses(self) -> dict:
        """Make the node publish /diagnostics now; return name (without prefix) -> status."""
        count = len(self.diagnostics)
        # a report of the 1 Hz timer published before this call may still be on its way:
        # only one stamped from now on is this call's
        since_ns = self.node.get_clock().now().nanoseconds
        self.node.publish_diagnostics()
        # /diagnostics is one topic for every node: the hardware id (by default the node's
        # fully qualified name) tells this one's reports apart
        own = self.node.hardware_id

        def reports():
            return [m for m in self.diagnostics[count:] if m.status[0].hardware_id == own
                    and m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                    >= since_ns]
        self.spin_until(reports, '/diagnostics')
        return {s.name.split(': ', 1)[1]: s for s in reports()[-1].status}

    def reports(self, name: str, since: int) -> list:
        """Return the status ``name`` of every /diagnostics received from index ``since`` on."""
        return [s for msg in self.diagnostics[since:] for s in msg.status
                if s.name.split(': ', 1)[1] == name]

    def close(self):
        """Destroy both nodes and the executor (again: nothing)."""
        if self.executor is None:
            return
        for node in (self.node, self.tester):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        self.executor = None


@pytest.fixture
def harness(ros_context):
    """Give a maker of :class:`NodeHarness` objects on a fresh context; closes them after."""
    made = []

    def make(*parameters, **kwargs):
        made.append(NodeHarness(ros_context, parameters, **kwargs))
        return made[-1]

    yield make
    for h in made:
        h.close()
