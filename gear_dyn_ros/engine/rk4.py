"""
Fixed-step RK4 kernels with exact location of every branch crossing.

Inside one branch the family is affine with phase-periodic coefficients, so one RK4 step
of fixed size from a fixed mesh phase is an affine map ``x -> M x + q``.
:func:`build_step_maps` tabulates these maps for every step of a mesh period and every
branch; :func:`run_steps` applies them and, for a step whose end lies in another branch
(or whose interpolated indicator leaves the branch and comes back), falls back to genuine
RK4 sub-steps split at the crossing instants, located to round-off by
:func:`gear_dyn_ros.engine.events.locate`.  Each sub-step integrates one smooth branch,
which keeps the method fourth order through impacts.

Grazing.  A step whose trajectory touches a threshold tangentially can switch branch many
times within one step; after :data:`MAX_SWITCHES_PER_STEP` located switches the rest of the
step is integrated in the last branch entered.  That is not an error (the part left is a
sliver of a step next to a tangency, where both branches' fields nearly agree), so it does
not stop the run; it is counted (``S_GRAZING``, reported as
:attr:`gear_dyn_ros.engine.GearSolver.grazing_fallbacks`) so that a user can see it.
"""

import numpy as np

from .events import locate, saltation
from .jit import kernel
from .law import (B_BEST, B_MACRO, B_REST, bounds, branch_of, eval_output, eval_terms, fold_sample,
                  FRESH, indicator, indicator_rate, inside, M_BRANCHES, M_FOLD, M_N, M_ROWS,
                  new_workspace, NONFINITE, O_BRANCH, O_OUT, O_STATE, O_TAU, OK, S_COUNT,
                  S_GRAZING, S_MAX, S_MIN, S_SUM, S_SUMSQ, S_SWITCHES, S_TIME, step_base,
                  step_rows, V_END, V_HOLD, V_MID, V_START, X_BRANCH, X_INDEX, X_STATE, X_TAU)
from .steps import rk4_at, rk4_block, rk4_cols2

MAX_SWITCHES_PER_STEP = 8

# Functionals tabulated per grid point and branch (see grid_col).
G_RATE = 0   # du/dtau = sigma . [x, 1]
G_FOLD = 1   # d x[fold] / dtau
G_OUT = 2    # output


@kernel(refcount=False)
def grid_col(branch, which, n):
    """Return the first column of functional ``which`` (G_*) of ``branch`` in the grid."""
    return 1 + (3 * branch + which) * (n + 1)


@kernel(refcount=False)
def _fill_grid(grid, k, phase, vals, slot, branch, coef, meta):
    """Tabulate h and ``branch``'s G_* functionals at grid point k from vals[slot]."""
    n = meta[M_N]
    rows = meta[M_ROWS]
    fold = meta[M_FOLD]
    base = step_base(branch, n)
    grid[k, 0] = vals[slot, base + n * (n + 1)]
    rate = grid_col(branch, G_RATE, n)
    fcol = grid_col(branch, G_FOLD, n)
    for j in range(n + 1):
        acc = 0.0
        for i in range(n):
            acc += coef[rows, i] * vals[slot, base + i * (n + 1) + j]
        grid[k, rate + j] = acc
        grid[k, fcol + j] = vals[slot, base + fold * (n + 1) + j]
    grid[k, rate + n] -= vals[slot, base + n * (n + 1) + 1]
    obase = eval_output(phase, branch, FRESH, coef, meta, vals, V_HOLD)
    ocol = grid_col(branch, G_OUT, n)
    for j in range(n + 1):
        grid[k, ocol + j] = vals[V_HOLD, obase + j]


@kernel
def build_step_maps(n_steps, coef, meta):
    """
    Return empty tables for one mesh period of ``n_steps`` macro steps: no branch built yet.

    ``maps`` (n_branches, n_steps, n, n + 1) will hold row i of [M | q] for each branch
    and step, ``grid`` (n_steps + 1, 1 + 3 n_branches (n + 1)) h and each branch's G_*
    functionals (:func:`grid_col`) at the macro-step boundaries phi_k = phase0 + 2 pi k /
    n_steps, ``built`` (n_branches) whether a branch is tabulated.  The kernels tabulate
    a branch (:func:`tabulate`) when the state first enters it, so a response that never
    leaves one branch costs one branch's tables.
    """
    n = meta[M_N]
    nb = meta[M_BRANCHES]
    return (np.empty((nb, n_steps, n, n + 1)), np.empty((n_steps + 1, 1 + 3 * nb * (n + 1))),
            np.zeros(nb, dtype=np.int64))


