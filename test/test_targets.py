"""
Calibration targets: the shipped paper tables, validation, residuals and priors.

Residuals are checked on synthetic sweeps whose bands are known exactly, and on a real
sweep whose own events.csv, read back as targets, must fit it with zero residual.
"""

from pathlib import Path

import numpy as np
import pytest

from gear_dyn_ros.analysis import results as res
from gear_dyn_ros.analysis.sweep import omega_grid, STAT_COLUMNS, sweep, SweepResult
from gear_dyn_ros.analysis.targets import (bands, cost, EXTRA, load_targets, MISSING,
                                           prior_rows, residual_rows, targets_from_events,
                                           targets_from_mapping)
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.model import Dimensionless

ROOT = Path(__file__).resolve().parents[1]
GRID = omega_grid(0.3, 2.4, 0.01)


def result(direction, separation=(), backside=(), omega=GRID):
    """Return a SweepResult in sweep order: min lambda bar 1.2 (contact), 0.5, -1.3."""
    w = omega[::-1] if direction == 'down' else omega

    def inside(spans):
        return np.any([(w >= lo - 1e-9) & (w <= hi + 1e-9) for lo, hi in spans]
                      or [np.zeros(w.size, bool)], axis=0)

    sep, back = inside(separation), inside(backside)
    stats = {c: np.zeros(w.size) for c in STAT_COLUMNS}
    stats['frac_separation'] = np.where(sep | back, 0.2, 0.0)
    stats['frac_backside'] = np.where(back, 0.05, 0.0)
    stats['dte_min'] = np.where(back, -1.3, np.where(sep, 0.5, 1.2))
    stats['dte_max'] = stats['dte_min'] + 1.0
    stats['period'] = np.ones(w.size)
    return SweepResult(direction, w, np.zeros((w.size, 1, 2)), stats)


def band(direction, start, end, contact='separation', **extra):
    return dict({'kind': 'band', 'contact': contact, 'direction': direction,
                 'start': {'omega': start}, 'end': {'omega': end}}, **extra)


def targets(*features, **top):
    return targets_from_mapping(dict({'format': 'gear_dyn_ros.targets/1', 'name': 't',
                                      'features': list(features)}, **top))


def by_name(rows):
    return {r['feature']: r for r in rows}


def test_paper_tables_hold_every_number_and_the_corrected_c_start():
    t2 = load_targets(ROOT / 'config' / 'targets' / 'paper_table2.yaml')
    t3 = load_targets('paper_table3')  # a shipped target set by name
    assert t3.path == str(ROOT / 'config' / 'targets' / 'paper_table3.yaml')
    assert (t2.flank, t3.flank) == ('forward', 'reverse')
    assert t2.contact_rule == t3.contact_rule == 'exclusive'
    b2 = [f for f in t2.features if f['kind'] == 'band']
    b3 = [f for f in t3.features if f['kind'] == 'band']
    assert (len(b2), len(b3)) == (8, 6)
    # 6 numbers per band: W, min, max at start and end.
    assert all(len(f[e]) == 3 for f in b2 + b3 for e in ('start', 'end'))
    c_down = next(f for f in b2 if f['label'] == 'C' and f['direction'] == 'down')
    d_up = next(f for f in b2 if f['label'] == 'D')
    assert c_down['start'] == d_up['end'] == {'omega': 0.3362, 'dte_min': 0.9994,
                                              'dte_max': 1.5728}
    assert [f['contact'] for f in t3.features if f['kind'] == 'no_band'] == ['backside'] * 2
    assert [p['kind'] for p in t2.priors] == ['harmonic_ratio', 'small_harmonics']
    assert t3.priors == []


