"""
The Foxglove layout of the node's outputs (``config/foxglove_layout.json``).

Built from the node's output contract (topic names, the names and order of
``aero/air_data`` and ``aero/flags``), so that it names only topics and
fields the node publishes; ``doc/generate.py`` writes the packaged file and
``test/test_foxglove_layout.py`` checks it is what this module builds.

The file is the layout JSON Foxglove Studio and Lichtblick export and import
(``configById``, ``layout``, ``userNodes``, ...). Three tabs:

* flow state and coefficients: x ± 2σ; C_Z and C_m measured
  (``aero/coefficients_measured``), predicted (``aero/coefficients``) and
  quasi-steady (``aero/coefficients_quasi_steady``);
* air data: α, β, V, q̄, α̇, β̇ ± 2σ;
* flags and diagnostics: the per-sample flags as state transitions, the
  ``/diagnostics`` summary and detail.

A plot panel draws message fields, not sums of them: the ± 2σ bounds come
from two user scripts of the layout (TypeScript, run by Foxglove), which
publish ``position ∓ 2·effort`` of ``aero/flow_state`` and ``aero/air_data``
on ``/studio_script/...``. Topics are those of a node in the root namespace;
:func:`layout` takes another namespace.
"""

from __future__ import annotations

import json

from aerostate_ros.ros.estimator_node import (
    AIR_DATA_NAMES,
    FIXED_FLAG_NAMES,
    TOPIC_AIR_DATA_ESTIMATE,
    TOPIC_COEFFICIENTS,
    TOPIC_COEFFICIENTS_MEASURED,
    TOPIC_COEFFICIENTS_QUASI_STEADY,
    TOPIC_DIAGNOSTICS,
    TOPIC_FLAGS,
    TOPIC_FLOW_STATE,
)

SCRIPT_PREFIX = '/studio_script/'
_COLORS = {'estimate': '#1f77b4', 'bound': '#9ecae1', 'measured': '#7f7f7f',
           'predicted': '#1f77b4', 'quasi_steady': '#ff7f0e'}
_BOUNDS_SCRIPT = """\
// {what}: position -/+ 2 effort (the estimate -/+ twice its 1-sigma), per name.
import {{ Input }} from "./types";

type Output = {{
  header: Input<"{topic}">["message"]["header"];
  name: string[];
  lower: number[];
  upper: number[];
}};

export const inputs = ["{topic}"];
export const output = "{output}";

export default function script(event: Input<"{topic}">): Output {{
  const message = event.message;
  const position = Array.from(message.position);
  const effort = Array.from(message.effort);
  return {{
    header: message.header,
    name: Array.from(message.name),
    lower: position.map((value, i) => value - 2 * (effort[i] ?? NaN)),
    upper: position.map((value, i) => value + 2 * (effort[i] ?? NaN)),
  }};
}}
"""


def _topic(name: str, namespace: str) -> str:
    if name.startswith('/'):
        return name
    return namespace.rstrip('/') + '/' + name


def bounds_topic(topic: str) -> str:
    """Return the user script's output topic of the ± 2σ bounds of ``topic`` (absolute)."""
    return SCRIPT_PREFIX + topic.lstrip('/') + '_2sigma'


def _series(value: str, label: str, color: str) -> dict:
    return {'value': value, 'enabled': True, 'timestampMethod': 'headerStamp', 'label': label,
            'color': color}


def _plot(title: str, paths: list) -> dict:
    return {'title': title, 'paths': paths, 'showLegend': True, 'legendDisplay': 'floating',
            'showXAxisLabels': True, 'showYAxisLabels': True, 'isSynced': True,
            'xAxisVal': 'timestamp', 'sidebarDimension': 240}


def _with_bounds(topic: str, index: int, label: str) -> list:
    bounds = bounds_topic(topic)
    return [_series(f'{topic}.position[{index}]', label, _COLORS['estimate']),
            _series(f'{bounds}.lower[{index}]', f'{label} - 2 sigma', _COLORS['bound']),
            _series(f'{bounds}.upper[{index}]', f'{label} + 2 sigma', _COLORS['bound'])]


