"""
The solver object: one stepping API over the RK4, DOPRI5, time-regime and variational kernels.

:class:`GearSolver` follows scipy's solver vocabulary (``t``, ``y``, ``status``,
``message``, ``step``) and adds what a frequency sweep and a real-time node need:
``skip`` (transients without storing), ``record`` (Poincare points and statistics),
``monodromy`` (the Jacobian over whole mesh periods), and ``set_omega``/``set_model``
between calls with the mesh phase continuous.  The model's family (the gear pair of eq. 12
or any other registered in :mod:`gear_dyn_ros.engine.models`) is found from its type.

Time is dimensionless (tau = omega_n t).  Samples are taken ``samples_per_mesh`` times per
mesh period on a phase grid anchored at the Poincare phase; the state always sits on that
grid between calls, so changing W only changes how long the next steps last.

Time regime (slow and stopped mesh).  A mesh period needs about
``steps_per_natural_period / W`` RK4 steps, so the tabulated mesh-period stepping ends at
the W where that exceeds a step limit (:func:`lowest_mesh_omega`), and at W = 0 there is
no mesh period at all.  :meth:`GearSolver.step_free` integrates in time instead: fixed RK4
steps of at most 2 pi / ``steps_per_natural_period`` in tau (the step the mesh-period
tables use at small W, so the discretization is the same on both sides of the switch),
coefficients evaluated at the exact mesh phase, which advances by W tau (and stands still
at W = 0: the static gear pair with the stiffness frozen at the current phase), backlash
crossings event-located as in the mesh-period kernel.  Samples are then taken at a given
time interval.  The mesh phase leaves the sample grid there; :meth:`GearSolver.align`
integrates in time up to the next grid phase (one sample) so that mesh-period stepping can
resume with the state, phase and time continuous.
"""

from dataclasses import dataclass
import math

import numpy as np

from . import dopri, leap, rk4
from .dopri import MAX_DOPRI_STEPS
from .events import MAX_LOCATE_ITERATIONS
from .free import run_free, run_free2
from .law import (DOPRI_CAP, LOCATE_CAP, new_stats, NONFINITE, O_BRANCH, O_OUT, O_STATE, O_TAU, OK,
                  S_COUNT, S_GRAZING, S_MAX, S_MIN, S_SUM, S_SUMSQ, S_SWITCHES, S_TIME, X_BRANCH,
                  X_INDEX, X_STATE, X_TAU)
from .models import family_of
from .variational import run_jacobian
from ..core.errors import ConfigError, IntegrationError
from ..core.params import SAMPLING
from ..core.settings import IntegratorSettings

MAX_STEPS_PER_MESH = 2 ** 20
#: Macro-grid points per natural period (tables, statistics, grazing checks).
GRID_PER_NATURAL_PERIOD = 64


class NonFiniteStateError(IntegrationError, FloatingPointError):
    """The state left the finite range (also a FloatingPointError, as callers catch)."""


@dataclass
class Samples:
    """
    Samples at the mesh-sampled rate, or time-sampled (:meth:`GearSolver.step_free`).

    All dimensionless: ``tau`` time, ``dte`` lambda bar, ``dte_rate`` d lambda bar / d tau,
    ``contact`` the branch (+1 drive side, 0 separation, -1 backside), ``force`` the mesh
    force F_n / (k0 b) of eq. (5), ``omega`` the W they were computed at.  For any family:
    ``dte``/``dte_rate`` are the first two state coordinates, ``contact`` the branch label,
    ``force`` the output functional, and ``state`` (n_samples, n) the whole state.
    """

    tau: np.ndarray
    dte: np.ndarray
    dte_rate: np.ndarray
    contact: np.ndarray
    force: np.ndarray
    omega: float
    state: np.ndarray = None

    @classmethod
    def from_block(cls, block, omega, labels):
        """Wrap the kernels' (n_samples, O_STATE + n) output block."""
        state = block[:, O_STATE:].copy()
        second = state[:, 1].copy() if state.shape[1] > 1 else np.zeros(len(block))
        contact = np.asarray(labels, dtype=np.int8)[block[:, O_BRANCH].astype(np.intp)]
        return cls(block[:, O_TAU].copy(), state[:, 0].copy(), second, contact,
                   block[:, O_OUT].copy(), omega, state)

    def __len__(self):
        return self.tau.size


