"""
Engine benchmark: our event-exact RK4 against scipy's Radau, and a full up/down sweep.

Run: ``.venv/bin/python benchmark/bench_engine.py`` (after ``scripts/run.sh test`` or
``main`` has built the venv).  Prints, in one run on this machine:

1. One frequency point of the NASA preset: time per mesh period and Poincare-point error
   against a tight reference (DOPRI5, rtol 1e-13) for scipy solve_ivp Radau (rtol 1e-8,
   the paper's method family, with the same event restarts) and for ours; the speed ratio.
2. A full sweep of 300 frequencies up and 300 down, 1200 mesh periods each, in parallel:
   wall time; and the largest Poincare-point difference to the same sweep at 8x the
   resolution, over the frequencies where both give a periodic response (on chaotic
   responses trajectories diverge by nature and no pointwise accuracy exists); the same
   sweep in one process with and without the multi-period leap
   (:mod:`gear_dyn_ros.engine.leap`), and the Poincare difference between the two.
3. The kernel's in-branch step (the tabulated hot loop, ns per macro step, at a W without
   contact loss, stepping road) against the bare-chain bound: a numba loop doing the same
   dependent 2x2 affine updates from the same maps, in the same run.
"""

import argparse
import os
import platform
import time

from numba import njit
import numpy as np

from gear_dyn_ros.analysis.sweep import run_sweep, sweep
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import dimensionless_model
from gear_dyn_ros.core.params import SOLVER
from gear_dyn_ros.engine import GearSolver
from gear_dyn_ros.engine.reference import poincare_points

DEFAULT_STEPS = SOLVER['steps_per_natural_period'].default


def ours(model, omega, n_compare, n_timing, ref, steps):
    """Error over n_compare periods and seconds per mesh period of our RK4 at ``steps``."""
    GearSolver(model, omega, steps_per_natural_period=steps).skip(1)  # compile, cache
    err = np.max(np.abs(GearSolver(model, omega, steps_per_natural_period=steps)
                        .record(n_compare)[0] - ref))
    timed = GearSolver(model, omega, steps_per_natural_period=steps)
    timed.leap = False  # the cost of stepping a period (the leap is timed in the sweep)
    t0 = time.perf_counter()
    timed.skip(n_timing - 200)
    timed.record(200)
    return err, (time.perf_counter() - t0) / n_timing


def one_point(model, omega, n_compare, n_timing):
    """Accuracy on n_compare periods and timing of each integrator; returns a report."""
    ref_solver = GearSolver(model, omega, method='dopri5', rtol=1e-13, atol=1e-15)
    ref = ref_solver.record(n_compare)[0]

    t0 = time.perf_counter()
    radau, nfev = poincare_points(model, omega, n_compare, method='Radau', rtol=1e-8,
                                  atol=1e-10)
    t_radau = (time.perf_counter() - t0) / n_compare

    err_radau = np.max(np.abs(radau - ref))
    err, t_ours = ours(model, omega, n_compare, n_timing, ref, DEFAULT_STEPS)
    steps = DEFAULT_STEPS
    matched_err, matched_t = err, t_ours
    while matched_err > err_radau and steps < 16 * DEFAULT_STEPS:
        steps *= 2
        matched_err, matched_t = ours(model, omega, n_compare, n_timing, ref, steps)
    return {'omega': omega, 'radau_s_per_period': t_radau, 'radau_error': err_radau,
            'radau_nfev': nfev, 'ours_s_per_period': t_ours, 'ours_error': err,
            'ratio': t_radau / t_ours, 'matched_steps': steps, 'matched_error': matched_err,
            'matched_ratio': t_radau / matched_t}


def full_sweep(model, n_omega, workers):
    """Time a full sweep and measure its accuracy against an 8x finer sweep."""
    omegas = np.linspace(0.2, 3.2, n_omega)
    settings = {'transient': 1000, 'record': 200}
    sweep(model, omegas[:2], settings={'transient': 1, 'record': 1}, workers=1)  # warm
    t0 = time.perf_counter()
    res = sweep(model, omegas, settings=settings, workers=workers)
    wall = time.perf_counter() - t0
    fine = sweep(model, omegas, settings=dict(settings,
                                              steps_per_natural_period=8 * DEFAULT_STEPS),
                 workers=workers)
    worst, n_periodic = 0.0, 0
    for d in ('up', 'down'):
        a, b = res[d], fine[d]
        periodic = (a.stats['period'] > 0) & (a.stats['period'] == b.stats['period'])
        n_periodic += int(periodic.sum())
        if periodic.any():
            worst = max(worst, float(np.max(np.abs(a.poincare[periodic]
                                                   - b.poincare[periodic]))))
    return {'wall_s': wall, 'n_omega': n_omega, 'max_poincare_diff': worst,
            'periodic_points': n_periodic, 'of': 2 * n_omega,
            'per_direction_s': {d: r.elapsed_s for d, r in res.items()}}


