"""
A model family as data: the packed form every kernel takes, and the builder that makes it.

A family is piecewise affine and periodic in the mesh phase phi (phi = phi0 + W tau).  In
branch k the state x in R^n obeys::

    x' = A_k(phi) x + b_k(phi)

The branches are the intervals of a scalar indicator u = g . x - h(phi) between sorted
thresholds t_0 < t_1 < ...: branch 0 is u below t_0, branch i lies between t_(i-1) and t_i,
the last one above the last threshold; ``tie_up[i]`` says whether u == t_i exactly belongs
to the branch above (1) or below (0) it.  Each branch has a user-facing label (the gear
pair's -1 / 0 / +1) and an output functional F = o_k(phi) . x + o0_k(phi) (the gear
pair's mesh force).  Statistics fold one coordinate, x[fold].

Every coefficient is an :class:`~gear_dyn_ros.engine.series.Expr` of truncated Fourier
series (sums of c, c S and c S R); :class:`Builder` places them in the entry layout of
:mod:`gear_dyn_ros.engine.law` and packs them into the two arrays the kernels take
(:attr:`Packed.kernel_args`): data, not functions, so that numba's ``cache=True`` keeps
its compiled code between processes.
"""

from dataclasses import dataclass
import math

import numpy as np

from .law import (field_and_output, M_BRANCHES, M_ENTRIES, M_FOLD, M_HARM, M_N, M_NH, M_ROWS,
                  M_SIZE, M_START, M_TERMS, M_TIE, M_TOP, step_rows)
from .series import Expr, pack_series, Series
from ..core.errors import ConfigError


def check_omega(omega, allow_zero=False):
    """Refuse a W that is not finite and > 0 (>= 0 with ``allow_zero``: a stopped mesh)."""
    if isinstance(omega, bool) or not isinstance(omega, (int, float, np.number)) or not (
            (omega > 0 or (allow_zero and omega == 0)) and math.isfinite(omega)):
        low = '>= 0' if allow_zero else '> 0'
        raise ConfigError(f'omega: invalid value {omega!r}; allowed: a finite number {low}')
    return float(omega)


@dataclass(frozen=True, eq=False)
class Packed:
    """
    One family at one W, in the form the kernels take (``coef``, ``meta``: see law).

    ``labels`` are the branch labels shown to users (``Samples.contact``), ``names`` the
    state coordinates, ``omega`` the W the coefficients were packed for.
    """

    labels: tuple
    names: tuple
    coef: np.ndarray
    meta: np.ndarray
    omega: float

    @property
    def kernel_args(self):
        """Return ``(coef, meta)``, the family as every kernel takes it."""
        return self.coef, self.meta

    @property
    def n(self):
        """Return the state size."""
        return int(self.meta[M_N])

    @property
    def n_branches(self):
        """Return the number of branches."""
        return len(self.labels)

    @property
    def fold(self):
        """Return the coordinate the statistics fold."""
        return int(self.meta[M_FOLD])

    @property
    def g(self):
        """Return the indicator's weights g."""
        return self.coef[self.meta[M_ROWS], :self.n].copy()

    @property
    def thresholds(self):
        """Return the sorted thresholds of the indicator."""
        return self.coef[self.meta[M_ROWS] + 1, :len(self.labels) - 1].copy()

    @property
    def tie_up(self):
        """Return the tie rule of each threshold (1: a value on it belongs above)."""
        tie = self.meta[M_TIE]
        return self.meta[tie:tie + len(self.labels) - 1].copy()

    def offset(self, phase):
        """Return h(phase) of the indicator (Python side, from the packed terms)."""
        rows = int(self.meta[M_ROWS])
        harm = int(self.meta[M_HARM])
        nh = self.meta[self.meta[M_NH]:self.meta[M_NH] + rows]
        j = np.arange(1, harm + 1)
        cos, sin = np.cos(j * phase), np.sin(j * phase)
        pool = [self.coef[p, 0] + np.dot(self.coef[p, 1:1 + nh[p]], cos[:nh[p]])
                + np.dot(self.coef[p, 1 + harm:1 + harm + nh[p]], sin[:nh[p]])
                for p in range(rows)]
        entry = step_rows(self.n) - 2
        first = self.meta[self.meta[M_START] + entry]
        last = self.meta[self.meta[M_START] + entry + 1]
        terms = self.meta[self.meta[M_TERMS]:].reshape(3, -1)
        total = 0.0
        for t in range(first, last):
            p, q = terms[1, t], terms[2, t]
            total += self.coef[rows + 2, t] * pool[p] * pool[q]
        return float(total)

    def branch_of(self, u):
        """Return the branch index of indicator value ``u`` (the kernels' tie rules)."""
        k = 0
        for t, up in zip(self.thresholds, self.tie_up):
            if u > t or (u == t and up == 1):
                k += 1
        return k

    def branch(self, x, phase):
        """Return the branch index of state ``x`` at mesh phase ``phase`` (rad)."""
        return self.branch_of(float(np.dot(self.g, x)) - self.offset(phase))

    def field(self, x, phase, branch):
        """Return x' = A_k x + b_k in branch index ``branch`` at ``phase`` (Python side)."""
        return self.field_and_output(x, phase, branch)[0]

    def output(self, x, phase, branch):
        """Return the output functional (gear pair: mesh force) of branch ``branch``."""
        return self.field_and_output(x, phase, branch)[1]

    def field_and_output(self, x, phase, branch):
        """Return (A_k x + b_k, output functional) at ``phase`` in branch ``branch``."""
        out = np.empty(self.n)
        force = field_and_output(np.asarray(x, dtype=float), float(phase), int(branch),
                                 *self.kernel_args, out)
        return out, float(force)


