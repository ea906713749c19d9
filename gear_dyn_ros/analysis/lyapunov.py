"""
The largest Lyapunov exponent (Benettin) and the regime of a recorded response.

:func:`largest_lyapunov` follows a tangent vector along the trajectory with the engine's
variational equation (:meth:`~gear_dyn_ros.engine.solver.GearSolver.monodromy`: the same
event-located RK4 steps as the state, saltation included), renormalizing it every
``block`` mesh periods and summing the logarithms of the growth factors.  The exponent is
per mesh period (divide by 2 pi / W for per unit of tau).  Renormalizing every period or
every ``block`` periods gives the same number (the product of the growth factors is the
same); ``block`` only bounds the growth between renormalizations (e^(block lambda)) and the
calls into the engine (default 10).  For a periodic orbit of period P with multipliers mu
the exponent tends to log(max |mu|) / P.

Convergence estimate: the growth logarithms are cut into ``batches`` (8) consecutive
batches; ``error`` is the standard error of their means (batch means), and
``converged`` says that it is below max(0.1 |lambda|, ``abs_tol``).

Regime rules (:func:`classify`), with the period from the Poincare points (0: none up to
period_max), lambda the exponent and eps = max(3 error, ``zero_tol``) (``zero_tol`` 1e-3
per mesh period):

1. ``transient``: the continuation check changed the label: the run continued for
   ``settle`` (default 2000) further mesh periods from the end of the window has another
   period (or reaches a period where there was none), or, where lambda < -eps (a
   contracting response), Newton from the last recorded Poincare point (periods 1 to 8)
   converges to an attracting orbit (log(max |mu|) / P < -``zero_tol``) the window has
   not reached.  The check runs only
   where the window shows no period (a periodic window with lambda < 0 is on an
   attracting orbit already).  A sweep's exponent of a window without a period that has
   not converged over the recorded periods is continued (up to 5 times as many) first.
2. ``periodic`` (with ``period``): period > 0 and lambda < eps.
3. ``chaotic``: lambda > eps and converged.
4. ``quasi_periodic``: |lambda| <= eps (a zero exponent, no period).
5. otherwise: a negative exponent without a period (a period above period_max, no
   change when continued): ``periodic`` with period 0; a positive exponent that has not
   converged even over the extended run: ``transient`` (the response is not stationary
   over that run; a "chaotic" label needs a converged positive exponent).
"""

from dataclasses import dataclass
import math

import numpy as np

from .orbits import newton_orbit, OrbitMap
from .poincare import response_period
from ..core.errors import ConfigError, IntegrationError

REGIMES = ('periodic', 'quasi_periodic', 'chaotic', 'transient')
#: Mesh periods the continuation check of :func:`classify` integrates further.
SETTLE_PERIODS = 2000


@dataclass
class LyapunovEstimate:
    """The exponent (per mesh period), its batch-means error and the growth logarithms."""

    exponent: float
    error: float
    converged: bool
    n_mesh: int
    logs: np.ndarray


def largest_lyapunov(solver, n_mesh, block=10, batches=8, abs_tol=1e-3, v0=None,
                     max_mesh=None):
    """
    Benettin's estimate of the largest Lyapunov exponent over ``n_mesh`` mesh periods.

    Advances ``solver`` (a :class:`~gear_dyn_ros.engine.solver.GearSolver` on the sample
    grid, RK4) by ``n_mesh`` periods as :meth:`skip` would and returns a
    :class:`LyapunovEstimate` (see the module docstring).  With ``max_mesh`` > n_mesh an
    estimate that has not converged after n_mesh periods is continued, n_mesh periods at
    a time, until it has or ``max_mesh`` periods are done.
    """
    if isinstance(n_mesh, bool) or not isinstance(n_mesh, (int, np.integer)) or n_mesh < 1:
        raise ConfigError(f'n_mesh: invalid value {n_mesh!r}; allowed: an integer >= 1')
    block = max(1, min(int(block), int(n_mesh)))
    v = np.ones(solver.n) / math.sqrt(solver.n) if v0 is None else np.array(v0, float)
    v /= np.linalg.norm(v)
    logs = []
    done = 0
    total = 0.0
    target = int(n_mesh)
    while True:
        total, done, finite = _benettin(solver, v, block, target, logs, total, done)
        est = _estimate(total, done, logs, batches, abs_tol)
        if est.converged or not finite or max_mesh is None or done >= max_mesh:
            return est
        target = min(done + int(n_mesh), int(max_mesh))


