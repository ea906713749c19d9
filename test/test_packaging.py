"""
Packaging: the declared dependencies cover what the code imports, and the wheel installs.

- package.xml holds a rosdep key for every ROS package and every Python library the code
  imports (the keys were checked against ros/rosdistro's jazzy/distribution.yaml and
  rosdep/python.yaml; ``python3-mcap-pip`` is not a key, ``mcap-ros2-support`` is).
- setup.py's install_requires covers every third-party import outside ``ros/``, so a
  pip-only install (no ROS) imports every module but the rclpy layer.
- The wheel is built from a copy of the tracked files, installed into a clean venv (its
  dependencies resolved by pip from the registry or its cache), and every non-ROS module
  is imported there, ``gear-dyn --version`` and ``gear-dyn presets`` run from it.
"""

import ast
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET


ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / 'gear_dyn_ros'
#: import name -> pip distribution (install_requires) -> rosdep key (package.xml).
PYTHON_DEPS = {
    'numpy': ('numpy', 'python3-numpy'),
    'scipy': ('scipy', 'python3-scipy'),
    'numba': ('numba', 'python3-numba'),
    'matplotlib': ('matplotlib', 'python3-matplotlib'),
    'yaml': ('pyyaml', 'python3-yaml'),
    'mcap': ('mcap', 'mcap-ros2-support'),
    'mcap_ros2': ('mcap-ros2-support', 'mcap-ros2-support'),
    # the bag reader's chunk codecs; no rosdep key of their own, mcap (the pip package
    # behind the mcap-ros2-support key) requires both
    'zstandard': ('zstandard', 'mcap-ros2-support'),
    'lz4': ('lz4', 'mcap-ros2-support'),
    # no rosdep key exists for xarray (rosdep/python.yaml): pip only, via install_requires
    'xarray': ('xarray', None),
    'tqdm': ('tqdm', 'python3-tqdm'),
    # no rosdep key for dask or distributed (rosdep/python.yaml): pip only; the code
    # imports dask.distributed, which the distributed package provides
    'dask': ('dask', None),
}


def top_level_imports(path):
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split('.')[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names.add(node.module.split('.')[0])
    return names - {'gear_dyn_ros'} - set(sys.stdlib_module_names)


def package_xml():
    root = ET.parse(ROOT / 'package.xml').getroot()
    return {tag: {e.text.strip() for e in root.iter(tag)}
            for tag in ('exec_depend', 'test_depend', 'depend')}


def install_requires():
    text = (ROOT / 'setup.py').read_text()
    block = re.search(r'install_requires=\[(.*?)\]', text, re.S).group(1)
    return {re.split(r'[<>=!~ ]', s.strip().strip("'\""))[0].lower()
            for s in block.split(',') if s.strip()}


def test_package_xml_declares_every_import():
    xml = package_xml()
    runtime = xml['exec_depend'] | xml['depend']
    missing = []
    files = list(PKG.rglob('*.py')) + list((ROOT / 'launch').glob('*.py'))
    for path in files:
        for name in top_level_imports(path):
            key = PYTHON_DEPS[name][1] if name in PYTHON_DEPS else name
            if key is not None and key not in runtime:
                missing.append(f'{path.relative_to(ROOT)}: {name} (key {key})')
    assert not missing, 'imports without an exec_depend in package.xml:\n' + '\n'.join(missing)
    assert 'python3-mcap-pip' not in runtime, 'not a rosdep key'


def test_install_requires_covers_every_non_ros_import():
    requires = install_requires()
    missing = []
    for path in PKG.rglob('*.py'):
        if path.relative_to(PKG).parts[0] == 'ros':
            continue
        for name in top_level_imports(path):
            dist = PYTHON_DEPS.get(name, (name,))[0]
            if dist not in requires:
                missing.append(f'{path.relative_to(ROOT)}: {name} (needs {dist})')
    assert not missing, 'imports missing from install_requires:\n' + '\n'.join(missing)
    req = (ROOT / 'requirements.txt').read_text()
    for dist in requires:
        assert re.search(rf'^{re.escape(dist)}\b', req, re.M | re.I), (
            f'{dist}: in install_requires but not in requirements.txt')


def _non_ros_modules():
    mods = []
    for path in sorted(PKG.rglob('*.py')):
        parts = list(path.relative_to(ROOT).with_suffix('').parts)
        if 'ros' in parts[1:2]:
            continue
        if parts[-1] == '__init__':
            parts = parts[:-1]
        mods.append('.'.join(parts))
    return mods


def test_wheel_installs_in_a_clean_venv_and_imports_everything(tmp_path):
    src = tmp_path / 'src'
    files = subprocess.run(['git', 'ls-files', '-co', '--exclude-standard'], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for name in files:
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    env = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK='1')
    env.pop('PYTHONPATH', None)
    wheels = tmp_path / 'wheels'
    subprocess.run([sys.executable, '-m', 'pip', 'wheel', '-q', '--no-deps', '-w', str(wheels),
                    str(src)], check=True, env=env, timeout=600)
    wheel = next(wheels.glob('gear_dyn_ros-*.whl'))
    venv = tmp_path / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', str(venv)], check=True, timeout=300)
    py = venv / 'bin' / 'python'
    subprocess.run([str(py), '-m', 'pip', 'install', '-q', str(wheel)], check=True, env=env,
                   timeout=900)
    code = ('import importlib, sys\n'
            f'mods = {_non_ros_modules()!r}\n'
            'for m in mods:\n'
            '    importlib.import_module(m)\n'
            'import gear_dyn_ros\n'
            'assert "site-packages" in gear_dyn_ros.__file__, gear_dyn_ros.__file__\n'
            'print(len(mods))\n')
    r = subprocess.run([str(py), '-c', code], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    assert int(r.stdout) == len(_non_ros_modules())
    gear_dyn = venv / 'bin' / 'gear-dyn'
    r = subprocess.run([str(gear_dyn), '--version'], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith('gear-dyn '), r.stderr
    r = subprocess.run([str(gear_dyn), 'presets'], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=120)
    assert r.returncode == 0 and 'nasa_12_36' in r.stdout.split(), (r.stdout, r.stderr)
