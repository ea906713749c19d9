"""
Spectra of DTE time histories, with frequency in units of omega_n and of mesh orders.

One transform for every spectrum the package writes: :func:`window_amplitudes` takes one
window or a stack of them (a ramp's order map transforms many windows at once);
:func:`amplitude_spectrum` (``spectrum.csv`` of ``simulate`` and ``analyze --at``) is that
transform of one window, with its frequency axis.
"""

import numpy as np


def window_amplitudes(windows, window=True):
    """
    Single-sided amplitude spectra of uniformly sampled windows (along the last axis).

    Each window's mean is removed before the transform; with ``window`` a Hann window is
    applied and the amplitudes corrected for its coherent gain.  ``windows`` is one window
    (n,) or a stack (m, n); returns (n // 2 + 1,) or (m, n // 2 + 1) amplitudes in the
    units of the samples, row by row the same numbers as one window at a time.
    """
    x = np.asarray(windows, dtype=float)
    n = x.shape[-1]
    x = x - x.mean(axis=-1, keepdims=True)
    w = np.hanning(n) if window else np.ones(n)
    return 2.0 * np.abs(np.fft.rfft(x * w, axis=-1)) / w.sum()


def mesh_orders(n, samples_per_mesh):
    """Return the mesh orders of the bins of an n-sample window, ``samples_per_mesh`` a mesh."""
    return np.fft.rfftfreq(n, 1.0 / samples_per_mesh)


def amplitude_spectrum(tau, values, omega, window=True):
    """
    One-sided amplitude spectrum of a uniformly sampled signal.

    Parameters
    ----------
    tau : sample times (dimensionless, uniform).
    values : samples (mean removed before the transform).
    omega : mesh frequency ratio W, to express frequencies as mesh orders.
    window : apply a Hann window (amplitudes corrected for its coherent gain).

    Returns
    -------
    freq : angular frequency / omega_n.
    order : frequency / mesh frequency.
    amplitude : single-sided amplitude in the units of ``values``.
    """
    tau = np.asarray(tau, dtype=float)
    x = np.asarray(values, dtype=float)
    n = x.size
    if n < 2:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    dt = (tau[-1] - tau[0]) / (n - 1)
    amplitude = window_amplitudes(x, window)
    freq = 2.0 * np.pi * np.fft.rfftfreq(n, dt)
    return freq, freq / omega, amplitude
