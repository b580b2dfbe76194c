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

    ``components``: one (group name, σ_d, σ_n²) per component; events are
    reported per group.
    """

    def __init__(self, components, gate: float, timeout_s: float):
        self.configure(components, gate, timeout_s)
        self.reset()

    def configure(self, components, gate: float, timeout_s: float) -> None:
        self._components = list(components)
        self.gate2 = gate * gate
        self.timeout_s = timeout_s

    def reset(self) -> None:
        """Forget the references (the next sample is taken as it is: after a gap)."""
        self._reference = None
        self._t = None
        self._rejected_since = [math.inf] * len(self._components)
        self._candidate = [None] * len(self._components)     # (t, last rejected value)

    def check(self, t: float, values):
        """
        Return (the values to use, {group: "rejected" | "shift_accepted"}) for one sample.

        ``values`` itself when nothing was rejected.
        """
        sample = [float(v) for v in values]
        reference = self._reference
        if reference is None or t <= self._t:
            self._reference, self._t = sample, t
            return values, {}
        h = t - self._t
        self._t = t
        events = {}
        since, candidates = self._rejected_since, self._candidate
        gate2 = self.gate2
        for i, (group, change_std, noise_var) in enumerate(self._components):
            y = sample[i] - reference[i]
            if y * y <= gate2 * ((change_std * h) ** 2 + 2.0 * noise_var):
                reference[i] = sample[i]
                since[i], candidates[i] = math.inf, None
                continue
            since[i] = min(since[i], t)
            candidate = candidates[i]
            agrees = candidate is not None and (sample[i] - candidate[1]) ** 2 <= gate2 * (
                (change_std * (t - candidate[0])) ** 2 + 2.0 * noise_var)
            if agrees or t - since[i] >= self.timeout_s:   # a new level: take it
                reference[i] = sample[i]
                since[i], candidates[i] = math.inf, None
                events[group] = 'shift_accepted'
            else:
                candidates[i] = (t, sample[i])
                events.setdefault(group, 'rejected')
        return (values, {}) if not events else (list(reference), events)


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
