"""
gear-dyn study paper: the verdict rules on inputs of known verdict, and one coarse run.

The rules of :mod:`gear_dyn_ros.app.study` get synthetic sweep results built so that
the paper's statement clearly holds, partly holds or clearly fails.  The end-to-end run
checks that report.md says what the run's own CSV files imply.
"""

import csv
import json
import os
from pathlib import Path
import re
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from gear_dyn_ros.analysis.sweep import omega_grid, STAT_COLUMNS, SweepResult
from gear_dyn_ros.app import study
from gear_dyn_ros.app.study import (check_backlash, check_damping, check_forward,
                                    check_reverse)
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.settings import split_settings

ROOT = Path(__file__).resolve().parents[1]
GRID = omega_grid(0.2, 2.4, 0.01)
BACKLASH_KEYS = tuple(f'b={b}in' for b in study.BACKLASH_IN)
DAMPING_KEYS = tuple(f'zeta={z}' for z in study.DAMPING)
PAPER_PERIOD = {label: period for label, _, _, _, period in study.REGIMES}


def sweep_result(direction, omega=GRID, separation=(), backside=(), period=None,
                 amplitude=0.4):
    """
    Return a SweepResult in sweep order with the given contact bands and periods.

    ``separation`` and ``backside`` are (lo, hi) bands of W (inclusive); ``period`` maps W
    to a period (1 elsewhere).  lambda bar dips to 1.2 in contact, 0.5 in separation and
    -1.3 in backside contact, and its peak-to-peak is ``amplitude`` at every frequency.
    """
    w = omega[::-1] if direction == 'down' else omega

    def inside(bands):
        return np.any([(w >= lo - 1e-9) & (w <= hi + 1e-9) for lo, hi in bands] or
                      [np.zeros(w.size, bool)], axis=0)

    sep, back = inside(separation), inside(backside)
    stats = {c: np.zeros(w.size) for c in STAT_COLUMNS}
    stats['frac_separation'] = np.where(sep | back, 0.2, 0.0)
    stats['frac_backside'] = np.where(back, 0.05, 0.0)
    stats['dte_min'] = np.where(back, -1.3, np.where(sep, 0.5, 1.2))
    stats['dte_max'] = stats['dte_min'] + amplitude
    stats['period'] = np.ones(w.size)
    for w0, p in (period or {}).items():
        stats['period'][np.isclose(w, w0)] = p
    return SweepResult(direction, w, np.zeros((w.size, 1, 2)), stats)


def sweeps(up=None, down=None):
    """Return {'up': ..., 'down': ...} from keyword dicts of :func:`sweep_result`."""
    return {'up': sweep_result('up', **(up or {})), 'down': sweep_result('down', **(down or {}))}


def finding(findings, paper_start):
    """Return the one finding whose paper statement starts with ``paper_start``."""
    (f,) = [f for f in findings if f.paper.startswith(paper_start)]
    return f


PERIODIC = 'Sweeping up, the response is periodic'
SEPARATION = 'Tooth separation in the sweep up'
SOFTENING = 'The parametric-resonance branch is softening'
BACKSIDE = 'Backside contact (a hardening branch)'
UNSTEADY = 'Unsteady (chaotic or quasi-periodic)'

#: Table 2 in our grid: separation near W = 1/3, 1/2, 1, 2 sweeping up; sweeping down, a
#: softening branch separating from 2.1 on and backside contact at 0.50 .. 0.47; unsteady
#: at 0.51 (up) and 0.46 (down).
PAPER_LIKE = {'up': {'separation': [(0.32, 0.34), (0.49, 0.51), (0.85, 1.15), (1.89, 2.11)],
                     'period': {0.51: 0}},
              'down': {'separation': [(0.51, 2.1)], 'backside': [(0.47, 0.5)],
                       'period': {0.46: 0}}}


def test_forward_rules_agree_when_the_sweeps_are_the_papers():
    findings, rows = check_forward(sweeps(**PAPER_LIKE))
    assert len(findings) == 5
    assert {f.verdict for f in findings} == {'agree'}
    assert all(f.why == '' for f in findings)
    # 0.20, 0.21, ..., 0.46: 27 frequencies, all of period 1.
    assert finding(findings, PERIODIC).ours == ('27 of 27 up-sweep frequencies below 0.46 '
                                                'have period 1.')
    assert finding(findings, SEPARATION).ours == ('separation bands sweeping up: 0.32-0.34, '
                                                  '0.49-0.51, 0.85-1.15, 1.89-2.11')
    # Backside contact passes through separation: the down band goes on to 0.47.
    assert finding(findings, SOFTENING).ours == (
        'sweeping down, the separation that starts near W = 2 lasts down to 0.470; sweeping '
        'up it ends at 2.110.')
    back = finding(findings, BACKSIDE).ours
    assert back == ('backside sweeping down: 0.5-0.47; sweeping up: none; lowest lambda bar '
                    '-1.300.')
    assert finding(findings, UNSTEADY).ours == 'frequencies with no period <= 32: [0.51, 0.46].'
    assert [(e['direction'], e['kind'], e['start_omega'], e['end_omega']) for e in rows] == [
        ('up', 'separation', 0.32, 0.34), ('up', 'separation', 0.49, 0.51),
        ('up', 'separation', 0.85, 1.15), ('up', 'separation', 1.89, 2.11),
        ('down', 'separation', 2.1, 0.47), ('down', 'backside', 0.5, 0.47)]


