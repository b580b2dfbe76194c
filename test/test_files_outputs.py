"""
Every command's outputs: never one of its inputs, never a non-regular file, committed as a set.

``aerostate`` runs in this process through :func:`aerostate_ros.cli.main`
(an exception escaping it fails the test: the "no traceback"). The inputs
are copies of the bundled configuration, bag and a derivative table in the
test's own folder; their checksums are compared before and after.
"""

import hashlib
import os
from pathlib import Path
import signal
import subprocess
import sys

from aerostate_ros import cli, output_files
from aerostate_ros.bag import BagReader, BagWriter
from aerostate_ros.errors import AerostateError
import pytest

REPO = Path(__file__).resolve().parent.parent
BAG = REPO / 'bags' / 'elevator_doublet.mcap'
FIGHTER = REPO / 'config' / 'generic_fighter.yaml'
NACA = REPO / 'config' / 'naca0015.yaml'

# command -> (argv with {in} for the input the output is aimed at, {out} for that output,
# and the other inputs by name)
COMMANDS = {
    'simulate': ['simulate', '{in:naca.yaml}', '--motion', 'ramp', '--csv', '{out}'],
    'simulate --plot': ['simulate', '{in:naca.yaml}', '--motion', 'ramp', '--csv', '{dir}/s.csv',
                        '--plot', '{out}'],
    'derivatives': ['derivatives', '{in:naca.yaml}', '--alpha-deg', '10', '--reduced-frequency',
                    '0.1', '--csv', '{out}'],
    'stability': ['stability', '{in:fighter.yaml}', '--alpha-deg', '5', '--csv', '{out}'],
    'identify': ['identify', '{bag}', '--config', '{in:fighter.yaml}', '--out', '{out}'],
    'identify (bag)': ['identify', '{in:bag.mcap}', '--config', '{fighter}', '--out', '{out}'],
    'identify-fo': ['identify-fo', '{in:table.csv}', '--out', '{out}'],
    'plot': ['plot', '{in:bag.mcap}', '--out', '{out}'],
    'replay --csv': ['replay', '{in:bag.mcap}', '--direct', '--csv', '{out}'],
    'replay --params': ['replay', '{bag}', '--direct', '--csv', '{dir}/r.csv', '--params',
                        '{in:settings.yaml}', '--plot', '{out}'],
    'replay --out': ['replay', '{in:bag.mcap}', '--csv', '{dir}/r.csv', '--out', '{out}'],
    'synth': ['synth', 'elevator_doublet', '--config', '{in:fighter.yaml}', '--out', '{out}'],
    'config': ['config', '{in:table.csv}', '--out', '{out}', '--chord-m', '3', '--span-m', '9',
               '--area-m2', '27', '--mass-kg', '9000', '--inertia-kgm2', '1e4,5e4,6e4',
               '--tau1', '2', '--tau2', '4', '--a1-per-rad', '20', '--alpha-star-deg', '30'],
}


def checksums(folder: Path) -> dict:
    return {p.name: (p.is_symlink(), hashlib.sha256(p.read_bytes()).hexdigest())
            for p in folder.iterdir() if p.is_file()}


@pytest.fixture
def inputs(tmp_path):
    (tmp_path / 'naca.yaml').write_bytes(NACA.read_bytes())
    (tmp_path / 'fighter.yaml').write_bytes(FIGHTER.read_bytes())
    (tmp_path / 'bag.mcap').write_bytes(BAG.read_bytes())
    (tmp_path / 'settings.yaml').write_text(f'model_config: {FIGHTER}\n')
    (tmp_path / 'table.csv').write_text(
        'alpha_deg,reduced_frequency,in_phase,out_of_phase\n'
        + ''.join(f'{a},{k},{1 + a / 10},{-2 - k}\n' for a in (10, 15, 20) for k in (0.05, 0.1)))
    return tmp_path


def _argv(template, folder: Path, out) -> tuple[list[str], Path]:
    argv, target = [], None
    for item in template:
        if item.startswith('{in:'):
            target = folder / item[4:-1]
            argv.append(str(target))
        else:
            argv.append(item.format(out=out, dir=folder, bag=folder / 'bag.mcap',
                                    fighter=folder / 'fighter.yaml'))
    return argv, target


@pytest.mark.parametrize('link', ['same', 'symlink', 'hardlink', 'other spelling'])
@pytest.mark.parametrize('command', COMMANDS)
def test_an_output_that_is_or_links_to_an_input_is_refused(inputs, aerostate_cli, command, link):
    """
    Refuse an output that is an input, for every command and every kind of link.

    The issue's `stability config.yaml ... --csv config.yaml`, for every command and every kind of
    link.
    """
    _, target = _argv(COMMANDS[command], inputs, 'x')
    out = {'same': target, 'symlink': inputs / 'link', 'hardlink': inputs / 'hard',
           'other spelling': inputs / '.' / target.name}[link]
    if link == 'symlink':
        out.symlink_to(target.name)
    elif link == 'hardlink':
        os.link(target, out)
    before = checksums(inputs)
    argv, _ = _argv(COMMANDS[command], inputs, out)
    status, _, err = aerostate_cli(*argv)
    assert status == 2 and len(err) == 1, err
    assert 'refusing to write' in err[0] and f'it is the input file {target}' in err[0], err[0]
    assert checksums(inputs) == before          # nothing replaced, nothing added
    assert sorted(p.name for p in inputs.iterdir()) == sorted(before)


