"""
The package layout: every import between gear_dyn_ros's packages goes downhill.

The allowed directions are the README's layout table (``LAYERS`` below is the same table);
a module-level or function-level import that goes uphill or sideways fails here, naming the
file, the line and the import.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / 'gear_dyn_ros'

# package -> the packages it may import (besides itself and the top-level __init__).
LAYERS = {
    'core': set(),
    'stiffness': {'core'},
    'engine': {'core'},
    'analysis': {'core', 'engine'},
    'realtime': {'core', 'engine'},
    'bags': {'core', 'analysis'},
    'app': {'core', 'stiffness', 'engine', 'analysis', 'realtime', 'bags'},
    'ros': {'core', 'engine', 'analysis', 'realtime', 'bags'},
}


#: What gear_dyn_ros/__init__.py (the lazy public API) may import: the libraries, not the
#: applications or the ROS layer.
TOP_LEVEL = {'core', 'engine', 'analysis'}


def module_name(path):
    parts = list(path.relative_to(ROOT.parent).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts = parts[:-1]
    return '.'.join(parts)


def imports(path, source=None):
    """(line, imported module) of every gear_dyn_ros import in ``path`` (or ``source``)."""
    tree = ast.parse(path.read_text() if source is None else source, str(path))
    name = module_name(path)
    package = name if path.name == '__init__.py' else name.rsplit('.', 1)[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names
                      if a.name.split('.')[0] == 'gear_dyn_ros']
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - node.level + 1]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ''
            if target.split('.')[0] != 'gear_dyn_ros':
                continue
            if (ROOT.parent / target.replace('.', '/')).is_dir():
                # from a package import names: each name may be a module
                found += [(node.lineno, f'{target}.{a.name}') for a in node.names]
            else:
                found.append((node.lineno, target))
    return found


def layer_of(module):
    parts = module.split('.')
    return parts[1] if len(parts) > 1 else None


MODULES = sorted(ROOT.rglob('*.py'))


def test_every_package_has_a_layer():
    packages = {p.parent.name for p in ROOT.glob('*/__init__.py')}
    assert packages == set(LAYERS), 'a package is missing from LAYERS (and the README table)'
    loose = sorted(p.name for p in ROOT.glob('*.py') if p.name != '__init__.py')
    assert not loose, f'loose top-level modules {loose}: put each in the package of its job'


@pytest.mark.parametrize('path', MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_go_downhill(path):
    own = layer_of(module_name(path))
    bad = []
    for line, target in imports(path):
        other = layer_of(target)
        if other is None or other == own or other == '__version__':
            continue
        allowed = TOP_LEVEL if own is None else LAYERS[own]
        if other not in allowed:
            bad.append(f'{path.relative_to(ROOT)}:{line} imports {target} ({own} -> {other})')
    assert not bad, 'uphill or sideways imports:\n' + '\n'.join(bad)


def test_checker_sees_an_uphill_import():
    """The check itself: an engine module importing analysis is found and refused."""
    source = 'from ..analysis import sweep\nfrom .jit import kernel\nimport gear_dyn_ros.ros\n'
    found = imports(ROOT / 'engine' / 'solver.py', source)
    assert found == [(1, 'gear_dyn_ros.analysis.sweep'), (2, 'gear_dyn_ros.engine.jit'),
                     (3, 'gear_dyn_ros.ros')]
    assert 'analysis' not in LAYERS['engine'] and 'ros' not in LAYERS['engine']


def test_only_ros_imports_rclpy():
    ros_names = {'rclpy', 'rcl_interfaces', 'std_msgs', 'sensor_msgs', 'rosgraph_msgs',
                 'diagnostic_msgs', 'std_srvs', 'builtin_interfaces'}
    bad = []
    for path in MODULES:
        if layer_of(module_name(path)) == 'ros':
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ''] if isinstance(node, ast.ImportFrom) else [])
            bad += [f'{path.relative_to(ROOT)}:{node.lineno} {n}' for n in names
                    if n.split('.')[0] in ros_names]
    assert not bad, 'rclpy or ROS messages outside ros/:\n' + '\n'.join(bad)
