"""
A linear test oscillator with a closed-form response, as a model family (one branch).

    x'' + 2 zeta x' + x = F0 + F1 cos(phi),   phi = phi0 + W tau

Steady state: x = F0 + Re(F1 e^{i phi} / (1 - W^2 + 2 i zeta W)); the monodromy over one
mesh period is expm(A 2 pi / W) with A = [[0, 1], [-1, -2 zeta]].  It exists to prove the
model interface (a family is this module plus one line in
:data:`gear_dyn_ros.engine.models.FAMILIES`) and to check the engine against closed forms.
The output functional is the force in spring and damper, x + 2 zeta x'.
"""

from dataclasses import dataclass
import functools

from ..family import Builder, check_omega
from ..series import Series


@dataclass(frozen=True)
class Oscillator:
    """Parameters of the oscillator: damping ratio zeta, mean force F0, amplitude F1."""

    damping_ratio: float
    mean_force: float = 0.0
    force_amplitude: float = 0.0


def pack(model, omega, allow_zero=False):
    """Return the packed family of ``model`` at W = ``omega``."""
    return _template(model).at(check_omega(omega, allow_zero))


def initial_state(model):
    """Return the static deflection under the mean force, at rest."""
    return (model.mean_force, 0.0)


@functools.lru_cache(maxsize=16)
def _template(model):
    damping = 2.0 * model.damping_ratio
    fam = Builder(2, (0,), g=(1.0, 0.0), fold=0, names=('x', 'x_rate'))
    fam.rhs(0, 0, 1, 1.0)
    fam.rhs(0, 1, 0, -1.0)
    fam.rhs(0, 1, 1, -damping)
    fam.rhs(0, 1, 2, Series(model.mean_force, (model.force_amplitude,)))
    fam.output(0, 0, 1.0)
    fam.output(0, 1, damping)
    return fam.template()
