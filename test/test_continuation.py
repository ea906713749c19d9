"""Pseudo-arclength continuation: period doubling, folds, grazing, the whole S-curve."""

import csv
import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from gear_dyn_ros.analysis.contact import jump_rows
from gear_dyn_ros.analysis.continuation import continue_branch
from gear_dyn_ros.analysis.orbits import find_orbit
from gear_dyn_ros.analysis.results import save_result
from gear_dyn_ros.analysis.sweep import omega_grid, run_sweep
from gear_dyn_ros.app.cli import main
from gear_dyn_ros.core.model import Dimensionless
from gear_dyn_ros.engine.solver import GearSolver

MATHIEU = Dimensionless(damping_ratio=0.05, load=1.0, stiffness_cos=(0.3,))
# A softening primary resonance: separation makes the response jump (up and down sweeps).
SOFTENING = Dimensionless(damping_ratio=0.02, load=0.1, stiffness_cos=(0.2,))
WINDOW = {'transient': 300, 'record': 20}


def mathieu_pd_test(omega, zeta=0.05, eps=0.3):
    """det(M + I) of v'' + 2 zeta v' + (1 + eps cos(W tau)) v = 0 over one period (scipy)."""
    def rhs(t, y):
        return [y[1], -2 * zeta * y[1] - (1 + eps * np.cos(omega * t)) * y[0]]
    cols = [solve_ivp(rhs, (0, 2 * np.pi / omega), e, method='DOP853', rtol=1e-12,
                      atol=1e-14).y[:, -1] for e in ([1.0, 0.0], [0.0, 1.0])]
    return np.linalg.det(np.column_stack(cols) + np.eye(2))


@pytest.fixture(scope='module')
def mathieu_branch():
    start = find_orbit(MATHIEU, 1.7, guess=(2.0, 0.0))
    return continue_branch(MATHIEU, 1.7, start.state, (1.7, 2.3))[0]


def test_damped_mathieu_period_doublings_are_the_tongue_edges(mathieu_branch):
    grid = np.linspace(1.7, 2.3, 61)
    values = [mathieu_pd_test(w) for w in grid]
    edges = [brentq(mathieu_pd_test, a, b, xtol=1e-13)
             for a, b, fa, fb in zip(grid, grid[1:], values, values[1:]) if fa * fb < 0]
    assert len(edges) == 2  # the principal tongue around W = 2
    pds = [b for b in mathieu_branch.bifurcations if b.kind == 'period_doubling']
    assert [b.located for b in pds] == [True, True]
    assert np.abs(np.array([b.omega for b in pds]) - np.array(edges)).max() < 1e-7
    for b in pds:
        assert np.min(np.abs(b.point.multipliers + 1.0)) < 1e-7
    # contact is never lost, and the orbit is unstable exactly between the edges
    assert mathieu_branch.array('u_min').min() > 1.0
    inside = (mathieu_branch.omega > edges[0]) & (mathieu_branch.omega < edges[1])
    assert inside.any() and (~mathieu_branch.stable == inside).all()
    assert not [b for b in mathieu_branch.bifurcations if b.kind != 'period_doubling']


def test_period_doubling_switch_gives_the_period_two_branch_a_simulation_reaches():
    """TE forcing with impacts: the period-1 orbit doubles at W ~ 1.7834 (supercritical)."""
    model = Dimensionless(damping_ratio=0.05, load=0.1, te_cos=(0.3,))
    start = find_orbit(model, 1.95, guess=(1.1, 0.0))
    branches = continue_branch(model, 1.95, start.state, (1.72, 1.95), switch=True)
    assert [b.period for b in branches] == [1, 2]
    pd = [b for b in branches[0].bifurcations if b.kind == 'period_doubling']
    assert len(pd) == 1 and pd[0].omega == pytest.approx(1.7834, abs=1e-3)
    doubled = branches[1]
    assert 'merged' in doubled.message and len(doubled) >= 5
    assert all(p.period == 2 and p.omega < pd[0].omega for p in doubled.points)
    near = min(doubled.points, key=lambda p: abs(p.omega - 1.76))
    assert near.stable and near.gap > 1e-3
    # a plain simulation from near the orbit settles on the same period-2 response
    solver = GearSolver(model, near.omega, y0=tuple(near.state + 1e-3))
    solver.skip(600)
    points, _, _ = solver.record(2)
    cycle = find_orbit(model, near.omega, guess=near.state, period=2).profile.points
    assert min(np.max(np.abs(points - cycle[::k])) for k in (1, -1)) < 1e-6


@pytest.fixture(scope='module')
def softening():
    grid = omega_grid(0.55, 1.0, 0.01)
    sweeps = {d: run_sweep(SOFTENING, grid, d, WINDOW) for d in ('up', 'down')}
    branch = continue_branch(SOFTENING, 0.55, sweeps['up'].poincare[0, -1], (0.55, 1.0))[0]
    return sweeps, branch


