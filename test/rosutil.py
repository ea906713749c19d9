"""
Helpers for the real-ROS tests.

A colcon-built workspace, ``ros2 run``-style executable lookup, node processes on
localhost-only DDS, and spinning until a condition holds.
"""

import os
from pathlib import Path
import subprocess
import sys
import time

from gear_dyn_ros.ros.processes import NodeProcess, PACKAGE, ros2_run_resolve  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]


def colcon_build(workspace):
    """colcon-build this package into ``workspace``; returns the install prefix."""
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, PATH=f'{bin_dir}{os.pathsep}{os.environ.get("PATH", "")}')
    r = subprocess.run([str(bin_dir / 'colcon'), '--log-base', str(workspace / 'log'), 'build',
                        '--base-paths', str(ROOT), '--build-base', str(workspace / 'build'),
                        '--install-base', str(workspace / 'install')],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return workspace / 'install' / PACKAGE


def spin_until(executor, condition, timeout=20.0, step=0.02):
    """Spin ``executor`` until ``condition()`` is true; returns whether it became true."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        executor.spin_once(timeout_sec=step)
    return condition()
