"""
Result files: compute once, plot many.

A sweep is stored as ``result.npz`` (arrays) beside ``result.json`` (metadata: the full
configuration, the dimensionless model, solver settings, versions, command line, status),
plus the CSV tables ``summary.csv``, ``poincare.csv``, ``events.csv`` and ``jumps.csv``.
:func:`load_result` reads the pair back so plots can be redrawn without re-simulating.
A sweep's arrays include each direction's end states (``<direction>_end_state``, where
``gear-dyn simulate --from`` continues a branch); files written before them still load.
A physical result's summary.csv ends with the SI columns (:data:`SI_COLUMNS`); a sweep run
with ``--lyapunov`` has :data:`~.builder.LYAPUNOV_COLUMNS` (``lyapunov``,
``lyapunov_error``, ``regime``) after the statistics, and ``<direction>_<column>`` arrays.

Every file is written atomically (a temporary file in the same folder, fsync, rename), so a
file is either the new one, whole, or absent; ``result.json`` is written last and lists
each file with its status (``files``), and its ``status`` is 'complete' only when every
direction finished and every file was written.  Non-finite numbers are never written as
numbers: CSV cells are left empty and JSON holds null.
"""

import contextlib
import csv
import datetime
import errno
import json
import math
import os
from pathlib import Path
import platform
import re
import secrets
import sys

import numpy as np

from .builder import (END_STATE_COLUMNS, LYAPUNOV_COLUMNS, non_finite, reduce_window,
                      STAT_COLUMNS, SweepResult)
from .contact import EVENT_COLUMNS, event_rows, JUMP_COLUMNS, jump_rows
from ..core.errors import ConfigError, OutputError

FORMAT = 'gear_dyn_ros.sweep/1'
SUMMARY_COLUMNS = ('direction', 'omega') + STAT_COLUMNS
#: The SI columns summary.csv has after :data:`SUMMARY_COLUMNS` when the result has
#: physical scales (a physical gear pair; a dimensionless case has none, and its
#: summary.csv only the columns it always had).  DTE = lambda bar x b (b: half backlash).
SI_COLUMNS = ('rpm', 'mesh_frequency_hz', 'dte_min_um', 'dte_max_um', 'dte_rms_um')
POINCARE_COLUMNS = ('direction', 'omega', 'index', 'dte', 'dte_rate')
#: Largest result.json that :func:`load_result` reads.
MAX_RESULT_JSON_BYTES = 64 * 1024 * 1024


@contextlib.contextmanager
def atomic_file(path, binary=False):
    """
    Open a new temporary file beside ``path``; on a clean exit fsync it and rename it there.

    On any error the temporary file is removed and ``path`` is left as it was; an OSError
    is raised as :class:`OutputError` naming ``path``.
    """
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp')
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, 'wb' if binary else 'w', **({} if binary else {
                'newline': '', 'encoding': 'utf-8'})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise OutputError(exc.errno or errno.EIO, exc.strerror or str(exc), path) from None
        raise
    with contextlib.suppress(OSError):
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def write_file(path, write, binary=False, files=None):
    """
    Write ``path`` atomically with ``write(fh)``; record the outcome in ``files``.

    ``files`` (a dict, by file name) gets ``{'status': 'written', 'bytes': n}`` or
    ``{'status': 'failed', 'error': ...}``; on failure a stale ``path`` from an earlier
    run is removed, and the :class:`OutputError` is raised only when ``files`` is None.
    Returns True when written.
    """
    path = Path(path)
    try:
        with atomic_file(path, binary) as fh:
            write(fh)
    except OutputError as exc:
        with contextlib.suppress(OSError):
            path.unlink()
        if files is None:
            raise
        files[path.name] = {'status': 'failed', 'error': exc.strerror, 'errno': exc.errno}
        return False
    if files is not None:
        files[path.name] = {'status': 'written', 'bytes': path.stat().st_size}
    return True


