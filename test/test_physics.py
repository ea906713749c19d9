"""Physics of eq. (12): exact solutions, stability limits, conservation, convergence."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from gear_dyn_ros.core.model import Dimensionless
from gear_dyn_ros.engine import GearSolver, steps_per_mesh
from gear_dyn_ros.engine.models import gear_pair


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


@pytest.mark.parametrize('load', [0.3, -0.3])
def test_slow_mesh_follows_the_quasi_static_deflection_on_either_flank(load):
    """
    At W << 1 the response is quasi-static: u - s = T / K_s(phi) + O(zeta W).

    With the first-order damping correction -2 zeta W d/dphi(T / K_s) / K_s the remainder
    is O(W^2).  Stiffness and TE have cos and sin terms; the backside (T < 0) has its own
    stiffness series, so a sign or series error on either flank shows at O(1).
    """
    omega, zeta = 0.02, 0.2
    model = Dimensionless(damping_ratio=zeta, load=load, stiffness_cos=(0.2, 0.05),
                          stiffness_sin=(-0.1,), te_cos=(0.03,), te_sin=(0.02,),
                          back_mean=1.3, back_cos=(-0.15,), back_sin=(0.1,))
    s = 1 if load > 0 else -1
    solver = GearSolver(model, omega, samples_per_mesh=64, y0=(s + 1.0 + load, 0.0))
    solver.skip(1)
    samples = solver.step(n_mesh=1)
    assert np.all(samples.contact == s)
    phi = omega * samples.tau
    if s == 1:
        k = 1 + series(model.stiffness_cos, model.stiffness_sin, phi)
        dk = series_slope(model.stiffness_cos, model.stiffness_sin, phi)
    else:
        k = 1.3 + series(model.back_cos, model.back_sin, phi)
        dk = series_slope(model.back_cos, model.back_sin, phi)
    e = series(model.te_cos, model.te_sin, phi)
    deflection = load / k + 2 * zeta * omega * load * dk / k ** 3
    assert np.max(np.abs(samples.dte - e - s - deflection)) < 3 * omega ** 2


def series(cos_c, sin_c, phi):
    """Return sum a_j cos(j phi) + b_j sin(j phi), written out term by term."""
    return (sum(a * np.cos(j * phi) for j, a in enumerate(cos_c, 1))
            + sum(b * np.sin(j * phi) for j, b in enumerate(sin_c, 1)))


def series_slope(cos_c, sin_c, phi):
    """Return d/dphi of :func:`series`."""
    return (sum(-j * a * np.sin(j * phi) for j, a in enumerate(cos_c, 1))
            + sum(j * b * np.cos(j * phi) for j, b in enumerate(sin_c, 1)))


def test_kernel_coefficients_equal_eq_12_with_the_models_series_cos_and_sin():
    """
    The packed gear pair, evaluated by the kernels, is eq. (12) with the model's series.

    A x + b in each branch against T - K_s |s| (u - s) - c_s (lam' - e') written out, the
    indicator offset h against e, the output against the mesh force.
    """
    rng = np.random.default_rng(7)
    cos_k, sin_k, cos_b, sin_b, cos_e, sin_e = (tuple(rng.normal(0, 0.1, 5)) for _ in range(6))
    model = Dimensionless(damping_ratio=0.05, load=0.1, stiffness_cos=cos_k,
                          stiffness_sin=sin_k, te_cos=cos_e, te_sin=sin_e, back_mean=0.9,
                          back_cos=cos_b, back_sin=sin_b, mesh_damping='contact')
    omega = 1.7
    packed = gear_pair.pack(model, omega)
    assert packed.labels == (-1, 0, 1)
    for phase in np.linspace(-7.0, 7.0, 57):
        lam, rate = rng.normal(0, 2), rng.normal(0, 1)
        e = series(cos_e, sin_e, phase)
        de = omega * series_slope(cos_e, sin_e, phase)
        assert packed.offset(phase) == pytest.approx(e, abs=1e-14)
        assert model.transmission_error(phase) == pytest.approx(e, abs=1e-14)
        for k, s in enumerate(packed.labels):
            stiff = {1: 1 + series(cos_k, sin_k, phase), 0: 0.0,
                     -1: 0.9 + series(cos_b, sin_b, phase)}[s]
            damping = 0.1 if s else 0.0
            force = stiff * abs(s) * (lam - e - s) + damping * (rate - de)
            field, out = packed.field_and_output((lam, rate), phase, k)
            assert field[0] == rate
            assert field[1] == pytest.approx(0.1 - force, abs=1e-13)
            assert out == pytest.approx(force, abs=1e-13)


def test_contact_state_at_exactly_one_is_separation():
    """Eq. (13): |u| <= 1 is the dead zone, so u = +-1 exactly is not in contact."""
    packed = gear_pair.pack(Dimensionless(damping_ratio=0.05, load=0.0), 1.0)

    def contact(u):
        return packed.labels[packed.branch_of(u)]
    assert (contact(1.0), contact(-1.0)) == (0, 0)
    assert (contact(np.nextafter(1.0, 2.0)), contact(np.nextafter(-1.0, -2.0))) == (1, -1)
    unloaded = GearSolver(Dimensionless(damping_ratio=0.05, load=0.0), 1.0)
    assert unloaded.y[0] == 1.0 and unloaded.contact == 0
    # No load, no TE: the teeth rest at the edge of the dead zone and stay out of contact.
    samples = unloaded.step(n_mesh=3)
    assert np.all(samples.contact == 0) and np.all(samples.dte == 1.0)


@pytest.mark.parametrize('back_mean', [1.0, 1.5])
def test_backside_equilibrium_is_minus_one_plus_load_over_stiffness(back_mean):
    model = Dimensionless(damping_ratio=0.1, load=-0.3, back_mean=back_mean)
    solver = GearSolver(model, 0.7, y0=(-2.0, 0.4))
    solver.skip(400)
    lam, rate = solver.y
    assert lam == pytest.approx(-1.0 - 0.3 / back_mean, abs=1e-10)
    assert rate == pytest.approx(0.0, abs=1e-10)
    assert solver.contact == -1


def test_free_oscillation_about_the_backside_edge():
    """Undamped, constant backside stiffness k_b: lam = -1 + T/k_b + A cos(sqrt(k_b) tau)."""
    kb, load, amp = 1.5, -0.5, 0.2
    centre = -1.0 + load / kb
    model = Dimensionless(damping_ratio=0.0, load=load, back_mean=kb)
    solver = GearSolver(model, 0.9, samples_per_mesh=64, y0=(centre + amp, 0.0))
    samples = solver.step(n_mesh=20)
    assert np.all(samples.contact == -1)
    w = math.sqrt(kb)
    assert np.max(np.abs(samples.dte - centre - amp * np.cos(w * samples.tau))) < 1e-8
    assert np.max(np.abs(samples.dte_rate + amp * w * np.sin(w * samples.tau))) < 1e-8
    # Mesh force F = T - lam'' = k_b (lam + 1): the backside pushes with negative force.
    assert np.max(np.abs(samples.force - kb * (samples.dte + 1.0))) < 1e-13
    assert np.max(np.abs(samples.force - (load + amp * kb * np.cos(w * samples.tau)))) < 1e-8


@pytest.mark.parametrize('mesh_damping', ['always', 'contact'])
def test_free_flight_across_the_backlash(mesh_damping):
    """In separation lam'' = T - c lam' (c = 2 zeta, or 0 with mesh_damping contact)."""
    zeta, load, lam0, v0 = 0.05, 0.001, 0.0, 0.15
    model = Dimensionless(damping_ratio=zeta, load=load, mesh_damping=mesh_damping)
    solver = GearSolver(model, 0.5, samples_per_mesh=256, y0=(lam0, v0))
    samples = solver.step(n_mesh=2)
    first_contact = np.argmax(samples.contact != 0)
    assert first_contact > 50 and samples.contact[first_contact] == 1
    tau = samples.tau[:first_contact]
    if mesh_damping == 'always':
        c = 2 * zeta
        lam = lam0 + load / c * tau + (v0 - load / c) * (1 - np.exp(-c * tau)) / c
        rate = load / c + (v0 - load / c) * np.exp(-c * tau)
        force = c * rate
    else:
        lam = lam0 + v0 * tau + 0.5 * load * tau ** 2
        rate = v0 + load * tau
        force = np.zeros_like(tau)
    assert np.max(np.abs(samples.dte[:first_contact] - lam)) < 1e-12
    assert np.max(np.abs(samples.dte_rate[:first_contact] - rate)) < 1e-12
    assert np.max(np.abs(samples.force[:first_contact] - force)) < 1e-12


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


