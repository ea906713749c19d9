"""
The PlotJuggler and Foxglove layouts in config/ parse and name only what sim_node publishes.

Every topic a layout refers to must be a topic of :data:`gear_dyn_ros.core.streams.TOPICS`
(under the node's default name), and every field a field of that topic's table row: for
``~/summary`` (a JointState used as a named array) a name of SUMMARY_FIELDS, and for
Foxglove's ``.position[i]`` the index of the name its label gives.
"""

import json
from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest

from gear_dyn_ros.core.streams import POINCARE_FIELDS, SUMMARY_FIELDS, TOPICS

CONFIG = Path(__file__).resolve().parents[1] / 'config'
NAMES = {t.default_name(): t for t in TOPICS.values()}
SUMMARY = [f.path for f in SUMMARY_FIELDS]


def topic_of(path, sep):
    """Split a series path into (table row, rest), by the longest topic name it starts with."""
    for name in sorted(NAMES, key=len, reverse=True):
        if path == name or path.startswith(name + sep):
            return NAMES[name], path[len(name) + 1:]
    raise AssertionError(f'{path}: no topic of core/streams.py')


def check_plotjuggler_series(path):
    topic, rest = topic_of(path, '/')
    if topic.key == 'summary':
        name, _, field = rest.partition('/')
        assert name in SUMMARY and field == 'position', path
    elif topic.key == 'poincare':
        assert rest.replace('/', '.') in {f.path for f in POINCARE_FIELDS}, path
    elif topic.key == 'joint':
        assert rest.split('/')[-1] in ('position', 'velocity', 'effort'), path
    else:
        raise AssertionError(f'{path}: a layout plots only summary, poincare, joint_states')
    return topic.key


def test_plotjuggler_layout_parses_and_names_only_existing_topics_and_fields():
    root = ET.parse(CONFIG / 'plotjuggler_layout.xml').getroot()
    assert root.tag == 'root'
    plots = root.findall('.//plot')
    modes = [p.get('mode') for p in plots]
    assert 'XYPlot' in modes and 'TimeSeries' in modes
    used = set()
    for plot in plots:
        for curve in plot.findall('curve'):
            if plot.get('mode') == 'XYPlot':
                x, y = curve.get('curve_x'), curve.get('curve_y')
                assert check_plotjuggler_series(x) == check_plotjuggler_series(y) == 'poincare'
                assert (x.rsplit('/', 1)[1], y.rsplit('/', 1)[1]) == ('x', 'y')  # DTE vs W
                assert curve.get('name') == x.rsplit('/', 1)[0] + '/[x;y]'
            else:
                used.add(check_plotjuggler_series(curve.get('name')))
    assert {'summary', 'poincare'} <= used
    plugin = root.find(".//plugin[@ID='ROS2 Topic Subscriber']")
    assert plugin.find('use_header_stamp').get('value') == 'true'  # simulated time
    topics = plugin.find('selected_topics').get('value').split(';')
    assert topics and all(t in NAMES for t in topics)


def test_foxglove_layout_parses_and_names_only_existing_topics_and_fields():
    layout = json.loads((CONFIG / 'foxglove_layout.json').read_text())
    configs = layout['configById']

    def panels(node):
        if isinstance(node, str):
            return [node]
        return panels(node['first']) + panels(node['second'])

    assert sorted(panels(layout['layout'])) == sorted(configs)
    xy = 0
    for pid, cfg in configs.items():
        assert pid.split('!')[0] == 'Plot'
        paths = [p['value'] for p in cfg['paths']]
        if cfg['xAxisVal'] == 'custom':
            xy += 1
            x = cfg['xAxisPath']['value']
            topic, field = topic_of(x, '.')
            assert (topic.key, field) == ('poincare', 'point.x')
            assert [topic_of(p, '.')[1] for p in paths] == ['point.y']
        for p in cfg['paths']:
            topic, field = topic_of(p['value'], '.')
            assert p['timestampMethod'] == 'headerStamp'
            if topic.key == 'summary':
                index = int(re.fullmatch(r'position\[(\d+)\]', field).group(1))
                assert SUMMARY[index] == p['label'], p
            else:
                assert topic.key == 'poincare' and field in {f.path for f in POINCARE_FIELDS}
    assert xy == 1


@pytest.mark.parametrize('name', ['plotjuggler_layout.xml', 'foxglove_layout.json'])
def test_layouts_are_installed_with_the_package(name):
    """setup.py ships config/*.xml and *.json with the YAML files (share/gear_dyn_ros/config)."""
    text = (CONFIG.parent / 'setup.py').read_text()
    assert f"glob('config/*{Path(name).suffix}')" in text, 'add the layouts to data_files'
