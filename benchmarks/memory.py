"""
Replay with smoothing of a long recorded-style flight: peak memory and throughput against 15 s.

Method. ``aerostate synth pitch_up_60 --recorded --seed 4101 --duration 15``
writes a 15-s recorded-style bag (absolute topics, the IMU in ``imu_link``
with a lever arm and a rotation, static pressure and temperature instead of
a dynamic-pressure topic, receive-time log times). :func:`tile_bag` makes the
long bag from it by concatenation: N copies, each shifted in time by the
bag's span plus one IMU period (log and publish times, and the header stamp
inside each message's CDR bytes), so N × 15 s of flight at the bag's rates,
each copy's sensor noise the same. Each bag is replayed as
``aerostate replay --direct`` replays it (``run_direct(bounded=True)``, CSV,
summary) in a child process of its own: its peak resident memory
(``os.wait4``'s ``ru_maxrss``) and its throughput, bag seconds per CPU
second of the replay itself (read, filter, smoother, CSV, summary; the
interpreter's start-up and imports are outside), and per wall second beside
it. The 15-s bag is replayed :data:`SHORT_REPEATS` times before and as
many after the long one; the figure is the CPU throughput on the long bag
over the median of those on the 15-s bag (target 0.9). CPU time, because
the long replay runs for minutes and the short ones for seconds: on a
shared machine the wall clock's speed changes within that time, the work a
replay does per flight second much less (a process beside it still costs
some through the shared caches: the median sets aside a short run it
slowed). The wall-clock ratio and the long replay's peak RSS (target
500 MB) are printed beside it. ``python -m benchmarks.memory --minutes
M`` sets the long bag's length (60 for the hour; ``make bench`` runs 5
minutes, ``--quick`` half a minute).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import statistics
import struct
import subprocess
import sys
import tempfile
import time

from benchmarks.registry import benchmark, machine_description

TARGET_RATIO = 0.9
TARGET_RSS_MB = 500.0
SEED = 4101                     # not a seed of the bundled bags or of any tuning
PRESET = 'pitch_up_60'
SHORT_S = 15.0
SHORT_REPEATS = 3             # 15-s replays before and after the long one
REPO = Path(__file__).resolve().parent.parent


def _shift_stamp(data: bytes, shift_ns: int) -> bytes:
    """Return CDR bytes of a message that starts with a std_msgs/Header, its stamp shifted."""
    little = data[1] == 1           # encapsulation: 0x0001 CDR_LE, 0x0000 CDR_BE
    fmt = '<iI' if little else '>iI'
    sec, nanosec = struct.unpack_from(fmt, data, 4)
    total = sec * 1_000_000_000 + nanosec + shift_ns
    return data[:4] + struct.pack(fmt, total // 1_000_000_000, total % 1_000_000_000) + data[12:]


def tile_bag(source, out, copies: int) -> float:
    """
    Write ``copies`` time-shifted copies of the bag ``source`` one after the other to ``out``.

    Every message must carry a header stamp within 1 s of its log time (sensor topics);
    returns the span of ``out`` in seconds.
    """
    from mcap.reader import make_reader
    from mcap.writer import Writer
    with open(source, 'rb') as handle:
        messages = [(schema, channel, message)
                    for schema, channel, message in make_reader(handle).iter_messages()]
    first = min(m.log_time for _, _, m in messages)
    last = max(m.log_time for _, _, m in messages)
    imu = sorted(m.log_time for _, c, m in messages if c.topic.endswith('imu'))
    period = (imu[-1] - imu[0]) // max(len(imu) - 1, 1)
    span = last - first + period
    for _, channel, message in messages:
        sec, nanosec = struct.unpack_from('<iI' if message.data[1] == 1 else '>iI',
                                          message.data, 4)
        if abs(sec * 1_000_000_000 + nanosec - message.log_time) > 1_000_000_000:
            raise ValueError(f'{source}: {channel.topic} has no header stamp near its log time')
    with open(out, 'wb') as handle:
        writer = Writer(handle)
        writer.start(profile='ros2', library='benchmarks.memory')
        schemas, channels = {}, {}
        for schema, channel, _ in messages:
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                            schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id],
                    dict(channel.metadata))
        for k in range(copies):
            shift = k * span
            for _, channel, message in messages:
                writer.add_message(channels[channel.id], message.log_time + shift,
                                   _shift_stamp(message.data, shift),
                                   message.publish_time + shift)
        writer.finish()
    return copies * span / 1e9


def write_params(path) -> None:
    """Write the parameter file of the recorded layout's IMU mounting."""
    from aerostate_ros.estimation.settings import NODE_NAME
    from aerostate_ros.sim.recorded import RECORDED_LAYOUT
    import yaml
    values = {'imu_frame_id': RECORDED_LAYOUT.imu_frame,
              'imu_rotation_rpy_deg': list(RECORDED_LAYOUT.imu_rotation_rpy_frd_deg),
              'imu_lever_arm_m': [float(v) for v in RECORDED_LAYOUT.imu_position_frd]}
    Path(path).write_text(yaml.safe_dump({NODE_NAME: {'ros__parameters': values}}),
                          encoding='utf-8')


