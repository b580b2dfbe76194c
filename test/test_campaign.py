"""
Campaign replays on Dask distributed.

Expansion of bag arguments, equal results for any worker count and
scheduler, a failing bag reported in its row.

The figures compared are the replay summary's, less the timing ones; the
bags are bundled flight bags, replayed by the estimator core.
"""

import csv
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

from aerostate_ros.errors import AerostateError
from aerostate_ros.replay.campaign import expand_bags, TIMING_FIGURES
import pytest

pytestmark = pytest.mark.slow

BAGS = ('pitch_up_60.mcap', 'elevator_doublet.mcap')


@pytest.fixture(scope='module')
def campaign_dir(tmp_path_factory, repo_root):
    folder = tmp_path_factory.mktemp('campaign')
    for name in BAGS:
        shutil.copy(repo_root / 'bags' / name, folder / name)
    (folder / 'broken.mcap').write_bytes(b'not a bag at all')
    return folder


def _table(path):
    with open(path, newline='', encoding='utf-8') as handle:
        rows = list(csv.DictReader(handle))
    return {Path(row['bag']).name: row for row in rows}


def _without_timing(row):
    return {k: v for k, v in row.items() if k not in TIMING_FIGURES}


def test_expand_bags_takes_files_folders_and_patterns_once_each(campaign_dir):
    folder = sorted(str(p) for p in campaign_dir.glob('*.mcap'))
    assert expand_bags([str(campaign_dir)]) == folder
    assert expand_bags([str(campaign_dir / 'p*.mcap')]) == [str(campaign_dir / 'pitch_up_60.mcap')]
    again = expand_bags([str(campaign_dir / 'pitch_up_60.mcap'), str(campaign_dir)])
    assert again[0].endswith('pitch_up_60.mcap') and len(again) == len(folder)
    with pytest.raises(AerostateError, match='no file matches'):
        expand_bags([str(campaign_dir / 'q*.mcap')])
    with pytest.raises(AerostateError, match='no such file'):
        expand_bags([str(campaign_dir / 'missing.mcap')])
    empty = campaign_dir / 'empty'
    empty.mkdir()
    with pytest.raises(AerostateError, match='holds no .mcap'):
        expand_bags([str(empty)])


@pytest.fixture(scope='module')
def local_runs(campaign_dir, tmp_path_factory):
    """Run the folder's campaign on local clusters of one and of two workers."""
    out = tmp_path_factory.mktemp('campaign_out')
    runs = {}
    for workers in (1, 2):
        per_bag = out / f'per_bag_{workers}'
        per_bag.mkdir()
        paths = {'csv': out / f'campaign_{workers}.csv', 'plot': out / f'campaign_{workers}.png',
                 'per_bag': per_bag}
        result = _aerostate('replay', str(campaign_dir), '--direct', '--csv', paths['csv'],
                            '--csv-dir', per_bag, '--workers', workers, '--plot', paths['plot'],
                            cwd=out)
        runs[workers] = (result, paths)
    return runs


def _aerostate(*args, cwd):
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(Path(__file__).resolve().parent.parent)]
                                        + [p for p in env.get('PYTHONPATH', '').split(os.pathsep)
                                           if p])
    return subprocess.run([sys.executable, '-m', 'aerostate_ros.cli', *map(str, args)],
                          cwd=str(cwd), env=env, stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=900)


def test_campaign_rows_equal_for_one_and_two_workers_and_a_failing_bag_is_its_row(local_runs):
    tables = {}
    for workers, (result, paths) in local_runs.items():
        assert result.returncode == 1, result.stderr       # one bag failed, the others ran
        assert 'Traceback' not in result.stderr
        assert f'{workers} worker process' in result.stderr
        tables[workers] = _table(paths['csv'])
        assert sorted(p.name for p in paths['per_bag'].iterdir()) == sorted(
            Path(b).stem + '.csv' for b in BAGS)
        assert paths['plot'].stat().st_size > 0
    one, two = tables[1], tables[2]
    assert one['broken.mcap']['status'] == 'failed'
    assert 'broken.mcap' in one['broken.mcap']['error']
    for name in BAGS:
        assert one[name]['status'] == 'ok'
        assert float(one[name]['x_rmse_filter']) < 0.05
        assert _without_timing(one[name]) == _without_timing(two[name])


