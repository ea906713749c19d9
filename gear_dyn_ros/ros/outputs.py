"""
The messages of one sim_node tick, as exact CDR bytes: samples, Poincare points, summary.

rclpy-free (the bytes are published as they are and written to the bag unchanged, so what a
subscriber gets and what the bag holds are the same bytes).  Topics, types and fields are
those of :data:`gear_dyn_ros.core.streams.TOPICS`:

- :func:`samples_cdr`: ``~/samples``, one sensor_msgs/PointCloud2 of every sample of the tick
  (the fields of :data:`~gear_dyn_ros.core.streams.SAMPLE_FIELDS`, stamped at the first
  sample).
- :class:`PoincareSampler`: which section crossings of a tick go out on ``~/poincare``
  (geometry_msgs/PointStamped: x = W, y = DTE in m, z = DTE rate in m/s, stamped at the
  crossing).  On average ``poincare_rate`` points per second of *wall* time, so that what a
  plot receives does not grow with the real-time factor or the speed (12,000 crossings per
  simulated second at 60,000 rpm); chosen at random among the tick's crossings, not every
  k-th, because a fixed stride aliases with a periodic response (at 1000 rpm a 100 Hz tick
  holds exactly two mesh periods, and every second crossing of a period-2 orbit is the same
  branch: the plot would show one branch).  Below W_low (time-sampled) there is no section.
- :func:`summary_cdr`: ``~/summary``, sensor_msgs/JointState used as a stamped named array
  (``name[i]``/``position[i]``: :data:`~gear_dyn_ros.core.streams.SUMMARY_FIELDS`), which
  PlotJuggler shows as ``/gear_dyn_sim/summary/<name>/position`` and Foxglove as
  ``.position[i]``.
"""

import functools
import math
import struct

import numpy as np

from ..bags.writer import encoder, point_cloud_cdr
from ..core.streams import JOINT_STATE, POINT_STAMPED, SAMPLE_FIELDS, SUMMARY_FIELDS
from ..core.timebase import to_stamp

SUMMARY_NAMES = [f.path for f in SUMMARY_FIELDS]
_ENCODERS = {}


def cdr(msg_type, fields):
    """Return the exact CDR bytes of a message given as plain data (encoders cached)."""
    if msg_type not in _ENCODERS:
        _ENCODERS[msg_type] = encoder(msg_type)
    return _ENCODERS[msg_type].encode(fields)


def stamp(t):
    """Return a header stamp dict of the simulated time ``t`` (s)."""
    sec, nanosec = to_stamp(t)
    return {'sec': sec, 'nanosec': nanosec}


class Template:
    """
    A stamped message whose layout never changes: encoded once, its numbers patched in.

    ``build(marks)`` returns the message (plain data) with the float64 values to be filled
    in given as the markers ``marks``; the encoder (:func:`cdr`) writes it once and the
    markers' offsets are looked up, so the layout is the encoder's, not worked out by hand.
    Every message here has a header first, so its stamp is at byte 4.  Filling in costs a
    few microseconds instead of a walk through the definition.
    """

    def __init__(self, msg_type, n_values, build):
        marks = [-1.0e-300 * (k + 1) for k in range(n_values)]
        raw = cdr(msg_type, build(marks))
        self.raw = raw
        self.offsets = [raw.index(struct.pack('<d', m)) for m in marks]
        first = self.offsets[0]
        self.contiguous = self.offsets == list(range(first, first + 8 * n_values, 8))

    def fill(self, t, values):
        """Return the message stamped at simulated ``t`` (s) with ``values`` in order."""
        buf = bytearray(self.raw)
        struct.pack_into('<iI', buf, 4, *to_stamp(t))
        if self.contiguous:
            struct.pack_into(f'<{len(values)}d', buf, self.offsets[0], *values)
        else:
            for at, value in zip(self.offsets, values):
                struct.pack_into('<d', buf, at, value)
        return bytes(buf)