def test_forward_rules_say_partly_when_only_some_of_the_papers_features_appear():
    # Separation 0.05 below W = 1/3 and 0.04 below 1 counts (within 0.06), 0.08 below 0.5
    # does not.
    findings, _ = check_forward(sweeps(
        up={'separation': [(0.27, 0.28), (0.4, 0.42), (0.95, 0.96), (1.9, 2.1)],
            'period': {0.3: 2}},
        down={'separation': [(0.8, 2.1)], 'period': {0.46: 0}}))
    periodic = finding(findings, PERIODIC)
    assert (periodic.verdict, periodic.ours) == (
        'partly', '26 of 27 up-sweep frequencies below 0.46 have period 1.')
    sep = finding(findings, SEPARATION)
    assert (sep.verdict, sep.ours) == (
        'partly', 'separation bands sweeping up: 0.27-0.28, 0.40-0.42, 0.95-0.96, 1.90-2.10')
    assert sep.why.startswith('missing near W = 0.50: ')
    soft = finding(findings, SOFTENING)
    assert soft.verdict == 'partly'
    assert soft.ours.endswith('lasts down to 0.800; sweeping up it ends at 2.100.')
    assert soft.why.startswith('the softening branch ends at W = 0.80 instead of 0.51')
    unsteady = finding(findings, UNSTEADY)
    assert (unsteady.verdict, unsteady.ours) == ('partly',
                                                 'frequencies with no period <= 32: [0.46].')


def test_forward_rules_disagree_with_a_hardening_branch_and_backside_contact_sweeping_up():
    findings, _ = check_forward(sweeps(
        up={'separation': [(1.9, 2.3)], 'backside': [(2.0, 2.1)]},
        down={'separation': [(2.0, 2.3)]}))
    soft = finding(findings, SOFTENING)
    assert soft.verdict == 'disagree'
    assert soft.ours.endswith('lasts down to 2.000; sweeping up it ends at 2.300.')
    back = finding(findings, BACKSIDE)
    assert back.verdict == 'disagree'
    assert back.ours == ('backside sweeping down: none; sweeping up: 2-2.1; lowest lambda bar '
                         '0.500.')
    both = check_forward(sweeps(up={'backside': [(2.0, 2.1)]}, down={'backside': [(0.5, 0.5)]}))
    assert finding(both[0], BACKSIDE).verdict == 'disagree'
    unsteady = finding(findings, UNSTEADY)
    assert (unsteady.verdict, unsteady.ours) == ('disagree',
                                                 'frequencies with no period <= 32: none.')
    sep = finding(findings, SEPARATION)
    assert (sep.verdict, sep.ours) == ('partly', 'separation bands sweeping up: 1.90-2.30')
    assert sep.why.startswith('missing near W = 0.33, 0.50, 1.00: ')


def test_forward_rules_disagree_when_nothing_separates():
    # A linear response (large load): contact everywhere, period 1 everywhere.
    findings, rows = check_forward(sweeps())
    assert rows == []
    # Periodic throughout, but the statement's jump at case D (W ~ 1/3) is missing.
    periodic = finding(findings, PERIODIC)
    assert periodic.verdict == 'partly'
    assert 'case D' in periodic.why
    soft = finding(findings, SOFTENING)
    assert soft.verdict == 'disagree'
    assert soft.ours.endswith('lasts down to nan; sweeping up it ends at nan.')
    back = finding(findings, BACKSIDE)
    assert (back.verdict, back.ours) == (
        'disagree', 'backside sweeping down: none; sweeping up: none; lowest lambda bar 1.200.')
    assert back.why.startswith('our deepest excursion does not pass lambda bar = -1')
    assert finding(findings, UNSTEADY).verdict == 'disagree'


def test_forward_unsteady_rule_needs_both_frequencies_within_002():
    down = {'period': {0.46: 0}}
    near = finding(check_forward(sweeps(up={'period': {0.52: 0}}, down=down))[0], UNSTEADY)
    far = finding(check_forward(sweeps(up={'period': {0.54: 0}}, down=down))[0], UNSTEADY)
    assert (near.verdict, far.verdict) == ('agree', 'partly')
    assert far.ours == 'frequencies with no period <= 32: [0.54, 0.46].'


def test_forward_periodic_rule_disagrees_when_no_low_frequency_is_periodic():
    f = finding(check_forward(sweeps(up={'period': dict.fromkeys(GRID[:27], 0)}))[0],
                PERIODIC)
    assert f.ours == '0 of 27 up-sweep frequencies below 0.46 have period 1.'
    assert f.verdict == 'disagree'


