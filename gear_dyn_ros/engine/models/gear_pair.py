"""
The paper's gear pair, eq. (12)-(14), as a model family (one degree of freedom, 3 branches).

In dimensionless time tau and mesh phase phi (W = omega_m / omega_n, dphi/dtau = W)::

    lam'' + K_s(phi) f_s(lam - e) + c_s (lam' - e') = T          (12)
    f_s(u) = |s| (u - s),  s = +1 if u > 1, 0 if |u| <= 1, -1 if u < -1   (13)

``s`` is the contact branch: +1 drive-side contact, 0 tooth separation, -1 backside
contact; u = lam - e is the indicator, u = +-1 exactly counts as separation.  The paper
prints the restoring function as lam - e + 1 for u > 1; that is a sign slip (it would make
the force jump at u = 1 and contradict Fig. 18): the dead zone is u - 1 for u > 1 and
u + 1 for u < -1, which is what f_s above is.

As a family (:mod:`gear_dyn_ros.engine.family`), with x = (lam, lam'), K_+1 the drive-side
stiffness 1 + sum a_j cos + b_j sin (eq. 14), K_-1 the backside series, K_0 = 0, c_s = 2
zeta in contact and in separation 2 zeta ('always') or 0 ('contact')::

    A_s = [[0, 1], [-K_s, -c_s]],   b_s = [0, T + K_s (e + s) + c_s W de/dphi]
    F_s = K_s lam + c_s lam' - K_s (e + s) - c_s W de/dphi      (mesh force, eq. 5 / k0 b)

K_s (e + s) stays a product of the two series (:class:`~gear_dyn_ros.engine.series.Expr`),
evaluated as K_s e + s K_s.  The model is :class:`gear_dyn_ros.core.model.Dimensionless`.
"""

import functools

from ..family import Builder, check_omega
from ..series import Series

#: Branch labels (Samples.contact) in branch-index order: backside, separation, drive.
LABELS = (-1, 0, 1)


def pack(model, omega, allow_zero=False):
    """
    Return the packed family of ``model`` at frequency ratio W = ``omega``.

    ``allow_zero`` admits W = 0 (a stopped mesh, for the time-regime kernel).
    """
    return _template(model).at(check_omega(omega, allow_zero))


def initial_state(model):
    """Return the static equilibrium (1 + T, 0), exact for constant stiffness and no TE."""
    return (1.0 + model.load, 0.0)


@functools.lru_cache(maxsize=64)
def _template(model):
    contact = 2.0 * model.damping_ratio
    separation = 2.0 * model.damping_ratio if model.mesh_damping == 'always' else 0.0
    drive = Series(1.0, model.stiffness_cos, model.stiffness_sin)
    back = Series(model.back_mean, model.back_cos, model.back_sin)
    te = Series(0.0, model.te_cos, model.te_sin)
    te_slope = te.derivative()
    fam = Builder(2, LABELS, thresholds=(-1.0, 1.0), tie_up=(1, 0), g=(1.0, 0.0), fold=0,
                  names=('dte', 'dte_rate'))
    for k, (s, stiffness, damping) in enumerate(((-1, back, contact), (0, 0.0, separation),
                                                 (1, drive, contact))):
        offset = stiffness * (te + float(s))
        fam.rhs(k, 0, 1, 1.0)
        fam.rhs(k, 1, 0, -stiffness)
        fam.rhs(k, 1, 1, -damping)
        fam.rhs(k, 1, 2, offset + model.load, per_omega=te_slope * damping)
        fam.output(k, 0, stiffness)
        fam.output(k, 1, damping)
        fam.output(k, 2, -offset, per_omega=te_slope * -damping)
    fam.indicator(te, te_slope)
    return fam.template()
