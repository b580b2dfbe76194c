"""Building blocks of the estimator against independent references (scipy, numpy, hand RTS)."""

import math

from aerostate_ros import records
from aerostate_ros.estimation import EstimatorSettings, ReorderBuffer
from aerostate_ros.estimation.filter import FilterHistory, FlowStateFilter, ProcessNoise
from aerostate_ros.estimation.kinematics import (
    angles,
    angles_jacobian,
    AngularAccelerationFit,
    rotation_and_integral,
    skew,
)
from aerostate_ros.estimation.measurements import CoefficientExtractor
from aerostate_ros.estimation.smoother import rts_smooth
from aerostate_ros.model import Inputs, load_model, SeparationModel
import numpy as np
import pytest
from scipy.linalg import expm


@pytest.fixture(scope='module')
def fighter(repo_root):
    return load_model(repo_root / 'config' / 'generic_fighter.yaml')


@pytest.mark.parametrize('w', [(0.0, 0.0, 0.0), (0.3, -1.2, 0.5), (2.0, 0.1, -3.0)])
def test_tracker_transition_is_the_matrix_exponential(w):
    """[v; g]' = [[-W, I], [0, -W]]·[v; g] + [I; 0]·f over h: F and Γ against scipy's expm."""
    h = 0.005
    W = skew(w)
    A = np.zeros((9, 9))
    A[:3, :3] = -W
    A[:3, 3:6] = np.eye(3)
    A[3:6, 3:6] = -W
    A[:3, 6:] = np.eye(3)               # f, held, as three extra constant states
    E = expm(A * h)
    R, gamma = rotation_and_integral(w, h)
    assert np.allclose(E[:3, :3], R, atol=1e-13)
    assert np.allclose(E[:3, 3:6], h * R, atol=1e-13)
    assert np.allclose(E[3:6, 3:6], R, atol=1e-13)
    assert np.allclose(E[:3, 6:], gamma, atol=1e-13)


def test_air_data_angles_and_jacobian():
    v = np.array([80.0, 5.0, 40.0])
    V, alpha, beta = angles(v)
    assert V == pytest.approx(np.linalg.norm(v))
    rec = records.AirData(0.0, v, np.zeros((3, 3)))
    assert alpha == pytest.approx(rec.alpha) and beta == pytest.approx(rec.beta)
    J = angles_jacobian(v)
    eps = 1e-6
    for i in range(3):
        dv = np.zeros(3)
        dv[i] = eps
        numeric = (np.array(angles(v + dv)) - np.array(angles(v - dv))) / (2 * eps)
        assert np.allclose(J[:, i], numeric, rtol=1e-6, atol=1e-9)


def test_angular_acceleration_fit_has_no_lag_on_quadratics_and_its_stated_noise():
    fit = AngularAccelerationFit(0.1, 2)         # 21 samples at 200 Hz
    h = 0.005
    result = None
    for k in range(60):
        t = k * h
        result = fit.push(t, np.array([1.0 + 2.0 * t + 3.0 * t * t, -t * t, 0.5]))
    t = 59 * h
    assert np.allclose(result[0], [2.0 + 6.0 * t, -2.0 * t, 0.0], atol=1e-9)
    assert result[1] == pytest.approx(h)
    rng = np.random.default_rng(1)
    fit.reset()
    samples = []
    for k in range(4000):
        out = fit.push(k * h, rng.normal(0.0, 0.01, 3))
        if out is not None:
            samples.append(out[0])
    measured = np.std(np.array(samples))
    assert measured == pytest.approx(fit.noise_gain(h) * 0.01, rel=0.1)


