"""
Reference integration with scipy.integrate.solve_ivp, for cross-checks and benchmarks.

Each branch is integrated as a smooth ODE with terminal events at the thresholds it can
leave through (with the crossing direction), restarted at every event in the branch
entered.  Each mesh period is its own integration interval, so the Poincare points are
interval ends, not interpolated.  The right-hand side is the engine's own packed family
(:meth:`~gear_dyn_ros.engine.family.Packed.field`), so what differs is only the
integrator.
"""

import math

import numpy as np
from scipy.integrate import solve_ivp

from .models import family_of


def _branch_events(branch, packed, omega, phase0):
    """Terminal event functions for leaving ``branch``, with the branch each one enters."""
    thresholds = packed.thresholds
    g = packed.g

    def gap(level):
        def event(tau, y):
            return float(np.dot(g, y)) - packed.offset(phase0 + omega * tau) - level
        return event

    events = []
    if branch < len(thresholds):
        event = gap(thresholds[branch])
        event.terminal = True
        event.direction = 1.0
        events.append((event, branch + 1))
    if branch > 0:
        event = gap(thresholds[branch - 1])
        event.terminal = True
        event.direction = -1.0
        events.append((event, branch - 1))
    return events


def poincare_points(model, omega, n_periods, method='DOP853', rtol=1e-12, atol=1e-12,
                    y0=None, skip=0, phase0=0.0):
    """
    Poincare points of the model's family with solve_ivp.

    Integrates ``skip + n_periods`` mesh periods from ``y0`` (default: the family's initial
    state) at mesh phase ``phase0`` and returns the last ``n_periods`` end-of-period states
    as an (n_periods, n) array, plus the number of right-hand-side evaluations.
    """
    family = family_of(model)
    packed = family.pack(model, omega)
    period = 2.0 * math.pi / omega
    y = np.array(family.initial_state(model) if y0 is None else y0, dtype=float)
    branch = packed.branch(y, phase0)
    events = {k: _branch_events(k, packed, omega, phase0) for k in range(packed.n_branches)}

    def rhs(k):
        def f(tau, yy):
            return packed.field(yy, phase0 + omega * tau, k)
        return f

    funcs = {k: rhs(k) for k in range(packed.n_branches)}
    out = np.empty((n_periods, packed.n))
    nfev = 0
    tau = 0.0
    for p in range(skip + n_periods):
        t_end = (p + 1) * period
        while tau < t_end:
            sol = solve_ivp(funcs[branch], (tau, t_end), y, method=method, rtol=rtol,
                            atol=atol, events=[e for e, _ in events[branch]])
            nfev += sol.nfev
            if sol.status == 1:
                hit = next(i for i, te in enumerate(sol.t_events) if te.size)
                tau = sol.t_events[hit][0]
                y = sol.y_events[hit][0].copy()
                branch = events[branch][hit][1]
            elif sol.status == 0:
                tau = t_end
                y = sol.y[:, -1].copy()
            else:
                raise FloatingPointError(f'solve_ivp failed at tau = {tau}: {sol.message}')
        if p >= skip:
            out[p - skip] = y
    return out, nfev
