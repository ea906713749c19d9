"""
The engine's model interface: families as data, the variational equation, engine errors.

A family is one module (``pack``, ``initial_state``) plus one line in
``gear_dyn_ros.engine.models.FAMILIES``; the engine builds step maps, crossings, the
DOPRI5 reference and the Jacobian from its data.  Checked here against closed forms (the
linear oscillator), central differences (the gear pair, with contact switches) and scipy
(a three-state family defined in this file).
"""

from dataclasses import dataclass
import functools
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from gear_dyn_ros.core.errors import ConfigError, IntegrationError
from gear_dyn_ros.core.model import Dimensionless
from gear_dyn_ros.engine import GearSolver
from gear_dyn_ros.engine.family import Builder, check_omega
from gear_dyn_ros.engine.law import DOPRI_CAP, LOCATE_CAP, X_TAU
from gear_dyn_ros.engine.models import FAMILIES, family_of
from gear_dyn_ros.engine.models.oscillator import Oscillator
from gear_dyn_ros.engine.series import Expr, Series
from gear_dyn_ros.engine.solver import NonFiniteStateError
from gear_dyn_ros.engine.steps import DOPRI_A, DOPRI_B, DOPRI_C, DOPRI_E

OSCILLATOR = Oscillator(damping_ratio=0.05, mean_force=0.3, force_amplitude=0.2)
SEPARATING = {'damping_ratio': 0.05, 'load': 0.1, 'stiffness_cos': (-0.2, -0.1, -0.05),
              'te_cos': (0.01, 0.004, 0.002)}


def steady_oscillation(model, omega, tau):
    """Return x(tau) of the forced oscillator's periodic response (closed form)."""
    gain = model.force_amplitude / (1 - omega ** 2 + 2j * model.damping_ratio * omega)
    return model.mean_force + (gain * np.exp(1j * omega * tau)).real


@pytest.mark.parametrize('method', ['rk4', 'dopri5'])
@pytest.mark.parametrize('omega', [0.4, 1.0, 2.5])
def test_oscillator_settles_on_its_closed_form_response(method, omega):
    solver = GearSolver(OSCILLATOR, omega, samples_per_mesh=16, method=method)
    assert solver.y.tolist() == [0.3, 0.0] and solver.contact == 0
    solver.skip(int(120 * omega) + 40)
    _, stats, samples = solver.record(3, samples=True)
    assert np.max(np.abs(samples.dte - steady_oscillation(OSCILLATOR, omega, samples.tau))) < 1e-9
    assert np.max(np.abs(samples.force - samples.dte - 0.1 * samples.dte_rate)) < 1e-14
    assert np.array_equal(samples.state[:, 0], samples.dte)
    assert set(samples.contact) == {0} and stats.switches == 0
    # One branch labelled 0: all the time counts as label 0 ("separation" in Stats).
    assert stats.frac_separation == 1.0


@pytest.mark.parametrize('omega', [0.5, 1.3])
def test_oscillator_monodromy_is_the_matrix_exponential(omega):
    a = np.array([[0.0, 1.0], [-1.0, -2 * OSCILLATOR.damping_ratio]])
    solver = GearSolver(OSCILLATOR, omega)
    jac = solver.monodromy(1)
    assert np.max(np.abs(jac - expm(a * 2 * math.pi / omega))) < 1e-9
    assert solver.phase_index == 0 and solver.t == pytest.approx(2 * math.pi / omega)


def central_differences(model, omega, y, n_mesh, eps=1e-6):
    """Return d y(n_mesh periods) / d y0 of the engine's map by central differences."""
    jac = np.zeros((2, 2))
    for j in range(2):
        ends = []
        for sign in (1.0, -1.0):
            solver = GearSolver(model, omega, y0=tuple(y + sign * eps * np.eye(2)[j]))
            solver.skip(n_mesh)
            ends.append(solver.y)
        jac[:, j] = (ends[0] - ends[1]) / (2 * eps)
    return jac


