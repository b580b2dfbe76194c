"""`aerostate simulate` and `aerostate derivatives`: columns, values, and one-line errors."""

import csv
import math

from aerostate_ros import cli
from aerostate_ros.model import Inputs, load_model
import numpy as np
import pytest

DEG = math.pi / 180.0


def read_csv(path):
    with open(path, newline='') as handle:
        rows = list(csv.reader(handle))
    header = rows[0]
    data = np.array(rows[1:], dtype=float)
    return header, {name: data[:, i] for i, name in enumerate(header)}


@pytest.fixture
def configs(repo_root):
    return {p.stem: p for p in (repo_root / 'config').glob('*.yaml')}


def run(argv, capsys):
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_simulate_harmonic_writes_the_model_response(configs, out_dir, capsys):
    out = out_dir / 'harmonic.csv'
    code, _, err = run(['simulate', configs['naca0015'], '--motion', 'harmonic',
                        '--alpha0-deg', 14, '--amplitude-deg', 4, '--reduced-frequency', 0.1,
                        '--cycles', 2,
                        '--csv', out], capsys)
    assert code == 0, err
    header, columns = read_csv(out)
    assert header == ['t_s', 'alpha_deg', 'alpha_dot_deg_s', 'x', 'C_L', 'C_m']
    model = load_model(configs['naca0015'])
    omega = 0.1 * 14.0 / 0.55                      # k·V/c, default airspeed from tunnel block
    t = columns['t_s']
    assert t[-1] == pytest.approx(2 * 2 * math.pi / omega)
    np.testing.assert_allclose(columns['alpha_deg'], 14 + 4 * np.sin(omega * t), atol=1e-8)
    np.testing.assert_allclose(columns['alpha_dot_deg_s'], 4 * omega * np.cos(omega * t),
                               atol=1e-7)
    # Default sampling: at least 50 samples per c/V.
    assert np.diff(t).max() <= 0.55 / 14.0 / 50 * (1 + 1e-9)
    assert 0.0 <= columns['x'].min() and columns['x'].max() <= 1.0
    # The coefficients are the model's outputs of the written state and motion.
    for k in range(0, len(t), 97):
        u = Inputs(alpha=columns['alpha_deg'][k] * DEG, airspeed=14.0,
                   alpha_dot=columns['alpha_dot_deg_s'][k] * DEG)
        out_k = model.outputs([columns['x'][k]], u)
        assert columns['C_L'][k] == pytest.approx(out_k['C_L'], abs=1e-8)
        assert columns['C_m'][k] == pytest.approx(out_k['C_m'], abs=1e-8)
    # A real lag: the loop has area (x differs between up and down strokes).
    assert np.ptp(columns['x']) > 0.1
    assert [p.name for p in out_dir.iterdir()] == ['harmonic.csv']


@pytest.mark.slow
def test_simulate_default_ramp_with_plot(configs, out_dir, capsys):
    """
    The `make demo` command: `simulate config/naca0015.yaml --motion ramp`.

    Defaults: 0 → 30° at 0.02.
    """
    csv_path, png_path = out_dir / 'ramp.csv', out_dir / 'ramp.png'
    code, out, err = run(['simulate', configs['naca0015'], '--motion', 'ramp', '--csv', csv_path,
                          '--plot', png_path], capsys)
    assert code == 0, err
    _, columns = read_csv(csv_path)
    assert columns['alpha_deg'][0] == 0.0 and columns['alpha_deg'][-1] == pytest.approx(30.0)
    on_ramp = columns['alpha_dot_deg_s'] != 0.0
    np.testing.assert_allclose(columns['alpha_dot_deg_s'][on_ramp], np.degrees(0.02 * 14.0 / 0.55))
    assert png_path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png_path.stat().st_size > 20000
    assert sorted(p.name for p in out_dir.iterdir()) == ['ramp.csv', 'ramp.png']


def test_simulate_aircraft_down_ramp_has_all_six_coefficients(configs, out_dir, capsys):
    out = out_dir / 'aircraft.csv'
    code, _, err = run(['simulate', configs['generic_fighter'], '--motion', 'ramp',
                        '--alpha-start-deg', 60, '--alpha-end-deg', 5, '--rate', -0.03,
                        '--sample-rate', 200, '--csv', out], capsys)
    assert code == 0, err
    header, columns = read_csv(out)
    assert header == ['t_s', 'alpha_deg', 'alpha_dot_deg_s', 'x', 'C_l_vor',
                      'C_X', 'C_Y', 'C_Z', 'C_l', 'C_m', 'C_n']
    np.testing.assert_allclose(np.diff(columns['t_s']), 1 / 200.0, atol=1e-9)
    rate = columns['alpha_dot_deg_s'][columns['alpha_dot_deg_s'] != 0.0]
    np.testing.assert_allclose(rate, np.degrees(-0.03 * 100.0 / 3.45))   # 100 m/s without a tunnel
    assert columns['alpha_deg'][-1] == pytest.approx(5.0)