@kernel
def tabulate(maps, grid, built, branch, substeps, phase0, w, coef, meta):
    """
    Tabulate one mesh period of fixed RK4 steps of ``branch`` as affine maps (if not yet).

    Each of the n_steps macro steps is the composition of ``substeps`` RK4 steps of size
    h = 2 pi / (W n_steps substeps); applying its map equals taking those RK4 steps (to
    round-off).  Fills ``maps[branch]``, the branch's grid columns and h (see
    :func:`build_step_maps`) and sets ``built[branch]``.
    """
    if built[branch]:
        return
    n = meta[M_N]
    cols = n + 1
    n_steps = maps.shape[1]
    vals, blk = new_workspace(coef, meta, cols)
    n_fine = n_steps * substeps
    dphi = 2.0 * np.pi / n_fine
    h = dphi / w
    base = step_base(branch, n)
    end = base + step_rows(n)
    block = np.empty((n, cols))
    s0, s1, s2 = V_START, V_MID, V_END
    eval_terms(phase0, FRESH, base, end, coef, meta, vals, s0)
    for k in range(n_steps):
        _fill_grid(grid, k, phase0 + 0.5 * dphi * (2 * k * substeps), vals, s0, branch, coef,
                   meta)
        for i in range(n):
            for j in range(cols):
                block[i, j] = 1.0 if i == j else 0.0
        for j in range(substeps):
            i0 = 2 * (k * substeps + j)
            eval_terms(phase0 + 0.5 * dphi * (i0 + 1), FRESH, base, end - 2, coef, meta, vals,
                       s1)
            eval_terms(phase0 + 0.5 * dphi * (i0 + 2), FRESH, base, end, coef, meta, vals, s2)
            if n == 2:
                rk4_cols2(block, block, 0, cols, h, base, vals, s0, s1, s2)
            else:
                rk4_block(block, block, cols, h, base, vals, s0, s1, s2, blk)
            s0, s2 = s2, s0
        for i in range(n):
            for j in range(cols):
                maps[branch, k, i, j] = block[i, j]
    _fill_grid(grid, n_steps, phase0 + 0.5 * dphi * (2 * n_fine), vals, s0, branch, coef,
               meta)
    built[branch] = 1


@kernel(refcount=False)
def hermite_root(u0, m0, u1, m1, level):
    """
    Root x in [0, 1] where a cubic Hermite interpolant crosses ``level``.

    The cubic passes through (0, u0), (1, u1) with end slopes m0, m1 (per unit x); a
    linear guess is refined by Newton iterations.
    """
    d = u1 - u0
    x = (level - u0) / d if d != 0.0 else 0.5
    for _ in range(4):
        if not (0.0 < x < 1.0):
            x = 0.5
        x2 = x * x
        x3 = x2 * x
        h = ((2 * x3 - 3 * x2 + 1) * u0 + (x3 - 2 * x2 + x) * m0 + (-2 * x3 + 3 * x2) * u1
             + (x3 - x2) * m1 - level)
        dh = (6 * x2 - 6 * x) * u0 + (3 * x2 - 4 * x + 1) * m0 + (6 * x - 6 * x2) * u1 + (
            3 * x2 - 2 * x) * m1
        if dh == 0.0:
            break
        x -= h / dh
    return min(max(x, 1e-12), 1.0 - 1e-12)


@kernel(refcount=False)
def toward(branch_from, branch_to, coef, meta):
    """Return the threshold crossed first from branch_from towards branch_to, and the step."""
    thresholds = meta[M_ROWS] + 1
    if branch_to > branch_from:
        return coef[thresholds, branch_from], 1
    return coef[thresholds, branch_from - 1], -1


