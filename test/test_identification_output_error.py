"""
Output-error identification (`aerostate identify`) on freshly synthesized bags.

The bags are synthesized here with a seed that is not bundled in bags/, with
the default sensor noise; the fit starts 40% off every parameter.
"""

import contextlib
import io
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.config import load_model, read_yaml
from aerostate_ros.replay import direct, report
import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]

SEED = 7321
TRUTH = {'tau1': 12.0, 'tau2': 5.0, 'a1': 7.0, 'alpha_star': 30.0, 'blend_a': 0.3,
         'K_beta': 0.6, 'tau3': 3.0}
# Issue 6 targets: relative error
TOLERANCE = {'tau1': 0.05, 'tau2': 0.05, 'a1': 0.03, 'alpha_star': 0.03, 'K_beta': 0.10,
             'tau3': 0.10}


def _start_40_percent_off(repo_root, path):
    data = read_yaml(repo_root / 'config' / 'generic_fighter.yaml')
    flow = data['flow_state']
    flow['tau1'] *= 1.4
    flow['tau2'] /= 1.4
    flow['x0']['a1_per_rad'] *= 1.4
    flow['x0']['alpha_star_deg'] /= 1.4
    data['blend_a'] *= 1.4
    data['roll_vortex']['K_beta'] /= 1.4
    data['roll_vortex']['tau3'] *= 1.4
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope='module')
def fresh_bags(tmp_path_factory):
    from aerostate_ros.cli import main
    directory = tmp_path_factory.mktemp('bags')
    bags = {}
    for preset in ('pitch_up_60', 'roll_oscillation_35'):
        bags[preset] = directory / f'{preset}_{SEED}.mcap'
        assert main(['synth', preset, '--seed', str(SEED), '--out', str(bags[preset])]) == 0
    return bags


@pytest.fixture(scope='module')
def identified(repo_root, tmp_path_factory, fresh_bags):
    """`aerostate identify` of both bags from 40% off: (exit status, stdout, FIT.yaml, plot)."""
    from aerostate_ros.cli import main
    directory = tmp_path_factory.mktemp('fit')
    start = _start_40_percent_off(repo_root, directory / 'start.yaml')
    out, plot = directory / 'fit.yaml', directory / 'fit.png'
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        status = main(['identify', str(fresh_bags['pitch_up_60']),
                       str(fresh_bags['roll_oscillation_35']), '--config', str(start),
                       '--out', str(out), '--plot', str(plot)])
    return status, stdout.getvalue(), out, plot


def test_fit_from_40_percent_off_meets_the_issue_targets(identified, fresh_bags):
    status, stdout, out, plot = identified
    assert status == 0
    assert 'parameter' in stdout and 'std error' in stdout
    assert plot.stat().st_size > 10_000

    model = load_model(out)                      # loads as it is, identification: ignored
    assert model.flow.tau1 != pytest.approx(16.8)
    block = yaml.safe_load(out.read_text())['identification']
    fitted = block['parameters']
    for name, tolerance in TOLERANCE.items():
        assert abs(fitted[name]['estimate'] / TRUTH[name] - 1.0) < tolerance, (name, fitted[name])
        assert fitted[name]['start'] != pytest.approx(TRUTH[name], rel=0.25)
    # interval coverage is the calibration benchmark's job
    # (python -m aerostate_ros.identification.calibration)
    assert all(fitted[name]['standard_error'] > 0.0 for name in TRUTH)
    # the identification block records estimates to 6 significant digits
    assert model.flow.tau1 == pytest.approx(fitted['tau1']['estimate'], rel=1e-5)
    assert model.K_beta == pytest.approx(fitted['K_beta']['estimate'], rel=1e-5)
    assert math.isclose(math.degrees(model.flow.x0.alpha_star), fitted['alpha_star']['estimate'],
                        rel_tol=1e-5)
    corr = np.array(block['correlation']['matrix'])
    assert corr.shape == (7, 7) and np.allclose(np.diag(corr), 1.0)
    assert [b['path'] for b in block['bags']] == [str(fresh_bags['pitch_up_60']),
                                                  str(fresh_bags['roll_oscillation_35'])]
    # the C_Z residuals are correlated (0.1 s smoothing, noisy α): the sandwich widens a1, α*
    assert fitted['a1']['variance_inflation'] > 1.2
    assert fitted['alpha_star']['variance_inflation'] > 1.2
    assert not block['warnings'], block['warnings']