@pytest.mark.parametrize('mesh_damping', ['always', 'contact'])
@pytest.mark.parametrize('omega, switching', [(1.0, True), (3.0, False)])
def test_gear_pair_jacobian_matches_central_differences(mesh_damping, omega, switching):
    """
    The variational equation through contact switches equals the map's derivative.

    With ``mesh_damping: contact`` the vector field jumps at u = +-1 (damping switches
    off), so this also checks the saltation matrix; with 'always' it is the identity.
    """
    model = Dimensionless(**SEPARATING, mesh_damping=mesh_damping)
    start = GearSolver(model, omega)
    start.skip(30)
    y = start.y
    _, stats, _ = GearSolver(model, omega, y0=tuple(y)).record(2)
    assert (stats.switches > 0) == switching
    jac = GearSolver(model, omega, y0=tuple(y)).monodromy(2)
    assert np.max(np.abs(jac - central_differences(model, omega, y, 2))) < 1e-6 * np.max(
        np.abs(jac))


def test_monodromy_leaves_the_state_where_skip_does():
    model = Dimensionless(**SEPARATING)
    a, b = GearSolver(model, 1.0), GearSolver(model, 1.0)
    a.monodromy(7)
    b.skip(7)
    assert np.array_equal(a.y, b.y) and a.contact == b.contact and a.t == b.t


def test_monodromy_of_a_periodic_response_has_multipliers_inside_the_unit_circle():
    model = Dimensionless(**SEPARATING)
    solver = GearSolver(model, 1.0)
    solver.skip(300)
    points, _, _ = solver.record(2)
    assert np.max(np.abs(points[1] - points[0])) < 1e-9
    multipliers = np.abs(np.linalg.eigvals(solver.monodromy(1)))
    assert np.all(multipliers < 1.0)


def test_monodromy_refuses_dopri5_and_an_off_grid_phase():
    with pytest.raises(ConfigError, match='monodromy: method'):
        GearSolver(OSCILLATOR, 1.0, method='dopri5').monodromy(1)
    solver = GearSolver(OSCILLATOR, 1.0)
    solver.step_free(1, 0.3, 1.0)
    with pytest.raises(ConfigError, match='off the sample grid'):
        solver.monodromy(1)


# A three-state family, defined and registered here: the oscillator driven through a
# first-order lag, x'' + 2 zeta x' + x = z, z' = -a z + F cos(phi).  It exercises the
# kernels' general-n paths (the gear pair and the oscillator have n = 2).
@dataclass(frozen=True)
class Lagged:
    """Parameters: damping ratio, lag rate a, forcing amplitude F."""

    damping_ratio: float
    lag: float
    amplitude: float


def _lagged_a(model):
    return np.array([[0.0, 1.0, 0.0], [-1.0, -2 * model.damping_ratio, 1.0],
                     [0.0, 0.0, -model.lag]])


@functools.lru_cache(maxsize=None)
def _lagged_template(model):
    fam = Builder(3, (0,), g=(1.0, 0.0, 0.0), names=('x', 'x_rate', 'z'))
    for i, row in enumerate(_lagged_a(model)):
        for j, value in enumerate(row):
            fam.rhs(0, i, j, value)
    fam.rhs(0, 2, 3, Series(0.0, (model.amplitude,)))
    fam.output(0, 2, 1.0)
    return fam.template()


LAGGED = SimpleNamespace(
    pack=lambda model, omega, allow_zero=False: _lagged_template(model).at(
        check_omega(omega, allow_zero)),
    initial_state=lambda model: (0.0, 0.0, 0.0))


