"""
/diagnostics a crew can live with: hardware id, the stall margin a flight condition, grouping.

A real EstimatorNode fed a bundled bag through its raw callbacks; its
reports received over Fast DDS; the packaged aggregator analyzers checked
against the statuses the node really publishes.
"""

import itertools
import math
import re

from aerostate_ros import inputs
from diagnostic_msgs.msg import DiagnosticStatus
import pytest
from rclpy.parameter import Parameter
from robustness_helpers import bag_messages
import yaml

pytestmark = pytest.mark.ros

BAG = 'pitch_up_60'


def _separated(h):
    """Feed the bag until the flow has separated (margin below margin_error, 0.2)."""
    messages = bag_messages(BAG, until=8.0)
    step = 100
    for k in range(0, len(messages), step):
        h.feed(messages[k:k + step])
        last = h.estimates[-1] if h.estimates else None
        if last is not None and last.margin < 0.15:
            return last
    raise AssertionError('the bag never separates the flow')


def test_every_status_has_the_nodes_name_as_hardware_id_or_the_parameter(harness):
    h = harness(namespace='/ac1')
    h.feed(bag_messages(BAG, until=0.5))
    statuses = h.statuses()
    assert {s.hardware_id for s in statuses.values()} == {'/ac1/aerostate_estimator'}
    other = harness(Parameter('hardware_id', value='ac2 air data computer'),
                    namespace='/ac2', name='tester2')
    assert {s.hardware_id for s in other.statuses().values()} == {'ac2 air data computer'}


def test_a_stall_is_a_warning_of_its_own_by_default_and_an_error_when_asked(harness):
    h = harness()
    estimate = _separated(h)
    status = h.statuses()['stall margin']
    assert status.level == DiagnosticStatus.WARN, status.message
    assert 'below 0.2: separated flow' in status.message
    v = {kv.key: kv.value for kv in status.values}
    assert float(v['margin']) == pytest.approx(estimate.margin, abs=5e-6)
    assert float(v['alpha_deg']) == pytest.approx(math.degrees(estimate.alpha), abs=1e-3)
    assert h.statuses()['filter'].level != DiagnosticStatus.ERROR   # the system is fine
    # the levels are parameters, changeable while it runs
    result = h.node.set_parameters([Parameter('margin_error_level', value='ERROR')])[0]
    assert result.successful
    assert h.statuses()['stall margin'].level == DiagnosticStatus.ERROR
    refused = h.node.set_parameters([Parameter('margin_warn_level', value='FATAL')])[0]
    assert not refused.successful and 'margin_warn_level' in refused.reason


def test_margin_levels_at_start_up(harness):
    h = harness(Parameter('margin_warn_level', value='OK'),
                Parameter('margin_error_level', value='OK'))
    _separated(h)
    assert h.statuses()['stall margin'].level == DiagnosticStatus.OK


def test_the_aggregator_analyzers_group_every_status_the_node_publishes(repo_root, harness):
    """
    Match each published status name against the analyzers as GenericAnalyzer does.

    (``startswith`` / ``contains`` / ``name`` on the full status name): each
    status goes to exactly one group, the stall margin to the flight
    condition.
    """
    config = yaml.safe_load((repo_root / 'config' / 'diagnostics_aggregator.yaml').read_text())
    params = config['analyzers']['ros__parameters']

    def generic(tree, path):
        for key, analyzer in tree.items():
            if not isinstance(analyzer, dict):
                continue
            if analyzer['type'] == 'diagnostic_aggregator/AnalyzerGroup':
                yield from generic(analyzer['analyzers'], f"{path}/{analyzer['path']}")
            else:
                assert analyzer['type'] == 'diagnostic_aggregator/GenericAnalyzer', key
                yield f"{path}/{analyzer['path']}", analyzer

    analyzers = list(generic(params, params['path']))
    h = harness()
    h.feed(bag_messages(BAG, until=1.0))
    names = [f'aerostate_estimator: {n}' for n in h.statuses()]
    groups = {}
    for name in names:
        matched = [path for path, a in analyzers
                   if any(name.startswith(p) for p in a.get('startswith', ()))
                   or any(p in name for p in a.get('contains', ()))
                   or name in a.get('name', ())]
        assert len(matched) == 1, (name, matched)
        groups.setdefault(matched[0], []).append(name)
    assert groups['Aircraft/Flight condition'] == ['aerostate_estimator: stall margin']
    assert len(groups['Aircraft/Aerostate estimator/Inputs']) == len(inputs.INPUTS)
    assert set(groups) == {path for path, _ in analyzers}


