"""
Identification on recorded-style bags: no metadata, IMU in its own frame, 25 Hz as 200 Hz.

The bags are written by `aerostate synth --recorded` (absolute topic names,
no metadata record, the IMU in imu_link with a rotation and a lever arm, no
dynamic-pressure topic) from the generic fighter, the model the fit
identifies: a twin-model consistency check of the data path (rates,
mounting, density from static pressure and temperature), not evidence of
accuracy on an aircraft the model does not describe. Seed 4242 was taken
once and not changed; the fit starts 40 % off every parameter.
"""

import math

from aerostate_ros.errors import AerostateError
import pytest

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]
SEED = 4242
PRESETS = ('pitch_up_60', 'roll_oscillation_35')
RATES = {25: (25, 25, 25), 200: (200, 100, 50)}     # IMU, air data, controls [Hz]
TRUTH = {'tau1': 12.0, 'tau2': 5.0, 'a1': 7.0, 'alpha_star': math.radians(30.0)}
TOLERANCE = {'tau1': 0.05, 'tau2': 0.05, 'a1': 0.03, 'alpha_star': 0.03}
START_FACTORS = {'tau1': 1.4, 'tau2': 1 / 1.4, 'a1': 1.4, 'alpha_star': 1 / 1.4,
                 'blend_a': 1.4, 'K_beta': 1 / 1.4, 'tau3': 1.4}


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Bags by IMU rate: the presets synthesized in the recorded layout."""
    from aerostate_ros.cli import main
    directory = tmp_path_factory.mktemp('recorded')
    bags = {}
    for rate, (imu, air, controls) in RATES.items():
        bags[rate] = []
        for preset in PRESETS:
            path = directory / f'{preset}_{rate}.mcap'
            assert main(['synth', preset, '--recorded', '--seed', str(SEED), '--imu-rate-hz',
                         str(imu), '--air-data-rate-hz', str(air), '--controls-rate-hz',
                         str(controls), '--out', str(path)]) == 0
            bags[rate].append(path)
    return bags


def instruments():
    """Describe the recorded layout's sensors, as its parameter file would."""
    from aerostate_ros.identification.maneuver import Instruments
    from aerostate_ros.sim.recorded import RECORDED_LAYOUT
    return Instruments(
        boom_position=(7.5, 0.0, 0.0), imu_frame=RECORDED_LAYOUT.imu_frame,
        imu_rotation_rpy=tuple(math.radians(a) for a in RECORDED_LAYOUT.imu_rotation_rpy_frd_deg),
        imu_position=tuple(float(v) for v in RECORDED_LAYOUT.imu_position_frd))


def model_and_start():
    from aerostate_ros.identification.output_error import config_value, PARAMETERS
    from aerostate_ros.identification.output_error import set_config_value
    from aerostate_ros.model.config import build_model, read_yaml
    from aerostate_ros.sim.presets import resolve_config
    truth = read_yaml(resolve_config('generic_fighter.yaml'))
    start = read_yaml(resolve_config('generic_fighter.yaml'))
    for name, factor in START_FACTORS.items():
        key = PARAMETERS[name].key
        set_config_value(start, key, float(config_value(start, key)) * factor)
    return build_model(truth), start


@pytest.mark.parametrize('rate', sorted(RATES))
def test_identify_recovers_the_flow_parameters_at_25_hz_as_at_200_hz(recorded, rate):
    from aerostate_ros.identification.maneuver import read_maneuver
    from aerostate_ros.identification.output_error import fit_output_error
    model, start = model_and_start()
    maneuvers = [read_maneuver(path, model, instruments()) for path in recorded[rate]]
    fit = fit_output_error(start, maneuvers)
    values = dict(zip(fit.estimate.names, fit.estimate.values))
    errors = {name: values[name] / TRUTH[name] - 1.0 for name in TRUTH}
    assert all(abs(errors[name]) <= TOLERANCE[name] for name in TRUTH), errors


def test_rates_windows_and_decimation_are_reported(recorded):
    from aerostate_ros.identification.maneuver import read_maneuver
    model, _ = model_and_start()
    slow = read_maneuver(recorded[25][0], model, instruments())
    fast = read_maneuver(recorded[200][0], model, instruments())
    assert math.isclose(slow.rates_hz['imu'], 25.0, rel_tol=0.01)
    assert slow.fit_rate_hz == slow.rates_hz['imu']               # nothing decimated
    assert any('--window-s widened from 0.1 s to 0.2 s' in note for note in slow.notes)
    assert math.isclose(fast.fit_rate_hz, 50.0, rel_tol=0.01)
    assert any('fit at 50 Hz: 1 in 4 samples of imu at 200 Hz' in note
               for note in fast.notes)
    assert any('static pressure and temperature' in note for note in fast.notes)


def test_explicit_window_too_short_for_the_rate_is_one_line(recorded):
    from aerostate_ros.identification.maneuver import read_maneuver
    model, _ = model_and_start()
    with pytest.raises(AerostateError) as error:
        read_maneuver(recorded[25][0], model, instruments(), window_s=0.1)
    message = str(error.value)
    assert '--window-s: 0.1 s' in message and 'imu at its measured 25 Hz' in message
    assert '\n' not in message


