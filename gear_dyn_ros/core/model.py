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

Representable coefficients (:func:`check_coefficients`).  Since m_eq w_n^2 = k0, the load
is T bar = delta_s / b with delta_s = T_m / (r_p k0) the static mesh deflection, and the
transmission error is e / b: both are lengths in units of the half backlash.  The
integrator compares u = lambda bar - e bar with the backlash edges +-1 and integrates
K (u - s); a double resolves u only to |u| * 2.2e-16.  With |T bar|, |e bar| <=
:data:`MAX_DIMENSIONLESS` = 1e6 the edges are resolved to better than 1e-9 b (nine
significant digits of the backlash survive) and every intermediate of a step (products of
state, stiffness and rates of order 1e6 or less) stays more than 290 decades below
overflow; beyond it the backlash dissolves into round-off and, further out, the
arithmetic overflows (1e-315 m gives T bar = inf).  The SI scales (b, b w_n, k0 b, w_n,
1 / w_n) turn dimensionless values between machine epsilon and 1e6 back into SI numbers,
so each must lie in [:data:`SCALE_MIN`, :data:`SCALE_MAX`] = [DBL_MIN / eps, DBL_MAX /
1e6] for those products to stay normal floats.  The mesh stiffness must be > 0 over the
whole mesh period on the loaded flank and the backside, checked with a bound on the
series between grid points (:func:`series_bounds`); a stiffer contact than
:data:`MAX_STIFFNESS_RATIO` k0 would leave fewer than 64 RK4 steps per local natural
period at the default 1024 per natural period.  A value outside these limits is refused
with :class:`~gear_dyn_ros.core.params.ConfigError` naming the key, the value and the range
computed from the other values.
"""

from dataclasses import dataclass, field
from decimal import Decimal, localcontext
import math
import sys

import numpy as np

from .errors import ConfigError

#: Largest |T bar| and |e bar| (units of the half backlash b); see the module doc.
MAX_DIMENSIONLESS = 1e6
#: Range of the SI scale factors (b, b w_n, k0 b, w_n, 1 / w_n): DBL_MIN / eps ...
SCALE_MIN = sys.float_info.min / sys.float_info.epsilon
#: ... DBL_MAX / MAX_DIMENSIONLESS.
SCALE_MAX = sys.float_info.max / MAX_DIMENSIONLESS
#: Largest stiffness over k0: 64 RK4 steps per local natural period at 1024 per natural
#: period (the default steps_per_natural_period) is (1024 / 64)^2.
MAX_STIFFNESS_RATIO = (1024 / 64) ** 2


def contact_factor(pressure_angle, spiral_angle):
    """
    Return a = cos(alpha) cos(beta) of eq. (3), the normal line of action's share (radians in).

    The one place this factor is computed: the model, the table import and the geometry
    estimate all call it.
    """
    return math.cos(pressure_angle) * math.cos(spiral_angle)


def normal_backlash(transverse, pressure_angle, spiral_angle):
    """
    Return the backlash along the normal line of action from a transverse backlash.

    The model's b (and a gear-pair file's ``backlash``) lie along the normal line of action
    of the mean point; a transverse (circumferential, on the mean pitch circle) backlash
    j_t is seen there as j_n = j_t cos(alpha_n) cos(beta_m) (ISO 23509 / AGMA 2005: the
    projection onto the normal plane and the tooth normal), the same factor
    a = :func:`contact_factor` as eq. (3).  Angles in radians; any length unit.
    """
    return transverse * contact_factor(pressure_angle, spiral_angle)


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


def series_bounds(mean, cos_c, sin_c):
    """
    Guaranteed bounds ``(low, high, phase_low)`` of mean + sum_j c_j cos(j phi) + s_j sin.

    The series is evaluated on N = max(1024, 32 n) phases (n harmonics); between grid
    points it can go beyond the grid values by at most (dphi / 2)^2 / 2 max|f''| <=
    dphi^2 / 8 sum_j j^2 (|c_j| + |s_j|), which widens the bounds.  ``phase_low`` (rad) is
    where the grid minimum lies.  Non-finite results come back as nan.
    """
    n_harm = max(len(cos_c), len(sin_c))
    if n_harm == 0:
        return float(mean), float(mean), 0.0
    n = max(1024, 32 * n_harm)
    phi = np.arange(n) * (2.0 * math.pi / n)
    with np.errstate(all='ignore'):
        values = _series(phi, cos_c, sin_c) + mean
        curv = sum(j * j * abs(c) for j, c in enumerate(cos_c, start=1)) + sum(
            j * j * abs(c) for j, c in enumerate(sin_c, start=1))
        margin = (2.0 * math.pi / n) ** 2 / 8.0 * curv
    if not (np.all(np.isfinite(values)) and math.isfinite(margin)):
        return math.nan, math.nan, 0.0
    i = int(np.argmin(values))
    return float(values[i] - margin), float(values.max() + margin), float(phi[i])


def _amplitude(cos_c, sin_c):
    """Upper bound of |sum_j c_j cos(j phi) + s_j sin(j phi)|: sum of the amplitudes."""
    n = max(len(cos_c), len(sin_c))
    cs = list(cos_c) + [0.0] * (n - len(cos_c))
    ss = list(sin_c) + [0.0] * (n - len(sin_c))
    return math.fsum(math.hypot(c, s) for c, s in zip(cs, ss))


def _g(x):
    """Format a Decimal or float in 4 significant digits, beyond float range too."""
    return format(Decimal(x) if not isinstance(x, Decimal) else x, '.4g')


def check_stiffness(key, mean, cos_c, sin_c, k0, unit=' N/m'):
    """
    Refuse a stiffness series (relative to k0) not > 0 everywhere or too stiff.

    ``mean``, ``cos_c``, ``sin_c`` are in the unit of ``k0`` (N/m, or 1 for dimensionless
    series with k0 = 1).  Raises :class:`ConfigError` naming ``key``.
    """
    low, high, phase = series_bounds(mean / k0, [c / k0 for c in cos_c],
                                     [c / k0 for c in sin_c])
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ConfigError(f'{key}: the series overflows float range; allowed: '
                          'coefficients whose sum is representable')
    if low <= 0:
        raise ConfigError(f'{key}: mean + harmonics reaches {_g(low * k0)}{unit} near mesh '
                          f'phase {phase / (2 * math.pi):.4f} periods (bound between grid '
                          'points included); allowed: a stiffness > 0 over the whole mesh '
                          'period')
    if high > MAX_STIFFNESS_RATIO:
        raise ConfigError(f'{key}: mean + harmonics reaches {_g(high * k0)}{unit} = '
                          f'{high:.4g} k0; allowed: at most {MAX_STIFFNESS_RATIO:g} k0 '
                          f'({_g(MAX_STIFFNESS_RATIO * k0)}{unit}; RK4 resolution)')


def check_coefficients(values, flank, changes=()):
    """
    Refuse physical values whose dimensionless coefficients are not representable.

    ``values`` is a validated physical configuration with the ``changes`` applied,
    ``flank`` the loaded flank.  The limits (module doc) are checked in exact decimal
    arithmetic, so an extreme value cannot overflow the check itself; the message names
    ``pinion_torque`` when only the torque was changed, else ``backlash``, with the
    allowed range computed from the other values.  Returns nothing.
    """
    d = Decimal
    with localcontext() as ctx:
        ctx.prec = 30
        data = values['flanks'][flank]
        a = d(contact_factor(math.radians(values['normal_pressure_angle']),
                             math.radians(values['spiral_angle'])))
        r_p = d(values['pinion']['base_radius']) or a * d(values['pinion']['pitch_radius'])
        r_g = d(values['gear']['base_radius']) or a * d(values['gear']['pitch_radius'])
        m_eq = 1 / (r_p ** 2 / d(values['pinion']['inertia'])
                    + r_g ** 2 / d(values['gear']['inertia']))
        k0 = d(data['stiffness']['mean'])
        omega_n = (k0 / m_eq).sqrt()
        lo, hi = d(SCALE_MIN), d(SCALE_MAX)
        for name, v in (('equivalent mass m_eq', m_eq), ('natural frequency w_n', omega_n),
                        ('time scale 1 / w_n', 1 / omega_n)):
            if not lo <= v <= hi:
                raise ConfigError(f'pinion.inertia, gear.inertia, flanks.{flank}.stiffness.'
                                  f'mean: the {name} = {_g(v)} (SI) is outside float range '
                                  f'with margin; allowed: [{SCALE_MIN:.3g}, {SCALE_MAX:.3g}]')
        torque = d(values['pinion_torque'])
        backlash = d(values['backlash'])
        b = backlash / 2
        delta_s = torque / (r_p * k0)
        amp = d(_amplitude(data['transmission_error']['cos'],
                           data['transmission_error']['sin']))
        big = d(MAX_DIMENSIONLESS)
        b_min = max(delta_s / big, amp / big, lo, lo / omega_n, lo / k0)
        b_max = min(hi, hi / omega_n, hi / k0)
        load = delta_s / b
        by_torque = 'pinion_torque' in changes and 'backlash' not in changes
        t_max = big * r_p * k0 * b
        if load > big and by_torque:
            raise ConfigError(f'pinion_torque: invalid value {values["pinion_torque"]!r} N m: '
                              f'it gives T bar = {_g(load)} (> {MAX_DIMENSIONLESS:g}); '
                              f'allowed: [0.0, {_g(t_max)}] N m for this gear pair and '
                              f'backlash {values["backlash"]!r} m (flank {flank})')
        if not b_min <= b <= b_max:
            if load > big:
                what = (f'T bar = {_g(load)} (> {MAX_DIMENSIONLESS:g}; at this backlash '
                        f'pinion_torque <= {_g(t_max)} N m)')
            elif amp / b > big:
                what = f'max |e| / b = {_g(amp / b)} (> {MAX_DIMENSIONLESS:g})'
            else:
                what = 'SI scales b, b w_n or k0 b outside float range with margin'
            raise ConfigError(f'backlash: invalid value {values["backlash"]!r} m: it gives '
                              f'{what}; allowed: [{_g(2 * b_min)}, {_g(2 * b_max)}] m for this '
                              f'gear pair (flank {flank}) and a pinion torque of '
                              f'{values["pinion_torque"]!r} N m')


def max_torque(scales):
    """
    Largest pinion torque (N m) with T bar <= :data:`MAX_DIMENSIONLESS` for these scales.

    Smaller than the exact limit by 1e-12 relative, so that the float product cannot round
    above what :func:`check_coefficients` (exact decimal arithmetic) accepts.
    """
    return MAX_DIMENSIONLESS * scales.r_p * scales.k0 * scales.half_backlash * (1 - 1e-12)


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
    cfg : output of :func:`gear_dyn_ros.core.config.load_config` with ``model: physical``.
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
    check_coefficients(values, flank, tuple(changes))
    data = values['flanks'][flank]
    a = contact_factor(math.radians(values['normal_pressure_angle']),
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
    check_stiffness(f'flanks.{flank}.stiffness', k0, stiff['cos'], stiff['sin'], k0)
    if other is not stiff:
        back = 'forward' if flank == 'reverse' else 'reverse'
        check_stiffness(f'flanks.{back}.stiffness (backside of {flank})', other['mean'],
                        other['cos'], other['sin'], k0)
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
    load = changes.get('load', cfg['load'])
    amp = _amplitude(cfg['transmission_error']['cos'], cfg['transmission_error']['sin'])
    for key, v in (('load', load), ('transmission_error', amp)):
        if not v <= MAX_DIMENSIONLESS:
            raise ConfigError(f'{key}: invalid value {v!r} (largest magnitude); allowed: at '
                              f'most {MAX_DIMENSIONLESS:g} (units of b; float resolution of '
                              'the backlash)')
    check_stiffness('stiffness', 1.0, cfg['stiffness']['cos'], cfg['stiffness']['sin'], 1.0,
                    '')
    check_stiffness('backside_stiffness', back['mean'], back['cos'], back['sin'], 1.0, '')
    model = Dimensionless(
        damping_ratio=changes.get('damping_ratio', cfg['damping_ratio']),
        load=load,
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
