"""
Adaptive Dormand-Prince 5(4) kernel with exact branch-crossing location, for reference runs.

Same families, state layout and sample format as :mod:`gear_dyn_ros.engine.rk4`.  Steps
are clipped so that every output sample (and so every Poincare point) falls exactly on its
mesh phase; a step whose end lies in another branch is cut at the crossing instant, found
by Illinois iteration on the length of a DOPRI5 step, and integration restarts there in
the new branch.  A sample interval that needs more than :data:`MAX_DOPRI_STEPS` step
attempts (the step size collapsed) stops the run with status
:data:`~gear_dyn_ros.engine.law.DOPRI_CAP`.
"""

import numpy as np

from .events import locate_dopri
from .jit import kernel
from .law import (B_BEST, B_REST, branch_of, DOPRI_CAP, eval_output, fold_sample, FRESH, indicator,
                  M_FOLD, M_N, new_workspace, NONFINITE, O_BRANCH, O_OUT, O_STATE, O_TAU, OK,
                  output_value, S_SWITCHES, S_TIME, step_base, V_HOLD, V_STAGE, V_VEC, X_BRANCH,
                  X_INDEX, X_STATE, X_TAU)
from .rk4 import toward
from .steps import DOPRI_END, dopri_step

#: Step attempts allowed within one sample interval.
MAX_DOPRI_STEPS = 10_000_000


@kernel(refcount=False)
def _advance(y, branch, phase, length, h, w, coef, meta, rtol, atol, vals, blk, acc,
             record):
    """
    Integrate the state column of ``y`` exactly ``length`` in tau from ``phase``, in place.

    Returns the branch, the next step-size guess and a status.
    """
    n, cols = y.shape
    c = cols - 1
    nxt = blk[B_REST]
    best = blk[B_BEST]
    t = 0.0
    n_iter = 0
    while length - t > 1e-14 * length:
        n_iter += 1
        if n_iter > MAX_DOPRI_STEPS:
            return branch, h, DOPRI_CAP
        step = min(h, length - t)
        here = phase + w * t
        dopri_step(y, nxt, here, step, branch, w, coef, meta, vals, blk)
        norm = 0.0
        for i in range(n):
            scale = atol + rtol * max(abs(y[i, c]), abs(nxt[i, c]))
            norm += (vals[V_VEC, i] / scale) ** 2
        norm = np.sqrt(norm / n)
        if norm > 1.0:
            h = step * max(0.2, 0.9 * norm ** -0.2)
            continue
        base = step_base(branch, n)
        u_end = indicator(vals, V_STAGE + DOPRI_END, base, coef, meta, nxt, c)
        if not np.isfinite(u_end):
            return branch, h, NONFINITE
        branch_end = branch_of(u_end, coef, meta)
        if branch_end != branch:
            boundary, direction = toward(branch, branch_end, coef, meta)
            u0 = indicator(vals, V_STAGE, base, coef, meta, y, c)
            theta, status = locate_dopri(y, here, step, branch, boundary, u0,
                                         u_end - boundary, w, coef, meta, vals, blk)
            if status != OK:
                return branch, h, status
            if record:
                acc[S_TIME + branch] += theta
                acc[S_SWITCHES] += 1.0
            t += theta
            for i in range(n):
                y[i, c] = best[i, c]
            branch += direction
            continue
        if record:
            acc[S_TIME + branch] += step
        t += step
        for i in range(n):
            y[i, c] = nxt[i, c]
        grow = 5.0 if norm == 0.0 else min(5.0, 0.9 * norm ** -0.2)
        if step == h:
            h = step * grow
    return branch, h, OK


@kernel
def run_samples(x, n_samples, samples_per_mesh, phase0, w, coef, meta, rtol, atol, h0, out,
                poincare, acc, record):
    """
    Advance ``x`` by ``n_samples`` output samples of 1/samples_per_mesh mesh period.

    The index column of ``x`` is the sample index within the mesh period.  Samples go to
    ``out``, Poincare points (sample index 0) to ``poincare``.  Returns the counts, the
    step-size guess for the next call and a status (on a failure ``x`` holds the last
    sample's state).
    """
    n = meta[M_N]
    fold = meta[M_FOLD]
    dt = 2.0 * np.pi / (samples_per_mesh * w)
    vals, blk = new_workspace(coef, meta, 1)
    y = np.empty((n, 1))
    for i in range(n):
        y[i, 0] = x[X_STATE + i]
    j = int(x[X_INDEX])
    branch = int(x[X_BRANCH])
    n_poincare = 0
    h = h0
    tau0 = x[X_TAU]
    for i in range(n_samples):
        phase = phase0 + 2.0 * np.pi * j / samples_per_mesh
        branch, h, status = _advance(y, branch, phase, dt, h, w, coef, meta, rtol, atol, vals,
                                     blk, acc, record)
        if status != OK:
            return i, n_poincare, h, status
        j += 1
        if j == samples_per_mesh:
            j = 0
        obase = eval_output(phase0 + 2.0 * np.pi * j / samples_per_mesh, branch, FRESH, coef,
                            meta, vals, V_HOLD)
        out[i, O_TAU] = tau0 + (i + 1) * dt
        out[i, O_BRANCH] = branch
        out[i, O_OUT] = output_value(vals, V_HOLD, obase, n, y, 0)
        for r in range(n):
            out[i, O_STATE + r] = y[r, 0]
        if record:
            fold_sample(acc, y[fold, 0])
        if j == 0 and poincare.shape[0] > n_poincare:
            for r in range(n):
                poincare[n_poincare, r] = y[r, 0]
            n_poincare += 1
        x[X_TAU] = tau0 + (i + 1) * dt
        for r in range(n):
            x[X_STATE + r] = y[r, 0]
        x[X_INDEX] = j
        x[X_BRANCH] = branch
    return n_samples, n_poincare, h, OK