def _start(args, log):
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def test_campaign_on_a_scheduler_started_from_the_command_line_equals_the_local_one(
        campaign_dir, out_dir, run_aerostate, tmp_path, local_runs):
    bags = [str(campaign_dir / name) for name in BAGS]
    dask = Path(sys.executable).with_name('dask')
    scheduler_file = tmp_path / 'scheduler.json'
    log = open(tmp_path / 'dask.log', 'w')
    processes = [_start([str(dask), 'scheduler', '--scheduler-file', str(scheduler_file),
                         '--host', '127.0.0.1', '--port', '0', '--no-dashboard'], log)]
    try:
        deadline = time.monotonic() + 120
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert scheduler_file.exists(), (tmp_path / 'dask.log').read_text()
        processes.append(_start([str(dask), 'worker', '--scheduler-file', str(scheduler_file),
                                 '--nworkers', '2', '--nthreads', '1', '--no-dashboard',
                                 '--local-directory', str(tmp_path)], log))
        address = json.loads(scheduler_file.read_text())['address']
        remote_csv = out_dir / 'remote.csv'
        remote = run_aerostate('replay', *bags, '--direct', '--csv', str(remote_csv),
                               '--scheduler', address)
        assert remote.returncode == 0, remote.stderr + (tmp_path / 'dask.log').read_text()
        assert f'scheduler {address}' in remote.stderr
    finally:
        for process in reversed(processes):
            os.killpg(process.pid, signal.SIGTERM)
        for process in processes:
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
        log.close()
    local_rows, remote_rows = _table(local_runs[1][1]['csv']), _table(remote_csv)
    assert set(remote_rows) == set(BAGS)
    for name in BAGS:
        assert _without_timing(local_rows[name]) == _without_timing(remote_rows[name])


def test_campaign_refusals_are_one_line(campaign_dir, out_dir, run_aerostate):
    bags = [str(campaign_dir / name) for name in BAGS]
    through_node = run_aerostate('replay', *bags, '--csv', str(out_dir / 'c.csv'))
    assert through_node.returncode == 2 and '--direct' in through_node.stderr
    workers = run_aerostate('replay', *bags, '--direct', '--csv', str(out_dir / 'c.csv'),
                            '--workers', '0')
    assert workers.returncode == 2 and '--workers' in workers.stderr
    single = run_aerostate('replay', bags[0], '--direct', '--csv', str(out_dir / 'c.csv'),
                           '--workers', '2')
    assert single.returncode == 2 and 'campaign' in single.stderr
    twin = out_dir / 'twin'
    twin.mkdir()
    shutil.copy(bags[0], twin / Path(bags[0]).name)
    same_stem = run_aerostate('replay', bags[0], str(twin / Path(bags[0]).name), '--direct',
                              '--csv', str(out_dir / 'c.csv'), '--csv-dir', str(out_dir))
    assert same_stem.returncode == 2 and 'would both write' in same_stem.stderr
    for result in (through_node, workers, single, same_stem):
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (out_dir / 'c.csv').exists()


def test_campaign_figures_sum_only_counts_and_flatten_other_figures():
    from aerostate_ros.replay.campaign import _scalar_figures
    summary = {
        'rejected': {'air_data': {'nan': 2, 'stamp_repeated': 1}, 'imu': {}},
        'nis': {'C_Z': {'samples': 3000, 'mean_nis': 1.2, 'nis_bounds': (0.9, 1.1),
                        'autocorrelation': [0.3, 0.1, 0.0]},
                'alpha': {'samples': 1500, 'mean_nis': 0.8}},
        'regimes': {'attached': 0.7, 'separated': 0.1, 'transitional': 0.2},
        'x_rmse_filter': 0.01, 'damage': None, 'last_divergence': 'at 1 s: nan',
    }
    figures = _scalar_figures(summary)
    assert figures['rejected'] == 3
    assert figures['nis.C_Z.mean_nis'] == 1.2 and figures['nis.alpha.samples'] == 1500
    assert figures['regimes.attached'] == 0.7 and 'regimes' not in figures
    assert 'nis' not in figures and 'nis.C_Z.nis_bounds' not in figures
    assert figures['x_rmse_filter'] == 0.01 and figures['damage'] is None
    assert figures['last_divergence'] == 'at 1 s: nan'


