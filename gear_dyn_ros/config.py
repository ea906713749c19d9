"""
Gear-pair files: find, load, override and validate them.

A file is YAML with ``model: physical`` (gear data in SI units, converted by
:mod:`gear_dyn_ros.model`) or ``model: dimensionless`` (the coefficients of eq. (12)
directly).  :func:`load_config` returns a plain nested dict with every default filled in,
or raises :class:`~gear_dyn_ros.params.ConfigError` naming the key, the value and what is
allowed.  Unknown keys are errors.
"""

import copy
import math
import os
from pathlib import Path
import re
import sys

import yaml

from .params import ConfigError, DIMENSIONLESS, PHYSICAL

PRESET_SUFFIX = '.yaml'
MAX_HARMONICS = 64
FLANKS = ('forward', 'reverse')
#: Free-form documentation keys allowed at the top level (kept, never interpreted).
FREE_KEYS = ('notes', 'sources')


class Loader(yaml.SafeLoader):
    """
    Safe YAML loader that also reads ``1e8`` and ``5E-4`` as floats (YAML 1.2 style).

    PyYAML follows YAML 1.1, where an exponent needs a dot and a sign (``1.0e+8``) and
    ``4.318e8`` would silently be a string.
    """


Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^(?:[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+'
               r'|[-+]?[0-9][0-9_]*\.[0-9_]*'
               r'|[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?'
               r'|[-+]?\.(?:inf|Inf|INF)'
               r'|\.(?:nan|NaN|NAN))$'),
    list('-+0123456789.'))


def load_yaml(text_or_stream):
    """Parse YAML with :class:`Loader`."""
    return yaml.load(text_or_stream, Loader=Loader)  # noqa: S506 (a SafeLoader subclass)


def config_dirs():
    """
    Folders searched for presets, in order.

    ``GEAR_DYN_CONFIG_PATH`` (os.pathsep-separated), the ``config/`` folder of a source
    checkout, ``share/gear_dyn_ros/config`` under every AMENT_PREFIX_PATH entry and under the
    Python prefix (where colcon and pip install it).
    """
    dirs = [Path(d) for d in os.environ.get('GEAR_DYN_CONFIG_PATH', '').split(os.pathsep) if d]
    here = Path(__file__).resolve()
    dirs.append(here.parents[1] / 'config')
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes += [sys.prefix]
    prefixes += [str(parent) for parent in here.parents if (parent / 'share').is_dir()]
    dirs += [Path(p) / 'share' / 'gear_dyn_ros' / 'config' for p in prefixes]
    seen = []
    for d in dirs:
        if d not in seen and d.is_dir():
            seen.append(d)
    return seen


def list_presets():
    """Names of the gear-pair presets that can be found."""
    names = set()
    for d in config_dirs():
        for f in d.glob('*' + PRESET_SUFFIX):
            try:
                with open(f) as fh:
                    head = load_yaml(fh)
            except (OSError, yaml.YAMLError):
                continue
            if isinstance(head, dict) and head.get('model') in ('physical', 'dimensionless'):
                names.add(f.stem)
    return sorted(names)


def resolve(name_or_path):
    """Path of a gear-pair file given a path or a preset name (e.g. ``nasa_12_36``)."""
    path = Path(name_or_path).expanduser()
    if path.is_file():
        return path
    if path.suffix == '' and os.sep not in str(name_or_path):
        for d in config_dirs():
            candidate = d / (str(name_or_path) + PRESET_SUFFIX)
            if candidate.is_file():
                return candidate
    presets = ', '.join(list_presets()) or 'none found'
    raise ConfigError(f'gear_pair: {name_or_path!r} is neither a file nor a preset name '
                      f'(presets: {presets})')


def load_config(name_or_path, overrides=()):
    """
    Load, override and validate a gear-pair file.

    Parameters
    ----------
    name_or_path : path of a YAML file or a preset name.
    overrides : iterable of ``'dotted.key=value'`` strings (value parsed as YAML) or of
        ``(key, value)`` pairs, applied before validation.
    """
    path = resolve(name_or_path)
    try:
        with open(path) as fh:
            raw = load_yaml(fh)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML ({exc})') from None
    except OSError as exc:
        raise ConfigError(f'{path}: cannot be read ({exc.strerror})') from None
    cfg = apply_overrides(raw, overrides)
    return validate_config(cfg, source=str(path))


def parse_override(text):
    """Split ``'key=value'`` into the key and the YAML-parsed value."""
    if '=' not in text:
        raise ConfigError(f'--set: {text!r} is not KEY=VALUE')
    key, value = text.split('=', 1)
    key = key.strip()
    try:
        parsed = load_yaml(value) if value.strip() else ''
    except yaml.YAMLError:
        raise ConfigError(f'--set {key}: value {value!r} is not valid YAML') from None
    return key, parsed


def apply_overrides(cfg, overrides):
    """Copy of ``cfg`` with each dotted-key override set (keys are checked later)."""
    cfg = copy.deepcopy(cfg) if isinstance(cfg, dict) else cfg
    for item in overrides:
        key, value = parse_override(item) if isinstance(item, str) else item
        if not isinstance(cfg, dict):
            break
        node = cfg
        parts = key.split('.')
        for part in parts[:-1]:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise ConfigError(f'--set {key}: {part!r} is a value, not a section')
            node = child
        node[parts[-1]] = value
    return cfg


