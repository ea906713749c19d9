"""
Speed parity: this tree's engine against the old engine (commit 12075b4), in the same run.

Run: ``.venv/bin/python benchmark/bench_parity.py [--before /tmp/before] [--rounds 5]``
(the old tree: ``git worktree add /tmp/before 12075b4``).  Each round starts one worker
process per tree (``PYTHONPATH`` set to that tree), alternating which goes first, so both
see the same machine load; a worker loads the kernels from its cache, warms them and
times every case with ``time.process_time`` (best of a few repeats inside the worker).
The table shows each case's best CPU time over the rounds for both trees and the ratio
ours / before (below 1: ours is faster).  ``--compile`` adds a cold compile (an empty
``NUMBA_CACHE_DIR``) of every kernel a node uses, once per tree (wall time).

Cases (NASA preset, forward flank, 32 samples per mesh period):

- ``skip2000 W``: ``skip(2000)`` with the tables built (transient stepping; ours with
  ``leap = False``, the stepping road);
- ``leap2000 W`` (ours only): the same with the multi-period leap (``GearSolver.leap``,
  :mod:`gear_dyn_ros.engine.leap`), which takes the periods at once where it is proven
  safe (not at a W whose response switches branches);
- ``tick W``: ``set_omega`` to a new W and ``step(n_mesh=30)`` (a ramping node's tick:
  table building plus 30 periods), per tick;
- ``tables W``: ``set_omega`` to a new W and one sample (building the RK4 tables: all
  branches in the old engine, the branches entered in ours);
- ``direct W``: ``step_direct`` of one mesh period (a ramp tick without tables);
- ``free``: ``step_free`` of 100 samples at W = lowest_mesh_omega / 2 (the time regime);
- ``monodromy`` (ours only): one mesh period with its Jacobian.
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

HERE = Path(__file__).resolve().parent
OURS = HERE.parent
OMEGAS = (0.5, 1.0, 2.0)


def _model():
    import gear_dyn_ros
    # Not try/except ImportError: the venv's editable install would supply a missing
    # gear_dyn_ros.core from the main tree.
    if (Path(gear_dyn_ros.__file__).parent / 'core').is_dir():
        from gear_dyn_ros.core.config import load_config
        from gear_dyn_ros.core.model import dimensionless_model
    else:  # the old layout
        from gear_dyn_ros.config import load_config
        from gear_dyn_ros.model import dimensionless_model
    return dimensionless_model(load_config('nasa_12_36'))[0]


def _best(func, repeat):
    """Return the best process time of ``repeat`` calls of ``func`` (each after a setup)."""
    best = float('inf')
    for _ in range(repeat):
        t0 = time.process_time()
        func()
        best = min(best, time.process_time() - t0)
    return best


def _cases(repeat):
    """Time every case in this process; return {name: seconds}."""
    from gear_dyn_ros.engine import GearSolver
    from gear_dyn_ros.engine.solver import lowest_mesh_omega
    model = _model()
    res = {}
    for w in OMEGAS:
        g = GearSolver(model, w)
        g.leap = False  # the stepping road (the old engine has no leap)
        g.skip(10)
        res[f'skip2000 {w}'] = _best(lambda g=g: g.skip(2000), repeat)
        if hasattr(GearSolver, 'leap'):
            fast = GearSolver(model, w)
            fast.skip(10)
            res[f'leap2000 {w}'] = _best(lambda g=fast: g.skip(2000), repeat)
        ticks = iter(range(1, 10 ** 6))

        def tick(g=g, w=w, ticks=ticks):
            g.set_omega(w * (1.0 + 1e-4 * next(ticks)))
            g.step(n_mesh=30)
        tick()
        res[f'tick {w}'] = _best(tick, 3 * repeat)

        def tables(g=g, w=w, ticks=ticks):
            g.set_omega(w * (1.0 + 1e-4 * next(ticks)))
            g.step(n_samples=1)
        res[f'tables {w}'] = _best(tables, 3 * repeat)
        g.set_omega(w)
        g.step_direct(32)
        res[f'direct {w}'] = _best(lambda g=g: g.step_direct(32), 3 * repeat)
    w_low = lowest_mesh_omega(32)
    g = GearSolver(model, 1.0)
    g.step_free(2, 0.01, 0.5 * w_low)
    interval = 2.0 * 3.141592653589793 / (w_low * 32)
    res['free'] = _best(lambda: g.step_free(100, interval, 0.5 * w_low), repeat)
    if hasattr(g, 'monodromy'):
        g = GearSolver(model, 1.0)
        g.monodromy(1)
        res['monodromy'] = _best(lambda: g.monodromy(1), repeat)
    return res


def _compile():
    """Wall time from import to the first run of every kernel a node uses (cold cache)."""
    t0 = time.perf_counter()
    from gear_dyn_ros.engine import GearSolver
    g = GearSolver(_model(), 1.0)
    g.step(n_mesh=2)
    g.skip(20)
    g.record(2)
    g.step_direct(4)
    g.step_free(2, 0.5, 0.0)
    g.align(1.0)
    return {'compile': time.perf_counter() - t0}


def worker(args):
    """Print the JSON of this process's timings (the tree is the one on PYTHONPATH)."""
    import gear_dyn_ros
    res = _compile() if args.compile_only else _cases(args.repeat)
    res['_tree'] = str(Path(gear_dyn_ros.__file__).resolve().parent.parent)
    print(json.dumps(res))


def _spawn(tree, extra, env_extra=None):
    env = dict(os.environ, PYTHONPATH=str(tree), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               **(env_extra or {}))
    out = subprocess.run([sys.executable, __file__, '--worker', *extra], env=env,
                         check=True, capture_output=True, text=True).stdout
    res = json.loads(out.strip().splitlines()[-1])
    if Path(res.pop('_tree')) != Path(tree).resolve():
        raise RuntimeError(f'worker imported gear_dyn_ros from elsewhere than {tree}')
    return res


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--before', default='/tmp/before')
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--compile', action='store_true')
    parser.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--compile-only', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args)
        return
    trees = {'before': Path(args.before), 'ours': OURS}
    best = {name: {} for name in trees}
    for r in range(args.rounds):
        order = list(trees) if r % 2 == 0 else list(trees)[::-1]
        for name in order:
            for case, t in _spawn(trees[name], ['--repeat', str(args.repeat)]).items():
                best[name][case] = min(best[name].get(case, float('inf')), t)
    if args.compile:
        for name in trees:
            with tempfile.TemporaryDirectory() as cache:
                best[name].update(_spawn(trees[name], ['--compile-only'],
                                         {'NUMBA_CACHE_DIR': cache}))
    print(f'best CPU time of {args.rounds} interleaved rounds (compile: wall, once), '
          f'{os.cpu_count()} cores')
    print(f"{'case':16s} {'before':>11s} {'ours':>11s} {'ours/before':>12s}")
    for case in best['ours']:
        a, b = best['before'].get(case), best['ours'][case]
        ratio = f'{b / a:12.2f}' if a else f"{'-':>12s}"
        before = f'{a * 1e3:8.3f} ms' if a else f"{'-':>11s}"
        print(f'{case:16s} {before} {b * 1e3:8.3f} ms {ratio}')


if __name__ == '__main__':
    main()
