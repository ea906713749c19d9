"""
The law of a packed model family, evaluated: coefficients, branches, field, indicator, outputs.

A family (:mod:`gear_dyn_ros.engine.family`) is data; this module is the one place that
reads it in kernels.  In branch k the state obeys x' = A_k(phi) x + b_k(phi); the branch
follows from the indicator u = g . x - h(phi) and the sorted thresholds
(:func:`branch_of`).

Packed form, two arrays (:attr:`~gear_dyn_ros.engine.family.Packed.kernel_args`), so that
every kernel call passes two arrays, not a dozen (numba's compile time grows with the
arguments passed down the call tree):

- ``coef`` (float): rows 0 .. P-1 are the series S_p [mean, cos_1 .. cos_H, sin_1 ..
  sin_H] the coefficients are made of (S_0 = 1; zero series pad P to a multiple of 4);
  row P holds g, row P + 1 the thresholds, row P + 2 the coefficient c_t of each term;
- ``meta`` (int): sizes and where the tables start (``M_*``); the harmonics each series
  uses; the tie rule of each threshold; where each entry's terms start (terms are sorted
  by entry); each term's entry, series p_t and series q_t (three contiguous tables).

An entry (a coefficient) is the sum of its terms c_t S_p(phi) S_q(phi)
(:class:`~gear_dyn_ros.engine.series.Expr`).  Entry layout (m = n + 1): branch k's step
block at ``k * step_rows(n)`` holds A_k[i, j] at ``i * m + j``, b_k[i] at ``i * m + n``,
then h and dh/dtau; branch k's output functional at ``branches * step_rows(n) + k * m``:
o_k[j] at ``j``, o0_k at ``n``.

Work arrays (:func:`new_workspace`): ``vals`` holds entry values at one phase per row
("slot", V_*), the harmonics and the series values; ``blk`` holds (n, M) blocks (stages,
B_* work).  States travel as blocks Y of shape (n, M): the last column is the state (it
gets the affine term b_k), the columns before it, when M > 1, a Jacobian (they do not);
an operation on the last ``m`` columns touches the state alone for m = 1.

The one evaluator, :func:`eval_terms`: cos(j phi), sin(j phi) from ONE cos/sin pair by
the angle-addition recurrence (or advanced by a fixed rotation, for the time regime),
every series once (four at a time, in registers), then the terms.  Kernel calls that take
arrays cost more than the sums they would do, so the loops of the evaluator, of an RK4
step and of the hot loops are written out, not split into helpers.
"""

import numpy as np

from .jit import kernel

# Solver state vector; the n states follow from X_STATE on.
X_TAU = 0
X_INDEX = 1
X_BRANCH = 2
X_STATE = 3

# One output sample; the n states follow from O_STATE on.
O_TAU = 0
O_BRANCH = 1
O_OUT = 2
O_STATE = 3

# Statistics accumulator; the time in branch k is at S_TIME + k.
S_MIN = 0
S_MAX = 1
S_SUM = 2
S_SUMSQ = 3
S_COUNT = 4
S_SWITCHES = 5
S_GRAZING = 6
S_TIME = 7

# meta header.  M_ROWS: P, the number of series (g is coef row P).  Tables: harmonics of
# series p at meta[meta[M_NH] + p], tie rule of threshold i at meta[meta[M_TIE] + i],
# entry e's terms t in meta[meta[M_START] + e] .. meta[meta[M_START] + e + 1] - 1; with
# T terms, term t's entry, p and q at meta[meta[M_TERMS] + t], ... + T + t, ... + 2 T + t.
M_N = 0
M_BRANCHES = 1
M_ROWS = 2
M_HARM = 3
M_FOLD = 4
M_NH = 5
M_TIE = 6
M_TOP = 7
M_TERMS = 8
M_ENTRIES = 9
M_START = 10
M_SIZE = 11

# Modes of eval_terms: harmonics fresh from the phase, as held, or rotated first.
FRESH = 0
HELD = 1
TURN = 2

