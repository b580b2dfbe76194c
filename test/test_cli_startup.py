"""
Start-up: ``--help`` of every entry point loads none of the heavy libraries.

Each case runs in a fresh interpreter and reports which of the libraries
were imported (``sys.modules``) after the help was printed.
"""

import json
import subprocess
import sys

from aerostate_ros.cli import COMMAND_MODULES
import pytest

pytestmark = pytest.mark.slow

HEAVY = ('scipy', 'matplotlib', 'rclpy', 'filterpy', 'jsbsim', 'mcap', 'numpy')

PROBE = """
import contextlib, io, json, sys
argv, heavy = json.loads(sys.argv[1]), json.loads(sys.argv[2])
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        if argv[0] == 'estimator':
            from aerostate_ros.ros import estimator_main
            sys.argv = argv
            code = estimator_main()
        else:
            from aerostate_ros.cli import main
            code = main(argv[1:])
    except SystemExit as exc:
        code = exc.code
print(json.dumps({'code': code, 'help': out.getvalue(),
                  'loaded': sorted(m for m in heavy if m in sys.modules)}))
"""


def _help_of(argv: list) -> dict:
    proc = subprocess.run([sys.executable, '-c', PROBE, json.dumps(argv), json.dumps(HEAVY)],
                          capture_output=True, text=True, timeout=120, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _command_names() -> list:
    import importlib
    return [importlib.import_module(f'aerostate_ros.commands.{m}').NAME for m in COMMAND_MODULES]


def test_aerostate_help_loads_no_heavy_library():
    result = _help_of(['aerostate', '--help'])
    assert result['code'] == 0
    assert all(name in result['help'] for name in _command_names())
    assert result['loaded'] == []


@pytest.mark.parametrize('name', _command_names())
def test_command_help_loads_no_heavy_library(name):
    result = _help_of(['aerostate', name, '--help'])
    assert result['code'] == 0 and f'aerostate {name}' in result['help']
    assert result['loaded'] == []


def test_estimator_help_loads_rclpy_only():
    """The node's help needs rclpy (its argument rules, the parameter descriptors), no more."""
    result = _help_of(['estimator', '--help'])
    assert result['code'] == 0 and 'gate' in result['help']
    assert result['loaded'] == ['rclpy']
