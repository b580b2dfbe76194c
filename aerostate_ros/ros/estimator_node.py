"""The ``estimator`` node: the flow-state estimator on live topics.

``ros2 run aerostate_ros estimator [--ros-args --params-file config/estimator.yaml]``

Subscribes (sensor-data QoS, REP-2003) to ``air_data``, ``imu`` and the
optional ``air_data/dynamic_pressure`` and ``control_surfaces``; converts
each message with :mod:`aerostate_ros.records` (``base_link`` FLU and
``base_link_frd`` FRD accepted, other frames dropped and counted); orders
them by header stamp in the core's reorder window; feeds them to
:class:`~aerostate_ros.estimation.FlowStateEstimator`; publishes each
estimate on ``aero/coefficients``, ``aero/coefficients_measured``
(``geometry_msgs/msg/WrenchStamped``, ``base_link_frd``) and
``aero/flow_state`` (``sensor_msgs/msg/JointState``: position = estimate,
velocity = rate, effort = 1σ), and ``/diagnostics`` once a second.
Service ``~/reset`` (``std_srvs/srv/Trigger``). Parameters: the fields of
:class:`~aerostate_ros.estimation.EstimatorSettings` (``estimator --help``
lists them).

Time is the header stamps of the inputs; staleness (input timeouts) is
judged on the node's clock, so ``use_sim_time`` with ``/clock`` works for
replays.
"""

from __future__ import annotations

import math
import sys
from collections import Counter

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistWithCovarianceStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import FluidPressure, Imu, JointState
from std_srvs.srv import Trigger

from aerostate_ros import records
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import FlowStateEstimator, ReorderBuffer, resolve_config
from aerostate_ros.model import load_model
from aerostate_ros.ros import diagnostics, parameters

NODE_NAME = "aerostate_estimator"

TOPIC_COEFFICIENTS = "aero/coefficients"
TOPIC_COEFFICIENTS_MEASURED = "aero/coefficients_measured"
TOPIC_FLOW_STATE = "aero/flow_state"
TOPIC_DIAGNOSTICS = "/diagnostics"

# topic -> (message class, records converter, frame-carrying vector topic, required)
INPUTS = {
    records.TOPIC_AIR_DATA: (TwistWithCovarianceStamped, records.air_data_from_msg, True, True),
    records.TOPIC_DYNAMIC_PRESSURE: (FluidPressure, records.dynamic_pressure_from_msg, False,
                                     False),
    records.TOPIC_IMU: (Imu, records.imu_from_msg, True, True),
    records.TOPIC_CONTROLS: (JointState, records.controls_from_msg, False, False),
}
INPUT_TOPICS = tuple(INPUTS)
OUTPUT_TOPICS = {
    TOPIC_COEFFICIENTS: WrenchStamped,
    TOPIC_COEFFICIENTS_MEASURED: WrenchStamped,
    TOPIC_FLOW_STATE: JointState,
    TOPIC_DIAGNOSTICS: DiagnosticArray,
}
DIAGNOSTICS_PERIOD_S = 1.0   # diagnostic_updater's default period
USAGE = (
    f"ROS 2 node {NODE_NAME}: estimates the Goman-Khrabrov flow state from air_data and imu "
    "(and, if published, air_data/dynamic_pressure and control_surfaces); publishes "
    "aero/coefficients, aero/coefficients_measured, aero/flow_state and /diagnostics; "
    "service ~/reset. ROS arguments go after --ros-args, e.g. "
    "estimator --ros-args --params-file config/estimator.yaml -p use_sim_time:=true")


def make_executor(context=None):
    """The executor the node runs in (also for in-process replays).

    rclpy's experimental EventsExecutor (C++, shipped with Jazzy's rclpy)
    rather than the SingleThreadedExecutor: it relays messages several times
    faster, which the replay speed and the latency target need (the
    ``node_vs_relay`` benchmark prints both executors' relay rates).
    """
    from rclpy.experimental import EventsExecutor
    # EventsExecutor() calls faulthandler.enable(), which needs a stderr with a
    # file descriptor; a captured one (Jupyter, pytest's capsys) has none.
    stderr = sys.stderr
    try:
        stderr.fileno()
    except (AttributeError, OSError, ValueError):
        sys.stderr = sys.__stderr__
    try:
        return EventsExecutor(context=context)
    finally:
        sys.stderr = stderr


