"""Bag analysis on bags of known content: synthetic, other writers, damaged."""

import json
import math

import numpy as np
import pytest

from gear_dyn_ros.analysis.spectra import amplitude_spectrum
from gear_dyn_ros.bags.reader import read_sim_bag
from gear_dyn_ros.bags.segments import analyze_bag, analyze_bag_file
from gear_dyn_ros.bags.writer import BagWriter, sample_stream_cdr
from gear_dyn_ros.core.errors import BagError, ConfigError
from gear_dyn_ros.core.settings import WindowSettings

NS = '/gear_dyn_sim'
B, WN, SPM = 2.5e-4, 1000.0, 16
CONFIG = {'scales': {'half_backlash': B, 'omega_n': WN}, 'samples_per_mesh': SPM,
          'config': {'name': 'synthetic'}}


def step_signal(omega, n_periods, t0, kind):
    """Make the samples of one step: (t, lambda, rate, contact), a known response."""
    period = 2 * math.pi / (omega * WN)
    t = t0 + period / SPM * np.arange(1, n_periods * SPM + 1)
    x = (t - t0) * WN * omega
    lam = 1.5 + 0.2 * np.cos(x)
    rate = -0.2 * omega * np.sin(x)
    if kind == 'period2':
        lam = lam + 0.1 * np.cos(x / 2)
        rate = rate - 0.05 * omega * np.sin(x / 2)
    if kind == 'jump':
        lam = 1.5 + 0.6 * np.cos(x)
        rate = -0.6 * omega * np.sin(x)
    contact = np.where(lam - 1.0 > 0.0, 1.0, 0.0)
    return t, lam * B, rate * B * WN, contact, period


def write_bag(path, steps, markers=True, chunk=40):
    """Write a bag like sim_node's with (omega, kind) steps of 20 + 10 periods."""
    w = BagWriter(path, chunk_size=16 * 1024)
    for key in ('dte', 'dte_rate', 'contact_state'):
        w.add_topic(f'{NS}/{key}', 'std_msgs/msg/Float64MultiArray')
    for key in ('model_config', 'annotations'):
        w.add_topic(f'{NS}/{key}', 'std_msgs/msg/String', 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps(CONFIG)}, 0)
    t0 = 0.0
    for i, (omega, kind) in enumerate(steps):
        t, lam, rate, contact, period = step_signal(omega, 30, t0, kind)
        if markers:
            marker = {'type': 'step', 'sweep': 0, 'direction': 'up', 'index': i,
                      'omega': omega, 'rpm': 0.0, 'torque': 0.0, 'transient': 20,
                      'record': 10, 't_start': t0, 't_record': t0 + 20 * period,
                      't_end': t0 + 30 * period, 'study': {}}
            w.write(f'{NS}/annotations', {'data': json.dumps(marker)}, int(t0 * 1e9))
        for a in range(0, t.size, chunk):
            sl = slice(a, a + chunk)
            for key, v in (('dte', lam), ('dte_rate', rate), ('contact_state', contact)):
                w.write_raw(f'{NS}/{key}', sample_stream_cdr(t[sl], v[sl]), int(t[a] * 1e9))
        t0 = t[-1]
    w.close()
    return path


def test_markers_give_periods_fractions_events_and_jumps(tmp_path):
    steps = [(0.5, 'period1'), (0.6, 'period2'), (0.7, 'jump'), (0.8, 'period1'),
             (0.9, 'period1'), (1.0, 'period1'), (1.1, 'period1')]
    analysis = analyze_bag(read_sim_bag(write_bag(tmp_path / 'b.mcap', steps)))
    assert analysis.source == 'markers' and not analysis.warnings
    r = analysis.groups['']['up']
    assert list(r.omega) == [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1]
    assert list(r.stats['period']) == [1, 2, 1, 1, 1, 1, 1]
    assert r.poincare.shape == (7, 10, 2)
    assert np.allclose(r.poincare[0, :, 0], 1.7)
    # Hermite-refined extremes of 1.5 + 0.2 cos: exactly 1.3 and 1.7 to ~1e-6.
    assert r.stats['dte_min'][0] == pytest.approx(1.3, abs=1e-5)
    assert r.stats['dte_max'][0] == pytest.approx(1.7, abs=1e-12)
    # 1.5 + 0.6 cos x <= 1 for cos x <= -5/6: a fraction acos(5/6)/pi of the time.
    assert r.stats['frac_separation'][2] == pytest.approx(math.acos(5 / 6) / math.pi,
                                                          abs=1.5 / SPM / 10)
    assert r.stats['frac_separation'][[0, 1, 3, 4, 5, 6]].max() == 0.0
    from gear_dyn_ros.analysis.results import tables
    events, jumps = tables(analysis.groups[''])
    assert [(e['kind'], e['start_omega'], e['end_omega']) for e in events] == [
        ('separation', 0.7, 0.7)]
    assert {(j['omega_before'], j['omega_after']) for j in jumps} >= {(0.6, 0.7), (0.7, 0.8)}