def test_sweep_jumps_lie_at_folds_or_grazing_points_with_an_unstable_segment_between(
        softening):
    sweeps, branch = softening
    step = 0.01
    jumps = {}
    for d, r in sweeps.items():
        rows = jump_rows(d, r.omega, r.stats['dte_min'], r.stats['dte_max'], 0.05)
        assert len(rows) == 1, rows
        jumps[d] = rows[0]
    special = np.array([b.omega for b in branch.bifurcations
                        if b.kind in ('fold', 'grazing_separation')])
    for d, row in jumps.items():
        lo, hi = sorted((row['omega_before'], row['omega_after']))
        assert np.any((special >= lo - step) & (special <= hi + step)), (d, row, special)
    folds = sorted(b.omega for b in branch.bifurcations if b.kind == 'fold')
    assert len(folds) == 2
    # one curve in arclength order: consecutive points about ds_max (0.05) apart at most
    z = np.column_stack([[p.state for p in branch.points], branch.omega])
    assert np.max(np.linalg.norm(np.diff(z, axis=0), axis=1)) <= 0.075
    unstable = branch.omega[~branch.stable]
    assert unstable.size >= 3
    assert unstable.min() >= folds[0] - 1e-9 and unstable.max() <= folds[1] + 1e-9
    # the down jump is at the lower fold, the up jump at the upper one (softening)
    assert abs(jumps['down']['omega_before'] - folds[0]) <= step
    assert abs(jumps['up']['omega_before'] - folds[1]) <= step


def test_fold_and_grazing_are_located_to_1e_8_in_w(softening):
    _, branch = softening
    fold = max((b for b in branch.bifurcations if b.kind == 'fold'), key=lambda b: b.omega)
    graze = [b for b in branch.bifurcations if b.kind == 'grazing_separation'
             and abs(b.omega - fold.omega) < 0.01][0]
    assert fold.located and graze.located
    assert np.max(np.abs(fold.point.multipliers)) == pytest.approx(1.0, abs=1e-6)
    assert graze.point.u_min == pytest.approx(1.0, abs=1e-9)
    # independently: the orbit at the grazing W -+ 1e-8 has min u on either side of 1
    sides = []
    for dw in (-1e-8, 1e-8):
        orbit = find_orbit(SOFTENING, graze.omega + dw, guess=graze.point.state)
        sides.append(orbit.profile.u_min - 1.0)
    assert sides[0] * sides[1] < 0
    # a second continuation with other steps finds the same fold
    again = continue_branch(SOFTENING, 0.85, fold.point.state, (0.85, 0.95), ds=0.003,
                            both=False)[0]
    other = [b.omega for b in again.bifurcations if b.kind == 'fold']
    assert len(other) == 1 and other[0] == pytest.approx(fold.omega, abs=1e-8)


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_orbits_command_writes_the_s_curve_and_the_special_points(tmp_path, softening):
    sweeps, _ = softening
    cfg = tmp_path / 'soft.yaml'
    cfg.write_text('model: dimensionless\nname: softening\ndamping_ratio: 0.02\nload: 0.1\n'
                   'stiffness: {cos: [0.2]}\n')
    # from a saved sweep
    save_result(tmp_path / 'sweep', sweeps, {'model': SOFTENING.as_dict()})
    out = tmp_path / 'orbits'
    status = main(['orbits', str(cfg), '--out', str(out), '--omega', '0.55', '1.0', '0.01',
                   '--from-sweep', str(tmp_path / 'sweep'), '--no-plots'])
    assert status == 0
    rows = _rows(out / 'branches.csv')
    assert list(rows[0]) == ['branch', 'omega', 'period', 'dte', 'dte_rate', 'dte_min',
                             'dte_max', 'max_multiplier', 'stable']
    assert {r['branch'] for r in rows} == {'0'}  # one branch: the whole S-curve
    assert {r['stable'] for r in rows} == {'0', '1'}
    bif = _rows(out / 'bifurcations.csv')
    assert list(bif[0]) == ['branch', 'kind', 'omega', 'dte_min', 'dte_max', 'multipliers']
    assert sorted(r['kind'] for r in bif).count('fold') == 2
    meta = json.loads((out / 'result.json').read_text())
    assert meta['format'] == 'gear_dyn_ros.orbits/1' and meta['status'] == 'complete'
    assert meta['files']['branches.csv']['status'] == 'written'
    # self-seeded (its own up and down sweeps), with the plots
    out2 = tmp_path / 'own'
    assert main(['orbits', str(cfg), '--out', str(out2), '--omega', '0.55', '1.0', '0.01',
                 '--transient', '300', '--record', '20', '--workers', '1']) == 0
    kinds2 = sorted(r['kind'] for r in _rows(out2 / 'bifurcations.csv'))
    assert kinds2.count('fold') == 2
    assert (out2 / 'orbit_amplitude_frequency.png').stat().st_size > 0
    assert (out2 / 'orbit_bifurcation.svg').stat().st_size > 0


def test_sweep_orbits_adds_the_branches_beside_the_sweep(tmp_path):
    cfg = tmp_path / 'soft.yaml'
    cfg.write_text('model: dimensionless\ndamping_ratio: 0.02\nload: 0.1\n'
                   'stiffness: {cos: [0.2]}\n')
    assert main(['sweep', str(cfg), '--out', str(tmp_path), '--omega', '0.85', '0.95',
                 '0.01', '--transient', '300', '--record', '20', '--orbits', '--no-plots',
                 '--workers', '1']) == 0
    kinds = [r['kind'] for r in _rows(tmp_path / 'orbits' / 'bifurcations.csv')]
    assert 'fold' in kinds and 'grazing_separation' in kinds
    meta = json.loads((tmp_path / 'orbits' / 'result.json').read_text())
    assert meta['from_sweep'].endswith('result.json') and meta['status'] == 'complete'


def test_orbits_command_refuses_bad_options(tmp_path, capsys):
    assert main(['orbits', 'nasa_12_36', '--out', str(tmp_path), '--method', 'dopri5']) == 2
    assert '--method' in capsys.readouterr().err
    assert main(['orbits', 'nasa_12_36', '--out', str(tmp_path), '--period', '0']) == 2
    assert '--period: invalid value 0' in capsys.readouterr().err
