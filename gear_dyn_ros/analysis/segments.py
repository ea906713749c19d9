"""
Turn a recorded sim_node bag into sweep results: steps from markers, speed plateaus, ramps.

A bag from sweep_commander carries step markers (W, speed, and the simulated-time windows
of each step's transient and recorded mesh periods); each recorded window is reduced with
the same :func:`~gear_dyn_ros.analysis.summary.frequency_row` as the offline sweep.  A bag
without markers is cut into plateaus of constant sample interval (constant speed), whose
first ``transient`` mesh periods are dropped.  A bag whose speed never holds still is a
ramp: Poincare points against the instantaneous W, and an order map of the DTE.
"""

from dataclasses import dataclass, field

import numpy as np

from .summary import frequency_row
from .sweep import STAT_COLUMNS, SweepResult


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
    """Results grouped by study label then direction, the step windows, warnings."""

    groups: dict = field(default_factory=dict)
    windows: list = field(default_factory=list)
    ramp: dict = None
    warnings: list = field(default_factory=list)
    source: str = ''


def _scales(bag, t):
    cfg = bag.config_at(t)
    return cfg['scales'], int(cfg.get('samples_per_mesh', 32))


def _slice(bag, i0, i1, scales, spm, omega, direction, label):
    """Cut samples i0:i1 of the bag, made dimensionless (missing streams give NaN)."""
    b, wn = scales['half_backlash'], scales['omega_n']
    blank = np.full(i1 - i0, np.nan)
    rate = bag.streams.get('dte_rate')
    contact = bag.streams.get('contact_state')
    return StepWindow(direction, label, omega, bag.t[i0:i1] * wn,
                      bag.streams['dte'][i0:i1] / b,
                      (blank if rate is None else rate[i0:i1]) / (b * wn),
                      blank if contact is None else contact[i0:i1], spm)


def _window(bag, t_from, t_to, spm, scales, omega, direction, label):
    """Cut the samples with t_from < t <= t_to (half-sample margins), dimensionless."""
    dt = _interval(bag, t_to)
    i0 = np.searchsorted(bag.t, t_from + 0.5 * dt)
    i1 = np.searchsorted(bag.t, t_to + 0.5 * dt)
    return _slice(bag, i0, i1, scales, spm, omega, direction, label)


def _interval(bag, t):
    i = min(max(np.searchsorted(bag.t, t), 1), bag.t.size - 1)
    return bag.t[i] - bag.t[i - 1]


def _label(study):
    return ','.join(f'{k}={v}' for k, v in sorted((study or {}).items()))


def marker_steps(bag):
    """Step windows from sweep_commander's markers; returns (windows, warnings)."""
    windows, warnings = [], []
    steps = [a for a in bag.annotations if a.get('type') == 'step']
    for s in steps:
        scales, spm = _scales(bag, s['t_start'])
        expected = s['record'] * spm
        w = _window(bag, s['t_record'], s['t_end'], spm, scales, s['omega'], s['direction'],
                    _label(s.get('study')))
        if w.dte.size < expected:
            warnings.append(f"step {s['index']} of sweep {s['sweep']} (W = {s['omega']:.6g}) "
                            f'has {w.dte.size} of {expected} recorded samples: skipped')
            continue
        windows.append(w)
    return windows, warnings


def plateau_steps(bag, transient, record, rel_tol=1e-7):
    """
    Step windows from plateaus of constant sample interval (bags without markers).

    A plateau needs at least ``transient + record`` mesh periods; its last ``record``
    periods are analyzed (Poincare phase: every samples_per_mesh-th sample from there).
    """
    windows, skipped = [], 0
    dt = np.diff(bag.t)
    if dt.size == 0:
        return windows, skipped
    change = np.flatnonzero(np.abs(np.diff(dt)) > rel_tol * dt[1:]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [dt.size]])
    previous = None
    for a, b in zip(starts, ends):
        scales, spm = _scales(bag, bag.t[a])
        n_samples = b - a
        if n_samples < (transient + record) * spm:
            skipped += 1
            continue
        step = float(np.median(dt[a:b]))
        omega = 2 * np.pi / (spm * step * scales['omega_n'])
        direction = 'up' if previous is None or omega >= previous else 'down'
        previous = omega
        i1 = b + 1
        windows.append(_slice(bag, i1 - record * spm, i1, scales, spm, omega, direction, ''))
    return windows, skipped