@pytest.mark.parametrize('feature, words', [
    ({'kind': 'bump', 'direction': 'up'}, 'kind'),
    (band('up', 1.0, 1.1, colour='red'), 'colour: unknown key'),
    (band('up', 1.1, 1.0), 'not in sweep order'),
    (band('down', 1.0, 1.1), 'not in sweep order'),
    (band('sideways', 1.0, 1.1), 'direction'),
    (band('up', 1.0, 1.1, contact='glue'), 'contact'),
    (band('up', 1.0, 1.1, weight=-1), 'weight'),
    (band('up', float('nan'), 1.1), 'omega'),
    ({'kind': 'peak', 'direction': 'up', 'omega': [1.0, 2.0]}, 'dte_max and/or dte_min'),
    ({'kind': 'period', 'direction': 'up', 'omega': 1.0, 'period': 1.5}, 'period'),
])
def test_bad_features_raise_config_error_naming_the_key(feature, words):
    with pytest.raises(ConfigError, match=words):
        targets(feature)


def test_bad_files_raise_config_error(tmp_path):
    with pytest.raises(ConfigError, match='format'):
        targets_from_mapping({'format': 'x/1', 'features': [band('up', 1, 2)]})
    with pytest.raises(ConfigError, match='features'):
        targets_from_mapping({'format': 'gear_dyn_ros.targets/1', 'features': []})
    with pytest.raises(ConfigError, match='harmonics'):
        targets(band('up', 1, 2), priors=[{'kind': 'harmonic_ratio', 'series': 'stiffness',
                                          'harmonics': [1, 1], 'ratio': 5, 'sigma': 1}])
    bad = tmp_path / 'events.csv'
    bad.write_text('direction,kind,start_omega\nup,separation,abc\n')
    with pytest.raises(ConfigError, match='row 2: start_omega'):
        load_targets(bad)


def test_matching_band_has_zero_residual_and_shift_is_counted_in_tolerances():
    t = targets(band('up', 1.9, 2.1, tol_omega=0.01), band('down', 2.1, 0.6))
    exact = residual_rows(t, {'up': result('up', [(1.9, 2.1)]),
                              'down': result('down', [(0.6, 2.1)])})
    assert [r['residual'] for r in exact] == [0.0] * 4
    assert cost(exact) == 0.0
    shifted = by_name(residual_rows(t, {'up': result('up', [(1.92, 2.1)]),
                                        'down': result('down', [(0.6, 2.1)])}))
    assert shifted['separation up start omega']['fitted'] == pytest.approx(1.92)
    assert shifted['separation up start omega']['residual'] == pytest.approx(2.0)
    assert shifted['separation up end omega']['residual'] == pytest.approx(0.0)


def test_missing_band_costs_more_the_further_lambda_stays_from_the_edge():
    t = targets(band('up', 0.49, 0.51, label='C'))
    rows = residual_rows(t, {'up': result('up'), 'down': result('down')})
    # Contact everywhere: min lambda bar 1.2, 0.2 above the separation edge: 2 tolerances.
    assert [r['residual'] for r in rows] == [pytest.approx(MISSING + 2.0)] * 2
    assert all(np.isnan(r['fitted']) for r in rows)


def test_fragments_of_one_band_are_matched_together_and_extra_bands_cost():
    t = targets(band('up', 0.8, 1.2))
    rows = by_name(residual_rows(t, {'up': result('up', [(0.8, 0.95), (0.97, 1.2),
                                                         (1.9, 2.0)]),
                                     'down': result('down')}))
    assert rows['separation up start omega']['fitted'] == pytest.approx(0.8)
    assert rows['separation up end omega']['fitted'] == pytest.approx(1.2)
    extra = [k for k in rows if k.startswith('extra')]
    assert extra == ['extra separation up 1.9-2']
    assert rows[extra[0]]['residual'] == EXTRA
    quiet = residual_rows(targets(band('up', 0.8, 1.2), extra_bands='ignore'),
                          {'up': result('up', [(0.8, 1.2), (1.9, 2.0)]), 'down': result('down')})
    assert [r['feature'] for r in quiet if r['feature'].startswith('extra')] == []


