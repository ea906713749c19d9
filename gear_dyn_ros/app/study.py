"""
The paper's dynamic study (section 3) on the NASA preset, with a report of the findings.

The report sets our results beside each finding the paper states.

:func:`run_paper_study` runs, in parallel processes: forward and reverse motion up/down
sweeps (Figs. 22, 23), the backlash study b = 0.01 ... 0.04 in (Figs. 25, 26), the damping
study zeta = 0.01, 0.03, 0.05 (Figs. 27, 28) and the four regimes of Fig. 24 on their
branches; it writes every result file and plot, the separation/backside tables (Tables 2,
3) and ``report.md``.  Each finding is checked by a small rule on our numbers, and the
report says whether we agree and, where not, why.
"""

import copy
from dataclasses import dataclass
import math
from pathlib import Path
import time

import numpy as np

from ..analysis import results as res
from ..analysis.contact import event_rows
from ..analysis.plotting import (amplitude_overlay, bifurcation_overlay, save_figure,
                                 save_sweep_plots)
from ..analysis.sweep import lyapunov_row, omega_grid, run_sweep, sweep_grid
from ..analysis.targets import load_targets, residual_rows
from ..core.config import load_config, resolve
from ..core.errors import ConfigError
from ..core.model import dimensionless_model, normal_backlash
from ..core.settings import flat_settings, split_settings

INCH = 0.0254
GEOMETRY_FILE = 'nasa_12_36_geometry.yaml'
#: The presets the study runs: the geometry estimate and the one calibrated to Tables 2-3.
PRESETS = ('nasa_12_36', 'nasa_12_36_paper')
#: The target files of Tables 2 and 3 (config/targets/), by the finding basis they feed.
TABLE_TARGETS = {'table2': 'paper_table2', 'table3': 'paper_table3'}
#: Section 3.2's backlash values b (inch), *transverse* in the paper; the model's b is along
#: the normal line of action: b_n = b_t cos(alpha_n) cos(beta) (core.model.normal_backlash).
BACKLASH_IN = (0.01, 0.02, 0.03, 0.04)
DAMPING = (0.01, 0.03, 0.05)
#: Fig. 24: (label, W, sweep direction, what the paper reports).
REGIMES = (('I', 0.459, 'down', 'non-periodic, complex Poincare map', 0),
           ('II', 1.684, 'down', '2T subharmonic (two Poincare points)', 2),
           ('III', 1.098, 'up', '1/4 subharmonic', 4),
           ('IV', 0.512, 'up', 'unsteady, probably chaotic (fractal Poincare map)', 0))
#: Table 2 (forward motion): (direction, kind, start W, end W) of the paper (its "3.362"
#: for the start of C sweeping down is 0.3362 by its own D row; config/targets/).
TABLE2 = (('down', 'separation', 2.1043, 0.5072), ('down', 'separation', 0.4716, 0.3516),
          ('down', 'separation', 0.3362, 0.2949), ('up', 'separation', 1.8911, 2.1062),
          ('up', 'separation', 0.8490, 1.1516), ('up', 'separation', 0.4851, 0.5120),
          ('up', 'separation', 0.3266, 0.3362), ('down', 'backside', 0.5062, 0.4726))
#: Table 3 (reverse motion).
TABLE3 = (('down', 'separation', 2.0418, 1.3024), ('down', 'separation', 1.0795, 0.6551),
          ('down', 'separation', 0.5072, 0.4438), ('up', 'separation', 1.9573, 2.0438),
          ('up', 'separation', 0.9172, 1.0795), ('up', 'separation', 0.4927, 0.5072))


@dataclass
class Finding:
    """One statement of the paper, what we find, and the verdict."""

    section: str
    paper: str
    ours: str
    verdict: str
    why: str = ''
    #: What the statement rests on: 'table2' / 'table3' (numbers a calibration may have
    #: been fitted to) or '' (not a calibration target).
    basis: str = ''
    #: True where this preset's calibration was fitted to ``basis``: agreement is then by
    #: construction, not a validation.
    fitted: bool = False


def normal_half_backlash(cfg, b_transverse_in):
    """
    Return the model's b (m, along the normal line of action) of a transverse b in inch.

    b_n = b_t cos(alpha_n) cos(beta) with the file's pressure and spiral angles
    (:func:`gear_dyn_ros.core.model.normal_backlash`); the file's ``backlash`` is 2 b_n.
    """
    return normal_backlash(b_transverse_in * INCH, math.radians(cfg['normal_pressure_angle']),
                           math.radians(cfg['spiral_angle']))


