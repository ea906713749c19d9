"""
gear-dyn simulate --from, analyze --mode and plot on old and new results, as a user runs them.

Issue 10: a branch found by a sweep (the down sweep's side of a hysteresis) is reached by
a single-frequency run started from the sweep's stored state, and repeats the sweep's own
Poincare points; the bag segmentation can be forced.
"""

import csv
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

import numpy as np
import pytest

from gear_dyn_ros.analysis.results import load_result

GRID = ('0.96', '1.08', '0.02')  # NASA preset: up and down differ at 0.96 and 0.98
WINDOW = ('--transient', '300', '--record', '40')


@pytest.fixture(scope='module')
def nasa_result(tmp_path_factory):
    """Sweep the NASA preset up and down across its softening resonance (the CLI)."""
    root = Path(__file__).resolve().parents[1]
    out = tmp_path_factory.mktemp('sweep') / 'nasa'
    env = dict(os.environ, PYTHONPATH=str(root))
    r = subprocess.run([sys.executable, '-m', 'gear_dyn_ros.app.cli', 'sweep', 'nasa_12_36',
                        '--out', str(out), '--omega', *GRID, *WINDOW, '--no-plots'],
                       capture_output=True, text=True, env=env, cwd=root, timeout=600)
    assert r.returncode == 0, r.stderr
    return out


def _points(folder):
    with open(folder / 'poincare.csv') as fh:
        return np.array([[float(r['dte']), float(r['dte_rate'])] for r in csv.DictReader(fh)])


def _one_error_line(r):
    assert r.returncode == 2 and 'Traceback' not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


def test_simulate_from_a_sweep_repeats_its_poincare_points_on_both_branches(
        run_cli, nasa_result, tmp_path):
    results, _ = load_result(nasa_result)
    at = {}
    for d in ('up', 'down'):
        out = tmp_path / d
        r = run_cli('simulate', '--from', nasa_result, '--direction', d, '--at', '0.98',
                    '--out', out)
        assert r.returncode == 0, r.stderr
        previous = '0.96' if d == 'up' else '1'
        assert (f"{d} sweep arriving at grid W = 0.98, from the {d} sweep's state at the "
                f'end of W = {previous}') in r.stdout
        i = list(results[d].omega).index(0.98)
        np.testing.assert_allclose(_points(out), results[d].poincare[i], rtol=0, atol=1e-12)
        start = json.loads((out / 'simulation.json').read_text())['start']
        assert start['grid_omega'] == 0.98 and start['direction'] == d
        assert start['state_of_omega'] == float(previous)
        at[d] = _points(out)
    assert np.abs(at['up'] - at['down']).max() > 0.05  # two branches reached
    # The first frequency of a sweep: from the static equilibrium, as the sweep did.
    r = run_cli('simulate', 'nasa_12_36', '--from', nasa_result, '--direction', 'down',
                '--at', '1.08', '--out', tmp_path / 'first')
    assert r.returncode == 0 and 'static equilibrium' in r.stdout, r.stderr
    np.testing.assert_allclose(_points(tmp_path / 'first'), results['down'].poincare[0],
                               rtol=0, atol=1e-12)


def test_simulate_off_the_grid_or_with_other_settings_says_what_it_did(run_cli, nasa_result,
                                                                       tmp_path):
    r = run_cli('simulate', '--from', nasa_result, '--direction', 'down', '--at', '0.985',
                '--out', tmp_path / 'off', '--record', '10')
    assert r.returncode == 0, r.stderr
    assert 'grid W = 0.98' in r.stdout and 'W = 0.985 is not on the grid' in r.stdout
    assert "record not the sweep's" in r.stderr
    assert len(_points(tmp_path / 'off')) == 10
    meta = json.loads((tmp_path / 'off' / 'simulation.json').read_text())
    assert meta['omega'] == 0.985 and meta['solver']['transient'] == 300
    line = _one_error_line(run_cli('simulate', '--from', nasa_result, '--direction', 'up',
                                   '--at', '1.2', '--out', tmp_path / 'far'))
    assert 'more than half a step away' in line
    line = _one_error_line(run_cli('simulate', '--from', nasa_result, '--direction', 'up',
                                   '--omega', '1.0', '--at', '1.0', '--out', tmp_path / 'x'))
    assert 'with --from the frequency is --at W' in line
    line = _one_error_line(run_cli('simulate', '--from', nasa_result, '--at', '1.0',
                                   '--out', tmp_path / 'x'))
    assert '--from needs --direction' in line


def test_old_results_still_plot_but_cannot_be_continued(run_cli, nasa_result, tmp_path):
    old = tmp_path / 'old'
    shutil.copytree(nasa_result, old)
    with np.load(old / 'result.npz') as data:
        arrays = {k: data[k] for k in data.files if not k.endswith('_end_state')}
    np.savez_compressed(old / 'result.npz', **arrays)
    line = _one_error_line(run_cli('simulate', '--from', old, '--direction', 'up', '--at',
                                   '1.0', '--out', tmp_path / 'x'))
    assert 'result.npz has no up_end_state array' in line
    for folder in (old, nasa_result):
        r = run_cli('plot', folder, '--out', tmp_path / f'plots_{folder.name}')
        assert r.returncode == 0, r.stderr
        for name in ('bifurcation', 'amplitude_frequency'):
            assert (tmp_path / f'plots_{folder.name}' / f'{name}.svg').exists()
        svg = (tmp_path / f'plots_{folder.name}' / 'bifurcation.svg').read_text()
        assert 'pinion speed (rpm)' in svg


def test_analyze_mode_is_forced_or_refused_in_one_line(run_cli, tmp_path):
    from test_bag_analysis import write_bag, write_tick_ramp
    plain = write_bag(tmp_path / 'p.mcap', [(0.5, 'period1'), (0.9, 'period1')],
                      markers=False)
    line = _one_error_line(run_cli('analyze', plain, '--out', tmp_path / 'o', '--mode',
                                   'steps', '--transient', '15', '--record', '10'))
    assert '--mode steps: the bag has no usable step markers' in line
    r = run_cli('analyze', plain, '--out', tmp_path / 'o2', '--mode', 'ramp', '--no-plots')
    assert r.returncode == 0, r.stderr
    result = json.loads((tmp_path / 'o2' / 'result.json').read_text())
    assert result['segmentation'] == 'ramp' and result['segmentation_mode'] == 'ramp'
    assert 'segmentation: ramp (forced (--mode ramp))' in r.stdout
    ramp = write_tick_ramp(tmp_path / 'r.mcap')
    r = run_cli('analyze', ramp, '--out', tmp_path / 'o3', '--transient', '15', '--record',
                '10', '--no-plots')
    assert r.returncode == 0, r.stderr
    assert 'segmentation: ramp (no step markers; the speed changes during' in r.stdout
    r = run_cli('analyze', plain, '--out', tmp_path / 'o4', '--mode', 'stairs')
    assert "invalid choice: 'stairs'" in _one_error_line(r)