# Slots (rows) of ``vals`` and their users.
V_START = 0      # RK4 step: start, midpoint, end (steps.rk4_at)
V_MID = 1
V_END = 2
V_STAGE = 3      # DOPRI5 stages 3 .. 8 (steps.dopri_step)
V_HOLD = 9       # a run kernel's outputs at a sample
V_FROM = 10      # saltation: the branch left and the branch entered (events.saltation)
V_TO = 11
V_VEC = 12       # a vector of n: DOPRI5's error estimate, the saltation jump
V_RCOS = 13      # free.run_free: harmonics rotated step by step, and the rotation
V_RSIN = 14
V_ROTC = 15
V_ROTS = 16
V_POOL = 17      # the series values at the phase being evaluated
V_SIZE = 18

# Blocks of ``blk``: 0 .. 6 the stages of RK4 / DOPRI5, then the work blocks.
B_TRIAL = 8      # events.locate: the state after a trial step
B_BEST = 9       # events.locate: the located state
B_REST = 10      # rk4.crossing_step: the rest of a step after a crossing
B_MACRO = 11     # rk4.crossing_macro: one sub-step
B_LOCAL = 12     # Python-side helpers
B_DOPRI = 13     # steps.dopri_step: stage state
B_SIZE = 14

# Status codes returned by the kernels (GearSolver turns them into IntegrationError).
OK = 0
LOCATE_CAP = 1   # events.locate: MAX_LOCATE_ITERATIONS without converging
DOPRI_CAP = 2    # dopri: MAX_DOPRI_STEPS attempts within one sample interval
NONFINITE = 3    # the indicator left the finite range (no branch to cross into)


@kernel(refcount=False)
def step_rows(n):
    """Return the entries of one branch's step block: [A_k | b_k] (n x (n + 1)), h, dh/dtau."""
    return n * (n + 1) + 2


@kernel(refcount=False)
def step_base(branch, n):
    """Return the first entry of branch ``branch``'s step block."""
    return branch * (n * (n + 1) + 2)


@kernel
def new_workspace(coef, meta, cols):
    """Return the work arrays ``(vals, blk)`` for blocks of ``cols`` columns (module doc)."""
    n = meta[M_N]
    width = max(meta[M_ENTRIES], meta[M_HARM], meta[M_ROWS], n, 1)
    return np.zeros((V_SIZE, width)), np.zeros((B_SIZE, n, cols))


