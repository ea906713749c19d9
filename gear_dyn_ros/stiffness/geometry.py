"""
Bevel-gear geometry and its ISO 10300-1 (Annex A) virtual cylindrical gears.

From the bevel data (teeth, shaft angle, outer cone distance, face width, mean spiral
angle, normal pressure angle, mean addenda and dedenda) this module derives the virtual
cylindrical gears of the mean section: transverse (``z_v``, ``d_v``, ``alpha_vt``) and
normal (``z_vn``, ``alpha_n``) virtual gears, the transverse, face and total contact ratios
(``eps_va``, ``eps_vb``, ``eps_vg = sqrt(eps_va^2 + eps_vb^2)`` as ISO 10300 defines it)
and the Method B mean mesh stiffness (c_gamma = 20 N/(mm um) on the effective face width
0.85 b).  All lengths in m, angles in rad inside.
"""

from dataclasses import dataclass
import math

from ..core.config import check_scalars
from ..core.errors import ConfigError
from ..core.params import GEOMETRY


@dataclass(frozen=True)
class VirtualGears:
    """ISO 10300-1 Annex A virtual cylindrical gear data of the mean section (SI, rad)."""

    z1: int
    z2: int
    delta1: float
    delta2: float
    r_m: float
    d_m1: float
    d_m2: float
    m_mn: float
    m_mt: float
    beta_m: float
    alpha_n: float
    alpha_vt: float
    beta_vb: float
    z_v1: float
    z_v2: float
    z_vn1: float
    z_vn2: float
    d_v1: float
    d_v2: float
    d_vb1: float
    d_vb2: float
    d_va1: float
    d_va2: float
    a_v: float
    h_am1: float
    h_am2: float
    h_fm1: float
    h_fm2: float
    p_et: float
    eps_va: float
    eps_vb: float
    eps_vg: float
    face_width: float

    def iso_mesh_stiffness(self, c_gamma=20e9):
        """
        Return the Method B mean mesh stiffness c_gamma x b_eff (b_eff = 0.85 b), N/m.

        ``c_gamma`` is 20 N/(mm um) = 2e10 N/m^2; the value is in ISO's transverse
        base-plane convention.
        """
        return c_gamma * 0.85 * self.face_width


def virtual_gears(g):
    """Compute the virtual cylindrical gears of validated geometry ``g`` (flat dict)."""
    rad = math.radians
    z1, z2 = g['pinion.teeth'], g['gear.teeth']
    sigma = rad(g['shaft_angle'])
    u = z2 / z1
    delta1 = math.atan2(math.sin(sigma), math.cos(sigma) + u)
    delta2 = sigma - delta1
    b = g['face_width']
    r_m = g['outer_cone_distance'] - 0.5 * b
    if r_m <= 0:
        raise ConfigError('face_width: larger than twice the outer cone distance')
    d_m1, d_m2 = 2 * r_m * math.sin(delta1), 2 * r_m * math.sin(delta2)
    beta_m = rad(g['mean_spiral_angle'])
    alpha_n = rad(g['normal_pressure_angle'])
    m_mt = d_m1 / z1
    m_mn = m_mt * math.cos(beta_m)
    alpha_vt = math.atan(math.tan(alpha_n) / math.cos(beta_m))
    beta_vb = math.asin(math.sin(beta_m) * math.cos(alpha_n))
    d_v1, d_v2 = d_m1 / math.cos(delta1), d_m2 / math.cos(delta2)
    z_v1, z_v2 = z1 / math.cos(delta1), z2 / math.cos(delta2)
    z_vn1 = z_v1 / (math.cos(beta_vb) ** 2 * math.cos(beta_m))
    z_vn2 = z_v2 / (math.cos(beta_vb) ** 2 * math.cos(beta_m))
    h_am1 = r_m * math.tan(rad(g['pinion.addendum_angle']))
    h_am2 = r_m * math.tan(rad(g['gear.addendum_angle']))
    h_fm1 = r_m * math.tan(rad(g['pinion.dedendum_angle']))
    h_fm2 = r_m * math.tan(rad(g['gear.dedendum_angle']))
    d_vb1, d_vb2 = d_v1 * math.cos(alpha_vt), d_v2 * math.cos(alpha_vt)
    d_va1, d_va2 = d_v1 + 2 * h_am1, d_v2 + 2 * h_am2
    a_v = 0.5 * (d_v1 + d_v2)
    p_et = math.pi * m_mt * math.cos(alpha_vt)
    g_va = (0.5 * (math.sqrt(d_va1 ** 2 - d_vb1 ** 2) + math.sqrt(d_va2 ** 2 - d_vb2 ** 2))
            - a_v * math.sin(alpha_vt))
    if g_va <= 0:
        raise ConfigError('addendum angles: no path of contact (the teeth do not mesh)')
    eps_va = g_va / p_et
    eps_vb = b * math.sin(beta_m) / (math.pi * m_mn)
    return VirtualGears(z1, z2, delta1, delta2, r_m, d_m1, d_m2, m_mn, m_mt, beta_m, alpha_n,
                        alpha_vt, beta_vb, z_v1, z_v2, z_vn1, z_vn2, d_v1, d_v2, d_vb1,
                        d_vb2, d_va1, d_va2, a_v, h_am1, h_am2, h_fm1, h_fm2, p_et, eps_va,
                        eps_vb, math.hypot(eps_va, eps_vb), b)


def validate_geometry(raw):
    """Check a geometry mapping (``model: bevel_geometry``); returns a flat dict."""
    if not isinstance(raw, dict) or raw.get('model') != 'bevel_geometry':
        raise ConfigError("model: a geometry file needs 'model: bevel_geometry'")
    return check_scalars(raw, GEOMETRY, ('reverse',))
