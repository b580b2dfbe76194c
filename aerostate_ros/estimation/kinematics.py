"""
The motion inputs of the flow-state model from air data and IMU: α, β, V and their rates.

Eq. 3 needs α̇ (x0 is evaluated at α − τ2·α̇) and Eq. 9–10 need β̇; the
vanes are too noisy to differentiate (0.15° at 100 Hz gives ~30°/s of
noise). :class:`AirDataTracker` gets them from the kinematic relation
instead. In the body frame, for air at rest or in a steady wind,

    dv/dt = f + g − ω × v          (v air-relative velocity at the CG)
    dg/dt = −ω × g                 (gravity is fixed in the Earth frame)

with f the specific force (accelerometer) and ω the body rates (gyro). The
tracker is a Kalman filter on (v, g): the IMU drives the prediction, the
air-data head (pitot and vanes, boom-corrected) corrects it, and the
gravity vector — unknown without an attitude source — is estimated as the
part of dv/dt that the accelerometer does not see. α̇ and β̇ then follow
from dv/dt without any differencing:

    α̇ = (u·ẇ − w·u̇)/(u² + w²)
    β̇ = (v̇·(u² + w²) − v·(u·u̇ + w·ẇ)) / (V²·√(u² + w²))

Their noise is that of the gyro and accelerometer, their lag that of the
gravity estimate, which moves only as fast as the attitude (α itself keeps
the vane bias).

The angular accelerations of the moment equations have no such relation
(they are what the moments cause): :class:`AngularAccelerationFit` takes
them from a causal Savitzky–Golay fit of the gyro samples.
"""

from __future__ import annotations

from functools import lru_cache
import math

from aerostate_ros.estimation.aid_source import innovation_test_ratio
from aerostate_ros.model.base import MIN_AIRSPEED_MPS
from filterpy.kalman import ExtendedKalmanFilter
import numpy as np
from scipy.signal import savgol_coeffs

AIR_DATA_NAMES = ('airspeed', 'alpha', 'beta')


