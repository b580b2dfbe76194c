"""The online flow-state estimator: sensor records in, :class:`Estimate` out.

Pipeline, per record, in stamp order (each input is used at its own stamp):

* ``AirData`` (100 Hz): the :class:`~aerostate_ros.estimation.kinematics.AirDataTracker`
  (Kalman filter of the body velocity and gravity, driven by the IMU)
  predicts to the stamp and fuses pitot airspeed and the boom-corrected
  vanes, each gated on its own.
* ``DynamicPressure``: with the air-data airspeed of the same instant it
  gives the density ρ = 2q̄/V², low-passed (``density_time_constant_s``);
  q̄ = ½ρV̂² then uses the tracker's smooth airspeed V̂. Without this topic
  ρ is ``density_kgpm3``.
* ``Controls`` (50 Hz): extrapolated linearly from the last two samples (at
  most one interval ahead). Holding them instead lags the surfaces by half
  an interval, 10 ms, and with the elevator power of the model
  (C_mδe = −0.9, C_Zδe = −0.6) that was the largest error of the pitch-ups:
  x RMSE 0.009 with a hold, 0.003 with the extrapolation (bundled bags).
* ``ImuSample`` (200 Hz) drives the output: the tracker predicts to the
  stamp and gives (V, α, β) and, from the kinematic relation, (α̇, β̇); the
  gyro gives (p, q, r) and, through a causal Savitzky–Golay fit, ω̇; the
  coefficients measured from specific force and Euler's equations
  (:class:`~aerostate_ros.estimation.measurements.CoefficientExtractor`)
  are gated and fused by the
  :class:`~aerostate_ros.estimation.filter.FlowStateFilter` (EKF on the flow
  states and one bias per fused coefficient), whose prediction is the
  model's exact step from the previous IMU stamp. One :class:`Estimate`
  per IMU sample.

Fused by default: C_Z (it carries x: ∂C_Z/∂x ≈ −1.6 at 40°) and C_l (the
only measurement of C_l^vor). C_m can be fused too (``fused_coefficients``)
but is not by default: ∂C_m/∂x is ten times smaller and its measurement
carries the angular-acceleration noise, and on the bundled pitch-up bags
fusing it made the x RMSE 2.4–6× worse.

Gating (PX4 EKF2 style): test ratio = innovation²/(gate²·S); a measurement
with test ratio > 1 is rejected and counted; one rejected for
``rejection_timeout_s`` restarts the filter. Stale air data (older than
``air_data_timeout_s`` at an IMU stamp) makes the filter predict only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aerostate_ros import records
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation.filter import FlowStateFilter, ProcessNoise
from aerostate_ros.estimation.kinematics import (AIR_DATA_NAMES, AirDataTracker,
                                                 AngularAccelerationFit)
from aerostate_ros.estimation.measurements import CoefficientExtractor
from aerostate_ros.estimation.settings import EstimatorSettings
from aerostate_ros.estimation.smoother import rts_smooth
from aerostate_ros.model.aircraft import COEFFICIENTS
from aerostate_ros.model.base import Inputs

INPUT_NAMES = ("air_data", "dynamic_pressure", "imu", "controls")
_RECORD_INPUT = {records.AirData: "air_data", records.DynamicPressure: "dynamic_pressure",
                 records.ImuSample: "imu", records.Controls: "controls"}
# A dynamic-pressure sample pairs with the air-data sample of the same instant.
_SAME_INSTANT_S = 1e-4


@dataclass
class Estimate:
    """One filter output, SI units, radians, body FRD.

    ``coefficients`` are the model's C_X … C_n (COEFFICIENTS order) at the
    estimated state; ``measured`` those extracted from the sensors (NaN
    where not measured: C_X always, the moments until the angular-
    acceleration fit has filled); ``quasi_steady`` the model's coefficients
    with the flow states at their static values (x = x0(α), C_l^vor its
    steady value at β), same motion and control terms — the conventional
    quasi-steady model. ``innovations``/``test_ratios``/``rejected`` hold
    the fused coefficients of this step and the latest air-data update
    (airspeed, alpha, beta). ``margin`` is the stall/breakdown margin:
    the estimated x itself, the fraction of the attached value x = 1 that
    remains (1 attached, 0 fully separated / burst at the apex).
    ``stale`` names the inputs older than their timeout; ``biases`` (and
    ``bias_std``) the estimated measurement bias of each fused coefficient
    (C_meas = C + bias).
    """

    t: float
    alpha: float
    beta: float
    airspeed: float
    qbar: float
    alpha_dot: float
    beta_dot: float
    state_names: tuple
    state: np.ndarray
    state_rate: np.ndarray
    state_std: np.ndarray
    coefficients: np.ndarray
    measured: np.ndarray
    quasi_steady: np.ndarray
    innovations: dict
    test_ratios: dict
    rejected: dict
    margin: float
    stale: tuple = field(default=())
    biases: dict = field(default_factory=dict)
    bias_std: dict = field(default_factory=dict)


def _usable(name: str, record) -> bool:
    """Finite values (and a positive airspeed and pressure)."""
    isfinite = math.isfinite
    if name == "imu":
        w, f = record.angular_velocity, record.linear_acceleration
        return all(isfinite(v) for v in (w[0], w[1], w[2], f[0], f[1], f[2]))
    if name == "air_data":
        v = record.velocity
        return all(isfinite(c) for c in (v[0], v[1], v[2])) and bool(v[0] or v[1] or v[2])
    if name == "dynamic_pressure":
        return isfinite(record.pascal) and record.pascal > 0.0
    return all(isfinite(v) for v in (record.elevator, record.aileron, record.rudder))


def require_aircraft(model) -> None:
    """The estimator measures coefficients with mass, inertia and reference geometry."""
    if not all(hasattr(model, a) for a in ("geometry", "mass", "output_jacobian")) or tuple(
            model.output_names) != COEFFICIENTS:
        name = getattr(model, "name", type(model).__name__)
        raise AerostateError(f"{name}: the estimator needs an aircraft model (mass, inertia, "
                             f"reference geometry, six body coefficients), "
                             f"not a {type(model).__name__}")


class FlowStateEstimator:
    """Estimates the Goman–Khrabrov flow states of an aircraft from its sensor records.

    ``process(record)`` takes one :class:`~aerostate_ros.records.AirData`,
    :class:`~aerostate_ros.records.DynamicPressure`,
    :class:`~aerostate_ros.records.ImuSample` or
    :class:`~aerostate_ros.records.Controls` (in stamp order; an older
    record is dropped and counted) and returns the estimates it produced:
    one for an IMU sample once the filter is initialised (it needs one air-
    data sample first), none otherwise. ``keep_history=True`` records the
    filter run for :meth:`smoothed`.
    """

    def __init__(self, model, settings: EstimatorSettings, keep_history: bool = False):
        require_aircraft(model)
        settings.validate()
        self.model = model
        self.settings = settings
        self.keep_history = keep_history
        self._extractor = CoefficientExtractor(model)
        self._fused = tuple(settings.fused_coefficients)
        self._fused_rows = np.array([COEFFICIENTS.index(n) for n in self._fused])
        self._configure(settings)
        self._health = self._new_health()
        self._start()

    # -- configuration -------------------------------------------------------------
    def _configure(self, settings) -> None:
        names = self.model.state_names
        self._process_noise = ProcessNoise(
            self.model, [getattr(settings, f"{n}_process_noise") for n in names],
            math.radians(settings.x_target_noise_deg), settings.x_rate_noise)
        self._initial_std = np.array([getattr(settings, f"{n}_initial_std") for n in names])
        self._bias_std = np.array([getattr(settings, f"{n}_bias_std") for n in self._fused])
        self._bias_noise = np.array([getattr(settings, f"{n}_bias_random_walk")
                                     for n in self._fused])
        self._model_var = np.array([getattr(settings, f"{n}_model_std") ** 2 for n in self._fused])
        self._gate2 = settings.gate ** 2
        self._timeouts = {name: settings.timeout_s(name) for name in INPUT_NAMES}

    def update_settings(self, **changes) -> None:
        """Change run-time settings (noise, gate, thresholds, timeouts) without a restart."""
        new = self.settings.with_changes(**changes)
        fixed = new.changed_structure(self.settings)
        if fixed:
            raise AerostateError(f"{fixed[0]}: cannot change while the estimator runs "
                                 f"(restart it with the new value)")
        self.settings = new
        self._configure(new)
        self._tracker.configure(new)
        self._filter.process_noise = self._process_noise
        self._filter.bias_noise = self._bias_noise

    def _new_health(self) -> dict:
        return {
            "records": {name: 0 for name in INPUT_NAMES},
            "invalid_records": {name: 0 for name in INPUT_NAMES},
            "dropped_out_of_order": 0,
            "estimates": 0,
            "fused": {name: 0 for name in self._fused + AIR_DATA_NAMES},
            "rejected": {name: 0 for name in self._fused + AIR_DATA_NAMES},
            "stale": {name: 0 for name in INPUT_NAMES},
            "predict_only": 0,
            "resets": 0,
            "reinitialisations": 0,
        }

    def _start(self) -> None:
        s = self.settings
        self._tracker = AirDataTracker(s)
        self._fit = AngularAccelerationFit(s.angular_accel_window, s.angular_accel_order)
        self._filter = FlowStateFilter(self.model, self._fused, self._process_noise,
                                       self._bias_noise, keep_history=self.keep_history)
        self._filter_ready = False
        self._t = None
        self._last = {}               # input name -> latest record
        self._controls_before = None
        self._pressure_pending = None
        self._density = None
        self._density_t = None
        self._u_prev = None
        self._t_filter = None
        self._air_report = ({}, {}, {})
        self._rejected_since = [math.inf] * len(self._fused)   # start of a run of rejections
        self._times = []

    def reset(self) -> None:
        """Forget everything; re-initialise from the next valid data."""
        self._start()
        self._health["resets"] += 1

    @property
    def flow_filter(self):
        """The :class:`~aerostate_ros.estimation.filter.FlowStateFilter` (benchmarks, analysis)."""
        return self._filter

    @property
    def health(self) -> dict:
        """Counters: records per input, invalid and out-of-order ones dropped, fusions and
        rejections per measurement, IMU steps with a stale input, predict-only steps, resets,
        re-initialisations (numerical failure or a coefficient gated out for
        ``rejection_timeout_s``); and ``initialized``."""
        out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in self._health.items()}
        out["initialized"] = self._filter_ready
        return out

    # -- records ---------------------------------------------------------------------------
    def process(self, record) -> list:
        """Advance to ``record.t`` and use the record; returns 0 or 1 :class:`Estimate`."""
        name = _RECORD_INPUT.get(type(record))
        if name is None:
            raise AerostateError(f"estimator: cannot use a {type(record).__name__} record")
        if not (math.isfinite(record.t) and _usable(name, record)):
            self._health["invalid_records"][name] += 1
            return []
        if self._t is not None and record.t < self._t:
            self._health["dropped_out_of_order"] += 1
            return []
        self._t = record.t
        self._health["records"][name] += 1
        if name == "imu":
            return self._imu(record)
        if name == "air_data":
            self._air_data(record)
        elif name == "dynamic_pressure":
            self._dynamic_pressure(record)
        else:
            self._controls_before = self._last.get("controls")
        self._last[name] = record
        return []

    def _air_data(self, record) -> None:
        if self._tracker.initialized:
            self._tracker.predict(record.t)
            report = self._tracker.update(record.airspeed, record.alpha, record.beta)
            self._air_report = report
            for key, rejected in report[2].items():
                self._health["rejected" if rejected else "fused"][key] += 1
        pending = self._pressure_pending
        if pending is not None:
            self._update_density(pending, record)
            self._pressure_pending = None

    def _dynamic_pressure(self, record) -> None:
        air = self._last.get("air_data")
        if air is not None and abs(air.t - record.t) <= _SAME_INSTANT_S:
            self._update_density(record, air)
        else:
            self._pressure_pending = record

    def _update_density(self, pressure, air) -> None:
        """ρ = 2q̄/V² of one (pressure, airspeed) pair, low-passed."""
        sample = 2.0 * pressure.pascal / air.airspeed ** 2
        t = max(pressure.t, air.t)
        tau = self.settings.density_time_constant_s
        if self._density is None or tau <= 0.0:
            self._density = sample
        else:
            weight = -math.expm1(-max(t - self._density_t, 0.0) / tau)
            self._density += weight * (sample - self._density)
        self._density_t = t

    def _imu(self, record) -> list:
        t = record.t
        w = record.angular_velocity
        f = record.linear_acceleration
        fit = self._fit.push(t, w)
        self._last["imu"] = record
        tracker = self._tracker
        s = self.settings
        if not tracker.initialized:
            air = self._last.get("air_data")
            if air is None or t - air.t > s.air_data_timeout_s:
                return []
            tracker.initialize(t, air.airspeed, air.alpha, air.beta, w, f)
        else:
            tracker.add_imu(t, w, f)
        V, alpha, beta, alpha_dot, beta_dot = tracker.motion(w, f)
        elevator, aileron, rudder = self._controls_at(t)
        u = Inputs(alpha=alpha, airspeed=V, alpha_dot=alpha_dot, beta=beta, beta_dot=beta_dot,
                   p=float(w[0]), q=float(w[1]), r=float(w[2]),
                   elevator=elevator, aileron=aileron, rudder=rudder)

        stale = ()
        last, timeouts = self._last, self._timeouts
        for name in ("air_data", "dynamic_pressure", "controls"):
            latest = last.get(name)
            if latest is None and name == "air_data" or (
                    latest is not None and t - latest.t > timeouts[name]):
                stale += (name,)
                self._health["stale"][name] += 1

        filt = self._filter
        if not self._filter_ready:
            filt.initialize(self.model.steady_state(u), self._start_std(u), self._bias_std)
            self._filter_ready = True
        else:
            filt.predict(self._u_prev, u, t - self._t_filter)

        density = s.density_kgpm3 if self._density is None else self._density
        qbar = 0.5 * density * V * V
        angular_accel = None if fit is None else fit[0]
        measured = self._extractor.measure(qbar, f, w, angular_accel)
        z = measured[self._fused_rows]
        innovations, ratios, rejected = (dict(d) for d in self._air_report)
        available = [v == v for v in z.tolist()]          # not NaN
        since = self._rejected_since
        if "air_data" in stale or not any(available):
            filt.update(z, None, np.zeros(len(z), dtype=bool), None, None)
            self._health["predict_only"] += 1
        else:
            gyro = math.nan if fit is None else self._fit.noise_gain(fit[1]) * s.gyro_noise_radps
            sensor_var = self._extractor.variances(qbar, s.accel_noise_mps2, gyro)
            R = np.diag(sensor_var[self._fused_rows] + self._model_var)
            hx, H = filt.predicted_measurement(u)
            y = z - hx
            test = (y * y / (self._gate2 * filt.innovation_variance(H, R))).tolist()
            keep = [a and r <= 1.0 for a, r in zip(available, test)]
            filt.update(z, R, np.array(keep), hx, H)
            counts = self._health
            for i, (name, innovation) in enumerate(zip(self._fused, y.tolist())):
                if not available[i]:
                    since[i] = math.inf
                    continue
                innovations[name] = innovation
                ratios[name] = test[i]
                rejected[name] = not keep[i]
                if keep[i]:
                    since[i] = math.inf
                    counts["fused"][name] += 1
                else:
                    since[i] = min(since[i], t)
                    counts["rejected"][name] += 1
        if not filt.healthy() or any(t - v >= s.rejection_timeout_s for v in since):
            self._health["reinitialisations"] += 1
            filt.reinitialize(self.model.steady_state(u), self._start_std(u), self._bias_std)
            since[:] = [math.inf] * len(since)
        self._u_prev = u
        self._t_filter = t
        if self.keep_history:
            self._times.append(t)
        self._health["estimates"] += 1
        return [self._estimate(t, u, qbar, measured, innovations, ratios, rejected, stale)]

    def _controls_at(self, t: float):
        """Control positions at ``t``: the line through the last two samples, extrapolated at
        most one sample interval; held when stale; zero before any sample."""
        latest = self._last.get("controls")
        if latest is None:
            return 0.0, 0.0, 0.0
        before = self._controls_before
        now = (latest.elevator, latest.aileron, latest.rudder)
        if before is None or latest.t <= before.t or t - latest.t > self._timeouts["controls"]:
            return now
        span = latest.t - before.t
        ahead = min(t - latest.t, span) / span
        return tuple(c + ahead * (c - b) for c, b in zip(
            now, (before.elevator, before.aileron, before.rudder)))

    def _start_std(self, u) -> np.ndarray:
        """1σ of the flow states when the filter starts at the steady state of ``u``.

        x lies between its static value now and the one a relaxation time
        ago (Eq. 3), so its 1σ is ``x_initial_std`` plus
        |x0(α_d) − x0(α_d − α̇·(τ1 + τ2))|: small in steady flight, large when
        the start (or a restart) falls in a manoeuvre.
        """
        flow = self.model.flow
        argument = flow.delayed_alpha(u)
        history = u.alpha_dot * (flow.tau1_s(u.airspeed) + flow.tau2_s(u.airspeed))
        std = self._initial_std.copy()
        std[0] += abs(flow.x0(argument) - flow.x0(argument - history))
        return std

    def _estimate(self, t, u, qbar, measured, innovations, ratios, rejected, stale) -> Estimate:
        model = self.model
        n = model.n_states
        mean = self._filter.x
        std = self._filter.std
        x = mean[:n].copy()
        out = model.outputs(x, u)
        static = model.steady_state(Inputs(alpha=u.alpha, airspeed=u.airspeed, beta=u.beta))
        quasi = model.outputs(static, u)
        return Estimate(
            t=t, alpha=u.alpha, beta=u.beta, airspeed=u.airspeed, qbar=qbar,
            alpha_dot=u.alpha_dot, beta_dot=u.beta_dot,
            state_names=tuple(model.state_names), state=x,
            state_rate=np.asarray(model.derivatives(x, u), dtype=float),
            state_std=std[:n],
            coefficients=np.array([out[name] for name in COEFFICIENTS]),
            measured=measured,
            quasi_steady=np.array([quasi[name] for name in COEFFICIENTS]),
            innovations=innovations, test_ratios=ratios, rejected=rejected,
            margin=float(x[0]), stale=stale,
            biases=dict(zip(self._fused, mean[n:].tolist())),
            bias_std=dict(zip(self._fused, std[n:].tolist())))

    # -- post-flight -----------------------------------------------------------------------
    def smoothed(self):
        """(times (N,), smoothed states (N, n), smoothed 1σ (N, n)) of the run so far (RTS)."""
        if not self.keep_history:
            raise AerostateError("smoother: the estimator was made without keep_history=True")
        xs, Ps = rts_smooth(self._filter.history, self.model)
        n = self.model.n_states
        std = np.sqrt(np.maximum(np.diagonal(Ps, axis1=1, axis2=2), 0.0))
        return np.array(self._times), xs[:, :n], std[:, :n]


__all__ = ["Estimate", "FlowStateEstimator", "INPUT_NAMES", "require_aircraft"]