@kernel(refcount=False)
def crossing_step(y, m, phase, dt, branch, branch_end, u0, du0, u1, du1, w, coef, meta, vals,
                  blk, acc, record):
    """
    Integrate one RK4 step of ``y`` that changes branch, split at every crossing.

    Acts on the last m columns of ``y``, in place.  ``u0``, ``du0`` are the indicator and
    its rate at the start, ``u1``, ``du1`` at the end of the unsplit step in ``branch``
    (which ended in ``branch_end``).  Jacobian columns (m > 1) get the saltation matrix at
    each crossing.  The time spent in each branch is added to ``acc`` when ``record``; a
    grazing fallback is always counted.  Returns the branch at the end and a status.
    """
    n, cols = y.shape
    c_state = cols - 1
    best = blk[B_BEST]
    rest = blk[B_REST]
    elapsed = 0.0
    boundary, direction = toward(branch, branch_end, coef, meta)
    g_end = u1 - boundary
    u_start = u0
    guess = dt * hermite_root(u0, dt * du0, u1, dt * du1, boundary)
    for attempt in range(MAX_SWITCHES_PER_STEP):
        here = phase + w * elapsed
        theta, status = locate(y, here, dt - elapsed, branch, boundary, u_start, g_end, guess,
                               w, coef, meta, vals, blk)
        if status != OK:
            return branch, status
        if record:
            acc[S_TIME + branch] += theta
            acc[S_SWITCHES] += 1.0
        if m > 1:
            rk4_at(y, y, m, here, theta, branch, w, coef, meta, vals, blk, False)
        for i in range(n):
            y[i, c_state] = best[i, c_state]
        elapsed += theta
        saltation(y, m, phase + w * elapsed, branch, branch + direction, coef, meta, vals)
        branch += direction
        u_start = boundary
        remaining = dt - elapsed
        if remaining <= 0.0:
            return branch, OK
        rk4_at(y, rest, m, phase + w * elapsed, remaining, branch, w, coef, meta, vals, blk,
               False)
        u_rest = indicator(vals, V_END, step_base(branch, n), coef, meta, rest, c_state)
        if not np.isfinite(u_rest):
            return branch, NONFINITE
        guess_branch = branch_of(u_rest, coef, meta)
        if guess_branch == branch or attempt == MAX_SWITCHES_PER_STEP - 1:
            # Too many switches in one step (grazing): finish it in the last branch.
            if guess_branch != branch:
                acc[S_GRAZING] += 1.0
            if record:
                acc[S_TIME + branch] += remaining
            for c in range(cols - m, cols):
                for i in range(n):
                    y[i, c] = rest[i, c]
            return branch, OK
        boundary, direction = toward(branch, guess_branch, coef, meta)
        g_end = u_rest - boundary
        guess = -1.0
    return branch, OK


@kernel(refcount=False)
def crossing_macro(y, m, phase, h, substeps, branch, w, coef, meta, vals, blk, acc, record):
    """
    Integrate a macro step that may change branch as its ``substeps`` RK4 steps, in place.

    Each RK4 step of size h is split at its crossings (:func:`crossing_step`); the end
    coefficients of one step serve as the start of the next.  Returns the branch at the
    end and a status.
    """
    n, cols = y.shape
    c_state = cols - 1
    sub = blk[B_MACRO]
    rows = step_rows(n)
    have_start = False
    lo, lo_in, hi, hi_in = bounds(branch, coef, meta)
    for j in range(substeps):
        here = phase + w * h * j
        rk4_at(y, sub, m, here, h, branch, w, coef, meta, vals, blk, have_start)
        base = step_base(branch, n)
        u1 = indicator(vals, V_END, base, coef, meta, sub, c_state)
        branch_end = branch
        if not inside(u1, lo, lo_in, hi, hi_in):
            if not np.isfinite(u1):
                return branch, NONFINITE
            branch_end = branch_of(u1, coef, meta)
            u0 = indicator(vals, V_START, base, coef, meta, y, c_state)
            du0 = indicator_rate(vals, V_START, base, coef, meta, y, c_state)
            du1 = indicator_rate(vals, V_END, base, coef, meta, sub, c_state)
            branch_end, status = crossing_step(y, m, here, h, branch, branch_end, u0, du0, u1,
                                               du1, w, coef, meta, vals, blk, acc, record)
            if status != OK:
                return branch_end, status
            have_start = False
            lo, lo_in, hi, hi_in = bounds(branch_end, coef, meta)
        else:
            if record:
                acc[S_TIME + branch] += h
            for c in range(cols - m, cols):
                for i in range(n):
                    y[i, c] = sub[i, c]
            for r in range(base, base + rows):
                vals[V_START, r] = vals[V_END, r]
            have_start = True
        branch = branch_end
    return branch, OK


