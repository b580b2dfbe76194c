"""The configuration loader: the four shipped files, and every kind of bad value refused by key."""

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.model import Aircraft, Airfoil, DeltaWing, DeltaWingRoll, load_model
from aerostate_ros.model.config import build_model, read_yaml
import pytest
import yaml


def shipped(repo_root, name):
    return yaml.safe_load((repo_root / 'config' / f'{name}.yaml').read_text())


@pytest.mark.parametrize('name, kind, length, tau1, tau2, airspeed', [
    ('naca0015', Airfoil, 0.55, 0.52, 4.5, 14.0),
    ('delta_wing_a15_water', DeltaWingRoll, 0.30, 1.5, 0.5, 0.1),
    ('delta_wing_a15_wind', DeltaWingRoll, 0.60, 15.0, 0.5, 30.0),
    ('generic_fighter', Aircraft, 3.45, 12.0, 5.0, None),
])
def test_shipped_configurations_load(repo_root, name, kind, length, tau1, tau2, airspeed):
    model = load_model(repo_root / 'config' / f'{name}.yaml')
    assert type(model) is kind
    assert model.name == name
    assert model.reference_length_m == length == model.flow.length_m
    assert (model.flow.tau1, model.flow.tau2) == (tau1, tau2)
    assert model.tunnel_airspeed_mps == airspeed


def test_delta_wing_without_roll_block_is_the_pitch_model(repo_root):
    data = shipped(repo_root, 'delta_wing_a15_water')
    del data['roll']
    model = build_model(data)
    assert type(model) is DeltaWing and model.state_names == ('x',)


def mutate(data, key, value):
    """Set (or with value=KeyError, delete) a dotted key."""
    *parents, last = key.split('.')
    node = data
    for part in parents:
        node = node[part]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value


BAD_VALUES = [
    # (configuration, dotted key, bad value, expected message)
    ('naca0015', 'flow_state.tau1', -0.52, 'flow_state.tau1: must be positive, got -0.52'),
    ('naca0015', 'flow_state.tau1', 0, 'flow_state.tau1: must be positive, got 0'),
    ('delta_wing_a15_wind', 'flow_state.tau2', -0.5, 'flow_state.tau2: must be non-negative'),
    ('delta_wing_a15_wind', 'roll.tau3', -1.0, 'roll.tau3: must be non-negative'),
    ('generic_fighter', 'roll_vortex.tau3', -3.0, 'roll_vortex.tau3: must be non-negative'),
    ('delta_wing_a15_water', 'flow_state.x0.alpha_deg',
     [0.0, 10.0, 18.0, 15.0, 26.0, 30.0, 34.0, 38.0, 42.0, 46.0, 50.0, 60.0, 90.0],
     'flow_state.x0.alpha_deg: must be strictly increasing'),
    ('generic_fighter', 'tables.alpha_deg', list(range(-10, 80, 5)) + [70.0],
     'tables.alpha_deg: must be strictly increasing'),
    ('delta_wing_a15_water', 'roll.alpha_deg', [0, 10, 20, 30, 30, 50, 60, 90],
     'roll.alpha_deg: must be strictly increasing'),
    ('naca0015', 'flow_state.x0.alpha_deg',
     [0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 30, 28],
     'flow_state.x0.alpha_deg: must be strictly increasing'),
    ('delta_wing_a15_water', 'flow_state.x0.values',
     [1.0, 1.0, 1.0, 1.2, 0.78, 0.62, 0.47, 0.33, 0.21, 0.11, 0.04, 0.0, 0.0],
     r'flow_state.x0.values: every value must be in \[0, 1\]'),
    ('delta_wing_a15_water', 'flow_state.x0.values',
     [1.0, 1.0, 1.0, 0.92, 0.78, 0.62, 0.47, 0.33, 0.21, 0.11, 0.04, 0.0, -0.1],
     r'flow_state.x0.values: every value must be in \[0, 1\]'),
    ('delta_wing_a15_water', 'flow_state.x0.values', [1.0, 0.5, 0.0],
     'flow_state.x0.values: has 3 values, flow_state.x0.alpha_deg has 13'),
    ('generic_fighter', 'tables.C_m1', [0.0, 0.1],
     'tables.C_m1: has 2 values, tables.alpha_deg has 18'),
    ('naca0015', 'flow_state.tau1', KeyError, 'flow_state.tau1: missing'),
    ('generic_fighter', 'derivatives.C_mq', KeyError, 'derivatives.C_mq: missing'),
    ('generic_fighter', 'tables', KeyError, 'tables.alpha_deg: missing'),
    ('delta_wing_a15_water', 'reference.span_m', KeyError, 'reference.span_m: missing'),
    ('naca0015', 'flow_state.tau1', 'fast',
     "flow_state.tau1: must be a finite number, got 'fast'"),
    ('naca0015', 'flow_state.tau1', True, 'flow_state.tau1: must be a finite number, got True'),
    ('naca0015', 'flow_state.tau1', float('nan'),
     'flow_state.tau1: must be a finite number, got nan'),
    ('naca0015', 'flow_state', 5, 'flow_state: must be a mapping, got 5'),
    ('naca0015', 'reference.chord_m', 'big',
     "reference.chord_m: must be a finite number, got 'big'"),
    ('generic_fighter', 'reference.chord_m', -3.45,
     'reference.chord_m: must be positive, got -3.45'),
    ('generic_fighter', 'tables.C_Z1', [0.0, 'x'] * 9,
     'tables.C_Z1: must be a list of at least 2'),
    ('generic_fighter', 'mass.Iyy', -1.0, 'mass.Iyy: must be positive'),
    ('generic_fighter', 'blend_a', 2.0, r'blend_a: must be in \[-1, 1\], got 2.0'),
    ('generic_fighter', 'flow_state.x0.a1_per_rad', -7.0,
     'flow_state.x0.a1_per_rad: must be positive'),
    ('delta_wing_a15_water', 'geometry.aspect_ratio', 0.0,
     'geometry.aspect_ratio: must be positive'),
    ('delta_wing_a15_water', 'tunnel.airspeed_mps', -0.1, 'tunnel.airspeed_mps: must be positive'),
    ('naca0015', 'flow_state.x0.form', 'spline',
     "flow_state.x0.form: must be smooth, table or static_lift, got 'spline'"),
    ('naca0015', 'model', 'helicopter',
     "model: must be one of airfoil, delta_wing, aircraft, got 'helicopter'"),
    ('naca0015', 'model', KeyError, 'model: missing'),
    ('naca0015', 'name', 5, 'name: must be a string, got 5'),
]


