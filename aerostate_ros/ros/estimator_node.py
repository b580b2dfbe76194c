"""
The ``estimator`` node: the flow-state estimator on live topics.

``ros2 run aerostate_ros estimator [--params FILE] [--ros-args --params-file FILE ...]``

Subscribes (sensor-data QoS, REP-2003) to ``air_data``, ``imu`` and the
optional ``air_data/dynamic_pressure`` and ``control_surfaces``; passes
each message through the core's
:class:`~aerostate_ros.estimation.validation.InputPipeline`, as
``aerostate replay --direct`` does: conversion with
:mod:`aerostate_ros.wire.cdr` (``base_link`` FLU and ``base_link_frd`` FRD
accepted), validation (every rejection counted by reason), the reorder
window by header stamp, the
:class:`~aerostate_ros.estimation.FlowStateEstimator`; publishes each
estimate on ``aero/coefficients``, ``aero/coefficients_measured``,
``aero/coefficients_quasi_steady`` (``geometry_msgs/msg/WrenchStamped``,
``base_link_frd``), ``aero/flow_state`` (``sensor_msgs/msg/JointState``:
position = estimate, velocity = rate, effort = 1σ; with ``tau_online_std`` >
0 also ``tau1`` and ``tau2`` in c/V, velocity 0), ``aero/air_data``
(JointState, :data:`AIR_DATA_NAMES`: position = estimate, effort = 1σ) and
``aero/flags`` (JointState, :func:`flag_names`: position 1 where the flag
holds, else 0), and ``/diagnostics`` once a second (the field mapping of
every output: ``doc/node.md``).
Service ``~/reset`` (``std_srvs/srv/Trigger``). Parameters: the fields of
:class:`~aerostate_ros.estimation.EstimatorSettings` (``estimator --help``
lists them).

Every callback is made through one wrapper that contains its failures: a
message that does not decode is dropped as ``undecodable``, any other
exception is counted (``callback_error``), logged, and the estimator
restarts; nothing a message holds ends the node.

Time is the header stamps of the inputs; staleness (input timeouts) is
judged on the node's clock, so ``use_sim_time`` with ``/clock`` works for
replays.
"""

from __future__ import annotations

from collections import Counter
import copy
import difflib
import gc
import math
import sys

from aerostate_ros import inputs, records
from aerostate_ros.bag import message_class
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import FlowStateEstimator, resolve_config
from aerostate_ros.estimation.kinematics import AIR_DATA_NAMES as GATED_AIR_DATA
from aerostate_ros.estimation.settings import NODE_NAME
from aerostate_ros.estimation.validation import InputPipeline
from aerostate_ros.model import load_model
from aerostate_ros.ros import diagnostics, parameters
from aerostate_ros.wire.cdr import coefficients_to_cdr, flow_state_to_cdr, stamp_bytes, with_stamp
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

TOPIC_COEFFICIENTS = 'aero/coefficients'
TOPIC_COEFFICIENTS_MEASURED = 'aero/coefficients_measured'
TOPIC_COEFFICIENTS_QUASI_STEADY = 'aero/coefficients_quasi_steady'
TOPIC_FLOW_STATE = 'aero/flow_state'
TOPIC_AIR_DATA_ESTIMATE = 'aero/air_data'
TOPIC_FLAGS = 'aero/flags'
TOPIC_DIAGNOSTICS = '/diagnostics'

# aero/air_data: published name -> the Estimate attribute (and air_data_std key) it carries
AIR_DATA_FIELDS = {'alpha': 'alpha', 'beta': 'beta', 'airspeed': 'airspeed',
                   'dynamic_pressure': 'qbar', 'alpha_dot': 'alpha_dot', 'beta_dot': 'beta_dot'}
AIR_DATA_NAMES = tuple(AIR_DATA_FIELDS)
# aero/flags, in this order: the estimate's flags, an input gone stale (the IMU drives the
# output: without it there is none), a gated air-data quantity rejected; these names and
# places are the same for every node. Then each fused coefficient rejected (flag_names).
ESTIMATE_FLAGS = ('predict_only', 'low_dynamic_pressure', 'alpha_clamped', 'beta_clamped',
                  'shift_accepted', 'diverged')