def results_from_windows(windows, period_max=32, period_tol=1e-6):
    """Group step windows into {label: {direction: SweepResult}} in recorded order."""
    groups = {}
    for w in windows:
        groups.setdefault(w.label, {}).setdefault(w.direction, []).append(w)
    out = {}
    for label, by_dir in groups.items():
        out[label] = {}
        for direction, ws in by_dir.items():
            record = min(w.dte.size // w.samples_per_mesh for w in ws)
            poincare = np.full((len(ws), record, 2), np.nan)
            stats = {c: np.full(len(ws), np.nan) for c in STAT_COLUMNS}
            for i, w in enumerate(ws):
                row, points = frequency_row(w.dte, w.dte_rate, w.contact, w.omega,
                                            w.samples_per_mesh, period_max, period_tol)
                poincare[i, :min(record, len(points))] = points[:record]
                for c in STAT_COLUMNS:
                    stats[c][i] = row[c]
            out[label][direction] = SweepResult(direction, np.array([w.omega for w in ws]),
                                                poincare, stats, label=label)
    return out


def ramp_analysis(bag, window_periods=32):
    """
    Poincare points against the instantaneous W, and an order map of lambda bar.

    Poincare points are every samples_per_mesh-th sample (one mesh phase, as long as no
    sample was lost); the order map is the Hann-windowed amplitude spectrum of windows of
    ``window_periods`` mesh periods (half overlapping), in orders of the mesh frequency.
    """
    scales, spm = _scales(bag, bag.t[0])
    b, wn = scales['half_backlash'], scales['omega_n']
    lam = bag.streams['dte'] / b
    dt = np.diff(bag.t, prepend=bag.t[0] - (bag.t[1] - bag.t[0]) if bag.t.size > 1 else 1.0)
    omega_inst = 2 * np.pi / (spm * dt * wn)
    idx = np.arange(spm - 1, lam.size, spm)
    n = window_periods * spm
    hop = n // 2
    win = np.hanning(n)
    rows, centers = [], []
    for start in range(0, lam.size - n + 1, hop):
        seg = lam[start:start + n]
        spec = 2 * np.abs(np.fft.rfft((seg - seg.mean()) * win)) / win.sum()
        rows.append(spec)
        centers.append(float(np.mean(omega_inst[start:start + n])))
    orders = np.fft.rfftfreq(n, 1.0 / spm)
    return {'omega': omega_inst[idx], 'time': bag.t[idx], 'dte': lam[idx],
            'map_omega': np.array(centers), 'orders': orders,
            'amplitude': np.array(rows).reshape(len(rows), orders.size)}


def analyze_bag(bag, transient=1000, record=200, period_max=32, period_tol=1e-6):
    """Segment and analyze a :class:`~gear_dyn_ros.bag_reader.SimBagData`."""
    result = BagAnalysis()
    if bag.damage:
        result.warnings.append(bag.damage)
    if any(a.get('type') == 'step' for a in bag.annotations):
        windows, warnings = marker_steps(bag)
        result.source = 'markers'
        result.warnings += warnings
    else:
        windows, skipped = plateau_steps(bag, transient, record)
        result.source = 'plateaus'
        if skipped:
            result.warnings.append(f'{skipped} speed plateaus shorter than {transient} + '
                                   f'{record} mesh periods skipped')
    result.windows = windows
    if windows:
        result.groups = results_from_windows(windows, period_max, period_tol)
    else:
        result.source = 'ramp'
        result.ramp = ramp_analysis(bag)
    return result
