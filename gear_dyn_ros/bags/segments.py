"""
Turn a recorded sim_node bag into sweep results: steps from markers, speed plateaus, ramps.

A bag from sweep_commander carries step markers (W, speed, and the simulated-time windows
of each step's transient and recorded mesh periods); each recorded window is reduced and
collected by the offline sweep's :class:`~gear_dyn_ros.analysis.builder.SweepBuilder`, so
the two roads give the same numbers (non-finite values, here missing data, are kept; see
:mod:`gear_dyn_ros.analysis.builder`).  A bag without markers is cut into plateaus of
constant sample interval (constant speed), whose first ``transient`` mesh periods are
dropped.  A bag whose speed never holds still is a ramp: Poincare points against the
instantaneous W, and an order map of the DTE (the spectra of
:func:`~gear_dyn_ros.analysis.spectra.window_amplitudes`).

Which of the three (``mode``, ``gear-dyn analyze --mode``): 'steps' (the markers),
'plateaus' or 'ramp' force one (markers are then ignored; 'steps' on a bag without markers
and 'plateaus' on one without a long enough plateau are refused with BagError); 'auto'
(the default) takes the markers when there are any, else decides at the end of the bag
(:meth:`BagAnalyzer.segmentation`): a bag is a ramp when its speed was changing during at
least :data:`RAMP_SHARE` of its time after the start-up plateau (the initial speed, held
while a driver comes up, is not counted), its plateaus otherwise.  That is what tells the
main job's ramp apart: sim_node holds a rate-limited speed for each timer tick, so a ramp
is a staircase of tiny plateaus, each far shorter than ``transient + record`` mesh
periods, between a start-up and a final plateau that are long enough.

:class:`BagAnalyzer` does all three in one streaming pass over the samples, in log-time
order: a step's window is reduced as soon as the stream has passed its end, a plateau as
soon as the speed changes, a ramp's order map window by window (its columns averaged
pairwise once there are :data:`MAX_COLUMNS`), and a ramp's Poincare points go to a
temporary file past :data:`SPILL` points.  Memory is bounded by one step's data, whatever
the bag's length.  :func:`analyze_bag_file` (what ``gear-dyn analyze`` runs) reads a bag
file this way; :func:`analyze_bag` analyzes a :class:`~gear_dyn_ros.bags.reader.SimBagData`
already in memory; :func:`save_analysis` writes the result files, ``result.json`` last.
Both take the sweep-window settings (``transient`` and ``record`` of plateaus, the period
search) as a :class:`~gear_dyn_ros.core.settings.WindowSettings` or as separate values.
A bag that gives nothing to analyze raises :class:`~gear_dyn_ros.core.errors.BagError`; a
bad option :class:`~gear_dyn_ros.core.errors.ConfigError`.
"""

from bisect import bisect_right
from collections import deque
from dataclasses import dataclass, field
import heapq
import json
import math
from pathlib import Path
import re
import tempfile

import numpy as np

from .reader import BATCH, Block, describe_damage, SimBagStream
from ..analysis import results as res
from ..analysis.builder import reduce_window, SweepBuilder
from ..analysis.progress import Progress
from ..analysis.spectra import amplitude_spectrum, mesh_orders, window_amplitudes
from ..core.errors import BagError, ConfigError
from ..core.settings import WindowSettings

FORMAT = 'gear_dyn_ros.bag_analysis/1'
#: Samples kept after they were analyzed, for step markers that come after their samples.
HISTORY = 1 << 16
#: Samples held while no model configuration has been read.
PENDING = 1 << 20
#: Samples all open step windows may hold together (and the largest plateau window).
COLLECT = 1 << 23
#: Columns of a ramp's order map (beyond it, neighbouring columns are averaged).
MAX_COLUMNS = 4096
#: Ramp Poincare points kept in memory before they go to a temporary file.
SPILL = 1 << 20
#: Annotations, problems and model configurations kept (the rest are counted).
MAX_NOTES, MAX_LINES, MAX_CONFIGS = 10000, 1000, 100000
#: Characters of an annotation kept (a longer one is cut, with its length noted).
MAX_TEXT = 1 << 16
#: The segmentations ``mode`` may ask for ('steps' are the sweep_commander markers).
MODES = ('auto', 'steps', 'plateaus', 'ramp')
#: 'auto' without markers: a ramp when the speed changes during at least this share of the
#: time after the start-up plateau.
RAMP_SHARE = 0.5


@dataclass
class StepWindow:
    """The recorded window of one step, dimensionless, ready for analysis or plots."""

    direction: str
    label: str
    omega: float
    tau: np.ndarray
    dte: np.ndarray
    dte_rate: np.ndarray
    contact: np.ndarray
    samples_per_mesh: int


@dataclass
class BagAnalysis:
    """
    Results grouped by study label then direction, and what the analysis met.

    ``status`` is 'complete', or 'partial' when ``damaged`` (regions of the file skipped,
    see :class:`~gear_dyn_ros.bags.reader.SimBagStream`) or ``problems`` (steps or data
    that could not be analyzed) is not empty; ``warnings`` holds every message to show
    (problems and damage included); ``notes`` every annotation that is not a step marker
    ({time, text}, or {time, data} for JSON); ``at`` the (W asked, StepWindow) nearest to
    each ``--at`` value per study label and direction; ``windows`` every step window (only
    with ``keep_windows``); ``window`` the sweep-window settings it was analyzed with;
    ``mode`` the segmentation asked for (:data:`MODES`) and ``reason`` why ``source`` was
    chosen.
    """

    groups: dict = field(default_factory=dict)
    windows: list = field(default_factory=list)
    ramp: object = None
    warnings: list = field(default_factory=list)
    source: str = ''
    status: str = 'complete'
    problems: list = field(default_factory=list)
    damaged: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    topics: dict = field(default_factory=dict)
    model_at_start: dict = None
    config: dict = None
    bag: str = ''
    samples: int = 0
    time_range: tuple = None
    markers: int = 0
    at: list = field(default_factory=list)
    damage: str = ''
    window: WindowSettings = field(default_factory=WindowSettings)
    mode: str = 'auto'
    reason: str = ''
    scales: dict = field(default_factory=dict)

    def add_problem(self, text):
        """Record a reason the result is partial."""
        self.problems.append(text)
        self.warnings.append(text)
        self.status = 'partial'

    def summary(self):
        """Return one line saying why the result is partial ('' when complete)."""
        if self.status == 'complete':
            return ''
        parts = []
        if self.damaged:
            parts.append(f'{len(self.damaged)} damaged regions of the bag skipped')
        if self.problems:
            parts.append(f'{len(self.problems)} problems (first: {self.problems[0]})')
        return 'partial: ' + '; '.join(parts)

    def metadata(self):
        """Return the JSON-able description of the analysis stored in every result file."""
        def capped(items, limit=MAX_LINES):
            return items[:limit] + ([f'... and {len(items) - limit} more'] if len(
                items) > limit else [])
        return {'bag': self.bag, 'segmentation': self.source,
                'segmentation_mode': self.mode, 'segmentation_reason': self.reason,
                'status': self.status,
                'message': self.summary(), 'damaged': self.damaged[:MAX_NOTES],
                'damaged_not_listed': max(0, len(self.damaged) - MAX_NOTES),
                'damage': self.damage, 'problems': capped(self.problems),
                'warnings': capped(self.warnings), 'annotations': self.notes,
                'step_markers': self.markers, 'topics': self.topics,
                'samples': self.samples,
                'time_range': list(self.time_range) if self.time_range else None,
                'model_at_start': self.model_at_start}