def calibrated_to(cfg):
    """Return the finding bases ('table2', 'table3') a preset's calibration was fitted to."""
    sources = cfg.get('sources')
    cal = sources.get('calibration') if isinstance(sources, dict) else None
    names = cal.get('targets', []) if isinstance(cal, dict) else []
    return {basis for basis, name in TABLE_TARGETS.items() if name in names}


def _backlash_config(cfg, backlash):
    """
    Return the preset for another backlash (``backlash``: total normal backlash, m).

    The paper recomputes the mesh stiffness for every backlash (Fig. 25, thinner teeth): an
    estimated preset gets its forward flank re-estimated from the geometry; a calibrated
    preset keeps its fitted stiffness and TE (re-estimating would undo the fit), so only b
    changes there.
    """
    out = copy.deepcopy(cfg)
    if not calibrated_to(cfg):
        from .stiffness import estimate_flank
        out['flanks']['forward'] = estimate_flank(GEOMETRY_FILE, 'forward', backlash=backlash)
    out['backlash'] = backlash
    return out


def _models(cfg):
    models = {'forward': dimensionless_model(cfg, 'forward')[0],
              'reverse': dimensionless_model(cfg, 'reverse')[0]}
    for b in BACKLASH_IN:
        models[f'b={b}in'] = dimensionless_model(
            _backlash_config(cfg, 2 * normal_half_backlash(cfg, b)), 'forward')[0]
    for z in DAMPING:
        models[f'zeta={z}'] = dimensionless_model(cfg, 'forward', damping_ratio=z)[0]
    return models


def _near(values, target, tol):
    return bool(np.any(np.abs(np.asarray(values) - target) <= tol))


def _in_band(r, lo, hi):
    return (r.omega >= lo) & (r.omega <= hi)


def _events_md(rows, paper):
    lines = ['| direction | kind | start W | start min | start max | end W | end min | '
             'end max |', '|---|---|---|---|---|---|---|---|']
    for e in rows:
        lines.append(f"| {e['direction']} | {e['kind']} | {e['start_omega']:.4f} | "
                     f"{e['start_dte_min']:.4f} | {e['start_dte_max']:.4f} | "
                     f"{e['end_omega']:.4f} | {e['end_dte_min']:.4f} | "
                     f"{e['end_dte_max']:.4f} |")
    lines += ['', 'The paper (start W -> end W):', '']
    lines += [f'- {d} {k}: {a} -> {b}' for d, k, a, b in paper]
    return '\n'.join(lines)


def _share_verdict(count, total):
    """Verdict of 'all of them': agree (all), partly (some), disagree (none), not shown."""
    if total == 0:
        return 'not shown'
    return 'agree' if count == total else ('partly' if count else 'disagree')


def _bands_text(bands):
    """Return bands of W as plain text, e.g. '0.506-0.473, 0.35-0.33', or 'none'."""
    return ', '.join(f'{a:.4g}-{b:.4g}' for a, b in bands) or 'none'


def _all_events(results):
    rows = []
    for r in results.values():
        s = r.stats
        rows += event_rows(r.direction, r.omega, s['dte_min'], s['dte_max'],
                           s['frac_separation'], s['frac_backside'])
    return rows


def _bands(rows, kind, direction):
    return [(e['start_omega'], e['end_omega']) for e in rows
            if e['kind'] == kind and e['direction'] == direction]


def unsteady_mask(r):
    """
    Frequencies of a sweep whose response is chaotic or quasi-periodic.

    From the Lyapunov regime labels where the sweep has them (``lyapunov=True``: a
    response without a period that is a transient, still settling, does not count), else
    from the period alone (no period up to ``period_max``).
    """
    extra = getattr(r, 'extra', None)
    if extra and 'regime' in extra:
        return np.isin(np.asarray(extra['regime']), ('chaotic', 'quasi_periodic'))
    return np.asarray(r.stats['period']) == 0


def chaotic_mask(r):
    """Frequencies labelled chaotic (Lyapunov), else without a period (no labels)."""
    extra = getattr(r, 'extra', None)
    if extra and 'regime' in extra:
        return np.asarray(extra['regime']) == 'chaotic'
    return np.asarray(r.stats['period']) == 0


def _labels(r):
    return 'regime labels' if getattr(r, 'extra', None) else 'periods'


