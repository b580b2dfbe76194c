"""
Shared data and helpers of the test_robustness_* modules (bundled bags, x error vs truth).

Time windows count seconds since the bag's start (:func:`since_start`,
:func:`at`): the bundled bags' stamps are times of day.
"""

import copy
from functools import lru_cache
from pathlib import Path

from aerostate_ros import inputs
from aerostate_ros.bag import BagReader, seconds_since_start
from aerostate_ros.estimation import EstimatorSettings, FlowStateEstimator
from aerostate_ros.estimation.validation import InputPipeline
from aerostate_ros.replay.direct import load_estimator_model, read_bag
from aerostate_ros.wire.messages import stamp_to_seconds
import numpy as np

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / 'bags'
INPUT_TOPICS = tuple(entry.default_topic for entry in inputs.INPUTS)
# issue 4's accuracy target on every flight bag: |x - x_true| RMSE <= 0.05
X_TARGET = 0.05


@lru_cache(maxsize=None)
def model():
    return load_estimator_model(EstimatorSettings.default())


@lru_cache(maxsize=None)
def bag_data(name: str):
    """(input records in bag order, Truth) of a bundled bag."""
    return read_bag(BAGS / f'{name}.mcap')


@lru_cache(maxsize=None)
def start_ns(name: str) -> int:
    """Return a bundled bag's start (ns since the epoch)."""
    return BagReader(BAGS / f'{name}.mcap').start_time_ns()


def since_start(name: str, t):
    """Return stamps ``t`` (s since the epoch) as seconds since the bag's start."""
    return seconds_since_start(t, start_ns(name))


def at(name: str, seconds: float) -> float:
    """Return the stamp (s since the epoch) ``seconds`` after the bag's start."""
    return start_ns(name) // 10 ** 9 + (start_ns(name) % 10 ** 9 * 1e-9 + seconds)


def bag_records(name: str, until=None) -> list:
    """Return copies of a bundled bag's input records (up to ``until`` s after its start)."""
    inputs, _ = bag_data(name)
    return [copy.deepcopy(r) for r in inputs if until is None or since_start(name, r.t) <= until]


def truth(name: str):
    return bag_data(name)[1]


@lru_cache(maxsize=None)
def _messages(name: str):
    node_topic = {inputs.resolve_name(topic): topic for topic in INPUT_TOPICS}
    return tuple((node_topic[topic], msg) for topic, _, msg in
                 BagReader(BAGS / f'{name}.mcap').messages(list(INPUT_TOPICS)))


def bag_messages(name: str, until=None) -> list:
    """(topic, message) of a bundled bag's input topics in bag order (deep copies)."""
    return [(topic, copy.deepcopy(msg)) for topic, msg in _messages(name)
            if until is None or since_start(name, stamp_to_seconds(msg.header.stamp)) <= until]


def pipeline(settings=None, keep_history=False) -> InputPipeline:
    settings = EstimatorSettings.default() if settings is None else settings
    return InputPipeline(FlowStateEstimator(model(), settings, keep_history=keep_history),
                         settings)


def run_records(p: InputPipeline, inputs) -> list:
    out = []
    for record in inputs:
        out += p.push(record)
    return out + p.finish()


def x_error(estimates, name: str) -> tuple:
    """(estimate stamps, s since the epoch; |x - x_true|) against the bag's truth."""
    t = np.array([e.t for e in estimates])
    x = np.array([e.state[0] for e in estimates])
    return t, np.abs(x - truth(name).at(t)['x'])


def all_finite(estimate) -> bool:
    return bool(np.isfinite(np.concatenate((
        estimate.coefficients, estimate.state, estimate.state_rate, estimate.state_std,
        [estimate.alpha, estimate.beta, estimate.airspeed, estimate.qbar, estimate.alpha_dot,
         estimate.beta_dot, estimate.margin]))).all())
