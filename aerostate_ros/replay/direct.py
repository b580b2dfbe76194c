"""
Replay a bag through the estimator core, without ROS (``aerostate replay --direct``).

:func:`run_direct` reads the sensor topics of a bag, passes them in the
bag's order through the same
:class:`~aerostate_ros.estimation.validation.InputPipeline` the node uses
(validation, reorder window), runs the
:class:`~aerostate_ros.estimation.FlowStateEstimator` (with the run recorded
for the RTS smoother) and returns a :class:`ReplayResult`: the estimates,
the smoothed flow states, the bag's truth topics when it has them, health
and rejection counters and the estimator's wall time. With ``salvage`` a
truncated or corrupt bag is read up to the damage, and the result says
what the damage was. The CSV, summary and plot of a result are in
:mod:`aerostate_ros.replay.report`, shared with the replay through the
node.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import itertools
import math
import time

from aerostate_ros import inputs, records
from aerostate_ros.bag import BagReader, message_class, seconds_since_start
from aerostate_ros.bag.start_time import nanoseconds_to_seconds_since_start
from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation.aid_source import EstimatorHealth
from aerostate_ros.estimation.estimator import FlowStateEstimator
from aerostate_ros.estimation.settings import EstimatorSettings, resolve_config
from aerostate_ros.estimation.validation import InputPipeline, InputValidator
from aerostate_ros.model import load_model
from aerostate_ros.replay.table import EstimateTable
from aerostate_ros.wire.cdr import (
    air_data_from_cdr,
    coefficients_from_cdr,
    flow_state_from_cdr,
    header_stamp_ns,
)
import numpy as np

# The records the input rates are measured on before a replay (check_rates): 50 s of the
# bundled bags' inputs, held in memory at once.
RATE_PREFIX = 20_000
TRUTH_TOPICS = (records.TOPIC_TRUTH_AIR_DATA, records.TOPIC_TRUTH_FLOW_STATE,
                records.TOPIC_TRUTH_COEFFICIENTS)


@dataclass
class Truth:
    """
    The bag's truth topics, each on its own time base (s, rad, FRD).

    The times are seconds since ``start_time_ns`` (the bag's start, ns since the epoch), made
    from the integer header stamps: differences of them (α̇) are exact at any epoch.
    """

    start_time_ns: int
    air_t: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    airspeed: np.ndarray
    flow_t: np.ndarray
    flow_names: tuple
    flow: np.ndarray            # (N, n_states)
    coefficients_t: np.ndarray
    coefficients: np.ndarray    # (N, 6), COEFFICIENTS order

    def at(self, t) -> dict:
        """
        Return the truth linearly interpolated to stamps ``t`` (s since the epoch, as estimates').

        Keys: alpha, alpha_dot, beta, airspeed, one entry per flow state name, and ``coefficients``
        (len(t), 6).
        """
        t = seconds_since_start(t, self.start_time_ns)
        out = {
            'alpha': np.interp(t, self.air_t, self.alpha),
            'alpha_dot': np.interp(t, self.air_t, np.gradient(self.alpha, self.air_t)),
            'beta': np.interp(t, self.air_t, self.beta),
            'airspeed': np.interp(t, self.air_t, self.airspeed),
            'coefficients': np.column_stack([np.interp(t, self.coefficients_t, c)
                                             for c in self.coefficients.T]),
        }
        for i, name in enumerate(self.flow_names):
            out[name] = np.interp(t, self.flow_t, self.flow[:, i])
        return out


@dataclass
class NodeTraffic:
    """What went over ROS in a replay through the node."""

    messages_in: dict                   # input topic -> messages the player published
    messages_out: dict                  # output topic -> messages the recorder wrote
    dropped: dict                       # input topic -> {reason: count} the node did not use
    cpu_s: float                        # this process's CPU time over the replay


@dataclass
class ReplayResult:
    """
    What a replay produced; ``smoothed_*`` and ``truth`` are None when unavailable.

    ``estimates``: the :class:`~aerostate_ros.estimation.estimator.Estimate` list, None
    when only their ``table`` was kept (:meth:`estimate_table`).
    """

    bag: str
    model: object
    settings: EstimatorSettings
    estimates: list | None
    health: EstimatorHealth
    elapsed_s: float                    # wall time spent in the estimator
    records: int                        # input records fed to it
    duration_s: float                   # bag time covered by the inputs
    # the bag's start, ns since the epoch (BagReader.start_time_ns): what times count from
    start_time_ns: int
    truth: Truth | None = None
    smoothed_state: np.ndarray | None = None
    smoothed_std: np.ndarray | None = None
    dropped_by_reorder: int = 0
    node: NodeTraffic | None = None     # through the node only
    metadata: dict = field(default_factory=dict)    # the bag's 'aerostate' record (preset, ...)
    rejected: dict = field(default_factory=dict)    # input -> {reason: count}
    new_timelines: int = 0
    damage: str | None = None           # salvage: what stopped the read of a damaged bag
    # (EnvelopeCorrections, values, covariance) learned over the run (table_corrections: learn)
    table_corrections: tuple | None = None
    table: EstimateTable | None = None

    def seconds_since_start(self, t):
        """Return stamps ``t`` (s since the epoch) as seconds since the bag's start."""
        return seconds_since_start(t, self.start_time_ns)

    def estimate_table(self) -> EstimateTable:
        """Return the estimates as columns (:class:`~aerostate_ros.replay.table.EstimateTable`)."""
        if self.table is None:
            self.table = EstimateTable.of(self.estimates, self.settings.fused_coefficients)
        return self.table


_TRUTH_FROM_CDR = {
    records.TOPIC_TRUTH_AIR_DATA: air_data_from_cdr,
    records.TOPIC_TRUTH_FLOW_STATE: flow_state_from_cdr,
    records.TOPIC_TRUTH_COEFFICIENTS: coefficients_from_cdr,
}
_TRUTH_CLASSES = {name: message_class(records.TOPIC_TYPES[name]) for name in _TRUTH_FROM_CDR}


class BagStream:
    """
    A bag's input records in bag order, read as they are iterated; then its :attr:`truth`.

    The arguments are :func:`read_bag`'s; :attr:`truth` (Truth or None) is set when the
    iteration has ended.
    """

    def __init__(self, path, with_inputs: bool = True, validator: InputValidator | None = None,
                 reader: BagReader | None = None, remaps=()):
        self.path = path
        self.reader = BagReader(path) if reader is None else reader
        self.validator = (InputValidator(EstimatorSettings.default()) if validator is None
                          else validator)
        self.with_inputs = with_inputs
        self.remaps = remaps
        self.truth = None

    def __iter__(self):
        truth = {name: [] for name in _TRUTH_FROM_CDR}
        with self.reader as reader:
            truth_topics = {}
            for topic in reader.topics():
                name = inputs.resolve_name(topic)[1:]
                if name in _TRUTH_FROM_CDR:
                    truth_topics.setdefault(topic, name)
            has_truth = set(truth_topics.values()) == set(_TRUTH_FROM_CDR)
            others = {}
            if has_truth:
                reader.require({t: records.TOPIC_TYPES[n] for t, n in truth_topics.items()})
                others = {topic: (lambda data, name=name: truth[name].append(
                    (header_stamp_ns(data, _TRUTH_CLASSES[name]), _TRUTH_FROM_CDR[name](data))))
                    for topic, name in truth_topics.items()}
            yield from inputs.iter_records(reader, self.validator, self.remaps,
                                           source=str(self.path), others=others,
                                           with_inputs=self.with_inputs)
        self.truth = _truth(truth, reader.start_time_ns()) if has_truth else None


def _truth(truth, start_ns: int) -> Truth | None:
    """Return the Truth of (header stamp ns, record) per truth topic; None if one is empty."""
    truth_air = truth[records.TOPIC_TRUTH_AIR_DATA]
    truth_flow = truth[records.TOPIC_TRUTH_FLOW_STATE]
    truth_coeff = truth[records.TOPIC_TRUTH_COEFFICIENTS]
    if not (truth_air and truth_flow and truth_coeff):
        return None

    def since_start(items):
        return nanoseconds_to_seconds_since_start([stamp for stamp, _ in items], start_ns)

    return Truth(
        start_time_ns=start_ns,
        air_t=since_start(truth_air),
        alpha=np.array([r.alpha for _, r in truth_air]),
        beta=np.array([r.beta for _, r in truth_air]),
        airspeed=np.array([r.airspeed for _, r in truth_air]),
        flow_t=since_start(truth_flow),
        flow_names=tuple(truth_flow[0][1].names),
        flow=np.array([r.values for _, r in truth_flow]),
        coefficients_t=since_start(truth_coeff),
        coefficients=np.array([r.values for _, r in truth_coeff]))


def read_bag(path, with_inputs: bool = True, validator: InputValidator | None = None,
             reader: BagReader | None = None, remaps=()):
    """
    Return (input records in bag order, Truth or None) of a bag.

    The bag's input topics are those of the validator's settings
    (``*_topic``, absolute or relative names alike) after ``remaps``
    (:func:`aerostate_ros.inputs.parse_remaps`); other topics are ignored.
    ``with_inputs=False`` reads only the truth topics and returns no input
    records (the replay through the node publishes the inputs itself).
    Input messages are read from their CDR bytes by ``validator.convert_cdr``
    (the node's converters: what it rejects is counted there, as the node
    counts it); a validator with the packaged settings if None. ``reader``:
    the :class:`~aerostate_ros.bag.BagReader` to read with (a salvage reader
    for a damaged bag); one on ``path`` if None. An input topic of another
    type, or no air data or IMU topic, is an error. :class:`BagStream` reads
    the same records one at a time.
    """
    stream = BagStream(path, with_inputs, validator, reader, remaps)
    records_in = list(stream)
    return records_in, stream.truth


def bag_metadata(path) -> dict:
    """Return the key/values of the bag's ``aerostate`` metadata record ({} if it has none)."""
    with BagReader(path) as reader:
        return reader.metadata()


def load_settings(config=None) -> EstimatorSettings:
    """Return the settings of ``config`` (a parameter file) or the packaged defaults."""
    return EstimatorSettings.default() if config is None else EstimatorSettings.from_yaml(config)


def load_estimator_model(settings: EstimatorSettings):
    return load_model(resolve_config(settings.model_config))


def run_direct(bag_path, settings: EstimatorSettings, model=None, smooth: bool = True,
               progress=None, salvage: bool = False, remaps=(),
               bounded: bool = False) -> ReplayResult:
    """
    Run the estimator over a bag's sensor topics in the bag's order.

    ``model`` defaults to the one ``settings.model_config`` names;
    ``progress``, if given, wraps the record sequence (e.g. tqdm);
    ``salvage`` reads a truncated or corrupt bag up to the damage (the
    result's ``damage`` says what it was) instead of refusing it;
    ``remaps``: (from, to) topic remapping rules. The records are read as
    they are used. ``bounded``: memory that does not grow with the flight:
    the estimates are kept only as their spilled
    :class:`~aerostate_ros.replay.table.EstimateTable` (the result's
    ``estimates`` is None) and the smoother's record of the run is spilled
    too (:mod:`~aerostate_ros.estimation.spill`); the numbers are the same.
    """
    model = load_estimator_model(settings) if model is None else model
    estimator = FlowStateEstimator(model, settings, keep_history=smooth, spill=bounded)
    pipeline = InputPipeline(estimator, settings)
    reader = BagReader(bag_path, salvage=salvage)
    stream = BagStream(bag_path, validator=pipeline.validator, reader=reader, remaps=remaps)
    table = EstimateTable(settings.fused_coefficients, spill=bounded)
    estimates = None if bounded else []
    clock = time.perf_counter
    elapsed, count, first, last = 0.0, 0, None, None
    records_in = iter(stream)
    # the input rates are measured on the first records, before the run (and the progress bar)
    head = list(itertools.islice(records_in, RATE_PREFIX))
    if head:
        check_rates(head, settings, remaps, str(bag_path))
    records_in = itertools.chain(head, records_in)
    for record in (records_in if progress is None else progress(records_in)):
        if first is None:
            first = record.t
        last = record.t
        count += 1
        start = clock()
        produced = pipeline.push(record)
        elapsed += clock() - start
        table.extend(produced)
        if estimates is not None:
            estimates.extend(produced)
    if not count:
        raise AerostateError(f'{bag_path}: no usable sensor messages'
                             + (f' before the damage ({reader.damage})' if reader.damage
                                else ''))
    start = clock()
    produced = pipeline.finish()
    elapsed += clock() - start
    table.extend(produced)
    if estimates is not None:
        estimates.extend(produced)
    return finished_replay(bag_path, estimator, pipeline, reader, settings=settings,
                           estimates=estimates, table=table, elapsed_s=elapsed, records=count,
                           duration_s=last - first, truth=stream.truth, smooth=smooth)


def finished_replay(bag_path, estimator, pipeline, reader, *, settings, estimates, table,
                    elapsed_s, records, duration_s, truth, smooth, node=None) -> ReplayResult:
    """
    Return the :class:`ReplayResult` of a replay that has run, smoothed if ``smooth``.

    ``estimator`` and ``pipeline`` (its InputPipeline) give the health, the rejections and
    the learned table corrections, ``reader`` (the BagReader the bag was read with) its
    metadata and damage; ``estimates`` (None when only the ``table`` was kept), ``table``
    (an :class:`EstimateTable` of them, or None to make one) and the remaining arguments are
    the fields of the same names. No estimate is an error.
    """
    if not (len(table) if table is not None else estimates):
        raise AerostateError(f'{bag_path}: the estimator produced no estimate '
                             f'(no IMU sample after the first air data)')
    result = ReplayResult(
        bag=str(bag_path), model=estimator.model, settings=settings, estimates=estimates,
        health=estimator.health, elapsed_s=elapsed_s, records=records, duration_s=duration_s,
        start_time_ns=reader.start_time_ns(), truth=truth,
        dropped_by_reorder=pipeline.reorder.dropped, node=node,
        metadata=reader.metadata(), rejected=pipeline.validator.counts(),
        new_timelines=pipeline.validator.new_timelines, damage=reader.damage, table=table)
    if smooth and len(result.estimate_table()) >= 2:
        _, result.smoothed_state, result.smoothed_std = estimator.smoothed()
    result.table_corrections = estimator.table_corrections
    return result


def check_rates(records_in, settings, remaps=(), source: str = 'bag') -> None:
    """Refuse (one line) input rates too low for the settings (:func:`inputs.rate_problem`)."""
    problem = inputs.rate_problem(inputs.measured_rates(records_in), settings, remaps, source)
    if problem is not None:
        raise AerostateError(problem)


def perturbed_model(path, tau_scale: float):
    """
    Return the model of ``path`` with its flow-state τ1 and τ2 multiplied by ``tau_scale``.

    For robustness to model error.
    """
    from aerostate_ros.model.config import build_model, read_yaml
    if not (math.isfinite(tau_scale) and tau_scale > 0.0):
        raise AerostateError(f'tau scale: must be positive, got {tau_scale!r}')
    data = read_yaml(path)
    data['flow_state']['tau1'] *= tau_scale
    data['flow_state']['tau2'] *= tau_scale
    return build_model(data, source=f'{path} (tau x {tau_scale:g})')


__all__ = ['BagStream', 'RATE_PREFIX', 'ReplayResult', 'Truth', 'bag_metadata', 'check_rates',
           'finished_replay', 'load_estimator_model', 'load_settings', 'perturbed_model',
           'read_bag', 'run_direct']