def test_a_new_family_is_one_module_and_one_registry_line(monkeypatch):
    monkeypatch.setitem(FAMILIES, Lagged, LAGGED)
    model = Lagged(damping_ratio=0.1, lag=0.5, amplitude=0.3)
    omega, n_mesh = 0.8, 5
    period = 2 * math.pi / omega
    a = _lagged_a(model)

    def rhs(tau, y):
        return a @ y + [0.0, 0.0, model.amplitude * math.cos(omega * tau)]
    exact = solve_ivp(rhs, (0, n_mesh * period), [0.0, 0.0, 0.0], method='DOP853',
                      rtol=1e-13, atol=1e-14, dense_output=True)
    for method in ('rk4', 'dopri5'):
        solver = GearSolver(model, omega, samples_per_mesh=8, method=method, rtol=1e-12,
                            atol=1e-13)
        samples = solver.step(n_mesh=n_mesh)
        assert samples.state.shape == (8 * n_mesh, 3)
        assert np.max(np.abs(samples.state - exact.sol(samples.tau).T)) < 1e-8
        assert np.array_equal(samples.force, samples.state[:, 2])
    jac = GearSolver(model, omega).monodromy(1)
    assert np.max(np.abs(jac - expm(a * period))) < 1e-9
    free = GearSolver(model, omega)
    free.step_free(10, period / 10, omega)
    assert np.max(np.abs(free.y - exact.sol(period))) < 1e-8


def test_an_unregistered_model_type_is_refused():
    with pytest.raises(ConfigError, match='model: Lagged is not a registered model family'):
        family_of(Lagged(0.1, 0.5, 0.3))
    with pytest.raises(ConfigError, match='y0: invalid value'):
        GearSolver(OSCILLATOR, 1.0, y0=(1.0, 0.0, 0.0))


def test_series_products_stay_products_of_two_series():
    k = Series(1.0, (0.2, -0.1), (0.05,))
    e = Series(0.0, (0.01,), (0.0, 0.02))
    expr = k * (e + 1.0) - 3.0 * e.derivative()
    phi = np.linspace(0, 7, 11)
    assert expr(phi) == pytest.approx(k(phi) * (e(phi) + 1) - 3 * e.derivative()(phi),
                                      abs=1e-15)
    assert len(expr.leaves) == 3
    with pytest.raises(ValueError, match='more than two series'):
        k * e * e
    assert isinstance(Expr.of(2.0) * k, Expr)


def test_dopri5_tableau_is_consistent_and_of_order_five():
    assert np.allclose(DOPRI_A.sum(axis=1), DOPRI_C, atol=1e-15)
    assert DOPRI_B.sum() == pytest.approx(1.0, abs=1e-15)
    assert DOPRI_E.sum() == pytest.approx(0.0, abs=1e-15)
    c = DOPRI_C
    for k in range(5):
        # sum_j b_j c_j^k = 1 / (k + 1): the quadrature conditions up to order five.
        assert np.dot(DOPRI_B, c ** k) == pytest.approx(1.0 / (k + 1), abs=1e-14)


def test_a_failed_kernel_run_raises_integration_error_naming_cap_and_place():
    solver = GearSolver(Dimensionless(**SEPARATING), 1.3)
    solver.x[X_TAU] = 12.5
    for status, fragment in ((LOCATE_CAP, 'crossing search: 100 Illinois iterations'),
                             (DOPRI_CAP, 'dopri5: 10000000 step attempts')):
        with pytest.raises(IntegrationError, match=fragment + '.* at W = 1.3, tau = 12.5'):
            solver._check(solver.x, status, solver._new_stats(), 1.3)
        assert solver.status == 'failed'


def test_a_non_finite_state_is_an_integration_error_and_a_floating_point_error():
    growing = Oscillator(damping_ratio=-0.5)
    solver = GearSolver(growing, 1.0, y0=(1e306, 0.0))
    with pytest.raises(NonFiniteStateError, match='non-finite at tau') as info:
        solver.skip(20)
    assert isinstance(info.value, IntegrationError)
    assert isinstance(info.value, FloatingPointError)


def test_no_grazing_fallback_in_an_ordinary_impacting_run():
    solver = GearSolver(Dimensionless(**SEPARATING), 1.0)
    _, stats, _ = solver.record(50)
    assert stats.switches > 0 and solver.grazing_fallbacks == 0
