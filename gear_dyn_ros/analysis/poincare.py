"""
Poincare-map analysis: the period of a response from its stroboscopic points.

A response of period P (a 1/P subharmonic) returns to the same Poincare point every P mesh
periods.  :func:`response_period` finds the smallest such P up to ``period_max``; 0 means
no period up to that limit (quasi-periodic, chaotic, or not yet settled).
"""

import numpy as np


def response_period(points, period_max=32, tol=1e-6):
    """
    Smallest P <= period_max with |x[i + P] - x[i]| <= tol for every recorded i.

    Parameters
    ----------
    points : (n, 2) array of (lambda bar, lambda bar') at the Poincare phase.
    period_max : longest period searched (needs n > period_max points to be decidable).
    tol : absolute tolerance in units of b (both coordinates).

    Returns
    -------
    int : the period in mesh periods, or 0 when none up to ``period_max`` is found.
    """
    x = np.asarray(points, dtype=float)
    n = x.shape[0]
    if n < 2 or not np.all(np.isfinite(x)):
        return 0
    for period in range(1, min(period_max, n - 1) + 1):
        if np.max(np.abs(x[period:] - x[:-period])) <= tol:
            return period
    return 0
