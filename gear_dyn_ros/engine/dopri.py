"""
Adaptive Dormand-Prince 5(4) kernel with exact backlash-boundary location, for reference runs.

Same equation, state layout, parameter vector and sample format as
:mod:`gear_dyn_ros.engine.kernels`.  Steps are clipped so that every output sample (and so
every Poincare point) falls exactly on its mesh phase; a step whose end lies in another
contact branch is cut at the crossing instant, found by Illinois iteration on the length of
a DOPRI5 step, and integration restarts there in the new branch.
"""

from numba import njit
import numpy as np

from .law import (_boundary_between, _branch_across, _branch_coeffs, acceleration,
                  branch_of, fold_sample, fourier, illinois_point, illinois_start,
                  illinois_update, mesh_state, O_BRANCH, O_FORCE, O_LAM, O_RATE, O_TAU,
                  P_LOAD, P_W, S_SWITCHES, S_T_DRIVE, X_BRANCH, X_INDEX, X_LAM, X_RATE,
                  X_TAU)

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


@njit(cache=True)
def _rhs(phase, lam, rate, s, p, harm):
    kd, kb, te, dte = mesh_state(phase, p, harm)
    stiff, damping = _branch_coeffs(s, kd, kb, p)
    return rate, acceleration(lam, rate, s, stiff, te, dte, p[P_LOAD], damping)


@njit(cache=True)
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


@njit(cache=True)
def _gap(lam, rate, phase, theta, s, boundary, p, harm):
    nl, nr, _, _ = dopri_step(lam, rate, phase, theta, s, p, harm)
    te, _ = fourier(phase + p[P_W] * theta, harm[4], harm[5])
    return nl - te - boundary, nl, nr


@njit(cache=True)
def _locate(lam, rate, phase, width, s, boundary, g_end, p, harm):
    """Illinois iteration for the crossing instant inside a DOPRI5 step (as in rk4)."""
    a = 0.0
    fa = illinois_start(lam - fourier(phase, harm[4], harm[5])[0], boundary, g_end)
    b = width
    fb = g_end
    side = 0
    best_l = lam
    best_r = rate
    for _ in range(100):
        c = illinois_point(a, fa, b, fb)
        fc, cl, cr = _gap(lam, rate, phase, c, s, boundary, p, harm)
        if fc == 0.0:
            return c, cl, cr
        a, fa, b, fb, side, left = illinois_update(a, fa, b, fb, side, c, fc)
        if left:
            best_l = cl
            best_r = cr
        if b - a <= 4e-16 * width:
            break
    return a, best_l, best_r


@njit(cache=True)
def _advance(lam, rate, s, phase, length, h, p, harm, rtol, atol, acc, record):
    """Integrate exactly ``length`` in tau from ``phase``; returns state, branch, next h."""
    w = p[P_W]
    t = 0.0
    n_iter = 0
    while length - t > 1e-14 * length:
        n_iter += 1
        if n_iter > 10_000_000:
            break
        step = min(h, length - t)
        here = phase + w * t
        nl, nr, el, er = dopri_step(lam, rate, here, step, s, p, harm)
        sl = atol + rtol * max(abs(lam), abs(nl))
        sr = atol + rtol * max(abs(rate), abs(nr))
        err = np.sqrt(0.5 * ((el / sl) ** 2 + (er / sr) ** 2))
        if err > 1.0:
            h = step * max(0.2, 0.9 * err ** -0.2)
            continue
        te, _ = fourier(here + w * step, harm[4], harm[5])
        s_end = branch_of(nl - te)
        if s_end != s:
            boundary = _boundary_between(s, s_end)
            g_end = nl - te - boundary
            theta, nl, nr = _locate(lam, rate, here, step, s, boundary, g_end, p, harm)
            if record:
                acc[S_T_DRIVE + 1 - s] += theta
                acc[S_SWITCHES] += 1.0
            t += theta
            lam = nl
            rate = nr
            s = _branch_across(s, boundary)
            continue
        if record:
            acc[S_T_DRIVE + 1 - s] += step
        t += step
        lam = nl
        rate = nr
        grow = 5.0 if err == 0.0 else min(5.0, 0.9 * err ** -0.2)
        if step == h:
            h = step * grow
    return lam, rate, s, h


@njit(cache=True)
def run_samples(x, n_samples, samples_per_mesh, phase0, p, harm, rtol, atol, h0,
                out, poincare, acc, record):
    """
    Advance ``x`` by ``n_samples`` output samples of 1/samples_per_mesh mesh period.

    The index column of ``x`` is the sample index within the mesh period.  Samples go to
    ``out``, Poincare points (sample index 0) to ``poincare``.  Returns the counts and the
    step-size guess for the next call.
    """
    dt = 2.0 * np.pi / (samples_per_mesh * p[P_W])
    lam = x[X_LAM]
    rate = x[X_RATE]
    j = int(x[X_INDEX])
    s = int(x[X_BRANCH])
    n_poincare = 0
    h = h0
    for i in range(n_samples):
        phase = phase0 + 2.0 * np.pi * j / samples_per_mesh
        lam, rate, s, h = _advance(lam, rate, s, phase, dt, h, p, harm, rtol, atol, acc,
                                   record)
        j += 1
        if j == samples_per_mesh:
            j = 0
        tau = x[X_TAU] + (i + 1) * dt
        kd, kb, te, dte = mesh_state(phase0 + 2.0 * np.pi * j / samples_per_mesh, p, harm)
        stiff, damping = _branch_coeffs(s, kd, kb, p)
        o = out[i]
        o[O_TAU] = tau
        o[O_LAM] = lam
        o[O_RATE] = rate
        o[O_BRANCH] = s
        o[O_FORCE] = stiff * abs(s) * (lam - te - s) + damping * (rate - dte)
        if record:
            fold_sample(acc, lam)
        if j == 0 and poincare.shape[0] > n_poincare:
            poincare[n_poincare, 0] = lam
            poincare[n_poincare, 1] = rate
            n_poincare += 1
    x[X_TAU] += n_samples * dt
    x[X_LAM] = lam
    x[X_RATE] = rate
    x[X_INDEX] = j
    x[X_BRANCH] = s
    return n_samples, n_poincare, h
