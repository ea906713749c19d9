"""
The paper's 1-DOF gear-pair model: physical data in, the dimensionless eq. (12)-(14) out.

Physical model (eqs. 1-11 of the reference paper)::

    a      = cos(alpha) cos(beta)                                   (3)
    lambda = a (r_pitch-p phi_p - r_pitch-g theta_g) + e(t)         (3)
    m_eq   = (r_p^2 / I_p + r_g^2 / I_g)^-1,  T_eq = T_m / r_p       (10)
    K_m(t) = k0 + sum_j a_j cos(j w_m t) + b_j sin(j w_m t)         (8)
    e(t)   = sum_j e_j cos(j w_m t) (+ sin terms)                    (4)
    w_m    = 2 pi / 60 N_1 gamma_s,  w_n = sqrt(k0 / m_eq)           (8), (11)
    zeta   = C_m / (2 m_eq w_n),  T_m bar = T_eq / (b m_eq w_n^2)    (11)
    tau = w_n t,  lambda bar = lambda / b,  e bar = e / b,  W = w_m / w_n

``k0`` is the mean mesh stiffness *along the line of action* in N/m: the paper calls it
torsional, but w_n = sqrt(k0 / m_eq) with m_eq in kg needs a linear stiffness.  The radii
r_p, r_g of eqs. (1), (2), (10) are the lever arms of the normal mesh force; with eq. (3)
they are a * r_pitch, which is the default when a file gives no base radius.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from .engine.law import P_BACK_MEAN, P_DAMP_CONTACT, P_DAMP_SEPARATION, P_LOAD, P_SIZE, P_W
from .params import ConfigError


@dataclass(frozen=True)
class Dimensionless:
    """
    Coefficients of eq. (12) for one loaded flank.

    Stiffness harmonics are relative to k0 (eq. 14), transmission-error harmonics in units
    of the half backlash b; harmonic j is entry j-1.
    """

    damping_ratio: float
    load: float
    stiffness_cos: tuple = ()
    stiffness_sin: tuple = ()
    te_cos: tuple = ()
    te_sin: tuple = ()
    back_mean: float = 1.0
    back_cos: tuple = ()
    back_sin: tuple = ()
    mesh_damping: str = 'always'

    def harmonics(self):
        """Return the (6, n) harmonic matrix the kernels take (see engine.law)."""
        rows = (self.stiffness_cos, self.stiffness_sin, self.back_cos, self.back_sin,
                self.te_cos, self.te_sin)
        n = max(1, max(len(r) for r in rows))
        harm = np.zeros((6, n))
        for i, r in enumerate(rows):
            harm[i, :len(r)] = r
        return harm

    def kernel_params(self, omega):
        """Parameter vector p of the kernels at frequency ratio W = ``omega``."""
        if not (omega > 0 and math.isfinite(omega)):
            raise ConfigError(f'omega: invalid value {omega!r}; allowed: a finite number > 0')
        p = np.zeros(P_SIZE)
        p[P_W] = omega
        p[P_LOAD] = self.load
        p[P_DAMP_CONTACT] = 2.0 * self.damping_ratio
        p[P_DAMP_SEPARATION] = 2.0 * self.damping_ratio if self.mesh_damping == 'always' else 0.0
        p[P_BACK_MEAN] = self.back_mean
        return p

    def transmission_error(self, phase):
        """Return e bar at mesh phase ``phase`` (rad), eq. (4) / b."""
        return _series(phase, self.te_cos, self.te_sin)

    def static_dte(self):
        """Return the static equilibrium lambda bar = 1 + T_m bar (constant stiffness)."""
        return 1.0 + self.load

    def as_dict(self):
        """Plain-data form for result files and bags."""
        return {k: (list(v) if isinstance(v, tuple) else v)
                for k, v in ((k, getattr(self, k)) for k in self.__dataclass_fields__)}


def _series(phase, cos_c, sin_c):
    phase = np.asarray(phase, dtype=float)
    total = np.zeros_like(phase)
    for j, c in enumerate(cos_c, start=1):
        total = total + c * np.cos(j * phase)
    for j, s in enumerate(sin_c, start=1):
        total = total + s * np.sin(j * phase)
    return total


@dataclass(frozen=True)
class Scales:
    """
    Physical scales of one loaded flank, to convert dimensionless results back to SI.

    Attributes: ``omega_n`` (rad/s), ``half_backlash`` b (m), ``k0`` (N/m), ``m_eq`` (kg),
    ``a`` (-), lever arms ``r_p``/``r_g`` (m), pitch radii (m), teeth numbers.
    """

    omega_n: float
    half_backlash: float
    k0: float
    m_eq: float
    a: float
    r_p: float
    r_g: float
    pitch_p: float
    pitch_g: float
    teeth_p: int
    teeth_g: int
    damping_coefficient: float = field(default=0.0)

    def omega_ratio(self, pinion_rpm):
        """W = omega_m / omega_n for a pinion speed in rpm (its magnitude), eq. (8)."""
        return 2.0 * math.pi / 60.0 * self.teeth_p * abs(pinion_rpm) / self.omega_n

    def pinion_rpm(self, omega):
        """Pinion speed magnitude in rpm that gives frequency ratio W = ``omega``."""
        return omega * self.omega_n * 60.0 / (2.0 * math.pi * self.teeth_p)

    def mesh_frequency_hz(self, pinion_rpm):
        """Mesh frequency in Hz."""
        return self.teeth_p * abs(pinion_rpm) / 60.0

    def as_dict(self):
        """Plain-data form for result files and bags."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class Flank:
    """One loaded flank of a gear pair: its dimensionless coefficients and scales."""

    name: str
    model: Dimensionless
    scales: Scales