def _coefficient(topics: dict, field: str, label: str) -> list:
    return [_series(f"{topics['measured']}.wrench.{field}", f'{label} measured',
                    _COLORS['measured']),
            _series(f"{topics['predicted']}.wrench.{field}", f'{label} predicted (GK model)',
                    _COLORS['predicted']),
            _series(f"{topics['quasi_steady']}.wrench.{field}", f'{label} quasi-steady',
                    _COLORS['quasi_steady'])]


def _split(direction: str, first, second, percentage: float = 50.0) -> dict:
    return {'direction': direction, 'first': first, 'second': second,
            'splitPercentage': percentage}


def layout(namespace: str = '/') -> dict:
    """Build the layout for the node in ``namespace``, a dict ready for ``json.dump``."""
    flow = _topic(TOPIC_FLOW_STATE, namespace)
    air = _topic(TOPIC_AIR_DATA_ESTIMATE, namespace)
    flags = _topic(TOPIC_FLAGS, namespace)
    diagnostics = _topic(TOPIC_DIAGNOSTICS, namespace)
    coefficients = {'measured': _topic(TOPIC_COEFFICIENTS_MEASURED, namespace),
                    'predicted': _topic(TOPIC_COEFFICIENTS, namespace),
                    'quasi_steady': _topic(TOPIC_COEFFICIENTS_QUASI_STEADY, namespace)}
    panels = {
        'Plot!flowstate': _plot('separation x (1 attached, 0 separated) +- 2 sigma',
                                _with_bounds(flow, 0, 'x')),
        'Plot!cz': _plot('C_Z', _coefficient(coefficients, 'force.z', 'C_Z')),
        'Plot!cm': _plot('C_m', _coefficient(coefficients, 'torque.y', 'C_m')),
    }
    units = {'alpha': 'rad', 'beta': 'rad', 'airspeed': 'm/s', 'dynamic_pressure': 'Pa',
             'alpha_dot': 'rad/s', 'beta_dot': 'rad/s'}
    air_ids = []
    for index, name in enumerate(AIR_DATA_NAMES):
        panel_id = f'Plot!{name.replace("_", "")}'
        panels[panel_id] = _plot(f'{name} [{units[name]}] +- 2 sigma',
                                 _with_bounds(air, index, name))
        air_ids.append(panel_id)
    panels['StateTransitions!flags'] = {
        'paths': [{'value': f'{flags}.position[{index}]', 'timestampMethod': 'headerStamp',
                   'label': name} for index, name in enumerate(FIXED_FLAG_NAMES)],
        'isSynced': True}
    panels['DiagnosticSummary!summary'] = {
        'minLevel': 0, 'pinnedIds': [], 'hardwareIdFilter': '', 'topicToRender': diagnostics,
        'sortByLevel': True}
    panels['DiagnosticStatusPanel!detail'] = {'topicToRender': diagnostics}
    panels['Tab!main'] = {'activeTabIdx': 0, 'tabs': [
        {'title': 'Flow state and coefficients',
         'layout': _split('column', 'Plot!flowstate', _split('row', 'Plot!cz', 'Plot!cm'),
                          40.0)},
        {'title': 'Air data',
         'layout': _split('column', _split('row', air_ids[0], air_ids[1]),
                          _split('column', _split('row', air_ids[2], air_ids[3]),
                                 _split('row', air_ids[4], air_ids[5])), 33.0)},
        {'title': 'Flags and diagnostics',
         'layout': _split('column', 'StateTransitions!flags',
                          _split('row', 'DiagnosticSummary!summary',
                                 'DiagnosticStatusPanel!detail'), 55.0)},
    ]}
    scripts = {}
    for topic, what in ((flow, 'flow state'), (air, 'air data')):
        key = topic.strip('/').replace('/', '-')
        scripts[key] = {'name': f'{what} +- 2 sigma', 'sourceCode': _BOUNDS_SCRIPT.format(
            what=f'{topic} ({what})', topic=topic, output=bounds_topic(topic))}
    return {'configById': panels, 'globalVariables': {}, 'userNodes': scripts,
            'linkedGlobalVariables': [],
            'playbackConfig': {'speed': 1.0, 'messageOrder': 'headerStamp'},
            'layout': 'Tab!main'}


def layout_json(namespace: str = '/') -> str:
    """Return :func:`layout` as the text of the packaged file."""
    return json.dumps(layout(namespace), indent=2, ensure_ascii=False) + '\n'
