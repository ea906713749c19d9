"""
The solver object: one stepping API over the RK4 and DOPRI5 kernels.

:class:`GearSolver` follows scipy's solver vocabulary (``t``, ``y``, ``status``,
``message``, ``step``) and adds what a frequency sweep and a real-time node need:
``skip`` (transients without storing), ``record`` (Poincare points and statistics),
``advance`` (a duration, returning whole samples and carrying the remainder), and
``set_omega``/``set_model`` between calls with the mesh phase continuous.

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

from . import dopri, rk4
from .jit import kernel
from .law import (_branch_coeffs, branch_of, new_stats, O_BRANCH, O_FORCE, O_LAM, O_RATE,
                  O_SIZE, O_TAU, P_BACK_MEAN, P_LOAD, P_W, S_COUNT, S_MAX, S_MIN, S_SIZE,
                  S_SUM, S_SUMSQ, S_SWITCHES, S_T_BACKSIDE, S_T_DRIVE, S_T_SEPARATION,
                  X_BRANCH, X_INDEX, X_LAM, X_RATE, X_SIZE, X_TAU)
from .rk4 import _crossing_step
from .steps import rk4_core
from ..core.errors import ConfigError
from ..core.params import SOLVER

MAX_STEPS_PER_MESH = 2 ** 20
#: Macro-grid points per natural period (tables, statistics, grazing checks).
GRID_PER_NATURAL_PERIOD = 64


@dataclass
class Samples:
    """
    Samples at the mesh-sampled rate, or time-sampled (:meth:`GearSolver.step_free`).

    All dimensionless: ``tau`` time, ``dte`` lambda bar, ``dte_rate`` d lambda bar / d tau,
    ``contact`` the branch (+1 drive side, 0 separation, -1 backside), ``force`` the mesh
    force F_n / (k0 b) of eq. (5), ``omega`` the W they were computed at.
    """

    tau: np.ndarray
    dte: np.ndarray
    dte_rate: np.ndarray
    contact: np.ndarray
    force: np.ndarray
    omega: float

    @classmethod
    def from_block(cls, block, omega):
        """Wrap the kernels' (n, O_SIZE) output block."""
        return cls(block[:, O_TAU].copy(), block[:, O_LAM].copy(), block[:, O_RATE].copy(),
                   block[:, O_BRANCH].astype(np.int8), block[:, O_FORCE].copy(), omega)

    def __len__(self):
        return self.tau.size