def test_exclusive_rule_ends_separation_where_backside_contact_begins():
    down = result('down', [(0.48, 2.1)], [(0.47, 0.5)])
    inclusive = bands(down, 'inclusive')
    exclusive = bands(down, 'exclusive')
    assert [(e['kind'], e['start_omega'], e['end_omega']) for e in inclusive] == [
        ('separation', 2.1, 0.47), ('backside', 0.5, 0.47)]
    assert [(e['kind'], e['start_omega'], e['end_omega']) for e in exclusive] == [
        ('separation', 2.1, pytest.approx(0.51)), ('backside', 0.5, 0.47)]


def test_no_band_counts_the_frequencies_with_that_contact():
    t = targets({'kind': 'no_band', 'contact': 'backside', 'direction': 'up'})
    assert residual_rows(t, {'up': result('up'), 'down': result('down')})[0]['residual'] == 0
    row = residual_rows(t, {'up': result('up', backside=[(1.0, 1.04)]),
                            'down': result('down')})[0]
    assert (row['fitted'], row['residual']) == (5, 5)


def test_priors_on_the_stiffness_harmonics():
    t = targets(band('up', 1, 2), priors=[
        {'kind': 'harmonic_ratio', 'series': 'stiffness', 'harmonics': [1, 2], 'ratio': 5.0,
         'sigma': 0.5},
        {'kind': 'small_harmonics', 'series': 'stiffness', 'from': 3, 'sigma': 0.01}])
    ok = Dimensionless(0.01, 0.3, stiffness_cos=(0.2, 0.0), stiffness_sin=(0.0, 0.04))
    ratio, tail = prior_rows(t.priors, ok)
    assert ratio['residual'] == pytest.approx(0.0)
    assert tail['residual'] == 0.0
    off = Dimensionless(0.01, 0.3, stiffness_cos=(0.2, 0.02, 0.03, 0.04))
    ratio, tail = prior_rows(t.priors, off)
    assert ratio['residual'] == pytest.approx(np.log(2.0) / 0.5)
    assert tail['fitted'] == pytest.approx(0.05)
    assert tail['residual'] == pytest.approx(5.0)


def test_a_sweeps_own_events_csv_fits_it_exactly(tmp_path):
    model = Dimensionless(0.02, 0.3, stiffness_cos=(0.2,), te_cos=(0.02,))
    results = sweep(model, omega_grid(1.7, 2.3, 0.02), settings={'transient': 200,
                                                                 'record': 30}, workers=1)
    res.save_result(tmp_path, results, {'omega': [1.7, 2.3, 0.02]})
    t = targets_from_events(tmp_path)
    assert t.omega == (1.7, 2.3, 0.02)
    kinds = [f['kind'] for f in t.features]
    assert kinds.count('band') >= 2  # the parametric resonance, both directions
    assert {'jump', 'peak', 'period'} <= set(kinds)
    rows = residual_rows(t, results)
    assert max(abs(r['residual']) for r in rows) == 0.0
    # The same targets against the model with half the stiffness harmonic do not fit.
    weaker = Dimensionless(0.02, 0.3, stiffness_cos=(0.1,), te_cos=(0.02,))
    other = sweep(weaker, omega_grid(1.7, 2.3, 0.02), settings={'transient': 200,
                                                                'record': 30}, workers=1)
    assert cost(residual_rows(t, other)) > 10.0


def test_alignment_keeps_band_order_and_joins_fragments_split_by_a_gap():
    t = targets(band('down', 2.1, 0.51, label='A'), band('down', 0.47, 0.35, label='B'))
    down = result('down', [(1.2, 2.1), (0.52, 1.1), (0.36, 0.47)])
    rows = by_name(residual_rows(t, {'up': result('up'), 'down': down}))
    assert rows['separation down A start omega']['fitted'] == pytest.approx(2.1)
    assert rows['separation down A end omega']['fitted'] == pytest.approx(0.52)
    assert rows['separation down B start omega']['fitted'] == pytest.approx(0.47)
    assert rows['separation down B end omega']['fitted'] == pytest.approx(0.36)
    assert not [k for k in rows if k.startswith('extra')]
