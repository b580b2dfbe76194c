"""
Aerodynamic coefficients measured by the IMU, and their noise.

Forces. The accelerometer at the CG senses the specific force f (gravity is
not in it, REP-145), so the aerodynamic force is m·f (plus thrust) and

    C_Y = (m·f_y − T_y)/(q̄S),   C_Z = (m·f_z − T_z)/(q̄S)      (body FRD)
    C_X = (m·f_x − T_x)/(q̄S)

with T the thrust at the CG (the ``thrust`` input). Without a thrust input
C_X is not measured (m·f_x holds the thrust) and T_y = T_z = 0 is taken.

Moments, from Euler's equations about the CG with the model's inertia I:

    I·ω̇ + ω × (I·ω) − M_T = q̄S·(b·C_l, c̄·C_m, b·C_n)

with M_T the thrust moment (0 without a thrust input: C_m then carries it).

with ω̇ from :class:`~aerostate_ros.estimation.kinematics.AngularAccelerationFit`
(engine gyroscopic moments are neglected).

Noise (1σ, what the filter's R uses): white sensor noise carried through
these formulas, plus a configured model-and-input error per coefficient.
"""

from __future__ import annotations

import math

from aerostate_ros.model.aircraft import COEFFICIENTS
import numpy as np

INDEX = {name: i for i, name in enumerate(COEFFICIENTS)}


class CoefficientExtractor:
    """Measured (C_X … C_n) and their variances from specific force, rates and ω̇."""

    def __init__(self, model):
        geometry, mass = model.geometry, model.mass
        self.mass = mass.mass_kg
        self.area = geometry.area_m2
        self.span = geometry.span_m
        self.chord = geometry.chord_m
        self.Ixx, self.Iyy, self.Izz, self.Ixz = mass.Ixx, mass.Iyy, mass.Izz, mass.Ixz

    def moments(self, w, wdot):
        """I·ω̇ + ω × (I·ω), N·m, with I = [[Ixx, 0, −Ixz], [0, Iyy, 0], [−Ixz, 0, Izz]]."""
        p, q, r = w
        Ixx, Iyy, Izz, Ixz = self.Ixx, self.Iyy, self.Izz, self.Ixz
        Iw = (Ixx * p - Ixz * r, Iyy * q, Izz * r - Ixz * p)
        return (Ixx * wdot[0] - Ixz * wdot[2] + q * Iw[2] - r * Iw[1],
                Iyy * wdot[1] + r * Iw[0] - p * Iw[2],
                Izz * wdot[2] - Ixz * wdot[0] + p * Iw[1] - q * Iw[0])

    def measure(self, qbar: float, specific_force, rates, angular_accel,
                thrust=None) -> np.ndarray:
        """
        Return the six coefficients, NaN where not measured.

        Not measured: C_X without ``thrust`` (a :class:`~aerostate_ros.records.Thrust`), the
        moments until ω̇ exists.
        """
        qs = qbar * self.area
        out = np.full(6, math.nan)
        if thrust is None:
            force = self.mass / (qbar * self.area)
            out[1] = force * specific_force[1]
            out[2] = force * specific_force[2]
        else:
            force = thrust.force
            out[0] = (self.mass * specific_force[0] - force[0]) / qs
            out[1] = (self.mass * specific_force[1] - force[1]) / qs
            out[2] = (self.mass * specific_force[2] - force[2]) / qs
        if angular_accel is not None:
            L, M, N = self.moments(rates, angular_accel)
            if thrust is not None:
                moment = thrust.moment
                L, M, N = L - moment[0], M - moment[1], N - moment[2]
            out[3] = L / (qs * self.span)
            out[4] = M / (qs * self.chord)
            out[5] = N / (qs * self.span)
        return out

    def variances(self, qbar: float, accel_noise: float, angular_accel_noise: float) -> np.ndarray:
        """White-noise variance of each coefficient's measurement (sensor part only)."""
        qs = qbar * self.area
        force = (self.mass * accel_noise / qs) ** 2
        roll = (math.hypot(self.Ixx, self.Ixz) * angular_accel_noise / (qs * self.span)) ** 2
        pitch = (self.Iyy * angular_accel_noise / (qs * self.chord)) ** 2
        yaw = (math.hypot(self.Izz, self.Ixz) * angular_accel_noise / (qs * self.span)) ** 2
        return np.array([force, force, force, roll, pitch, yaw])


__all__ = ['CoefficientExtractor', 'INDEX']