def test_forward_periodic_rule_is_not_shown_without_frequencies_below_046():
    f = finding(check_forward(sweeps(up={'omega': GRID[GRID > 0.5]},
                                     down={'omega': GRID[GRID > 0.5]}))[0], PERIODIC)
    assert f.ours == '0 of 0 up-sweep frequencies below 0.46 have period 1.'
    assert f.verdict == 'not shown'


def test_forward_separation_rule_disagrees_when_nothing_separates():
    f = finding(check_forward(sweeps())[0], SEPARATION)
    assert f.ours == 'separation bands sweeping up: '
    assert f.verdict == 'disagree'


def test_forward_unsteady_rule_looks_for_046_in_the_down_sweep():
    f = finding(check_forward(sweeps(up={'period': {0.46: 0, 0.51: 0}}))[0], UNSTEADY)
    assert f.ours == 'frequencies with no period <= 32: [0.46, 0.51].'
    assert f.verdict == 'partly'


def test_forward_backside_text_prints_plain_numbers():
    assert 'np.' not in finding(check_forward(sweeps(**PAPER_LIKE))[0], BACKSIDE).ours


@pytest.mark.parametrize('up, down, verdicts, ours', [
    # Separation only, periods 1 and 2: the paper.
    ({'separation': [(0.9, 1.0)], 'period': {0.95: 2}},
     {'separation': [(0.8, 1.0), (2.0, 2.1)]}, ('agree', 'agree'),
     ('backside contact: none; separation bands: 3.', 'periods found: [1, 2].')),
    # A non-periodic response besides period 1 and 2.
    ({'separation': [(0.9, 1.0)], 'period': {0.95: 0}}, {'period': {1.2: 2}},
     ('agree', 'partly'),
     ('backside contact: none; separation bands: 1.', 'periods found: [0, 1, 2].')),
    # A non-periodic and a period-3 response besides period 1.
    ({'separation': [(0.9, 1.0)], 'period': {0.95: 0, 1.2: 3}}, {}, ('agree', 'partly'),
     ('backside contact: none; separation bands: 1.', 'periods found: [0, 1, 3].')),
    # Backside contact at one frequency.
    ({'separation': [(0.9, 1.0)], 'backside': [(0.95, 0.95)]}, {}, ('disagree', 'agree'),
     ('backside contact: yes; separation bands: 1.', 'periods found: [1].')),
    # No separation at all.
    ({}, {}, ('disagree', 'agree'),
     ('backside contact: none; separation bands: 0.', 'periods found: [1].')),
])
def test_reverse_rules_verdicts_and_counts(up, down, verdicts, ours):
    findings, rows = check_reverse(sweeps(up, down))
    assert tuple(f.verdict for f in findings) == verdicts
    assert tuple(f.ours for f in findings) == ours
    assert findings[1].why == ('' if verdicts[1] == 'agree' else '0 = no period up to 32 found')


def test_reverse_period_rule_disagrees_when_no_response_is_periodic():
    f = check_reverse(sweeps({'period': dict.fromkeys(GRID, 0)},
                             {'period': dict.fromkeys(GRID, 0)}))[0][1]
    assert f.ours == 'periods found: [0].'
    assert f.verdict == 'disagree'


def backlash_studies(backside, amplitude):
    """
    Return check_backlash's inputs: per backlash, backside counts and peak-to-peak values.

    ``backside[i]`` frequencies of the up sweep (from W = 0.5 on) touch the backside and as
    many of the down sweep; ``amplitude[i]`` is the peak-to-peak lambda bar.  Mean
    stiffnesses fall 4e8, 3e8, 2e8, 1e8 N/m.
    """
    studies = {}
    for k, n, a in zip(BACKLASH_KEYS, backside, amplitude):
        band = [(0.5, 0.5 + 0.01 * (n - 1))] if n else []
        studies[k] = {'up': sweep_result('up', backside=band, amplitude=a),
                      'down': sweep_result('down', backside=band, amplitude=a)}
    scales = {k: b * study.INCH for k, b in zip(BACKLASH_KEYS, study.BACKLASH_IN)}
    return studies, scales, dict(zip(BACKLASH_KEYS, (4e8, 3e8, 2e8, 1e8)))


@pytest.mark.parametrize('backside, amplitude, verdicts', [
    ((4, 3, 1, 0), (2.0, 2.0, 2.0, 2.0), ('agree', 'agree')),
    ((3, 3, 1, 1), (2.0, 1.0, 1.0, 1.0), ('partly', 'partly')),
    ((1, 2, 3, 4), (2.0, 0.5, 0.5, 0.5), ('disagree', 'disagree')),
    ((0, 0, 0, 0), (4.0, 2.5, 2.0, 1.6), ('not shown', 'agree')),
])
def test_backlash_rules_verdicts_and_counts(backside, amplitude, verdicts):
    studies, scales, means = backlash_studies(backside, amplitude)
    contact, amp, stiffness = check_backlash(studies, scales, means)
    assert (contact.verdict, amp.verdict, stiffness.verdict) == verdicts + ('agree',)
    # Both sweeps count: twice the frequencies of one.
    assert contact.ours == 'frequencies with backside contact: ' + ', '.join(
        f'{k}: {2 * n}' for k, n in zip(BACKLASH_KEYS, backside)) + '.'
    # Peak-to-peak in metres: lambda bar times b = 0.01 ... 0.04 in.
    um = [a * b * 25400 for a, b in zip(amplitude, study.BACKLASH_IN)]
    assert amp.ours == 'largest peak-to-peak DTE: ' + ', '.join(
        f'{k}: {v:.0f} um' for k, v in zip(BACKLASH_KEYS, um)) + '.'
    assert stiffness.ours == ('mean K_m from the geometry estimate: b=0.01in: 4e+08 N/m, '
                              'b=0.02in: 3e+08 N/m, b=0.03in: 2e+08 N/m, b=0.04in: 1e+08 N/m.')
    assert (contact.why == '') == (backside[0] > 0)
    assert (amp.why == '') == (verdicts[1] == 'agree')