class EstimatorNode(Node):
    """rclpy node around :class:`~aerostate_ros.estimation.FlowStateEstimator`.

    ``on_estimate``, if given, is called with each published
    :class:`~aerostate_ros.estimation.Estimate`, and ``keep_history`` keeps
    the filter run for the RTS smoother: the in-process replay uses both for
    its CSV (a node in flight needs neither).
    """

    def __init__(self, *, context=None, namespace=None, parameter_overrides=None,
                 on_estimate=None, keep_history=False):
        super().__init__(NODE_NAME, context=context, namespace=namespace,
                         parameter_overrides=parameter_overrides)
        self.settings = parameters.declare_settings(self)
        model = load_model(resolve_config(self.settings.model_config))
        self.estimator = FlowStateEstimator(model, self.settings, keep_history=keep_history)
        self.reorder = ReorderBuffer(self.settings.reorder_window_s)
        self._on_estimate = on_estimate
        self.published = Counter()
        self._last_estimate = None
        self._last_estimate_s = None   # node clock
        self._reporter = diagnostics.EstimatorReporter(self.get_name())

        self.inputs = {
            topic: diagnostics.InputMonitor(topic, parameters.timeout_s(self.settings, topic),
                                            required)
            for topic, (_, _, _, required) in INPUTS.items()
        }
        for topic, (msg_class, convert, has_frame, _) in INPUTS.items():
            self.create_subscription(msg_class, topic, self._receiver(topic, convert, has_frame),
                                     qos_profile_sensor_data)
        self._pubs = {topic: self.create_publisher(cls, topic, 10)
                      for topic, cls in OUTPUT_TOPICS.items()}
        # One message per estimate topic, filled anew for each estimate: publish()
        # serializes before it returns, and constructing a message (its nested
        # Header, Vector3s, ...) costs several times more than filling it.
        self._out_msgs = {topic: OUTPUT_TOPICS[topic]()
                          for topic in (TOPIC_COEFFICIENTS, TOPIC_COEFFICIENTS_MEASURED,
                                        TOPIC_FLOW_STATE)}
        self.create_service(Trigger, "~/reset", self._reset)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"estimating {', '.join(model.state_names)} of {model.name} "
            f"({self.settings.filter}); inputs {', '.join(INPUT_TOPICS)}")

    # -- inputs ---------------------------------------------------------
    def clock_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _receiver(self, topic, convert, has_frame):
        monitor = self.inputs[topic]

        def receive(msg):
            monitor.arrived(self.clock_ns() * 1e-9)
            if has_frame and msg.header.frame_id not in records.FRAMES:
                monitor.drop_frame(msg.header.frame_id)
                return
            try:
                record = convert(msg)
            except AerostateError as exc:
                monitor.drop_invalid(str(exc))
                return
            for ready in self.reorder.push(record):
                self._process(ready)
        return receive

    def finish(self) -> None:
        """End of the input stream: process what the reorder window still holds."""
        for ready in self.reorder.flush():
            self._process(ready)

    def _process(self, record) -> None:
        for estimate in self.estimator.process(record):
            self._publish(estimate)

    # -- outputs --------------------------------------------------------
    def _publish(self, estimate) -> None:
        t, out = estimate.t, self._out_msgs
        self._send(TOPIC_COEFFICIENTS, records.coefficients_to_msg(
            records.Coefficients(t, estimate.coefficients), out[TOPIC_COEFFICIENTS]))
        self._send(TOPIC_COEFFICIENTS_MEASURED, records.coefficients_to_msg(
            records.Coefficients(t, estimate.measured), out[TOPIC_COEFFICIENTS_MEASURED]))
        self._send(TOPIC_FLOW_STATE, records.flow_state_to_msg(
            records.FlowStateTruth(t, estimate.state_names, estimate.state, estimate.state_rate),
            stddev=estimate.state_std, msg=out[TOPIC_FLOW_STATE]))
        self._last_estimate = estimate
        self._last_estimate_s = self.clock_ns() * 1e-9
        if self._on_estimate is not None:
            self._on_estimate(estimate)

    def _send(self, topic, msg) -> None:
        self._pubs[topic].publish(msg)
        self.published[topic] += 1

    def publish_diagnostics(self) -> None:
        now = self.get_clock().now()
        now_s = now.nanoseconds * 1e-9
        age = math.inf if self._last_estimate_s is None else now_s - self._last_estimate_s
        msg = DiagnosticArray()
        msg.header.stamp = now.to_msg()
        msg.status = [monitor.report(self.get_name(), now_s) for monitor in self.inputs.values()]
        msg.status += self._reporter.report(self.estimator.health, self._last_estimate, age,
                                            self.settings, self.reorder.dropped)
        self._send(TOPIC_DIAGNOSTICS, msg)

    def dropped_counts(self) -> dict:
        """topic -> {reason: count} of the inputs the node did not use."""
        counts = {topic: {"unknown_frame": m.dropped_frame, "invalid": m.dropped_invalid}
                  for topic, m in self.inputs.items()}
        counts["reorder_window"] = {"too_old": self.reorder.dropped}
        return counts

    # -- service and parameters ----------------------------------------------
    def _reset(self, request, response):
        self.estimator.reset()
        self._last_estimate = self._last_estimate_s = None
        self._reporter.reset()
        response.success = True
        response.message = "estimator reset; it re-initialises from the next valid data"
        self.get_logger().info(response.message)
        return response

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: parameters.plain(p.value) for p in params
                   if p.name in parameters.SETTINGS_KEYS}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            self.estimator.update_settings(**changes)
        except AerostateError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.settings = self.estimator.settings
        for topic, monitor in self.inputs.items():
            monitor.timeout_s = parameters.timeout_s(self.settings, topic)
        return SetParametersResult(successful=True)


def main(args=None):
    """``estimator``: run the node until Ctrl-C (demo_nodes_py style)."""
    argv = sys.argv if args is None else args
    parser = parameters.argument_parser("estimator", USAGE)
    parser.parse_args(remove_ros_args(argv)[1:])   # --help, and nothing else, outside --ros-args
    try:
        rclpy.init(args=argv)
    except Exception as exc:   # rcl rejects malformed --ros-args with RCLError
        print(f"estimator: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    try:
        node = EstimatorNode()
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok():
            # EventsExecutor.spin() would block Ctrl-C in C++; returning to Python
            # every 0.1 s lets the KeyboardInterrupt through.
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except AerostateError as exc:
        print(f"estimator: error: {exc}", file=sys.stderr)
        return 2
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
