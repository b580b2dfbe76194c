"""
The Kalman filter of the flow states, its process model the model's exact step.

State: the flow states of the model (for the aircraft x and C_l^vor).
Process model, over each sample interval h with the inputs u varying
linearly (first-order hold) from u0 to u1: the model's own
:meth:`~aerostate_ros.model.base.RelaxationModel.step`, the exact solution of
τ1·ẋ + x = x0(α − τ2·α̇) (Goman & Khrabrov 1994, Eq. 3) and of Eq. 10 with
τ1 in seconds from the current airspeed. Its Jacobian is
:meth:`~aerostate_ros.model.base.RelaxationModel.step_jacobian`,
diag(exp(−h/τ)) (both from one call, ``step_with_decay``). Process noise:
white noise on each ẋ_i, Q = diag(q_i·h), with the
intensities q_i of :class:`ProcessNoise` (state- and input-dependent for x).

Measurement model: the model's coefficients C(x, u)
(:meth:`~aerostate_ros.model.aircraft.Aircraft.outputs`, Eqs. 10–14) at the
fused names, Jacobian
:meth:`~aerostate_ros.model.aircraft.Aircraft.output_jacobian`. The fused
coefficients of one sample are gated one by one (PX4 EKF2's test ratio)
and the kept ones fused together, in one vector update.

Kalman equations are filterpy's ``ExtendedKalmanFilter``, whose update is
the Joseph form P = (I−KH)P(I−KH)ᵀ + KRKᵀ (filterpy 2.0, EKF.update), which
keeps P positive definite; the update symmetrises P against rounding, and
:meth:`FlowStateFilter.divergence` checks it after every step all the same.
States are kept inside the model's bounds (x ∈ [0, 1]) by projecting the
mean after the update. The glue around filterpy works in Python floats and
writes into fixed arrays (F, Q, H, R). Why an EKF and not filterpy's UKF:
``doc/design.md``.
"""

from __future__ import annotations

import copy
import itertools
import math
from operator import mul

from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import spill as spill_files
from aerostate_ros.estimation.aid_source import innovation_test_ratio
from aerostate_ros.estimation.corrections import FrozenCorrections
from aerostate_ros.estimation.spill import StepArrays, StepLog
from filterpy.kalman import ExtendedKalmanFilter
import numpy as np
from scipy.linalg import block_diag, lapack


class _ModelEKF(ExtendedKalmanFilter):
    """
    filterpy's EKF with the state prediction replaced by the model's step.

    filterpy documents :meth:`predict_x` as the override point when x = F·x
    does not describe the process; the covariance prediction stays its own
    (P = F·P·Fᵀ + Q, with F the step Jacobian). The states after the
    model's (measurement biases) are random walks: identity rows of F.
    """

    def __init__(self, model, n_biases: int, n_extra: int = 0):
        super().__init__(dim_x=model.n_states + n_biases + n_extra, dim_z=n_biases)
        self.model = model
        self.n_states = model.n_states
        self.F = np.eye(self.dim_x)
        # The model's block of F is diagonal (each state relaxes on its own): a view on it.
        self._decay = self.F.reshape(-1)[::self.dim_x + 1][:model.n_states]

    def predict_x(self, u=0):
        """Set x ← model.step(x, u0, u1, dt) and F ← its Jacobian, used next by predict()."""
        u0, u1, dt = u
        n = self.n_states
        self.x[:n], self._decay[:] = self.model.step_with_decay(self.x[:n], u0, u1, dt)


# The interval τ1 and τ2 (c/V) are held to when estimated online: a relaxation or a delay of
# less than a twentieth of a chord transit is no longer distinguishable from a quasi-steady
# flow, and one of more than a hundred transits is no longer an unsteady effect of the
# manoeuvre; widened to take in the configuration's values.
TIME_CONSTANT_RANGE_CV = (0.05, 100.0)