def _series(value, key, need_mean, mean_positive=True):
    """Validate a Fourier series mapping {mean?, cos, sin}; returns a normalized dict."""
    if not isinstance(value, dict):
        raise ConfigError(f'{key}: invalid value {value!r}; allowed: a mapping with keys '
                          f"{'mean, ' if need_mean else ''}cos, sin")
    allowed = {'cos', 'sin'} | ({'mean'} if need_mean else set())
    for k in value:
        if k not in allowed:
            raise ConfigError(f'{key}.{k}: unknown key; allowed: {", ".join(sorted(allowed))}')
    out = {}
    if need_mean:
        mean = value.get('mean')
        ok = (isinstance(mean, (int, float)) and not isinstance(mean, bool)
              and math.isfinite(mean) and (mean > 0 or not mean_positive))
        if not ok:
            raise ConfigError(f'{key}.mean: invalid value {mean!r}; allowed: a finite number '
                              '> 0')
        out['mean'] = float(mean)
    for part in ('cos', 'sin'):
        coeffs = value.get(part, [])
        if coeffs is None:
            coeffs = []
        if not isinstance(coeffs, list) or len(coeffs) > MAX_HARMONICS or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                for c in coeffs):
            raise ConfigError(f'{key}.{part}: invalid value {coeffs!r}; allowed: a list of at '
                              f'most {MAX_HARMONICS} finite numbers (harmonics 1, 2, ...)')
        out[part] = [float(c) for c in coeffs]
    return out


def _flatten(cfg, prefix=''):
    flat = {}
    for k, v in cfg.items():
        key = f'{prefix}{k}'
        if isinstance(v, dict) and k not in FREE_KEYS:
            flat.update(_flatten(v, key + '.'))
        else:
            flat[key] = v
    return flat


def check_scalars(cfg, table, series_keys=()):
    """
    Validate the scalars of a nested mapping against a spec table.

    Keys under ``series_keys`` are skipped (checked elsewhere); ``model`` and the free
    documentation keys are ignored; defaults fill what is missing.  Returns the flat dict.
    """
    flat = _flatten({k: v for k, v in cfg.items() if k not in ('model',) + FREE_KEYS})
    out = {}
    for key, value in flat.items():
        if any(key == s or key.startswith(s + '.') for s in series_keys):
            continue
        if key not in table:
            raise ConfigError(f'{key}: unknown key; allowed: '
                              + ', '.join(sorted(set(table) | set(series_keys) | {'model'}
                                                 | set(FREE_KEYS))))
        out[key] = table[key].validate(value)
    for key, spec in table.items():
        if key not in out:
            if spec.default is None:
                raise ConfigError(f'{key}: missing; required: {spec.allowed()}')
            out[key] = spec.default
    return out


def _unflatten(flat):
    nested = {}
    for key, value in flat.items():
        node = nested
        parts = key.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return nested


def validate_config(cfg, source='config'):
    """Validate a loaded (nested dict) configuration; returns it normalized."""
    if not isinstance(cfg, dict):
        raise ConfigError(f'{source}: expected a YAML mapping at the top level, got '
                          f'{type(cfg).__name__}')
    model = cfg.get('model')
    if model == 'physical':
        out = _unflatten(check_scalars(cfg, PHYSICAL, ('flanks',)))
        flanks = cfg.get('flanks')
        if not isinstance(flanks, dict) or 'forward' not in flanks:
            raise ConfigError('flanks: missing or not a mapping; required: flanks.forward '
                              '(and optionally flanks.reverse) with stiffness and '
                              'transmission_error')
        out['flanks'] = {}
        for name, flank in flanks.items():
            if name not in FLANKS:
                raise ConfigError(f'flanks.{name}: unknown key; allowed: forward, reverse')
            if not isinstance(flank, dict):
                raise ConfigError(f'flanks.{name}: invalid value {flank!r}; allowed: a mapping '
                                  'with stiffness and transmission_error')
            for k in flank:
                if k not in ('stiffness', 'transmission_error'):
                    raise ConfigError(f'flanks.{name}.{k}: unknown key; allowed: stiffness, '
                                      'transmission_error')
            out['flanks'][name] = {
                'stiffness': _series(flank.get('stiffness'), f'flanks.{name}.stiffness', True),
                'transmission_error': _series(flank.get('transmission_error', {}),
                                              f'flanks.{name}.transmission_error', False),
            }
        if out['pinion_speed'] < 0 and 'reverse' not in out['flanks']:
            raise ConfigError(f"pinion_speed: invalid value {out['pinion_speed']!r}; a "
                              'negative speed needs flanks.reverse')
        if out['pinion_speed'] == 0:
            raise ConfigError('pinion_speed: invalid value 0.0; allowed: non-zero rpm')
        if out['backside_stiffness'] == 'opposite_flank' and 'reverse' not in out['flanks']:
            raise ConfigError("backside_stiffness: 'opposite_flank' needs flanks.reverse")
    elif model == 'dimensionless':
        series = ('stiffness', 'transmission_error', 'backside_stiffness.cos',
                  'backside_stiffness.sin')
        out = _unflatten(check_scalars(cfg, DIMENSIONLESS, series))
        out['stiffness'] = _series(cfg.get('stiffness', {}), 'stiffness', False)
        out['transmission_error'] = _series(cfg.get('transmission_error', {}),
                                            'transmission_error', False)
        back = cfg.get('backside_stiffness')
        back = dict(back) if isinstance(back, dict) else {}
        back.setdefault('mean', out['backside_stiffness']['mean'])
        if 'cos' not in back and 'sin' not in back:
            back['cos'] = out['stiffness']['cos']
            back['sin'] = out['stiffness']['sin']
        out['backside_stiffness'] = _series(back, 'backside_stiffness', True)
    else:
        raise ConfigError(f"model: invalid value {model!r}; allowed: 'physical', "
                          "'dimensionless'")
    out['model'] = model
    for k in FREE_KEYS:
        if k in cfg:
            out[k] = cfg[k]
    return out