def _benettin(solver, v, block, n_mesh, logs, total, done):
    """Advance ``v`` (in place) from ``done`` to ``n_mesh`` periods; the running sums."""
    while done < n_mesh:
        k = min(block, n_mesh - done)
        v = solver.monodromy(k) @ v
        r = float(np.linalg.norm(v))
        done += k
        if not (r > 0 and math.isfinite(r)):
            total = -math.inf if r == 0 else math.inf
            logs.append(total)
            return total, done, False
        total += math.log(r)
        logs.append(math.log(r) / k)
        v /= r
    return total, done, math.isfinite(total)


def _estimate(total, done, logs, batches, abs_tol):
    logs = np.array(logs)
    lam = total / done
    nb = min(batches, len(logs))
    if nb >= 2:
        means = np.array([b.mean() for b in np.array_split(logs, nb)])
        err = float(np.std(means, ddof=1) / math.sqrt(nb))
    else:
        err = math.inf
    conv = bool(math.isfinite(err) and err <= max(0.1 * abs(lam), abs_tol))
    return LyapunovEstimate(lam, err, conv, int(done), logs)


def label(period, estimate, zero_tol=1e-3):
    """Rules 2-5 of the module docstring (no continuation check)."""
    lam, err = estimate.exponent, estimate.error
    if not math.isfinite(lam):
        return 'chaotic' if lam > 0 else 'periodic'
    eps = max(3.0 * err if math.isfinite(err) else math.inf, zero_tol)
    if period > 0 and lam < eps:
        return 'periodic'
    if lam > eps and estimate.converged:
        return 'chaotic'
    if abs(lam) <= eps:
        return 'quasi_periodic'
    return 'periodic' if lam < -eps else 'transient'


def settles(solver, points, period, settle=SETTLE_PERIODS, record=None, period_max=32,
            period_tol=1e-6, newton_periods=8, negative=True, zero_tol=1e-3):
    """
    Run the continuation check (does the response change when continued).

    ``solver`` stands at the end of the recorded window (on the Poincare phase); it is put
    back there afterwards.  Returns ``(changed, new_period, how)``.
    """
    y, tau, index = solver.y, solver.t, solver.phase_index
    record = len(points) if record is None else record
    try:
        try:
            solver.skip(settle)
            later, _, _ = solver.record(max(record, 2 * period_max))
        except (IntegrationError, FloatingPointError):
            return False, period, ''
        new = response_period(later, period_max, period_tol)
        if new != period:
            return True, new, f'period {new} after {settle} further mesh periods'
        if period == 0 and len(points) and negative:
            omap = OrbitMap(solver.model, solver.omega, 1, solver.samples_per_mesh,
                            solver.integrator, poincare_phase=solver.settings['poincare_phase'])
            for p in range(1, newton_periods + 1):
                omap.period = p
                orbit = newton_orbit(omap, points[-1], max_iter=15)
                if orbit.converged and math.log(orbit.max_multiplier) / p < -zero_tol:
                    return True, p, f'Newton from the last Poincare point: a stable period-{p} ' \
                                    'orbit'
        return False, period, ''
    finally:
        solver.reset(*y, tau=tau, phase_index=index)


def classify(solver, points, period, estimate, settle=SETTLE_PERIODS, period_max=32,
             period_tol=1e-6, zero_tol=1e-3):
    """
    Return the regime of a window (rules of the module docstring): ``(regime, note)``.

    ``solver`` stands at the end of the window; it is left there.
    """
    base = label(period, estimate, zero_tol)
    if period > 0 and base == 'periodic':
        return base, ''
    eps = max(3.0 * estimate.error if math.isfinite(estimate.error) else 0.0, zero_tol)
    changed, new, how = settles(solver, points, period, settle, None, period_max, period_tol,
                                negative=estimate.exponent < -eps, zero_tol=zero_tol)
    if changed:
        return 'transient', how
    return base, ''
