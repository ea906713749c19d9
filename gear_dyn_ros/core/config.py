"""
Gear-pair files: find, load, override and validate them.

A file is YAML with ``model: physical`` (gear data in SI units, converted by
:mod:`gear_dyn_ros.core.model`) or ``model: dimensionless`` (the coefficients of eq. (12)
directly).  :func:`load_config` returns a plain nested dict with every default filled in,
or raises :class:`~gear_dyn_ros.core.params.ConfigError` naming the key, the value and what is
allowed.  Unknown keys are errors.

Input limits (files and ``--set`` values alike; each breach is a one-line error with the
file, line:column and what): at most :data:`MAX_BYTES` bytes, UTF-8 (or UTF-16/32 with a
BOM), collections nested at most :data:`MAX_DEPTH` deep, at most :data:`MAX_NODES` values,
no aliases (``*name``: they let a few lines expand into gigabytes), no duplicate keys,
numbers within float range (at most :data:`MAX_NUMBER_CHARS` digits), plain data only
(timestamps stay text).  Every stiffness series must stay > 0 over the whole mesh period.
"""

import copy
import math
import os
from pathlib import Path
import re
import sys

import numpy as np
import yaml

from .errors import ConfigError
from .params import DIMENSIONLESS, PHYSICAL

PRESET_SUFFIX = '.yaml'
MAX_HARMONICS = 64
FLANKS = ('forward', 'reverse')
#: Free-form documentation keys allowed at the top level (kept, never interpreted).
FREE_KEYS = ('notes', 'sources')


#: Largest gear-pair file (and ``--set`` value) read, in bytes.
MAX_BYTES = 1024 * 1024
#: Deepest nesting of mappings and sequences accepted in a YAML document.
MAX_DEPTH = 32
#: Most values (scalars and collections) in a YAML document.
MAX_NODES = 100_000
#: Longest number literal accepted (characters, after removing ``_`` and leading zeros).
MAX_NUMBER_CHARS = 1000
#: Phase grid on which a mesh stiffness series is checked to stay positive.
STIFFNESS_GRID = 8192
_FLOAT_MAX = sys.float_info.max
_SHORT = 120


class YamlError(ConfigError, yaml.YAMLError):
    """YAML text that cannot be read: its one-line message has file, line:column and what."""


def _short(value, limit=_SHORT):
    """Repr of ``value`` cut to about ``limit`` characters (for one-line messages)."""
    text = repr(value)
    if len(text) > limit:
        text = f'{text[:limit // 2]}...{text[-limit // 4:]} ({len(text)} characters)'
    return text


def _key(key):
    """Return a key as message text: itself when printable and short, else a short repr."""
    if isinstance(key, str) and key.isprintable() and len(key) <= _SHORT:
        return key
    return _short(key)


class _PlainData:
    """Constructors shared by the loaders: numbers within float range, timestamps as text."""

    def construct_yaml_int(self, node):
        """Integer within float range (no int-to-str limits, no huge numbers)."""
        text = node.value.replace('_', '').lstrip('+-')
        if not text.startswith(('0b', '0x')):
            text = text.lstrip('0')
        if len(text) > MAX_NUMBER_CHARS:
            raise _out_of_range(node)
        value = super().construct_yaml_int(node)
        if abs(value) > _FLOAT_MAX:
            raise _out_of_range(node)
        return value

    def construct_yaml_float(self, node):
        """Float; a finite literal that overflows to inf is refused."""
        if len(node.value) > MAX_NUMBER_CHARS + 10:
            raise _out_of_range(node)
        value = super().construct_yaml_float(node)
        if math.isinf(value) and 'inf' not in node.value.lower():
            raise _out_of_range(node)
        return value

    def construct_timestamp_text(self, node):
        """Keep timestamps as the text written (result files hold plain data only)."""
        return self.construct_scalar(node)

    def construct_mapping(self, node, deep=False):
        """Construct a mapping; a key written twice is an error (YAML 1.1 keeps the last)."""
        seen = {}
        for key, _ in node.value:
            if isinstance(key, yaml.ScalarNode) and key.tag != 'tag:yaml.org,2002:merge':
                first = seen.setdefault((key.tag, key.value), key)
                if first is not key:
                    mark = first.start_mark
                    raise yaml.constructor.ConstructorError(
                        None, None, f'duplicate key {_short(key.value, 60)} (first at '
                        f'{mark.line + 1}:{mark.column + 1})', key.start_mark)
        return super().construct_mapping(node, deep)