@dataclass
class Stats:
    """
    Statistics of lambda bar over a recorded window (time fractions exact to round-off).

    For any family: the folded coordinate's statistics, and the time fractions of the
    branches labelled +1, 0 and -1 (0.0 where a family has no such label).
    """

    dte_min: float
    dte_max: float
    dte_mean: float
    dte_rms: float
    dte_std: float
    frac_drive: float
    frac_separation: float
    frac_backside: float
    switches: int

    @classmethod
    def from_accumulator(cls, acc, labels):
        """Reduce the kernels' accumulator (branch k labelled ``labels[k]``)."""
        n = max(acc[S_COUNT], 1.0)
        mean = acc[S_SUM] / n
        ms = acc[S_SUMSQ] / n
        times = {label: acc[S_TIME + k] for k, label in enumerate(labels)}
        total = sum(acc[S_TIME:S_TIME + len(labels)])
        total = total if total > 0 else 1.0
        return cls(acc[S_MIN], acc[S_MAX], mean, math.sqrt(max(ms, 0.0)),
                   math.sqrt(max(ms - mean * mean, 0.0)), times.get(1, 0.0) / total,
                   times.get(0, 0.0) / total, times.get(-1, 0.0) / total,
                   int(acc[S_SWITCHES]))


def steps_per_mesh(omega, samples_per_mesh, steps_per_natural_period=1024,
                   min_steps_per_mesh=64):
    """
    Choose the macro-step grid and the RK4 sub-steps per macro step at ratio W.

    The macro grid (where maps are tabulated, statistics folded and samples taken) has at
    least :data:`GRID_PER_NATURAL_PERIOD` points per natural period and
    ``min_steps_per_mesh`` per mesh period, rounded up to a multiple of
    ``samples_per_mesh``; each macro step holds enough RK4 sub-steps for at least
    ``steps_per_natural_period`` RK4 steps per natural period.  Returns
    ``(n_macro, substeps)``; RK4 steps per mesh period = n_macro * substeps.
    """
    grid = max(min_steps_per_mesh, math.ceil(GRID_PER_NATURAL_PERIOD / omega))
    n_macro = max(1, math.ceil(grid / samples_per_mesh)) * samples_per_mesh
    need = max(min_steps_per_mesh, math.ceil(steps_per_natural_period / omega))
    return n_macro, max(1, math.ceil(need / n_macro))


def lowest_mesh_omega(samples_per_mesh, steps_per_natural_period=1024, min_steps_per_mesh=64,
                      limit=MAX_STEPS_PER_MESH):
    """
    Smallest W from which on every mesh period fits in ``limit`` RK4 steps.

    With g = :data:`GRID_PER_NATURAL_PERIOD`, m = ``min_steps_per_mesh``, s =
    ``samples_per_mesh`` and N = ``steps_per_natural_period``, :func:`steps_per_mesh` gives
    n_macro <= m + g / W + s and n_macro * substeps <= need + n_macro - 1 with need <=
    m + N / W + 1, so the steps per mesh period are at most 2 m + s + (N + g) / W.  That is
    <= ``limit`` for every W >= (N + g) / (limit - 2 m - s), the value returned (a
    sufficient bound, within 2 m + s steps of exact).
    """
    room = limit - 2 * min_steps_per_mesh - samples_per_mesh
    if room <= 0:
        raise ConfigError(f'limit: {limit!r} RK4 steps per mesh period leave no room for '
                          f'min_steps_per_mesh = {min_steps_per_mesh} and samples_per_mesh = '
                          f'{samples_per_mesh}; allowed: > {limit - room}')
    return (steps_per_natural_period + GRID_PER_NATURAL_PERIOD) / room


