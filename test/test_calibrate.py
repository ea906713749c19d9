"""
gear-dyn calibrate: unknowns, the cache (resume), the executor, and recovery of a known case.

Recovery: targets are the events.csv / summary.csv of the project's own sweep of a known
dimensionless gear pair (zeta 0.02, T bar 0.3, a1 = 0.2, c1 = 0.02), and the calibration
starts from a perturbed file (a1 = 0.14, T bar 0.4) on a Dask LocalCluster.  Tolerances:
the principal parametric tongue's edges move by dW ~ 0.55 da1 here (damped Mathieu tongue
|W/2 - 1| < sqrt((a1/4)^2 - zeta^2): dW/da1 = (a1/4) / sqrt(...) = 0.55 at a1 = 0.2), so
a grid step of 0.01 in W resolves a1 to about 0.02; T bar shifts lambda bar as a whole
(static value 1 + T bar), whose targets have a tolerance of 0.1, so T bar is resolved to
about half of that, 0.06 allowed.
"""

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from gear_dyn_ros.analysis import executor as ex
from gear_dyn_ros.analysis import results as res
from gear_dyn_ros.analysis.sweep import omega_grid, sweep
from gear_dyn_ros.app.calibrate import (add_parser, calibrate, cmd_calibrate, parse_vary,
                                        Unknowns)
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.model import dimensionless_model

ROOT = Path(__file__).resolve().parents[1]
TRUTH = {'a1': 0.2, 'load': 0.3}
GRID = (1.7, 2.3, 0.01)
WINDOW = {'transient': 200, 'record': 30}
VARY = ['stiffness.cos.0=0.05:0.35', 'load=0.1:0.6']


def gear_file(path, a1, load, name):
    path.write_text(yaml.safe_dump({
        'model': 'dimensionless', 'name': name, 'damping_ratio': 0.02, 'load': load,
        'stiffness': {'cos': [a1], 'sin': []},
        'transmission_error': {'cos': [0.02], 'sin': []}}))
    return path


@pytest.fixture(scope='module')
def case(tmp_path_factory):
    """Return the folder with the truth's sweep (a result folder) and the start file."""
    d = tmp_path_factory.mktemp('calib')
    truth = gear_file(d / 'truth.yaml', TRUTH['a1'], TRUTH['load'], 'truth')
    start = gear_file(d / 'start.yaml', 0.14, 0.4, 'perturbed start')
    model, _ = dimensionless_model(load_config(truth))
    results = sweep(model, omega_grid(*GRID), settings=WINDOW, workers=1)
    res.save_result(d / 'truth_run', results, {'omega': list(GRID)})
    return d, start


@pytest.mark.parametrize('text, words', [
    ('stiffness.cos.0', 'not KEY=LO:HI'),
    ('stiffness.cos.0=0.1', 'not LO:HI'),
    ('load=a:b', 'not numbers'),
    ('load=0.3:0.3', 'LO 0.3 >= HI 0.3'),
    ('load=0.5:0.1', 'LO 0.5 >= HI 0.1'),
    ('load=nan:1', 'not finite'),
    ('load=0:inf', 'not finite'),
    ('.load=0:1', 'not a dotted name'),
])
def test_bad_vary_specs_raise_config_error(text, words):
    with pytest.raises(ConfigError, match=words):
        parse_vary(text)


def test_unknown_and_non_numeric_keys_are_refused():
    dimless = load_config(ROOT / 'config' / 'literature_example.yaml')
    with pytest.raises(ConfigError, match='--vary stiffnes.cos.0: unknown key'):
        Unknowns(dimless, ['stiffnes.cos.0=0:1'])
    with pytest.raises(ConfigError, match='--vary mesh_damping: not numeric'):
        Unknowns(dimless, ['mesh_damping=0:1'])
    with pytest.raises(ConfigError, match='indexes a list'):
        Unknowns(dimless, ['stiffness.cos.x=0:1'])
    with pytest.raises(ConfigError, match='given twice'):
        Unknowns(dimless, ['load=0:1', 'load=0:2'])
    physical = load_config('nasa_12_36')
    with pytest.raises(ConfigError, match='flanks.forward.stiffness.cos.0'):
        Unknowns(physical, ['stiffness.cos.0=0:1'])


