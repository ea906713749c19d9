"""
Pseudo-arclength continuation of periodic orbits in W, with bifurcation and grazing points.

A branch is a curve z(s) = (x(s), W(s)) of fixed points of the period-P stroboscopic map
(:mod:`gear_dyn_ros.analysis.orbits`), followed by arclength s so that it passes through
folds (where W turns back) and keeps its unstable segments.  Each step predicts along the
unit tangent t (the null vector of [M - I, dPhi/dW], oriented as the previous one) and
corrects with Newton on

    Phi_P(x; W) - x = 0,    t . (z - z_k) = ds

The x-columns of that Jacobian are the monodromy matrix (exact, from the variational
equation); the W-column dPhi/dW is a forward finite difference (step 1e-7 (1 + W)),
taken once per step at the predicted point and kept for the corrector (a chord step in
that column).  The map depends on W through the engine's step tables, so every new W
costs one table build; that, not the integration, is most of the time of a step.  Where
the branch is not steep (|dW/ds| >= 0.3 of the unit tangent) the corrector keeps W at the
predicted value and solves for x alone (one table build, plus one for dPhi/dW at the new
point); near folds it solves the full pseudo-arclength system.  The step ds grows by 1.5
after an easy step (at most 3 map evaluations) and halves after a hard (more than 5) or
failed one, or one whose tangent turns by more than about 25 degrees, between ``ds_min``
and ``ds_max``.  The tangent's sign keeps det([A; t^T]) constant (A = [M - I, dPhi/dW]),
so a large step cannot turn the branch back on itself.

Between consecutive points the test functions below are compared; a sign change is
located by an Illinois (regula falsi) search on s between the two points, each trial a
corrected point of the branch, until the bracket is below ``locate_tol`` in W (default
1e-10, the requirement is 1e-8):

- ``fold``: det(M - I) (a real multiplier through +1; the tangent's W component turns);
- ``period_doubling``: det(M + I) (a real multiplier through -1);
- ``neimark_sacker``: prod_{i<j} (mu_i mu_j - 1) (for two states: det M - 1), counted only
  where the pair at the point found is complex.  For eq. (12) with ``mesh_damping:
  always`` det M = exp(-2 zeta 2 pi P / W) < 1 (the divergence of the flow is -2 zeta; with
  ``contact`` it is exp(-2 zeta x the time in contact) <= 1), so a complex pair |mu|^2 =
  det M never reaches the unit circle there; the test exists for other families;
- ``grazing_separation``: min u - 1 and max u - 1 (u = lambda bar - e bar over the
  continuous orbit, Hermite-refined): the onset or end of tooth separation;
- ``grazing_backside``: min u + 1 and max u + 1: the onset or end of backside contact.

Grazing points are the exact version of the start and end points of the paper's Tables
2/3.  One point is kept per kind and W (within 1e-8): the period-2P branch born at the
period doubling of an orbit without contact loss starts as a vertical segment (the linear
map's family of 2P orbits), along which det(M - I) is zero up to noise.  The RK4 steps
per mesh period change in jumps with W (the engine's resolution rule), so the discrete map
jumps by its discretization error (about 1e-10) at those W; a located point can move by
that much over |d(test)/dW|, far below 1e-8 at the default resolution.

At a period doubling, :func:`continue_branch` with ``switch=True`` also starts the
period-2P branch there (a Newton solve of the 2P map from the orbit displaced along the
-1 eigenvector, on each side of the point), which is continued until it leaves the range
or merges back into the period-P orbit.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from .orbits import newton_orbit, OrbitMap, sorted_multipliers
from ..core.errors import ConfigError, IntegrationError

#: Kinds of points in ``bifurcations.csv``.
KINDS = ('fold', 'period_doubling', 'neimark_sacker', 'grazing_separation',
         'grazing_backside')
#: Test functions: (name, kind).
TESTS = (('fold', 'fold'), ('pd', 'period_doubling'), ('ns', 'neimark_sacker'),
         ('umin_sep', 'grazing_separation'), ('umax_sep', 'grazing_separation'),
         ('umin_back', 'grazing_backside'), ('umax_back', 'grazing_backside'))


@dataclass
class BranchPoint:
    """One continuation point: the orbit, its multipliers and extremes."""

    omega: float
    state: np.ndarray
    multipliers: np.ndarray
    monodromy: np.ndarray
    dte_min: float
    dte_max: float
    u_min: float
    u_max: float
    period: int
    tangent: np.ndarray = None
    s: float = 0.0
    gap: float = math.inf

    @property
    def max_multiplier(self):
        """Largest |mu|."""
        return float(np.max(np.abs(self.multipliers)))

    @property
    def stable(self):
        """Every |mu| < 1."""
        return bool(np.all(np.abs(self.multipliers) < 1.0))

    def tests(self):
        """The test functions of the module docstring at this point."""
        n = self.monodromy.shape[0]
        eye = np.eye(n)
        mu = self.multipliers
        ns = 1.0
        for i in range(n):
            for j in range(i + 1, n):
                ns *= (mu[i] * mu[j] - 1.0)
        return {'fold': float(np.linalg.det(self.monodromy - eye)),
                'pd': float(np.linalg.det(self.monodromy + eye)),
                'ns': float(np.real(ns)) if n > 1 else 1.0,
                'umin_sep': self.u_min - 1.0, 'umax_sep': self.u_max - 1.0,
                'umin_back': self.u_min + 1.0, 'umax_back': self.u_max + 1.0}

    def as_row(self, branch):
        """Return the ``branches.csv`` row."""
        return {'branch': branch, 'omega': self.omega, 'period': self.period,
                'dte': float(self.state[0]), 'dte_rate': float(self.state[1]),
                'dte_min': self.dte_min, 'dte_max': self.dte_max,
                'max_multiplier': self.max_multiplier, 'stable': int(self.stable)}


@dataclass
class Bifurcation:
    """A located special point of a branch (one row of ``bifurcations.csv``)."""

    kind: str
    point: BranchPoint
    index: int
    located: bool = True
    bracket: float = 0.0

    @property
    def omega(self):
        """W of the point."""
        return self.point.omega

    def as_row(self, branch):
        """Return the ``bifurcations.csv`` row (multipliers as 're+imj' separated by ';')."""
        return {'branch': branch, 'kind': self.kind, 'omega': self.point.omega,
                'dte_min': self.point.dte_min, 'dte_max': self.point.dte_max,
                'multipliers': ';'.join(f'{m.real:.10g}{m.imag:+.10g}j'
                                        for m in self.point.multipliers)}


@dataclass
class Branch:
    """A continued branch: its points in arclength order and the special points on it."""

    period: int
    points: list = field(default_factory=list)
    bifurcations: list = field(default_factory=list)
    message: str = ''
    evaluations: int = 0

    def __len__(self):
        return len(self.points)

    def array(self, name):
        """Return one attribute of every point as an array: omega, dte_min, ..."""
        return np.array([getattr(p, name) for p in self.points], dtype=float)

    @property
    def omega(self):
        """W of every point."""
        return self.array('omega')

    @property
    def stable(self):
        """Stability of every point."""
        return np.array([p.stable for p in self.points], dtype=bool)


class _Continuer:
    """The state of one continuation: two maps (at W and at W + h for dPhi/dW)."""

    def __init__(self, model, omega, period, solver_options, fd_step=1e-7):
        self.model = model
        self.period = period
        self.main = OrbitMap(model, omega, period, **solver_options)
        self.aux = OrbitMap(model, omega, period, **solver_options)
        self.fd_step = fd_step
        self.n = self.main.n

    @property
    def evaluations(self):
        return self.main.evaluations + self.aux.evaluations

    def residual_and_jacobian(self, z):
        """F(z) and its x-Jacobian M - I (monodromy M) at z = (x, W)."""
        self.main.set_omega(z[-1])
        image, jac = self.main(z[:-1])
        return image - z[:-1], jac

    def d_omega(self, z, image=None):
        """Forward difference dPhi/dW at z."""
        w = float(z[-1])
        h = self.fd_step * (1.0 + abs(w))
        if image is None:
            self.main.set_omega(w)
            image = self.main.image(z[:-1])
        self.aux.set_omega(w + h)
        return (self.aux.image(z[:-1]) - image) / h

    def point(self, z, jac, tangent=None, s=0.0):
        """Return a :class:`BranchPoint` at the converged z (profile integrated at its W)."""
        self.main.set_omega(z[-1])
        prof = self.main.profile(z[:-1])
        return BranchPoint(float(z[-1]), z[:-1].copy(), sorted_multipliers(jac), jac.copy(),
                           prof.dte_min, prof.dte_max, prof.u_min, prof.u_max,
                           prof.min_period, tangent, s, prof.gap)

    def tangent(self, jac, dphi, orient=None, direction=1.0):
        """
        Return ``(t, orient)``: the unit null vector of A = [M - I, dPhi/dW] and its side.

        The sign is chosen so that det([A; t^T]) has the sign ``orient`` (constant along a
        regular branch, through folds: the orientation AUTO uses; a large step cannot flip
        it); without ``orient`` so that t_W has the sign of ``direction``.
        """
        a = np.hstack([jac - np.eye(self.n), dphi[:, None]])
        _, _, vt = np.linalg.svd(a)
        t = vt[-1] / np.linalg.norm(vt[-1])
        side = np.sign(np.linalg.det(np.vstack([a, t])))
        if orient is None:
            if t[-1] * direction < 0:
                t, side = -t, -side
            return t, side
        if side != orient:
            t = -t
        return t, orient

    def correct(self, z0, tangent, ds, tol=1e-10, max_iter=8, freeze=0.3):
        """
        Correct the predicted point z0 + ds t back onto the branch by Newton.

        Where the branch is not steep (|t_W| >= ``freeze``) W stays at the predicted value
        and Newton runs on x alone (natural-parameter correction: one table build per
        step); elsewhere (near folds) on the pseudo-arclength system t . (z - z0) = ds,
        with dPhi/dW differenced once at the predicted point and kept for the corrections
        (a chord step in that column; the corrections are small).  Returns ``(z, jac,
        dphi, evaluations)`` with dPhi/dW for the tangent; z None when it fails.
        """
        z = z0 + ds * tangent
        frozen = abs(tangent[-1]) >= freeze
        row = np.zeros(self.n + 1)
        row[-1] = 1.0
        dphi = None
        step_size = math.inf
        fail = (None, None, None)
        for k in range(1, max_iter + 1):
            try:
                r, jac = self.residual_and_jacobian(z)
                if dphi is None and not frozen:
                    dphi = self.d_omega(z, r + z[:-1])
            except (IntegrationError, FloatingPointError, ConfigError):
                return (*fail, k)
            if not (np.all(np.isfinite(r)) and np.all(np.isfinite(jac))):
                return (*fail, k)
            g = 0.0 if frozen else float(np.dot(tangent, z - z0) - ds)
            scale = 1.0 + float(np.linalg.norm(z[:-1]))
            if k > 1 and np.linalg.norm(r) <= tol * scale and abs(g) <= max(
                    tol, 1e-3 * step_size):
                if dphi is None:
                    try:
                        dphi = self.d_omega(z, r + z[:-1])
                    except (IntegrationError, FloatingPointError, ConfigError):
                        return (*fail, k)
                if not np.all(np.isfinite(dphi)):
                    return (*fail, k)
                return z, jac, dphi, k
            col = np.zeros(self.n) if frozen else dphi
            a = np.vstack([np.hstack([jac - np.eye(self.n), col[:, None]]),
                           row if frozen else tangent])
            try:
                dz = np.linalg.solve(a, -np.concatenate([r, [g]]))
            except np.linalg.LinAlgError:
                return (*fail, k)
            step_size = float(np.linalg.norm(dz))
            if not math.isfinite(step_size) or step_size > 10.0 * max(abs(ds), 1e-3) + 1.0:
                return (*fail, k)
            z = z + dz
            if not (z[-1] > 0):
                return (*fail, k)
        return (*fail, max_iter)


def continue_branch(model, omega, guess, omega_range, period=1, ds=0.01, ds_min=1e-6,
                    ds_max=0.05, max_points=5000, direction=1, both=True, detect=True,
                    locate_tol=1e-10, switch=False, samples_per_mesh=32, integrator=None,
                    **options):
    """
    Continue the period-``period`` orbit through (``omega``, ``guess``) in W.

    Parameters
    ----------
    model : the gear pair (:class:`~gear_dyn_ros.core.model.Dimensionless`).
    omega, guess : the seed: W and a state at the Poincare phase near the orbit (Newton
        solves it first).
    omega_range : (W_min, W_max); the branch ends where it leaves it (a last point is put
        on the bound).
    period : P.
    ds, ds_min, ds_max : initial, smallest and largest arclength step (in the (x, W)
        norm, x in units of b).
    direction : +1 towards larger W first, -1 smaller; ``both``: continue both ways from the
        seed (the branch is then ordered from one end to the other).
    detect : detect and locate the special points (:data:`KINDS`).
    switch : at each period doubling also continue the period-2P branch (returned in the
        list after this one).
    samples_per_mesh, integrator, options : the engine's settings.

    Returns a list of :class:`Branch` (this one first).  Raises ConfigError for bad
    arguments or a seed where Newton fails.
    """
    lo, hi = (float(v) for v in omega_range)
    if not (0 < lo < hi) or not math.isfinite(hi):
        raise ConfigError(f'omega_range: invalid value {omega_range!r}; allowed: 0 < start < '
                          'stop')
    for name, v in (('ds', ds), ('ds_min', ds_min), ('ds_max', ds_max)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ConfigError(f'{name}: invalid value {v!r}; allowed: a finite number > 0')
    opts = dict(samples_per_mesh=samples_per_mesh, integrator=integrator, **options)
    cont = _Continuer(model, omega, period, opts)
    seed = newton_orbit(cont.main, guess)
    if not seed.converged:
        raise ConfigError(f'seed at W = {omega!r}: no period-{period} orbit found from '
                          f'{list(map(float, guess))} ({seed.message})')
    z0 = np.concatenate([seed.state, [float(omega)]])
    dphi = cont.d_omega(z0)
    t0, orient = cont.tangent(seed.monodromy, dphi, None, float(direction))
    first = cont.point(z0, seed.monodromy, t0, 0.0)
    arms = []
    for sign in ((1.0, -1.0) if both else (1.0,)):
        arm, message = _arm(cont, first, sign * t0, sign * orient, lo, hi, ds, ds_min,
                            ds_max, max_points)
        arms.append((arm, message))
    if both:
        back, fwd = arms[1][0], arms[0][0]
        points = list(reversed(back[1:])) + fwd
        for p in points[:len(back) - 1]:
            p.tangent = -p.tangent
        first.tangent = t0
        total = 0.0
        for a, b in zip(points, points[1:]):
            b.s = total = total + float(np.linalg.norm(np.append(b.state - a.state,
                                                                 b.omega - a.omega)))
        if points:
            points[0].s = 0.0
        message = f'backward: {arms[1][1]}; forward: {arms[0][1]}'
    else:
        points, message = arms[0]
    branch = Branch(period, points, [], message)
    branches = [branch]
    if detect:
        branch.bifurcations = locate_all(cont, points, locate_tol)
        if switch:
            for bif in branch.bifurcations:
                if bif.kind == 'period_doubling' and period * 2 <= 1000 and not any(
                        b.period == 2 * period and min(abs(b.omega[[0, -1]] - bif.omega))
                        < 1e-3 for b in branches[1:]):
                    new = switch_period_doubling(cont, bif, lo, hi, ds, ds_min, ds_max,
                                                 max_points, locate_tol, opts)
                    if new is not None:
                        branches.append(new)
    branch.evaluations = cont.evaluations
    return branches


def _arm(cont, first, tangent, orient, lo, hi, ds, ds_min, ds_max, max_points,
         max_turn=0.9, merge_tol=1e-4):
    """
    Continue from ``first`` along ``tangent`` until the range, a failure or max_points.

    A step whose tangent turns by more than arccos(``max_turn``) (about 25 degrees) is
    redone with half the step (the curve is sampled finely where it bends).  A branch of
    period P > 1 ends where its orbit comes within ``merge_tol`` (relative) of one of a
    shorter period (it merges into the orbit whose period doubling it was born in, a
    branch point of the P map, where the fold test would only see noise).  A branch that
    comes back to its first point (a closed loop, e.g. an isola) ends there.
    """
    points = [first]
    z = np.concatenate([first.state, [first.omega]])
    z_first, far = z.copy(), 0.0
    t = tangent
    first.tangent = t
    h = ds
    s = 0.0
    base_period = cont.period
    while len(points) < max_points:
        znew, jac, dphi, k = cont.correct(z, t, h)
        if znew is None:
            h *= 0.5
            if h < ds_min:
                return points, (f'stopped at W = {z[-1]:.8g}: no corrector convergence '
                                f'down to ds = {ds_min:g}')
            continue
        w = znew[-1]
        if w > hi or w < lo:
            bound = hi if w > hi else lo
            if abs(bound - z[-1]) <= 1e-12 * bound:  # the last point is on the bound
                return points, f'left the range at W = {bound:.8g}'
            end = _point_at(cont, z, znew, bound)
            if end is not None:
                end.tangent = t
                end.s = s + h * abs(bound - z[-1]) / max(abs(w - z[-1]), 1e-300)
                points.append(end)
            return points, f'left the range at W = {bound:.8g}'
        tnew, _ = cont.tangent(jac, dphi, orient)
        if float(np.dot(tnew, t)) < max_turn and h > 2 * ds_min:
            h *= 0.5
            continue
        t = tnew
        s += h
        p = cont.point(znew, jac, t, s)
        if base_period > 1 and p.gap < merge_tol:
            return points, (f'merged into an orbit of a shorter period at W = {w:.8g} '
                            f'(gap {p.gap:.2g} < {merge_tol:g}: the period doubling it was '
                            'born in)')
        points.append(p)
        z = znew
        gap = float(np.linalg.norm(z - z_first))
        far = max(far, gap)
        if len(points) > 10 and far > 5 * ds_max and gap < h:
            return points, f'closed on itself at W = {w:.8g} (a loop)'
        h = min(h * 1.5, ds_max) if k <= 3 else (h * 0.5 if k > 5 else h)
        h = max(h, ds_min)
    return points, f'stopped after {max_points} points'


def _point_at(cont, za, zb, bound):
    """Return the point of the branch at W = bound, from the segment za -> zb (Newton in x)."""
    frac = (bound - za[-1]) / (zb[-1] - za[-1])
    guess = za[:-1] + frac * (zb[:-1] - za[:-1])
    cont.main.set_omega(bound)
    orbit = newton_orbit(cont.main, guess)
    if not orbit.converged:
        return None
    z = np.concatenate([orbit.state, [bound]])
    return cont.point(z, orbit.monodromy, None)


def locate_all(cont, points, locate_tol=1e-10):
    """Detect sign changes of the test functions between points and locate each."""
    found = []
    values = [p.tests() for p in points]
    for i in range(len(points) - 1):
        a, b = values[i], values[i + 1]
        for name, kind in TESTS:
            if not ((a[name] > 0) != (b[name] > 0)) or not (
                    math.isfinite(a[name]) and math.isfinite(b[name])):
                continue
            bif = _locate(cont, points[i], points[i + 1], name, kind, a[name], b[name],
                          locate_tol)
            if bif is None:
                continue
            if kind == 'neimark_sacker' and not np.any(np.abs(bif.point.multipliers.imag)
                                                       > 1e-12):
                continue  # a neutral saddle (real mu1 mu2 = 1), not a torus bifurcation
            bif.index = i
            found.append(bif)
    found.sort(key=lambda b: (b.index, b.point.s))
    kept = []
    for b in found:  # one point per kind and W: a vertical segment (a linear orbit's
        # period doubling continued as period 2P) makes its tests change sign at noise
        if not any(k.kind == b.kind and abs(k.omega - b.omega) <= 1e-8 for k in kept):
            kept.append(b)
    return kept


def _locate(cont, pa, pb, name, kind, ga, gb, tol, max_iter=60):
    """Illinois search on arclength between pa and pb for test ``name`` = 0."""
    za = np.concatenate([pa.state, [pa.omega]])
    zb = np.concatenate([pb.state, [pb.omega]])
    t = pa.tangent
    sa, sb = 0.0, float(np.dot(t, zb - za))
    if sb <= 0:
        sb = float(np.linalg.norm(zb - za))
    best = None
    side = 0
    wa, wb = pa.omega, pb.omega
    for _ in range(max_iter):
        s = sb - gb * (sb - sa) / (gb - ga) if gb != ga else 0.5 * (sa + sb)
        if not (min(sa, sb) < s < max(sa, sb)):
            s = 0.5 * (sa + sb)
        z, jac, _, _ = cont.correct(za, t, s)
        if z is None:
            s = 0.5 * (sa + sb)
            z, jac, _, _ = cont.correct(za, t, s)
            if z is None:
                return best
        p = cont.point(z, jac, t, pa.s + s)
        g = p.tests()[name]
        best = Bifurcation(kind, p, 0, False, abs(wb - wa))
        if g == 0.0:
            best.located, best.bracket = True, 0.0
            return best
        if (g > 0) == (ga > 0):
            sa, ga, wa = s, g, p.omega
            if side == -1:
                gb *= 0.5
            side = -1
        else:
            sb, gb, wb = s, g, p.omega
            if side == 1:
                ga *= 0.5
            side = 1
        if abs(wb - wa) <= tol and abs(sb - sa) <= 10 * tol:
            best.located, best.bracket = True, abs(wb - wa)
            return best
        if abs(sb - sa) <= 1e-13:
            best.located, best.bracket = abs(wb - wa) <= 1e-8, abs(wb - wa)
            return best
    return best


def switch_period_doubling(cont, bif, lo, hi, ds, ds_min, ds_max, max_points, locate_tol,
                           opts, offsets=(1e-3, 3e-3), amplitudes=(0.02, 0.05, 0.1)):
    """Start and continue the period-2P branch at a period doubling (None if not found)."""
    p = bif.point
    mu, vec = np.linalg.eig(p.monodromy)
    v = np.real(vec[:, np.argmin(np.abs(mu + 1.0))])
    v /= np.linalg.norm(v)
    doubled = OrbitMap(cont.model, p.omega, 2 * cont.period, **opts)
    for dw in offsets:
        for sign in (1.0, -1.0):
            w = p.omega + sign * dw
            if not lo <= w <= hi:
                continue
            base = OrbitMap(cont.model, w, cont.period, **opts)
            ref = newton_orbit(base, p.state)
            for amp in amplitudes:
                doubled.set_omega(w)
                orbit = newton_orbit(doubled, p.state + amp * v)
                if not orbit.converged:
                    continue
                dist = np.linalg.norm(orbit.state - (ref.state if ref.converged else p.state))
                if dist < 1e-6 * (1.0 + np.linalg.norm(p.state)):
                    continue
                branches = continue_branch(cont.model, w, orbit.state, (lo, hi),
                                           2 * cont.period, ds, ds_min, ds_max, max_points,
                                           detect=True, locate_tol=locate_tol, **opts)
                return branches[0]
    return None
