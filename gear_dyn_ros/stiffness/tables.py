"""
Import of tabulated LTCA / FEM results: transmission errors or stiffness over mesh phase.

A table is CSV with a header block of ``# key: value`` lines that says what the numbers
are, then a header row and the data::

    # angle: pinion_rotation deg              (or mesh_phase deg | rad | periods)
    # transmission_error: gear_rotation urad  (or pinion_rotation, line_of_action; unit)
    # torque: 537.12 N m on pinion            (the load of the loaded run; or on gear)
    # stiffness: normal_line_of_action N/m    (only with a stiffness column; see below)
    # flank: forward                          (optional; forward or reverse)
    angle,lte,ute                             (or angle,stiffness[,ute])

From LTE (loaded) and UTE (unloaded) transmission errors: elastic TE = LTE - UTE, the mesh
stiffness K_m = F_n / elastic deflection along the line of action (the paper's Figs. 15 and
19), and UTE along the line of action is the geometric transmission error e (Fig. 20).
Stiffness definitions: ``normal_line_of_action`` (N/m, N/mm, N/um), ``transverse``
(tangential force per tangential displacement at the pitch circle, same units),
``torsional_pinion`` / ``torsional_gear`` (N m/rad), ``per_face_width`` (N/m per m of face,
with ``face_width <m>`` in the same line).  The gear pair (teeth, pitch radii, angles) comes
from a gear-pair configuration.
"""

import csv
from dataclasses import dataclass
import math

import numpy as np

from ..core.errors import ConfigError
from ..core.model import contact_factor, lever_arm

ANGLE_UNITS = {'rad': 1.0, 'deg': math.pi / 180.0}
ROTATION_UNITS = {'rad': 1.0, 'mrad': 1e-3, 'urad': 1e-6, 'deg': math.pi / 180.0,
                  'arcsec': math.pi / 180.0 / 3600.0}
LENGTH_UNITS = {'m': 1.0, 'mm': 1e-3, 'um': 1e-6}
FORCE_LENGTH = {'N/m': 1.0, 'N/mm': 1e3, 'N/um': 1e6}
TORQUE_UNITS = {'N m': 1.0, 'Nm': 1.0, 'lb in': 0.112984829}
STIFFNESS_KINDS = ('normal_line_of_action', 'transverse', 'torsional_pinion',
                   'torsional_gear', 'per_face_width')


@dataclass
class MeshTable:
    """
    A table converted to the model's terms, along the normal line of action.

    ``phase`` mesh phase (rad, increasing), ``stiffness`` K_m (N/m) or None, ``te`` the
    geometric transmission error e (m) or None, ``flank``, ``periods`` (mesh periods
    covered), ``samples_per_period`` N_p and ``force`` F_n (N) of the loaded run.
    """

    phase: np.ndarray
    stiffness: np.ndarray
    te: np.ndarray
    flank: str
    periods: float
    samples_per_period: float
    force: float


def _header(lines, path):
    head = {}
    for line in lines:
        if not line.startswith('#'):
            break
        key, sep, value = line[1:].partition(':')
        if sep:
            head[key.strip().lower()] = value.split('(')[0].strip()
    return head


def _unit(text, table, what, path):
    for unit in sorted(table, key=len, reverse=True):
        if text.endswith(unit):
            return text[:-len(unit)].strip(), table[unit]
    raise ConfigError(f'{path}: {what}: unit missing or unknown in {text!r}; allowed: '
                      + ', '.join(table))


def read_table(path, cfg):
    """
    Read an LTCA/FEM table; returns a :class:`MeshTable`.

    ``cfg`` is a validated physical gear-pair configuration (geometry for the unit
    conversions).  Every problem raises ConfigError naming it.
    """
    try:
        with open(path, newline='') as fh:
            text = fh.read().splitlines()
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read ({exc.strerror})') from None
    head = _header(text, path)
    for key in ('angle', 'torque'):
        if key not in head:
            raise ConfigError(f'{path}: header line "# {key}: ..." missing')
    body = [line for line in text if line.strip() and not line.startswith('#')]
    if len(body) < 2:
        raise ConfigError(f'{path}: no data rows')
    rows = list(csv.reader(body))
    names = [c.strip().lower() for c in rows[0]]
    for i, r in enumerate(rows[1:], start=1):
        if len(r) != len(names):
            raise ConfigError(f'{path}: every row needs {len(names)} values '
                              f'({", ".join(names)}); data row {i} has {len(r)}')
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:]])
    except ValueError as exc:
        raise ConfigError(f'{path}: a value is not a number ({exc})') from None
    if not np.all(np.isfinite(data)):
        bad = int(np.argwhere(~np.isfinite(data))[0][0]) + 1
        raise ConfigError(f'{path}: NaN or inf in data row {bad}')
    col = {n: data[:, i] for i, n in enumerate(names)}
    if 'angle' not in col:
        raise ConfigError(f'{path}: column "angle" missing; columns: {", ".join(names)}')
    a = contact_factor(math.radians(cfg['normal_pressure_angle']),
                       math.radians(cfg['spiral_angle']))
    z1 = cfg['pinion']['teeth']
    phase = _phase(head['angle'], col['angle'], z1, path)
    if np.any(np.diff(phase) <= 0):
        i = int(np.argmax(np.diff(phase) <= 0)) + 2
        raise ConfigError(f'{path}: angle is not increasing (data row {i})')
    step = float(np.median(np.diff(phase)))
    periods = (phase[-1] - phase[0] + step) / (2 * math.pi)
    if periods < 1.0 - 1e-6:
        raise ConfigError(f'{path}: the table covers {periods:.3f} mesh periods; at least '
                          'one is needed')
    force = _force(head['torque'], cfg, a, path)
    te = stiffness = None
    if 'lte' in col or 'ute' in col:
        if 'transmission_error' not in head:
            raise ConfigError(f'{path}: header line "# transmission_error: ..." missing '
                              '(reference and unit of lte/ute)')
        scale = _te_scale(head['transmission_error'], cfg, a, path)
        if 'ute' in col:
            te = col['ute'] * scale
        if 'lte' in col:
            if 'ute' not in col:
                raise ConfigError(f'{path}: column "ute" missing: the elastic TE is '
                                  'LTE - UTE')
            elastic = (col['lte'] - col['ute']) * scale
            if np.any(elastic <= 0):
                raise ConfigError(f'{path}: LTE - UTE is not positive everywhere along the '
                                  'line of action; check the sign convention of the TE')
            stiffness = force / elastic
    if 'stiffness' in col:
        if 'stiffness' not in head:
            raise ConfigError(f'{path}: header line "# stiffness: <definition> <unit>" '
                              'missing')
        stiffness = col['stiffness'] * _stiffness_scale(head['stiffness'], cfg, a, path)
    if stiffness is None and te is None:
        raise ConfigError(f'{path}: no lte/ute or stiffness column; columns: '
                          + ', '.join(names))
    flank = head.get('flank', 'forward')
    if flank not in ('forward', 'reverse'):
        raise ConfigError(f'{path}: flank: invalid value {flank!r}; allowed: forward, reverse')
    return MeshTable(phase, stiffness, te, flank, periods, 2 * math.pi / step, force)


