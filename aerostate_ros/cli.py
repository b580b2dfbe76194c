"""
The ``aerostate`` command line: one entry point, one module per subcommand.

Each module in :mod:`aerostate_ros.commands` exposes ``NAME``, ``HELP``,
``add_arguments(parser)``, ``run(args) -> int`` and the argument names of
its input and output files, ``INPUTS`` and ``OUTPUTS``. Every command runs
inside one :class:`~aerostate_ros.output_files.OutputSet`: its outputs are
checked against its inputs before the work starts, written under names
private to the run, and committed together when it succeeds.
"""

import argparse
import importlib
import os
import sys

from aerostate_ros import __version__
from aerostate_ros.errors import AerostateError
from aerostate_ros.interrupts import caused_by_interrupt, interrupts_held
from aerostate_ros.output_files import OutputSet
from aerostate_ros.ros import ANNOUNCE_START

# An error is one line; beyond this many characters it is cut.
MAX_ERROR_CHARS = 900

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
        cmd.set_defaults(run=module.run, files=(module.INPUTS, module.OUTPUTS))
    return parser


def _paths(args, dests):
    """(flag, path) of each file the arguments ``dests`` name (a list names several)."""
    for dest in dests:
        value = getattr(args, dest, None)
        for path in value if isinstance(value, list) else [value]:
            if path is not None:
                yield f"--{dest.replace('_', '-')}", path


def _run(args) -> int:
    inputs, outputs = args.files
    with OutputSet(path for _, path in _paths(args, inputs)) as run:
        for flag, path in _paths(args, outputs):
            if run.has(path):
                raise AerostateError(f'{flag}: {path} is already another output of this run')
            run.add(path)
        return int(args.run(args) or 0)


STARTING_LINE = 'aerostate: starting'


def _where_it_was_written(exc) -> str:
    """Return where a write that found no room went (an OSError without a file name), or ''."""
    import errno
    import tempfile
    if not isinstance(exc, OSError) or exc.filename is not None or exc.errno not in (
            errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
        return ''
    return (f' (an output, or a temporary file in {tempfile.gettempdir()}; '
            'TMPDIR sets where those go)')


def main(argv=None):
    """
    Run one ``aerostate`` command; return its exit status.

    From this function's first line on, a Ctrl-C ends the command with one
    line and status 130 (with ``AEROSTATE_ANNOUNCE_START`` set, that line is
    announced on stderr as :data:`STARTING_LINE`); before it, while the
    interpreter starts and this module loads, a Ctrl-C is Python's own.
    """
    # the commands' modules load here: a Ctrl-C meanwhile is held until they have (raised
    # inside the import machinery, a KeyboardInterrupt can be swallowed)
    with interrupts_held() as (caught, _):
        if os.environ.get(ANNOUNCE_START):
            print(STARTING_LINE, file=sys.stderr, flush=True)
        args = build_parser().parse_args(argv)
    if caught:
        print('aerostate: interrupted', file=sys.stderr)
        return 130
    try:
        return _run(args)
    except (AerostateError, OSError) as exc:
        # an OSError: the machine refused what the command needed (a full disk, a file-size
        # limit); atomic outputs leave nothing under a final name
        from aerostate_ros.yaml_files import truncate
        print(f'aerostate {args.command}: error: {truncate(exc, MAX_ERROR_CHARS)}'
              f'{_where_it_was_written(exc)}', file=sys.stderr)
        return 2
    except BaseException as exc:
        # a Ctrl-C, or one a C extension reported as its own error (rclpy loading: ImportError)
        if not (isinstance(exc, KeyboardInterrupt) or caused_by_interrupt(exc)):
            raise
        print(f'aerostate {args.command}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
