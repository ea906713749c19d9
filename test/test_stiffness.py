"""Static mesh stiffness: table import, Fourier fit, the geometry-based estimate."""

import math

import numpy as np
import pytest

from gear_dyn_ros.app.stiffness import _flank_geometry
from gear_dyn_ros.core.config import load_config, load_yaml
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.stiffness.fourier import fit_series
from gear_dyn_ros.stiffness.geometry import virtual_gears
from gear_dyn_ros.stiffness.mesh_model import estimate_mesh
from gear_dyn_ros.stiffness.tables import read_table
from gear_dyn_ros.stiffness.tooth_pair import hertz_stiffness, tooth_compliance

ROOT = __import__('pathlib').Path(__file__).resolve().parents[1]
GEOMETRY = load_yaml((ROOT / 'config' / 'nasa_12_36_geometry.yaml').read_text())
CFG = load_config('nasa_12_36')
A = math.cos(math.radians(CFG['normal_pressure_angle'])) * math.cos(math.radians(35.0))
K_COS, K_SIN, E_COS = (-3e7, 5e6, 1e6), (2e6, 0.0, -4e5), (1.2e-6, -3e-7)


def known_series(phase):
    k = 4e8 + sum(c * np.cos(j * phase) for j, c in enumerate(K_COS, 1)) + sum(
        s * np.sin(j * phase) for j, s in enumerate(K_SIN, 1))
    e = sum(c * np.cos(j * phase) for j, c in enumerate(E_COS, 1))
    return k, e


def write_table(path, n=48, periods=2, noise=0.0, angle='pinion_rotation deg', rows=None,
                header=None):
    """Write an LTE/UTE table (gear rotation, urad) of the known K_m and e."""
    phase = 2 * math.pi * np.arange(n * periods) / n
    k, e = known_series(phase)
    force = 537.12 / (A * CFG['pinion']['pitch_radius'])
    per_urad = 1e-6 * A * CFG['gear']['pitch_radius']
    ute = e / per_urad
    lte = (e + force / k) / per_urad
    if noise:
        rng = np.random.default_rng(0)
        lte = lte + rng.normal(0, noise, lte.size)
    x = phase / 12 * 180 / math.pi if angle.startswith('pinion') else phase / (2 * math.pi)
    lines = header if header is not None else [
        f'# angle: {angle}', '# transmission_error: gear_rotation urad',
        '# torque: 537.12 N m on pinion', '# flank: forward']
    lines = lines + ['angle,lte,ute']
    data = rows if rows is not None else [f'{float(a)!r},{float(b)!r},{float(c)!r}'
                                          for a, b, c in zip(x, lte, ute)]
    path.write_text('\n'.join(lines + data) + '\n')
    return path, phase, k, e


def test_lte_minus_ute_gives_the_known_stiffness_and_te(tmp_path):
    path, phase, k, e = write_table(tmp_path / 't.csv')
    t = read_table(path, CFG)
    assert t.periods == pytest.approx(2.0) and t.samples_per_period == pytest.approx(48)
    assert np.allclose(t.phase, phase)
    assert np.allclose(t.stiffness, k, rtol=1e-9)
    assert np.allclose(t.te, e, rtol=1e-9, atol=1e-15)


def test_fit_recovers_the_coefficients_exactly_without_noise(tmp_path):
    t = read_table(write_table(tmp_path / 't.csv')[0], CFG)
    fk = fit_series(t.phase, t.stiffness, t.samples_per_period, energy=1.0)
    assert fk.mean == pytest.approx(4e8, rel=1e-9)
    assert np.allclose(fk.cos[:3], K_COS, rtol=0, atol=1e-3 * 4e8 * 1e-9 * 1e3)
    assert np.allclose(fk.sin[:3], K_SIN, atol=1.0)
    assert fk.residual_rms < 1e-3
    fe = fit_series(t.phase, t.te, t.samples_per_period)
    assert fe.harmonics == 2 and np.allclose(fe.cos, E_COS, atol=1e-15)


def test_fit_with_noise_is_within_the_stated_tolerance(tmp_path):
    # 0.05 urad of noise on the loaded TE (about 0.1 % of the elastic deflection).
    t = read_table(write_table(tmp_path / 't.csv', periods=4, noise=0.05)[0], CFG)
    fk = fit_series(t.phase, t.stiffness, t.samples_per_period, energy=1.0, max_harmonics=3)
    assert fk.mean == pytest.approx(4e8, rel=1e-3)
    assert np.allclose(fk.cos, K_COS, atol=2e-3 * 4e8)
    assert np.allclose(fk.sin, K_SIN, atol=2e-3 * 4e8)


