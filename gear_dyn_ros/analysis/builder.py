"""
One builder of sweep results, for both roads: the offline sweep and the recorded bag.

Both roads reduce each frequency's recorded window with the same
:func:`~gear_dyn_ros.analysis.summary.frequency_row` (through :func:`reduce_window`) and
collect the rows into a :class:`SweepResult` with one :class:`SweepBuilder` per direction,
so a column, the layout of the arrays and the status rule exist once, and the README's
promise that ``sim_node`` + ``sweep_commander`` + ``analyze`` give the offline sweep's
numbers holds by construction.

What the roads still decide themselves, because their data differ:

- non-finite numbers: the offline sweep adds with ``finite=True``: a non-finite statistic
  or Poincare point means the integrated response left float range, so continuing from it
  means nothing and the direction stops there (status 'partial', the frequencies before it
  kept).  A bag adds with ``finite=False``: NaN there is missing data (a bag without a
  ``dte_rate`` stream has NaN rates, hence NaN Poincare rates), kept and written as empty
  cells, never a stop.
- the order: frequencies are kept in the order of their ``key`` (default: the order they
  were added; the offline sweep adds in sweep order, a bag passes each step's recording
  time, since overlapping or late-marked steps can finish out of order).
"""

from dataclasses import dataclass

import numpy as np

from .summary import frequency_row, SUMMARY_STATS

#: The per-frequency statistics of a sweep: the summary columns and the response period.
STAT_COLUMNS = SUMMARY_STATS + ('period',)
#: Columns of a sweep's end states (``SweepResult.end_state``): lambda bar and its rate,
#: the sample index in the mesh period (0: the Poincare phase), the contact branch label
#: (+1, 0, -1) and tau, at the end of each frequency's recorded window.
END_STATE_COLUMNS = ('dte', 'dte_rate', 'phase_index', 'contact', 'tau')
#: Columns of a sweep run with ``lyapunov=True`` (``SweepResult.extra``): the largest
#: Lyapunov exponent per mesh period, its batch-means error and the regime label
#: (:mod:`gear_dyn_ros.analysis.lyapunov`).
LYAPUNOV_COLUMNS = ('lyapunov', 'lyapunov_error', 'regime')


@dataclass
class SweepResult:
    """
    One sweep direction: per frequency the Poincare points and the statistics.

    ``poincare`` is (n_omega, record, 2) of (lambda bar, lambda bar'); ``stats`` maps each
    of :data:`STAT_COLUMNS` to an (n_omega,) array.  ``status`` is 'complete' or 'partial'
    (with ``message`` saying why; the frequencies done are kept).  ``end_state`` is
    (n_omega, 5) of :data:`END_STATE_COLUMNS`: where the integration stood at the end of
    each frequency's recorded window, which is where the next frequency's transient
    started (what ``gear-dyn simulate --from`` continues from); None where the result has
    no states (a recorded bag).  ``extra`` maps :data:`LYAPUNOV_COLUMNS` to (n_omega,)
    arrays (``regime`` of str) for a sweep run with ``lyapunov=True``, else None.
    """

    direction: str
    omega: np.ndarray
    poincare: np.ndarray
    stats: dict
    status: str = 'complete'
    message: str = ''
    elapsed_s: float = 0.0
    label: str = ''
    end_state: np.ndarray = None
    extra: dict = None

    def __len__(self):
        return self.omega.size

    def mark_partial(self, message):
        """Set status 'partial' with ``message`` saying why (the numbers are kept)."""
        self.status, self.message = 'partial', message


def non_finite(row, points=None):
    """Return the names of the statistics in ``row`` (and 'poincare') that are not finite."""
    bad = [c for c in STAT_COLUMNS if not np.isfinite(row[c])]
    if points is not None and not np.all(np.isfinite(points)):
        bad.append('poincare')
    return bad


def reduce_window(dte, dte_rate, contact, omega, samples_per_mesh, period_max=32,
                  period_tol=1e-6):
    """
    Return ``(row, points)`` of one dimensionless window that starts on the Poincare phase.

    The row has every :data:`STAT_COLUMNS` entry; the points are every
    ``samples_per_mesh``-th sample.  Floating-point warnings are silenced: an overflow
    shows as a non-finite number, which each caller handles (see :func:`non_finite`).
    """
    with np.errstate(all='ignore'):
        return frequency_row(dte, dte_rate, contact, omega, samples_per_mesh, period_max,
                             period_tol)


class SweepBuilder:
    """
    Collect one direction's frequencies and build its :class:`SweepResult`.

    ``window`` gives ``period_max`` and ``period_tol`` (a
    :class:`~gear_dyn_ros.core.settings.WindowSettings`); ``record``: the Poincare points
    per frequency of an empty result.  The Poincare array is as wide as the fewest points
    of any frequency (every window of a sweep has ``record`` of them; a bag's windows have
    what their markers say, and a longer one is cut to the shortest).
    """

    def __init__(self, direction, window, label='', record=0):
        self.direction, self.label, self.record = direction, label, record
        self.period_max, self.period_tol = window.period_max, window.period_tol
        self.entries = []
        self.status, self.message = 'complete', ''

    def __len__(self):
        return len(self.entries)

    def add_window(self, omega, dte, dte_rate, contact, samples_per_mesh, finite=True,
                   key=None, end_state=None, extra=None):
        """
        Reduce one frequency's window and keep it; returns ``(row, points)``.

        With ``finite`` a non-finite statistic or Poincare point raises FloatingPointError
        naming them, and nothing is kept (see the module docstring).  ``end_state``: the
        integration's state at the end of the window (:data:`END_STATE_COLUMNS`), kept
        when every window of the direction has one.  ``extra``: the window's
        :data:`LYAPUNOV_COLUMNS` values (kept when every window has them).
        """
        row, points = reduce_window(dte, dte_rate, contact, omega, samples_per_mesh,
                                    self.period_max, self.period_tol)
        if finite:
            bad = non_finite(row, points)
            if bad:
                raise FloatingPointError(f'non-finite {", ".join(bad)} (the response '
                                         'overflows float range)')
        self.entries.append((len(self.entries) if key is None else key, float(omega), row,
                             points, None if end_state is None else np.asarray(
                                 end_state, dtype=float), extra))
        return row, points

    def stop(self, omega, reason):
        """Stop the direction at ``omega`` (status 'partial'); the frequencies before stay."""
        self.status, self.message = 'partial', f'stopped at omega = {omega:.6g}: {reason}'

    def result(self, elapsed_s=0.0):
        """Return the :class:`SweepResult` of the frequencies kept, in ``key`` order."""
        entries = sorted(self.entries, key=lambda e: e[0])
        n = len(entries)
        width = min(len(e[3]) for e in entries) if entries else self.record
        poincare = np.full((n, width, 2), np.nan)
        stats = {c: np.full(n, np.nan) for c in STAT_COLUMNS}
        for i, (_, _, row, points, _, _) in enumerate(entries):
            poincare[i] = points[:width]
            for c in STAT_COLUMNS:
                stats[c][i] = row[c]
        omega = np.array([e[1] for e in entries], dtype=float)
        end = None
        if entries and all(e[4] is not None for e in entries):
            end = np.array([e[4] for e in entries], dtype=float).reshape(
                n, len(END_STATE_COLUMNS))
        extra = None
        if entries and all(e[5] is not None for e in entries):
            extra = {c: np.array([e[5][c] for e in entries],
                                 dtype=str if c == 'regime' else float)
                     for c in LYAPUNOV_COLUMNS}
        return SweepResult(self.direction, omega, poincare, stats, self.status, self.message,
                           elapsed_s, self.label, end, extra)
