"""
Fixed-step RK4 kernels with exact location of every backlash-boundary crossing.

Inside one contact branch equation (12) is linear with phase-periodic coefficients, so one
RK4 step of fixed size from a fixed mesh phase is an affine map ``y -> A y + c``.
:func:`build_step_maps` tabulates these maps for every step of a mesh period and every
branch; :func:`run_steps` applies them (six flops a step) and, for a step whose end lies in
another branch, falls back to genuine RK4 sub-steps split at the crossing instants, located
to round-off by :func:`gear_dyn_ros.engine.events.locate`.  Each sub-step
integrates one smooth branch, which keeps the method fourth order through impacts.
"""

import numpy as np

from .events import locate, RK4
from .jit import kernel
from .law import (_boundary_between, _branch_across, _branch_coeffs, branch_of, fold_sample,
                  fourier, mesh_state, O_BRANCH, O_FORCE, O_LAM, O_RATE, O_TAU, P_LOAD, P_W,
                  S_MAX, S_MIN, S_SWITCHES, S_T_DRIVE, X_BRANCH, X_INDEX, X_LAM, X_RATE,
                  X_TAU)
from .steps import rk4_core, rk4_free

MAX_SWITCHES_PER_STEP = 8


@kernel
def build_step_maps(n_steps, substeps, phase0, p, harm):
    """
    Tabulate one mesh period of fixed RK4 steps as affine maps.

    Each of the ``n_steps`` macro steps is the composition of ``substeps`` RK4 steps of
    size h = 2 pi / (W n_steps substeps); applying its map equals taking those RK4 steps
    (to round-off).  Returns ``maps`` (3, n_steps, 6) with ``[A00, A01, A10, A11, c0, c1]``
    for branch index s + 1, and ``grid`` (n_steps + 1, 4) with K_drive, K_back, e,
    de/dtau at the macro-step boundaries phi_k = phase0 + 2 pi k / n_steps.
    """
    w = p[P_W]
    n_fine = n_steps * substeps
    dphi = 2.0 * np.pi / n_fine
    h = dphi / w
    half = np.empty((2 * n_fine + 1, 4))
    for i in range(2 * n_fine + 1):
        kd, kb, te, dte = mesh_state(phase0 + 0.5 * dphi * i, p, harm)
        half[i, 0] = kd
        half[i, 1] = kb
        half[i, 2] = te
        half[i, 3] = dte
    maps = np.empty((3, n_steps, 6))
    load = p[P_LOAD]
    for k in range(n_steps):
        for s in range(-1, 2):
            m00, m01, m10, m11, q0, q1 = 1.0, 0.0, 0.0, 1.0, 0.0, 0.0
            for j in range(substeps):
                i0 = 2 * (k * substeps + j)
                k0, damping = _branch_coeffs(s, half[i0, 0], half[i0, 1], p)
                k1, _ = _branch_coeffs(s, half[i0 + 1, 0], half[i0 + 1, 1], p)
                k2, _ = _branch_coeffs(s, half[i0 + 2, 0], half[i0 + 2, 1], p)
                args = (h, s, load, damping,
                        k0, half[i0, 2], half[i0, 3],
                        k1, half[i0 + 1, 2], half[i0 + 1, 3],
                        k2, half[i0 + 2, 2], half[i0 + 2, 3])
                c0, c1 = rk4_core(0.0, 0.0, *args)
                x0, x1 = rk4_core(1.0, 0.0, *args)
                v0, v1 = rk4_core(0.0, 1.0, *args)
                a00, a01, a10, a11 = x0 - c0, v0 - c0, x1 - c1, v1 - c1
                m00, m01, m10, m11 = (a00 * m00 + a01 * m10, a00 * m01 + a01 * m11,
                                      a10 * m00 + a11 * m10, a10 * m01 + a11 * m11)
                q0, q1 = a00 * q0 + a01 * q1 + c0, a10 * q0 + a11 * q1 + c1
            row = maps[s + 1, k]
            row[0] = m00
            row[1] = m01
            row[2] = m10
            row[3] = m11
            row[4] = q0
            row[5] = q1
    grid = half[::2 * substeps].copy()
    return maps, grid


@kernel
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


@kernel
def _crossing_step(lam, rate, end_lam, end_rate, phase, dt, s, s_end, e0, de0, e1, de1, p,
                   harm, acc, record):
    """
    Integrate one fixed step that changes branch, split at every boundary crossing.

    ``end_lam``/``end_rate`` is the step's end state in branch s, ``e0``, ``de0``, ``e1``,
    ``de1`` the transmission error and its rate at the start and end of the step.  Returns the end
    state and branch; the time spent in each branch is added to ``acc`` when ``record``.
    """
    w = p[P_W]
    elapsed = 0.0
    boundary = _boundary_between(s, s_end)
    g_end = end_lam - e1 - boundary
    guess = dt * hermite_root(lam - e0, dt * (rate - de0), end_lam - e1, dt * (end_rate - de1),
                              boundary)
    for _ in range(MAX_SWITCHES_PER_STEP):
        here = phase + w * elapsed
        theta, lam, rate = locate(RK4, lam, rate, here, dt - elapsed, s, boundary, g_end,
                                  guess, p, harm)
        if record:
            acc[S_T_DRIVE + 1 - s] += theta
            acc[S_SWITCHES] += 1.0
        elapsed += theta
        s = _branch_across(s, boundary)
        remaining = dt - elapsed
        if remaining <= 0.0:
            return lam, rate, s
        el, er = rk4_free(lam, rate, phase + w * elapsed, remaining, s, p, harm)
        guess_branch = branch_of(el - e1)
        if guess_branch == s:
            if record:
                acc[S_T_DRIVE + 1 - s] += remaining
            return el, er, s
        boundary = _boundary_between(s, guess_branch)
        g_end = el - e1 - boundary
        guess = -1.0
    # Too many switches in one step (grazing): finish the step in the last branch.
    remaining = dt - elapsed
    if record:
        acc[S_T_DRIVE + 1 - s] += remaining
    if remaining > 0.0:
        lam, rate = rk4_free(lam, rate, phase + w * elapsed, remaining, s, p, harm)
    return lam, rate, s


