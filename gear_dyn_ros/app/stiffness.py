"""
The two stiffness jobs behind ``gear-dyn stiffness``: fit tables, estimate from geometry.

Both end the same way: Fourier series of K_m and e per flank (:mod:`.fourier`), plots of
samples against fit, a JSON record per flank and a gear-pair file with those flanks
(:mod:`.output`).
"""

import copy
import json
from pathlib import Path

import numpy as np

from ..core.config import config_dirs, load_config, load_yaml
from ..core.errors import ConfigError
from ..core.model import contact_factor
from ..stiffness.fourier import fit_series
from ..stiffness.geometry import validate_geometry
from ..stiffness.mesh_model import estimate_mesh
from ..stiffness.output import flank_entry, write_fit_record, write_gear_pair
from ..stiffness.tables import read_table


def _plots(out, flank, phase, stiffness, k_fit, te, te_fit, label='table'):
    from ..analysis.plotting import fit_plot, save_figure
    paths = []
    if k_fit is not None:
        paths.append(save_figure(lambda ax: fit_plot(
            ax, phase, stiffness, k_fit, 'mesh stiffness K_m (N/m)',
            f'Mesh stiffness, {flank} flank', label), Path(out) / f'fit_{flank}_stiffness.png'))
    if te_fit is not None:
        paths.append(save_figure(lambda ax: fit_plot(
            ax, phase, te, te_fit, 'transmission error e (m)',
            f'Geometric transmission error, {flank} flank', label),
            Path(out) / f'fit_{flank}_transmission_error.png'))
    return paths


def fit_tables(paths, base, out, energy=0.999):
    """Fit LTCA/FEM tables (one per flank); returns the gear-pair path and fit records."""
    cfg = load_config(base)
    if cfg['model'] != 'physical':
        raise ConfigError('--config: the base gear pair must be a physical model')
    tables = [read_table(path, cfg) for path in paths]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    flanks, records = {}, {}
    names = [t.flank for t in tables]
    if len(set(names)) != len(names):
        raise ConfigError('tables: two tables for the same flank (' + ', '.join(names) + ')')
    for path, t in zip(paths, tables):
        k_fit = None if t.stiffness is None else fit_series(t.phase, t.stiffness,
                                                            t.samples_per_period, energy)
        te_fit = None if t.te is None else fit_series(t.phase, t.te, t.samples_per_period,
                                                      energy)
        flanks[t.flank] = flank_entry(k_fit, te_fit)
        fits = {'stiffness': k_fit, 'transmission_error': te_fit}
        records[t.flank] = write_fit_record(out, t.flank, fits, {
            'table': str(path), 'periods': t.periods, 'force_N': t.force})
        _plots(out, t.flank, t.phase, t.stiffness, k_fit, t.te, te_fit)
    source = 'stiffness fitted to ' + ', '.join(str(p) for p in paths)
    return write_gear_pair(out, base, flanks, source), records


def _flank_geometry(raw, flank):
    data = copy.deepcopy(raw)
    reverse = data.pop('reverse', None) or {}
    if flank == 'reverse':
        for key, value in reverse.items():
            if isinstance(value, dict):
                data.setdefault(key, {}).update(value)
            else:
                data[key] = value
    return validate_geometry(data)


def estimate_flank(geometry, flank='forward', positions=128, slices=400, energy=0.999,
                   **overrides):
    """
    Estimate the ``flanks.<flank>`` entry (stiffness and TE series) from a geometry file.

    ``geometry`` is a path or a file name in the config folders; ``overrides`` replace
    geometry scalars (e.g. ``backlash`` for thinner teeth).
    """
    path = Path(geometry)
    if not path.is_file():
        path = next((d / geometry for d in config_dirs() if (d / geometry).is_file()), path)
    try:
        with open(path) as fh:
            raw = load_yaml(fh)
    except OSError as exc:
        raise ConfigError(f'{geometry}: cannot read ({exc.strerror})') from None
    g = dict(_flank_geometry(raw, flank), **overrides)
    est = estimate_mesh(g, positions, slices)
    return flank_entry(fit_series(est.phase, est.stiffness, positions, energy),
                       fit_series(est.phase, est.ute, positions, energy))


def estimate_from_geometry(geometry_path, base, out, positions=128, slices=400,
                           energy=0.999):
    """Estimate both flanks from a geometry file; returns the gear-pair path and report."""
    try:
        with open(geometry_path) as fh:
            raw = load_yaml(fh)
    except OSError as exc:
        raise ConfigError(f'{geometry_path}: cannot read ({exc.strerror})') from None
    if not isinstance(raw, dict):
        raise ConfigError(f'{geometry_path}: expected a YAML mapping')
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    flanks, report = {}, {}
    names = ['forward'] + (['reverse'] if raw.get('reverse') is not None else [])
    for flank in names:
        g = _flank_geometry(raw, flank)
        est = estimate_mesh(g, positions, slices)
        vg = est.virtual
        k_fit = fit_series(est.phase, est.stiffness, positions, energy)
        te_fit = fit_series(est.phase, est.ute, positions, energy)
        flanks[flank] = flank_entry(k_fit, te_fit)
        iso = vg.iso_mesh_stiffness()
        a = contact_factor(vg.alpha_n, vg.beta_m)
        r_p, r_g = a * vg.d_m1 / 2, a * vg.d_m2 / 2
        report[flank] = {
            'virtual_gears': dict(vg.__dict__),
            'contact_ratio': {'transverse': vg.eps_va, 'face': vg.eps_vb,
                              'total': vg.eps_vg},
            'iso10300_method_b': {'c_gamma_N_per_mm_um': 20.0, 'mesh_stiffness_N_per_m': iso,
                                  'torsional_pinion_Nm_per_rad': iso * r_p ** 2,
                                  'torsional_gear_Nm_per_rad': iso * r_g ** 2},
            'estimate': {'mean_stiffness_N_per_m': float(est.stiffness.mean()),
                         'stiffness_peak_to_peak': float(np.ptp(est.stiffness)),
                         'torsional_pinion_Nm_per_rad': float(est.stiffness.mean() * r_p ** 2),
                         'torsional_gear_Nm_per_rad': float(est.stiffness.mean() * r_g ** 2),
                         'loaded_pairs': sorted({int(p) for p in est.pairs}),
                         'static_deflection_m': float(np.mean(est.lte - est.ute)),
                         'ute_peak_to_peak_m': float(np.ptp(est.ute)),
                         'force_N': est.force, 'force_balance_residual': est.force_residual,
                         'positions': positions, 'slices': slices},
        }
        write_fit_record(out, flank, {'stiffness': k_fit, 'transmission_error': te_fit},
                         {'geometry': str(geometry_path)})
        rows = np.column_stack([est.phase, est.stiffness, est.lte, est.ute, est.pairs])
        np.savetxt(out / f'estimate_{flank}.csv', rows, delimiter=',',
                   header='phase_rad,stiffness_N_per_m,lte_m,ute_m,loaded_pairs',
                   comments='')
        _plots(out, flank, est.phase, est.stiffness, k_fit, est.ute, te_fit, 'estimate')
    (out / 'estimate.json').write_text(json.dumps(report, indent=2, default=float))
    path = write_gear_pair(out, base, flanks, f'stiffness estimated from {geometry_path}',
                           'Mesh stiffness and TE: potential-energy tooth pairs on the ISO '
                           '10300 virtual gears with ease-off and load balance.')
    return path, report
