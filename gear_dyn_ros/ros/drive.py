"""
Hardware-in-the-loop input: a sensor_msgs/JointState that drives the pinion (rclpy-free).

With the parameter ``drive.topic`` set, sim_node follows a motor node or an encoder bridge:
each message's velocity (rad/s) and effort (N m) of the joint ``drive.joint`` (the first
joint when empty) become a pinion speed and torque command, exactly as a
``[rpm, torque]`` message on ``~/cmd`` does (speed ramped at ``max_speed_rate``, the same
limits; the last of ``~/cmd`` and the drive wins).

Effort is read in the sense of ``~/joint_states`` (positive along positive rotation): the
pinion torque is its component along the rotation, ``effort * sign(velocity)`` (at standstill
the sign of the flank in use), so one sim_node's ``~/joint_states`` can drive another.  A
message without effort for the joint keeps the torque in use (an encoder gives only speed).
Refused, counted and logged, with the simulation going on: a missing joint or velocity, a
non-finite value, a speed or torque beyond the node's limits.
"""

import math

from ..core.errors import ConfigError

RPM_PER_RAD_S = 30.0 / math.pi


def drive_command(names, velocity, effort, joint, direction, torque_now):
    """
    Return the (pinion rpm, torque N m) a drive message asks for, or raise ConfigError.

    ``names``, ``velocity``, ``effort``: the message's arrays; ``joint``: ``drive.joint``
    ('' = the first); ``direction``: +1 or -1, the flank in use (for the sign at
    standstill); ``torque_now``: the torque kept when the message has no effort.
    """
    names = list(names)
    if joint:
        if joint not in names:
            shown = ', '.join(repr(n) for n in names[:4]) + (', ...' if len(names) > 4 else '')
            raise ConfigError(f'drive: no joint {joint!r} in the message (names: '
                              f'[{shown}])')
        i = names.index(joint)
    else:
        i = 0
    if len(velocity) <= i:
        raise ConfigError(f'drive: no velocity for joint {joint or i!r} ({len(velocity)} '
                          'velocities)')
    v = float(velocity[i])
    if not math.isfinite(v):
        raise ConfigError(f'drive: velocity {v!r} rad/s is not finite')
    sign = 1.0 if v > 0 else -1.0 if v < 0 else float(direction)
    if len(effort) > i:
        e = float(effort[i])
        if not math.isfinite(e):
            raise ConfigError(f'drive: effort {e!r} N m is not finite')
        torque = e * sign
    else:
        torque = torque_now
    return v * RPM_PER_RAD_S, torque