def mathieu_multiplier(zeta, a1, omega):
    """Largest |Floquet multiplier| of x'' + 2 zeta x' + (1 + a1 cos(W tau)) x = 0 (scipy)."""
    period = 2 * math.pi / omega

    def rhs(tau, y):
        return [y[1], -2 * zeta * y[1] - (1 + a1 * math.cos(omega * tau)) * y[0]]
    cols = [solve_ivp(rhs, (0, period), y0, method='DOP853', rtol=1e-12, atol=1e-14).y[:, -1]
            for y0 in ([1.0, 0.0], [0.0, 1.0])]
    return np.max(np.abs(np.linalg.eigvals(np.column_stack(cols))))


def engine_multiplier(zeta, a1, omega):
    """Growth per mesh period of the difference of two in-contact solutions (engine)."""
    model = Dimensionless(damping_ratio=zeta, load=0.5, stiffness_cos=(a1,))
    runs = []
    for lam0 in (1.5, 1.5 + 1e-3):
        solver = GearSolver(model, omega, y0=(lam0, 0.0))
        points, stats, _ = solver.record(500)
        assert stats.frac_drive == 1.0
        runs.append(points)
    d = np.linalg.norm(runs[1] - runs[0], axis=1)
    return (d[-1] / d[99]) ** (1 / 400)