def test_moment_equations_against_numpy(fighter):
    extractor = CoefficientExtractor(fighter)
    inertia = fighter.mass.inertia
    w = np.array([0.4, -0.7, 0.2])
    wdot = np.array([1.5, 0.3, -0.8])
    expected = inertia @ wdot + np.cross(w, inertia @ w)
    assert np.allclose(extractor.moments(w, wdot), expected, rtol=1e-12)
    qbar = 5000.0
    c = extractor.measure(qbar, np.array([1.0, 2.0, -30.0]), w, wdot)
    g = fighter.geometry
    assert math.isnan(c[0])
    assert c[2] == pytest.approx(fighter.mass.mass_kg * -30.0 / (qbar * g.area_m2))
    assert c[4] == pytest.approx(expected[1] / (qbar * g.area_m2 * g.chord_m))
    assert c[3] == pytest.approx(expected[0] / (qbar * g.area_m2 * g.span_m))
    assert np.isnan(extractor.measure(qbar, np.zeros(3), w, None)[3:]).all()


def test_step_with_decay_is_step_and_step_jacobian(fighter):
    u0 = Inputs(alpha=0.5, airspeed=90.0, alpha_dot=0.4, beta=0.05, beta_dot=0.1)
    u1 = Inputs(alpha=0.52, airspeed=89.0, alpha_dot=0.5, beta=0.06, beta_dot=0.1)
    x = np.array([0.6, 0.01])
    x1, decay = fighter.step_with_decay(x, u0, u1, 0.005)
    assert np.array_equal(x1, fighter.step(x, u0, u1, 0.005))
    assert np.array_equal(np.diag(decay), fighter.step_jacobian(u0, u1, 0.005))


def _record(t):
    return records.Controls(t, 0.0, 0.0, 0.0)


def test_reorder_buffer_orders_holds_and_drops():
    buf = ReorderBuffer(0.02)
    out = []
    for t in (0.000, 0.010, 0.005, 0.030, 0.021, 0.060):
        out += [r.t for r in buf.push(_record(t))]
    assert out == [0.000, 0.005, 0.010, 0.021, 0.030]
    assert buf.push(_record(0.025)) == [] and buf.dropped == 1
    assert [r.t for r in buf.flush()] == [0.060]
    immediate = ReorderBuffer(0.0)
    assert [r.t for r in immediate.push(_record(1.0))] == [1.0]
    assert immediate.push(_record(0.5)) == [] and immediate.dropped == 1
    ties = ReorderBuffer(0.0)
    a, b = records.Controls(1.0, 1.0, 0.0, 0.0), records.Controls(1.0, 2.0, 0.0, 0.0)
    assert ties.push(a) == [a] and ties.push(b) == [b]


def _imu(t):
    return records.ImuSample(t, np.zeros(3), np.zeros(3))


def test_reorder_buffer_holds_records_stamped_ahead_of_its_clock_for_the_clock():
    buf = ReorderBuffer(0.02, clock=records.ImuSample, hold_s=0.2)
    out = []
    for record in (_imu(0.00), _imu(0.01), _record(0.15), _record(0.16)):
        out += [(type(r).__name__, r.t) for r in buf.push(record)]
    # without the clock, the controls at 0.15/0.16 s would have released (and so made too
    # late) every IMU sample up to 0.14 s
    assert out == []
    for t in (0.02, 0.03, 0.04):
        out += [(type(r).__name__, r.t) for r in buf.push(_imu(t))]
    assert out == [('ImuSample', 0.00), ('ImuSample', 0.01), ('ImuSample', 0.02)]
    assert buf.dropped == 0
    # ahead by more than hold_s (the clock has stopped): released hold_s behind the newest
    late = [r.t for r in buf.push(_record(0.40))]
    assert late == [0.03, 0.04, 0.15, 0.16]
    assert buf.push(_imu(0.155)) == [] and buf.dropped == 1


