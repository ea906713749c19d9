"""The stepping API the sweeps and the ROS node share."""

import numpy as np
import pytest

from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.model import Dimensionless
from gear_dyn_ros.core.params import SOLVER
from gear_dyn_ros.core.settings import IntegratorSettings
from gear_dyn_ros.engine import GearSolver, steps_per_mesh

MODEL = Dimensionless(damping_ratio=0.05, load=0.1, stiffness_cos=(-0.2, -0.1),
                      te_cos=(0.01, 0.004))


def test_steps_per_mesh_is_a_multiple_of_the_samples():
    for w in (0.05, 0.3, 1.0, 2.7):
        n, sub = steps_per_mesh(w, 32)
        spn = SOLVER['steps_per_natural_period'].default
        assert n % 32 == 0 and n >= 64 and n >= 64 / w
        assert n * sub >= spn / w and (sub - 1) * n < spn / w


def test_split_calls_give_the_same_samples_as_one_call():
    one = GearSolver(MODEL, 1.1)
    whole = one.step(n_mesh=10)
    parts = GearSolver(MODEL, 1.1)
    pieces = [parts.step(n_samples=n) for n in (1, 31, 100, 188)]
    tau = np.concatenate([p.tau for p in pieces])
    dte = np.concatenate([p.dte for p in pieces])
    assert np.allclose(tau, whole.tau, rtol=1e-14, atol=0)
    # The state only depends on the phase grid, not on how the run is cut into calls.
    assert np.array_equal(dte, whole.dte)


def test_changing_omega_keeps_phase_and_state_continuous():
    solver = GearSolver(MODEL, 1.0, samples_per_mesh=8)
    solver.step(n_samples=5)
    y, index, tau = solver.y, solver.phase_index, solver.t
    solver.set_omega(1.3)
    assert np.array_equal(solver.y, y) and solver.phase_index == index and solver.t == tau
    nxt = solver.step(n_samples=3)
    assert nxt.tau[0] == pytest.approx(tau + 2 * np.pi / (1.3 * 8))
    assert solver.phase_index == 0


def test_record_returns_one_poincare_point_per_mesh_period():
    solver = GearSolver(MODEL, 1.0)
    solver.skip(200)
    points, stats, samples = solver.record(12, samples=True)
    assert points.shape == (12, 2)
    assert np.allclose(points[:, 0], samples.dte[31::32])
    # Time fractions against the share of samples in each state: they differ by at most
    # one sample interval per switch (exact fractions: test_reference.py).
    assert stats.frac_separation > 0.1 and stats.switches > 0
    for state, frac in ((1, stats.frac_drive), (0, stats.frac_separation),
                        (-1, stats.frac_backside)):
        share = np.mean(samples.contact == state)
        assert abs(share - frac) <= stats.switches / samples.contact.size
    assert stats.dte_min <= samples.dte.min() and stats.dte_max >= samples.dte.max()


def test_rk4_and_dopri5_solvers_agree():
    a = GearSolver(MODEL, 1.0, steps_per_natural_period=512)
    b = GearSolver(MODEL, 1.0, method='dopri5', rtol=1e-12, atol=1e-13)
    sa, sb = a.step(n_mesh=30), b.step(n_mesh=30)
    assert np.allclose(sa.tau, sb.tau, rtol=0, atol=1e-12)
    assert np.max(np.abs(sa.dte - sb.dte)) < 1e-8
    assert np.array_equal(sa.contact, sb.contact)


@pytest.mark.parametrize('kwargs, fragment', [
    ({'samples_per_mesh': 0}, 'samples_per_mesh: invalid value 0'),
    ({'method': 'euler'}, "method: invalid value 'euler'"),
    ({'rtol': 0.5}, 'rtol: invalid value 0.5'),
    ({'bogus': 1}, 'bogus: unknown integrator setting'),
    ({'samples_per_mesh': 4097}, 'samples_per_mesh: invalid value 4097; allowed: an integer'),
    ({'poincare_phase': 1.0}, 'poincare_phase: invalid value 1.0'),
    ({'integrator': {'method': 'rk4'}}, 'integrator: invalid value'),
    ({'integrator': IntegratorSettings(), 'rtol': 1e-9}, 'rtol: give the integrator settings'),
])
def test_bad_solver_settings(kwargs, fragment):
    with pytest.raises(ConfigError, match=fragment):
        GearSolver(MODEL, 1.0, **kwargs)


def test_bad_omega_is_rejected_and_state_kept():
    solver = GearSolver(MODEL, 1.0)
    solver.step(n_samples=3)
    y = solver.y
    for bad in (0.0, -1.0, float('nan'), float('inf')):
        with pytest.raises(ConfigError, match='omega: invalid value'):
            solver.set_omega(bad)
    assert np.array_equal(solver.y, y) and solver.omega == 1.0


def test_an_integrator_settings_object_is_used_as_is():
    settings = IntegratorSettings(method='dopri5', rtol=1e-11, atol=1e-13)
    solver = GearSolver(MODEL, 1.0, integrator=settings)
    assert solver.integrator is settings and solver.method == 'dopri5'
    flat = GearSolver(MODEL, 1.0, method='dopri5', rtol=1e-11, atol=1e-13)
    assert np.array_equal(solver.step(n_mesh=2).dte, flat.step(n_mesh=2).dte)
