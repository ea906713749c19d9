"""Shared fixtures: paths, a small dimensionless case, a CLI runner in a subprocess."""

import os
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def run_cli():
    """Run ``python -m gear_dyn_ros.app.cli ARGS`` in a subprocess; returns CompletedProcess."""
    def run(*args, cwd=None):
        env = dict(os.environ)
        env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
        return subprocess.run([sys.executable, '-m', 'gear_dyn_ros.app.cli', *map(str, args)],
                              capture_output=True, text=True, env=env, cwd=cwd or ROOT,
                              timeout=600)
    return run


@pytest.fixture
def literature_yaml():
    return ROOT / 'config' / 'literature_example.yaml'


# Every ROS process of this test run stays on this machine, in its own DDS domain.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 200))
os.environ.pop('RMW_IMPLEMENTATION', None)


@pytest.fixture(scope='session')
def ros_prefix(tmp_path_factory):
    """Build this package with colcon into a temporary workspace; its install prefix."""
    from rosutil import colcon_build
    return colcon_build(tmp_path_factory.mktemp('ws'))


@pytest.fixture
def ros_client():
    """Give a test-side rclpy node in its own Context, and its executor."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('gear_dyn_test_client', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


@pytest.fixture
def start_node(ros_prefix, tmp_path):
    """Start sim_node processes (stopped with SIGINT at teardown)."""
    from rosutil import NodeProcess
    started = []

    def start(*params, executable='sim_node'):
        proc = NodeProcess(ros_prefix, executable, params,
                           log_path=tmp_path / f'{executable}_{len(started)}.log')
        started.append(proc)
        return proc
    yield start
    for proc in started:
        proc.stop()
