"""The benchmark runner works (figures are not asserted: speed targets live in the bench)."""

import re

from benchmarks import registry as bench
from benchmarks import run
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_quick_run_of_selected_benchmarks_prints_the_table(capsys):
    assert run.main(['--only', 'separation_step', '--only', 'aircraft_outputs',
                     '--quick', '--repeats', '1']) == 0
    out = capsys.readouterr().out
    assert 'machine:' in out and 'python:' in out and 'date:' in out
    for name, unit in (('separation_step', 'steps/s'), ('aircraft_outputs', 'evals/s')):
        assert re.search(rf'^{name}\s+[\d,.]+\s+{re.escape(unit)}', out, re.MULTILINE), out
    assert 'aircraft_step' not in out


def test_every_registered_benchmark_runs_quickly(capsys):
    assert run.main(['--quick', '--repeats', '1']) == 0
    out = capsys.readouterr().out
    for name, registered in run.BENCHMARKS.items():
        found = re.search(rf'^{name}\s+[\d,.]+\s', out, re.MULTILINE)
        assert bool(found) != registered.long, name       # the soaks only with --long


def test_unknown_benchmark_is_an_error(capsys):
    assert run.main(['--only', 'no_such_bench']) == 2
    err = capsys.readouterr().err
    assert 'no_such_bench' in err and len(err.strip().splitlines()) == 1


def test_targets_give_a_ratio():
    fake = bench.Benchmark('demo', lambda runner: 0.0, 'steps/s', 20_000, 'a demo row')
    table = bench.format_results([(fake, 30_000.0)])
    assert re.search(r'demo\s+30,000 steps/s\s+20,000\s+1\.50', table)