def test_the_bags_csvs_are_committed_with_the_table_or_not_at_all(
        campaign_dir, tmp_path, monkeypatch, capsys):
    """A campaign that fails after its bags were replayed leaves no bag's CSV behind."""
    from aerostate_ros import cli
    from aerostate_ros.replay import campaign

    def failing_plot(*args, **kwargs):
        raise AerostateError('the plot cannot be drawn')

    monkeypatch.setattr(campaign, 'plot_campaign', failing_plot)
    per_bag = tmp_path / 'per_bag'
    per_bag.mkdir()
    status = cli.main(['replay', *(str(campaign_dir / name) for name in BAGS), '--direct',
                       '--csv', str(tmp_path / 'c.csv'), '--csv-dir', str(per_bag),
                       '--workers', '1', '--plot', str(tmp_path / 'c.png')])
    assert status == 2 and 'the plot cannot be drawn' in capsys.readouterr().err
    assert list(per_bag.iterdir()) == []
    assert not (tmp_path / 'c.csv').exists()


@pytest.fixture(scope='module')
def identify_runs(campaign_dir, tmp_path_factory):
    """`aerostate identify` of the folder (two bags and a broken one) on one and two workers."""
    out = tmp_path_factory.mktemp('identify_out')
    runs = {}
    for workers in (1, 2):
        fit = out / f'fit_{workers}.yaml'
        result = _aerostate('identify', str(campaign_dir), '--config', 'generic_fighter.yaml',
                            '--free', 'tau1,tau2,a1', '--fit', 'C_Z,C_m', '--out', fit,
                            '--workers', workers, cwd=out)
        runs[workers] = (result, fit)
    return runs


def test_identify_campaign_equal_for_one_and_two_workers_and_a_failing_bag_reported(
        identify_runs, campaign_dir):
    import yaml
    texts = {}
    for workers, (result, fit) in identify_runs.items():
        assert result.returncode == 1, result.stderr        # the broken bag, the others fitted
        assert 'Traceback' not in result.stderr
        assert f'{workers} worker process' in result.stderr
        broken = str(campaign_dir / 'broken.mcap')
        assert f'{broken}: failed:' in result.stdout
        texts[workers] = fit.read_text()
        block = yaml.safe_load(texts[workers])['identification']
        assert list(block['failed_bags']) == [broken]
        assert block['global_stage']['points'] > 1 and block['global_stage']['local_fits'] >= 1
        assert sorted(Path(b['path']).name for b in block['bags']) == sorted(BAGS)
    assert texts[1] == texts[2]


def test_a_bag_in_a_campaign_is_replayed_as_it_is_alone(tmp_path, repo_root, capsys):
    """The bag's sensor_spec (here a tunnel model's air data at its reference point) counts."""
    from aerostate_ros import cli

    names = ('tunnel_free_pitch.mcap', 'tunnel_delta_roll_k122.mcap')
    for name in names:
        shutil.copy(repo_root / 'bags' / name, tmp_path / name)
    per_bag = tmp_path / 'per_bag'
    per_bag.mkdir()
    assert cli.main(['replay', *(str(tmp_path / name) for name in names), '--direct',
                     '--csv', str(tmp_path / 'campaign.csv'), '--csv-dir', str(per_bag),
                     '--workers', '1']) == 0
    for name in names:
        alone = tmp_path / f'alone_{name}.csv'
        assert cli.main(['replay', str(tmp_path / name), '--direct', '--csv', str(alone)]) == 0
        assert (per_bag / name.replace('.mcap', '.csv')).read_bytes() == alone.read_bytes()
    with open(tmp_path / 'campaign.csv', encoding='utf-8', newline='') as handle:
        rows = list(csv.DictReader(handle))
    # the note a replay alone prints: a tunnel rig's IMU does not measure the model's loads
    assert [('wind-tunnel run' in row['note'], '\n' in row['note']) for row in rows] == [
        (True, False)] * len(names)
    capsys.readouterr()


def test_each_call_on_one_engine_runs_its_own_bags():
    from aerostate_ros.replay.campaign import Engine

    with Engine(workers=1) as engine:
        assert [o.figures for o in engine.run_all(os.path.basename, ['/a/one', '/a/two'])] == [
            'one', 'two']
        assert [o.figures for o in engine.run_all(os.path.basename, ['/b/three', '/b/four'])] \
            == ['three', 'four']
