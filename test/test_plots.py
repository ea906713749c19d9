"""The plots read like the paper's: both sweep directions visible, fitted ranges, SI axis, SVG."""

from pathlib import Path
import subprocess
import sys
from xml.etree import ElementTree

import numpy as np
import pytest

from gear_dyn_ros.analysis.builder import STAT_COLUMNS, SweepResult

SCALES = {'omega_n': 26906.484201584826, 'teeth_p': 12, 'half_backlash': 0.000254}
PNG = b'\x89PNG\r\n\x1a\n'


def _result(direction, omega, branch):
    """Return a sweep result whose Poincare points and statistics are ``branch(W)``."""
    omega = np.asarray(omega, dtype=float)
    if direction == 'down':
        omega = omega[::-1]
    lam = np.array([branch(w) for w in omega])
    poincare = np.stack([np.column_stack([lam, np.zeros_like(lam)])] * 4, axis=1)
    stats = {c: np.zeros(omega.size) for c in STAT_COLUMNS}
    stats.update(dte_max=lam + 0.1, dte_min=lam - 0.1, dte_rms=lam)
    return SweepResult(direction, omega, poincare, stats)


def _hysteresis():
    """Up and down coincide below W = 1 and above 1.2, and differ in between."""
    omega = np.round(np.arange(0.8, 1.41, 0.05), 12)
    up = _result('up', omega, lambda w: 1.3)
    down = _result('down', omega, lambda w: 1.6 if 1.0 < w < 1.2 else 1.3)
    return {'up': up, 'down': down}


@pytest.fixture
def figure():
    import matplotlib.pyplot as plt
    made = []

    def make(kind, results, **kw):
        from gear_dyn_ros.analysis.plotting import sweep_figure
        made.append(sweep_figure(kind, results, **kw))
        return made[-1]
    yield make
    for fig in made:
        plt.close(fig)


def _series(ax):
    """Return {label: Line2D} of the labelled lines of ``ax``."""
    return {line.get_label(): line for line in ax.get_lines()
            if not line.get_label().startswith('_')}


@pytest.mark.parametrize('kind', ['bifurcation', 'amplitude_frequency'])
def test_up_and_down_are_distinct_and_the_down_sweep_never_hides_the_up_sweep(figure, kind):
    from matplotlib.colors import to_rgba
    fig = figure(kind, _hysteresis())
    ax = fig.axes[0]
    lines = _series(ax)
    up = next(v for k, v in lines.items() if k.startswith('sweep up'))
    down = next(v for k, v in lines.items() if k.startswith('sweep down'))
    assert to_rgba(up.get_color()) != to_rgba(down.get_color())
    assert to_rgba(up.get_color())[:3] == to_rgba('tab:red')[:3]  # the paper: red up,
    assert to_rgba(down.get_color())[:3] == (0.0, 0.0, 0.0)        # black down
    # Where they coincide, the up sweep's filled dots are drawn on top of the down
    # sweep's larger open rings: both stay visible.
    assert up.get_zorder() > down.get_zorder()
    assert up.get_markerfacecolor() != 'none' and down.get_markerfacecolor() == 'none'
    assert down.get_markersize() > up.get_markersize()
    # Both are drawn at every W, also where they coincide.
    assert np.array_equal(np.unique(up.get_xdata()), np.unique(down.get_xdata()))
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0].startswith('sweep up')


def test_the_y_range_fits_the_data_and_only_limits_in_range_are_drawn(figure):
    fig = figure('bifurcation', _hysteresis())
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    assert 1.2 < lo < 1.3 and 1.6 < hi < 1.7       # the data (1.3 .. 1.6), 5 % margins
    dashed = [line for line in ax.get_lines() if line.get_linestyle() == '--']
    assert dashed == []                             # +1 and -1 are both out of range
    notes = ' '.join(t.get_text() for t in ax.texts)
    assert 'off the range' in notes and 'separation' in notes and 'backside' in notes
    # Data crossing +1: that limit is drawn and labelled, -1 is named as off the range.
    low = {d: _result(d, [0.9, 1.1], lambda w: w) for d in ('up', 'down')}
    ax = figure('bifurcation', low).axes[0]
    limits = [line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == '--']
    assert limits == [1.0]
    assert any('separation below' in t.get_text() for t in ax.texts)
    assert any('backside contact' in t.get_text() and 'off the range' in t.get_text()
               for t in ax.texts)


