"""
Single integration steps inside one branch: classical RK4 and Dormand-Prince 5(4).

Both act on a block Y (n x M, the last column the state; see
:mod:`gear_dyn_ros.engine.law`) and are shared by the fixed-step, the adaptive, the
time-regime and the variational kernels and by the crossing search
(:mod:`gear_dyn_ros.engine.events`).  Inside one branch the equation is affine, so one
RK4 step applied to the block [J | x] gives [M J | M x + q] with (M, q) the step's affine
map: the same function tabulates the maps, steps the state and carries the Jacobian.

DOPRI5's tableau is data, as in scipy's ``integrate/_ivp/rk.py``: :data:`DOPRI_A`,
:data:`DOPRI_B`, :data:`DOPRI_C`, :data:`DOPRI_E`; the seventh stage is the derivative at
the new point (first same as last), so row 6 of A is B.
"""

import numpy as np

from .jit import kernel
from .law import B_DOPRI, eval_block, M_N, step_base, V_END, V_MID, V_STAGE, V_START, V_VEC

DOPRI_C = np.array([0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0])
DOPRI_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0, 0.0],
    [19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0, 0.0, 0.0],
    [9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0, 0.0,
     0.0],
    [35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0, 0.0],
])
DOPRI_B = DOPRI_A[6].copy()
#: Error estimate: 5th-order minus embedded 4th-order weights.
DOPRI_E = np.array([71.0 / 57600.0, 0.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0,
                    22.0 / 525.0, -1.0 / 40.0])
DOPRI_STAGES = 7
#: The stage at the step's end (C = 1); the last stage reuses its coefficients.
DOPRI_END = 5


@kernel(refcount=False)
def rk4_cols2(src, dst, row, m, dt, base, vals, s0, s1, s2):
    """
    :func:`rk4_block` for n = 2, in scalars (the same arithmetic, column by column).

    The block is rows ``row``, ``row + 1`` of ``src`` and ``dst`` (so that a table of
    blocks needs no views).  Callers on hot paths call it directly: a call of the general
    :func:`rk4_block` costs more than this whole step.
    """
    cols = src.shape[1]
    i0 = row
    i1 = row + 1
    r = base
    a = 0.5 * dt
    # The coefficients once, into registers (stores to dst could alias vals otherwise).
    p00, p01, p02 = vals[s0, r], vals[s0, r + 1], vals[s0, r + 2]
    p10, p11, p12 = vals[s0, r + 3], vals[s0, r + 4], vals[s0, r + 5]
    q00, q01, q02 = vals[s1, r], vals[s1, r + 1], vals[s1, r + 2]
    q10, q11, q12 = vals[s1, r + 3], vals[s1, r + 4], vals[s1, r + 5]
    e00, e01, e02 = vals[s2, r], vals[s2, r + 1], vals[s2, r + 2]
    e10, e11, e12 = vals[s2, r + 3], vals[s2, r + 4], vals[s2, r + 5]
    for c in range(cols - m, cols):
        aff = 1.0 if c == cols - 1 else 0.0
        x0 = src[i0, c]
        x1 = src[i1, c]
        k10 = p00 * x0 + p01 * x1 + aff * p02
        k11 = p10 * x0 + p11 * x1 + aff * p12
        y0 = x0 + a * k10
        y1 = x1 + a * k11
        k20 = q00 * y0 + q01 * y1 + aff * q02
        k21 = q10 * y0 + q11 * y1 + aff * q12
        y0 = x0 + a * k20
        y1 = x1 + a * k21
        k30 = q00 * y0 + q01 * y1 + aff * q02
        k31 = q10 * y0 + q11 * y1 + aff * q12
        y0 = x0 + dt * k30
        y1 = x1 + dt * k31
        k40 = e00 * y0 + e01 * y1 + aff * e02
        k41 = e10 * y0 + e11 * y1 + aff * e12
        dst[i0, c] = x0 + dt / 6.0 * (k10 + 2.0 * k20 + 2.0 * k30 + k40)
        dst[i1, c] = x1 + dt / 6.0 * (k11 + 2.0 * k21 + 2.0 * k31 + k41)