class _TimeConstantEKF(_ModelEKF):
    """
    :class:`_ModelEKF` with ln τ1 and ln τ2 (c/V) as its last two states, random walks.

    The step takes τ1, τ2 from the state
    (:meth:`~aerostate_ros.model.aircraft.Aircraft.step_with_time_constants`),
    and its sensitivities to them fill F's last two columns in the flow-state
    rows, so that P carries the correlation through which the measurements
    inform τ1 and τ2. The log keeps them positive and makes their noise
    relative.
    """

    def __init__(self, model, n_biases: int, n_corrections: int = 0):
        super().__init__(model, n_biases, n_extra=n_corrections + 2)

    def predict_x(self, u=0):
        u0, u1, dt = u
        n, i = self.model.n_states, self.dim_x - 2
        self.x[:n], self._decay[:], self.F[:n, i], self.F[:n, i + 1] = (
            self.model.step_with_time_constants(self.x[:n], u0, u1, dt,
                                                math.exp(self.x[i]), math.exp(self.x[i + 1])))


class ProcessNoise:
    """
    Intensities q_i (1/s) of the white noise on each flow-state rate; Q = diag(q_i·h).

    For x, Eq. 3 is uncertain in two ways, and the noise follows them:

    * its target x0(α − τ2·α̇): white noise of density σ_t (rad·√s) on the
      argument (α, α̇ and τ2 errors, the position of the static curve) moves
      ẋ by x0'/τ1 times it;
    * its rate 1/τ1: a relative error of density σ_r (√s) moves ẋ by
      (x0 − x)/τ1 times it, whose mean square over x's uncertainty (variance
      P_xx) is ((x0 − x̂)² + P_xx)/τ1²;

        q_x = q_0 + (x0'(α − τ2·α̇)/τ1)²·σ_t² + ((x0 − x̂)² + P_xx)/τ1²·σ_r²

    (with x̂ alone, x's σ relaxed with the model's τ1 after a transient as
    if x̂ were the flow's x, and a flow that reattaches slower than the model
    was covered too briefly)

    so x is held to the model where x0 is flat and settled (attached flow,
    where C_Z hardly depends on x) and freed where the flow is changing.
    The other states (C_l^vor) take a constant q_i.
    """

    def __init__(self, model, floor, target_noise_rad: float, rate_noise: float):
        self.flow = model.flow
        self.floor = [float(q) for q in floor]
        self.target_var = target_noise_rad ** 2
        self.rate_var = rate_noise ** 2

    def scaled(self, factor: float) -> 'ProcessNoise':
        """
        Return a copy with q_x (all three of its terms) multiplied by ``factor``.

        The other states' q_i unchanged (the smoother's pass,
        :meth:`FlowStateFilter.rerun`).
        """
        out = copy.copy(self)
        out.floor = [self.floor[0] * factor] + self.floor[1:]
        out.target_var = self.target_var * factor
        out.rate_var = self.rate_var * factor
        return out

    def intensities(self, x, u, x_variance: float = 0.0) -> list:
        """q_i of each flow state (Python floats) at flow state x (its variance) and inputs u."""
        flow = self.flow
        argument = flow.delayed_alpha(u)
        tau = flow.tau1_s(u.airspeed)
        slope = flow.x0.derivative(argument) / tau
        gap = (flow.x0(argument) - float(x[0])) / tau
        q = list(self.floor)
        q[0] += slope * slope * self.target_var + (
            gap * gap + x_variance / (tau * tau)) * self.rate_var
        return q


