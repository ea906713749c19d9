"""
Plots of sweeps and single-frequency runs; every function draws on a given matplotlib ``ax``.

This is the only analysis module that imports matplotlib (the Agg backend: files, no
screen), and only the plotting commands import it.  Every figure is written twice, PNG
and SVG with the same basename (the SVG keeps its text as text: searchable, editable).

How the sweep plots read like the paper's (Figs. 22-23):

- up sweep red dots, down sweep black: the down sweep as open rings drawn under the up
  sweep's filled dots, so where both directions land on the same response each point
  shows as a red dot inside a black ring, and neither hides the other;
- the y range fits the data; the contact limits lambda bar = +1 (below it the teeth
  separate) and -1 (below it backside contact) are drawn and labelled where they fall in
  the range, and named in a note at the edge they lie beyond otherwise;
- frequency plots of a physical result carry the pinion speed (rpm) as a secondary x axis
  on top (from the result's scales).
"""

import errno
from pathlib import Path
import warnings

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLOURS = {'up': 'tab:red', 'down': 'black'}
LABELS = {'up': 'sweep up', 'down': 'sweep down'}
#: Marker styles: the down sweep's rings are larger than the up sweep's dots, under them.
MARKERS = {'up': {'marker': 'o', 'markerfacecolor': 'tab:red', 'markeredgewidth': 0.0,
                  'zorder': 3},
           'down': {'marker': 'o', 'markerfacecolor': 'none', 'markeredgewidth': 0.5,
                    'zorder': 2}}
DTE_LABEL = r'$\bar\lambda$ (DTE / b)'
W_LABEL = r'$W = \omega_m / \omega_n$'
RPM_LABEL = 'pinion speed (rpm)'
#: The contact limits of lambda bar, and what lies beyond each (below / to the left).
LIMITS = ((1.0, 'separation'), (-1.0, 'backside contact'))
#: Figure formats written for every plot (same basename).
FORMATS = ('png', 'svg')


def _finite_range(*arrays):
    """Return (min, max) of the finite values of ``arrays``, or None when there are none."""
    lo, hi = np.inf, -np.inf
    for a in arrays:
        a = np.asarray(a, dtype=float)
        a = a[np.isfinite(a)]
        if a.size:
            lo, hi = min(lo, float(a.min())), max(hi, float(a.max()))
    return (lo, hi) if lo <= hi else None


def contact_limits(ax, *arrays, axis='y', pad=0.05):
    """
    Fit the ``axis`` range to the data of ``arrays`` and draw the +-1 contact limits.

    A limit inside the range is a dashed line with its label; one outside is named in a
    small note at the edge it lies beyond (so the reader knows where it is).  Returns the
    range set (None without finite data: matplotlib's own range is kept).
    """
    span = _finite_range(*arrays)
    if span is None:
        return None
    lo, hi = span
    margin = pad * (hi - lo) if hi > lo else max(abs(hi), 1.0) * pad
    lo, hi = lo - margin, hi + margin
    (ax.set_ylim if axis == 'y' else ax.set_xlim)(lo, hi)
    side = 'below' if axis == 'y' else 'to the left'
    beyond = {'high': [], 'low': []}
    for value, name in LIMITS:
        text = rf'$\bar\lambda$ = {value:g}: {name} {side}'
        if not lo <= value <= hi:
            beyond['high' if value > hi else 'low'].append(text)
        elif axis == 'y':
            ax.axhline(value, color='0.45', lw=0.7, ls='--', zorder=1)
            ax.annotate(text, (0.005, value), xycoords=('axes fraction', 'data'),
                        xytext=(0, 2), textcoords='offset points', fontsize='x-small',
                        color='0.3', va='bottom', ha='left')
        else:
            ax.axvline(value, color='0.45', lw=0.7, ls='--', zorder=1)
            ax.annotate(text, (value, 0.995), xycoords=('data', 'axes fraction'),
                        xytext=(2, 0), textcoords='offset points', fontsize='x-small',
                        color='0.3', va='top', ha='left', rotation=90)
    arrows = {('y', 'high'): '\u2191', ('y', 'low'): '\u2193', ('x', 'high'): '\u2192',
              ('x', 'low'): '\u2190'}
    for where, notes in beyond.items():
        if notes:
            x = 0.99 if axis == 'x' and where == 'high' else 0.005
            y = 0.99 if axis == 'y' and where == 'high' else 0.01
            ax.text(x, y, f"{arrows[axis, where]} off the range: {'; '.join(notes)}",
                    transform=ax.transAxes, fontsize='x-small', color='0.3',
                    va='top' if y > 0.5 else 'bottom', ha='right' if x > 0.5 else 'left')
    return lo, hi


