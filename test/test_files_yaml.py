"""
Hostile and mistyped YAML: one loader with a size limit and an alias budget, keys checked.

Through the command line (in this process, :func:`aerostate_ros.cli.main`):
a model configuration (simulate, synth --config), an estimator parameter
file (replay --params) and a model configuration named by one. Every case
must end with one readable line and exit status 2.
"""

from pathlib import Path

from aerostate_ros import yaml_files
from aerostate_ros.errors import AerostateError
from aerostate_ros.model.config import build_model
import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
BAG = REPO / 'bags' / 'elevator_doublet.mcap'
NACA = REPO / 'config' / 'naca0015.yaml'
FIGHTER = REPO / 'config' / 'generic_fighter.yaml'
LONGEST_LINE = 1000


def alias_bomb(levels: int, width: int = 9) -> str:
    """
    Return the billion laughs: each level a list of width aliases of the one before.

    The "billion laughs": each level a list of ``width`` aliases of the one before.
    """
    lines = [f"a0: &a0 [{', '.join(['lol'] * width)}]"]
    for level in range(1, levels):
        lines.append(f"a{level}: &a{level} [{', '.join([f'*a{level - 1}'] * width)}]")
    return '\n'.join(lines) + '\n'


HOSTILE = {   # name -> (file text, what the one line says)
    'alias bomb': (alias_bomb(9), 'alias bomb'),
    'small alias bomb': (alias_bomb(5) + 'model: *a4\n', 'model: must be a string, got [['),
    'recursive alias': ('model: &m [*m]\n', 'recursive'),
    'deep nesting': ('model: ' + '[' * 100 + ']' * 100 + '\n', 'levels deep'),
    'deeper nesting': ('model: ' + '[' * 5000 + ']' * 5000 + '\n', 'nesting depth'),
    'huge integer': (NACA.read_text().replace('tau2: ', 'tau2: 1' + '0' * 400 + ' #'),
                     'integer of 401 digits'),
    'not utf-8': (b'model: \xff\xfe airfoil\n', 'not UTF-8'),
    'two documents': ('model: airfoil\n---\nmodel: aircraft\n', 'not valid YAML'),
    'tab indentation': ('model: airfoil\n\treference: 1\n', 'not valid YAML'),
    'a list at the top': ('- 1\n- 2\n', 'expected a mapping'),
}


def _write(path: Path, text) -> Path:
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def _commands(path: Path, tmp_path: Path) -> dict:
    settings = tmp_path / 'settings.yaml'
    settings.write_text(f'model_config: {path}\n')
    return {
        'simulate': ['simulate', path, '--motion', 'ramp', '--csv', tmp_path / 'o.csv'],
        'synth --config': ['synth', 'elevator_doublet', '--config', path, '--out',
                           tmp_path / 'o.mcap'],
        'replay --params': ['replay', BAG, '--direct', '--csv', tmp_path / 'o.csv', '--params',
                            path],
        'replay, model_config': ['replay', BAG, '--direct', '--csv', tmp_path / 'o.csv',
                                 '--params', settings],
    }


@pytest.mark.parametrize('hostile', HOSTILE)
def test_hostile_yaml_is_one_readable_line_in_every_reader(tmp_path, aerostate_cli, hostile):
    text, message = HOSTILE[hostile]
    path = _write(tmp_path / 'hostile.yaml', text)
    for command, argv in _commands(path, tmp_path).items():
        if hostile == 'small alias bomb' and command == 'replay --params':
            continue    # a valid YAML document, not settings: its keys are unknown settings
        status, _, err = aerostate_cli(*argv)
        assert status == 2 and len(err) == 1, (command, err)
        assert message in err[0] and str(path) in err[0], (command, err[0])
        assert len(err[0]) < LONGEST_LINE, (command, len(err[0]))
        assert sorted(p.name for p in tmp_path.iterdir()) == ['hostile.yaml', 'settings.yaml']


def test_the_issues_480_byte_alias_bomb_is_refused_before_it_is_built():
    text = alias_bomb(9)
    assert len(text) < 600
    with pytest.raises(AerostateError, match='more than 200000 nodes'):
        yaml_files.load_text(text, 'bomb')
    # within the budget it loads, aliases and all
    assert len(yaml_files.load_text(alias_bomb(4), 'small')['a3']) == 9


