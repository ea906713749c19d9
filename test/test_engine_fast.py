"""
The engine's fast paths against their references: same numbers, and code at its bound.

- The n = 2 hot loop (:func:`gear_dyn_ros.engine.rk4.glide2`, state in registers) gives
  bit for bit what the general loop (:func:`~gear_dyn_ros.engine.rk4.glide`) gives, through
  a run with crossings, samples, Poincare points and statistics.
- The n = 2 time-regime loop (:func:`gear_dyn_ros.engine.free.run_free2`, the coefficient
  evaluation written out) gives bit for bit what :func:`~gear_dyn_ros.engine.free.run_free`
  gives, at W > 0 and at W = 0, through crossings.
- Whole mesh periods in one affine step (:mod:`gear_dyn_ros.engine.leap`) give the
  Poincare points of stepping to 1e-12 over sweeps of three models.
- Its generated code, compiled as numba compiles any function (reference counting on),
  has no NRT call but the entry's and exit's: no array view, no allocation, no reference
  count in the hot loop (it runs with reference counting off, see
  :func:`gear_dyn_ros.engine.jit.kernel`).
"""

import re

import numba
import numpy as np
import pytest

from gear_dyn_ros.analysis.sweep import run_sweep
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import Dimensionless, dimensionless_model
from gear_dyn_ros.engine import free, GearSolver, rk4
from gear_dyn_ros.engine.law import new_stats, O_STATE, X_STATE


@pytest.fixture(scope='module')
def nasa():
    return dimensionless_model(load_config('nasa_12_36'))[0]


def _run(solver, n_mesh, general):
    """Run n_mesh periods through run_steps with one of the two loops; return all outputs."""
    n, sub, maps, grid, built, fam = solver._rk4_tables()
    per = n // solver.samples_per_mesh
    x = solver.x.copy()
    x[1] *= per
    out = np.empty((n_mesh * solver.samples_per_mesh, O_STATE + solver.n))
    poincare = np.empty((n_mesh, solver.n))
    acc = new_stats(len(solver.labels))
    res = rk4.run_steps(x, n_mesh * n, maps, grid, built, sub, solver.omega, *fam,
                        solver.phase0, per, out, poincare, acc, True, general)
    return res, x, out, poincare, acc


@pytest.mark.parametrize('omega', [0.5, 1.0, 2.0])
def test_the_n2_loop_equals_the_general_loop_bit_for_bit(nasa, omega):
    solver = GearSolver(nasa, omega)
    solver.leap = False
    solver.skip(150)
    fast = _run(solver, 60, False)
    ref = _run(solver, 60, True)
    assert fast[0] == ref[0] and fast[0][2] == 0
    for a, b in zip(fast[1:], ref[1:]):
        assert np.array_equal(a, b)
    # The window crosses branches (so the crossing hand-over is covered) at W = 1.
    if omega == 1.0:
        assert fast[4][5] > 0
    assert np.all(np.isfinite(fast[1][X_STATE:]))


@pytest.mark.parametrize('omega', [1.0, 0.0])
def test_the_n2_free_loop_equals_the_general_free_loop_bit_for_bit(nasa, omega):
    solver = GearSolver(nasa, 1.0)
    solver.leap = False
    solver.skip(150)
    fam = solver._pack(omega, allow_zero=True).kernel_args
    runs = []
    for kern in (free.run_free2, free.run_free):
        x = solver.x.copy()
        out = np.empty((96, O_STATE + 2))
        acc = new_stats(3)
        res = kern(x, float(solver.phase), solver.phase0, 96, 64, 2 * np.pi / (64 * 32),
                   omega, *fam, out, acc)
        runs.append((res, x, out, acc))
    assert runs[0][0] == runs[1][0] and runs[0][0][1] == 0
    for a, b in zip(runs[0][1:], runs[1][1:]):
        assert np.array_equal(a, b)
    # Both windows cross branches (so the crossing hand-over is covered).
    assert np.unique(runs[0][2][:, 1]).size > 1


