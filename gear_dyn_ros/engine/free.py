"""
The time-regime kernel: fixed RK4 steps in time at any W >= 0, crossings event-located.

Used by :meth:`gear_dyn_ros.engine.GearSolver.step_free` (slow and stopped mesh),
:meth:`~gear_dyn_ros.engine.GearSolver.align` and
:meth:`~gear_dyn_ros.engine.GearSolver.step_direct` (on the grid without tables).
"""

import numpy as np

from .jit import kernel
from .law import (bounds, branch_of, eval_output, eval_terms, HELD, indicator, indicator_rate,
                  inside, M_BRANCHES, M_ENTRIES, M_HARM, M_N, M_NH, M_ROWS, M_START, M_TERMS,
                  M_TOP, new_workspace, NONFINITE, O_BRANCH, O_OUT, O_STATE, O_TAU, OK,
                  output_value, step_base, step_rows, TURN, V_END, V_HOLD, V_MID, V_RCOS,
                  V_ROTC, V_ROTS, V_RSIN, V_START, X_BRANCH, X_STATE, X_TAU)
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


@kernel
def run_free2(x, phase, phase0, n_samples, n_steps, h, w, coef, meta, out, acc):
    """
    :func:`run_free` for n = 2, the steps written out (the same arithmetic, bit for bit).

    The coefficient evaluation of :func:`~gear_dyn_ros.engine.law.eval_terms` (rotation,
    series four at a time, terms) and the RK4 step of
    :func:`~gear_dyn_ros.engine.steps.rk4_cols2` are inlined into the step loop, and the
    state is held in scalars; the rotation of the harmonics runs inside the first series
    group's pass, and entries whose terms all multiply constant series are set once per
    restart and skipped at the midpoint and end passes.  Measured (bench_parity, NASA):
    1.5-1.65 times faster than :func:`run_free` with n = 2.  Crossings and the samples'
    outputs go through the shared kernels as there; :func:`run_free` stays the reference
    (the test ties the two bit for bit) and the loop for other state sizes.
    """
    n = 2
    g_row = meta[M_ROWS]
    rows = step_rows(n)
    vals, blk = new_workspace(coef, meta, 1)
    top = meta[M_TOP]
    width = meta[M_HARM]
    n_rows = meta[M_ROWS]
    nh = meta[M_NH]
    crow = n_rows + 2
    start = meta[M_START]
    n_terms = meta[start + meta[M_ENTRIES]]
    te = meta[M_TERMS]
    tp = te + n_terms
    tq = tp + n_terms
    for j in range(top):
        vals[V_ROTC, j] = np.cos((j + 1.0) * 0.5 * w * h)
        vals[V_ROTS, j] = np.sin((j + 1.0) * 0.5 * w * h)
    # Local copies: the term tables, the series' harmonics and the pool.
    tc = np.empty(n_terms)
    tpa = np.empty(n_terms, dtype=np.int64)
    tqa = np.empty(n_terms, dtype=np.int64)
    tea = np.empty(n_terms, dtype=np.int64)
    for t in range(n_terms):
        tc[t] = coef[crow, t]
        tpa[t] = meta[tp + t]
        tqa[t] = meta[tq + t]
        tea[t] = meta[te + t]
    pool = np.zeros(n_rows)
    # Per branch, the terms of the block's entries that vary with the phase (an entry
    # whose terms all multiply constant series keeps its value from the restart on):
    # live[k, :n_mid[k]] those of [A_k | b_k], live[k, :n_all[k]] with h and dh/dtau.
    nb = meta[M_BRANCHES]
    live = np.zeros((nb, max(n_terms, 1)), dtype=np.int64)
    n_mid = np.zeros(nb, dtype=np.int64)
    n_all = np.zeros(nb, dtype=np.int64)
    for k in range(nb):
        cnt = 0
        for e in range(k * rows, (k + 1) * rows):
            ta = meta[start + e]
            tb = meta[start + e + 1]
            varying = False
            for t in range(ta, tb):
                if meta[nh + tpa[t]] > 0 or meta[nh + tqa[t]] > 0:
                    varying = True
            if varying:
                for t in range(ta, tb):
                    live[k, cnt] = t
                    cnt += 1
            if e == (k + 1) * rows - 3:
                n_mid[k] = cnt
        n_all[k] = cnt
    # The harmonics and the rotation; the series' coefficients by group, harmonic, then
    # [cos of the four series, sin of the four series] (contiguous for the inner loop).
    hc = np.zeros(max(top, 1))
    hs = np.zeros(max(top, 1))
    rotc = np.zeros(max(top, 1))
    rots = np.zeros(max(top, 1))
    for k in range(top):
        rotc[k] = vals[V_ROTC, k]
        rots[k] = vals[V_ROTS, k]
    sco = np.zeros((n_rows // 4, max(top, 1), 8))
    for p in range(n_rows):
        for k in range(meta[nh + p]):
            sco[p // 4, k, p % 4] = coef[p, 1 + k]
            sco[p // 4, k, 4 + p % 4] = coef[p, 1 + width + k]
    two_pi = 2.0 * np.pi
    g0 = coef[g_row, 0]
    g1 = coef[g_row, 1]
    y = np.empty((n, 1))
    nxt = np.empty((n, 1))
    x0 = x[X_STATE]
    x1 = x[X_STATE + 1]
    branch = int(x[X_BRANCH])
    tau0 = x[X_TAU]
    lo, lo_in, hi, hi_in = bounds(branch, coef, meta)
    for i in range(n_samples):
        if top > 0:
            c1 = np.cos(phase)
            s1 = np.sin(phase)
            hc[0] = c1
            hs[0] = s1
            for j in range(1, top):
                hc[j] = hc[j - 1] * c1 - hs[j - 1] * s1
                hs[j] = hs[j - 1] * c1 + hc[j - 1] * s1
        base = step_base(branch, n)
        s0, s2 = V_START, V_END
        restart = True
        for j in range(n_steps):
            # Passes: 0 the start (HELD, after a restart), 1 the midpoint, 2 the end (TURN).
            for ev in range(3):
                turn = False
                if ev == 0:
                    if not restart:
                        continue
                    slot = V_START
                    e1 = base + rows
                else:
                    if restart:
                        # The restart's values in all three slots: the constant entries
                        # keep them (at W = 0 every entry does).
                        for r in range(base, base + rows):
                            vals[V_MID, r] = vals[V_START, r]
                            vals[V_END, r] = vals[V_START, r]
                        restart = False
                    if w == 0.0:
                        break
                    slot = V_MID if ev == 1 else s2
                    e1 = base + rows - 2 if ev == 1 else base + rows
                    turn = True
                for p in range(0, n_rows, 4):
                    a0 = coef[p, 0]
                    a1 = coef[p + 1, 0]
                    a2 = coef[p + 2, 0]
                    a3 = coef[p + 3, 0]
                    g = p // 4
                    if turn and p == 0:
                        # The rotation fused into the first (longest) group's pass.
                        for k in range(top):
                            c = hc[k]
                            s = hs[k]
                            c, s = c * rotc[k] - s * rots[k], s * rotc[k] + c * rots[k]
                            hc[k] = c
                            hs[k] = s
                            a0 += sco[g, k, 0] * c + sco[g, k, 4] * s
                            a1 += sco[g, k, 1] * c + sco[g, k, 5] * s
                            a2 += sco[g, k, 2] * c + sco[g, k, 6] * s
                            a3 += sco[g, k, 3] * c + sco[g, k, 7] * s
                    else:
                        for k in range(meta[nh + p]):
                            c = hc[k]
                            s = hs[k]
                            a0 += sco[g, k, 0] * c + sco[g, k, 4] * s
                            a1 += sco[g, k, 1] * c + sco[g, k, 5] * s
                            a2 += sco[g, k, 2] * c + sco[g, k, 6] * s
                            a3 += sco[g, k, 3] * c + sco[g, k, 7] * s
                    pool[p] = a0
                    pool[p + 1] = a1
                    pool[p + 2] = a2
                    pool[p + 3] = a3
                if ev == 0:
                    t0 = meta[start + base]
                    t1 = meta[start + e1]
                    if t1 > t0:
                        e = tea[t0]
                        acc_e = 0.0
                        for t in range(t0, t1):
                            if tea[t] != e:
                                vals[slot, e] = acc_e
                                acc_e = 0.0
                                e = tea[t]
                            acc_e += tc[t] * pool[tpa[t]] * pool[tqa[t]]
                        vals[slot, e] = acc_e
                else:
                    # Only the varying entries (the constant ones hold from the restart).
                    count = n_mid[branch] if ev == 1 else n_all[branch]
                    if count > 0:
                        e = tea[live[branch, 0]]
                        acc_e = 0.0
                        for r in range(count):
                            t = live[branch, r]
                            if tea[t] != e:
                                vals[slot, e] = acc_e
                                acc_e = 0.0
                                e = tea[t]
                            acc_e += tc[t] * pool[tpa[t]] * pool[tqa[t]]
                        vals[slot, e] = acc_e
            # rk4_cols2 on the state column, in scalars.
            r = base
            a = 0.5 * h
            p00, p01, p02 = vals[s0, r], vals[s0, r + 1], vals[s0, r + 2]
            p10, p11, p12 = vals[s0, r + 3], vals[s0, r + 4], vals[s0, r + 5]
            q00, q01, q02 = vals[V_MID, r], vals[V_MID, r + 1], vals[V_MID, r + 2]
            q10, q11, q12 = vals[V_MID, r + 3], vals[V_MID, r + 4], vals[V_MID, r + 5]
            f00, f01, f02 = vals[s2, r], vals[s2, r + 1], vals[s2, r + 2]
            f10, f11, f12 = vals[s2, r + 3], vals[s2, r + 4], vals[s2, r + 5]
            k10 = p00 * x0 + p01 * x1 + p02
            k11 = p10 * x0 + p11 * x1 + p12
            z0 = x0 + a * k10
            z1 = x1 + a * k11
            k20 = q00 * z0 + q01 * z1 + q02
            k21 = q10 * z0 + q11 * z1 + q12
            z0 = x0 + a * k20
            z1 = x1 + a * k21
            k30 = q00 * z0 + q01 * z1 + q02
            k31 = q10 * z0 + q11 * z1 + q12
            z0 = x0 + h * k30
            z1 = x1 + h * k31
            k40 = f00 * z0 + f01 * z1 + f02
            k41 = f10 * z0 + f11 * z1 + f12
            n0 = x0 + h / 6.0 * (k10 + 2.0 * k20 + 2.0 * k30 + k40)
            n1 = x1 + h / 6.0 * (k11 + 2.0 * k21 + 2.0 * k31 + k41)
            u1 = -vals[s2, base + rows - 2]
            u1 += g0 * n0
            u1 += g1 * n1
            branch_end = branch
            if not inside(u1, lo, lo_in, hi, hi_in):
                if not np.isfinite(u1):
                    return phase, NONFINITE
                branch_end = branch_of(u1, coef, meta)
                y[0, 0] = x0
                y[1, 0] = x1
                nxt[0, 0] = n0
                nxt[1, 0] = n1
                u0 = indicator(vals, s0, base, coef, meta, y, 0)
                du0 = indicator_rate(vals, s0, base, coef, meta, y, 0)
                du1 = indicator_rate(vals, s2, base, coef, meta, nxt, 0)
                nxt[0, 0] = x0
                nxt[1, 0] = x1
                branch_end, status = crossing_step(nxt, 1, phase + w * h * j, h, branch,
                                                   branch_end, u0, du0, u1, du1, w, coef,
                                                   meta, vals, blk, acc, False)
                if status != OK:
                    return phase, status
                n0 = nxt[0, 0]
                n1 = nxt[1, 0]
                base = step_base(branch_end, n)
                s0, s2 = V_START, V_END
                restart = True
                lo, lo_in, hi, hi_in = bounds(branch_end, coef, meta)
            elif w != 0.0:
                s0, s2 = s2, s0
            x0 = n0
            x1 = n1
            branch = branch_end
        phase += w * h * n_steps
        if phase >= phase0 + two_pi:
            phase = phase0 + (phase - phase0) % two_pi
        y[0, 0] = x0
        y[1, 0] = x1
        for k in range(top):
            vals[V_RCOS, k] = hc[k]
            vals[V_RSIN, k] = hs[k]
        obase = eval_output(0.0, branch, HELD, coef, meta, vals, V_HOLD)
        out[i, O_TAU] = tau0 + (i + 1) * n_steps * h
        out[i, O_BRANCH] = branch
        out[i, O_OUT] = output_value(vals, V_HOLD, obase, n, y, 0)
        out[i, O_STATE] = x0
        out[i, O_STATE + 1] = x1
        x[X_TAU] = tau0 + (i + 1) * n_steps * h
        x[X_STATE] = x0
        x[X_STATE + 1] = x1
        x[X_BRANCH] = branch
    return phase, OK