def rpm_axis(ax, scales):
    """
    Add the pinion speed (rpm) as a secondary x axis on top of a W axis.

    ``scales`` is a result's scales dict (None or a dimensionless case: nothing drawn);
    rpm = W omega_n 60 / (2 pi z_p).  Returns the secondary axis or None.
    """
    if not scales:
        return None
    k = float(scales['omega_n']) * 60.0 / (2.0 * np.pi * float(scales['teeth_p']))
    top = ax.secondary_xaxis('top', functions=(lambda w: w * k, lambda rpm: rpm / k))
    top.set_xlabel(RPM_LABEL, fontsize='small')
    top.tick_params(labelsize='small')
    return top


def _directions(results):
    """Yield (direction, result) to draw: down first (under), then up (on top)."""
    for d in ('down', 'up'):
        r = results.get(d)
        if r is not None and r.omega.size:
            yield d, r


def distinct_points(omega, points, tol=0.0):
    """
    Return the (W, value) pairs to draw of a (frequency x point) array of Poincare values.

    Within each frequency, a value closer than ``tol`` to the one before it (in sorted
    order) is left out: a period-P response's record holds each of its P points
    many times over, and markers drawn on the same spot add nothing.  A frequency without a
    finite value keeps one (non-finite) entry, so every W stays in the data.
    """
    points = np.asarray(points, dtype=float)
    omega = np.asarray(omega, dtype=float)
    if not points.size:
        return np.repeat(omega, points.shape[1] if points.ndim == 2 else 0), points.ravel()
    v = np.sort(np.where(np.isfinite(points), points, np.inf), axis=1)
    keep = np.ones(v.shape, dtype=bool)
    with np.errstate(invalid='ignore'):
        keep[:, 1:] = np.diff(v, axis=1) > tol
    keep[:, 1:] &= np.isfinite(v[:, 1:])
    v[~np.isfinite(v)] = np.nan
    rows = np.nonzero(keep)[0]
    return omega[rows], v[keep]


def bifurcation(ax, results, marker_size=1.6, scales=None):
    """
    Bifurcation diagram of the Poincare maps: every recorded point against W.

    Down sweep: black rings; up sweep: red dots on top of them (see the module doc).
    """
    shown = []
    span = _finite_range(*(r.poincare[:, :, 0] for _, r in _directions(results)))
    tol = 1e-6 * (span[1] - span[0]) if span else 0.0
    for d, r in _directions(results):
        size = marker_size * (2.2 if d == 'down' else 1.0)
        x, y = distinct_points(r.omega, r.poincare[:, :, 0], tol)
        ax.plot(x, y, linestyle='none', markersize=size, color=COLOURS[d],
                markeredgecolor=COLOURS[d], label=LABELS[d], rasterized=True, **MARKERS[d])
        shown.append(r.poincare[:, :, 0])
    ax.set_xlabel(W_LABEL)
    ax.set_ylabel(DTE_LABEL + ' at the Poincare phase')
    contact_limits(ax, *shown)
    rpm_axis(ax, scales)
    if shown:
        _legend(ax, markersize=5)
    ax.set_title('Bifurcation diagram of Poincare maps')


def _legend(ax, markersize=None):
    """Legend with up before down (the paper's order); ``markersize`` of its markers."""
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: (not labels[i].startswith(LABELS['up']),
                                                      i))
    legend = ax.legend([handles[i] for i in order], [labels[i] for i in order],
                       loc='upper right', fontsize='small')
    if markersize:
        for handle in legend.legend_handles:
            handle.set_markersize(markersize)


def amplitude_frequency(ax, results, scales=None):
    """
    Max, min and RMS of lambda bar against W for each sweep direction.

    Max and min as markers joined by thin lines (down: black rings and dashes, under; up:
    red dots and solid lines, on top), RMS as lines (down dash-dot, up dotted).
    """
    shown = []
    for d, r in _directions(results):
        down = d == 'down'
        style = dict(MARKERS[d], color=COLOURS[d], markeredgecolor=COLOURS[d], lw=0.7,
                     ls='--' if down else '-', markersize=3.2 if down else 2.0)
        ax.plot(r.omega, r.stats['dte_max'], label=f'{LABELS[d]}: max, min', **style)
        ax.plot(r.omega, r.stats['dte_min'], **style)
        ax.plot(r.omega, r.stats['dte_rms'], color=COLOURS[d], lw=0.9,
                ls='-.' if down else ':', zorder=MARKERS[d]['zorder'],
                label=f'{LABELS[d]}: RMS')
        shown += [r.stats['dte_max'], r.stats['dte_min'], r.stats['dte_rms']]
    ax.set_xlabel(W_LABEL)
    ax.set_ylabel(DTE_LABEL)
    contact_limits(ax, *shown)
    rpm_axis(ax, scales)
    if shown:
        _legend(ax)
    ax.set_title('Amplitude-frequency diagram')