@kernel(refcount=False)
def hermite_extremum(u0, m0, u1, m1):
    """
    Interior extremum of the cubic Hermite interpolant on x in [0, 1].

    The cubic passes through (0, u0), (1, u1) with end slopes m0, m1 per unit x; the
    result is NaN when the slopes do not change sign.
    """
    if m0 * m1 >= 0.0:
        return np.nan
    d = u1 - u0
    qa = 3.0 * (m0 + m1 - 2.0 * d)
    qb = 2.0 * (3.0 * d - 2.0 * m0 - m1)
    qc = m0
    if qa == 0.0:
        x = -qc / qb if qb != 0.0 else 0.5
    else:
        sq = np.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))
        x = (-qb + sq) / (2.0 * qa)
        if not (0.0 <= x <= 1.0):
            x = (-qb - sq) / (2.0 * qa)
    if not (0.0 <= x <= 1.0):
        return np.nan
    x2 = x * x
    x3 = x2 * x
    return ((2 * x3 - 3 * x2 + 1) * u0 + (x3 - 2 * x2 + x) * m0 + (-2 * x3 + 3 * x2) * u1
            + (x3 - x2) * m1)


@kernel(refcount=False)
def grazes(u0, m0, u1, m1, lo, lo_in, hi, hi_in):
    """
    Whether u leaves its branch (the interval of :func:`~.law.bounds`) and returns.

    True when the Hermite interpolant of u over one step (end values u0, u1, slopes m0,
    m1 per step) has an interior extremum outside the interval although both ends are in.
    """
    v = hermite_extremum(u0, m0, u1, m1)
    if np.isnan(v):
        return False
    return not inside(v, lo, lo_in, hi, hi_in)


@kernel(refcount=False)
def _extremum(acc, l0, r0, l1, r1, dt):
    """Fold the extremum of the cubic Hermite interpolant over one step into min/max."""
    v = hermite_extremum(l0, dt * r0, l1, dt * r1)
    if np.isnan(v):
        return
    if v < acc[S_MIN]:
        acc[S_MIN] = v
    if v > acc[S_MAX]:
        acc[S_MAX] = v


@kernel(refcount=False)
def _rate(grid, k, col, y, c, n):
    """Return the functional at grid[k, col:col + n + 1] applied to [y[:, c], 1]."""
    acc = grid[k, col + n]
    for j in range(n):
        acc += grid[k, col + j] * y[j, c]
    return acc


@kernel(refcount=False)
def macro_step(y, nxt, m, maps, grid, k, branch, dt, substeps, phase, w, coef, meta, vals,
               blk, acc, record):
    """
    Advance the last m columns of ``y`` by macro step k into ``nxt``; return branch, status.

    The tabulated map is used unless the step ends in another branch or its Hermite
    interpolant of u leaves the branch; then :func:`crossing_macro` integrates it.  The
    state column sees exactly the arithmetic of :func:`run_steps`.
    """
    n, cols = y.shape
    rows = meta[M_ROWS]
    c = cols - 1
    for cc in range(cols - m, cols):
        for i in range(n):
            acc_i = maps[branch, k, i, 0] * y[0, cc]
            for j in range(1, n):
                acc_i += maps[branch, k, i, j] * y[j, cc]
            nxt[i, cc] = acc_i + maps[branch, k, i, n] if cc == c else acc_i
    u0 = -grid[k, 0]
    u1 = -grid[k + 1, 0]
    for i in range(n):
        u0 += coef[rows, i] * y[i, c]
        u1 += coef[rows, i] * nxt[i, c]
    lo, lo_in, hi, hi_in = bounds(branch, coef, meta)
    col = grid_col(branch, G_RATE, n)
    if not inside(u1, lo, lo_in, hi, hi_in) or grazes(
            u0, dt * _rate(grid, k, col, y, c, n), u1, dt * _rate(grid, k + 1, col, nxt, c, n),
            lo, lo_in, hi, hi_in):
        for cc in range(cols - m, cols):
            for i in range(n):
                nxt[i, cc] = y[i, cc]
        return crossing_macro(nxt, m, phase, dt / substeps, substeps, branch, w, coef, meta,
                              vals, blk, acc, record)
    if record:
        acc[S_TIME + branch] += dt
    return branch, OK


