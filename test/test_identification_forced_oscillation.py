"""Forced-oscillation fit (Goman & Khrabrov 1994, Eqs. 8, 12) and `aerostate identify-fo`."""

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.identification.forced_oscillation import (
    fit_forced_oscillation,
    ForcedOscillationTable,
)
from aerostate_ros.model.config import load_model
import numpy as np
import pytest
import yaml

FIG4_FREQUENCIES = (0.015, 0.144, 0.306)   # ω c/V
FIG5_FREQUENCIES = (0.030, 0.061, 0.122)   # ω b/V
ANGLES_DEG = tuple(range(20, 52, 2))
NOISE = 0.02                               # of each column's largest magnitude


def _noisy(values, rng):
    values = np.asarray(values, dtype=float)
    return values + NOISE * np.max(np.abs(values)) * rng.standard_normal(values.shape)


def _read_csv(path):
    data = np.loadtxt(path, delimiter=',', skiprows=1)
    header = path.read_text().splitlines()[0].split(',')
    return header, data


@pytest.fixture(scope='module')
def wind_wing(repo_root):
    return load_model(repo_root / 'config' / 'delta_wing_a15_wind.yaml')


def _pitch_table(model, rng):
    rows = np.array([(a, k, *model.forced_oscillation_derivatives(a, k))
                     for a in np.radians(ANGLES_DEG) for k in FIG4_FREQUENCIES])
    return ForcedOscillationTable(rows[:, 0], rows[:, 1], _noisy(rows[:, 2], rng),
                                  _noisy(rows[:, 3], rng))


@pytest.mark.slow
def test_cli_recovers_tau1_from_noisy_derivatives_output(run_aerostate, repo_root, tmp_path,
                                                         wind_wing):
    config = repo_root / 'config' / 'delta_wing_a15_wind.yaml'
    clean = tmp_path / 'clean.csv'
    done = run_aerostate('derivatives', config, '--alpha-deg', ','.join(map(str, ANGLES_DEG)),
                         '--reduced-frequency', ','.join(map(str, FIG4_FREQUENCIES)),
                         '--csv', clean)
    assert done.returncode == 0, done.stderr
    header, data = _read_csv(clean)
    rng = np.random.default_rng(20240601)
    data[:, 2] = _noisy(data[:, 2], rng)
    data[:, 3] = _noisy(data[:, 3], rng)
    noisy = tmp_path / 'noisy.csv'
    np.savetxt(noisy, data, delimiter=',', header=','.join(header), comments='', fmt='%.10g')

    out = tmp_path / 'fit.yaml'
    done = run_aerostate('identify-fo', noisy, '--out', out)
    assert done.returncode == 0, done.stderr
    assert 'tau1 =' in done.stdout
    fit = yaml.safe_load(out.read_text())['forced_oscillation_fit']
    truth = wind_wing.flow.tau1
    assert abs(fit['tau1'] - truth) < 0.05 * truth
    assert abs(fit['tau1'] - truth) < 3.0 * fit['tau1_standard_error']
    true_gain = [wind_wing.breakdown_gain(math.radians(a)) for a in fit['alpha_deg']]
    err = np.abs(np.array(fit['K']) - true_gain)
    assert np.all(err < 4.0 * np.array(fit['K_standard_error']) + 1e-9)
    assert fit['attached']['C_att']['fitted'] is True
    meta = yaml.safe_load(out.read_text())['identification']
    assert meta['source'] == str(noisy) and len(meta['source_sha256']) == 64
    assert meta['reduced_frequencies'] == list(FIG4_FREQUENCIES)


@pytest.mark.slow
def test_two_standard_error_interval_covers_tau1_at_the_nominal_rate(wind_wing):
    rng = np.random.default_rng(7)
    covered = []
    for _ in range(60):
        fit = fit_forced_oscillation(_pitch_table(wind_wing, rng))
        covered.append(abs(fit.tau1 - wind_wing.flow.tau1) <= 2.0 * fit.tau1_standard_error)
    # 95% nominal; 60 draws: below 85% would be a 3-sigma miss of a calibrated interval
    assert np.mean(covered) >= 0.85