@pytest.mark.parametrize('means', [(1e8, 2e8, 2e8, 3e8), (4e8, 3e8, 3e8, 1e8)])
def test_backlash_stiffness_rule_disagrees_unless_stiffness_falls_at_every_step(means):
    studies, scales, _ = backlash_studies((1, 0, 0, 0), (1, 2, 3, 4))
    f = check_backlash(studies, scales, dict(zip(BACKLASH_KEYS, means)))[2]
    assert f.verdict == 'disagree'


def test_backlash_stiffness_rule_is_not_compared_for_a_calibrated_preset():
    studies, scales, _ = backlash_studies((1, 0, 0, 0), (1, 2, 3, 4))
    f = check_backlash(studies, scales, None)[2]
    assert (f.verdict, f.ours) == ('not compared', 'not re-estimated: this preset keeps its '
                                   'calibrated stiffness at every backlash.')


def test_transverse_backlash_is_converted_to_the_normal_line_of_action():
    cfg = {'normal_pressure_angle': 20.0, 'spiral_angle': 35.0}
    b = study.normal_half_backlash(cfg, 0.01)
    assert b == pytest.approx(0.01 * 0.0254 * np.cos(np.radians(20)) * np.cos(np.radians(35)))
    assert b < 0.01 * 0.0254


def test_backlash_contact_rule_disagrees_when_backside_contact_grows_with_backlash():
    contact = check_backlash(*backlash_studies((0, 2, 3, 0), (1, 2, 3, 4)))[0]
    assert contact.ours == ('frequencies with backside contact: b=0.01in: 0, b=0.02in: 4, '
                            'b=0.03in: 6, b=0.04in: 0.')
    assert contact.verdict == 'disagree'
    assert 'any backlash' not in contact.why


def damping_studies(amplitude, backside, odd, chaotic=(0, 0, 0)):
    """
    Return check_damping's input: per damping ratio, peak-to-peak, backside and periods.

    The up sweep of ``DAMPING_KEYS[i]`` has peak-to-peak ``amplitude[i]``, ``backside[i]``
    frequencies with backside contact and ``odd[i]`` of period 2; the down sweep is calm.
    """
    studies = {}
    for k, a, n, m, c in zip(DAMPING_KEYS, amplitude, backside, odd, chaotic):
        band = [(0.5, 0.5 + 0.01 * (n - 1))] if n else []
        periods = dict.fromkeys(GRID[:m], 2)
        periods.update(dict.fromkeys(GRID[m:m + c], 0))
        studies[k] = {'up': sweep_result('up', backside=band, amplitude=a, period=periods),
                      'down': sweep_result('down', amplitude=0.1)}
    return studies


@pytest.mark.parametrize('amplitude, backside, odd, verdicts', [
    # Subharmonic (period 2) responses only: nothing chaotic, so at most partly.
    ((0.9, 0.5, 0.2), (5, 2, 0), (3, 1, 0), ('agree', 'agree', 'partly')),
    ((0.9, 0.5, 0.2), (5, 5, 5), (0, 0, 4), ('agree', 'agree', 'partly')),
    ((0.2, 0.5, 0.9), (0, 0, 0), (0, 0, 0), ('disagree', 'not shown', 'disagree')),
    ((0.5, 0.6, 0.3), (0, 0, 0), (2, 0, 0), ('disagree', 'not shown', 'partly')),
])
def test_damping_rules_verdicts_and_counts(amplitude, backside, odd, verdicts):
    findings = check_damping(damping_studies(amplitude, backside, odd))
    assert tuple(f.verdict for f in findings) == verdicts
    assert findings[0].ours == 'largest peak-to-peak lambda bar: ' + ', '.join(
        f'{k}: {a:.3f}' for k, a in zip(DAMPING_KEYS, amplitude)) + '.'
    assert findings[1].ours == 'frequencies with backside contact: ' + ', '.join(
        f'{k}: {n}' for k, n in zip(DAMPING_KEYS, backside)) + '.'
    assert findings[2].ours == 'frequencies not of period 1: ' + ', '.join(
        f'{k}: {n}' for k, n in zip(DAMPING_KEYS, odd)) + (
        '; of them with no period up to 32 (chaotic or quasi-periodic): ') + ', '.join(
        f'{k}: 0' for k in DAMPING_KEYS) + '.'
    assert (findings[2].why == 'no chaotic response found') == any(odd)
    assert (findings[1].why == '') == (backside[0] > 0)


