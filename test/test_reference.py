"""
The engine against an integrator that shares no code with it (test/reference_ivp.py).

Every case compares 40 mesh periods from the same start (transient included), so a wrong
law, series, branch test or crossing shows at once.  The tolerance is justified by the
integrators: the reference (DOP853, rtol 1e-12) is exact to ~1e-11 here, and RK4's
difference to it must shrink at fourth order when its step is halved (a model
discrepancy would not shrink), reaching <= 1e-9 at the default resolution.
"""

from dataclasses import replace
import math

import numpy as np
import pytest
from reference_ivp import Eq12, integrate, series

from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import Dimensionless, physical_flank
from gear_dyn_ros.engine import GearSolver

SEPARATING = {'damping_ratio': 0.05, 'load': 0.1, 'stiffness_cos': (-0.2, -0.1, -0.05),
              'te_cos': (0.01, 0.004, 0.002)}
DOUBLE = {'damping_ratio': 0.08, 'load': 0.05, 'stiffness_cos': (-0.1,), 'te_cos': (0.4,)}

#: name: (model, W, contact states that must occur, states that must not)
CASES = {
    'drive side only': (Dimensionless(**SEPARATING), 3.0, {1}, {0, -1}),
    'single-sided impacts': (Dimensionless(**SEPARATING), 1.0, {1, 0}, {-1}),
    'double-sided impacts': (Dimensionless(**DOUBLE), 0.6, {1, 0, -1}, set()),
    'sin harmonics of stiffness and TE': (
        Dimensionless(damping_ratio=0.04, load=0.1, stiffness_cos=(-0.05,),
                      stiffness_sin=(0.2, 0.06), te_cos=(0.004,), te_sin=(0.012, 0.005)),
        1.0, {1, 0}, {-1}),
    'mesh_damping contact': (Dimensionless(**SEPARATING, mesh_damping='contact'), 1.0,
                             {1, 0}, {-1}),
    'own backside stiffness': (
        Dimensionless(**dict(DOUBLE, damping_ratio=0.05), te_sin=(0.1,), back_mean=1.4,
                      back_cos=(0.15,), back_sin=(-0.1,)), 0.6, {1, 0, -1}, set()),
}


def compare(model, omega, eq, need, never, y0=None):
    """Assert the engine's 40 Poincare points, time fractions and switches match."""
    y0 = (model.static_dte(), 0.0) if y0 is None else y0
    ref = integrate(eq, y0, 40)
    total = sum(ref.time_in.values())
    for s in need:
        assert ref.time_in[s] > 1e-3 * total, f'contact state {s} does not occur'
    for s in never:
        assert ref.time_in[s] == 0.0
    errors = []
    for spn in (512, 1024):
        solver = GearSolver(model, omega, steps_per_natural_period=spn, y0=y0)
        points, stats, _ = solver.record(40)
        errors.append(np.max(np.abs(points - ref.poincare)))
    assert errors[1] <= 1e-9, errors
    assert errors[0] / errors[1] > 8.0, errors
    fractions = (stats.frac_drive, stats.frac_separation, stats.frac_backside)
    expected = tuple(ref.time_in[s] / total for s in (1, 0, -1))
    assert fractions == pytest.approx(expected, abs=1e-9)
    assert stats.switches == ref.switches
    dopri = GearSolver(model, omega, method='dopri5', rtol=1e-12, atol=1e-13, y0=y0)
    assert np.max(np.abs(dopri.record(40)[0] - ref.poincare)) < 1e-8


@pytest.mark.parametrize('name', list(CASES))
def test_engine_matches_the_independent_reference(name):
    model, omega, need, never = CASES[name]
    compare(model, omega, Eq12.of(model, omega), need, never)


