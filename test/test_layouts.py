"""
The PlotJuggler and Foxglove layouts in config/ parse and name only what sim_node publishes.

Every topic a layout refers to must be a topic of :data:`gear_dyn_ros.core.streams.TOPICS`
(under the node's default name), and every field a field of that topic's table row: for
``~/summary`` (a JointState used as a named array) a name of SUMMARY_FIELDS, and for
Foxglove's ``.position[i]`` the index of the name its label gives.  Neither app runs
here (PlotJuggler is a Qt application, Foxglove an Electron one, neither on PyPI), so the
files are also checked against the rules of the apps' own loaders, read from their sources
(cited at each check): every plot reached by PlotJuggler's splitter walk, only keys of
Foxglove's Plot panel config.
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


def restore_splitter(elem):
    """
    Walk a DockSplitter as PlotJuggler's loader does; return the plot elements it restores.

    The rules of PlotDocker::restoreSplitter and PlotWidget::xmlLoadState
    (facontidavide/PlotJuggler at ddcbd05, plotjuggler_app/plot_docker.cpp and
    plotwidget.cpp): an orientation not starting with '|' or '-' restores nothing; ``count``
    widgets are split off and ``sizes`` is indexed 0..count-1 (fewer sizes is out of range
    in Qt); the children are taken in order as DockArea (its first ``plot``) or DockSplitter
    and anything else ends the walk silently; a plot is TimeSeries or XYPlot.
    """
    orientation = elem.get('orientation', '')
    assert orientation[:1] in ('|', '-'), f'DockSplitter orientation {orientation!r}'
    count = int(elem.get('count'))
    children = list(elem)
    assert count == len(children) >= 1, f'count {count} for {len(children)} children'
    sizes = [float(v) for v in elem.get('sizes').split(';')]
    assert len(sizes) == count and abs(sum(sizes) - 1.0) < 1e-9 and min(sizes) > 0, sizes
    plots = []
    for child in children:
        assert child.tag in ('DockArea', 'DockSplitter'), child.tag
        if child.tag == 'DockSplitter':
            plots += restore_splitter(child)
            continue
        plot = child.find('plot')
        assert plot is not None and child.get('name'), 'a DockArea needs a name and a plot'
        assert plot.get('mode') in ('TimeSeries', 'XYPlot'), plot.get('mode')
        plots.append(plot)
    return plots


def test_plotjuggler_layout_follows_the_rules_of_plotjugglers_loader():
    """Every plot of the file is reached by the loader's walk; none is silently dropped."""
    root = ET.parse(CONFIG / 'plotjuggler_layout.xml').getroot()
    restored = []
    tabs = root.find('tabbed_widget').findall('Tab')
    assert tabs
    for tab in tabs:
        containers = tab.findall('Container')
        assert len(containers) == int(tab.get('containers')) >= 1
        for container in containers:
            restored += restore_splitter(container.find('DockSplitter'))
    assert restored == root.findall('.//plot')
    for plot in restored:
        for curve in plot.findall('curve'):
            assert re.fullmatch('#[0-9a-f]{6}', curve.get('color')), curve.get('color')
            if plot.get('mode') == 'XYPlot':  # merged XY: both series named
                assert curve.get('curve_x') and curve.get('curve_y')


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


# Foxglove's Plot panel config (PlotConfig, PlotPath, PlotXAxisVal in the open-source
# Foxglove Studio, kept by its fork Lichtblick-Suite/lichtblick at ed46b10,
# packages/suite-base/src/panels/Plot/config.ts) and the panel-title key
# (util/layout.ts: PANEL_TITLE_CONFIG_KEY = 'foxglovePanelTitle').
PLOT_REQUIRED = {'paths', 'showLegend', 'legendDisplay', 'showPlotValuesInLegend',
                 'showXAxisLabels', 'showYAxisLabels', 'isSynced', 'xAxisVal',
                 'sidebarDimension'}
PLOT_OPTIONAL = {'minXValue', 'maxXValue', 'minYValue', 'maxYValue', 'xAxisPath',
                 'followingViewWidth', 'foxglovePanelTitle'}
PATH_KEYS = ({'value', 'enabled', 'timestampMethod'},
             {'color', 'label', 'showLine', 'lineSize'})


def test_foxglove_layout_uses_only_the_keys_of_foxgloves_plot_config():
    layout = json.loads((CONFIG / 'foxglove_layout.json').read_text())
    assert {'configById', 'globalVariables', 'userNodes', 'playbackConfig',
            'layout'} <= set(layout)

    def check_tree(node):
        if isinstance(node, str):
            return
        assert set(node) <= {'first', 'second', 'direction', 'splitPercentage'}, node
        assert node['direction'] in ('row', 'column') and 0 < node['splitPercentage'] < 100
        check_tree(node['first'])
        check_tree(node['second'])

    check_tree(layout['layout'])
    for pid, cfg in layout['configById'].items():
        keys = set(cfg)
        assert PLOT_REQUIRED <= keys <= PLOT_REQUIRED | PLOT_OPTIONAL, (pid, keys)
        assert cfg['foxglovePanelTitle'], pid
        assert cfg['legendDisplay'] in ('floating', 'top', 'left', 'none')
        assert cfg['xAxisVal'] in ('timestamp', 'index', 'custom', 'currentCustom')
        assert ('xAxisPath' in cfg) == (cfg['xAxisVal'] == 'custom')
        if 'xAxisPath' in cfg:
            assert set(cfg['xAxisPath']) == {'value', 'enabled'}
        for path in cfg['paths']:
            assert PATH_KEYS[0] <= set(path) <= PATH_KEYS[0] | PATH_KEYS[1], path
            assert path['timestampMethod'] in ('receiveTime', 'headerStamp')
            assert re.fullmatch('#[0-9a-f]{6}', path.get('color', '#000000'))


@pytest.mark.parametrize('name', ['plotjuggler_layout.xml', 'foxglove_layout.json'])
def test_layouts_are_installed_with_the_package(name):
    """setup.py ships config/*.xml and *.json with the YAML files (share/gear_dyn_ros/config)."""
    text = (CONFIG.parent / 'setup.py').read_text()
    assert f"glob('config/*{Path(name).suffix}')" in text, 'add the layouts to data_files'
