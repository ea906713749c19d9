"""
Result files: compute once, plot many.

A sweep is stored as ``result.npz`` (arrays) beside ``result.json`` (metadata: the full
configuration, the dimensionless model, solver settings, versions, command line, status),
plus the CSV tables ``summary.csv``, ``poincare.csv``, ``events.csv`` and ``jumps.csv``.
:func:`load_result` reads the pair back so plots can be redrawn without re-simulating.
"""

import csv
import datetime
import json
from pathlib import Path
import platform
import sys

import numpy as np

from .contact import EVENT_COLUMNS, event_rows, JUMP_COLUMNS, jump_rows
from .sweep import STAT_COLUMNS, SweepResult
from ..params import ConfigError

FORMAT = 'gear_dyn_ros.sweep/1'
SUMMARY_COLUMNS = ('direction', 'omega') + STAT_COLUMNS
POINCARE_COLUMNS = ('direction', 'omega', 'index', 'dte', 'dte_rate')


def versions():
    """Versions of the interpreter and of the libraries that shape the numbers."""
    import numba
    import scipy

    from .. import __version__
    return {'gear_dyn_ros': __version__, 'python': platform.python_version(),
            'numpy': np.__version__, 'numba': numba.__version__, 'scipy': scipy.__version__,
            'platform': platform.platform()}


def _write_csv(path, columns, rows):
    """Write dict rows, in ``columns`` order."""
    _write_rows(path, columns, ([row[c] for c in columns] for row in rows))


def _write_rows(path, columns, rows):
    """Write sequence rows under a header; floats as repr (exact round trip)."""
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in rows:
            w.writerow([_fmt(v) for v in row])


def _fmt(v):
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, np.integer):
        return int(v)
    return v


def summary_rows(results):
    """One dict per direction and frequency with the :data:`SUMMARY_COLUMNS`."""
    for r in results.values():
        for i, w in enumerate(r.omega):
            row = {'direction': r.direction, 'omega': w}
            for c in STAT_COLUMNS:
                v = r.stats[c][i]
                row[c] = int(v) if c in ('period', 'switches') else v
            yield row


def poincare_rows(results):
    """One dict per Poincare point."""
    for r in results.values():
        for i, w in enumerate(r.omega):
            for j, (lam, rate) in enumerate(r.poincare[i]):
                if np.isfinite(lam):
                    yield {'direction': r.direction, 'omega': w, 'index': j, 'dte': lam,
                           'dte_rate': rate}


def tables(results, jump_threshold=0.05):
    """Build the event (separation/backside start-end) rows and jump rows of all sweeps."""
    events, jumps = [], []
    for r in results.values():
        s = r.stats
        events += event_rows(r.direction, r.omega, s['dte_min'], s['dte_max'],
                             s['frac_separation'], s['frac_backside'])
        jumps += jump_rows(r.direction, r.omega, s['dte_min'], s['dte_max'], jump_threshold)
    return events, jumps


