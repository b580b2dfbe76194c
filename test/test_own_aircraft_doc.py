"""
The worked example of doc/own-aircraft.md, run as it stands in the page.

The commands of the block after ``<!-- worked-example -->`` run in a
directory holding doc/examples/own_aircraft.csv and
own_aircraft_estimator.yaml; each must succeed and leave its outputs, and
the fit must move the first-guess time constants towards the flight's (a
twin-model consistency check: the flight is synthesized from the same
tables).
"""

from pathlib import Path
import shlex
import shutil

from aerostate_ros.model.config import load_model
import pytest
import yaml

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]
REPO = Path(__file__).resolve().parent.parent


def worked_example_commands() -> list:
    """Return the example's commands (continuation lines joined), each as an argv."""
    text = (REPO / 'doc' / 'own-aircraft.md').read_text(encoding='utf-8')
    block = text.split('<!-- worked-example -->', 1)[1].split('```sh\n', 1)[1].split('```', 1)[0]
    return [shlex.split(line) for line in block.replace('\\\n', ' ').splitlines() if line.strip()]


def test_worked_example_runs_end_to_end(run_aerostate, tmp_path):
    for name in ('own_aircraft.csv', 'own_aircraft_estimator.yaml'):
        shutil.copy(REPO / 'doc' / 'examples' / name, tmp_path / name)
    commands = worked_example_commands()
    assert [argv[:2] for argv in commands] == [['aerostate', 'config'], ['aerostate', 'synth'],
                                               ['aerostate', 'replay'], ['aerostate', 'identify']]
    for argv in commands:
        result = run_aerostate(*argv[1:], cwd=tmp_path, timeout=900)
        assert result.returncode == 0, result.stderr
    for output in ('my_aircraft.yaml', 'flight.mcap', 'flight.csv', 'flight.png',
                   'my_aircraft_fitted.yaml', 'fit.png'):
        assert (tmp_path / output).stat().st_size > 0
    config = yaml.safe_load((tmp_path / 'my_aircraft.yaml').read_text())
    assert set(config['tables']) == {'alpha_deg', 'C_Z1', 'C_Z2', 'C_m1', 'C_m2'}
    assert 'roll_vortex' not in config
    fitted = load_model(tmp_path / 'my_aircraft_fitted.yaml')
    assert abs(fitted.flow.tau1 - 12.0) < abs(16.0 - 12.0) / 4
    assert abs(fitted.flow.tau2 - 5.0) < abs(4.0 - 5.0) / 4
