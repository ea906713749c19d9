"""
A sweep result as an :class:`xarray.Dataset`, for pandas / xarray users.

>>> import gear_dyn_ros
>>> ds = gear_dyn_ros.load_result('results/nasa_12_36')          # doctest: +SKIP
>>> ds.dte_max.sel(direction='down').plot()                      # doctest: +SKIP
>>> ds.sel(direction='up')[['dte_max_um']].to_dataframe()        # doctest: +SKIP

Dimensions: ``direction`` ('up', 'down': those in the file), ``omega`` (W = omega_m /
omega_n, ascending, the union of both directions' grids; a frequency a direction did not
reach is NaN there) and ``index`` (the recorded Poincare points). Coordinates beside
``omega``: ``rpm`` (pinion speed) and ``mesh_frequency_hz``, when the result has physical
scales (a physical gear pair; a dimensionless case has neither). Variables: every summary
column of ``summary.csv`` (``dte_min`` ... ``period``), the Poincare points ``poincare_dte``
and ``poincare_dte_rate``, and, with physical scales, the DTE columns in metres and
micrometres (``dte_min_m``, ``dte_min_um``, ...; DTE = lambda bar x b, b the half
backlash). ``attrs`` hold each direction's status (``status_up``, ``status_down``),
``complete`` (1 when all are), the format tag and the scales.  A sweep run with
``--lyapunov`` adds ``lyapunov``, ``lyapunov_error`` and ``regime`` (a string).
"""

import numpy as np

from .builder import LYAPUNOV_COLUMNS

#: Summary columns that are a DTE (units of b), converted to m and um with the scales.
DTE_COLUMNS = ('dte_min', 'dte_max', 'dte_mean', 'dte_rms', 'dte_std')


def to_dataset(results, meta):
    """Build the Dataset from :func:`~gear_dyn_ros.analysis.results.load_result`'s output."""
    import xarray as xr

    directions = [d for d in ('up', 'down') if d in results] + sorted(
        d for d in results if d not in ('up', 'down'))
    omega = np.unique(np.concatenate([np.asarray(results[d].omega, float)
                                      for d in directions])) if directions else np.empty(0)
    n_index = max([results[d].poincare.shape[1] for d in directions] or [0])
    columns = list(next(iter(results.values())).stats) if results else []
    shape = (len(directions), omega.size)
    data = {c: np.full(shape, np.nan) for c in columns}
    points = np.full(shape + (n_index, 2), np.nan)
    for i, d in enumerate(directions):
        r = results[d]
        where = np.searchsorted(omega, np.asarray(r.omega, float))
        for c in columns:
            data[c][i, where] = r.stats[c]
        points[i, where, :r.poincare.shape[1]] = r.poincare
    coords = {'direction': directions, 'omega': omega, 'index': np.arange(n_index)}
    scales = meta.get('scales') if isinstance(meta.get('scales'), dict) else None
    if scales:
        rpm = omega * scales['omega_n'] * 60.0 / (2.0 * np.pi * scales['teeth_p'])
        coords['rpm'] = ('omega', rpm)
        coords['mesh_frequency_hz'] = ('omega', scales['teeth_p'] * rpm / 60.0)
    variables = {c: (('direction', 'omega'), v) for c, v in data.items()}
    # A sweep run with lyapunov=True: the exponent, its error and the regime label.
    extras = [d for d in directions if getattr(results[d], 'extra', None)]
    for c in (LYAPUNOV_COLUMNS if extras else ()):
        text = c == 'regime'
        v = np.full(shape, '' if text else np.nan, dtype=object if text else float)
        for i, d in enumerate(directions):
            r = results[d]
            if getattr(r, 'extra', None) and c in r.extra:
                v[i, np.searchsorted(omega, np.asarray(r.omega, float))] = r.extra[c]
        variables[c] = (('direction', 'omega'), v.astype(str) if text else v)
    variables['poincare_dte'] = (('direction', 'omega', 'index'), points[..., 0])
    variables['poincare_dte_rate'] = (('direction', 'omega', 'index'), points[..., 1])
    if scales:
        b = float(scales['half_backlash'])
        for c in DTE_COLUMNS:
            if c in data:
                variables[f'{c}_m'] = (('direction', 'omega'), data[c] * b)
                variables[f'{c}_um'] = (('direction', 'omega'), data[c] * b * 1e6)
    ds = xr.Dataset(variables, coords=coords)
    for name in DTE_COLUMNS:
        if name in ds:
            ds[name].attrs['units'] = 'b (half backlash)'
        if f'{name}_m' in ds:
            ds[f'{name}_m'].attrs['units'] = 'm'
            ds[f'{name}_um'].attrs['units'] = 'um'
    ds['omega'].attrs['long_name'] = 'W = omega_m / omega_n'
    if 'rpm' in ds.coords:
        ds['rpm'].attrs['units'] = 'rpm'
        ds['mesh_frequency_hz'].attrs['units'] = 'Hz'
    ds.attrs['format'] = str(meta.get('format', ''))
    for d in directions:
        ds.attrs[f'status_{d}'] = results[d].status
    ds.attrs['complete'] = int(all(results[d].status == 'complete' for d in directions))
    if scales:
        ds.attrs['half_backlash_m'] = float(scales['half_backlash'])
        ds.attrs['omega_n_rad_s'] = float(scales['omega_n'])
    return ds


def load_dataset(path):
    """Read a sweep result (``result.json``, ``result.npz`` or their folder) as a Dataset."""
    from .results import load_result

    results, meta = load_result(path)
    return to_dataset(results, meta)
