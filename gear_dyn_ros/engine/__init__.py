"""
Numba kernels for piecewise-affine, mesh-periodic model families and the solver that drives them.

The gear pair of eq. (12) is one family (:mod:`.models.gear_pair`); a family is data (a
:class:`~.family.Packed` of Fourier-series rows), and :mod:`.models` says how to add one.
Layers inside the engine: :mod:`.series` (series arithmetic and the one evaluator),
:mod:`.law` (reading a packed family), :mod:`.steps` (RK4 / DOPRI5 steps),
:mod:`.events` (crossing location, saltation), :mod:`.rk4`, :mod:`.dopri`, :mod:`.free`,
:mod:`.variational` (the run kernels), :mod:`.leap` (whole mesh periods in one affine step
where no switch can occur), :mod:`.solver` (:class:`GearSolver`) and :mod:`.reference`
(scipy cross-check).  Every kernel is compiled by :func:`.jit.kernel`.
"""

from .solver import GearSolver, Samples, Stats, steps_per_mesh

__all__ = ['GearSolver', 'Samples', 'Stats', 'steps_per_mesh']
