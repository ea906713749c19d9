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

from ..config import check_scalars
from ..params import ConfigError, ParamSpec

GEOMETRY = {s.name: s for s in (
    ParamSpec('name', 'str', '', 'Label', default=''),
    ParamSpec('pinion.teeth', 'int', '', 'Pinion teeth z1', low=3, high=1000),
    ParamSpec('gear.teeth', 'int', '', 'Gear teeth z2', low=3, high=10000),
    ParamSpec('shaft_angle', 'float', 'deg', 'Shaft angle Sigma', default=90.0, low=1.0,
              high=179.0),
    ParamSpec('outer_cone_distance', 'float', 'm', 'Outer cone distance R_e', low=0.0,
              low_open=True),
    ParamSpec('face_width', 'float', 'm', 'Face width b', low=0.0, low_open=True),
    ParamSpec('mean_spiral_angle', 'float', 'deg', 'Mean spiral angle beta_m', low=0.0,
              high=60.0),
    ParamSpec('normal_pressure_angle', 'float', 'deg', 'Normal pressure angle alpha_n',
              low=5.0, high=40.0),
    ParamSpec('pinion.addendum_angle', 'float', 'deg', 'Face angle - pitch angle', low=0.0,
              high=20.0),
    ParamSpec('gear.addendum_angle', 'float', 'deg', 'Face angle - pitch angle', low=0.0,
              high=20.0),
    ParamSpec('pinion.dedendum_angle', 'float', 'deg', 'Pitch angle - root angle', low=0.0,
              high=20.0),
    ParamSpec('gear.dedendum_angle', 'float', 'deg', 'Pitch angle - root angle', low=0.0,
              high=20.0),
    ParamSpec('pinion.thickness_factor', 'float', '', 'Mean normal circular tooth '
              'thickness / (pi m_mn / 2) before backlash', default=1.0, low=0.3, high=1.7),
    ParamSpec('gear.thickness_factor', 'float', '', 'Same for the gear', default=1.0,
              low=0.3, high=1.7),
    ParamSpec('backlash', 'float', 'm', 'Total normal backlash, taken off both teeth '
              'equally (thinner teeth)', default=0.0, low=0.0),
    ParamSpec('young_modulus', 'float', 'Pa', 'Young modulus E', default=2.068e11,
              low=1e9),
    ParamSpec('poisson_ratio', 'float', '', 'Poisson ratio nu', default=0.3, low=0.0,
              high=0.5),
    ParamSpec('pinion_torque', 'float', 'N m', 'Pinion torque of the loaded run', low=0.0,
              low_open=True),
    ParamSpec('ease_off.profile_crowning', 'float', 'm', 'Gap at both ends of the path of '
              'contact (parabolic)', default=0.0, low=0.0),
    ParamSpec('ease_off.lengthwise_crowning', 'float', 'm', 'Gap at both ends of the face '
              '(parabolic)', default=0.0, low=0.0),
    ParamSpec('ease_off.bias', 'float', '', 'Centre of the lengthwise crowning, fraction '
              'of the half face from the middle (+ toward the heel)', default=0.0,
              low=-1.0, high=1.0),
)}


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
