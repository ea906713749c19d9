"""Spectra of DTE time histories, with frequency in units of omega_n and of mesh orders."""

import numpy as np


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
    x = x - x.mean()
    w = np.hanning(n) if window else np.ones(n)
    spec = np.fft.rfft(x * w)
    amplitude = 2.0 * np.abs(spec) / w.sum()
    freq = 2.0 * np.pi * np.fft.rfftfreq(n, dt)
    return freq, freq / omega, amplitude
