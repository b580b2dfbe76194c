"""
Mutation fuzz of every file reader, through the command line.

Seeds: a short synthesized bag (MCAP), the shipped model configurations,
an estimator parameter file and a forced-oscillation derivative table. Each
case mutates one seed (bytes flipped, set to boundary values, inserted,
deleted, cut; 8-, 4- and 2-byte fields set to huge values; for text: numbers
replaced by huge, negative, non-finite or 400-digit ones, lines dropped,
doubled or swapped, keys misspelt, aliases and anchors inserted) and runs the
command that reads that kind of file, in this process through
:func:`aerostate_ros.cli.main` (every ``--subprocess-every``-th case also as
a subprocess, to see the real exit status and stderr). Each case must:

* end with status 0, or 2 with one line on stderr (an exception escaping
  ``main`` is a traceback);
* leave no output on failure (the output folder empty, no temporaries) and
  exactly the expected outputs on success;
* leave every input as it was (SHA-256 before and after).

``python -m benchmarks.fuzz_files --cases 10000 --seed 1`` prints the
counts per reader and per outcome, and every failure with the mutation that
caused it (replayable: same seed, same case number). The address space is
limited (``--memory-gb``) so that a runaway allocation is a MemoryError
here rather than the machine's.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import hashlib
import io
import os
from pathlib import Path
import random
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import traceback

REPO = Path(__file__).resolve().parent.parent
INTERESTING_BYTES = (0x00, 0x01, 0x7f, 0x80, 0xfe, 0xff)
INTERESTING_INTS = (0, 1, 2 ** 15, 2 ** 16 - 1, 2 ** 31 - 1, 2 ** 31, 2 ** 32 - 1, 2 ** 40,
                    2 ** 63 - 1, 2 ** 64 - 1)
NUMBER = re.compile(rb'-?\d+(\.\d+)?(e[-+]?\d+)?')
NUMBERS = (b'0', b'-1', b'1e308', b'-1e308', b'1e-320', b'.nan', b'.inf', b'-.inf', b'nan',
           b'1' + b'0' * 400, b'0x7fffffffffffffff', b'2147483648', b'9' * 25, b'1_000',
           b'[1, 2]', b'{a: 1}', b'~', b'true', b'"x"', b"'" + b'y' * 5000 + b"'")
YAML_SNIPPETS = (b'&a ', b'*a', b'<<: *a\n', b'!!python/object:os.system ', b'? ', b'- ',
                 b': ', b'\t', b'%YAML 1.1\n', b'---\n', b'...\n', b'{', b'}', b'[', b']',
                 b'"', b"'", b'\\', b'#', b'|', b'>', b'\x00', b'\xff')


def make_seeds(folder: Path) -> dict:
    """Return the seed file of each kind: a 0.4 s bag, two models, settings, a table."""
    from aerostate_ros import cli
    bag = folder / 'seed.mcap'
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        status = cli.main(['synth', 'elevator_doublet', '--duration', '0.4', '--out', str(bag)])
        if status:
            raise SystemExit('fuzz_files: could not synthesize the seed bag')
        table = folder / 'seed_table.csv'
        status = cli.main(['derivatives', str(REPO / 'config' / 'naca0015.yaml'),
                           '--alpha-deg', '5,15', '--reduced-frequency', '0.05,0.2',
                           '--coefficient', 'C_L', '--csv', str(table)])
        if status:
            raise SystemExit('fuzz_files: could not tabulate the seed derivatives')
    settings = folder / 'seed_settings.yaml'
    settings.write_text((REPO / 'config' / 'estimator.yaml').read_text())
    return {'bag': bag, 'model': REPO / 'config' / 'naca0015.yaml',
            'aircraft': REPO / 'config' / 'generic_fighter.yaml', 'settings': settings,
            'table': table}


# -- mutations ------------------------------------------------------------------------


def mutate_bytes(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    data = bytearray(data)
    how = rng.choice(('flip', 'byte', 'field', 'insert', 'delete', 'cut', 'copy', 'zero run'))
    at = rng.randrange(len(data))
    if how == 'flip':
        for _ in range(rng.choice((1, 1, 2, 8))):
            at = rng.randrange(len(data))
            data[at] ^= 1 << rng.randrange(8)
    elif how == 'byte':
        data[at] = rng.choice(INTERESTING_BYTES)
    elif how == 'field':
        width = rng.choice((2, 4, 8))
        value = rng.choice(INTERESTING_INTS) % (1 << (8 * width))
        at = min(at, len(data) - width)
        data[at:at + width] = value.to_bytes(width, 'little')
    elif how == 'insert':
        data[at:at] = bytes(rng.randrange(256) for _ in range(rng.choice((1, 4, 64))))
    elif how == 'delete':
        del data[at:at + rng.choice((1, 4, 64, 4096))]
    elif how == 'cut':
        del data[at:]
    elif how == 'copy':
        length = rng.choice((8, 64, 1024))
        data[at:at] = data[rng.randrange(len(data)):][:length]
    else:
        data[at:at + rng.choice((16, 256, 4096))] = bytes(min(4096, len(data) - at))
    return bytes(data), f'{how} at {at}'


def mutate_text(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    lines = data.split(b'\n')
    how = rng.choice(('number', 'number', 'number', 'line drop', 'line double', 'line swap',
                      'key typo', 'snippet', 'indent', 'bytes'))
    if how == 'bytes':
        return mutate_bytes(data, rng)
    at = rng.randrange(len(lines))
    if how == 'number':
        matches = list(NUMBER.finditer(data))
        if matches:
            match = rng.choice(matches)
            value = rng.choice(NUMBERS)
            return data[:match.start()] + value + data[match.end():], \
                f'number at byte {match.start()} -> {value[:20]!r}'
        how = 'snippet'
    if how == 'line drop':
        del lines[at]
    elif how == 'line double':
        lines.insert(at, lines[at])
    elif how == 'line swap':
        other = rng.randrange(len(lines))
        lines[at], lines[other] = lines[other], lines[at]
    elif how == 'key typo':
        line = lines[at]
        colon = line.find(b':')
        if colon > 1:
            i = rng.randrange(colon)
            lines[at] = line[:i] + line[i + 1:i + 2] + line[i:i + 1] + line[i + 2:]
    elif how == 'indent':
        lines[at] = rng.choice((b' ', b'  ', b'\t', b'')) + lines[at].lstrip()
    else:
        line = lines[at]
        i = rng.randrange(len(line) + 1)
        lines[at] = line[:i] + rng.choice(YAML_SNIPPETS) + line[i:]
    return b'\n'.join(lines), f'{how} at line {at + 1}'


# -- cases ----------------------------------------------------------------------------


def _argv(kind: str, path: Path, out: Path, seeds: dict, salvage: bool):
    """(argv of the command that reads ``path``, the outputs it writes on success)."""
    if kind == 'bag':
        salvage = ['--salvage'] if salvage else []
        return ['replay', str(path), '--direct', '--csv', str(out / 'o.csv'), *salvage], \
            ['o.csv']
    if kind == 'model':
        return ['derivatives', str(path), '--alpha-deg', '10', '--reduced-frequency', '0.1',
                '--csv', str(out / 'o.csv')], ['o.csv']
    if kind == 'aircraft':
        return ['stability', str(path), '--alpha-deg', '5,20', '--csv', str(out / 'o.csv')], \
            ['o.csv']
    if kind == 'settings':
        return ['replay', str(seeds['bag']), '--direct', '--csv', str(out / 'o.csv'),
                '--params', str(path)], ['o.csv']
    return ['identify-fo', str(path), '--out', str(out / 'fit.yaml')], ['fit.yaml']


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# tqdm's status, "[elapsed<remaining, rate]" or "[elapsed, rate]", or synth's "N% [elapsed]"; an
# error line that merely quotes a '|' or a '%' from the mutated file is not one (the suite's
# aerostate_cli fixture filters the same way)
_PROGRESS = re.compile(r'\[\d+:\d\d(:\d\d)?(<[\d:?]+)?, [^\]]*(/s|s/\w+|\?)[^\]]*\]'
                       r'|\d% \[\d+:\d\d(:\d\d)?\]$')


def _error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip() and not _PROGRESS.search(line)]


def run_case(kind, data, name, work: Path, seeds: dict, subprocess_run: bool,
             salvage: bool = False) -> tuple:
    """(outcome, detail) of one mutated file through its command."""
    from aerostate_ros import cli
    case = work / 'case'
    shutil.rmtree(case, ignore_errors=True)
    case.mkdir()
    out = case / 'out'
    out.mkdir()
    path = case / name
    path.write_bytes(data)
    argv, outputs = _argv(kind, path, out, seeds, salvage)
    inputs = [p for p in (path, seeds['bag']) if p.exists()]
    before = {p: _sha(p) for p in inputs}
    err = io.StringIO()
    if subprocess_run:
        proc = subprocess.run([sys.executable, '-m', 'aerostate_ros.cli', *argv],
                              capture_output=True, text=True, timeout=600,
                              env=dict(os.environ, PYTHONPATH=str(REPO)))
        status, err_text = proc.returncode, proc.stderr
        if 'Traceback' in err_text:
            return 'traceback', err_text.strip().splitlines()[-1]
    else:
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
                status = cli.main(argv)
        except BaseException as exc:   # noqa: B902 (what escapes main is the finding)
            if isinstance(exc, KeyboardInterrupt):
                raise
            return 'traceback', ''.join(traceback.format_exception_only(exc)).strip()[:300]
        err_text = err.getvalue()
    changed = [str(p) for p, sha in before.items() if _sha(p) != sha]
    if changed:
        return 'input changed', ', '.join(changed)
    left = sorted(p.name for p in out.iterdir())
    lines = _error_lines(err_text)
    if status == 0:
        if left != sorted(outputs):
            return 'wrong outputs', f'{left} after success'
        return 'ok', ''
    if status != 2:
        return f'status {status}', (lines or [''])[-1][:300]
    if left:
        return 'output left', f'{left} after failure'
    if len(lines) != 1:
        return 'not one line', ' | '.join(lines)[:300]
    if len(lines[0]) > 1000:
        return 'long line', f'{len(lines[0])} characters'
    return 'refused', lines[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--cases', type=int, default=10000)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--subprocess-every', type=int, default=250,
                        help='run every N-th case as a subprocess too (0: never)')
    parser.add_argument('--memory-gb', type=float, default=4.0)
    parser.add_argument('--kinds', default='bag,model,aircraft,settings,table')
    args = parser.parse_args(argv)
    limit = int(args.memory_gb * 2 ** 30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    os.environ.setdefault('MPLBACKEND', 'Agg')
    rng = random.Random(args.seed)
    kinds = args.kinds.split(',')
    counts = collections.Counter()
    failures = []
    slowest = []
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix='fuzz_files-') as folder:
        work = Path(folder)
        seeds = make_seeds(work)
        seed_bytes = {kind: seeds[kind].read_bytes() for kind in kinds}
        for number in range(args.cases):
            kind = kinds[number % len(kinds)]
            mutate = mutate_bytes if kind == 'bag' else mutate_text
            data, how = mutate(seed_bytes[kind], rng)
            suffix = {'bag': '.mcap', 'table': '.csv'}.get(kind, '.yaml')
            salvage = kind == 'bag' and number % 3 == 0
            sub = bool(args.subprocess_every) and number % args.subprocess_every == 0
            began = time.perf_counter()
            outcome, detail = run_case(kind, data, f'case{suffix}', work, seeds, sub, salvage)
            took = time.perf_counter() - began
            slowest = sorted(slowest + [(took, number, kind, how)], reverse=True)[:5]
            good = outcome in ('ok', 'refused')
            counts[(kind, 'ok' if outcome == 'ok' else ('refused' if good else 'FAILED'))] += 1
            counts[('subprocess', outcome)] += sub
            if not good:
                failures.append((number, kind, how, outcome, detail))
                print(f'FAILED case {number} ({kind}, {how}): {outcome}: {detail}', flush=True)
            if number % 500 == 499:
                print(f'{number + 1} cases, {len(failures)} failures, '
                      f'{time.perf_counter() - start:.0f} s', file=sys.stderr, flush=True)
    elapsed = time.perf_counter() - start
    print(f'fuzz_files: {args.cases} cases (seed {args.seed}) in {elapsed:.0f} s, '
          f'load average {os.getloadavg()[0]:.1f} at the end')
    for kind in kinds:
        print(f"  {kind:9s} accepted {counts[(kind, 'ok')]:6d}  refused in one line "
              f"{counts[(kind, 'refused')]:6d}  failed {counts[(kind, 'FAILED')]:4d}")
    subprocess_cases = sum(n for (k, _), n in counts.items() if k == 'subprocess')
    print(f'  of which {subprocess_cases} also as a subprocess')
    slowest_text = '; '.join(f'case {n} ({k}, {h}) {t:.1f} s' for t, n, k, h in slowest)
    print(f'  slowest: {slowest_text}')
    print(f'  failures: {len(failures)}')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