@pytest.mark.parametrize('spill', [False, True])
def test_smoother_equals_a_hand_written_rts_on_an_affine_system(spill, monkeypatch):
    """
    Scalar x_k = a_k x_{k-1} + b_k + w: filterpy's RTS with the offset shift vs the textbook.

    Also with the history spilled in chunks of 7 steps (smoothed a chunk at a time).
    """
    from aerostate_ros.estimation import spill as spill_files
    monkeypatch.setattr(spill_files, 'CHUNK', 7)
    model = SeparationModel.__new__(SeparationModel)   # only state_bounds / n_states are used
    rng = np.random.default_rng(3)
    n = 60
    a = rng.uniform(0.8, 0.99, n)
    b = rng.uniform(0.0, 0.1, n)
    q = rng.uniform(1e-4, 1e-3, n)
    r = 1e-2
    history = FilterHistory(1, spill=spill)
    x, P = 0.5, 0.04
    history.start(np.array([x]))
    history.updated(np.array([x]), np.array([[P]]))
    xs, Ps, priors, Pps = [x], [P], [x], [P]
    z = rng.uniform(0.2, 0.8, n)
    for k in range(1, n):
        xp, Pp = a[k] * x + b[k], a[k] ** 2 * P + q[k]
        history.predicted(np.array([xp]), np.array([[a[k]]]), np.array([q[k]]))
        K = Pp / (Pp + r)
        x, P = xp + K * (z[k] - xp), (1 - K) * Pp
        history.updated(np.array([x]), np.array([[P]]))
        xs.append(x), Ps.append(P), priors.append(xp), Pps.append(Pp)
    smooth_x, smooth_P = list(xs), list(Ps)
    for k in range(n - 2, -1, -1):
        C = Ps[k] * a[k + 1] / Pps[k + 1]
        smooth_x[k] = xs[k] + C * (smooth_x[k + 1] - priors[k + 1])
        smooth_P[k] = Ps[k] + C * C * (smooth_P[k + 1] - Pps[k + 1])
    got_x, got_std = rts_smooth(history, model)
    assert (len(list(history.chunks())) > 5) == spill
    assert np.allclose(got_x[:, 0], smooth_x, atol=1e-12)
    assert np.allclose(got_std[:, 0], np.sqrt(smooth_P), atol=1e-12)


def test_settings_noise_reaches_the_tracker():
    from aerostate_ros.estimation.kinematics import AirDataTracker
    tracker = AirDataTracker(EstimatorSettings.default().with_changes(vane_noise_deg=0.5))
    assert tracker.R[1, 1] == pytest.approx(math.radians(0.5) ** 2)


def test_divergence_names_non_finite_and_indefinite_states(fighter):
    """
    The health check after every step names non-finite and indefinite states.

    A NaN or ±inf anywhere in the mean or the covariance, a covariance that is not positive
    definite, or x's 1σ above 1.
    """
    noise = ProcessNoise(fighter, [1e-5, 1e-4], 0.01, 0.5)
    filt = FlowStateFilter(fighter, ('C_Z', 'C_l'), noise, [1e-3, 1e-4], gate=5.0)
    filt.initialize([0.9, 0.0], [0.01, 0.01], [0.01, 0.001])
    assert filt.divergence() is None
    healthy_x, healthy_P = filt.x.copy(), filt.P.copy()
    for where, value in [((3, 3), math.inf), ((1, 2), math.nan), ((0, 3), -math.inf)]:
        filt._kf.P = healthy_P.copy()
        filt._kf.P[where] = filt._kf.P[where[::-1]] = value
        assert filt.divergence() == 'non-finite mean or covariance', where
    filt._kf.P = healthy_P.copy()
    filt._kf.x = healthy_x.copy()
    filt._kf.x[2] = math.nan
    assert filt.divergence() == 'non-finite mean or covariance'
    filt._kf.x = healthy_x.copy()
    filt._kf.P = healthy_P.copy()
    filt._kf.P[0, 1] = filt._kf.P[1, 0] = 1.0            # |correlation| > 1
    assert filt.divergence() == 'covariance not positive definite'
    filt._kf.P = healthy_P.copy()
    filt._kf.P[0, 0] = 1.5
    assert filt.divergence().startswith('x 1-sigma')