def check_forward(fw):
    """Check the findings of section 3.1 (Fig. 22, Table 2) on the forward sweeps."""
    up, down = fw['up'], fw['down']
    rows = _all_events(fw)
    out = []
    low = _in_band(up, 0.0, 0.46)
    periodic = int(np.count_nonzero(up.stats['period'][low] == 1))
    n_low = int(low.sum())
    sep_up = _bands(rows, 'separation', 'up')
    # The statement includes the jump of case D (0.3266-0.3362) on the way: periodic but
    # without separation near W = 1/3 is only part of it.
    band_d = any(a <= 0.3362 + 0.02 and b >= 0.3266 - 0.02 for a, b in sep_up)
    verdict = _share_verdict(periodic, n_low)
    if verdict == 'agree' and not band_d:
        verdict = 'partly'
    out.append(Finding('3.1', 'Sweeping up, the response is periodic up to W = 0.46.',
                       f'{periodic} of {n_low} up-sweep frequencies below 0.46 '
                       'have period 1.',
                       verdict, '' if verdict != 'partly' or periodic < n_low else
                       'periodic, but without the separation jump of case D (W = '
                       '0.3266-0.3362) the statement makes on the way'))
    near = {w: any(a - 0.06 <= w <= b + 0.06 for a, b in sep_up) for w in (1 / 3, 0.5, 1.0,
                                                                           2.0)}
    out.append(Finding(
        '3.1', 'Tooth separation in the sweep up near the third (W ~ 0.33) and second '
        '(W ~ 0.5) super-harmonic resonances, the primary resonance (W ~ 1) and the '
        'principal parametric resonance (W ~ 2); Table 2 cases D, C, B, A.',
        'separation bands sweeping up: ' + ', '.join(f'{a:.2f}-{b:.2f}' for a, b in sep_up),
        'agree' if all(near.values()) else ('partly' if any(near.values()) else 'disagree'),
        '' if all(near.values()) else 'missing near W = ' + ', '.join(
            f'{w:.2f}' for w, ok in near.items() if not ok) + ': our estimated stiffness '
        "and TE harmonics (not the paper's FEM values) excite those resonances less.",
        basis='table2'))
    sep_down = _bands(rows, 'separation', 'down')
    top_up = max((b for a, b in sep_up if a > 1.5), default=np.nan)
    start_up = min((a for a, b in sep_up if a > 1.5), default=np.nan)
    low_down = min((b for a, b in sep_down if a > 1.5), default=np.nan)
    softening = np.isfinite(low_down) and np.isfinite(start_up) and low_down < start_up
    out.append(Finding(
        '3.1', 'The parametric-resonance branch is softening: sweeping down, separation '
        'persists from W ~ 2.1 far down (to 0.5072 in Table 2, case A).',
        f'sweeping down, the separation that starts near W = 2 lasts down to '
        f'{low_down:.3f}; sweeping up it ends at {top_up:.3f}.',
        ('agree' if low_down <= 0.6 else 'partly') if softening else 'disagree',
        f'the softening branch ends at W = {low_down:.2f} instead of 0.51: with our '
        'stiffness/TE estimate it loses stability earlier' if softening and low_down > 0.6
        else '', basis='table2'))
    back_down = _bands(rows, 'backside', 'down')
    back_up = _bands(rows, 'backside', 'up')
    out.append(Finding(
        '3.1', 'Backside contact (a hardening branch) only in the sweep down, between W = '
        "0.5062 and 0.4726 (case A'); none sweeping up.",
        f'backside sweeping down: {_bands_text(back_down)}; sweeping up: '
        f'{_bands_text(back_up)}; '
        f"lowest lambda bar {down.stats['dte_min'].min():.3f}.",
        'agree' if back_down and not back_up else 'disagree',
        '' if back_down else 'our deepest excursion does not pass lambda bar = -1: the '
        'response amplitude depends on the stiffness and TE harmonics, which are estimates '
        'here', basis='table2'))
    aperiodic = np.round(np.concatenate([r.omega[unsteady_mask(r)]
                                         for r in (up, down)]), 3).tolist()
    unsteady = [w for w, r in ((0.46, down), (0.51, up))
                if _near(r.omega[unsteady_mask(r)], w, 0.02)]
    out.append(Finding(
        '3.1', 'Unsteady (chaotic or quasi-periodic) responses near the super-harmonic '
        'resonances, W ~ 0.46 (down) and 0.51 (up).',
        ('frequencies labelled chaotic or quasi-periodic (Lyapunov exponent and regime '
         f'rules): {aperiodic or "none"}.' if _labels(up) == 'regime labels' else
         f'frequencies with no period <= 32: {aperiodic or "none"}.'),
        'agree' if len(unsteady) == 2 else ('partly' if unsteady else 'disagree'),
        '' if len(unsteady) == 2 else 'our super-harmonic resonances are weaker (estimated '
        'harmonics), and stay periodic'))
    return out, rows