def test_bags_without_markers_are_cut_at_speed_plateaus(tmp_path):
    bag = read_sim_bag(write_bag(tmp_path / 'p.mcap', [(0.5, 'period1'), (0.9, 'period2')],
                                 markers=False))
    analysis = analyze_bag(bag, transient=15, record=10)
    assert analysis.source == 'plateaus'
    r = analysis.groups['']['up']
    assert np.allclose(r.omega, [0.5, 0.9], rtol=1e-9)
    assert list(r.stats['period']) == [1, 2]


def test_window_settings_come_as_one_object_or_as_separate_values(tmp_path):
    path = write_bag(tmp_path / 'p.mcap', [(0.5, 'period1'), (0.9, 'period2')],
                     markers=False)
    bag = read_sim_bag(path)
    window = WindowSettings(transient=15, record=10, period_max=1)
    one = analyze_bag(bag, window=window).groups['']['up']
    apart = analyze_bag_file(path, 15, 10, period_max=1).groups['']['up']
    assert list(one.stats['period']) == list(apart.stats['period']) == [1, 0]
    assert np.array_equal(one.poincare, apart.poincare)
    with pytest.raises(ConfigError, match='record: invalid value 0'):
        analyze_bag(bag, record=0)
    with pytest.raises(ConfigError, match='transient: given twice'):
        analyze_bag_file(path, 15, window=window)


def test_a_bag_that_gives_nothing_to_analyze_is_a_bag_error(tmp_path):
    w = BagWriter(tmp_path / 'noscales.mcap')
    w.add_topic(f'{NS}/dte', 'std_msgs/msg/Float64MultiArray')
    w.add_topic(f'{NS}/model_config', 'std_msgs/msg/String', 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps({'samples_per_mesh': SPM})}, 0)
    w.write_raw(f'{NS}/dte', sample_stream_cdr(np.array([0.1, 0.2]), np.ones(2)), 1)
    w.close()
    with pytest.raises(BagError, match="no usable model configuration .*no 'scales'"):
        analyze_bag_file(tmp_path / 'noscales.mcap')


def test_a_ramp_gives_poincare_points_against_w_and_an_order_map(tmp_path):
    w = BagWriter(tmp_path / 'ramp.mcap')
    w.add_topic(f'{NS}/dte', 'std_msgs/msg/Float64MultiArray')
    w.add_topic(f'{NS}/model_config', 'std_msgs/msg/String', 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps(CONFIG)}, 0)
    # Speed rises linearly: the sample interval shrinks every sample; lambda has orders 1, 2.
    n = 400 * SPM
    omega = np.linspace(0.5, 1.5, n)
    dt = 2 * math.pi / (omega * WN * SPM)
    t = np.cumsum(dt)
    phase = 2 * math.pi * np.arange(1, n + 1) / SPM
    lam = (1.5 + 0.2 * np.cos(phase) + 0.05 * np.cos(2 * phase)) * B
    for a in range(0, n, 64):
        w.write_raw(f'{NS}/dte', sample_stream_cdr(t[a:a + 64], lam[a:a + 64]),
                    int(t[a] * 1e9))
    w.close()
    analysis = analyze_bag(read_sim_bag(tmp_path / 'ramp.mcap'), transient=50, record=20)
    assert analysis.source == 'ramp'
    ramp = analysis.ramp
    assert np.allclose(ramp['dte'], 1.75) and ramp['omega'].min() < 0.51
    spectrum = ramp['amplitude'].mean(axis=0)
    orders = ramp['orders']
    assert spectrum[orders == 1.0][0] == pytest.approx(0.2, rel=1e-4)
    assert spectrum[orders == 2.0][0] == pytest.approx(0.05, rel=1e-4)
    assert spectrum[orders == 3.0][0] < 1e-5
    # Each column is the one spectrum code's, of 32 mesh periods (the first: samples 0..).
    n = 32 * SPM
    _, order, first = amplitude_spectrum(np.arange(n) * 2 * math.pi / SPM, lam[:n] / B, 1.0)
    assert np.array_equal(ramp['amplitude'][0], first)
    assert np.allclose(orders, order, rtol=1e-12, atol=1e-12)