def time_history(ax, samples, periods=None):
    """Plot lambda bar against time in mesh periods, shading separation and backside."""
    t = (samples.tau - samples.tau[0]) * samples.omega / (2 * np.pi)
    ax.plot(t, samples.dte, color='tab:blue', lw=0.8)
    for state, colour in ((0, 'tab:orange'), (-1, 'tab:red')):
        mask = samples.contact == state
        if mask.any():
            ax.fill_between(t, 0, 1, where=mask, transform=ax.get_xaxis_transform(),
                            color=colour, alpha=0.15, lw=0,
                            label='separation' if state == 0 else 'backside contact')
    ax.set_xlabel('time (mesh periods)')
    ax.set_ylabel(DTE_LABEL)
    shown = np.ones(t.size, dtype=bool)
    if periods and t.size:
        ax.set_xlim(max(0.0, t[-1] - periods), t[-1])
        shown = t >= t[-1] - periods
    contact_limits(ax, samples.dte[shown])
    if (samples.contact != 1).any():
        ax.legend(loc='upper right', fontsize='small')
    ax.set_title(f'Time history, W = {samples.omega:.4g}')


def phase_portrait(ax, samples, poincare=None):
    """Plot lambda bar' against lambda bar, with the Poincare points on top."""
    ax.plot(samples.dte, samples.dte_rate, color='tab:blue', lw=0.5)
    if poincare is not None and len(poincare):
        ax.plot(poincare[:, 0], poincare[:, 1], 'o', color='tab:red', ms=3,
                label='Poincare points')
        ax.legend(loc='upper right', fontsize='small')
    ax.set_xlabel(DTE_LABEL)
    ax.set_ylabel(r"$\bar\lambda'$")
    contact_limits(ax, samples.dte, axis='x')
    ax.set_title('Phase portrait')


def poincare_map(ax, poincare, omega):
    """Plot the Poincare section (lambda bar, lambda bar')."""
    ax.plot(poincare[:, 0], poincare[:, 1], '.', color='black', ms=3)
    ax.set_xlabel(DTE_LABEL)
    ax.set_ylabel(r"$\bar\lambda'$")
    ax.set_title(f'Poincare map, W = {omega:.4g}')


def spectrum(ax, order, amplitude):
    """Amplitude spectrum of lambda bar against mesh order (log scale)."""
    keep = order > 0
    ax.semilogy(order[keep], np.maximum(amplitude[keep], 1e-16), color='tab:blue', lw=0.8)
    ax.set_xlabel('frequency / mesh frequency (order)')
    ax.set_ylabel('amplitude of ' + DTE_LABEL)
    ax.set_xlim(0, min(order.max() if order.size else 1, 8))
    ax.set_title('Spectrum')


def _paths(path):
    """Return the files of one plot: PNG and SVG beside it for a .png path (or no suffix)."""
    path = Path(path)
    if path.suffix.lower() not in ('', '.png'):
        return [path]
    return [path.with_suffix(f'.{fmt}') for fmt in FORMATS]


def _render(path, make, files=None):
    """
    Write the figure ``make()`` returns to ``path`` (and its SVG twin), then close it.

    A ``.png`` path (or one without suffix) gives PNG and SVG with the same basename;
    another suffix gives just that format.  Each file is written atomically.  With
    ``files`` (a dict) an error is recorded there instead of raised (see
    :func:`gear_dyn_ros.analysis.results.write_file`); an error while drawing (e.g. data
    too extreme for matplotlib) counts as a failed file, like a write error.  Returns the
    paths.
    """
    from .results import OutputError, write_file

    paths = _paths(path)
    figs = []

    def cannot_draw(exc, where):
        what = ' '.join(str(exc).split())[:200]
        return OutputError(errno.EINVAL, f'cannot draw ({type(exc).__name__}: {what})', where)

    def writer(where):
        def write(fh):
            try:
                if not figs:
                    figs.append(make())
                figs[0].savefig(fh, dpi=130, format=where.suffix[1:] or 'png')
            except OSError:
                raise
            except Exception as exc:  # matplotlib raises many types on unplottable data
                raise cannot_draw(exc, where) from None
        return write
    try:
        with warnings.catch_warnings(), matplotlib.rc_context({'svg.fonttype': 'none'}):
            warnings.simplefilter('ignore', RuntimeWarning)
            for where in paths:
                write_file(where, writer(where), True, files)
    finally:
        for fig in figs:
            plt.close(fig)
    return paths