def _refcounting(dispatcher, args):
    """
    Compile ``dispatcher``'s Python function afresh (NRT on); count its own NRT work.

    numba increfs each array argument once on entry (and decrefs it on the way out); what
    is counted is every other incref (an array view, an array handed to a helper that is
    not inlined) and every allocation, in the function's native body.
    """
    sig = tuple(numba.typeof(a) for a in args)
    fresh = numba.njit(dispatcher.py_func)
    fresh.compile(sig)
    ir = fresh.inspect_llvm(sig)
    name = dispatcher.py_func.__name__
    tag = f'{len(name)}{name}B'
    funcs = re.findall(r'\ndefine ([^\n]*)\{\n(.*?)\n\}', ir, re.S)
    own = [body for head, body in funcs
           if tag in head and 'cpython' not in head and 'cfunc' not in head]
    assert len(own) == 1, f'{len(own)} native bodies of {name} in its LLVM module'
    arrays = sum(isinstance(t, numba.types.Array) for t in sig)
    increfs = len(re.findall(r'call void @"?NRT_incref', own[0]))
    allocs = len(re.findall(r'@"?NRT_MemInfo_alloc', own[0]))
    return increfs - arrays + allocs


def test_the_hot_loop_has_no_reference_counting(nasa):
    solver = GearSolver(nasa, 1.0)
    solver.skip(2)
    n, sub, maps, grid, built, fam = solver._rk4_tables()
    y = np.array([[solver.y[0]], [solver.y[1]]])
    cur = np.array([0, 0, int(solver.x[2]), 0, 0, -1], dtype=np.int64)
    out = np.empty((4, O_STATE + 2))
    args = (y, y.copy(), cur, 4, maps, grid, 2 * np.pi / n, *fam, 1, out, np.empty((0, 2)),
            new_stats(3), True, 0.0)
    rk4.glide2(*args)
    assert _refcounting(rk4.glide2, args) == 0
    # The check can fail: the run kernel around it allocates, and is seen to.
    x = solver.x.copy()
    run_args = (x, 4, maps, grid, built, sub, solver.omega, *fam, solver.phase0, 0,
                np.empty((0, O_STATE + 2)), np.empty((0, 2)), new_stats(3), False, False)
    assert _refcounting(rk4.run_steps, run_args) > 0


def _sweeps(model, omegas, leap, monkeypatch):
    """Up and down sweeps with or without the leap; returns the results and leap count."""
    monkeypatch.setattr(GearSolver, 'leap', leap)
    taken = []
    stepping = GearSolver._leap

    def counted(self, n_mesh):
        rest = stepping(self, n_mesh)
        taken.append(rest == 0)
        return rest
    monkeypatch.setattr(GearSolver, '_leap', counted)
    settings = {'transient': 300, 'record': 20}
    res = [run_sweep(model, omegas if d == 'up' else omegas[::-1], d, settings)
           for d in ('up', 'down')]
    monkeypatch.undo()
    return res, sum(taken)


@pytest.mark.parametrize('case', ['nasa', 'literature', 'backside'])
def test_leaping_whole_periods_equals_stepping(case, nasa, monkeypatch):
    """Issue 11 item 2: the affine multi-period step against the stepping road, to 1e-12."""
    if case == 'nasa':
        model = nasa
    elif case == 'literature':
        model = dimensionless_model(load_config('literature_example'))[0]
    else:  # backside contact all the way: negative load, its own stiffness series
        model = Dimensionless(damping_ratio=0.05, load=-0.2, back_mean=1.2,
                              back_cos=(0.1, 0.02), stiffness_cos=(0.2,))
    omegas = np.linspace(0.35, 2.9, 9)
    stepped, none = _sweeps(model, omegas, False, monkeypatch)
    leapt, taken = _sweeps(model, omegas, True, monkeypatch)
    assert none == 0 and taken >= 4
    for a, b in zip(stepped, leapt):
        assert a.status == b.status == 'complete'
        assert np.max(np.abs(a.poincare - b.poincare)) <= 1e-12
    if case == 'backside':
        assert np.all(stepped[0].stats['frac_backside'] == 1.0)
