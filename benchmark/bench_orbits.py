"""
Periodic-orbit benchmark: Newton on one orbit, a continuation over W 0.2-3.5, --lyapunov.

Run: ``.venv/bin/python benchmark/bench_orbits.py`` (after the venv exists).  Prints, on
the NASA preset (forward flank) unless ``--config`` names another:

1. Newton (shooting) on one period-1 orbit at W = 1.2 from a guess 1e-2 off: CPU time per
   solve (median of ``--repeat``), map evaluations, final residual; and the same with the
   orbit's profile (the sampled period for the extremes); also on an impacting orbit of
   the literature example at W = 1.  Target: <= 1 ms.
2. Continuation of the period-1 branch over W 0.2-3.5 at the default resolution (initial
   step 0.01, largest 0.05, one process), detection and location included: wall and CPU
   time (the machine may be shared), points, map evaluations, special points found.
   Target: <= 2 s on one core.
3. One up sweep over W 0.2-3.5 step 0.01 (1000 + 200 mesh periods each) with and without
   ``lyapunov=True``, in this process, interleaved ``--sweeps`` times (best of each): CPU
   times and the overhead.  Target: <= 50 %.
"""

import argparse
import os
import platform
import statistics
import time

from gear_dyn_ros.analysis.continuation import continue_branch
from gear_dyn_ros.analysis.orbits import find_orbit, newton_orbit, OrbitMap
from gear_dyn_ros.analysis.sweep import omega_grid, run_sweep
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import dimensionless_model


def bench_newton(model, omega, repeat):
    """Median seconds of one Newton solve (without and with the profile)."""
    omap = OrbitMap(model, omega)
    ref = find_orbit(model, omega, guess=(1.0 + model.load, 0.0), orbit_map=omap)
    guess = ref.state + 1e-2
    newton_orbit(omap, guess)
    times, full = [], []
    for _ in range(repeat):
        t0 = time.process_time()
        orbit = newton_orbit(omap, guess)
        times.append(time.process_time() - t0)
        t0 = time.process_time()
        find_orbit(model, omega, guess=guess, orbit_map=omap)
        full.append(time.process_time() - t0)
    return statistics.median(times), statistics.median(full), orbit


def main():
    """Run the three benchmarks and print their numbers."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--config', default='nasa_12_36')
    ap.add_argument('--repeat', type=int, default=50)
    ap.add_argument('--skip-sweep', action='store_true')
    ap.add_argument('--sweeps', type=int, default=3, help='sweep pairs timed (best kept)')
    args = ap.parse_args()
    model, _ = dimensionless_model(load_config(args.config))
    print(f'{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}'
          f'; model {args.config}')
    continue_branch(model, 1.0, (1.0 + model.load, 0.0), (0.99, 1.01))  # compile, cache

    lit, _ = dimensionless_model(load_config('literature_example'))
    for name, m, w in ((args.config, model, 1.2), ('literature_example (impacts)', lit, 1.0)):
        newton, full, orbit = bench_newton(m, w, args.repeat)
        print(f'1. Newton, {name}, W = {w}: {newton * 1e3:.3f} ms per solve '
              f'({orbit.iterations} steps, {len(orbit.residuals)} map evaluations, residual '
              f'{orbit.residual:.1e}); with the profile {full * 1e3:.3f} ms; max |mu| '
              f'{orbit.max_multiplier:.6f}')

    t0, c0 = time.perf_counter(), time.process_time()
    branch = continue_branch(model, 0.2, (1.0 + model.load, 0.0), (0.2, 3.5), ds=0.01,
                             ds_max=0.05, both=False)[0]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    kinds = ', '.join(f'{b.kind} {b.omega:.6f}' for b in branch.bifurcations)
    print(f'2. continuation W 0.2-3.5: {wall:.2f} s wall, {cpu:.2f} s CPU, {len(branch)} points, '
          f'{branch.evaluations} map evaluations ({branch.message}); {kinds}')

    if not args.skip_sweep:
        grid = omega_grid(0.2, 3.5, 0.01)
        run_sweep(model, grid[:3], 'up', lyapunov=True)
        plain, with_l = [], []
        for _ in range(args.sweeps):  # interleaved: the best of each (a loaded machine)
            c0 = time.process_time()
            run_sweep(model, grid, 'up')
            plain.append(time.process_time() - c0)
            c0 = time.process_time()
            res = run_sweep(model, grid, 'up', lyapunov=True)
            with_l.append(time.process_time() - c0)
        plain, with_l = min(plain), min(with_l)
        regimes = {str(r): int((res.extra['regime'] == r).sum())
                   for r in set(res.extra['regime'])}
        print(f'3. up sweep of {grid.size} frequencies (1000 + 200 periods), CPU time: '
              f'{plain:.2f} s; with lyapunov=True {with_l:.2f} s '
              f'({(with_l / plain - 1) * 100:+.0f} %); regimes {regimes}')


if __name__ == '__main__':
    main()