def test_frequency_plots_of_a_physical_result_carry_the_pinion_speed(figure):
    fig = figure('amplitude_frequency', _hysteresis(), scales=SCALES)
    ax = fig.axes[0]
    [top] = [c for c in ax.child_axes if c.get_xlabel() == 'pinion speed (rpm)']
    fig.canvas.draw()
    w = 1.0
    rpm = w * SCALES['omega_n'] * 60 / (2 * np.pi * SCALES['teeth_p'])
    assert top.get_xlim()[0] == pytest.approx(ax.get_xlim()[0] * rpm, rel=1e-12)
    plain = figure('amplitude_frequency', _hysteresis())
    assert not plain.axes[0].child_axes


def _check_png_and_svg(path, texts):
    png = path.with_suffix('.png').read_bytes()
    assert png.startswith(PNG) and len(png) > 10_000
    svg = path.with_suffix('.svg')
    root = ElementTree.parse(svg).getroot()
    assert root.tag.endswith('svg')
    content = svg.read_text()
    for text in texts:
        assert text in content, (svg.name, text)


def test_every_plot_is_written_as_png_and_svg_with_readable_text(tmp_path):
    from gear_dyn_ros.analysis.plotting import save_simulation_plots, save_sweep_plots
    from gear_dyn_ros.analysis.spectra import amplitude_spectrum
    from gear_dyn_ros.core.model import Dimensionless
    from gear_dyn_ros.engine import GearSolver
    files = {}
    paths = save_sweep_plots(_hysteresis(), tmp_path, title='test pair', files=files,
                             scales=SCALES)
    assert sorted(p.name for p in paths) == ['amplitude_frequency.png',
                                             'amplitude_frequency.svg', 'bifurcation.png',
                                             'bifurcation.svg']
    assert all(files[p.name]['status'] == 'written' for p in paths)
    for name in ('bifurcation', 'amplitude_frequency'):
        _check_png_and_svg(tmp_path / name, ['pinion speed (rpm)', 'DTE / b', 'test pair'])
    solver = GearSolver(Dimensionless(damping_ratio=0.05, load=0.1,
                                      stiffness_cos=(-0.2,)), 1.0, 16)
    solver.skip(50)
    points, _, samples = solver.record(20, samples=True)
    _, order, amp = amplitude_spectrum(samples.tau, samples.dte, samples.omega)
    (tmp_path / 'sim').mkdir()
    paths = save_simulation_plots(samples, points, order, amp, tmp_path / 'sim')
    assert {p.suffix for p in paths} == {'.png', '.svg'} and len(paths) == 8
    _check_png_and_svg(tmp_path / 'sim' / 'time_history', ['time (mesh periods)'])


def test_ramp_plots_have_svg_twins_and_the_rpm_axis(tmp_path):
    from gear_dyn_ros.analysis.plotting import save_ramp_plots
    omega = np.linspace(0.5, 1.5, 400)
    ramp = {'omega': omega, 'dte': 1.5 + 0.1 * np.sin(omega * 20),
            'map_omega': np.linspace(0.5, 1.5, 20), 'orders': np.arange(0, 8.5, 0.5),
            'amplitude': np.full((20, 17), 0.1)}
    paths = save_ramp_plots(ramp, tmp_path, scales=SCALES)
    assert sorted(p.name for p in paths) == ['order_map.png', 'order_map.svg',
                                             'ramp_bifurcation.png', 'ramp_bifurcation.svg']
    _check_png_and_svg(tmp_path / 'ramp_bifurcation', ['pinion speed (rpm)'])


def test_results_without_plots_never_import_matplotlib(tmp_path):
    code = ('import sys, numpy as np\n'
            'from gear_dyn_ros.analysis.builder import STAT_COLUMNS, SweepResult\n'
            'from gear_dyn_ros.analysis.results import load_result, save_result\n'
            'r = SweepResult("up", np.array([1.0]), np.zeros((1, 2, 2)), '
            '{c: np.zeros(1) for c in STAT_COLUMNS})\n'
            f'save_result({str(tmp_path)!r}, {{"up": r}}, {{}})\n'
            f'load_result({str(tmp_path)!r})\n'
            'assert "matplotlib" not in sys.modules, "matplotlib imported"\n')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0, r.stderr
