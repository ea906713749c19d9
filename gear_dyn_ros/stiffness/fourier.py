"""
Fourier series of eq. (8) fitted to samples over mesh phase.

``K(phi) = k0 + sum_j a_j cos(j phi) + b_j sin(j phi)`` with at most s = (N_p - 1) / 2
harmonics (N_p samples per mesh period, the paper's rule), fitted by least squares over
all the periods a table covers; then truncated to the fewest harmonics that capture the
requested fraction of the AC energy (sum of (a_j^2 + b_j^2) / 2).
"""

from dataclasses import dataclass

import numpy as np

from ..core.errors import ConfigError


@dataclass
class FourierFit:
    """Mean, cos and sin coefficients, harmonics kept, residual RMS, energy captured."""

    mean: float
    cos: np.ndarray
    sin: np.ndarray
    harmonics: int
    max_harmonics: int
    residual_rms: float
    energy_fraction: float

    def __call__(self, phase):
        """Evaluate the series at mesh phase ``phase`` (rad)."""
        phase = np.asarray(phase, dtype=float)
        out = np.full(phase.shape, self.mean)
        for j, (c, s) in enumerate(zip(self.cos, self.sin), start=1):
            out = out + c * np.cos(j * phase) + s * np.sin(j * phase)
        return out


def fit_series(phase, values, samples_per_period, energy=0.999, max_harmonics=None):
    """
    Least-squares Fourier fit of ``values`` over ``phase`` (rad).

    Parameters
    ----------
    samples_per_period : N_p; the largest harmonic count is s = floor((N_p - 1) / 2).
    energy : fraction of the AC energy the kept harmonics must capture (0 < energy <= 1).
    max_harmonics : optional lower cap on s.
    """
    if not 0 < energy <= 1:
        raise ConfigError(f'energy: invalid value {energy!r}; allowed: (0, 1]')
    s = int((samples_per_period - 1) // 2)
    if max_harmonics is not None:
        s = min(s, int(max_harmonics))
    if s < 1:
        raise ConfigError(f'the table has {samples_per_period:.1f} samples per mesh period; at '
                          'least 3 are needed for one harmonic')
    phase = np.asarray(phase, dtype=float)
    values = np.asarray(values, dtype=float)
    cols = [np.ones_like(phase)]
    for j in range(1, s + 1):
        cols += [np.cos(j * phase), np.sin(j * phase)]
    design = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(design, values, rcond=None)
    cos, sin = coef[1::2], coef[2::2]
    power = 0.5 * (cos ** 2 + sin ** 2)
    total = power.sum()
    keep = s
    if total > 0:
        cumulative = np.cumsum(power) / total
        keep = int(np.searchsorted(cumulative, energy - 1e-15) + 1)
    keep = min(keep, s)
    fit = FourierFit(float(coef[0]), cos[:keep].copy(), sin[:keep].copy(), keep, s, 0.0,
                     float(power[:keep].sum() / total) if total > 0 else 1.0)
    fit.residual_rms = float(np.sqrt(np.mean((values - fit(phase)) ** 2)))
    return fit
