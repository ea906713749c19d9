"""
Statistics of one recorded window of samples: the per-frequency row of a sweep summary.

The offline sweep and the bag analysis both reduce the same samples (``samples_per_mesh``
per mesh period of lambda bar and its rate, as sim_node publishes them) with
:func:`window_summary`, so the two roads give the same numbers.  Extremes are refined
between samples with the cubic Hermite interpolant of (lambda bar, lambda bar').
Fractions are fractions of samples; a separation shorter than one sample interval can be
missed (raise samples_per_mesh to resolve it).
"""

import numpy as np

from .poincare import response_period

SUMMARY_STATS = ('dte_min', 'dte_max', 'dte_mean', 'dte_rms', 'dte_std', 'frac_drive',
                 'frac_separation', 'frac_backside', 'switches')


def hermite_extrema(y, dy, dt):
    """
    Interior extrema of the cubic Hermite interpolant between consecutive samples.

    ``y`` values, ``dy`` their time derivatives, ``dt`` the (uniform) sample interval.
    Returns the extreme values found in the intervals where ``dy`` changes sign.
    """
    y0, y1, m0, m1 = y[:-1], y[1:], dy[:-1] * dt, dy[1:] * dt
    turn = m0 * m1 < 0
    if not turn.any():
        return np.zeros(0)
    y0, y1, m0, m1 = y0[turn], y1[turn], m0[turn], m1[turn]
    d = y1 - y0
    qa = 3.0 * (m0 + m1 - 2.0 * d)
    qb = 2.0 * (3.0 * d - 2.0 * m0 - m1)
    qc = m0
    with np.errstate(divide='ignore', invalid='ignore'):
        sq = np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
        x1 = (-qb + sq) / (2.0 * qa)
        x2 = (-qb - sq) / (2.0 * qa)
        lin = -qc / qb
    x = np.where(qa == 0.0, lin, np.where((x1 >= 0) & (x1 <= 1), x1, x2))
    x = np.clip(np.nan_to_num(x, nan=0.5), 0.0, 1.0)
    x2, x3 = x * x, x * x * x
    return ((2 * x3 - 3 * x2 + 1) * y0 + (x3 - 2 * x2 + x) * m0 + (-2 * x3 + 3 * x2) * y1
            + (x3 - x2) * m1)


def window_summary(dte, dte_rate, contact, dt):
    """
    Summarize lambda bar samples, their rates and contact states (interval ``dt``).

    Returns a dict with min and max (Hermite-refined between samples), mean, RMS (sqrt of
    the mean square) and standard deviation of ``dte``, the fraction of samples in each
    contact state, and the number of contact-state changes between consecutive samples.
    """
    dte = np.asarray(dte, dtype=float)
    contact = np.asarray(contact)
    if dte.size == 0:
        row = {k: np.nan for k in SUMMARY_STATS}
        row['switches'] = 0
        return row
    n = dte.size
    mean = float(dte.mean())
    ms = float(np.mean(dte * dte))
    ext = hermite_extrema(dte, np.asarray(dte_rate, dtype=float), dt)
    return {'dte_min': float(min(dte.min(), ext.min(initial=np.inf))),
            'dte_max': float(max(dte.max(), ext.max(initial=-np.inf))),
            'dte_mean': mean, 'dte_rms': float(np.sqrt(ms)),
            'dte_std': float(np.sqrt(max(ms - mean * mean, 0.0))),
            'frac_drive': float(np.count_nonzero(contact == 1)) / n,
            'frac_separation': float(np.count_nonzero(contact == 0)) / n,
            'frac_backside': float(np.count_nonzero(contact == -1)) / n,
            'switches': int(np.count_nonzero(np.diff(contact)))}


def frequency_row(dte, dte_rate, contact, omega, samples_per_mesh, period_max=32,
                  period_tol=1e-6):
    """
    Summary and Poincare points of a dimensionless window that starts on the Poincare phase.

    The Poincare points are the samples that end each mesh period (every
    ``samples_per_mesh``-th sample); ``omega`` (W) gives the sample interval.  Returns
    ``(row, points)``.
    """
    points = np.column_stack([np.asarray(dte)[samples_per_mesh - 1::samples_per_mesh],
                              np.asarray(dte_rate)[samples_per_mesh - 1::samples_per_mesh]])
    row = window_summary(dte, dte_rate, contact, 2 * np.pi / (omega * samples_per_mesh))
    row['period'] = response_period(points, period_max, period_tol)
    return row, points