def sweep_compute(model, n_omega):
    """
    Seconds of one process for the sweep up and down, leap on and off.

    Also the largest Poincare difference between the two over the frequencies where both
    are periodic with the same period (a chaotic response amplifies rounding, and the
    continuation carries it to the next frequencies).
    """
    omegas = np.linspace(0.2, 3.2, n_omega)
    settings = {'transient': 1000, 'record': 200}
    out = {}
    for flag in (True, False):
        GearSolver.leap = flag
        run_sweep(model, omegas[:2], 'up', {'transient': 2, 'record': 1})  # warm
        t0 = time.process_time()
        res = [run_sweep(model, omegas if d == 'up' else omegas[::-1], d, settings)
               for d in ('up', 'down')]
        out[flag] = (time.process_time() - t0, res)
    GearSolver.leap = True
    diff, n_periodic = 0.0, 0
    for a, b in zip(out[True][1], out[False][1]):
        periodic = (a.stats['period'] > 0) & (a.stats['period'] == b.stats['period'])
        n_periodic += int(periodic.sum())
        if periodic.any():
            diff = max(diff, float(np.max(np.abs(a.poincare[periodic] - b.poincare[periodic]))))
    return out[True][0], out[False][0], diff, n_periodic


@njit(cache=False)
def _bare_chain(maps, y0, y1, n):
    """Take n dependent 2x2 affine updates y -> M_k y + q_k, k cycling the grid (the bound)."""
    n_grid = maps.shape[0]
    k = 0
    for _ in range(n):
        z0 = maps[k, 0, 0] * y0 + maps[k, 0, 1] * y1 + maps[k, 0, 2]
        z1 = maps[k, 1, 0] * y0 + maps[k, 1, 1] * y1 + maps[k, 1, 2]
        y0 = z0
        y1 = z1
        k += 1
        if k == n_grid:
            k = 0
    return y0, y1


def in_branch_step(model, omega, n_mesh=4000):
    """Return ns per macro step of the stepping road and of the bare chain (best of 5)."""
    solver = GearSolver(model, omega)
    solver.leap = False
    solver.skip(200)
    n, _, maps, _, _, _ = solver._rk4_tables()
    branch = int(solver.x[2])
    table = np.ascontiguousarray(maps[branch])
    y0, y1 = solver.y
    _bare_chain(table, y0, y1, 10)
    ours, bare = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        solver.skip(n_mesh)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        _bare_chain(table, y0, y1, n_mesh * n)
        bare.append(time.perf_counter() - t0)
    steps = n_mesh * n
    return min(ours) / steps * 1e9, min(bare) / steps * 1e9


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--compare-periods', type=int, default=40)
    parser.add_argument('--omegas', type=float, nargs='+', default=[0.5, 1.0, 2.0])
    parser.add_argument('--sweep-points', type=int, default=300)
    parser.add_argument('--workers', type=int, default=2)
    parser.add_argument('--branch-omegas', type=float, nargs='+', default=[0.5, 1.3])
    args = parser.parse_args()
    model, _ = dimensionless_model(load_config('nasa_12_36'))
    print(f'machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, '
          f'Python {platform.python_version()}')
    print('1. one frequency point, NASA preset (forward flank)')
    for w in args.omegas:
        r = one_point(model, w, args.compare_periods, 1200)
        print(f"   W = {w}: Radau rtol 1e-8 {r['radau_s_per_period'] * 1e3:8.2f} ms/period, "
              f"error {r['radau_error']:.1e} | ours {r['ours_s_per_period'] * 1e6:6.2f} "
              f"us/period, error {r['ours_error']:.1e} | ratio {r['ratio']:,.0f}x")
        print(f"            at equal or better accuracy: ours with {r['matched_steps']} "
              f"steps per natural period, error {r['matched_error']:.1e}, ratio "
              f"{r['matched_ratio']:,.0f}x")
    print(f'2. full sweep, {args.sweep_points} frequencies up and down, 1200 mesh periods '
          f'each, {args.workers} processes')
    s = full_sweep(model, args.sweep_points, args.workers)
    print(f"   wall time {s['wall_s']:.2f} s (up {s['per_direction_s']['up']:.2f} s, down "
          f"{s['per_direction_s']['down']:.2f} s)")
    print(f"   max Poincare difference to the 8x finer sweep: {s['max_poincare_diff']:.1e} "
          f"over {s['periodic_points']} of {s['of']} periodic frequency points")
    leapt, stepped, diff, n_periodic = sweep_compute(model, args.sweep_points)
    print(f'   compute in one process (CPU, up + down): {leapt:.2f} s with the multi-period '
          f'leap, {stepped:.2f} s stepping; max Poincare difference between the two '
          f'{diff:.1e} over {n_periodic} periodic frequency points')
    print('3. in-branch step (stepping road) against the bare-chain bound, same run')
    for w in args.branch_omegas:
        ours_ns, bare_ns = in_branch_step(model, w)
        print(f'   W = {w}: {ours_ns:.2f} ns per macro step, bare chain {bare_ns:.2f} ns, '
              f'ratio {ours_ns / bare_ns:.2f}')


if __name__ == '__main__':
    main()
