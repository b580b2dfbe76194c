"""
Bad files and configurations at the command line: one line, no traceback, nothing half-written.

The bad bags are made from the bundled elevator doublet: empty, not MCAP,
truncated (the first 60 % of its bytes), corrupt (64 flipped bytes inside a
zstd chunk: its CRC fails), without the air-data and truth flow-state topics,
and with ``air_data`` of another message type. ``aerostate`` runs in this
process through :func:`aerostate_ros.cli.main` (an exception escaping it
would fail the test: that is the "no traceback"), except where a signal or
the node executable is needed.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from aerostate_ros import records
from aerostate_ros.bag import BagReader, BagWriter
from aerostate_ros.inputs import resolve_name
from mcap.reader import make_reader
import pytest
from sensor_msgs.msg import Imu

REPO = Path(__file__).resolve().parent.parent
SOURCE = REPO / 'bags' / 'elevator_doublet.mcap'
BAD = {   # name -> what the one error line must say
    'empty': 'file is empty',
    'not_mcap': 'not an MCAP file',
    'truncated': 'truncated or corrupt MCAP file',
    'corrupt': 'crc validation failed',
    'missing_topics': 'topic',            # with the name of the one missing
    'wrong_type': 'topic /air_data has type sensor_msgs/msg/Imu',
}


@pytest.fixture(scope='module')
def bad_bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('bad_bags')
    data = SOURCE.read_bytes()
    (d / 'empty.mcap').write_bytes(b'')
    (d / 'not_mcap.mcap').write_text('time,alpha\n0,1\n')
    (d / 'truncated.mcap').write_bytes(data[: len(data) * 6 // 10])
    with open(SOURCE, 'rb') as f:
        chunk = make_reader(f).get_summary().chunk_indexes[2]
    corrupt = bytearray(data)
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    corrupt[middle:middle + 64] = bytes(b ^ 0xFF for b in corrupt[middle:middle + 64])
    (d / 'corrupt.mcap').write_bytes(bytes(corrupt))
    reader = BagReader(SOURCE)
    with BagWriter(d / 'missing_topics.mcap', reader.metadata()) as w:
        for topic, t, msg in reader.messages():
            if topic not in (resolve_name(records.TOPIC_AIR_DATA),
                             resolve_name(records.TOPIC_TRUTH_FLOW_STATE)):
                w.write(topic, msg, t)
    with BagWriter(d / 'wrong_type.mcap', reader.metadata()) as w:
        for topic, t, msg in reader.messages():
            if topic == resolve_name(records.TOPIC_AIR_DATA):
                imu = Imu()
                imu.header = msg.header
                msg = imu
            w.write(topic, msg, t)
    return d


COMMANDS = {
    'replay --direct': lambda bag, o: ['replay', bag, '--direct', '--csv', o / 'out.csv'],
    'replay (node)': lambda bag, o: ['replay', bag, '--csv', o / 'out.csv', '--out',
                                     o / 'out.mcap'],
    'plot': lambda bag, o: ['plot', bag, '--out', o / 'out.png'],
    'identify': lambda bag, o: ['identify', bag, '--out', o / 'fit.yaml',
                                '--config', REPO / 'config' / 'generic_fighter.yaml'],
}


@pytest.mark.slow
@pytest.mark.parametrize('command', COMMANDS)
@pytest.mark.parametrize('bad', BAD)
def test_a_bad_bag_is_one_line_naming_file_and_problem(bad_bags, tmp_path, aerostate_cli, command,
                                                       bad):
    bag = bad_bags / f'{bad}.mcap'
    status, _, err = aerostate_cli(*COMMANDS[command](bag, tmp_path))
    assert status == 2
    assert len(err) == 1, err
    assert str(bag) in err[0] and BAD[bad].lower() in err[0].lower(), err[0]
    assert not list(tmp_path.iterdir())                       # no output, not even a partial


@pytest.mark.slow
def test_salvage_replays_what_precedes_the_damage_and_says_so(bad_bags, tmp_path, aerostate_cli):
    status, out, _ = aerostate_cli('replay', SOURCE, '--direct', '--csv',
                                   tmp_path / 'full.csv')
    assert status == 0 and 'salvaged' not in out
    full = (tmp_path / 'full.csv').read_text().splitlines()
    for bad in ('truncated', 'corrupt'):
        csv_path = tmp_path / f'{bad}.csv'
        status, out, _ = aerostate_cli('replay', bad_bags / f'{bad}.mcap', '--direct',
                                       '--csv', csv_path, '--salvage')
        assert status == 0
        assert 'salvaged: read up to the damage' in out
        lines = csv_path.read_text().splitlines()
        assert lines[0].startswith('# salvaged: ') and 'was read up to the damage' in lines[0]
        assert lines[1] == full[0]                           # the header row follows
        rows = lines[2:]
        assert 0.4 * (len(full) - 1) < len(rows) < len(full) - 1
        # what was read is replayed as from the intact bag (the smoother's columns aside,
        # and the last reorder-window's worth, which the intact run saw later data for)
        head = full[0].split(',')
        keep = [i for i, name in enumerate(head) if 'smoothed' not in name]
        for got, want in zip(rows[:-10], full[1:len(rows) - 9]):
            g, w = got.split(','), want.split(',')
            assert [g[i] for i in keep] == [w[i] for i in keep]


@pytest.mark.ros
def test_salvage_through_the_node_marks_the_output_bag(bad_bags, tmp_path, aerostate_cli):
    out_bag = tmp_path / 'node.mcap'
    status, out, _ = aerostate_cli('replay', bad_bags / 'corrupt.mcap', '--csv',
                                   tmp_path / 'node.csv', '--out', out_bag, '--salvage')
    assert status == 0
    assert 'salvaged: read up to the damage' in out
    record = BagReader(out_bag).metadata_records()['aerostate_salvage']
    assert 'crc validation failed' in record['damage'].lower()
    assert record['source_bag'] == str(bad_bags / 'corrupt.mcap')
    assert (tmp_path / 'node.csv').read_text().startswith('# salvaged: ')


@pytest.mark.slow
def test_salvage_plot(bad_bags, tmp_path, aerostate_cli):
    status, out, _ = aerostate_cli('plot', bad_bags / 'truncated.mcap', '--out',
                                   tmp_path / 'p.png', '--salvage')
    assert status == 0 and 'salvaged: read up to the damage' in out
    assert (tmp_path / 'p.png').read_bytes()[:4] == b'\x89PNG'


@pytest.mark.slow
def test_an_input_file_is_never_overwritten(tmp_path, aerostate_cli):
    bag = tmp_path / 'in.mcap'
    bag.write_bytes(SOURCE.read_bytes())
    link = tmp_path / 'link.mcap'
    link.symlink_to(bag)
    before = bag.read_bytes()
    for out in (bag, link):
        status, _, err = aerostate_cli('replay', bag, '--csv', tmp_path / 'o.csv',
                                       '--out', out)
        assert status == 2 and len(err) == 1
        assert 'refusing to write' in err[0] and 'it is the input file' in err[0], err[0]
    assert bag.read_bytes() == before
    assert not (tmp_path / 'o.csv').exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['in.mcap', 'link.mcap']
    # identify: the fitted configuration onto its start configuration, refused before the fit
    start = tmp_path / 'start.yaml'
    start.write_text((REPO / 'config' / 'generic_fighter.yaml').read_text())
    text = start.read_text()
    status, _, err = aerostate_cli('identify', bag, '--config', start, '--out', start)
    assert status == 2 and len(err) == 1 and 'it is the input file' in err[0], err
    assert start.read_text() == text


@pytest.mark.slow
def test_outputs_get_the_mode_of_a_plain_open_not_the_temporary_files(tmp_path, aerostate_cli):
    """
    The CSV and plot are written through a private temporary file (mkstemp, 0600).

    A new output gets 0666 less the user's umask, and one written over keeps its mode, as
    with open().
    """
    kept = tmp_path / 'o.png'
    kept.write_bytes(b'old')
    kept.chmod(0o604)
    old = os.umask(0o027)
    try:
        status, _, err = aerostate_cli('replay', SOURCE, '--direct', '--csv',
                                       tmp_path / 'o.csv', '--plot', kept)
    finally:
        os.umask(old)
    assert status == 0, err
    assert (tmp_path / 'o.csv').stat().st_mode & 0o777 == 0o640
    assert kept.stat().st_mode & 0o777 == 0o604 and kept.read_bytes()[:4] == b'\x89PNG'


def _wait_for(predicate, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.05)


# The CLI with Ctrl-C's default action even when this test runs as a background job (whose
# children inherit SIGINT ignored, as POSIX shells start them): as a user's terminal runs it.
_CLI_WITH_SIGINT = ('import runpy, signal, sys; '
                    'signal.signal(signal.SIGINT, signal.default_int_handler); '
                    "sys.argv[0] = 'aerostate'; runpy.run_module('aerostate_ros.cli', "
                    "run_name='__main__')")


def _aerostate_process(tmp_path, *args, env=None):
    env = dict(os.environ, PYTHONPATH=str(REPO), **(env or {}))
    return subprocess.Popen([sys.executable, '-c', _CLI_WITH_SIGINT, *map(str, args)],
                            cwd=tmp_path, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_ctrl_c_while_a_bag_is_read_is_an_interruption_not_a_bad_message():
    """
    A Ctrl-C during rclpy's deserialization is an interruption, not a bad message.

    rclpy's deserialization is C++ (pybind11): a Ctrl-C that lands in it comes back as a TypeError
    caused by the KeyboardInterrupt, which the reader must not report as a message that does not
    deserialize. Reads the bag over and over until a timer sends SIGINT.
    """
    script = ('import os, signal, sys, threading\n'
              'signal.signal(signal.SIGINT, signal.default_int_handler)\n'
              'from aerostate_ros.bag import BagReader\n'
              'from aerostate_ros.errors import AerostateError\n'
              f'reader = BagReader({str(SOURCE)!r})\n'
              'threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT)).start()\n'
              'try:\n'
              '    while True:\n'
              "        for _ in reader.messages(['imu', 'air_data']):\n"
              '            pass\n'
              'except KeyboardInterrupt:\n'
              "    print('interrupted')\n"
              'except AerostateError as exc:\n'
              "    print(f'error: {exc}')\n")
    proc = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert proc.stdout.strip() == 'interrupted', proc.stdout + proc.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_an_interrupted_replay_leaves_no_output_under_the_final_names(tmp_path):
    """Ctrl-C while the node's output bag is being written (real time: 15 s of bag)."""
    out_bag, csv_path = tmp_path / 'o.mcap', tmp_path / 'o.csv'
    proc = _aerostate_process(tmp_path, 'replay', SOURCE, '--csv', csv_path, '--out', out_bag,
                              '--rate', '1')
    try:
        _wait_for(lambda: list(tmp_path.glob('.o.mcap.*.partial.mcap')), 60, 'the partial output')
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert 'interrupted' in err and 'Traceback' not in err
    assert not list(tmp_path.iterdir())          # neither o.mcap, o.csv nor their partials


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('delay_s', [0.0, 0.2, 0.5, 0.8])
def test_ctrl_c_while_aerostate_starts_is_one_line(tmp_path, delay_s):
    """
    A Ctrl-C while the command's modules load: one line and exit status 130.

    The modules are numpy, scipy, rclpy, ...; the result is as later in the run.
    Sent ``delay_s`` after the CLI announced that its own code runs
    (``AEROSTATE_ANNOUNCE_START``), never earlier, however loaded the machine:
    before that line the interpreter starts, whose Ctrl-C is Python's.
    """
    from aerostate_ros.cli import STARTING_LINE
    from aerostate_ros.ros import ANNOUNCE_START

    proc = _aerostate_process(tmp_path, 'replay', SOURCE, '--csv', tmp_path / 'o.csv',
                              '--out', tmp_path / 'o.mcap', '--rate', '1',
                              env={ANNOUNCE_START: '1'})
    try:
        started = proc.stderr.readline().strip()
        time.sleep(delay_s)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert started == STARTING_LINE, (started, err)
    lines = [line for line in err.splitlines() if line.strip() and 'msg/s' not in line]
    assert proc.returncode == 130 and 'Traceback' not in err, err
    assert len(lines) == 1 and 'interrupted' in lines[0], err


