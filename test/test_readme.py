"""
The README's example and the figures it quotes are computed here, so they cannot go stale.

- The Python API example runs as printed, with two edits a test needs: a coarser frequency
  grid, and the saved result it loads written first (from the example's own sweep).
- The bifurcation points the README quotes for the NASA preset's branches (to the printed
  digits) are those the continuation finds now.
"""

from pathlib import Path
import re

import numpy as np
import pytest

README = (Path(__file__).resolve().parents[1] / 'README.md').read_text()


def python_api_block():
    """Return the code of the README's Python API section."""
    section = README.split('## Python API', 1)[1]
    return re.search(r'```python\n(.*?)```', section, re.S).group(1)


def test_the_python_api_example_runs_as_printed(tmp_path, monkeypatch):
    import matplotlib
    matplotlib.use('Agg')
    from gear_dyn_ros.analysis.results import save_result
    code = python_api_block()
    grid = 'gd.omega_grid(0.2, 3.5, 0.01)'
    assert grid in code and "gd.load_result('results/nasa_12_36')" in code
    code = code.replace(grid, 'gd.omega_grid(0.9, 1.3, 0.1), settings={"transient": 100, '
                        '"record": 20}, workers=1')
    code = code.replace("ds = gd.load_result('results/nasa_12_36')",
                        'save_result("results/nasa_12_36", results, {"scales": '
                        'scales.as_dict()}, plots=False)\n'
                        "ds = gd.load_result('results/nasa_12_36')")
    monkeypatch.chdir(tmp_path)
    namespace = {'save_result': save_result}
    exec(compile(code, 'README.md (Python API)', 'exec'), namespace)  # noqa: S102
    assert namespace['orbit'].converged and namespace['orbit'].stable
    assert np.isfinite(namespace['ds'].dte_max_um.values).any()


def quoted(pattern):
    """Return the numbers of the README sentence matching ``pattern`` (one group each)."""
    text = ' '.join(README.split())
    m = re.search(pattern, text)
    assert m, f'README no longer says: {pattern}'
    return [float(g) for g in m.groups()]


@pytest.mark.slow
def test_the_quoted_bifurcation_points_of_the_nasa_preset_are_computed_ones():
    import gear_dyn_ros as gd
    model, _ = gd.dimensionless_model(gd.load_config('nasa_12_36'))
    orbit = gd.find_orbit(model, 1.2, guess=(1.26, 0.0))
    branch = gd.continue_branch(model, 1.2, orbit.state, (0.2, 3.5))[0]
    found = {}
    for b in branch.bifurcations:
        found.setdefault(b.kind, []).append(b.omega)
    g1, f1, f2, g2 = quoted(r'S-curve \(grazing ([\d.]+), folds ([\d.]+) and ([\d.]+), '
                            r'grazing ([\d.]+)\)')
    p1, p2 = quoted(r'\(period doublings ([\d.]+) and ([\d.]+),')

    def near(value, kind):
        digits = 1e-6
        assert any(abs(w - value) <= digits for w in found.get(kind, [])), (
            kind, value, found.get(kind))
    for value in (g1, g2):
        near(value, 'grazing_separation')
    for value in (f1, f2):
        near(value, 'fold')
    for value in (p1, p2):
        near(value, 'period_doubling')