def test_list_elements_are_set_through_the_override_machinery():
    cfg = load_config(ROOT / 'config' / 'literature_example.yaml')
    u = Unknowns(cfg, ['stiffness.cos.1=-0.3:0.3', 'transmission_error.sin.2=0:0.1',
                       'load=0.05:0.5'])
    assert u.start == [-0.1, 0.0, 0.1]
    over = dict(u.overrides([0.05, 0.07, 0.2]))
    assert over == {'load': 0.2, 'stiffness.cos': [-0.2, 0.05, -0.05],
                    'transmission_error.sin': [0.0, 0.0, 0.07]}
    cfg2 = load_config(ROOT / 'config' / 'literature_example.yaml', list(over.items()))
    assert cfg2['stiffness']['cos'] == [-0.2, 0.05, -0.05]
    # The start values were not changed by a candidate.
    assert dict(u.overrides(u.start))['stiffness.cos'] == [-0.2, -0.1, -0.05]


def test_executors_return_results_in_item_order():
    items = list(range(7))
    for kind in ('serial', 'processes'):
        with ex.make_executor(kind, workers=2) as e:
            seen = []
            assert e.run(abs, [-i for i in items], on_result=lambda i, v: seen.append(i)) == (
                items)
            assert sorted(seen) == items
    with pytest.raises(ConfigError, match='--scheduler'):
        ex.make_executor('cluster-of-my-dreams')
    with pytest.raises(ConfigError, match='--workers'):
        ex.make_executor('serial', workers=0)


def test_executor_run_tasks_matches_sweep_run_tasks():
    from gear_dyn_ros.analysis.sweep import run_tasks
    model, _ = dimensionless_model(load_config(ROOT / 'config' / 'literature_example.yaml'))
    tasks = [(model, omega_grid(0.8, 0.9, 0.05), d, {'transient': 20, 'record': 5})
             for d in ('up', 'down')]
    ours = ex.run_tasks(tasks, workers=2)
    theirs = run_tasks(tasks, workers=1)
    assert [r.direction for r in ours] == ['up', 'down']
    for a, b in zip(ours, theirs):
        np.testing.assert_array_equal(a.stats['dte_max'], b.stats['dte_max'])