def test_a_bag_written_by_rosbags_is_read(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    Arr = store.types['std_msgs/msg/Float64MultiArray']
    Dim = store.types['std_msgs/msg/MultiArrayDimension']
    Layout = store.types['std_msgs/msg/MultiArrayLayout']
    Str = store.types['std_msgs/msg/String']
    out = tmp_path / 'rb'
    steps = [(0.5, 'period1'), (0.6, 'period2')]
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {k: writer.add_connection(f'{NS}/{k}', 'std_msgs/msg/Float64MultiArray',
                                          typestore=store)
                 for k in ('dte', 'dte_rate', 'contact_state')}
        cfg = writer.add_connection(f'{NS}/model_config', 'std_msgs/msg/String',
                                    typestore=store)
        notes = writer.add_connection(f'{NS}/annotations', 'std_msgs/msg/String',
                                      typestore=store)
        writer.write(cfg, 0, store.serialize_cdr(Str(data=json.dumps(CONFIG)),
                                                 'std_msgs/msg/String'))
        t0 = 0.0
        for i, (omega, kind) in enumerate(steps):
            t, lam, rate, contact, period = step_signal(omega, 30, t0, kind)
            marker = {'type': 'step', 'sweep': 0, 'direction': 'up', 'index': i,
                      'omega': omega, 'transient': 20, 'record': 10, 't_start': t0,
                      't_record': t0 + 20 * period, 't_end': t0 + 30 * period}
            writer.write(notes, int(t0 * 1e9) + 1, store.serialize_cdr(
                Str(data=json.dumps(marker)), 'std_msgs/msg/String'))
            for key, v in (('dte', lam), ('dte_rate', rate), ('contact_state', contact)):
                data = np.empty(2 * t.size)
                data[0::2], data[1::2] = t, v
                layout = Layout(dim=[Dim(label='sample', size=t.size, stride=2 * t.size),
                                     Dim(label='t_value', size=2, stride=2)], data_offset=0)
                writer.write(conns[key], int(t[0] * 1e9), store.serialize_cdr(
                    Arr(layout=layout, data=data), 'std_msgs/msg/Float64MultiArray'))
            t0 = t[-1]
    bag_file = next(out.glob('*.mcap'))
    analysis = analyze_bag(read_sim_bag(bag_file))
    r = analysis.groups['']['up']
    assert list(r.stats['period']) == [1, 2]


def test_a_truncated_bag_is_analyzed_up_to_the_damage(tmp_path):
    steps = [(0.5, 'period1'), (0.6, 'period1'), (0.7, 'period1'), (0.8, 'period1')]
    path = write_bag(tmp_path / 't.mcap', steps)
    raw = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(raw[:int(len(raw) * 0.6)])
    bag = read_sim_bag(cut)
    assert 'ends early or is corrupt' in bag.damage and 'analyzed up to simulated t' in (
        bag.damage)
    analysis = analyze_bag(bag)
    r = analysis.groups['']['up']
    assert 1 <= r.omega.size < 4
    assert any('recorded samples: skipped' in w for w in analysis.warnings)


def test_a_corrupted_bag_stops_at_the_bad_record(tmp_path):
    path = write_bag(tmp_path / 'c.mcap', [(0.5, 'period1'), (0.6, 'period1')], chunk=8)
    raw = bytearray(path.read_bytes())
    middle = len(raw) // 2
    raw[middle:middle + 64] = b'\xff' * 64
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(raw))
    bag = read_sim_bag(bad)
    assert bag.damage
    assert bag.t.size > 0


