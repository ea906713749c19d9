"""
``gear-dyn calibrate``: fit the unknowns of a gear-pair file to reference data.

Reference data: the bands, jumps and peaks of the paper's Tables 2-3, or of the events.csv
of a measured run.

The unknowns (``--vary KEY=LO:HI``) are numeric keys of the gear-pair file; ``.N`` indexes a
list element (``stiffness.cos.0`` is harmonic 1; an index past the end pads the list with
zeros).  Each candidate is applied through the same override machinery as ``--set``
(:func:`gear_dyn_ros.core.config.apply_overrides` and ``validate_config``), swept up and
down on the grid with continuation, and scored by
:func:`gear_dyn_ros.analysis.targets.residual_rows` (+ the priors): cost = sum of weight x
residual^2, residual = (fitted - target) / tolerance.  A candidate the file's own checks
refuse (e.g. a stiffness that is not > 0 over the mesh period) costs :data:`INVALID_COST`.

Optimizer: :func:`scipy.optimize.differential_evolution`.  Why not CMA-ES: the cost is a
sum of band edges read off a discrete grid, so it is piecewise constant in the parameters
(steps of one grid step), with missing-band penalties that jump; it has no useful local
curvature for CMA-ES's covariance adaptation to learn, and CMA-ES's step-size control
stalls on plateaus.  Differential evolution needs only comparisons of costs, keeps a
population spread over the bounds (coexisting branches make the cost multimodal), is
seeded and deterministic, takes a map-like ``workers`` for parallel evaluation of a whole
generation (``updating='deferred'``), and ships with scipy, already a dependency; a CMA-ES
package (``cma``) would be a new one for no gain on such a cost.  The polish step
(L-BFGS-B) is off: gradients of a step function are zero.

Reproducible and resumable: the seed fixes the initial population (Latin hypercube) and
every trial vector; every evaluation is stored in an on-disk cache (JSON lines) keyed by
the problem (gear-pair file, unknowns, targets, grid, solver settings) and the exact
parameter values, so a second run with the same cache and seed evaluates nothing already
done, and a run with a larger ``--budget`` continues where the first stopped.  Stop
criteria: ``--budget`` evaluations (cached ones count: the same budget gives the same
result), scipy's population tolerance ``--tol``, or every residual within its tolerance.
"""

import argparse
import copy
import csv
import hashlib
import json
import math
from pathlib import Path
import sys
import time

import numpy as np
import yaml

from ..analysis import results as res
from ..analysis.targets import cost, load_targets, prior_rows, residual_rows, RULES_VERSION
from ..core.config import apply_overrides, MAX_HARMONICS, read_raw, validate_config
from ..core.errors import ConfigError, GearDynError
from ..core.model import dimensionless_model
from ..core.settings import flat_settings, split_settings

#: Cost of a candidate the gear-pair checks refuse (not representable, stiffness <= 0).
INVALID_COST = 1e6
CACHE_FORMAT = 'gear_dyn_ros.calibration_cache/1'
HISTORY_COLUMNS = ('evaluation', 'generation', 'cost', 'best_cost', 'status', 'cached')
FIT_COLUMNS = ('targets', 'feature', 'target', 'fitted', 'residual', 'weight')
#: Margin (W) around each target edge refined with ``--refine``.
REFINE_MARGIN = 0.03


# ----------------------------------------------------------------------------------------
# Unknowns


def parse_vary(text):
    """Split ``KEY=LO:HI`` into ``(key, lo, hi)``; ConfigError naming what is wrong."""
    if not isinstance(text, str) or '=' not in text:
        raise ConfigError(f'--vary: {text!r} is not KEY=LO:HI')
    key, _, span = text.partition('=')
    key = key.strip()
    if not key or any(not p for p in key.split('.')):
        raise ConfigError(f'--vary: key {key!r} is not a dotted name (e.g. stiffness.cos.0)')
    parts = span.split(':')
    if len(parts) != 2:
        raise ConfigError(f'--vary {key}: bounds {span!r} are not LO:HI')
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError(f'--vary {key}: bounds {span!r}: not numbers; allowed: LO:HI with '
                          'finite numbers LO < HI') from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigError(f'--vary {key}: bounds {span!r}: not finite; allowed: finite LO < '
                          'HI')
    if lo >= hi:
        raise ConfigError(f'--vary {key}: LO {lo!r} >= HI {hi!r}; allowed: LO < HI')
    return key, lo, hi


