"""
Truncated Fourier series in the mesh phase, and the coefficient expressions built from them.

Every phase-dependent coefficient of a model family (an entry of A_k or b_k, the indicator
offset h, the output functional) is an :class:`Expr`: a sum of terms c, c S(phi) and
c S(phi) R(phi) with S, R truncated Fourier series (:class:`Series`, ``mean + sum_j cos_j
cos(j phi) + sin_j sin(j phi)``).  A product such as the gear pair's K(phi) e(phi) stays
a product of two short series (K and e are evaluated once per phase and multiplied)
instead of being convolved into one series of twice the length: every series is evaluated
once per phase for all the coefficients that use it, and the longest series sets how many
harmonics the recurrence has to run (measured: the convolved form made the time-regime
kernel about twice as slow).

Arithmetic on :class:`Series` and :class:`Expr` (``+``, ``-``, ``*`` with numbers, series
and expressions) builds expressions; a product of more than two series is refused.  The
kernels' evaluator is :func:`gear_dyn_ros.engine.law.eval_terms`.
"""

from dataclasses import dataclass

import numpy as np


def _array(values):
    return np.array(values, dtype=float).reshape(-1)


def _trim(values):
    """Drop trailing zero harmonics (so constants stay constants)."""
    nz = np.flatnonzero(values)
    return values[:nz[-1] + 1] if nz.size else values[:0]


@dataclass(frozen=True, eq=False)
class Series:
    """A truncated Fourier series in the phase phi; harmonic j is entry j-1 of cos/sin."""

    mean: float = 0.0
    cos: np.ndarray = ()
    sin: np.ndarray = ()

    def __post_init__(self):
        cos, sin = _array(self.cos), _array(self.sin)
        n = max(cos.size, sin.size)
        cos = np.concatenate([cos, np.zeros(n - cos.size)])
        sin = np.concatenate([sin, np.zeros(n - sin.size)])
        n = max(_trim(cos).size, _trim(sin).size)
        object.__setattr__(self, 'mean', float(self.mean))
        object.__setattr__(self, 'cos', cos[:n])
        object.__setattr__(self, 'sin', sin[:n])

    @property
    def harmonics(self):
        """Return the highest harmonic present (0 for a constant)."""
        return self.cos.size

    @property
    def key(self):
        """Return a hashable identity of the series' values (equal series, one key)."""
        return (self.mean, self.cos.tobytes(), self.sin.tobytes())

    def derivative(self):
        """Return d/dphi of the series."""
        j = np.arange(1, self.harmonics + 1)
        return Series(0.0, j * self.sin, -j * self.cos)

    def __call__(self, phase):
        """Evaluate at ``phase`` (rad; scalar or array), term by term (Python side)."""
        phase = np.asarray(phase, dtype=float)
        total = np.full_like(phase, self.mean)
        for j in range(self.harmonics):
            total = total + self.cos[j] * np.cos((j + 1) * phase) + self.sin[j] * np.sin(
                (j + 1) * phase)
        return total

    def __add__(self, other):
        return Expr.of(self) + other

    __radd__ = __add__

    def __sub__(self, other):
        return Expr.of(self) - other

    def __rsub__(self, other):
        return Expr.of(other) - self

    def __neg__(self):
        return -Expr.of(self)

    def __mul__(self, other):
        return Expr.of(self) * other

    __rmul__ = __mul__


class Expr:
    """
    A coefficient: sum of c (pair (None, None)), c S (None, S) and c S R (S, R).

    ``terms`` maps a pair of series keys (None for the constant 1) to c; ``leaves``
    maps each key to its :class:`Series`.
    """

    def __init__(self, terms=None, leaves=None):
        self.terms = dict(terms or {})
        self.leaves = dict(leaves or {})

    @classmethod
    def of(cls, value):
        """Return ``value`` (a number, a :class:`Series` or an Expr) as an Expr."""
        if isinstance(value, Expr):
            return value
        if isinstance(value, Series):
            return cls({(None, value.key): 1.0}, {value.key: value})
        return cls({(None, None): float(value)})

    def __add__(self, other):
        other = Expr.of(other)
        terms = dict(self.terms)
        for pair, c in other.terms.items():
            terms[pair] = terms.get(pair, 0.0) + c
        return Expr(terms, {**self.leaves, **other.leaves})

    __radd__ = __add__

    def __neg__(self):
        return self * -1.0

    def __sub__(self, other):
        return self + (-Expr.of(other))

    def __rsub__(self, other):
        return Expr.of(other) - self

    def __mul__(self, other):
        if not isinstance(other, (Expr, Series)):
            return Expr({pair: c * float(other) for pair, c in self.terms.items()},
                        self.leaves)
        other = Expr.of(other)
        terms = {}
        for (a, b), c in self.terms.items():
            for (d, e), f in other.terms.items():
                keys = sorted(k for k in (a, b, d, e) if k is not None)
                if len(keys) > 2:
                    raise ValueError('family coefficient: a product of more than two series; '
                                     'allowed: sums of c, c S and c S R')
                pair = tuple([None] * (2 - len(keys)) + keys)
                terms[pair] = terms.get(pair, 0.0) + c * f
        return Expr(terms, {**self.leaves, **other.leaves})

    __rmul__ = __mul__

    def __call__(self, phase):
        """Evaluate at ``phase`` (Python side, term by term)."""
        def value(key):
            return 1.0 if key is None else self.leaves[key](phase)
        return sum(c * value(a) * value(b) for (a, b), c in self.terms.items())


def pack_series(series):
    """Return ``(coef, nh)``: rows [mean, cos_1 .. cos_H, sin_1 .. sin_H], harmonics used."""
    width = max([1] + [s.harmonics for s in series])
    coef = np.zeros((len(series), 1 + 2 * width))
    nh = np.zeros(len(series), dtype=np.int64)
    for r, s in enumerate(series):
        coef[r, 0] = s.mean
        coef[r, 1:1 + s.harmonics] = s.cos
        coef[r, 1 + width:1 + width + s.harmonics] = s.sin
        nh[r] = s.harmonics
    return coef, nh
