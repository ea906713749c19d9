"""
Up and down frequency sweeps with continuation, run in parallel processes.

Each frequency starts from the end state of the previous one (the first from the static
equilibrium), integrates ``transient`` mesh periods without recording and ``record`` mesh
periods recording the Poincare points and the statistics of lambda bar.  Sweeping the same
range up and down follows the coexisting branches from both sides (hysteresis).  A
frequency whose state or any statistic is not finite (the solver's FloatingPointError or
IntegrationError, or an overflow in the statistics) stops that direction: status 'partial',
the message names the frequency, the frequencies before it are kept.  The rows are built
by :class:`~gear_dyn_ros.analysis.builder.SweepBuilder`, as a recorded bag's are.

Settings come as the three objects of :mod:`gear_dyn_ros.core.settings` or as one flat
mapping, validated once by :func:`resolve_settings`; the workers get the objects.
"""

from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
import dataclasses
import multiprocessing
import os
import queue as queue_mod
import time

import numpy as np

from .builder import (END_STATE_COLUMNS, STAT_COLUMNS, SweepBuilder,  # noqa: F401 (API)
                      SweepResult)
from .lyapunov import classify, largest_lyapunov, LyapunovEstimate
from .poincare import response_period
from .progress import Progress
from .restart import end_state
from ..core.errors import ConfigError, GearDynError, IntegrationError
from ..core.settings import (DIRECTIONS, IntegratorSettings, ordered, SamplingSettings,
                             split_settings, WindowSettings)
from ..engine.solver import GearSolver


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


def resolve_settings(settings=None, samples_per_mesh=None):
    """
    Return ``(IntegratorSettings, SamplingSettings, WindowSettings)`` from either form.

    ``settings`` is None (every default), a flat mapping of setting keys (validated here,
    once, by :func:`~gear_dyn_ros.core.settings.split_settings`; an unknown key or a bad
    value raises ConfigError naming it) or the three settings objects, used as they are.
    ``samples_per_mesh`` (None: the settings' own) sets the sampling resolution; given
    both ways with different values it raises ConfigError.
    """
    if settings is None or isinstance(settings, Mapping):
        values = dict(settings or {})
        if samples_per_mesh is not None:
            if values.get('samples_per_mesh', samples_per_mesh) != samples_per_mesh:
                raise ConfigError(f"samples_per_mesh: given twice ({values['samples_per_mesh']!r}"
                                  f' in the settings, {samples_per_mesh!r} as an argument)')
            values['samples_per_mesh'] = samples_per_mesh
        return split_settings(values)
    objects = tuple(settings)
    kinds = (IntegratorSettings, SamplingSettings, WindowSettings)
    if len(objects) != 3 or not all(isinstance(o, k) for o, k in zip(objects, kinds)):
        raise ConfigError('settings: invalid value; allowed: a mapping of settings or '
                          '(IntegratorSettings, SamplingSettings, WindowSettings)')
    integrator, sampling, window = objects
    if samples_per_mesh is not None and samples_per_mesh != sampling.samples_per_mesh:
        raise ConfigError(f'samples_per_mesh: given twice ({sampling.samples_per_mesh!r} in '
                          f'the sampling settings, {samples_per_mesh!r} as an argument)')
    return integrator, sampling, window