def test_mesh_phase_angles_and_stiffness_columns(tmp_path):
    path, _, k, _ = write_table(tmp_path / 'p.csv', angle='mesh_phase periods')
    assert np.allclose(read_table(path, CFG).stiffness, k)
    phase = 2 * math.pi * np.arange(32) / 32
    r_p = A * CFG['pinion']['pitch_radius']
    kt = 4e8 * r_p ** 2 * np.ones(32)
    (tmp_path / 's.csv').write_text(
        '# angle: mesh_phase rad\n# torque: 100 N m on gear\n'
        '# stiffness: torsional_pinion N m/rad\nangle,stiffness\n'
        + '\n'.join(f'{float(a)!r},{float(v)!r}' for a, v in zip(phase, kt)) + '\n')
    t = read_table(tmp_path / 's.csv', CFG)
    assert np.allclose(t.stiffness, 4e8) and t.te is None


@pytest.mark.parametrize('change, fragment', [
    ({'header': ['# angle: pinion_rotation deg', '# torque: 537.12 N m on pinion']},
     'header line "# transmission_error: ..." missing'),
    ({'header': ['# angle: pinion_rotation', '# transmission_error: gear_rotation urad',
                 '# torque: 537.12 N m on pinion']}, "angle unit ''; allowed: rad, deg"),
    ({'header': ['# angle: pinion_rotation deg', '# transmission_error: gear_rotation',
                 '# torque: 537.12 N m on pinion']}, 'transmission_error unit'),
    ({'header': ['# angle: pinion_rotation deg', '# transmission_error: gear_rotation urad']},
     'header line "# torque: ..." missing'),
    ({'rows': ['0.0,1.0,0.5', '2.0,1.0,0.5', '1.0,1.0,0.5']}, 'angle is not increasing'),
    ({'rows': ['0.0,10.0,0.5', '1.0,10.0,0.5', '2.0,10.0,0.5']}, 'mesh periods; at least one'),
    ({'rows': ['0.0,10.0,0.5', '1.0,nan,0.5']}, 'NaN or inf in data row 2'),
    ({'rows': ['0.0,10.0', '1.0,10.0,0.5']}, 'every row needs 3 values'),
])
def test_bad_tables_name_the_problem(tmp_path, change, fragment):
    path = write_table(tmp_path / 'bad.csv', **change)[0]
    with pytest.raises(ConfigError, match=fragment.replace('(', r'\(').replace(')', r'\)')):
        read_table(path, CFG)


def test_missing_ute_column_is_named(tmp_path):
    (tmp_path / 'm.csv').write_text('# angle: mesh_phase periods\n'
                                    '# transmission_error: line_of_action um\n'
                                    '# torque: 10 N m on pinion\nangle,lte\n0,1\n1,1\n')
    with pytest.raises(ConfigError, match='column "ute" missing'):
        read_table(tmp_path / 'm.csv', CFG)


def test_virtual_gears_of_the_nasa_pair_against_hand_calculation():
    vg = virtual_gears(_flank_geometry(GEOMETRY, 'forward'))
    # delta1 = atan(12/36); R_m = 3.691 - 0.5 in; d_m1 = 2 R_m sin(delta1).
    assert math.degrees(vg.delta1) == pytest.approx(18.4349488, abs=1e-6)
    assert vg.r_m == pytest.approx(3.191 * 0.0254, rel=1e-6)
    assert vg.d_m1 == pytest.approx(2 * 3.191 * 0.0254 * 0.31622777, rel=1e-6)
    assert vg.m_mn == pytest.approx(0.051262 / 12 * math.cos(math.radians(35)), rel=1e-4)
    assert vg.z_v1 == pytest.approx(12 / 0.9486833, rel=1e-6)
    assert vg.z_v2 == pytest.approx(36 / 0.3162278, rel=1e-6)
    assert math.degrees(vg.alpha_vt) == pytest.approx(24.3028, abs=1e-3)
    # eps_vb = b sin(beta_m) / (pi m_mn) = 0.0254 x 0.573576 / (pi x 0.0034993)
    assert vg.eps_vb == pytest.approx(1.32527, rel=1e-4)
    assert 1.0 < vg.eps_va < 2.0
    assert vg.eps_vg == pytest.approx(math.hypot(vg.eps_va, vg.eps_vb))


def iso6336_single_pair(z1, z2):
    """ISO 6336-1 c'_th (theoretical single stiffness) of standard spur teeth, N/(mm um)."""
    return 1 / (0.04723 + 0.15551 / z1 + 0.25791 / z2)


