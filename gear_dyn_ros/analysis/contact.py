"""
Contact analysis along a sweep: separation and backside start/end points, and jumps.

The start/end table follows the paper's Tables 2 and 3: for each sweep direction, every run
of consecutive frequencies (in sweep order) at which the state is visited gives a row with
W, min lambda bar and max lambda bar at its first (start) and last (end) frequency.
"""

import numpy as np

EVENT_COLUMNS = ('direction', 'kind', 'start_omega', 'start_dte_min', 'start_dte_max',
                 'end_omega', 'end_dte_min', 'end_dte_max')
JUMP_COLUMNS = ('direction', 'omega_before', 'omega_after', 'dte_min_before', 'dte_min_after',
                'dte_max_before', 'dte_max_after')


def runs(mask):
    """(first, last) index pairs of the runs of True in a boolean sequence."""
    mask = np.asarray(mask, dtype=bool)
    out = []
    start = None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        if not m and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, mask.size - 1))
    return out


def event_rows(direction, omega, dte_min, dte_max, frac_separation, frac_backside):
    """
    Rows of the separation / backside start-end table for one sweep, in sweep order.

    A frequency counts as separating (backside) when a non-zero fraction of the recorded
    time was spent with |u| <= 1 (u < -1), exactly as integrated.
    """
    rows = []
    for kind, frac in (('separation', frac_separation), ('backside', frac_backside)):
        for first, last in runs(np.asarray(frac) > 0.0):
            rows.append({'direction': direction, 'kind': kind,
                         'start_omega': omega[first], 'start_dte_min': dte_min[first],
                         'start_dte_max': dte_max[first], 'end_omega': omega[last],
                         'end_dte_min': dte_min[last], 'end_dte_max': dte_max[last]})
    return rows


def jump_rows(direction, omega, dte_min, dte_max, threshold=0.05, factor=5.0, window=5):
    """
    Jumps: consecutive frequencies whose peak-to-peak DTE changes abruptly.

    A step i -> i+1 is a jump when its change in max and min lambda bar,
    d = max(|d max|, |d min|), exceeds both ``threshold`` (units of b) and ``factor`` times
    the median d of the ``window`` neighbouring steps on each side: a discontinuity, not a
    steep but smooth resonance flank.
    """
    dmax = np.abs(np.diff(dte_max))
    dmin = np.abs(np.diff(dte_min))
    d = np.maximum(dmax, dmin)
    rows = []
    for i in range(d.size):
        lo, hi = max(0, i - window), min(d.size, i + window + 1)
        neighbours = np.concatenate([d[lo:i], d[i + 1:hi]])
        typical = np.median(neighbours) if neighbours.size else 0.0
        if d[i] > threshold and d[i] > factor * typical:
            rows.append({'direction': direction, 'omega_before': omega[i],
                         'omega_after': omega[i + 1], 'dte_min_before': dte_min[i],
                         'dte_min_after': dte_min[i + 1], 'dte_max_before': dte_max[i],
                         'dte_max_after': dte_max[i + 1]})
    return rows
