"""Shared fixtures: paths, a small dimensionless case, a CLI runner in a subprocess."""

import os
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def run_cli():
    """Run ``python -m gear_dyn_ros.cli ARGS`` in a subprocess; returns CompletedProcess."""
    def run(*args, cwd=None):
        env = dict(os.environ)
        env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
        return subprocess.run([sys.executable, '-m', 'gear_dyn_ros.cli', *map(str, args)],
                              capture_output=True, text=True, env=env, cwd=cwd or ROOT,
                              timeout=600)
    return run


@pytest.fixture
def literature_yaml():
    return ROOT / 'config' / 'literature_example.yaml'
