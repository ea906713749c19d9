"""
Write fitted or estimated mesh stiffness and transmission error into gear-pair files.

The result is the base gear-pair file with ``flanks.<flank>`` replaced by the new Fourier
series (the same YAML the CLI and sim_node read), plus a JSON record per flank with the
coefficients, the harmonic count, the residual and the energy captured.
"""

import datetime
import json
from pathlib import Path

import yaml

from ..core.config import load_config, load_yaml, resolve


def flank_entry(stiffness_fit, te_fit):
    """``flanks.<flank>`` mapping from a stiffness fit and a TE fit (either may be None)."""
    entry = {}
    if stiffness_fit is not None:
        entry['stiffness'] = {'mean': float(stiffness_fit.mean),
                              'cos': [float(c) for c in stiffness_fit.cos],
                              'sin': [float(c) for c in stiffness_fit.sin]}
    if te_fit is not None:
        entry['transmission_error'] = {'cos': [float(c) for c in te_fit.cos],
                                       'sin': [float(c) for c in te_fit.sin]}
    return entry


def write_gear_pair(out_dir, base, flanks, source, notes=''):
    """
    Write ``gear_pair.yaml``: ``base`` (preset name or path) with ``flanks`` replaced.

    ``flanks`` maps 'forward'/'reverse' to partial entries; missing parts keep the base
    file's.  The file is validated by loading it back; returns its path.
    """
    with open(resolve(base)) as fh:
        raw = load_yaml(fh)
    for name, entry in flanks.items():
        target = raw.setdefault('flanks', {}).setdefault(name, {})
        target.update(entry)
    stamp = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')
    raw['notes'] = (f'{source} ({stamp}). ' + notes).strip()
    path = Path(out_dir) / 'gear_pair.yaml'
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w') as fh:
        fh.write(f'# Written by gear_dyn_ros: {source}\n')
        yaml.safe_dump(raw, fh, sort_keys=False, default_flow_style=None, width=99)
    load_config(path)
    return path


def write_fit_record(out_dir, flank, fits, extra=None):
    """Write ``fit_<flank>.json`` with each fit's coefficients and quality."""
    record = {}
    for name, fit in fits.items():
        if fit is None:
            continue
        record[name] = {'mean': fit.mean, 'cos': list(map(float, fit.cos)),
                        'sin': list(map(float, fit.sin)), 'harmonics': fit.harmonics,
                        'max_harmonics': fit.max_harmonics,
                        'residual_rms': fit.residual_rms,
                        'energy_fraction': fit.energy_fraction}
    record.update(extra or {})
    path = Path(out_dir) / f'fit_{flank}.json'
    path.write_text(json.dumps(record, indent=2))
    return path
