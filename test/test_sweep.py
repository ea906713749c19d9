"""Sweeps with continuation, their tables, result files and the period / event analysis."""

import csv
import json

import numpy as np
import pytest

from gear_dyn_ros.analysis.builder import SweepBuilder
from gear_dyn_ros.analysis.contact import event_rows, jump_rows, runs
from gear_dyn_ros.analysis.poincare import response_period
from gear_dyn_ros.analysis.results import load_result, save_result
from gear_dyn_ros.analysis.sweep import (omega_grid, run_sweep, sweep,
                                         sweep_grid)
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.model import Dimensionless, dimensionless_model
from gear_dyn_ros.core.settings import split_settings, WindowSettings

FAST = {'transient': 300, 'record': 40}
SOFTENING = Dimensionless(damping_ratio=0.05, load=0.1, stiffness_cos=(-0.2, -0.1, -0.05),
                          te_cos=(0.01, 0.004, 0.002))


def test_period_detection_on_known_sequences():
    a, b, c = [1.0, 0.1], [1.2, -0.3], [0.9, 0.0]
    assert response_period(np.array([a] * 20)) == 1
    assert response_period(np.array([a, b] * 10)) == 2
    assert response_period(np.array([a, b, c, b] * 10)) == 4
    # period_max itself is searched; one longer is not.
    assert response_period(np.array([a, b, c, b] * 10), period_max=4) == 4
    assert response_period(np.array([a, b, c, b] * 10), period_max=3) == 0
    # Decidable only with more points than the period.
    assert response_period(np.array([a, b, c, b]), period_max=4) == 0
    rng = np.random.default_rng(1)
    assert response_period(rng.normal(size=(100, 2)), period_max=32) == 0


def test_event_table_from_a_synthetic_sweep():
    omega = np.arange(10) * 0.1 + 0.5
    sep = np.array([0, 0, 0.2, 0.3, 0, 0, 0.1, 0.1, 0.1, 0])
    back = np.array([0, 0, 0, 0.05, 0, 0, 0, 0, 0, 0])
    lo, hi = -omega, omega + 1
    rows = event_rows('up', omega, lo, hi, sep, back)
    assert [(r['kind'], r['start_omega'], r['end_omega']) for r in rows] == [
        ('separation', omega[2], omega[3]), ('separation', omega[6], omega[8]),
        ('backside', omega[3], omega[3])]
    assert rows[1]['start_dte_min'] == lo[6] and rows[1]['end_dte_max'] == hi[8]
    assert runs([True, True, False, True]) == [(0, 1), (3, 3)]


def test_jump_detection_finds_the_discontinuity_not_the_slope():
    omega = np.linspace(0.5, 1.5, 101)
    smooth = 1.0 + 0.3 * omega
    dmax = smooth.copy()
    dmax[60:] += 0.4
    rows = jump_rows('up', omega, 2 - smooth, dmax)
    assert len(rows) == 1 and rows[0]['omega_before'] == omega[59]


def test_jump_is_judged_against_its_neighbours_only_even_on_a_short_sweep():
    # Three frequencies: the one other step is the only neighbour of the jump.
    rows = jump_rows('down', np.array([1.2, 1.1, 1.0]), np.array([0.8, 0.8, 0.79]),
                     np.array([1.2, 1.2, 1.9]))
    assert [(r['omega_before'], r['omega_after']) for r in rows] == [(1.1, 1.0)]
    assert rows[0]['dte_max_before'] == 1.2 and rows[0]['dte_max_after'] == 1.9


def test_up_and_down_sweeps_show_hysteresis_at_the_softening_resonance():
    model, _ = dimensionless_model(load_config('nasa_12_36'))
    omegas = omega_grid(0.9, 1.25, 0.01)
    res = sweep(model, omegas, settings=FAST, workers=2)
    up, down = res['up'], res['down']
    assert np.all(np.diff(up.omega) > 0) and np.all(np.diff(down.omega) < 0)
    up_max = up.stats['dte_max']
    down_max = down.stats['dte_max'][::-1]
    assert np.max(np.abs(up_max - down_max)) > 0.1
    # Away from the resonance both directions land on the same (unique) response.
    assert up_max[-1] == pytest.approx(down_max[-1], abs=1e-6)
    assert up.stats['frac_separation'].max() > 0