@pytest.mark.parametrize('rate_hz,samples', [(50.0, 6), (200.0, 21), (400.0, 41)])
def test_angular_acceleration_fit_window_is_in_seconds(rate_hz, samples):
    """The 0.1 s window keeps its span at every rate, its count steady under stamp jitter."""
    h = 1.0 / rate_hz
    fit = AngularAccelerationFit(0.1, 2)
    result = None
    for k in range(int(rate_hz)):
        t = k * h
        result = fit.push(t, np.array([1.0 + 2.0 * t + 3.0 * t * t, -t * t, 0.5]))
    assert fit._samples == samples
    assert np.allclose(result[0], [2.0 + 6.0 * t, -2.0 * t, 0.0], atol=1e-8)
    fit.reset()
    rng = np.random.default_rng(3)
    counts = set()
    for k in range(int(rate_hz)):
        if fit.push(k * h + rng.uniform(-0.05, 0.05) * h, np.zeros(3)) is not None:
            counts.add(fit._samples)
    assert counts == {samples}


def test_air_data_tracker_process_noise_is_per_second_not_per_imu_sample():
    """One second of prediction adds the same velocity variance at 25 Hz as at 400 Hz."""
    from aerostate_ros.estimation.kinematics import AirDataTracker
    # gravity known and fixed: only the specific-force error moves the velocity's variance
    settings = EstimatorSettings.default().with_changes(gravity_random_walk_mps2=0.0)
    growth = []
    for rate in (25.0, 400.0):
        tracker = AirDataTracker(settings)
        tracker.initialize(0.0, 100.0, 0.1, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81))
        tracker._kf.P[3:, :] = 0.0
        tracker._kf.P[:, 3:] = 0.0
        before = tracker._kf.P[:3, :3].copy()
        for k in range(1, int(rate) + 1):
            tracker.add_imu(k / rate, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81))
        growth.append(np.trace(tracker._kf.P[:3, :3] - before))
    expected = 3.0 * settings.specific_force_process_noise_mps2 ** 2 * 1.0
    assert growth == pytest.approx([expected, expected], rel=1e-6)


def test_change_gate_records_each_outcome_in_the_aid_source_status():
    from aerostate_ros.estimation.aid_source import AidSourceStatus, InnovationGate
    from aerostate_ros.estimation.rate_gate import ChangeGate, CONTROLS, control_components

    settings = EstimatorSettings.default()
    gate = ChangeGate(control_components(settings), InnovationGate(5.0, 0.5))
    statuses = {CONTROLS: AidSourceStatus(CONTROLS)}
    status = statuses[CONTROLS]
    level, spike, step = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 0.0]
    assert gate.check(0.00, level, statuses) == (level, False)       # untested: taken
    assert (status.fused, status.fused_count, math.isnan(status.test_ratio)) == (True, 1, True)
    assert gate.check(0.02, level, statuses) == (level, False)
    assert (status.fused_count, status.test_ratio) == (2, 0.0)
    assert gate.check(0.04, spike, statuses) == (level, False)       # a spike: rejected
    assert (status.rejected, status.rejected_count, status.rejected_since) == (True, 1, 0.04)
    assert status.innovation == 1.0 and status.test_ratio > 1.0
    assert gate.check(0.06, level, statuses) == (level, False)       # back: fused
    assert (status.fused, status.rejected_since) == (True, math.inf)
    assert gate.check(0.08, step, statuses) == (level, False)        # a step of the surface
    assert gate.check(0.10, step, statuses) == (step, True)          # agrees: a new level
    assert (status.fused, status.rejected, status.shifts_accepted) == (False, False, 1)
    assert (status.rejected_count, status.fused_count, status.rejected_since) == (2, 3, math.inf)
    gate.reset()
    assert gate.check(0.12, level, statuses) == (level, False)       # after a restart
    assert (status.fused, status.fused_count) == (True, 4)
