"""
Time-varying mesh stiffness and transmission errors of a spiral bevel pair, estimated.

The mean section's virtual helical gear gives the kinematics: the face is cut into
slices; at mesh position theta (periods) the contact of tooth pair k in a slice at face
position y lies at ``s = (theta + k) p_et + y tan(beta_vb)`` along the path of contact of
length ``eps_va p_et``.  Each contact point has the potential-energy tooth-pair stiffness
of the normal-section virtual spur gears at that point of the path (per unit contact
length, times the slice's contact-line length) and an unloaded gap from the ease-off:
parabolic profile crowning along the path and lengthwise crowning across the face.  At
each position the load balance ``sum k_i max(delta - g_i, 0) = F_n`` gives the loaded TE
``delta``; the unloaded TE is the smallest gap in contact; K_m = F_n / (LTE - UTE), as
the paper derives it from LTCA and UTCA (Figs. 15, 19).
"""

from dataclasses import dataclass
import math

import numpy as np

from .geometry import virtual_gears
from .tooth_pair import hertz_stiffness, tooth_compliance
from ..core.model import contact_factor


@dataclass
class MeshEstimate:
    """Over one mesh period: phase (rad), K_m (N/m), LTE and UTE (m), loaded pairs."""

    phase: np.ndarray
    stiffness: np.ndarray
    lte: np.ndarray
    ute: np.ndarray
    pairs: np.ndarray
    force: float
    force_residual: float
    virtual: object


def pair_stiffness_along_path(vg, g):
    """
    Tooth-pair stiffness per unit contact length at fractions xi of the path (function).

    Uses the normal-section virtual spur gears (z_vn, alpha_n, module m_mn); tooth
    thicknesses from the thickness factors, thinned by half the normal backlash each.
    """
    m = vg.m_mn
    alpha = vg.alpha_n
    z1, z2 = vg.z_vn1, vg.z_vn2
    h_a1, h_a2 = vg.h_am1 / m, vg.h_am2 / m
    h_f1, h_f2 = vg.h_fm1 / m, vg.h_fm2 / m
    thin = g['backlash'] / (2 * math.cos(alpha)) / m
    s1 = g['pinion.thickness_factor'] * math.pi / 2 - thin
    s2 = g['gear.thickness_factor'] * math.pi / 2 - thin
    r1, r2 = z1 / 2, z2 / 2
    rb1, rb2 = r1 * math.cos(alpha), r2 * math.cos(alpha)
    ra1, ra2 = r1 + h_a1, r2 + h_a2
    a = r1 + r2
    t2_tip = math.sqrt(max(ra2 ** 2 - rb2 ** 2, 0.0))
    g_n = math.sqrt(ra1 ** 2 - rb1 ** 2) + t2_tip - a * math.sin(alpha)
    t1_start = a * math.sin(alpha) - t2_tip
    e, nu = g['young_modulus'], g['poisson_ratio']
    kh = hertz_stiffness(e, nu)

    def k_of(xi):
        t1 = t1_start + np.asarray(xi, dtype=float) * g_n
        rc1 = np.sqrt(rb1 ** 2 + t1 ** 2)
        rc2 = np.sqrt(rb2 ** 2 + (a * math.sin(alpha) - t1) ** 2)
        comp = (tooth_compliance(z1, alpha, s1, h_f1, rc1, e, nu)
                + tooth_compliance(z2, alpha, s2, h_f2, rc2, e, nu) + 1.0 / kh)
        return 1.0 / comp
    return k_of


def estimate_mesh(g, n_positions=128, n_slices=400, n_path=97):
    """
    K_m, LTE, UTE and loaded pairs over one mesh period for validated geometry ``g``.

    ``n_positions`` mesh positions per period, ``n_slices`` face slices; the pair
    stiffness is tabulated at ``n_path`` points of the path and interpolated.
    """
    vg = virtual_gears(g)
    k_of = pair_stiffness_along_path(vg, g)
    xi_tab = np.linspace(0.0, 1.0, n_path)
    k_tab = k_of(xi_tab)
    b = vg.face_width
    y = (np.arange(n_slices) + 0.5) / n_slices * b - 0.5 * b
    length = (b / n_slices) / math.cos(vg.beta_vb)
    path = vg.eps_va * vg.p_et
    shift = y * math.tan(vg.beta_vb)
    cp, cl = g['ease_off.profile_crowning'], g['ease_off.lengthwise_crowning']
    bias = g['ease_off.bias']
    gap_face = cl * (2 * y / b - bias) ** 2
    k_min = -int(math.ceil((shift.max() + path) / vg.p_et)) - 1
    k_max = int(math.ceil(-shift.min() / vg.p_et)) + 1
    force = g['pinion_torque'] / (contact_factor(vg.alpha_n, vg.beta_m) * vg.d_m1 / 2)
    theta = np.arange(n_positions) / n_positions
    out = {k: np.zeros(n_positions) for k in ('K', 'lte', 'ute', 'pairs', 'res')}
    for i, th in enumerate(theta):
        stiff, gaps, pair_of = [], [], []
        for k in range(k_min, k_max + 1):
            s = (th + k) * vg.p_et + shift
            xi = s / path
            inside = (xi >= 0) & (xi <= 1)
            if not inside.any():
                continue
            x = xi[inside]
            stiff.append(np.interp(x, xi_tab, k_tab) * length)
            gaps.append(cp * (2 * x - 1) ** 2 + gap_face[inside])
            pair_of.append(np.full(x.size, k))
        stiff, gaps, pair_of = map(np.concatenate, (stiff, gaps, pair_of))
        order = np.argsort(gaps)
        ks, gs = stiff[order], gaps[order]
        # sum_{j<=n} k_j (delta - g_j) = F for the n points in contact: delta_n.
        cum_k, cum_kg = np.cumsum(ks), np.cumsum(ks * gs)
        delta = (force + cum_kg) / cum_k
        valid = np.flatnonzero(np.append(gs[1:], np.inf) >= delta)
        n = int(valid[0]) + 1 if valid.size else gs.size
        d = delta[n - 1]
        loaded = np.maximum(d - gaps, 0.0) > 0
        out['lte'][i] = d
        out['ute'][i] = gs[0]
        out['K'][i] = force / (d - gs[0])
        out['pairs'][i] = np.unique(pair_of[loaded]).size
        out['res'][i] = abs(float(np.sum(stiff * np.maximum(d - gaps, 0.0))) - force) / force
    return MeshEstimate(2 * math.pi * theta, out['K'], out['lte'], out['ute'],
                        out['pairs'].astype(int), force, float(out['res'].max()), vg)
