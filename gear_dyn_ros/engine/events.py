"""
Location of backlash-boundary crossings inside one integration step.

The crossing instant theta of u = lam - e through a boundary is found by Illinois
(modified regula falsi) iteration on g(theta) = u(theta) - boundary, where u(theta) is
the state after ONE step of size theta of the integrator in use (RK4 or DOPRI5): so the
sub-step up to the crossing is itself an ordinary step of that method in one smooth branch.
"""

from .jit import kernel
from .law import fourier, illinois_point, illinois_start, illinois_update, P_W
from .steps import dopri_step, rk4_free

RK4 = 0
DOPRI5 = 1


@kernel
def gap(method, lam, rate, phase, theta, s, boundary, p, harm):
    """Return u - boundary after one step theta in branch s, and the state there."""
    if method == RK4:
        nl, nr = rk4_free(lam, rate, phase, theta, s, p, harm)
    else:
        nl, nr, _, _ = dopri_step(lam, rate, phase, theta, s, p, harm)
    te, _ = fourier(phase + p[P_W] * theta, harm[4], harm[5])
    return nl - te - boundary, nl, nr


@kernel
def locate(method, lam, rate, phase, width, s, boundary, g_end, guess, p, harm):
    """
    Instant theta in [0, width] where the solution of branch s reaches ``boundary``.

    g(0) lies on the side of branch s, g(width) = g_end on the other; the iteration starts
    from ``guess`` when it is > 0 (e.g. a Hermite estimate).  Returns theta and the state
    there, on the side of branch s (or exactly on the boundary).
    """
    a = 0.0
    fa = illinois_start(lam - fourier(phase, harm[4], harm[5])[0], boundary, g_end)
    b = width
    fb = g_end
    side = 0
    best_l = lam
    best_r = rate
    for _ in range(100):
        if guess > 0.0:
            c = guess
            guess = -1.0
        else:
            c = illinois_point(a, fa, b, fb)
        fc, cl, cr = gap(method, lam, rate, phase, c, s, boundary, p, harm)
        if fc == 0.0:
            return c, cl, cr
        a, fa, b, fb, side, left = illinois_update(a, fa, b, fb, side, c, fc)
        if left:
            best_l = cl
            best_r = cr
        if b - a <= 4e-16 * width:
            break
    return a, best_l, best_r