def lever_arm(cfg, member, a):
    """r_p or r_g: the given base radius, else a * pitch radius (see module doc)."""
    given = cfg[member]['base_radius']
    return given if given > 0 else a * cfg[member]['pitch_radius']


def physical_flank(cfg, flank=None, **changes):
    """
    Dimensionless model and scales of a validated physical configuration.

    Parameters
    ----------
    cfg : output of :func:`gear_dyn_ros.config.load_config` with ``model: physical``.
    flank : 'forward' or 'reverse'; default from the sign of ``pinion_speed``.
    changes : physical scalars to override (``backlash``, ``damping_ratio``,
        ``pinion_torque``), already validated.
    """
    values = dict(cfg)
    values.update(changes)
    if flank is None:
        flank = 'reverse' if values['pinion_speed'] < 0 else 'forward'
    if flank not in values['flanks']:
        raise ConfigError(f'flank: {flank!r} has no data in flanks '
                          f'(available: {", ".join(values["flanks"])})')
    data = values['flanks'][flank]
    a = math.cos(math.radians(values['normal_pressure_angle'])) * math.cos(
        math.radians(values['spiral_angle']))
    r_p = lever_arm(values, 'pinion', a)
    r_g = lever_arm(values, 'gear', a)
    m_eq = 1.0 / (r_p ** 2 / values['pinion']['inertia'] + r_g ** 2 / values['gear']['inertia'])
    k0 = data['stiffness']['mean']
    omega_n = math.sqrt(k0 / m_eq)
    b = 0.5 * values['backlash']
    load = values['pinion_torque'] / r_p / (b * m_eq * omega_n ** 2)
    stiff = data['stiffness']
    te = data['transmission_error']
    if values['backside_stiffness'] == 'opposite_flank':
        other = values['flanks']['forward' if flank == 'reverse' else 'reverse']['stiffness']
    else:
        other = stiff
    model = Dimensionless(
        damping_ratio=values['damping_ratio'],
        load=load,
        stiffness_cos=tuple(c / k0 for c in stiff['cos']),
        stiffness_sin=tuple(c / k0 for c in stiff['sin']),
        te_cos=tuple(c / b for c in te['cos']),
        te_sin=tuple(c / b for c in te['sin']),
        back_mean=other['mean'] / k0,
        back_cos=tuple(c / k0 for c in other['cos']),
        back_sin=tuple(c / k0 for c in other['sin']),
        mesh_damping=values['mesh_damping'],
    )
    scales = Scales(omega_n=omega_n, half_backlash=b, k0=k0, m_eq=m_eq, a=a, r_p=r_p, r_g=r_g,
                    pitch_p=values['pinion']['pitch_radius'],
                    pitch_g=values['gear']['pitch_radius'],
                    teeth_p=values['pinion']['teeth'], teeth_g=values['gear']['teeth'],
                    damping_coefficient=2.0 * values['damping_ratio'] * m_eq * omega_n)
    return Flank(flank, model, scales)


def dimensionless_model(cfg, flank=None, **changes):
    """
    Build the :class:`Dimensionless` model of any validated configuration, and its scales.

    Returns ``(model, scales)``; ``scales`` is None for a ``model: dimensionless`` file.
    ``changes`` (physical files) are passed to :func:`physical_flank`; for dimensionless
    files only ``damping_ratio`` and ``load`` may change.
    """
    if cfg['model'] == 'physical':
        f = physical_flank(cfg, flank, **changes)
        return f.model, f.scales
    unknown = set(changes) - {'damping_ratio', 'load'}
    if unknown:
        raise ConfigError(f'{sorted(unknown)[0]}: not a parameter of a dimensionless model')
    if flank not in (None, 'forward'):
        raise ConfigError(f'flank: {flank!r}; a dimensionless model has one flank only')
    back = cfg['backside_stiffness']
    model = Dimensionless(
        damping_ratio=changes.get('damping_ratio', cfg['damping_ratio']),
        load=changes.get('load', cfg['load']),
        stiffness_cos=tuple(cfg['stiffness']['cos']),
        stiffness_sin=tuple(cfg['stiffness']['sin']),
        te_cos=tuple(cfg['transmission_error']['cos']),
        te_sin=tuple(cfg['transmission_error']['sin']),
        back_mean=back['mean'],
        back_cos=tuple(back['cos']),
        back_sin=tuple(back['sin']),
        mesh_damping=cfg['mesh_damping'],
    )
    return model, None