@kernel(refcount=False)
def eval_terms(phase, mode, e0, e1, coef, meta, vals, slot):
    """
    Set the entries e0 .. e1-1 of vals[slot] to the sums of their terms at ``phase``.

    ``mode``: FRESH takes the harmonics of ``phase`` from ONE cos/sin pair by the
    angle-addition recurrence; HELD uses those in vals[V_RCOS], vals[V_RSIN]; TURN first
    advances these by the rotation in vals[V_ROTC], vals[V_ROTS] (harmonic j by j delta).
    Every series is evaluated once, four at a time in registers (the packed series are
    sorted longest first and padded to a multiple of four, so a group of constants costs
    no harmonics), then each entry sums its terms c_t S_p S_q.  An entry without terms is
    never written: it stays 0 from :func:`new_workspace` on.
    """
    width = meta[M_HARM]
    if mode == TURN:
        for j in range(meta[M_TOP]):
            c = vals[V_RCOS, j]
            s = vals[V_RSIN, j]
            vals[V_RCOS, j] = c * vals[V_ROTC, j] - s * vals[V_ROTS, j]
            vals[V_RSIN, j] = s * vals[V_ROTC, j] + c * vals[V_ROTS, j]
    c1 = 1.0
    s1 = 0.0
    if mode == FRESH:
        c1 = np.cos(phase)
        s1 = np.sin(phase)
    nh = meta[M_NH]
    for p in range(0, meta[M_ROWS], 4):
        a0 = coef[p, 0]
        a1 = coef[p + 1, 0]
        a2 = coef[p + 2, 0]
        a3 = coef[p + 3, 0]
        # Sorted longest first: the group's first series has the most harmonics.
        count = meta[nh + p]
        if mode == FRESH:
            c = c1
            s = s1
            for j in range(count):
                a0 += coef[p, 1 + j] * c + coef[p, 1 + width + j] * s
                a1 += coef[p + 1, 1 + j] * c + coef[p + 1, 1 + width + j] * s
                a2 += coef[p + 2, 1 + j] * c + coef[p + 2, 1 + width + j] * s
                a3 += coef[p + 3, 1 + j] * c + coef[p + 3, 1 + width + j] * s
                c, s = c * c1 - s * s1, s * c1 + c * s1
        else:
            for j in range(count):
                c = vals[V_RCOS, j]
                s = vals[V_RSIN, j]
                a0 += coef[p, 1 + j] * c + coef[p, 1 + width + j] * s
                a1 += coef[p + 1, 1 + j] * c + coef[p + 1, 1 + width + j] * s
                a2 += coef[p + 2, 1 + j] * c + coef[p + 2, 1 + width + j] * s
                a3 += coef[p + 3, 1 + j] * c + coef[p + 3, 1 + width + j] * s
        vals[V_POOL, p] = a0
        vals[V_POOL, p + 1] = a1
        vals[V_POOL, p + 2] = a2
        vals[V_POOL, p + 3] = a3
    # One flat pass over the terms of e0 .. e1-1 (sorted by entry), a running sum per
    # entry: measured three times faster than a loop per entry over its few terms.
    crow = meta[M_ROWS] + 2
    start = meta[M_START]
    t0 = meta[start + e0]
    t1 = meta[start + e1]
    if t1 == t0:
        return
    n_terms = meta[start + meta[M_ENTRIES]]
    te = meta[M_TERMS]
    tp = te + n_terms
    tq = tp + n_terms
    e = meta[te + t0]
    acc = 0.0
    for t in range(t0, t1):
        if meta[te + t] != e:
            vals[slot, e] = acc
            acc = 0.0
            e = meta[te + t]
        acc += coef[crow, t] * vals[V_POOL, meta[tp + t]] * vals[V_POOL, meta[tq + t]]
    vals[slot, e] = acc


@kernel(refcount=False)
def eval_block(phase, branch, full, coef, meta, vals, slot):
    """
    Evaluate branch ``branch``'s step block at ``phase`` into vals[slot].

    ``full`` includes h and dh/dtau (the indicator), else only [A_k | b_k].
    """
    n = meta[M_N]
    base = branch * (n * (n + 1) + 2)
    end = base + (n * (n + 1) + 2 if full else n * (n + 1))
    eval_terms(phase, FRESH, base, end, coef, meta, vals, slot)


@kernel(refcount=False)
def eval_output(phase, branch, mode, coef, meta, vals, slot):
    """Evaluate branch ``branch``'s output entries (``mode`` as eval_terms); return base."""
    n = meta[M_N]
    base = meta[M_BRANCHES] * (n * (n + 1) + 2) + branch * (n + 1)
    eval_terms(phase, mode, base, base + n + 1, coef, meta, vals, slot)
    return base


@kernel(refcount=False)
def branch_of(u, coef, meta):
    """
    Branch index of indicator value u: the thresholds below u (ties by the tie rules).

    u == t_i exactly belongs to the branch above t_i when its tie rule is 1, else below.
    """
    rows = meta[M_ROWS]
    tie = meta[M_TIE]
    k = 0
    for i in range(meta[M_BRANCHES] - 1):
        t = coef[rows + 1, i]
        if u > t or (u == t and meta[tie + i] == 1):
            k += 1
    return k