@pytest.mark.parametrize('z1, z2', [(20, 40), (30, 60), (50, 50)])
def test_conjugate_tooth_pair_stiffness_against_iso6336(z1, z2):
    alpha = math.radians(20)
    r1, r2 = z1 / 2, z2 / 2
    rb1, rb2 = r1 * math.cos(alpha), r2 * math.cos(alpha)
    t2 = math.sqrt((r2 + 1) ** 2 - rb2 ** 2)
    mid = 0.5 * (r1 + r2) * math.sin(alpha) + 0.5 * (
        math.sqrt((r1 + 1) ** 2 - rb1 ** 2) - t2)
    rc1 = np.array([math.hypot(rb1, mid)])
    rc2 = np.array([math.hypot(rb2, (r1 + r2) * math.sin(alpha) - mid)])
    k = 1 / (tooth_compliance(z1, alpha, math.pi / 2, 1.25, rc1, 2.068e11, 0.3)
             + tooth_compliance(z2, alpha, math.pi / 2, 1.25, rc2, 2.068e11, 0.3)
             + 1 / hertz_stiffness(2.068e11, 0.3))[0] / 1e9
    cth = iso6336_single_pair(z1, z2)
    # Between ISO's c' = 0.8 c'_th (with its measurement correction C_M) and c'_th.
    assert 0.75 * cth <= k <= 1.05 * cth


@pytest.mark.parametrize('flank', ['forward', 'reverse'])
def test_estimate_balances_the_force_and_matches_iso10300_in_the_conjugate_limit(flank):
    g = _flank_geometry(GEOMETRY, flank)
    conj = dict(g, **{'ease_off.profile_crowning': 0.0, 'ease_off.lengthwise_crowning': 0.0})
    est = estimate_mesh(conj)
    assert est.force_residual < 1e-12
    assert np.ptp(est.ute) == 0.0
    iso = est.virtual.iso_mesh_stiffness()
    # The README claims the mean within 6 % of ISO 10300 Method B.
    assert est.stiffness.mean() == pytest.approx(iso, rel=0.06)
    eased = estimate_mesh(g)
    assert eased.force_residual < 1e-12
    assert np.ptp(eased.ute) > 1e-6
    assert set(eased.pairs) <= {1, 2, 3}


def test_refinement_leaves_the_mean_stiffness_unchanged():
    g = _flank_geometry(GEOMETRY, 'forward')
    coarse = estimate_mesh(g, 64, 400).stiffness.mean()
    fine = estimate_mesh(g, 128, 800).stiffness.mean()
    assert fine == pytest.approx(coarse, rel=5e-3)


def test_thinner_teeth_make_the_mesh_softer():
    g = _flank_geometry(GEOMETRY, 'forward')
    means = [estimate_mesh(dict(g, backlash=j), 64, 200).stiffness.mean()
             for j in (0.0, 5e-4, 1e-3)]
    assert means[0] > means[1] > means[2]


def test_cli_estimate_and_fit_write_loadable_gear_pairs(run_cli, tmp_path):
    r = run_cli('stiffness', 'estimate', ROOT / 'config' / 'nasa_12_36_geometry.yaml',
                '--out', tmp_path / 'est')
    assert r.returncode == 0, r.stderr
    cfg = load_config(tmp_path / 'est' / 'gear_pair.yaml')
    assert set(cfg['flanks']) == {'forward', 'reverse'}
    assert (tmp_path / 'est' / 'fit_forward_stiffness.png').stat().st_size > 0
    table = write_table(tmp_path / 't.csv')[0]
    r = run_cli('stiffness', 'fit', table, '--out', tmp_path / 'fit')
    assert r.returncode == 0, r.stderr
    fitted = load_config(tmp_path / 'fit' / 'gear_pair.yaml')['flanks']['forward']
    assert fitted['stiffness']['mean'] == pytest.approx(4e8, rel=1e-9)
    (tmp_path / 'bad.csv').write_text('angle,lte\n0,1\n')
    r = run_cli('stiffness', 'fit', tmp_path / 'bad.csv', '--out', tmp_path / 'x')
    assert r.returncode == 2 and 'header line' in r.stderr and 'Traceback' not in r.stderr


@pytest.mark.parametrize('change, fragment', [
    ({'face_width': -0.01}, 'face_width: invalid value -0.01'),
    ({'colour': 'red'}, 'colour: unknown key'),
    ({'model': 'physical'}, "needs 'model: bevel_geometry'"),
    ({'normal_pressure_angle': 60.0}, 'normal_pressure_angle: invalid value 60.0'),
])
def test_bad_geometry_files_name_the_problem(tmp_path, change, fragment):
    from gear_dyn_ros.stiffness.geometry import validate_geometry
    raw = dict(GEOMETRY, **change)
    raw.pop('reverse')
    with pytest.raises(ConfigError, match=fragment):
        validate_geometry(raw)


def test_missing_geometry_key_and_cli_exit_code(run_cli, tmp_path):
    from gear_dyn_ros.stiffness.geometry import validate_geometry
    raw = dict(GEOMETRY)
    raw.pop('face_width')
    with pytest.raises(ConfigError, match='face_width: missing; required'):
        validate_geometry(raw)
    bad = tmp_path / 'g.yaml'
    bad.write_text('model: bevel_geometry\npinion: {teeth: 12}\n')
    r = run_cli('stiffness', 'estimate', bad, '--out', tmp_path / 'o')
    assert r.returncode == 2 and 'missing; required' in r.stderr
    assert 'Traceback' not in r.stderr