class FlowStateFilter:
    """
    Kalman filter of ``model.state_names`` (and one bias per fused coefficient).

    ``outputs`` names the model's coefficients that are fused, in the order
    of the measurements passed to :meth:`update`. Each has a bias state b
    (random walk of density ``bias_noise``, 1/√s): the measurement model is
    C_meas = C(x, u) + b. The biases take up what is correlated in time in
    the measurement errors (vane and accelerometer biases, which would
    otherwise pull x where C hardly depends on it); they are learned where
    x is known (settled flow) and held through a manoeuvre.
    ``process_noise`` is a :class:`ProcessNoise`, ``gate`` the innovation
    gate in sigmas.

    A step is :meth:`predict`, then :meth:`update` (``z=None`` when nothing
    is measured), then :meth:`divergence`.

    ``time_constants`` = (τ1, τ2, relative 1σ, random-walk density in 1/√s)
    adds ln τ1 and ln τ2 as the last two states (online identification,
    :class:`_TimeConstantEKF`), started at τ1, τ2 (c/V) with that 1σ on their
    logs; None (the default) leaves the filter as it is without them.

    ``record_inputs`` keeps what every call was given (:attr:`inputs`), so
    that :meth:`rerun` can run the same steps again for the smoother;
    ``keep_history`` keeps the run itself (:class:`FilterHistory`); ``spill``
    keeps both in temporary files, a chunk at a time in memory
    (:mod:`~aerostate_ros.estimation.spill`).
    """

    def __init__(self, model, outputs, process_noise: ProcessNoise, bias_noise, gate: float,
                 keep_history: bool = False, time_constants=None, record_inputs: bool = False,
                 corrections=None, frozen_corrections=None, spill: bool = False):
        self.model = model
        self.spill = spill
        self._time_constants = time_constants
        self.outputs = tuple(outputs)
        self.process_noise = process_noise
        self.gate = gate
        self.n = n = model.n_states
        m = len(self.outputs)
        self.corrections = corrections
        self.frozen_corrections = frozen_corrections
        c = 0 if corrections is None else corrections.size
        self._corrections_at = n + m           # first correction state
        self.dim = n + m + c
        self.bias_noise = bias_noise
        self._tau_start = None
        self._tau_variance = None
        if time_constants is None:
            self._kf = _ModelEKF(model, m, n_extra=c)
        else:
            tau1, tau2, relative_std, random_walk = time_constants
            self.dim += 2
            self._tau_start = ([math.log(tau1), math.log(tau2)], relative_std ** 2)
            low, high = TIME_CONSTANT_RANGE_CV
            self._tau_bounds = [(self.dim - 2 + k, math.log(min(low, tau)),
                                 math.log(max(high, tau))) for k, tau in enumerate((tau1, tau2))]
            self.time_constant_noise = random_walk
            self._kf = _TimeConstantEKF(model, m, c)
        self._Q = np.zeros((self.dim, self.dim))
        self._Q_diagonal = self._Q.reshape(-1)[::self.dim + 1]
        self._R = np.zeros((m, m))
        self._R_diagonal = self._R.reshape(-1)[::m + 1]
        self._H = np.zeros((m, self.dim))
        self._H[:, n:n + m] = np.eye(m)
        lower, upper = model.state_bounds
        self._bounds = [(i, low, high) for i, low, high in zip(range(n), lower.tolist(),
                                                               upper.tolist())
                        if math.isfinite(low) or math.isfinite(high)]
        if self._tau_start is not None:
            self._bounds += self._tau_bounds
        self._correction_variance = (
            [] if corrections is None else list(corrections.process_variance))
        self.keep_history = keep_history
        self.history = (FilterHistory(self.dim, spill, dynamic_rows=model.n_states)
                        if keep_history else None)
        self.inputs = StepLog(spill, shared=(ProcessNoise,)) if record_inputs else None
        self.innovation_variances = [math.nan] * m     # S of each output at the last update

    @property
    def bias_noise(self) -> np.ndarray:
        """Random-walk density of each bias, 1/√s."""
        return np.sqrt(self._bias_variance)

    @bias_noise.setter
    def bias_noise(self, density) -> None:
        self._bias_variance = [float(d) ** 2 for d in density]

    def refresh_correction_noise(self) -> None:
        """Take the corrections' process variances again (after their random walk changed)."""
        if self.corrections is not None:
            self._correction_variance = list(self.corrections.process_variance)

    @property
    def time_constant_noise(self) -> float:
        """Random-walk density of ln τ1 and ln τ2, 1/√s (time-constant estimation only)."""
        return math.sqrt(self._tau_variance[0])

    @time_constant_noise.setter
    def time_constant_noise(self, density: float) -> None:
        self._tau_variance = [float(density) ** 2] * 2

    # -- state ----------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """Return the mean: flow states, then biases."""
        return self._kf.x

    @property
    def P(self) -> np.ndarray:
        return self._kf.P

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(self._kf.P.diagonal(), 0.0))

    @property
    def time_constants(self):
        """
        Return the (τ1, τ2) estimates in c/V and their 1σ, or None when not estimated.

        The 1σ is ln τ's 1σ times τ.
        """
        if self._tau_start is None:
            return None
        i = self.dim - 2
        values = np.exp(self._kf.x[i:])
        return values, values * np.sqrt(np.maximum(self._kf.P.diagonal()[i:], 0.0))

    @property
    def table_corrections(self):
        """(values, covariance) of the envelope corrections, or None without them."""
        if self.corrections is None:
            return None
        i, j = self._corrections_at, self._corrections_at + self.corrections.size
        return self._kf.x[i:j].copy(), self._kf.P[i:j, i:j].copy()

    def correction(self, name: str, x: float, alpha: float) -> float:
        """Return the envelope corrections' term ΔC of ``name`` at (x, α) (0 without)."""
        if self.frozen_corrections is not None:
            return self.frozen_corrections.terms(name, x, alpha)[0]
        if self.corrections is None:
            return 0.0
        i = self._corrections_at
        values = self._kf.x[i:i + self.corrections.size].tolist()
        return self.corrections.terms(name, x, alpha, values)[0]

    def _start(self, x, std, bias_std, keep_aircraft=False):
        """
        Start at (x, std), biases 0 (bias_std).

        The aircraft's parameters (envelope corrections, ln τ1, ln τ2) start at
        their priors, or with ``keep_aircraft`` at their current estimate when
        it is finite.
        """
        kf = self._kf
        i = self._corrections_at
        prior = []
        if self.corrections is not None:
            prior.append((np.zeros(self.corrections.size),
                          np.diag(self.corrections.prior_std ** 2)))
        if self._tau_start is not None:
            prior.append((np.array(self._tau_start[0]), np.eye(2) * self._tau_start[1]))
        kept = None
        if prior:
            kept = (np.concatenate([p[0] for p in prior]),
                    block_diag(*[p[1] for p in prior]))
            if keep_aircraft and math.isfinite(kf.x[i:].sum() + kf.P[i:, i:].sum()):
                kept = (kf.x[i:].copy(), kf.P[i:, i:].copy())
                if self._tau_start is not None:        # held to TIME_CONSTANT_RANGE_CV
                    for j, low, high in self._tau_bounds:
                        kept[0][j - i] = min(max(kept[0][j - i], low), high)
        start = np.concatenate((np.asarray(x, dtype=float), np.zeros(i - self.n)))
        P = np.zeros((self.dim, self.dim))
        P[:i, :i] = np.diag(np.concatenate((std, bias_std)) ** 2)
        if kept is not None:
            start = np.concatenate((start, kept[0]))
            P[i:, i:] = kept[1]
        kf.x, kf.P = start, P

    def initialize(self, x, std, bias_std) -> None:
        """
        Start at flow state x (1σ ``std``), biases 0 (1σ ``bias_std``).

        Ln τ1, ln τ2 (when estimated) at the configured values.
        """
        if self.inputs is not None:
            self.inputs.append((_START, (x, std, bias_std)))
        self._start(x, std, bias_std)
        if self.keep_history:
            self.history.start(self._kf.x, self._kf.P)

    def reinitialize(self, x, std, bias_std) -> None:
        """
        Start again at this step (after a numerical failure), unrelated to the past.

        The envelope corrections and the time constants, properties of the aircraft, keep
        their estimate when it is finite (the time constants held to
        :data:`TIME_CONSTANT_RANGE_CV`).
        """
        if self.inputs is not None:
            self.inputs.append((_RESTART, (x, std, bias_std)))
        self._start(x, std, bias_std, keep_aircraft=True)
        if self.keep_history:
            self.history.restart(self._kf.x, self._kf.P)

    def divergence(self) -> str | None:
        """
        Return why the filter has diverged, or None.

        Divergence: a non-finite mean or covariance, a covariance that is not positive definite
        (its Cholesky factorisation fails), or a 1σ of x above 1, its whole range (no information
        left).
        """
        P = self._kf.P
        # A sum is finite only if every term is (NaN and ±inf propagate).
        if not math.isfinite(P.sum() + self._kf.x.sum()):
            return 'non-finite mean or covariance'
        # LAPACK's Cholesky directly: numpy's wrapper costs 10x the factorisation of a 4x4.
        if lapack.dpotrf(P)[1] != 0:
            return 'covariance not positive definite'
        if P[0, 0] > 1.0:
            return f'x 1-sigma {P[0, 0] ** 0.5:.3g} above 1'
        return None

    # -- predict -----------------------------------------------------------------
    def predict(self, u0, u1, dt: float) -> None:
        """Advance by ``dt`` seconds with inputs varying linearly from u0 to u1."""
        kf = self._kf
        if self.inputs is not None:
            self.inputs.append((_PREDICT, (u0, u1, dt, self.process_noise, self._bias_variance,
                                           self._tau_variance, self._correction_variance)))
        q = self.process_noise.intensities(kf.x, u1, float(kf.P[0, 0])) + self._bias_variance
        if self.corrections is not None:
            q += self._correction_variance
        if self._tau_start is not None:
            q += self._tau_variance
        q = [qi * dt for qi in q]
        if self._tau_start is not None:
            # the random walk of ln τ never makes it less known than at the start (a long gap
            # would otherwise let the next update throw τ anywhere)
            prior, P = self._tau_start[1], kf.P
            for k in (-2, -1):
                q[k] = max(0.0, min(q[k], prior - P[k, k]))
        self._Q_diagonal[:] = q
        kf.Q = self._Q
        kf.predict(u=(u0, u1, dt))
        if self.keep_history:
            self.history.predicted(kf.x, kf.F[:self.model.n_states], q)

    # -- update ---------------------------------------------------------------------
    def update(self, u, z=None, variances=None):
        """
        Gate and fuse one sample of the fused coefficients, at inputs ``u``.

        ``z``: the measured coefficients (in ``outputs`` order, NaN where not
        measured), ``variances`` their measurement-noise variances; ``z=None``
        when nothing is measured (the prediction stands). Each coefficient's
        innovation y = z − (C(x, u) + b) has the variance S = H·P·Hᵀ + r and
        the test ratio y²/(gate²·S); those with a test ratio ≤ 1 are fused, in
        one filterpy update. Returns (innovations, test ratios, fused flags),
        lists in ``outputs`` order (NaN, NaN, False where not measured).
        """
        kf = self._kf
        m = len(self.outputs)
        if self.inputs is not None:
            self.inputs.append((_UPDATE, (u, z, variances, self.gate,
                                          self._corrections_now(u, z))))
        if z is None:
            if self.keep_history:
                self.history.updated(kf.x, kf.P)
            return [math.nan] * m, [math.nan] * m, [False] * m
        n = self.n
        mean = kf.x.tolist()              # Python floats: numpy scalars are 5x slower
        states = mean[:n]
        out = self.model.outputs(states, u, self.outputs)
        jacobian = self.model.output_jacobian(states, u, self.outputs)
        H = self._H
        H[:, :n] = jacobian
        if self.corrections is not None or self.frozen_corrections is not None:
            variances = self._add_corrections(states, u, out, H, mean, variances)
        # S_i = H_i·P·H_iᵀ in floats over the columns where H is not zero (a handful of the
        # states): numpy's per-call cost would exceed the arithmetic, and the zero terms add
        # nothing.
        rows = H.tolist()
        columns = [k for k, entries in enumerate(zip(*rows)) if any(entries)]
        prior = kf.P[columns][:, columns].tolist()
        gate = self.gate
        predicted, innovations, ratios, fused = [], [], [], []
        self.innovation_variances = spread = []
        for name, full_row, zi, ri, bi in zip(self.outputs, rows, z, variances, mean[n:]):
            row = [full_row[k] for k in columns]
            si = 0.0
            for hj, covariance_row in zip(row, prior):
                if hj:
                    si += hj * sum(map(mul, row, covariance_row))
            hi = out[name] + bi
            y = zi - hi
            ratio = innovation_test_ratio(y, si + ri, gate)
            predicted.append(hi)
            spread.append(si + ri)
            innovations.append(y)
            ratios.append(ratio)
            fused.append(ratio <= 1.0)            # False for NaN (not measured)
        if all(fused):
            self._R_diagonal[:] = variances
            kf.R, zk, hk, Hk = self._R, np.array(z), np.array(predicted), H
        elif any(fused):
            rows = [i for i in range(m) if fused[i]]
            kf.R = np.diag([variances[i] for i in rows])
            zk = np.array([z[i] for i in rows])
            hk = np.array([predicted[i] for i in rows])
            Hk = H[rows]
        if any(fused):
            kf.update(zk, lambda _x: Hk, lambda _x: hk)
            P = kf.P + kf.P.T              # rounding leaves the Joseph form slightly asymmetric
            P *= 0.5
            kf.P = P
            x = kf.x                       # filterpy's update made a new array
            for i, low, high in self._bounds:       # the mean projected into the bounds
                if not low <= x[i] <= high:
                    x[i] = min(max(x[i], low), high)
        if self.keep_history:
            self.history.updated(kf.x, kf.P)
        return innovations, ratios, fused

    def _corrections_now(self, u, z):
        """
        Return the learned corrections an update at u uses, or None.

        (values, {i: {j: covariance}} over the corrections in use at u.α): for a
        rerun that holds them as they were.
        """
        corrections = self.corrections
        if corrections is None or z is None:
            return None
        first = self._corrections_at
        values = self._kf.x[first:first + corrections.size].tolist()
        used = corrections.columns(u.alpha)
        P = self._kf.P
        covariance = {i: {j: float(P[first + i, first + j]) for j in used} for i in used}
        return values, covariance

    def _add_corrections(self, states, u, out, H, mean, variances) -> list:
        """
        Add the envelope corrections' terms to the predicted outputs ``out`` and to H.

        Learned: their columns of H; frozen: their variance, added to the
        returned ``variances``.
        """
        x = float(states[0])
        alpha = u.alpha
        frozen = self.frozen_corrections
        if frozen is not None:
            variances = list(variances)
            for r, name in enumerate(self.outputs):
                delta, slope, variance = frozen.terms(name, x, alpha)
                out[name] += delta
                H[r, 0] += slope
                variances[r] += variance
            return variances
        corrections = self.corrections
        first = self._corrections_at
        H[:, first:first + corrections.size] = 0.0
        values = mean[first:first + corrections.size]
        for r, name in enumerate(self.outputs):
            delta, slope, columns = corrections.terms(name, x, alpha, values)
            out[name] += delta
            H[r, 0] += slope
            for j, weight in columns:
                H[r, first + j] = weight
        return variances

    # -- the smoother's pass ---------------------------------------------------------------
    def rerun(self, process_noise_scale: float, restart=None,
              freeze_corrections: bool = False) -> 'FilterHistory':
        """
        Return the history of a filter like this one run again over :attr:`inputs`.

        The run repeats the same starts, restarts, predictions and measurements, each with the
        settings it had, with q_x multiplied by ``process_noise_scale``
        (:meth:`ProcessNoise.scaled`); 1 repeats this run. Needs ``record_inputs=True``.
        With ``freeze_corrections`` the envelope corrections are not states of the second
        run: each update holds those the online filter had at that step, as constants, with
        their variance added to the measurement's (:class:`FrozenCorrections`).

        The second run is checked as the first (:meth:`divergence` after each update):
        where it diverges on its own, ``restart(u)`` gives the (x, std, bias_std) it starts
        again from (as the estimator restarts its filter); without ``restart``,
        AerostateError.
        """
        if self.inputs is None:
            raise AerostateError('smoother: the filter was made without record_inputs=True')
        corrections, frozen = self.corrections, None
        if freeze_corrections and corrections is not None:
            frozen = FrozenCorrections(corrections, *self.table_corrections)   # until the first
            corrections = None
        twin = FlowStateFilter(self.model, self.outputs, self.process_noise, self.bias_noise,
                               self.gate, keep_history=True, time_constants=self._time_constants,
                               corrections=corrections, frozen_corrections=frozen,
                               spill=self.spill)
        scaled = {}                 # id -> scaled copy; the inputs keep the originals alive
        for kind, args in self.inputs:
            if kind == _PREDICT:
                u0, u1, dt, noise, bias_variance, tau_variance, correction_variance = args
                if id(noise) not in scaled:
                    scaled[id(noise)] = noise.scaled(process_noise_scale)
                twin.process_noise = scaled[id(noise)]
                twin._bias_variance, twin._tau_variance = bias_variance, tau_variance
                if twin.corrections is not None:
                    twin._correction_variance = correction_variance
                twin.predict(u0, u1, dt)
            elif kind == _UPDATE:
                u, z, variances, twin.gate, corrections_now = args
                if frozen is not None and corrections_now is not None:
                    twin.frozen_corrections = FrozenCorrections(self.corrections,
                                                                *corrections_now)
                twin.update(u, z, variances)
                problem = twin.divergence()
                if problem is not None:
                    if restart is None:
                        raise AerostateError(f'smoother: its filter pass diverged ({problem})')
                    twin.reinitialize(*restart(u))
            elif kind == _START:
                twin.initialize(*args)
            else:
                twin.reinitialize(*args)
        return twin.history