def save_result(out_dir, results, metadata):
    """
    Write the result pair and the CSV tables into ``out_dir``.

    ``results`` maps direction to :class:`SweepResult`; ``metadata`` is a JSON-able dict
    (configuration, model, settings...) stored with versions and a timestamp.
    Returns the path of ``result.json``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for d, r in results.items():
        arrays[f'{d}_omega'] = r.omega
        arrays[f'{d}_poincare'] = r.poincare
        for c in STAT_COLUMNS:
            arrays[f'{d}_{c}'] = r.stats[c]
    np.savez_compressed(out / 'result.npz', **arrays)
    meta = dict(metadata)
    meta.update({
        'format': FORMAT,
        'created': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'versions': versions(),
        'command': sys.argv,
        'directions': {d: {'status': r.status, 'message': r.message,
                           'elapsed_s': r.elapsed_s, 'n_omega': int(r.omega.size)}
                       for d, r in results.items()},
        'arrays': 'result.npz',
    })
    with open(out / 'result.json', 'w') as fh:
        json.dump(meta, fh, indent=2, default=_json_default)
    _write_csv(out / 'summary.csv', SUMMARY_COLUMNS, summary_rows(results))
    _write_csv(out / 'poincare.csv', POINCARE_COLUMNS, poincare_rows(results))
    events, jumps = tables(results)
    _write_csv(out / 'events.csv', EVENT_COLUMNS, events)
    _write_csv(out / 'jumps.csv', JUMP_COLUMNS, jumps)
    return out / 'result.json'


def _json_default(v):
    if isinstance(v, dict):
        return v
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f'not JSON serializable: {type(v).__name__}')


def load_result(path):
    """
    Read a result back: ``(results, metadata)``.

    ``path`` is ``result.json``, ``result.npz`` or the folder holding them.
    """
    p = Path(path)
    if p.is_dir():
        p = p / 'result.json'
    if p.suffix == '.npz':
        p = p.with_suffix('.json')
    try:
        with open(p) as fh:
            meta = json.load(fh)
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read result metadata ({exc.strerror})') from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f'{p}: not a result file ({exc})') from None
    if not isinstance(meta, dict) or meta.get('format') != FORMAT:
        raise ConfigError(f'{p}: not a gear_dyn_ros sweep result (format '
                          f'{meta.get("format") if isinstance(meta, dict) else None!r}, '
                          f'expected {FORMAT!r})')
    try:
        data = np.load(p.parent / meta['arrays'])
    except (OSError, ValueError) as exc:
        raise ConfigError(f'{p.parent / meta["arrays"]}: cannot read result arrays '
                          f'({exc})') from None
    results = {}
    for d, info in meta['directions'].items():
        results[d] = SweepResult(d, data[f'{d}_omega'], data[f'{d}_poincare'],
                                 {c: data[f'{d}_{c}'] for c in STAT_COLUMNS},
                                 info['status'], info['message'], info['elapsed_s'])
    return results, meta


def save_single_run(out_dir, samples, poincare, metadata, period_max=32, period_tol=1e-6):
    """
    Write one frequency's time history, Poincare points, spectrum, summary and plots.

    ``samples`` has ``tau, dte, dte_rate, contact, omega, samples_per_mesh`` (a
    :class:`~gear_dyn_ros.engine.Samples` or a bag step window) and optionally ``force``;
    ``poincare`` defaults to every samples_per_mesh-th sample.  Returns the summary row.
    """
    from .plotting import save_simulation_plots
    from .spectra import amplitude_spectrum
    from .summary import frequency_row

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spm = getattr(samples, 'samples_per_mesh', None) or int(
        metadata.get('samples_per_mesh', 32))
    row, points = frequency_row(samples.dte, samples.dte_rate, samples.contact,
                                samples.omega, spm, period_max, period_tol)
    poincare = points if poincare is None else poincare
    force = getattr(samples, 'force', None)
    columns = ['tau', 'dte', 'dte_rate', 'contact']
    if force is not None:
        columns.append('mesh_force')
    series = [samples.tau, samples.dte, samples.dte_rate, samples.contact.astype(int)]
    _write_rows(out / 'time_history.csv', columns,
                zip(*(series + ([force] if force is not None else []))))
    _write_rows(out / 'poincare.csv', ['index', 'dte', 'dte_rate'],
                ((i, p[0], p[1]) for i, p in enumerate(poincare)))
    freq, order, amp = amplitude_spectrum(samples.tau, samples.dte, samples.omega)
    _write_rows(out / 'spectrum.csv', ['frequency', 'order', 'amplitude'],
                zip(freq, order, amp))
    meta = dict(metadata, omega=samples.omega, summary=row, versions=versions())
    with open(out / 'simulation.json', 'w') as fh:
        json.dump(meta, fh, indent=2, default=_json_default)
    save_simulation_plots(samples, poincare, order, amp, out)
    return row


def save_ramp(out_dir, ramp, metadata):
    """Write a ramp's Poincare points (CSV) and order map (npz + JSON metadata)."""
    out = Path(out_dir)
    _write_rows(out / 'ramp_poincare.csv', ['time', 'omega', 'dte'],
                zip(ramp['time'], ramp['omega'], ramp['dte']))
    np.savez_compressed(out / 'order_map.npz', omega=ramp['map_omega'],
                        orders=ramp['orders'], amplitude=ramp['amplitude'])
    with open(out / 'ramp.json', 'w') as fh:
        json.dump(dict(metadata, versions=versions()), fh, indent=2, default=_json_default)
    return [out / 'ramp_poincare.csv', out / 'order_map.npz']
