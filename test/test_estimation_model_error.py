"""
The estimator given tables that are wrong: envelope corrections, table uncertainty, buffet.

The bundled pitch-up bag was synthesized with the packaged configuration;
here the estimator is given a copy whose static envelopes are off by a
smooth α-dependent ±10 % (sums of sinusoids: not the estimator's own
piecewise-linear correction basis). The truth's x then comes from the
estimator's own flow-state dynamics (a consistency check of the table
learning, not evidence of accuracy on another generator:
benchmarks/model_error.py and doc/design.md for that).
"""

import dataclasses
import math

from aerostate_ros import records
from aerostate_ros.bag import BagReader
from aerostate_ros.estimation import FlowStateEstimator
from aerostate_ros.estimation.buffet import BuffetNoise
from aerostate_ros.estimation.corrections import (
    corrected_configuration,
    correction_nodes,
    EnvelopeCorrections,
)
from aerostate_ros.estimation.validation import InputPipeline
from aerostate_ros.model import load_model
from aerostate_ros.model.config import build_model, read_yaml
from aerostate_ros.replay import report
from aerostate_ros.replay.direct import load_settings, read_bag, ReplayResult
import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt
import yaml

ENVELOPES = ('C_Z1', 'C_Z2', 'C_m1', 'C_m2')


@pytest.fixture(scope='module')
def nominal(repo_root):
    return read_yaml(repo_root / 'config' / 'generic_fighter.yaml')


def perturbed(nominal, amplitude=0.1, seed=3):
    """
    Return the configuration with each envelope times 1 + A·s(α).

    s is a normalized sum of three seeded sinusoids in α.
    """
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in nominal.items()}
    alpha = np.asarray(data['tables']['alpha_deg'], dtype=float)
    rng = np.random.default_rng(seed)
    for name in ENVELOPES:
        s = sum(rng.uniform(0.3, 1.0)
                * np.sin(2 * np.pi * alpha / rng.uniform(40, 160) + rng.uniform(0, 6.3))
                for _ in range(3))
        data['tables'][name] = (np.asarray(data['tables'][name])
                                * (1.0 + amplitude * s / np.abs(s).max())).tolist()
    return data


def run(bag, model, settings, transform=None):
    """(ReplayResult with the smoother's pass, estimator) of ``bag`` with ``model``."""
    estimator = FlowStateEstimator(model, settings, keep_history=True)
    pipeline = InputPipeline(estimator, settings)
    inputs, truth = read_bag(bag, validator=pipeline.validator)
    if transform is not None:
        inputs = transform(inputs, truth)
    estimates = []
    for record in inputs:
        estimates.extend(pipeline.push(record))
    estimates.extend(pipeline.finish())
    result = ReplayResult(bag=str(bag), model=model, settings=settings, estimates=estimates,
                          health=estimator.health, elapsed_s=1.0, records=len(inputs),
                          duration_s=inputs[-1].t - inputs[0].t,
                          start_time_ns=BagReader(bag).start_time_ns(), truth=truth)
    _, result.smoothed_state, result.smoothed_std = estimator.smoothed()
    return result, estimator


@pytest.fixture(scope='module')
def wrong_tables(repo_root, nominal):
    """
    Run pitch_up_60 with the envelopes ±10 % off.

    Returns (learned run, run taking the tables as exact, the given model, its
    configuration).
    """
    data = perturbed(nominal)
    model = build_model(data, source='perturbed')
    bag = repo_root / 'bags' / 'pitch_up_60.mcap'
    settings = load_settings()
    learned = run(bag, model, settings)
    exact = run(bag, model, settings.with_changes(table_corrections='exact'))
    return learned, exact, model, data


def test_hat_corrections_and_their_jacobian(nominal):
    model = build_model(nominal, source='nominal')
    nodes = correction_nodes(model.alpha_range, math.radians(10.0))
    assert nodes[0] == model.alpha_range[0] and nodes[-1] == pytest.approx(model.alpha_range[1])
    corrections = EnvelopeCorrections(model, ('C_Z', 'C_l', 'C_m'), nodes,
                                      dict.fromkeys(ENVELOPES, 0.1), 0.0)
    assert corrections.tables == ENVELOPES and corrections.size == 4 * len(nodes)
    assert np.all(corrections.prior_std > 0.0)
    values = list(np.random.default_rng(1).normal(0.0, 0.05, corrections.size))
    for alpha in np.radians([-20.0, 3.0, 37.0, 90.0, 95.0]):
        i, w = corrections.hats(alpha)
        assert 0.0 <= w <= 1.0 and 0 <= i < len(nodes) - 1
        for name in ('C_Z', 'C_m'):
            delta, slope, columns = corrections.terms(name, 0.4, alpha, values)
            assert delta == pytest.approx(sum(v * values[j] for j, v in columns))
            h = 1e-6
            up = corrections.terms(name, 0.4 + h, alpha, values)[0]
            assert slope == pytest.approx((up - delta) / h, rel=1e-4, abs=1e-9)
        assert corrections.terms('C_l', 0.4, alpha, values) == (0.0, 0.0, ())