def test_incomplete_bags_name_what_is_missing(tmp_path):
    w = BagWriter(tmp_path / 'nocfg.mcap')
    w.add_topic(f'{NS}/dte', 'std_msgs/msg/Float64MultiArray')
    w.write_raw(f'{NS}/dte', sample_stream_cdr(np.array([0.1]), np.array([1.0])), 1)
    w.close()
    with pytest.raises(BagError, match='no model configuration'):
        read_sim_bag(tmp_path / 'nocfg.mcap')
    w = BagWriter(tmp_path / 'nodte.mcap')
    w.add_topic('/other', 'std_msgs/msg/String', 'reliable')
    w.write('/other', {'data': 'x'}, 1)
    w.close()
    with pytest.raises(BagError, match='no DTE stream .* topics found: /other'):
        read_sim_bag(tmp_path / 'nodte.mcap')
    (tmp_path / 'junk.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='no messages could be read'):
        read_sim_bag(tmp_path / 'junk.mcap')


def test_cli_analyze_exit_codes_and_outputs(run_cli, tmp_path):
    path = write_bag(tmp_path / 'b.mcap', [(0.5, 'period1'), (0.7, 'jump')])
    r = run_cli('analyze', path, '--out', tmp_path / 'out', '--at', '0.7')
    assert r.returncode == 0, r.stderr
    for name in ('summary.csv', 'poincare.csv', 'events.csv', 'result.json',
                 'bifurcation.png', 'amplitude_frequency.png'):
        assert (tmp_path / 'out' / name).exists()
    assert (tmp_path / 'out' / 'at_up_W0.7000' / 'phase_portrait.png').exists()
    r = run_cli('analyze', tmp_path / 'missing.mcap', '--out', tmp_path / 'o2')
    assert r.returncode == 2 and 'cannot open' in r.stderr and 'Traceback' not in r.stderr


# -- segmentation modes (gear-dyn analyze --mode; issue 10) ------------------------------

def write_tick_ramp(path, startup_periods=40, ticks=100, tick_s=0.02, w0=0.5, w1=1.5,
                    hold_periods=30, scales=None):
    """
    Write a bag like the main job's: a start-up plateau, a per-tick staircase ramp, a hold.

    sim_node holds the rate-limited speed for each timer tick, so its ramp is a staircase
    of runs of constant sample interval, ``tick_s`` long each (a few mesh periods); the
    initial speed is held ``startup_periods`` before (while the driver comes up) and the
    final one ``hold_periods`` after.  The mesh phase is continuous.
    """
    cfg = dict(CONFIG, scales=dict(scales or CONFIG['scales']))
    w = BagWriter(path)
    for key in ('dte', 'dte_rate', 'contact_state'):
        w.add_topic(f'{NS}/{key}', 'std_msgs/msg/Float64MultiArray')
    w.add_topic(f'{NS}/model_config', 'std_msgs/msg/String', 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps(cfg)}, 0)
    runs = [(w0, startup_periods * SPM)]
    for omega in np.linspace(w0, w1, ticks + 1)[1:]:
        runs.append((omega, max(1, round(tick_s * omega * WN * SPM / (2 * math.pi)))))
    runs.append((w1, hold_periods * SPM))
    w_of = np.concatenate([np.full(n, omega) for omega, n in runs])
    t = np.cumsum(2 * math.pi / (w_of * WN * SPM))
    x = 2 * math.pi * np.arange(1, t.size + 1) / SPM
    lam = 1.5 + 0.2 * np.cos(x)
    values = {'dte': lam * B, 'dte_rate': -0.2 * w_of * np.sin(x) * B * WN,
              'contact_state': np.ones(t.size)}
    for a in range(0, t.size, 64):
        for key, v in values.items():
            w.write_raw(f'{NS}/{key}', sample_stream_cdr(t[a:a + 64], v[a:a + 64]),
                        int(t[a] * 1e9))
    w.close()
    return path


@pytest.mark.parametrize('startup', [40, 400])
def test_auto_finds_the_main_jobs_staircase_ramp_after_a_start_up_plateau(tmp_path, startup):
    """Start-up and final holds are plateaus, yet the bag is a ramp (also the longer one)."""
    path = write_tick_ramp(tmp_path / 'r.mcap', startup_periods=startup)
    window = WindowSettings(transient=15, record=10)
    plateaus = analyze_bag_file(path, window=window, mode='plateaus')
    assert plateaus.source == 'plateaus'
    assert np.allclose(plateaus.groups['']['up'].omega, [0.5, 1.5], rtol=1e-9)
    auto = analyze_bag_file(path, window=window)
    assert auto.source == 'ramp' and auto.mode == 'auto' and auto.groups == {}
    assert 'after the start-up plateau' in auto.reason and '2 plateaus' in auto.reason
    assert auto.ramp['omega'].min() == pytest.approx(0.5) and auto.ramp['omega'].max() == (
        pytest.approx(1.5))
    assert auto.metadata()['segmentation'] == 'ramp'
    assert auto.metadata()['segmentation_mode'] == 'auto'
    forced = analyze_bag_file(path, window=window, mode='ramp')
    assert forced.source == 'ramp' and forced.ramp.n_points == auto.ramp.n_points
    # With the default windows no plateau is long enough: a ramp as well.
    assert analyze_bag_file(path).source == 'ramp'
    with pytest.raises(BagError, match='--mode steps: the bag has no usable step markers'):
        analyze_bag_file(path, window=window, mode='steps')