def test_a_file_beyond_the_size_limit_is_refused_before_it_is_read(tmp_path, aerostate_cli):
    """The issue's 50 MB settings file (221 s, 2.8 GB before): refused on its size."""
    path = tmp_path / 'big.yaml'
    with open(path, 'w') as f:
        f.write('model_config: generic_fighter\n')
        f.write(('# ' + 'x' * 1000 + '\n') * 50_000)
    status, _, err = aerostate_cli('replay', BAG, '--direct', '--csv', tmp_path / 'o.csv',
                                   '--params', path)
    assert status == 2 and len(err) == 1 and 'larger than 2 MiB' in err[0], err


def test_a_long_value_is_quoted_short():
    """A value printed in a message is cut (the issue's 72 MB error line)."""
    data = yaml.safe_load(NACA.read_text())
    data['flow_state']['tau1'] = ['x' * 100] * 100_000
    data['model'] = 'a' * 1_000_000
    with pytest.raises(AerostateError) as excinfo:
        build_model(data)
    assert len(str(excinfo.value)) < LONGEST_LINE
    assert 'model: must be one of' in str(excinfo.value)


def test_unknown_keys_are_reported_with_the_closest_known_one(tmp_path, aerostate_cli):
    """The issue's `refrence` and `tua2`, and keys deeper down."""
    data = yaml.safe_load(FIGHTER.read_text())
    data['refrence'] = data.pop('reference')
    data['flow_state']['tua2'] = data['flow_state'].pop('tau2')
    data['tables']['C_Z3'] = data['tables']['C_Z1']
    data['mass']['Iyyy'] = 1.0
    data['no_such_section'] = {'a': 1}
    path = _write(tmp_path / 'typos.yaml', yaml.safe_dump(data))
    status, _, err = aerostate_cli('stability', path, '--alpha-deg', '5')
    assert status == 2 and len(err) == 1, err
    for expected in ('refrence: unknown key (did you mean reference?)',
                     'flow_state.tua2: unknown key (did you mean tau2?)',
                     'tables.C_Z3: unknown key (did you mean C_Z',
                     'mass.Iyyy: unknown key (did you mean Iyy?)',
                     'no_such_section: unknown key'):
        assert expected in err[0], (expected, err[0])
    # the sections other tools keep in a configuration are not the model's concern
    good = yaml.safe_load(FIGHTER.read_text())
    good['identification'] = {'anything': 1}
    good['sensors'] = {}
    build_model(good)


def test_an_invalid_model_kind_does_not_hide_the_other_problems():
    data = yaml.safe_load(NACA.read_text())
    data['model'] = 'airfoill'
    data['flow_state']['tau1'] = -1.0
    data['refrence'] = {}
    with pytest.raises(AerostateError) as excinfo:
        build_model(data, source='x.yaml')
    text = str(excinfo.value)
    for expected in ("model: must be one of airfoil, delta_wing, aircraft, got 'airfoill' "
                     '(did you mean airfoil?)', 'flow_state.tau1: must be positive',
                     'refrence: unknown key (did you mean reference?)'):
        assert expected in text, (expected, text)


def test_every_shipped_and_bundled_configuration_still_loads():
    from aerostate_ros.model.config import load_model
    models = [path for path in sorted((REPO / 'config').glob('*.yaml'))
              if 'model' in yaml.safe_load(path.read_text())]
    assert len(models) >= 4
    for path in models:
        load_model(path)


def test_an_unknown_setting_is_reported_with_the_closest_known_one(tmp_path, aerostate_cli):
    path = _write(tmp_path / 's.yaml', 'model_confg: generic_fighter\ngate_sigmaa: 3\n')
    status, _, err = aerostate_cli('replay', BAG, '--direct', '--csv', tmp_path / 'o.csv',
                                   '--params', path)
    assert status == 2 and len(err) == 1, err
    assert 'model_confg: unknown setting (did you mean model_config?)' in err[0], err[0]