def test_undescribed_imu_frame_is_refused(recorded):
    from aerostate_ros.identification.maneuver import Instruments, read_maneuver
    model, _ = model_and_start()
    with pytest.raises(AerostateError, match=r'imu messages do not fit .*\(unknown_frame; '
                       r"last: imu: frame_id 'imu_link'"):
        read_maneuver(recorded[25][0], model, Instruments(boom_position=(7.5, 0.0, 0.0)))


def test_fit_chooses_the_coefficients_in_the_cost(recorded, tmp_path, run_aerostate):
    """--fit C_Z,C_m leaves the roll-vortex parameters out and refuses them when named."""
    from aerostate_ros.identification.output_error import (
        check_free, default_free, fit_output_error, parse_fit)
    from aerostate_ros.identification.maneuver import read_maneuver
    fit_names = parse_fit('C_m, C_Z')
    assert fit_names == ('C_Z', 'C_m')
    assert default_free(fit_names) == ('tau1', 'tau2', 'a1', 'alpha_star', 'blend_a')
    with pytest.raises(AerostateError, match='--free K_beta: moves only C_l'):
        check_free(('tau1', 'K_beta'), fit_names)
    model, start = model_and_start()
    maneuver = read_maneuver(recorded[25][0], model, instruments())
    fit = fit_output_error(start, [maneuver], ('tau1', 'tau2'), fit=('C_m',))
    assert fit.fit == ('C_m',)
    # the accelerometer bias moves only C_Z, the beta vane bias only C_l: both held at 0
    for name in ('accel_bias_z[1]', 'beta_bias[1]'):
        assert fit.estimate.value(name) == 0.0 and fit.estimate.standard_error(name) == 0.0

    for args, message in ((('--fit', 'C_X'), '--fit: unknown coefficient(s) C_X'),
                          (('--fit', 'C_Z,C_m', '--free', 'tau3'), '--free tau3: moves only C_l'),
                          (('--window-s', '-1'), '--window-s: must be a positive number')):
        result = run_aerostate('identify', recorded[25][0], '--config', 'generic_fighter.yaml',
                               '--out', tmp_path / 'fit.yaml', *args)
        assert result.returncode == 2, result.stderr
        assert result.stderr.strip().count('\n') == 0 and message in result.stderr
        assert not (tmp_path / 'fit.yaml').exists()


def test_metadata_that_disagrees_with_the_parameter_file_is_noted():
    """This project's sensor_spec fills nothing: a differing boom position is a note."""
    from aerostate_ros.identification.maneuver import Instruments, metadata_conflicts
    from aerostate_ros.sim.sensors import FLIGHT_SENSORS
    metadata = {'sensor_spec': FLIGHT_SENSORS.to_yaml()}            # boom (7.5, 0, 0)
    assert metadata_conflicts(metadata, Instruments(boom_position=(7.5, 0.0, 0.0))) == []
    assert metadata_conflicts({}, Instruments()) == []
    notes = metadata_conflicts(metadata, Instruments(boom_position=(5.0, 0.0, 0.0),
                                                     source='my.yaml'))
    assert notes == ['air-data head position: the bag metadata says [7.5, 0.0, 0.0] m, my.yaml '
                     '[5.0, 0.0, 0.0] m; using my.yaml']


def test_each_bag_of_an_identification_is_read_with_its_own_sensor_spec(
        tmp_path, repo_root, write_yaml, aerostate_cli):
    """Two flights with their air-data booms in different places: each bag's own boom."""
    from aerostate_ros import cli
    from aerostate_ros.commands.identify import _instruments
    from aerostate_ros.identification.maneuver import read_maneuver
    from aerostate_ros.model.config import build_model, read_yaml

    config = read_yaml(repo_root / 'config' / 'generic_fighter.yaml')
    moved = write_yaml({**config, 'sensors': {'boom_position_m': [5.0, 0.0, -0.3]}},
                       name='moved_boom.yaml')
    bags = [tmp_path / 'packaged_boom.mcap', tmp_path / 'moved_boom.mcap']
    assert aerostate_cli('synth', 'pitch_up_60', '--duration', 4, '--seed', 3,
                         '--out', bags[0])[0] == 0
    assert aerostate_cli('synth', 'pitch_up_60', '--duration', 4, '--seed', 3,
                         '--config', moved, '--out', bags[1])[0] == 0
    args = cli.build_parser().parse_args(['identify', *map(str, bags), '--out',
                                          str(tmp_path / 'fit.yaml')])
    instruments = _instruments(args)
    booms = [instruments[str(b)].boom_position for b in bags]
    assert booms == [(7.5, 0.0, 0.0), (5.0, 0.0, -0.3)]
    model = build_model(config)
    for bag in bags:
        notes = read_maneuver(str(bag), model, instruments[str(bag)]).notes
        assert not [n for n in notes if 'air-data head position' in n], notes
