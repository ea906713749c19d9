"""
Continue a sweep's branch at one frequency, from the states the sweep stored.

A sweep with continuation reaches coexisting branches that a run from the static
equilibrium does not (sweeping the NASA pair down reaches its period-2 branch, the paper's
Case II at W = 1.684).  So the sweep stores, per frequency, where the integration stood at
the end of the recorded window (:attr:`~gear_dyn_ros.analysis.builder.SweepResult.
end_state`, ``<direction>_end_state`` in ``result.npz``); that is also where the next
frequency's transient began.

:func:`start_state` picks the grid frequency nearest the W asked, in the direction asked,
and returns the state the sweep had when it *arrived* there: the end state of the frequency
before it in sweep order (the first frequency of a sweep began, like a plain ``gear-dyn
simulate``, from the static equilibrium).  A W farther than half a grid step from every
frequency the direction reached is refused.  :func:`start_solver` puts a new solver exactly
there (state, mesh phase, contact branch and time), so that ``transient`` + ``record`` mesh
periods at the grid W with the sweep's own settings repeat the sweep's window bit for bit;
at a W between grid points it is the sweep's own continuation step, from the grid point
before, to that W.
"""

from dataclasses import dataclass
import math

import numpy as np

from .builder import END_STATE_COLUMNS
from ..core.config import apply_overrides, validate_config
from ..core.errors import ConfigError
from ..core.model import dimensionless_model
from ..core.settings import DIRECTIONS, split_settings
from ..engine.law import X_BRANCH
from ..engine.solver import GearSolver


def end_state(solver):
    """Return the solver's state as a row of :data:`END_STATE_COLUMNS`."""
    lam, rate = solver.y[:2]
    return np.array([lam, rate, solver.phase_index, solver.contact, solver.t], dtype=float)


def restore(solver, state):
    """
    Put ``solver`` exactly at ``state`` (a row of :data:`END_STATE_COLUMNS`).

    The branch is set as stored, not recomputed from the state: at a contact boundary the
    kernels' branch depends on the side the trajectory came from.
    """
    lam, rate, index, contact, tau = (float(v) for v in state)
    labels = [int(k) for k in solver.labels]
    if solver.n != 2 or not all(math.isfinite(v) for v in (lam, rate, index, tau)) or (
            contact not in labels or not index.is_integer()):
        raise ConfigError(f'start state {list(state)!r}: not a state of this model; allowed: '
                          f'finite (lam, rate, phase index, contact in {labels}, tau)')
    solver.reset(lam, rate, tau=tau, phase_index=int(index))
    solver.x[X_BRANCH] = labels.index(int(contact))


@dataclass
class StartState:
    """
    Where ``gear-dyn simulate --from`` starts: a sweep's state arriving at a grid W.

    ``omega`` is the grid frequency nearest the W asked (``asked``); ``previous`` the
    frequency before it in sweep order whose end state ``state`` is (None with ``state``
    None: the sweep's first frequency, which began from the static equilibrium).
    ``settings`` are the sweep's (integrator, sampling, window) objects; ``meta`` its
    result.json.
    """

    source: str
    direction: str
    asked: float
    omega: float
    previous: float
    state: np.ndarray
    settings: tuple
    meta: dict

    def describe(self):
        """Return one line saying what the run starts from."""
        where = (f'the static equilibrium, as the {self.direction} sweep did at its first '
                 'frequency' if self.state is None else
                 f"the {self.direction} sweep's state at the end of W = {self.previous:.6g}")
        off = '' if self.asked == self.omega else (
            f"; W = {self.asked:.6g} is not on the grid: the sweep's continuation step "
            'from there to it')
        return (f'start: {self.source}, {self.direction} sweep arriving at grid W = '
                f'{self.omega:.6g}, from {where}{off}')

    def as_dict(self):
        """Return the JSON-able record stored with the run (``start`` in simulation.json)."""
        return {'result': self.source, 'direction': self.direction, 'asked_omega': self.asked,
                'grid_omega': self.omega, 'state_of_omega': self.previous,
                'state': None if self.state is None else dict(zip(
                    END_STATE_COLUMNS, self.state.tolist())),
                'from': 'static equilibrium' if self.state is None else 'sweep end state'}


def result_settings(meta, source='result.json'):
    """Return the (integrator, sampling, window) settings a result was computed with."""
    solver = meta.get('solver')
    if not isinstance(solver, dict):
        raise ConfigError(f'{source}: no solver settings (not written by gear-dyn sweep)')
    values = dict(solver)
    if 'samples_per_mesh' in meta:
        values['samples_per_mesh'] = meta['samples_per_mesh']
    return split_settings(values)


