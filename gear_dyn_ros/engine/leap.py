"""
Whole mesh periods in one affine step, where it is proven that no branch switch can occur.

Inside one branch the macro-step maps of :mod:`gear_dyn_ros.engine.rk4` compose to the
one-period map x -> M x + c (from the Poincare phase, grid index 0).  While the state stays
in that branch, N periods from x0 give x* + M^N (x0 - x*) with x* = (I - M)^-1 c, the
branch's periodic orbit at the Poincare phase; M^N comes from repeated squaring, so the
result equals N periods of stepping to rounding.

When is it used?  Only when stepping would take the tabulated map at every macro step of
the N periods, i.e. when no step of them would be flagged as a crossing or a graze by
:func:`gear_dyn_ros.engine.rk4.glide2`.  With d = x0 - x*, the deviation at grid index k
of period p is Phi_k M^p d (Phi_k: the partial map from the Poincare phase to grid index
k).  Stepping checks, per macro step, the cubic Hermite interpolant of the indicator u
through its end values u0, u1 and end slopes m0, m1 (dt times du/dtau); the Hermite
basis functions are bounded by 1, 1, 4/27, 4/27 on [0, 1], so the interpolant moves from
the orbit's by at most::

    (|g^T Phi_k| + |g^T Phi_k+1| + 4/27 dt (|r_k^T Phi_k| + |r_k+1^T Phi_k+1|)) G |d|

where r_k is the linear part of du/dtau at grid index k and G >= sup_p ||M^p||_2 (from
Frobenius norms of the powers of M up to the first power below 1).  :func:`period_orbit`
divides the orbit interpolant's smallest distance to the branch's thresholds (its
extrema included), less :data:`SAFETY`, by that gain for every macro step: the smallest
quotient is the radius R.  :func:`leap` takes the step only for |d| <= R / 2 (the factor
covers the rounding of stepping and of x*), else the caller steps as usual.
"""

import numpy as np

from .jit import kernel
from .law import bounds, M_N, M_ROWS, X_INDEX, X_STATE, X_TAU
from .rk4 import G_RATE, grid_col

#: Absolute margin in u kept free of any bound (covers rounding in stepping's checks).
SAFETY = 1e-9
#: Powers of M searched for one below 1 in norm (G); beyond it no leap is taken.
MAX_POWER = 2048


@kernel(refcount=False)
def _hermite_margin(u0, m0, u1, m1, lo, hi):
    """Smallest distance of the cubic Hermite interpolant on [0, 1] to lo and hi."""
    best = np.inf
    qa = 3.0 * (m0 + m1 - 2.0 * (u1 - u0))
    qb = 2.0 * (3.0 * (u1 - u0) - 2.0 * m0 - m1)
    qc = m0
    for r in range(4):
        x = 0.0 if r == 0 else 1.0
        if r >= 2:
            # The critical points: roots of qa x^2 + qb x + qc.
            if qa == 0.0:
                if qb == 0.0 or r == 3:
                    continue
                x = -qc / qb
            else:
                disc = qb * qb - 4.0 * qa * qc
                if disc < 0.0:
                    continue
                sq = np.sqrt(disc)
                x = (-qb + (sq if r == 2 else -sq)) / (2.0 * qa)
            if not (0.0 <= x <= 1.0):
                continue
        x2 = x * x
        x3 = x2 * x
        v = ((2 * x3 - 3 * x2 + 1) * u0 + (x3 - 2 * x2 + x) * m0 + (-2 * x3 + 3 * x2) * u1
             + (x3 - x2) * m1)
        best = min(best, v - lo, hi - v)
    return best


@kernel(refcount=False)
def _gain(phi, vec, n):
    """Return |vec^T phi| (2-norm; phi is n x n)."""
    total = 0.0
    for j in range(n):
        acc = 0.0
        for i in range(n):
            acc += vec[i] * phi[i, j]
        total += acc * acc
    return np.sqrt(total)


@kernel(refcount=False)
def _matmul(a, b, out):
    """Write a @ b into ``out`` (square matrices, n small; no BLAS, no allocation)."""
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for m in range(n):
                acc += a[i, m] * b[m, j]
            out[i, j] = acc


@kernel(refcount=False)
def _copy(src, dst):
    """Copy the n x n matrix ``src`` into ``dst``."""
    n = src.shape[0]
    for i in range(n):
        for j in range(n):
            dst[i, j] = src[i, j]