# What FlowStateFilter.inputs records, per call.
_START, _RESTART, _PREDICT, _UPDATE = 'start', 'restart', 'predict', 'update'


class FilterHistory:
    """
    Per-step means, covariances and transition data, for the RTS smoother.

    Step k holds the posterior (x_k, P_k), the prior mean x_k⁻ and the F_k,
    Q_k that predicted it from step k − 1 (identity and zero at k = 0). A
    prediction's F is the identity but for its first ``dynamic_rows`` rows
    (the model's states; the others are random walks) and its Q is
    diagonal, so a step keeps those rows and that diagonal: 2n + n² + (r + 1)·n
    numbers, not 2n + 3n². A (re)start's F and Q are kept whole, apart.
    ``spill`` keeps the steps in a temporary file, a chunk at a time in
    memory (:class:`~aerostate_ros.estimation.spill.StepArrays`); the steps
    read back are the same numbers either way.
    """

    def __init__(self, n: int, spill: bool = False, dynamic_rows: int | None = None):
        self.n = n
        self.dynamic_rows = n if dynamic_rows is None else dynamic_rows
        width = 2 * n + n * n + (self.dynamic_rows + 1) * n
        # chunks of about CHUNK_BYTES as a pass reads them back (x, P, x⁻, F, Q whole: 17 kB a
        # step with the table corrections), not of CHUNK steps, bound what it holds at once
        self._rows = StepArrays(width, spill=spill, chunk=min(
            spill_files.CHUNK, max(64, spill_files.CHUNK_BYTES // (8 * (2 * n + 3 * n * n)))))
        self._step = None               # [x_prior, F rows, Q diagonal, x, P, whole (F, Q)]
        self._whole = {}                # step index -> (F, Q) of the (re)starts
        self._updated = 0

    @property
    def spilled(self) -> bool:
        """Return whether the steps are kept in a temporary file."""
        return self._rows.spilled

    def _begin(self, x_prior, F_rows, q, whole=None) -> None:
        if self._step is not None:      # the step before is complete: no restart replaces it
            self._keep(len(self._rows), self._step)
            self._rows.append(self._pack(self._step))
        self._step = [np.array(x_prior), F_rows, q, None, None, whole]

    def _keep(self, index: int, step) -> None:
        if step[5] is not None:
            self._whole[index] = step[5]

    def _pack(self, step):
        x_prior, F_rows, q, x, P, whole = step
        if whole is not None:           # its F and Q are in _whole
            F_rows, q = np.zeros((self.dynamic_rows, self.n)), np.zeros(self.n)
        return np.concatenate((x, P.ravel(), x_prior, np.ravel(F_rows), q))

    def start(self, x, P=None) -> None:
        """
        Record a (re)start's prior x (covariance P).

        Its posterior follows with :meth:`updated`. After earlier steps (the estimator
        was reset) it is unrelated to them: F = 0, Q = P.
        """
        n = self.n
        if self._updated:
            whole = np.zeros((n, n)), np.array(P)
        else:
            whole = np.eye(n), np.zeros((n, n))
        self._begin(x, None, None, whole)

    def predicted(self, x_prior, F_rows, q) -> None:
        """
        Record a prediction: prior mean, F's first ``dynamic_rows`` rows, Q's diagonal.

        F is the identity below those rows and Q is zero off its diagonal.
        """
        self._begin(x_prior, np.array(F_rows, dtype=float), np.array(q, dtype=float))

    def updated(self, x, P) -> None:
        self._step[3:5] = np.array(x), np.array(P)
        self._updated += 1

    def restart(self, x, P) -> None:
        """Replace the last step by a fresh start: F = 0, Q = P, so no smoothing across it."""
        n = self.n
        self._step[:] = [np.array(x), None, None, np.array(x), np.array(P),
                         (np.zeros((n, n)), np.array(P))]

    def __len__(self) -> int:
        return self._updated

    @property
    def x(self) -> np.ndarray:
        """Return the posterior means of every step, (N, n) (read back whole: for analysis)."""
        return np.concatenate([piece[1] for piece in self.chunks()])

    @property
    def P(self) -> np.ndarray:
        """Return the posterior covariances of every step, (N, n, n)."""
        return np.concatenate([piece[2] for piece in self.chunks()])

    def chunks(self, reverse: bool = False):
        """
        Yield (first step index, x, P, x_prior, F, Q) of consecutive runs of steps.

        Arrays of shapes (k, n), (k, n, n), (k, n), (k, n, n), (k, n, n); the last run
        first if ``reverse``.
        """
        n, r = self.n, self.dynamic_rows
        whole = dict(self._whole)
        pieces = self._rows.chunks(reverse=reverse)        # read one at a time
        if self._step is not None and self._step[3] is not None:
            index = len(self._rows)
            if self._step[5] is not None:
                whole[index] = self._step[5]
            last = [(index, self._pack(self._step)[None, :])]
            pieces = itertools.chain(last, pieces) if reverse else itertools.chain(pieces, last)
        cuts = np.cumsum([n, n * n, n, r * n])
        diagonal = np.arange(n)
        for start, rows in pieces:
            k = len(rows)
            x, P, x_prior, F_rows, q = np.split(rows, cuts, axis=1)
            F = np.broadcast_to(np.eye(n), (k, n, n)).copy()
            F[:, :r, :] = F_rows.reshape(k, r, n)
            Q = np.zeros((k, n, n))
            Q[:, diagonal, diagonal] = q
            for index, (F_whole, Q_whole) in whole.items():
                if start <= index < start + k:
                    F[index - start], Q[index - start] = F_whole, Q_whole
            yield start, x, P.reshape(k, n, n), x_prior, F, Q


__all__ = ['FilterHistory', 'FlowStateFilter', 'ProcessNoise']