@functools.lru_cache(maxsize=None)
def template(name):
    """Return the :class:`Template` of 'poincare', 'summary' or 'joint' (built at first use)."""
    if name == 'poincare':
        return Template(POINT_STAMPED, 3, lambda m: {
            'header': {'frame_id': ''}, 'point': {'x': m[0], 'y': m[1], 'z': m[2]}})
    if name == 'summary':
        return Template(JOINT_STATE, len(SUMMARY_NAMES), lambda m: {
            'header': {'frame_id': ''}, 'name': SUMMARY_NAMES, 'position': m})
    return Template(JOINT_STATE, 6, lambda m: {
        'header': {'frame_id': ''}, 'name': ['pinion', 'gear'], 'position': m[0:2],
        'velocity': m[2:4], 'effort': m[4:6]})


def samples_cdr(out):
    """Return the PointCloud2 bytes of every sample of an Output (stamped at the first)."""
    return point_cloud_cdr(to_stamp(out.time[0]),
                           [(f.path, getattr(out, f.source)) for f in SAMPLE_FIELDS])


def poincare_cdr(t, omega, dte, rate):
    """Return the PointStamped bytes of one section crossing."""
    return template('poincare').fill(t, (float(omega), float(dte), float(rate)))


def contact_counts(out):
    """Return the samples of an Output in backside (-1), separation (0) and drive (+1) contact."""
    return np.bincount(out.contact.astype(np.int64) + 1, minlength=3)


def summary_values(out, counts, omega, speed_rad_s, torque_nm):
    """Return the values of :data:`SUMMARY_NAMES` for an Output with samples."""
    dte = out.dte
    n = dte.size
    # Not np.dot: a BLAS call, which spreads 20,000 values over threads and measured
    # 9 ms a tick flat out on 2 busy cores; numpy's own sum takes 20 us.
    return [float(omega), float(speed_rad_s), float(torque_nm), float(dte.min()),
            float(dte.max()), float(dte.mean()), math.sqrt(float(np.square(dte).sum()) / n),
            counts[2] / n, counts[1] / n, counts[0] / n, float(n)]


def summary_cdr(out, counts, omega, speed_rad_s, torque_nm):
    """
    Return the JointState bytes of the tick's summary (stamped at the last sample).

    ``counts``: :func:`contact_counts` of ``out`` (the node needs them anyway).
    """
    return template('summary').fill(
        out.time[-1], summary_values(out, counts, omega, speed_rad_s, torque_nm))


def joint_cdr(out):
    """Return the JointState bytes of the pinion and gear at the last sample."""
    values = [float(v) for v in (*out.angle, *out.speed, *out.torque)]
    return template('joint').fill(out.time[-1], values)


def clock_cdr(t):
    """Return the rosgraph_msgs/Clock bytes of the simulated time ``t`` (s)."""
    return b'\x00\x01\x00\x00' + struct.pack('<iI', *to_stamp(t))


class PoincareSampler:
    """
    Pick the section crossings to publish: ``rate`` per wall second on average, at random.

    Credit accrues at ``rate`` per wall second and each point published spends one; it is
    capped at one second's worth (plus one point), so a stretch without crossings (paused,
    time-sampled) is not paid back as a burst.
    """

    def __init__(self, rate, seed=0):
        self.rate = rate
        self.credit = 0.0
        self.rng = np.random.default_rng(seed)

    def pick(self, wall, candidates):
        """Return the (sorted) indices into ``candidates`` to publish after ``wall`` s."""
        self.credit = min(self.credit + self.rate * wall, self.rate + 1.0)
        k = min(len(candidates), int(self.credit))
        if k <= 0:
            return np.zeros(0, np.int64)
        self.credit -= k
        if k == len(candidates):
            return np.arange(k)
        if k == 1:  # the usual case, ten times cheaper than choice
            return np.array([self.rng.integers(len(candidates))])
        return np.sort(self.rng.choice(len(candidates), size=k, replace=False))
