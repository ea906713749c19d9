"""
One executor interface for independent tasks: serial, a local process pool, or Dask.

:func:`make_executor` returns an :class:`Executor` whose ``run(fn, items, progress)``
returns ``[fn(item) for item in items]`` in item order, computed

- ``'serial'``: in this process;
- ``'processes'``: in a local process pool (fork where available, as
  :func:`gear_dyn_ros.analysis.sweep.run_tasks` does);
- ``'dask'``: on a ``dask.distributed`` LocalCluster started here (``workers`` processes
  of one thread each: the numba kernels hold the GIL);
- ``'tcp://host:8786'`` (any address with ``://``): on an existing Dask cluster
  (``dask scheduler`` + ``dask worker`` processes that can import gear_dyn_ros).

``fn`` and the items must be picklable (module-level functions, plain data, the
project's dataclasses).  :func:`run_tasks` has the signature and return of
:func:`gear_dyn_ros.analysis.sweep.run_tasks` plus ``executor``, so ``gear-dyn sweep
--grid`` and ``gear-dyn study`` can run their sweeps on the same executor.
"""

from concurrent.futures import as_completed, ProcessPoolExecutor
import multiprocessing
import os

from .progress import Progress
from .sweep import run_sweep
from ..core.errors import ConfigError

KINDS = ('serial', 'processes', 'dask')


def _check_workers(workers):
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f'--workers: invalid value {workers!r}; allowed: an integer >= 1')
    return workers


def _done(i, value, progress, on_result):
    if on_result is not None:
        on_result(i, value)
    if progress is not None:
        progress(1)


class Executor:
    """Base: run ``fn`` on every item, results in item order (serial in this process)."""

    kind = 'serial'

    def __init__(self, workers=None):
        self.workers = _check_workers(workers) or 1

    def run(self, fn, items, progress=None, on_result=None):
        """
        Return ``[fn(x) for x in items]``.

        ``progress(1)`` and ``on_result(index, result)`` are called as each item finishes
        (in any order), e.g. to store results before the whole batch is done.
        """
        out = []
        for i, x in enumerate(items):
            out.append(fn(x))
            _done(i, out[-1], progress, on_result)
        return out

    def describe(self):
        """One line: what runs the tasks."""
        return 'serial (this process)'

    def close(self):
        """Release the workers (nothing to do here)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ProcessExecutor(Executor):
    """A local process pool (fork where the platform has it, else spawn)."""

    kind = 'processes'

    def __init__(self, workers=None):
        self.workers = _check_workers(workers) or os.cpu_count() or 1
        self._pool = None

    def _get_pool(self):
        if self._pool is None:
            ctx = multiprocessing.get_context(
                'fork' if 'fork' in multiprocessing.get_all_start_methods() else 'spawn')
            self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx)
        return self._pool

    def run(self, fn, items, progress=None, on_result=None):
        """Run the items in the pool; results in item order."""
        items = list(items)
        if self.workers <= 1 or len(items) <= 1:
            return super().run(fn, items, progress, on_result)
        pool = self._get_pool()
        futures = {pool.submit(fn, x): i for i, x in enumerate(items)}
        out = [None] * len(items)
        for f in as_completed(futures):
            out[futures[f]] = f.result()
            _done(futures[f], out[futures[f]], progress, on_result)
        return out

    def describe(self):
        """One line: what runs the tasks."""
        return f'local process pool, {self.workers} workers'

    def close(self):
        """Shut the pool down."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


class DaskExecutor(Executor):
    """
    Tasks on ``dask.distributed``: a LocalCluster started here, or an existing scheduler.

    ``scheduler`` None starts ``LocalCluster(n_workers=workers, threads_per_worker=1)``
    (``processes=False``: threads in this process, for tests); an address connects a
    ``Client`` to it (``workers`` is then ignored: the cluster has what it has).
    """

    kind = 'dask'

    def __init__(self, workers=None, scheduler=None, processes=True):
        from dask.distributed import Client, LocalCluster

        self.workers = _check_workers(workers) or os.cpu_count() or 1
        self.scheduler = scheduler
        self._cluster = None
        try:
            if scheduler is None:
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                             processes=processes, dashboard_address=':0')
                self.client = Client(self._cluster)
            else:
                self.client = Client(scheduler, timeout='10s')
        except (OSError, TimeoutError, RuntimeError) as exc:
            if self._cluster is not None:
                self._cluster.close()
            hint = ('; a script that starts a LocalCluster must guard its main code with '
                    "if __name__ == '__main__': (the workers are spawned processes that "
                    'import it)' if scheduler is None else '')
            raise ConfigError(f'--scheduler: {scheduler or "LocalCluster"}: cannot connect or '
                              f'start ({type(exc).__name__}: {exc}); allowed: a running '
                              f'scheduler address such as tcp://host:8786{hint}') from None

    def run(self, fn, items, progress=None, on_result=None):
        """Submit every item, gather in item order (callbacks as for the serial run)."""
        from dask.distributed import as_completed as dask_completed

        items = list(items)
        if not items:
            return []
        futures = self.client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out = [None] * len(items)
        for f in dask_completed(futures):
            out[index[f.key]] = f.result()
            _done(index[f.key], out[index[f.key]], progress, on_result)
        return out

    def describe(self):
        """One line: what runs the tasks."""
        n = len(self.client.scheduler_info().get('workers', {}))
        where = f'scheduler {self.scheduler}' if self.scheduler else 'LocalCluster'
        return f'dask.distributed {where}, {n} workers'

    def close(self):
        """Close the client (and the LocalCluster started here)."""
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_executor(kind='dask', workers=None, processes=True):
    """
    Return an :class:`Executor`: ``kind`` is one of :data:`KINDS` or a scheduler address.

    An unknown kind raises :class:`ConfigError` naming it.
    """
    if isinstance(kind, str) and '://' in kind:
        return DaskExecutor(workers, scheduler=kind)
    if kind == 'serial':
        return Executor(workers)
    if kind == 'processes':
        return ProcessExecutor(workers)
    if kind == 'dask':
        return DaskExecutor(workers, processes=processes)
    raise ConfigError(f'--scheduler: invalid value {kind!r}; allowed: '
                      + ', '.join(KINDS) + ', or a Dask scheduler address tcp://host:port')


def _sweep_task(task):
    return run_sweep(*task)


def run_tasks(tasks, workers=None, progress=False, executor=None):
    """
    Run sweep tasks (tuples of :func:`~gear_dyn_ros.analysis.sweep.run_sweep` arguments).

    A drop-in for :func:`gear_dyn_ros.analysis.sweep.run_tasks`: the same arguments and the
    :class:`SweepResult` list in task order.  ``executor``: an :class:`Executor` to run
    them on (kept open; the caller closes it); None: a local process pool of ``workers``
    (default: all cores), closed here.  The progress bar counts frequencies, each task's
    when it finishes (per-frequency progress needs the pool of ``sweep.run_tasks``).
    """
    tasks = list(tasks)
    bar = Progress(sum(len(t[1]) for t in tasks), progress)
    own = executor is None
    if own:
        executor = (Executor() if min(workers or os.cpu_count() or 1, len(tasks)) <= 1
                    else ProcessExecutor(min(workers or os.cpu_count() or 1, len(tasks))))
    try:
        sizes = [len(t[1]) for t in tasks]
        done = []

        def count(n):
            bar.add(sizes[len(done)] if len(done) < len(sizes) else 0)
            done.append(n)

        return executor.run(_sweep_task, tasks, count)
    finally:
        bar.close()
        if own:
            executor.close()