def failed_files(files):
    """Return the names of the files recorded as failed, in order."""
    return [k for k, v in files.items() if v.get('status') != 'written']


def _raise_failed(out, files, note):
    bad = failed_files(files)
    if bad:
        first = files[bad[0]]
        more = f' (and {len(bad) - 1} more: {", ".join(bad[1:])})' if len(bad) > 1 else ''
        raise OutputError(first.get('errno') or errno.EIO, first['error'] + more,
                          Path(out) / bad[0], note)


def versions():
    """Versions of the interpreter and of the libraries that shape the numbers."""
    from importlib import metadata

    from .. import __version__

    def version(name):  # from the installed metadata: importing numba costs 0.5 s
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None
    return {'gear_dyn_ros': __version__, 'python': platform.python_version(),
            'numpy': np.__version__, 'numba': version('numba'), 'scipy': version('scipy'),
            'platform': platform.platform()}


def stamp():
    """Return when, with what and by which command line a result file is written."""
    return {'created': datetime.datetime.now(datetime.timezone.utc).isoformat(
        timespec='seconds'), 'versions': versions(), 'command': sys.argv}


def _write_csv(path, columns, rows, files=None):
    """Write dict rows, in ``columns`` order."""
    return write_rows(path, columns, ([row[c] for c in columns] for row in rows), files)


def write_rows(path, columns, rows, files=None):
    """Write sequence rows under a header, atomically; floats as repr (exact round trip)."""
    def write(fh):
        w = csv.writer(fh)
        w.writerow(columns)
        for row in rows:
            w.writerow([_fmt(v) for v in row])
    return write_file(path, write, files=files)


def _fmt(v):
    """Return a CSV cell: floats as repr, non-finite ones empty (never written as numbers)."""
    if isinstance(v, (float, np.floating)):
        return repr(float(v)) if math.isfinite(v) else ''
    if isinstance(v, np.integer):
        return int(v)
    return v


class Cells(list):
    """A column of CSV cells already formatted (by :func:`column_cells`): written as is."""


#: Characters that make the csv module quote a cell (its default dialect, QUOTE_MINIMAL).
_QUOTED = re.compile('[,"\r\n]')


def _text_cell(v):
    """Return one cell as the csv module writes :func:`_fmt` of ``v``."""
    v = _fmt(v)
    if v is None:
        return ''
    text = v if isinstance(v, str) else str(v)
    if _QUOTED.search(text):
        return '"' + text.replace('"', '""') + '"'
    return text


def column_cells(values):
    """
    Return one column's CSV cells as :func:`write_rows` writes them, as a :class:`Cells`.

    A float array becomes ``repr`` of each value (the shortest exact text; non-finite values
    empty), an integer array its decimal digits, in one pass each; anything else goes cell
    by cell through the csv module's rules (strings quoted where they hold a comma, a quote
    or a line break).
    """
    if isinstance(values, Cells):
        return values
    if isinstance(values, np.ndarray) and values.dtype.kind == 'f':
        cells = Cells(map(float.__repr__, values.astype(float, copy=False).tolist()))
        for i in np.flatnonzero(~np.isfinite(values)).tolist():
            cells[i] = ''
        return cells
    if isinstance(values, np.ndarray) and values.dtype.kind in 'iu':
        return Cells(map(str, values.tolist()))
    return Cells(map(_text_cell, values))


def write_columns(path, columns, blocks, files=None):
    """
    Write a table given column by column, atomically, with the bytes :func:`write_rows` gives.

    ``blocks`` is an iterable of blocks (written in order), each a list of one column per
    name in ``columns``: an array or sequence of equal length, formatted by
    :func:`column_cells`, or a ``str``, the same text in every row of the block.  The
    csv module's dialect: comma separated, lines ending in CRLF.
    """
    def write(fh):
        fh.write(','.join(map(_text_cell, columns)) + '\r\n')
        for block in blocks:
            n = next((len(c) for c in block if not isinstance(c, str)), 0)
            if not n:
                continue
            cells = [[_text_cell(c)] * n if isinstance(c, str) else column_cells(c)
                     for c in block]
            if len(cells) == 1:  # the csv module quotes a lone empty cell
                cells = [['""' if c == '' else c for c in cells[0]]]
            fh.write('\r\n'.join(map(','.join, zip(*cells))))
            fh.write('\r\n')
    return write_file(path, write, files=files)


