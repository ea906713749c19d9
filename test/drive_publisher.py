"""
A stand-alone motor node for the drive tests: publishes sensor_msgs/JointState phases.

Run as ``python drive_publisher.py TOPIC PLAN_JSON``; PLAN_JSON is a list of phases
``{"count": n, "name": [...], "velocity": [...], "effort": [...]}`` (rad/s, N m; "nan" for a
NaN), each published ``count`` times at 50 Hz once sim_node subscribes.  Prints ``done``
when every phase went out, then keeps the last message going until stopped (SIGINT).
"""

import json
import sys
import time

import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState


def main():
    """Publish the plan."""
    topic, plan = sys.argv[1], json.loads(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('drive_publisher')
    pub = node.create_publisher(JointState, topic, qos_profile_sensor_data)
    try:
        while pub.get_subscription_count() == 0:
            rclpy.spin_once(node, timeout_sec=0.05)
        msg = None
        for phase in plan:
            for _ in range(phase['count']):
                msg = JointState(name=phase['name'],
                                 velocity=[float(v) for v in phase['velocity']],
                                 effort=[float(v) for v in phase['effort']])
                msg.header.stamp = node.get_clock().now().to_msg()
                pub.publish(msg)
                time.sleep(0.02)
        print('done', flush=True)
        while rclpy.ok():
            pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == '__main__':
    main()
