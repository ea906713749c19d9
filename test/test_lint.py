"""Lint as the ROS 2 core does: flake8 with ament_flake8's settings, pep257 docstrings."""

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]


def test_flake8_with_ament_settings_is_clean():
    targets = [str(ROOT / p) for p in ('gear_dyn_ros', 'test', 'benchmark', 'setup.py')
               + tuple(str(p.relative_to(ROOT)) for p in (ROOT / 'launch').glob('*.py'))]
    r = subprocess.run([sys.executable, '-m', 'flake8', '--config', str(ROOT / 'setup.cfg'),
                        *targets], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
