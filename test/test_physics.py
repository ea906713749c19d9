"""Physics of eq. (12): exact solutions, stability limits, conservation, convergence."""

import math

import numpy as np
import pytest

from gear_dyn_ros.engine import GearSolver, steps_per_mesh
from gear_dyn_ros.engine.law import _branch_coeffs, acceleration, branch_of, mesh_state
from gear_dyn_ros.engine.law import P_LOAD
from gear_dyn_ros.engine.reference import poincare_points
from gear_dyn_ros.model import Dimensionless


def relative_displacement(samples, model):
    """Return u = lambda bar - e bar at each sample (phase = W tau)."""
    return samples.dte - model.transmission_error(samples.omega * samples.tau)


def test_static_equilibrium_is_one_plus_load():
    model = Dimensionless(damping_ratio=0.05, load=0.3)
    solver = GearSolver(model, 0.7, y0=(2.0, 0.0))
    solver.skip(400)
    lam, rate = solver.y
    assert lam == pytest.approx(1.3, abs=1e-10)
    assert rate == pytest.approx(0.0, abs=1e-10)
    assert solver.contact == 1


def test_starting_at_equilibrium_stays_there():
    model = Dimensionless(damping_ratio=0.0, load=0.1)
    solver = GearSolver(model, 1.3)
    samples = solver.step(n_mesh=50)
    assert np.max(np.abs(samples.dte - 1.1)) < 1e-13


def linear_amplitude(e1, omega, zeta):
    return e1 * omega ** 2 / math.sqrt((1 - omega ** 2) ** 2 + (2 * zeta * omega) ** 2)


@pytest.mark.parametrize('omega', [0.3, 0.8, 1.0, 1.6, 3.0])
def test_linear_regime_amplitude_matches_closed_form(omega):
    zeta, e1 = 0.05, 0.01
    model = Dimensionless(damping_ratio=zeta, load=0.5, te_cos=(e1,))
    solver = GearSolver(model, omega, samples_per_mesh=256)
    solver.skip(int(60 * omega) + 60)
    _, stats, samples = solver.record(20, samples=True)
    assert stats.frac_drive == 1.0
    u = relative_displacement(samples, model)
    amplitude = 0.5 * (u.max() - u.min())
    assert amplitude == pytest.approx(linear_amplitude(e1, omega, zeta), rel=2e-4)
    assert u.mean() == pytest.approx(1.5, abs=1e-6)


def test_contact_is_first_lost_where_linear_amplitude_reaches_load():
    zeta, e1, load = 0.05, 0.01, 0.06
    # Below resonance the amplitude rises with W: find W* with amplitude == load.
    lo, hi = 0.5, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if linear_amplitude(e1, mid, zeta) < load else (lo, mid)
    w_star = 0.5 * (lo + hi)
    model = Dimensionless(damping_ratio=zeta, load=load, te_cos=(e1,))
    fractions = {}
    for factor in (0.995, 1.005):
        solver = GearSolver(model, w_star * factor)
        solver.skip(300)
        _, stats, _ = solver.record(50)
        fractions[factor] = stats.frac_separation
    assert fractions[0.995] == 0.0
    assert fractions[1.005] > 0.0


@pytest.mark.parametrize('ratio, unstable', [(0.6, False), (1.6, True)])
def test_damped_mathieu_principal_resonance_needs_k1_above_4_zeta(ratio, unstable):
    zeta = 0.01
    model = Dimensionless(damping_ratio=zeta, load=0.5, stiffness_cos=(ratio * 4 * zeta,))
    solver = GearSolver(model, 2.0, y0=(1.5 + 1e-3, 0.0))
    solver.skip(2000)
    points, stats, _ = solver.record(50)
    if unstable:
        assert stats.frac_separation > 0.0
        assert stats.dte_max - stats.dte_min > 0.5
    else:
        assert stats.frac_drive == 1.0
        assert stats.dte_max - stats.dte_min < 0.05
        assert np.ptp(points[:, 0]) < 1e-8


def energy(lam, rate, load):
    return 0.5 * rate ** 2 + 0.5 * (lam - 1.0 - load) ** 2


def energy_drift(steps_per_natural_period):
    model = Dimensionless(damping_ratio=0.0, load=2.0)
    solver = GearSolver(model, 0.9, y0=(2.5, 0.3), min_steps_per_mesh=8,
                        steps_per_natural_period=steps_per_natural_period)
    e0 = energy(2.5, 0.3, 2.0)
    samples = solver.step(n_mesh=100)
    assert np.all(samples.contact == 1)
    return np.max(np.abs(energy(samples.dte, samples.dte_rate, 2.0) - e0)) / e0


