"""
The estimator's aid-source handlers: one per measurement it gates, each with its fusion step.

Every handler owns the
:class:`~aerostate_ros.estimation.aid_source.AidSourceStatus` of its source(s),
tests each sample with the one
:class:`~aerostate_ros.estimation.aid_source.InnovationGate` (test ratio =
innovation²/(gate²·S)), fuses what passes and decides what a sustained shift
(rejected for ``rejection_timeout_s``) means for it:

* :class:`AirDataSource` -- airspeed, α, β, fused by the air-data tracker;
  a shift resets the tracker's velocity to the sample, and the flow-state
  filter restarts at the next IMU step.
* :class:`DensitySource` -- ρ = 2q̄/V² of the dynamic pressure with the
  air-data airspeed, low-passed; a shift starts the low-pass from the sample.
* :class:`SignalSource` -- the IMU axes and the control surfaces, each
  component against its last accepted value
  (:class:`~aerostate_ros.estimation.rate_gate.ChangeGate`); a rejected
  value is held at the last accepted one.
* :class:`CoefficientSources` -- the fused coefficients, one status each,
  fused together by the flow-state filter's update with their noise (sensor,
  model, buffet); a shift restarts the filter with the bias's 1σ widened to
  the shift.

A new aid source is one more handler here and one call of it in
:class:`~aerostate_ros.estimation.estimator.FlowStateEstimator`; its status
is an entry of the estimator's health, which ``/diagnostics`` renders.
"""

from __future__ import annotations

import math

from aerostate_ros.estimation.buffet import BuffetNoise
from aerostate_ros.estimation.kinematics import AIR_DATA_NAMES
from aerostate_ros.estimation.rate_gate import ChangeGate
import numpy as np

# A dynamic-pressure sample pairs with the air-data sample of the same instant.
SAME_INSTANT_S = 1e-4


class AirDataSource:
    """
    The air-data airspeed, α and β: gated and fused one by one by the air-data tracker.

    ``statuses``: their :class:`AidSourceStatus`, in
    :data:`~aerostate_ros.estimation.kinematics.AIR_DATA_NAMES` order.
    ``report`` holds (innovations, test ratios, rejected) of the last sample
    tested, keyed by name; ``restart_pending`` says that a shift reset the
    tracker and the flow-state filter has to start again.
    """

    def __init__(self, gate, statuses):
        self.gate = gate
        self.statuses = list(statuses)
        self.reset()

    def reset(self) -> None:
        self.report = ({}, {}, {})
        self.restart_pending = False

    @property
    def in_doubt(self) -> bool:
        """Return whether any of them is being rejected (the tracked α, β, V are in doubt)."""
        return any(status.rejecting for status in self.statuses)

    def fuse(self, tracker, record) -> bool:
        """
        Gate and fuse one sample in ``tracker``; return whether a sustained shift was accepted.

        A sustained shift of any of them resets the tracker's velocity to the
        sample (the measurement is right, not the tracker).
        """
        t = record.t
        y, variances, ratios, fused = tracker.update(record.airspeed, record.alpha, record.beta)
        self.report = (dict(zip(AIR_DATA_NAMES, y)), dict(zip(AIR_DATA_NAMES, ratios)),
                       {name: not keep for name, keep in zip(AIR_DATA_NAMES, fused)})
        gate = self.gate
        shifted = []
        for status, yi, si, ratio, keep in zip(self.statuses, y, variances, ratios, fused):
            gate.record(status, t, yi, si, ratio, keep)
            if not keep and gate.sustained(status, t):
                shifted.append(status)
        if not shifted:
            return False
        tracker.reset_velocity(record.airspeed, record.alpha, record.beta, gravity_in_doubt=True)
        for status in self.statuses:
            if status in shifted:
                gate.accept_shift(status)
            else:
                gate.end_run(status)
        self.restart_pending = True
        return True


class DensitySource:
    """
    The density ρ = 2q̄/V² of one (dynamic pressure, airspeed) pair: gated, low-passed.

    Gate: the sample's relative 1σ is taken as 2σ_V/V (q̄ and V from one
    pitot, ``airspeed_noise_mps``): test ratio (ρ_s − ρ̂)²/(gate²·(2σ_V/V·ρ̂)²).
    The low-pass has the time constant ``density_time_constant_s``. A
    pressure sample waits for the air-data sample of its instant
    (:data:`SAME_INSTANT_S`) if that has not come yet. ``value`` is the
    estimate (None before any).
    """

    def __init__(self, gate, status, settings):
        self.gate = gate
        self.status = status
        self.configure(settings)
        self.reset()

    def configure(self, settings) -> None:
        self.time_constant_s = settings.density_time_constant_s
        self.airspeed_noise_mps = settings.airspeed_noise_mps

    def reset(self) -> None:
        self.value = None
        self._t = None
        self._pending = None

    def pressure(self, record, air) -> bool:
        """Take a pressure sample; ``air`` the latest usable air data. True on a shift."""
        if air is not None and abs(air.t - record.t) <= SAME_INSTANT_S:
            return self._update(record, air)
        self._pending = record
        return False

    def air_data(self, air) -> bool:
        """Pair a waiting pressure sample with the air data ``air``. True on a shift."""
        pending, self._pending = self._pending, None
        return False if pending is None else self._update(pending, air)

    def drop_pending(self) -> None:
        """Forget a waiting pressure sample (its air data were not usable)."""
        self._pending = None

    def _update(self, pressure, air) -> bool:
        sample = 2.0 * pressure.pascal / air.airspeed ** 2
        t = max(pressure.t, air.t)
        tau = self.time_constant_s
        shifted = False
        if self.value is not None:
            spread = 2.0 * self.airspeed_noise_mps / air.airspeed * self.value
            status, gate = self.status, self.gate
            if not gate.check(status, t, sample - self.value, spread * spread):
                if not gate.sustained(status, t):
                    return False
                gate.accept_shift(status)
                shifted = True
                self.value = None           # a sustained shift: start from this sample
        if self.value is None or tau <= 0.0:
            self.value = sample
        else:
            weight = -math.expm1(-max(t - self._t, 0.0) / tau)
            self.value += weight * (sample - self.value)
        self._t = t
        return shifted


