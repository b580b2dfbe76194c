"""
Stamps on a realistic epoch: synthesized runs start at a time of day, and nothing cares.

``aerostate synth`` stamps the run's t = 0 at ``--start-time`` (seconds since
the Unix epoch; default 2025-01-01T00:00:00Z), recorded as the metadata's
``start_time_s`` and as the rosbag2 record's starting time. The same run
stamped from 0 s and from the epoch gives the same estimates (the direct
replay), and the node's outputs carry the IMU message's stamp exactly (a
float of seconds since the epoch would miss it by up to a quarter of a
microsecond).
"""

from aerostate_ros import cli
from aerostate_ros.bag import BagReader, BagWriter, seconds_since_start
from aerostate_ros.bag.start_time import nanoseconds_to_seconds_since_start
from aerostate_ros.replay import report
from aerostate_ros.replay.direct import load_settings, run_direct
from aerostate_ros.replay.through_node import replay_through_node
from aerostate_ros.ros.estimator_node import OUTPUT_TOPICS
from aerostate_ros.sim.presets import DEFAULT_START_TIME_S, synthesize
import numpy as np
import pytest
import yaml

PRESET, SEED, DURATION = 'pitch_up_60', 3, 4.0


def _bag(path, start_time_s):
    synthesis = synthesize(PRESET, seed=SEED, duration=DURATION, start_time_s=start_time_s)
    with BagWriter(path, synthesis.metadata) as writer:
        for stamp_ns, topic, msg in synthesis.messages():
            writer.write(topic, msg, stamp_ns)
    return path


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    directory = tmp_path_factory.mktemp('epoch')
    return (_bag(directory / 'from_zero.mcap', 0),
            _bag(directory / 'from_epoch.mcap', DEFAULT_START_TIME_S))


def test_the_start_time_is_metadata_and_the_rosbag2_starting_time(bags):
    zero, epoch = (BagReader(path) for path in bags)
    assert zero.metadata()['start_time_s'] == '0'
    assert epoch.metadata()['start_time_s'] == str(DEFAULT_START_TIME_S) == '1735689600'
    info = yaml.safe_load(epoch.metadata_records()['rosbag2']['serialized_metadata'])
    first_ns = info['starting_time']['nanoseconds_since_epoch']
    assert first_ns == DEFAULT_START_TIME_S * 10 ** 9        # the truth's first sample, t = 0
    # the same messages, each stamp (and log time) moved by the start time in integer ns
    shift = DEFAULT_START_TIME_S * 10 ** 9
    pairs = zip(zero.messages(raw=False), epoch.messages(raw=False))
    for (topic_a, log_a, a), (topic_b, log_b, b) in pairs:
        assert topic_a == topic_b and log_b - log_a == shift
        assert (b.header.stamp.sec - a.header.stamp.sec == DEFAULT_START_TIME_S
                and b.header.stamp.nanosec == a.header.stamp.nanosec)


def test_the_direct_replay_does_not_care_when_the_run_was(bags):
    settings = load_settings()
    zero, epoch = (run_direct(path, settings, smooth=False) for path in bags)
    assert len(zero.estimates) == len(epoch.estimates) > 500
    t_zero = np.array([e.t for e in zero.estimates])
    t_epoch = np.array([e.t for e in epoch.estimates])
    # stamps as floats of seconds since the epoch resolve 2^-22 s: the same instants
    assert np.abs(t_epoch - DEFAULT_START_TIME_S - t_zero).max() < 3e-7
    x = np.array([[e.state[0], e.alpha, e.coefficients[2]] for e in zero.estimates])
    y = np.array([[e.state[0], e.alpha, e.coefficients[2]] for e in epoch.estimates])
    assert np.abs(x - y).max() < 1e-4
    assert report.summary(zero)['x_rmse_filter'] == pytest.approx(
        report.summary(epoch)['x_rmse_filter'], abs=1e-5)


@pytest.mark.ros
def test_the_nodes_outputs_carry_the_imu_stamp_exactly(bags, tmp_path):
    bag = bags[1]
    out = tmp_path / 'outputs.mcap'
    replay_through_node(bag, out, load_settings(), smooth=False, progress=False)
    imu = [(m.header.stamp.sec, m.header.stamp.nanosec)
           for _, _, m in BagReader(bag).messages(['imu'])]
    reader = BagReader(out)
    # the outputs count time from the run's start, as the input bag does
    start_ns = DEFAULT_START_TIME_S * 10 ** 9
    assert reader.start_time_ns() == BagReader(bag).start_time_ns() == start_ns
    for topic in OUTPUT_TOPICS:
        if not topic.startswith('aero/'):
            continue
        stamps = [(m.header.stamp.sec, m.header.stamp.nanosec)
                  for _, _, m in reader.messages([topic])]
        assert len(stamps) > 500 and set(stamps) <= set(imu), topic
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), topic


def test_a_start_time_a_stamp_cannot_hold_is_one_line(tmp_path, capsys):
    for value in ('-1', str(2 ** 31 - 2)):       # (not an integer: argparse's usage and error)
        status = cli.main(['synth', PRESET, '--duration', '1', '--start-time', value,
                           '--out', str(tmp_path / 'x.mcap')])
        err = [line for line in capsys.readouterr().err.splitlines() if line.strip()
               and '%' not in line]
        assert status == 2 and len(err) == 1, err
        assert 'start time: must be whole seconds since the Unix epoch' in err[0], err
        assert not list(tmp_path.iterdir())


def test_a_bags_start_is_its_metadata_else_its_first_log_time(bags, tmp_path):
    zero, epoch = (BagReader(path) for path in bags)
    assert zero.start_time_ns() == 0 and epoch.start_time_ns() == DEFAULT_START_TIME_S * 10 ** 9
    # a recording without the metadata (ros2 bag record's): its earliest log time
    messages = list(epoch.messages(['imu', 'air_data'], raw=False))
    plain = tmp_path / 'recorded.mcap'
    with BagWriter(plain, {}, chunk_size=16_384) as writer:
        for topic, time_ns, msg in messages:
            writer.write(topic, msg, time_ns)
    first_ns = messages[0][1]
    assert first_ns > DEFAULT_START_TIME_S * 10 ** 9
    assert BagReader(plain).start_time_ns() == first_ns
    # read front to back (no summary: what a killed recorder leaves), the same start
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(plain.read_bytes()[:plain.stat().st_size // 2])
    salvaged = BagReader(cut, salvage=True)
    assert salvaged.damage and salvaged.start_time_ns() == first_ns


def test_seconds_since_the_start_carry_only_the_float_stamps_own_rounding():
    rng = np.random.default_rng(5)
    start_ns = DEFAULT_START_TIME_S * 10 ** 9 + 5_093_504          # a start with a fraction
    offsets_ns = np.sort(rng.integers(0, 3600 * 10 ** 9, 20_000))
    stamps_ns = start_ns + offsets_ns
    t = np.array([sec + nanosec * 1e-9 for sec, nanosec in
                  (divmod(int(ns), 10 ** 9) for ns in stamps_ns)])   # as inputs are read
    exact = offsets_ns / 1e9
    since = seconds_since_start(t, start_ns)
    # within half a float spacing of the stamp (its own rounding), and that floor is there
    assert np.all(np.abs(since - exact) <= np.spacing(t) / 2 + 1e-12)
    assert np.abs(since - exact).max() > 5e-8
    assert seconds_since_start(float(t[0]), start_ns) == since[0]
    assert np.array_equal(nanoseconds_to_seconds_since_start(stamps_ns, start_ns), exact)