def test_given_attached_damping_is_held_and_recovered_without_noise(wind_wing):
    rows = np.array([(a, k, *wind_wing.forced_oscillation_derivatives(a, k))
                     for a in np.radians(ANGLES_DEG) for k in FIG4_FREQUENCIES])
    table = ForcedOscillationTable(*rows.T)
    attached = wind_wing.C_Lq + wind_wing.C_Lalpha_dot
    fit = fit_forced_oscillation(table, attached=attached)
    assert fit.attached['C_att'] == (attached, None)
    assert fit.tau1 == pytest.approx(wind_wing.flow.tau1, rel=1e-8)
    slopes = [wind_wing.forced_oscillation_derivatives(a, 0.0)[0] for a in fit.alpha]
    assert fit.static_slope == pytest.approx(slopes, rel=1e-6, abs=1e-8)


@pytest.mark.slow
def test_roll_fit_recovers_tau1_and_roll_gain_with_eq12(wind_wing, repo_root, run_aerostate,
                                                        tmp_path):
    rng = np.random.default_rng(3)
    rows = np.array([(a, k, *wind_wing.roll_forced_oscillation_derivatives(a, k))
                     for a in np.radians(ANGLES_DEG) for k in FIG5_FREQUENCIES])
    rows[:, 3] = _noisy(rows[:, 3], rng)
    csv = tmp_path / 'roll.csv'
    rows[:, 0] = np.degrees(rows[:, 0])
    np.savetxt(csv, rows, delimiter=',',
               header='alpha_deg,reduced_frequency,in_phase,out_of_phase',
               comments='', fmt='%.10g')
    out = tmp_path / 'roll_fit.yaml'
    done = run_aerostate('identify-fo', csv, '--out', out, '--coefficient', 'C_l',
                         '--config', repo_root / 'config' / 'delta_wing_a15_wind.yaml')
    assert done.returncode == 0, done.stderr
    fit = yaml.safe_load(out.read_text())['forced_oscillation_fit']
    assert fit['motion'] == 'roll'
    assert abs(fit['tau1'] - wind_wing.flow.tau1) < 0.05 * wind_wing.flow.tau1
    true_gain = [wind_wing.roll_gain(math.radians(a)) for a in fit['alpha_deg']]
    err = np.abs(np.array(fit['K']) - true_gain)
    assert np.all(err < 4.0 * np.array(fit['K_standard_error']) + 1e-9)


def test_one_frequency_cannot_separate_tau1_from_the_gain(wind_wing):
    rows = np.array([(a, 0.144, *wind_wing.forced_oscillation_derivatives(a, 0.144))
                     for a in np.radians(ANGLES_DEG)])
    with pytest.raises(AerostateError, match='two distinct positive reduced frequencies'):
        fit_forced_oscillation(ForcedOscillationTable(*rows.T))


@pytest.mark.slow
@pytest.mark.parametrize('content, args, message', [
    ('alpha_deg,in_phase,out_of_phase\n30,1,2\n', (), 'missing column(s) reduced_frequency'),
    ('alpha_deg,reduced_frequency,in_phase,out_of_phase\n30,0.1,x,2\n', (), 'line 2'),
    ('alpha_deg,reduced_frequency,in_phase,out_of_phase\n30,0.1,1,2\n30,0.2,1,2\n',
     ('--coefficient', 'C_l'), 'needs --config'),
    ('alpha_deg,reduced_frequency,in_phase,out_of_phase\n30,0.1,1,2\n30,0.2,1,2\n',
     ('--attached', 'lots'), '--attached: must be a number'),
])
def test_bad_input_is_one_line_error(run_aerostate, tmp_path, content, args, message):
    csv = tmp_path / 'bad.csv'
    csv.write_text(content)
    done = run_aerostate('identify-fo', csv, '--out', tmp_path / 'fit.yaml', *args)
    assert done.returncode == 2
    assert message in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and 'Traceback' not in done.stderr
    assert not (tmp_path / 'fit.yaml').exists()