def _int_or_blank(v):
    return int(v) if np.isfinite(v) else ''


def plain_json(v):
    """Return ``v`` as strict-JSON data: numpy to Python, non-finite floats to None."""
    if isinstance(v, dict):
        return {str(k) if not isinstance(k, str) else k: plain_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [plain_json(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if v is None or isinstance(v, str):
        return v
    return str(v)


def write_json(path, data, files=None):
    """Write ``data`` as strict, indented JSON (see :func:`plain_json`), atomically."""
    text = json.dumps(plain_json(data), indent=2, allow_nan=False)
    return write_file(path, lambda fh: fh.write(text), files=files)


def physical_scales(metadata):
    """
    Return a result's scales dict when it has usable physical ones, else None.

    Usable: ``omega_n``, ``teeth_p`` and ``half_backlash`` finite and > 0 (what the SI
    columns, the rpm axis of the plots and the xarray coordinates need).
    """
    scales = metadata.get('scales') if isinstance(metadata, dict) else None
    if not isinstance(scales, dict):
        return None
    for k in ('omega_n', 'teeth_p', 'half_backlash'):
        v = scales.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and v > 0):
            return None
    return scales


def pinion_rpm(omega, scales):
    """Pinion speed (rpm) of frequency ratio(s) W (as :meth:`core.model.Scales.pinion_rpm`)."""
    return np.asarray(omega, dtype=float) * scales['omega_n'] * 60.0 / (
        2.0 * np.pi * scales['teeth_p'])


def si_values(omega, stats, scales):
    """
    Return the :data:`SI_COLUMNS` of one frequency (``scales``: :func:`physical_scales`).

    ``stats`` maps the statistics to their values at this frequency.
    """
    rpm = float(pinion_rpm(omega, scales))
    um = float(scales['half_backlash']) * 1e6
    return {'rpm': rpm, 'mesh_frequency_hz': scales['teeth_p'] * rpm / 60.0,
            'dte_min_um': stats['dte_min'] * um, 'dte_max_um': stats['dte_max'] * um,
            'dte_rms_um': stats['dte_rms'] * um}


def summary_columns(scales=None, lyapunov=False):
    """Return the columns of summary.csv: with physical ``scales`` the SI ones too."""
    return SUMMARY_COLUMNS + (LYAPUNOV_COLUMNS if lyapunov else ()) + (
        SI_COLUMNS if scales else ())


def has_lyapunov(results):
    """Whether every direction of ``results`` carries the Lyapunov columns."""
    return bool(results) and all(r.extra is not None for r in results.values())


def summary_rows(results, scales=None):
    """One dict per direction and frequency with the :func:`summary_columns`."""
    for r in results.values():
        for i, w in enumerate(r.omega):
            row = {'direction': r.direction, 'omega': w}
            for c in STAT_COLUMNS:
                v = r.stats[c][i]
                row[c] = _int_or_blank(v) if c in ('period', 'switches') else v
            if r.extra is not None:
                row.update({c: (str(r.extra[c][i]) if c == 'regime' else float(r.extra[c][i]))
                            for c in LYAPUNOV_COLUMNS})
            if scales:
                row.update(si_values(w, {c: float(r.stats[c][i]) for c in STAT_COLUMNS},
                                     scales))
            yield row


def poincare_rows(results):
    """One dict per Poincare point."""
    for r in results.values():
        for i, w in enumerate(r.omega):
            for j, (lam, rate) in enumerate(r.poincare[i]):
                if np.isfinite(lam):
                    yield {'direction': r.direction, 'omega': w, 'index': j, 'dte': lam,
                           'dte_rate': rate}


def summary_blocks(results, scales=None):
    """
    Yield the rows of :func:`summary_rows` as :func:`write_columns` blocks, one a direction.

    The same cells (the columns of :func:`summary_columns`), computed column by column:
    ``period`` and ``switches`` as integers (empty where not finite), the SI columns by the
    same arithmetic as :func:`si_values`.
    """
    lyapunov = has_lyapunov(results)
    for r in results.values():
        omega = np.asarray(r.omega)
        block = [r.direction, omega]
        for c in STAT_COLUMNS:
            v = np.asarray(r.stats[c])
            if c in ('period', 'switches'):
                v = Cells(str(int(x)) if math.isfinite(x) else '' for x in v.tolist())
            block.append(v)
        if lyapunov:
            for c in LYAPUNOV_COLUMNS:
                block.append([str(x) for x in r.extra[c]] if c == 'regime'
                             else np.asarray(r.extra[c], dtype=float))
        if scales:
            rpm = pinion_rpm(omega, scales)
            um = float(scales['half_backlash']) * 1e6
            block += [rpm, scales['teeth_p'] * rpm / 60.0] + [
                np.asarray(r.stats[c], dtype=float) * um
                for c in ('dte_min', 'dte_max', 'dte_rms')]
        yield block


def poincare_blocks(results):
    """Yield the rows of :func:`poincare_rows` as :func:`write_columns` blocks, by direction."""
    for r in results.values():
        p = np.asarray(r.poincare, dtype=float)
        if not p.size:
            continue
        i, j = np.nonzero(np.isfinite(p[:, :, 0]))
        omega = column_cells(np.asarray(r.omega))
        yield [r.direction, Cells(omega[k] for k in i.tolist()), j, p[i, j, 0], p[i, j, 1]]


def point_blocks(points):
    """One window's Poincare points as a :func:`write_columns` block: index, dte, dte_rate."""
    pts = np.asarray(points)
    return [[np.arange(len(pts)), pts[:, 0], pts[:, 1]]] if len(pts) else []


def tables(results, jump_threshold=0.05):
    """Build the event (separation/backside start-end) rows and jump rows of all sweeps."""
    events, jumps = [], []
    for r in results.values():
        s = r.stats
        events += event_rows(r.direction, r.omega, s['dte_min'], s['dte_max'],
                             s['frac_separation'], s['frac_backside'])
        jumps += jump_rows(r.direction, r.omega, s['dte_min'], s['dte_max'], jump_threshold)
    return events, jumps


def save_result(out_dir, results, metadata, plots=False, title=''):
    """
    Write the result pair and the CSV tables (and the plots) into ``out_dir``.

    ``results`` maps direction to :class:`SweepResult`; ``metadata`` is a JSON-able dict
    (configuration, model, settings...) stored with versions and a timestamp; its
    ``scales`` (physical results) fill the SI columns of summary.csv and the rpm axis of the
    plots.  With ``plots`` the sweep plots are drawn too (``title`` on top).  Every file is written
    atomically; ``result.json`` comes last and records each file's status and the overall
    ``status``.  Returns the path of ``result.json``; raises :class:`OutputError` naming
    the first file that could not be written (after writing all the others it can).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    arrays = {}
    for d, r in results.items():
        arrays[f'{d}_omega'] = r.omega
        arrays[f'{d}_poincare'] = r.poincare
        for c in STAT_COLUMNS:
            arrays[f'{d}_{c}'] = r.stats[c]
        if r.end_state is not None:
            arrays[f'{d}_end_state'] = r.end_state
        if r.extra is not None:
            for c in LYAPUNOV_COLUMNS:
                arrays[f'{d}_{c}'] = np.asarray(r.extra[c], dtype=str if c == 'regime'
                                                else float)
    scales = physical_scales(metadata)
    write_file(out / 'result.npz', lambda fh: np.savez_compressed(fh, **arrays), True, files)
    write_columns(out / 'summary.csv', summary_columns(scales, has_lyapunov(results)),
                  summary_blocks(results, scales), files)
    write_columns(out / 'poincare.csv', POINCARE_COLUMNS, poincare_blocks(results), files)
    events, jumps = tables(results)
    _write_csv(out / 'events.csv', EVENT_COLUMNS, events, files)
    _write_csv(out / 'jumps.csv', JUMP_COLUMNS, jumps, files)
    if plots:
        from .plotting import save_sweep_plots
        save_sweep_plots(results, out, title=title, files=files, scales=scales)
    complete = all(r.status == 'complete' for r in results.values()) and not failed_files(
        files)
    meta = dict(metadata)
    meta.update({
        'format': FORMAT,
        **stamp(),
        'status': 'complete' if complete else 'partial',
        'directions': {d: {'status': r.status, 'message': r.message,
                           'elapsed_s': r.elapsed_s, 'n_omega': int(r.omega.size)}
                       for d, r in results.items()},
        'arrays': 'result.npz',
        'files': files,
    })
    write_json(out / 'result.json', meta)
    _raise_failed(out, files, 'result.json lists what was written (status partial)')
    return out / 'result.json'


def load_result(path):
    """
    Read a result back: ``(results, metadata)``.

    ``path`` is ``result.json``, ``result.npz`` or the folder holding them.  Anything that
    is not a readable, consistent result raises :class:`ConfigError` naming the file.  A
    direction's ``end_state`` is None where the file has none (results written before the
    end states were stored, bag analyses).
    """
    p = Path(path)
    if p.is_dir():
        p = p / 'result.json'
    if p.suffix == '.npz':
        p = p.with_suffix('.json')
    try:
        with open(p, 'rb') as fh:
            text = fh.read(MAX_RESULT_JSON_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read result metadata ({exc.strerror})') from None
    if len(text) > MAX_RESULT_JSON_BYTES:
        raise ConfigError(f'{p}: larger than {MAX_RESULT_JSON_BYTES} bytes; not a result file')
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError) as exc:
        what = ' '.join(str(exc).split()) if isinstance(exc, ValueError) else 'nested too deep'
        raise ConfigError(f'{p}: not a result file ({what})') from None
    if not isinstance(meta, dict) or meta.get('format') != FORMAT:
        raise ConfigError(f'{p}: not a gear_dyn_ros sweep result (format '
                          f'{meta.get("format") if isinstance(meta, dict) else None!r}, '
                          f'expected {FORMAT!r})')
    name = meta.get('arrays')
    files = meta.get('files') if isinstance(meta.get('files'), dict) else {}
    if not isinstance(name, str) or Path(name).name != name:
        raise ConfigError(f'{p}: arrays: invalid value {name!r}; allowed: a file name')
    info = files.get(name)
    if isinstance(info, dict) and info.get('status') != 'written':
        raise ConfigError(f'{p.parent / name}: was not written ({info.get("error")}); the '
                          'result is partial, run the sweep again')
    try:
        with np.load(p.parent / name) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError) as exc:
        raise ConfigError(f'{p.parent / name}: cannot read result arrays '
                          f'({" ".join(str(exc).split())})') from None
    except Exception as exc:  # zipfile and zlib raise their own types
        raise ConfigError(f'{p.parent / name}: cannot read result arrays '
                          f'({type(exc).__name__}: {" ".join(str(exc).split())})') from None
    results = {}
    try:
        for d, info in meta['directions'].items():
            omega = np.asarray(arrays[f'{d}_omega'], dtype=float)
            poincare = np.asarray(arrays[f'{d}_poincare'], dtype=float)
            stats = {c: np.asarray(arrays[f'{d}_{c}'], dtype=float) for c in STAT_COLUMNS}
            end = arrays.get(f'{d}_end_state')
            end = None if end is None else np.asarray(end, dtype=float)
            extra = None
            if all(f'{d}_{c}' in arrays for c in LYAPUNOV_COLUMNS):
                extra = {c: np.asarray(arrays[f'{d}_{c}'], dtype=str if c == 'regime'
                                       else float) for c in LYAPUNOV_COLUMNS}
                if any(v.shape != omega.shape for v in extra.values()):
                    raise ValueError(f'Lyapunov arrays of direction {d!r} have inconsistent '
                                     'shapes')
            n = omega.shape[0] if omega.ndim == 1 else -1
            if (n < 0 or poincare.ndim != 3 or poincare.shape[0] != n
                    or poincare.shape[2] != 2 or any(v.shape != (n,) for v in stats.values())
                    or (end is not None and end.shape != (n, len(END_STATE_COLUMNS)))):
                raise ValueError(f'arrays of direction {d!r} have inconsistent shapes')
            results[d] = SweepResult(str(d), omega, poincare, stats, str(info['status']),
                                     str(info['message']), float(info['elapsed_s'] or 0.0),
                                     end_state=end, extra=extra)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f'{p}: not a consistent result ({type(exc).__name__}: '
                          f'{" ".join(str(exc).split())[:200]})') from None
    return results, meta


def save_single_run(out_dir, samples, poincare, metadata, period_max=32, period_tol=1e-6):
    """
    Write one frequency's time history, Poincare points, spectrum, summary and plots.

    ``samples`` has ``tau, dte, dte_rate, contact, omega, samples_per_mesh`` (a
    :class:`~gear_dyn_ros.engine.Samples` or a bag step window) and optionally ``force``;
    ``poincare`` defaults to every samples_per_mesh-th sample.  Non-finite samples or
    statistics raise :class:`ConfigError` before anything is written.  ``simulation.json``
    is written last with each file's status.  Returns the summary row.
    """
    from .plotting import save_simulation_plots
    from .spectra import amplitude_spectrum

    out = Path(out_dir)
    spm = getattr(samples, 'samples_per_mesh', None) or int(
        metadata.get('samples_per_mesh', 32))
    row, points = reduce_window(samples.dte, samples.dte_rate, samples.contact, samples.omega,
                                spm, period_max, period_tol)
    poincare = points if poincare is None else poincare
    force = getattr(samples, 'force', None)
    bad = non_finite(row, poincare)
    series = {'tau': samples.tau, 'dte': samples.dte, 'dte_rate': samples.dte_rate,
              'mesh_force': force if force is not None else ()}
    bad += [k for k, v in series.items() if not np.all(np.isfinite(np.asarray(v, float)))]
    if bad:
        raise ConfigError(f'omega = {samples.omega:.6g}: non-finite {", ".join(bad)} (the '
                          'response left float range); nothing written')
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    columns = ['tau', 'dte', 'dte_rate', 'contact']
    if force is not None:
        columns.append('mesh_force')
    series = [samples.tau, samples.dte, samples.dte_rate, samples.contact.astype(int)]
    write_columns(out / 'time_history.csv', columns,
                  [series + ([force] if force is not None else [])], files)
    write_columns(out / 'poincare.csv', ['index', 'dte', 'dte_rate'], point_blocks(poincare),
                  files)
    freq, order, amp = amplitude_spectrum(samples.tau, samples.dte, samples.omega)
    write_columns(out / 'spectrum.csv', ['frequency', 'order', 'amplitude'],
                  [[freq, order, amp]], files)
    save_simulation_plots(samples, poincare, order, amp, out, files=files)
    meta = dict(metadata, omega=samples.omega, summary=row, versions=versions(),
                status='partial' if failed_files(files) else 'complete', files=files)
    write_json(out / 'simulation.json', meta)
    _raise_failed(out, files, 'simulation.json lists what was written (status partial)')
    return row