@pytest.mark.slow
def test_learned_tables_keep_x_and_its_sigma_honest(wrong_tables):
    (learned, _), (exact, _), _, _ = wrong_tables
    good, bad = report.summary(learned), report.summary(exact)
    # Taking wrong tables as exact, the filter explains their error as x, overconfidently.
    assert bad['x_nees'] > 3.0, bad
    assert good['x_rmse_filter'] < 0.5 * bad['x_rmse_filter'], (good, bad)
    assert good['x_rmse_filter'] <= 0.03
    assert good['coverage_2sigma'] >= 0.9
    assert good['x_rmse_smoother'] <= good['x_rmse_filter']
    assert good['coverage_2sigma_smoother'] >= 0.9
    assert good['C_Z_ratio_dynamic'] >= 3.0


@pytest.mark.slow
def test_corrections_go_towards_the_true_tables_where_the_flight_covered_them(
        wrong_tables, nominal):
    (_, estimator), _, model, _ = wrong_tables
    corrections, values, covariance = estimator.table_corrections
    std = np.sqrt(covariance.diagonal())
    learned = std < 0.5 * corrections.prior_std            # where the flight taught them
    assert learned.sum() >= 4
    alpha_deg = nominal['tables']['alpha_deg']
    k = len(corrections.nodes)
    errors_before, errors_after = [], []
    for j, table in enumerate(corrections.tables):
        truth = np.interp(np.degrees(corrections.nodes), alpha_deg, nominal['tables'][table])
        given = np.array([float(model.tables[table](a)) for a in corrections.nodes])
        part = learned[j * k:(j + 1) * k]
        errors_before += list((truth - given)[part])
        errors_after += list((truth - given - values[j * k:(j + 1) * k])[part])
    assert np.sqrt(np.mean(np.square(errors_after))) < 0.5 * np.sqrt(
        np.mean(np.square(errors_before)))


@pytest.mark.slow
def test_corrections_and_buffet_are_csv_columns(wrong_tables):
    (learned, estimator), _, _, _ = wrong_tables
    columns = report.columns(learned)
    corrections = estimator.table_corrections[0]
    for name in corrections.names:
        assert np.all(np.isfinite(columns[name])) and np.all(columns[f'{name}_std'] > 0.0)
    assert np.all(columns['C_Z_buffet_std'] >= 0.0)


@pytest.mark.slow
def test_the_written_configuration_carries_the_learned_tables(wrong_tables, tmp_path):
    (_, estimator), _, model, data = wrong_tables
    corrections, values, covariance = estimator.table_corrections
    written = corrected_configuration(data, corrections, values, covariance)
    path = tmp_path / 'next_flight.yaml'
    path.write_text(yaml.safe_dump(written, sort_keys=False))
    again = load_model(path)
    assert set(again.table_std) == set(corrections.tables)
    following = EnvelopeCorrections(again, ('C_Z',), corrections.nodes,
                                    dict.fromkeys(ENVELOPES, 0.1), 0.0)
    # Its prior is this flight's posterior: narrower where the flight covered the tables.
    learned = np.sqrt(covariance.diagonal()) < 0.5 * corrections.prior_std
    assert np.all(following.prior_std[learned] < 0.6 * corrections.prior_std[learned])
    k = len(corrections.nodes)
    for j, table in enumerate(corrections.tables):
        alpha = np.radians(20.0)          # a node and a grid point of the tables
        shift = np.interp(alpha, corrections.nodes, values[j * k:(j + 1) * k])
        assert float(again.tables[table](alpha)) == pytest.approx(
            float(model.tables[table](alpha)) + shift, abs=1e-5)


def test_buffet_variance_from_the_innovations():
    rng = np.random.default_rng(3)
    s, b = 0.01 ** 2, 0.05 ** 2

    def feed(noise, variance):
        for _ in range(4000):        # the filter's S includes what the buffet added
            added = noise.added_variance(0.005)
            noise.observe(0.005, [rng.normal(0.0, math.sqrt(variance))], [s + added[0]],
                          added, [True])

    noise = BuffetNoise(1, 0.5, 0.0, 5.0)
    feed(noise, s + b)
    assert noise.variance[0] == pytest.approx(b, rel=0.3)
    consistent = BuffetNoise(1, 0.5, 0.0, 5.0)
    feed(consistent, s)
    assert consistent.variance[0] < 0.1 * b
    assert noise.added_variance(0.005) == [noise.variance[0]]
    noise.configure(0.5, 0.05, 5.0)
    assert noise.added_variance(0.005)[0] == pytest.approx(20.0 * noise.variance[0])


