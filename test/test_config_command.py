"""
`aerostate config`: a model configuration from a CSV of coefficients against alpha.

A table of the generic fighter's own envelopes must give back the same
model; a table of its static coefficients, through --envelopes static,
a model whose static curve is the table's wherever the flow is mostly
separated (where the derivation is exact); every bad table is one line.
"""

import csv

from aerostate_ros.model.base import Inputs
from aerostate_ros.model.config import build_model, load_model, read_yaml
import numpy as np
import pytest

GEOMETRY = ['--chord-m', '3.45', '--span-m', '9.144', '--area-m2', '27.87', '--mass-kg', '9298.6',
            '--inertia-kgm2', '12875,75674,85552,1331', '--tau1', '12', '--tau2', '5',
            '--a1-per-rad', '7', '--alpha-star-deg', '30', '--blend-a', '0.3']
DERIVATIVES = ['--derivatives', 'C_Xq=0,C_Xde=-0.05,C_Zq=-4,C_Zalpha_dot=-1.5,C_Zde=-0.6,'
               'C_mq=-2.5,C_malpha_dot=-1,C_mde=-0.9']


def _write(path, header, rows):
    with open(path, 'w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    return path


@pytest.fixture
def fighter(repo_root):
    return read_yaml(repo_root / 'config' / 'generic_fighter.yaml')


def _static(model, alpha):
    out = []
    for a in alpha:
        u = Inputs(alpha=float(a), airspeed=100.0)
        values = model.outputs(model.steady_state(u), u)
        out.append((values['C_Z'], values['C_m']))
    return np.array(out)


def test_envelope_table_gives_the_longitudinal_model_back(tmp_path, fighter):
    from aerostate_ros.cli import main
    t = fighter['tables']
    table = _write(tmp_path / 't.csv', ['alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'],
                   zip(t['alpha_deg'], t['C_Z1'], t['C_Z2'], t['C_m1'], t['C_m2']))
    out = tmp_path / 'm.yaml'
    assert main(['config', str(table), '--out', str(out), *GEOMETRY, *DERIVATIVES]) == 0
    model, truth = load_model(out), build_model(fighter)
    alpha = np.radians(np.arange(-10.0, 90.0, 1.0))
    np.testing.assert_allclose(_static(model, alpha), _static(truth, alpha), atol=1e-12)
    assert model.K_beta == 0.0 and model.tau3 == 0.0
    assert 'roll_vortex' not in read_yaml(out)


def test_static_table_gives_its_static_curve_back_where_separated(tmp_path, fighter):
    from aerostate_ros.cli import main
    truth = build_model(fighter)
    alpha = np.radians(np.arange(-10.0, 90.5, 2.5))
    static = _static(truth, alpha)
    table = _write(tmp_path / 's.csv', ['alpha_deg', 'C_Z', 'C_m'],
                   zip(np.degrees(alpha), static[:, 0], static[:, 1]))
    out = tmp_path / 'm.yaml'
    assert main(['config', str(table), '--envelopes', 'static', '--out', str(out), *GEOMETRY,
                 *DERIVATIVES]) == 0
    model = load_model(out)
    x0 = np.asarray(model.flow.x0(alpha))
    separated = 1.0 - (x0 + 0.3 * x0 * (x0 - 1.0)) >= 0.5
    assert separated.sum() > 10
    np.testing.assert_allclose(_static(model, alpha)[separated], static[separated], atol=1e-4)


@pytest.mark.parametrize('header,rows,extra,message', [
    (['AOA', 'C_Z1'], [[0, 0], [5, -0.3]], [], 'no alpha_deg or alpha_rad column'),
    (['alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'], [[0, 0, 0, 0, 0], [0, 1, 1, 1, 1]], [],
     'an angle of attack appears twice'),
    (['alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'], [[0, 0, 0, 0, 0], [5, 'x', 1, 1, 1]], [],
     'line 3, column C_Z1: not a number'),
    (['alpha_deg', 'C_Z1', 'C_Z2'], [[0, 0, 0], [5, 1, 1]], [], 'no column C_m1, C_m2'),
    (['alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'], [[0, 0, 0, 0, 0], [5, 1, 1, 1, 1]],
     ['--columns', 'C_Z1=CZ'], '--columns: t.csv has no column CZ'),
    (['alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'], [[0, 0, 0, 0, 0], [5, 1, 1, 1, 1]],
     ['--a1-per-rad', 'inf'], '--a1-per-rad: must be finite, got inf'),
    (['alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'], [[0, 0, 0, 0, 0], [5, 1, 1, 1, 1]],
     ['--alpha-star-deg', '1e308'], '--alpha-star-deg: must lie between -90 and 90'),
    (['alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'], [[0, 0, 0, 0, 0], [5, 1, 1, 1, 1]],
     ['--a1-per-rad', '-3'], '--a1-per-rad: must be > 0'),
])
def test_bad_table_is_one_line(run_aerostate, tmp_path, header, rows, extra, message):
    _write(tmp_path / 't.csv', header, rows)
    result = run_aerostate('config', 't.csv', '--out', 'm.yaml', *GEOMETRY, *DERIVATIVES, *extra)
    assert result.returncode == 2
    assert result.stderr.strip().count('\n') == 0 and message in result.stderr, result.stderr
    assert not (tmp_path / 'm.yaml').exists()


def test_missing_longitudinal_derivative_is_one_line(run_aerostate, tmp_path, fighter):
    t = fighter['tables']
    _write(tmp_path / 't.csv', ['alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'],
           zip(t['alpha_deg'], t['C_Z1'], t['C_Z2'], t['C_m1'], t['C_m2']))
    result = run_aerostate('config', 't.csv', '--out', 'm.yaml', *GEOMETRY,
                           '--derivatives', 'C_mq=-2.5')
    assert result.returncode == 2
    assert '--derivatives: missing C_Xq, C_Xde, C_Zq' in result.stderr


def test_command_spells_the_model_names_as_the_model_does():
    """The command's own copies of the model's names (its --help loads no numpy) agree."""
    from aerostate_ros.commands import config as command
    from aerostate_ros.model import config as model
    assert command.AIRCRAFT_TABLES == model.AIRCRAFT_TABLES
    assert command.REQUIRED_AIRCRAFT_TABLES == model.REQUIRED_AIRCRAFT_TABLES
    lateral = model.LATERAL_DERIVATIVE_PREFIXES
    assert command.LONGITUDINAL_DERIVATIVES == tuple(
        d for d in model.AIRCRAFT_DERIVATIVES if not d.startswith(lateral))
