"""
The packaged Foxglove layout names only what the node publishes, where it publishes it.

``config/foxglove_layout.json`` is what :mod:`aerostate_ros.ros.foxglove_layout`
builds from the output contract (``make doc`` rewrites it); every topic a
panel or user script reads is an output of the node (or a user script's of
the layout); every field index is the place of the name its label gives.
(Foxglove itself is not installed here: the user scripts' TypeScript is
checked with ``tsc --strict`` by hand, see doc/design.md.)
"""

import json
from pathlib import Path
import re

from aerostate_ros.ros.estimator_node import (
    AIR_DATA_NAMES,
    FIXED_FLAG_NAMES,
    OUTPUT_TOPICS,
    TOPIC_AIR_DATA_ESTIMATE,
    TOPIC_FLAGS,
    TOPIC_FLOW_STATE,
)
from aerostate_ros.ros.foxglove_layout import bounds_topic, layout, layout_json
import pytest

REPO = Path(__file__).resolve().parent.parent
LAYOUT = REPO / 'config' / 'foxglove_layout.json'
CONTRACT = {'/' + topic.lstrip('/') for topic in OUTPUT_TOPICS}
PATH = re.compile(r'^(/[A-Za-z0-9_/]+?)\.(.+)$')


def _data():
    return json.loads(LAYOUT.read_text(encoding='utf-8'))


def _series(data) -> list:
    """Return (panel id, label, topic, field path) of every series of every panel."""
    out = []
    for panel_id, config in data['configById'].items():
        for series in config.get('paths', []):
            topic, field = PATH.match(series['value']).groups()
            out.append((panel_id, series.get('label', ''), topic, field))
    return out


def _script_topics(data) -> tuple:
    inputs, outputs = set(), set()
    for node in data['userNodes'].values():
        code = node['sourceCode']
        inputs.update(json.loads(re.search(r'export const inputs = (\[.*?\]);', code).group(1)))
        outputs.add(json.loads(re.search(r'export const output = (".*?");', code).group(1)))
    return inputs, outputs


def test_the_packaged_layout_is_the_one_built_from_the_output_contract():
    assert LAYOUT.read_text(encoding='utf-8') == layout_json(), 'stale: run make doc'


def test_every_topic_of_the_layout_is_published_by_the_node_or_its_scripts():
    data = _data()
    inputs, outputs = _script_topics(data)
    assert inputs <= CONTRACT
    assert all(topic.startswith('/studio_script/') for topic in outputs)
    topics = {topic for _, _, topic, _ in _series(data)}
    topics |= {c['topicToRender'] for c in data['configById'].values() if 'topicToRender' in c}
    assert topics <= CONTRACT | outputs, topics - CONTRACT - outputs
    # x ± 2σ, C_Z and C_m three ways, the air data, the flags and the diagnostics are shown
    assert {'/aero/flow_state', '/aero/coefficients', '/aero/coefficients_measured',
            '/aero/coefficients_quasi_steady', '/aero/air_data', '/aero/flags',
            '/diagnostics'} <= topics


def test_each_index_is_the_place_of_the_name_its_label_gives():
    data = _data()
    names = {'/' + TOPIC_AIR_DATA_ESTIMATE: AIR_DATA_NAMES, '/' + TOPIC_FLAGS: FIXED_FLAG_NAMES,
             '/' + TOPIC_FLOW_STATE: ('x',)}
    names.update({bounds_topic('/' + t): n for t, n in (
        (TOPIC_AIR_DATA_ESTIMATE, AIR_DATA_NAMES), (TOPIC_FLOW_STATE, ('x',)))})
    checked = 0
    for panel_id, label, topic, field in _series(data):
        index = re.fullmatch(r'(position|lower|upper)\[(\d+)\]', field)
        if topic not in names:
            assert field.startswith('wrench.'), (panel_id, field)
            continue
        assert index is not None, (panel_id, field)
        assert label.split()[0] == names[topic][int(index.group(2))], (panel_id, label, field)
        checked += 1
    assert checked >= 3 * len(AIR_DATA_NAMES) + 3 + len(FIXED_FLAG_NAMES)
    assert {label for _, label, topic, _ in _series(data)
            if topic == '/' + TOPIC_FLAGS} == set(FIXED_FLAG_NAMES)


def test_every_panel_is_placed_and_every_place_has_a_panel():
    data = _data()

    def ids(node):
        if isinstance(node, str):
            yield node
            if node.startswith('Tab!'):
                for tab in data['configById'][node]['tabs']:
                    yield from ids(tab['layout'])
        else:
            yield from ids(node['first'])
            yield from ids(node['second'])
    placed = list(ids(data['layout']))
    assert sorted(placed) == sorted(data['configById'])


@pytest.mark.parametrize('namespace', ['/ac1', '/fleet/ac2/'])
def test_a_namespaced_layout_names_the_namespaced_topics(namespace):
    data = layout(namespace)
    prefix = '/' + namespace.strip('/')
    topics = {topic for _, _, topic, _ in _series(data)}
    inputs, outputs = _script_topics(data)
    assert inputs == {f'{prefix}/aero/flow_state', f'{prefix}/aero/air_data'}
    assert topics - outputs == {prefix + t for t in CONTRACT if t.startswith('/aero/')}
    assert '/diagnostics' in json.dumps(data)         # /diagnostics is absolute
