"""
``gear-dyn orbits``: every periodic branch a sweep reveals, continued, with its special points.

Seeds: the periodic points (period 1 to ``max_period``) of an up and a down sweep of the
command's own over the range (or of ``--from-sweep RESULT``).  Each seed not already on a
continued branch is solved by Newton (period P of the sweep point) and continued both ways
over the range by pseudo-arclength (:mod:`gear_dyn_ros.analysis.continuation`), so one
call on a model with a jump returns the whole S-curve: both stable branches, the unstable
one between, and the folds or grazing points where they meet.  ``--omega START STOP STEP``
sets the range and the initial arclength step (the largest is 5 STEP).

Files: ``branches.csv`` (one row per continuation point), ``bifurcations.csv`` (one row per
special point), ``result.json`` (format ``gear_dyn_ros.orbits/1``: model, settings, seeds,
each branch's message and counts, the special points with their multipliers; written last,
with each file's status) and the plots ``orbit_bifurcation``, ``orbit_amplitude_frequency``
and ``orbit_multipliers`` (PNG + SVG).
"""

from dataclasses import dataclass, field
from pathlib import Path
import time

import numpy as np

from ..analysis.continuation import continue_branch
from ..analysis.orbits import newton_orbit, OrbitMap
from ..analysis.results import _raise_failed, _write_csv, failed_files, stamp, write_json
from ..core.errors import ConfigError

FORMAT = 'gear_dyn_ros.orbits/1'
BRANCH_COLUMNS = ('branch', 'omega', 'period', 'dte', 'dte_rate', 'dte_min', 'dte_max',
                  'max_multiplier', 'stable')
BIFURCATION_COLUMNS = ('branch', 'kind', 'omega', 'dte_min', 'dte_max', 'multipliers')
#: Branches continued at most by one call.
MAX_BRANCHES = 24


@dataclass
class OrbitsResult:
    """The branches of one ``orbits`` run and where their seeds came from."""

    branches: list = field(default_factory=list)
    seeds: list = field(default_factory=list)
    elapsed_s: float = 0.0
    messages: list = field(default_factory=list)


def sweep_seeds(results, max_period=8):
    """Yield ``(W, cycle points (P, 2), P, direction)`` of every periodic sweep point."""
    for d, r in results.items():
        periods = r.stats['period']
        for i, w in enumerate(r.omega):
            p = periods[i]
            if np.isfinite(p) and 1 <= p <= max_period and r.poincare.shape[1] >= p:
                pts = r.poincare[i, -int(p):]
                if np.all(np.isfinite(pts)):
                    yield float(w), pts, int(p), d


def covered(branches, omega, cycle, period, tol=2e-2):
    """Whether a branch of this period passes within ``tol`` of any point of ``cycle``."""
    for br in branches:
        if br.period != period or len(br.points) < 2:
            continue
        w = br.omega
        for i in range(len(w) - 1):
            a, b = w[i], w[i + 1]
            if not (min(a, b) - 1e-12 <= omega <= max(a, b) + 1e-12):
                continue
            f = 0.0 if a == b else (omega - a) / (b - a)
            x = br.points[i].state + f * (br.points[i + 1].state - br.points[i].state)
            scale = 1.0 + float(np.max(np.abs(x)))
            if np.min(np.max(np.abs(cycle - x[None, :]), axis=1)) <= tol * scale:
                return True
    return False