def test_recovery_on_a_dask_local_cluster(case):
    d, start = case
    out = d / 'fit'
    calib = calibrate(start, [d / 'truth_run' / 'events.csv'], out, VARY, budget=48,
                      popsize=6, seed=3, scheduler='dask', workers=2, **WINDOW)
    assert calib.executor.kind == 'dask'
    a1, load = calib.best['x']
    assert abs(a1 - TRUTH['a1']) <= 0.02
    assert abs(load - TRUTH['load']) <= 0.06
    assert calib.history[0]['cost'] > 10 * calib.best['cost']  # the start was far off
    fitted = load_config(out / 'gear_pair.yaml')
    assert fitted['stiffness']['cos'] == [pytest.approx(a1)]
    assert fitted['notes'].startswith('CALIBRATED by gear-dyn calibrate to events of ')
    with open(out / 'fit.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ['targets', 'feature', 'target', 'fitted', 'residual', 'weight']
    assert sum(float(r['weight']) * float(r['residual']) ** 2 for r in rows) == (
        pytest.approx(calib.best['cost']))
    with open(out / 'history.csv') as fh:
        history = list(csv.DictReader(fh))
    # The budget, or an earlier stop: every residual within its tolerance (or scipy's).
    assert len(history) == len(calib.history) <= 48
    assert (len(history) == 48) == (calib.stopped == 'budget of 48 evaluations')
    assert float(history[-1]['best_cost']) == pytest.approx(calib.best['cost'])
    for name in ('convergence.png', 'report.md', 'calibration.json',
                 'best/events_of_truth_run/events.csv'):
        assert (out / name).is_file(), name
    assert 'dask.distributed LocalCluster, 2 workers' in (out / 'report.md').read_text()


def test_second_run_with_the_same_cache_evaluates_nothing_and_gives_the_same_fit(case):
    d, start = case
    targets = [d / 'truth_run' / 'events.csv']
    narrow = ['stiffness.cos.0=0.15:0.25']
    kw = dict(omega=(1.8, 2.2, 0.02), popsize=5, seed=1, scheduler='serial', plots=False,
              **WINDOW)
    first = calibrate(start, targets, d / 'resume', narrow, budget=10, **kw)
    assert first.new_evaluations == 10
    again = calibrate(start, targets, d / 'resume', narrow, budget=10, **kw)
    assert again.new_evaluations == 0
    assert again.best['x'] == first.best['x']
    more = calibrate(start, targets, d / 'resume', narrow, budget=15, **kw)
    assert more.new_evaluations == 5
    assert more.best['cost'] <= first.best['cost']
    # Another grid is another problem: nothing of the cache applies.
    lines = (d / 'resume' / 'cache.jsonl').read_text().splitlines()
    assert len({json.loads(line)['problem'] for line in lines}) == 1


def test_command_line_options_and_errors(case, capsys):
    d, start = case
    parser = argparse.ArgumentParser(prog='gear-dyn')
    add_parser(parser.add_subparsers(dest='command'))
    args = parser.parse_args(['calibrate', str(start), str(d / 'truth_run'), '--out',
                              str(d / 'cli'), '--vary', 'load=0.6:0.1'])
    with pytest.raises(ConfigError, match='--vary load: LO 0.6 >= HI 0.1'):
        cmd_calibrate(args)
    args = parser.parse_args(['calibrate', str(start), str(d / 'truth_run'), '--out',
                              str(d / 'cli'), '--vary', 'load=0.25:0.35', '--omega', '1.9',
                              '2.1', '0.02', '--budget', '6', '--popsize', '6',
                              '--scheduler', 'serial', '--no-progress', '--transient', '200',
                              '--record', '30', '--no-plots'])
    assert cmd_calibrate(args) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith('load = ')
    assert '6 evaluations (6 new)' in out
    assert not (d / 'cli' / 'convergence.png').exists()
    assert (d / 'cli' / 'report.md').is_file()


def test_the_paper_preset_is_labelled_calibrated_and_keeps_the_estimate_beside_it():
    paper = load_config('nasa_12_36_paper')
    estimate = load_config('nasa_12_36')
    assert paper['notes'].startswith("Calibrated to the paper's dynamic results, not a "
                                     'physical estimate')
    assert 'paper_table2' in paper['sources']['calibration']['targets']
    assert 'calibrated' not in estimate['notes'].lower()
    # Only the calibrated keys differ from the estimate.
    same = ('pinion', 'gear', 'normal_pressure_angle', 'spiral_angle', 'damping_ratio',
            'pinion_torque', 'mesh_damping', 'backside_stiffness')
    assert all(paper[k] == estimate[k] for k in same)
    fw, est = paper['flanks']['forward'], estimate['flanks']['forward']
    assert fw['stiffness']['mean'] == est['stiffness']['mean']
    assert fw['stiffness']['cos'][2:] == est['stiffness']['cos'][2:]
    assert fw['stiffness']['cos'][:2] != est['stiffness']['cos'][:2]
    for flank in ('forward', 'reverse'):
        model, _ = dimensionless_model(paper, flank)
        assert 0.1 < model.load < 1.0


def test_sweep_grid_on_a_dask_cluster_writes_what_the_process_pool_writes(run_cli, tmp_path,
                                                                          literature_yaml):
    """``gear-dyn sweep --grid --scheduler dask``: the same executor as calibrate, same files."""
    common = [literature_yaml, '--omega', '0.8', '1.2', '0.1', '--transient', '100',
              '--record', '20', '--grid', 'damping_ratio=0.02,0.05', '--no-plots',
              '--workers', '2']
    local = run_cli('sweep', *common, '--out', tmp_path / 'local')
    dask = run_cli('sweep', *common, '--out', tmp_path / 'dask', '--scheduler', 'dask')
    assert local.returncode == dask.returncode == 0, dask.stderr
    for sub in ('damping_ratio=0.02', 'damping_ratio=0.05'):
        for name in ('poincare.csv', 'summary.csv', 'events.csv'):
            a = (tmp_path / 'local' / sub / name).read_bytes()
            assert a == (tmp_path / 'dask' / sub / name).read_bytes(), (sub, name)
    bad = run_cli('sweep', *common, '--out', tmp_path / 'bad', '--scheduler', 'bogus')
    assert bad.returncode == 2 and "--scheduler: invalid value 'bogus'" in bad.stderr
    assert 'Traceback' not in bad.stderr