class SignalSource:
    """
    A signal that drives the prediction (the IMU axes, the control surfaces), gated per component.

    ``components``: one (aid source name, σ_d, σ_n²) per component, see
    :class:`~aerostate_ros.estimation.rate_gate.ChangeGate`; ``statuses``:
    aid source name → its status.
    """

    def __init__(self, components, gate, statuses):
        self._change = ChangeGate(components, gate)
        self._statuses = statuses

    def configure(self, components) -> None:
        self._change.configure(components)

    def reset(self) -> None:
        self._change.reset()

    def gated(self, t: float, values, after_gap: bool):
        """
        Return (the values to use, whether a shift was accepted) of one sample at ``t``.

        ``values`` itself when nothing was rejected, else a list with the last
        accepted values in place of the rejected ones. ``after_gap``: the
        previous sample is too old to gate against, this one is taken as it is.
        """
        if after_gap:
            self._change.reset()
        return self._change.check(t, values, self._statuses)


class CoefficientSources:
    """
    The fused coefficients: one status each, fused together by the flow-state filter's update.

    ``names``: the fused coefficients; ``rows``: their rows in the
    measurement vector of
    :class:`~aerostate_ros.estimation.measurements.CoefficientExtractor`.
    Their variance is the sensors' (the extractor's
    :meth:`~aerostate_ros.estimation.measurements.CoefficientExtractor.variances`)
    plus the model's (``model_std``²) plus the buffet's, estimated from
    the innovations (:class:`~aerostate_ros.estimation.buffet.BuffetNoise`).
    """

    def __init__(self, names, rows, gate, statuses, settings):
        self.names = tuple(names)
        self.rows = rows
        self.gate = gate
        self.statuses = list(statuses)
        self.buffet = BuffetNoise(len(self.names), settings.buffet_time_constant_s,
                                  settings.buffet_correlation_s, settings.gate)
        self.configure(settings)

    def configure(self, settings) -> None:
        self.model_variance = np.array(
            [settings.coefficient(n).model_std ** 2 for n in self.names])
        self.buffet.configure(settings.buffet_time_constant_s, settings.buffet_correlation_s,
                              settings.gate)

    def reset(self) -> None:
        """Start again: the buffet estimate too."""
        self.buffet.reset()

    def fuse(self, filt, u, z, sensor_variances, t: float, dt: float, report) -> None:
        """
        Gate and fuse the measured coefficients ``z`` (NaN: not measured) in ``filt``.

        ``sensor_variances``: the extractor's, of all six coefficients; ``dt``
        the time since the previous update. ``report`` (innovations, test
        ratios, rejected; dicts by name) gets the coefficients measured.
        """
        buffet = self.buffet.added_variance(dt)
        variances = [v + b for v, b in zip(
            (sensor_variances[self.rows] + self.model_variance).tolist(), buffet)]
        y, test, keep = filt.update(u, z, variances)
        spread = filt.innovation_variances
        self.buffet.observe(dt, y, spread, buffet, keep)
        innovations, ratios, rejected = report
        gate, statuses = self.gate, self.statuses
        for i, name in enumerate(self.names):
            if z[i] != z[i]:                  # NaN: not measured
                gate.end_run(statuses[i])
                continue
            innovations[name] = y[i]
            ratios[name] = test[i]
            rejected[name] = not keep[i]
            gate.record(statuses[i], t, y[i], spread[i], test[i], keep[i])

    def skip(self) -> None:
        """Nothing fused this step: no run of rejections goes on across it."""
        for status in self.statuses:
            self.gate.end_run(status)

    def shifted(self, t: float) -> list:
        """Return the indices of the coefficients whose rejection has lasted the timeout."""
        return [i for i, status in enumerate(self.statuses) if self.gate.sustained(status, t)]

    def widened_bias_std(self, bias_std, z, outputs, shifted) -> np.ndarray:
        """
        Return the biases' 1σ for a restart after the shifts of ``shifted``.

        Each shifted one's 1σ is widened to its residual z − C(start) (``outputs``
        of the model at the start), so that the next update fuses it (instead
        of locking it out) and splits it between x and the bias.
        """
        bias_std = bias_std.copy()
        for i in shifted:
            bias_std[i] = math.hypot(bias_std[i], z[i] - outputs[self.names[i]])
        return bias_std

    def restart(self, shifted=()) -> None:
        """Note a restart of the flow-state filter: count the shifts of ``shifted``; end runs."""
        self.buffet.restart()
        for i, status in enumerate(self.statuses):
            if i in shifted:
                self.gate.accept_shift(status)
            else:
                self.gate.end_run(status)


__all__ = ['AirDataSource', 'CoefficientSources', 'DensitySource', 'SAME_INSTANT_S',
           'SignalSource']