def run_orbits(model, omega, sweeps, settings, period=None, max_period=8, switch=False,
               max_branches=MAX_BRANCHES, progress=None):
    """
    Continue every branch that the ``sweeps`` ({direction: SweepResult}) reveal.

    ``omega``: (start, stop, step); ``settings``: the (integrator, sampling, window)
    objects; ``period``: only seeds of this period (None: 1 to ``max_period``).
    Returns an :class:`OrbitsResult`.
    """
    start, stop, step = (float(v) for v in omega)
    integrator, sampling, _ = settings
    opts = {'samples_per_mesh': sampling.samples_per_mesh, 'integrator': integrator,
            'poincare_phase': sampling.poincare_phase}
    out = OrbitsResult()
    t0 = time.perf_counter()
    maps = {}
    for w, cycle, p, d in sweep_seeds(sweeps, max_period):
        if (period is not None and p != period) or not start <= w <= stop:
            continue
        if len(out.branches) >= max_branches:
            out.messages.append(f'stopped after {max_branches} branches')
            break
        if covered(out.branches, w, cycle, p):
            continue
        omap = maps.get(p) or maps.setdefault(p, OrbitMap(model, w, p, **opts))
        omap.set_omega(w)
        orbit = newton_orbit(omap, cycle[-1])
        if not orbit.converged:
            out.messages.append(f'seed W = {w:.6g} ({d}, period {p}): {orbit.message}')
            continue
        if covered(out.branches, w, orbit.state[None, :], p, tol=1e-3):
            continue
        if p > 1 and omap.profile(orbit.state).gap < 1e-4:
            # the sweep's period-p points were still closing in on an orbit of a shorter
            # period (near a period doubling): that orbit's branch is seeded on its own
            continue
        try:
            new = continue_branch(model, w, orbit.state, (start, stop), p, ds=step,
                                  ds_max=5 * step, switch=switch, **opts)
        except ConfigError as exc:
            out.messages.append(f'seed W = {w:.6g} ({d}, period {p}): {exc}')
            continue
        out.seeds.append({'omega': w, 'direction': d, 'period': p,
                          'state': orbit.state.tolist(), 'branch': len(out.branches)})
        out.branches += [br for br in new if len(br) >= 2]
        if progress is not None:
            progress(len(out.branches))
    out.elapsed_s = time.perf_counter() - t0
    return out


def branch_rows(branches):
    """Yield the rows of ``branches.csv``."""
    for k, br in enumerate(branches):
        for p in br.points:
            yield p.as_row(k)


def bifurcation_rows(branches):
    """Yield the rows of ``bifurcations.csv``, along each branch."""
    for k, br in enumerate(branches):
        for b in br.bifurcations:
            yield b.as_row(k)


def save_orbits(out_dir, result, metadata, sweeps=None, plots=True, title='', scales=None):
    """
    Write branches.csv, bifurcations.csv, the plots and result.json (last) into ``out_dir``.

    Returns the path of result.json; raises OutputError naming the first file that could
    not be written (after writing the others).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    _write_csv(out / 'branches.csv', BRANCH_COLUMNS, branch_rows(result.branches), files)
    _write_csv(out / 'bifurcations.csv', BIFURCATION_COLUMNS,
               bifurcation_rows(result.branches), files)
    if plots:
        from ..analysis.orbit_plots import save_orbit_plots
        save_orbit_plots(result.branches, out, sweeps, title, files, scales)
    meta = dict(metadata)
    meta.update({
        'format': FORMAT,
        **stamp(),
        'status': 'partial' if failed_files(files) else 'complete',
        'elapsed_s': result.elapsed_s,
        'seeds': result.seeds,
        'messages': result.messages,
        'branches': [{'branch': k, 'period': br.period, 'points': len(br.points),
                      'omega_min': float(br.omega.min()), 'omega_max': float(br.omega.max()),
                      'unstable_points': int(np.count_nonzero(~br.stable)),
                      'map_evaluations': br.evaluations, 'message': br.message}
                     for k, br in enumerate(result.branches)],
        'bifurcations': [{
            'branch': k, 'kind': b.kind, 'omega': b.omega, 'located': b.located,
            'bracket': b.bracket, 'state': b.point.state.tolist(),
            'dte_min': b.point.dte_min, 'dte_max': b.point.dte_max,
            'u_min': b.point.u_min, 'u_max': b.point.u_max,
            'multipliers': [[float(m.real), float(m.imag)] for m in b.point.multipliers]}
            for k, br in enumerate(result.branches) for b in br.bifurcations],
        'files': files,
    })
    write_json(out / 'result.json', meta)
    _raise_failed(out, files, 'result.json lists what was written (status partial)')
    return out / 'result.json'