def test_buffet_variance_ignores_a_sustained_step_in_the_innovations():
    """
    A step the gate rejects, then the filter's absorbing it, leave b at the noise's level.

    Taking y² as it came (clipped at the gate), b rose to about 24 times the noise's variance.
    """
    rng = np.random.default_rng(4)
    s = 0.01 ** 2
    noise = BuffetNoise(1, 0.5, 0.05, 5.0)
    for k in range(2000):
        step = 0.2 if 200 <= k < 300 else 0.0   # rejected for 0.5 s, then taken up: y ~ 0
        added = noise.added_variance(0.005)
        y = step + rng.normal(0.0, 0.01)
        noise.observe(0.005, [y], [s + added[0]], added, [y * y <= 25.0 * (s + added[0])])
        assert noise.variance[0] < 2.0 * s
    b = 0.03 ** 2
    rho = math.exp(-0.005 / 0.05)                  # buffet correlated over 0.05 s
    ou = np.zeros(8000)
    for k in range(1, len(ou)):
        ou[k] = rho * ou[k - 1] + math.sqrt(1.0 - rho * rho) * rng.standard_normal()
    sos = butter(2, [2.0, 10.0], btype='bandpass', fs=200.0, output='sos')
    band = sosfiltfilt(sos, rng.standard_normal(8000))
    found = []
    for shape in (ou, band / band.std()):
        estimate = BuffetNoise(1, 0.5, 0.05, 5.0)
        estimates = []
        for k, load in enumerate(math.sqrt(b) * shape):
            added = estimate.added_variance(0.005)
            estimate.observe(0.005, [load + rng.normal(0.0, 0.01)], [s + added[0]], added,
                             [True])
            if k >= 2000:
                estimates.append(estimate.variance[0])
        found.append(np.mean(estimates))
    assert found[0] == pytest.approx(b, rel=0.3)
    assert b < found[1] < 2.0 * b              # less low-frequency power: conservative


def buffet(seed=11, std=0.05):
    """
    Return a transform adding buffet to the inputs.

    Band-limited (2-12 Hz) C_Z loads of 1σ std·(1 − x_true) enter the
    accelerometer through q̄S/m.
    """
    def transform(inputs, truth):
        model_scale = 27.87 / 9298.6           # S/m of the packaged configuration
        imu = [i for i, r in enumerate(inputs) if isinstance(r, records.ImuSample)]
        t = np.array([inputs[i].t for i in imu])
        pressure = [r for r in inputs if isinstance(r, records.DynamicPressure)]
        qbar = np.interp(t, [r.t for r in pressure], [r.pascal for r in pressure])
        sos = butter(4, [2.0, 12.0], btype='bandpass', fs=200.0, output='sos')
        shape = sosfiltfilt(sos, np.random.default_rng(seed).standard_normal(len(t)))
        load = std * (1.0 - truth.at(t)['x']) * shape / shape.std()
        out = list(inputs)
        for k, i in enumerate(imu):
            out[i] = dataclasses.replace(out[i], linear_acceleration=out[i].linear_acceleration
                                         + np.array([0.0, 0.0, load[k] * qbar[k] * model_scale]))
        return out
    return transform


@pytest.mark.slow
def test_buffet_raises_the_noise_not_x(repo_root, nominal):
    model = build_model(nominal, source='nominal')
    bag = repo_root / 'bags' / 'pitch_up_60.mcap'
    settings = load_settings()
    result, estimator = run(bag, model, settings, buffet())
    figures = report.summary(result)
    assert figures['x_rmse_filter'] <= 0.05
    assert figures['coverage_2sigma'] >= 0.9
    assert max(e.buffet_std['C_Z'] for e in result.estimates) > 0.02
    unaware, _ = run(bag, model, settings.with_changes(buffet_time_constant_s=0.0), buffet())
    assert report.summary(unaware)['x_rmse_filter'] > 1.3 * figures['x_rmse_filter']


@pytest.mark.slow
def test_replay_writes_the_next_flights_configuration(repo_root, run_aerostate, tmp_path):
    bag = repo_root / 'bags' / 'elevator_doublet.mcap'
    out = tmp_path / 'next.yaml'
    done = run_aerostate('replay', bag, '--direct', '--csv', tmp_path / 'e.csv',
                         '--write-config', out, timeout=600)
    assert done.returncode == 0, done.stderr
    model = load_model(out)
    assert set(model.table_std) == {'C_Z1', 'C_Z2'}
    # The doublets fly at alpha 3-7 deg: the tables are taught there, not at 60 deg.
    narrow = float(model.table_std['C_Z1'](math.radians(5.0)))
    wide = float(model.table_std['C_Z1'](math.radians(60.0)))
    assert narrow < 0.5 * wide
    refused = run_aerostate('replay', bag, '--csv', tmp_path / 'f.csv', '--out',
                            tmp_path / 'o.mcap', '--write-config', tmp_path / 'x.yaml')
    assert refused.returncode == 2
    assert refused.stderr.strip().count('\n') == 0 and '--write-config' in refused.stderr
    assert not (tmp_path / 'x.yaml').exists() and not (tmp_path / 'f.csv').exists()
