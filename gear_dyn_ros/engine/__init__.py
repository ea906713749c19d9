"""Numba kernels for eq. (12) and the solver object that drives them."""

from .solver import GearSolver, Samples, Stats, steps_per_mesh

__all__ = ['GearSolver', 'Samples', 'Stats', 'steps_per_mesh']