def _scale(unit, table, what, path):
    """Return the factor of ``unit`` in ``table``; ConfigError names what is allowed."""
    if unit not in table:
        raise ConfigError(f'{path}: {what} unit {unit!r}; allowed: ' + ', '.join(table))
    return table[unit]


def _phase(spec, values, z1, path):
    kind, _, unit = spec.partition(' ')
    unit = unit.strip()
    if kind == 'pinion_rotation':
        return values * _scale(unit, ANGLE_UNITS, 'angle', path) * z1
    if kind == 'mesh_phase':
        return values * _scale(unit, dict(ANGLE_UNITS, periods=2 * math.pi), 'angle', path)
    raise ConfigError(f'{path}: angle: invalid variable {kind!r}; allowed: pinion_rotation, '
                      'mesh_phase')


def _force(spec, cfg, a, path):
    text, member = spec, 'pinion'
    if ' on ' in spec:
        text, member = spec.rsplit(' on ', 1)
        member = member.strip()
    value, scale = _unit(text.strip(), TORQUE_UNITS, 'torque', path)
    try:
        torque = float(value) * scale
    except ValueError:
        raise ConfigError(f'{path}: torque: {value!r} is not a number') from None
    if member not in ('pinion', 'gear'):
        raise ConfigError(f'{path}: torque member {member!r}; allowed: pinion, gear')
    if not torque > 0:
        raise ConfigError(f'{path}: torque must be > 0 for a loaded run, got {torque}')
    return torque / lever_arm(cfg, member, a)


def _te_scale(spec, cfg, a, path):
    kind, _, unit = spec.partition(' ')
    unit = unit.strip()
    if kind == 'line_of_action':
        return _scale(unit, LENGTH_UNITS, 'transmission_error', path)
    if kind in ('gear_rotation', 'pinion_rotation'):
        factor = _scale(unit, ROTATION_UNITS, 'transmission_error', path)
        member = 'gear' if kind == 'gear_rotation' else 'pinion'
        # eq. (3): lambda = a (r_pitch-p phi - r_pitch-g theta); a rotation of either
        # member moves the contact by a * pitch radius per radian along the line of action.
        return factor * a * cfg[member]['pitch_radius']
    raise ConfigError(f'{path}: transmission_error: invalid reference {kind!r}; allowed: '
                      'gear_rotation, pinion_rotation, line_of_action')


def _stiffness_scale(spec, cfg, a, path):
    parts = spec.split()
    kind = parts[0] if parts else ''
    if kind not in STIFFNESS_KINDS:
        raise ConfigError(f'{path}: stiffness: invalid definition {kind!r}; allowed: '
                          + ', '.join(STIFFNESS_KINDS))
    rest = ' '.join(parts[1:])
    if kind.startswith('torsional'):
        if rest not in ('N m/rad', 'Nm/rad'):
            raise ConfigError(f'{path}: torsional stiffness unit {rest!r}; allowed: N m/rad')
        r = lever_arm(cfg, 'pinion' if kind.endswith('pinion') else 'gear', a)
        return 1.0 / r ** 2
    if kind == 'per_face_width':
        if 'face_width' not in rest:
            raise ConfigError(f'{path}: per_face_width needs "face_width <m>" in the line')
        unit_text, _, width = rest.partition('face_width')
        try:
            width = float(width)
        except ValueError:
            raise ConfigError(f'{path}: face_width {width!r} is not a number') from None
        if unit_text.strip() not in ('N/m/m', 'N/(m m)'):
            raise ConfigError(f'{path}: per_face_width unit {unit_text.strip()!r}; allowed: '
                              'N/(m m)')
        return width
    if rest not in FORCE_LENGTH:
        raise ConfigError(f'{path}: stiffness unit {rest!r}; allowed: ' + ', '.join(
            FORCE_LENGTH))
    # transverse: F_n = F_t / a and delta_n = a s_t, so K_n = K_t / a^2.
    return FORCE_LENGTH[rest] / (a * a if kind == 'transverse' else 1.0)