def skew(w) -> np.ndarray:
    """Return the cross-product matrix [w×] of w: [w×] @ v = w × v."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def cross(a, b):
    """Return a × b for 3-sequences, as a tuple (numpy's cross costs ~10 µs per call)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def specific_force_at_cg(f, w, w_dot, r) -> tuple:
    """
    Return the specific force at the CG of an accelerometer at ``r`` from it (body FRD).

    A point at r on a rigid body accelerates by ω̇ × r + ω × (ω × r) more
    than the CG: f_cg = f_r − ω̇ × r − ω × (ω × r).
    """
    tangential = cross(w_dot, r)
    centripetal = cross(w, cross(w, r))
    return (f[0] - tangential[0] - centripetal[0], f[1] - tangential[1] - centripetal[1],
            f[2] - tangential[2] - centripetal[2])


def rotation_and_integral(w, h: float):
    """
    R = exp(−[ω×]h) and Γ = ∫₀ʰ exp(−[ω×]s) ds, ω held (Rodrigues' formula).

    With θ = |ω|h and K = [ω×]/|ω|:
        R = I − sin θ·K + (1 − cos θ)·K²
        Γ = h·I − (1 − cos θ)/|ω|·K + (h − sin θ/|ω|)·K²
    """
    rate = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    eye = np.eye(3)
    if rate * h < 1e-9:
        return eye, h * eye
    K = skew(w) / rate
    K2 = K @ K
    theta = rate * h
    s, c = math.sin(theta), math.cos(theta)
    return eye - s * K + (1.0 - c) * K2, h * eye - ((1.0 - c) / rate) * K + (h - s / rate) * K2


def angles(v):
    """(V, α, β) of a body velocity v = (u, v, w)."""
    u, side, w = v
    V = math.sqrt(u * u + side * side + w * w)
    beta = math.asin(max(-1.0, min(1.0, side / V))) if V > 0.0 else 0.0
    return V, math.atan2(w, u), beta


def angles_jacobian(v) -> np.ndarray:
    """∂(V, α, β)/∂(u, v, w)."""
    u, side, w = v
    uw2 = u * u + w * w
    V2 = uw2 + side * side
    V = math.sqrt(V2)
    uw = math.sqrt(uw2)
    return np.array([
        [u / V, side / V, w / V],
        [-w / uw2, 0.0, u / uw2],
        [-u * side / (V2 * uw), uw / V2, -side * w / (V2 * uw)],
    ])


class AirDataTracker:
    """
    Kalman filter of the air-relative velocity v and body-axis gravity g (6 states).

    Prediction over an interval h with the mean ω̄ and f̄ of the IMU over it:

        [v; g] ← [[R, h·R], [0, R]]·[v; g] + [Γ; 0]·f̄,   R, Γ from :func:`rotation_and_integral`

    (gravity turns with R and feeds v through ∫R·R = h·R). The IMU is taken
    as linear in time between its samples; up to an air-data stamp between
    two samples, where the next one is not known yet, the line through the
    last two is extrapolated, at most one sample interval (then held: an IMU
    gap must not run the line off). A zero-order hold instead would lag α by
    half an IMU interval times α̇ (0.15° at 60°/s and 200 Hz). Process noise,
    per second so that it does not change with the IMU rate: σ_f²·h on v
    (white specific-force error of density σ_f integrated over the
    interval: a velocity random walk), σ_g²·h on g (random walk that also
    absorbs accelerometer bias). Measurement: the
    air-data head at ``boom`` r sees v + ω × r, read as (V, α, β) with
    independent pitot and vane noise; each is gated on its own.
    """

    def __init__(self, settings):
        self._kf = ExtendedKalmanFilter(dim_x=6, dim_z=3)
        self._F = np.eye(6)
        self._B = np.zeros((6, 3))
        self._H = np.zeros((3, 6))
        self._Q = np.zeros((6, 6))
        self._Q_diagonal = self._Q.reshape(-1)[::7]
        self.configure(settings)
        self.t = None

    def configure(self, settings) -> None:
        self.boom = tuple(settings.air_data_lever_arm_m)
        self.sigma_f = settings.specific_force_process_noise_mps2
        self.sigma_g = settings.gravity_random_walk_mps2
        self.R = np.diag([settings.airspeed_noise_mps ** 2, settings.vane_noise_rad ** 2,
                          settings.vane_noise_rad ** 2])
        self.gate = settings.gate

    @property
    def initialized(self) -> bool:
        return self.t is not None

    @property
    def imu_t(self) -> float:
        """Stamp of the last IMU sample taken."""
        return self._sample_t

    def initialize(self, t: float, airspeed: float, alpha: float, beta: float,
                   rates, specific_force) -> None:
        """
        Start at the measured air data and an IMU sample at ``t``.

        Gravity from level, unaccelerated flight (g = −f).
        """
        ca, cb = math.cos(alpha), math.cos(beta)
        v_boom = (airspeed * ca * cb, airspeed * math.sin(beta), airspeed * math.sin(alpha) * cb)
        v = np.subtract(v_boom, cross(rates, self.boom))
        jac = np.linalg.inv(angles_jacobian(v))
        self._kf.x = np.concatenate((v, -np.asarray(specific_force, dtype=float)))
        P = np.zeros((6, 6))
        P[:3, :3] = jac @ self.R @ jac.T
        P[3:, 3:] = np.eye(3) * 3.0 ** 2      # an unknown load factor of ±0.3 g
        self._kf.P = P
        self.t = t
        self._sample_t = t
        self._sample = np.concatenate((rates, specific_force)).astype(float)
        self._slope = np.zeros(6)
        self._interval = 0.0

    def reset_velocity(self, airspeed: float, alpha: float, beta: float,
                       gravity_in_doubt: bool = False) -> None:
        """
        Take the velocity from an air-data sample now.

        This happens after a gap, or a sustained shift the gate would otherwise reject for good;
        gravity and its uncertainty are kept, the uncertainty widened by ±0.3 g when
        ``gravity_in_doubt`` (after a sustained shift: the tracker was wrong, and the gravity it
        estimated with the wrong velocity may be too).
        """
        ca, cb = math.cos(alpha), math.cos(beta)
        v_boom = (airspeed * ca * cb, airspeed * math.sin(beta), airspeed * math.sin(alpha) * cb)
        v = np.subtract(v_boom, cross(self._imu_line(self.t)[:3], self.boom))
        jac = np.linalg.inv(angles_jacobian(v))
        kf = self._kf
        kf.x = np.concatenate((v, kf.x[3:]))
        P = kf.P.copy()
        P[:3, :] = 0.0
        P[:, :3] = 0.0
        P[:3, :3] = jac @ self.R @ jac.T
        if gravity_in_doubt:
            P[3:, 3:] += np.eye(3) * 3.0 ** 2
        kf.P = P

    def bridge_gap(self, t: float, rates, specific_force) -> None:
        """
        Take up the IMU again at ``t`` after a gap in which nothing measured the motion.

        A prediction across the gap would integrate the last sample over all of it. Start again as
        :meth:`initialize` does from the velocity held and this IMU sample, but keep the gravity
        estimate, its uncertainty widened by ±0.3 g (the attitude may have changed): initialize's g
        = −f assumes unaccelerated flight, wrong by g's in a manoeuvre. The next air data set the
        velocity (the estimator resets it after an air-data gap).
        """
        V, alpha, beta = angles(self._boom_velocity(self._kf.x, self._sample[:3]))
        gravity, gravity_cov = self._kf.x[3:].copy(), self._kf.P[3:, 3:].copy()
        self.initialize(t, V, alpha, beta, rates, specific_force)
        self._kf.x[3:] = gravity
        self._kf.P[3:, 3:] = gravity_cov + np.eye(3) * 3.0 ** 2

    def divergence(self) -> str | None:
        """
        Return why the tracker has diverged, or None.

        Divergence: a non-finite mean or covariance, or a speed below 1 m/s (it only runs on air
        data with enough dynamic pressure).
        """
        x, P = self._kf.x, self._kf.P
        if not math.isfinite(x.sum() + P.sum()):        # NaN and ±inf propagate
            return 'non-finite velocity, gravity or covariance'
        speed = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        if speed < 1.0:
            return f'speed {speed:.3g} m/s'
        return None

    def _imu_line(self, t: float) -> np.ndarray:
        """
        Return (ω, f) at t on the line through the last two IMU samples.

        At most one interval beyond the last, then held.
        """
        return self._sample + min(t - self._sample_t, self._interval) * self._slope

    def add_imu(self, t: float, rates, specific_force) -> None:
        """Predict to the stamp of a new IMU sample, the IMU linear up to it."""
        sample = np.concatenate((rates, specific_force)).astype(float)
        if t > self.t:
            self._predict(t, 0.5 * (self._imu_line(self.t) + sample))
        if t > self._sample_t:
            self._interval = t - self._sample_t
            self._slope = (sample - self._sample) / self._interval
        self._sample, self._sample_t = sample, t

    def predict(self, t: float) -> None:
        """Predict to ``t`` (an air-data stamp) on the extrapolated IMU line."""
        if t > self.t:
            self._predict(t, 0.5 * (self._imu_line(self.t) + self._imu_line(t)))

    def _predict(self, t: float, mean) -> None:
        h = t - self.t
        R, gamma = rotation_and_integral(mean[:3], h)
        F, B = self._F, self._B
        F[:3, :3] = R
        F[:3, 3:] = h * R
        F[3:, 3:] = R
        B[:3, :] = gamma
        kf = self._kf
        kf.F, kf.B = F, B
        q_v = self.sigma_f ** 2 * h
        q_g = self.sigma_g ** 2 * h
        self._Q_diagonal[:] = (q_v, q_v, q_v, q_g, q_g, q_g)
        kf.Q = self._Q
        kf.predict(u=mean[3:])
        self.t = t

    def _boom_velocity(self, x, rates):
        return x[:3] + np.array(cross(rates, self.boom))

    def update(self, airspeed: float, alpha: float, beta: float):
        """
        Gate and fuse one air-data sample at the current time.

        Returns (innovations, their variances, test ratios, fused flags), lists in
        :data:`AIR_DATA_NAMES` order; the test ratio is the aid sources' one
        (:func:`~aerostate_ros.estimation.aid_source.innovation_test_ratio`), each
        component gated on its own.
        """
        kf = self._kf
        v_boom = self._boom_velocity(kf.x, self._imu_line(self.t)[:3])
        predicted = angles(v_boom)
        H = self._H
        H[:, :3] = angles_jacobian(v_boom)
        z = np.array([airspeed, alpha, beta])
        y = z - predicted
        S = H @ kf.P @ H.T + self.R
        ratios = innovation_test_ratio(y, np.diag(S), self.gate)
        keep = ratios <= 1.0
        if keep.all():
            hx = np.asarray(predicted)
            kf.update(z, lambda _x: H, lambda _x: hx, R=self.R)
        elif keep.any():
            rows = np.flatnonzero(keep)
            Hk = H[rows]
            hx = np.asarray(predicted)[rows]
            kf.update(z[rows], lambda _x: Hk, lambda _x: hx, R=self.R[np.ix_(rows, rows)])
        return y.tolist(), np.diag(S).tolist(), ratios.tolist(), keep.tolist()

    def _velocity_and_rate(self, rates, specific_force):
        """
        Return (u, v, w, u̇, v̇, ẇ, u² + w², V²) of the state now: dv/dt = f + g − ω × v.

        u² + w² is floored: the tracker's speed is checked (:meth:`divergence`), the floor
        only keeps a step that is about to be caught from dividing by zero.
        """
        u, side, w, g_x, g_y, g_z = self._kf.x.tolist()
        wxv = cross(rates, (u, side, w))
        du = specific_force[0] + g_x - wxv[0]
        dv = specific_force[1] + g_y - wxv[1]
        dw = specific_force[2] + g_z - wxv[2]
        uw2 = max(u * u + w * w, MIN_AIRSPEED_MPS ** 2)
        return u, side, w, du, dv, dw, uw2, uw2 + side * side

    def motion(self, rates, specific_force):
        """(V, α, β, α̇, β̇) at the CG now, from the state and dv/dt = f + g − ω × v."""
        u, side, w, du, dv, dw, uw2, V2 = self._velocity_and_rate(rates, specific_force)
        V = math.sqrt(V2)
        alpha_dot = (u * dw - w * du) / uw2
        beta_dot = (dv * uw2 - side * (u * du + w * dw)) / (V2 * math.sqrt(uw2))
        beta = math.asin(max(-1.0, min(1.0, side / max(V, MIN_AIRSPEED_MPS))))
        return V, math.atan2(w, u), beta, alpha_dot, beta_dot

    def motion_std(self, rates, specific_force, accel_noise: float, gyro_noise: float):
        """
        Return the 1σ of (V, α, β, α̇, β̇) of :meth:`motion`, linearized.

        σ² = J·P·Jᵀ + σ_f²·J_f·J_fᵀ + σ_ω²·J_ω·J_ωᵀ: J = ∂(V, α, β, α̇, β̇)/∂(v, g)
        on the tracker's covariance P, and the white noise of the accelerometer
        (σ_f, m/s²) and gyro (σ_ω, rad/s) of the one sample the rates are taken
        from (dv/dt = f + g − ω × v).
        """
        u, side, w, du, dv, dw, uw2, V2 = self._velocity_and_rate(rates, specific_force)
        p, q, r = rates
        s = math.sqrt(uw2)
        D = V2 * s
        alpha_dot = (u * dw - w * du) / uw2
        beta_dot = (dv * uw2 - side * (u * du + w * dw)) / D
        # the rates by (u, v, w) at fixed dv/dt, and by dv/dt (a_d, b_d)
        a_v = (dw / uw2 - 2.0 * u * alpha_dot / uw2, 0.0, -du / uw2 - 2.0 * w * alpha_dot / uw2)
        a_d = (-w / uw2, 0.0, u / uw2)
        dD = (2.0 * u * s + V2 * u / s, 2.0 * side * s, 2.0 * w * s + V2 * w / s)
        dN = (2.0 * u * dv - side * du, -(u * du + w * dw), 2.0 * w * dv - side * dw)
        b_v = tuple((n - beta_dot * d) / D for n, d in zip(dN, dD))
        b_d = (-side * u / D, uw2 / D, -side * w / D)
        # rows of J: ∂(V, α, β)/∂v (angles_jacobian), then α̇, β̇ through
        # dv/dt = f + g − ω × v: ∂/∂v = −[ω×], ∂/∂g = ∂/∂f = I, ∂/∂ω = [v×]
        V = math.sqrt(V2)
        rows = [[u / V, side / V, w / V, 0.0, 0.0, 0.0],
                [-w / uw2, 0.0, u / uw2, 0.0, 0.0, 0.0],
                [-u * side / D, s / V2, -side * w / D, 0.0, 0.0, 0.0]]
        for by_v, by_d in ((a_v, a_d), (b_v, b_d)):
            rows.append([by_v[0] - by_d[1] * r + by_d[2] * q, by_v[1] + by_d[0] * r - by_d[2] * p,
                         by_v[2] - by_d[0] * q + by_d[1] * p, by_d[0], by_d[1], by_d[2]])
        J = np.array(rows)
        variance = ((J @ self._kf.P) * J).sum(axis=1).tolist()     # diag(J·P·Jᵀ)
        sigma = [math.sqrt(max(v, 0.0)) for v in variance]
        for i, by_d in ((3, a_d), (4, b_d)):
            by_gyro = cross((u, side, w), by_d)      # the row (∂/∂d)·[v×], negated
            sensor = accel_noise ** 2 * (by_d[0] ** 2 + by_d[1] ** 2 + by_d[2] ** 2) + (
                gyro_noise ** 2 * (by_gyro[0] ** 2 + by_gyro[1] ** 2 + by_gyro[2] ** 2))
            sigma[i] = math.sqrt(max(variance[i], 0.0) + sensor)
        return tuple(sigma)


# The most gyro samples the angular-acceleration fit holds (1 s at 1 kHz).
MAX_FIT_SAMPLES = 1024


@lru_cache(maxsize=64)
def _savgol_unit(count: int, order: int) -> tuple:
    """Return (coefficients, norm) of the causal derivative fit over ``count`` samples 1 apart."""
    unit = savgol_coeffs(count, order, deriv=1, delta=1.0, pos=count - 1, use='dot')
    return unit, float(np.sqrt(np.sum(unit ** 2)))


class AngularAccelerationFit:
    """
    dω/dt from the gyro samples of the last ``window_s``: a causal Savitzky–Golay fit.

    A polynomial of order ``order`` is fitted by least squares (scipy's
    savgol_coeffs) to the samples no older than ``window_s`` before the
    newest and differentiated at the newest one, so it uses no future data.
    The window is in seconds: at 200 Hz 0.1 s holds 21 samples, at 50 Hz 6,
    so a rate changes the sample count, not the time span (at least
    ``order + 2`` samples are taken, a wider span when the rate is too low
    for the window: the replays refuse a span more than
    :data:`aerostate_ros.estimation.settings.FIT_SPAN_STRETCH` times the window
    beforehand, see :func:`aerostate_ros.inputs.rate_problem`; at most
    :data:`MAX_FIT_SAMPLES`). Samples are taken as equally spaced at the
    window's mean interval. For order ≥ 2 it is exact on rates that are
    locally quadratic, i.e. no lag at low frequency; the price is noise: the
    derivative's σ is ``noise_gain`` × the gyro's σ (≈ 28/s for 0.1 s,
    order 2, 200 Hz). A linear fit (order 1) is quiet but lags half its
    window. The choice of the packaged window and order: ``doc/design.md``.
    """

    def __init__(self, window_s: float, order: int):
        self.window_s = float(window_s)
        self.order = int(order)
        self.min_samples = self.order + 2
        self.reset()

    def reset(self) -> None:
        # each sample is stored twice (k and k + M) so the newest n are one contiguous slice
        self._rates = np.zeros((2 * MAX_FIT_SAMPLES, 3))
        self._stamps = np.zeros(2 * MAX_FIT_SAMPLES)
        self._count = 0
        self._samples = None           # samples in the window at the last fit's mean interval
        self._unit_gain = math.nan

    def noise_gain(self, interval_s: float) -> float:
        """σ(dω/dt)/σ(ω) of the last fit, for samples ``interval_s`` apart, 1/s."""
        return self._unit_gain / interval_s

    def push(self, t: float, rates):
        """
        Add a gyro sample; return (dω/dt, mean sample interval), or None until it can fit.

        The fit takes n = round(``window_s`` / mean interval) + 1 samples, the mean interval that
        of the previous fit's samples (all so far until then), so that the count holds steady
        under stamp jitter; n is at least ``order + 2`` and at most :data:`MAX_FIT_SAMPLES`.
        """
        M = MAX_FIT_SAMPLES
        slot = self._count % M
        self._rates[slot] = rates
        self._rates[slot + M] = rates
        self._stamps[slot] = t
        self._stamps[slot + M] = t
        self._count += 1
        held = min(self._count, M)
        if held < 2:
            return None
        end = slot + M + 1
        stamps = self._stamps
        span = held if self._samples is None else min(self._samples, held)
        interval = (t - stamps[end - span]) / (span - 1)
        if interval <= 0.0:
            return None
        samples = min(max(int(math.floor(self.window_s / interval + 0.5)) + 1,
                          self.min_samples), M)
        if samples > held:
            return None
        self._samples = samples
        interval = (t - stamps[end - samples]) / (samples - 1)
        unit, self._unit_gain = _savgol_unit(samples, self.order)
        return unit @ self._rates[end - samples:end] / interval, interval


__all__ = ['AIR_DATA_NAMES', 'AirDataTracker', 'AngularAccelerationFit', 'MAX_FIT_SAMPLES',
           'angles',
           'angles_jacobian', 'cross', 'rotation_and_integral', 'skew', 'specific_force_at_cg']