def check_reverse(rv):
    """Check the findings on the reverse motion (Fig. 23, Table 3)."""
    rows = _all_events(rv)
    periods = sorted({int(p) for r in rv.values() for p in r.stats['period']})
    backside = any(r.stats['frac_backside'].max() > 0 for r in rv.values())
    out = [Finding('3.1', 'Reverse motion: only tooth separation, no backside contact.',
                   f"backside contact: {'yes' if backside else 'none'}; separation bands: "
                   f"{len([e for e in rows if e['kind'] == 'separation'])}.",
                   'agree' if not backside and rows else 'disagree', basis='table3'),
           Finding('3.1', 'Reverse motion: periodic (one line) and 2T-subharmonic (two lines) '
                   'responses only, no complex dynamics.', f'periods found: {periods}.',
                   'agree' if set(periods) <= {1, 2} else (
                       'partly' if set(periods) & {1, 2} else 'disagree'),
                   '' if set(periods) <= {1, 2} else '0 = no period up to 32 found')]
    return out, rows


def check_backlash(studies, scales_b, means):
    """Check the findings of section 3.2 (Figs. 25, 26)."""
    back = {k: int(sum(np.count_nonzero(r.stats['frac_backside'] > 0) for r in v.values()))
            for k, v in studies.items()}
    amp = {k: max(float(np.max((r.stats['dte_max'] - r.stats['dte_min']) * scales_b[k]))
                  for r in v.values()) for k, v in studies.items()}
    keys = list(studies)
    decreasing = all(back[a] >= back[b] for a, b in zip(keys, keys[1:]))
    steps = [amp[b] - amp[a] for a, b in zip(keys, keys[1:])]
    if not any(back.values()):
        back_verdict = 'not shown'
    elif back[keys[0]] == 0:
        back_verdict = 'disagree'
    elif decreasing and back[keys[-1]] == 0:
        back_verdict = 'agree'
    else:
        back_verdict = 'partly' if decreasing else 'disagree'
    if all(d > 1e-12 for d in steps):
        amp_verdict = 'agree'
    else:
        amp_verdict = 'partly' if all(d >= -1e-12 for d in steps) else 'disagree'
    return [
        Finding('3.2', 'Increasing the backlash decreases the probability of backside '
                'contact; none at b = 0.04 in, some at 0.01-0.03 in.',
                'frequencies with backside contact: ' + ', '.join(f'{k}: {v}' for k, v in
                                                                  back.items()) + '.',
                back_verdict,
                'no backside contact at any backlash with our estimated excitation (see 3.1)'
                if back_verdict == 'not shown' else ''),
        Finding('3.2', 'The vibration amplitude grows with the backlash.',
                'largest peak-to-peak DTE: ' + ', '.join(f'{k}: {v * 1e6:.0f} um' for k, v in
                                                         amp.items()) + '.',
                amp_verdict,
                '' if amp_verdict == 'agree' else 'a response that never reaches the '
                'backside depends on b only through the stiffness (b shifts the origin of '
                'lambda); the small stiffness change of thinner teeth moves it little'),
        Finding('3.2', 'The mean mesh stiffness falls with the backlash (Fig. 25, thinner '
                'teeth).', 'mean K_m from the geometry estimate: ' + ', '.join(
                    f'{k}: {v:.4g} N/m' for k, v in means.items()) + '.',
                'agree' if all(means[a] > means[b] for a, b in zip(keys, keys[1:])) else
                'disagree') if means is not None else
        Finding('3.2', 'The mean mesh stiffness falls with the backlash (Fig. 25, thinner '
                'teeth).', 'not re-estimated: this preset keeps its calibrated stiffness at '
                'every backlash.', 'not compared'),
    ]


