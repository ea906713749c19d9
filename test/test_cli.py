"""The gear-dyn command line, run as a user runs it (subprocesses)."""

import csv

import pytest


def test_sweep_writes_tables_result_and_plots_then_plot_redraws(run_cli, tmp_path,
                                                                literature_yaml):
    out = tmp_path / 'sweep'
    r = run_cli('sweep', literature_yaml, '--out', out, '--omega', '0.9', '1.2', '0.1',
                '--transient', '200', '--record', '20')
    assert r.returncode == 0, r.stderr
    for name in ('summary.csv', 'poincare.csv', 'events.csv', 'jumps.csv', 'result.json',
                 'result.npz', 'bifurcation.png', 'amplitude_frequency.png'):
        assert (out / name).stat().st_size > 0, name
    with open(out / 'summary.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert [r['direction'] for r in rows] == ['up'] * 4 + ['down'] * 4
    before = (out / 'bifurcation.png').stat().st_mtime_ns
    (out / 'bifurcation.png').unlink()
    r = run_cli('plot', out / 'result.json')
    assert r.returncode == 0, r.stderr
    png = (out / 'bifurcation.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and before


@pytest.mark.parametrize('grid', [['damping_ratio=[0.01, 0.05]'], ['damping_ratio=0.01,0.05'],
                                  ['backlash=2e-4,4e-4', 'damping_ratio=0.01,0.05']])
def test_sweep_with_set_and_grid(run_cli, tmp_path, grid):
    """--grid KEY=V1,V2 (the help's own example) and KEY=[V1, V2] are the same grid."""
    out = tmp_path / 'grid'
    args = [a for g in grid for a in ('--grid', g)]
    r = run_cli('sweep', 'nasa_12_36', '--out', out, '--omega', '1.0', '1.0', '0.1',
                '--direction', 'up', '--transient', '50', '--record', '5', '--no-plots',
                '--set', 'pinion_torque=400.0', *args)
    assert r.returncode == 0, r.stderr
    with open(out / 'grid.csv') as fh:
        points = [row['grid_point'] for row in csv.DictReader(fh)]
    if len(grid) == 1:
        assert points == ['damping_ratio=0.01', 'damping_ratio=0.05']
    else:
        assert points == [f'backlash={b},damping_ratio={z}' for b in ('0.0002', '0.0004')
                          for z in ('0.01', '0.05')]
    for point in points:
        assert (out / point / 'summary.csv').exists()


def test_version_and_help_exit_zero(run_cli):
    from gear_dyn_ros import __version__
    r = run_cli('--version')
    assert r.returncode == 0 and r.stdout.strip() == f'gear-dyn {__version__}', r
    r = run_cli('sweep', '--help')
    assert r.returncode == 0 and '--grid KEY=V1,V2' in r.stdout


def test_simulate_writes_the_four_plots_and_csv(run_cli, tmp_path, literature_yaml):
    out = tmp_path / 'sim'
    r = run_cli('simulate', literature_yaml, '--omega', '1.0', '--out', out, '--transient',
                '100', '--record', '30')
    assert r.returncode == 0, r.stderr
    for name in ('time_history', 'phase_portrait', 'poincare_map', 'spectrum'):
        assert (out / f'{name}.png').read_bytes()[:4] == b'\x89PNG'
    with open(out / 'time_history.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 30 * 32
    assert {'0', '1'} <= {r['contact'] for r in rows}


@pytest.mark.parametrize('args, fragment', [
    (['sweep', 'nasa_12_36', '--out', '{tmp}', '--set', 'damping_ratio=2'],
     'damping_ratio: invalid value 2'),
    (['sweep', 'nope.yaml', '--out', '{tmp}'], "'nope.yaml' is neither a file nor a preset"),
    (['sweep', 'nasa_12_36', '--out', '{tmp}', '--omega', '2', '1', '0.1'],
     'stop 1.0 is below start 2.0'),
    (['sweep', 'nasa_12_36', '--out', '{tmp}', '--transient', '-3'],
     'transient: invalid value -3'),
    (['sweep', 'nasa_12_36', '--out', '{tmp}', '--direction', 'left'],
     "argument --direction: invalid choice: 'left'"),
    (['simulate', 'nasa_12_36', '--out', '{tmp}', '--omega', 'fast'],
     "'fast' is not a number"),
    (['simulate', 'nasa_12_36', '--out', '{tmp}', '--omega', '-1'], 'omega: invalid value'),
    (['plot', '{tmp}'], 'cannot read result metadata'),
    (['sweep', 'nasa_12_36', '--out', '{tmp}', '--set', 'nokey'], "'nokey' is not KEY=VALUE"),
    (['sweep', 'nasa_12_36', '--out', '{tmp}', '--solver', 'period_max=0'],
     'period_max: invalid value 0'),
    (['sweep', 'nasa_12_36', '--out', '{tmp}', '--solver', 'warp=9'],
     '--solver warp: unknown'),
])
def test_bad_input_exits_2_with_one_line_and_no_traceback(run_cli, tmp_path, args, fragment):
    r = run_cli(*[a.replace('{tmp}', str(tmp_path / 'o')) for a in args])
    assert r.returncode == 2
    assert 'Traceback' not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], r.stderr
