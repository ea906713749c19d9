"""
Reference integration with scipy.integrate.solve_ivp, for cross-checks and benchmarks.

Each contact branch is integrated as a smooth ODE with terminal events at the boundaries
it can leave through (u = +1, u = -1, with the crossing direction), restarted at every
event in the branch entered.  Each mesh period is its own integration interval, so the
Poincare points are interval ends, not interpolated.  The right-hand side is the engine's
own backlash law (:mod:`gear_dyn_ros.engine.law`), so what differs is only the integrator.
"""

import math

import numpy as np
from scipy.integrate import solve_ivp

from .law import _branch_across, _branch_coeffs, acceleration, branch_of, fourier, P_LOAD
from .law import mesh_state


def _branch_events(s, omega, harm):
    """Terminal event functions for leaving branch s, with their boundaries."""
    def gap(boundary):
        def g(tau, y, phase_start, tau_start):
            te, _ = fourier(phase_start + omega * (tau - tau_start), harm[4], harm[5])
            return y[0] - te - boundary
        return g

    events = []
    if s >= 0:
        g = gap(1.0)
        g.terminal = True
        g.direction = -1.0 if s == 1 else 1.0
        events.append((g, 1.0))
    if s <= 0:
        g = gap(-1.0)
        g.terminal = True
        g.direction = 1.0 if s == -1 else -1.0
        events.append((g, -1.0))
    return events


def poincare_points(model, omega, n_periods, method='DOP853', rtol=1e-12, atol=1e-12,
                    y0=None, skip=0, phase0=0.0):
    """
    Poincare points of eq. (12) with solve_ivp.

    Integrates ``skip + n_periods`` mesh periods from ``y0`` (default static equilibrium)
    at mesh phase ``phase0`` and returns the last ``n_periods`` end-of-period states as an
    (n_periods, 2) array, plus the number of right-hand-side evaluations.
    """
    p = model.kernel_params(omega)
    harm = model.harmonics()
    period = 2.0 * math.pi / omega
    y = np.array([model.static_dte(), 0.0] if y0 is None else y0, dtype=float)
    s = branch_of(y[0] - fourier(phase0, harm[4], harm[5])[0])
    events = {b: _branch_events(b, omega, harm) for b in (-1, 0, 1)}

    def rhs(s_now):
        def f(tau, yy, phase_start, tau_start):
            kd, kb, te, dte = mesh_state(phase_start + omega * (tau - tau_start), p, harm)
            stiff, damping = _branch_coeffs(s_now, kd, kb, p)
            return [yy[1], acceleration(yy[0], yy[1], s_now, stiff, te, dte, p[P_LOAD],
                                        damping)]
        return f

    funcs = {b: rhs(b) for b in (-1, 0, 1)}
    out = np.empty((n_periods, 2))
    nfev = 0
    tau = 0.0
    for k in range(skip + n_periods):
        t_end = (k + 1) * period
        while tau < t_end:
            sol = solve_ivp(funcs[s], (tau, t_end), y, method=method, rtol=rtol, atol=atol,
                            events=[g for g, _ in events[s]], args=(phase0, 0.0))
            nfev += sol.nfev
            if sol.status == 1:
                hit = next(i for i, te in enumerate(sol.t_events) if te.size)
                tau = sol.t_events[hit][0]
                y = sol.y_events[hit][0].copy()
                s = _branch_across(s, events[s][hit][1])
            elif sol.status == 0:
                tau = t_end
                y = sol.y[:, -1].copy()
            else:
                raise FloatingPointError(f'solve_ivp failed at tau = {tau}: {sol.message}')
        if k >= skip:
            out[k - skip] = y
    return out, nfev
