"""
Plots of sweeps and single-frequency runs; every function draws on a given matplotlib ``ax``.

This is the only analysis module that imports matplotlib (the Agg backend: files, no
screen).  Colours follow the paper's Fig. 22: up sweep red, down sweep black.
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
DTE_LABEL = r'$\bar\lambda$ (DTE / b)'


def bifurcation(ax, results, marker_size=0.6):
    """Bifurcation diagram of the Poincare maps: every recorded point against W."""
    for d in ('up', 'down'):
        r = results.get(d)
        if r is None or r.omega.size == 0:
            continue
        n = r.poincare.shape[1]
        ax.plot(np.repeat(r.omega, n), r.poincare[:, :, 0].ravel(), linestyle='none',
                marker='.', markersize=marker_size, color=COLOURS[d], label=LABELS[d],
                alpha=0.8 if d == 'up' else 0.6, rasterized=True)
    ax.set_xlabel(r'$W = \omega_m / \omega_n$')
    ax.set_ylabel(DTE_LABEL + ' at the Poincare phase')
    ax.axhline(1.0, color='0.6', lw=0.6, ls='--')
    ax.axhline(-1.0, color='0.6', lw=0.6, ls='--')
    ax.legend(loc='upper right', markerscale=12)
    ax.set_title('Bifurcation diagram of Poincare maps')


def amplitude_frequency(ax, results):
    """Max, min and RMS of lambda bar against W for each sweep direction."""
    for d in ('up', 'down'):
        r = results.get(d)
        if r is None or r.omega.size == 0:
            continue
        style = {'color': COLOURS[d], 'lw': 0.9}
        ax.plot(r.omega, r.stats['dte_max'], label=f'{LABELS[d]}: max, min', **style)
        ax.plot(r.omega, r.stats['dte_min'], **style)
        ax.plot(r.omega, r.stats['dte_rms'], ls=':', label=f'{LABELS[d]}: RMS', **style)
    ax.axhline(1.0, color='0.6', lw=0.6, ls='--')
    ax.axhline(-1.0, color='0.6', lw=0.6, ls='--')
    ax.set_xlabel(r'$W = \omega_m / \omega_n$')
    ax.set_ylabel(DTE_LABEL)
    ax.legend(loc='upper right', fontsize='small')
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
    if periods:
        ax.set_xlim(max(0.0, t[-1] - periods), t[-1])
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


def _render(path, make, files=None):
    """
    Write the figure ``make()`` returns to ``path`` atomically, then close it.

    PNG unless the suffix names another format.  With ``files`` (a dict) an error is
    recorded there instead of raised (see :func:`gear_dyn_ros.analysis.results.write_file`);
    an error while drawing (e.g. data too extreme for matplotlib) counts as a failed file,
    like a write error.
    """
    from .results import OutputError, write_file

    path = Path(path)
    figs = []

    def write(fh):
        try:
            fig = make()
            figs.append(fig)
            fig.tight_layout()
            fig.savefig(fh, dpi=130, format=path.suffix[1:] or 'png')
        except OSError:
            raise
        except Exception as exc:  # matplotlib raises many types on unplottable data
            what = ' '.join(str(exc).split())[:200]
            raise OutputError(errno.EINVAL, f'cannot draw ({type(exc).__name__}: {what})',
                              path) from None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)
            write_file(path, write, True, files)
    finally:
        for fig in figs:
            plt.close(fig)
    return path


def _plot(path, draw, size, files=None, title=''):
    """Draw ``draw(ax)`` on a new figure of ``size`` and write it (see :func:`_render`)."""
    def make():
        fig, ax = plt.subplots(figsize=size)
        try:
            draw(ax)
            if title:
                fig.suptitle(_title(title), fontsize='small')
        except BaseException:
            plt.close(fig)
            raise
        return fig
    return _render(path, make, files)


def _title(text, limit=200):
    """Return plain title text: '$' escaped (no mathtext), at most ``limit`` characters."""
    text = ' '.join(str(text).split())
    text = text if len(text) <= limit else text[:limit - 3] + '...'
    return text.replace('$', r'\$')


def save_sweep_plots(results, out_dir, title='', files=None):
    """Write ``bifurcation.png`` and ``amplitude_frequency.png``; returns their paths."""
    out = Path(out_dir)
    return [_plot(out / f'{name}.png', lambda ax, draw=draw: draw(ax, results), (9, 5),
                  files, title)
            for name, draw in (('bifurcation', bifurcation),
                               ('amplitude_frequency', amplitude_frequency))]


def save_simulation_plots(samples, poincare, order, amplitude, out_dir, periods=20,
                          files=None):
    """Write time history, phase portrait, Poincare map and spectrum PNGs."""
    out = Path(out_dir)
    return [_plot(out / f'{name}.png', draw, (7, 4.5), files) for name, draw in (
        ('time_history', lambda ax: time_history(ax, samples, periods)),
        ('phase_portrait', lambda ax: phase_portrait(ax, samples, poincare)),
        ('poincare_map', lambda ax: poincare_map(ax, poincare, samples.omega)),
        ('spectrum', lambda ax: spectrum(ax, order, amplitude)))]


def ramp_bifurcation(ax, ramp):
    """Poincare points of a speed ramp against the instantaneous W."""
    ax.plot(ramp['omega'], ramp['dte'], linestyle='none', marker='.', markersize=1.0,
            color='black', rasterized=True)
    ax.axhline(1.0, color='0.6', lw=0.6, ls='--')
    ax.axhline(-1.0, color='0.6', lw=0.6, ls='--')
    ax.set_xlabel(r'instantaneous $W = \omega_m / \omega_n$')
    ax.set_ylabel(DTE_LABEL + ' at one mesh phase')
    ax.set_title('Poincare points along the ramp')


def order_map(ax, ramp, max_order=8.0):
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
    ax.set_xlabel(r'$W = \omega_m / \omega_n$')
    ax.set_ylabel('order (x mesh frequency)')
    ax.set_title('Order map of the DTE')


def save_ramp_plots(ramp, out_dir, files=None):
    """Write ``ramp_bifurcation.png`` and ``order_map.png``; returns their paths."""
    out = Path(out_dir)
    return [_plot(out / f'{name}.png', lambda ax, draw=draw: draw(ax, ramp), (9, 5), files)
            for name, draw in (('ramp_bifurcation', ramp_bifurcation),
                               ('order_map', order_map))]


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
    """Draw with ``draw(ax)`` into a new figure and write it to ``path``."""
    return _plot(path, draw, size)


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
