"""
The benchmark registry and runner behind ``python -m benchmarks`` (``make bench``).

A benchmark is a function registered with :func:`benchmark` that takes the
:class:`Runner` and returns one figure (e.g. model steps per second). Later
work adds its own the same way (estimator filter steps, node throughput,
replay)::

    @benchmark("filter_step", unit="steps/s", target=20_000)
    def filter_step(runner):
        ...                                    # build the workload once
        return runner.rate(run_batch, calls=runner.count(20_000, quick=2_000))

:func:`main` runs all or ``--only`` the named ones and prints a table with
the figure, its target and the ratio (figure/target, target/figure for a
latency: >= 1 meets the target), headed by the machine and the date. The
suites (:mod:`benchmarks.model`, :mod:`benchmarks.estimation`,
:mod:`benchmarks.node`, :mod:`benchmarks.soak`) register into it and
:mod:`benchmarks.run` imports them; this module imports none of them. The
node's benchmarks run DDS and a node process of their own and describe their
method in their module; everything else runs in this one Python thread
(single core). Each figure is the median over ``--repeats`` timed batches
(time.perf_counter) after one untimed warm-up batch, with the garbage
collector paused as in ``timeit``.
The machine is shared with other work, so the load average is printed too,
and, for the figures measured with :meth:`Runner.rate`, the same rate per
second of this process's CPU time (time.process_time, median over the same
batches) in the column ``on CPU``: the cost on one core, without the time
the process waited for a CPU while other work ran.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import datetime
import gc
import os
import platform
import statistics
import sys
import time
from typing import Callable

from aerostate_ros.errors import AerostateError
import numpy as np
import scipy


@dataclass(frozen=True)
class Benchmark:
    name: str
    function: Callable[['Runner'], float]
    unit: str
    target: float | None
    description: str
    lower_is_better: bool = False
    long: bool = False


BENCHMARKS: dict[str, Benchmark] = {}


def benchmark(name: str, unit: str = 'steps/s', target: float | None = None,
              lower_is_better: bool = False, long: bool = False):
    """
    Register ``function(runner) -> figure`` under ``name``.

    A higher figure is better unless ``lower_is_better`` (a latency). ``long`` ones (the
    soaks: an hour and more) run only with ``--long``.
    """

    def register(function):
        if name in BENCHMARKS:
            raise ValueError(f'benchmark {name!r} registered twice')
        doc = (function.__doc__ or '').strip().splitlines()
        BENCHMARKS[name] = Benchmark(name, function, unit, target, doc[0] if doc else '',
                                     lower_is_better, long)
        return function

    return register


@dataclass
class Runner:
    """
    What a benchmark gets: the run settings and the timing loop.

    The loop keeps, in ``cpu_rates``, the rate per CPU second of each :meth:`rate` call.
    """

    quick: bool = False
    repeats: int = 5
    cpu_rates: list = field(default_factory=list)

    def count(self, full: int, quick: int) -> int:
        """Batch size: ``quick`` with --quick (a smoke run), else ``full``."""
        return quick if self.quick else full

    def rate(self, batch: Callable[[], object], calls: int) -> float:
        """Median calls per second of ``batch()``, which makes ``calls`` calls."""
        batch()                                           # warm-up: caches, first-call paths
        elapsed, cpu = [], []
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            for _ in range(self.repeats):
                start, start_cpu = time.perf_counter(), time.process_time()
                batch()
                elapsed.append(time.perf_counter() - start)
                cpu.append(time.process_time() - start_cpu)
        finally:
            if gc_was_enabled:
                gc.enable()
        self.cpu_rates.append(calls / statistics.median(cpu))
        return calls / statistics.median(elapsed)


def machine_description() -> list:
    """Lines naming the machine, the interpreter and the date, for the table header."""
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else os.cpu_count()
    load = ', load average %.2f %.2f %.2f' % os.getloadavg() if hasattr(os, 'getloadavg') else ''
    now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')
    return [
        f'date:    {now}',
        f'machine: {platform.platform()}; {cpu}; {usable} usable CPUs{load}',
        f'python:  {platform.python_implementation()} {platform.python_version()}, '
        f'numpy {np.__version__}, scipy {scipy.__version__}',
    ]


def _format_figure(value: float) -> str:
    return f'{value:,.0f}' if value >= 100 else f'{value:.3g}'


def format_results(results) -> str:
    """
    Format a table of (Benchmark, figure[, figure per CPU second or None]).

    Columns: name, figure, unit, target, ratio, the CPU-time figure, description.
    """
    header = (f"{'benchmark':<18} {'figure':>12} {'unit':<9} {'target':>10} {'ratio':>6} "
              f"{'on CPU':>10}  what")
    lines = [header, '-' * len(header)]
    for bench, figure, *cpu in results:
        on_cpu = '-' if not cpu or cpu[0] is None else _format_figure(cpu[0])
        target = '-' if bench.target is None else _format_figure(bench.target)
        if bench.target is None:
            ratio = '-'
        elif bench.lower_is_better and figure <= 0.0:      # e.g. no memory growth at all
            ratio = 'inf'
        else:
            better = bench.target / figure if bench.lower_is_better else figure / bench.target
            ratio = f'{better:.2f}'
        lines.append(f'{bench.name:<18} {_format_figure(figure):>12} {bench.unit:<9} '
                     f'{target:>10} {ratio:>6} {on_cpu:>10}  {bench.description}')
    return '\n'.join(lines)


def build_parser():
    parser = argparse.ArgumentParser(
        prog='python -m benchmarks',
        description='Single-thread throughput of the aerostate_ros core (higher is better).')
    parser.add_argument('--only', action='append', metavar='NAME',
                        help='run only this benchmark (repeatable); see --list')
    parser.add_argument('--list', action='store_true', help='list the benchmarks and exit')
    parser.add_argument('--quick', action='store_true',
                        help='tiny batches: checks that the benchmarks run, figures are rough')
    parser.add_argument('--long', action='store_true',
                        help='also the long benchmarks (soaks: more than an hour)')
    parser.add_argument('--repeats', type=int, default=5, metavar='N',
                        help='timed batches per benchmark; the median is reported (default 5)')
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.list:
            for bench in BENCHMARKS.values():
                print(f'{bench.name:<18} {bench.unit:<9} {bench.description}'
                      + (' (--long)' if bench.long else ''))
            return 0
        if args.repeats < 1:
            raise AerostateError(f'--repeats: must be at least 1, got {args.repeats}')
        names = args.only or [name for name, bench in BENCHMARKS.items()
                              if args.long or not bench.long]
        unknown = [name for name in names if name not in BENCHMARKS]
        if unknown:
            raise AerostateError(f"--only: no benchmark named {', '.join(unknown)} "
                                 f"(have {', '.join(BENCHMARKS)})")
        runner = Runner(quick=args.quick, repeats=args.repeats)
        print('\n'.join(machine_description()))
        print(f'single thread; median of {runner.repeats} timed batches after a warm-up'
              + ('; QUICK run: figures are rough' if runner.quick else ''))
        print()
        results = []
        for name in names:
            bench = BENCHMARKS[name]
            measured_before = len(runner.cpu_rates)
            figure = bench.function(runner)
            cpu = runner.cpu_rates[-1] if len(runner.cpu_rates) > measured_before else None
            results.append((bench, figure, cpu))
        print(format_results(results))
        return 0
    except AerostateError as exc:
        print(f'bench: error: {exc}', file=sys.stderr)
        return 2