def test_sweep_continuation_equals_manual_chaining():
    from gear_dyn_ros.engine import GearSolver
    omegas = [0.9, 1.0, 1.1]
    res = run_sweep(SOFTENING, omegas, 'up', FAST)
    solver = GearSolver(SOFTENING, 0.9)
    for i, w in enumerate(omegas):
        solver.set_omega(w)
        solver.skip(FAST['transient'])
        points, _, _ = solver.record(FAST['record'])
        assert np.array_equal(points, res.poincare[i])


def test_settings_as_a_mapping_or_as_the_three_objects_give_the_same_sweep():
    objects = split_settings(dict(FAST, samples_per_mesh=16))
    flat = run_sweep(SOFTENING, [0.9, 1.0], 'up', FAST, 16)
    assert flat.poincare.shape == (2, FAST['record'], 2)
    for r in (run_sweep(SOFTENING, [0.9, 1.0], 'up', objects),
              sweep(SOFTENING, [0.9, 1.0], ('up',), objects, workers=1)['up'],
              sweep_grid({'a': SOFTENING}, [0.9, 1.0], ('up',), objects, 16, 1)['a']['up']):
        assert np.array_equal(r.poincare, flat.poincare)
        assert all(np.array_equal(r.stats[c], flat.stats[c]) for c in flat.stats)
    with pytest.raises(ConfigError, match='samples_per_mesh: given twice'):
        run_sweep(SOFTENING, [1.0], 'up', objects, 32)
    with pytest.raises(ConfigError, match='bogus: unknown setting'):
        sweep(SOFTENING, [1.0], settings={'bogus': 1}, workers=1)
    with pytest.raises(ConfigError, match='record: invalid value 0'):
        sweep_grid({'a': SOFTENING}, [1.0], settings={'record': 0}, workers=1)
    with pytest.raises(ConfigError, match='settings: invalid value'):
        run_sweep(SOFTENING, [1.0], 'up', objects[::-1])


def test_one_builder_for_both_roads():
    """The offline sweep's windows, added the way a bag's steps are, give its result."""
    from gear_dyn_ros.engine import GearSolver
    omegas = [1.0, 0.95, 0.9]
    offline = run_sweep(SOFTENING, omegas, 'down', FAST)
    solver = GearSolver(SOFTENING, 1.0)
    windows = []
    for w in omegas:
        solver.set_omega(w)
        solver.skip(FAST['transient'])
        windows.append((w, solver.step(n_mesh=FAST['record'])))
    builder = SweepBuilder('down', WindowSettings(**FAST), 'label')
    for i, (w, s) in reversed(list(enumerate(windows))):  # finished out of order
        builder.add_window(w, s.dte, s.dte_rate, s.contact, 32, finite=False, key=(i, 0))
    bag = builder.result()
    assert bag.label == 'label' and bag.status == 'complete'
    assert np.array_equal(bag.omega, offline.omega)
    assert np.array_equal(bag.poincare, offline.poincare)
    assert all(np.array_equal(bag.stats[c], offline.stats[c]) for c in offline.stats)


def test_the_builder_keeps_missing_data_or_refuses_overflow_and_cuts_to_the_shortest():
    t = np.arange(64) * 2 * np.pi / 16
    dte, rate, contact = 1.5 + 0.2 * np.cos(t), -0.2 * np.sin(t), np.ones(64)
    builder = SweepBuilder('up', WindowSettings(), record=7)
    assert builder.result().poincare.shape == (0, 7, 2)
    with pytest.raises(FloatingPointError, match='non-finite dte_rms, dte_std'):
        builder.add_window(1.0, np.full(64, 1e200), rate, contact, 16)
    assert len(builder) == 0
    builder.add_window(1.0, dte, rate, contact, 16)
    row, points = builder.add_window(1.1, dte[:48], np.full(48, np.nan), contact[:48], 16,
                                     finite=False)
    assert row['period'] == 0 and np.isnan(points[:, 1]).all()
    builder.stop(1.2, 'state became non-finite')
    r = builder.result(elapsed_s=2.0)
    assert r.poincare.shape == (2, 3, 2) and r.stats['period'].tolist() == [1, 0]
    assert r.status == 'partial' and r.elapsed_s == 2.0
    assert r.message == 'stopped at omega = 1.2: state became non-finite'


def test_parallel_and_serial_sweeps_are_identical():
    omegas = omega_grid(0.9, 1.0, 0.05)
    par = sweep(SOFTENING, omegas, settings=FAST, workers=2)
    ser = sweep(SOFTENING, omegas, settings=FAST, workers=1)
    for d in ('up', 'down'):
        assert np.array_equal(par[d].poincare, ser[d].poincare)