#: Margins of every figure around its axes (inches): left (tick labels and y label), right,
#: bottom (tick labels and x label), top (the axes title); the top grows by
#: :data:`RPM_MARGIN` for a secondary rpm axis and by :data:`SUPTITLE_MARGIN` for a figure
#: title.  Fixed, so no layout engine measures every text at every draw (constrained layout
#: took 40 % of the drawing time, and each figure is drawn twice: PNG and SVG).
MARGINS = {'left': 0.75, 'right': 0.2, 'bottom': 0.55, 'top': 0.35}
RPM_MARGIN = 0.42
SUPTITLE_MARGIN = 0.22


def _layout(fig, ax, title):
    """Place ``ax`` (and its colorbar) in ``fig`` with the fixed :data:`MARGINS`."""
    width, height = fig.get_size_inches()
    rpm = RPM_MARGIN if ax.child_axes else 0.0
    top = MARGINS['top'] + rpm + (SUPTITLE_MARGIN if title else 0.0)
    fig.subplots_adjust(left=MARGINS['left'] / width, right=1 - MARGINS['right'] / width,
                        bottom=MARGINS['bottom'] / height, top=1 - top / height)
    if ax.get_title():  # placed above the rpm axis here, not measured at every draw
        axes_height = height * (1 - top / height - MARGINS['bottom'] / height)
        ax.set_title(ax.get_title(), y=1.0 + rpm / axes_height)


def _figure(draw, size, title=''):
    """Return a new figure of ``size`` (fixed margins, :func:`_layout`) with ``draw(ax)``."""
    fig, ax = plt.subplots(figsize=size)
    try:
        draw(ax)
        if title:
            fig.suptitle(_title(title), fontsize='small')
        _layout(fig, ax, title)
    except BaseException:
        plt.close(fig)
        raise
    return fig


def _plot(path, draw, size, files=None, title=''):
    """Draw ``draw(ax)`` on a new figure of ``size`` and write it (see :func:`_render`)."""
    return _render(path, lambda: _figure(draw, size, title), files)


def _title(text, limit=200):
    """Return plain title text: '$' escaped (no mathtext), at most ``limit`` characters."""
    text = ' '.join(str(text).split())
    text = text if len(text) <= limit else text[:limit - 3] + '...'
    return text.replace('$', r'\$')


#: The sweep plots: file basename and drawing function.
SWEEP_PLOTS = {'bifurcation': bifurcation, 'amplitude_frequency': amplitude_frequency}


def sweep_figure(kind, results, title='', scales=None, size=(9, 5)):
    """
    Return the matplotlib Figure of one sweep plot (``kind``: a key of :data:`SWEEP_PLOTS`).

    ``results`` maps direction to SweepResult; ``scales`` (a physical result's) adds the
    rpm axis.  The caller closes the figure (``plt.close(fig)``).
    """
    draw = SWEEP_PLOTS[kind]
    return _figure(lambda ax: draw(ax, results, scales=scales), size, title)


def save_sweep_plots(results, out_dir, title='', files=None, scales=None):
    """
    Write ``bifurcation`` and ``amplitude_frequency`` as PNG and SVG; returns their paths.

    ``scales``: the result's physical scales (None: no rpm axis).
    """
    out = Path(out_dir)
    paths = []
    for name in SWEEP_PLOTS:
        paths += _render(out / f'{name}.png', lambda name=name: sweep_figure(
            name, results, title, scales), files)
    return paths


def save_simulation_plots(samples, poincare, order, amplitude, out_dir, periods=20,
                          files=None):
    """Write time history, phase portrait, Poincare map and spectrum (PNG and SVG)."""
    out = Path(out_dir)
    paths = []
    for name, draw in (('time_history', lambda ax: time_history(ax, samples, periods)),
                       ('phase_portrait', lambda ax: phase_portrait(ax, samples, poincare)),
                       ('poincare_map', lambda ax: poincare_map(ax, poincare, samples.omega)),
                       ('spectrum', lambda ax: spectrum(ax, order, amplitude))):
        paths += _plot(out / f'{name}.png', draw, (7, 4.5), files)
    return paths


