"""
Up and down frequency sweeps with continuation, run in parallel processes.

Each frequency starts from the end state of the previous one (the first from the static
equilibrium), integrates ``transient`` mesh periods without recording and ``record`` mesh
periods recording the Poincare points and the statistics of lambda bar.  Sweeping the same
range up and down follows the coexisting branches from both sides (hysteresis).  A
frequency whose state or any statistic is not finite (the solver's FloatingPointError, or
an overflow in the statistics) stops that direction: status 'partial', the message names
the frequency, the frequencies before it are kept.
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import multiprocessing
import os
import queue as queue_mod
import sys
import time

import numpy as np

from .summary import frequency_row, SUMMARY_STATS
from ..core.errors import ConfigError
from ..core.params import SOLVER
from ..core.settings import ordered
from ..engine.solver import GearSolver

STAT_COLUMNS = SUMMARY_STATS + ('period',)
DIRECTIONS = ('up', 'down')


@dataclass
class SweepResult:
    """
    One sweep direction: per frequency the Poincare points and the statistics.

    ``poincare`` is (n_omega, record, 2) of (lambda bar, lambda bar'); ``stats`` maps each
    of :data:`STAT_COLUMNS` to an (n_omega,) array.  ``status`` is 'complete' or 'partial'
    (with ``message`` saying why; the frequencies done are kept).
    """

    direction: str
    omega: np.ndarray
    poincare: np.ndarray
    stats: dict
    status: str = 'complete'
    message: str = ''
    elapsed_s: float = 0.0
    label: str = ''
    extra: dict = field(default_factory=dict)

    def __len__(self):
        return self.omega.size


def omega_grid(start, stop, step):
    """Frequencies start, start + step, ..., stop (inclusive within round-off), ascending."""
    for name, v in (('start', start), ('stop', stop), ('step', step)):
        if not np.isfinite(v) or v <= 0:
            raise ConfigError(f'--omega {name}: invalid value {v!r}; allowed: a finite number '
                              '> 0')
    if stop < start:
        raise ConfigError(f'--omega: stop {stop!r} is below start {start!r}')
    n = int(np.floor((stop - start) / step + 1e-9)) + 1
    if n > 1_000_000:
        raise ConfigError(f'--omega: {n} frequencies; allowed: at most 1000000')
    # Rounded to 12 significant digits so that 0.2 + 38 * 0.01 prints as 0.58.
    grid = start + step * np.arange(n)
    return np.array([float(f'{w:.12g}') for w in grid])


def solver_options(settings):
    """Validate solver settings from a partial mapping, filling the defaults."""
    out = {k: s.default for k, s in SOLVER.items()}
    for k, v in settings.items():
        if k not in SOLVER:
            raise ConfigError(f'{k}: unknown solver setting; allowed: ' + ', '.join(SOLVER))
        out[k] = SOLVER[k].validate(v)
    return out


def run_sweep(model, omegas, direction='up', settings=None, samples_per_mesh=32,
              progress=None, label='', keep_solver=False):
    """
    Sweep ``omegas`` in the given direction with continuation.

    Parameters
    ----------
    model : :class:`gear_dyn_ros.core.model.Dimensionless`.
    omegas : frequencies W; sorted ascending for 'up' and descending for 'down'.
    settings : solver settings (see :data:`gear_dyn_ros.core.params.SOLVER`).
    samples_per_mesh : phase-grid resolution (RK4 steps are a multiple of it).
    progress : callable called with 1 after each frequency, or None.
    keep_solver : also return the solver, at the end of the last frequency (to record
        more of the branch reached, e.g. a time history).

    A non-finite state or statistic stops the sweep at that frequency with status
    'partial' and a message ``stopped at omega = W: ...``; nothing non-finite is kept.
    """
    omegas = ordered(omegas, direction)
    opts = solver_options(settings or {})
    n, rec = omegas.size, opts['record']
    poincare = np.full((n, rec, 2), np.nan)
    stats = {c: np.full(n, np.nan) for c in STAT_COLUMNS}
    solver_kw = {k: opts[k] for k in ('steps_per_natural_period', 'min_steps_per_mesh',
                                      'rtol', 'atol', 'poincare_phase')}
    t0 = time.perf_counter()
    status, message, done = 'complete', '', 0
    solver = None
    for i, w in enumerate(omegas):
        try:
            if solver is None:
                solver = GearSolver(model, float(w), samples_per_mesh, opts['method'],
                                    **solver_kw)
            else:
                solver.set_omega(float(w))
            solver.skip(opts['transient'])
            samples = solver.step(n_mesh=rec)
            with np.errstate(all='ignore'):
                row, points = frequency_row(samples.dte, samples.dte_rate, samples.contact,
                                            float(w), samples_per_mesh, opts['period_max'],
                                            opts['period_tol'])
            bad = non_finite(row, points)
            if bad:
                raise FloatingPointError(f'non-finite {", ".join(bad)} (the response '
                                         'overflows float range)')
        except (FloatingPointError, OverflowError, ZeroDivisionError, ConfigError) as exc:
            status, message = 'partial', f'stopped at omega = {w:.6g}: {exc}'
            break
        poincare[i, :points.shape[0]] = points
        for c in STAT_COLUMNS:
            stats[c][i] = row[c]
        done = i + 1
        if progress is not None:
            progress(1)
    result = SweepResult(direction, omegas[:done], poincare[:done],
                         {c: v[:done] for c, v in stats.items()}, status, message,
                         time.perf_counter() - t0, label)
    return (result, solver) if keep_solver else result


def non_finite(row, points=None):
    """Return the names of the statistics in ``row`` (and 'poincare') that are not finite."""
    bad = [c for c in STAT_COLUMNS if not np.isfinite(row[c])]
    if points is not None and not np.all(np.isfinite(points)):
        bad.append('poincare')
    return bad


_QUEUE = None


def _init_worker(q):
    global _QUEUE
    _QUEUE = q


def _report(n):
    if _QUEUE is not None:
        _QUEUE.put(n)


def _task(args):
    return run_sweep(*args, progress=_report)


class Progress:
    """A one-line progress bar on stderr (silent unless enabled)."""

    def __init__(self, total, enabled, width=30):
        self.total = max(total, 1)
        self.enabled = enabled
        self.width = width
        self.done = 0
        self.t0 = time.perf_counter()

    def add(self, n):
        """Count n more frequencies done and redraw."""
        self.done += n
        if self.enabled:
            frac = self.done / self.total
            bar = '#' * int(frac * self.width)
            rate = self.done / max(time.perf_counter() - self.t0, 1e-9)
            sys.stderr.write(f'\r[{bar:<{self.width}}] {self.done}/{self.total} '
                             f'frequencies ({rate:.0f}/s)')
            sys.stderr.flush()

    def close(self):
        """End the line."""
        if self.enabled:
            sys.stderr.write('\n')
            sys.stderr.flush()


def run_tasks(tasks, workers=None, progress=False):
    """
    Run sweep tasks (tuples of :func:`run_sweep` arguments) in parallel processes.

    Returns the :class:`SweepResult` list in task order.  With one worker (or one task)
    everything runs in this process.
    """
    total = sum(len(t[1]) for t in tasks)
    bar = Progress(total, progress)
    workers = min(workers or os.cpu_count() or 1, len(tasks))
    if workers <= 1:
        results = [run_sweep(*t, progress=bar.add) for t in tasks]
        bar.close()
        return results
    ctx = multiprocessing.get_context('fork' if 'fork' in
                                      multiprocessing.get_all_start_methods() else 'spawn')
    q = ctx.Queue()
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(q,)) as pool:
        futures = [pool.submit(_task, t) for t in tasks]
        while not all(f.done() for f in futures):
            try:
                bar.add(q.get(timeout=0.1))
            except queue_mod.Empty:
                pass
        results = [f.result() for f in futures]
    while True:
        try:
            bar.add(q.get_nowait())
        except queue_mod.Empty:
            break
    bar.close()
    return results


def sweep(model, omegas, directions=DIRECTIONS, settings=None, samples_per_mesh=32,
          workers=None, progress=False, label=''):
    """Up and/or down sweeps of one model in parallel; returns {direction: SweepResult}."""
    tasks = [(model, omegas, d, settings, samples_per_mesh) for d in directions]
    results = run_tasks(tasks, workers, progress)
    for r in results:
        r.label = label
    return {r.direction: r for r in results}


def sweep_grid(models, omegas, directions=DIRECTIONS, settings=None, samples_per_mesh=32,
               workers=None, progress=False):
    """
    Sweeps of several models (e.g. a backlash x damping grid) all in one process pool.

    ``models`` maps a label to a Dimensionless model; returns {label: {direction: result}}.
    """
    labels = list(models)
    tasks = [(models[k], omegas, d, settings, samples_per_mesh) for k in labels
             for d in directions]
    results = run_tasks(tasks, workers, progress)
    out = {k: {} for k in labels}
    for (k, d), r in zip([(k, d) for k in labels for d in directions], results):
        r.label = k
        out[k][d] = r
    return out