@kernel
def _crossing_macro(lam, rate, phase, h, substeps, s, p, harm, acc, record):
    """
    Integrate a macro step that may change branch as its ``substeps`` RK4 steps.

    Each RK4 step of size h is split at its boundary crossings.  Returns the end state
    and branch.
    """
    w = p[P_W]
    e0, de0 = fourier(phase, harm[4], harm[5])
    de0 *= w
    for j in range(substeps):
        here = phase + w * h * j
        el, er = rk4_free(lam, rate, here, h, s, p, harm)
        e1, de1 = fourier(here + w * h, harm[4], harm[5])
        de1 *= w
        s_end = branch_of(el - e1)
        if s_end != s:
            el, er, s_end = _crossing_step(lam, rate, el, er, here, h, s, s_end, e0, de0, e1,
                                           de1, p, harm, acc, record)
        elif record:
            acc[S_T_DRIVE + 1 - s] += h
        lam, rate, s = el, er, s_end
        e0, de0 = e1, de1
    return lam, rate, s


@kernel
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


@kernel
def grazes(s, u0, m0, u1, m1):
    """
    Whether u leaves branch s and returns within one step.

    True when the Hermite interpolant of u (end values u0, u1, slopes m0, m1 per step)
    has an interior extremum beyond a boundary of s although both ends are inside it.
    """
    v = hermite_extremum(u0, m0, u1, m1)
    if np.isnan(v):
        return False
    if s == 1:
        return v <= 1.0
    if s == -1:
        return v >= -1.0
    return v > 1.0 or v < -1.0


@kernel
def _extremum(acc, l0, r0, l1, r1, dt):
    """Fold the extremum of the cubic Hermite interpolant over one step into min/max."""
    v = hermite_extremum(l0, dt * r0, l1, dt * r1)
    if np.isnan(v):
        return
    if v < acc[S_MIN]:
        acc[S_MIN] = v
    if v > acc[S_MAX]:
        acc[S_MAX] = v


@kernel
def run_steps(x, n_steps, maps, grid, substeps, p, harm, phase0, stride, out, poincare, acc,
              record):
    """
    Advance the state ``x`` (X_* columns) by ``n_steps`` fixed steps.

    One (macro) step lasts one mesh period / ``maps.shape[1]`` and is ``substeps`` RK4
    steps; a macro step that ends in another branch, or whose Hermite interpolant of u
    leaves the branch and comes back, is integrated sub-step by sub-step with event
    location.

    Every ``stride`` steps (stride > 0) a sample ``[tau, lam, lam', s, F]`` is written to
    ``out`` (F = K_s f_s + c_s (lam' - e'), the dimensionless mesh force of eq. (5)).
    At phase index 0 the Poincare point ``[lam, lam']`` is written to ``poincare``.  With
    ``record`` the statistics accumulator ``acc`` is updated.  Returns the number of
    samples and Poincare points written.
    """
    n_grid = maps.shape[1]
    dt = 2.0 * np.pi / (n_grid * p[P_W])
    lam = x[X_LAM]
    rate = x[X_RATE]
    k = int(x[X_INDEX])
    s = int(x[X_BRANCH])
    tau0 = x[X_TAU]
    tau = tau0
    n_out = 0
    n_poincare = 0
    for i in range(n_steps):
        m = maps[s + 1, k]
        nl = m[0] * lam + m[1] * rate + m[4]
        nr = m[2] * lam + m[3] * rate + m[5]
        k_end = k + 1
        if k_end == n_grid:
            k_end = 0
        g = grid[k + 1]
        g0 = grid[k]
        s_end = branch_of(nl - g[2])
        if s_end != s or grazes(s, lam - g0[2], dt * (rate - g0[3]), nl - g[2],
                                dt * (nr - g[3])):
            nl, nr, s_end = _crossing_macro(lam, rate, phase0 + 2.0 * np.pi * k / n_grid,
                                            dt / substeps, substeps, s, p, harm, acc, record)
        elif record:
            acc[S_T_DRIVE + 1 - s] += dt
        tau = tau0 + (i + 1) * dt
        if record:
            _extremum(acc, lam, rate, nl, nr, dt)
            fold_sample(acc, nl)
        lam = nl
        rate = nr
        s = s_end
        k = k_end
        if stride > 0 and k % stride == 0:
            stiff, damping = _branch_coeffs(s, g[0], g[1], p)
            o = out[n_out]
            o[O_TAU] = tau
            o[O_LAM] = lam
            o[O_RATE] = rate
            o[O_BRANCH] = s
            o[O_FORCE] = stiff * abs(s) * (lam - g[2] - s) + damping * (rate - g[3])
            n_out += 1
        if k == 0 and poincare.shape[0] > n_poincare:
            poincare[n_poincare, 0] = lam
            poincare[n_poincare, 1] = rate
            n_poincare += 1
    x[X_TAU] = tau
    x[X_LAM] = lam
    x[X_RATE] = rate
    x[X_INDEX] = k
    x[X_BRANCH] = s
    return n_out, n_poincare
