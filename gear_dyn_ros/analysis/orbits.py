"""
Periodic orbits of eq. (12) by shooting on the stroboscopic map, and their Floquet multipliers.

A period-P orbit is a fixed point x = Phi_P(x; W) of the map that integrates P mesh periods
from the Poincare phase (the state (lambda bar, lambda bar') there).  :func:`find_orbit`
solves it by Newton's method from a guess; the Jacobian d Phi_P / d x is the monodromy
matrix, integrated by :meth:`~gear_dyn_ros.engine.solver.GearSolver.monodromy` as the
variational equation with the same event-located RK4 steps as the state, so Newton
converges quadratically on the discrete map the sweeps integrate.  Its eigenvalues are the
Floquet multipliers; the orbit is stable when every |mu| < 1.

Saltation.  Across u = lambda bar - e bar = +-1 the restoring force K f(u) of eq. (12) is
continuous (f(+-1) = 0 from both sides) and, with the default ``mesh_damping: always``, so
is the damping term: the vector field is continuous at the switching surface, the
saltation matrix S = I + (f+ - f-) n^T / (n^T f-) is the identity, and the monodromy matrix
is the product of the branch Jacobians alone.  (With ``mesh_damping: contact`` the damping
jumps there and the engine applies the general saltation matrix.)  The tests check both
against central differences of the map, on orbits that cross u = +-1.

Extremes.  Grazing (min u over the orbit touching +1 or -1) needs the extremes of the
continuous orbit, not only of its samples: :func:`orbit_profile` refines them between
samples with the cubic Hermite interpolant of (u, du/dtau), as the sweep statistics do.

Only the gear-pair family (two states, :class:`~gear_dyn_ros.core.model.Dimensionless`)
has u and e; for another family u is the first state coordinate.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from .summary import hermite_extrema
from ..core.errors import ConfigError, IntegrationError
from ..engine.solver import GearSolver


@dataclass
class OrbitProfile:
    """
    Extremes of one period-P orbit over its P mesh periods (Hermite-refined).

    ``dte_min``/``dte_max``: lambda bar; ``u_min``/``u_max``: u = lambda bar - e bar (the
    argument of f, whose crossings of +-1 are the contact switches); ``points``: the P
    Poincare points (states at the start of each mesh period); ``min_period``: the
    smallest p dividing P with points[p] = points[0] (1e-7 relative); ``gap``: the
    smallest |points[p] - points[0]| / (1 + |points[0]|) over the proper divisors p of P
    (inf for P = 1: how far a period-P orbit is from one of a shorter period);
    ``switches``: contact-state changes between samples.
    """

    dte_min: float
    dte_max: float
    u_min: float
    u_max: float
    points: np.ndarray
    min_period: int
    switches: int
    gap: float = math.inf


@dataclass
class PeriodicOrbit:
    """
    A periodic orbit found by :func:`find_orbit` (or a failed attempt: ``converged`` False).

    ``state``: the fixed point at the Poincare phase; ``omega``: W; ``period``: P, the mesh
    periods of the map solved; ``multipliers``: the Floquet multipliers (eigenvalues of
    ``monodromy``), largest modulus first; ``stable``: every |mu| < 1; ``residual``:
    |Phi_P(x) - x| at ``state``; ``residuals``: the Newton history; ``iterations``: Newton
    steps taken; ``message``: why it stopped; ``profile``: :class:`OrbitProfile` (None when
    not converged).
    """

    state: np.ndarray
    omega: float
    period: int
    multipliers: np.ndarray
    stable: bool
    residual: float
    iterations: int
    converged: bool
    message: str
    monodromy: np.ndarray = None
    residuals: tuple = ()
    profile: OrbitProfile = None

    @property
    def max_multiplier(self):
        """The largest |mu| (NaN when there are none)."""
        return float(np.max(np.abs(self.multipliers))) if len(self.multipliers) else math.nan

    def as_dict(self):
        """Plain-data form (JSON): multipliers as [re, im] pairs."""
        out = {'omega': self.omega, 'period': self.period, 'state': list(map(float, self.state)),
               'multipliers': [[float(m.real), float(m.imag)] for m in self.multipliers],
               'max_multiplier': self.max_multiplier, 'stable': bool(self.stable),
               'residual': self.residual, 'iterations': self.iterations,
               'converged': bool(self.converged), 'message': self.message}
        if self.profile is not None:
            out.update(dte_min=self.profile.dte_min, dte_max=self.profile.dte_max,
                       u_min=self.profile.u_min, u_max=self.profile.u_max,
                       min_period=self.profile.min_period)
        return out


def sorted_multipliers(matrix):
    """Eigenvalues of ``matrix``, largest modulus first (complex)."""
    mu = np.linalg.eigvals(np.asarray(matrix, dtype=float)).astype(complex)
    return mu[np.argsort(-np.abs(mu), kind='stable')]


def _check_period(period):
    if isinstance(period, bool) or not isinstance(period, (int, np.integer)) or not (
            1 <= period <= 1000):
        raise ConfigError(f'period: invalid value {period!r}; allowed: an integer in [1, 1000]')
    return int(period)


class OrbitMap:
    """
    The stroboscopic map Phi_P(x; W) of one model and its Jacobian, on one GearSolver.

    Every evaluation restarts the solver at the Poincare phase (sample index 0, tau 0) from
    the given state; changing W rebuilds the engine's tables once per W.  ``solver_options``
    go to :class:`~gear_dyn_ros.engine.solver.GearSolver` (``samples_per_mesh``,
    ``integrator`` or the integrator options, ``poincare_phase``).
    """

    def __init__(self, model, omega, period=1, samples_per_mesh=32, integrator=None,
                 **options):
        self.period = _check_period(period)
        self.solver = GearSolver(model, float(omega), samples_per_mesh, integrator=integrator,
                                 **options)
        if self.solver.method != 'rk4':
            raise ConfigError(f'method: {self.solver.method!r}; allowed: rk4 (the monodromy '
                              'matrix is integrated with the RK4 step maps)')
        self.model = model
        self.n = self.solver.n
        self.evaluations = 0

    @property
    def omega(self):
        """The current W."""
        return self.solver.omega

    def set_omega(self, omega):
        """Move to ratio W (tables rebuilt at the next evaluation)."""
        self.solver.set_omega(float(omega))

    def _start(self, x):
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,) or not np.all(np.isfinite(x)):
            raise ConfigError(f'state: invalid value {x!r}; allowed: {self.n} finite numbers')
        self.solver.reset(*x, tau=0.0, phase_index=0)
        self.evaluations += 1

    def __call__(self, x, period=None):
        """Return ``(Phi_P(x), M)``: the image after P mesh periods and the monodromy matrix."""
        self._start(x)
        jac = self.solver.monodromy(self.period if period is None else period)
        return self.solver.y, jac

    def image(self, x, period=None):
        """Return Phi_P(x) only (no variational equation)."""
        self._start(x)
        self.solver.skip(self.period if period is None else period)
        return self.solver.y

    def profile(self, x, period=None):
        """Integrate one orbit period from ``x`` with samples: its :class:`OrbitProfile`."""
        p = self.period if period is None else period
        self._start(x)
        s = self.solver.step(n_mesh=p)
        return profile_from_samples(self.model, np.asarray(x, dtype=float), s,
                                    self.solver.samples_per_mesh, self.solver.phase0, p)


def _series_and_rate(phase, cos_c, sin_c):
    """e(phase) and de/dphase of a Fourier series (harmonic j is entry j - 1)."""
    value = np.zeros_like(phase)
    rate = np.zeros_like(phase)
    for j, c in enumerate(cos_c, 1):
        value += c * np.cos(j * phase)
        rate -= j * c * np.sin(j * phase)
    for j, d in enumerate(sin_c, 1):
        value += d * np.sin(j * phase)
        rate += j * d * np.cos(j * phase)
    return value, rate


def profile_from_samples(model, x0, samples, samples_per_mesh, phase0, period):
    """
    Build the :class:`OrbitProfile` of samples that start one sample after state ``x0``.

    The start state (at the Poincare phase) is prepended, so the extremes cover the whole
    closed orbit; u = lambda bar - e bar(phi) and du/dtau = lambda bar' - W e bar'(phi).
    """
    omega = samples.omega
    dte = np.concatenate([[x0[0]], samples.dte])
    rate = np.concatenate([[x0[1] if x0.size > 1 else 0.0], samples.dte_rate])
    dt = 2.0 * math.pi / (omega * samples_per_mesh)
    phase = phase0 + 2.0 * math.pi * np.arange(dte.size) / samples_per_mesh
    cos_c, sin_c = getattr(model, 'te_cos', ()), getattr(model, 'te_sin', ())
    e, de = _series_and_rate(phase, cos_c, sin_c)
    u, du = dte - e, rate - omega * de
    ext_l = hermite_extrema(dte, rate, dt)
    ext_u = hermite_extrema(u, du, dt)
    states = samples.state if samples.state is not None else np.column_stack(
        [samples.dte, samples.dte_rate])
    points = np.vstack([x0[None, :], states[samples_per_mesh - 1::samples_per_mesh][:-1]])
    min_period = period
    gap = math.inf
    scale = 1.0 + float(np.max(np.abs(x0)))
    for p in range(1, period):
        if period % p == 0:
            dist = float(np.max(np.abs(points[p] - points[0]))) / scale
            gap = min(gap, dist)
            if dist <= 1e-7 and min_period == period:
                min_period = p
    return OrbitProfile(
        float(min(dte.min(), ext_l.min(initial=np.inf))),
        float(max(dte.max(), ext_l.max(initial=-np.inf))),
        float(min(u.min(), ext_u.min(initial=np.inf))),
        float(max(u.max(), ext_u.max(initial=-np.inf))),
        points, min_period, int(np.count_nonzero(np.diff(samples.contact))), gap)


def newton_orbit(omap, guess, tol=1e-10, max_iter=30, max_step=None):
    """
    Newton's method on Phi_P(x) - x = 0 with an :class:`OrbitMap` at its current W.

    Stops when |Phi_P(x) - x| <= tol (1 + |x|) (the monodromy matrix and multipliers are
    those of the final x), after ``max_iter`` steps, at a singular M - I (a fold or a
    branch point: multiplier +1) or at an integration failure.  ``max_step`` caps |dx|
    (default 1 + |x|: a guess far from any orbit is pulled back instead of thrown out).
    Returns a :class:`PeriodicOrbit` (``profile`` not filled).
    """
    x = np.array(guess, dtype=float)
    history = []
    jac = np.full((omap.n, omap.n), np.nan)
    message = f'no convergence in {max_iter} Newton steps'
    converged = False
    res = math.inf
    k = 0
    for k in range(max_iter + 1):
        try:
            image, jac = omap(x)
        except (IntegrationError, FloatingPointError, ConfigError) as exc:
            message = f'integration failed at iteration {k}: {exc}'
            break
        r = image - x
        res = float(np.linalg.norm(r))
        history.append(res)
        if not math.isfinite(res):
            message = f'non-finite residual at iteration {k}'
            break
        if res <= tol * (1.0 + float(np.linalg.norm(x))):
            converged = True
            message = f'converged in {k} Newton steps'
            break
        if k == max_iter:
            break
        try:
            dx = np.linalg.solve(jac - np.eye(omap.n), -r)
        except np.linalg.LinAlgError:
            message = 'singular M - I (a multiplier at +1)'
            break
        cap = (1.0 + float(np.linalg.norm(x))) if max_step is None else max_step
        size = float(np.linalg.norm(dx))
        if size > cap:
            dx *= cap / size
        x = x + dx
    mu = sorted_multipliers(jac) if np.all(np.isfinite(jac)) else np.full(omap.n, np.nan + 0j)
    return PeriodicOrbit(x, float(omap.omega), omap.period, mu,
                         bool(converged and np.all(np.abs(mu) < 1.0)), res, k, converged,
                         message, jac, tuple(history))


def find_orbit(model, omega, guess=None, period=1, tol=1e-10, max_iter=30,
               samples_per_mesh=32, integrator=None, orbit_map=None, **options):
    """
    Find a period-``period`` orbit of ``model`` at ratio ``omega`` by shooting (Newton).

    Parameters
    ----------
    model : the gear pair (:class:`~gear_dyn_ros.core.model.Dimensionless`) or another
        registered family.
    omega : W.
    guess : a state at the Poincare phase near the orbit (a sweep's Poincare point, the
        previous continuation point); default the family's initial state (the static
        equilibrium).
    period : P, mesh periods of the orbit (1 to 1000).
    tol : residual tolerance, |Phi_P(x) - x| <= tol (1 + |x|).
    samples_per_mesh, integrator, options : the engine's settings (as
        :class:`~gear_dyn_ros.engine.solver.GearSolver`); the map is the RK4 map the
        sweeps integrate.
    orbit_map : an :class:`OrbitMap` to reuse (its period and W are set from the arguments).

    Returns a :class:`PeriodicOrbit`; a converged one carries its :class:`OrbitProfile`.
    Bad arguments raise ConfigError; a Newton failure is returned, not raised
    (``converged`` False and ``message``).

    Example::

        orbit = find_orbit(model, 1.2, guess=(1.1, 0.0))
        orbit.state, orbit.multipliers, orbit.stable
    """
    period = _check_period(period)
    if orbit_map is None:
        orbit_map = OrbitMap(model, omega, period, samples_per_mesh, integrator, **options)
    else:
        orbit_map.period = period
        orbit_map.set_omega(omega)
    if guess is None:
        guess = orbit_map.solver.family.initial_state(model)
    orbit = newton_orbit(orbit_map, guess, tol, max_iter)
    if orbit.converged:
        orbit.profile = orbit_map.profile(orbit.state)
    return orbit


@dataclass
class FloquetCheck:
    """Monodromy against central differences of the map (see :func:`check_monodromy`)."""

    monodromy: np.ndarray
    differences: np.ndarray
    error: float = field(default=math.nan)


def check_monodromy(orbit_map, x, h=1e-6):
    """Return the monodromy at ``x`` and the map's central differences (step ``h``)."""
    _, jac = orbit_map(x)
    fd = np.empty_like(jac)
    for j in range(orbit_map.n):
        d = np.zeros(orbit_map.n)
        d[j] = h
        fd[:, j] = (orbit_map.image(x + d) - orbit_map.image(x - d)) / (2 * h)
    return FloquetCheck(jac, fd, float(np.max(np.abs(jac - fd))))
