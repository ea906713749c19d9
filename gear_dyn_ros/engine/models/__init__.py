"""
Model families the engine integrates, and the registry that finds one from a model.

A family is piecewise affine and periodic in the mesh phase phi = phi0 + W tau: in branch
k the state x in R^n obeys x' = A_k(phi) x + b_k(phi); the branch is the interval of the
indicator u = g . x - h(phi) between sorted thresholds; each branch has a label and an
output functional; statistics fold one coordinate.  All of it is DATA
(:class:`~gear_dyn_ros.engine.family.Packed`: truncated Fourier series and the terms
built from them, in two arrays),
never functions, so that the numba kernels stay cached between processes.  From that data
the engine builds the RK4 step maps, the event functions (crossings of the thresholds),
the DOPRI5 reference and the variational equation (:meth:`GearSolver.monodromy
<gear_dyn_ros.engine.GearSolver.monodromy>`).

How to add a family:

1. Write a module here with a frozen dataclass of its parameters (or use one from core)
   and two functions:

   - ``pack(model, omega, allow_zero=False)``: validate W with
     :func:`~gear_dyn_ros.engine.family.check_omega` and return a ``Packed``; build it
     with :class:`~gear_dyn_ros.engine.family.Builder` (``rhs`` for the entries of A_k and
     b_k, ``output`` for the output functional, ``indicator`` for h and dh/dtau) and
     :class:`~gear_dyn_ros.engine.series.Series` for every phase-dependent coefficient
     (sums, and products of two series, make expressions the kernels evaluate as they
     stand).  Terms proportional to W go in ``per_omega``, so that the module can cache
     ``Builder.template()`` per model (``functools.lru_cache``) and pack a new W with one
     multiply-add (``Template.at``).
   - ``initial_state(model)``: the default start (GearSolver's ``y0=None``).

2. Add one line to :data:`FAMILIES`: the model's type -> the module.

``GearSolver(model, omega)`` then finds the family by the model's type.  The two families
here: :mod:`.gear_pair` (the paper's eq. 12, model
:class:`gear_dyn_ros.core.model.Dimensionless`) and :mod:`.oscillator` (a linear test
oscillator with a closed form).
"""

from . import gear_pair, oscillator
from ...core.errors import ConfigError
from ...core.model import Dimensionless

#: Model type -> family module (``pack``, ``initial_state``).
FAMILIES = {
    Dimensionless: gear_pair,
    oscillator.Oscillator: oscillator,
}


def family_of(model):
    """Return the family module of ``model`` (by its type), or refuse an unknown type."""
    try:
        return FAMILIES[type(model)]
    except KeyError:
        raise ConfigError(f'model: {type(model).__name__} is not a registered model family; '
                          'allowed: ' + ', '.join(t.__name__ for t in FAMILIES)) from None