@kernel
def period_orbit(maps, grid, branch, w, coef, meta):
    """
    Return ``branch``'s one-period map, periodic orbit and leap radius (module doc).

    The branch must be tabulated (:func:`gear_dyn_ros.engine.rk4.tabulate`; not called
    from here: linking it would double this kernel's compile time).  A 1-D array: M
    (n x n, row-major), c (n), x* (n), then R (0 where no leap is proven safe: an unstable
    or marginal branch, or an orbit that leaves the branch).
    """
    n = meta[M_N]
    n_grid = maps.shape[1]
    dt = 2.0 * np.pi / (n_grid * w)
    g_row = meta[M_ROWS]
    col = grid_col(branch, G_RATE, n)
    res = np.zeros(n * n + 2 * n + 1)
    work = np.zeros((4, n, n))      # Phi, a product, a power, the elimination
    vec = np.zeros((4, n))          # the offset, a product, x*, an orbit state
    gains = np.zeros((2, n_grid + 1))
    for i in range(n):
        work[0, i, i] = 1.0
    for k in range(n_grid + 1):
        # |g^T Phi_k| and dt |r_k^T Phi_k|.
        sg = 0.0
        sr = 0.0
        for j in range(n):
            ag = 0.0
            ar = 0.0
            for i in range(n):
                ag += coef[g_row, i] * work[0, i, j]
                ar += grid[k, col + i] * work[0, i, j]
            sg += ag * ag
            sr += ar * ar
        gains[0, k] = np.sqrt(sg)
        gains[1, k] = dt * np.sqrt(sr)
        if k == n_grid:
            break
        for i in range(n):
            acc = maps[branch, k, i, n]
            for j in range(n):
                acc += maps[branch, k, i, j] * vec[0, j]
            vec[1, i] = acc
            for j in range(n):
                s = 0.0
                for m in range(n):
                    s += maps[branch, k, i, m] * work[0, m, j]
                work[1, i, j] = s
        for i in range(n):
            vec[0, i] = vec[1, i]
        _copy(work[1], work[0])
    # x* = (I - M)^-1 c by Gaussian elimination with partial pivoting.
    a = work[3]
    for i in range(n):
        for j in range(n):
            a[i, j] = (1.0 if i == j else 0.0) - work[0, i, j]
        vec[2, i] = vec[0, i]
    for p in range(n):
        piv = p
        for i in range(p + 1, n):
            if abs(a[i, p]) > abs(a[piv, p]):
                piv = i
        if a[piv, p] == 0.0:
            return res
        for j in range(n):
            a[p, j], a[piv, j] = a[piv, j], a[p, j]
        vec[2, p], vec[2, piv] = vec[2, piv], vec[2, p]
        for i in range(p + 1, n):
            f = a[i, p] / a[p, p]
            for j in range(p, n):
                a[i, j] -= f * a[p, j]
            vec[2, i] -= f * vec[2, p]
    for p in range(n - 1, -1, -1):
        acc = vec[2, p]
        for j in range(p + 1, n):
            acc -= a[p, j] * vec[2, j]
        vec[2, p] = acc / a[p, p]
    for i in range(n):
        for j in range(n):
            res[i * n + j] = work[0, i, j]
        res[n * n + i] = vec[0, i]
        res[n * n + n + i] = vec[2, i]
    # G: the largest norm of M^p before the first power below 1 (Frobenius >= 2-norm).
    big = 1.0
    _copy(work[0], work[2])
    found = False
    for _ in range(MAX_POWER):
        fro = 0.0
        for i in range(n):
            for j in range(n):
                fro += work[2, i, j] * work[2, i, j]
        fro = np.sqrt(fro)
        if fro < 1.0:
            found = True
            break
        big = max(big, fro)
        _matmul(work[2], work[0], work[1])
        _copy(work[1], work[2])
    if not found:
        return res
    # The orbit's Hermite margins against the gains, step by step.
    lo, _, hi, _ = bounds(branch, coef, meta)
    for i in range(n):
        vec[3, i] = vec[2, i]
    radius = np.inf
    for k in range(n_grid):
        u0 = -grid[k, 0]
        u1 = -grid[k + 1, 0]
        m0 = grid[k, col + n]
        m1 = grid[k + 1, col + n]
        for i in range(n):
            acc = maps[branch, k, i, 0] * vec[3, 0]
            for j in range(1, n):
                acc += maps[branch, k, i, j] * vec[3, j]
            vec[1, i] = acc + maps[branch, k, i, n]
        for i in range(n):
            u0 += coef[g_row, i] * vec[3, i]
            u1 += coef[g_row, i] * vec[1, i]
            m0 += grid[k, col + i] * vec[3, i]
            m1 += grid[k + 1, col + i] * vec[1, i]
            vec[3, i] = vec[1, i]
        margin = _hermite_margin(u0, dt * m0, u1, dt * m1, lo, hi) - SAFETY
        if not margin > 0.0:
            return res
        gain = gains[0, k] + gains[0, k + 1] + 4.0 / 27.0 * (gains[1, k] + gains[1, k + 1])
        if gain > 0.0:
            radius = min(radius, margin / gain)
    res[-1] = radius / big
    return res


@kernel
def leap(x, n_periods, orbit, n, n_grid, w):
    """
    Advance ``x`` (X_* columns, n states, at grid index 0) by ``n_periods`` periods at once.

    Only when |x - x*| <= R / 2 (:func:`period_orbit`'s ``orbit``); returns whether it was
    taken (``x`` is left as it is otherwise).  tau advances as in
    :func:`gear_dyn_ros.engine.rk4.run_steps`.
    """
    if x[X_INDEX] != 0 or not orbit[-1] > 0.0:
        return False
    base = n * n + n
    norm = 0.0
    for i in range(n):
        d = x[X_STATE + i] - orbit[base + i]
        norm += d * d
    if not np.sqrt(norm) <= 0.5 * orbit[-1]:
        return False
    # M^N by repeated squaring: sq the square, res the result, tmp scratch.
    sq = np.empty((n, n))
    res = np.zeros((n, n))
    tmp = np.empty((n, n))
    for i in range(n):
        res[i, i] = 1.0
        for j in range(n):
            sq[i, j] = orbit[i * n + j]
    p = n_periods
    while p > 0:
        for which in range(2):
            if which == 0 and not p & 1 or which == 1 and p == 1:
                continue
            left = res if which == 0 else sq
            for i in range(n):
                for j in range(n):
                    acc = 0.0
                    for m in range(n):
                        acc += left[i, m] * sq[m, j]
                    tmp[i, j] = acc
            for i in range(n):
                for j in range(n):
                    left[i, j] = tmp[i, j]
        p >>= 1
    dt = 2.0 * np.pi / (n_grid * w)
    dev = np.empty(n)
    for i in range(n):
        dev[i] = x[X_STATE + i] - orbit[base + i]
    for i in range(n):
        acc = orbit[base + i]
        for j in range(n):
            acc += res[i, j] * dev[j]
        x[X_STATE + i] = acc
    x[X_TAU] = x[X_TAU] + (n_periods * n_grid) * dt
    return True