def ramp_bifurcation(ax, ramp, scales=None):
    """Poincare points of a speed ramp against the instantaneous W."""
    ax.plot(ramp['omega'], ramp['dte'], linestyle='none', marker='.', markersize=1.0,
            color='black', rasterized=True)
    ax.set_xlabel(r'instantaneous $W = \omega_m / \omega_n$')
    ax.set_ylabel(DTE_LABEL + ' at one mesh phase')
    contact_limits(ax, ramp['dte'])
    rpm_axis(ax, scales)
    ax.set_title('Poincare points along the ramp')


def order_map(ax, ramp, max_order=8.0, scales=None):
    """Amplitude of lambda bar by mesh order (y) along the ramp (x), log colour scale."""
    amp = ramp['amplitude']
    if amp.size == 0:
        ax.set_title('Order map (ramp too short)')
        return
    keep = ramp['orders'] <= max_order
    mesh = ax.pcolormesh(ramp['map_omega'], ramp['orders'][keep],
                         np.log10(np.maximum(amp[:, keep].T, 1e-12)), shading='nearest',
                         cmap='viridis')
    ax.figure.colorbar(mesh, ax=ax, label='log10 amplitude of ' + DTE_LABEL)
    ax.set_xlabel(W_LABEL)
    ax.set_ylabel('order (x mesh frequency)')
    rpm_axis(ax, scales)
    ax.set_title('Order map of the DTE')


def save_ramp_plots(ramp, out_dir, files=None, scales=None):
    """Write ``ramp_bifurcation`` and ``order_map`` (PNG and SVG); returns their paths."""
    out = Path(out_dir)
    paths = []
    for name, draw in (('ramp_bifurcation', ramp_bifurcation), ('order_map', order_map)):
        paths += _plot(out / f'{name}.png', lambda ax, draw=draw: draw(ax, ramp, scales=scales),
                       (9, 5), files)
    return paths


def amplitude_overlay(ax, studies, scale=None, direction='down'):
    """
    Max and min of the DTE against W for several studies (one colour each).

    ``studies`` maps a label to {direction: SweepResult}; ``scale`` maps a label to a
    factor (e.g. the half backlash b, to compare physical amplitudes in m).
    """
    colours = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for (label, results), colour in zip(studies.items(), colours):
        r = results[direction]
        k = 1.0 if scale is None else scale[label]
        ax.plot(r.omega, r.stats['dte_max'] * k, color=colour, lw=0.9, label=label)
        ax.plot(r.omega, r.stats['dte_min'] * k, color=colour, lw=0.9)
    ax.set_xlabel(r'$W = \omega_m / \omega_n$')
    ax.set_ylabel('DTE (m)' if scale else DTE_LABEL)
    ax.legend(loc='upper right', fontsize='small')
    ax.set_title(f'Amplitude-frequency diagrams, sweep {direction}')


def bifurcation_overlay(ax, studies, direction='down'):
    """Poincare points against W for several studies (one colour each)."""
    colours = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for (label, results), colour in zip(studies.items(), colours):
        r = results[direction]
        n = r.poincare.shape[1]
        ax.plot(np.repeat(r.omega, n), r.poincare[:, :, 0].ravel(), linestyle='none',
                marker='.', markersize=0.6, color=colour, label=label, rasterized=True)
    ax.set_xlabel(r'$W = \omega_m / \omega_n$')
    ax.set_ylabel(DTE_LABEL + ' at the Poincare phase')
    ax.legend(loc='upper right', markerscale=12, fontsize='small')
    ax.set_title(f'Bifurcation diagrams, sweep {direction}')


def save_figure(draw, path, size=(9, 5)):
    """Draw with ``draw(ax)`` into a new figure and write it to ``path`` (and its SVG)."""
    return _plot(path, draw, size)[0]


def fit_plot(ax, phase, values, fit, ylabel, title, sample_label='table'):
    """Plot samples (dots) and their Fourier fit (line) over one or more mesh periods."""
    periods = np.asarray(phase) / (2 * np.pi)
    fine = np.linspace(periods.min(), periods.max(), 800)
    ax.plot(periods, values, 'o', ms=3, color='black', label=sample_label)
    ax.plot(fine, fit(fine * 2 * np.pi), color='tab:red', lw=1.2,
            label=f'Fourier fit, {fit.harmonics} harmonics')
    ax.set_xlabel('mesh phase (periods)')
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc='best', fontsize='small')