def test_physical_pair_converted_by_hand_matches_the_reference_on_both_flanks():
    """
    Convert the raw NASA file by hand (eqs. 3, 10, 11, 14) and integrate that.

    With ``backside_stiffness: opposite_flank`` the backside uses the reverse flank's
    stiffness series.  The preset's torque gives drive-side contact only; with the load
    reversed (T bar < 0, allowed in eq. 12 though not by a file) the pair sits on the
    backside and is excited by the opposite flank's stiffness harmonics alone.
    """
    cfg = load_config('nasa_12_36', ['backside_stiffness=opposite_flank'])
    fw, rv = cfg['flanks']['forward'], cfg['flanks']['reverse']
    a = math.cos(math.radians(cfg['normal_pressure_angle'])) * math.cos(
        math.radians(cfg['spiral_angle']))
    r_p = a * cfg['pinion']['pitch_radius']
    k0 = fw['stiffness']['mean']
    b = cfg['backlash'] / 2.0
    omega = 0.7
    # T bar = T_m / (r_p b m_eq omega_n^2) with m_eq omega_n^2 = k0 (eq. 11).
    eq = Eq12(omega, cfg['damping_ratio'], cfg['pinion_torque'] / r_p / (b * k0),
              k_cos=[c / k0 for c in fw['stiffness']['cos']],
              k_sin=[c / k0 for c in fw['stiffness']['sin']],
              back_mean=rv['stiffness']['mean'] / k0,
              back_cos=[c / k0 for c in rv['stiffness']['cos']],
              back_sin=[c / k0 for c in rv['stiffness']['sin']],
              e_cos=[c / b for c in fw['transmission_error']['cos']],
              e_sin=[c / b for c in fw['transmission_error']['sin']])
    model = physical_flank(cfg, 'forward').model
    compare(model, omega, eq, {1}, {0, -1})
    reversed_load = replace(model, load=-0.3)
    compare(reversed_load, omega, replace(eq, load=-0.3), {-1}, {0, 1},
            y0=(-1.0 - 0.3 / eq.back_mean, 0.0))


@pytest.mark.parametrize('mesh_damping', ['always', 'contact'])
def test_mesh_force_is_load_minus_acceleration_in_every_branch(mesh_damping):
    model = Dimensionless(**dict(DOUBLE, damping_ratio=0.05), te_sin=(0.1,), back_mean=1.4,
                          back_cos=(0.15,), stiffness_sin=(0.05,), mesh_damping=mesh_damping)
    eq = Eq12.of(model, 0.6)
    solver = GearSolver(model, 0.6, samples_per_mesh=64)
    solver.skip(20)
    samples = solver.step(n_mesh=20)
    assert set(np.unique(samples.contact)) == {-1, 0, 1}
    expected = np.array([eq.mesh_force(t, lam, v, s) for t, lam, v, s in zip(
        samples.tau, samples.dte, samples.dte_rate, samples.contact)])
    assert np.max(np.abs(samples.force - expected)) < 1e-12
    gap = samples.contact == 0
    if mesh_damping == 'contact':
        assert np.all(samples.force[gap] == 0.0)
    else:
        te_rate = np.array([eq.te(t)[1] for t in samples.tau[gap]])
        assert samples.force[gap] == pytest.approx(0.1 * (samples.dte_rate[gap] - te_rate),
                                                   abs=1e-14)


def test_reference_series_is_what_the_paper_writes():
    """The reference's own series, checked once against the literal sum (and a derivative)."""
    phi = 0.7
    value, slope = series((0.3, -0.2), (0.1, 0.05), phi)
    assert value == pytest.approx(0.3 * math.cos(phi) - 0.2 * math.cos(2 * phi)
                                  + 0.1 * math.sin(phi) + 0.05 * math.sin(2 * phi), abs=1e-15)
    h = 1e-6
    numeric = (series((0.3, -0.2), (0.1, 0.05), phi + h)[0]
               - series((0.3, -0.2), (0.1, 0.05), phi - h)[0]) / (2 * h)
    assert slope == pytest.approx(numeric, abs=1e-9)
