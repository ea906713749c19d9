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

``--baseline PREFIX`` runs another colcon install (e.g. an earlier commit built in a git
worktree) in the same run, interleaved with ours ``--repeats`` times, and prints the ratio
of the medians; ``--timer-period`` sets the node's timer period for both.
"""

import argparse
import os
from pathlib import Path
import platform
import statistics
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


def measure(prefix, rtf, seconds, bag, extra=()):
    """Run sim_node at one real-time factor; returns (achieved factor, CPU fraction)."""
    proc = NodeProcess(prefix, 'sim_node', ['initial_speed_rpm:=15000.0',
                                            f'real_time_factor:={rtf}',
                                            f'record.path:={bag}', *extra],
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
    parser.add_argument('--baseline', type=Path, default=None,
                        help='install prefix of the baseline to compare with')
    parser.add_argument('--repeats', type=int, default=1)
    parser.add_argument('--timer-period', type=float, default=None)
    args = parser.parse_args()
    rclpy.init()
    extra = [f'timer_period:={args.timer_period}'] if args.timer_period else []
    print(f'machine: {platform.machine()}, {os.cpu_count()} cores, Python '
          f'{platform.python_version()}; 15000 rpm, 3000 Hz mesh, 32 samples/mesh, '
          'recording, all streams subscribed'
          + (f', timer_period {args.timer_period} s' if extra else ''))
    roads = {'ours': args.prefix.resolve()}
    if args.baseline:
        roads['baseline'] = args.baseline.resolve()
    runs = {(name, rtf): [] for name in roads for rtf in (1.0, 0.0)}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            for name, prefix in roads.items():
                for rtf in (1.0, 0.0):
                    factor, cpu, n = measure(prefix, rtf, args.seconds,
                                             Path(tmp) / f'{name}{k}rtf{rtf}.mcap', extra)
                    runs[name, rtf].append((factor, cpu))
                    label = 'real time (1.0)' if rtf else 'flat out (0.0)'
                    print(f'  {name:>8} {label:>16}: achieved real-time factor {factor:6.2f}, '
                          f'node CPU {cpu:6.1%} of one core, {n} stream messages received',
                          flush=True)
    if args.baseline:
        cpu = {name: statistics.median(c for _, c in runs[name, 1.0]) for name in roads}
        fast = {name: statistics.median(f for f, _ in runs[name, 0.0]) for name in roads}
        print(f'medians of {args.repeats}: real-time CPU {cpu["ours"]:.1%} (baseline '
              f'{cpu["baseline"]:.1%}, ratio {cpu["baseline"] / cpu["ours"]:.2f}x less); '
              f'flat out {fast["ours"]:.1f}x real time (baseline {fast["baseline"]:.1f}x, '
              f'ratio {fast["ours"] / fast["baseline"]:.2f}x)')
    rclpy.shutdown()


if __name__ == '__main__':
    main()
