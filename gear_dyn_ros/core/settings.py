"""
The settings contract: integrator, sampling and sweep-window settings as validated objects.

Each object is built once from user input (CLI options, a result file, node parameters) and
validated against its row of the one parameter table (:mod:`gear_dyn_ros.core.params`);
everything downstream (sweeps, :class:`~gear_dyn_ros.engine.GearSolver`, the node, the
commander) takes the object and does not validate again.  An unknown key or a bad value
raises :class:`~gear_dyn_ros.core.errors.ConfigError` naming the key, the value and what is
allowed.

>>> IntegratorSettings(method='dopri5', rtol=1e-9).rtol
1e-09
>>> integ, sampling, window = split_settings({'transient': 50, 'method': 'rk4'})
>>> window.transient, sampling.samples_per_mesh
(50, 32)
"""

from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from .errors import ConfigError
from .params import INTEGRATOR, SAMPLING, WINDOW

#: Sweep directions, in the order sweeps run them.
DIRECTIONS = ('up', 'down')


def _default(table, name):
    return field(default=table[name].default)


class _Validated:
    """Validation on construction against ``TABLE``; frozen, comparable, ``as_dict``."""

    TABLE = {}
    KIND = ''

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, self.TABLE[f.name].validate(getattr(self, f.name)))

    @classmethod
    def from_mapping(cls, values=None):
        """Build the settings from a mapping of keys to values; refuse unknown keys."""
        values = dict(values or {})
        unknown = sorted(set(values) - set(cls.TABLE))
        if unknown:
            raise ConfigError(f'{unknown[0]}: unknown {cls.KIND} setting; allowed: '
                              + ', '.join(cls.TABLE))
        return cls(**values)

    def replace(self, **changes):
        """Return a copy with ``changes`` applied and validated."""
        unknown = sorted(set(changes) - set(self.TABLE))
        if unknown:
            raise ConfigError(f'{unknown[0]}: unknown {self.KIND} setting; allowed: '
                              + ', '.join(self.TABLE))
        return replace(self, **changes)

    def as_dict(self):
        """Return the settings as a plain dict (for result metadata)."""
        return asdict(self)


@dataclass(frozen=True)
class IntegratorSettings(_Validated):
    """How the engine integrates: method and resolution (RK4) or tolerances (DOPRI5)."""

    TABLE = INTEGRATOR
    KIND = 'integrator'

    method: str = _default(INTEGRATOR, 'method')
    steps_per_natural_period: int = _default(INTEGRATOR, 'steps_per_natural_period')
    min_steps_per_mesh: int = _default(INTEGRATOR, 'min_steps_per_mesh')
    rtol: float = _default(INTEGRATOR, 'rtol')
    atol: float = _default(INTEGRATOR, 'atol')


@dataclass(frozen=True)
class SamplingSettings(_Validated):
    """Where samples are taken: per mesh period, and the phase of the Poincare section."""

    TABLE = SAMPLING
    KIND = 'sampling'

    samples_per_mesh: int = _default(SAMPLING, 'samples_per_mesh')
    poincare_phase: float = _default(SAMPLING, 'poincare_phase')


@dataclass(frozen=True)
class WindowSettings(_Validated):
    """What one frequency point of a sweep holds: transient, record, period search."""

    TABLE = WINDOW
    KIND = 'sweep-window'

    transient: int = _default(WINDOW, 'transient')
    record: int = _default(WINDOW, 'record')
    period_max: int = _default(WINDOW, 'period_max')
    period_tol: float = _default(WINDOW, 'period_tol')


SETTINGS_CLASSES = (IntegratorSettings, SamplingSettings, WindowSettings)


def split_settings(values=None):
    """
    Validate a flat mapping of settings once; return the three settings objects.

    Keys are those of :data:`~gear_dyn_ros.core.params.INTEGRATOR`,
    :data:`~gear_dyn_ros.core.params.SAMPLING` and :data:`~gear_dyn_ros.core.params.WINDOW`;
    any other key is refused with the list of allowed ones.
    """
    values = dict(values or {})
    known = [k for cls in SETTINGS_CLASSES for k in cls.TABLE]
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(f'{unknown[0]}: unknown setting; allowed: ' + ', '.join(known))
    return tuple(cls.from_mapping({k: v for k, v in values.items() if k in cls.TABLE})
                 for cls in SETTINGS_CLASSES)


def flat_settings(*objects):
    """Merge settings objects into one flat dict (the inverse of :func:`split_settings`)."""
    out = {}
    for obj in objects:
        out.update(obj.as_dict())
    return out


def ordered(values, direction):
    """Sort values ascending ('up') or descending ('down')."""
    if direction not in DIRECTIONS:
        raise ConfigError(f'direction: invalid value {direction!r}; allowed: '
                          + ', '.join(DIRECTIONS))
    v = np.sort(np.asarray(values, dtype=float))
    return v if direction == 'up' else v[::-1]