def test_damping_chaos_rule_agrees_only_with_chaotic_and_subharmonic_changing_with_damping():
    both = check_damping(damping_studies((0.9, 0.5, 0.2), (0, 0, 0), (3, 1, 0), (2, 0, 0)))[2]
    assert (both.verdict, both.why) == ('agree', '')
    assert both.ours.endswith('(chaotic or quasi-periodic): zeta=0.01: 2, zeta=0.03: 0, '
                              'zeta=0.05: 0.')
    only_chaos = check_damping(damping_studies((0.9, 0.5, 0.2), (0, 0, 0), (0, 0, 0),
                                               (2, 0, 0)))[2]
    assert (only_chaos.verdict, only_chaos.why) == ('partly', 'no subharmonic response found')
    same = check_damping(damping_studies((0.9, 0.5, 0.2), (0, 0, 0), (1, 1, 1), (1, 1, 1)))[2]
    assert (same.verdict, same.why) == ('partly', 'the same count at every damping')


def test_damping_contact_rule_disagrees_when_backside_contact_grows_with_damping():
    f = check_damping(damping_studies((0.9, 0.5, 0.2), (1, 4, 6), (0, 0, 0)))[1]
    assert f.verdict == 'disagree'


def test_damping_amplitude_rule_is_partly_when_amplitude_only_sometimes_falls():
    f = check_damping(damping_studies((0.5, 0.5, 0.3), (0, 0, 0), (0, 0, 0)))[0]
    assert f.verdict == 'partly'


@pytest.mark.parametrize('labels, verdicts', [
    ({'I': (0, 'chaotic'), 'II': (2, 'periodic'), 'III': (1, 'periodic'),
      'IV': (3, 'periodic')}, ['agree', 'agree', 'disagree', 'disagree']),
    ({'I': (0, 'transient'), 'II': (2, 'transient'), 'III': (4, 'periodic'),
      'IV': (0, 'quasi_periodic')}, ['partly', 'disagree', 'agree', 'partly']),
    ({'I': (0, 'quasi_periodic'), 'II': (1, 'periodic'), 'III': (0, 'chaotic'),
      'IV': (0, 'chaotic')}, ['agree', 'disagree', 'disagree', 'agree'])])
def test_regime_verdicts_use_the_lyapunov_labels(monkeypatch, tmp_path, labels, verdicts):
    paths = []

    def fake_sweep(model, omegas, direction, settings, keep_solver):
        paths.append((direction, np.asarray(omegas)))
        solver = SimpleNamespace(record=lambda n, samples: (None, None, SimpleNamespace()),
                                 y=(1.0, 0.0), t=0.0, phase_index=0, case=len(paths))
        return None, solver

    def fake_lyapunov(solver, samples, spm, window, start):
        regime = labels[study.REGIMES[solver.case - 1][0]][1]
        return {'lyapunov': 0.25 if regime == 'chaotic' else -0.5, 'lyapunov_error': 0.0,
                'regime': regime}

    def fake_save(out_dir, samples, points, metadata):
        return {'period': labels[metadata['case']][0], 'dte_min': -1.25, 'dte_max': 2.5,
                'frac_separation': 0.25}

    monkeypatch.setattr(study, 'run_sweep', fake_sweep)
    monkeypatch.setattr(study, 'lyapunov_row', fake_lyapunov)
    monkeypatch.setattr(study.res, 'save_single_run', fake_save)
    findings = study.regimes(None, split_settings({'record': 40}), tmp_path)
    assert [f.verdict for f in findings] == verdicts
    assert [f.ours for f in findings] == [
        f"{r}, period {p or 'none up to 32'}, largest Lyapunov exponent "
        f"{0.25 if r == 'chaotic' else -0.5:.3g} per mesh period; DTE -1.250 .. 2.500, "
        'separation 25%.' for p, r in (labels[c[0]] for c in study.REGIMES)]
    # Each regime is reached along its own branch, from below (up) or above (down).
    assert [(d, w[-1], bool(np.all(w[:-1] < w[-1]))) for d, w in paths] == [
        (d, w, d == 'up') for _, w, d, _, _ in study.REGIMES]


# --- the end-to-end run -----------------------------------------------------------------


@pytest.fixture(scope='module')
def paper_study_root(tmp_path_factory):
    """
    Run ``gear-dyn study paper`` once at its defaults; return its output folder.

    The defaults, not a coarse grid: the README quotes this run's verdicts
    (:func:`test_the_readme_quotes_the_studys_verdicts`), so they cannot go stale.
    """
    out = tmp_path_factory.mktemp('study') / 'study'
    env = dict(os.environ)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    r = subprocess.run([sys.executable, '-m', 'gear_dyn_ros.app.cli', 'study', 'paper', '--out',
                        str(out)], capture_output=True, text=True, env=env, cwd=ROOT,
                       timeout=900)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope='module')