class GearSolver:
    """
    Integrator of one model family (eq. 12 by default) for one model, continuous across calls.

    Parameters
    ----------
    model : a model of a registered family (:data:`gear_dyn_ros.engine.models.FAMILIES`;
        the gear pair: :class:`gear_dyn_ros.core.model.Dimensionless`).
    omega : frequency ratio W = omega_m / omega_n (> 0).
    samples_per_mesh : samples per mesh period returned by :meth:`step`
        (:data:`gear_dyn_ros.core.params.SAMPLING`).
    method : 'rk4' (fixed step, event-exact) or 'dopri5' (adaptive reference).
    y0 : initial state; default the family's (gear pair: the static equilibrium
        (1 + T_m bar, 0), exact for constant stiffness and no transmission error).
    integrator : a validated :class:`gear_dyn_ros.core.settings.IntegratorSettings`, used
        as is; without it one is built from ``method`` and ``options``.
    options : integrator settings (steps_per_natural_period, min_steps_per_mesh, rtol,
        atol) and ``poincare_phase`` (:data:`gear_dyn_ros.core.params.SAMPLING`).

    Engine failures raise :class:`~gear_dyn_ros.core.errors.IntegrationError` naming the cap
    exceeded and where (W, tau); a non-finite state raises :class:`NonFiniteStateError`
    (an IntegrationError and a FloatingPointError).  Bad inputs raise ConfigError.
    Grazing steps finished in their last branch (:data:`~gear_dyn_ros.engine.rk4.
    MAX_SWITCHES_PER_STEP`) are counted in :attr:`grazing_fallbacks`.
    """

    def __init__(self, model, omega, samples_per_mesh=32, method='rk4', y0=None,
                 integrator=None, **options):
        phase = SAMPLING['poincare_phase'].validate(
            options.pop('poincare_phase', SAMPLING['poincare_phase'].default))
        if integrator is None:
            integrator = IntegratorSettings.from_mapping(dict(options, method=method))
        elif not isinstance(integrator, IntegratorSettings):
            raise ConfigError(f'integrator: invalid value {integrator!r}; allowed: an '
                              'IntegratorSettings')
        elif options:
            raise ConfigError(f'{sorted(options)[0]}: give the integrator settings either '
                              'as an IntegratorSettings or as options, not both')
        self.integrator = integrator
        self.settings = {**integrator.as_dict(), 'poincare_phase': phase}
        self.method = integrator.method
        self.samples_per_mesh = SAMPLING['samples_per_mesh'].validate(samples_per_mesh)
        self.phase0 = 2.0 * math.pi * phase
        self.family = family_of(model)
        self.model = model
        self.omega = None
        self._tables = None
        self._orbits = {}
        self._packs = {}
        self._h = None
        self._free_phase = None
        self.grazing_fallbacks = 0
        self.set_omega(omega)
        packed = self._pack(self.omega)
        self.n = packed.n
        self.labels = packed.labels
        self.x = np.zeros(X_STATE + self.n)
        self.reset(*(self.family.initial_state(model) if y0 is None else y0))
        self.status = 'running'
        self.message = ''

    # -- state --------------------------------------------------------------------------
    @property
    def t(self):
        """Dimensionless time tau."""
        return self.x[X_TAU]

    @property
    def y(self):
        """State (gear pair: lambda bar, lambda bar')."""
        return self.x[X_STATE:X_STATE + self.n].copy()

    @property
    def contact(self):
        """Current branch label (gear pair: +1 drive side, 0 separation, -1 backside)."""
        return self.labels[int(self.x[X_BRANCH])]

    @property
    def phase_index(self):
        """Sample index within the mesh period (0 = the Poincare phase)."""
        return int(self.x[X_INDEX])

    @property
    def phase(self):
        """Mesh phase in rad, in [phase0, phase0 + 2 pi)."""
        if self._free_phase is not None:
            return self._free_phase
        return self.phase0 + 2.0 * math.pi * self.phase_index / self.samples_per_mesh

    @property
    def on_grid(self):
        """Whether the mesh phase sits on the sample grid (False after :meth:`step_free`)."""
        return self._free_phase is None

    @property
    def sample_interval(self):
        """Dimensionless time between two samples at the current W."""
        return 2.0 * math.pi / (self.omega * self.samples_per_mesh)

    @property
    def packed(self):
        """The model's packed family at the current W (:class:`~.family.Packed`)."""
        return self._pack(self.omega)

    def reset(self, *y, tau=None, phase_index=None, phase=None):
        """
        Put the state at ``y`` (gear pair: lam, rate); branch from the indicator.

        Optionally set tau and the phase: ``phase_index`` puts the mesh phase on the sample
        grid, ``phase`` (rad) anywhere (off the grid, as after :meth:`step_free`); give at
        most one of them.
        """
        if phase_index is not None and phase is not None:
            raise ConfigError('reset: give at most one of phase_index, phase')
        if phase is not None and not math.isfinite(phase):
            raise ConfigError(f'phase: invalid value {phase!r}; allowed: a finite number')
        if len(y) != self.n:
            raise ConfigError(f'y0: invalid value {y!r}; allowed: {self.n} numbers')
        self.x[X_STATE:X_STATE + self.n] = y
        if tau is not None:
            self.x[X_TAU] = tau
        if phase_index is not None:
            self.x[X_INDEX] = int(phase_index) % self.samples_per_mesh
            self._free_phase = None
        if phase is not None:
            self._free_phase = self._wrap(phase)
        self._set_branch()

    def _set_branch(self):
        self.x[X_BRANCH] = self.packed.branch(self.y, self.phase)

    def set_omega(self, omega):
        """Change W; the mesh phase and the state stay where they are."""
        if isinstance(omega, bool) or not isinstance(omega, (int, float)) or not (
                math.isfinite(omega) and omega > 0):
            raise ConfigError(f'omega: invalid value {omega!r}; allowed: a finite number > 0')
        if omega != self.omega:
            self.omega = float(omega)
            self._tables = None
            self._h = None

    def set_model(self, model):
        """Change the model coefficients (damping, load, stiffness...) from here on."""
        family = family_of(model)
        packed = family.pack(model, self.omega)
        if packed.n != self.n or packed.labels != self.labels:
            raise ConfigError(f'model: a {type(model).__name__} has another state or '
                              'branches than the current model; allowed: a model of the '
                              'same family')
        self.family = family
        self.model = model
        self._packs = {self.omega: packed}
        self._tables = None
        self._h = None
        self._set_branch()

    def _wrap(self, phase):
        """Return ``phase`` in [phase0, phase0 + 2 pi)."""
        return self.phase0 + (float(phase) - self.phase0) % (2.0 * math.pi)

    def _pack(self, omega, allow_zero=False):
        """Return the packed family at ``omega`` (kept for the last few W)."""
        packed = self._packs.get(omega)
        if packed is None:
            packed = self.family.pack(self.model, omega, allow_zero)
            if len(self._packs) >= 8:
                self._packs.clear()
            self._packs[omega] = packed
        return packed

    # -- kernels ------------------------------------------------------------------------
    def _rk4_tables(self):
        if self._tables is None:
            n, sub = steps_per_mesh(self.omega, self.samples_per_mesh,
                                    self.integrator.steps_per_natural_period,
                                    self.integrator.min_steps_per_mesh)
            if n * sub > MAX_STEPS_PER_MESH:
                raise ConfigError(f'omega: {self.omega!r} needs {n * sub} RK4 steps per mesh '
                                  f'period (limit {MAX_STEPS_PER_MESH}); use a larger W')
            fam = self.packed.kernel_args
            self._tables = (n, sub, *rk4.build_step_maps(n, *fam), fam)
            self._orbits = {}
        return self._tables

    def _check(self, x, status, acc, omega):
        """Count grazing fallbacks; raise IntegrationError for a failed kernel run."""
        self.grazing_fallbacks += int(acc[S_GRAZING])
        what = None
        if status == LOCATE_CAP:
            what = (f'crossing search: {MAX_LOCATE_ITERATIONS} Illinois iterations did not '
                    'converge')
        elif status == DOPRI_CAP:
            what = (f'dopri5: {MAX_DOPRI_STEPS} step attempts in one sample interval (the '
                    'step size collapsed)')
        elif status != OK and status != NONFINITE:
            what = f'kernel status {status}'
        if what is not None:
            self.status = 'failed'
            self.message = f'{what} at W = {float(omega)!r}, tau = {float(x[X_TAU])!r}'
            raise IntegrationError(self.message)
        # math.isfinite per element: np.all(np.isfinite(x)) costs ~3 us, as much as a
        # short kernel run, for the few numbers of a state vector.
        if status == NONFINITE or not all(map(math.isfinite, x.tolist())):
            self.status = 'failed'
            self.message = f'state became non-finite at tau = {float(x[X_TAU])!r}'
            raise NonFiniteStateError(self.message)

    def _off_grid(self):
        if self._free_phase is not None:
            raise ConfigError(f'step: the mesh phase {self._free_phase!r} is off the sample '
                              'grid (after step_free); call align first')

    def _empty(self, omega):
        return Samples.from_block(np.empty((0, O_STATE + self.n)), float(omega), self.labels)

    def _run(self, n_samples, store, poincare, acc, record):
        """Advance n_samples sample intervals; fills the given buffers."""
        out = np.empty((n_samples if store else 0, O_STATE + self.n))
        if n_samples == 0:
            return out, 0
        self._off_grid()
        if self.method == 'rk4':
            n, sub, maps, grid, built, fam = self._rk4_tables()
            per = n // self.samples_per_mesh
            self.x[X_INDEX] *= per
            stride = per if store else 0
            try:
                _, n_p, status = rk4.run_steps(self.x, n_samples * per, maps, grid, built, sub,
                                               self.omega, *fam, self.phase0, stride, out,
                                               poincare, acc, record)
            finally:
                self.x[X_INDEX] = round(self.x[X_INDEX] / per)
        else:
            fam = self.packed.kernel_args
            h0 = self._h or self.sample_interval / 4.0
            buf = out if store else np.empty((n_samples, O_STATE + self.n))
            _, n_p, self._h, status = dopri.run_samples(
                self.x, n_samples, self.samples_per_mesh, self.phase0, self.omega, *fam,
                self.integrator.rtol, self.integrator.atol, h0, buf, poincare, acc, record)
        self._check(self.x, status, acc, self.omega)
        return out, n_p

    # -- public stepping API ------------------------------------------------------------
    def step(self, n_mesh=None, n_samples=None):
        """Advance by whole mesh periods or samples; returns the :class:`Samples`."""
        if (n_mesh is None) == (n_samples is None):
            raise ConfigError('step: give exactly one of n_mesh, n_samples')
        n = n_samples if n_samples is not None else n_mesh * self.samples_per_mesh
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ConfigError(f'step: invalid count {n!r}; allowed: an integer >= 0')
        out, _ = self._run(int(n), True, np.empty((0, self.n)), self._new_stats(), False)
        return Samples.from_block(out, self.omega, self.labels)

    def skip(self, n_mesh):
        """
        Advance ``n_mesh`` mesh periods without storing anything (transients).

        With :attr:`leap` (RK4, from the Poincare phase) the periods are taken in one
        affine step (:mod:`gear_dyn_ros.engine.leap`) as soon as it is proven that stepping
        them would not leave the branch; the result equals stepping to rounding.
        """
        n_mesh = int(n_mesh)
        if self.leap and self.method == 'rk4' and n_mesh > 1:
            n_mesh = self._leap(n_mesh)
        self._run(n_mesh * self.samples_per_mesh, False, np.empty((0, self.n)),
                  self._new_stats(), False)

    #: Whether :meth:`skip` may take whole periods in one affine step (False: the stepping
    #: road, the reference the leap is tested against).
    leap = True

    def _leap(self, n_mesh):
        """Leap over as much of ``n_mesh`` periods as proven safe; return the rest to step."""
        if self._free_phase is not None or self.phase_index != 0:
            return n_mesh
        chunk = 8
        while n_mesh > 1:
            n, sub, maps, grid, built, fam = self._rk4_tables()
            branch = int(self.x[X_BRANCH])
            orbit = self._orbits.get(branch)
            if orbit is None:
                rk4.tabulate(maps, grid, built, branch, sub, self.phase0, self.omega, *fam)
                orbit = self._orbits[branch] = leap.period_orbit(maps, grid, branch,
                                                                 self.omega, *fam)
            if leap.leap(self.x, n_mesh, orbit, self.n, n, self.omega):
                self._check(self.x, OK, self._new_stats(), self.omega)
                return 0
            # Not close enough to the orbit (yet): step, then try again.
            done = min(chunk, n_mesh)
            self._run(done * self.samples_per_mesh, False, np.empty((0, self.n)),
                      self._new_stats(), False)
            n_mesh -= done
            chunk *= 2
        return n_mesh

    def record(self, n_mesh, samples=False):
        """
        Advance ``n_mesh`` mesh periods recording Poincare points and statistics.

        Returns ``(poincare, stats, samples)``: an (n_mesh, n) array of states (gear pair:
        lambda bar, lambda bar') at the Poincare phase, a :class:`Stats`, and the
        :class:`Samples` when ``samples`` (else None).  Start on the Poincare phase for
        n_mesh points.
        """
        poincare = np.full((int(n_mesh), self.n), np.nan)
        acc = self._new_stats()
        out, n_p = self._run(int(n_mesh) * self.samples_per_mesh, samples, poincare, acc,
                             True)
        stats = Stats.from_accumulator(acc, self.labels)
        return poincare[:n_p], stats, (Samples.from_block(out, self.omega, self.labels)
                                       if samples else None)

    def monodromy(self, n_mesh=1):
        """
        Advance ``n_mesh`` mesh periods as :meth:`skip` does and return the Jacobian.

        Returns d x_end / d x_start (n x n) of the RK4 map over these periods, integrated as
        the variational equation with the same steps and event-located crossings
        (:mod:`gear_dyn_ros.engine.variational`: at a crossing the Jacobian gets the
        saltation matrix, the identity where the vector field is continuous there).  The
        state afterwards is the one :meth:`skip` would give.  From the Poincare phase and
        n_mesh = 1 this is the monodromy matrix (its eigenvalues: the Floquet multipliers
        of a periodic response).  RK4 only.
        """
        if isinstance(n_mesh, bool) or not isinstance(n_mesh, (int, np.integer)) or n_mesh < 0:
            raise ConfigError(f'monodromy: invalid count {n_mesh!r}; allowed: an integer >= 0')
        if self.method != 'rk4':
            raise ConfigError(f'monodromy: method {self.method!r}; allowed: rk4 (the '
                              'variational equation uses the RK4 step maps)')
        self._off_grid()
        jac = np.eye(self.n)
        n, sub, maps, grid, built, fam = self._rk4_tables()
        per = n // self.samples_per_mesh
        acc = self._new_stats()
        self.x[X_INDEX] *= per
        try:
            status = run_jacobian(self.x, jac, int(n_mesh) * n, maps, grid, built, sub, self.omega,
                                  *fam, self.phase0, acc)
        finally:
            self.x[X_INDEX] = round(self.x[X_INDEX] / per)
        self._check(self.x, status, acc, self.omega)
        return jac

    def _new_stats(self):
        return new_stats(len(self.labels))

    @property
    def tables_ready(self):
        """Whether the RK4 tables of the current W and model are built."""
        return self._tables is not None

    def step_direct(self, n_samples):
        """
        Advance ``n_samples`` samples on the grid like :meth:`step`, without the tables.

        The same RK4 steps as the tables of :func:`steps_per_mesh` hold (size 2 pi /
        (W n_macro substeps)), integrated with coefficients evaluated at each step by
        :func:`~gear_dyn_ros.engine.free.run_free` (the results agree with :meth:`step`
        to round-off).  Building a table costs about two mesh periods of these steps, so
        this is the cheaper way for a few samples at a W that is about to change (a speed
        ramp).  Always RK4.
        """
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or (
                n_samples < 0):
            raise ConfigError(f'step: invalid count {n_samples!r}; allowed: an integer >= 0')
        self._off_grid()
        if n_samples == 0:
            return self._empty(self.omega)
        n, sub = steps_per_mesh(self.omega, self.samples_per_mesh,
                                self.integrator.steps_per_natural_period,
                                self.integrator.min_steps_per_mesh)
        per = n * sub // self.samples_per_mesh
        h = 2.0 * math.pi / (self.omega * n * sub)
        index = self.phase_index
        samples, _ = self._run_free(int(n_samples), per, h, self.omega)
        self.x[X_INDEX] = (index + int(n_samples)) % self.samples_per_mesh
        return samples

    # -- time regime --------------------------------------------------------------------
    def free_step(self, interval, omega):
        """
        RK4 steps per sample and their size for samples ``interval`` apart at ratio ``omega``.

        The step is at most 2 pi / max(steps_per_natural_period, min_steps_per_mesh W): at
        least ``steps_per_natural_period`` steps per natural period and
        ``min_steps_per_mesh`` per mesh period, as in :func:`steps_per_mesh`.  Returns
        ``(n_steps, h)`` with n_steps * h = interval.
        """
        per = max(self.integrator.steps_per_natural_period,
                  self.integrator.min_steps_per_mesh * omega)
        n = max(1, math.ceil(interval * per / (2.0 * math.pi) * (1.0 - 1e-12)))
        return n, interval / n

    def _check_free(self, omega, interval=1.0):
        for name, v in (('omega', omega), ('interval', interval)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v >= 0):
                raise ConfigError(f'{name}: invalid value {v!r}; allowed: a finite number >= 0')

    def _run_free(self, n_samples, n_steps, h, omega):
        """Run :func:`~gear_dyn_ros.engine.free.run_free` from the current phase."""
        out = np.empty((n_samples, O_STATE + self.n))
        fam = self._pack(omega, allow_zero=True).kernel_args
        x = self.x.copy()
        acc = self._new_stats()
        kern = run_free2 if self.n == 2 else run_free
        phase, status = kern(x, float(self.phase), self.phase0, n_samples, n_steps, h,
                             float(omega), *fam, out, acc)
        self._check(x, status, acc, omega)
        self.x[:] = x
        return Samples.from_block(out, float(omega), self.labels), phase

    def step_free(self, n_samples, interval, omega):
        """
        Advance ``n_samples`` samples ``interval`` apart in tau, in time (see module doc).

        ``omega`` (W >= 0, 0 allowed) is the mesh-phase speed dphi/dtau during these
        samples; :attr:`omega` (the W of mesh-period stepping) is left as it is.  Afterwards
        the phase is generally off the sample grid (:attr:`on_grid` False).  Returns the
        :class:`Samples` (``omega`` set to the W used).
        """
        self._check_free(omega, interval)
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or (
                n_samples < 0):
            raise ConfigError(f'step: invalid count {n_samples!r}; allowed: an integer >= 0')
        if n_samples == 0 or interval == 0:
            return self._empty(omega)
        n_steps, h = self.free_step(interval, omega)
        samples, phase = self._run_free(int(n_samples), n_steps, h, omega)
        self._free_phase = phase
        return samples

    def time_to_grid(self, omega):
        """Dimensionless time until the mesh phase reaches the next grid phase at ``omega``."""
        if self._free_phase is None:
            return 0.0
        if not omega > 0:
            return math.inf
        return self._next_grid(omega)[1]

    def align(self, omega):
        """
        Put the mesh phase back on the sample grid by integrating in time at ``omega`` > 0.

        Integrates until the phase reaches the next grid phase (at most one sample interval
        at ``omega``) and returns that one sample (none when already on the grid); the
        state is then on the grid at that phase index, ready for mesh-period stepping.
        """
        self._check_free(omega)
        if self._free_phase is None:
            return self._empty(omega)
        if not omega > 0:
            raise ConfigError('omega: invalid value 0.0; allowed: > 0 (a stopped mesh never '
                              'reaches the grid)')
        k, duration = self._next_grid(omega)
        if duration == 0.0:
            samples = self._empty(omega)
        else:
            n_steps, h = self.free_step(duration, omega)
            samples, _ = self._run_free(1, n_steps, h, omega)
        self.x[X_INDEX] = k % self.samples_per_mesh
        self._free_phase = None
        return samples

    def _next_grid(self, omega):
        """
        Index of the next grid phase and the time to it at ``omega`` > 0.

        A phase within 1e-9 of a grid interval from a grid point counts as on it (time 0):
        the kernel's phase carries round-off of that order relative to the grid.
        """
        width = 2.0 * math.pi / self.samples_per_mesh
        offset = (self._free_phase - self.phase0) / width
        nearest = round(offset)
        if abs(offset - nearest) <= 1e-9:
            return int(nearest), 0.0
        k = math.floor(offset) + 1
        return k, (k - offset) * width / omega