@kernel(refcount=False)
def bounds(branch, coef, meta):
    """
    Return the interval of ``branch``: ``(lo, lo_in, hi, hi_in)``.

    u belongs to the branch when (u > lo or u == lo and lo_in) and (u < hi or u == hi and
    hi_in); lo is -inf for the first branch, hi +inf for the last.  Scalars, so that the
    hot loops test "still in this branch?" without a kernel call per step.
    """
    rows = meta[M_ROWS]
    tie = meta[M_TIE]
    lo, lo_in, hi, hi_in = -np.inf, False, np.inf, False
    if branch > 0:
        lo = coef[rows + 1, branch - 1]
        lo_in = meta[tie + branch - 1] == 1
    if branch < meta[M_BRANCHES] - 1:
        hi = coef[rows + 1, branch]
        hi_in = meta[tie + branch] == 0
    return lo, lo_in, hi, hi_in


@kernel(refcount=False)
def inside(u, lo, lo_in, hi, hi_in):
    """Whether u lies in the interval ``(lo, lo_in, hi, hi_in)`` of :func:`bounds`."""
    return (u > lo or (u == lo and lo_in)) and (u < hi or (u == hi and hi_in))


@kernel(refcount=False)
def field_row(vals, slot, base, n, i, y, c, affine):
    """Row i of A_k y[:, c] (+ b_k[i] when ``affine``), A_k read from vals[slot]."""
    row = base + i * (n + 1)
    acc = vals[slot, row] * y[0, c]
    for j in range(1, n):
        acc += vals[slot, row + j] * y[j, c]
    if affine:
        acc += vals[slot, row + n]
    return acc


@kernel(refcount=False)
def indicator(vals, slot, base, coef, meta, y, c):
    """Return u = g . y[:, c] - h (h read from vals[slot])."""
    n = meta[M_N]
    rows = meta[M_ROWS]
    acc = coef[rows, 0] * y[0, c]
    for i in range(1, n):
        acc += coef[rows, i] * y[i, c]
    return acc - vals[slot, base + n * (n + 1)]


@kernel(refcount=False)
def indicator_rate(vals, slot, base, coef, meta, y, c):
    """Return du/dtau = g . (A_k y[:, c] + b_k) - dh/dtau (from vals[slot])."""
    n = meta[M_N]
    rows = meta[M_ROWS]
    acc = 0.0
    for i in range(n):
        if coef[rows, i] != 0.0:
            acc += coef[rows, i] * field_row(vals, slot, base, n, i, y, c, True)
    return acc - vals[slot, base + n * (n + 1) + 1]


@kernel(refcount=False)
def output_value(vals, slot, base, n, y, c):
    """Return o_k . y[:, c] + o0_k, with the output rows evaluated into vals[slot]."""
    acc = vals[slot, base] * y[0, c]
    for j in range(1, n):
        acc += vals[slot, base + j] * y[j, c]
    return acc + vals[slot, base + n]


@kernel(refcount=False)
def fold_sample(acc, v):
    """Add one sample of the folded coordinate to the min/max/sum/sum-of-squares."""
    if v < acc[S_MIN]:
        acc[S_MIN] = v
    if v > acc[S_MAX]:
        acc[S_MAX] = v
    acc[S_SUM] += v
    acc[S_SUMSQ] += v * v
    acc[S_COUNT] += 1.0


@kernel
def field_and_output(x, phase, branch, coef, meta, out):
    """
    Write A_k x + b_k at ``phase`` into ``out`` (1-D) and return the output functional.

    For the Python side (:class:`~gear_dyn_ros.engine.family.Packed`, the scipy reference).
    """
    n = meta[M_N]
    vals, blk = new_workspace(coef, meta, 1)
    y = blk[B_LOCAL]
    for i in range(n):
        y[i, 0] = x[i]
    eval_block(phase, branch, False, coef, meta, vals, V_START)
    base = step_base(branch, n)
    for i in range(n):
        out[i] = field_row(vals, V_START, base, n, i, y, 0, True)
    obase = eval_output(phase, branch, FRESH, coef, meta, vals, V_HOLD)
    return output_value(vals, V_HOLD, obase, n, y, 0)


def new_stats(n_branches):
    """Return a fresh statistics accumulator (S_* columns, one time per branch)."""
    acc = np.zeros(S_TIME + n_branches)
    acc[S_MIN] = np.inf
    acc[S_MAX] = -np.inf
    return acc
