"""
Per-bag work of a flight-test campaign spread over Dask distributed.

A campaign is a list of bags (paths, folders of ``*.mcap``, or glob
patterns, expanded by :func:`expand_bags`) and one task applied to each
(:func:`replay_figures`: the estimator over one bag, its summary figures).
:class:`Engine` runs the tasks on a Dask ``distributed`` cluster: an
in-process :class:`distributed.LocalCluster` with one single-threaded worker
process per core by default, or an existing scheduler given by its address
(``dask scheduler`` and ``dask worker`` started elsewhere). A task that
fails is one :class:`BagOutcome` with its error; it does not stop the
others. Outcomes come back in the order of the bags, whatever order the
workers finish in, so a campaign's results do not depend on the number of
workers or on the scheduler.
"""

from __future__ import annotations

from dataclasses import dataclass
import glob
import logging
import math
import os
from pathlib import Path
import time
import uuid

from aerostate_ros.errors import AerostateError


@dataclass
class BagOutcome:
    """
    The result of one bag's task.

    ``figures`` is what the task returned (for a replay its dict of figures;
    None if it failed), ``error`` the one-line reason it failed (None if it
    did not), ``seconds`` the task's wall time in its worker.
    """

    bag: str
    figures: dict | None
    error: str | None
    seconds: float


def is_pattern_or_folder(spec: str) -> bool:
    """Whether a bag argument names a folder or a glob pattern (a campaign of its own)."""
    return any(c in spec for c in '*?[') or Path(spec).is_dir()


def expand_bags(specs) -> list:
    """
    Expand bag paths, folders and glob patterns into a sorted-per-spec list of bags.

    A folder gives its ``*.mcap`` files (not recursively), a pattern with
    ``*``, ``?`` or ``[`` its matches; a spec that names nothing, or a
    folder without a bag, is an :class:`AerostateError` naming it. A bag
    named twice is kept once, at its first place.
    """
    bags, seen = [], set()
    for spec in specs:
        path = Path(spec)
        if any(c in spec for c in '*?[') and not path.exists():
            found = sorted(Path(p) for p in glob.glob(spec))
            if not found:
                raise AerostateError(f'{spec}: no file matches this pattern')
        elif path.is_dir():
            found = sorted(path.glob('*.mcap'))
            if not found:
                raise AerostateError(f'{spec}: folder holds no .mcap bag')
        elif path.exists():
            found = [path]
        else:
            raise AerostateError(f'{spec}: no such file or folder')
        for bag in found:
            key = os.path.realpath(bag)
            if key not in seen:
                seen.add(key)
                bags.append(str(bag))
    return bags


def _run_one(task, bag, arguments) -> BagOutcome:
    """Run ``task(bag, **arguments)`` in a worker; an error becomes the outcome's reason."""
    start = time.perf_counter()
    try:
        figures = task(bag, **arguments)
        error = None
    except AerostateError as exc:
        figures, error = None, str(exc)
    except Exception as exc:  # noqa: B902 -- one bag's failure must not stop the campaign
        figures, error = None, f'{type(exc).__name__}: {exc}'
    return BagOutcome(bag=bag, figures=figures, error=error,
                      seconds=time.perf_counter() - start)


