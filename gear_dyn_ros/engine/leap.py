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
from .rk4 import G_RATE, grid_col, tabulate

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


@kernel
def _matmul(a, b):
    """Return a @ b for square matrices (no BLAS: n is small)."""
    n = a.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        for m in range(n):
            f = a[i, m]
            for j in range(n):
                out[i, j] += f * b[m, j]
    return out


@kernel
def period_orbit(maps, grid, built, branch, substeps, phase0, w, coef, meta):
    """
    Return ``branch``'s one-period map, periodic orbit and leap radius (module doc).

    A 1-D array: M (n x n, row-major), c (n), x* (n), then R (0 where no leap is proven
    safe: an unstable or marginal branch, or an orbit that leaves the branch).
    """
    tabulate(maps, grid, built, branch, substeps, phase0, w, coef, meta)
    n = meta[M_N]
    n_grid = maps.shape[1]
    dt = 2.0 * np.pi / (n_grid * w)
    g = coef[meta[M_ROWS], :n]
    col = grid_col(branch, G_RATE, n)
    res = np.zeros(n * n + 2 * n + 1)
    phi = np.eye(n)
    nxt = np.empty((n, n))
    off = np.zeros(n)
    tmp = np.empty(n)
    ga = np.empty(n_grid + 1)
    ra = np.empty(n_grid + 1)
    for k in range(n_grid + 1):
        ga[k] = _gain(phi, g, n)
        ra[k] = dt * _gain(phi, grid[k, col:col + n], n)
        if k == n_grid:
            break
        for i in range(n):
            acc = maps[branch, k, i, n]
            for j in range(n):
                acc += maps[branch, k, i, j] * off[j]
            tmp[i] = acc
            for j in range(n):
                s = 0.0
                for m in range(n):
                    s += maps[branch, k, i, m] * phi[m, j]
                nxt[i, j] = s
        off[:] = tmp
        phi[:, :] = nxt
    # x* = (I - M)^-1 c by Gaussian elimination with partial pivoting.
    a = -phi.copy()
    for i in range(n):
        a[i, i] += 1.0
    xs = off.copy()
    for p in range(n):
        piv = p
        for i in range(p + 1, n):
            if abs(a[i, p]) > abs(a[piv, p]):
                piv = i
        if a[piv, p] == 0.0:
            return res
        for j in range(n):
            a[p, j], a[piv, j] = a[piv, j], a[p, j]
        xs[p], xs[piv] = xs[piv], xs[p]
        for i in range(p + 1, n):
            f = a[i, p] / a[p, p]
            for j in range(p, n):
                a[i, j] -= f * a[p, j]
            xs[i] -= f * xs[p]
    for p in range(n - 1, -1, -1):
        acc = xs[p]
        for j in range(p + 1, n):
            acc -= a[p, j] * xs[j]
        xs[p] = acc / a[p, p]
    for i in range(n):
        for j in range(n):
            res[i * n + j] = phi[i, j]
        res[n * n + i] = off[i]
        res[n * n + n + i] = xs[i]
    # G: the largest norm of M^p before the first power below 1.
    big = 1.0
    power = phi.copy()
    found = False
    for _ in range(MAX_POWER):
        fro = np.sqrt(np.sum(power * power))
        if fro < 1.0:
            found = True
            break
        big = max(big, fro)
        power = _matmul(power, phi)
    if not found:
        return res
    # The orbit's Hermite margins against the gains, step by step.
    lo, _, hi, _ = bounds(branch, coef, meta)
    x = xs.copy()
    radius = np.inf
    for k in range(n_grid):
        x1 = np.empty(n)
        for i in range(n):
            acc = maps[branch, k, i, 0] * x[0]
            for j in range(1, n):
                acc += maps[branch, k, i, j] * x[j]
            x1[i] = acc + maps[branch, k, i, n]
        u0 = -grid[k, 0]
        u1 = -grid[k + 1, 0]
        m0 = grid[k, col + n]
        m1 = grid[k + 1, col + n]
        for i in range(n):
            u0 += g[i] * x[i]
            u1 += g[i] * x1[i]
            m0 += grid[k, col + i] * x[i]
            m1 += grid[k + 1, col + i] * x1[i]
        margin = _hermite_margin(u0, dt * m0, u1, dt * m1, lo, hi) - SAFETY
        if not margin > 0.0:
            return res
        gain = ga[k] + ga[k + 1] + 4.0 / 27.0 * (ra[k] + ra[k + 1])
        if gain > 0.0:
            radius = min(radius, margin / gain)
        x = x1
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
    dev = np.empty(n)
    norm = 0.0
    for i in range(n):
        dev[i] = x[X_STATE + i] - orbit[base + i]
        norm += dev[i] * dev[i]
    if not np.sqrt(norm) <= 0.5 * orbit[-1]:
        return False
    m = orbit[:n * n].copy().reshape((n, n))
    result = np.eye(n)
    p = n_periods
    while p > 0:
        if p & 1:
            result = _matmul(result, m)
        p >>= 1
        if p:
            m = _matmul(m, m)
    dt = 2.0 * np.pi / (n_grid * w)
    for i in range(n):
        acc = orbit[base + i]
        for j in range(n):
            acc += result[i, j] * dev[j]
        x[X_STATE + i] = acc
    x[X_TAU] = x[X_TAU] + (n_periods * n_grid) * dt
    return True