def test_auto_keeps_markers_and_plateaus_and_every_mode_can_be_forced(tmp_path):
    steps = [(0.5, 'period1'), (0.9, 'period2'), (0.7, 'period1')]
    marked = write_bag(tmp_path / 'm.mcap', steps)
    plain = write_bag(tmp_path / 'p.mcap', steps, markers=False)
    window = WindowSettings(transient=15, record=10)
    auto = analyze_bag_file(marked, window=window)
    assert auto.source == 'markers' and auto.reason == '3 step markers'
    assert analyze_bag_file(marked, window=window, mode='steps').source == 'markers'
    as_plateaus = analyze_bag_file(marked, window=window, mode='plateaus')
    assert as_plateaus.source == 'plateaus'
    assert '3 step markers ignored (--mode plateaus)' in as_plateaus.warnings
    assert np.allclose(as_plateaus.groups['']['up'].omega, [0.5, 0.9], rtol=1e-9)
    as_ramp = analyze_bag_file(marked, window=window, mode='ramp')
    assert as_ramp.source == 'ramp' and as_ramp.ramp.n_points == 3 * 30
    auto = analyze_bag_file(plain, window=window)
    assert auto.source == 'plateaus' and 'plateaus of at least 15 + 10' in auto.reason
    assert analyze_bag(read_sim_bag(plain), window=window, mode='ramp').source == 'ramp'
    with pytest.raises(BagError, match='--mode steps: the bag has no usable step markers'):
        analyze_bag_file(plain, window=window, mode='steps')
    with pytest.raises(BagError, match='--mode plateaus: no plateau of constant speed at '
                                       'least 1000 \\+ 200 mesh periods long'):
        analyze_bag_file(plain, mode='plateaus')
    with pytest.raises(ConfigError, match="--mode: invalid value 'stairs'"):
        analyze_bag_file(plain, mode='stairs')


def test_a_bag_of_one_physical_model_gets_the_si_columns_and_rpm(tmp_path):
    from gear_dyn_ros.analysis.dataset import load_dataset
    from gear_dyn_ros.bags.segments import save_analysis
    scales = {'half_backlash': B, 'omega_n': WN, 'teeth_p': 12}
    path = write_tick_ramp(tmp_path / 'r.mcap', scales=scales)
    analysis = analyze_bag_file(path, window=WindowSettings(transient=15, record=10),
                                mode='plateaus')
    report = save_analysis(analysis, tmp_path / 'out', plots=False)
    assert report['lines'][0].startswith('segmentation: plateaus (forced')
    rows = (tmp_path / 'out' / 'summary.csv').read_text().splitlines()
    header, first = rows[0].split(','), dict(zip(rows[0].split(','), rows[1].split(',')))
    assert header[-5:] == ['rpm', 'mesh_frequency_hz', 'dte_min_um', 'dte_max_um',
                           'dte_rms_um']
    assert float(first['rpm']) == pytest.approx(0.5 * WN * 60 / (2 * math.pi * 12))
    assert float(first['dte_max_um']) == pytest.approx(float(first['dte_max']) * B * 1e6,
                                                       rel=1e-12)
    assert float(first['dte_max']) == pytest.approx(1.7, rel=1e-6)
    ds = load_dataset(tmp_path / 'out')
    assert ds.rpm.values == pytest.approx([0.5 * WN * 60 / (2 * math.pi * 12),
                                           1.5 * WN * 60 / (2 * math.pi * 12)])
    # The synthetic CONFIG has no teeth_p: no SI columns filled, no rpm coordinate.
    other = analyze_bag_file(write_tick_ramp(tmp_path / 's.mcap'), transient=15, record=10,
                             mode='plateaus')
    save_analysis(other, tmp_path / 'o2', plots=False)
    assert 'rpm' not in load_dataset(tmp_path / 'o2').coords