def run_sweep(model, omegas, direction='up', settings=None, samples_per_mesh=None,
              progress=None, label='', keep_solver=False, lyapunov=False):
    """
    Sweep ``omegas`` in the given direction with continuation.

    Parameters
    ----------
    model : :class:`gear_dyn_ros.core.model.Dimensionless`.
    omegas : frequencies W; sorted ascending for 'up' and descending for 'down'.
    settings : a flat mapping of settings or the three settings objects (see
        :func:`resolve_settings`).
    samples_per_mesh : phase-grid resolution (RK4 steps are a multiple of it); None: the
        settings' (default 32).
    progress : callable called with 1 after each frequency, or None.
    keep_solver : also return the solver, at the end of the last frequency (to record
        more of the branch reached, e.g. a time history).
    lyapunov : also compute, per frequency, the largest Lyapunov exponent over the
        recorded periods (Benettin, from the same state as the record) and the regime
        label (:mod:`gear_dyn_ros.analysis.lyapunov`); the result's ``extra`` holds them.
        The sweep's states and Poincare points are the same as without it.

    A non-finite state or statistic stops the sweep at that frequency with status
    'partial' and a message ``stopped at omega = W: ...``; nothing non-finite is kept.
    """
    omegas = ordered(omegas, direction)
    integrator, sampling, window = resolve_settings(settings, samples_per_mesh)
    if lyapunov and integrator.method != 'rk4':
        raise ConfigError(f'lyapunov: method {integrator.method!r}; allowed: rk4 (the '
                          'variational equation uses the RK4 step maps)')
    spm = sampling.samples_per_mesh
    builder = SweepBuilder(direction, window, label, window.record)
    t0 = time.perf_counter()
    solver = None
    for w in omegas:
        try:
            if solver is None:
                solver = GearSolver(model, float(w), spm, integrator=integrator,
                                    poincare_phase=sampling.poincare_phase)
            else:
                solver.set_omega(float(w))
            solver.skip(window.transient)
            start = (solver.y, solver.t, solver.phase_index)
            samples = solver.step(n_mesh=window.record)
            extra = lyapunov_row(solver, samples, spm, window, start) if lyapunov else None
            builder.add_window(float(w), samples.dte, samples.dte_rate, samples.contact, spm,
                               end_state=end_state(solver), extra=extra)
        except (FloatingPointError, OverflowError, ZeroDivisionError, IntegrationError,
                ConfigError) as exc:
            builder.stop(w, exc)
            break
        if progress is not None:
            progress(1)
    result = builder.result(time.perf_counter() - t0)
    if result.end_state is None:  # no frequency done: still a result with states
        result.end_state = np.zeros((0, len(END_STATE_COLUMNS)))
    return (result, solver) if keep_solver else result


def lyapunov_row(solver, samples, samples_per_mesh, window, start):
    """
    Return the :data:`~.builder.LYAPUNOV_COLUMNS` of one recorded window.

    ``solver`` stands at the end of the window, ``start`` = (y, tau, phase index) where it
    began.  A window with a period P (Poincare points) gets the exponent's exact limit on
    that orbit, log(max |mu|) / P from the monodromy over P periods at its end (the
    Benettin sum over the window tends to it; the error column is 0); a window without
    one gets Benettin's estimate over the recorded periods from ``start``
    (:func:`~.lyapunov.largest_lyapunov`), then the regime rules with their continuation
    check (:func:`~.lyapunov.classify`).  The solver is left at the end of the window.
    """
    points = np.column_stack([samples.dte[samples_per_mesh - 1::samples_per_mesh],
                              samples.dte_rate[samples_per_mesh - 1::samples_per_mesh]])
    period = response_period(points, window.period_max, window.period_tol)
    end = (solver.y, solver.t, solver.phase_index)
    try:
        if period > 0:
            mu = np.abs(np.linalg.eigvals(solver.monodromy(period)))
            estimate = LyapunovEstimate(float(np.log(mu.max()) / period), 0.0, True, period,
                                        np.zeros(0))
        else:
            solver.reset(*start[0], tau=start[1], phase_index=start[2])
            estimate = largest_lyapunov(solver, window.record, max_mesh=5 * window.record)
    finally:
        solver.reset(*end[0], tau=end[1], phase_index=end[2])
    regime, _ = classify(solver, points, period, estimate, period_max=window.period_max,
                         period_tol=window.period_tol)
    return {'lyapunov': estimate.exponent, 'lyapunov_error': estimate.error,
            'regime': regime}


_QUEUE = None


def _init_worker(q):
    global _QUEUE
    _QUEUE = q


def _report(n):
    if _QUEUE is not None:
        _QUEUE.put(n)


def _task(args):
    return run_sweep(*_with_progress(args, _report))


