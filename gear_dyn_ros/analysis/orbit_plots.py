"""
Plots of continued branches: bifurcation and amplitude-frequency diagrams of periodic orbits.

Stable segments solid, unstable dashed, one colour per branch; the special points marked
by kind (fold: square, period doubling: diamond, Neimark-Sacker: pentagon, grazing:
triangles); with a sweep, its points drawn under the branches in light grey (the sweep
plots' style of :mod:`gear_dyn_ros.analysis.plotting`, whose writer is used: PNG and SVG,
atomic).  matplotlib is reached only through :mod:`~gear_dyn_ros.analysis.plotting`.
"""

import numpy as np

from .plotting import _plot, contact_limits, rpm_axis

MARKS = {'fold': ('s', 'tab:blue'), 'period_doubling': ('D', 'tab:purple'),
         'neimark_sacker': ('p', 'tab:olive'), 'grazing_separation': ('^', 'tab:orange'),
         'grazing_backside': ('v', 'tab:green')}
BRANCH_COLOURS = ('tab:red', 'black', 'tab:blue', 'tab:green', 'tab:purple', 'tab:brown',
                  'tab:cyan', 'tab:pink')


def _segments(values, stable):
    """Split a branch into runs of equal stability: yields (slice, stable)."""
    start = 0
    for i in range(1, len(values) + 1):
        if i == len(values) or stable[i] != stable[start]:
            # overlap by one point so that the curve stays connected
            yield slice(start, min(i + 1, len(values))), bool(stable[start])
            start = i


def _draw_branches(ax, branches, ys):
    shown = []
    for k, br in enumerate(branches):
        colour = BRANCH_COLOURS[k % len(BRANCH_COLOURS)]
        w = br.omega
        stable = br.stable
        for y in ys(br):
            for sl, st in _segments(w, stable):
                ax.plot(w[sl], y[sl], color=colour, lw=1.3 if st else 1.0,
                        ls='-' if st else '--', zorder=3)
            shown.append(y)
        ax.plot([], [], color=colour, label=f'branch {k} (period {br.period}): '
                'stable solid, unstable dashed')
    return shown


def _draw_marks(ax, branches, value):
    seen = set()
    for br in branches:
        for b in br.bifurcations:
            marker, colour = MARKS[b.kind]
            for y in value(b):
                ax.plot([b.omega], [y], marker=marker, color=colour, linestyle='none',
                        markersize=6, markeredgecolor='black', zorder=5,
                        label=None if b.kind in seen else b.kind.replace('_', ' '))
                seen.add(b.kind)


def _sweep_under(ax, sweeps, kind):
    shown = []
    for k, (d, r) in enumerate((sweeps or {}).items()):
        if not r.omega.size:
            continue
        if kind == 'poincare':
            n = r.poincare.shape[1]
            ax.plot(np.repeat(r.omega, n), r.poincare[:, :, 0].ravel(), '.', color='0.7',
                    markersize=2, zorder=1, rasterized=True,
                    label='sweep Poincare points' if k == 0 else None)
            shown.append(r.poincare[:, :, 0])
        else:
            for c in ('dte_max', 'dte_min'):
                ax.plot(r.omega, r.stats[c], 'o' if d == 'up' else 'x', color='0.65',
                        markersize=2.5, zorder=1, label=f'sweep {d}' if c == 'dte_max'
                        else None)
                shown.append(r.stats[c])
    return shown


def _poincare_dte(br):
    return [np.array([p.state[0] for p in br.points])]


def _extremes(br):
    return [br.array('dte_max'), br.array('dte_min')]


def draw_branches(ax, branches, kind='amplitude'):
    """
    Draw continued branches over an existing sweep plot (for the sweep and study plots).

    ``kind`` 'amplitude': max and min of lambda bar over each orbit (on an
    amplitude-frequency diagram); 'poincare': lambda bar at the Poincare phase (on a
    bifurcation diagram).  Stable solid, unstable dashed, special points marked.
    """
    if kind == 'poincare':
        _draw_branches(ax, branches, _poincare_dte)
        _draw_marks(ax, branches, lambda b: [b.point.state[0]])
    else:
        _draw_branches(ax, branches, _extremes)
        _draw_marks(ax, branches, lambda b: [b.point.dte_max, b.point.dte_min])


def orbit_bifurcation(ax, branches, sweeps=None, scales=None):
    """Draw lambda bar at the Poincare phase of every branch point against W."""
    shown = _sweep_under(ax, sweeps, 'poincare')
    shown += _draw_branches(ax, branches, _poincare_dte)
    _draw_marks(ax, branches, lambda b: [b.point.state[0]])
    ax.set_xlabel('W = omega_m / omega_n')
    ax.set_ylabel('lambda bar at the Poincare phase')
    contact_limits(ax, *shown)
    rpm_axis(ax, scales)
    ax.legend(loc='upper right', fontsize='x-small')
    ax.set_title('Periodic orbits: bifurcation diagram')


def orbit_amplitude(ax, branches, sweeps=None, scales=None):
    """Max and min of lambda bar over each orbit against W (+ sweep max and min)."""
    shown = _sweep_under(ax, sweeps, 'amplitude')
    shown += _draw_branches(ax, branches, _extremes)
    _draw_marks(ax, branches, lambda b: [b.point.dte_max, b.point.dte_min])
    ax.set_xlabel('W = omega_m / omega_n')
    ax.set_ylabel('lambda bar: max and min over the orbit')
    contact_limits(ax, *shown)
    rpm_axis(ax, scales)
    ax.legend(loc='upper right', fontsize='x-small')
    ax.set_title('Periodic orbits: amplitude-frequency diagram')


def orbit_multipliers(ax, branches, scales=None):
    """Draw the largest |mu| of every branch point against W (1: the stability limit)."""
    _draw_branches(ax, branches, lambda br: [br.array('max_multiplier')])
    _draw_marks(ax, branches, lambda b: [b.point.max_multiplier])
    ax.axhline(1.0, color='0.5', lw=0.8)
    ax.set_xlabel('W = omega_m / omega_n')
    ax.set_ylabel('largest |Floquet multiplier|')
    rpm_axis(ax, scales)
    ax.legend(loc='upper right', fontsize='x-small')
    ax.set_title('Floquet multipliers')


def save_orbit_plots(branches, out_dir, sweeps=None, title='', files=None, scales=None):
    """Write ``orbit_bifurcation``, ``orbit_amplitude_frequency``, ``orbit_multipliers``."""
    from pathlib import Path

    out = Path(out_dir)
    paths = []
    paths += _plot(out / 'orbit_bifurcation.png',
                   lambda ax: orbit_bifurcation(ax, branches, sweeps, scales), (9, 5), files,
                   title)
    paths += _plot(out / 'orbit_amplitude_frequency.png',
                   lambda ax: orbit_amplitude(ax, branches, sweeps, scales), (9, 5), files,
                   title)
    paths += _plot(out / 'orbit_multipliers.png',
                   lambda ax: orbit_multipliers(ax, branches, scales), (9, 4), files, title)
    return paths