class _Limits:
    """Count events: refuse aliases, nesting deeper than MAX_DEPTH, more than MAX_NODES."""

    def __init__(self):
        self.depth = 0
        self.nodes = 0

    def check(self, event):
        """Raise a ComposerError for an alias or a limit passed at ``event``."""
        if isinstance(event, yaml.AliasEvent):
            raise yaml.composer.ComposerError(
                None, None, f'alias *{event.anchor} refused (aliases are not allowed)',
                event.start_mark)
        if isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            self.depth -= 1
            return
        if not isinstance(event, (yaml.ScalarEvent, yaml.SequenceStartEvent,
                                  yaml.MappingStartEvent)):
            return
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise yaml.composer.ComposerError(
                None, None, f'more than {MAX_NODES} values (allowed: at most {MAX_NODES})',
                event.start_mark)
        if not isinstance(event, yaml.ScalarEvent):
            self.depth += 1
            if self.depth > MAX_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f'nested deeper than {MAX_DEPTH} levels (allowed: at most '
                    f'{MAX_DEPTH})', event.start_mark)


class Loader(_PlainData, yaml.SafeLoader):
    """
    Safe YAML loader with limits, that also reads ``1e8`` and ``5E-4`` as floats.

    PyYAML follows YAML 1.1, where an exponent needs a dot and a sign (``1.0e+8``) and
    ``4.318e8`` would silently be a string.  Limits: aliases (``*name``, and so merge keys
    that use them) are refused, collections nest at most :data:`MAX_DEPTH` deep, at most
    :data:`MAX_NODES` values, numbers within float range, timestamps stay strings.
    :func:`load_yaml` uses the libyaml twin of this loader when PyYAML has it.
    """

    def __init__(self, stream):
        super().__init__(stream)
        self._limits = _Limits()

    def compose_node(self, parent, index):
        """Compose one node, checking the limits first."""
        self._limits.check(self.peek_event())
        return super().compose_node(parent, index)

    def compose_sequence_node(self, anchor):
        """Compose a sequence; its end event closes one nesting level."""
        node = super().compose_sequence_node(anchor)
        self._limits.depth -= 1
        return node

    def compose_mapping_node(self, anchor):
        """Compose a mapping; its end event closes one nesting level."""
        node = super().compose_mapping_node(anchor)
        self._limits.depth -= 1
        return node


_LOADERS = [Loader]
if getattr(yaml, '__with_libyaml__', False):
    class _CLoader(_PlainData, yaml.CSafeLoader):
        """The libyaml (C) twin of :class:`Loader`, used after an event pre-pass."""

    _LOADERS.append(_CLoader)
else:  # pragma: no cover (PyYAML built without libyaml)
    _CLoader = None


def _out_of_range(node):
    return yaml.constructor.ConstructorError(
        None, None, f'number {_short(node.value, 60)} out of range; allowed: numbers of at '
        f'most {MAX_NUMBER_CHARS} digits within float range (magnitude <= {_FLOAT_MAX:.4g})',
        node.start_mark)


for _cls in _LOADERS:
    _cls.add_constructor('tag:yaml.org,2002:int', _PlainData.construct_yaml_int)
    _cls.add_constructor('tag:yaml.org,2002:float', _PlainData.construct_yaml_float)
    _cls.add_constructor('tag:yaml.org,2002:timestamp', _PlainData.construct_timestamp_text)
    _cls.add_implicit_resolver(
        'tag:yaml.org,2002:float',
        re.compile(r'^(?:[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+'
                   r'|[-+]?[0-9][0-9_]*\.[0-9_]*'
                   r'|[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?'
                   r'|[-+]?\.(?:inf|Inf|INF)'
                   r'|\.(?:nan|NaN|NAN))$'),
        list('-+0123456789.'))


def _parse(text):
    """Load checked YAML text: libyaml events pre-checked for the limits, else pure Python."""
    if _CLoader is None:
        return yaml.load(text, Loader=Loader)  # noqa: S506 (a SafeLoader subclass)
    limits = _Limits()
    parser = _CLoader(text)
    try:
        while parser.check_event():
            limits.check(parser.get_event())
    finally:
        parser.dispose()
    return yaml.load(text, Loader=_CLoader)  # noqa: S506 (a CSafeLoader subclass)


def _line_col(data, pos):
    """1-based line and column of index ``pos`` in ``data`` (str or bytes)."""
    nl = '\n' if isinstance(data, str) else b'\n'
    line = data.count(nl, 0, pos) + 1
    return line, pos - (data.rfind(nl, 0, pos) + 1) + 1


