"""
Single integration steps of eq. (12) inside one contact branch.

Classical RK4 and Dormand-Prince 5(4), shared by the fixed-step and the adaptive kernels and by the
crossing search (:mod:`gear_dyn_ros.engine.events`).
"""

from .jit import kernel
from .law import _branch_coeffs, acceleration, mesh_state, P_LOAD, P_W

A21 = 1.0 / 5.0
A31, A32 = 3.0 / 40.0, 9.0 / 40.0
A41, A42, A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
A51, A52, A53, A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
A61, A62, A63 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0
A64, A65 = 49.0 / 176.0, -5103.0 / 18656.0
B1, B3, B4 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0
B5, B6 = -2187.0 / 6784.0, 11.0 / 84.0
E1, E3, E4 = 71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0
E5, E6, E7 = -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0
C2, C3, C4, C5 = 0.2, 0.3, 0.8, 8.0 / 9.0


@kernel
def rk4_core(lam, rate, dt, s, load, damping, k0, e0, de0, k1, e1, de1, k2, e2, de2):
    """
    Take one classical RK4 step in branch ``s``.

    The coefficients are given at the start (0), midpoint (1) and end (2) of the step.
    """
    a1 = acceleration(lam, rate, s, k0, e0, de0, load, damping)
    l2 = lam + 0.5 * dt * rate
    r2 = rate + 0.5 * dt * a1
    a2 = acceleration(l2, r2, s, k1, e1, de1, load, damping)
    l3 = lam + 0.5 * dt * r2
    r3 = rate + 0.5 * dt * a2
    a3 = acceleration(l3, r3, s, k1, e1, de1, load, damping)
    l4 = lam + dt * r3
    r4 = rate + dt * a3
    a4 = acceleration(l4, r4, s, k2, e2, de2, load, damping)
    new_lam = lam + dt / 6.0 * (rate + 2.0 * r2 + 2.0 * r3 + r4)
    new_rate = rate + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return new_lam, new_rate


@kernel
def rk4_free(lam, rate, phase, dt, s, p, harm):
    """RK4 step of size ``dt`` from mesh phase ``phase``, coefficients evaluated exactly."""
    w = p[P_W]
    kd0, kb0, e0, de0 = mesh_state(phase, p, harm)
    kd1, kb1, e1, de1 = mesh_state(phase + 0.5 * w * dt, p, harm)
    kd2, kb2, e2, de2 = mesh_state(phase + w * dt, p, harm)
    k0, damping = _branch_coeffs(s, kd0, kb0, p)
    k1, _ = _branch_coeffs(s, kd1, kb1, p)
    k2, _ = _branch_coeffs(s, kd2, kb2, p)
    return rk4_core(lam, rate, dt, s, p[P_LOAD], damping,
                    k0, e0, de0, k1, e1, de1, k2, e2, de2)


@kernel
def _rhs(phase, lam, rate, s, p, harm):
    kd, kb, te, dte = mesh_state(phase, p, harm)
    stiff, damping = _branch_coeffs(s, kd, kb, p)
    return rate, acceleration(lam, rate, s, stiff, te, dte, p[P_LOAD], damping)


@kernel
def dopri_step(lam, rate, phase, h, s, p, harm):
    """One Dormand-Prince step in branch s: 5th-order state and the 4th-order error."""
    w = p[P_W]
    k1l, k1r = _rhs(phase, lam, rate, s, p, harm)
    k2l, k2r = _rhs(phase + C2 * w * h, lam + h * A21 * k1l, rate + h * A21 * k1r, s, p, harm)
    k3l, k3r = _rhs(phase + C3 * w * h, lam + h * (A31 * k1l + A32 * k2l),
                    rate + h * (A31 * k1r + A32 * k2r), s, p, harm)
    k4l, k4r = _rhs(phase + C4 * w * h, lam + h * (A41 * k1l + A42 * k2l + A43 * k3l),
                    rate + h * (A41 * k1r + A42 * k2r + A43 * k3r), s, p, harm)
    k5l, k5r = _rhs(phase + C5 * w * h,
                    lam + h * (A51 * k1l + A52 * k2l + A53 * k3l + A54 * k4l),
                    rate + h * (A51 * k1r + A52 * k2r + A53 * k3r + A54 * k4r), s, p, harm)
    k6l, k6r = _rhs(phase + w * h,
                    lam + h * (A61 * k1l + A62 * k2l + A63 * k3l + A64 * k4l + A65 * k5l),
                    rate + h * (A61 * k1r + A62 * k2r + A63 * k3r + A64 * k4r + A65 * k5r),
                    s, p, harm)
    nl = lam + h * (B1 * k1l + B3 * k3l + B4 * k4l + B5 * k5l + B6 * k6l)
    nr = rate + h * (B1 * k1r + B3 * k3r + B4 * k4r + B5 * k5r + B6 * k6r)
    k7l, k7r = _rhs(phase + w * h, nl, nr, s, p, harm)
    el = h * (E1 * k1l + E3 * k3l + E4 * k4l + E5 * k5l + E6 * k6l + E7 * k7l)
    er = h * (E1 * k1r + E3 * k3r + E4 * k4r + E5 * k5r + E6 * k6r + E7 * k7r)
    return nl, nr, el, er
