"""
``ramp_demo``: start sim_node recording, drive it through a speed ramp, report the bag.

The main job of the README: sim_node (found as ``ros2 run`` finds it) runs the NASA 12/36
preset in real time while this driver publishes a linear pinion-speed ramp on its
``~/cmd`` topic; then the node is stopped with SIGINT, which closes the bag, and the bag is
read back with the package's bag reader to print what it holds.
"""

import argparse
import os
from pathlib import Path
import sys
import time

import numpy as np

from ..core.errors import GearDynError
from ..core.streams import TOPICS


def summarize(bag):
    """
    Read a sim_node bag back; returns a dict of counts, span and contact fractions.

    Through the package's own bag reader (:class:`~gear_dyn_ros.bags.reader.SimBagStream`),
    the one ``gear-dyn analyze`` uses: ``messages`` per topic, ``simulated_s`` (time of the
    last DTE sample), ``dte_max_m``, the contact-state fractions, ``samples`` (DTE samples
    with a contact state) and ``damage`` ('' for an intact bag).
    """
    from ..bags.reader import SimBagStream
    stream = SimBagStream(bag)
    states = np.zeros(3)
    dte_max = -np.inf
    for event in stream.events():
        if event[0] != 'samples':
            continue
        block = event[1]
        contact = block.contact[np.isfinite(block.contact)].astype(np.int64)
        states += np.bincount(contact + 1, minlength=3)
        if block.dte.size:
            dte_max = max(dte_max, float(block.dte.max()))
    stream.check()
    total = max(states.sum(), 1)
    return {'messages': dict(stream.topics), 'simulated_s': stream.last_sample or 0.0,
            'dte_max_m': dte_max, 'frac_backside': states[0] / total,
            'frac_separation': states[1] / total, 'frac_drive': states[2] / total,
            'samples': int(states.sum()), 'damage': stream.damage_text()}


def main(argv=None):
    """Run the demo; returns the exit status."""
    parser = argparse.ArgumentParser(prog='ramp_demo', description=__doc__.split('\n\n')[0])
    parser.add_argument('--bag', type=Path, default=Path('results/ramp_demo.mcap'))
    parser.add_argument('--from-rpm', type=float, default=1000.0)
    parser.add_argument('--to-rpm', type=float, default=24000.0)
    parser.add_argument('--seconds', type=float, default=12.0, help='ramp duration (wall)')
    parser.add_argument('--prefix', type=Path, default=Path('install') / 'gear_dyn_ros',
                        help='colcon install prefix of gear_dyn_ros')
    args = parser.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from .processes import NodeProcess

    if args.bag.exists():
        args.bag.unlink()
    args.bag.parent.mkdir(parents=True, exist_ok=True)
    log = args.bag.with_suffix('.log')
    node_proc = NodeProcess(args.prefix.resolve(), 'sim_node',
                            [f'record.path:={args.bag.resolve()}',
                             f'initial_speed_rpm:={args.from_rpm}',
                             'max_speed_rate:=100000.0'], log_path=log)
    rclpy.init()
    node = rclpy.create_node('ramp_demo')
    pub = node.create_publisher(Float64MultiArray, f"/gear_dyn_sim/{TOPICS['cmd'].name}", 10)
    try:
        end = time.monotonic() + 60
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            if not node_proc.alive():
                print(f'sim_node exited:\n{node_proc.log()}', file=sys.stderr)
                return 1
            rclpy.spin_once(node, timeout_sec=0.1)
        if pub.get_subscription_count() == 0:
            print('sim_node did not come up within 60 s', file=sys.stderr)
            return 1
        print(f'ramping the pinion from {args.from_rpm:.0f} to {args.to_rpm:.0f} rpm in '
              f'{args.seconds:.0f} s (real time), recording to {args.bag}')
        t0 = time.monotonic()
        while (elapsed := time.monotonic() - t0) < args.seconds:
            rpm = args.from_rpm + (args.to_rpm - args.from_rpm) * elapsed / args.seconds
            pub.publish(Float64MultiArray(data=[rpm, 537.12]))
            rclpy.spin_once(node, timeout_sec=0.1)
        pub.publish(Float64MultiArray(data=[args.to_rpm, 537.12]))
        rclpy.spin_once(node, timeout_sec=0.5)
    finally:
        status = node_proc.stop()
        node.destroy_node()
        rclpy.shutdown()
    if status != 0:
        print(f'sim_node exited with {status}; log: {log}', file=sys.stderr)
        return 1
    try:
        s = summarize(args.bag)
    except GearDynError as exc:
        print(f'ramp_demo: error: {exc}', file=sys.stderr)
        return 1
    size_mb = args.bag.stat().st_size / 1e6
    print(f'bag: {args.bag.resolve()} ({size_mb:.1f} MB, '
          f"{sum(s['messages'].values())} messages, {s['samples']} samples, "
          f"{s['simulated_s']:.2f} s simulated)")
    print(f"contact: drive {s['frac_drive']:.1%}, separation {s['frac_separation']:.1%}, "
          f"backside {s['frac_backside']:.1%}; max DTE {s['dte_max_m'] * 1e6:.1f} um")
    if s['damage']:
        print(f"warning: {s['damage']}", file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
