"""
Calibration targets: what a sweep should show, read from a file, and how far a sweep is off.

Two sources of targets:

- a documented YAML file (``format: gear_dyn_ros.targets/1``, e.g.
  ``config/targets/paper_table2.yaml``): a list of features, each with a weight, and
  optional priors;
- the ``events.csv`` (optionally with ``summary.csv``) that ``gear-dyn sweep`` or
  ``gear-dyn analyze`` wrote for a measured or simulated run: every separation / backside
  band of it becomes a band feature; with ``summary.csv`` its jumps, its peak of lambda bar
  per direction and its periods are targets too.

Feature kinds (YAML ``kind``)::

    band     contact (separation|backside), direction (up|down), label, start and end
             {omega, dte_min, dte_max} in sweep order (dte_* optional)
    no_band  contact, direction, [omega: [LO, HI]]: no frequency with that contact
    jump     direction, omega: a jump of the response between omega and the next frequency
    peak     direction, omega: [LO, HI], dte_max and/or dte_min (and optionally at: W of the
             peak): the largest lambda bar (smallest) in that range
    period   direction, omega, period (0: none up to period_max)

Every feature may have ``weight`` (default 1) and tolerances ``tol_omega`` (default
:data:`TOL_OMEGA` = 0.01) and ``tol_dte`` (default :data:`TOL_DTE` = 0.1): a residual is
(fitted - target) / tolerance, so residual 1 is one tolerance off, and the cost is the sum
of weight x residual^2 over every row.  A band of the targets that the sweep does not have
gets residual :data:`MISSING` plus how far lambda bar stays from the contact's edge inside
the band's range (in tol_dte), so the cost still says which candidate comes closer to
having it; a band the sweep has and the targets do not (files that list every band,
``extra_bands: penalize``, the default for YAML) costs :data:`EXTRA`.

Contact rule (``contact_rule``): ``inclusive`` (a frequency separates when any of its time
is spent with |u| <= 1, as events.csv counts it; the default) or ``exclusive`` (the paper's
Tables 2 and 3: a frequency whose minimum passes lambda bar = -1 is backside contact only,
not separation; separation bands end where backside contact begins).

Priors (``priors``, on the dimensionless model of the candidate): ``harmonic_ratio``
(series stiffness|transmission_error, harmonics [i, j], ratio R, sigma S: residual
ln(A_i / (R A_j)) / S, A_j the amplitude hypot(cos_j, sin_j)) and ``small_harmonics``
(series, from N, sigma S: residual sqrt(sum_{j >= N} A_j^2) / S).
"""

import csv
from dataclasses import dataclass, field
import json
import math
from pathlib import Path

import numpy as np

from .contact import event_rows, jump_rows
from ..core.config import config_dirs, load_yaml
from ..core.errors import ConfigError

FORMAT = 'gear_dyn_ros.targets/1'
CONTACTS = ('separation', 'backside')
DIRECTIONS = ('up', 'down')
KINDS = ('band', 'no_band', 'jump', 'peak', 'period')
#: Default tolerance of a band edge or jump frequency (W).
TOL_OMEGA = 0.01
#: Default tolerance of a lambda bar value (units of the half backlash b).
TOL_DTE = 0.1
#: Residual of each value of a band (or jump, period) the sweep does not have.
MISSING = 5.0
#: Residual of a band the sweep has and the targets do not (``extra_bands: penalize``).
EXTRA = 3.0
#: Largest events.csv / summary.csv read (bytes).
MAX_CSV_BYTES = 64 * 1024 * 1024
_EDGE_KEYS = ('omega', 'dte_min', 'dte_max')
#: Version of the residual rules (part of a calibration cache's key: a change of the rules
#: makes old cached costs stale).
RULES_VERSION = 2
_PRIOR_KINDS = ('harmonic_ratio', 'small_harmonics')
_SERIES = ('stiffness', 'transmission_error')


