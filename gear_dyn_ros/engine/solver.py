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
"""

from dataclasses import dataclass
import math

import numpy as np

from . import dopri, rk4
from .law import (branch_of, new_stats, O_BRANCH, O_FORCE, O_LAM, O_RATE, O_SIZE, O_TAU,
                  S_COUNT, S_MAX, S_MIN, S_SUM, S_SUMSQ, S_SWITCHES, S_T_BACKSIDE,
                  S_T_DRIVE, S_T_SEPARATION, X_BRANCH, X_INDEX, X_LAM, X_RATE, X_SIZE, X_TAU)
from ..params import ConfigError, SOLVER

MAX_STEPS_PER_MESH = 2 ** 20
#: Macro-grid points per natural period (tables, statistics, grazing checks).
GRID_PER_NATURAL_PERIOD = 64


@dataclass
class Samples:
    """
    Samples at the mesh-sampled rate (all dimensionless).

    ``tau`` time, ``dte`` lambda bar, ``dte_rate`` d lambda bar / d tau, ``contact`` the
    branch (+1 drive side, 0 separation, -1 backside), ``force`` the mesh force
    F_n / (k0 b) of eq. (5), ``omega`` the W they were computed at.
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


class GearSolver:
    """
    Integrator of eq. (12) for one model, continuous across calls.

    Parameters
    ----------
    model : :class:`gear_dyn_ros.model.Dimensionless`.
    omega : frequency ratio W = omega_m / omega_n (> 0).
    samples_per_mesh : samples per mesh period returned by :meth:`step` / :meth:`advance`.
    method : 'rk4' (fixed step, event-exact) or 'dopri5' (adaptive reference).
    y0 : initial (lambda bar, lambda bar'); default the static equilibrium
        (1 + T_m bar, 0), exact for constant stiffness and no transmission error.
    options : remaining solver settings of :data:`gear_dyn_ros.params.SOLVER`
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
        return self.phase0 + 2.0 * math.pi * self.phase_index / self.samples_per_mesh

    @property
    def sample_interval(self):
        """Dimensionless time between two samples at the current W."""
        return 2.0 * math.pi / (self.omega * self.samples_per_mesh)

    def reset(self, lam, rate, tau=None, phase_index=None):
        """Put the state at (lam, rate); branch from eq. (13); optionally set tau/phase."""
        self.x[X_LAM] = lam
        self.x[X_RATE] = rate
        if tau is not None:
            self.x[X_TAU] = tau
        if phase_index is not None:
            self.x[X_INDEX] = int(phase_index) % self.samples_per_mesh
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