def _with_progress(task, progress):
    """
    Task tuple (positional :func:`run_sweep` arguments) with ``progress`` in its place.

    A task is ``(model, omegas, direction, settings)`` or longer, up to every positional
    argument of :func:`run_sweep` (``lyapunov`` last).
    """
    task = tuple(task) + (None,) * max(0, 5 - len(task))
    return task[:5] + (progress,) + task[6:]


def warm_kernels(tasks):
    """
    Load the kernels every task needs in this process, so that forked workers start warm.

    The first use of the numba kernels in a process costs about 0.45 s of CPU (numba's
    typing and target set-up, the cached machine code loaded), paid by every worker forked
    before it.  One frequency of each distinct (model type, integrator settings, sampling,
    Lyapunov) set of the tasks is run here, at its highest W (the fewest steps a mesh
    period), with a 1 + 2 mesh-period window, and thrown away; a failure is left to the
    real run to report.
    """
    seen = set()
    for task in tasks:
        task = _with_progress(task, None)
        model, omegas, direction, settings = task[:4]
        lyapunov = bool(task[8]) if len(task) > 8 else False
        try:
            integrator, sampling, window = resolve_settings(settings, task[4])
            key = (type(model), integrator, sampling.samples_per_mesh, lyapunov)
            if key in seen or not len(omegas):
                continue
            seen.add(key)
            brief = dataclasses.replace(window, transient=1, record=2)
            fastest = np.max(np.asarray(omegas, dtype=float))  # fewest steps a period
            run_sweep(model, np.array([fastest]), direction, (integrator, sampling, brief),
                      lyapunov=lyapunov)
        except (GearDynError, ArithmeticError, ValueError, TypeError):
            continue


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
        results = [run_sweep(*_with_progress(t, bar.add)) for t in tasks]
        bar.close()
        return results
    fork = 'fork' in multiprocessing.get_all_start_methods()
    if fork:
        warm_kernels(tasks)
    ctx = multiprocessing.get_context('fork' if fork else 'spawn')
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


def _run(tasks, workers, progress, executor):
    """Run sweep tasks here (:func:`run_tasks`) or on an executor (Dask, ...)."""
    if executor is None:
        return run_tasks(tasks, workers, progress)
    from .executor import run_tasks as run_on  # (executor imports this module)
    return run_on(tasks, workers, progress, executor)


def sweep(model, omegas, directions=DIRECTIONS, settings=None, samples_per_mesh=None,
          workers=None, progress=False, label='', lyapunov=False, executor=None):
    """
    Up and/or down sweeps of one model in parallel; returns {direction: SweepResult}.

    ``settings``, ``samples_per_mesh`` and ``lyapunov`` as for :func:`run_sweep`, validated
    once here; ``executor``: an :class:`~gear_dyn_ros.analysis.executor.Executor` to run the
    directions on (None: a local process pool of ``workers``).
    """
    settings = resolve_settings(settings, samples_per_mesh)
    tasks = [(model, omegas, d, settings, None, None, '', False, lyapunov)
             for d in directions]
    results = _run(tasks, workers, progress, executor)
    for r in results:
        r.label = label
    return {r.direction: r for r in results}


def sweep_grid(models, omegas, directions=DIRECTIONS, settings=None, samples_per_mesh=None,
               workers=None, progress=False, lyapunov=False, executor=None):
    """
    Sweeps of several models (e.g. a backlash x damping grid) all in one process pool.

    ``models`` maps a label to a Dimensionless model; returns {label: {direction: result}}.
    ``settings`` and ``samples_per_mesh`` as for :func:`run_sweep`, validated once here;
    ``executor`` as for :func:`sweep` (what ``gear-dyn sweep --grid`` and ``gear-dyn study``
    run on with ``--scheduler``).
    """
    settings = resolve_settings(settings, samples_per_mesh)
    labels = list(models)
    tasks = [(models[k], omegas, d, settings, None, None, '', False, lyapunov)
             for k in labels for d in directions]
    results = _run(tasks, workers, progress, executor)
    out = {k: {} for k in labels}
    for (k, d), r in zip([(k, d) for k in labels for d in directions], results):
        r.label = k
        out[k][d] = r
    return out