def test_grid_of_sweeps_over_backlash_and_damping():
    cfg_lo = load_config('nasa_12_36', ['backlash=4e-4', 'damping_ratio=0.05'])
    cfg_hi = load_config('nasa_12_36', ['backlash=8e-4', 'damping_ratio=0.05'])
    models = {'lo': dimensionless_model(cfg_lo)[0], 'hi': dimensionless_model(cfg_hi)[0]}
    out = sweep_grid(models, [0.5, 1.0], settings=FAST, workers=2)
    assert set(out) == {'lo', 'hi'} and set(out['lo']) == {'up', 'down'}
    # Larger backlash: smaller dimensionless load, lower mean lambda bar.
    assert out['hi']['up'].stats['dte_mean'][0] < out['lo']['up'].stats['dte_mean'][0]


def test_result_file_round_trip_and_tables(tmp_path):
    omegas = omega_grid(0.9, 1.2, 0.05)
    res = sweep(SOFTENING, omegas, settings=FAST, workers=1)
    path = save_result(tmp_path, res, {'model': SOFTENING.as_dict(), 'solver': FAST})
    back, meta = load_result(path)
    for d in ('up', 'down'):
        assert np.array_equal(back[d].poincare, res[d].poincare)
        assert np.array_equal(back[d].stats['period'], res[d].stats['period'])
    assert meta['solver'] == FAST and 'numba' in meta['versions']
    with open(tmp_path / 'summary.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * len(omegas)
    assert {'direction', 'omega', 'dte_min', 'dte_max', 'dte_mean', 'dte_rms', 'frac_drive',
            'frac_separation', 'frac_backside', 'period'} <= set(rows[0])
    with open(tmp_path / 'poincare.csv') as fh:
        prow = list(csv.DictReader(fh))
    assert len(prow) == 2 * len(omegas) * FAST['record']
    assert float(prow[0]['dte']) == res['up'].poincare[0, 0, 0]
    with open(tmp_path / 'events.csv') as fh:
        header = next(csv.reader(fh))
    assert header == ['direction', 'kind', 'start_omega', 'start_dte_min', 'start_dte_max',
                      'end_omega', 'end_dte_min', 'end_dte_max']
    meta = json.loads((tmp_path / 'result.json').read_text())
    assert meta['format'] == 'gear_dyn_ros.sweep/1' or meta['format'].startswith('gear_dyn')
    assert meta['arrays'] == 'result.npz'
    assert meta['model'] == SOFTENING.as_dict()
    for d in ('up', 'down'):
        assert meta['directions'][d]['status'] == res[d].status
        assert meta['directions'][d]['n_omega'] == len(omegas)


def test_bad_omega_ranges():
    with pytest.raises(ConfigError, match='stop 0.5 is below start 1.0'):
        omega_grid(1.0, 0.5, 0.1)
    with pytest.raises(ConfigError, match='step: invalid value 0.0'):
        omega_grid(0.5, 1.0, 0.0)
    with pytest.raises(ConfigError, match="direction: invalid value 'sideways'"):
        run_sweep(SOFTENING, [1.0], 'sideways')


def test_not_a_result_file(tmp_path):
    (tmp_path / 'result.json').write_text('{"format": "other"}')
    with pytest.raises(ConfigError, match='not a gear_dyn_ros sweep result'):
        load_result(tmp_path)


# -- end states: where gear-dyn simulate --from continues a branch (issue 10) -------------

NASA_GRID = (0.96, 1.08, 0.02)  # up and down differ at 0.96 and 0.98 (softening resonance)


@pytest.fixture(scope='module')
def nasa_sweep(tmp_path_factory):
    """Sweep the NASA preset up and down across the softening resonance and save it."""
    cfg = load_config('nasa_12_36')
    model, scales = dimensionless_model(cfg)
    settings = split_settings(FAST)
    res = sweep(model, omega_grid(*NASA_GRID), settings=settings, workers=1)
    out = tmp_path_factory.mktemp('nasa')
    save_result(out, res, {'config': cfg, 'model': model.as_dict(), 'scales': scales.as_dict(),
                           'solver': dict(FAST), 'samples_per_mesh': 32,
                           'omega': list(NASA_GRID)})
    return out, res, model, scales


def test_the_end_states_let_a_new_solver_repeat_every_frequency_of_both_sweeps(nasa_sweep):
    from gear_dyn_ros.analysis.restart import start_solver, start_state
    out, res, model, _ = nasa_sweep
    up, down = res['up'], res['down']
    assert up.end_state.shape == (up.omega.size, 5)
    i = list(up.omega).index(0.98)
    j = list(down.omega).index(0.98)
    assert abs(up.stats['dte_max'][i] - down.stats['dte_max'][j]) > 0.1  # two branches
    for d, r in res.items():
        for k, w in enumerate(r.omega):
            start = start_state(out, d, float(w))
            assert start.omega == w and start.direction == d
            assert (start.state is None) == (k == 0)
            if k:
                assert start.previous == r.omega[k - 1]
                assert np.array_equal(start.state, r.end_state[k - 1])
            solver = start_solver(model, w, start.settings, start)
            solver.skip(start.settings[2].transient)
            points, _, _ = solver.record(start.settings[2].record)
            np.testing.assert_allclose(points, r.poincare[k], rtol=0, atol=1e-12)


def test_start_state_takes_the_nearest_grid_point_and_refuses_one_too_far(nasa_sweep):
    from gear_dyn_ros.analysis.restart import start_state
    out, res, _, _ = nasa_sweep
    start = start_state(out, 'down', 0.989)  # the grid is 0.96, 0.98, 1.0, ...: nearest 0.98
    assert start.omega == 0.98 and start.previous == 1.0 and start.asked == 0.989
    assert 'not on the grid' in start.describe() and 'end of W = 1' in start.describe()
    assert start_state(out, 'up', 0.989).previous == 0.96
    with pytest.raises(ConfigError, match='more than half a step away'):
        start_state(out, 'up', 1.1)
    with pytest.raises(ConfigError, match="direction: invalid value 'left'"):
        start_state(out, 'left', 1.0)


def test_a_result_without_end_states_loads_and_names_what_is_missing(nasa_sweep, tmp_path):
    import shutil
    from gear_dyn_ros.analysis.restart import start_state
    out, res, _, _ = nasa_sweep
    old = tmp_path / 'old'
    shutil.copytree(out, old)
    with np.load(old / 'result.npz') as data:
        arrays = {k: data[k] for k in data.files if not k.endswith('_end_state')}
    np.savez_compressed(old / 'result.npz', **arrays)
    back, _ = load_result(old)
    assert back['up'].end_state is None
    assert np.array_equal(back['down'].poincare, res['down'].poincare)
    with pytest.raises(ConfigError, match='has no down_end_state array'):
        start_state(old, 'down', 1.0)


def test_summary_csv_gets_si_columns_at_the_end_when_physical(nasa_sweep, tmp_path):
    from gear_dyn_ros.analysis.results import SI_COLUMNS
    out, res, _, scales = nasa_sweep
    with open(out / 'summary.csv') as fh:
        header = next(csv.reader(fh))
        fh.seek(0)
        rows = list(csv.DictReader(fh))
    assert header == ['direction', 'omega', 'dte_min', 'dte_max', 'dte_mean', 'dte_rms',
                      'dte_std', 'frac_drive', 'frac_separation', 'frac_backside',
                      'switches', 'period', *SI_COLUMNS]
    for row in rows:
        rpm = scales.pinion_rpm(float(row['omega']))
        assert float(row['rpm']) == pytest.approx(rpm, rel=1e-12)
        assert float(row['mesh_frequency_hz']) == pytest.approx(
            scales.mesh_frequency_hz(rpm), rel=1e-12)
        for c in ('dte_min', 'dte_max', 'dte_rms'):
            assert float(row[f'{c}_um']) == pytest.approx(
                float(row[c]) * scales.half_backlash * 1e6, rel=1e-12)
    # A dimensionless result: the columns it always had, no SI ones.
    save_result(tmp_path, res, {'model': 'x', 'scales': None})
    with open(tmp_path / 'summary.csv') as fh:
        assert next(csv.reader(fh)) == header[:-len(SI_COLUMNS)]


def test_progress_bar_is_tqdm_with_eta_and_silent_when_disabled(capsys):
    from gear_dyn_ros.analysis.sweep import Progress
    quiet = Progress(3, False)
    quiet.add(3)
    quiet.close()
    assert capsys.readouterr().err == ''
    bar = Progress(4, True)
    for _ in range(4):
        bar.add(1)
    bar.close()
    err = capsys.readouterr().err
    assert '4/4' in err and 'frequenc' in err and '<' in err  # elapsed<remaining (ETA)