@pytest.mark.slow
def test_simulate_roll_harmonic(configs, out_dir, capsys):
    out, png = out_dir / 'roll.csv', out_dir / 'roll.png'
    code, _, err = run(['simulate', configs['delta_wing_a15_wind'], '--motion', 'roll-harmonic',
                        '--alpha0-deg', 35, '--amplitude-deg', 5, '--reduced-frequency', 0.061,
                        '--csv', out, '--plot', png], capsys)
    assert code == 0, err
    header, columns = read_csv(out)
    assert header == ['t_s', 'alpha_deg', 'phi_deg',
                      'beta_deg', 'p_deg_s', 'x_l', 'x_r', 'C_L', 'C_l']
    omega = 0.061 * 30.0 / 0.225                   # k = ω·b/V
    t = columns['t_s']
    np.testing.assert_allclose(columns['phi_deg'], 5 * np.sin(omega * t), atol=1e-7)
    np.testing.assert_allclose(columns['beta_deg'],
                               np.degrees(np.radians(columns['phi_deg']) * math.sin(35 * DEG)),
                               atol=1e-8)
    np.testing.assert_allclose(columns['p_deg_s'], 5 * omega * np.cos(omega * t), atol=1e-7)
    assert np.ptp(columns['x_l'] - columns['x_r']) > 0.01
    assert png.stat().st_size > 20000


@pytest.mark.parametrize('name, coefficient, method', [
    ('naca0015', None, 'forced_oscillation_derivatives'),
    ('delta_wing_a15_wind', None, 'forced_oscillation_derivatives'),
    ('delta_wing_a15_wind', 'C_l', 'roll_forced_oscillation_derivatives'),
    ('generic_fighter', 'C_m', 'forced_oscillation_derivatives'),
])
def test_derivatives_csv_equals_the_analytic_method(configs, out_dir, capsys, name, coefficient,
                                                    method):
    out = out_dir / 'derivatives.csv'
    angles, frequencies = [12.0, 15.5, 18.0], [0.015, 0.144, 0.306]
    argv = ['derivatives', configs[name], '--alpha-deg', ','.join(map(str, angles)),
            '--reduced-frequency', ','.join(map(str, frequencies)), '--csv', out]
    if coefficient:
        argv += ['--coefficient', coefficient]
    code, stdout, err = run(argv, capsys)
    assert code == 0, err
    header, columns = read_csv(out)
    assert header == ['alpha_deg', 'reduced_frequency', 'in_phase', 'out_of_phase']
    model = load_model(configs[name])
    expected = []
    for angle in angles:
        for k in frequencies:
            plain = method.startswith('roll') or coefficient is None
            kwargs = {} if plain else {'output': coefficient}
            expected.append((angle, k, *getattr(model, method)(angle * DEG, k, **kwargs)))
    np.testing.assert_allclose(np.column_stack([columns[h] for h in header]), expected,
                               rtol=1e-9, atol=1e-12)
    assert 'in_phase' in stdout and len(stdout.splitlines()) >= len(expected) + 2