def paper_study(paper_study_root):
    """Return the folder of the estimated preset's study (nasa_12_36)."""
    return paper_study_root / 'nasa_12_36'


def test_paper_study_top_report_sets_each_presets_verdicts_side_by_side(paper_study_root):
    presets = [p for p in study.PRESETS if (paper_study_root / p / 'report.md').is_file()]
    assert presets[0] == 'nasa_12_36'
    per = {p: report_findings(paper_study_root / p) for p in presets}
    top = (paper_study_root / 'report.md').read_text()
    free, fitted = top.split('## Findings no calibration was fitted to', 1)[1].split(
        '## Findings on numbers a calibration was fitted to', 1)
    rows = {}
    for part, name in ((free, 'free'), (fitted, 'fitted')):
        for line in part.splitlines():
            if line.startswith('| 3.'):
                cells = [c.strip() for c in line.split('|')[1:-1]]
                rows[cells[1]] = (name, cells[2:])
    assert set(rows) == set(per['nasa_12_36'])
    for paper, (group, cells) in rows.items():
        assert len(cells) == len(presets)
        for preset, cell in zip(presets, cells):
            ours, verdict, why = per[preset][paper]
            assert cell == f'**{verdict}**' + (' (FITTED)' if why.startswith('FITTED') else
                                               '') + f': {ours}'
        # A finding any preset was fitted to is never listed with the checks.
        assert (group == 'fitted') == any(per[p][paper][2].startswith('FITTED')
                                          for p in presets)
    # The estimate was fitted to nothing.
    assert not any(why.startswith('FITTED') for _, _, why in per['nasa_12_36'].values())


def test_the_readme_quotes_the_studys_verdicts(paper_study_root):
    """The verdict counts in the README are those of ``gear-dyn study paper`` now."""
    text = ' '.join((ROOT / 'README.md').read_text().split())
    for preset in study.PRESETS:
        report = (paper_study_root / preset / 'report.md').read_text()
        counts = re.search(r'Verdicts: (.*?)\.$', report, re.M).group(1)
        quoted = re.search(rf'<!-- study-score:{preset} ?-->(.*?)<!-- end -->', text)
        assert quoted, f'README: no <!-- study-score:{preset} --> figure'
        assert quoted.group(1).strip() == counts, (preset, quoted.group(1), counts)


def test_table_findings_score_each_band_of_the_paper():
    fw = sweeps(up={'separation': [(0.85, 1.15), (1.89, 2.11)]},
                down={'separation': [(0.51, 2.1)], 'backside': [(0.47, 0.5)]})
    found = {f.paper: f for f in study.check_table(fw, 'table2')}
    assert len(found) == 9
    a_up = found['Table 2 case A, separation sweeping up: W = 1.8911 -> 2.1062.']
    # The edges are there (within 0.01), the synthetic lambda bar levels are not.
    assert a_up.verdict == 'partly'
    assert a_up.ours.startswith('W = 1.8900 -> 2.1100; largest error')
    d_up = found['Table 2 case D, separation sweeping up: W = 0.3266 -> 0.3362.']
    assert (d_up.verdict, d_up.ours) == ('disagree', 'no such band.')
    assert found['Table 2: no backside contact sweeping up.'].verdict == 'agree'
    assert {f.basis for f in found.values()} == {'table2'}


def read_csv(path):
    """Return the rows of a CSV file as dicts."""
    with open(path, newline='') as fh:
        return list(csv.DictReader(fh))


def summary(out, name):
    """Return {direction: {column: array}} from ``name``/summary.csv, in sweep order."""
    rows = read_csv(out / name / 'summary.csv')

    def column(c, d):
        values = [r[c] for r in rows if r['direction'] == d]
        return np.array(values if c == 'regime' else [float(v) for v in values])
    return {d: {c: column(c, d) for c in rows[0] if c != 'direction'} for d in ('up', 'down')}


def report_findings(out):
    """Return {paper statement: (ours, verdict, why)} from report.md's findings table."""
    found = {}
    for line in (out / 'report.md').read_text().splitlines():
        if line.startswith('| 3.'):
            _, paper, ours, verdict, why = [c.strip() for c in line.split('|')[1:-1]]
            found[paper] = (ours, verdict.strip('*'), why)
    return found


def reported(found, paper_start):
    """Return (ours, verdict, why) of the one finding whose statement starts so."""
    (row,) = [v for k, v in found.items() if k.startswith(paper_start)]
    return row


