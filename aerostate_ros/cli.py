"""
The ``aerostate`` command line: one entry point, one module per subcommand.

Each module in :mod:`aerostate_ros.commands` exposes ``NAME``, ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``.
"""

import argparse
import importlib
import sys

from aerostate_ros import __version__
from aerostate_ros.errors import AerostateError

# Subcommand modules, in the order `aerostate --help` lists them.
COMMAND_MODULES = (
    'simulate',
    'derivatives',
    'stability',
    'synth',
    'plot',
    'identify_fo',
    'identify',
    'replay',
    'config',
)


def build_parser():
    parser = argparse.ArgumentParser(
        prog='aerostate',
        description='Goman-Khrabrov unsteady aerodynamics: model, synthesis, estimation, replay.',
    )
    parser.add_argument('--version', action='version', version=f'aerostate_ros {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    sub.required = True
    for name in COMMAND_MODULES:
        module = importlib.import_module(f'aerostate_ros.commands.{name}')
        cmd = sub.add_parser(module.NAME, help=module.HELP, description=module.__doc__)
        module.add_arguments(cmd)
        cmd.set_defaults(run=module.run)
    return parser


def main(argv=None):
    try:                 # the commands' modules load here: Ctrl-C may come meanwhile
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        print('aerostate: interrupted', file=sys.stderr)
        return 130
    try:
        return int(args.run(args) or 0)
    except AerostateError as exc:
        print(f'aerostate {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'aerostate {args.command}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
