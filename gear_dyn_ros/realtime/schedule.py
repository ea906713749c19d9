"""
Stepped speed sweeps as schedules for sim_node, and the markers that describe them.

A step holds one pinion speed for ``transient + record`` whole mesh periods; the steps of a
sweep follow each other at exact mesh-period boundaries, so the ROS road integrates the
same steps as the offline sweep.  Times are simulated seconds from the reset that starts
the sweep (the static equilibrium at mesh phase 0 of the first speed).

A schedule sent to sim_node (:func:`check_schedule`, used by
:meth:`gear_dyn_ros.realtime.simulation.RealtimeSimulation.schedule`) holds at most
:data:`MAX_SCHEDULED` waiting entries (a sweep of 0.01 steps in W over 0.2 ... 3.5 has 331;
checking and queueing 10,000 takes a few milliseconds) with times at most
:data:`HORIZON_S` after the current simulated time: 31.7 years, more than any run, while
the clock in nanoseconds (stamps and bags) stays far inside int64 and an entry still
resolves its mesh period in float64.  Entries already in the past are accepted: they apply
at once (see the realtime module).
"""

from dataclasses import asdict, dataclass
import itertools
import math

import numpy as np

from ..core.errors import ConfigError
from ..core.settings import ordered

#: Largest number of scheduled entries waiting at a time.
MAX_SCHEDULED = 10_000
#: Largest t_apply - now accepted, simulated seconds.
HORIZON_S = 1e9
#: Number types accepted in a schedule entry (bool is not one of them).
_NUMBERS = frozenset((int, float, np.float64, np.float32, np.int64, np.int32))


def _to_float(v):
    """Return float(v), or nan for an integer beyond float range (refused as not finite)."""
    try:
        return float(v)
    except OverflowError:
        return math.nan


def check_schedule(items, now, last=-math.inf, queued=0):
    """
    Check the shape, size and times of (t_apply, rpm, torque) entries; returns an array.

    ``now`` is the current simulated time, ``last`` the time of the last entry already
    queued and ``queued`` how many wait.  Refuses (ConfigError, naming the entry) more than
    :data:`MAX_SCHEDULED` in all, anything but triples of finite numbers, times that
    decrease (from ``last`` on) and times beyond now + :data:`HORIZON_S`.  The work is
    bounded: the size is checked before anything else, the rest is vectorized.  Returns an
    (n, 3) float array; speeds and torques are the caller's to check.
    """
    try:
        n = len(items)
    except TypeError:
        raise ConfigError(f'cmd: invalid schedule {type(items).__name__}; allowed: a list of '
                          '(t_apply, rpm, torque) triples') from None
    if n + queued > MAX_SCHEDULED:
        raise ConfigError(f'cmd: {n} scheduled entries with {queued} waiting; allowed: at '
                          f'most {MAX_SCHEDULED} waiting in all')
    if n == 0:
        return np.empty((0, 3))
    for i, row in enumerate(items):
        if type(row) not in (tuple, list) or len(row) != 3 or not (
                type(row[0]) in _NUMBERS and type(row[1]) in _NUMBERS
                and type(row[2]) in _NUMBERS):
            raise ConfigError(f'cmd: entry {i} {row!r} is not a triple of numbers; allowed: '
                              '(t_apply, rpm, torque)')
    try:
        table = np.fromiter(itertools.chain.from_iterable(items), float,
                            count=3 * n).reshape(n, 3)
    except OverflowError:
        table = np.array([[_to_float(v) for v in row] for row in items])
    bad = ~np.isfinite(table).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ConfigError(f'cmd time: invalid value {tuple(table[i])!r} in entry {i}; '
                          'allowed: finite numbers')
    t = table[:, 0]
    order = np.empty(n, dtype=bool)
    order[0] = t[0] >= last
    order[1:] = t[1:] >= t[:-1]
    if not order.all():
        i = int(np.argmin(order))
        raise ConfigError(f'cmd time: invalid value {t[i]!r} in entry {i}; allowed: finite, '
                          'not decreasing')
    horizon = now + HORIZON_S
    if t[-1] > horizon:
        i = int(np.argmax(t > horizon))
        raise ConfigError(f'cmd time: invalid value {t[i]!r} s in entry {i}; allowed: at most '
                          f'{HORIZON_S:g} s after the simulated time {now!r} s, i.e. <= '
                          f'{horizon!r} s')
    return table


@dataclass
class Step:
    """One step: its W, pinion speed, torque and its simulated-time window."""

    sweep: int
    direction: str
    index: int
    omega: float
    rpm: float
    torque: float
    transient: int
    record: int
    t_start: float
    t_record: float
    t_end: float

    def marker(self, **extra):
        """Return the JSON-able marker of this step (``type: step``)."""
        out = {'type': 'step', **asdict(self)}
        out.update(extra)
        return out


def plan(scales, omegas, direction, transient, record, torque, t0=0.0, sweep=0,
         reverse=False):
    """
    Plan the steps of one sweep over the frequency ratios ``omegas`` from time ``t0``.

    ``scales`` (:class:`gear_dyn_ros.core.model.Scales` of the loaded flank) converts W to
    pinion rpm; ``reverse`` makes the speeds negative (reverse-flank motion).
    """
    steps = []
    t = t0
    sign = -1.0 if reverse else 1.0
    for i, w in enumerate(ordered(omegas, direction)):
        rpm = sign * scales.pinion_rpm(float(w))
        period = 60.0 / (scales.teeth_p * abs(rpm))
        t_record = t + transient * period
        t_end = t_record + record * period
        steps.append(Step(sweep, direction, i, float(w), rpm, torque, transient, record, t,
                          t_record, t_end))
        t = t_end
    return steps


def command_schedule(steps):
    """Build the cmd data [rpm, torque, t_apply, ...] of every step after the first."""
    data = []
    for s in steps[1:]:
        data += [s.rpm, s.torque, s.t_start]
    return data
