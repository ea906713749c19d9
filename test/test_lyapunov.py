"""Largest Lyapunov exponent (Benettin) and the regime labels of a sweep."""

import csv
import json
import math

import numpy as np
import pytest

from gear_dyn_ros.analysis.lyapunov import classify, largest_lyapunov
from gear_dyn_ros.analysis.orbits import find_orbit
from gear_dyn_ros.analysis.poincare import response_period
from gear_dyn_ros.analysis.results import load_result, save_result
from gear_dyn_ros.analysis.sweep import run_sweep
from gear_dyn_ros.app.cli import main
from gear_dyn_ros.core.model import Dimensionless
from gear_dyn_ros.engine.solver import GearSolver

SEPARATING = Dimensionless(damping_ratio=0.05, load=0.1, stiffness_cos=(-0.2, -0.1, -0.05),
                           te_cos=(0.01, 0.004, 0.002))
# Transmission-error forcing with impacts on both flanks: chaotic at W = 1.
CHAOTIC = Dimensionless(damping_ratio=0.02, load=0.1, te_cos=(0.5,))
# The issue's transient case (T bar 0.1, stiffness cos [0.4, 0.08], zeta 0.01, W 1.86).
TRANSIENT = Dimensionless(damping_ratio=0.01, load=0.1, stiffness_cos=(0.4, 0.08))


@pytest.mark.parametrize('model, omega, period, guess', [
    (SEPARATING, 1.0, 1, (1.1, 0.0)),
    (Dimensionless(damping_ratio=0.05, load=0.1, te_cos=(0.3,)), 1.76, 2, (1.0, 0.3))])
def test_exponent_of_a_stable_orbit_is_log_of_its_largest_multiplier_over_p(model, omega,
                                                                            period, guess):
    orbit = find_orbit(model, omega, guess=guess, period=period)
    assert orbit.converged and orbit.stable and orbit.profile.min_period == period
    solver = GearSolver(model, omega, y0=tuple(orbit.state))
    estimate = largest_lyapunov(solver, 600, block=1)
    expected = math.log(orbit.max_multiplier) / period
    assert estimate.exponent == pytest.approx(expected, abs=0.01 * abs(expected) + 2.0 / 600)
    assert estimate.converged and estimate.exponent < 0
    # the same number whatever the renormalization interval
    again = largest_lyapunov(GearSolver(model, omega, y0=tuple(orbit.state)), 600, block=10)
    assert again.exponent == pytest.approx(estimate.exponent, rel=1e-9)


def two_trajectories(model, omega, y0, n_mesh, d0=1e-9):
    """Independent estimate: two nearby trajectories, their distance renormalized per period."""
    a = GearSolver(model, omega, y0=tuple(y0))
    b = GearSolver(model, omega, y0=(y0[0] + d0, y0[1]))
    total = 0.0
    for _ in range(n_mesh):
        a.skip(1)
        b.skip(1)
        diff = b.y - a.y
        d = float(np.linalg.norm(diff))
        total += math.log(d / d0)
        b.reset(*(a.y + diff * (d0 / d)))
    return total / n_mesh


def test_chaotic_response_has_a_converged_positive_exponent_two_trajectories_confirm():
    omega = 1.0
    start = GearSolver(CHAOTIC, omega)
    start.skip(300)
    y0 = start.y
    solver = GearSolver(CHAOTIC, omega, y0=tuple(y0))
    estimate = largest_lyapunov(solver, 1000)
    assert estimate.converged and estimate.exponent > 0.5
    independent = two_trajectories(CHAOTIC, omega, y0, 1000)
    assert estimate.exponent == pytest.approx(independent, rel=0.05)
    points, _, _ = solver.record(200)
    assert response_period(points, 32, 1e-6) == 0
    regime, _ = classify(solver, points, 0, estimate)
    assert regime == 'chaotic'


def test_the_issue_transient_case_is_labelled_transient():
    """
    Label the issue's case from the static equilibrium: transient, then periodic.

    The response at W = 1.86 is chaotic-looking for about 400 mesh periods (positive
    exponent) before it settles onto a period-9 orbit: a window recorded after 300
    periods is a transient, one after 1000 is periodic.
    """
    short = run_sweep(TRANSIENT, [1.86], 'up', {'transient': 300, 'record': 200},
                      lyapunov=True)
    assert short.stats['period'][0] == 0
    assert short.extra['regime'][0] == 'transient'
    assert short.extra['lyapunov'][0] > 0
    settled = run_sweep(TRANSIENT, [1.86], 'up', {'transient': 1000, 'record': 200},
                        lyapunov=True)
    assert settled.stats['period'][0] == 9 and settled.extra['regime'][0] == 'periodic'
    assert settled.extra['lyapunov'][0] < 0