def _where(source, line, col):
    """``file:line:col`` for files, ``--set key (line l, column c)`` for option values."""
    if not line:
        return source
    if source.startswith('--'):
        return f'{source} (line {line}, column {col})' if line > 1 else (
            f'{source} (column {col})')
    return f'{source}:{line}:{col}'


def _too_large(source):
    return YamlError(f'{source}: larger than {MAX_BYTES} bytes (allowed: at most {MAX_BYTES} '
                     'bytes of YAML)')


def _decode(data, source):
    """Text of YAML bytes: UTF-8 (optional BOM), or UTF-16/32 with a BOM."""
    for bom, codec in ((b'\xff\xfe\x00\x00', 'utf-32'), (b'\x00\x00\xfe\xff', 'utf-32'),
                       (b'\xff\xfe', 'utf-16'), (b'\xfe\xff', 'utf-16')):
        if data.startswith(bom):
            try:
                return data.decode(codec)
            except UnicodeDecodeError as exc:
                raise YamlError(f'{source}: not valid {codec.upper()} text ({exc.reason} at '
                                f'byte {exc.start})') from None
    try:
        return data.decode('utf-8-sig')
    except UnicodeDecodeError as exc:
        where = _where(source, *_line_col(data, exc.start))
        raise YamlError(f'{where}: not UTF-8 text (byte 0x{data[exc.start]:02x}: '
                        f'{exc.reason}); allowed: UTF-8 (or UTF-16/32 with a BOM)') from None


def _read_limited(stream, source):
    """Read at most :data:`MAX_BYTES` (+1 to detect more) from a binary or text stream."""
    raw = getattr(stream, 'buffer', None)
    if raw is not None:
        try:
            at_start = stream.tell() == 0
        except (OSError, ValueError):
            at_start = False
        if at_start:
            stream = raw
    data = stream.read(MAX_BYTES + 1)
    size = len(data.encode('utf-8', 'surrogatepass') if isinstance(data, str) else data)
    if size > MAX_BYTES:
        raise _too_large(source)
    return data


def _yaml_message(exc, text, source):
    """One line for a PyYAML error: ``source:line:col: not valid YAML: what``."""
    line = col = 0
    if isinstance(exc, yaml.reader.ReaderError):
        if isinstance(text, str):
            line, col = _line_col(text, exc.position)
        what = (f'unacceptable character #x{exc.character:04x}' if isinstance(
            exc.character, int) else f'cannot decode byte {exc.character!r}')
        what += f' ({exc.reason})'
    elif isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        if mark is not None:
            line, col = mark.line + 1, mark.column + 1
        what = exc.problem or exc.context or 'invalid'
        if 'maximum nesting depth' in what:    # libyaml's own limit, met while scanning ahead
            what = f'nested deeper than {MAX_DEPTH} levels (allowed: at most {MAX_DEPTH})'
        elif exc.context and exc.problem:
            ctx = exc.context_mark
            at = f' at {ctx.line + 1}:{ctx.column + 1}' if ctx is not None else ''
            what = f'{what} ({exc.context}{at})'
    else:
        what = str(exc)
    return f'{_where(source, line, col)}: not valid YAML: {" ".join(what.split())}'


def load_yaml(text_or_stream, source=None):
    """
    Parse YAML with :class:`Loader` and the input limits.

    ``text_or_stream`` is a str, bytes or an open file (binary or text, read from its start).
    Raises :class:`YamlError` (a :class:`ConfigError` and a ``yaml.YAMLError``) with one
    line ``source:line:column: what`` for text over :data:`MAX_BYTES`, bad encoding,
    syntax errors, aliases, nesting deeper than :data:`MAX_DEPTH` and numbers out of range.
    """
    data = text_or_stream
    if source is None:
        source = str(getattr(data, 'name', None) or '<text>')
    if not isinstance(data, (str, bytes)):
        data = _read_limited(data, source)
    elif len(data) > MAX_BYTES or (isinstance(data, str) and len(
            data.encode('utf-8', 'surrogatepass')) > MAX_BYTES):
        raise _too_large(source)
    text = _decode(data, source) if isinstance(data, bytes) else data
    try:
        return _parse(text)
    except yaml.YAMLError as exc:
        raise YamlError(_yaml_message(exc, text, source)) from None
    except UnicodeEncodeError as exc:
        raise YamlError(f'{_where(source, *_line_col(text, exc.start))}: not valid YAML: '
                        f'unacceptable character {text[exc.start]!r} ({exc.reason})') from None
    except RecursionError:
        raise YamlError(f'{source}: not valid YAML: nested too deep (allowed: at most '
                        f'{MAX_DEPTH} levels)') from None


