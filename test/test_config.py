"""Gear-pair files: presets, conversion to eq. (12), and the messages for bad input."""

import math

import pytest

from gear_dyn_ros.core.config import load_config, load_yaml, resolve
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.model import dimensionless_model
from gear_dyn_ros.core.params import PHYSICAL


def test_nasa_preset_converts_with_the_papers_formulas():
    cfg = load_config('nasa_12_36')
    model, sc = dimensionless_model(cfg)
    a = math.cos(math.radians(20.3)) * math.cos(math.radians(35.0))
    fwd = cfg['flanks']['forward']
    k0 = fwd['stiffness']['mean']
    assert sc.a == pytest.approx(a)
    r_p, r_g = a * cfg['pinion']['pitch_radius'], a * cfg['gear']['pitch_radius']
    m_eq = 1 / (r_p ** 2 / cfg['pinion']['inertia'] + r_g ** 2 / cfg['gear']['inertia'])
    assert sc.m_eq == pytest.approx(m_eq)
    assert sc.omega_n == pytest.approx(math.sqrt(k0 / m_eq))
    b = cfg['backlash'] / 2
    assert model.load == pytest.approx(537.12 / r_p / (b * k0))
    assert model.stiffness_cos[0] == pytest.approx(fwd['stiffness']['cos'][0] / k0)
    assert model.te_cos[0] == pytest.approx(fwd['transmission_error']['cos'][0] / b)
    # Table 4: 100 rpm pinion, 12 teeth -> 20 Hz mesh frequency.
    assert sc.mesh_frequency_hz(100.0) == pytest.approx(20.0)
    assert sc.pinion_rpm(sc.omega_ratio(1234.0)) == pytest.approx(1234.0)


def test_reverse_flank_uses_its_own_stiffness_and_scales():
    cfg = load_config('nasa_12_36')
    fwd, sf = dimensionless_model(cfg, 'forward')
    rev, sr = dimensionless_model(cfg, 'reverse')
    assert sr.k0 == cfg['flanks']['reverse']['stiffness']['mean'] != sf.k0
    assert sr.omega_n < sf.omega_n
    assert rev.load > fwd.load
    neg, sn = dimensionless_model(load_config('nasa_12_36', ['pinion_speed=-500']))
    assert sn.k0 == sr.k0


def test_opposite_flank_backside_stiffness():
    cfg = load_config('nasa_12_36', ['backside_stiffness=opposite_flank'])
    model, _ = dimensionless_model(cfg, 'forward')
    means = [cfg['flanks'][f]['stiffness']['mean'] for f in ('reverse', 'forward')]
    assert model.back_mean == pytest.approx(means[0] / means[1])


def test_dimensionless_file_from_the_issue(literature_yaml):
    model, scales = dimensionless_model(load_config(literature_yaml))
    assert scales is None
    assert model.damping_ratio == 0.05 and model.load == 0.1
    assert model.stiffness_cos == (-0.2, -0.1, -0.05)
    assert model.te_cos == (0.01, 0.004, 0.002)


def test_yaml_reads_exponents_without_dot_or_sign():
    assert load_yaml('[1e8, 5E-4, 2.5e+3]') == [1e8, 5e-4, 2500.0]


@pytest.mark.parametrize('override, fragment', [
    (['damping_ratio=1.0'], 'damping_ratio: invalid value 1.0; allowed: a finite number in '
                            '[0.0, 1.0)'),
    (['backlash=-1e-4'], 'backlash: invalid value -0.0001; allowed: a finite number in '
                         '(0.0, inf) m'),
    (['backlash=.nan'], 'backlash: invalid value nan'),
    (['pinion.teeth=12.5'], 'pinion.teeth: invalid value 12.5; allowed: an integer'),
    (['colour=red'], 'colour: unknown key; allowed:'),
    (['mesh_damping=sometimes'], "mesh_damping: invalid value 'sometimes'; allowed: one of "
                                 "'always', 'contact'"),
    (['flanks.forward.stiffness.mean=0'], 'flanks.forward.stiffness.mean: invalid value 0'),
    (['flanks.forward.stiffness.cos=[1, x]'], 'flanks.forward.stiffness.cos: invalid value'),
    (['flanks.sideways={}'], 'flanks.sideways: unknown key; allowed: forward, reverse'),
    (['pinion_speed=0'], 'pinion_speed: invalid value 0.0'),
])
def test_bad_values_are_named_with_what_is_allowed(override, fragment):
    with pytest.raises(ConfigError) as err:
        load_config('nasa_12_36', override)
    assert fragment in str(err.value)


def test_missing_required_key_is_reported(tmp_path):
    f = tmp_path / 'pair.yaml'
    f.write_text('model: dimensionless\ndamping_ratio: 0.1\n')
    with pytest.raises(ConfigError, match='load: missing; required'):
        load_config(f)


def test_not_a_mapping_and_bad_yaml(tmp_path):
    f = tmp_path / 'bad.yaml'
    f.write_text('model: [unclosed\n')
    with pytest.raises(ConfigError, match='not valid YAML'):
        load_config(f)
    f.write_text('- 1\n- 2\n')
    with pytest.raises(ConfigError, match='expected a YAML mapping'):
        load_config(f)


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ConfigError, match='nasa_12_36'):
        resolve('no_such_pair')


def test_every_physical_spec_has_a_unit_or_is_dimensionless():
    for spec in PHYSICAL.values():
        assert spec.description
        assert spec.allowed()


def test_sample_stream_cdr_decodes_like_the_ros_message():
    import numpy as np
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    from gear_dyn_ros.bags.writer import sample_stream_cdr
    for n in (1, 2, 7, 1000):
        t, v = np.arange(n) * 0.25, np.linspace(-1, 1, n)
        msg = deserialize_message(sample_stream_cdr(t, v), Float64MultiArray)
        assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
            ('sample', n, 2 * n), ('t_value', 2, 2)]
        data = np.asarray(msg.data)
        assert np.array_equal(data[0::2], t) and np.array_equal(data[1::2], v)
