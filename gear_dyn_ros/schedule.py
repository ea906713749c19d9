"""
Stepped speed sweeps as schedules for sim_node, and the markers that describe them.

A step holds one pinion speed for ``transient + record`` whole mesh periods; the steps of a
sweep follow each other at exact mesh-period boundaries, so the ROS road integrates the
same steps as the offline sweep.  Times are simulated seconds from the reset that starts
the sweep (the static equilibrium at mesh phase 0 of the first speed).
"""

from dataclasses import asdict, dataclass

import numpy as np

from .params import ConfigError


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


def ordered(values, direction):
    """Sort values ascending ('up') or descending ('down')."""
    if direction not in ('up', 'down'):
        raise ConfigError(f'direction: invalid value {direction!r}; allowed: up, down')
    v = np.sort(np.asarray(values, dtype=float))
    return v if direction == 'up' else v[::-1]


def plan(scales, omegas, direction, transient, record, torque, t0=0.0, sweep=0,
         reverse=False):
    """
    Plan the steps of one sweep over the frequency ratios ``omegas`` from time ``t0``.

    ``scales`` (:class:`gear_dyn_ros.model.Scales` of the loaded flank) converts W to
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