@pytest.mark.parametrize('argv, message', [
    (['simulate', 'missing.yaml', '--motion', 'ramp', '--csv', '{out}/a.csv'],
     'missing.yaml: configuration file not found'),
    (['derivatives', '{naca0015}', '--alpha-deg', '40', '--reduced-frequency', '0.1',
      '--csv', '{out}/d.csv'],
     "--alpha-deg: 40 deg is outside the configuration's tables [0, 30] deg"),
    (['derivatives', '{zero_x0}', '--alpha-deg', '25', '--reduced-frequency', '0.1',
      '--csv', '{out}/d.csv'], 'x0 = 0 at alpha = 25.0 deg, where ∂C_L/∂x of Eq. 4 is unbounded'),
    (['derivatives', '{naca0015}', '--alpha-deg', '10,x', '--reduced-frequency', '0.1',
      '--csv', '{out}/d.csv'], "--alpha-deg: 'x' is not a number"),
    (['derivatives', '{naca0015}', '--alpha-deg', '10', '--reduced-frequency', '-0.1',
      '--csv', '{out}/d.csv'], '--reduced-frequency: must lie in [0, 100]'),
    (['derivatives', '{naca0015}', '--alpha-deg', '10', '--reduced-frequency', '0.1',
      '--coefficient', 'C_Z', '--csv', '{out}/d.csv'],
     '--coefficient: naca0015 outputs C_L, C_m, not C_Z'),
    (['derivatives', '{generic_fighter}', '--alpha-deg', '10', '--reduced-frequency', '0.1',
      '--coefficient', 'C_l', '--csv', '{out}/d.csv'], 'linearizes C_Z or C_m, not C_l'),
    (['simulate', '{naca0015}', '--motion', 'harmonic', '--alpha0-deg', '28',
      '--amplitude-deg', '5', '--reduced-frequency', '0.1', '--csv', '{out}/a.csv'],
     "outside the configuration's tables"),
    (['simulate', '{naca0015}', '--motion', 'harmonic', '--alpha0-deg', '10',
      '--csv', '{out}/a.csv'], '--amplitude-deg: required with --motion harmonic'),
    (['simulate', '{naca0015}', '--motion', 'ramp', '--rate', '-0.02', '--csv', '{out}/a.csv'],
     '--rate: must be non-zero with the sign of the ramp'),
    (['simulate', '{naca0015}', '--motion', 'ramp', '--cycles', '3', '--csv', '{out}/a.csv'],
     '--cycles: does not apply to --motion ramp'),
    (['simulate', '{naca0015}', '--motion', 'roll-harmonic', '--alpha0-deg', '10',
      '--amplitude-deg', '3', '--reduced-frequency', '0.1', '--csv', '{out}/a.csv'],
     'needs a delta-wing configuration'),
    (['simulate', '{naca0015}', '--motion', 'ramp', '--airspeed', '0', '--csv', '{out}/a.csv'],
     '--airspeed: must be positive'),
    (['simulate', '{naca0015}', '--motion', 'ramp', '--csv', '{out}/no/such/dir/a.csv'],
     'does not exist'),
    (['simulate', '{naca0015}', '--motion', 'ramp', '--csv', '{out}/a.csv',
      '--plot', '{out}/a.svg'],
     '--plot: must name a .png file'),
    (['simulate', '{naca0015}', '--motion', 'ramp', '--sample-rate', '1e9',
      '--csv', '{out}/a.csv'],
     'use a lower sample rate'),
    (['simulate', '{bad}', '--motion', 'ramp', '--csv', '{out}/a.csv'],
     'flow_state.tau1: must be positive, got -1'),
])
def test_bad_input_gives_one_line_error(configs, out_dir, write_yaml, capsys, argv, message,
                                        repo_root):
    import yaml
    data = yaml.safe_load(configs['naca0015'].read_text())
    data['flow_state']['tau1'] = -1
    paths = {'bad': write_yaml(data, name='bad.yaml'), 'out': out_dir,
             'zero_x0': write_yaml({
                 'model': 'airfoil', 'reference': {'chord_m': 0.5},
                 'flow_state': {'tau1': 0.5, 'tau2': 4.5, 'x0': {
                     'form': 'table', 'alpha_deg': [0, 10, 20, 30], 'values': [1, 0.6, 0, 0]}}},
                 name='zero_x0.yaml'), **configs}
    code, _, err = run([a.format(**paths) for a in argv], capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err
    assert err.startswith(f'aerostate {argv[0]}: error: ') and message in err
    assert list(out_dir.iterdir()) == []              # nothing written, no partial file


@pytest.mark.slow
def test_cli_subprocess_smoke(run_aerostate, configs, out_dir):
    result = run_aerostate('derivatives', configs['delta_wing_a15_wind'], '--alpha-deg', '30',
                           '--reduced-frequency', '0.03', '--coefficient', 'C_l',
                           '--csv', out_dir / 'roll.csv')
    assert result.returncode == 0, result.stderr
    header, _ = read_csv(out_dir / 'roll.csv')
    assert header == ['alpha_deg', 'reduced_frequency', 'in_phase', 'out_of_phase']
    result = run_aerostate('simulate', configs['delta_wing_a15_wind'], '--motion', 'ramp',
                           '--alpha-end-deg', '95', '--csv', out_dir / 'x.csv')
    assert result.returncode == 2
    assert 'Traceback' not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert "95 deg is outside the configuration's tables [0, 90] deg" in result.stderr
    for command in ('simulate', 'derivatives'):
        help_text = run_aerostate(command, '--help').stdout
        assert 'reference.chord_m' in help_text and 'reference.span_m' in help_text