def test_undamped_linear_response_at_an_irrational_ratio_is_quasi_periodic():
    """With zeta = 0, K = 1 and TE forcing the free oscillation persists beside the forced one."""
    model = Dimensionless(damping_ratio=0.0, load=0.5, te_cos=(0.01,))
    r = run_sweep(model, [0.5 * (5 ** 0.5 - 1)], 'up', {'transient': 100, 'record': 200},
                  lyapunov=True)
    assert r.stats['period'][0] == 0 and r.stats['dte_min'][0] > 1.0
    assert abs(r.extra['lyapunov'][0]) < 1e-9
    assert r.extra['regime'][0] == 'quasi_periodic'
    # the same with damping decays onto the forced orbit: periodic
    damped = run_sweep(Dimensionless(damping_ratio=0.05, load=0.5, te_cos=(0.01,)),
                       [0.5 * (5 ** 0.5 - 1)], 'up', {'transient': 1000, 'record': 50},
                       lyapunov=True)
    assert damped.extra['regime'][0] == 'periodic' and damped.extra['lyapunov'][0] < -0.1


def test_sweep_lyapunov_columns_round_trip_and_leave_the_sweep_unchanged(tmp_path):
    grid = [0.95, 1.0, 1.05]
    window = {'transient': 200, 'record': 100}
    plain = run_sweep(CHAOTIC, grid, 'up', window)
    with_l = run_sweep(CHAOTIC, grid, 'up', window, lyapunov=True)
    assert np.array_equal(plain.poincare, with_l.poincare)
    assert np.array_equal(plain.end_state, with_l.end_state)
    assert plain.extra is None
    assert set(with_l.extra) == {'lyapunov', 'lyapunov_error', 'regime'}
    save_result(tmp_path, {'up': with_l}, {'model': CHAOTIC.as_dict()})
    with open(tmp_path / 'summary.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert {'lyapunov', 'lyapunov_error', 'regime'} <= set(rows[0])
    assert [r['regime'] for r in rows] == list(with_l.extra['regime'])
    back, _ = load_result(tmp_path)
    assert np.array_equal(back['up'].extra['lyapunov'], with_l.extra['lyapunov'])
    assert list(back['up'].extra['regime']) == list(with_l.extra['regime'])
    import gear_dyn_ros as gd
    ds = gd.load_result(tmp_path)  # the xarray road carries them too
    assert list(ds['regime'].sel(direction='up').values) == list(with_l.extra['regime'])
    assert np.array_equal(ds['lyapunov'].sel(direction='up').values, with_l.extra['lyapunov'])


def test_cli_sweep_lyapunov_and_simulate(tmp_path, capsys):
    cfg = tmp_path / 'case.yaml'
    cfg.write_text('model: dimensionless\ndamping_ratio: 0.05\nload: 0.1\n'
                   'stiffness: {cos: [-0.2, -0.1, -0.05]}\n'
                   'transmission_error: {cos: [0.01, 0.004, 0.002]}\n')
    assert main(['sweep', str(cfg), '--out', str(tmp_path / 's'), '--omega', '0.9', '1.0',
                 '0.05', '--transient', '200', '--record', '20', '--lyapunov', '--no-plots',
                 '--workers', '1', '--direction', 'up']) == 0
    with open(tmp_path / 's' / 'summary.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert [r['regime'] for r in rows] == ['periodic'] * 3
    assert all(float(r['lyapunov']) < 0 for r in rows)
    assert main(['sweep', str(cfg), '--out', str(tmp_path / 'd'), '--lyapunov', '--method',
                 'dopri5']) == 2
    assert '--method' in capsys.readouterr().err
    assert main(['simulate', str(cfg), '--omega', '1.0', '--out', str(tmp_path / 'r'),
                 '--transient', '300', '--record', '20']) == 0
    assert 'largest Lyapunov exponent' in capsys.readouterr().out
    meta = json.loads((tmp_path / 'r' / 'simulation.json').read_text())
    assert meta['lyapunov']['regime'] == 'periodic'
    orbit = find_orbit(SEPARATING, 1.0, guess=(1.1, 0.0))
    assert meta['lyapunov']['lyapunov'] == pytest.approx(math.log(orbit.max_multiplier),
                                                         abs=1e-6)