def replay_child(bag, params, csv) -> dict:
    """Replay ``bag`` as ``aerostate replay --direct`` does; its wall time and bag span."""
    from aerostate_ros.estimation.settings import load_parameters
    from aerostate_ros.replay import report
    from aerostate_ros.replay.direct import load_estimator_model, run_direct
    settings, _ = load_parameters(params)
    model = load_estimator_model(settings)
    start, start_cpu = time.perf_counter(), time.process_time()
    result = run_direct(bag, settings, model, bounded=True)
    report.write_csv(csv, result)
    figures = report.summary(result)
    return {'seconds': time.perf_counter() - start, 'cpu_seconds': time.process_time() - start_cpu,
            'duration_s': result.duration_s, 'estimates': figures['estimates']}


def measure_replay(bag, params, folder) -> dict:
    """Replay ``bag`` in a child process; its figures and peak RSS (MB)."""
    child = subprocess.Popen(
        [sys.executable, '-m', 'benchmarks.memory', '--child', str(bag), str(params),
         str(Path(folder) / (Path(bag).stem + '.csv'))],
        cwd=REPO, stdout=subprocess.PIPE)
    output = child.stdout.read()
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise RuntimeError(f'replay of {bag} failed (exit status {child.returncode})')
    figures = json.loads(output.decode().strip().splitlines()[-1])
    figures['peak_rss_mb'] = usage.ru_maxrss / 1024.0       # kB on Linux
    figures['throughput'] = figures['duration_s'] / figures['seconds']
    figures['cpu_throughput'] = figures['duration_s'] / figures['cpu_seconds']
    return figures


def measure(minutes: float) -> dict:
    """Make the 15-s and the long bag, replay both; their figures and the throughput ratio."""
    from aerostate_ros.cli import main as aerostate
    with tempfile.TemporaryDirectory(prefix='aerostate-memory-') as folder:
        short = Path(folder) / 'short.mcap'
        params = Path(folder) / 'recorded.yaml'
        if aerostate(['synth', PRESET, '--recorded', '--seed', str(SEED), '--duration',
                      str(SHORT_S), '--out', str(short)]) != 0:
            raise RuntimeError('synth failed')
        write_params(params)
        long = Path(folder) / 'long.mcap'
        copies = max(1, round(minutes * 60.0 / SHORT_S))
        span = tile_bag(short, long, copies)
        before = [measure_replay(short, params, folder) for _ in range(SHORT_REPEATS)]
        figures = {'long': measure_replay(long, params, folder), 'long_span_s': span}
        after = [measure_replay(short, params, folder) for _ in range(SHORT_REPEATS)]
    figures['short_runs'] = before + after
    for kind in ('throughput', 'cpu_throughput'):
        reference = statistics.median(run[kind] for run in figures['short_runs'])
        figures[f'{kind}_ratio'] = figures['long'][kind] / reference
    figures['ratio'] = figures['cpu_throughput_ratio']
    return figures


def _print(figures) -> None:
    runs = [('short', run) for run in figures['short_runs']]
    runs.insert(len(runs) // 2, ('long', figures['long']))
    for name, f in runs:
        print(f"memory_long_replay: {name}: {f['duration_s']:.0f} s of flight, "
              f"{f['estimates']} estimates, {f['seconds']:.1f} s wall, "
              f"{f['cpu_seconds']:.1f} s CPU, "
              f"{f['throughput']:.2f} x real time, {f['cpu_throughput']:.2f} x per CPU second, "
              f"peak RSS {f['peak_rss_mb']:.0f} MB")
    print(f"memory_long_replay: throughput ratio {figures['ratio']:.3f} per CPU second "
          f"(target {TARGET_RATIO}; {figures['throughput_ratio']:.3f} on the wall clock), "
          f"long replay peak RSS {figures['long']['peak_rss_mb']:.0f} MB "
          f'(target {TARGET_RSS_MB:.0f} MB)')


@benchmark('memory_long_replay', unit='x', target=TARGET_RATIO)
def memory_long_replay(runner):
    """Replay with smoothing: throughput on a 5-minute bag / on a 15-s bag (peak RSS printed)."""
    figures = measure(0.5 if runner.quick else 5.0)
    _print(figures)
    return figures['ratio']


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='python -m benchmarks.memory', description=__doc__)
    parser.add_argument('--minutes', type=float, default=60.0,
                        help='length of the long bag (default 60)')
    parser.add_argument('--child', nargs=3, metavar=('BAG', 'PARAMS', 'CSV'),
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(replay_child(*args.child)))
        return 0
    for line in machine_description():
        print(line)
    _print(measure(args.minutes))
    return 0


if __name__ == '__main__':
    sys.exit(main())