@dataclass
class Targets:
    """Validated targets: the features, priors and what they were read from."""

    name: str
    features: list
    flank: str = None
    omega: tuple = None
    contact_rule: str = 'inclusive'
    extra_bands: str = 'ignore'
    priors: list = field(default_factory=list)
    source: str = ''
    path: str = ''

    def omega_range(self):
        """Return (lowest, highest) W any feature names, or None without one."""
        ws = []
        for f in self.features:
            for edge in ('start', 'end'):
                if f.get(edge):
                    ws.append(f[edge]['omega'])
            for k in ('omega', 'range'):
                v = f.get(k)
                if isinstance(v, (list, tuple)):
                    ws += list(v)
                elif v is not None:
                    ws.append(v)
        return (min(ws), max(ws)) if ws else None

    def as_dict(self):
        """Plain data (for report and result metadata)."""
        return {'name': self.name, 'path': self.path, 'flank': self.flank,
                'omega': list(self.omega) if self.omega else None,
                'contact_rule': self.contact_rule, 'extra_bands': self.extra_bands,
                'features': self.features, 'priors': self.priors, 'source': self.source}


def _err(where, key, value, allowed):
    return ConfigError(f'{where}: {key}: invalid value {value!r}; allowed: {allowed}')


def _number(where, key, value, low=None, positive=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(
        value) and (low is None or value >= low) and (not positive or value > 0)
    if not ok:
        bound = f' >= {low}' if low is not None else ''
        allowed = 'a finite number' + (' > 0' if positive else bound)
        raise _err(where, key, value, allowed)
    return float(value)


def _choice(where, key, value, choices):
    if value not in choices:
        raise _err(where, key, value, ', '.join(choices))
    return value


def _check_keys(where, item, allowed):
    for k in item:
        if k not in allowed:
            raise ConfigError(f'{where}: {k}: unknown key; allowed: {", ".join(allowed)}')


def _edge(where, value):
    if not isinstance(value, dict) or 'omega' not in value:
        raise _err(where, 'point', value, 'a mapping {omega, dte_min, dte_max} (dte_* '
                   'optional)')
    _check_keys(where, value, _EDGE_KEYS)
    return {k: _number(where, k, value[k], positive=(k == 'omega')) for k in _EDGE_KEYS
            if value.get(k) is not None}


def _range(where, value):
    if (not isinstance(value, (list, tuple)) or len(value) != 2):
        raise _err(where, 'omega', value, '[LO, HI] with 0 < LO < HI')
    lo, hi = (_number(where, 'omega', v, positive=True) for v in value)
    if not lo < hi:
        raise _err(where, 'omega', value, '[LO, HI] with 0 < LO < HI')
    return [lo, hi]


_COMMON = ('kind', 'label', 'note', 'weight', 'tol_omega', 'tol_dte')
_FEATURE_KEYS = {
    'band': _COMMON + ('contact', 'direction', 'start', 'end'),
    'no_band': _COMMON + ('contact', 'direction', 'omega'),
    'jump': _COMMON + ('direction', 'omega'),
    'peak': _COMMON + ('direction', 'omega', 'dte_max', 'dte_min', 'at'),
    'period': _COMMON + ('direction', 'omega', 'period'),
}


def check_feature(item, where='feature'):
    """Validate one feature mapping; returns it normalized (defaults filled in)."""
    if not isinstance(item, dict):
        raise _err(where, 'feature', item, 'a mapping with kind: ' + ', '.join(KINDS))
    kind = _choice(where, 'kind', item.get('kind'), KINDS)
    _check_keys(where, item, _FEATURE_KEYS[kind])
    out = {'kind': kind, 'label': str(item.get('label', '')),
           'direction': _choice(where, 'direction', item.get('direction'), DIRECTIONS),
           'weight': _number(where, 'weight', item.get('weight', 1.0), low=0.0),
           'tol_omega': _number(where, 'tol_omega', item.get('tol_omega', TOL_OMEGA),
                                positive=True),
           'tol_dte': _number(where, 'tol_dte', item.get('tol_dte', TOL_DTE), positive=True)}
    if item.get('note'):
        out['note'] = str(item['note'])
    if kind in ('band', 'no_band'):
        out['contact'] = _choice(where, 'contact', item.get('contact'), CONTACTS)
    if kind == 'band':
        out['start'] = _edge(f'{where}.start', item.get('start'))
        out['end'] = _edge(f'{where}.end', item.get('end'))
        lo, hi = sorted((out['start']['omega'], out['end']['omega']))
        up = out['direction'] == 'up'
        if (out['start']['omega'] > out['end']['omega']) == up and lo != hi:
            raise ConfigError(f'{where}: start {out["start"]["omega"]} and end '
                              f'{out["end"]["omega"]} are not in sweep order for direction '
                              f'{out["direction"]} (start < end sweeping up, > sweeping down)')
    elif kind == 'no_band':
        if item.get('omega') is not None:
            out['range'] = _range(where, item['omega'])
    elif kind in ('jump', 'period'):
        out['omega'] = _number(where, 'omega', item.get('omega'), positive=True)
        if kind == 'period':
            p = item.get('period')
            if not isinstance(p, int) or isinstance(p, bool) or p < 0:
                raise _err(where, 'period', p, 'an integer >= 0 (0: none found)')
            out['period'] = p
    elif kind == 'peak':
        out['range'] = _range(where, item.get('omega'))
        for k in ('dte_max', 'dte_min', 'at'):
            if item.get(k) is not None:
                out[k] = _number(where, k, item[k], positive=(k == 'at'))
        if 'dte_max' not in out and 'dte_min' not in out:
            raise ConfigError(f'{where}: a peak needs dte_max and/or dte_min')
    return out


def check_prior(item, where='prior'):
    """Validate one prior mapping; returns it normalized."""
    if not isinstance(item, dict):
        raise _err(where, 'prior', item, 'a mapping with kind: ' + ', '.join(_PRIOR_KINDS))
    kind = _choice(where, 'kind', item.get('kind'), _PRIOR_KINDS)
    keys = ('kind', 'series', 'sigma', 'weight', 'note') + (
        ('harmonics', 'ratio') if kind == 'harmonic_ratio' else ('from',))
    _check_keys(where, item, keys)
    out = {'kind': kind, 'series': _choice(where, 'series', item.get('series'), _SERIES),
           'sigma': _number(where, 'sigma', item.get('sigma'), positive=True),
           'weight': _number(where, 'weight', item.get('weight', 1.0), low=0.0)}
    if item.get('note'):
        out['note'] = str(item['note'])
    if kind == 'harmonic_ratio':
        h = item.get('harmonics')
        if (not isinstance(h, list) or len(h) != 2 or not all(
                isinstance(j, int) and not isinstance(j, bool) and j >= 1 for j in h)
                or h[0] == h[1]):
            raise _err(where, 'harmonics', h, '[i, j], two different harmonics >= 1')
        out['harmonics'] = list(h)
        out['ratio'] = _number(where, 'ratio', item.get('ratio'), positive=True)
    else:
        n = item.get('from')
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise _err(where, 'from', n, 'a harmonic number >= 1')
        out['from'] = n
    return out


def load_targets(path):
    """
    Read targets from a YAML file, an ``events.csv`` or a sweep/analyze result folder.

    A folder (or a file named ``*.csv``) is read with :func:`targets_from_events`;
    anything else must be a YAML file of format :data:`FORMAT`.  A bare name that is no
    file (e.g. ``paper_table2``) is looked up in ``targets/`` of the config folders.  Raises
    :class:`ConfigError` naming the file and the key.
    """
    p = Path(path)
    if not p.exists() and p.suffix == '' and len(p.parts) == 1:
        for d in config_dirs():  # a shipped target set by name, e.g. paper_table2
            if (d / 'targets' / f'{p.name}.yaml').is_file():
                p = d / 'targets' / f'{p.name}.yaml'
                break
    if p.is_dir() or p.suffix.lower() == '.csv':
        return targets_from_events(p)
    try:
        with open(p, 'rb') as fh:
            raw = load_yaml(fh, str(p))
    except OSError as exc:
        raise ConfigError(f'{p}: cannot be read ({exc.strerror})') from None
    return targets_from_mapping(raw, str(p))


def targets_from_mapping(raw, where='targets'):
    """Validate a targets mapping (the YAML's content); returns :class:`Targets`."""
    if not isinstance(raw, dict):
        raise ConfigError(f'{where}: expected a mapping with format: {FORMAT}')
    _check_keys(where, raw, ('format', 'name', 'source', 'flank', 'omega', 'contact_rule',
                             'extra_bands', 'features', 'priors', 'notes'))
    if raw.get('format') != FORMAT:
        raise _err(where, 'format', raw.get('format'), FORMAT)
    flank = raw.get('flank')
    if flank is not None:
        _choice(where, 'flank', flank, ('forward', 'reverse'))
    omega = raw.get('omega')
    if omega is not None:
        if not isinstance(omega, list) or len(omega) != 3:
            raise _err(where, 'omega', omega, '[START, STOP, STEP]')
        omega = tuple(_number(where, 'omega', v, positive=True) for v in omega)
        if omega[1] <= omega[0]:
            raise _err(where, 'omega', list(omega), '[START, STOP, STEP] with START < STOP')
    features = raw.get('features')
    if not isinstance(features, list) or not features:
        raise _err(where, 'features', features, 'a non-empty list of features')
    feats = [check_feature(f, f'{where}: features[{i}]') for i, f in enumerate(features)]
    priors = raw.get('priors') or []
    if not isinstance(priors, list):
        raise _err(where, 'priors', priors, 'a list of priors')
    return Targets(
        name=str(raw.get('name', Path(where).stem)), features=feats, flank=flank,
        omega=omega,
        contact_rule=_choice(where, 'contact_rule', raw.get('contact_rule', 'inclusive'),
                             ('inclusive', 'exclusive')),
        extra_bands=_choice(where, 'extra_bands', raw.get('extra_bands', 'penalize'),
                            ('penalize', 'ignore')),
        priors=[check_prior(p, f'{where}: priors[{i}]') for i, p in enumerate(priors)],
        source=' '.join(str(raw.get('source', '')).split()), path=str(where))


def _read_csv(path):
    p = Path(path)
    try:
        if p.stat().st_size > MAX_CSV_BYTES:
            raise ConfigError(f'{p}: larger than {MAX_CSV_BYTES} bytes')
        with open(p, newline='') as fh:
            return list(csv.DictReader(fh))
    except OSError as exc:
        raise ConfigError(f'{p}: cannot be read ({exc.strerror})') from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(f'{p}: not a CSV table ({exc})') from None


def _cell(path, i, row, key):
    try:
        v = float(row[key])
    except (KeyError, TypeError, ValueError):
        raise ConfigError(f'{path}: row {i + 2}: {key}: invalid value {row.get(key)!r}; '
                          'allowed: a number') from None
    if not math.isfinite(v):
        raise ConfigError(f'{path}: row {i + 2}: {key}: invalid value {v!r}; allowed: a '
                          'finite number')
    return v


def targets_from_events(path, summary=None):
    """
    Targets from a sweep's or a bag analysis's ``events.csv`` (and ``summary.csv``).

    ``path`` is the events.csv or its folder; ``summary`` the summary.csv (default: the one
    beside events.csv, when there is one).  Every event row is a band (contact rule
    inclusive, as events.csv counts it); with a summary, each direction's jumps, the
    peak lambda bar (max and min over the run, and the W of the max) and the response
    period at every tenth frequency are targets too.  The grid is the run's (result.json's
    ``omega``, else the summary's frequencies).
    """
    p = Path(path)
    events = p / 'events.csv' if p.is_dir() else p
    folder = events.parent
    if summary is None and (folder / 'summary.csv').is_file():
        summary = folder / 'summary.csv'
    rows = _read_csv(events)
    feats = []
    for i, r in enumerate(rows):
        d, kind = r.get('direction'), r.get('kind')
        where = f'{events}: row {i + 2}'
        item = {'kind': 'band', 'contact': kind, 'direction': d, 'label': f'#{i + 1}',
                'start': {k: _cell(events, i, r, f'start_{k}') for k in _EDGE_KEYS},
                'end': {k: _cell(events, i, r, f'end_{k}') for k in _EDGE_KEYS}}
        feats.append(check_feature(item, where))
    omega = None
    meta = folder / 'result.json'
    if meta.is_file():
        try:
            grid = json.loads(meta.read_text()).get('omega')
        except (OSError, ValueError):
            grid = None
        if isinstance(grid, list) and len(grid) == 3:
            omega = tuple(float(v) for v in grid)
    if summary is not None:
        srows = _read_csv(summary)
        by_dir = {}
        for i, r in enumerate(srows):
            d = r.get('direction')
            if d not in DIRECTIONS:
                raise _err(f'{summary}: row {i + 2}', 'direction', d, 'up, down')
            by_dir.setdefault(d, []).append(
                (_cell(summary, i, r, 'omega'), _cell(summary, i, r, 'dte_min'),
                 _cell(summary, i, r, 'dte_max'), float(r['period']) if r.get('period')
                 else math.nan))
        for d, vals in by_dir.items():
            w, lo, hi, per = (np.array(c) for c in zip(*vals))
            for j in jump_rows(d, w, lo, hi):
                feats.append(check_feature({'kind': 'jump', 'direction': d,
                                            'omega': j['omega_before']}))
            k = int(np.argmax(hi))
            span = [float(w.min()), float(w.max())]
            if span[0] < span[1]:
                feats.append(check_feature({'kind': 'peak', 'direction': d, 'omega': span,
                                            'dte_max': float(hi[k]), 'at': float(w[k]),
                                            'dte_min': float(lo.min())}))
            for i in range(0, w.size, 10):
                if np.isfinite(per[i]):
                    feats.append(check_feature({'kind': 'period', 'direction': d,
                                                'omega': float(w[i]),
                                                'period': int(per[i]), 'weight': 0.2}))
        if omega is None and len(srows) > 1:
            ws = np.unique([v[0] for vals in by_dir.values() for v in vals])
            omega = (float(ws[0]), float(ws[-1]), float(np.median(np.diff(ws))))
    if not feats:
        raise ConfigError(f'{events}: no separation or backside band (and no summary.csv '
                          'beside it): nothing to fit')
    return Targets(name=f'events of {folder.name or events.name}', features=feats,
                   omega=omega, contact_rule='inclusive', extra_bands='penalize',
                   source=str(events), path=str(events))


# ----------------------------------------------------------------------------------------
# Features of a sweep and residuals


def bands(result, contact_rule='inclusive'):
    """
    Return the separation / backside bands of one :class:`SweepResult`, in sweep order.

    Rows as :func:`~gear_dyn_ros.analysis.contact.event_rows`; with ``contact_rule``
    'exclusive' a frequency with backside contact does not count as separating.
    """
    s = result.stats
    sep = np.asarray(s['frac_separation'], dtype=float)
    back = np.asarray(s['frac_backside'], dtype=float)
    if contact_rule == 'exclusive':
        sep = np.where(back > 0, 0.0, sep)
    return event_rows(result.direction, result.omega, s['dte_min'], s['dte_max'], sep, back)


def _edge_value(row, edge, key):
    return float(row[f'{edge}_{key}'])


def _proximity(result, contact, lo, hi):
    """How far (units of b) lambda bar stays from the contact's edge within [lo, hi]."""
    inside = (result.omega >= lo - 1e-9) & (result.omega <= hi + 1e-9)
    if not np.any(inside):
        return 0.0
    low = float(np.min(result.stats['dte_min'][inside]))
    return max(0.0, low - (1.0 if contact == 'separation' else -1.0))


#: Costs (in W) of the band alignment: a target band left unmatched, a found band skipped.
_UNMATCHED_W = 0.5
_SKIPPED_W = 0.02


def _match(targets_bands, found, direction):
    """
    Align the target bands with spans of consecutive found bands, both in sweep order.

    ``targets_bands``: [(index, feature)] of one (contact, direction), ``found``: that
    sweep's rows in sweep order.  A span i..j (fragments of one band, e.g. split by a
    frequency of backside contact) gives the start of band i and the end of band j.  The
    alignment is monotone (bands keep their order) and minimizes the sum of |start error|
    + |end error| (W) plus :data:`_UNMATCHED_W` per target band left unmatched and
    :data:`_SKIPPED_W` per found band matched to nothing (dynamic programming, exact).
    Returns {feature index: (i, j)} and the set of found indices used.
    """
    sign = 1.0 if direction == 'up' else -1.0
    items = sorted(targets_bands, key=lambda kf: sign * kf[1]['start']['omega'])
    n_t, n_f = len(items), len(found)
    inf = math.inf
    # best[t][i]: cost of aligning the first t targets with the first i found bands.
    best = [[inf] * (n_f + 1) for _ in range(n_t + 1)]
    back = [[None] * (n_f + 1) for _ in range(n_t + 1)]
    best[0][0] = 0.0
    for t in range(n_t + 1):
        for i in range(n_f + 1):
            c = best[t][i]
            if c == inf:
                continue
            if i < n_f and c + _SKIPPED_W < best[t][i + 1]:  # skip found band i
                best[t][i + 1], back[t][i + 1] = c + _SKIPPED_W, ('skip', t, i)
            if t < n_t:
                if c + _UNMATCHED_W < best[t + 1][i]:  # target t unmatched
                    best[t + 1][i], back[t + 1][i] = c + _UNMATCHED_W, ('miss', t, i)
                f = items[t][1]
                for j in range(i, n_f):  # target t takes the span i..j
                    cost_ = c + abs(found[i]['start_omega'] - f['start']['omega']) + abs(
                        found[j]['end_omega'] - f['end']['omega'])
                    if cost_ < best[t + 1][j + 1]:
                        best[t + 1][j + 1], back[t + 1][j + 1] = cost_, ('span', t, i)
    out, used = {}, set()
    t, i = n_t, n_f
    while (t, i) != (0, 0):
        step, t0, i0 = back[t][i]
        if step == 'span':
            out[items[t0][0]] = (i0, i - 1)
            used.update(range(i0, i))
        t, i = t0, i0
    return out, used


def _name(f, *parts):
    label = f" {f['label']}" if f.get('label') else ''
    head = f"{f.get('contact', f['kind'])} {f['direction']}{label}"
    return ' '.join((head,) + tuple(str(p) for p in parts if p))


def _row(feature, target, fitted, residual, weight):
    return {'feature': feature, 'target': float(target), 'fitted': float(fitted),
            'residual': float(residual), 'weight': float(weight)}


def _nearest(result, w):
    if result.omega.size == 0:
        return None
    i = int(np.argmin(np.abs(result.omega - w)))
    return i


def residual_rows(targets, results):
    """
    Rows {feature, target, fitted, residual, weight} of every feature of ``targets``.

    ``results`` maps direction to :class:`SweepResult`.  Residuals are normalized by the
    feature's tolerance (see the module doc); fitted is nan where the sweep lacks the
    feature.
    """
    rows = []
    found = {(c, d): [] for c in CONTACTS for d in DIRECTIONS}
    for d, r in results.items():
        for e in bands(r, targets.contact_rule):
            found[(e['kind'], d)].append(e)
    wanted = {(c, d): [] for c in CONTACTS for d in DIRECTIONS}
    for k, f in enumerate(targets.features):
        if f['kind'] == 'band':
            wanted[(f['contact'], f['direction'])].append((k, f))
    matches, used = {}, {key: set() for key in found}
    for key, items in wanted.items():
        m, u = _match(items, found[key], key[1])
        matches.update({k: (key, ij) for k, ij in m.items()})
        used[key] = u
    for k, f in enumerate(targets.features):
        d = f['direction']
        r = results.get(d)
        w = f['weight']
        if f['kind'] == 'band':
            hit = matches.get(k)
            lo, hi = sorted((f['start']['omega'], f['end']['omega']))
            miss = MISSING + (_proximity(r, f['contact'], lo, hi) / f['tol_dte']
                              if r is not None else 0.0)
            for edge in ('start', 'end'):
                for key in _EDGE_KEYS:
                    if key not in f[edge]:
                        continue
                    tol = f['tol_omega'] if key == 'omega' else f['tol_dte']
                    target = f[edge][key]
                    if hit is None:
                        rows.append(_row(_name(f, edge, key), target, math.nan, miss, w))
                        continue
                    (key_, (i, j)) = hit
                    e = found[key_][i if edge == 'start' else j]
                    fitted = _edge_value(e, edge, key)
                    rows.append(_row(_name(f, edge, key), target, fitted,
                                     (fitted - target) / tol, w))
        elif f['kind'] == 'no_band':
            n = 0
            if r is not None:
                lo, hi = f.get('range', (-math.inf, math.inf))
                for i, e in enumerate(found[(f['contact'], d)]):
                    a, b = sorted((e['start_omega'], e['end_omega']))
                    if b >= lo and a <= hi:
                        used[(f['contact'], d)].add(i)
                        inside = ((r.omega >= max(a, lo) - 1e-9)
                                  & (r.omega <= min(b, hi) + 1e-9))
                        n += int(np.count_nonzero(inside))
            rows.append(_row(_name(f, 'frequencies'), 0, n, n, w))
        elif f['kind'] == 'jump':
            jumps = [] if r is None else jump_rows(
                d, r.omega, r.stats['dte_min'], r.stats['dte_max'])
            if jumps:
                fitted = min((j['omega_before'] for j in jumps),
                             key=lambda v: abs(v - f['omega']))
                rows.append(_row(_name(f, f"at {f['omega']:g} omega"), f['omega'], fitted,
                                 (fitted - f['omega']) / f['tol_omega'], w))
            else:
                rows.append(_row(_name(f, f"at {f['omega']:g} omega"), f['omega'], math.nan,
                                 MISSING, w))
        elif f['kind'] == 'peak':
            lo, hi = f['range']
            inside = (np.zeros(0, bool) if r is None else
                      (r.omega >= lo - 1e-9) & (r.omega <= hi + 1e-9))
            for key, pick in (('dte_max', np.argmax), ('dte_min', np.argmin)):
                if key not in f:
                    continue
                if not np.any(inside):
                    rows.append(_row(_name(f, key), f[key], math.nan, MISSING, w))
                    if key == 'dte_max' and 'at' in f:
                        rows.append(_row(_name(f, 'at'), f['at'], math.nan, MISSING, w))
                    continue
                vals = r.stats[key][inside]
                i = int(pick(vals))
                rows.append(_row(_name(f, key), f[key], vals[i],
                                 (vals[i] - f[key]) / f['tol_dte'], w))
                if key == 'dte_max' and 'at' in f:
                    at = float(r.omega[inside][i])
                    rows.append(_row(_name(f, 'at'), f['at'], at,
                                     (at - f['at']) / f['tol_omega'], w))
        elif f['kind'] == 'period':
            i = None if r is None else _nearest(r, f['omega'])
            if i is None or abs(r.omega[i] - f['omega']) > f['tol_omega']:
                rows.append(_row(_name(f, f"at {f['omega']:g}"), f['period'],
                                 math.nan, MISSING, w))
            else:
                p = float(r.stats['period'][i])
                rows.append(_row(_name(f, f"at {f['omega']:g}"), f['period'], p,
                                 0.0 if p == f['period'] else 1.0, w))
    if targets.extra_bands == 'penalize':
        for key, items in found.items():
            for i, e in enumerate(items):
                if i in used[key]:
                    continue
                name = (f"extra {key[0]} {key[1]} {e['start_omega']:.4g}-"
                        f"{e['end_omega']:.4g}")
                rows.append(_row(name, 0, 1, EXTRA, 1.0))
    return rows


def amplitude(series_cos, series_sin, j):
    """Amplitude hypot(cos_j, sin_j) of harmonic ``j`` (1-based) of a series."""
    c = series_cos[j - 1] if j <= len(series_cos) else 0.0
    s = series_sin[j - 1] if j <= len(series_sin) else 0.0
    return math.hypot(c, s)


def prior_rows(priors, model):
    """Rows of the priors on a :class:`~gear_dyn_ros.core.model.Dimensionless` model."""
    rows = []
    for p in priors:
        cos, sin = ((model.stiffness_cos, model.stiffness_sin) if p['series'] == 'stiffness'
                    else (model.te_cos, model.te_sin))
        if p['kind'] == 'harmonic_ratio':
            i, j = p['harmonics']
            ai, aj = amplitude(cos, sin, i), amplitude(cos, sin, j)
            ratio = ai / aj if aj > 0 else math.inf
            res = (math.log(max(ratio, 1e-12) / p['ratio']) / p['sigma']
                   if math.isfinite(ratio) else MISSING)
            rows.append(_row(f"prior {p['series']} A{i} / A{j}", p['ratio'], ratio, res,
                             p['weight']))
        else:
            n = max(len(cos), len(sin))
            tail = math.sqrt(sum(amplitude(cos, sin, j) ** 2 for j in range(p['from'], n + 1)))
            rows.append(_row(f"prior {p['series']} harmonics >= {p['from']}", 0.0, tail,
                             tail / p['sigma'], p['weight']))
    return rows


def cost(rows):
    """Sum of weight x residual^2 over the rows."""
    return math.fsum(r['weight'] * r['residual'] ** 2 for r in rows)