# Cursor of a run (an int64 array, so that the run state crosses kernel calls by value).
C_STEP = 0       # macro steps done
C_K = 1          # grid index of the state
C_BRANCH = 2     # branch of the state
C_OUT = 3        # samples written
C_POINCARE = 4   # Poincare points written
C_PENDING = 5    # branch at the end of the crossing step held in ``nxt`` (-1: none)
C_SIZE = 6


@kernel(refcount=False)
def glide2(y, nxt, cur, n_steps, maps, grid, dt, coef, meta, stride, out, poincare, acc,
           record, tau0):
    """
    Run the hot loop of :func:`run_steps` for n = 2: tabulated steps, state in registers.

    Runs macro steps from ``cur`` (C_* entries) on until ``n_steps`` are done (returns
    False) or a step needs :func:`crossing_macro` (returns True; ``y`` holds the state
    before it, ``cur`` the position).  With ``cur[C_PENDING]`` >= 0 the first step is
    taken as given: its end state in ``nxt``, its end branch ``cur[C_PENDING]``.  The same
    arithmetic, in the same order, as the general loop :func:`glide` (a test ties them
    bit for bit); scalar indexing only, no calls on the common path, no reference counts.
    """
    rows = meta[M_ROWS]
    fold = meta[M_FOLD]
    g0 = coef[rows, 0]
    g1 = coef[rows, 1]
    n_grid = maps.shape[1]
    step = cur[C_STEP]
    k = cur[C_K]
    branch = cur[C_BRANCH]
    n_out = cur[C_OUT]
    n_poincare = cur[C_POINCARE]
    pending = cur[C_PENDING]
    cur[C_PENDING] = -1
    y0 = y[0, 0]
    y1 = y[1, 0]
    lo, lo_in, hi, hi_in = bounds(branch, coef, meta)
    col = 1 + 9 * branch + 3 * G_RATE
    crossing = False
    k_m0 = -1     # the grid row m0 holds the slope of (none yet)
    m0 = 0.0
    # Steps to the next sample (k % stride == 0; the grid is a whole number of strides).
    to_sample = stride - k % stride if stride > 0 else -1
    while step < n_steps:
        k_end = k + 1
        if pending >= 0:
            k_m0 = -1
            z0 = nxt[0, 0]
            z1 = nxt[1, 0]
            branch_end = pending
            pending = -1
        else:
            u1 = -grid[k_end, 0]
            z0 = maps[branch, k, 0, 0] * y0 + maps[branch, k, 0, 1] * y1 + maps[branch, k, 0, 2]
            u1 += g0 * z0
            z1 = maps[branch, k, 1, 0] * y0 + maps[branch, k, 1, 1] * y1 + maps[branch, k, 1, 2]
            u1 += g1 * z1
            # The slope at the start is the last step's slope at its end (the same
            # expression on the same grid row), unless the grid wrapped or the branch
            # changed; u at the start is only needed for the (rare) graze test.
            if k != k_m0:
                m0 = dt * (grid[k, col + 2] + grid[k, col] * y0 + grid[k, col + 1] * y1)
            m1 = dt * (grid[k_end, col + 2] + grid[k_end, col] * z0 + grid[k_end, col + 1] * z1)
            # Strictly inside needs two compares; the tie rules only on a threshold.
            if not lo < u1 < hi and not inside(u1, lo, lo_in, hi, hi_in):
                crossing = True
                break
            if m0 * m1 < 0.0 and grazes(-grid[k, 0] + g0 * y0 + g1 * y1, m0, u1, m1, lo,
                                        lo_in, hi, hi_in):
                crossing = True
                break
            m0 = m1
            k_m0 = k_end
            branch_end = branch
            if record:
                acc[S_TIME + branch] += dt
        if record:
            # _extremum and fold_sample, written out (a call taking acc would count it).
            c0 = 1 + 9 * branch + 3 * G_FOLD
            c1 = 1 + 9 * branch_end + 3 * G_FOLD
            v1 = z0 if fold == 0 else z1
            v = hermite_extremum(
                y0 if fold == 0 else y1,
                dt * (grid[k, c0 + 2] + grid[k, c0] * y0 + grid[k, c0 + 1] * y1), v1,
                dt * (grid[k_end, c1 + 2] + grid[k_end, c1] * z0 + grid[k_end, c1 + 1] * z1))
            if not np.isnan(v):
                if v < acc[S_MIN]:
                    acc[S_MIN] = v
                if v > acc[S_MAX]:
                    acc[S_MAX] = v
            if v1 < acc[S_MIN]:
                acc[S_MIN] = v1
            if v1 > acc[S_MAX]:
                acc[S_MAX] = v1
            acc[S_SUM] += v1
            acc[S_SUMSQ] += v1 * v1
            acc[S_COUNT] += 1.0
        y0 = z0
        y1 = z1
        if branch_end != branch:
            branch = branch_end
            lo, lo_in, hi, hi_in = bounds(branch, coef, meta)
            col = 1 + 9 * branch + 3 * G_RATE
            k_m0 = -1
        step += 1
        k = 0 if k_end == n_grid else k_end
        to_sample -= 1
        if to_sample == 0:
            to_sample = stride
            oc = 1 + 9 * branch + 3 * G_OUT
            out[n_out, O_TAU] = tau0 + step * dt
            out[n_out, O_BRANCH] = branch
            out[n_out, O_OUT] = grid[k_end, oc + 2] + grid[k_end, oc] * y0 + grid[
                k_end, oc + 1] * y1
            out[n_out, O_STATE] = y0
            out[n_out, O_STATE + 1] = y1
            n_out += 1
        if k == 0 and poincare.shape[0] > n_poincare:
            poincare[n_poincare, 0] = y0
            poincare[n_poincare, 1] = y1
            n_poincare += 1
    y[0, 0] = y0
    y[1, 0] = y1
    cur[C_STEP] = step
    cur[C_K] = k
    cur[C_BRANCH] = branch
    cur[C_OUT] = n_out
    cur[C_POINCARE] = n_poincare
    return crossing


