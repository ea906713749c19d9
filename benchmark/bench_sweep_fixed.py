"""
Fixed costs of ``gear-dyn sweep``: kernel start-up, CSV tables, plots; end to end.

Run: ``.venv/bin/python benchmark/bench_sweep_fixed.py [--repeat 3] [--tree DIR]``.  Times
``gear-dyn sweep nasa_12_36 --out DIR`` end to end in a subprocess (wall, and CPU of the
command with its worker processes; medians of ``--repeat`` runs), then each fixed cost in
this process, every one against what it replaced, measured in the same run:

- the kernels' first use in a process (numba's set-up and the cached machine code loaded),
  paid by each forked worker unless :func:`~gear_dyn_ros.analysis.sweep.warm_kernels` ran
  before the fork (a fork of a warm process, then a fork of a cold one);
- ``summary.csv`` and ``poincare.csv`` written column by column
  (:func:`~gear_dyn_ros.analysis.results.write_columns`) against the csv module row by row
  (:func:`~gear_dyn_ros.analysis.results.write_rows`), checked to give the same bytes;
- the two sweep plots (PNG and SVG each), and the matplotlib import they need.

``--tree DIR`` times the end-to-end command of another checkout (e.g. a ``git worktree`` of
an older commit) in the same run, for a before/after comparison on one machine.
"""

import argparse
import os
from pathlib import Path
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _children_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def end_to_end(tree, repeat, out):
    """Return (median wall s, median CPU s) of ``gear-dyn sweep nasa_12_36`` run from ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = _children_cpu(), time.perf_counter()
        r = subprocess.run([sys.executable, '-m', 'gear_dyn_ros.app.cli', 'sweep', 'nasa_12_36',
                            '--out', str(out), '--no-progress'], cwd=tree, env=env,
                           capture_output=True, text=True)
        walls.append(time.perf_counter() - t0)
        cpus.append(_children_cpu() - c0)
        if r.returncode != 0:
            raise SystemExit(f'gear-dyn sweep failed in {tree}:\n{r.stdout}{r.stderr}')
    return statistics.median(walls), statistics.median(cpus)


def first_use_in_fork(model, warm):
    """CPU seconds a forked child spends on its first frequency (parent warmed or not)."""
    from gear_dyn_ros.analysis.sweep import run_sweep, warm_kernels
    omegas = np.array([1.0])
    settings = {'transient': 10, 'record': 5}
    if warm:
        warm_kernels([(model, omegas, 'up', settings)])
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: one frequency, its CPU time back through the pipe
        c0 = time.process_time()
        run_sweep(model, omegas, 'up', settings)
        os.write(write, repr(time.process_time() - c0).encode())
        os._exit(0)
    os.close(write)
    with os.fdopen(read) as fh:
        spent = float(fh.read())
    os.waitpid(pid, 0)
    return spent


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--tree', type=Path, help='another checkout to time end to end')
    args = parser.parse_args()
    print(f'machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}')
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, tree in (('this tree', ROOT), ('--tree', args.tree)):
            if tree is None:
                continue
            wall, cpu = end_to_end(tree.resolve(), args.repeat, tmp / 'e2e')
            print(f'gear-dyn sweep nasa_12_36 ({name}): {wall:.2f} s wall, {cpu:.2f} s CPU '
                  f'(median of {args.repeat})')
        # Each part in a fresh process: a cold one first (the fork of a cold parent).
        code = ('import sys; sys.path.insert(0, %r); from benchmark.bench_sweep_fixed import '
                'parts; parts(%r)' % (str(ROOT), str(tmp / 'e2e')))
        r = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                           text=True)
        print(r.stdout + r.stderr, end='')
        return r.returncode


def parts(result_dir):
    """Time each fixed cost in this (fresh) process; ``result_dir``: a sweep's results."""
    from gear_dyn_ros.analysis import results as res
    from gear_dyn_ros.core.config import load_config
    from gear_dyn_ros.core.model import dimensionless_model
    model, _ = dimensionless_model(load_config('nasa_12_36'))
    cold = first_use_in_fork(model, warm=False)
    warm = first_use_in_fork(model, warm=True)
    print(f'first frequency in a forked worker: {cold:.3f} s CPU from a cold parent, '
          f'{warm:.3f} s from a warm one (warm_kernels before the fork)')
    results, meta = res.load_result(result_dir)
    scales = res.physical_scales(meta)
    n = sum(int(np.isfinite(r.poincare[:, :, 0]).sum()) for r in results.values())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        times = {'rows': [], 'columns': []}
        for _ in range(3):
            c0 = time.process_time()
            res._write_csv(tmp / 'p_rows.csv', res.POINCARE_COLUMNS, res.poincare_rows(results))
            res._write_csv(tmp / 's_rows.csv', res.summary_columns(scales),
                           res.summary_rows(results, scales))
            c1 = time.process_time()
            res.write_columns(tmp / 'p_cols.csv', res.POINCARE_COLUMNS,
                              res.poincare_blocks(results))
            res.write_columns(tmp / 's_cols.csv', res.summary_columns(scales),
                              res.summary_blocks(results, scales))
            times['rows'].append(c1 - c0)
            times['columns'].append(time.process_time() - c1)
        same = all((tmp / f'{k}_rows.csv').read_bytes() == (tmp / f'{k}_cols.csv').read_bytes()
                   for k in 'ps')
        print(f'poincare.csv ({n} points) + summary.csv: csv module row by row '
              f'{min(times["rows"]):.3f} s CPU, column by column {min(times["columns"]):.3f} s '
              f'({"same bytes" if same else "BYTES DIFFER"})')
        c0 = time.process_time()
        from gear_dyn_ros.analysis import plotting
        c1 = time.process_time()
        spent = []
        for _ in range(3):
            c2 = time.process_time()
            plotting.save_sweep_plots(results, tmp, title='NASA 12/36', scales=scales)
            spent.append(time.process_time() - c2)
        print(f'matplotlib import {c1 - c0:.3f} s CPU; the two sweep plots (PNG + SVG) '
              f'{min(spent):.3f} s CPU')
        if not same:
            raise SystemExit(1)


if __name__ == '__main__':
    sys.exit(main())
