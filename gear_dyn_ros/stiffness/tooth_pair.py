"""
Stiffness of one tooth pair per unit contact length by the potential-energy method.

For an involute spur tooth (here the normal-section virtual gear) loaded at radius r_c,
with alpha_2 the half tooth angle at the base circle and alpha_1 = tan(alpha_c) - alpha_2
the angle of the load to the perpendicular of the tooth centre line (alpha_c the pressure
angle at r_c), the bending, shear and axial-compression compliances per unit face width are
(Yang and Lin; Tian; Chaari et al.)::

    1/k_b = int 3 {1 + cos a1 [(a2 - a) sin a - cos a]}^2 (a2 - a) cos a
                / (2 E [sin a + (a2 - a) cos a]^3) da
    1/k_s = int 1.2 (1 + nu) (a2 - a) cos a cos^2 a1 / (E [sin a + (a2 - a) cos a]) da
    1/k_a = int (a2 - a) cos a sin^2 a1 / (2 E [sin a + (a2 - a) cos a]) da

over a in [-a1, a2] (to the root circle instead where it lies above the base circle, as
for gears with many teeth); the fillet-foundation compliance follows Sainsot, Velex and Duverger
(2004), and the Hertzian contact stiffness is pi E / (4 (1 - nu^2)) per unit length.  Below
the base circle the tooth is not modelled (the method's usual simplification).
"""

import math

import numpy as np

# Sainsot et al. (2004), X*(h_fi, theta_f) = A/theta_f^2 + B h_fi^2 + C h_fi/theta_f
# + D/theta_f + E h_fi + F, for L*, M*, P*, Q*.
FILLET = {'L': (-5.574e-5, -1.9986e-3, -2.3015e-4, 4.7702e-3, 0.0271, 6.8045),
          'M': (60.111e-5, 28.100e-3, -83.431e-4, -9.9256e-3, 0.1624, 0.9086),
          'P': (-50.952e-5, 185.50e-3, 0.0538e-4, 53.300e-3, 0.2895, 0.9236),
          'Q': (-6.2042e-5, 9.0889e-3, -4.0964e-4, 7.8297e-3, -0.1472, 0.6904)}
GAUSS = np.polynomial.legendre.leggauss(48)
BORE_RATIO = 0.6


def half_base_angle(z, alpha0, thickness):
    """Half tooth angle at the base circle, rad, for a pitch-circle circular thickness."""
    r = 0.5 * z
    return thickness / (2 * r) + math.tan(alpha0) - alpha0


def _fillet_coefficient(name, h_fi, theta_f):
    a, b, c, d, e, f = FILLET[name]
    return a / theta_f ** 2 + b * h_fi ** 2 + c * h_fi / theta_f + d / theta_f + e * h_fi + f


def tooth_compliance(z, alpha0, thickness, dedendum, r_contact, young, poisson):
    """
    Compliance (bending + shear + axial + fillet) of one tooth per unit face width.

    Lengths in units of the module (z teeth, so the pitch radius is z / 2);
    ``thickness`` the pitch-circle circular tooth thickness, ``dedendum`` the root depth
    below the pitch circle, ``r_contact`` the load radius (array).  Returns m/N per m of
    face width, i.e. 1 / (N/m per m), independent of the module.
    """
    r = 0.5 * z
    r_b = r * math.cos(alpha0)
    r_c = np.maximum(np.asarray(r_contact, dtype=float), r_b * (1 + 1e-12))
    a2 = half_base_angle(z, alpha0, thickness)
    alpha_c = np.arccos(r_b / r_c)
    a1 = np.tan(alpha_c) - a2
    r_f = r - dedendum
    # Where the root circle lies above the base circle (many teeth), the tooth starts at
    # the root: the involute point of parameter a has radius r_b sqrt(1 + (a2 - a)^2).
    a_root = a2 - math.sqrt((r_f / r_b) ** 2 - 1) if r_f > r_b else a2
    x, w = GAUSS
    # map [-1, 1] to [-a1, a_root] for every contact radius
    lo, hi = -a1[:, None], a_root
    a = 0.5 * (hi - lo) * x[None, :] + 0.5 * (hi + lo)
    jac = 0.5 * (hi - lo)
    den = np.sin(a) + (a2 - a) * np.cos(a)
    c1, s1 = np.cos(a1)[:, None], np.sin(a1)[:, None]
    bend = 3 * (1 + c1 * ((a2 - a) * np.sin(a) - np.cos(a))) ** 2 * (a2 - a) * np.cos(a) / (
        2 * young * den ** 3)
    shear = 1.2 * (1 + poisson) * (a2 - a) * np.cos(a) * c1 ** 2 / (young * den)
    axial = (a2 - a) * np.cos(a) * s1 ** 2 / (2 * young * den)
    body = ((bend + shear + axial) * w[None, :]).sum(axis=1) * jac[:, 0]
    theta_f = a2 - (math.tan(math.acos(r_b / r_f)) - math.acos(r_b / r_f)) if r_f > r_b else a2
    h_fi = BORE_RATIO
    s_f = 2 * r_f * theta_f
    u_f = r_b / np.cos(a1) - r_f
    coeff = {k: _fillet_coefficient(k, h_fi, theta_f) for k in FILLET}
    fillet = np.cos(a1) ** 2 / young * (coeff['L'] * (u_f / s_f) ** 2 + coeff['M'] * (
        u_f / s_f) + coeff['P'] * (1 + coeff['Q'] * np.tan(a1) ** 2))
    return body + fillet


def hertz_stiffness(young, poisson):
    """Linearized Hertzian contact stiffness per unit contact length, N/m per m."""
    return math.pi * young / (4 * (1 - poisson ** 2))