def check_damping(studies):
    """Check the findings of section 3.3 (Figs. 27, 28)."""
    amp = {k: max(float(np.max(r.stats['dte_max'] - r.stats['dte_min'])) for r in v.values())
           for k, v in studies.items()}
    back = {k: int(sum(np.count_nonzero(r.stats['frac_backside'] > 0) for r in v.values()))
            for k, v in studies.items()}
    odd = {k: int(sum(np.count_nonzero(r.stats['period'] != 1) for r in v.values()))
           for k, v in studies.items()}
    chaotic = {k: int(sum(np.count_nonzero(chaotic_mask(r)) for r in v.values()))
               for k, v in studies.items()}
    labelled = all(_labels(r) == 'regime labels' for v in studies.values()
                   for r in v.values())
    keys = list(studies)
    depends = len(set(odd.values())) > 1
    # The whole statement: chaotic and subharmonic responses, changing with the damping.
    if any(chaotic.values()) and any(odd[k] > chaotic[k] for k in keys) and depends:
        chaos_verdict, chaos_why = 'agree', ''
    elif any(odd.values()):
        chaos_verdict = 'partly'
        chaos_why = ('no chaotic response found' if not any(chaotic.values())
                     else 'no subharmonic response found' if all(
                         odd[k] == chaotic[k] for k in keys) else
                     'the same count at every damping')
    else:
        chaos_verdict, chaos_why = 'disagree', ''
    steps = [amp[b] - amp[a] for a, b in zip(keys, keys[1:])]
    if all(d < -1e-12 for d in steps):
        amp_verdict = 'agree'
    else:
        amp_verdict = 'partly' if all(d <= 1e-12 for d in steps) else 'disagree'
    if back[keys[0]] == 0:
        back_verdict = 'not shown' if not any(back.values()) else 'disagree'
    else:
        back_verdict = ('agree' if all(back[a] >= back[b] for a, b in zip(keys, keys[1:]))
                        else 'disagree')
    return [
        Finding('3.3', 'Higher damping reduces the vibration amplitude.',
                'largest peak-to-peak lambda bar: ' + ', '.join(f'{k}: {v:.3f}' for k, v in
                                                                amp.items()) + '.',
                amp_verdict),
        Finding('3.3', 'Double-sided impacts vanish gradually with damping.',
                'frequencies with backside contact: ' + ', '.join(f'{k}: {v}' for k, v in
                                                                  back.items()) + '.',
                back_verdict,
                'no backside contact even at zeta = 0.01 here' if back_verdict == 'not shown'
                else ''),
        Finding('3.3', 'Chaotic and subharmonic responses may exist depending on damping.',
                'frequencies not of period 1: '
                + ', '.join(f'{k}: {v}' for k, v in odd.items())
                + ('; of them labelled chaotic (a positive, converged Lyapunov exponent): '
                   if labelled else
                   '; of them with no period up to 32 (chaotic or quasi-periodic): ')
                + ', '.join(f'{k}: {v}' for k, v in chaotic.items()) + '.',
                chaos_verdict, chaos_why),
    ]


def table_targets(basis):
    """Return the :class:`~gear_dyn_ros.analysis.targets.Targets` of Table 2 or 3."""
    return load_targets(TABLE_TARGETS[basis])


def check_table(results, basis):
    """
    Score Table 2 or 3 band by band: one finding per band (and per 'no band' row).

    Each band of the paper is aligned with our bands as ``gear-dyn calibrate`` does
    (:func:`gear_dyn_ros.analysis.targets.residual_rows`, the paper's contact rule): agree
    when its start and end W are within 0.01 and every min / max lambda bar within 0.1,
    partly when the band is there but off, disagree when it is missing.
    """
    t = table_targets(basis)
    rows = residual_rows(t, results)
    table = 'Table 2' if basis == 'table2' else 'Table 3'
    out = []
    for f in t.features:
        label = f" {f['label']}" if f.get('label') else ''
        head = f"{f['contact']} {f['direction']}{label}"
        mine = [r for r in rows if r['feature'] == head or r['feature'].startswith(head + ' ')]
        if f['kind'] == 'no_band':
            n = int(mine[0]['fitted']) if mine else 0
            out.append(Finding(f'3.1 {table}', f"{table}: no {f['contact']} contact "
                               f"sweeping {f['direction']}.", f'{n} frequencies with it.',
                               'agree' if n == 0 else 'disagree', basis=basis))
            continue
        paper = (f"{table} case{label}, {f['contact']} sweeping {f['direction']}: W = "
                 f"{f['start']['omega']} -> {f['end']['omega']}.")
        if not mine or not all(math.isfinite(r['fitted']) for r in mine):
            out.append(Finding(f'3.1 {table}', paper, 'no such band.', 'disagree',
                               'missing in our sweep', basis=basis))
            continue
        get = {r['feature'][len(head) + 1:]: r for r in mine}
        worst = max(abs(r['residual']) for r in mine)
        ours = (f"W = {get['start omega']['fitted']:.4f} -> {get['end omega']['fitted']:.4f}"
                f'; largest error {worst:.2g} tolerances (0.01 in W, 0.1 in lambda bar).')
        out.append(Finding(f'3.1 {table}', paper, ours, 'agree' if worst <= 1.0 else 'partly',
                           '' if worst <= 1.0 else 'the band is there, its edges or levels '
                           'are off by more than the tolerance', basis=basis))
    return out


