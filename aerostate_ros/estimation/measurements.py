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
    """
    Measured (C_X … C_n) and their variances from specific force, rates and ω̇.

    The one reduction of sensors to coefficients: the estimator's, sample by
    sample (:meth:`measure`), and the whole-record reduction of
    :mod:`aerostate_ros.sim.consistency` and identification, on arrays
    (:meth:`coefficients`).
    """

    def __init__(self, model):
        self._set(model.geometry, model.mass)

    @classmethod
    def of(cls, geometry, mass) -> 'CoefficientExtractor':
        """Return the extractor of a :class:`Geometry` and :class:`MassProperties`."""
        extractor = cls.__new__(cls)
        extractor._set(geometry, mass)
        return extractor

    def _set(self, geometry, mass) -> None:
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

    def coefficients(self, qbar, specific_force, rates, angular_accel, thrust=None) -> list:
        """
        Return [C_X, C_Y, C_Z, C_l, C_m, C_n] (module docstring), NaN where not measured.

        The arguments are floats (q̄, Pa) and 3-sequences (f, ω, ω̇, body FRD), or
        component-wise equally long arrays (q̄ (N,), the sequences of (N,) arrays), which give
        (N,) arrays. ``thrust``: (force, moment) at the CG, 3-sequences, or None (no thrust
        input: C_X is not measured and T_y = T_z = 0). Not measured either: the moments when
        ``angular_accel`` is None.
        """
        qs = qbar * self.area
        f = specific_force
        if thrust is None:
            k = self.mass / qs
            # NaN of f[0]'s kind: a float, or an array of NaN
            out = [f[0] * math.nan, k * f[1], k * f[2]]
        else:
            force = thrust[0]
            out = [(self.mass * f[i] - force[i]) / qs for i in range(3)]
        if angular_accel is None:
            return out + [qs * math.nan] * 3
        L, M, N = self.moments(rates, angular_accel)
        if thrust is not None:
            moment = thrust[1]
            L, M, N = L - moment[0], M - moment[1], N - moment[2]
        return out + [L / (qs * self.span), M / (qs * self.chord), N / (qs * self.span)]

    def measure(self, qbar: float, specific_force, rates, angular_accel,
                thrust=None) -> np.ndarray:
        """
        Return the six coefficients of one sample (:meth:`coefficients`), NaN where not measured.

        ``thrust``: a :class:`~aerostate_ros.records.Thrust`, or None.
        """
        return np.array(self.coefficients(
            qbar, specific_force, rates, angular_accel,
            None if thrust is None else (thrust.force, thrust.moment)))

    def variances(self, qbar: float, accel_noise: float, angular_accel_noise: float) -> np.ndarray:
        """White-noise variance of each coefficient's measurement (sensor part only)."""
        qs = qbar * self.area
        force = (self.mass * accel_noise / qs) ** 2
        roll = (math.hypot(self.Ixx, self.Ixz) * angular_accel_noise / (qs * self.span)) ** 2
        pitch = (self.Iyy * angular_accel_noise / (qs * self.chord)) ** 2
        yaw = (math.hypot(self.Izz, self.Ixz) * angular_accel_noise / (qs * self.span)) ** 2
        return np.array([force, force, force, roll, pitch, yaw])


__all__ = ['CoefficientExtractor', 'INDEX']
