"""``/diagnostics`` of the estimator node (diagnostic_msgs, laid out as diagnostic_updater does).

One :class:`diagnostic_msgs.msg.DiagnosticStatus` per concern, named
``"<node>: <concern>"``, each covering the period since the previous report:

* ``input <topic>`` (:class:`InputMonitor`): rate, age of the last message
  on the node's clock, messages received and dropped (unknown frame,
  invalid content). STALE when the last message is older than the topic's
  timeout, or none ever came on a required topic. WARN while messages are
  being dropped.
* ``measurement <name>``: one per measurement the filters gate (the fused
  coefficients and the air-data airspeed, α, β): the last normalized test
  ratio innovation²/(gate²·S) (PX4 EKF2 style) and innovation, fusions and
  rejections; WARN when some were rejected in the period.
* ``filter``: the core's health counters. STALE when no estimate came for
  longer than the IMU timeout, WARN when it predicted only (stale air data)
  or re-initialised in the period, or is not initialised yet.
* ``stall margin``: the stall/breakdown margin of the last estimate (the
  estimated x: 1 attached, 0 separated), WARN below ``margin_warn``, ERROR
  below ``margin_error``.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def _text(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def status(name: str, level: bytes, message: str, values: dict) -> DiagnosticStatus:
    pairs = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id="", values=pairs)


class InputMonitor:
    """Arrival bookkeeping of one input topic, on the node's clock (seconds).

    ``required`` topics are STALE until their first message; optional ones
    report OK ("not received") until then, and STALE once they have started
    and then stopped.
    """

    def __init__(self, topic: str, timeout_s: float, required: bool):
        self.topic = topic
        self.timeout_s = timeout_s
        self.required = required
        self.received = 0
        self.dropped_frame = 0
        self.dropped_invalid = 0
        self.last_problem = ""
        self.last_arrival_s: float | None = None
        self._period_start = (None, 0, 0)   # (time, received, dropped) at the last report

    @property
    def dropped(self) -> int:
        return self.dropped_frame + self.dropped_invalid

    def arrived(self, now_s: float) -> None:
        self.received += 1
        self.last_arrival_s = now_s
        if self._period_start[0] is None:
            self._period_start = (now_s, 0, 0)

    def drop_frame(self, frame_id: str) -> None:
        self.dropped_frame += 1
        self.last_problem = f"unknown frame_id {frame_id!r}"

    def drop_invalid(self, problem: str) -> None:
        self.dropped_invalid += 1
        self.last_problem = problem

    def age_s(self, now_s: float) -> float:
        return math.inf if self.last_arrival_s is None else now_s - self.last_arrival_s

    def is_stale(self, now_s: float) -> bool:
        if self.last_arrival_s is None:
            return self.required
        return self.age_s(now_s) > self.timeout_s

    def report(self, node_name: str, now_s: float) -> DiagnosticStatus:
        """Status for the period since the previous report, which starts a new period."""
        start_s, start_received, start_dropped = self._period_start
        elapsed = 0.0 if start_s is None else now_s - start_s
        rate = (self.received - start_received) / elapsed if elapsed > 0.0 else 0.0
        dropped_now = self.dropped - start_dropped
        if start_s is not None:
            self._period_start = (now_s, self.received, self.dropped)
        age = self.age_s(now_s)
        values = {"rate_hz": rate, "age_s": age, "timeout_s": self.timeout_s,
                  "received": self.received, "dropped_unknown_frame": self.dropped_frame,
                  "dropped_invalid": self.dropped_invalid, "last_problem": self.last_problem}
        if self.last_arrival_s is None:
            level = STALE if self.required else OK
            message = "no data" if self.required else "not received (optional)"
        elif age > self.timeout_s:
            level, message = STALE, f"no data for {age:.3g} s (timeout {self.timeout_s:g} s)"
        elif dropped_now:
            level, message = WARN, f"{rate:.1f} Hz, {dropped_now} dropped: {self.last_problem}"
        else:
            level, message = OK, f"{rate:.1f} Hz"
        return status(f"{node_name}: input {self.topic}", level, message, values)


class EstimatorReporter:
    """Statuses of the filter, its measurements and the stall margin, per period.

    Compares the core's health counters (:attr:`FlowStateEstimator.health`)
    with those of the previous report to say what happened in the period.
    """

    def __init__(self, node_name: str):
        self.node_name = node_name
        self._previous: dict | None = None

    def reset(self) -> None:
        self._previous = None

    def report(self, health: dict, last_estimate, estimate_age_s: float, settings,
               reorder_dropped: int) -> list:
        previous = self._previous or _zeroed(health)
        self._previous = health
        statuses = [self._filter(health, previous, estimate_age_s, settings, reorder_dropped)]
        for name in health["fused"]:
            statuses.append(self._measurement(name, health, previous, last_estimate))
        statuses.append(self._margin(last_estimate, settings))
        return statuses

    def _filter(self, health, previous, estimate_age_s, settings, reorder_dropped):
        predict_only = health["predict_only"] - previous["predict_only"]
        reinitialised = health["reinitialisations"] - previous["reinitialisations"]
        values = {
            "initialized": health["initialized"],
            "estimates": health["estimates"],
            "estimate_age_s": estimate_age_s,
            "predict_only_steps": health["predict_only"],
            "reinitialisations": health["reinitialisations"],
            "resets": health["resets"],
            "dropped_reorder_window": reorder_dropped,
            "dropped_out_of_order": health["dropped_out_of_order"],
            **{f"records_{k}": v for k, v in health["records"].items()},
            **{f"invalid_{k}": v for k, v in health["invalid_records"].items()},
            **{f"stale_steps_{k}": v for k, v in health["stale"].items()},
        }
        if estimate_age_s > settings.imu_timeout_s:
            level = STALE
            message = ("no estimate yet" if math.isinf(estimate_age_s)
                       else f"no estimate for {estimate_age_s:.3g} s")
        elif not health["initialized"]:
            level, message = WARN, "not initialised"
        elif predict_only:
            level, message = WARN, f"predicting only ({predict_only} steps): air data stale"
        elif reinitialised:
            level, message = WARN, f"re-initialised {reinitialised}x after a numerical failure"
        else:
            level, message = OK, f"{settings.filter} running"
        return status(f"{self.node_name}: filter", level, message, values)

    def _measurement(self, name, health, previous, last_estimate):
        fused = health["fused"][name] - previous["fused"][name]
        rejected = health["rejected"][name] - previous["rejected"][name]
        values = {"fused": health["fused"][name], "rejected": health["rejected"][name]}
        if last_estimate is not None and name in last_estimate.test_ratios:
            values["test_ratio"] = last_estimate.test_ratios[name]
            values["innovation"] = last_estimate.innovations[name]
            values["last_rejected"] = last_estimate.rejected[name]
        ratio = values.get("test_ratio")
        ratio_text = "no test yet" if ratio is None else f"test ratio {ratio:.3g}"
        if rejected:
            level, message = WARN, f"{ratio_text}; {rejected} of {fused + rejected} rejected"
        else:
            level, message = OK, f"{ratio_text}; {fused} fused"
        return status(f"{self.node_name}: measurement {name}", level, message, values)

    def _margin(self, last_estimate, settings):
        values = {"warn_below": settings.margin_warn, "error_below": settings.margin_error}
        if last_estimate is None:
            return status(f"{self.node_name}: stall margin", STALE, "no estimate", values)
        margin = last_estimate.margin
        values["margin"] = margin
        values["alpha_deg"] = math.degrees(last_estimate.alpha)
        if margin < settings.margin_error:
            level = ERROR
            message = f"margin {margin:.2f} below {settings.margin_error:g}: separated"
        elif margin < settings.margin_warn:
            level, message = WARN, f"margin {margin:.2f} below {settings.margin_warn:g}"
        else:
            level, message = OK, f"margin {margin:.2f}"
        return status(f"{self.node_name}: stall margin", level, message, values)


def _zeroed(health: dict) -> dict:
    return {k: ({n: 0 for n in v} if isinstance(v, dict) else 0) for k, v in health.items()}