def test_paper_study_writes_every_figure_heading_and_finding(paper_study):
    report = (paper_study / 'report.md').read_text()
    for figure in re.findall(r'!\[[^]]*\]\(([^)]+)\)', report):
        assert (paper_study / figure).stat().st_size > 0, figure
    for heading in ('Forward motion (Fig. 22)', 'Reverse motion (Fig. 23)', 'Table 2',
                    'Table 3', 'Fig. 24', 'Backlash (Figs. 25, 26)', 'Damping (Figs. 27, 28)'):
        assert heading in report
    for name in ('forward', 'reverse') + BACKLASH_KEYS + DAMPING_KEYS:
        assert (paper_study / name / 'summary.csv').exists(), name
    found = report_findings(paper_study)
    # 17 statements, Table 2 band by band (8 bands, 1 'no band'), Table 3 (6 + 2).
    assert len(found) == 17 + 9 + 8
    verdicts = [v for _, v, _ in found.values()]
    assert set(verdicts) <= {'agree', 'partly', 'disagree', 'not shown'}
    counts = {v: verdicts.count(v) for v in ('agree', 'partly', 'disagree', 'not shown')}
    assert (f"Verdicts: {counts['agree']} agree, {counts['partly']} partly, "
            f"{counts['disagree']} disagree, {counts['not shown']} not shown or not "
            'compared.') in report


def test_paper_study_forward_findings_follow_from_the_forward_csv_files(paper_study):
    found = report_findings(paper_study)
    s = summary(paper_study, 'forward')
    events = read_csv(paper_study / 'forward' / 'events.csv')
    low = s['up']['omega'] <= 0.46
    k, n = int(np.sum(s['up']['period'][low] == 1)), int(low.sum())
    assert n > 0
    sep_up = [(float(e['start_omega']), float(e['end_omega'])) for e in events
              if e['direction'] == 'up' and e['kind'] == 'separation']
    band_d = any(a <= 0.3562 and b >= 0.3066 for a, b in sep_up)
    assert reported(found, PERIODIC)[:2] == (
        f'{k} of {n} up-sweep frequencies below 0.46 have period 1.',
        ('agree' if band_d else 'partly') if k == n else 'partly' if k else 'disagree')
    near = all(any(a - 0.06 <= w <= b + 0.06 for a, b in sep_up) for w in (1 / 3, 0.5, 1, 2))
    assert reported(found, SEPARATION)[:2] == (
        'separation bands sweeping up: ' + ', '.join(f'{a:.2f}-{b:.2f}' for a, b in sep_up),
        'agree' if near else 'partly')
    sep_down = [(float(e['start_omega']), float(e['end_omega'])) for e in events
                if e['direction'] == 'down' and e['kind'] == 'separation']
    low_down = min((b for a, b in sep_down if a > 1.5), default=np.nan)
    start_up = min((a for a, b in sep_up if a > 1.5), default=np.nan)
    top_up = max((b for a, b in sep_up if a > 1.5), default=np.nan)
    ours, verdict, _ = reported(found, SOFTENING)
    assert ours.endswith(f'lasts down to {low_down:.3f}; sweeping up it ends at {top_up:.3f}.')
    # A comparison with nan (no such band) is False: not softening.
    softening = low_down < start_up
    assert verdict == (('agree' if low_down <= 0.6 else 'partly') if softening else 'disagree')
    back = {d: [e for e in events if e['direction'] == d and e['kind'] == 'backside']
            for d in ('up', 'down')}
    ours, verdict, _ = reported(found, BACKSIDE)
    assert verdict == ('agree' if back['down'] and not back['up'] else 'disagree')
    assert ours.endswith(f"lowest lambda bar {s['down']['dte_min'].min():.3f}.")
    # The study's sweeps carry the Lyapunov regime labels: chaotic or quasi-periodic count.
    unsteady = {d: np.isin(s[d]['regime'], ('chaotic', 'quasi_periodic')) for d in s}
    aperiodic = np.round(np.concatenate([s[d]['omega'][unsteady[d]]
                                         for d in ('up', 'down')]), 3).tolist()
    hits = sum(any(abs(w - target) <= 0.02 for w in s[d]['omega'][unsteady[d]])
               for target, d in ((0.46, 'down'), (0.51, 'up')))
    assert reported(found, UNSTEADY)[:2] == (
        'frequencies labelled chaotic or quasi-periodic (Lyapunov exponent and regime '
        f'rules): {aperiodic or "none"}.', ('agree', 'partly', 'disagree')[2 - hits])


def test_paper_study_reverse_findings_follow_from_the_reverse_csv_files(paper_study):
    found = report_findings(paper_study)
    s = summary(paper_study, 'reverse')
    events = read_csv(paper_study / 'reverse' / 'events.csv')
    backside = any(np.any(s[d]['frac_backside'] > 0) for d in s)
    n_sep = sum(e['kind'] == 'separation' for e in events)
    assert n_sep > 0
    assert reported(found, 'Reverse motion: only tooth separation')[:2] == (
        f"backside contact: {'yes' if backside else 'none'}; separation bands: {n_sep}.",
        'disagree' if backside else 'agree')
    periods = sorted({int(p) for d in s for p in s[d]['period']})
    assert reported(found, 'Reverse motion: periodic')[:2] == (
        f'periods found: {periods}.', 'agree' if set(periods) <= {1, 2} else 'partly')