def _lookup(cfg, key):
    """Return ``(container_key, index, value)`` of a dotted key in a validated config."""
    node = cfg
    parts = key.split('.')
    for n, part in enumerate(parts):
        if isinstance(node, list):
            if not part.isdigit():
                raise ConfigError(f'--vary {key}: {part!r} indexes a list; allowed: 0, 1, ...')
            i = int(part)
            if n != len(parts) - 1:
                raise ConfigError(f'--vary {key}: a list element is a number, not a section')
            if i >= MAX_HARMONICS:
                raise ConfigError(f'--vary {key}: index {i}; allowed: at most '
                                  f'{MAX_HARMONICS - 1}')
            return '.'.join(parts[:-1]), i, node[i] if i < len(node) else 0.0
        if not isinstance(node, dict) or part not in node:
            hint = ''
            series = ('stiffness', 'transmission_error')
            if cfg.get('model') == 'physical' and parts[0] in series:
                hint = f' (a physical file: flanks.forward.{key} or flanks.reverse.{key})'
            raise ConfigError(f'--vary {key}: unknown key{hint}; allowed: a numeric key of '
                              'the gear-pair file, .N for a list element')
        node = node[part]
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise ConfigError(f'--vary {key}: not numeric (value {node!r}); allowed: a numeric '
                          'key of the gear-pair file')
    return key, None, float(node)


class Unknowns:
    """The varied keys, their bounds and start values, and the overrides of a candidate."""

    def __init__(self, cfg, specs):
        self.keys, self.bounds, self.start, self._where = [], [], [], []
        if not specs:
            raise ConfigError('--vary: give at least one KEY=LO:HI')
        for spec in specs:
            key, lo, hi = parse_vary(spec) if isinstance(spec, str) else spec
            if key in self.keys:
                raise ConfigError(f'--vary {key}: given twice')
            container, index, value = _lookup(cfg, key)
            self.keys.append(key)
            self.bounds.append((lo, hi))
            self.start.append(float(np.clip(value, lo, hi)))
            self._where.append((container, index))
        self._lists = {c: list(_lookup_list(cfg, c)) for c, i in self._where if i is not None}

    def overrides(self, x):
        """Return the ``(key, value)`` overrides that set the unknowns to ``x``."""
        out = []
        lists = copy.deepcopy(self._lists)
        for (container, index), v in zip(self._where, x):
            if index is None:
                out.append((container, float(v)))
            else:
                lst = lists[container]
                lst.extend([0.0] * (index + 1 - len(lst)))
                lst[index] = float(v)
        out += [(k, v) for k, v in lists.items()]
        return out

    def values(self, x):
        """Return {key: value} of a parameter vector."""
        return {k: float(v) for k, v in zip(self.keys, x)}


def _lookup_list(cfg, key):
    node = cfg
    for part in key.split('.'):
        node = node[part]
    return node


# ----------------------------------------------------------------------------------------
# The problem: one candidate -> cost and rows


def refined_grid(grid, targets, step, margin=REFINE_MARGIN):
    """Return ``grid`` with frequencies every ``step`` within ``margin`` of target edges."""
    ws = [np.asarray(grid, dtype=float)]
    lo, hi = float(np.min(grid)), float(np.max(grid))
    for f in targets.features:
        edges = [f[e]['omega'] for e in ('start', 'end') if f.get(e)]
        if f['kind'] == 'jump':
            edges.append(f['omega'])
        for w in edges:
            a, b = max(lo, w - margin), min(hi, w + margin)
            if a < b:
                ws.append(np.arange(a, b + step / 2, step))
    out = np.unique(np.round(np.concatenate(ws), 9))
    return out