class Builder:
    """
    Collect a family's coefficients and pack them (see the module doc for the meaning).

    Every entry is ``value + W * per_omega`` (two expressions; the gear pair's damping of
    the TE rate is c W e'(phi)), so that :meth:`template` can pack once per model and
    :meth:`Template.at` only scales and adds arrays per W.  Values are numbers,
    :class:`~gear_dyn_ros.engine.series.Series` or
    :class:`~gear_dyn_ros.engine.series.Expr`; unset entries are zero.
    ``rhs(k, i, j, ...)`` sets A_k[i, j] (j < n) or b_k[i] (j == n); ``output(k, j, ...)``
    sets o_k[j] (j < n) or o0_k (j == n); ``indicator(...)`` sets h and dh/dtau.
    """

    def __init__(self, n, labels, thresholds=(), tie_up=(), g=None, fold=0, names=None):
        self.n = int(n)
        self.labels = tuple(labels)
        self.names = tuple(names) if names is not None else tuple(f'x{i}' for i in range(n))
        self.thresholds = np.array(thresholds, dtype=float)
        self.tie_up = np.array(tie_up, dtype=np.int64)
        self.g = np.zeros(n) if g is None else np.array(g, dtype=float)
        self.fold = int(fold)
        if (len(self.labels) != self.thresholds.size + 1 or self.tie_up.size
                != self.thresholds.size or np.any(np.diff(self.thresholds) <= 0)
                or self.g.size != n or not 0 <= self.fold < n):
            raise ValueError('family: need sorted thresholds, one tie rule each, one label '
                             'more than thresholds, g of size n and 0 <= fold < n')
        nb = len(self.labels)
        self.entries = [(Expr(), Expr())] * (nb * step_rows(n) + nb * (n + 1))

    def _set(self, entry, value, per_omega):
        self.entries[entry] = (Expr.of(value), Expr.of(per_omega))

    def rhs(self, branch, i, j, value, per_omega=0.0):
        """Set A_branch[i, j] (j < n) or b_branch[i] (j == n) to value + W per_omega."""
        self._set(branch * step_rows(self.n) + i * (self.n + 1) + j, value, per_omega)

    def output(self, branch, j, value, per_omega=0.0):
        """Set o_branch[j] (j < n) or the constant part o0_branch (j == n)."""
        base = len(self.labels) * step_rows(self.n)
        self._set(base + branch * (self.n + 1) + j, value, per_omega)

    def indicator(self, offset, rate_per_omega):
        """Set h(phi) and dh/dtau = W ``rate_per_omega`` (the same in every step block)."""
        for k in range(len(self.labels)):
            base = k * step_rows(self.n) + self.n * (self.n + 1)
            self._set(base, offset, 0.0)
            self._set(base + 1, 0.0, rate_per_omega)

    def template(self):
        """
        Return the :class:`Template` (packed once; :meth:`Template.at` gives each W).

        The series of all entries are collected once each (with the constant 1), the
        longest first; the terms are sorted by entry (as :mod:`~gear_dyn_ros.engine.law`
        reads them).
        """
        n, nb = self.n, len(self.labels)
        leaves = {None: Series(1.0)}
        for value, rate in self.entries:
            leaves.update(value.leaves)
            leaves.update(rate.leaves)
        # Longest series first: groups of four constants at the end cost no harmonics.
        leaves = dict(sorted(leaves.items(), key=lambda item: -item[1].harmonics))
        index = {key: p for p, key in enumerate(leaves)}
        terms = []
        starts = [0]
        for e, (value, rate) in enumerate(self.entries):
            for pair in dict.fromkeys([*value.terms, *rate.terms]):
                c0, c1 = value.terms.get(pair, 0.0), rate.terms.get(pair, 0.0)
                if c0 != 0.0 or c1 != 0.0:
                    terms.append((e, index[pair[0]], index[pair[1]], c0, c1))
            starts.append(len(terms))
        pool = list(leaves.values())
        pool += [Series()] * (-len(pool) % 4)
        coef_p, nh = pack_series(pool)
        rows, harm = len(pool), (coef_p.shape[1] - 1) // 2
        width = max(1 + 2 * harm, n, nb - 1, len(terms), 1)
        coef0 = np.zeros((rows + 3, width))
        coef1 = np.zeros((rows + 3, width))
        coef0[:rows, :1 + 2 * harm] = coef_p
        coef0[rows, :n] = self.g
        coef0[rows + 1, :nb - 1] = self.thresholds
        coef0[rows + 2, :len(terms)] = [t[3] for t in terms]
        coef1[rows + 2, :len(terms)] = [t[4] for t in terms]
        tables = [nh, self.tie_up, starts, [t[k] for k in range(3) for t in terms]]
        offsets = np.cumsum([M_SIZE] + [len(t) for t in tables])
        meta = np.zeros(offsets[-1], dtype=np.int64)
        meta[[M_N, M_BRANCHES, M_ROWS, M_HARM, M_FOLD, M_TOP, M_ENTRIES]] = (
            n, nb, rows, harm, self.fold, nh.max(), len(self.entries))
        meta[[M_NH, M_TIE, M_START, M_TERMS]] = offsets[:-1]
        for table, at in zip(tables, offsets[:-1]):
            meta[at:at + len(table)] = table
        return Template(self.labels, self.names, coef0, coef1, meta)


@dataclass(frozen=True, eq=False)
class Template:
    """A family packed for W = 0 plus its part proportional to W (see :class:`Builder`)."""

    labels: tuple
    names: tuple
    coef0: np.ndarray
    coef1: np.ndarray
    meta: np.ndarray

    def at(self, omega):
        """Return the :class:`Packed` family at W = ``omega`` (validated by the caller)."""
        return Packed(self.labels, self.names, self.coef0 + omega * self.coef1, self.meta,
                      float(omega))