def test_paper_study_backlash_and_damping_findings_follow_from_their_csv_files(paper_study):
    found = report_findings(paper_study)

    def per_study(keys, value):
        return {k: value(summary(paper_study, k)) for k in keys}

    def n_backside(s):
        return int(sum(np.count_nonzero(s[d]['frac_backside'] > 0) for d in s))

    def peak_to_peak(s):
        return max(float(np.max(s[d]['dte_max'] - s[d]['dte_min'])) for d in s)

    def listing(values, fmt):
        return ', '.join(f'{k}: {fmt(v)}' for k, v in values.items()) + '.'

    def falls(values):
        v = list(values.values())
        return all(a >= b for a, b in zip(v, v[1:]))

    back = per_study(BACKLASH_KEYS, n_backside)
    cfg = load_config('nasa_12_36')
    um = {k: peak_to_peak(summary(paper_study, k)) * study.normal_half_backlash(cfg, b) * 1e6
          for k, b in zip(BACKLASH_KEYS, study.BACKLASH_IN)}
    ours, verdict, _ = reported(found, 'Increasing the backlash decreases')
    assert ours == 'frequencies with backside contact: ' + listing(back, str)
    first, last = back[BACKLASH_KEYS[0]], back[BACKLASH_KEYS[-1]]
    assert verdict == ('not shown' if first == 0 else (
        ('agree' if last == 0 else 'partly') if falls(back) else 'disagree'))
    ours, verdict, _ = reported(found, 'The vibration amplitude grows with the backlash')
    assert ours == 'largest peak-to-peak DTE: ' + listing(um, lambda v: f'{v:.0f} um')
    steps = np.diff(list(um.values()))
    assert verdict == ('agree' if np.all(steps > 1e-6) else
                       'partly' if np.all(steps >= -1e-6) else 'disagree')
    ours, verdict, _ = reported(found, 'The mean mesh stiffness falls')
    means = [float(v) for v in re.findall(r': ([0-9.e+]+) N/m', ours)]
    assert len(means) == 4
    assert verdict == ('agree' if all(a > b for a, b in zip(means, means[1:])) else 'disagree')

    amp = per_study(DAMPING_KEYS, peak_to_peak)
    assert reported(found, 'Higher damping reduces')[:2] == (
        'largest peak-to-peak lambda bar: ' + listing(amp, lambda v: f'{v:.3f}'),
        'agree' if falls(amp) else 'disagree')
    back = per_study(DAMPING_KEYS, n_backside)
    assert reported(found, 'Double-sided impacts vanish')[:2] == (
        'frequencies with backside contact: ' + listing(back, str),
        'agree' if falls(back) and back[DAMPING_KEYS[0]] > 0 else 'not shown')
    odd = per_study(DAMPING_KEYS, lambda s: int(sum(np.sum(s[d]['period'] != 1) for d in s)))
    chaos = per_study(DAMPING_KEYS, lambda s: int(sum(np.sum(s[d]['regime'] == 'chaotic')
                                                      for d in s)))
    ours, verdict, _ = reported(found, 'Chaotic and subharmonic')
    assert ours == ('frequencies not of period 1: ' + listing(odd, str)[:-1] + '; of them '
                    'labelled chaotic (a positive, converged Lyapunov exponent): '
                    + listing(chaos, str))
    if not any(odd.values()):
        assert verdict == 'disagree'
    elif not any(chaos.values()):
        assert verdict == 'partly'


def test_paper_study_fig24_verdicts_follow_from_each_regimes_recorded_period(paper_study):
    found = report_findings(paper_study)
    for label, w, direction, _, _ in study.REGIMES:
        with open(paper_study / f'fig24_{label}' / 'simulation.json') as fh:
            sim = json.load(fh)
        row, regime = sim['summary'], sim['regime']
        if PAPER_PERIOD[label]:
            expected = 'agree' if (regime, row['period']) == ('periodic', PAPER_PERIOD[
                label]) else 'disagree'
        else:
            expected = {'periodic': 'disagree', 'transient': 'partly'}.get(regime, 'agree')
            if label == 'IV' and regime == 'quasi_periodic':
                expected = 'partly'
        assert reported(found, f'Case {label}, W = {w} ({direction})')[:2] == (
            f"{regime}, period {row['period'] or 'none up to 32'}, largest Lyapunov exponent "
            f"{sim['lyapunov']:.3g} per mesh period; DTE {row['dte_min']:.3f} .. "
            f"{row['dte_max']:.3f}, separation {row['frac_separation']:.0%}.", expected)


@pytest.mark.parametrize('name, table', [('forward', 'Table 2'), ('reverse', 'Table 3')])
def test_paper_study_tables_2_and_3_list_exactly_the_events_csv_rows(paper_study, name, table):
    report = (paper_study / 'report.md').read_text()
    section = report.split(f'({table})', 1)[1].split('The paper (start W -> end W):', 1)[0]
    listed = [[c.strip() for c in line.split('|')[1:-1]] for line in section.splitlines()
              if line.startswith(('| up ', '| down '))]
    events = read_csv(paper_study / name / 'events.csv')
    assert events, f'no events in {name}: nothing to compare'
    columns = ('start_omega', 'start_dte_min', 'start_dte_max', 'end_omega', 'end_dte_min',
               'end_dte_max')
    assert listed == [[e['direction'], e['kind']] + [f'{float(e[c]):.4f}' for c in columns]
                      for e in events]