def _real(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _short(v, limit=60):
    """Return repr(v), cut to ``limit`` characters."""
    text = repr(v)
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _shallow(v, limit=32):
    """Whether nested lists and dicts in ``v`` go at most ``limit`` deep (and are small)."""
    todo, seen = [(v, 0)], 0
    while todo:
        x, depth = todo.pop()
        seen += 1
        if depth > limit or seen > 100000:
            return False
        if isinstance(x, dict):
            todo.extend((y, depth + 1) for y in x.values())
        elif isinstance(x, list):
            todo.extend((y, depth + 1) for y in x)
    return True


def _integer(v, low, high):
    if _real(v) and math.isfinite(v) and float(v).is_integer() and low <= v <= high:
        return int(v)
    return None


def model_scales(cfg):
    """
    Return (half_backlash m, omega_n rad/s, samples_per_mesh) of a model description.

    Raises ValueError naming what is missing or wrong.
    """
    if not isinstance(cfg, dict):
        raise ValueError('not a JSON object')
    scales = cfg.get('scales')
    if not isinstance(scales, dict):
        raise ValueError("no 'scales' object")
    values = []
    for name in ('half_backlash', 'omega_n'):
        v = scales.get(name)
        if not _real(v) or not math.isfinite(v) or v <= 0:
            raise ValueError(f'scales.{name}: {_short(v)} is not a finite number > 0')
        values.append(float(v))
    spm = _integer(cfg.get('samples_per_mesh', 32), 1, 4096)
    if spm is None:
        raise ValueError(f"samples_per_mesh: {_short(cfg.get('samples_per_mesh'))} is not "
                         'an integer in [1, 4096]')
    return values[0], values[1], spm


def _label(study):
    """Return a study's label, safe as a folder name (e.g. ``damping_ratio=0.01``)."""
    text = ','.join(f'{k}={v}' for k, v in sorted((study or {}).items()))
    text = re.sub(r'[^A-Za-z0-9._=,+-]', '_', text)[:200]
    return '_' + text if text.startswith('.') else text


def parse_marker(m):
    """
    Return the fields of a step marker that the analysis needs.

    Raises ValueError naming the first key that is missing or wrong.
    """
    def number(key, positive=False, required=True):
        if key not in m and not required:
            return None
        if key not in m:
            raise ValueError(f"no '{key}'")
        v = m[key]
        if not _real(v) or not math.isfinite(v) or (positive and v <= 0):
            raise ValueError(f"'{key}': {_short(v)} is not a finite number" + (
                ' > 0' if positive else ''))
        return float(v)

    omega = number('omega', True)
    t_record, t_end = number('t_record'), number('t_end')
    t_start = number('t_start', required=False)
    if t_end <= t_record:
        raise ValueError(f"'t_end' {t_end} is not after 't_record' {t_record}")
    record = _integer(m.get('record'), 1, 10 ** 7)
    if record is None:
        raise ValueError(f"'record': {_short(m.get('record'))} is not an integer in "
                         '[1, 10000000]')
    direction = m.get('direction')
    if direction not in ('up', 'down'):
        raise ValueError(f"'direction': {_short(direction)} is not 'up' or 'down'")
    study = m.get('study')
    if study is not None and not isinstance(study, dict):
        raise ValueError(f"'study': {_short(study)} is not an object")
    return {'omega': omega, 't_start': t_record if t_start is None else t_start,
            't_record': t_record, 't_end': t_end, 'record': record, 'direction': direction,
            'label': _label(study), 'index': _short(m.get('index')),
            'sweep': _short(m.get('sweep'))}


def _concat(pieces):
    if not pieces:
        return Block(*(np.zeros(0) for _ in range(4)))
    if len(pieces) == 1:
        return pieces[0]
    return Block(*(np.concatenate([p[i] for p in pieces]) for i in range(4)))


class _Step:
    """A marked step's recorded window, collecting its samples as the stream passes."""

    def __init__(self, seq, fields):
        self.seq = seq
        self.__dict__.update(fields)
        self.pieces = []
        self.n = 0
        self.dt = None
        self.done = False
        self.late = False
        self.limit = None

    def name(self):
        return (f'step {self.index} of sweep {self.sweep} (W = {self.omega:.6g}, '
                f'{self.direction})')

    def take(self, blk, prev_t):
        """Keep this block's samples from t_record on; done once past t_end + dt/2."""
        t = blk.t
        if self.dt is None:
            j = int(np.searchsorted(t, self.t_end))
            if j < t.size:
                if j > 0:
                    self.dt = t[j] - t[j - 1]
                elif prev_t is not None:
                    self.dt = t[0] - prev_t
                elif t.size > 1:
                    self.dt = t[1] - t[0]
        stop = t.size
        if self.dt is not None:
            k = int(np.searchsorted(t, self.t_end + 0.5 * self.dt))
            if k < t.size:
                stop, self.done = k, True
        i0 = int(np.searchsorted(t, self.t_record))
        if i0 < stop:
            self.pieces.append(Block(*(a[i0:stop].copy() for a in blk)))
            self.n += stop - i0

    def window(self, last_dt):
        """Return the samples with t_record < t <= t_end (half-sample margins)."""
        dt = self.dt if self.dt is not None else (last_dt or 0.0)
        blk = _concat(self.pieces)
        self.pieces = []
        i0 = int(np.searchsorted(blk.t, self.t_record + 0.5 * dt))
        i1 = int(np.searchsorted(blk.t, self.t_end + 0.5 * dt))
        return Block(*(a[i0:i1] for a in blk))


class _Plateaus:
    """Plateaus of constant sample interval, found as the samples stream past."""

    def __init__(self, an, rel_tol=1e-7):
        self.an = an
        self.transient, self.record = an.window.transient, an.window.record
        self.rel_tol = rel_tol
        self.prev_t = self.prev_d = None
        self.index = 0
        self.start, self.start_t = 0, None
        self.ring, self.ring_n, self.ring_first = deque(), 0, 0
        self.previous = None
        self.skipped = self.found = 0
        self.first_change = None
        self.after_start = 0.0

    def feed(self, blk):
        t = blk.t
        n, g0 = t.size, self.index
        if self.start_t is None:
            self.start_t = t[0]
        d = np.empty(n)
        d[0] = np.nan if self.prev_t is None else t[0] - self.prev_t
        d[1:] = np.diff(t)
        dprev = np.empty(n)
        dprev[0] = np.nan if self.prev_d is None else self.prev_d
        dprev[1:] = d[:-1]
        with np.errstate(invalid='ignore'):
            pos = np.flatnonzero(np.abs(d - dprev) > self.rel_tol * d)
        if pos.size:
            if self.first_change is None:
                self.first_change = float(t[pos[0] - 1] if pos[0] > 0 else self.prev_t)
            ends = g0 + pos - 1
            starts = np.concatenate([[self.start], ends[:-1]])
            shortest = (self.transient + self.record) * self.an.spm_min
            candidates = np.flatnonzero(ends - starts >= shortest)
            self.skipped += pos.size - candidates.size
            for c in candidates:
                start_t = self.start_t if c == 0 else (
                    t[pos[c - 1] - 1] if pos[c - 1] > 0 else self.prev_t)
                self._run(int(starts[c]), int(ends[c]), start_t, blk, g0)
            last = pos[-1]
            self.start = int(ends[-1])
            self.start_t = t[last - 1] if last > 0 else self.prev_t
        self.ring.append(blk)
        self.ring_n += n
        cap = self.record * self.an.spm_max + 1
        while self.ring_n - self.ring[0].t.size >= cap:
            self.ring_first += self.ring[0].t.size
            self.ring_n -= self.ring.popleft().t.size
        self.prev_t, self.prev_d = t[-1], d[-1]
        self.index += n

    def finish(self):
        if self.index:
            self._run(self.start, self.index - 1, self.start_t, None, self.index)

    def _samples(self, lo, hi, blk, g0):
        """Return samples lo..hi-1 (global indices) from the ring and ``blk``."""
        parts, gi = [], self.ring_first
        for piece in self.ring:
            a, b = max(lo, gi), min(hi, gi + piece.t.size)
            if a < b:
                parts.append(Block(*(x[a - gi:b - gi] for x in piece)))
            gi += piece.t.size
        if blk is not None and hi > g0:
            a = max(lo, g0)
            parts.append(Block(*(x[a - g0:hi - g0] for x in blk)))
        return _concat(parts)

    def _run(self, a, e, start_t, blk, g0):
        """Take a run of constant interval over samples a..e: a plateau if long enough."""
        b, wn, spm = self.an.config_at(start_t)
        if e - a < (self.transient + self.record) * spm:
            self.skipped += 1
            return
        n = self.record * spm
        if n > COLLECT or e + 1 - n < self.ring_first:
            self.an.problem(f'speed plateau at t = {start_t:.6f} s: --record {self.record} is '
                            f'{n} samples, more than can be held ({COLLECT}): skipped')
            return
        w = self._samples(e + 1 - n, e + 1, blk, g0)
        step = float(np.median(np.diff(w.t))) if n > 1 else float(self.prev_d)
        if a > 0:  # not the start-up plateau: time on plateaus after the first change
            self.after_start += (e - a) * step
        omega = 2 * np.pi / (spm * step * wn)
        direction = 'up' if self.previous is None or omega >= self.previous else 'down'
        self.previous = omega
        self.an.add_window('plateaus', _dimensionless(w, b, wn, spm, omega, direction, ''),
                           self.found, start_t)
        self.found += 1


class _Columns:
    """Order-map columns, at most ``limit``: past it, neighbours are averaged pairwise."""

    def __init__(self, limit=None):
        self.limit = MAX_COLUMNS if limit is None else limit
        self.rows, self.centers = [], []
        self.group = 1
        self.acc, self.acc_c, self.acc_n = None, 0.0, 0

    def add(self, spectra, centers):
        for row, c in zip(spectra, centers):
            if self.acc is None:
                self.acc, self.acc_c, self.acc_n = row.copy(), float(c), 1
            else:
                self.acc += row
                self.acc_c += float(c)
                self.acc_n += 1
            if self.acc_n == self.group:
                self.rows.append(self.acc / self.acc_n)
                self.centers.append(self.acc_c / self.acc_n)
                self.acc = None
                if len(self.rows) >= self.limit:
                    self.rows = [(self.rows[i] + self.rows[i + 1]) / 2
                                 for i in range(0, len(self.rows) - 1, 2)]
                    self.centers = [(self.centers[i] + self.centers[i + 1]) / 2
                                    for i in range(0, len(self.centers) - 1, 2)]
                    self.group *= 2

    def result(self, m):
        rows, centers = list(self.rows), list(self.centers)
        if self.acc is not None:
            rows.append(self.acc / self.acc_n)
            centers.append(self.acc_c / self.acc_n)
        return np.array(centers), np.array(rows).reshape(len(rows), m)


class _Points:
    """A ramp's Poincare points (time, W, lambda bar): in memory, past ``limit`` in a file."""

    def __init__(self, limit=None):
        self.limit = SPILL if limit is None else limit
        self.parts, self.n, self.file = [], 0, None
        self.lo, self.hi = math.inf, -math.inf

    def add(self, t, omega, dte):
        if not t.size:
            return
        arr = np.column_stack([t, omega, dte])
        finite = omega[np.isfinite(omega)]
        if finite.size:
            self.lo, self.hi = min(self.lo, finite.min()), max(self.hi, finite.max())
        if self.file is None and self.n + len(arr) > self.limit:
            self.file = tempfile.TemporaryFile()
            for p in self.parts:
                self.file.write(p.tobytes())
            self.parts = []
        if self.file is None:
            self.parts.append(arr)
        else:
            self.file.write(arr.tobytes())
        self.n += len(arr)

    def blocks(self, rows=1 << 16):
        """Yield the points in order, as (k, 3) arrays of (time, W, lambda bar)."""
        if self.file is None:
            yield from self.parts
            return
        self.file.flush()
        self.file.seek(0)
        while True:
            buf = self.file.read(rows * 24)
            if not buf:
                break
            yield np.frombuffer(buf, dtype=float).reshape(-1, 3)

    def arrays(self):
        """Return (time, W, lambda bar) arrays of every point."""
        parts = list(self.blocks())
        arr = np.concatenate(parts) if parts else np.zeros((0, 3))
        return arr[:, 0], arr[:, 1], arr[:, 2]

    def thinned(self, limit):
        """Return (W, lambda bar) of every k-th point, at most about ``limit`` of them."""
        step = max(1, math.ceil(self.n / limit))
        om, lam, offset = [], [], 0
        for arr in self.blocks():
            first = (-offset) % step
            om.append(arr[first::step, 1].copy())
            lam.append(arr[first::step, 2].copy())
            offset += len(arr)
        return (np.concatenate(om) if om else np.zeros(0),
                np.concatenate(lam) if lam else np.zeros(0))


class RampResult:
    """
    A ramp's Poincare points against the instantaneous W, and its order map.

    ``points`` holds every Poincare point (``ramp['time']``, ``ramp['omega']`` and
    ``ramp['dte']`` load them all); ``map_omega``, ``orders`` and ``amplitude`` are the
    order map, each column the average of ``windows_per_column`` windows.
    """

    def __init__(self, points, map_omega, orders, amplitude, windows_per_column,
                 samples_per_mesh):
        self.points = points
        self.map_omega, self.orders, self.amplitude = map_omega, orders, amplitude
        self.windows_per_column = windows_per_column
        self.samples_per_mesh = samples_per_mesh
        self._arrays = None

    @property
    def n_points(self):
        return self.points.n

    def __getitem__(self, key):
        if key in ('time', 'omega', 'dte'):
            if self._arrays is None:
                self._arrays = dict(zip(('time', 'omega', 'dte'), self.points.arrays()))
            return self._arrays[key]
        return {'map_omega': self.map_omega, 'orders': self.orders,
                'amplitude': self.amplitude}[key]

    def plot_view(self, max_points=1_000_000):
        """Return what the ramp plots draw: thinned points, order-map columns with a W."""
        omega, dte = self.points.thinned(max_points)
        keep = np.isfinite(self.map_omega)
        return {'omega': omega, 'dte': dte, 'map_omega': self.map_omega[keep],
                'orders': self.orders, 'amplitude': self.amplitude[keep]}


class _Ramp:
    """Poincare points against the instantaneous W, and an order map, as samples pass."""

    def __init__(self, an, window_periods=32):
        self.an = an
        self.window_periods = window_periods
        self.spm = None
        self.prev_t = None
        self.index = 0
        self.held = None
        self.carry = None
        self.points = _Points()
        self.columns = _Columns()

    def feed(self, blk):
        if self.held is not None:
            blk = Block(*(np.concatenate([h, x]) for h, x in zip(self.held, blk)))
            self.held = None
        t = blk.t
        if self.prev_t is None:
            if t.size < 2:
                self.held = blk
                return
            self.b, self.wn, self.spm = self.an.config_at(t[0])
            self.n = self.window_periods * self.spm
            self.hop = max(self.n // 2, 1)
            d = np.diff(t, prepend=t[0] - (t[1] - t[0]))
        else:
            d = np.diff(t, prepend=self.prev_t)
        with np.errstate(all='ignore'):
            omega = 2 * np.pi / (self.spm * d * self.wn)
            lam = blk.dte / self.b
        omega[~np.isfinite(omega)] = np.nan
        sel = slice((self.spm - 1 - self.index) % self.spm, None, self.spm)
        self.points.add(t[sel], omega[sel], lam[sel])
        self.index += t.size
        self.prev_t = t[-1]
        self._spectra(lam, omega)

    def _spectra(self, lam, omega):
        if self.carry is not None:
            lam = np.concatenate([self.carry[0], lam])
            omega = np.concatenate([self.carry[1], omega])
        n, hop = self.n, self.hop
        if lam.size < n:
            self.carry = (lam, omega)
            return
        starts = np.arange(0, lam.size - n + 1, hop)
        view = np.lib.stride_tricks.sliding_window_view
        with np.errstate(all='ignore'):
            spectra = window_amplitudes(view(lam, n)[starts])
            centers = view(omega, n)[starts].mean(axis=1)
        self.columns.add(spectra, centers)
        nxt = starts[-1] + hop
        self.carry = (lam[nxt:].copy(), omega[nxt:].copy())

    def gap(self):
        self.carry = None

    def result(self):
        n = self.window_periods * (self.spm or 1)
        orders = mesh_orders(n, self.spm or 1)
        centers, amplitude = self.columns.result(orders.size)
        return RampResult(self.points, centers, orders, amplitude, self.columns.group,
                          self.spm)


def _dimensionless(w, b, wn, spm, omega, direction, label):
    with np.errstate(all='ignore'):
        return StepWindow(direction, label, omega, w.t * wn, w.dte / b, w.rate / (b * wn),
                          w.contact, spm)


class BagAnalyzer:
    """
    Segment and reduce a sim_node bag's content in one streaming pass.

    Feed it the events of :meth:`~gear_dyn_ros.bags.reader.SimBagStream.events` with
    :meth:`event` (or :meth:`config`, :meth:`note`, :meth:`samples`, :meth:`gap`), then
    call :meth:`finish`.  With ``mode`` 'auto', until a step marker is seen the plateau and
    ramp analyses run alongside; a valid marker makes it a marked sweep, and without one
    :meth:`segmentation` decides at the end; a forced ``mode`` (:data:`MODES`) runs only
    its own analysis.  ``window``: the :class:`~gear_dyn_ros.core.settings.WindowSettings`
    (None: the defaults); ``at``: W values whose nearest step windows (per label and
    direction) are kept.
    """

    def __init__(self, window=None, at=(), keep_windows=False, mode='auto'):
        if mode not in MODES:
            raise ConfigError(f'--mode: invalid value {mode!r}; allowed: ' + ', '.join(MODES))
        self.forced = mode
        self.window = WindowSettings() if window is None else window
        self.transient, self.record = self.window.transient, self.window.record
        self.at = [float(w) for w in at]
        self.keep_windows = keep_windows
        self.configs, self.times = [], []
        self.first_model = self.meta_model = None
        self.config_errors = []
        self.spm_min = self.spm_max = None
        self.pending, self.pending_n, self.dropped = deque(), 0, (0, None, None)
        self.mode = None
        self.plateaus = _Plateaus(self) if mode in ('auto', 'plateaus') else None
        self.ramp = _Ramp(self) if mode in ('auto', 'ramp') else None
        self.ignored_markers = 0
        self.scale_dicts = []
        self.group_scales = {'markers': {}, 'plateaus': {}}
        self.waiting, self.active, self.seq = [], [], 0
        self.history, self.history_n = deque(), 0
        self.groups = {'markers': {}, 'plateaus': {}}
        self.windows = {'markers': [], 'plateaus': []}
        self.nearest = {'markers': {}, 'plateaus': {}}
        self.notes, self.notes_dropped, self.markers = [], 0, 0
        self.problems, self.warnings = [], []
        self.no_rate = 0
        self.samples_n, self.t_first, self.t_last, self.last_dt = 0, None, None, None

    # -- input ----------------------------------------------------------------------------
    def event(self, event):
        """Take one event of :meth:`SimBagStream.events`."""
        kind = event[0]
        if kind == 'samples':
            self.samples(event[1])
        elif kind == 'config':
            self.config(event[1], event[2], event[3])
        elif kind == 'note':
            self.note(event[1], event[2])
        elif kind == 'gap':
            self.gap()

    def problem(self, text):
        """Record a reason the result is partial."""
        if len(self.problems) < MAX_LINES:
            self.problems.append(text)
        elif len(self.problems) == MAX_LINES:
            self.problems.append('... (more problems not listed)')

    def config(self, t, cfg, source='model_config'):
        """Take a model description (text or dict) applying from log time t (None: always)."""
        where = ('the gear_dyn_ros metadata record' if source == 'metadata' else
                 f'{source} at log time {t:.6f} s')
        try:
            if isinstance(cfg, str):
                try:
                    cfg = json.loads(cfg)
                except (ValueError, RecursionError):
                    raise ValueError('not JSON') from None
            b, wn, spm = model_scales(cfg)
        except ValueError as exc:
            self.config_errors.append((where, str(exc), source))
            return
        if len(self.configs) >= MAX_CONFIGS:
            self.warnings.append(f'more than {MAX_CONFIGS} model configurations: {where} '
                                 'and later ones ignored')
            return
        key = -math.inf if t is None else float(t)
        i = bisect_right(self.times, key)
        self.times.insert(i, key)
        self.configs.insert(i, (b, wn, spm))
        self.scale_dicts.insert(i, cfg.get('scales'))
        self.spm_min = spm if self.spm_min is None else min(self.spm_min, spm)
        self.spm_max = spm if self.spm_max is None else max(self.spm_max, spm)
        if source == 'metadata':
            self.meta_model = cfg
        elif self.first_model is None:
            self.first_model = cfg
        while self.pending:
            self.pending_n -= self.pending[0].t.size
            self._feed(self.pending.popleft())

    def config_at(self, t):
        """Return (half backlash, omega_n, samples_per_mesh) in force at time t."""
        i = bisect_right(self.times, t + 1e-12) - 1
        return self.configs[max(i, 0)]

    def scales_at(self, t):
        """Return the model's whole ``scales`` object in force at time t."""
        i = bisect_right(self.times, t + 1e-12) - 1
        return self.scale_dicts[max(i, 0)]

    def note(self, t, text):
        """Take an annotation: a step marker (JSON) or any other text, kept."""
        try:
            data = json.loads(text) if isinstance(text, str) else text
        except (ValueError, RecursionError):
            data = None
            entry = {'time': t, 'text': text}
        else:
            entry = {'time': t, 'data': data}
        if isinstance(data, dict) and data.get('type') == 'step':
            self._marker(t, data)
            return
        if len(self.notes) >= MAX_NOTES:
            self.notes_dropped += 1
            return
        if 'data' in entry:
            entry['text'] = text if isinstance(text, str) else json.dumps(data)
            if not _shallow(data):
                del entry['data']
        if len(entry['text']) > MAX_TEXT:
            entry.update(text=entry['text'][:MAX_TEXT], length=len(entry['text']))
            entry.pop('data', None)
        self.notes.append(entry)

    def samples(self, blk):
        """Take a :class:`~gear_dyn_ros.bags.reader.Block` of aligned samples."""
        if not blk.t.size:
            return
        if not self.configs:
            self.pending.append(blk)
            self.pending_n += blk.t.size
            while self.pending_n > PENDING:
                old = self.pending.popleft()
                self.pending_n -= old.t.size
                n, t0, _ = self.dropped
                self.dropped = (n + old.t.size, old.t[0] if t0 is None else t0, old.t[-1])
            return
        self._feed(blk)

    def gap(self):
        """Damage: samples are missing from here on (the ramp's window restarts)."""
        if self.ramp is not None:
            self.ramp.gap()

    # -- streaming ------------------------------------------------------------------------
    def _feed(self, blk):
        prev = self.t_last
        t = blk.t
        self.samples_n += t.size
        if self.t_first is None:
            self.t_first = float(t[0])
        if t.size > 1:
            self.last_dt = t[-1] - t[-2]
        elif prev is not None:
            self.last_dt = t[-1] - prev
        self.t_last = float(t[-1])
        if self.plateaus is not None:
            self.plateaus.feed(blk)
        if self.ramp is not None:
            self.ramp.feed(blk)
        self._steps(blk, prev)
        self.history.append((prev, blk))
        self.history_n += t.size
        while self.history_n - self.history[0][1].t.size >= HISTORY:
            self.history_n -= self.history.popleft()[1].t.size

    def _marker(self, t, m):
        if self.forced in ('plateaus', 'ramp'):
            self.ignored_markers += 1
            return
        try:
            fields = parse_marker(m)
        except ValueError as exc:
            when = '?' if t is None else f'{t:.6f} s'
            self.problem(f"step marker at log time {when} (step {_short(m.get('index'))} of "
                         f"sweep {_short(m.get('sweep'))}) unusable: {exc}; its step is skipped")
            return
        self.markers += 1
        if self.mode != 'markers':
            self.mode = 'markers'
            self.plateaus = self.ramp = None
            self.groups['plateaus'], self.windows['plateaus'] = {}, []
            self.nearest['plateaus'] = {}
        step = _Step(self.seq, fields)
        self.seq += 1
        if self.t_last is not None and step.t_record <= self.t_last:
            step.late = not self.history or self.history[0][1].t[0] > step.t_record
            self._activate(step)
            for prev, blk in self.history:
                step.take(blk, prev)
                if step.done:
                    break
            if step.done:
                self.active.remove(step)
                self._finish_step(step)
        else:
            heapq.heappush(self.waiting, (step.t_record, step.seq, step))

    def _activate(self, step):
        b, wn, spm = self.config_at(step.t_start)
        step.limit = step.record * spm + spm + 1
        self.active.append(step)

    def _steps(self, blk, prev):
        while self.waiting and self.waiting[0][0] <= blk.t[-1]:
            self._activate(heapq.heappop(self.waiting)[2])
        if not self.active:
            return
        for step in list(self.active):
            step.take(blk, prev)
            if step.n > step.limit:
                self.active.remove(step)
                self.problem(f'{step.name()} has more than {step.limit} samples between '
                             f"t_record and t_end, more than its marker's record says: "
                             'skipped')
            elif step.done:
                self.active.remove(step)
                self._finish_step(step)
        while self.active and sum(s.n for s in self.active) > COLLECT:
            big = max(self.active, key=lambda s: s.n)
            self.active.remove(big)
            self.problem(f'{big.name()}: overlapping step windows hold more than {COLLECT} '
                         'samples together: skipped')

    def _finish_step(self, step):
        b, wn, spm = self.config_at(step.t_start)
        w = step.window(self.last_dt)
        expected = step.record * spm
        n = w.t.size
        if n < expected:
            late = ' (its marker came after the samples it needed)' if step.late else ''
            self.problem(f'{step.name()} has {n} of {expected} recorded samples{late}: '
                         'skipped')
            return
        for key, values in (('dte_rate', w.rate), ('contact_state', w.contact)):
            missing = int(np.count_nonzero(np.isnan(values)))
            if 0 < missing < n:
                self.problem(f'{step.name()} lacks {missing} of its {n} {key} samples: '
                             'skipped')
                return
            if key == 'dte_rate' and missing:
                self.no_rate += 1
        self.add_window('markers', _dimensionless(w, b, wn, spm, step.omega, step.direction,
                                                  step.label), (step.t_record, step.seq),
                        step.t_start)

    def add_window(self, source, w, seq, t=None):
        """
        Reduce a step window into its source's, label's and direction's builder.

        ``t``: the log time the window's step began (its model's scales are noted).
        """
        if t is not None:
            seen = self.group_scales[source].setdefault(w.label, set())
            if len(seen) < 2:
                seen.add(json.dumps(self.scales_at(t), sort_keys=True))
        by_dir = self.groups[source].setdefault(w.label, {})
        if w.direction not in by_dir:
            by_dir[w.direction] = SweepBuilder(w.direction, self.window, w.label)
        by_dir[w.direction].add_window(w.omega, w.dte, w.dte_rate, w.contact,
                                       w.samples_per_mesh, finite=False, key=seq)
        if self.keep_windows:
            self.windows[source].append(w)
        for target in self.at:
            key = (target, w.label, w.direction)
            best = self.nearest[source].get(key)
            if best is None or abs(w.omega - target) < abs(best.omega - target):
                self.nearest[source][key] = w

    # -- the end --------------------------------------------------------------------------
    def finish(self, path='the bag', damaged=(), problems=(), warnings=(), topics=None,
               damage='', strict=False):
        """
        Return the :class:`BagAnalysis`.

        ``damaged``, ``problems``, ``warnings``, ``topics`` and ``damage`` come from the
        reader.  With ``strict``, a bag that gives nothing to analyze (no usable model
        configuration, no complete step, too few samples) raises BagError naming it.
        """
        if not self.configs:
            if self.config_errors:
                where, why, _ = self.config_errors[0]
                raise BagError(f'{path}: no usable model configuration ({where}: {why})')
            raise BagError(f'{path}: no model configuration (topic ending in '
                           '/model_config); the bag was not written by sim_node or lost '
                           'its start')
        for where, why, source in self.config_errors:
            text = f'model configuration from {where} unusable ({why}): ignored'
            if source == 'metadata':
                self.warnings.append(text)
            else:
                self.problem(text)
        if self.dropped[0]:
            n, t0, t1 = self.dropped
            self.problem(f'{n} samples before the first model configuration (t = {t0:.6f} .. '
                         f'{t1:.6f} s) dropped')
        for step in self.active + [s for _, _, s in sorted(self.waiting)]:
            self._finish_step(step)
        self.active, self.waiting = [], []
        if self.plateaus is not None:
            self.plateaus.finish()
        source, reason = self.segmentation(path)
        if self.ignored_markers:
            self.warnings.append(f'{self.ignored_markers} step markers ignored (--mode '
                                 f'{self.forced})')
        result = BagAnalysis(source=source, bag=str(path), topics=dict(topics or {}),
                             damaged=list(damaged), damage=damage, markers=self.markers,
                             samples=self.samples_n, window=self.window, mode=self.forced,
                             reason=reason)
        result.time_range = (self.t_first, self.t_last) if self.t_first is not None else None
        result.model_at_start = self.first_model or self.meta_model
        if not _shallow(result.model_at_start):
            result.model_at_start = {'scales': result.model_at_start.get('scales'),
                                     'note': 'the rest is nested too deep to store'}
        cfg = result.model_at_start.get('config') if result.model_at_start else None
        result.config = cfg if isinstance(cfg, dict) else {}
        result.notes = self.notes
        if self.notes_dropped:
            self.warnings.append(f'{self.notes_dropped} more annotations not listed')
        result.warnings = [describe_damage(d) for d in result.damaged[:MAX_LINES]]
        result.problems = list(problems) + self.problems
        result.warnings += result.problems + list(warnings) + self.warnings
        if source == 'ramp':
            if self.ramp is not None and (self.ramp.points.n or not strict):
                result.ramp = self.ramp.result()
            distinct = {json.dumps(d, sort_keys=True) for d in self.scale_dicts}
            if len(distinct) == 1:
                result.scales = {'': json.loads(distinct.pop())}
        else:
            result.groups = self._results(source)
            result.scales = {label: json.loads(next(iter(seen)))
                             for label, seen in self.group_scales[source].items()
                             if len(seen) == 1 and label in result.groups}
            result.windows = self.windows[source]
            result.at = [(key[0], w) for key, w in self.nearest[source].items()]
            if source == 'plateaus' and self.plateaus.skipped:
                result.warnings.append(f'{self.plateaus.skipped} speed plateaus shorter than '
                                       f'{self.transient} + {self.record} mesh periods skipped')
            if self.no_rate:
                result.warnings.append(f'{self.no_rate} steps have no dte_rate samples: their '
                                       'Poincare rates are NaN, extremes not refined')
        result.status = 'partial' if result.damaged or result.problems else 'complete'
        if strict:
            self._check(result, path)
        return result

    def segmentation(self, path='the bag'):
        """
        Return ``(source, reason)``: how the bag is cut, and why, once it has been read.

        'markers' when it had step markers (unless ``mode`` forced another), 'plateaus'
        or 'ramp' as ``mode`` forces them, else as the module doc says: a ramp when the
        speed changed during at least :data:`RAMP_SHARE` of the time after the start-up
        plateau, or when no plateau was long enough; plateaus otherwise (a constant speed
        included).  A forced 'steps' without markers, or 'plateaus' without a plateau
        long enough, raises BagError.
        """
        shortest = f'{self.transient} + {self.record} mesh periods'
        pl = self.plateaus
        if self.mode == 'markers':
            return 'markers', f'{self.markers} step markers'
        if self.forced == 'steps':
            raise BagError(f'{path}: --mode steps: the bag has no usable step markers (the '
                           'annotations sweep_commander writes); use --mode auto, plateaus '
                           'or ramp')
        if self.forced == 'ramp':
            return 'ramp', 'forced (--mode ramp)'
        found = pl.found if pl is not None else 0
        if self.forced == 'plateaus':
            if not found:
                raise BagError(f'{path}: --mode plateaus: no plateau of constant speed at least '
                               f'{shortest} long ({pl.skipped} shorter ones); lower '
                               '--transient/--record or use --mode ramp')
            return 'plateaus', f'forced (--mode plateaus): {found} plateaus'
        if not found:
            return 'ramp', (f'no step markers and no plateau of constant speed at least '
                            f'{shortest} long')
        if pl.first_change is None or self.t_last is None:
            return 'plateaus', 'no step markers; the speed is constant'
        after = self.t_last - pl.first_change
        share = 1.0 - pl.after_start / after if after > 0 else 0.0
        if share >= RAMP_SHARE:
            return 'ramp', (f'no step markers; the speed changes during {share:.0%} of the '
                            f'time after the start-up plateau (--mode plateaus analyzes '
                            f'its {found} plateaus of at least {shortest})')
        return 'plateaus', (f'no step markers; {found} plateaus of at least {shortest}, '
                            f'the speed changes during {share:.0%} of the time after the '
                            'start-up (--mode ramp for the ramp view)')

    def _check(self, result, path):
        if result.source == 'markers' and not result.groups:
            raise BagError(f'{path}: no step could be analyzed ({self.markers} step '
                           f'markers; first: {result.problems[0] if result.problems else "?"})')
        if result.source == 'ramp' and result.ramp is None:
            spm = self.configs[0][2]
            raise BagError(f'{path}: too short to analyze ({self.samples_n} DTE samples, '
                           f'fewer than one mesh period of {spm})')

    def _results(self, source):
        return {label: {d: builder.result() for d, builder in by_dir.items()}
                for label, by_dir in self.groups[source].items()}


def window_settings(window=None, transient=None, record=None, period_max=None,
                    period_tol=None):
    """
    Return the sweep-window settings of an analysis, validated once.

    ``window`` is a :class:`~gear_dyn_ros.core.settings.WindowSettings`, or None to build
    one from the separate values (those left None take their defaults).  A bad value, or
    both forms at once, raises ConfigError.
    """
    values = {k: v for k, v in (('transient', transient), ('record', record),
                                ('period_max', period_max), ('period_tol', period_tol))
              if v is not None}
    if window is None:
        return WindowSettings(**values)
    if not isinstance(window, WindowSettings):
        raise ConfigError(f'window: invalid value {window!r}; allowed: a WindowSettings')
    if values:
        raise ConfigError(f'{next(iter(values))}: given twice (in window and on its own)')
    return window


def analyze_bag_file(path, transient=None, record=None, period_max=None, period_tol=None,
                     at=(), window=None, mode='auto', progress=False):
    """
    Read and analyze a bag file in one streaming pass; returns a :class:`BagAnalysis`.

    This is what ``gear-dyn analyze`` runs.  Damage is skipped and listed (the result is
    then 'partial'); a bag that gives nothing to analyze raises BagError naming it and
    what is wrong.  The window settings: ``window`` or the separate values (see
    :func:`window_settings`).  ``at``: W values whose nearest step windows are kept
    (``--at``); ``mode``: the segmentation (:data:`MODES`, ``--mode``); ``progress``: a
    progress bar with rate and ETA over the bag's bytes on stderr (tqdm).
    """
    an = BagAnalyzer(window_settings(window, transient, record, period_max, period_tol),
                     at=at, mode=mode)
    stream = SimBagStream(path)
    bar, shown = None, 0
    try:
        for i, event in enumerate(stream.events()):
            if bar is None and progress:  # whole MiB: tqdm prints integers
                bar = Progress(stream.total_bytes // 2 ** 20, True, unit='MiB',
                               desc='analyze')
            an.event(event)
            if bar is not None and i % 64 == 0:
                done = min(stream.bytes_done // 2 ** 20, bar.total)
                bar.add(done - shown)
                shown = done
        if bar is not None:
            bar.add(bar.total - shown)
    finally:
        if bar is not None:
            bar.close()
    stream.check()
    return an.finish(path, stream.damaged, stream.problems, stream.warnings, stream.topics,
                     stream.damage_text(), strict=True)


def analyze_bag(bag, transient=None, record=None, period_max=None, period_tol=None, at=(),
                window=None, mode='auto'):
    """Segment and analyze a :class:`~gear_dyn_ros.bags.reader.SimBagData` in memory."""
    an = BagAnalyzer(window_settings(window, transient, record, period_max, period_tol),
                     at=at, keep_windows=True, mode=mode)
    if getattr(bag, 'metadata_config', None):
        an.config(None, bag.metadata_config, 'metadata')
    for t, cfg in bag.configs:
        an.config(t, cfg)
    for t, text in (getattr(bag, 'notes', None) or [(None, a) for a in bag.annotations]):
        an.note(t, text)
    n = bag.t.size
    blank = np.full(n, np.nan)
    rate = bag.streams.get('dte_rate', blank)
    contact = bag.streams.get('contact_state', blank)
    for a in range(0, n, BATCH):
        sl = slice(a, a + BATCH)
        an.samples(Block(bag.t[sl], bag.streams['dte'][sl], rate[sl], contact[sl]))
    return an.finish('the bag', getattr(bag, 'damaged', []), getattr(bag, 'problems', []),
                     getattr(bag, 'warnings', []), bag.topics, bag.damage)


# -- output -------------------------------------------------------------------------------

def _save_window(out, w, meta, plots, window):
    """
    Write one step window's time history, Poincare points, spectrum (and plots).

    With plots this is ``gear-dyn simulate``'s
    :func:`~gear_dyn_ros.analysis.results.save_single_run` (which refuses a window with
    non-finite samples); without, the same tables are written as they are (NaN rates of a
    bag without ``dte_rate`` as empty cells, the contact states as the bag's numbers).
    """
    if plots:
        return res.save_single_run(out, w, None, meta, window.period_max, window.period_tol)
    row, points = reduce_window(w.dte, w.dte_rate, w.contact, w.omega, w.samples_per_mesh,
                                window.period_max, window.period_tol)
    with np.errstate(all='ignore'):
        freq, order, amp = amplitude_spectrum(w.tau, w.dte, w.omega)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    res.write_columns(out / 'time_history.csv', ['tau', 'dte', 'dte_rate', 'contact'],
                      [[w.tau, w.dte, w.dte_rate, w.contact]], files)
    res.write_columns(out / 'poincare.csv', ['index', 'dte', 'dte_rate'],
                      res.point_blocks(points), files)
    res.write_columns(out / 'spectrum.csv', ['frequency', 'order', 'amplitude'],
                      [[freq, order, amp]], files)
    failed = res.failed_files(files)
    res.write_json(out / 'simulation.json', dict(
        meta, **res.stamp(), omega=w.omega, summary=row, files=files,
        status='partial' if failed else 'complete'))
    if failed:
        raise res.OutputError(5, files[failed[0]]['error'], out / failed[0],
                              'simulation.json lists what was written')
    return row


def _save_ramp(out, analysis, base, plots):
    """Write a ramp's Poincare points, order map (and plots); returns the files dict."""
    ramp = analysis.ramp
    files = {}
    res.write_columns(out / 'ramp_poincare.csv', ['time', 'omega', 'dte'],
                      ([arr[:, 0], arr[:, 1], arr[:, 2]] for arr in ramp.points.blocks()), files)
    res.write_file(out / 'order_map.npz', lambda fh: np.savez_compressed(
        fh, omega=ramp.map_omega, orders=ramp.orders, amplitude=ramp.amplitude,
        windows_per_column=np.array(ramp.windows_per_column)), True, files)
    if plots:
        from ..analysis.plotting import save_ramp_plots
        save_ramp_plots(ramp.plot_view(), out, files,
                        scales=res.physical_scales({'scales': analysis.scales.get('')}))
    res.write_json(out / 'ramp.json', dict(
        base, **res.stamp(), files=dict(files), windows_per_column=ramp.windows_per_column,
        status='partial' if res.failed_files(files) or analysis.status != 'complete'
        else 'complete'), files)
    return files


def save_analysis(analysis, out_dir, plots=True, title=''):
    """
    Write every output of an analysis into ``out_dir``; each ``result.json`` comes last.

    First ``result.json`` is replaced by a placeholder whose status is 'writing' (so a run
    that stops half way never leaves an earlier run's 'complete' beside new files); then
    the ``--at`` folders, the ramp files or each study label's sweep files (tables, result
    arrays, plots) are written, each sweep's ``result.json`` after its files; last the
    top-level ``result.json``: the sweep result itself for a sweep without study labels,
    else an index of format :data:`FORMAT` (with the ramp's files).  Every result.json
    holds the analysis' status, damaged regions, problems and annotations.  Returns
    {'lines': summary lines (the first: the segmentation and why), 'folders': sweep
    folders, 'rows': [(W, row)] of ``--at``}; raises the first OutputError after writing
    all it can.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res.write_json(out / 'result.json', {'format': FORMAT, 'status': 'writing',
                                         'bag': analysis.bag})
    report = {'lines': [f'segmentation: {analysis.source} ({analysis.reason})'],
              'folders': [], 'rows': []}
    errors = []
    for target, w in analysis.at:
        name = f'at_{w.direction}_W{w.omega:.4f}' + (f'_{w.label}' if w.label else '')
        folder = out / name
        meta = dict(analysis.metadata(), omega=w.omega, direction=w.direction, at=target)
        try:
            report['rows'].append((w.omega, _save_window(folder, w, meta, plots,
                                                         analysis.window)))
        except ConfigError as exc:
            analysis.add_problem(f'--at {target}: {folder.name} not written ({exc})')
        except OSError as exc:
            errors.append(exc)
            analysis.add_problem(f'--at {target}: {folder.name} not completely written')
    base = analysis.metadata()
    files = {}
    index = []
    if analysis.ramp is not None:
        files = _save_ramp(out, analysis, base, plots)
        r = analysis.ramp
        span = f'W {r.points.lo:.4f} .. {r.points.hi:.4f}' if r.points.hi >= r.points.lo else (
            'W unknown')
        report['lines'].append(f'ramp: {r.n_points} Poincare points, {span}')
    for label in sorted(analysis.groups, key=lambda k: (k == '', k)):
        results = analysis.groups[label]
        sub = out / label if label else out
        if label:
            sub.mkdir(parents=True, exist_ok=True)
            res.write_json(sub / 'result.json', {'format': FORMAT, 'status': 'writing',
                                                 'bag': analysis.bag})
        if analysis.status != 'complete':
            for r in results.values():
                r.mark_partial(analysis.summary())
        meta = dict(base, grid_point=label, config=analysis.config)
        scales = res.physical_scales({'scales': analysis.scales.get(label)})
        if scales:  # one physical model for the whole group: SI columns, rpm axis
            meta['scales'] = scales
        try:
            path = res.save_result(sub, results, meta, plots=plots,
                                   title=f'{title} {label}'.strip())
            status = json.loads(path.read_text()).get('status', 'partial')
        except OSError as exc:
            errors.append(exc)
            path, status = sub / 'result.json', 'partial'
        index.append({'grid_point': label, 'result': str(path), 'status': status})
        for d, r in results.items():
            report['lines'].append(f'{label + ": " if label else ""}{d}: {r.omega.size} '
                                   f'steps from {analysis.source}')
        report['folders'].append(sub)
    if '' not in analysis.groups:
        complete = (analysis.status == 'complete' and not errors and not res.failed_files(
            files) and all(i['status'] == 'complete' for i in index))
        res.write_json(out / 'result.json', dict(
            base, **res.stamp(), format=FORMAT, status='complete' if complete else 'partial',
            results=index, files=files))
        if res.failed_files(files) and not errors:
            name = res.failed_files(files)[0]
            errors.append(res.OutputError(files[name].get('errno') or 5, files[name]['error'],
                                          out / name, 'result.json lists what was written'))
    if errors:
        raise errors[0]
    return report