def test_sensor_biases_are_recovered(identified, fresh_bags):
    """Vane and accelerometer biases per bag against those the synthesis drew (its metadata)."""
    from aerostate_ros.bag import BagReader
    biases = yaml.safe_load(identified[2].read_text())['identification']['sensor_biases']
    for b, preset in enumerate(('pitch_up_60', 'roll_oscillation_35'), start=1):
        with BagReader(fresh_bags[preset]) as reader:
            drawn = yaml.safe_load(reader.metadata()['sensor_errors'])
        for name, true in (('alpha_bias', drawn['vane_bias_deg'][0]),
                           ('beta_bias', drawn['vane_bias_deg'][1]),
                           ('accel_bias_z', drawn['accel_bias_mps2'][2])):
            fitted = biases[f'{name}[{b}]']
            assert abs(fitted['estimate'] - true) < 4.0 * fitted['standard_error'], (name, b, true)


def test_estimator_with_the_fitted_configuration_on_a_held_out_maneuver(identified, tmp_path,
                                                                        repo_root):
    """
    The estimator with the fitted configuration predicts a held-out maneuver.

    The x RMSE of the estimator on this seed's pitch_up_90 with the fitted configuration is within
    the issue's 1.5 times the one with the true configuration. blend_a, which the two training
    bags fix only to about 5 %, moves the x the estimator reads from C_Z.
    """
    from aerostate_ros.cli import main
    held_out = tmp_path / f'pitch_up_90_{SEED}.mcap'
    assert main(['synth', 'pitch_up_90', '--seed', str(SEED), '--out', str(held_out)]) == 0
    true = x_rmse(held_out, load_model(repo_root / 'config' / 'generic_fighter.yaml'))
    fitted = x_rmse(held_out, load_model(identified[2]))
    # 1.27 on this seed (0.00194 against 0.00153) with the estimator learning table
    # corrections, 1.07 before; the 20-seed calibration of doc/benchmarks.md (17 of 20 within
    # 10 %, the worst 1.31) predates the corrections
    assert fitted <= 1.5 * true, (fitted, true)


def test_roll_parameters_from_a_pitch_only_bag_are_flagged(fresh_bags, repo_root):
    from aerostate_ros.identification.output_error import fit_output_error, read_maneuver
    start = read_yaml(repo_root / 'config' / 'generic_fighter.yaml')
    start['roll_vortex']['tau3'] = 4.2
    model = load_model(repo_root / 'config' / 'generic_fighter.yaml')
    maneuver = read_maneuver(fresh_bags['pitch_up_60'], model)
    with pytest.raises(AerostateError, match=r'excite none of the free parameters \(tau3\)'):
        fit_output_error(start, [maneuver], free=('tau3',))


@pytest.mark.parametrize('args, message', [
    (('--free', 'tau1,wingspan'), '--free: unknown parameter(s) wingspan'),
    (('--config', 'naca0015.yaml'), 'fits aircraft configurations'),
])
def test_bad_input_is_one_line_error(run_aerostate, repo_root, tmp_path, fresh_bags, args,
                                     message):
    args = tuple(str(repo_root / 'config' / a) if a.endswith('.yaml') else a for a in args)
    done = run_aerostate('identify', fresh_bags['pitch_up_60'],
                         '--out', tmp_path / 'f.yaml', *args)
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_missing_bag_is_one_line_error(run_aerostate, tmp_path, repo_root):
    done = run_aerostate('identify', tmp_path / 'none.mcap', '--out', tmp_path / 'f.yaml',
                         '--config', repo_root / 'config' / 'generic_fighter.yaml')
    assert done.returncode == 2 and 'none.mcap' in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def x_rmse(path, model) -> float:
    """Return the x RMSE of the estimator's filter on the bag ``path``, run with ``model``."""
    result = direct.run_direct(path, direct.load_settings(), model=model, smooth=False)
    return float(report.summary(result)['x_rmse_filter'])
