"""
``/diagnostics`` of the estimator node (diagnostic_msgs, laid out as diagnostic_updater does).

One :class:`diagnostic_msgs.msg.DiagnosticStatus` per concern, named
``"<node>: <concern>"``, each covering the period since the previous report:

* ``input <topic>`` (:class:`InputMonitor`): rate, the measured rate of its
  stamps (``measured_rate_hz``, :func:`aerostate_ros.inputs.rate_of_intervals`,
  as the replays measure it), age of the last message on the node's clock,
  messages received and dropped, per reason of
  :data:`aerostate_ros.estimation.validation.REASONS` (``dropped_<reason>``).
  STALE when the last message is older than the topic's timeout, or none
  ever came on a required topic. WARN while the measured rate is too low for
  a setting (``rate_problem``: the line of
  :func:`aerostate_ros.inputs.rate_problems`, naming the topic, its measured
  rate and the setting, as both replays refuse such a bag), and while
  messages are being dropped.
* ``measurement <name>``: one per aid source the estimator gates (the fused
  coefficients, the air-data airspeed, α, β, the density, the gyro, the
  accelerometer, the controls), its
  :class:`~aerostate_ros.estimation.aid_source.AidSourceStatus` as it is:
  the last test ratio innovation²/(gate²·S) (PX4 EKF2 style), innovation and
  its variance, whether it was rejected, the stamp of the last fusion,
  fusions, rejections and accepted sustained shifts, and the stamp a run of
  rejections began (``none`` when none is under way); WARN when some were
  rejected or a shift was accepted in the period.
* ``filter``: the core's health counters. ERROR when the filter diverged
  (and was restarted), an estimate was withheld for a non-finite value or
  a callback failed (``callback_errors``: contained, logged, the estimator
  restarted) in the period; STALE when no estimate came for longer than the IMU timeout;
  WARN when it predicted only (with the reasons), accepted a sustained
  shift, clamped α or β to the model's range, took a new input time line,
  or is not initialised yet.
* ``stall margin``: the stall/breakdown margin of the last estimate (the
  estimated x: 1 attached, 0 separated), WARN below ``margin_warn``, ERROR
  below ``margin_error``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math

from aerostate_ros.estimation.aid_source import AidSourceStatus, EstimatorHealth
from aerostate_ros.estimation.validation import REASONS
from aerostate_ros.inputs import rate_of_intervals
from aerostate_ros.model.aircraft import COEFFICIENTS
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def _text(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f'{value:.6g}' if math.isfinite(value) else 'none'   # nothing non-finite out
    return str(value)


LEVEL_OF_NAME = {'OK': OK, 'WARN': WARN, 'ERROR': ERROR}


def status(name: str, level: bytes, message: str, values: dict,
           hardware_id: str = '') -> DiagnosticStatus:
    pairs = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=pairs)


class InputMonitor:
    """
    Arrival bookkeeping of one input topic, on the node's clock (seconds).

    ``required`` topics are STALE until their first message; optional ones
    report OK ("not received") until then, and STALE once they have started
    and then stopped. ``rejections`` is the topic's
    :class:`~aerostate_ros.estimation.validation.Rejections`, counted by
    the validator the node's messages go through.
    """

    # Stamp intervals the nominal interval is learned from, and how often it is recomputed.
    INTERVALS = 1024
    NOMINAL_EVERY = 64
    # The learned nominal interval is this quantile of the recent intervals: robust to the
    # gaps of lost messages (which lengthen intervals) as long as one in twenty arrives right
    # after its predecessor, and to the jitter of the stamps below a quarter of the interval.
    NOMINAL_QUANTILE = 0.05

    def __init__(self, topic: str, timeout_s: float, required: bool, rejections,
                 loss_warn: float = 0.01, expected_rate_hz: float = 0.0,
                 max_gap_s: float = 0.2):
        self.topic = topic
        self.timeout_s = timeout_s
        self.required = required
        self.rejections = rejections
        self.loss_warn = loss_warn
        self.expected_rate_hz = expected_rate_hz    # 0: learned from the stamps
        self.received = 0
        self.missing = 0                    # messages the stamps say were sent, not received
        self.last_arrival_s: float | None = None
        self.max_gap_s = max_gap_s
        self.nominal_interval_s: float | None = None
        self._last_stamp = None
        self._intervals = deque(maxlen=self.INTERVALS)
        self._since_nominal = 0
        self._period_start = (None, 0, 0, 0)   # (time, received, dropped, missing)

    @property
    def dropped(self) -> int:
        return self.rejections.total

    def arrived(self, now_s: float) -> None:
        self.received += 1
        self.last_arrival_s = now_s
        if self._period_start[0] is None:
            self._period_start = (now_s, 0, 0, 0)

    def stamped(self, t: float) -> None:
        """
        Take the header stamp of a message that arrived, to see what did not.

        An interval of k nominal intervals between consecutive stamps means
        k - 1 messages missing: lost on the link, or shed from the
        subscription's queue when the node falls behind (an outage of the
        source counts too: it is STALE meanwhile). Intervals beyond
        ``max_gap_s`` are jumps of the time line, not counted; stamps that go
        back are the validator's to judge.
        """
        previous, self._last_stamp = self._last_stamp, t
        if previous is None or not t > previous:
            return
        interval = t - previous
        self._intervals.append(interval)
        self._since_nominal += 1
        if self.expected_rate_hz > 0.0:
            self.nominal_interval_s = 1.0 / self.expected_rate_hz
        elif self.nominal_interval_s is None or self._since_nominal >= self.NOMINAL_EVERY:
            ordered = sorted(self._intervals)
            self.nominal_interval_s = ordered[int(self.NOMINAL_QUANTILE * (len(ordered) - 1))]
            self._since_nominal = 0
        if interval <= self.max_gap_s:
            self.missing += max(0, round(interval / self.nominal_interval_s) - 1)

    def measured_rate_hz(self) -> float | None:
        """Return the rate of the recent stamp intervals (:func:`rate_of_intervals`), or None."""
        return rate_of_intervals(self._intervals)

    def age_s(self, now_s: float) -> float:
        return math.inf if self.last_arrival_s is None else now_s - self.last_arrival_s

    def is_stale(self, now_s: float) -> bool:
        if self.last_arrival_s is None:
            return self.required
        return self.age_s(now_s) > self.timeout_s

    def report(self, node_name: str, now_s: float, hardware_id: str = '',
               rate_problem: str | None = None) -> DiagnosticStatus:
        """
        Return the status for the period since the previous report, which starts a new period.

        ``rate_problem``: the line of :func:`aerostate_ros.inputs.rate_problems`
        for this input's measured rate, if it has one.
        """
        start_s, start_received, start_dropped, start_missing = self._period_start
        elapsed = 0.0 if start_s is None else now_s - start_s
        received_now = self.received - start_received
        rate = received_now / elapsed if elapsed > 0.0 else 0.0
        dropped_now = self.dropped - start_dropped
        missing_now = self.missing - start_missing
        if start_s is not None:
            self._period_start = (now_s, self.received, self.dropped, self.missing)
        age = self.age_s(now_s)
        by_reason = self.rejections.by_reason
        nominal = self.nominal_interval_s
        expected_rate = math.nan if not nominal else 1.0 / nominal
        loss = missing_now / (received_now + missing_now) if missing_now else 0.0
        measured = self.measured_rate_hz()
        values = {'rate_hz': rate, 'expected_rate_hz': expected_rate,
                  'measured_rate_hz': math.nan if measured is None else measured,
                  'rate_problem': rate_problem or 'none', 'age_s': age,
                  'timeout_s': self.timeout_s, 'received': self.received,
                  'missing': self.missing, 'missing_in_period': missing_now,
                  'loss_fraction': loss, 'loss_warn': self.loss_warn, 'dropped': self.dropped,
                  **{f'dropped_{reason}': by_reason[reason] for reason in REASONS},
                  'last_problem': self.rejections.last}
        if self.last_arrival_s is None:
            level = STALE if self.required else OK
            message = 'no data' if self.required else 'not received (optional)'
        elif age > self.timeout_s:
            level, message = STALE, f'no data for {age:.3g} s (timeout {self.timeout_s:g} s)'
            if rate_problem:
                message += f'; {rate_problem}'
        elif rate_problem:
            level, message = WARN, rate_problem
        elif loss > self.loss_warn:
            level = WARN
            message = (f'{rate:.1f} Hz received, {missing_now} missing by the stamps '
                       f'({100.0 * loss:.1f} % of {expected_rate:.0f} Hz): lost on the link '
                       f'or shed by a node that falls behind')
        elif dropped_now:
            level, message = WARN, f'{rate:.1f} Hz, {dropped_now} dropped: {self.rejections.last}'
        else:
            level, message = OK, f'{rate:.1f} Hz'
        return status(f'{node_name}: input {self.topic}', level, message, values, hardware_id)


@dataclass(frozen=True)
class NodeCounts:
    """
    The node's own counters, totals.

    Messages dropped by the reorder window, new input time lines taken,
    estimates withheld for a non-finite value, callback errors contained.
    """

    dropped_reorder_window: int = 0
    new_timelines: int = 0
    withheld_non_finite: int = 0
    callback_errors: int = 0


# What the coefficients lack without a thrust input (the filter status names it).
UNMEASURED_WITHOUT_THRUST = 'no thrust input: C_X not measured, C_m carries the thrust moment'


class EstimatorReporter:
    """
    Statuses of the filter, its aid sources and the stall margin, per period.

    Renders the core's :class:`~aerostate_ros.estimation.aid_source.EstimatorHealth`
    (:attr:`FlowStateEstimator.health`) and compares it with the previous
    report's to say what happened in the period.
    """

    def __init__(self, node_name: str, hardware_id: str = ''):
        self.node_name = node_name
        self.hardware_id = hardware_id
        # levels of the stall margin below margin_warn and below margin_error
        self.margin_levels = (WARN, WARN)
        self._previous: tuple | None = None     # (EstimatorHealth, NodeCounts)

    def reset(self) -> None:
        self._previous = None

    def report(self, health: EstimatorHealth, last_estimate, estimate_age_s: float, settings,
               node: NodeCounts) -> list:
        """Return the statuses of ``health`` and the node's counters ``node``."""
        if self._previous is None:
            self._previous = (EstimatorHealth.new(health.inputs, health.aid_sources),
                              NodeCounts())
        before, node_before = self._previous
        self._previous = (health, node)
        statuses = [self._filter(health, before, node, node_before, estimate_age_s, settings,
                                 last_estimate)]
        for name, source in health.aid_sources.items():
            statuses.append(self._aid_source(source, before.aid_sources.get(name)))
        statuses.append(self._margin(last_estimate, settings))
        return statuses

    def _filter(self, health, before, node, node_before, estimate_age_s, settings,
                last_estimate):
        reasons = health.predict_only.by_reason()
        values = {
            'initialized': health.initialized,
            'estimates': health.estimates,
            'estimate_age_s': estimate_age_s,
            'predict_only_steps': health.predict_only.total,
            **{f'predict_only_{k}': v for k, v in reasons.items()},
            'low_dynamic_pressure_samples': health.low_dynamic_pressure_samples,
            'clamped_alpha_steps': health.clamped_alpha,
            'clamped_beta_steps': health.clamped_beta,
            'divergences': health.divergences,
            'last_divergence': health.last_divergence,
            'reinitialisations': health.reinitialisations,
            'resets': health.resets,
            'new_timelines': node.new_timelines,
            'withheld_non_finite': node.withheld_non_finite,
            'callback_errors': node.callback_errors,
            'dropped_reorder_window': node.dropped_reorder_window,
            'dropped_out_of_order': health.dropped_out_of_order,
            **{f'records_{k}': v.records for k, v in health.inputs.items()},
            **{f'invalid_{k}': v.invalid for k, v in health.inputs.items()},
            **{f'stale_steps_{k}': v.stale_steps for k, v in health.inputs.items()},
            # the components of aero/coefficients_measured that are measured (the others
            # carry the model's value)
            'measured': '' if last_estimate is None else ' '.join(
                name for name, v in zip(COEFFICIENTS, last_estimate.measured) if v == v),
            **{f'density_source_{k}': v for k, v in health.density_source.by_source().items()},
            'steps_without_thrust': health.without_thrust,
        }
        before_reasons = before.predict_only.by_reason()
        predict_only = {k: n - before_reasons[k] for k, n in reasons.items()}
        shifted = [name for name, source in health.aid_sources.items()
                   if source.shifts_accepted > _shifts(before, name)]
        clamped = {name: now - then for name, now, then in (
            ('alpha', health.clamped_alpha, before.clamped_alpha),
            ('beta', health.clamped_beta, before.clamped_beta)) if now > then}
        divergences = health.divergences - before.divergences
        withheld = node.withheld_non_finite - node_before.withheld_non_finite
        errors = node.callback_errors - node_before.callback_errors
        reinitialisations = health.reinitialisations - before.reinitialisations
        assumed = health.density_source.density_kgpm3 - before.density_source.density_kgpm3
        unmeasured = (UNMEASURED_WITHOUT_THRUST if health.without_thrust > before.without_thrust
                      else '')
        values['not_measured'] = unmeasured
        if divergences:
            level = ERROR
            message = f'diverged {divergences}x and restarted: {health.last_divergence}'
        elif withheld:
            level = ERROR
            message = f'{withheld} estimates with a non-finite value withheld'
        elif errors:
            level = ERROR
            message = f'{errors} callback errors contained (see the log); the estimator restarted'
        elif estimate_age_s > settings.imu_timeout_s:
            level = STALE
            message = ('no estimate yet' if math.isinf(estimate_age_s)
                       else f'no estimate for {estimate_age_s:.3g} s')
        elif not health.initialized:
            level, message = WARN, 'not initialised'
        elif any(predict_only.values()) or health.predict_only.latest:
            why = {'stale_air_data': 'air data stale',
                   'low_dynamic_pressure': f'dynamic pressure below '
                                           f'{settings.min_dynamic_pressure_pa:g} Pa',
                   'no_measurement': 'nothing measured'}
            # the latest step's reason is in force even when no step fell in this period
            latest = health.predict_only.latest
            level = WARN
            message = 'predicting only: ' + ', '.join(
                f'{why[k]} ({n} steps)' if n else f'{why[k]} (no step since the last report)'
                for k, n in predict_only.items() if n or k == latest)
        elif shifted:
            level = WARN
            message = (f'sustained shift accepted after {settings.rejection_timeout_s:g} s: '
                       + ', '.join(shifted))
        elif clamped:
            level = WARN
            message = (', '.join(clamped) + " outside the model's range: clamped "
                       f"({', '.join(str(n) for n in clamped.values())} steps)")
        elif node.new_timelines > node_before.new_timelines:
            level, message = WARN, 'input stamps jumped: new time line taken, filter restarted'
        elif reinitialisations:
            level, message = WARN, f're-initialised {reinitialisations}x'
        elif assumed:
            level = WARN
            message = (f'air density not measured: density_kgpm3 {settings.density_kgpm3:g} '
                       f'kg/m^3 assumed ({assumed} steps; no dynamic pressure, no static '
                       'pressure and temperature)')
        else:
            level, message = OK, f'{settings.filter} running'
        if unmeasured and level == OK:
            message += f'; {unmeasured}'
        return status(f'{self.node_name}: filter', level, message, values, self.hardware_id)

    def _aid_source(self, source: AidSourceStatus, before: AidSourceStatus | None):
        """Render one aid source's status (PX4 EKF2's aid-source status) and its period."""
        before = AidSourceStatus(source.name) if before is None else before
        fused = source.fused_count - before.fused_count
        rejected = source.rejected_count - before.rejected_count
        shifted = source.shifts_accepted - before.shifts_accepted
        values = {'fused': source.fused_count, 'rejected': source.rejected_count,
                  'shifts_accepted': source.shifts_accepted,
                  'test_ratio': source.test_ratio, 'innovation': source.innovation,
                  'innovation_variance': source.innovation_variance,
                  'last_rejected': source.rejected, 'time_last_fuse_s': source.time_last_fuse,
                  'rejected_since_s': source.rejected_since}
        ratio = source.test_ratio
        ratio_text = 'no test yet' if ratio != ratio else f'test ratio {ratio:.3g}'
        if shifted:
            level, message = WARN, f'{ratio_text}; sustained shift accepted'
        elif rejected:
            level, message = WARN, f'{ratio_text}; {rejected} of {fused + rejected} rejected'
        else:
            level, message = OK, f'{ratio_text}; {fused} fused'
        return status(f'{self.node_name}: measurement {source.name}', level, message, values,
                      self.hardware_id)

    def _margin(self, last_estimate, settings):
        """
        Report the stall margin: a flight condition, not a fault of the system.

        Its levels below ``margin_warn`` and ``margin_error`` are
        :attr:`margin_levels` (WARN, WARN by default).
        """
        name = f'{self.node_name}: stall margin'
        values = {'warn_below': settings.margin_warn, 'error_below': settings.margin_error}
        if last_estimate is None:
            return status(name, STALE, 'no estimate', values, self.hardware_id)
        margin = last_estimate.margin
        values['margin'] = margin
        values['alpha_deg'] = math.degrees(last_estimate.alpha)
        if margin < settings.margin_error:
            level = self.margin_levels[1]
            message = f'margin {margin:.2f} below {settings.margin_error:g}: separated flow'
        elif margin < settings.margin_warn:
            level = self.margin_levels[0]
            message = f'margin {margin:.2f} below {settings.margin_warn:g}: separating'
        else:
            level, message = OK, f'margin {margin:.2f}'
        return status(name, level, message, values, self.hardware_id)


def _shifts(health: EstimatorHealth, name: str) -> int:
    source = health.aid_sources.get(name)
    return 0 if source is None else source.shifts_accepted
