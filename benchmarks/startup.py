"""
Start-up of the command-line entry points against a bare ``import rclpy``.

``startup_help`` times, alternating in one run so that the machine's load
moves every figure alike, ``python -c "import rclpy"`` (the reference: the
least a ROS 2 Python executable costs), ``aerostate --help``, ``aerostate
COMMAND --help`` for every subcommand and ``estimator --help``, each a fresh
process (the console scripts installed beside this interpreter). The figure
is the largest ratio of an entry point's median wall time to the
reference's median; the target is 2 (lower is better). ``python -m
benchmarks.startup`` prints every ratio.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import subprocess
import sys
import time

from benchmarks.registry import benchmark, machine_description

REFERENCE = 'import rclpy'
TARGET_RATIO = 2.0


def _script(name: str) -> str:
    """Return the path of the console script ``name`` installed beside this interpreter."""
    path = Path(sys.executable).parent / name
    if not path.exists():
        raise FileNotFoundError(f'{path}: not installed (run make venv)')
    return str(path)


def entry_points() -> dict:
    """Label -> argv of every timed command, the reference first."""
    from aerostate_ros.cli import COMMAND_MODULES
    import importlib

    aerostate = _script('aerostate')
    commands = {REFERENCE: [sys.executable, '-c', REFERENCE],
                'aerostate --help': [aerostate, '--help']}
    for module_name in COMMAND_MODULES:
        name = importlib.import_module(f'aerostate_ros.commands.{module_name}').NAME
        commands[f'aerostate {name} --help'] = [aerostate, name, '--help']
    commands['estimator --help'] = [_script('estimator'), '--help']
    return commands


def measure(rounds: int) -> dict:
    """Label -> median wall time (s) over ``rounds`` alternating rounds of every command."""
    commands = entry_points()
    times = {label: [] for label in commands}
    for _ in range(rounds):
        for label, argv in commands.items():
            start = time.perf_counter()
            subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           check=True)
            times[label].append(time.perf_counter() - start)
    return {label: statistics.median(t) for label, t in times.items()}


def ratios(medians: dict) -> dict:
    """Label -> median over the reference's median, for every entry point."""
    reference = medians[REFERENCE]
    return {label: t / reference for label, t in medians.items() if label != REFERENCE}


@benchmark('startup_help', unit='x rclpy', target=TARGET_RATIO, lower_is_better=True)
def startup_help(runner) -> float:
    """Slowest `aerostate [COMMAND] --help` / `estimator --help` over `import rclpy`."""
    return max(ratios(measure(runner.count(5, quick=1))).values())


def main(argv=None) -> int:
    """Print each entry point's median start-up time and its ratio to the reference."""
    parser = argparse.ArgumentParser(prog='python -m benchmarks.startup',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('--rounds', type=int, default=7, metavar='N',
                        help='alternating rounds of every command (default 7)')
    args = parser.parse_args(argv)
    print('\n'.join(machine_description()))
    medians = measure(max(1, args.rounds))
    print(f'{REFERENCE:<28} {medians[REFERENCE]:7.3f} s   (reference)')
    for label, ratio in ratios(medians).items():
        verdict = 'ok' if ratio <= TARGET_RATIO else 'OVER'
        print(f'{label:<28} {medians[label]:7.3f} s   {ratio:5.2f}x  {verdict}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