@pytest.mark.slow
def test_invalid_settings_file_lists_every_invalid_key(tmp_path, aerostate_cli, write_yaml):
    bad = write_yaml('aerostate_estimator:\n  ros__parameters:\n    gate: -3.0\n'
                     '    imu_timeout_s: fast\n    margin_error: 0.9\n    no_such_key: 1\n',
                     name='bad.yaml')
    status, _, err = aerostate_cli('replay', SOURCE, '--direct', '--csv',
                                   tmp_path / 'o.csv', '--params', bad)
    assert status == 2 and len(err) == 1
    for key in ('gate:', 'imu_timeout_s:', 'margin_error:', 'no_such_key:'):
        assert key in err[0], err[0]
    # the node executable, with the same file as its --params-file (rclpy's own checks name
    # the type and range problems, the settings the rest)
    proc = subprocess.run([sys.executable, '-c', 'import sys; from aerostate_ros.ros.'
                           'estimator_node import main; sys.exit(main())', '--ros-args',
                           '--params-file', str(bad)], capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, PYTHONPATH=str(REPO)))
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    for key in ('gate', 'imu_timeout_s', 'margin_error'):
        assert f'parameter {key}' in lines[0] or f'{key}:' in lines[0], lines[0]
    assert 'Traceback' not in proc.stderr