def test_damped_mathieu_principal_resonance_threshold_and_growth():
    """
    Damped Mathieu at W = 2: the engine's growth equals the Floquet multiplier.

    The parametric threshold is a1* ~ 4 zeta (computed here with scipy); 3 % off a1*
    flips stability, so a 5 % error in damping or stiffness cannot pass.
    """
    zeta, omega = 0.01, 2.0
    threshold = brentq(lambda a1: mathieu_multiplier(zeta, a1, omega) - 1.0, 0.02, 0.08,
                       xtol=1e-10)
    assert threshold == pytest.approx(4 * zeta, rel=0.01)
    for factor in (0.97, 1.03):
        a1 = factor * threshold
        mu = engine_multiplier(zeta, a1, omega)
        assert math.log(mu) == pytest.approx(math.log(mathieu_multiplier(zeta, a1, omega)),
                                             abs=2e-5)
        assert (mu > 1.0) == (factor > 1.0)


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
    packed = gear_pair.pack(model, omega)
    dt = 2 * math.pi / (omega * n_steps_per_mesh)

    def f(tau, y):
        return packed.field(y, omega * tau, packed.branch(y, omega * tau))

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


DOUBLE_SIDED = Dimensionless(damping_ratio=0.05, load=0.05, stiffness_cos=(-0.1,),
                             te_cos=(0.4,))


def test_contact_state_of_every_sample_follows_eq_13():
    solver = GearSolver(DOUBLE_SIDED, 0.6, samples_per_mesh=64)
    solver.skip(100)
    _, _, samples = solver.record(20, samples=True)
    u = relative_displacement(samples, solver.model)
    expected = np.where(u > 1, 1, np.where(u < -1, -1, 0))
    # Samples within round-off of a boundary may sit on either side.
    clear = np.abs(np.abs(u) - 1) > 1e-9
    assert np.array_equal(samples.contact[clear], expected[clear])
    assert set(np.unique(samples.contact)) == {-1, 0, 1}
