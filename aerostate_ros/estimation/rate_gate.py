"""
Innovation gates of the signals that drive the prediction: IMU axes and control surfaces.

The IMU drives every prediction (the air-data tracker integrates it, the
angular-acceleration fit differentiates it) and the control surfaces enter
the model's coefficients, so a spike in them is not rejected by any later
gate before it has done its harm: one gyro sample of 30 rad/s turns the
tracked air velocity by 9° at 200 Hz, one elevator sample 1 rad off moves
the model's C_Z by 0.6. These signals are continuous -- what they may
change between two samples is bounded by the angular acceleration, the
jerk, the servos' rate -- so each component is gated as PX4 EKF2 gates a
measurement, against its last accepted value:

    y = sample − reference,   S = (σ_d·h)² + 2σ_n²,   test ratio y²/(gate²·S)

with h the sample interval, σ_d the 1σ of the rate of change
(``angular_accel_std_radps2``, ``jerk_std_mps3``, ``surface_rate_std_deg_s``)
and σ_n the sensor's white noise. A value with test ratio > 1 is rejected
and the reference (the last accepted value) used in its place. A spike is
alone; two rejected values in a row that pass the same test against each
other are a new level and the second is accepted (a step of the signal, or
a reference that was itself the spike: after a gap the first sample is
taken as it is), so a glitch of k samples costs at most k + 1. Rejected
values that never agree with each other are taken after
``rejection_timeout_s`` (a sensor that went noisy stays in use). How the
packaged σ_d compare with the changes in recorded flights:
``doc/design.md``.
"""

from __future__ import annotations

import math

IMU_SENSORS = ('gyro', 'accelerometer')
CONTROLS = 'controls'


class ChangeGate:
    """
    Per-component gate of a sampled vector against its last accepted value.

    ``components``: one (aid source name, σ_d, σ_n²) per component;
    ``gate``: the :class:`~aerostate_ros.estimation.aid_source.InnovationGate`
    (its gate and ``timeout_s``). Each aid source's components are gated on
    their own and the source's
    :class:`~aerostate_ros.estimation.aid_source.AidSourceStatus` counts one
    outcome per sample: a shift accepted when one of its components took a
    new level, else rejected when one was rejected, else fused.
    """

    def __init__(self, components, gate):
        self.gate = gate
        self.configure(components)
        self.reset()

    def configure(self, components) -> None:
        self._components = list(components)
        self._sources = tuple(dict.fromkeys(c[0] for c in self._components))

    def reset(self) -> None:
        """Forget the references (the next sample is taken as it is: after a gap)."""
        self._reference = None
        self._t = None
        self._rejected_since = [math.inf] * len(self._components)
        self._candidate = [None] * len(self._components)     # (t, last rejected value)

    def check(self, t: float, values, statuses):
        """
        Return (the values to use, whether a shift was accepted) for one sample.

        ``statuses``: aid source name → its status, where the outcome is
        recorded. The values are ``values`` itself when nothing was
        rejected, else the last accepted values in place of the rejected
        ones.
        """
        sample = [float(v) for v in values]
        reference = self._reference
        if reference is None or t <= self._t:
            self._reference, self._t = sample, t
            for name in self._sources:            # nothing to test against: taken as it is
                self.gate.record_untested(statuses[name], t)
            return values, False
        h = t - self._t
        self._t = t
        since, candidates = self._rejected_since, self._candidate
        gate = self.gate
        # per source: [worst ratio, its innovation, its variance, rejected, shifted]
        outcome = {name: [-1.0, math.nan, math.nan, False, False] for name in self._sources}
        changed = False
        for i, (name, change_std, noise_var) in enumerate(self._components):
            y = sample[i] - reference[i]
            variance = (change_std * h) ** 2 + 2.0 * noise_var
            ratio = gate.ratio(y, variance)
            worst = outcome[name]
            if ratio > worst[0]:
                worst[0], worst[1], worst[2] = ratio, y, variance
            if ratio <= 1.0:
                reference[i] = sample[i]
                since[i], candidates[i] = math.inf, None
                continue
            changed = True
            since[i] = min(since[i], t)
            candidate = candidates[i]
            agrees = candidate is not None and gate.ratio(
                sample[i] - candidate[1],
                (change_std * (t - candidate[0])) ** 2 + 2.0 * noise_var) <= 1.0
            if agrees or t - since[i] >= gate.timeout_s:   # a new level: take it
                reference[i] = sample[i]
                since[i], candidates[i] = math.inf, None
                worst[4] = True
            else:
                candidates[i] = (t, sample[i])
                worst[3] = True
        shift = False
        for name, (ratio, y, variance, rejected, shifted) in outcome.items():
            status = statuses[name]
            if shifted:
                gate.record_shift(status, y, variance, ratio)
                shift = True
            else:
                gate.record(status, t, y, variance, ratio, not rejected)
            # each component has its own run of rejections; the source's is the oldest's
            status.rejected_since = min(s for (group, _, _), s in zip(self._components, since)
                                        if group == name)
        return (list(reference) if changed else values), shift


def imu_components(settings) -> list:
    gyro = ('gyro', settings.angular_accel_std_radps2, settings.gyro_noise_radps ** 2)
    accel = ('accelerometer', settings.jerk_std_mps3, settings.accel_noise_mps2 ** 2)
    return [gyro] * 3 + [accel] * 3


# The surface positions' own noise: a resolver's, 0.05°.
SURFACE_NOISE_RAD = math.radians(0.05)


def control_components(settings) -> list:
    return [(CONTROLS, math.radians(settings.surface_rate_std_deg_s),
             SURFACE_NOISE_RAD ** 2)] * 3


__all__ = ['CONTROLS', 'ChangeGate', 'IMU_SENSORS', 'control_components', 'imu_components']
