"""
gear_dyn_ros: nonlinear torsional dynamics of a spiral bevel gear pair with backlash.

The Python API in one import (each name is imported on first use, so ``import
gear_dyn_ros`` stays cheap)::

    import gear_dyn_ros as gd
    cfg = gd.load_config('nasa_12_36')                  # a preset or a YAML path
    model, scales = gd.dimensionless_model(cfg)         # eq. (12)-(14), SI scales
    solver = gd.GearSolver(model, 1.2)                  # one frequency ratio W
    ds = gd.load_result('results/nasa_12_36')           # a sweep result as xarray Dataset
    orbit = gd.find_orbit(model, 1.2, guess=(1.26, 0.0))  # periodic orbit, multipliers
"""

__version__ = '0.1.0'

#: Public names -> the module that defines them (imported lazily, PEP 562).
_API = {
    'load_config': 'gear_dyn_ros.core.config',
    'dimensionless_model': 'gear_dyn_ros.core.model',
    'physical_flank': 'gear_dyn_ros.core.model',
    'IntegratorSettings': 'gear_dyn_ros.core.settings',
    'SamplingSettings': 'gear_dyn_ros.core.settings',
    'WindowSettings': 'gear_dyn_ros.core.settings',
    'GearDynError': 'gear_dyn_ros.core.errors',
    'ConfigError': 'gear_dyn_ros.core.errors',
    'GearSolver': 'gear_dyn_ros.engine',
    'sweep': 'gear_dyn_ros.analysis.sweep',
    'omega_grid': 'gear_dyn_ros.analysis.sweep',
    'find_orbit': 'gear_dyn_ros.analysis.orbits',
    'continue_branch': 'gear_dyn_ros.analysis.continuation',
    'largest_lyapunov': 'gear_dyn_ros.analysis.lyapunov',
}


def load_result(path):
    """
    Read a sweep result (``result.json``, ``result.npz`` or their folder) as xarray Dataset.

    Coordinates ``direction``, ``omega`` and, for a physical gear pair, ``rpm`` and
    ``mesh_frequency_hz``; DTE columns also in m and um (see
    :mod:`gear_dyn_ros.analysis.dataset`).
    """
    from .analysis.dataset import load_dataset
    return load_dataset(path)


def __getattr__(name):
    if name in _API:
        import importlib
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


__all__ = ['__version__', 'load_result', *_API]