def config_dirs():
    """
    Folders searched for presets, in order.

    ``GEAR_DYN_CONFIG_PATH`` (os.pathsep-separated), the ``config/`` folder of a source
    checkout, ``share/gear_dyn_ros/config`` under every AMENT_PREFIX_PATH entry and under the
    Python prefix (where colcon and pip install it).
    """
    dirs = [Path(d) for d in os.environ.get('GEAR_DYN_CONFIG_PATH', '').split(os.pathsep) if d]
    here = Path(__file__).resolve()
    dirs.append(here.parents[2] / 'config')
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
                with open(f, 'rb') as fh:
                    head = load_yaml(fh, str(f))
            except (OSError, ConfigError):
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


def read_raw(name_or_path):
    """
    Return ``(path, raw)``: a gear-pair file (path or preset name) read, not yet validated.

    The YAML limits of :func:`load_yaml` apply; an unreadable file raises ConfigError.
    """
    path = resolve(name_or_path)
    try:
        with open(path, 'rb') as fh:
            return path, load_yaml(fh, str(path))
    except OSError as exc:
        raise ConfigError(f'{path}: cannot be read ({exc.strerror})') from None


def load_config(name_or_path, overrides=()):
    """
    Load, override and validate a gear-pair file.

    Parameters
    ----------
    name_or_path : path of a YAML file or a preset name.
    overrides : iterable of ``'dotted.key=value'`` strings (value parsed as YAML) or of
        ``(key, value)`` pairs, applied before validation.
    """
    path, raw = read_raw(name_or_path)
    cfg = apply_overrides(raw, overrides)
    return validate_config(cfg, source=str(path))


def parse_override(text):
    """
    Split ``'key=value'`` into the key and the YAML-parsed value.

    The value goes through the same limits as a file (:func:`load_yaml`); the key must be
    a dotted name without empty parts.
    """
    if not isinstance(text, str) or '=' not in text:
        raise ConfigError(f'--set: {_short(text)} is not KEY=VALUE')
    key, value = text.split('=', 1)
    key = key.strip()
    _check_key(key)
    parsed = load_yaml(value, f'--set {_key(key)}') if value.strip() else ''
    return key, parsed


def _check_key(key):
    if not isinstance(key, str) or not key or any(not p for p in key.split('.')):
        raise ConfigError(f'--set: key {_short(key)} is not a dotted name (e.g. '
                          'pinion.inertia)')
    if not key.isprintable() or len(key) > 200:
        raise ConfigError(f'--set: key {_short(key)}: allowed: printable, at most 200 '
                          'characters')


