"""Shooting and Floquet multipliers: closed forms, finite differences, Newton's order."""

import cmath
import math

import numpy as np
import pytest

from gear_dyn_ros.analysis.orbits import check_monodromy, find_orbit, OrbitMap
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.model import Dimensionless

# The literature example: impacts (tooth separation) near W = 1.
SEPARATING = {'damping_ratio': 0.05, 'load': 0.1, 'stiffness_cos': (-0.2, -0.1, -0.05),
              'te_cos': (0.01, 0.004, 0.002)}


@pytest.mark.parametrize('omega', [0.7, 1.9])
def test_constant_stiffness_orbit_and_multipliers_are_the_closed_form(omega):
    """K = 1, no TE: the orbit is the static deflection, mu = exp((-zeta +- i w_d) 2 pi / W)."""
    zeta, load = 0.05, 0.3
    orbit = find_orbit(Dimensionless(damping_ratio=zeta, load=load), omega, guess=(1.0, 0.1))
    assert orbit.converged and orbit.stable
    assert orbit.state == pytest.approx([1.0 + load, 0.0], abs=1e-10)
    mu = cmath.exp((-zeta + 1j * math.sqrt(1 - zeta * zeta)) * 2 * math.pi / omega)
    expected = sorted([mu, mu.conjugate()], key=lambda m: m.imag)
    got = sorted(orbit.multipliers, key=lambda m: m.imag)
    assert np.max(np.abs(np.array(got) - np.array(expected))) < 1e-8
    assert orbit.max_multiplier == pytest.approx(math.exp(-zeta * 2 * math.pi / omega), abs=1e-9)


def test_forced_linear_orbit_is_the_harmonic_response():
    """
    Compare the drive-side-only orbit under TE e = c cos(phi) with the harmonic response.

    v = lambda - 1 - T obeys v'' + 2 zeta v' + v = e + 2 zeta e'; its periodic solution
    at phase 0 is v = Re(H c), v' = Re(i W H c) with H = (1 + 2 i zeta W) / (1 - W^2 +
    2 i zeta W).
    """
    zeta, load, c, omega = 0.1, 0.5, 0.05, 1.3
    orbit = find_orbit(Dimensionless(damping_ratio=zeta, load=load, te_cos=(c,)), omega)
    h = (1 + 2j * zeta * omega) / (1 - omega ** 2 + 2j * zeta * omega)
    assert orbit.converged and orbit.profile.u_min > 1.0
    assert orbit.state == pytest.approx([1 + load + (h * c).real, (1j * omega * h * c).real],
                                        abs=1e-9)
    # the extremes of lambda over the orbit: 1 + T +- |H c| (Hermite-refined samples)
    assert orbit.profile.dte_max == pytest.approx(1 + load + abs(h * c), abs=1e-6)
    assert orbit.profile.dte_min == pytest.approx(1 + load - abs(h * c), abs=1e-6)


@pytest.mark.parametrize('mesh_damping', ['always', 'contact'])
def test_monodromy_of_an_impacting_orbit_equals_central_differences(mesh_damping):
    """The orbit crosses u = 1 twice per period; saltation: identity ('always') or not."""
    model = Dimensionless(**SEPARATING, mesh_damping=mesh_damping)
    omap = OrbitMap(model, 1.0)
    orbit = find_orbit(model, 1.0, guess=(1.1, 0.0), orbit_map=omap)
    assert orbit.converged and orbit.profile.u_min < 1.0 < orbit.profile.u_max
    assert orbit.profile.switches >= 1
    check = check_monodromy(omap, orbit.state)
    assert check.error < 1e-6 * np.max(np.abs(check.monodromy))
    mu = np.linalg.eigvals(check.differences)
    assert np.max(np.abs(np.sort_complex(mu) - np.sort_complex(orbit.multipliers))) < 1e-6


def test_newton_converges_quadratically():
    model = Dimensionless(**SEPARATING)
    orbit = find_orbit(model, 1.0, guess=(1.1, 0.0))
    r = orbit.residuals
    assert orbit.converged and orbit.iterations <= 8
    pairs = [(a, b) for a, b in zip(r, r[1:]) if a < 0.05 and b > 1e-13]
    assert len(pairs) >= 2
    for a, b in pairs:  # r_{k+1} <= C r_k^2 with one C
        assert b <= 20.0 * a * a


def test_a_period_two_orbit_has_two_distinct_poincare_points():
    """Damped Mathieu inside the principal tongue: the period-1 orbit is unstable."""
    model = Dimensionless(damping_ratio=0.05, load=1.0, stiffness_cos=(0.3,))
    p1 = find_orbit(model, 2.0, guess=(2.0, 0.0))
    assert p1.converged and not p1.stable
    assert np.min(np.real(p1.multipliers)) < -1.0
    p2 = find_orbit(model, 2.0, guess=p1.state, period=2)
    assert p2.converged and p2.profile.min_period == 1  # the doubled period-1 orbit
    assert np.max(np.abs(p2.multipliers)) == pytest.approx(p1.max_multiplier ** 2, rel=1e-6)


def test_failures_are_reported_not_raised_and_bad_input_is_refused():
    model = Dimensionless(**SEPARATING)
    orbit = find_orbit(model, 1.0, guess=(5.0, 3.0), max_iter=1)
    assert not orbit.converged and 'no convergence in 1 Newton steps' in orbit.message
    assert orbit.profile is None and not orbit.stable
    with pytest.raises(ConfigError, match='period: invalid value 0'):
        find_orbit(model, 1.0, period=0)
    with pytest.raises(ConfigError, match='state: invalid value'):
        OrbitMap(model, 1.0)(np.array([np.nan, 0.0]))
    with pytest.raises(ConfigError, match='method'):
        OrbitMap(model, 1.0, method='dopri5')
