"""
Speed-up of a replay campaign from one Dask worker to two.

``campaign_two_workers`` replays the bundled flight bags (every bag in
``bags/`` that is not a wind-tunnel run, eight at least: the list is
repeated if fewer) with the estimator core on an in-process local cluster of
one worker process, then of two, alternating ``--repeats`` times in one run
so that the machine's load moves both alike. The figure is the median wall
time with one worker over the median with two; the target is 1.7 (2 is the
most two cores can give). Cluster start-up is outside the timed part; the
per-bag work (read the bag, filter, smoother, summary) is inside.
``python -m benchmarks.campaign`` prints every run.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import time

from aerostate_ros.bag import BagReader
from aerostate_ros.replay.campaign import Engine, replay_figures
from benchmarks.registry import benchmark, machine_description

TARGET_SPEEDUP = 1.7
MIN_BAGS = 8
REPO = Path(__file__).resolve().parent.parent


def flight_bags() -> list:
    """Return the bundled flight bags (no wind-tunnel run), at least eight (repeated)."""
    bags = []
    for path in sorted((REPO / 'bags').glob('*.mcap')):
        with BagReader(path) as reader:
            if reader.metadata().get('kind') != 'tunnel':
                bags.append(str(path))
    if not bags:
        raise FileNotFoundError('no flight bag in bags/')
    while len(bags) < MIN_BAGS:
        bags = bags + bags
    return bags


def timed_campaign(engine: Engine, bags) -> float:
    """Return the wall time of one campaign over ``bags`` on ``engine``; every bag must pass."""
    start = time.perf_counter()
    outcomes = engine.run_all(replay_figures, bags)
    elapsed = time.perf_counter() - start
    failed = [o for o in outcomes if o.error]
    if failed:
        raise RuntimeError(f'{failed[0].bag}: {failed[0].error}')
    return elapsed


def measure(repeats: int, bags=None) -> dict:
    """Return the wall times of ``repeats`` alternating campaigns on one and two workers."""
    bags = flight_bags() if bags is None else bags
    times = {1: [], 2: []}
    with Engine(workers=1) as one, Engine(workers=2) as two:
        timed_campaign(one, bags[:2])           # warm-up: imports in the workers
        timed_campaign(two, bags[:2])
        for _ in range(repeats):
            times[1].append(timed_campaign(one, bags))
            times[2].append(timed_campaign(two, bags))
    return {'bags': len(bags), 'times': times,
            'speedup': statistics.median(times[1]) / statistics.median(times[2])}


@benchmark('campaign_two_workers', unit='x', target=TARGET_SPEEDUP)
def campaign_two_workers(runner):
    """Replay campaign over the bundled flight bags: 1-worker time / 2-worker time."""
    bags = flight_bags()
    if runner.quick:
        bags = bags[:4]
    result = measure(1 if runner.quick else min(runner.repeats, 3), bags)
    print(f"campaign_two_workers: {result['bags']} bags, one worker "
          f"{statistics.median(result['times'][1]):.1f} s, two workers "
          f"{statistics.median(result['times'][2]):.1f} s (medians)")
    return result['speedup']


def main(argv=None) -> int:
    """Print the campaign's wall times on one and two workers and their ratio."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args(argv)
    for line in machine_description():
        print(line)
    result = measure(args.repeats)
    for workers, times in result['times'].items():
        print(f"{workers} worker(s), {result['bags']} bags: "
              + ', '.join(f'{t:.1f} s' for t in times))
    print(f"speed-up two workers / one: {result['speedup']:.2f} (target {TARGET_SPEEDUP})")
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