def test_invalid_model_configuration_lists_every_invalid_key(tmp_path, aerostate_cli, write_yaml):
    model = write_yaml({'model': 'aircraft', 'reference': {'chord_m': -1.0, 'span_m': 0.0}},
                       name='model.yaml')
    settings = write_yaml({'model_config': str(model)}, name='settings.yaml')
    status, _, err = aerostate_cli('replay', SOURCE, '--direct', '--csv',
                                   tmp_path / 'o.csv', '--params', settings)
    assert status == 2 and len(err) == 1
    for key in ('reference.chord_m: must be positive', 'reference.span_m', 'flow_state.tau1',
                'mass.mass_kg', 'tables.C_Z1'):
        assert key in err[0], err[0]


def test_ctrl_c_reported_by_a_c_extension_as_its_own_error_is_one_line(
        monkeypatch, capsys, tmp_path):
    # what rpyutils does when a Ctrl-C comes while rclpy's C extension loads (seen in a run of
    # the test above): an ImportError raised from the KeyboardInterrupt
    from aerostate_ros import cli
    from aerostate_ros.commands import replay

    def loading_rclpy(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError('initialization failed') from exc

    argv = ['replay', str(SOURCE), '--csv', str(tmp_path / 'o.csv')]
    monkeypatch.setattr(replay, 'run', loading_rclpy)
    assert cli.main(argv) == 130
    assert capsys.readouterr().err.strip() == 'aerostate replay: interrupted'
    monkeypatch.setattr(replay, 'run', lambda args: (_ for _ in ()).throw(ImportError('no')))
    with pytest.raises(ImportError):          # an ImportError of its own stays one
        cli.main(argv)
