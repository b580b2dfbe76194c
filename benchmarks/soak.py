"""
Soak benchmarks: hours of data through the core, minutes through the node (``--long``).

``python -m benchmarks --long --only soak_core_memory --only soak_core_drift``
(and ``soak_node_memory``, ``soak_node_drift``); they are left out of a plain
``make bench``, which they would stretch by more than an hour.

Data: the longest bundled flight bag (``roll_oscillation_35``, 44 s: 200 Hz
IMU, 100 Hz air data and dynamic pressure, 50 Hz controls) played again and
again with its stamps shifted on, one second of silence between two loops
(so each loop starts after an outage of every input, which the estimator
bridges: stale air data, the data resuming on a new time line). The flight
state jumps at each loop start as well; the estimator treats that as it
treats any sudden shift (gates, then accepts it), which is part of what a
long run has to survive.

* core (``soak_core_*``): one hour of bag time through the
  :class:`~aerostate_ros.estimation.validation.InputPipeline` (validation,
  reorder window, estimator) in this process, as fast as it goes; the
  latency is the time of one IMU record's push (the record in, its estimate
  out), as this thread's CPU time (the figure: what the code costs, whatever
  else the shared machine runs) and as wall time (printed).
* node (``soak_node_*``): ten minutes at real time through the estimator
  node in its own process (``main()``), published from this one; the latency
  is from an IMU message's publication here to the node's publication of
  the matching ``aero/coefficients`` (its DDS source timestamp, recorded by
  :func:`benchmarks.node.latency_probe` in a third process).

Figures, each over minutes of bag time: resident memory growth (the
process's VmRSS at the end minus at the end of the first minute, when the
caches have filled; target 20 MB) and latency drift (p99 of the last
minute over p99 of the first; 1 is no drift, the target is 1.2: the shared
machine moves single minutes' p99 by that much). Both soaks print their
per-minute RSS and p99; the node soak also the node process's CPU time per
IMU message each minute (/proc: user + system), which the machine's load
moves much less than the wall-clock latency.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache
import os
from pathlib import Path
import time

from benchmarks.registry import benchmark
import numpy as np

BAG = Path(__file__).resolve().parent.parent / 'bags' / 'roll_oscillation_35.mcap'
LOOP_GAP_S = 1.0
CORE_SECONDS = {'full': 3600.0, 'quick': 180.0}
NODE_SECONDS = {'full': 600.0, 'quick': 120.0}
MEMORY_TARGET_MB = 20.0
DRIFT_TARGET = 1.2


def resident_mb(pid: int | str = 'self') -> float:
    """Return the VmRSS of a process (Linux /proc), MB."""
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise OSError(f'no VmRSS for process {pid}')


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc/<pid>/stat), s."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _loop_length(stamps) -> float:
    return max(stamps) - min(stamps) + LOOP_GAP_S


def looped(items, stamps, loop_s: float, minutes: int, end_of_minute):
    """
    Yield (minute, stamp, item) of ``items`` played in a loop for ``minutes`` minutes of stamps.

    ``stamps`` are the items' own; each loop is shifted ``loop_s`` on from the one before.
    ``end_of_minute()`` runs as each minute of stamps ends, before the item that starts the
    next.
    """
    if minutes < 1:
        return
    t0 = stamps[0]
    done, shift = 0, 0.0
    while True:
        for item, stamp in zip(items, stamps):
            t = stamp + shift
            if t - t0 >= 60.0 * (done + 1):         # a minute of stamps is over
                end_of_minute()
                done += 1
                if done == minutes:
                    return
            yield done, t, item
        shift += loop_s


def _minutes_report(name: str, columns: dict) -> str:
    rows = [f'  {name}: minute, ' + ', '.join(columns)]
    rows += [f'    {i + 1:3d} ' + ' '.join(f'{column[i]:9.3f}' for column in columns.values())
             for i in range(len(next(iter(columns.values()))))]
    return '\n'.join(rows)


def _figures(name: str, rss_mb: list, p99_ms: list, extra: dict) -> dict:
    """Memory growth (end − end of the first minute) and p99 drift (last / first minute)."""
    figures = {'memory_mb': rss_mb[-1] - rss_mb[0], 'drift': p99_ms[-1] / p99_ms[0]}
    print(_minutes_report(name, {'RSS MB': rss_mb, 'p99 ms': p99_ms, **extra}))
    print(f'  {name}: RSS {rss_mb[0]:.1f} MB after the first minute, {rss_mb[-1]:.1f} MB at the '
          f"end ({figures['memory_mb']:+.1f} MB); p99 first minute {p99_ms[0]:.3f} ms, last "
          f"{p99_ms[-1]:.3f} ms (x{figures['drift']:.2f}); median over all minutes "
          f'{np.median(p99_ms):.3f} ms')
    return figures


@lru_cache(maxsize=None)
def core_soak(quick: bool) -> dict:
    """Push CORE_SECONDS of looped bag time through the core pipeline; per-minute figures."""
    from aerostate_ros import records
    from aerostate_ros.estimation import EstimatorSettings, FlowStateEstimator
    from aerostate_ros.replay.direct import load_estimator_model, read_bag
    from aerostate_ros.estimation.validation import InputPipeline

    settings = EstimatorSettings.default()
    pipeline = InputPipeline(FlowStateEstimator(load_estimator_model(settings), settings),
                             settings)
    base, _ = read_bag(BAG)
    loop_s = _loop_length([r.t for r in base])
    total_s = CORE_SECONDS['quick' if quick else 'full']
    push, clock, cpu_clock = pipeline.push, time.perf_counter, time.thread_time
    rss, p99, wall_p99, minute_latency, minute_wall = [], [], [], [], []

    def end_of_minute():
        rss.append(resident_mb())
        p99.append(float(np.percentile(minute_latency, 99)) * 1e3)
        wall_p99.append(float(np.percentile(minute_wall, 99)) * 1e3)
        minute_latency.clear()
        minute_wall.clear()

    estimates = 0
    start = clock()
    for _, t, record in looped(base, [r.t for r in base], loop_s, int(total_s // 60.0),
                               end_of_minute):
        record = dataclasses.replace(record, t=t)
        if type(record) is records.ImuSample:
            begin, begin_cpu = clock(), cpu_clock()
            out = push(record)
            minute_latency.append(cpu_clock() - begin_cpu)
            minute_wall.append(clock() - begin)
            estimates += len(out)
        else:
            push(record)
    elapsed = clock() - start
    print(f'  soak core: {len(rss)} minutes of {BAG.stem} looped ({loop_s:.1f} s a loop), '
          f'{estimates} estimates in {elapsed:.0f} s wall ({60.0 * len(rss) / elapsed:.1f}x '
          f'real time); rejected {pipeline.validator.counts()}; new time lines '
          f'{pipeline.validator.new_timelines}; divergences '
          f'{pipeline.estimator.health.divergences}')
    print(f'  soak core: wall-clock p99 first minute {wall_p99[0]:.3f} ms, last '
          f'{wall_p99[-1]:.3f} ms (x{wall_p99[-1] / wall_p99[0]:.2f}); the figures below are '
          f'CPU time')
    return _figures('soak core', rss, p99, {'wall p99 ms': wall_p99})


@benchmark('soak_core_memory', unit='MB', target=MEMORY_TARGET_MB, lower_is_better=True,
           long=True)
def soak_core_memory(runner) -> float:
    """Core pipeline, 1 h of 200 Hz data (bag looped): resident memory growth."""
    return core_soak(runner.quick)['memory_mb']


@benchmark('soak_core_drift', unit='ratio', target=DRIFT_TARGET, lower_is_better=True,
           long=True)
def soak_core_drift(runner) -> float:
    """Core pipeline, 1 h of 200 Hz data: p99 IMU-step latency, last minute / first minute."""
    return core_soak(runner.quick)['drift']


@lru_cache(maxsize=None)
def node_soak(quick: bool) -> dict:
    """NODE_SECONDS of looped bag data at real time through the node in its own process."""
    import json

    from aerostate_ros import records
    from aerostate_ros.wire.messages import stamp_to_seconds
    from benchmarks.node import _input_messages, node_with_probe

    messages = _input_messages(BAG)
    stamps = [stamp_to_seconds(m.header.stamp) for _, m in messages]
    loop_s = _loop_length(stamps)
    total_s = NODE_SECONDS['quick' if quick else 'full']
    with node_with_probe(dict(messages), ['--log-level', 'error'],
                         'aerostate_soak_bench') as (node_proc, probe_proc, pubs):
        published = []                      # (minute, stamp repr, publication ns)
        minutes = int(total_s // 60.0)
        rss = []                            # the node's, at the end of each minute
        cpu = [cpu_seconds(node_proc.pid)]  # the node's CPU time, at each minute's start

        def end_of_minute():
            rss.append(resident_mb(node_proc.pid))
            cpu.append(cpu_seconds(node_proc.pid))

        t0 = stamps[0]
        start = time.perf_counter()
        for minute, t, (topic, msg) in looped(messages, stamps, loop_s, minutes, end_of_minute):
            due = start + t - t0
            if (wait := due - time.perf_counter()) > 0.0:
                time.sleep(wait)
            ns = int(round(t * 1e9))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            if topic == records.TOPIC_IMU:
                published.append((minute, repr(stamp_to_seconds(msg.header.stamp)),
                                  time.time_ns()))
            pubs[topic].publish(msg)
        time.sleep(1.0)
        output_ns = json.loads(probe_proc.communicate(timeout=60)[0])
    latency = [[] for _ in range(minutes)]
    for m, stamp, ns in published:
        if stamp in output_ns:
            latency[m].append((output_ns[stamp] - ns) * 1e-9)
    matched = sum(len(v) for v in latency)
    p99 = [float(np.percentile(v, 99)) * 1e3 for v in latency]
    imu_per_minute = np.bincount([m for m, _, _ in published], minlength=minutes)[:minutes]
    cpu_per_imu_ms = list(np.diff(cpu) / imu_per_minute * 1e3)
    print(f'  soak node: {minutes} minutes of {BAG.stem} looped at real time; {matched} of '
          f'{len(published)} IMU messages with their aero/coefficients; node CPU per IMU '
          f'message (all its inputs and outputs) first minute {cpu_per_imu_ms[0]:.3f} ms, '
          f'last {cpu_per_imu_ms[-1]:.3f} ms')
    return _figures('soak node', rss, p99, {'node CPU ms/IMU': cpu_per_imu_ms})


@benchmark('soak_node_memory', unit='MB', target=MEMORY_TARGET_MB, lower_is_better=True,
           long=True)
def soak_node_memory(runner) -> float:
    """Estimator node (own process), 10 min of 200 Hz data at real time: RSS growth."""
    return node_soak(runner.quick)['memory_mb']


@benchmark('soak_node_drift', unit='ratio', target=DRIFT_TARGET, lower_is_better=True,
           long=True)
def soak_node_drift(runner) -> float:
    """Estimator node, 10 min at real time: p99 IMU-in to coefficients-out, last / first min."""
    return node_soak(runner.quick)['drift']