class Problem:
    """Everything one evaluation needs, as plain picklable data (sent to the workers)."""

    def __init__(self, raw, source, unknowns, targets, grids, settings):
        self.raw, self.source, self.unknowns = raw, source, unknowns
        self.targets, self.grids, self.settings = targets, grids, settings

    def config(self, x):
        """Return the validated gear-pair configuration of candidate ``x``."""
        return validate_config(apply_overrides(self.raw, self.unknowns.overrides(x)),
                               self.source)

    def fingerprint(self):
        """Hash of what defines the problem (cache key prefix)."""
        integrator, sampling, window = self.settings
        data = {'format': CACHE_FORMAT, 'rules': RULES_VERSION, 'raw': self.raw,
                'keys': self.unknowns.keys,
                'targets': [t.as_dict() for t in self.targets],
                'grids': [[float(w) for w in g] for g in self.grids],
                'settings': dict(flat_settings(integrator, window),
                                 samples_per_mesh=sampling.samples_per_mesh,
                                 poincare_phase=sampling.poincare_phase)}
        text = json.dumps(res.plain_json(data), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def sweeps(self, x):
        """Return [(targets, model, {direction: SweepResult}), ...] of candidate ``x``."""
        from ..analysis.sweep import run_sweep

        cfg = self.config(x)
        out = []
        for t, grid in zip(self.targets, self.grids):
            model, _ = dimensionless_model(cfg, t.flank if cfg['model'] == 'physical'
                                           else None)
            results = {d: run_sweep(model, grid, d, self.settings) for d in ('up', 'down')}
            out.append((t, model, results))
        return out

    def evaluate(self, x):
        """Return the record of one candidate: cost, status and every residual row."""
        t0 = time.perf_counter()
        x = [float(v) for v in x]
        try:
            runs = self.sweeps(x)
        except (ConfigError, ArithmeticError, ValueError) as exc:
            return {'x': x, 'cost': INVALID_COST, 'status': 'invalid',
                    'message': ' '.join(str(exc).split())[:300], 'rows': [],
                    'seconds': time.perf_counter() - t0}
        rows = []
        partial = []
        for t, model, results in runs:
            for r in residual_rows(t, results) + prior_rows(t.priors, model):
                r['targets'] = t.name
                rows.append(r)
            partial += [f'{t.name} {d}: {r.message}' for d, r in results.items()
                        if r.status != 'complete']
        return {'x': x, 'cost': cost(rows), 'status': 'partial' if partial else 'ok',
                'message': '; '.join(partial)[:300], 'rows': rows,
                'seconds': time.perf_counter() - t0}


# ----------------------------------------------------------------------------------------
# Cache and optimizer


class Cache:
    """Evaluations on disk (JSON lines), keyed by the problem and the exact parameters."""

    def __init__(self, path, fingerprint):
        self.path = Path(path) if path else None
        self.fingerprint = fingerprint
        self.records = {}
        if self.path is not None and self.path.is_file():
            with open(self.path) as fh:
                for line in fh:
                    try:
                        rec = json.loads(line)
                    except ValueError:
                        continue  # a line cut off by an interrupted run
                    if isinstance(rec, dict) and rec.get('problem') == fingerprint:
                        for r in rec.get('rows', []):  # JSON null: not finite (nan)
                            for k in ('target', 'fitted', 'residual', 'weight'):
                                r[k] = math.nan if r.get(k) is None else float(r[k])
                        if rec.get('cost') is None:
                            rec['cost'] = math.inf
                        self.records[rec['key']] = rec

    def key(self, x):
        """Cache key of parameter vector ``x`` (exact float values)."""
        return hashlib.sha256((self.fingerprint + json.dumps(
            [float(v).hex() for v in x])).encode()).hexdigest()[:32]

    def get(self, x):
        """Return the stored record of ``x`` or None."""
        return self.records.get(self.key(x))

    def put(self, rec):
        """Store (and append to the file) one record."""
        rec = dict(rec, key=self.key(rec['x']), problem=self.fingerprint)
        self.records[rec['key']] = rec
        if self.path is not None:
            with open(self.path, 'a') as fh:
                fh.write(json.dumps(res.plain_json(rec)) + '\n')
                fh.flush()


class _Stop(Exception):
    pass


class Calibration:
    """Run differential evolution on a :class:`Problem` with a cache and an executor."""

    def __init__(self, problem, executor, cache, budget, seed=0, popsize=10, tol=0.01,
                 progress=False):
        self.problem, self.executor, self.cache = problem, executor, cache
        self.budget, self.seed, self.popsize, self.tol = budget, seed, popsize, tol
        self.history = []
        self.best = None
        self.generation = 0
        self.new_evaluations = 0
        self.stopped = ''
        from ..analysis.sweep import Progress

        n = len(problem.unknowns.keys)
        self.pop = max(5, popsize * n)
        self.bar = Progress(budget, progress, unit='evaluation', desc='calibrate')

    def _batch(self, xs):
        xs = [list(map(float, x)) for x in xs]
        room = self.budget - len(self.history)
        if room <= 0:
            raise _Stop('budget')
        xs_run = xs[:room]
        found = [self.cache.get(x) for x in xs_run]
        todo = [x for x, f in zip(xs_run, found) if f is None]
        fresh = self.executor.run(self.problem.evaluate, todo, self.bar.add,
                                  lambda i, rec: self.cache.put(rec)) if todo else []
        self.new_evaluations += len(todo)
        fresh = iter(fresh)
        out = []
        for x, f in zip(xs_run, found):
            cached = f is not None
            if cached:
                self.bar.add(1)
            else:
                f = next(fresh)
            self._record(f, cached)
            out.append(f['cost'])
        if len(xs_run) < len(xs):
            raise _Stop('budget')
        self.generation += 1
        return out

    def _record(self, rec, cached):
        if self.best is None or rec['cost'] < self.best['cost']:
            self.best = rec
        self.history.append({'evaluation': len(self.history) + 1,
                             'generation': self.generation, 'cost': rec['cost'],
                             'best_cost': self.best['cost'], 'status': rec['status'],
                             'cached': int(cached),
                             **self.problem.unknowns.values(rec['x'])})

    def _map(self, func, iterable):
        return self._batch(list(iterable))

    def _callback(self, intermediate_result):
        if self.best is not None and self.best['rows'] and all(
                abs(r['residual']) <= 1.0 for r in self.best['rows']):
            self.stopped = 'every residual within its tolerance'
            return True
        return False

    def run(self):
        """Optimize; returns the best record (also ``self.best``)."""
        from scipy.optimize import differential_evolution

        u = self.problem.unknowns
        # scipy rescales x0 to [0, 1] and refuses a round-off below 0: a start on a bound is
        # moved inside by 1e-9 of the range.
        x0 = [min(max(v, lo + 1e-9 * (hi - lo)), hi - 1e-9 * (hi - lo))
              for v, (lo, hi) in zip(u.start, u.bounds)]
        try:
            # x0: the start point is the first member of the initial population, so the
            # first row of the history is the cost of the file as given.
            result = differential_evolution(
                lambda x: self._batch([x])[0], u.bounds, x0=x0,
                popsize=max(1, math.ceil(self.pop / len(u.keys))),
                maxiter=max(1, self.budget // self.pop), tol=self.tol, atol=0.0,
                seed=self.seed, polish=False, updating='deferred', workers=self._map,
                init='latinhypercube', callback=self._callback)
            if not self.stopped:
                self.stopped = str(result.message)
        except _Stop:
            self.stopped = f'budget of {self.budget} evaluations'
        finally:
            self.bar.close()
        return self.best


# ----------------------------------------------------------------------------------------
# Outputs


def _write_csv(path, columns, rows):
    def write(fh):
        w = csv.DictWriter(fh, columns, extrasaction='ignore')
        w.writeheader()
        for r in rows:
            w.writerow({k: ('' if isinstance(v, float) and not math.isfinite(v) else v)
                        for k, v in r.items()})
    res.write_file(path, write)


def _notes(calib, values, targets, old_notes):
    names = '; '.join(f'{t.name} ({t.source or t.path}) on the {t.flank or "loaded"} flank'
                      for t in targets)
    fitted = ', '.join(f'{k} = {v:.6g}' for k, v in values.items())
    rows = calib.best['rows']
    worst = max((abs(r['residual']) for r in rows), default=math.nan)
    text = (f'CALIBRATED by gear-dyn calibrate to {names}: fitted {fitted} (differential '
            f'evolution, seed {calib.seed}, {len(calib.history)} evaluations, cost '
            f"{calib.best['cost']:.4g}, largest |residual| {worst:.3g} tolerances). These "
            'values reproduce the dynamic results named; they are a fit, not a physical '
            'estimate. Before calibration: ')
    return text + (str(old_notes).strip() if old_notes else '(no notes)')


def _target_marks(ax, t):
    """Mark the band edges (x: W, y: min and max lambda bar) of targets ``t`` on ``ax``."""
    style = {'up': {'color': 'tab:blue', 'marker': '^'},
             'down': {'color': 'tab:green', 'marker': 'v'}}
    labelled = set()
    for f in t.features:
        if f['kind'] != 'band':
            continue
        for edge in ('start', 'end'):
            p = f[edge]
            for k in ('dte_min', 'dte_max'):
                if k in p:
                    d = f['direction']
                    ax.plot([p['omega']], [p[k]], linestyle='none', markersize=7,
                            markerfacecolor='none', zorder=5, **style[d],
                            label=None if d in labelled else f'target, sweep {d}')
                    labelled.add(d)
            if 'dte_min' not in p and 'dte_max' not in p:
                ax.axvline(p['omega'], color=style[f['direction']]['color'], lw=0.6, ls=':')
    ax.legend(loc='upper right', fontsize='x-small')


def write_outputs(out, calib, targets, raw, source, elapsed, argv='', plots=True):
    """Write gear_pair.yaml, fit.csv, history.csv, the plots, best/ and report.md."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    problem = calib.problem
    best = calib.best
    values = problem.unknowns.values(best['x'])
    cfg = apply_overrides(raw, problem.unknowns.overrides(best['x']))
    cfg['notes'] = _notes(calib, values, targets, raw.get('notes'))
    validate_config(cfg, source)
    res.write_file(out / 'gear_pair.yaml', lambda fh: fh.write(
        f'# Written by gear-dyn calibrate from {source}\n' + yaml.safe_dump(
            res.plain_json(cfg), sort_keys=False, width=95, allow_unicode=True)))
    _write_csv(out / 'fit.csv', FIT_COLUMNS, best['rows'])
    _write_csv(out / 'history.csv', HISTORY_COLUMNS + tuple(problem.unknowns.keys),
               calib.history)
    evals = [h['evaluation'] for h in calib.history]

    def convergence(ax):
        ax.semilogy(evals, [max(h['cost'], 1e-12) for h in calib.history], '.', ms=3,
                    color='0.6', label='each evaluation')
        ax.semilogy(evals, [max(h['best_cost'], 1e-12) for h in calib.history], '-',
                    color='tab:red', label='best so far')
        ax.set_xlabel('evaluation')
        ax.set_ylabel('cost (sum of weight x residual^2)')
        ax.set_title('Calibration convergence')
        ax.legend(loc='upper right', fontsize='small')
    if plots:
        from ..analysis.plotting import amplitude_frequency, save_figure, save_sweep_plots
        save_figure(convergence, out / 'convergence.png')
    runs = problem.sweeps(best['x']) if best['status'] != 'invalid' else []
    figures = ['convergence.png'] if plots else []
    for t, model, results in runs:
        sub = out / 'best' / _safe(t.name)
        res.save_result(sub, results, {'calibration': t.name, 'model': model.as_dict(),
                                       'omega': None, 'config': cfg})
        if not plots:
            continue
        save_sweep_plots(results, sub, title=f'{t.name}: calibrated')
        name = f'amplitude_frequency_{_safe(t.name)}.png'
        save_figure(lambda ax, r=results, t=t: (amplitude_frequency(ax, r), _target_marks(ax, t)),
                    out / name)
        figures.append(name)
    report = _report(calib, targets, values, elapsed, figures, argv)
    res.write_file(out / 'report.md', lambda fh: fh.write(report))
    res.write_json(out / 'calibration.json', {
        'best': {k: best[k] for k in ('x', 'cost', 'status', 'message')},
        'values': values, 'start': problem.unknowns.values(problem.unknowns.start),
        'bounds': dict(zip(problem.unknowns.keys, problem.unknowns.bounds)),
        'evaluations': len(calib.history), 'new_evaluations': calib.new_evaluations,
        'stopped': calib.stopped, 'elapsed_s': elapsed, 'seed': calib.seed,
        'executor': calib.executor.describe(), 'targets': [t.as_dict() for t in targets],
        'command': argv})
    return out / 'gear_pair.yaml'


def _safe(name):
    return ''.join(c if c.isalnum() or c in '-_.' else '_' for c in name)[:80] or 'targets'


def _report(calib, targets, values, elapsed, plots, argv):
    best = calib.best
    rows = best['rows']
    within = [r for r in rows if abs(r['residual']) <= 1.0]
    u = calib.problem.unknowns
    lines = ['# Calibration report', '']
    if argv:
        lines += [f'Command: `{argv}`', '']
    lines += [
             'Targets: ' + '; '.join(f'**{t.name}** ({t.source or t.path}), flank '
                                     f'{t.flank or "as loaded"}, contact rule '
                                     f'{t.contact_rule}' for t in targets), '',
             f'Optimizer: scipy differential evolution, seed {calib.seed}, population '
             f'{calib.pop}, {len(calib.history)} evaluations ({calib.new_evaluations} new, '
             f'{len(calib.history) - calib.new_evaluations} from the cache), stopped: '
             f'{calib.stopped}; {calib.executor.describe()}; {elapsed:.1f} s wall.', '',
             f"Best cost {best['cost']:.4g} (start: {calib.history[0]['cost']:.4g}); "
             f'{len(within)} of {len(rows)} rows within their tolerance (|residual| <= 1; '
             'residual = (fitted - target) / tolerance).', '',
             '## Fitted values', '', '| key | start | fitted | bounds |', '|---|---|---|---|']
    for k, s, (lo, hi) in zip(u.keys, u.start, u.bounds):
        edge = ' (at a bound)' if np.isclose(values[k], lo, rtol=1e-3, atol=0) or np.isclose(
            values[k], hi, rtol=1e-3, atol=0) else ''
        lines.append(f'| {k} | {s:.6g} | {values[k]:.6g}{edge} | {lo:.6g} .. {hi:.6g} |')
    lines += ['', '## Residuals', '', '| targets | feature | target | fitted | residual | '
              'weight | within tolerance |', '|---|---|---|---|---|---|---|']
    for r in rows:
        fitted = f"{r['fitted']:.4f}" if math.isfinite(r['fitted']) else 'missing'
        lines.append(f"| {r['targets']} | {r['feature']} | {r['target']:.4f} | {fitted} | "
                     f"{r['residual']:+.2f} | {r['weight']:g} | "
                     f"{'yes' if abs(r['residual']) <= 1 else '**no**'} |")
    lines += ['']
    lines += [f'![{p[:-4]}]({p})' for p in plots]
    lines += ['', 'Fitted values reproduce the targets they were fitted to; agreement on '
              'them is not a validation of the model. Check the calibrated file on what was '
              'not fitted.', '']
    return '\n'.join(lines)


# ----------------------------------------------------------------------------------------
# Command line


def _float(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None


def add_parser(subparsers):
    """Add ``calibrate`` to the ``gear-dyn`` subparsers; returns the parser."""
    p = subparsers.add_parser(
        'calibrate', help='fit unknowns of a gear-pair file to reference bands, jumps and '
        'peaks (YAML targets or an events.csv)',
        epilog='Outputs in --out: gear_pair.yaml (notes say what was fitted to what), '
        'fit.csv, history.csv, convergence.png, amplitude_frequency_<targets>.png with the '
        'targets marked, best/<targets>/ (the sweeps of the best candidate), report.md, '
        'calibration.json, cache.jsonl (the evaluations: rerun to resume).')
    p.add_argument('config', help='gear-pair YAML file or preset name (the start point)')
    p.add_argument('targets', nargs='+', type=Path, help='targets YAML (format '
                   'gear_dyn_ros.targets/1), or an events.csv / result folder of gear-dyn '
                   'sweep or analyze; several: one cost summed over them')
    p.add_argument('--out', required=True, type=Path, help='output folder')
    p.add_argument('--omega', nargs=3, type=_float, metavar=('START', 'STOP', 'STEP'),
                   help="sweep grid (default: the targets' omega, else their range +- 0.1 "
                   'in steps of 0.01)')
    p.add_argument('--refine', type=_float, metavar='STEP', help='also sweep every STEP '
                   f'within {REFINE_MARGIN} of each target edge')
    p.add_argument('--vary', action='append', default=[], metavar='KEY=LO:HI',
                   help='an unknown and its bounds (dotted key of the gear-pair file, .N a '
                   'list element), e.g. stiffness.cos.0=0.05:0.4; repeat')
    p.add_argument('--set', dest='overrides', action='append', default=[],
                   metavar='KEY=VALUE', help='override a file value before calibrating')
    p.add_argument('--budget', type=int, default=300, help='most evaluations, cached ones '
                   'included (default 300)')
    p.add_argument('--tol', type=_float, default=0.01, help="differential evolution's "
                   'population tolerance (default 0.01)')
    p.add_argument('--popsize', type=int, default=10, help='population per unknown '
                   '(default 10)')
    p.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    p.add_argument('--scheduler', default='dask', help="where evaluations run: 'dask' (a "
                   "LocalCluster here, default), 'processes', 'serial', or a Dask scheduler "
                   'address tcp://host:8786')
    p.add_argument('--workers', type=int, default=None, help='local workers (default: all '
                   'cores)')
    p.add_argument('--cache', type=Path, help='evaluation cache (default OUT/cache.jsonl)')
    p.add_argument('--transient', type=int, default=300, help='mesh periods discarded per '
                   'frequency (default 300)')
    p.add_argument('--record', type=int, default=50, help='mesh periods recorded per '
                   'frequency (default 50)')
    p.add_argument('--samples-per-mesh', type=int, default=32)
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('--no-plots', action='store_true', help='tables, files and report only')
    return p


def build_problem(config, target_paths, vary, overrides=(), omega=None, refine=None,
                  transient=300, record=50, samples_per_mesh=32):
    """Return ``(Problem, raw config, source, [Targets])`` from the command's inputs."""
    from ..analysis.sweep import omega_grid

    path, raw = read_raw(config)
    raw = apply_overrides(raw, overrides)
    cfg = validate_config(copy.deepcopy(raw), str(path))
    targets = [load_targets(p) for p in target_paths]
    for t in targets:
        if cfg['model'] == 'dimensionless' and t.flank == 'reverse':
            raise ConfigError(f'{t.path}: flank reverse; a dimensionless model has one flank')
        if cfg['model'] == 'physical' and t.flank and t.flank not in cfg['flanks']:
            raise ConfigError(f'{t.path}: flank {t.flank}: the gear-pair file has no data for '
                              'it')
    unknowns = Unknowns(cfg, vary)
    settings = split_settings({'transient': transient, 'record': record,
                               'samples_per_mesh': samples_per_mesh})
    grids = []
    for t in targets:
        if omega is not None:
            grid = omega_grid(*omega)
        elif t.omega is not None:
            grid = omega_grid(*t.omega)
        else:
            span = t.omega_range()
            if span is None:
                raise ConfigError(f'{t.path}: no frequency in the targets; give --omega')
            grid = omega_grid(max(0.01, span[0] - 0.1), span[1] + 0.1, 0.01)
        if refine is not None:
            if not (math.isfinite(refine) and refine > 0):
                raise ConfigError(f'--refine: invalid value {refine!r}; allowed: > 0')
            grid = refined_grid(grid, t, refine)
        grids.append(grid)
    return Problem(raw, str(path), unknowns, targets, grids, settings), raw, str(path), targets


def calibrate(config, target_paths, out, vary, overrides=(), omega=None, refine=None,
              budget=300, tol=0.01, popsize=10, seed=0, scheduler='dask', workers=None,
              cache=None, transient=300, record=50, samples_per_mesh=32, progress=False,
              argv='', processes=True, plots=True):
    """Run a calibration and write its outputs; returns the :class:`Calibration`."""
    from ..analysis.executor import make_executor

    t0 = time.perf_counter()
    for name, v, low in (('--budget', budget, 1), ('--popsize', popsize, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ConfigError(f'{name}: invalid value {v!r}; allowed: an integer >= {low}')
    if not (math.isfinite(tol) and tol >= 0):
        raise ConfigError(f'--tol: invalid value {tol!r}; allowed: a finite number >= 0')
    problem, raw, source, targets = build_problem(config, target_paths, vary, overrides,
                                                  omega, refine, transient, record,
                                                  samples_per_mesh)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = Cache(cache or out / 'cache.jsonl', problem.fingerprint())
    executor = make_executor(scheduler, workers, processes=processes)
    try:
        calib = Calibration(problem, executor, store, budget, seed, popsize, tol, progress)
        calib.run()
        write_outputs(out, calib, targets, raw, source, time.perf_counter() - t0, argv, plots)
    finally:
        executor.close()
    return calib


def command_line(args):
    """Return the ``gear-dyn calibrate`` command equivalent to parsed ``args``."""
    parts = ['gear-dyn calibrate', str(args.config)] + [str(t) for t in args.targets]
    parts += ['--out', str(args.out)]
    if args.omega:
        parts += ['--omega'] + [f'{v:g}' for v in args.omega]
    if args.refine:
        parts += ['--refine', f'{args.refine:g}']
    parts += [f'--vary {v}' for v in args.vary] + [f'--set {v}' for v in args.overrides]
    parts += [f'--budget {args.budget}', f'--popsize {args.popsize}', f'--tol {args.tol:g}',
              f'--seed {args.seed}', f'--scheduler {args.scheduler}',
              f'--transient {args.transient}', f'--record {args.record}']
    if args.workers:
        parts.append(f'--workers {args.workers}')
    return ' '.join(parts)


def cmd_calibrate(args):
    """Run ``gear-dyn calibrate``; returns the exit status (0, or 3 for a partial best)."""
    calib = calibrate(
        args.config, args.targets, args.out, args.vary, args.overrides,
        tuple(args.omega) if args.omega else None, args.refine, args.budget, args.tol,
        args.popsize, args.seed, args.scheduler, args.workers, args.cache, args.transient,
        args.record, args.samples_per_mesh,
        progress=not args.no_progress and sys.stderr.isatty(),
        argv=command_line(args), plots=not args.no_plots)
    best = calib.best
    for k, v in calib.problem.unknowns.values(best['x']).items():
        print(f'{k} = {v:.6g}')
    n_ok = sum(abs(r['residual']) <= 1 for r in best['rows'])
    print(f"cost {best['cost']:.4g}; {n_ok} of {len(best['rows'])} features within tolerance;"
          f' {len(calib.history)} evaluations ({calib.new_evaluations} new); stopped: '
          f'{calib.stopped}')
    print(f'gear pair: {args.out / "gear_pair.yaml"}')
    if best['status'] == 'invalid':
        raise GearDynError(f"every candidate was refused: {best['message']}")
    return 3 if best['status'] == 'partial' else 0
