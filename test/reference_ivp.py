"""
An independent reference integrator of eq. (12)-(14), for the tests.

It shares no code with the engine: the right-hand side, the Fourier series, the dead zone
and the event handling are written here again from the paper's equations, and integrated
by scipy's DOP853.  Only the *coefficients* come from the product (a model's fields), so a
bug in the engine's law, series, branch logic or crossing search cannot cancel out::

    lam'' = T - K_s(phi) f(u) - c_s (lam' - e'),   u = lam - e(phi),   phi = W tau
    f(u) = u - 1 (u > 1),  0 (|u| <= 1),  u + 1 (u < -1)
    K_+ = 1 + sum a_j cos(j phi) + b_j sin(j phi)    (drive side)
    K_- = m_b + sum p_j cos(j phi) + q_j sin(j phi)  (backside)
    e = sum c_j cos(j phi) + d_j sin(j phi),  e' = de/dtau = W de/dphi
    c_s = 2 zeta in contact; in separation 2 zeta ('always') or 0 ('contact')
"""

from dataclasses import dataclass
import math

import numpy as np
from scipy.integrate import solve_ivp


def series(coef_cos, coef_sin, phi):
    """Return sum_j a_j cos(j phi) + b_j sin(j phi) and its phi-derivative (direct sums)."""
    value = 0.0
    slope = 0.0
    for j, a in enumerate(coef_cos, start=1):
        value += a * math.cos(j * phi)
        slope -= j * a * math.sin(j * phi)
    for j, b in enumerate(coef_sin, start=1):
        value += b * math.sin(j * phi)
        slope += j * b * math.cos(j * phi)
    return value, slope


def zone(u):
    """Contact state of eq. (13): +1 for u > 1, -1 for u < -1, 0 in the dead zone."""
    return 1 if u > 1.0 else (-1 if u < -1.0 else 0)


@dataclass
class Eq12:
    """Coefficients of eq. (12) at one W, as plain numbers."""

    omega: float
    zeta: float
    load: float
    k_cos: tuple = ()
    k_sin: tuple = ()
    back_mean: float = 1.0
    back_cos: tuple = ()
    back_sin: tuple = ()
    e_cos: tuple = ()
    e_sin: tuple = ()
    damp_separation: bool = True

    @classmethod
    def of(cls, model, omega):
        """Read the coefficients from a product model's fields (nothing else of it)."""
        return cls(omega, model.damping_ratio, model.load, model.stiffness_cos,
                   model.stiffness_sin, model.back_mean, model.back_cos, model.back_sin,
                   model.te_cos, model.te_sin, model.mesh_damping == 'always')

    def te(self, tau):
        """Return e bar and de bar / d tau at time tau."""
        e, de = series(self.e_cos, self.e_sin, self.omega * tau)
        return e, self.omega * de

    def acceleration(self, tau, lam, rate, s):
        """Return lam'' of eq. (12) in contact state s."""
        phi = self.omega * tau
        e, de = self.te(tau)
        u = lam - e
        if s == 1:
            stiffness = 1.0 + series(self.k_cos, self.k_sin, phi)[0]
            restoring = u - 1.0
        elif s == -1:
            stiffness = self.back_mean + series(self.back_cos, self.back_sin, phi)[0]
            restoring = u + 1.0
        else:
            stiffness = 0.0
            restoring = 0.0
        c = 2.0 * self.zeta if (s != 0 or self.damp_separation) else 0.0
        return self.load - stiffness * restoring - c * (rate - de)

    def mesh_force(self, tau, lam, rate, s):
        """Return the dimensionless mesh force F = T - lam'' (eq. 5 over k0 b)."""
        return self.load - self.acceleration(tau, lam, rate, s)


@dataclass
class Run:
    """What the reference integration returns."""

    poincare: np.ndarray
    time_in: dict
    switches: int


def integrate(eq, y0, n_periods, skip=0, rtol=1e-12, atol=1e-13):
    """
    Integrate ``skip + n_periods`` mesh periods from y0 at tau = 0 (mesh phase 0).

    Each contact state is integrated as a smooth ODE until scipy's event location finds
    u = +-1 (terminal events with the crossing direction), then restarted in the state
    entered.  Returns the end-of-period states of the last ``n_periods`` periods, the
    time spent in each contact state over them and the number of switches there.
    """
    period = 2.0 * math.pi / eq.omega
    y = np.array(y0, dtype=float)
    s = zone(y[0] - eq.te(0.0)[0])
    tau = 0.0
    points = []
    time_in = {1: 0.0, 0: 0.0, -1: 0.0}
    switches = 0

    def events_of(state):
        out = []
        for level in (1.0, -1.0):
            if (state == 1 and level < 0) or (state == -1 and level > 0):
                continue

            def g(t, yy, level=level):
                return yy[0] - eq.te(t)[0] - level
            g.terminal = True
            # Leave a contact state inwards; leave the dead zone outwards.
            g.direction = (-1.0 if level > 0 else 1.0) if state != 0 else (
                1.0 if level > 0 else -1.0)
            out.append((g, level))
        return out

    for k in range(skip + n_periods):
        end = (k + 1) * period
        while tau < end:
            evs = events_of(s)
            sol = solve_ivp(lambda t, yy: [yy[1], eq.acceleration(t, yy[0], yy[1], s)],
                            (tau, end), y, method='DOP853', rtol=rtol, atol=atol,
                            events=[g for g, _ in evs])
            if sol.status < 0:
                raise RuntimeError(sol.message)
            hit = [i for i, t in enumerate(sol.t_events) if t.size]
            t_new = sol.t_events[hit[0]][0] if hit else end
            if k >= skip:
                time_in[s] += t_new - tau
            if hit:
                y = sol.y_events[hit[0]][0].copy()
                level = evs[hit[0]][1]
                s = 0 if s != 0 else (1 if level > 0 else -1)
                switches += k >= skip
            else:
                y = sol.y[:, -1].copy()
            tau = t_new
        if k >= skip:
            points.append(y.copy())
    return Run(np.array(points), time_in, switches)