@kernel(refcount=False)
def rk4_block(src, dst, m, dt, base, vals, s0, s1, s2, blk):
    """
    One classical RK4 step of size dt on the last ``m`` columns of ``src`` into ``dst``.

    The coefficients [A_k | b_k] (block at row ``base``) are read from vals[s0], vals[s1],
    vals[s2] (start, midpoint, end of the step); only the last column gets b_k.  Stage
    k_s = A (y + a_s dt k_(s-1)) + b, a = 0, 1/2, 1/2, 1, goes to block s of ``blk``;
    ``dst`` may be ``src``.
    """
    n, cols = src.shape
    for c in range(cols - m, cols):
        aff = 1.0 if c == cols - 1 else 0.0
        for s in range(4):
            slot = s0 if s == 0 else (s2 if s == 3 else s1)
            a = 0.0 if s == 0 else (dt if s == 3 else 0.5 * dt)
            for i in range(n):
                row = base + i * (n + 1)
                acc = vals[slot, row] * (src[0, c] + a * blk[s - 1, 0, c] if s else src[0, c])
                for j in range(1, n):
                    acc += vals[slot, row + j] * (src[j, c] + a * blk[s - 1, j, c] if s
                                                  else src[j, c])
                blk[s, i, c] = acc + aff * vals[slot, row + n]
        for i in range(n):
            dst[i, c] = src[i, c] + dt / 6.0 * (blk[0, i, c] + 2.0 * blk[1, i, c]
                                                + 2.0 * blk[2, i, c] + blk[3, i, c])


@kernel(refcount=False)
def rk4_at(src, dst, m, phase, dt, branch, w, coef, meta, vals, blk, have_start):
    """
    RK4 step of size dt from mesh phase ``phase`` in ``branch``, coefficients exact.

    Evaluates the step block at the start (unless ``have_start``: vals[V_START] already
    holds it), midpoint and end (start and end with the indicator rows).
    """
    if not have_start:
        eval_block(phase, branch, True, coef, meta, vals, V_START)
    eval_block(phase + 0.5 * w * dt, branch, False, coef, meta, vals, V_MID)
    eval_block(phase + w * dt, branch, True, coef, meta, vals, V_END)
    n = meta[M_N]
    if n == 2:
        rk4_cols2(src, dst, 0, m, dt, step_base(branch, n), vals, V_START, V_MID, V_END)
    else:
        rk4_block(src, dst, m, dt, step_base(branch, n), vals, V_START, V_MID, V_END, blk)


@kernel(refcount=False)
def dopri_step(src, dst, phase, h, branch, w, coef, meta, vals, blk):
    """
    One Dormand-Prince step of the state column in ``branch``: 5th order into ``dst``.

    vals[V_VEC] receives the local error estimate h * sum_j E_j k_j.  Stage s reads its
    coefficients from vals[V_STAGE + s]; stages 5 and 6 share the end phase (evaluated
    once).  Stages 0 and 5 include the indicator rows, so vals[V_STAGE] and
    vals[V_STAGE + 5] hold h at the step's start and end.
    """
    n, cols = src.shape
    c = cols - 1
    y = blk[B_DOPRI]
    base = step_base(branch, n)
    for s in range(DOPRI_STAGES):
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += DOPRI_A[s, j] * blk[j, i, c]
            y[i, c] = src[i, c] + h * acc
        slot = V_STAGE + min(s, DOPRI_END)
        if s <= DOPRI_END:
            eval_block(phase + DOPRI_C[s] * w * h, branch, s == 0 or s == DOPRI_END, coef,
                       meta, vals, slot)
        for i in range(n):
            row = base + i * (n + 1)
            acc = vals[slot, row] * y[0, c]
            for j in range(1, n):
                acc += vals[slot, row + j] * y[j, c]
            blk[s, i, c] = acc + vals[slot, row + n]
    for i in range(n):
        dst[i, c] = y[i, c]
        acc = 0.0
        for s in range(DOPRI_STAGES):
            acc += DOPRI_E[s] * blk[s, i, c]
        vals[V_VEC, i] = h * acc
