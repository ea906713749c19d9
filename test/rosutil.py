"""
Helpers for the real-ROS tests.

A colcon-built workspace, ``ros2 run``-style executable lookup, node processes on
localhost-only DDS, spinning until a condition holds, and the ``~/samples`` stream as the
per-signal (t, value) pairs the tests compare.
"""

import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np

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


class Pairs:
    """One signal of one ``~/samples`` message, shaped like the old per-signal streams."""

    def __init__(self, t, v, stamp=None):
        self.t, self.v, self.stamp = t, v, stamp
        self.data = np.empty(2 * t.size)
        self.data[0::2], self.data[1::2] = t, v


def batch(raw):
    """Decode ``~/samples`` CDR bytes: (header stamp s, {field: array}) (the package reader)."""
    from gear_dyn_ros.bags.reader import decode_point_cloud
    return decode_point_cloud(bytes(raw))


class Samples:
    """
    The ``~/samples`` messages a test node receives, per signal.

    Subscribed serialized and decoded by the package's reader; one :class:`Pairs` a message
    and signal: ``msgs['dte'][i].data`` is ``[t0, v0, t1, ...]``.
    """

    SIGNALS = ('dte', 'dte_rate', 'contact_state', 'mesh_force')

    def __init__(self, node, ns='/gear_dyn_sim'):
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import PointCloud2
        self.msgs = {name: [] for name in self.SIGNALS}
        self.stamps = []
        node.create_subscription(PointCloud2, f'{ns}/samples', self.take,
                                 qos_profile_sensor_data, raw=True)

    def take(self, raw):
        stamp, cols = batch(raw)
        self.stamps.append(stamp)
        for name in self.SIGNALS:
            self.msgs[name].append(Pairs(cols['t'], cols[name], stamp))


def cloud_columns(msg):
    """
    Return the columns of a decoded sensor_msgs/PointCloud2, by its own fields.

    Works on what any decoder gives (mcap_ros2, rosbags, rclpy: ``fields``, ``data``,
    ``point_step``, ``width``), independently of the package's reader; float64 fields only.
    """
    data = np.frombuffer(bytes(msg.data), np.uint8)
    n = msg.width * msg.height
    assert msg.row_step == msg.point_step * msg.width
    order = '>' if msg.is_bigendian else '<'
    out = {}
    for f in msg.fields:
        assert (f.datatype, f.count) == (8, 1), f
        out[f.name] = np.ndarray((n,), order + 'f8', data, f.offset, (msg.point_step,)).copy()
    return out