class Engine:
    """
    A Dask distributed client for a campaign, as a context manager.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); without
        it an in-process local cluster is started and closed with the engine.
    workers : int, optional
        Worker processes of the local cluster (default: one per core); not
        allowed with ``scheduler``.

    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None):
        if scheduler is not None and workers is not None:
            raise AerostateError('--workers: sets the local cluster; a --scheduler has '
                                 'its own workers')
        if workers is not None and workers < 1:
            raise AerostateError(f'--workers: must be at least 1, got {workers}')
        self.scheduler = scheduler
        self.workers = workers if workers is not None else (os.cpu_count() or 1)
        self._client = None
        self._cluster = None

    def __enter__(self):
        import dask
        from distributed import Client, LocalCluster
        # The campaign's workers run Python code that holds the GIL: one process per core,
        # one thread each. The scheduler's HTTP server takes a free port (':0'; None would
        # mean 8787 and a warning when another cluster has it); distributed's own log lines
        # stay quiet: what fails in a task reaches its bag's row, and a worker's heartbeat
        # racing the shutdown is no failure.
        dask.config.set({'distributed.worker.daemon': False,
                         'distributed.scheduler.work-stealing': True,
                         'logging.distributed': 'error'})
        try:
            if self.scheduler is None:
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                             processes=True, dashboard_address=':0',
                                             silence_logs=logging.CRITICAL)
                self._client = Client(self._cluster)
            else:
                self._client = Client(self.scheduler, timeout=30)
        except OSError as exc:
            self.__exit__(None, None, None)
            where = self.scheduler or 'a local cluster'
            raise AerostateError(f'cannot start or reach {where}: {exc}') from None
        return self

    def __exit__(self, *exc_info):
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None

    @property
    def description(self) -> str:
        """Where the work runs, for a progress line."""
        if self.scheduler is not None:
            return f'scheduler {self.scheduler}'
        return f'local cluster, {self.workers} worker process(es)'

    def run_all(self, task, bags, arguments=None, progress=None, per_bag=None) -> list:
        """
        Run ``task(bag, **arguments)`` for every bag; outcomes in the order of ``bags``.

        ``per_bag``: bag → more keyword arguments for that bag's task.
        ``progress``, if given, is called with each :class:`BagOutcome` as it
        completes (in completion order).
        """
        from distributed import as_completed
        arguments = dict(arguments or {})
        per_bag = per_bag or {}
        # keys of this call only: a key of an earlier call whose result the scheduler still
        # holds would be answered with that result
        run = uuid.uuid4().hex
        futures = {self._client.submit(_run_one, task, bag, {**arguments, **per_bag.get(bag, {})},
                                       key=f'bag-{i}-{run}', pure=False): i
                   for i, bag in enumerate(bags)}
        outcomes = [None] * len(bags)
        for future in as_completed(futures):
            index = futures[future]
            try:
                outcome = future.result()
            except Exception as exc:  # noqa: B902 -- a lost worker fails one bag, not all
                outcome = BagOutcome(bag=bags[index], figures=None,
                                     error=f'{type(exc).__name__}: {exc}', seconds=math.nan)
            outcomes[index] = outcome
            if progress is not None:
                progress(outcome)
        return outcomes

    def map_shared(self, function, shared, items, progress=None) -> list:
        """
        Return ``[function(shared, item) for item in items]``, each call on a worker.

        ``shared`` goes to every worker once (Dask's scatter), not with every
        call. Results in the order of ``items``; a call that raises raises
        here. ``progress()``, if given, is called as each call completes.
        """
        from distributed import as_completed
        client = self._client
        sent = client.scatter(shared, broadcast=True, hash=False)
        futures = [client.submit(function, sent, item, pure=False) for item in items]
        if progress is not None:
            for _ in as_completed(futures):
                progress()
        return client.gather(futures)


def _scalar_figures(figures: dict, prefix: str = '') -> dict:
    """
    Reduce a summary to scalars, one column each.

    A dict of counts only (integers, e.g. rejections per reason; empty: 0)
    becomes its total; any other dict (figures per measurement: mean NIS, RMS, shares) is
    flattened to ``name.key`` columns, since a sum of unlike figures means
    nothing. Numbers, text and None are kept; sequences are left out.
    """
    out = {}
    for name, value in figures.items():
        column = f'{prefix}{name}'
        if isinstance(value, dict):
            leaves = list(_leaves(value))
            if all(isinstance(v, int) and not isinstance(v, bool) for v in leaves):
                out[column] = sum(leaves)
            else:
                out.update(_scalar_figures(value, prefix=f'{column}.'))
        elif isinstance(value, (int, float)) or value is None or isinstance(value, str):
            out[column] = value
    return out


def _leaves(value):
    for item in value.values():
        if isinstance(item, dict):
            yield from _leaves(item)
        else:
            yield item


def replay_figures(bag, config=None, csv_path=None) -> dict:
    """
    Run the estimator core over one bag; the replay summary's figures as scalars.

    ``config``: the estimator parameter file (the packaged one if None),
    read with the bag's ``sensor_spec`` as ``aerostate replay BAG`` reads it
    (what the bag says otherwise, and what a tunnel run is not: the figures'
    ``note``, one line of what ``aerostate replay BAG`` prints); ``csv_path``: the
    file to write the bag's estimate CSV to (none written if None); the
    campaign gives the temporary of its output (:func:`campaign_csv_paths`),
    which it commits with its other outputs.
    """
    from aerostate_ros.commands.instruments import bag_settings, require_density
    from aerostate_ros.replay import report
    from aerostate_ros.replay.direct import run_direct
    settings, note = bag_settings(bag, config)      # as `aerostate replay BAG` reads them
    require_density(bag, settings, (), config)
    result = run_direct(bag, settings, bounded=True)
    if csv_path is not None:
        report.write_csv(csv_path, result)
    figures = _scalar_figures(report.summary(result))
    figures['model'] = result.model.name
    notes = [line for line in (note, report.tunnel_note(bag, result)) if line]
    if notes:
        figures['note'] = '; '.join(notes)        # one line: one CSV cell
    return figures


def campaign_csv_paths(outputs, bags, csv_dir) -> dict:
    """
    Return bag → (its CSV ``csv_dir/<bag stem>.csv``, the temporary its worker writes).

    The CSVs are outputs of ``outputs`` (the command's
    :class:`~aerostate_ros.output_files.OutputSet`), committed together with
    the campaign table and plot; two bags of one stem are refused (one CSV
    would replace the other's), as is a CSV that is another output of the run.
    """
    stems, paths = {}, {}
    for bag in bags:
        target = Path(csv_dir) / f'{Path(bag).stem}.csv'
        other = stems.setdefault(target.name, bag)
        if other != bag:
            raise AerostateError(f'--csv-dir: {other} and {bag} would both write {target}')
        if outputs.has(target):
            raise AerostateError(f'--csv-dir: {target} is already another output of this run')
        paths[bag] = (target, outputs.add(target))
    return paths


TIMING_FIGURES = ('imu_steps_per_s', 'real_time_factor', 'seconds')


def campaign_columns(outcomes) -> list:
    """Column names of a campaign table: bag, status, error, then every figure seen."""
    names = []
    for outcome in outcomes:
        for name in outcome.figures or {}:
            if name not in names:
                names.append(name)
    return ['bag', 'status', 'error', 'seconds'] + names


def write_campaign_csv(path, outcomes, protect=()) -> None:
    """One row per bag: its status (ok / failed), its error, its figures (empty if failed)."""
    import csv
    from aerostate_ros.output_files import atomic_path
    names = campaign_columns(outcomes)
    with atomic_path(path, protect=protect) as temporary:
        with open(temporary, 'w', encoding='utf-8', newline='') as handle:
            writer = csv.writer(handle)
            writer.writerow(names)
            for outcome in outcomes:
                row = {'bag': outcome.bag, 'status': 'failed' if outcome.error else 'ok',
                       'error': outcome.error or '', 'seconds': f'{outcome.seconds:.3f}'}
                row.update({k: _cell(v) for k, v in (outcome.figures or {}).items()})
                writer.writerow([row.get(name, '') for name in names])


def _cell(value) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return 'nan' if math.isnan(value) else f'{value:.6g}'
    return str(value)


def plot_campaign(path, outcomes, protect=()) -> None:
    """
    Bar charts across the bags: x RMSE of filter, smoother and quasi-steady model.

    Bags without truth show the run's median x 1-sigma instead; failed bags
    are marked. Written atomically.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np
    from aerostate_ros.output_files import atomic_path
    labels = [Path(o.bag).stem for o in outcomes]
    series = (('x_rmse_filter', 'filter'), ('x_rmse_smoother', 'smoother'),
              ('x_rmse_quasi_steady', 'quasi-steady'), ('x_std_median', 'median x 1σ'))
    index = np.arange(len(outcomes))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(outcomes) + 2.0), 4.5))
    width = 0.8 / len(series)
    for k, (name, label) in enumerate(series):
        values = [float((o.figures or {}).get(name, math.nan) or math.nan) for o in outcomes]
        ax.bar(index + (k - 1.5) * width, values, width, label=label)
    for i, outcome in enumerate(outcomes):
        if outcome.error:
            ax.annotate('failed', (i, 0), ha='center', va='bottom', color='red', rotation=90)
    ax.set_xticks(index)
    ax.set_xticklabels(labels, rotation=30, ha='right')
    ax.set_yscale('log')
    ax.set_ylabel('x error / spread')
    ax.set_title(f'campaign: {len(outcomes)} bags, '
                 f'{sum(1 for o in outcomes if o.error)} failed')
    ax.legend(fontsize='small')
    fig.tight_layout()
    with atomic_path(path, protect=protect) as temporary:
        fig.savefig(temporary, format='png', dpi=110)
    plt.close(fig)


__all__ = ['BagOutcome', 'Engine', 'TIMING_FIGURES', 'campaign_columns', 'expand_bags',
           'campaign_csv_paths', 'is_pattern_or_folder', 'plot_campaign', 'replay_figures',
           'write_campaign_csv']
