"""
Calibration benchmark: evaluations per second on each executor, and a paper run's wall time.

Run: ``.venv/bin/python benchmark/bench_calibrate.py [--evaluations 24] [--workers 2]
[--paper DIR ...]``.  One evaluation is what ``gear-dyn calibrate`` does per candidate: an
up and a down sweep with continuation and the residuals against the targets.  The problem
is the recovery case of ``test/test_calibrate.py`` (a dimensionless pair, W 1.7-2.3 step
0.01, 200 + 30 mesh periods per frequency); the same candidates are evaluated serially, in
a local process pool and on a Dask LocalCluster of ``--workers`` processes, so the rates
compare the executors; each executor's start-up (workers, imports, JIT cache load, one
evaluation) is timed apart, as a calibration pays it once.  ``--paper DIR``: also print
the wall time, evaluations and cost of finished ``gear-dyn calibrate`` runs from their
calibration.json.
"""

import argparse
import json
from pathlib import Path
import tempfile
import time

import numpy as np
import yaml

from gear_dyn_ros.analysis import results as res
from gear_dyn_ros.analysis.executor import make_executor
from gear_dyn_ros.analysis.sweep import omega_grid, sweep
from gear_dyn_ros.app.calibrate import build_problem
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import dimensionless_model

WINDOW = {'transient': 200, 'record': 30}
GRID = (1.7, 2.3, 0.01)


def problem(folder):
    """Write the truth's sweep and a start file into ``folder``; returns the Problem."""
    folder = Path(folder)
    for name, a1, load in (('truth', 0.2, 0.3), ('start', 0.14, 0.4)):
        (folder / f'{name}.yaml').write_text(yaml.safe_dump({
            'model': 'dimensionless', 'name': name, 'damping_ratio': 0.02, 'load': load,
            'stiffness': {'cos': [a1]}, 'transmission_error': {'cos': [0.02]}}))
    model, _ = dimensionless_model(load_config(folder / 'truth.yaml'))
    results = sweep(model, omega_grid(*GRID), settings=WINDOW, workers=1)
    res.save_result(folder / 'truth_run', results, {'omega': list(GRID)})
    p, _, _, _ = build_problem(folder / 'start.yaml', [folder / 'truth_run' / 'events.csv'],
                               ['stiffness.cos.0=0.05:0.35', 'load=0.1:0.6'], **WINDOW)
    return p


def main():
    """Time the executors and print the paper runs' numbers."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--evaluations', type=int, default=24)
    parser.add_argument('--workers', type=int, default=2)
    parser.add_argument('--paper', nargs='*', default=[], type=Path,
                        help='output folders of gear-dyn calibrate runs to summarize')
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        p = problem(tmp)
        xs = [[float(rng.uniform(0.1, 0.3)), float(rng.uniform(0.15, 0.5))]
              for _ in range(args.evaluations)]
        p.evaluate(xs[0])  # JIT warm-up and cache load in this process
        costs = {}
        for kind in ('serial', 'processes', 'dask'):
            t0 = time.perf_counter()
            with make_executor(kind, args.workers) as ex:
                ex.run(p.evaluate, xs[:1])  # start-up: workers, imports, JIT cache
                t1 = time.perf_counter()
                recs = ex.run(p.evaluate, xs)
                t2 = time.perf_counter()
                what = ex.describe()
            costs[kind] = [r['cost'] for r in recs]
            print(f'{kind:9s}: start-up + 1 evaluation {t1 - t0:5.1f} s, then {len(xs)} '
                  f'evaluations in {t2 - t1:5.1f} s = {len(xs) / (t2 - t1):5.2f} '
                  f'evaluations/s ({what}; {len(p.grids[0])} frequencies x 2 directions '
                  'each)')
        same = all(costs[k] == costs['serial'] for k in costs)
        print(f'identical costs on every executor: {same}')
    for d in args.paper:
        info = json.loads((d / 'calibration.json').read_text())
        t = info['targets'][0]['name'] if info['targets'] else '?'
        print(f"{d}: {t}: {info['evaluations']} evaluations ({info['new_evaluations']} new) in "
              f"{info['elapsed_s']:.0f} s wall = {info['new_evaluations'] / info['elapsed_s']:.2f}"
              f" new evaluations/s; best cost {info['best']['cost']:.4g}; {info['executor']}")


if __name__ == '__main__':
    main()