@pytest.mark.parametrize('kind', ['character device', 'directory', 'fifo'])
@pytest.mark.parametrize('command', ['simulate', 'stability', 'identify-fo', 'plot',
                                     'replay --csv', 'replay --out', 'synth', 'config'])
def test_an_output_that_is_not_a_regular_file_is_never_replaced(inputs, aerostate_cli, command,
                                                                kind):
    if kind == 'character device':
        out = Path('/dev/null')
    elif kind == 'directory':
        out = inputs / 'folder'
        out.mkdir()
    else:
        out = inputs / 'pipe'
        os.mkfifo(out)
    before = checksums(inputs)
    argv, _ = _argv(COMMANDS[command], inputs, out)
    status, _, err = aerostate_cli(*argv)
    assert status == 2 and len(err) == 1, err
    assert f'refusing to write {out}: it is a {kind}, not a regular file' in err[0], err[0]
    assert checksums(inputs) == before
    assert out.is_char_device() if kind == 'character device' else (
        out.is_dir() if kind == 'directory' else out.is_fifo())


def test_every_command_names_its_input_and_output_files():
    """Check that each command's INPUTS and OUTPUTS are arguments it has (the CLI's check)."""
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if a.dest == 'command').choices
    assert set(commands) == {m.replace('_', '-') for m in cli.COMMAND_MODULES}
    for name, sub in commands.items():
        inputs, outputs = sub.get_default('files')
        dests = {action.dest for action in sub._actions}
        assert outputs and set(inputs) | set(outputs) <= dests, name
    tested = {argv[0] for argv in COMMANDS.values()}
    assert tested == set(commands)      # every command in the refusal tests above


def test_an_input_found_while_running_is_protected_too(inputs, aerostate_cli):
    """
    Protect the inputs a command finds while it runs.

    replay reads the model configuration its settings name (here one named model.csv): it may not
    be the --csv either, though the command line does not name it.
    """
    model = inputs / 'model.csv'
    model.write_bytes(FIGHTER.read_bytes())
    (inputs / 'settings.yaml').write_text(f'model_config: {model}\n')
    before = checksums(inputs)
    status, _, err = aerostate_cli('replay', inputs / 'bag.mcap', '--direct', '--csv',
                                   model, '--params', inputs / 'settings.yaml')
    assert status == 2 and len(err) == 1, err
    assert f'refusing to write {model}: it is the input file' in err[0], err[0]
    assert checksums(inputs) == before
    assert sorted(p.name for p in inputs.iterdir()) == sorted(before)


def test_two_outputs_of_one_run_must_differ(inputs, aerostate_cli):
    status, _, err = aerostate_cli('replay', inputs / 'bag.mcap', '--direct', '--csv',
                                   inputs / 'r.csv', '--plot', inputs / 'r.csv')
    assert status == 2 and len(err) == 1 and 'already another output' in err[0], err


def test_outputs_are_committed_together_or_not_at_all(inputs, aerostate_cli):
    """
    Leave nothing when one output of a set cannot be written.

    The issue's `replay --out r.mcap --csv r.csv --plot /missing/p.png`: nothing is left, and it
    fails before the replay, not after it.
    """
    status, _, err = aerostate_cli('replay', inputs / 'bag.mcap', '--csv',
                                   inputs / 'r.csv', '--out', inputs / 'r.mcap', '--plot',
                                   '/missing/p.png')
    assert status == 2 and len(err) == 1 and 'does not exist' in err[0], err
    assert not any(p.name.startswith(('r.', '.r.')) for p in inputs.iterdir())


def test_a_failure_after_some_outputs_are_written_commits_none(tmp_path):
    kept = tmp_path / 'b.csv'
    kept.write_text('old\n')
    with pytest.raises(AerostateError, match='late'):
        with output_files.OutputSet([]):
            output_files.write_csv(tmp_path / 'a.csv', {'x': [1.0]})
            output_files.write_csv(kept, {'x': [2.0]})
            raise AerostateError('late')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['b.csv']
    assert kept.read_text() == 'old\n'


