"""
sim_node benchmark: real-time CPU cost and flat-out real-time factor, while recording.

Run after ``scripts/run.sh`` has built the venv and the colcon workspace:
``.venv/bin/python benchmark/bench_node.py``.  Starts sim_node (the colcon-installed
executable) at 15,000 rpm pinion speed (3000 Hz mesh frequency with 12 teeth), 32 samples
per mesh period, recording a bag, with this process subscribed to ~/samples, ~/poincare and
~/summary; then

1. at real_time_factor 1.0: the node's CPU use (user + system time from /proc over the
   window) and the achieved real-time factor (simulated / wall time from /clock);
2. at real_time_factor 0.0 (as fast as possible): the real-time factor it sustains.
"""

import argparse
import os
from pathlib import Path
import platform
import tempfile
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

from geometry_msgs.msg import PointStamped  # noqa: E402
import rclpy  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState, PointCloud2  # noqa: E402

from gear_dyn_ros.ros.processes import NodeProcess  # noqa: E402


def cpu_seconds(pid):
    """User + system CPU seconds of a process, from /proc."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def measure(prefix, rtf, seconds, bag):
    """Run sim_node at one real-time factor; returns (achieved factor, CPU fraction)."""
    proc = NodeProcess(prefix, 'sim_node', ['initial_speed_rpm:=15000.0',
                                            f'real_time_factor:={rtf}',
                                            f'record.path:={bag}'],
                       log_path=str(bag) + '.log')
    node = rclpy.create_node('bench_node_client')
    clock = []
    received = [0]
    node.create_subscription(Clock, '/clock', clock.append, 10)
    for topic, kind in (('samples', PointCloud2), ('poincare', PointStamped),
                        ('summary', JointState)):
        node.create_subscription(kind, f'/gear_dyn_sim/{topic}',
                                 lambda m: received.__setitem__(0, received[0] + 1),
                                 qos_profile_sensor_data)
    try:
        end = time.monotonic() + 60
        while not clock and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
        t_settle = time.monotonic() + 2.0
        while time.monotonic() < t_settle:
            rclpy.spin_once(node, timeout_sec=0.01)

        def sim_now():
            return clock[-1].clock.sec + clock[-1].clock.nanosec * 1e-9
        wall0, sim0, cpu0 = time.monotonic(), sim_now(), cpu_seconds(proc.proc.pid)
        while time.monotonic() - wall0 < seconds:
            rclpy.spin_once(node, timeout_sec=0.01)
        wall = time.monotonic() - wall0
        factor = (sim_now() - sim0) / wall
        cpu = (cpu_seconds(proc.proc.pid) - cpu0) / wall
    finally:
        proc.stop()
        node.destroy_node()
    return factor, cpu, received[0]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--prefix', type=Path, default=Path('install') / 'gear_dyn_ros')
    args = parser.parse_args()
    rclpy.init()
    print(f'machine: {platform.machine()}, {os.cpu_count()} cores, Python '
          f'{platform.python_version()}; 15000 rpm, 3000 Hz mesh, 32 samples/mesh, '
          'recording, all streams subscribed')
    with tempfile.TemporaryDirectory() as tmp:
        for rtf in (1.0, 0.0):
            factor, cpu, n = measure(args.prefix.resolve(), rtf, args.seconds,
                                     Path(tmp) / f'rtf{rtf}.mcap')
            label = 'real time (1.0)' if rtf else 'flat out (0.0)'
            print(f'  {label:>16}: achieved real-time factor {factor:6.2f}, node CPU '
                  f'{cpu:6.1%} of one core, {n} stream messages received')
    rclpy.shutdown()


if __name__ == '__main__':
    main()
