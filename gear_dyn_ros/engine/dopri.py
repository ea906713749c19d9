"""
Adaptive Dormand-Prince 5(4) kernel with exact backlash-boundary location, for reference runs.

Same equation, state layout, parameter vector and sample format as
:mod:`gear_dyn_ros.engine.rk4`.  Steps are clipped so that every output sample (and so
every Poincare point) falls exactly on its mesh phase; a step whose end lies in another
contact branch is cut at the crossing instant, found by Illinois iteration on the length of
a DOPRI5 step, and integration restarts there in the new branch.
"""

import numpy as np

from .events import DOPRI5, locate
from .jit import kernel
from .law import (_boundary_between, _branch_across, _branch_coeffs, branch_of, fold_sample,
                  fourier, mesh_state, O_BRANCH, O_FORCE, O_LAM, O_RATE, O_TAU, P_W,
                  S_SWITCHES, S_T_DRIVE, X_BRANCH, X_INDEX, X_LAM, X_RATE, X_TAU)
from .steps import dopri_step


@kernel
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
            theta, nl, nr = locate(DOPRI5, lam, rate, here, step, s, boundary, g_end,
                                   -1.0, p, harm)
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


@kernel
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