def test_ctrl_c_during_the_renames_puts_every_target_back(tmp_path, monkeypatch):
    """
    Put every target back when Ctrl-C comes during the renames.

    A real SIGINT while the set renames its outputs (raised from inside the second rename): the
    first, already renamed, is put back; the interrupt is delivered afterwards.
    """
    first, second = tmp_path / 'a.csv', tmp_path / 'b.csv'
    first.write_text('old a\n')
    replace, calls = os.replace, []

    def replace_then_interrupt(src, dst):
        calls.append(dst)
        replace(src, dst)
        if len(calls) == 2:
            signal.raise_signal(signal.SIGINT)

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        monkeypatch.setattr(os, 'replace', replace_then_interrupt)
        with pytest.raises(KeyboardInterrupt):
            with output_files.OutputSet([]):
                output_files.write_csv(first, {'x': [1.0]})
                output_files.write_csv(second, {'x': [2.0]})
    finally:
        signal.signal(signal.SIGINT, previous)
    assert first.read_text() == 'old a\n' and not second.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['a.csv']


def test_an_ignored_sigint_during_the_renames_commits_every_output(tmp_path, monkeypatch):
    """
    Commit every output when SIGINT comes during the renames of a process that ignores it.

    A run started with SIGINT ignored (SIG_IGN, as a background job's children) must not
    roll its outputs back and exit 0 with nothing written.
    """
    first, second = tmp_path / 'a.csv', tmp_path / 'b.csv'
    replace, calls = os.replace, []

    def replace_then_interrupt(src, dst):
        calls.append(dst)
        replace(src, dst)
        if len(calls) == 1:
            signal.raise_signal(signal.SIGINT)

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        monkeypatch.setattr(os, 'replace', replace_then_interrupt)
        with output_files.OutputSet([]):
            output_files.write_csv(first, {'x': [1.0]})
            output_files.write_csv(second, {'x': [2.0]})
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
    assert first.exists() and second.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['a.csv', 'b.csv']


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('where', ['smoothing', 'csv'])
def test_ctrl_c_after_the_bag_is_complete_leaves_no_output(inputs, aerostate_cli, monkeypatch,
                                                           where):
    """
    Leave no output when Ctrl-C comes after the node's bag is complete.

    The issue's Ctrl-C during smoothing, CSV or plot left OUT.mcap: here through the node, the
    interrupt raised where the smoother or the CSV writer runs.
    """
    from aerostate_ros.estimation.estimator import FlowStateEstimator
    from aerostate_ros.replay import report

    def interrupted(*_, **__):
        raise KeyboardInterrupt

    if where == 'smoothing':
        monkeypatch.setattr(FlowStateEstimator, 'smoothed', interrupted)
    else:
        monkeypatch.setattr(report, 'write_csv', interrupted)
    before = checksums(inputs)
    status, _, err = aerostate_cli('replay', inputs / 'bag.mcap', '--csv', inputs / 'r.csv',
                                   '--out', inputs / 'r.mcap', '--plot', inputs / 'r.png')
    assert status == 130 and err[-1] == 'aerostate replay: interrupted', err
    assert checksums(inputs) == before and sorted(p.name for p in inputs.iterdir()) == \
        sorted(before)


def test_two_writers_of_one_bag_each_write_a_whole_bag(tmp_path):
    """
    Give two writers of one bag a temporary each.

    Two runs writing the same bag at once (interleaved here, message by message): each writes a
    file of its own, the last to finish wins with a complete bag. (With one fixed OUT.partial name
    both wrote into the same file, and one exited 0 with a corrupt bag.)
    """
    reader = BagReader(BAG)
    messages = list(reader.messages(['imu', 'air_data']))[:400]
    out = tmp_path / 'o.mcap'
    first = BagWriter(out, {'run': 'first'})
    second = BagWriter(out, {'run': 'second'})
    assert first.partial_path != second.partial_path
    for topic, t, msg in messages:
        first.write(topic, msg, t)
        second.write(topic, msg, t)
    first.close()
    assert BagReader(out).metadata() == {'run': 'first'}
    second.close()
    result = BagReader(out)
    assert result.metadata() == {'run': 'second'}
    assert [(topic, t) for topic, t, _ in result.messages()] == [(topic, t) for topic, t, _ in
                                                                 messages]
    assert sorted(p.name for p in tmp_path.iterdir()) == ['o.mcap']


@pytest.mark.jsbsim
@pytest.mark.slow
def test_two_runs_to_one_out_at_once_both_complete(tmp_path):
    """
    Let two processes write one --out at once.

    The issue's two runs to one --out at once, as two processes: both exit 0 and the bag left is
    one of theirs, whole.
    """
    out = tmp_path / 'o.mcap'
    env = dict(os.environ, PYTHONPATH=str(REPO))
    runs = [subprocess.Popen([sys.executable, '-m', 'aerostate_ros.cli', 'synth',
                              'elevator_doublet', '--duration', '2', '--seed', str(seed),
                              '--out', str(out)], env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for seed in (1, 2)]
    results = [run.communicate(timeout=600) for run in runs]
    assert [run.returncode for run in runs] == [0, 0], results
    bag = BagReader(out)
    assert bag.metadata()['seed'] in ('1', '2')
    assert sum(1 for _ in bag.messages()) == bag.message_count > 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ['o.mcap']
