"""
The time-regime kernel: fixed RK4 steps in time at any W >= 0, crossings event-located.

Used by :meth:`gear_dyn_ros.engine.GearSolver.step_free` (slow and stopped mesh),
:meth:`~gear_dyn_ros.engine.GearSolver.align` and
:meth:`~gear_dyn_ros.engine.GearSolver.step_direct` (on the grid without tables).
"""

import numpy as np

from .jit import kernel
from .law import (bounds, branch_of, eval_output, eval_terms, HELD, indicator, indicator_rate,
                  inside, M_N, M_ROWS, M_TOP, new_workspace, NONFINITE, O_BRANCH, O_OUT, O_STATE,
                  O_TAU, OK, output_value, step_base, step_rows, TURN, V_END, V_HOLD, V_MID,
                  V_RCOS, V_ROTC, V_ROTS, V_RSIN, V_START, X_BRANCH, X_STATE, X_TAU)
from .rk4 import crossing_step
from .steps import rk4_block, rk4_cols2


@kernel
def run_free(x, phase, phase0, n_samples, n_steps, h, w, coef, meta, out, acc):
    """
    Advance ``x`` by ``n_samples`` samples of ``n_steps`` RK4 steps of size ``h`` each.

    The mesh phase starts at ``phase`` and advances by W h per step (W = ``w`` >= 0; at 0
    the coefficients stay those of ``phase``); it is kept in [phase0, phase0 + 2 pi).  The
    coefficients at the half steps come from rotating every harmonic by j W h / 2 (fresh
    from one cos/sin pair at every sample, so round-off cannot accumulate beyond one
    sample).  A step that ends in another branch is split at its crossings as in
    :func:`gear_dyn_ros.engine.rk4.run_steps`.  Samples (O_* columns) go to ``out``;
    ``acc`` only counts grazing fallbacks.  Returns the mesh phase at the end and a status
    (on a failure ``x`` holds the state at the start of the failing sample).
    """
    n = meta[M_N]
    g_row = meta[M_ROWS]
    rows = step_rows(n)
    vals, blk = new_workspace(coef, meta, 1)
    top = meta[M_TOP]
    for j in range(top):
        vals[V_ROTC, j] = np.cos((j + 1.0) * 0.5 * w * h)
        vals[V_ROTS, j] = np.sin((j + 1.0) * 0.5 * w * h)
    two_pi = 2.0 * np.pi
    y = np.empty((n, 1))
    nxt = np.empty((n, 1))
    for i in range(n):
        y[i, 0] = x[X_STATE + i]
    branch = int(x[X_BRANCH])
    tau0 = x[X_TAU]
    lo, lo_in, hi, hi_in = bounds(branch, coef, meta)
    for i in range(n_samples):
        # One cos/sin pair per sample; the recurrence fills the harmonics (as eval_terms).
        if top > 0:
            c1 = np.cos(phase)
            s1 = np.sin(phase)
            vals[V_RCOS, 0] = c1
            vals[V_RSIN, 0] = s1
            for j in range(1, top):
                vals[V_RCOS, j] = vals[V_RCOS, j - 1] * c1 - vals[V_RSIN, j - 1] * s1
                vals[V_RSIN, j] = vals[V_RSIN, j - 1] * c1 + vals[V_RCOS, j - 1] * s1
        base = step_base(branch, n)
        # The start and end slots swap roles after each step (no copies); at W = 0 the
        # coefficients are those of the sample's start in all three slots.
        s0, s2 = V_START, V_END
        restart = True
        for j in range(n_steps):
            if restart:
                eval_terms(0.0, HELD, base, base + rows, coef, meta, vals, V_START)
                if w == 0.0:
                    for r in range(base, base + rows):
                        vals[V_MID, r] = vals[V_START, r]
                        vals[V_END, r] = vals[V_START, r]
                restart = False
            if w != 0.0:
                eval_terms(0.0, TURN, base, base + rows - 2, coef, meta, vals, V_MID)
                eval_terms(0.0, TURN, base, base + rows, coef, meta, vals, s2)
            if n == 2:
                rk4_cols2(y, nxt, 0, 1, h, base, vals, s0, V_MID, s2)
            else:
                rk4_block(y, nxt, 1, h, base, vals, s0, V_MID, s2, blk)
            u1 = -vals[s2, base + rows - 2]
            for r in range(n):
                u1 += coef[g_row, r] * nxt[r, 0]
            branch_end = branch
            if not inside(u1, lo, lo_in, hi, hi_in):
                if not np.isfinite(u1):
                    return phase, NONFINITE
                branch_end = branch_of(u1, coef, meta)
                u0 = indicator(vals, s0, base, coef, meta, y, 0)
                du0 = indicator_rate(vals, s0, base, coef, meta, y, 0)
                du1 = indicator_rate(vals, s2, base, coef, meta, nxt, 0)
                for r in range(n):
                    nxt[r, 0] = y[r, 0]
                branch_end, status = crossing_step(nxt, 1, phase + w * h * j, h, branch,
                                                   branch_end, u0, du0, u1, du1, w, coef,
                                                   meta, vals, blk, acc, False)
                if status != OK:
                    return phase, status
                base = step_base(branch_end, n)
                s0, s2 = V_START, V_END
                restart = True
                lo, lo_in, hi, hi_in = bounds(branch_end, coef, meta)
            elif w != 0.0:
                s0, s2 = s2, s0
            for r in range(n):
                y[r, 0] = nxt[r, 0]
            branch = branch_end
        phase += w * h * n_steps
        if phase >= phase0 + two_pi:
            phase = phase0 + (phase - phase0) % two_pi
        obase = eval_output(0.0, branch, HELD, coef, meta, vals, V_HOLD)
        out[i, O_TAU] = tau0 + (i + 1) * n_steps * h
        out[i, O_BRANCH] = branch
        out[i, O_OUT] = output_value(vals, V_HOLD, obase, n, y, 0)
        for r in range(n):
            out[i, O_STATE + r] = y[r, 0]
        x[X_TAU] = tau0 + (i + 1) * n_steps * h
        for r in range(n):
            x[X_STATE + r] = y[r, 0]
        x[X_BRANCH] = branch
    return phase, OK