# -- input rates: the replays' check, live -----------------------------------------------------

def _imu_thinned_to(rate_hz: float, until: float) -> list:
    """Return the bag's inputs up to ``until`` s with its 200 Hz IMU thinned to ``rate_hz``."""
    every = round(200.0 / rate_hz)
    imu = itertools.count()
    return [(topic, msg) for topic, msg in bag_messages(BAG, until=until)
            if topic != 'imu' or next(imu) % every == 0]


def _values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def test_an_imu_rate_too_low_for_a_setting_warns_naming_topic_rate_and_setting(harness):
    """
    A 25 Hz IMU with a 0.06 s angular-acceleration window (3 samples, the fit needs 4).

    The node's WARN is the line with which both replays refuse such a bag:
    the same check on the same measure of the rate. Sim time without
    ``/clock``: the node's clock stands still, so nothing goes stale.
    """
    h = harness(Parameter('use_sim_time', value=True),
                Parameter('angular_accel_window_s', value=0.06))
    messages = _imu_thinned_to(25.0, 3.0)
    h.feed(messages)
    status = h.statuses()['input imu']
    v = _values(status)
    assert float(v['measured_rate_hz']) == pytest.approx(25.0, rel=1e-3)
    assert status.level == DiagnosticStatus.WARN, status.message
    said = re.match(r'/imu at its measured (\S+) Hz: angular_accel_window_s 0\.06 s holds 3 '
                    r'samples, its order-2 fit needs 4 \(', status.message)
    assert said and float(said.group(1)) == pytest.approx(float(v['measured_rate_hz']), rel=1e-3)
    assert v['rate_problem'] == status.message
    settings = h.node.settings
    records_in = [inputs.BY_DEFAULT_TOPIC[topic].from_msg(msg) for topic, msg in messages]
    replay_refusal = inputs.rate_problem(inputs.measured_rates(records_in), settings,
                                         source='flight.mcap')
    assert replay_refusal == f'flight.mcap: {status.message}'
    others = h.statuses()
    assert all(_values(s)['rate_problem'] == 'none' for name, s in others.items()
               if name.startswith('input ') and name != 'input imu')


def test_an_imu_timeout_shorter_than_its_interval_warns_and_a_fitting_setting_does_not(harness):
    window = Parameter('angular_accel_window_s', value=0.2)     # 5 samples at 25 Hz
    h = harness(Parameter('use_sim_time', value=True), window,
                Parameter('imu_timeout_s', value=0.03))
    h.feed(_imu_thinned_to(25.0, 2.0))
    status = h.statuses()['input imu']
    assert status.level == DiagnosticStatus.WARN, status.message
    said = re.match(r'/imu at its measured (\S+) Hz \(0\.04 s apart\): imu_timeout_s 0\.03 s '
                    r'is shorter than its interval', status.message)
    assert said and float(said.group(1)) == pytest.approx(25.0, rel=1e-3), status.message
    fitting = harness(Parameter('use_sim_time', value=True), window, namespace='/ac2',
                      name='tester2')
    fitting.feed(_imu_thinned_to(25.0, 2.0))      # the packaged imu_timeout_s holds at 25 Hz
    status = fitting.statuses()['input imu']
    assert status.level == DiagnosticStatus.OK, status.message
    v = _values(status)
    assert float(v['measured_rate_hz']) == pytest.approx(25.0, rel=1e-3)
    assert v['rate_problem'] == 'none'