FIXED_FLAG_NAMES = (ESTIMATE_FLAGS
                    + tuple(f'stale_{entry.name}' for entry in inputs.INPUTS
                            if entry.name != 'imu')
                    + tuple(f'rejected_{name}' for name in GATED_AIR_DATA))

# default topic -> (message class, required), for tools that publish the inputs
INPUTS = {entry.default_topic: (message_class(entry.type_name), entry.required)
          for entry in inputs.INPUTS}
INPUT_TOPICS = tuple(INPUTS)
OUTPUT_TOPICS = {
    TOPIC_COEFFICIENTS: WrenchStamped,
    TOPIC_COEFFICIENTS_MEASURED: WrenchStamped,
    TOPIC_COEFFICIENTS_QUASI_STEADY: WrenchStamped,
    TOPIC_FLOW_STATE: JointState,
    TOPIC_AIR_DATA_ESTIMATE: JointState,
    TOPIC_FLAGS: JointState,
    TOPIC_DIAGNOSTICS: DiagnosticArray,
}
DIAGNOSTICS_PERIOD_S = 1.0   # diagnostic_updater's default period
# The outputs carry the header stamp of the IMU message they are the estimate of, its bytes as
# received: the estimator's time, a float of seconds, resolves only ~0.24 µs at today's seconds
# since the Unix epoch (1.7e9), so a stamp made from it would miss the IMU's by up to that.
MAX_PENDING_STAMPS = 1000    # IMU stamps kept for estimates still in the reorder window
# REP-2003: sensor data are subscribed with the sensor-data profile (best effort, keep last
# 5); the outputs go out with the system default (reliable, keep last 10). Both can be
# changed at start-up with the qos_overrides.<topic>.<subscription|publisher>.<policy>
# parameters (rclpy's QoS overriding options: history, depth, reliability).
INPUT_QOS = qos_profile_sensor_data
OUTPUT_QOS = QoSProfile(depth=10)
# Requests wait in the service's queue while the node handles inputs: deep enough that a
# storm of calls is answered, each one, rather than dropped by the middleware.
SERVICE_QOS = QoSProfile(depth=1000)


def measured_for_publication(estimate) -> np.ndarray:
    """
    Return what ``aero/coefficients_measured`` carries: the measured coefficients.

    Where one is not measured (C_X, which needs thrust; the moments until the angular-acceleration
    fit has filled; all six while predicting only) it carries the model's value from
    ``aero/coefficients``. Every field stays finite and measured − model is 0 where nothing was
    measured; which ones were measured is on /diagnostics (``filter``: ``measured``).
    """
    measured = estimate.measured
    return np.where(np.isnan(measured), estimate.coefficients, measured)


def flag_names(settings) -> tuple:
    """Return the names of ``aero/flags``: :data:`FIXED_FLAG_NAMES`, then each fused one's."""
    return FIXED_FLAG_NAMES + tuple(f'rejected_{c}' for c in settings.fused_coefficients)


def flag_values(estimate, names) -> list:
    """Return 1.0 for each of ``names`` (:func:`flag_names`) holding for ``estimate``, else 0."""
    on = set(estimate.flags)
    on.update(f'stale_{name}' for name in estimate.stale)
    on.update(f'rejected_{name}' for name, rejected in estimate.rejected.items() if rejected)
    return [1.0 if name in on else 0.0 for name in names]