def regimes(model, settings, out_dir, omega=(0.2, 3.5, 0.01)):
    """
    Fig. 24: the four regimes on their branches (``settings``: the three objects).

    Each W is reached as the study's sweeps reach it: along the study's grid ``omega``
    from below (up) or above (down), then at W itself.
    """
    findings = []
    grid = omega_grid(*omega)
    for label, w, direction, paper, period_paper in REGIMES:
        path = grid[grid < w] if direction == 'up' else grid[grid > w]
        omegas = np.append(path, w)
        _, solver = run_sweep(model, omegas, direction, settings, keep_solver=True)
        start = (solver.y, solver.t, solver.phase_index)
        points, _, samples = solver.record(settings[2].record, samples=True)
        samples.samples_per_mesh = settings[1].samples_per_mesh
        lyap = lyapunov_row(solver, samples, settings[1].samples_per_mesh, settings[2], start)
        row = res.save_single_run(Path(out_dir) / f'fig24_{label}', samples, points,
                                  {'case': label, 'direction': direction, **lyap})
        ours, regime = row['period'], lyap['regime']
        if period_paper:
            verdict = 'agree' if regime == 'periodic' and ours == period_paper else 'disagree'
        elif label == 'IV':  # 'unsteady, probably chaotic'
            verdict = ('agree' if regime == 'chaotic' else 'partly' if regime in (
                'quasi_periodic', 'transient') else 'disagree')
        else:  # 'non-periodic, complex Poincare map'
            verdict = ('agree' if regime in ('chaotic', 'quasi_periodic') else 'partly'
                       if regime == 'transient' else 'disagree')
        findings.append(Finding(
            '3.1 Fig. 24', f'Case {label}, W = {w} ({direction}): {paper}.',
            f"{regime}, period {ours or 'none up to 32'}, largest Lyapunov exponent "
            f"{lyap['lyapunov']:.3g} per mesh period; DTE {row['dte_min']:.3f} .. "
            f"{row['dte_max']:.3f}, separation {row['frac_separation']:.0%}.", verdict,
            '' if verdict == 'agree' else 'the regime depends on the branch structure, '
            'which our estimated stiffness and TE change'))
    return findings


def _why(f):
    """Return the why cell: a fitted finding says so first."""
    if not f.fitted:
        return f.why
    table = 'Table 2' if f.basis == 'table2' else 'Table 3'
    return (f'FITTED: this preset was calibrated to {table}, so agreement here is by '
            'construction, not a validation' + (f'; {f.why}' if f.why else ''))


def write_report(out, findings, tables, timings, settings, preset='nasa_12_36',
                 fitted=(), branches=None):
    """Write ``report.md`` of one preset (``branches``: per motion, see study_branches)."""
    branches = branches or {}
    counts = {v: sum(f.verdict == v for f in findings) for v in
              ('agree', 'partly', 'disagree', 'not shown', 'not compared')}
    if fitted:
        caveat = ('Its mesh stiffness harmonics, transmission error, load and backlash were '
                  "*calibrated* (gear-dyn calibrate) to the paper's " + ' and '.join(
                      'Table 2' if b == 'table2' else 'Table 3' for b in sorted(fitted))
                  + '; findings resting on those tables are marked FITTED: agreement on '
                  'them is by construction. The others are checks of the calibrated model.')
    else:
        caveat = ('The mesh stiffness harmonics, transmission error, inertias, pressure '
                  "angle and the main study's backlash are *estimates* (the paper gives no "
                  'numbers for them), so where the nonlinear regimes sit on the W axis '
                  'differs.')
    lines = [
        "# The paper's dynamic study, reproduced", '',
        'Molaie, Samani, Zippo, Pellicano: *Spiral Bevel Gears: nonlinear dynamic model based '
        f'on accurate static stiffness evaluation*, section 3, on the preset `{preset}` '
        f'(`config/{preset}.yaml`).', '',
        "**Read this first.** The model and the procedure are the paper's (eq. 12-14, up and "
        'down sweeps with continuation). ' + caveat + ' The comparison below is of '
        'the findings the paper states in words and tables.', '',
        f"Verdicts: {counts['agree']} agree, {counts['partly']} partly, "
        f"{counts['disagree']} disagree, {counts['not shown'] + counts['not compared']} not "
        'shown or not compared.', '',
        f"Solver: RK4 with event location, {settings['steps_per_natural_period']} steps per "
        f'natural period; {timings}.', '',
        '## Findings', '', '| section | the paper | we find | verdict | why |',
        '|---|---|---|---|---|']
    for f in findings:
        lines.append(f'| {f.section} | {f.paper} | {f.ours} | **{f.verdict}** | {_why(f)} |')
    lines += ['', '## Forward motion (Fig. 22)', '',
              '![bifurcation](forward/bifurcation.png)', '',
              '![amplitude](forward/amplitude_frequency.png)', '',
              *([branches['forward'], ''] if branches.get('forward') else []),
              '### Separation and backside contact, forward motion (Table 2)', '',
              tables['forward'], '', '## Reverse motion (Fig. 23)', '',
              '![bifurcation](reverse/bifurcation.png)', '',
              '![amplitude](reverse/amplitude_frequency.png)', '',
              *([branches['reverse'], ''] if branches.get('reverse') else []),
              '### Separation and backside contact, reverse motion (Table 3)', '',
              tables['reverse'], '', '## Nonlinear regimes (Fig. 24)', '']
    for label, w, direction, _, _ in REGIMES:
        lines += [f'Case {label}, W = {w}, sweep {direction}:', '',
                  f'![time](fig24_{label}/time_history.png) '
                  f'![phase](fig24_{label}/phase_portrait.png) '
                  f'![poincare](fig24_{label}/poincare_map.png)', '']
    lines += ['## Backlash (Figs. 25, 26)', '',
              "The paper's b = 0.01 ... 0.04 in are transverse; the model's b is along the "
              'normal line of action: b_n = b_t cos(alpha_n) cos(beta) (the factor a of eq. 3).'
              + (' Each backlash has its own mesh stiffness (thinner teeth, re-estimated from '
                 'the geometry), so W is relative to its own omega_n;' if not fitted else
                 ' The calibrated stiffness is kept at every backlash;') +
              ' the DTE is in metres.', '',
              '![backlash](backlash_amplitude.png)', '',
              '## Damping (Figs. 27, 28)', '', '![damping](damping_amplitude.png)', '',
              '![damping](damping_bifurcation.png)', '']
    path = Path(out) / 'report.md'
    path.write_text('\n'.join(lines) + '\n')
    return path