@pytest.mark.parametrize('name, key, value, message', BAD_VALUES,
                         ids=[f'{n}:{k}={v!r:.20}' for n, k, v, _ in BAD_VALUES])
def test_bad_values_are_refused_naming_the_key(repo_root, name, key, value, message):
    data = shipped(repo_root, name)
    mutate(data, key, value)
    with pytest.raises(AerostateError, match=message) as caught:
        build_model(data, source=f'{name}.yaml')
    text = str(caught.value)
    assert text.startswith(f'{name}.yaml: invalid configuration: ') and '\n' not in text


def test_all_problems_are_listed_at_once(repo_root):
    data = shipped(repo_root, 'generic_fighter')
    mutate(data, 'flow_state.tau1', -12.0)
    mutate(data, 'flow_state.x0.alpha_star_deg', 'thirty')
    mutate(data, 'mass.Ixx', KeyError)
    mutate(data, 'tables.alpha_deg', sorted(data['tables']['alpha_deg'], reverse=True))
    mutate(data, 'derivatives.C_lp', None)
    mutate(data, 'blend_a', -1.5)
    with pytest.raises(AerostateError) as caught:
        build_model(data, source='fighter.yaml')
    problems = str(caught.value).split(': invalid configuration: ')[1].split('; ')
    keys = [problem.split(':')[0] for problem in problems]
    assert sorted(keys) == sorted(['flow_state.tau1', 'flow_state.x0.alpha_star_deg', 'mass.Ixx',
                                   'tables.alpha_deg', 'derivatives.C_lp', 'blend_a'])


@pytest.mark.parametrize('content, message', [
    ('model: airfoil\nreference: {chord_m: [1, 2\n', r'bad\.yaml: not valid YAML at line \d'),
    ('- 1\n- 2\n', r'bad\.yaml: expected a mapping at the top level'),
    ('', r'bad\.yaml: expected a mapping at the top level'),
    (b'\xff\xfe\x00\x01model', r'bad\.yaml: cannot read'),
])
def test_unreadable_files_are_refused(tmp_path, content, message):
    path = tmp_path / 'bad.yaml'
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(AerostateError, match=message):
        load_model(path)


def test_missing_file_and_directory_are_refused(tmp_path):
    with pytest.raises(AerostateError, match=r'nope\.yaml: configuration file not found'):
        read_yaml(tmp_path / 'nope.yaml')
    with pytest.raises(AerostateError, match='configuration file not found'):
        load_model(tmp_path)


def test_shipped_values_are_the_documented_paper_values(repo_root):
    """τ1 ≈ 0.52, τ2 ≈ 4.5 c/V (NACA 0015); τ1 = 1.5, τ2 = 0.5 (water); τ1 ≈ 15 (wind)."""
    naca = load_model(repo_root / 'config' / 'naca0015.yaml')
    water = load_model(repo_root / 'config' / 'delta_wing_a15_water.yaml')
    wind = load_model(repo_root / 'config' / 'delta_wing_a15_wind.yaml')
    assert (naca.flow.tau1, naca.flow.tau2) == (0.52, 4.5)
    assert (water.flow.tau1, water.flow.tau2, wind.flow.tau1) == (1.5, 0.5, 15.0)
    assert water.aspect_ratio == wind.aspect_ratio == 1.5
    assert water.k_p == pytest.approx(math.pi * 1.5 / 2)
    # A = 4·b²/S with b the semispan, S = c·(2b)/2 for a delta: A = 4b/c.
    assert 4 * water.span_m / water.chord_m == pytest.approx(1.5)
