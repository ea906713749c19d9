"""gear_dyn_ros.load_result: a sweep result as an xarray Dataset, checked against its CSVs."""

import csv

import numpy as np
import pytest

import gear_dyn_ros
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import dimensionless_model


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_physical_result_has_si_coordinates_and_equals_summary_csv(run_cli, tmp_path):
    out = tmp_path / 'nasa'
    r = run_cli('sweep', 'nasa_12_36', '--out', out, '--omega', '0.9', '1.1', '0.05',
                '--transient', '100', '--record', '8', '--no-plots')
    assert r.returncode == 0, r.stderr
    ds = gear_dyn_ros.load_result(out)
    assert list(ds.direction.values) == ['up', 'down']
    np.testing.assert_allclose(ds.omega.values, [0.9, 0.95, 1.0, 1.05, 1.1])
    _, scales = dimensionless_model(load_config('nasa_12_36'))
    np.testing.assert_allclose(ds.rpm.values, [scales.pinion_rpm(w) for w in ds.omega.values],
                               rtol=1e-12)
    np.testing.assert_allclose(ds.mesh_frequency_hz.values,
                               [scales.mesh_frequency_hz(scales.pinion_rpm(w))
                                for w in ds.omega.values], rtol=1e-12)
    for row in _rows(out / 'summary.csv'):
        at = ds.sel(direction=row['direction'], omega=float(row['omega']))
        for col in ('dte_min', 'dte_max', 'dte_rms', 'frac_separation', 'period'):
            assert float(at[col]) == pytest.approx(float(row[col]), rel=1e-12, abs=1e-15), col
        assert float(at.dte_max_um) == pytest.approx(float(row['dte_max'])
                                                     * scales.half_backlash * 1e6, rel=1e-12)
        assert float(at.dte_max_m) == pytest.approx(float(at.dte_max_um) * 1e-6, rel=1e-12)
    for row in _rows(out / 'poincare.csv')[:50]:
        at = ds.sel(direction=row['direction'], omega=float(row['omega']),
                    index=int(row['index']))
        assert float(at.poincare_dte) == pytest.approx(float(row['dte']), rel=1e-12)
        assert float(at.poincare_dte_rate) == pytest.approx(float(row['dte_rate']), rel=1e-12,
                                                            abs=1e-14)
    assert ds.attrs['status_up'] == ds.attrs['status_down'] == 'complete'
    assert ds.dte_max_um.attrs['units'] == 'um'
    frame = ds.sel(direction='up')[['dte_max_um']].to_dataframe()
    assert 'rpm' in frame.columns and len(frame) == 5
    points = ds.sel(direction='up')[['poincare_dte']].to_dataframe()
    assert len(points) == 5 * ds.sizes['index']


def test_dimensionless_result_one_direction(run_cli, tmp_path, literature_yaml):
    out = tmp_path / 'lit'
    r = run_cli('sweep', literature_yaml, '--out', out, '--omega', '0.5', '0.7', '0.1',
                '--direction', 'down', '--transient', '50', '--record', '4', '--no-plots')
    assert r.returncode == 0, r.stderr
    ds = gear_dyn_ros.load_result(out / 'result.json')
    assert list(ds.direction.values) == ['down']
    assert 'rpm' not in ds.coords and 'dte_max_um' not in ds
    np.testing.assert_allclose(ds.omega.values, [0.5, 0.6, 0.7])
    assert ds.sizes['index'] == 4


def test_not_a_result_is_a_config_error(tmp_path):
    (tmp_path / 'result.json').write_text('{"format": "something else"}')
    with pytest.raises(gear_dyn_ros.ConfigError, match='not a gear_dyn_ros sweep result'):
        gear_dyn_ros.load_result(tmp_path)