def test_undamped_in_contact_energy_is_conserved_to_the_integrators_order():
    coarse, fine = energy_drift(64), energy_drift(128)
    assert coarse < 1e-4
    n_coarse, n_fine = (np.prod(steps_per_mesh(0.9, 32, n, 8)) for n in (64, 128))
    order = np.log(coarse / fine) / np.log(n_fine / n_coarse)
    # RK4 on the linear oscillator: |R(ih)| = 1 - h^6/144, energy drift over a fixed time
    # ~ h^5 (at least the order 4 of the method).
    assert 4.5 < order < 5.5


SEPARATING = Dimensionless(damping_ratio=0.05, load=0.1, stiffness_cos=(-0.2, -0.1, -0.05),
                           te_cos=(0.01, 0.004, 0.002))


def naive_rk4(model, omega, n_steps_per_mesh, n_mesh):
    """RK4 re-evaluating the branch at every stage, no event location (order ~2)."""
    p = model.kernel_params(omega)
    harm = model.harmonics()
    dt = 2 * math.pi / (omega * n_steps_per_mesh)

    def f(tau, y):
        kd, kb, te, dte = mesh_state(omega * tau, p, harm)
        s = branch_of(y[0] - te)
        stiff, damping = _branch_coeffs(s, kd, kb, p)
        return np.array([y[1], acceleration(y[0], y[1], s, stiff, te, dte, p[P_LOAD],
                                            damping)])

    y = np.array([model.static_dte(), 0.0])
    tau = 0.0
    for _ in range(n_steps_per_mesh * n_mesh):
        k1 = f(tau, y)
        k2 = f(tau + dt / 2, y + dt / 2 * k1)
        k3 = f(tau + dt / 2, y + dt / 2 * k2)
        k4 = f(tau + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        tau += dt
    return y


def test_convergence_order_is_four_with_event_location_and_two_without():
    omega, n_mesh = 1.0, 3
    ref = GearSolver(SEPARATING, omega, method='dopri5', rtol=1e-13, atol=1e-15)
    ref.skip(n_mesh)
    exact = ref.y
    with_events, without = [], []
    for n in (64, 128, 256):
        solver = GearSolver(SEPARATING, omega, steps_per_natural_period=n,
                            min_steps_per_mesh=8)
        solver.skip(n_mesh)
        with_events.append(np.max(np.abs(solver.y - exact)))
        without.append(np.max(np.abs(naive_rk4(SEPARATING, omega, n, n_mesh) - exact)))
    order_events = np.log2(with_events[1] / with_events[2])
    order_naive = np.log2(without[1] / without[2])
    assert 3.5 < order_events < 4.5
    assert order_naive < 2.6
    assert without[2] > 100 * with_events[2]


CASES = {
    'no contact loss': (SEPARATING, 3.0, 'drive'),
    'single-sided impact': (SEPARATING, 1.0, 'separation'),
    'double-sided impact': (Dimensionless(damping_ratio=0.05, load=0.05,
                                          stiffness_cos=(-0.1,), te_cos=(0.4,)), 0.6,
                            'backside'),
}


@pytest.mark.parametrize('name', list(CASES))
def test_poincare_points_agree_with_solve_ivp_dop853(name):
    model, omega, regime = CASES[name]
    ref, _ = poincare_points(model, omega, 10, method='DOP853', rtol=1e-12, atol=1e-12,
                             skip=300)
    solver = GearSolver(model, omega, steps_per_natural_period=512)
    solver.skip(300)
    points, stats, _ = solver.record(10)
    if regime == 'drive':
        assert stats.frac_drive == 1.0
    elif regime == 'separation':
        assert stats.frac_separation > 0 and stats.frac_backside == 0
    else:
        assert stats.frac_backside > 0
    assert np.max(np.abs(points - ref)) < 1e-7
    dopri = GearSolver(model, omega, method='dopri5', rtol=1e-12, atol=1e-13)
    dopri.skip(300)
    assert np.max(np.abs(dopri.record(10)[0] - ref)) < 1e-7


def test_contact_state_of_every_sample_follows_eq_13():
    solver = GearSolver(CASES['double-sided impact'][0], 0.6, samples_per_mesh=64)
    solver.skip(100)
    _, _, samples = solver.record(20, samples=True)
    u = relative_displacement(samples, solver.model)
    expected = np.where(u > 1, 1, np.where(u < -1, -1, 0))
    # Samples within round-off of a boundary may sit on either side.
    clear = np.abs(np.abs(u) - 1) > 1e-9
    assert np.array_equal(samples.contact[clear], expected[clear])
    assert set(np.unique(samples.contact)) == {-1, 0, 1}
