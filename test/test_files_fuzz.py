"""
A small, deterministic run of the file-reader mutation fuzz (benchmarks/fuzz_files.py).

Five mutated files of each kind (bag, model and aircraft configuration,
estimator parameter file, derivative table) through their commands, one of
them also as a subprocess: no traceback, one line on failure, no output
left behind, inputs unchanged. The 10,000-case run and its counts are in
doc/design.md.
"""

from pathlib import Path
import random

from benchmarks import fuzz_files
import pytest

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]     # the seed bag is synthesized

CASES_PER_KIND = 5
KINDS = ('bag', 'model', 'aircraft', 'settings', 'table')


def test_mutated_files_are_read_or_refused_in_one_line(tmp_path):
    seeds = fuzz_files.make_seeds(tmp_path)
    seed_bytes = {kind: Path(seeds[kind]).read_bytes() for kind in KINDS}
    rng = random.Random(20261221)
    outcomes = []
    for number in range(CASES_PER_KIND * len(KINDS)):
        kind = KINDS[number % len(KINDS)]
        mutate = fuzz_files.mutate_bytes if kind == 'bag' else fuzz_files.mutate_text
        data, how = mutate(seed_bytes[kind], rng)
        suffix = {'bag': '.mcap', 'table': '.csv'}.get(kind, '.yaml')
        outcome, detail = fuzz_files.run_case(kind, data, f'case{suffix}', tmp_path, seeds,
                                              subprocess_run=number == 1,
                                              salvage=number % 10 == 0)
        outcomes.append((number, kind, how, outcome, detail))
    failed = [o for o in outcomes if o[3] not in ('ok', 'refused')]
    assert not failed, failed
    assert {o[3] for o in outcomes} == {'ok', 'refused'}     # both paths were taken


def test_the_fuzzers_progress_filter_keeps_an_error_line_that_quotes_a_bar():
    """Only tqdm's status lines are filtered: an error quoting '| 3' from a file still counts."""
    error = "s.yaml: gate: not a number: '| 3'"
    bar = 'b.mcap: estimate:  45%|####      | 450/1000 [00:01<00:02, 230.1msg/s]'
    assert fuzz_files._error_lines(f'{bar}\n{error}\n') == [error]