@kernel(refcount=False)
def glide(y, nxt, cur, n_steps, maps, grid, dt, coef, meta, stride, out, poincare, acc,
          record, tau0):
    """:func:`glide2` for any state size n (the reference the n = 2 loop is tied to)."""
    n = meta[M_N]
    rows = meta[M_ROWS]
    fold = meta[M_FOLD]
    n_grid = maps.shape[1]
    step = cur[C_STEP]
    k = cur[C_K]
    branch = cur[C_BRANCH]
    n_out = cur[C_OUT]
    n_poincare = cur[C_POINCARE]
    pending = cur[C_PENDING]
    cur[C_PENDING] = -1
    lo, lo_in, hi, hi_in = bounds(branch, coef, meta)
    col = grid_col(branch, G_RATE, n)
    crossing = False
    while step < n_steps:
        k_end = k + 1
        if pending >= 0:
            branch_end = pending
            pending = -1
        else:
            u0 = -grid[k, 0]
            u1 = -grid[k_end, 0]
            for i in range(n):
                acc_i = maps[branch, k, i, 0] * y[0, 0]
                for j in range(1, n):
                    acc_i += maps[branch, k, i, j] * y[j, 0]
                nxt[i, 0] = acc_i + maps[branch, k, i, n]
                u0 += coef[rows, i] * y[i, 0]
                u1 += coef[rows, i] * nxt[i, 0]
            m0 = dt * _rate(grid, k, col, y, 0, n)
            m1 = dt * _rate(grid, k_end, col, nxt, 0, n)
            if not inside(u1, lo, lo_in, hi, hi_in) or (
                    m0 * m1 < 0.0 and grazes(u0, m0, u1, m1, lo, lo_in, hi, hi_in)):
                crossing = True
                break
            branch_end = branch
            if record:
                acc[S_TIME + branch] += dt
        if record:
            _extremum(acc, y[fold, 0], _rate(grid, k, grid_col(branch, G_FOLD, n), y, 0, n),
                      nxt[fold, 0],
                      _rate(grid, k_end, grid_col(branch_end, G_FOLD, n), nxt, 0, n), dt)
            fold_sample(acc, nxt[fold, 0])
        for i in range(n):
            y[i, 0] = nxt[i, 0]
        if branch_end != branch:
            branch = branch_end
            lo, lo_in, hi, hi_in = bounds(branch, coef, meta)
            col = grid_col(branch, G_RATE, n)
        step += 1
        k = 0 if k_end == n_grid else k_end
        if stride > 0 and k % stride == 0:
            out[n_out, O_TAU] = tau0 + step * dt
            out[n_out, O_BRANCH] = branch
            out[n_out, O_OUT] = _rate(grid, k_end, grid_col(branch, G_OUT, n), y, 0, n)
            for i in range(n):
                out[n_out, O_STATE + i] = y[i, 0]
            n_out += 1
        if k == 0 and poincare.shape[0] > n_poincare:
            for i in range(n):
                poincare[n_poincare, i] = y[i, 0]
            n_poincare += 1
    cur[C_STEP] = step
    cur[C_K] = k
    cur[C_BRANCH] = branch
    cur[C_OUT] = n_out
    cur[C_POINCARE] = n_poincare
    return crossing


