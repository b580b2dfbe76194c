"""
Replay with memory that does not grow with the flight: the same numbers as the whole-run replay.

``run_direct(..., bounded=True)`` (what ``aerostate replay --direct`` runs)
reads the bag as it goes, keeps the estimates as a spilled column table and
spills the smoother's record of the run to temporary files, smoothing it a
chunk of steps at a time. With a chunk of 256 steps the bundled
``pitch_up_60`` bag (2997 IMU steps) is spilled in 12 chunks; its smoothed
states, CSV and summary must equal those of the in-memory run, and the
chunked smoother must equal filterpy's RTS smoother over the whole run
(tolerance 1e-12: rounding only; the chunked backward pass does the same
arithmetic).
"""

import math

import numpy as np
import pytest

TIMING = ('imu_steps_per_s', 'real_time_factor')


@pytest.fixture(scope='module')
def runs(repo_root):
    from aerostate_ros.estimation import spill
    from aerostate_ros.replay.direct import load_estimator_model, load_settings, run_direct
    settings = load_settings()
    model = load_estimator_model(settings)
    bag = repo_root / 'bags' / 'pitch_up_60.mcap'
    whole = run_direct(bag, settings, model)
    chunk, spill.CHUNK = spill.CHUNK, 256
    try:
        bounded = run_direct(bag, settings, model, bounded=True)
    finally:
        spill.CHUNK = chunk
    return whole, bounded


def _equal_figures(a, b, path=''):
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for key in a:
            if key not in TIMING:
                _equal_figures(a[key], b[key], f'{path}.{key}')
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), path
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _equal_figures(x, y, f'{path}[{i}]')
    else:
        assert a == b, path


@pytest.mark.slow
def test_bounded_replay_equals_the_whole_run(runs, tmp_path):
    from aerostate_ros.replay import report
    whole, bounded = runs
    assert bounded.estimates is None and len(bounded.estimate_table()) == len(whole.estimates)
    assert len(whole.estimates) > 10 * 256
    np.testing.assert_allclose(bounded.smoothed_state, whole.smoothed_state, rtol=0, atol=1e-12)
    np.testing.assert_allclose(bounded.smoothed_std, whole.smoothed_std, rtol=0, atol=1e-12)
    report.write_csv(tmp_path / 'whole.csv', whole)
    report.write_csv(tmp_path / 'bounded.csv', bounded)
    assert (tmp_path / 'whole.csv').read_text() == (tmp_path / 'bounded.csv').read_text()
    _equal_figures(report.summary(whole), report.summary(bounded))


@pytest.mark.slow
def test_chunked_smoother_equals_filterpy_over_the_whole_run(repo_root):
    """The smoother's spilled history, smoothed in chunks, against one filterpy pass."""
    from aerostate_ros.estimation import spill
    from aerostate_ros.estimation.estimator import FlowStateEstimator
    from aerostate_ros.estimation.smoother import rts_smooth
    from aerostate_ros.estimation.validation import InputPipeline
    from aerostate_ros.replay.direct import BagStream, load_estimator_model, load_settings
    from filterpy.kalman import KalmanFilter
    settings = load_settings()
    model = load_estimator_model(settings)
    chunk, spill.CHUNK = spill.CHUNK, 256
    try:
        estimator = FlowStateEstimator(model, settings, keep_history=True, spill=True)
        pipeline = InputPipeline(estimator, settings)
        for record in BagStream(repo_root / 'bags' / 'stall_sweep.mcap',
                                validator=pipeline.validator):
            pipeline.push(record)
        pipeline.finish()
        history = estimator.flow_filter.rerun(settings.smoother_process_noise_scale,
                                              restart=estimator._restart_state,
                                              freeze_corrections=True)
        pieces = list(history.chunks())
        assert len(pieces) > 5
        xs, std = rts_smooth(history, model)
        flow = rts_smooth(history, model, columns=model.n_states)   # what the replay keeps
    finally:
        spill.CHUNK = chunk
    X, P, prior, F, Q = (np.concatenate([p[i] for p in pieces]) for i in range(1, 6))
    offsets = prior[1:] - np.einsum('kij,kj->ki', F[1:], X[:-1])
    shift = np.zeros_like(X)
    for k in range(1, len(X)):
        shift[k] = F[k] @ shift[k - 1] + offsets[k - 1]
    ref, P_ref, _, _ = KalmanFilter(dim_x=X.shape[1], dim_z=1).rts_smoother(X - shift, P, F, Q)
    ref += shift
    n = model.n_states
    ref[:, :n] = np.clip(ref[:, :n], *model.state_bounds)
    np.testing.assert_allclose(xs, ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(std, np.sqrt(np.diagonal(P_ref, axis1=1, axis2=2)), rtol=0,
                               atol=1e-12)
    np.testing.assert_array_equal(flow[0], xs[:, :n])
    np.testing.assert_array_equal(flow[1], std[:, :n])


@pytest.mark.parametrize('spill', [False, True])
def test_step_arrays_give_back_rows_and_blocks_in_their_chunks(spill):
    """Rows appended one at a time are cut every chunk; a block is a chunk of its own."""
    from aerostate_ros.estimation.spill import StepArrays

    table = StepArrays(2, spill=spill, chunk=3)
    rows = np.arange(20.0).reshape(10, 2)
    for row in rows[:4]:
        table.append(row.tolist())
    table.extend(rows[4:9])
    table.append(rows[9].tolist())
    chunks = list(table.chunks())
    expected = [(0, 3), (3, 1), (4, 5), (9, 1)] if spill else [(0, 4), (4, 5), (9, 1)]
    assert [(start, len(block)) for start, block in chunks] == expected
    assert len(table) == 10
    np.testing.assert_array_equal(np.vstack([block for _, block in chunks]), rows)
    assert [start for start, _ in table.chunks(reverse=True)] == [s for s, _ in expected][::-1]
    table.close()


def test_a_replay_the_machine_refuses_room_to_ends_in_one_line(repo_root, tmp_path):
    """A file-size limit (as a full disk) on the spill and the CSV: one line, nothing left."""
    import os
    import resource
    import signal
    import subprocess
    import sys

    def limited():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)    # the write fails (EFBIG) instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))

    out = tmp_path / 'out'
    out.mkdir()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(repo_root)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]),
        TMPDIR=str(tmp_path))
    result = subprocess.run(
        [sys.executable, '-m', 'aerostate_ros.cli', 'replay', str(repo_root / 'bags' /
                                                                  'pitch_up_60.mcap'),
         '--direct', '--csv', str(out / 'pitch_up_60.csv')],
        cwd=tmp_path, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=300, preexec_fn=limited)
    lines = [line for line in result.stderr.splitlines() if 'error' in line]
    assert result.returncode == 2, result.stderr[-2000:]
    assert 'Traceback' not in result.stderr
    assert lines == [f'aerostate replay: error: [Errno 27] File too large (an output, or a '
                     f'temporary file in {tmp_path}; TMPDIR sets where those go)'], lines
    assert list(out.iterdir()) == []