def apply_overrides(cfg, overrides):
    """Copy of ``cfg`` with each dotted-key override set (keys are checked later)."""
    cfg = copy.deepcopy(cfg) if isinstance(cfg, dict) else cfg
    for item in overrides:
        if isinstance(item, str):
            key, value = parse_override(item)
        else:
            try:
                key, value = item
            except (TypeError, ValueError):
                raise ConfigError(f'--set: {_short(item)} is not KEY=VALUE or a (key, value) '
                                  'pair') from None
            _check_key(key)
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
            raise ConfigError(f'{key}.mean: invalid value {_short(mean)}; allowed: a finite '
                              'number > 0')
        out['mean'] = float(mean)
    for part in ('cos', 'sin'):
        coeffs = value.get(part, [])
        if coeffs is None:
            coeffs = []
        if not isinstance(coeffs, list) or len(coeffs) > MAX_HARMONICS or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                for c in coeffs):
            raise ConfigError(f'{key}.{part}: invalid value {_short(coeffs)}; allowed: a list '
                              f'of at most {MAX_HARMONICS} finite numbers (harmonics 1, 2, ...)')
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
            raise ConfigError(f'{_key(key)}: unknown key; allowed: '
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


def check_plain(value, key='', depth=0):
    """
    Refuse anything but plain data: what YAML with :class:`Loader` gives and JSON can hold.

    Mappings (keys str, int, float, bool or None), lists, str, bool, None, numbers within
    float range (non-finite floats only outside the free keys), nested at most
    :data:`MAX_DEPTH` deep.  Raises :class:`ConfigError` naming the key.
    """
    name = key or 'config'
    free = key.split('.', 1)[0] in FREE_KEYS
    if isinstance(value, (dict, list, tuple)):
        if depth >= MAX_DEPTH:
            raise ConfigError(f'{name}: nested deeper than {MAX_DEPTH} levels; allowed: at '
                              f'most {MAX_DEPTH}')
        if isinstance(value, dict):
            for k, v in value.items():
                if k is not None and not isinstance(k, (str, int, float)):
                    raise ConfigError(f'{name}: key {_short(k)} of type {type(k).__name__}; '
                                      'allowed: strings and numbers')
                check_plain(k, f'{name}.key', depth + 1)
                check_plain(v, f'{key}.{_key(k)}' if key else _key(k), depth + 1)
        else:
            for i, v in enumerate(value):
                check_plain(v, f'{name}[{i}]', depth + 1)
        return
    if value is None or isinstance(value, (bool, str)):
        return
    if isinstance(value, int):
        if abs(value) > _FLOAT_MAX:
            raise ConfigError(f'{name}: invalid value (an integer of {value.bit_length()} '
                              f'bits); allowed: numbers within float range (magnitude <= '
                              f'{_FLOAT_MAX:.4g})')
        return
    if isinstance(value, float):
        if free and not math.isfinite(value):
            raise ConfigError(f'{name}: invalid value {value!r}; allowed: finite numbers')
        return
    raise ConfigError(f'{name}: invalid value {_short(value)} of type {type(value).__name__}; '
                      'allowed: plain YAML data (mappings, lists, strings, numbers, booleans, '
                      'null)')


def series_minimum(mean, cos, sin, n=STIFFNESS_GRID):
    """
    Smallest value of ``mean + sum cos_j cos(j phi) + sin_j sin(j phi)`` over a period.

    Evaluated on ``n`` equally spaced phases (an inverse real FFT); returns ``(value,
    phase)`` with the phase in radians, value inf or nan when it overflows.
    """
    h = max(len(cos), len(sin))
    spec = np.zeros(n // 2 + 1, dtype=complex)
    spec[0] = mean * n
    with np.errstate(all='ignore'):
        spec[1:len(cos) + 1] += np.asarray(cos, dtype=float) * (n / 2)
        spec[1:len(sin) + 1] -= 1j * np.asarray(sin, dtype=float) * (n / 2)
        values = np.fft.irfft(spec, n) if h else np.full(n, float(mean))
    if not np.all(np.isfinite(values)):
        return float('nan'), 0.0
    i = int(np.argmin(values))
    return float(values[i]), 2 * math.pi * i / n


def _check_positive(series, key, mean, label, unit=''):
    """Refuse a stiffness series that is not > 0 over the whole mesh period."""
    low, phase = series_minimum(mean, series['cos'], series['sin'])
    what = f'{key}: {label}'
    if not math.isfinite(low):
        raise ConfigError(f'{what} overflows float range; allowed: coefficients whose sum is '
                          'representable')
    if low <= 0:
        raise ConfigError(f'{what} falls to {low:.6g}{unit} at mesh phase '
                          f'{phase / (2 * math.pi):.4f} periods ({math.degrees(phase):.1f} '
                          'deg); allowed: a stiffness > 0 over the whole mesh period')


def validate_config(cfg, source='config'):
    """Validate a loaded (nested dict) configuration; returns it normalized."""
    if not isinstance(cfg, dict):
        raise ConfigError(f'{source}: expected a YAML mapping at the top level, got '
                          f'{type(cfg).__name__}')
    check_plain(cfg)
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
                raise ConfigError(f'flanks.{_key(name)}: unknown key; allowed: forward, '
                                  'reverse')
            if not isinstance(flank, dict):
                raise ConfigError(f'flanks.{name}: invalid value {_short(flank)}; allowed: a '
                                  'mapping with stiffness and transmission_error')
            for k in flank:
                if k not in ('stiffness', 'transmission_error'):
                    raise ConfigError(f'flanks.{name}.{_key(k)}: unknown key; allowed: '
                                      'stiffness, transmission_error')
            out['flanks'][name] = {
                'stiffness': _series(flank.get('stiffness'), f'flanks.{name}.stiffness', True),
                'transmission_error': _series(flank.get('transmission_error', {}),
                                              f'flanks.{name}.transmission_error', False),
            }
            stiff = out['flanks'][name]['stiffness']
            _check_positive(stiff, f'flanks.{name}.stiffness', stiff['mean'],
                            'K_m = mean + harmonics', ' N/m')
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
        _check_positive(out['stiffness'], 'stiffness', 1.0, 'K bar = 1 + harmonics')
        _check_positive(out['backside_stiffness'], 'backside_stiffness',
                        out['backside_stiffness']['mean'], 'mean + harmonics')
    else:
        raise ConfigError(f"model: invalid value {_short(model)}; allowed: 'physical', "
                          "'dimensionless'")
    out['model'] = model
    for k in FREE_KEYS:
        if k in cfg:
            out[k] = cfg[k]
    return out