@kernel
def run_steps(x, n_steps, maps, grid, built, substeps, w, coef, meta, phase0, stride, out,
              poincare, acc, record, general=False):
    """
    Advance the state ``x`` (X_* columns) by ``n_steps`` fixed steps.

    One (macro) step lasts one mesh period / ``maps.shape[1]`` and is ``substeps`` RK4
    steps, taken as :func:`macro_step` does: the tabulated map, unless the step ends in
    another branch or its Hermite interpolant of u leaves the branch; then
    :func:`crossing_macro` integrates it.  The tabulated steps run in :func:`glide2`
    (n = 2) or :func:`glide` (any n, and with ``general``); a branch is tabulated
    (:func:`tabulate`) when the state enters it.  Every ``stride`` steps
    (stride > 0) a sample (O_* columns: time, branch, output, state) is written to
    ``out``.  At phase index 0 the Poincare point (the state) is written to ``poincare``.
    With ``record`` the statistics accumulator ``acc`` is updated.  Returns the number of
    samples and Poincare points written, and a status (on a failure ``x`` holds the state
    before the failing step).
    """
    n = meta[M_N]
    n_grid = maps.shape[1]
    dt = 2.0 * np.pi / (n_grid * w)
    vals, blk = new_workspace(coef, meta, 1)
    y = np.empty((n, 1))
    nxt = np.empty((n, 1))
    for i in range(n):
        y[i, 0] = x[X_STATE + i]
    cur = np.zeros(C_SIZE, dtype=np.int64)
    cur[C_K] = int(x[X_INDEX])
    cur[C_BRANCH] = int(x[X_BRANCH])
    cur[C_PENDING] = -1
    tau0 = x[X_TAU]
    status = OK
    tabulate(maps, grid, built, cur[C_BRANCH], substeps, phase0, w, coef, meta)
    while True:
        if n == 2 and not general:
            crossing = glide2(y, nxt, cur, n_steps, maps, grid, dt, coef, meta, stride, out,
                              poincare, acc, record, tau0)
        else:
            crossing = glide(y, nxt, cur, n_steps, maps, grid, dt, coef, meta, stride, out,
                             poincare, acc, record, tau0)
        if not crossing:
            break
        k = cur[C_K]
        for i in range(n):
            nxt[i, 0] = y[i, 0]
        branch_end, status = crossing_macro(nxt, 1, phase0 + 2.0 * np.pi * k / n_grid,
                                            dt / substeps, substeps, cur[C_BRANCH], w, coef,
                                            meta, vals, blk, acc, record)
        if status != OK:
            break
        tabulate(maps, grid, built, branch_end, substeps, phase0, w, coef, meta)
        cur[C_PENDING] = branch_end
    x[X_TAU] = tau0 + cur[C_STEP] * dt
    for i in range(n):
        x[X_STATE + i] = y[i, 0]
    x[X_INDEX] = cur[C_K]
    x[X_BRANCH] = cur[C_BRANCH]
    return cur[C_OUT], cur[C_POINCARE], status
