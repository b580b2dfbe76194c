"""
Identification of envelope tables, the excitation screening and the checks of every fit.

Bags: the bundled ones (a fit's behaviour, not its statistics; those are
benchmarks/identification_tables.py's, over fresh seeds).
"""

import contextlib
import io
import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.identification.output_error import (
    fit_output_error,
    parse_free,
    read_maneuver,
)
from aerostate_ros.model.config import load_model, read_yaml
import pytest
import yaml


@pytest.fixture(scope='module')
def start(repo_root):
    return read_yaml(repo_root / 'config' / 'generic_fighter.yaml')


def test_free_names_envelope_nodes(start):
    names, covered = parse_free('tau1,env_C_Z1@30,env_C_m2@*', start)
    grid = start['tables']['alpha_deg']
    assert names[:2] == ('tau1', 'env_C_Z1@30')
    assert len(names) == 2 + len(grid) and covered == frozenset(names[2:])
    every, _ = parse_free('env@*', start)
    assert len(every) == 4 * len(grid)


@pytest.mark.parametrize('text, message', [
    ('env_C_Z1@33', '33 deg is not a node of tables.alpha_deg'),
    ('env_C_X0@30', 'the envelope must be one of C_Z1, C_Z2, C_m1, C_m2'),
    ('env_C_Z1@abc', 'is not an angle'),
    ('tau1,tau1', 'listed twice'),
    ('wingspan', 'unknown parameter(s) wingspan'),
])
def test_bad_free_lists_are_refused(start, text, message):
    with pytest.raises(AerostateError, match=message.replace('(', r'\(').replace(')', r'\)')):
        parse_free(text, start)


@pytest.mark.slow
def test_longitudinal_maneuver_holds_roll_parameters_and_keeps_finite_errors(
        repo_root, start, bags_dir):
    """A pitch-up excites neither K_β nor τ3 nor C_l: those are held, the rest stays finite."""
    model = load_model(repo_root / 'config' / 'generic_fighter.yaml')
    maneuver = read_maneuver(bags_dir / 'pitch_up_60.mcap', model)
    fit = fit_output_error(start, [maneuver], free=('tau1', 'tau2', 'a1', 'alpha_star',
                                                    'blend_a', 'K_beta', 'tau3'))
    assert set(fit.not_excited) == {'K_beta', 'tau3'}
    assert (1, 'C_l') not in fit.dropped_channels       # it shows the beta vane bias
    assert fit.estimate.standard_error('beta_bias[1]') > 0.0
    assert fit.free == ('tau1', 'tau2', 'a1', 'alpha_star', 'blend_a')
    for name in fit.free:
        assert math.isfinite(fit.estimate.standard_error(name)), name
        assert fit.estimate.standard_error(name) > 0.0, name
    assert not fit.failed_checks, fit.failed_checks
    assert any('K_beta: not excited' in w for w in fit.estimate.warnings)
    assert not any('not identifiable' in w for w in fit.estimate.warnings), fit.estimate.warnings
    truth = {'tau1': 12.0, 'tau2': 5.0, 'a1': 7.0}
    for name, value in truth.items():
        assert fit.estimate.value(name) == pytest.approx(value, rel=0.05), name


@pytest.fixture
def bags_dir(repo_root):
    return repo_root / 'bags'


def identify(*args):
    from aerostate_ros.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(['identify', *map(str, args)])
    return status, out.getvalue(), err.getvalue()


@pytest.mark.slow
def test_a_fit_failing_a_check_is_refused_unless_accepted(
        bags_dir, tmp_path, run_aerostate, start):
    """Attached flow only (α ≈ 5°) from α* = 12°: the fit runs off to "no stall at all"."""
    start['flow_state']['x0']['alpha_star_deg'] = 12.0
    config = tmp_path / 'start.yaml'
    config.write_text(yaml.safe_dump(start, sort_keys=False))
    out = tmp_path / 'fit.yaml'
    args = (bags_dir / 'elevator_doublet.mcap', '--config', config, '--out', out,
            '--free', 'a1,alpha_star', '--no-global')
    result = run_aerostate('identify', *args)
    assert result.returncode == 2, result.stdout
    lines = [line for line in result.stderr.strip().splitlines() if 'model runs' not in line]
    assert len(lines) == 1 and 'fails check' in lines[0], lines
    assert 'nothing written' in lines[0] and 'Traceback' not in result.stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ['start.yaml']
    failed = lines[0].split('fails check ')[1]
    status, stdout, _ = identify(*args, '--accept-failed-checks')
    assert status == 0 and 'accepted a fit failing check' in stdout
    checks = yaml.safe_load(out.read_text())['identification']['checks']
    assert [name for name, c in checks.items() if not c['passed']] == [
        part.split(' (')[0] for part in failed.split('; ')[:-1]]


@pytest.mark.slow
def test_no_excited_parameter_is_one_line_error(bags_dir, tmp_path, run_aerostate):
    out = tmp_path / 'fit.yaml'
    result = run_aerostate('identify', bags_dir / 'elevator_doublet.mcap', '--out', out,
                           '--free', 'K_beta,tau3', '--no-global')
    assert result.returncode == 2
    assert 'excite none of the free parameters (K_beta, tau3)' in result.stderr
    assert not out.exists()
