"""
The online flow-state estimator: sensor records in, :class:`Estimate` out.

Pipeline, per record, in stamp order (each input is used at its own stamp):

* ``AirData`` (100 Hz): the :class:`~aerostate_ros.estimation.kinematics.AirDataTracker`
  (Kalman filter of the body velocity and gravity, driven by the IMU)
  predicts to the stamp and fuses pitot airspeed and the boom-corrected
  vanes, each gated on its own.
* ``DynamicPressure``: with the air-data airspeed of the same instant it
  gives the density ρ = 2q̄/V², low-passed (``density_time_constant_s``);
  q̄ = ½ρV̂² then uses the tracker's smooth airspeed V̂. Without this topic
  ρ = p/(R·T) of the latest ``StaticPressure`` and ``AirTemperature``
  (neither stale), else ``density_kgpm3``; the health's ``density_source``
  counts the estimates made with each (:data:`DENSITY_SOURCES`).
* ``Controls`` (50 Hz): extrapolated linearly from the last two samples (at
  most one interval ahead; a hold would lag the surfaces by half an
  interval).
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

Fused by default: C_Z (it carries x) and C_l (the only measurement of
C_l^vor); C_m can be fused too (``fused_coefficients``). Why these, and the
reasons behind the other choices here: ``doc/design.md``.

Gating: every measurement is an aid source with one handler
(:mod:`~aerostate_ros.estimation.aid_sources`: its fusion step and what a
shift means for it), one
:class:`~aerostate_ros.estimation.aid_source.AidSourceStatus` (PX4 EKF2's
aid-source status) and one gate for all,
:class:`~aerostate_ros.estimation.aid_source.InnovationGate`: test ratio =
innovation²/(gate²·S); a measurement with test ratio > 1 is rejected and
counted. The aid sources are the fused coefficients, the air-data airspeed,
α and β, the density 2q̄/V² implied by the dynamic pressure, and the gyro,
the accelerometer and the control surfaces, each component against its
previous value (:class:`~aerostate_ros.estimation.rate_gate.ChangeGate`; a
rejected one is held at its last accepted value). A single-sample spike is
rejected; a measurement rejected for ``rejection_timeout_s`` is a sustained
shift and is accepted (counted in ``shifts_accepted``): for a coefficient the
filter restarts with the bias's 1σ widened to the shift, for the air data the
tracker's velocity is reset to the measurement and the flow-state filter
restarted (its x and biases were estimated with the tracker's wrong α, β,
V), for the density it is set to the sample. No coefficient shift is
taken while the air data are being rejected (the coefficient innovations
are then those of doubtful α, β, V). The statuses and the estimator's
counters are its :attr:`FlowStateEstimator.health`
(:class:`~aerostate_ros.estimation.aid_source.EstimatorHealth`).

Predict only (no coefficient update, counted by reason): stale air data
(older than ``air_data_timeout_s`` at an IMU stamp), dynamic pressure below
``min_dynamic_pressure_pa`` (q̄ → 0: the measured coefficients are
force/(q̄S) and mean nothing; such air data are not fused either, their
angles are undefined without flow), or no measurement available.

Outside the model: α beyond the α range of the model's tables and |β| beyond
``beta_limit_deg`` are clamped for the model (the tables hold their end
values anyway) and flagged in the estimate (``flags``) and counted.

Divergence: after every step the filter's mean and covariance must be
finite, the covariance symmetric positive definite (the Joseph-form update
keeps it so; a Cholesky factorisation checks it) and x's 1σ below 1 (its
whole range); the air-data tracker's must be finite with a speed above
1 m/s. A failure restarts what diverged and is counted with its reason
(``divergences``, ``last_divergence``; the node reports it as an ERROR).
Validation of the records themselves (non-finite values, instrument
ranges, stamps) is :mod:`aerostate_ros.estimation.validation`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

from aerostate_ros import records
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation.aid_source import EstimatorHealth, InnovationGate
from aerostate_ros.estimation.aid_sources import (
    AirDataSource,
    CoefficientSources,
    DensitySource,
    SignalSource,
)
from aerostate_ros.estimation.corrections import (
    correction_nodes,
    EnvelopeCorrections,
    FrozenCorrections,
)
from aerostate_ros.estimation.filter import FlowStateFilter, ProcessNoise
from aerostate_ros.estimation.kinematics import (
    AIR_DATA_NAMES,
    AirDataTracker,
    AngularAccelerationFit,
    specific_force_at_cg,
)
from aerostate_ros.estimation.measurements import CoefficientExtractor
from aerostate_ros.estimation.rate_gate import (
    control_components,
    CONTROLS,
    imu_components,
    IMU_SENSORS,
)
from aerostate_ros.estimation.settings import EstimatorSettings
from aerostate_ros.estimation.smoother import rts_smooth
from aerostate_ros.inputs import BY_RECORD, Limits, NAMES, record_problem
from aerostate_ros.model.aircraft import COEFFICIENTS
from aerostate_ros.model.base import Inputs
import numpy as np

INPUT_NAMES = NAMES
# The gated measurement of the dynamic pressure: the density it implies with the airspeed.
DENSITY = 'density'
# Where the density of q̄ = ½ρV² came from: q̄ and V measured, p/(R T) measured, the setting.
DENSITY_SOURCES = ('dynamic_pressure', 'static_pressure_temperature', 'density_kgpm3')
# Estimated online with tau_online_std > 0 (Goman & Khrabrov 1994, Eq. 3), in c/V.
TIME_CONSTANTS = ('tau1', 'tau2')
# The keys of Estimate.air_data_std, in the order of the tracker's motion_std after q̄.
AIR_DATA_STD = ('airspeed', 'qbar', 'alpha', 'beta', 'alpha_dot', 'beta_dot')


@dataclass
class Estimate:
    """
    One filter output, SI units, radians, body FRD.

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
    (C_meas = C + bias). ``flags`` names what was unusual in this step:
    ``alpha_clamped``, ``beta_clamped`` (the model took α or β clamped to its
    range; ``alpha``/``beta`` are the measured values), ``low_dynamic_pressure``,
    ``predict_only``, ``shift_accepted``, ``diverged`` (the filter restarted
    in this step). ``time_constants`` (and ``time_constant_std``): the online
    estimates of ``tau1`` and ``tau2`` (c/V) with ``tau_online_std`` > 0, else
    empty. ``table_corrections`` (and ``table_correction_std``): the learned
    corrections of the static envelopes at their α nodes
    (:class:`~aerostate_ros.estimation.corrections.EnvelopeCorrections`,
    e.g. ``C_Z1_correction_30deg``) with ``table_corrections: learn``, else
    empty; ``coefficients`` include them. ``buffet_std``: the buffet 1σ
    estimated for each fused coefficient
    (:class:`~aerostate_ros.estimation.buffet.BuffetNoise`). ``air_data_std``:
    the 1σ of ``alpha``, ``beta``, ``airspeed``, ``qbar``, ``alpha_dot`` and
    ``beta_dot`` (keyed so) from the air-data tracker's covariance
    (:meth:`~aerostate_ros.estimation.kinematics.AirDataTracker.motion_std`;
    q̄'s with the density held: 2·q̄·σ_V/V).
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
    flags: tuple = field(default=())
    time_constants: dict = field(default_factory=dict)
    time_constant_std: dict = field(default_factory=dict)
    table_corrections: dict = field(default_factory=dict)
    table_correction_std: dict = field(default_factory=dict)
    buffet_std: dict = field(default_factory=dict)
    air_data_std: dict = field(default_factory=dict)


def require_aircraft(model) -> None:
    """Check that the model is an aircraft (mass, inertia, reference geometry)."""
    if not all(hasattr(model, a) for a in ('geometry', 'mass', 'output_jacobian')) or tuple(
            model.output_names) != COEFFICIENTS:
        name = getattr(model, 'name', type(model).__name__)
        raise AerostateError(f'{name}: the estimator needs an aircraft model (mass, inertia, '
                             f'reference geometry, six body coefficients), '
                             f'not a {type(model).__name__}')


class FlowStateEstimator:
    """
    Estimates the Goman–Khrabrov flow states of an aircraft from its sensor records.

    ``process(record)`` takes one :class:`~aerostate_ros.records.AirData`,
    :class:`~aerostate_ros.records.DynamicPressure`,
    :class:`~aerostate_ros.records.ImuSample` or
    :class:`~aerostate_ros.records.Controls` (in stamp order; an older
    record is dropped and counted) and returns the estimates it produced:
    one for an IMU sample once the filter is initialised (it needs one air-
    data sample first), none otherwise. ``keep_history=True`` records the
    flow-state filter's inputs for :meth:`smoothed`; ``spill=True`` keeps
    that record in temporary files, so that its memory does not grow with
    the flight (:mod:`~aerostate_ros.estimation.spill`).
    """

    def __init__(self, model, settings: EstimatorSettings, keep_history: bool = False,
                 spill: bool = False):
        require_aircraft(model)
        settings.validate()
        self.model = model
        self.settings = settings
        self.keep_history = keep_history
        self.spill = spill
        self._extractor = CoefficientExtractor(model)
        self._fused = tuple(settings.fused_coefficients)
        self._fused_rows = np.array([COEFFICIENTS.index(n) for n in self._fused])
        self._corrections = self._envelope_corrections(settings)
        self._state_names = tuple(model.state_names)
        self._gate = InnovationGate(settings.gate, settings.rejection_timeout_s)
        self._configure(settings)
        self._health = EstimatorHealth.new(
            INPUT_NAMES, self._fused + AIR_DATA_NAMES + (DENSITY,) + IMU_SENSORS + (CONTROLS,))
        # the aid sources: one handler each (gate, status, shift, fusion step)
        statuses, gate = self._health.aid_sources, self._gate
        self._air = AirDataSource(gate, [statuses[name] for name in AIR_DATA_NAMES])
        self._density_source = DensitySource(gate, statuses[DENSITY], settings)
        self._imu_source = SignalSource(imu_components(settings), gate, statuses)
        self._controls_source = SignalSource(control_components(settings), gate, statuses)
        self._coefficients = CoefficientSources(
            self._fused, self._fused_rows, gate, [statuses[name] for name in self._fused],
            settings)
        self._start()

    # -- configuration -------------------------------------------------------------
    def _configure(self, settings) -> None:
        names = self.model.state_names
        # With τ1 in the state, the error of the rate 1/τ1 is estimated, not noise.
        rate_noise = 0.0 if settings.tau_online_std > 0.0 else settings.x_rate_noise
        states = [settings.flow_state(n) for n in names]
        coefficients = [settings.coefficient(n) for n in self._fused]
        self._process_noise = ProcessNoise(
            self.model, [s.process_noise for s in states],
            math.radians(settings.x_target_noise_deg), rate_noise)
        self._initial_std = np.array([s.initial_std for s in states])
        self._bias_std = np.array([c.bias_std for c in coefficients])
        self._bias_noise = np.array([c.bias_random_walk for c in coefficients])
        self._gate.configure(settings.gate, settings.rejection_timeout_s)
        self._timeouts = {name: settings.timeout_s(name) for name in INPUT_NAMES}
        self._limits = Limits(settings)
        self._beta_limit = math.radians(settings.beta_limit_deg)
        self._alpha_range = self.model.alpha_range
        arm = tuple(float(v) for v in settings.imu_lever_arm_m)
        self._imu_arm = arm if any(arm) else None
        self._imu_arm_length = math.sqrt(sum(v * v for v in arm))

    def update_settings(self, **changes) -> None:
        """Change run-time settings (noise, gate, thresholds, timeouts) without a restart."""
        new = self.settings.with_changes(**changes)
        fixed = new.changed_structure(self.settings)
        if fixed:
            raise AerostateError(f'{fixed[0]}: cannot change while the estimator runs '
                                 f'(restart it with the new value)')
        self.settings = new
        self._configure(new)
        self._tracker.configure(new)
        self._density_source.configure(new)
        self._imu_source.configure(imu_components(new))
        self._controls_source.configure(control_components(new))
        self._coefficients.configure(new)
        self._filter.process_noise = self._process_noise
        self._filter.bias_noise = self._bias_noise
        self._filter.gate = new.gate
        if self._corrections is not None:
            self._corrections.random_walk = new.table_correction_random_walk
            self._filter.refresh_correction_noise()
        if new.tau_online_std > 0.0:
            self._filter.time_constant_noise = new.tau_online_random_walk

    def _start(self) -> None:
        s = self.settings
        self._tracker = AirDataTracker(s)
        for source in (self._air, self._density_source, self._imu_source, self._controls_source,
                       self._coefficients):
            source.reset()
        for status in self._health.aid_sources.values():
            self._gate.end_run(status)         # no run of rejections spans a restart
        self._fit = AngularAccelerationFit(s.angular_accel_window_s, s.angular_accel_order)
        flow = self.model.flow
        time_constants = None if s.tau_online_std == 0.0 else (
            flow.tau1, flow.tau2, s.tau_online_std, s.tau_online_random_walk)
        learned = s.table_corrections == 'learn'
        corrections = self._corrections
        self._filter = FlowStateFilter(
            self.model, self._fused, self._process_noise, self._bias_noise, s.gate,
            time_constants=time_constants, record_inputs=self.keep_history, spill=self.spill,
            corrections=corrections if learned else None,
            frozen_corrections=None if learned or corrections is None else FrozenCorrections(
                corrections, np.zeros(corrections.size), np.diag(corrections.prior_std ** 2)))
        self._filter_ready = False
        self._t = None
        self._last = {}               # input name -> latest record
        self._air_usable = None       # latest air data with enough dynamic pressure
        self._air_low = False         # the latest air data had too little
        self._shift_accepted = False    # by any aid source since the last estimate
        self._imu_t = None
        self._controls_before = None
        self._u_prev = None
        self._t_filter = None
        self._times = []

    def reset(self) -> None:
        """
        Forget everything; re-initialise from the next valid data.

        With ``keep_history``
        the run recorded so far is kept: the smoother covers it all, not across the reset.
        """
        inputs, times = self._filter.inputs, self._times
        self._start()
        if self.keep_history:
            self._filter.inputs, self._times = inputs, times
        self._health.resets += 1

    @property
    def flow_filter(self):
        """
        Return the :class:`~aerostate_ros.estimation.filter.FlowStateFilter`.

        For benchmarks and analysis.
        """
        return self._filter

    @property
    def health(self) -> EstimatorHealth:
        """
        Return a snapshot of the run's :class:`EstimatorHealth`.

        Counts per input, the status of every aid source (the fused
        coefficients, the air-data airspeed, α and β, the density, the gyro,
        the accelerometer and the controls), the filter's own counters and
        whether it is initialised.
        """
        out = self._health.copy()
        out.initialized = self._filter_ready
        return out

    # -- records ---------------------------------------------------------------------------
    def process(self, record, checked: bool = False) -> list:
        """
        Advance to ``record.t`` and use the record; returns 0 or 1 :class:`Estimate`.

        ``checked``: the caller has already refused the record if
        :func:`~aerostate_ros.inputs.record_problem` finds a problem with it
        under the same settings (the
        :class:`~aerostate_ros.estimation.validation.InputPipeline` does), so
        it is not checked twice.
        """
        entry = BY_RECORD.get(type(record))
        if entry is None:
            raise AerostateError(f'estimator: cannot use a {type(record).__name__} record')
        name = entry.name
        if not checked and record_problem(record, self._limits) is not None:
            self._health.inputs[name].invalid += 1
            return []
        if self._t is not None and record.t < self._t:
            self._health.dropped_out_of_order += 1
            return []
        self._t = record.t
        self._health.inputs[name].records += 1
        if name == 'imu':
            return self._imu(record)
        if name == 'air_data':
            self._air_data(record)
        elif name == 'dynamic_pressure':
            self._shift_accepted |= self._density_source.pressure(record, self._air_usable)
        elif name in ('thrust', 'static_pressure', 'temperature'):
            pass                       # used as the latest record (thrust, _density_at)
        else:
            record = self._controls(record)
            self._controls_before = self._last.get('controls')
        self._last[name] = record
        return []

    def _air_data(self, record) -> None:
        s = self.settings
        t = record.t
        self._air_low = (0.5 * self._density_at(t)[0] * record.airspeed ** 2
                         < s.min_dynamic_pressure_pa)
        if self._air_low:
            self._health.low_dynamic_pressure_samples += 1
            self._density_source.drop_pending()
            return
        tracker = self._tracker
        previous = self._air_usable
        self._air_usable = record
        if tracker.initialized and t - tracker.imu_t <= self._timeouts['imu']:
            # (with the IMU stale there are no rates for the boom correction and nothing to
            # predict with: the air data are taken up again when the IMU returns)
            tracker.predict(t)
            if previous is None or t - previous.t > s.air_data_timeout_s:
                # back after a gap: the IMU-only velocity has drifted, take the measurement
                tracker.reset_velocity(record.airspeed, record.alpha, record.beta)
            else:
                self._shift_accepted |= self._air.fuse(tracker, record)
        self._shift_accepted |= self._density_source.air_data(record)

    def _density_at(self, t: float) -> tuple:
        """
        Return (ρ, source) at ``t``: of q̄ and V, else p/(R·T), else ``density_kgpm3``.

        The source is one of :data:`DENSITY_SOURCES`; p and T count only when neither is
        older than its timeout.
        """
        density = self._density_source.value
        if density is not None:
            return density, DENSITY_SOURCES[0]
        last, timeouts = self._last, self._timeouts
        pressure, temperature = last.get('static_pressure'), last.get('temperature')
        if (pressure is not None and temperature is not None
                and t - pressure.t <= timeouts['static_pressure']
                and t - temperature.t <= timeouts['temperature']):
            return records.air_density(pressure.pascal, temperature.kelvin), DENSITY_SOURCES[1]
        return self.settings.density_kgpm3, DENSITY_SOURCES[2]

    def _imu(self, record) -> list:
        """
        One IMU step: predict to its stamp, then fuse the coefficients; 0 or 1 :class:`Estimate`.

        Nothing until the air-data tracker can start (it needs one air-data sample).
        """
        t = record.t
        w, f, fit = self._imu_sample(record)
        flags = self._track(t, w, f)
        if flags is None:
            return []
        u, alpha, beta, flags = self._motion(t, w, f, flags)
        stale = self._stale_inputs(t)
        self._predict_flow(t, u)
        qbar = self._qbar(t, u.airspeed, w, f)
        low_qbar = self._air_low or qbar < self.settings.min_dynamic_pressure_pa
        if low_qbar:             # force/(q̄S) means nothing: nothing is measured
            flags += ('low_dynamic_pressure',)
        measured = self._measure(qbar, w, f, fit, stale, low_qbar)
        z = measured[self._fused_rows].tolist()
        report = tuple(dict(d) for d in self._air.report)     # + the coefficients' below
        reason = ('stale_air_data' if 'air_data' in stale else
                  'low_dynamic_pressure' if low_qbar else
                  None if any(v == v for v in z) else 'no_measurement')     # NaN: not measured
        self._health.predict_only.latest = reason or ''
        if reason is None:
            dt = 0.0 if self._t_filter is None else t - self._t_filter
            self._coefficients.fuse(self._filter, u, z, self._sensor_variances(qbar, fit), t, dt,
                                    report)
        else:
            self._filter.update(u)
            predict_only = self._health.predict_only
            setattr(predict_only, reason, getattr(predict_only, reason) + 1)
            flags += ('predict_only',)
            self._coefficients.skip()
        flags = self._restart_if_needed(t, u, z, flags)
        self._u_prev = u
        self._t_filter = t
        if self.keep_history:
            self._times.append(t)
        self._health.estimates += 1
        return [self._estimate(t, u, alpha, beta, qbar, measured, *report, stale, flags)]

    def _imu_sample(self, record):
        """
        Return (ω, f at the CG, the ω̇ fit or None) of an IMU sample, its spiked axes held.

        The fit is (ω̇, its sample interval) (:class:`AngularAccelerationFit`).
        """
        t = record.t
        after_gap = self._imu_t is not None and t - self._imu_t > self._timeouts['imu']
        if after_gap:
            self._fit.reset()          # the fit's window would span the gap
        self._imu_t = t
        w, f = record.angular_velocity, record.linear_acceleration
        sample = (w[0], w[1], w[2], f[0], f[1], f[2])
        used, shifted = self._imu_source.gated(t, sample, after_gap)
        if used is not sample:
            w, f = used[:3], used[3:]
        self._shift_accepted |= shifted
        fit = self._fit.push(t, w)
        if self._imu_arm is not None:
            f = specific_force_at_cg(f, w, (0.0, 0.0, 0.0) if fit is None else fit[0],
                                     self._imu_arm)
        self._last['imu'] = record
        return w, f, fit

    def _track(self, t, w, f):
        """
        Advance the air-data tracker to ``t`` (start it if need be); return the step's flags.

        None when it cannot start: no air data recent enough. A diverged tracker starts again.
        """
        s = self.settings
        flags = ()
        tracker = self._tracker
        if tracker.initialized:
            if t - tracker.t > self._timeouts['imu']:
                tracker.bridge_gap(t, w, f)     # no IMU: nothing to integrate the gap with
                air = self._air_usable
                if air is not None and t - air.t <= s.air_data_timeout_s:
                    tracker.reset_velocity(air.airspeed, air.alpha, air.beta)
            else:
                tracker.add_imu(t, w, f)
            problem = tracker.divergence()
            if problem is not None:
                self._diverged(t, f'air-data tracker: {problem}')
                flags += ('diverged',)
                self._tracker = tracker = AirDataTracker(s)
        if not tracker.initialized:
            air = self._air_usable
            if air is None or t - air.t > s.air_data_timeout_s:
                return None
            tracker.initialize(t, air.airspeed, air.alpha, air.beta, w, f)
        return flags

    def _motion(self, t, w, f, flags):
        """Return (the model's inputs, α and β measured, flags with the clamps) at ``t``."""
        V, alpha, beta, alpha_dot, beta_dot = self._tracker.motion(w, f)
        u = self._model_inputs(V, alpha, beta, alpha_dot, beta_dot, w, t)
        if u.alpha != alpha:
            flags += ('alpha_clamped',)
        if u.beta != beta:
            flags += ('beta_clamped',)
        return u, alpha, beta, flags

    def _stale_inputs(self, t: float) -> tuple:
        """Return the inputs older than their timeout at ``t`` (air data also when none yet)."""
        stale = ()
        last, timeouts = self._last, self._timeouts
        for name in ('air_data', 'dynamic_pressure', 'controls', 'thrust', 'static_pressure',
                     'temperature'):
            latest = last.get(name)
            if latest is None and name == 'air_data' or (
                    latest is not None and t - latest.t > timeouts[name]):
                stale += (name,)
                self._health.inputs[name].stale_steps += 1
        return stale

    def _predict_flow(self, t: float, u) -> None:
        """Predict the flow-state filter to ``t`` (start it at the steady state of ``u``)."""
        filt = self._filter
        if not self._filter_ready:
            filt.initialize(self.model.steady_state(u), self._start_std(u), self._bias_std)
            self._filter_ready = True
        elif t - self._t_filter > self.settings.max_stamp_jump_s:
            # a jump of the time line (or an IMU outage as long): nothing to predict across
            # with; the filter starts over, online tau1 and tau2 from the configuration too
            self._health.reinitialisations += 1
            filt.initialize(*self._restart_state(u))
        else:
            filt.predict(self._u_prev, u, t - self._t_filter)

    def _qbar(self, t: float, V: float, w, f) -> float:
        """Return q̄ = ½ρV² at ``t`` (counting the density's source) and set the air data's 1σ."""
        s = self.settings
        density, density_source = self._density_at(t)
        sources = self._health.density_source
        setattr(sources, density_source, getattr(sources, density_source) + 1)
        qbar = 0.5 * density * V * V
        sigma_v, *sigma = self._tracker.motion_std(w, f, s.accel_noise_mps2, s.gyro_noise_radps)
        self._air_data_std = dict(zip(AIR_DATA_STD, (sigma_v, 2.0 * qbar * sigma_v / V, *sigma)))
        return qbar

    def _measure(self, qbar, w, f, fit, stale, low_qbar) -> np.ndarray:
        """Return the six coefficients measured from the sensors (all NaN at low q̄)."""
        if low_qbar:
            return np.full(len(COEFFICIENTS), math.nan)
        angular_accel = None if fit is None else fit[0]
        thrust = None if 'thrust' in stale else self._last.get('thrust')
        if thrust is None:
            self._health.without_thrust += 1
        return self._extractor.measure(qbar, f, w, angular_accel, thrust)

    def _sensor_variances(self, qbar: float, fit) -> np.ndarray:
        """Return the sensors' white-noise variance of each measured coefficient."""
        s = self.settings
        gyro = math.nan if fit is None else self._fit.noise_gain(fit[1]) * s.gyro_noise_radps
        accel = s.accel_noise_mps2
        if self._imu_arm is not None and fit is not None:
            # the lever-arm correction's ω̇ × r carries the fit's noise
            accel = math.hypot(accel, gyro * self._imu_arm_length)
        return self._extractor.variances(qbar, accel, gyro)

    def _restart_if_needed(self, t: float, u, z, flags) -> tuple:
        """
        Restart the flow-state filter if it diverged or an aid source shifted; return the flags.

        While the air data are rejected the tracked α, β, V are in doubt, and with them every
        coefficient innovation: no coefficient shift is taken as real then.
        """
        problem = self._filter.divergence()
        if problem is not None or 'diverged' in flags:
            if problem is not None:
                self._diverged(t, problem)
                flags += ('diverged',)
            self._restart_filter(u)
        elif self._air.restart_pending:
            # the tracker was wrong until now: so were the α, β, V the flow states and the
            # coefficient biases were estimated with
            self._restart_filter(u)
        elif not self._air.in_doubt and (shifted := self._coefficients.shifted(t)):
            self._accept_shift(u, z, shifted)
        self._air.restart_pending = False
        if self._shift_accepted:
            flags += ('shift_accepted',)
            self._shift_accepted = False
        return flags

    def _controls(self, record):
        """Return the record with its spiked surfaces held at their last accepted positions."""
        last = self._last.get('controls')
        after_gap = last is not None and record.t - last.t > self._timeouts['controls']
        sample = (record.elevator, record.aileron, record.rudder)
        used, shifted = self._controls_source.gated(record.t, sample, after_gap)
        self._shift_accepted |= shifted
        return record if used is sample else records.Controls(record.t, *used)

    def _model_inputs(self, V, alpha, beta, alpha_dot, beta_dot, w, t) -> Inputs:
        """Return the model's inputs; α clamped to its tables' range, β to ±``beta_limit_deg``."""
        low, high = self._alpha_range
        health = self._health
        if not low <= alpha <= high:
            health.clamped_alpha += 1
            alpha = min(max(alpha, low), high)
        limit = self._beta_limit
        if not -limit <= beta <= limit:
            health.clamped_beta += 1
            beta = min(max(beta, -limit), limit)
        elevator, aileron, rudder = self._controls_at(t)
        return Inputs(alpha=alpha, airspeed=V, alpha_dot=alpha_dot, beta=beta,
                      beta_dot=beta_dot, p=float(w[0]), q=float(w[1]), r=float(w[2]),
                      elevator=elevator, aileron=aileron, rudder=rudder)

    def _diverged(self, t: float, problem: str) -> None:
        self._health.divergences += 1
        self._health.last_divergence = f'at {t:.3f} s: {problem}'

    def _restart_state(self, u):
        """
        Return the (x, 1σ, bias 1σ) the flow-state filter starts again from at ``u``.

        x is the steady state of ``u``.
        """
        return self.model.steady_state(u), self._start_std(u), self._bias_std

    def _restart_filter(self, u) -> None:
        """Start the flow-state filter again at the steady state of ``u``."""
        self._health.reinitialisations += 1
        self._filter.reinitialize(*self._restart_state(u))
        self._coefficients.restart()

    def _accept_shift(self, u, z, shifted) -> None:
        """
        Restart at the steady state after a coefficient's rejection for ``rejection_timeout_s``.

        The 1σ of each shifted coefficient's bias is widened to the shift
        (:meth:`~aerostate_ros.estimation.aid_sources.CoefficientSources.widened_bias_std`).
        """
        self._health.reinitialisations += 1
        start = self.model.steady_state(u)
        bias_std = self._coefficients.widened_bias_std(
            self._bias_std, z, self.model.outputs(start, u), shifted)
        self._filter.reinitialize(start, self._start_std(u), bias_std)
        self._coefficients.restart(shifted)
        self._shift_accepted = True

    def _controls_at(self, t: float):
        """
        Return the control positions at ``t``.

        They follow the line through the last two samples, extrapolated at most one sample
        interval; held when stale; zero before any sample.
        """
        latest = self._last.get('controls')
        if latest is None:
            return 0.0, 0.0, 0.0
        before = self._controls_before
        now = (latest.elevator, latest.aileron, latest.rudder)
        if before is None or latest.t <= before.t or t - latest.t > self._timeouts['controls']:
            return now
        span = latest.t - before.t
        ahead = min(t - latest.t, span) / span
        return tuple(c + ahead * (c - b) for c, b in zip(
            now, (before.elevator, before.aileron, before.rudder)))

    def _start_std(self, u) -> np.ndarray:
        """
        1σ of the flow states when the filter starts at the steady state of ``u``.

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

    def _estimate(self, t, u, alpha, beta, qbar, measured, innovations, ratios, rejected, stale,
                  flags) -> Estimate:
        model, filt = self.model, self._filter
        n, m = model.n_states, len(self._fused)
        mean = filt.x
        std = filt.std
        x = mean[:n].copy()
        states = x.tolist()               # Python floats: numpy scalars are 5x slower
        out = model.outputs(states, u)
        for name in ('C_Z', 'C_m'):
            out[name] += filt.correction(name, states[0], u.alpha)
        static = model.steady_state(Inputs(alpha=u.alpha, airspeed=u.airspeed, beta=u.beta))
        quasi = model.outputs(static.tolist(), u)
        fused = self._fused
        buffet = self._coefficients.buffet.variance
        extra = {}
        estimated = filt.time_constants
        if estimated is not None:
            values, tau_std = estimated
            extra['time_constants'] = dict(zip(TIME_CONSTANTS, values.tolist()))
            extra['time_constant_std'] = dict(zip(TIME_CONSTANTS, tau_std.tolist()))
        if filt.corrections is not None:          # learned: states after the biases
            names = self._corrections.names
            first, last = n + m, n + m + len(names)
            extra['table_corrections'] = dict(zip(names, mean[first:last].tolist()))
            extra['table_correction_std'] = dict(zip(names, std[first:last].tolist()))
        return Estimate(
            t=t, alpha=alpha, beta=beta, airspeed=u.airspeed, qbar=qbar,
            alpha_dot=u.alpha_dot, beta_dot=u.beta_dot,
            state_names=self._state_names, state=x,
            state_rate=np.asarray(model.derivatives(x, u), dtype=float),
            state_std=std[:n],
            coefficients=np.array([out[name] for name in COEFFICIENTS]),
            measured=measured,
            quasi_steady=np.array([quasi[name] for name in COEFFICIENTS]),
            innovations=innovations, test_ratios=ratios, rejected=rejected,
            margin=states[0], stale=stale,
            biases=dict(zip(fused, mean[n:n + m].tolist())),
            bias_std=dict(zip(fused, std[n:n + m].tolist())), flags=flags,
            buffet_std=dict(zip(fused, (math.sqrt(b) for b in buffet))),
            air_data_std=self._air_data_std, **extra)

    def _envelope_corrections(self, settings):
        """
        Return the :class:`EnvelopeCorrections` of the fused x-dependent coefficients.

        None with ``table_corrections: exact`` or none of them fused.
        """
        coefficients = [c for c in self._fused if c in ('C_Z', 'C_m')]
        if settings.table_corrections == 'exact' or not coefficients:
            return None
        nodes = correction_nodes(self.model.alpha_range,
                                 math.radians(settings.table_correction_spacing_deg))
        relative = {table: getattr(settings, f'{table}_table_std')
                    for table in ('C_Z1', 'C_Z2', 'C_m1', 'C_m2')}
        return EnvelopeCorrections(self.model, coefficients, nodes, relative,
                                   settings.table_correction_random_walk)

    @property
    def table_corrections(self):
        """(:class:`EnvelopeCorrections`, values, covariance) learned so far, or None."""
        learned = self._filter.table_corrections
        return None if learned is None else (self._corrections, *learned)

    # -- post-flight -----------------------------------------------------------------------
    def smoothed(self):
        """
        Return (times (N,), smoothed states (N, n), smoothed 1σ (N, n)) of the run so far.

        The flow-state filter runs again over the same steps with its x process
        noise scaled by ``smoother_process_noise_scale``
        (:meth:`~aerostate_ros.estimation.filter.FlowStateFilter.rerun`), and
        the Rauch–Tung–Striebel smoother goes back over that run
        (:func:`~aerostate_ros.estimation.smoother.rts_smooth`). Run online,
        the filter needs its process noise to keep up with model error as it
        happens; in attached flow, where the measurements hardly depend on x,
        the same noise lets their errors into x, and a smoother, which takes
        the data on both sides of each step, would let in twice as many.

        The 1σ is that of the second run's mean under the online filter's
        model, whose conditional mean is the RTS over the online run itself,
        x_A (1σ σ_A): the error of x_A is orthogonal to any function of the
        data, so the mean square error of x is σ_A² + (x − x_A)². The second
        run's own σ would claim the dynamics known to its reduced noise.
        """
        if not self.keep_history:
            raise AerostateError('smoother: the estimator was made without keep_history=True')
        n = self.model.n_states
        first, first_std = rts_smooth(self._filter.rerun(1.0, restart=self._restart_state),
                                      self.model, columns=n)
        history = self._filter.rerun(self.settings.smoother_process_noise_scale,
                                     restart=self._restart_state, freeze_corrections=True)
        xs, _ = rts_smooth(history, self.model, columns=n)
        std = np.hypot(first_std, xs - first)
        return np.array(self._times), xs, std


__all__ = ['DENSITY_SOURCES', 'Estimate', 'FlowStateEstimator', 'INPUT_NAMES', 'TIME_CONSTANTS',
           'require_aircraft']