def make_executor(context=None):
    """
    Return the executor the node runs in (also for in-process replays).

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
    """
    rclpy node around :class:`~aerostate_ros.estimation.FlowStateEstimator`.

    ``on_estimate``, if given, is called with each published
    :class:`~aerostate_ros.estimation.Estimate`, and ``keep_history`` records
    the filter's inputs for the smoother: the in-process replay uses both for
    its CSV (a node in flight needs neither).
    """

    def __init__(self, *, context=None, namespace=None, parameter_overrides=None,
                 on_estimate=None, keep_history=False):
        super().__init__(NODE_NAME, context=context, namespace=namespace,
                         parameter_overrides=parameter_overrides)
        declared, problems = [], []
        for declare in (parameters.declare_settings, parameters.declare_node_parameters):
            try:
                declared.append(declare(self))
            except AerostateError as exc:
                problems.append(str(exc))
        if problems:
            raise AerostateError('; '.join(problems))
        self.settings, options = declared
        model = load_model(resolve_config(self.settings.model_config))
        self.estimator = FlowStateEstimator(model, self.settings, keep_history=keep_history)
        self.pipeline = InputPipeline(self.estimator, self.settings)
        self.reorder = self.pipeline.reorder
        self._on_estimate = on_estimate
        self.published = Counter()
        self.withheld = 0              # estimates with a non-finite value, not published
        self._previous_flags = ()
        self._flag_names = flag_names(self.settings)
        # IMU stamp (float s) -> its header stamp bytes, until the estimate of it is published
        self._imu_stamps = {}
        self._last_estimate = None
        self._last_estimate_s = None   # node clock
        self._arrival_s = None         # node clock at the input being handled
        self.hardware_id = options['hardware_id'] or self.get_fully_qualified_name()
        self._reporter = diagnostics.EstimatorReporter(self.get_name(), self.hardware_id)

        rejections = self.pipeline.validator.rejections
        # topic -> input of the registry (its topic in the settings; ROS remapping applies)
        self._entries = {entry.topic(self.settings): entry for entry in inputs.INPUTS}
        self.inputs = {
            topic: diagnostics.InputMonitor(topic, entry.timeout_s(self.settings),
                                            entry.required, rejections[entry.name],
                                            max_gap_s=self.settings.max_stamp_jump_s)
            for topic, entry in self._entries.items()
        }
        self._apply_node_parameters(options)
        self._node_clock = self.get_clock()   # looked up once: clock_ns() runs per message
        # Inputs taken as their CDR bytes and read straight into records, estimates published
        # as CDR bytes (wire.cdr's *_from_cdr / *_to_cdr): rclpy's conversion between CDR and
        # Python message objects (a nested object per Header, Time, Vector3, ...) costs more
        # per message than the estimator's own work on it.
        self.callback_errors = Counter()   # callback -> exceptions contained
        overridable = QoSOverridingOptions.with_default_policies
        self._subscribed = {}       # input name -> its topic as ROS resolved (and remapped) it
        for topic, entry in self._entries.items():
            subscription = self.create_subscription(
                message_class(entry.type_name), topic, self._contained(
                    self._receiver(topic), topic, on_error=self._input_failed(topic)),
                copy.copy(INPUT_QOS), raw=True, qos_overriding_options=overridable())
            self._subscribed[entry.name] = subscription.topic_name
        # (copies: rclpy applies the overrides to the profile it is given)
        self._pubs = {topic: self.create_publisher(cls, topic, copy.copy(OUTPUT_QOS),
                                                   qos_overriding_options=overridable())
                      for topic, cls in OUTPUT_TOPICS.items()}
        self._reset_pending = False    # reset, and no input taken since
        self.create_service(Trigger, '~/reset', self._contained(
            self._reset, 'reset', on_error=self._reset_failed), qos_profile=SERVICE_QOS)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._contained(
            self.publish_diagnostics, 'diagnostics'))
        self._refuse_undeclared()
        self.add_on_set_parameters_callback(self._contained(
            self._on_set_parameters, 'parameters', on_error=self._parameters_failed))
        self.get_logger().info(
            f"estimating {', '.join(model.state_names)} of {model.name} "
            f"({self.settings.filter}); inputs {', '.join(self._entries)}")

    def _refuse_undeclared(self) -> None:
        """
        Refuse a parameter given to the node (file, ``-p``) that it does not declare.

        rclpy keeps such a value aside, unused, so a misspelt name would
        otherwise start the node on the default; one AerostateError names
        each, with the closest declared name.
        """
        declared = list(self._parameters)
        # rclpy's own record of the values given for this node (no public accessor)
        unknown = [name for name in self._parameter_overrides if name not in self._parameters]
        if unknown:
            problems = []
            for name in unknown:
                close = difflib.get_close_matches(name, declared, n=1)
                hint = f' (did you mean {close[0]}?)' if close else ''
                problems.append(f'parameter {name}: not a parameter of {self.get_name()}{hint}')
            raise AerostateError('; '.join(problems))

    # -- containment ----------------------------------------------------
    def _contained(self, callback, name: str, on_error=None):
        """
        Wrap ``callback`` so that its failures are contained.

        The one way every callback of the node is made: an exception (a
        defect, or data nothing else caught) is counted in
        :attr:`callback_errors` under ``name``, logged with its type, and
        answered by ``on_error(exception, *args)`` (its value returned); it
        never reaches the executor, which would end the node.
        """
        def run(*args):
            try:
                return callback(*args)
            except Exception as exc:
                self.callback_errors[name] += 1
                self.get_logger().error(
                    f"{name}: {type(exc).__name__}: {' '.join(str(exc).split())[:200]}",
                    throttle_duration_sec=1.0)
                return None if on_error is None else on_error(exc, *args)
        return run

    def _input_failed(self, topic):
        """
        Make the answer to a failed callback of ``topic``.

        The message is dropped (``callback_error``) and the estimator, whose
        state the failure may have left half-updated, starts again.
        """
        rejections = self.inputs[topic].rejections

        def failed(exc, data):
            rejections.add('callback_error', f'{topic}: {type(exc).__name__} while handling '
                                             f'a message of {len(data)} bytes')
            self.pipeline.reorder.clear()
            self.estimator.reset()
        return failed

    @staticmethod
    def _reset_failed(exc, request, response):
        response.success = False
        response.message = f'reset failed: {type(exc).__name__}'
        return response

    @staticmethod
    def _parameters_failed(exc, params):
        return SetParametersResult(successful=False,
                                   reason=f'refused: {type(exc).__name__} while applying them')

    # -- inputs ---------------------------------------------------------
    def clock_ns(self) -> int:
        return self._node_clock.now().nanoseconds

    def _receiver(self, topic):
        monitor = self.inputs[topic]
        entry = self._entries[topic]
        msg_class = message_class(entry.type_name)
        convert, push = self.pipeline.validator.convert_cdr, self.pipeline.push

        def deserialize(data: bytes):        # another encoding: rclpy reads it
            return deserialize_message(data, msg_class)

        drives_output = entry.name == 'imu'
        stamps = self._imu_stamps

        def receive(data: bytes):
            self._arrival_s = self.clock_ns() * 1e-9
            monitor.arrived(self._arrival_s)
            record = convert(entry, data, deserialize)
            if record is not None:
                monitor.stamped(record.t)
                self._reset_pending = False
                if drives_output:
                    stamp = stamp_bytes(data)
                    if stamp is not None:
                        stamps[record.t] = stamp
                for estimate in push(record):
                    self._publish(estimate)
        return receive

    def finish(self) -> None:
        """End of the input stream: process what the reorder window still holds."""
        self._arrival_s = self.clock_ns() * 1e-9
        for estimate in self.pipeline.finish():
            self._publish(estimate)

    # -- outputs --------------------------------------------------------
    def _publish(self, estimate) -> None:
        measured = measured_for_publication(estimate)
        if not np.isfinite(np.concatenate((
                estimate.coefficients, measured, estimate.quasi_steady, estimate.state,
                estimate.state_rate, estimate.state_std,
                [getattr(estimate, a) for a in AIR_DATA_FIELDS.values()],
                list(estimate.air_data_std.values())))).all():
            self.withheld += 1          # the core's guarantees failed: never publish it
            self.get_logger().error(f'estimate at {estimate.t:.6f} s has a non-finite value; '
                                    f'not published', throttle_duration_sec=1.0)
            return
        if estimate.flags or self._previous_flags:
            self._log_flags(estimate.flags)
        t = estimate.t
        stamp = self._imu_stamps.pop(t, None)
        if len(self._imu_stamps) > MAX_PENDING_STAMPS:     # samples the pipeline dropped
            self._imu_stamps = {k: v for k, v in self._imu_stamps.items() if k > t}
        self._send(TOPIC_COEFFICIENTS, coefficients_to_cdr(
            records.Coefficients(t, estimate.coefficients)), stamp)
        self._send(TOPIC_COEFFICIENTS_MEASURED, coefficients_to_cdr(
            records.Coefficients(t, measured)), stamp)
        names, state = estimate.state_names, estimate.state
        rate, std = estimate.state_rate, estimate.state_std
        if estimate.time_constants:        # tau_online_std > 0: tau1, tau2 after the states
            tau = estimate.time_constants
            names += tuple(tau)
            state = np.concatenate((state, list(tau.values())))
            rate = np.concatenate((rate, np.zeros(len(tau))))
            std = np.concatenate((std, list(estimate.time_constant_std.values())))
        self._send(TOPIC_FLOW_STATE, flow_state_to_cdr(
            records.FlowStateTruth(t, names, state, rate), stddev=std), stamp)
        self._send(TOPIC_COEFFICIENTS_QUASI_STEADY, coefficients_to_cdr(
            records.Coefficients(t, estimate.quasi_steady)), stamp)
        sigma = estimate.air_data_std
        self._send(TOPIC_AIR_DATA_ESTIMATE, flow_state_to_cdr(records.FlowStateTruth(
            t, AIR_DATA_NAMES, [getattr(estimate, a) for a in AIR_DATA_FIELDS.values()], ()),
            stddev=[sigma[a] for a in AIR_DATA_FIELDS.values()]), stamp)
        self._send(TOPIC_FLAGS, flow_state_to_cdr(records.FlowStateTruth(
            t, self._flag_names, flag_values(estimate, self._flag_names), ())), stamp)
        self._last_estimate = estimate
        self._last_estimate_s = self._arrival_s   # published in the callback of that arrival
        if self._on_estimate is not None:
            self._on_estimate(estimate)

    def _log_flags(self, flags) -> None:
        """
        Log a divergence, an accepted shift, and the start of a low q̄ or of α, β out of range.

        A log line for each, when a low dynamic pressure or α or β beyond the model's range begins.
        """
        log = self.get_logger()
        if 'diverged' in flags:
            log.error(f'filter diverged {self.estimator.health.last_divergence}; restarted')
        if 'shift_accepted' in flags:
            log.warning(f'a measurement rejected for {self.settings.rejection_timeout_s:g} s '
                        f'was accepted as a sustained shift')
        onsets = {'low_dynamic_pressure': f'dynamic pressure below '
                                          f'{self.settings.min_dynamic_pressure_pa:g} Pa: '
                                          f'predicting only',
                  'alpha_clamped': "alpha outside the model's tables: clamped",
                  'beta_clamped': f'beta beyond {self.settings.beta_limit_deg:g} deg: clamped'}
        for flag, text in onsets.items():
            if flag in flags and flag not in self._previous_flags:
                log.warning(text)
        self._previous_flags = flags

    def _send(self, topic, msg, stamp=None) -> None:
        if stamp is not None:
            msg = with_stamp(msg, stamp)
        self._pubs[topic].publish(msg)
        self.published[topic] += 1

    def publish_diagnostics(self) -> None:
        now = self.get_clock().now()
        now_s = now.nanoseconds * 1e-9
        age = math.inf if self._last_estimate_s is None else now_s - self._last_estimate_s
        msg = DiagnosticArray()
        msg.header.stamp = now.to_msg()
        rates = {self._entries[topic].name: monitor.measured_rate_hz()
                 for topic, monitor in self.inputs.items()}
        # the replays' refusal of a rate too low for a setting, here a WARN of that input
        problems = inputs.rate_problems({n: r for n, r in rates.items() if r is not None},
                                        self.settings, self._subscribed)
        msg.status = [monitor.report(self.get_name(), now_s, self.hardware_id,
                                     problems.get(self._entries[topic].name))
                      for topic, monitor in self.inputs.items()]
        node_counts = diagnostics.NodeCounts(
            dropped_reorder_window=self.reorder.dropped,
            new_timelines=self.pipeline.validator.new_timelines,
            withheld_non_finite=self.withheld,
            callback_errors=sum(self.callback_errors.values()))
        msg.status += self._reporter.report(self.estimator.health, self._last_estimate, age,
                                            self.settings, node_counts)
        self._send(TOPIC_DIAGNOSTICS, msg)

    def dropped_counts(self) -> dict:
        """
        Return topic -> {reason: count} of the inputs the node did not use.

        The reasons are those of :data:`aerostate_ros.estimation.validation.REASONS` that occurred.
        """
        return {topic: dict(m.rejections.by_reason) for topic, m in self.inputs.items()}

    # -- service and parameters ----------------------------------------------
    def _reset(self, request, response):
        """Reset the estimator, once for any number of calls that come before the next input."""
        response.success = True
        if self._reset_pending:
            response.message = 'already reset; it re-initialises from the next valid data'
            return response
        self.estimator.reset()
        self._reset_pending = True
        self._last_estimate = self._last_estimate_s = None
        self._reporter.reset()
        response.message = 'estimator reset; it re-initialises from the next valid data'
        self.get_logger().info(response.message)
        return response

    def _apply_node_parameters(self, values: dict) -> None:
        for name, value in values.items():
            if name == 'input_loss_warn':
                for monitor in self.inputs.values():
                    monitor.loss_warn = value
            elif name.endswith('_expected_rate_hz'):
                entry = inputs.BY_NAME[name.removesuffix('_expected_rate_hz')]
                self.inputs[entry.topic(self.settings)].expected_rate_hz = value
            elif name in ('margin_warn_level', 'margin_error_level'):
                levels = list(self._reporter.margin_levels)
                levels[name == 'margin_error_level'] = diagnostics.LEVEL_OF_NAME[value]
                self._reporter.margin_levels = tuple(levels)

    def _on_set_parameters(self, params) -> SetParametersResult:
        node_changes = {p.name: p.value for p in params if p.name in parameters.NODE_PARAMETERS}
        for name, value in node_changes.items():
            problem = parameters.node_parameter_problem(name, value)
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        changes = {p.name: parameters.plain(p.value) for p in params
                   if p.name in parameters.SETTINGS_KEYS}
        if not changes:
            if node_changes:
                self._apply_node_parameters(node_changes)
            return SetParametersResult(successful=True)
        try:
            self.estimator.update_settings(**changes)
        except AerostateError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.settings = self.estimator.settings
        self.pipeline.configure(self.settings)
        for topic, monitor in self.inputs.items():
            monitor.timeout_s = self._entries[topic].timeout_s(self.settings)
            monitor.max_gap_s = self.settings.max_stamp_jump_s
        self._apply_node_parameters(node_changes)
        return SetParametersResult(successful=True)


def main(args=None):
    """``estimator``: run the node until Ctrl-C (demo_nodes_py style)."""
    argv = sys.argv if args is None else args
    try:     # --help and --params, nothing else, outside --ros-args
        argv = parameters.parse_command_line(argv)
    except AerostateError as exc:
        print(f'estimator: error: {exc}', file=sys.stderr)
        return 2
    try:
        rclpy.init(args=argv)
    except Exception as exc:   # rcl rejects malformed --ros-args with RCLError
        print(f"estimator: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    node = executor = None
    try:
        node = EstimatorNode()
        executor = make_executor()
        executor.add_node(node)
        # What exists now (modules, model tables, rclpy) lives as long as the process: frozen,
        # it is out of the collector's sight, so a full collection scans only what the running
        # node allocates -- about 20 ms less, a pause that at 200 Hz delays several messages.
        gc.freeze()
        while rclpy.ok():
            # EventsExecutor.spin() would block Ctrl-C in C++; returning to Python
            # every 0.1 s lets the KeyboardInterrupt through.
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except AerostateError as exc:
        print(f'estimator: error: {exc}', file=sys.stderr)
        return 2
    finally:
        # Entities destroyed before the executor and the context: left to the interpreter's
        # exit, the EventsExecutor's C++ side can outlive them and crash (SIGSEGV)
        if node is not None:
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
