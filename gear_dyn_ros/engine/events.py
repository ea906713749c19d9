"""
Location of branch crossings inside one integration step, and the jump of the Jacobian there.

The crossing instant theta of the indicator u = g . x - h(phi) through a threshold is found
by Illinois (modified regula falsi) iteration on g(theta) = u(theta) - threshold, where
u(theta) is the state after ONE step of size theta of the integrator in use (RK4 or
DOPRI5): so the sub-step up to the crossing is itself an ordinary step of that method in
one smooth branch.  The iteration is capped (:data:`MAX_LOCATE_ITERATIONS`); running into
the cap is reported as a status (:data:`~gear_dyn_ros.engine.law.LOCATE_CAP`), never
passed over.
"""

from .jit import kernel
from .law import (B_BEST, B_TRIAL, eval_block, field_row, indicator, LOCATE_CAP, M_N, M_ROWS,
                  OK, step_base, V_END, V_FROM, V_STAGE, V_TO, V_VEC)
from .steps import DOPRI_END, dopri_step, rk4_at

#: Illinois iterations allowed per crossing; it converges superlinearly, in ~10 here.
MAX_LOCATE_ITERATIONS = 100


@kernel(refcount=False)
def illinois_start(u0, boundary, g_end):
    """
    Left bracket value g(0) = u0 - boundary for the crossing search.

    A start exactly on (or, by round-off, beyond) the boundary counts as just inside.
    """
    fa = u0 - boundary
    if fa == 0.0 or (fa > 0.0) == (g_end > 0.0):
        fa = -g_end * 1e-16
    return fa


@kernel(refcount=False)
def illinois_point(a, fa, b, fb):
    """Next trial point of the Illinois (modified regula falsi) iteration."""
    c = b - fb * (b - a) / (fb - fa)
    if not (a < c < b):
        c = 0.5 * (a + b)
    return c


@kernel(refcount=False)
def illinois_update(a, fa, b, fb, side, c, fc):
    """
    Shrink the bracket [a, b] with the trial point (c, fc).

    Returns a, fa, b, fb, side and whether c became the left end (the side of the branch
    being left).
    """
    if (fc > 0.0) == (fb > 0.0):
        if side == -1:
            fa *= 0.5
        return a, fa, c, fc, -1, False
    if side == 1:
        fb *= 0.5
    return c, fc, b, fb, 1, True


@kernel(refcount=False)
def locate(y, phase, width, branch, boundary, u0, g_end, guess, w, coef, meta, vals, blk):
    """
    Return the instant theta in [0, width] where the state of ``y`` reaches ``boundary``.

    The state (last column of ``y``) moves in ``branch`` from mesh phase ``phase``;
    g(0) = u0 - boundary lies on the side of the branch, g(width) = g_end on the other;
    the iteration starts from ``guess`` when it is > 0 (e.g. a Hermite estimate).  Each
    trial point c is one RK4 step of size c.  Returns ``(theta, status)``; the state at
    theta, on the side of the branch (or exactly on the boundary), is left in block
    B_BEST of ``blk``.
    """
    trial = blk[B_TRIAL]
    best = blk[B_BEST]
    n = meta[M_N]
    col = y.shape[1] - 1
    base = step_base(branch, n)
    for i in range(n):
        best[i, col] = y[i, col]
    a, fa, b, fb, side = 0.0, illinois_start(u0, boundary, g_end), width, g_end, 0
    for it in range(MAX_LOCATE_ITERATIONS):
        c = guess if it == 0 and guess > 0.0 else illinois_point(a, fa, b, fb)
        rk4_at(y, trial, 1, phase, c, branch, w, coef, meta, vals, blk, it > 0)
        fc = indicator(vals, V_END, base, coef, meta, trial, col) - boundary
        a, fa, b, fb, side, left = illinois_update(a, fa, b, fb, side, c, fc)
        if left or fc == 0.0:
            for i in range(n):
                best[i, col] = trial[i, col]
        if fc == 0.0:
            return c, OK
        if b - a <= 4e-16 * width:
            return a, OK
    return a, LOCATE_CAP


@kernel(refcount=False)
def locate_dopri(y, phase, width, branch, boundary, u0, g_end, w, coef, meta, vals, blk):
    """:func:`locate` with DOPRI5 trial steps (the adaptive kernel's crossings)."""
    trial = blk[B_TRIAL]
    best = blk[B_BEST]
    n = meta[M_N]
    col = y.shape[1] - 1
    base = step_base(branch, n)
    for i in range(n):
        best[i, col] = y[i, col]
    a, fa, b, fb, side = 0.0, illinois_start(u0, boundary, g_end), width, g_end, 0
    for _ in range(MAX_LOCATE_ITERATIONS):
        c = illinois_point(a, fa, b, fb)
        dopri_step(y, trial, phase, c, branch, w, coef, meta, vals, blk)
        fc = indicator(vals, V_STAGE + DOPRI_END, base, coef, meta, trial, col) - boundary
        a, fa, b, fb, side, left = illinois_update(a, fa, b, fb, side, c, fc)
        if left or fc == 0.0:
            for i in range(n):
                best[i, col] = trial[i, col]
        if fc == 0.0:
            return c, OK
        if b - a <= 4e-16 * width:
            return a, OK
    return a, LOCATE_CAP


@kernel(refcount=False)
def saltation(y, m, phase, branch_from, branch_to, coef, meta, vals):
    """
    Apply the saltation matrix of a crossing at ``phase`` to the Jacobian columns of ``y``.

    S = I + (f_to - f_from) g^T / (du/dtau), with f the vector field on either side at the
    crossing state (the last column of ``y``) and du/dtau = g . f_from - dh/dtau.  Where the
    vector field is continuous across the threshold (the gear pair with mesh damping in
    every branch) f_to = f_from and S is the identity; the gear pair with
    ``mesh_damping: contact`` has a damping force that jumps at u = +-1, and then S is
    not.  Only the first m - 1 of the last m columns are changed.
    """
    n, cols = y.shape
    if m <= 1:
        return
    rows = meta[M_ROWS]
    c_state = cols - 1
    eval_block(phase, branch_from, True, coef, meta, vals, V_FROM)
    eval_block(phase, branch_to, False, coef, meta, vals, V_TO)
    b_from = step_base(branch_from, n)
    b_to = step_base(branch_to, n)
    rate = -vals[V_FROM, b_from + n * (n + 1) + 1]
    for i in range(n):
        if coef[rows, i] != 0.0:
            rate += coef[rows, i] * field_row(vals, V_FROM, b_from, n, i, y, c_state, True)
    if rate == 0.0:
        return
    for i in range(n):
        vals[V_VEC, i] = (field_row(vals, V_TO, b_to, n, i, y, c_state, True)
                          - field_row(vals, V_FROM, b_from, n, i, y, c_state, True)) / rate
    for c in range(cols - m, cols - 1):
        gj = 0.0
        for i in range(n):
            gj += coef[rows, i] * y[i, c]
        for i in range(n):
            y[i, c] += vals[V_VEC, i] * gj