@dataclass
class Stats:
    """Statistics of lambda bar over a recorded window (time fractions exact to round-off)."""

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
    def from_accumulator(cls, acc):
        """Reduce the kernels' accumulator."""
        n = max(acc[S_COUNT], 1.0)
        mean = acc[S_SUM] / n
        ms = acc[S_SUMSQ] / n
        total = acc[S_T_DRIVE] + acc[S_T_SEPARATION] + acc[S_T_BACKSIDE]
        total = total if total > 0 else 1.0
        return cls(acc[S_MIN], acc[S_MAX], mean, math.sqrt(max(ms, 0.0)),
                   math.sqrt(max(ms - mean * mean, 0.0)), acc[S_T_DRIVE] / total,
                   acc[S_T_SEPARATION] / total, acc[S_T_BACKSIDE] / total,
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


@kernel
def _harmonics_at(phase, cj, sj):
    """Fill cj, sj with cos(j phase), sin(j phase), j = 1 ... n (exact trigonometry)."""
    for j in range(cj.size):
        cj[j] = np.cos((j + 1.0) * phase)
        sj[j] = np.sin((j + 1.0) * phase)


@kernel
def _rotate(cj, sj, rc, rs):
    """Advance every harmonic by its rotation (rc, rs) = (cos j delta, sin j delta)."""
    for j in range(cj.size):
        c = cj[j]
        s = sj[j]
        cj[j] = c * rc[j] - s * rs[j]
        sj[j] = s * rc[j] + c * rs[j]


@kernel
def _coefficients(cj, sj, p, harm):
    """K_drive, K_back, e and de/dtau from the harmonics' cos/sin (as law.mesh_state)."""
    kd = 0.0
    kb = 0.0
    te = 0.0
    dte = 0.0
    for j in range(cj.size):
        c = cj[j]
        s = sj[j]
        kd += harm[0, j] * c + harm[1, j] * s
        kb += harm[2, j] * c + harm[3, j] * s
        te += harm[4, j] * c + harm[5, j] * s
        dte += (j + 1.0) * (harm[5, j] * c - harm[4, j] * s)
    return 1.0 + kd, p[P_BACK_MEAN] + kb, te, p[P_W] * dte


@kernel
def run_free(x, phase, phase0, n_samples, n_steps, h, p, harm, out):
    """
    Advance ``x`` by ``n_samples`` samples of ``n_steps`` RK4 steps of size ``h`` each.

    The mesh phase starts at ``phase`` and advances by W h per step (W = p[P_W] >= 0; at 0
    the coefficients stay those of ``phase``); it is kept in [phase0, phase0 + 2 pi).  The
    coefficients at the half steps come from rotating every harmonic by j W h / 2 (exact
    trigonometry again at every sample, so round-off cannot accumulate beyond one sample).
    A step that ends in another branch is split at its boundary crossings as in
    :func:`gear_dyn_ros.engine.rk4.run_steps`.  Samples ``[tau, lam, lam', s, F]`` go to
    ``out``.  Returns the mesh phase at the end.
    """
    w = p[P_W]
    load = p[P_LOAD]
    two_pi = 2.0 * np.pi
    acc = np.zeros(S_SIZE)
    n_harm = harm.shape[1]
    cj = np.empty(n_harm)
    sj = np.empty(n_harm)
    rc = np.empty(n_harm)
    rs = np.empty(n_harm)
    for j in range(n_harm):
        rc[j] = np.cos((j + 1.0) * 0.5 * w * h)
        rs[j] = np.sin((j + 1.0) * 0.5 * w * h)
    lam = x[X_LAM]
    rate = x[X_RATE]
    s = int(x[X_BRANCH])
    tau0 = x[X_TAU]
    for i in range(n_samples):
        _harmonics_at(phase, cj, sj)
        kd0, kb0, e0, de0 = _coefficients(cj, sj, p, harm)
        kd1, kb1, e1, de1 = kd0, kb0, e0, de0
        kd2, kb2, e2, de2 = kd0, kb0, e0, de0
        for j in range(n_steps):
            if w != 0.0:
                _rotate(cj, sj, rc, rs)
                kd1, kb1, e1, de1 = _coefficients(cj, sj, p, harm)
                _rotate(cj, sj, rc, rs)
                kd2, kb2, e2, de2 = _coefficients(cj, sj, p, harm)
            k0, damping = _branch_coeffs(s, kd0, kb0, p)
            k1, _ = _branch_coeffs(s, kd1, kb1, p)
            k2, _ = _branch_coeffs(s, kd2, kb2, p)
            nl, nr = rk4_core(lam, rate, h, s, load, damping, k0, e0, de0, k1, e1, de1,
                              k2, e2, de2)
            s_end = branch_of(nl - e2)
            if s_end != s:
                nl, nr, s_end = _crossing_step(lam, rate, nl, nr, phase + w * h * j, h, s,
                                               s_end, e0, de0, e2, de2, p, harm, acc, False)
            lam = nl
            rate = nr
            s = s_end
            kd0, kb0, e0, de0 = kd2, kb2, e2, de2
        phase += w * h * n_steps
        if phase >= phase0 + two_pi:
            phase = phase0 + (phase - phase0) % two_pi
        stiff, damping = _branch_coeffs(s, kd0, kb0, p)
        o = out[i]
        o[O_TAU] = tau0 + (i + 1) * n_steps * h
        o[O_LAM] = lam
        o[O_RATE] = rate
        o[O_BRANCH] = s
        o[O_FORCE] = stiff * abs(s) * (lam - e0 - s) + damping * (rate - de0)
    x[X_TAU] = tau0 + n_samples * n_steps * h
    x[X_LAM] = lam
    x[X_RATE] = rate
    x[X_BRANCH] = s
    return phase


class GearSolver:
    """
    Integrator of eq. (12) for one model, continuous across calls.

    Parameters
    ----------
    model : :class:`gear_dyn_ros.core.model.Dimensionless`.
    omega : frequency ratio W = omega_m / omega_n (> 0).
    samples_per_mesh : samples per mesh period returned by :meth:`step` / :meth:`advance`.
    method : 'rk4' (fixed step, event-exact) or 'dopri5' (adaptive reference).
    y0 : initial (lambda bar, lambda bar'); default the static equilibrium
        (1 + T_m bar, 0), exact for constant stiffness and no transmission error.
    options : remaining solver settings of :data:`gear_dyn_ros.core.params.SOLVER`
        (steps_per_natural_period, min_steps_per_mesh, rtol, atol, poincare_phase).
    """

    def __init__(self, model, omega, samples_per_mesh=32, method='rk4', y0=None, **options):
        settings = {k: s.default for k, s in SOLVER.items()}
        for key, value in options.items():
            if key not in SOLVER:
                raise ConfigError(f'{key}: unknown solver setting; allowed: '
                                  + ', '.join(SOLVER))
            settings[key] = SOLVER[key].validate(value)
        settings['method'] = SOLVER['method'].validate(method)
        if isinstance(samples_per_mesh, bool) or not isinstance(samples_per_mesh, int) or not (
                1 <= samples_per_mesh <= 4096):
            raise ConfigError(f'samples_per_mesh: invalid value {samples_per_mesh!r}; '
                              'allowed: an integer in [1, 4096]')
        self.settings = settings
        self.method = settings['method']
        self.samples_per_mesh = samples_per_mesh
        self.phase0 = 2.0 * math.pi * settings['poincare_phase']
        self.model = model
        self.omega = None
        self._tables = None
        self._h = None
        self._credit = 0.0
        self._free_phase = None
        self.x = np.zeros(X_SIZE)
        self.set_omega(omega)
        lam0, rate0 = (model.static_dte(), 0.0) if y0 is None else y0
        self.reset(lam0, rate0)
        self.status = 'running'
        self.message = ''

    # -- state --------------------------------------------------------------------------
    @property
    def t(self):
        """Dimensionless time tau."""
        return self.x[X_TAU]

    @property
    def y(self):
        """State (lambda bar, lambda bar')."""
        return self.x[X_LAM:X_RATE + 1].copy()

    @property
    def contact(self):
        """Current branch: +1 drive side, 0 separation, -1 backside."""
        return int(self.x[X_BRANCH])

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

    def reset(self, lam, rate, tau=None, phase_index=None, phase=None):
        """
        Put the state at (lam, rate); branch from eq. (13); optionally set tau/phase.

        ``phase_index`` puts the mesh phase on the sample grid, ``phase`` (rad) anywhere
        (off the grid, as after :meth:`step_free`); give at most one of them.
        """
        if phase_index is not None and phase is not None:
            raise ConfigError('reset: give at most one of phase_index, phase')
        if phase is not None and not math.isfinite(phase):
            raise ConfigError(f'phase: invalid value {phase!r}; allowed: a finite number')
        self.x[X_LAM] = lam
        self.x[X_RATE] = rate
        if tau is not None:
            self.x[X_TAU] = tau
        if phase_index is not None:
            self.x[X_INDEX] = int(phase_index) % self.samples_per_mesh
            self._free_phase = None
        if phase is not None:
            self._free_phase = self._wrap(phase)
        te = float(self.model.transmission_error(self.phase))
        self.x[X_BRANCH] = branch_of(lam - te)
        self._credit = 0.0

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
        self.model = model
        self._tables = None
        self._h = None
        te = float(model.transmission_error(self.phase))
        self.x[X_BRANCH] = branch_of(self.x[X_LAM] - te)

    def _wrap(self, phase):
        """Return ``phase`` in [phase0, phase0 + 2 pi)."""
        return self.phase0 + (float(phase) - self.phase0) % (2.0 * math.pi)

    # -- kernels ------------------------------------------------------------------------
    def _rk4_tables(self):
        if self._tables is None:
            n, sub = steps_per_mesh(self.omega, self.samples_per_mesh,
                                    self.settings['steps_per_natural_period'],
                                    self.settings['min_steps_per_mesh'])
            if n * sub > MAX_STEPS_PER_MESH:
                raise ConfigError(f'omega: {self.omega!r} needs {n * sub} RK4 steps per mesh '
                                  f'period (limit {MAX_STEPS_PER_MESH}); use a larger W')
            p = self.model.kernel_params(self.omega)
            harm = self.model.harmonics()
            maps, grid = rk4.build_step_maps(n, sub, self.phase0, p, harm)
            self._tables = (n, sub, maps, grid, p, harm)
        return self._tables

    def _run(self, n_samples, store, poincare, acc, record):
        """Advance n_samples sample intervals; fills the given buffers."""
        out = np.empty((n_samples if store else 0, O_SIZE))
        if n_samples == 0:
            return out, 0
        if self._free_phase is not None:
            raise ConfigError(f'step: the mesh phase {self._free_phase!r} is off the sample '
                              'grid (after step_free); call align first')
        if self.method == 'rk4':
            n, sub, maps, grid, p, harm = self._rk4_tables()
            per = n // self.samples_per_mesh
            self.x[X_INDEX] *= per
            stride = per if store else 0
            try:
                _, n_p = rk4.run_steps(self.x, n_samples * per, maps, grid, sub, p, harm,
                                       self.phase0, stride, out, poincare, acc, record)
            finally:
                self.x[X_INDEX] = round(self.x[X_INDEX] / per)
        else:
            p = self.model.kernel_params(self.omega)
            harm = self.model.harmonics()
            h0 = self._h or self.sample_interval / 4.0
            buf = out if store else np.empty((n_samples, O_SIZE))
            _, n_p, self._h = dopri.run_samples(
                self.x, n_samples, self.samples_per_mesh, self.phase0, p, harm,
                self.settings['rtol'], self.settings['atol'], h0, buf, poincare, acc, record)
        if not np.all(np.isfinite(self.x)):
            self.status = 'failed'
            self.message = f'state became non-finite at tau = {self.x[X_TAU]!r}'
            raise FloatingPointError(self.message)
        return out, n_p

    # -- public stepping API ------------------------------------------------------------
    def step(self, n_mesh=None, n_samples=None):
        """Advance by whole mesh periods or samples; returns the :class:`Samples`."""
        if (n_mesh is None) == (n_samples is None):
            raise ConfigError('step: give exactly one of n_mesh, n_samples')
        n = n_samples if n_samples is not None else n_mesh * self.samples_per_mesh
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ConfigError(f'step: invalid count {n!r}; allowed: an integer >= 0')
        out, _ = self._run(int(n), True, np.empty((0, 2)), new_stats(), False)
        return Samples.from_block(out, self.omega)

    def skip(self, n_mesh):
        """Advance ``n_mesh`` mesh periods without storing anything (transients)."""
        self._run(int(n_mesh) * self.samples_per_mesh, False, np.empty((0, 2)), new_stats(),
                  False)

    def record(self, n_mesh, samples=False):
        """
        Advance ``n_mesh`` mesh periods recording Poincare points and statistics.

        Returns ``(poincare, stats, samples)``: an (n_mesh, 2) array of (lambda bar,
        lambda bar') at the Poincare phase, a :class:`Stats`, and the :class:`Samples`
        when ``samples`` (else None).  Start on the Poincare phase for n_mesh points.
        """
        poincare = np.full((int(n_mesh), 2), np.nan)
        acc = new_stats()
        out, n_p = self._run(int(n_mesh) * self.samples_per_mesh, samples, poincare, acc,
                             True)
        stats = Stats.from_accumulator(acc)
        return poincare[:n_p], stats, (Samples.from_block(out, self.omega) if samples
                                       else None)

    @property
    def tables_ready(self):
        """Whether the RK4 tables of the current W and model are built."""
        return self._tables is not None

    def step_direct(self, n_samples):
        """
        Advance ``n_samples`` samples on the grid like :meth:`step`, without the tables.

        The same RK4 steps as the tables of :func:`steps_per_mesh` hold (size 2 pi /
        (W n_macro substeps)), integrated with coefficients evaluated at each step by
        :func:`run_free` (the results agree with :meth:`step` to round-off).  Building a
        table costs about two mesh periods of these steps, so this is the cheaper way for
        a few samples at a W that is about to change (a speed ramp).  Always RK4.
        """
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or (
                n_samples < 0):
            raise ConfigError(f'step: invalid count {n_samples!r}; allowed: an integer >= 0')
        if self._free_phase is not None:
            raise ConfigError(f'step: the mesh phase {self._free_phase!r} is off the sample '
                              'grid (after step_free); call align first')
        if n_samples == 0:
            return Samples.from_block(np.empty((0, O_SIZE)), self.omega)
        n, sub = steps_per_mesh(self.omega, self.samples_per_mesh,
                                self.settings['steps_per_natural_period'],
                                self.settings['min_steps_per_mesh'])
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
        per = max(self.settings['steps_per_natural_period'],
                  self.settings['min_steps_per_mesh'] * omega)
        n = max(1, math.ceil(interval * per / (2.0 * math.pi) * (1.0 - 1e-12)))
        return n, interval / n

    def _check_free(self, omega, interval=1.0):
        for name, v in (('omega', omega), ('interval', interval)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v >= 0):
                raise ConfigError(f'{name}: invalid value {v!r}; allowed: a finite number >= 0')

    def _run_free(self, n_samples, n_steps, h, omega):
        """Run :func:`run_free` from the current phase; returns the samples."""
        out = np.empty((n_samples, O_SIZE))
        p = self.model.kernel_params(omega, allow_zero=True)
        harm = self.model.harmonics()
        x = self.x.copy()
        phase = run_free(x, float(self.phase), self.phase0, n_samples, n_steps, h, p, harm,
                         out)
        if not np.all(np.isfinite(x)):
            self.status = 'failed'
            self.message = f'state became non-finite at tau = {x[X_TAU]!r}'
            raise FloatingPointError(self.message)
        self.x[:] = x
        return Samples.from_block(out, float(omega)), phase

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
            return Samples.from_block(np.empty((0, O_SIZE)), float(omega))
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
            return Samples.from_block(np.empty((0, O_SIZE)), float(omega))
        if not omega > 0:
            raise ConfigError('omega: invalid value 0.0; allowed: > 0 (a stopped mesh never '
                              'reaches the grid)')
        k, duration = self._next_grid(omega)
        if duration == 0.0:
            samples = Samples.from_block(np.empty((0, O_SIZE)), float(omega))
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

    def advance(self, duration):
        """
        Advance by a dimensionless duration; returns the whole samples that fit.

        The fraction of a sample interval left over is carried to the next call, so
        successive calls tile time with no gap and no overlap.
        """
        if not (math.isfinite(duration) and duration >= 0):
            raise ConfigError(f'duration: invalid value {duration!r}; allowed: >= 0')
        self._credit += duration
        n = int(math.floor(self._credit / self.sample_interval + 1e-9))
        self._credit = max(0.0, self._credit - n * self.sample_interval)
        return self.step(n_samples=n)