def study_preset(preset, out_dir, workers=None, progress=False, omega=(0.2, 3.5, 0.01),
                 transient=1000, record=200, samples_per_mesh=32, executor=None):
    """Run every dynamic study of section 3 on one preset; returns (report path, findings)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cfg = load_config(preset)
    fitted = calibrated_to(cfg)
    models = _models(cfg)
    settings = split_settings({'transient': transient, 'record': record,
                               'samples_per_mesh': samples_per_mesh})
    omegas = omega_grid(*omega)
    unique = {k: m for k, m in models.items()
              if k in ('forward', 'reverse') or m not in (models['forward'],)}
    done = sweep_grid(unique, omegas, ('up', 'down'), settings, workers=workers,
                      progress=progress, lyapunov=True, executor=executor)
    for k, m in models.items():
        if k not in done:
            done[k] = done['forward']
    t_sweeps = time.perf_counter() - t0
    integrator, sampling, window = settings
    full = dict(flat_settings(integrator, window), poincare_phase=sampling.poincare_phase)
    scales = {f'b={b}in': normal_half_backlash(cfg, b) for b in BACKLASH_IN}
    means = None if fitted else {
        f'b={b}in': _backlash_config(cfg, 2 * scales[f'b={b}in'])['flanks']['forward'][
            'stiffness']['mean'] for b in BACKLASH_IN}
    title = cfg.get('name', preset)
    for k, results in done.items():
        sub = out / k
        res.save_result(sub, results, {'study': k, 'preset': preset,
                                       'model': models[k].as_dict(), 'solver': full,
                                       'omega': list(omega)})
        save_sweep_plots(results, sub, title=f'{title}, {k}')
    backlash = {k: done[k] for k in scales}
    damping = {f'zeta={z}': done[f'zeta={z}'] for z in DAMPING}
    save_figure(lambda ax: amplitude_overlay(ax, backlash, scales), out /
                'backlash_amplitude.png')
    save_figure(lambda ax: amplitude_overlay(ax, damping), out / 'damping_amplitude.png')
    save_figure(lambda ax: bifurcation_overlay(ax, damping), out / 'damping_bifurcation.png')
    branches = {k: study_branches(models[k], done[k], settings, omega, out / k / 'orbits',
                                  title=f'{title}, {k}')
                for k in ('forward', 'reverse')}
    findings, fw_rows = check_forward(done['forward'])
    rv_findings, rv_rows = check_reverse(done['reverse'])
    findings += rv_findings
    findings += check_table(done['forward'], 'table2')
    findings += check_table(done['reverse'], 'table3')
    findings += regimes(models['forward'], settings, out, omega)
    findings += check_backlash(backlash, scales, means)
    findings += check_damping(damping)
    for f in findings:
        f.fitted = f.basis in fitted
    tables = {'forward': _events_md(fw_rows, TABLE2), 'reverse': _events_md(rv_rows, TABLE3)}
    timings = (f'{len(unique) * 2} sweeps of {omegas.size} frequencies in {t_sweeps:.1f} s, '
               f'{time.perf_counter() - t0:.1f} s in all')
    return write_report(out, findings, tables, timings, full, preset, fitted,
                        branches), findings


def study_branches(model, results, settings, omega, out_dir, title=''):
    """
    Continue the branches behind a study's jumps into ``out_dir`` (``gear-dyn orbits``).

    Only where the up/down sweeps jump (``jumps.csv`` has rows): the stable branches the
    sweeps followed, the unstable ones between them and the folds or grazing points where
    the jumps happen.  Returns a Markdown paragraph for the report ('' without jumps).
    """
    from .orbits import run_orbits, save_orbits
    _, jumps = res.tables(results)
    if not jumps:
        return ''
    orbits = run_orbits(model, omega, results, settings)
    save_orbits(out_dir, orbits, {'study': title}, results, title=title)
    points = [b for br in orbits.branches for b in br.bifurcations
              if b.kind in ('fold', 'grazing_separation', 'grazing_backside')]
    jumped = ', '.join(f"{j['direction']} at W = {j['omega_before']:.3g}" for j in jumps[:8])
    near = ', '.join(f'{b.kind} {b.omega:.4f}' for b in sorted(points, key=lambda b: b.omega))
    return (f'The sweeps jump ({jumped}); the continued branches (stable solid, unstable '
            f'dashed, `gear-dyn orbits`) explain where: {near or "no fold or grazing point"}.'
            f'\n\n![branches]({out_dir.parent.name}/orbits/orbit_amplitude_frequency.png)')


def _available(presets):
    found = []
    for p in presets:
        try:
            resolve(p)
        except ConfigError:
            continue
        found.append(p)
    return found


def write_summary(out, studies):
    """
    Write the top-level ``report.md``: each finding's verdict for each preset.

    ``studies`` maps a preset to its findings (same order for every preset).  Findings a
    preset's calibration was fitted to are listed apart, so agreement on fitted numbers
    is never read as validation.
    """
    names = list(studies)
    rows = list(zip(*studies.values()))
    fitted_any = [r for r in rows if any(f.fitted for f in r)]
    free = [r for r in rows if not any(f.fitted for f in r)]

    def cell(f):
        mark = ' (FITTED)' if f.fitted else ''
        return f'**{f.verdict}**{mark}: {f.ours}'

    head = ('| section | the paper | ' + ' | '.join(names) + ' |', '|---|---|'
            + '---|' * len(names))

    def table(group):
        return [f'| {r[0].section} | {r[0].paper} | ' + ' | '.join(cell(f) for f in r) + ' |'
                for r in group]
    lines = ["# The paper's dynamic study on each preset", '',
             'Each preset was run through the whole study (its own report: '
             + ', '.join(f'[{n}]({n}/report.md)' for n in names) + '). `nasa_12_36` '
             'estimates the stiffness and TE from the geometry; `nasa_12_36_paper` is '
             "calibrated to the paper's dynamic results (Tables 2-3), not a physical "
             'estimate.', '']
    for n in names:
        c = {v: sum(f.verdict == v for f in studies[n] if not f.fitted)
             for v in ('agree', 'partly', 'disagree')}
        lines.append(f"- `{n}`, findings not fitted: {c['agree']} agree, {c['partly']} "
                     f"partly, {c['disagree']} disagree (of "
                     f'{sum(not f.fitted for f in studies[n])}).')
    lines += ['', '## Findings no calibration was fitted to', '',
              'These check the model: the Fig. 24 regimes, the backlash study (Fig. 26), the '
              'damping study (Figs. 27-28), and for a preset calibrated to one table only '
              'the other motion.', '', *head]
    lines += table(free)
    lines += ['', '## Findings on numbers a calibration was fitted to', '',
              'For a preset marked FITTED the calibration was fitted to these numbers '
              '(Table 2 forward, Table 3 reverse): agreement there is by construction, not a '
              'validation; for the other preset they are a check.', '', *head]
    lines += table(fitted_any)
    path = Path(out) / 'report.md'
    path.write_text('\n'.join(lines) + '\n')
    return path


def run_paper_study(out_dir, workers=None, progress=False, omega=(0.2, 3.5, 0.01),
                    transient=1000, record=200, samples_per_mesh=32, presets=PRESETS,
                    executor=None):
    """
    Run every dynamic study of the paper's section 3 on each preset found.

    ``executor``: an :class:`~gear_dyn_ros.analysis.executor.Executor` the sweeps run on
    (``--scheduler``; None: a local process pool of ``workers``).

    Each preset's files and report go to ``out_dir/<preset>/``; ``out_dir/report.md``
    sets the verdicts side by side.  Returns the path of the top-level report.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = _available(presets)
    if not names:
        raise ConfigError(f'study paper: none of the presets {", ".join(presets)} found')
    studies = {}
    for name in names:
        _, studies[name] = study_preset(name, out / name, workers, progress, omega,
                                        transient, record, samples_per_mesh, executor)
    return write_summary(out, studies)