def result_model(meta, overrides=(), flank=None, source='result.json'):
    """
    Return ``(cfg, model, scales)`` of the configuration stored in a result.

    ``overrides`` as for ``--set``; ``flank`` None: the result's.
    """
    cfg = meta.get('config')
    if not isinstance(cfg, dict) or not cfg:
        raise ConfigError(f'{source}: no model configuration stored; give the gear-pair '
                          'file')
    cfg = validate_config(apply_overrides(cfg, overrides), source=f'{source} config')
    model, scales = dimensionless_model(cfg, flank or meta.get('flank'))
    return cfg, model, scales


def grid_step(meta, omega):
    """Return the spacing of a result's frequency grid (None for a single frequency)."""
    grid = meta.get('omega')
    if isinstance(grid, list) and len(grid) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in grid) and (
            math.isfinite(grid[2]) and grid[2] > 0):
        return float(grid[2])
    steps = np.abs(np.diff(np.asarray(omega, dtype=float)))
    steps = steps[steps > 0]
    return float(np.median(steps)) if steps.size else None


def start_state(result, direction, omega):
    """
    Return the :class:`StartState` of ``direction``'s sweep arriving at the grid W nearest.

    ``result`` is a result path (``result.json``, ``result.npz`` or their folder) or the
    ``(results, meta)`` of :func:`~gear_dyn_ros.analysis.results.load_result`.  Raises
    ConfigError when the result has no such direction, no end states (written before they
    were stored, or a bag analysis), or no frequency within half a grid step of ``omega``.
    """
    from .results import load_result

    source = str(result) if not isinstance(result, tuple) else 'the result'
    results, meta = load_result(result) if not isinstance(result, tuple) else result
    if direction not in DIRECTIONS:
        raise ConfigError(f'--direction: invalid value {direction!r}; allowed: '
                          + ', '.join(DIRECTIONS))
    if isinstance(omega, bool) or not isinstance(omega, (int, float)) or not (
            math.isfinite(omega) and omega > 0):
        raise ConfigError(f'--at: invalid value {omega!r}; allowed: a finite number > 0')
    if direction not in results:
        raise ConfigError(f'{source}: no {direction} sweep (it has '
                          f'{", ".join(results) or "none"})')
    r = results[direction]
    if r.end_state is None:
        raise ConfigError(f'{source}: result.npz has no {direction}_end_state array (the '
                          'states at the end of each frequency): it was written before '
                          'they were stored, or by gear-dyn analyze; run the sweep again')
    if r.omega.size == 0:
        raise ConfigError(f'{source}: the {direction} sweep has no frequency ({r.message})')
    i = int(np.argmin(np.abs(r.omega - omega)))
    step = grid_step(meta, r.omega)
    gap = abs(float(r.omega[i]) - omega)
    half = (step or 0.0) / 2.0 * (1 + 1e-9) + 1e-12 * omega
    if gap > half:
        lo, hi = float(r.omega.min()), float(r.omega.max())
        stopped = f' ({r.message})' if r.status != 'complete' else ''
        raise ConfigError(f'--at {omega:.6g}: the {direction} sweep of {source} reached W '
                          f'{lo:.6g} .. {hi:.6g} on a grid of step {step or 0:.6g}{stopped}; '
                          f'the nearest, {r.omega[i]:.6g}, is more than half a step away')
    settings = result_settings(meta, source)
    previous = float(r.omega[i - 1]) if i > 0 else None
    state = r.end_state[i - 1].copy() if i > 0 else None
    return StartState(source, direction, float(omega), float(r.omega[i]), previous, state,
                      settings, meta)


def start_solver(model, omega, settings, start=None):
    """
    Return a :class:`~gear_dyn_ros.engine.GearSolver` at ``omega`` ready for a transient.

    ``settings`` are the (integrator, sampling, window) objects; ``start`` a
    :class:`StartState` (its state restored exactly) or None (the static equilibrium).
    """
    integrator, sampling, _ = settings
    solver = GearSolver(model, float(omega), sampling.samples_per_mesh, integrator=integrator,
                        poincare_phase=sampling.poincare_phase)
    if start is not None and start.state is not None:
        restore(solver, start.state)
    return solver


def same_model(meta, model):
    """Whether ``model`` is the dimensionless model stored in a result's metadata."""
    from .results import plain_json
    return plain_json(model.as_dict()) == meta.get('model')
