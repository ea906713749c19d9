"""
The dimensionless backlash law (12)-(14), written once for every integrator family.

The equation, in dimensionless time tau and mesh phase phi (W = omega_m / omega_n,
dphi/dtau = W)::

    lam'' + K_s(phi) f_s(lam - e) + c_s (lam' - e') = T          (12)
    f_s(u) = |s| (u - s),  s = +1 if u > 1, 0 if |u| <= 1, -1 if u < -1   (13)

``s`` is the contact branch: +1 drive-side contact, 0 tooth separation, -1 backside
contact.  The paper prints the restoring function as lam - e + 1 for u > 1; that is a sign
slip (it would make the force jump at u = 1 and contradict Fig. 18): the dead zone is
u - 1 for u > 1 and u + 1 for u < -1, which is what f_s above is.

Parameter vector ``p`` (float64 array), see :data:`P_SIZE`:
``[W, load T, damping 2 zeta in contact, damping in separation, mean backside stiffness]``.
Harmonic matrix ``harm`` (6 x n): rows stiffness cos/sin (drive side, relative to k0),
backside stiffness cos/sin, transmission error cos/sin (units of b), harmonic j = column+1.
"""

import numpy as np

from .jit import kernel

P_W = 0
P_LOAD = 1
P_DAMP_CONTACT = 2
P_DAMP_SEPARATION = 3
P_BACK_MEAN = 4
P_SIZE = 5

# Columns of the statistics accumulator filled by the run kernels.
S_MIN = 0
S_MAX = 1
S_SUM = 2
S_SUMSQ = 3
S_COUNT = 4
S_T_DRIVE = 5
S_T_SEPARATION = 6
S_T_BACKSIDE = 7
S_SWITCHES = 8
S_SIZE = 9

# Columns of the state vector.
X_TAU = 0
X_LAM = 1
X_RATE = 2
X_INDEX = 3
X_BRANCH = 4
X_SIZE = 5

# Columns of a stored sample.
O_TAU = 0
O_LAM = 1
O_RATE = 2
O_BRANCH = 3
O_FORCE = 4
O_SIZE = 5


@kernel
def branch_of(u):
    """
    Contact branch of the relative displacement u = lam - e (eq. 13).

    Returns +1 (drive-side contact, u > 1), 0 (separation, |u| <= 1), -1 (backside, u < -1).
    """
    if u > 1.0:
        return 1
    if u < -1.0:
        return -1
    return 0


@kernel
def acceleration(lam, rate, s, stiffness, te, te_rate, load, damping):
    """
    Right-hand side lam'' of eq. (12) in branch ``s``; the backlash law is written only here.

    ``stiffness`` is K_s at this instant, ``te``/``te_rate`` are e and de/dtau,
    ``damping`` is the coefficient of (lam' - e') (2 zeta, or 0 in separation if chosen).
    """
    restoring = abs(s) * (lam - te - s)
    return load - stiffness * restoring - damping * (rate - te_rate)


@kernel
def fourier(phase, cos_c, sin_c):
    """
    Value and phase-derivative of sum_j cos_c[j-1] cos(j phase) + sin_c[j-1] sin(j phase).

    Uses the angle-addition recurrence, so one cos/sin pair serves all harmonics.
    """
    c1 = np.cos(phase)
    s1 = np.sin(phase)
    cj = c1
    sj = s1
    value = 0.0
    deriv = 0.0
    for j in range(cos_c.size):
        jj = j + 1.0
        value += cos_c[j] * cj + sin_c[j] * sj
        deriv += jj * (sin_c[j] * cj - cos_c[j] * sj)
        cj, sj = cj * c1 - sj * s1, sj * c1 + cj * s1
    return value, deriv


@kernel
def mesh_state(phase, p, harm):
    """K_drive, K_back, e and de/dtau at mesh phase ``phase`` (rad)."""
    kd, _ = fourier(phase, harm[0], harm[1])
    kb, _ = fourier(phase, harm[2], harm[3])
    te, dte = fourier(phase, harm[4], harm[5])
    return 1.0 + kd, p[P_BACK_MEAN] + kb, te, p[P_W] * dte


@kernel
def _branch_coeffs(s, kd, kb, p):
    """Stiffness and damping coefficient that apply in branch ``s``."""
    if s == 1:
        return kd, p[P_DAMP_CONTACT]
    if s == -1:
        return kb, p[P_DAMP_CONTACT]
    return 0.0, p[P_DAMP_SEPARATION]


@kernel
def _boundary_between(s_from, s_to):
    """Return the boundary u = +-1 crossed first when leaving s_from towards s_to."""
    if s_from == 1 or (s_from == 0 and s_to == 1):
        return 1.0
    return -1.0


@kernel
def _branch_across(s_from, boundary):
    """Branch entered when branch s_from is left through ``boundary``."""
    if boundary > 0.0:
        return 0 if s_from == 1 else 1
    return 0 if s_from == -1 else -1


@kernel
def illinois_start(u0, boundary, g_end):
    """
    Left bracket value g(0) = u0 - boundary for the crossing search.

    A start exactly on (or, by round-off, beyond) the boundary counts as just inside.
    """
    fa = u0 - boundary
    if fa == 0.0 or (fa > 0.0) == (g_end > 0.0):
        fa = -g_end * 1e-16
    return fa


@kernel
def illinois_point(a, fa, b, fb):
    """Next trial point of the Illinois (modified regula falsi) iteration."""
    c = b - fb * (b - a) / (fb - fa)
    if not (a < c < b):
        c = 0.5 * (a + b)
    return c


@kernel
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


@kernel
def fold_sample(acc, lam):
    """Add one DTE sample to the min/max/sum/sum-of-squares statistics."""
    if lam < acc[S_MIN]:
        acc[S_MIN] = lam
    if lam > acc[S_MAX]:
        acc[S_MAX] = lam
    acc[S_SUM] += lam
    acc[S_SUMSQ] += lam * lam
    acc[S_COUNT] += 1.0


def new_stats():
    """Return a fresh statistics accumulator (S_* columns)."""
    acc = np.zeros(S_SIZE)
    acc[S_MIN] = np.inf
    acc[S_MAX] = -np.inf
    return acc
