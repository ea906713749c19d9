"""
``gear-dyn analyze`` on hostile bags: free-text notes, crafted records, damage, memory, fuzz.

Every bag is synthetic and of known content (a stepped sweep of known responses, written
with the package's BagWriter the way sim_node writes).  The rules under test: any
annotation is kept and never stops the read; a bag that cannot be analyzed gives one line
naming it and exit status 2, never a traceback; damaged regions (corrupt chunks, a cut
file, undecodable messages) are skipped, listed in result.json's ``damaged`` with their
time or byte ranges, and give status 'partial' and exit status 3; ``--no-plots`` holds for
ramps; memory stays bounded by one step's data; and a seeded fuzz of damaged bags never
raises anything but BagError and never calls a damaged result complete unless its
numbers are those of the intact bag.
"""

import json
import math
import os
from pathlib import Path
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from gear_dyn_ros.app import cli
from gear_dyn_ros.bags.writer import BagWriter, sample_stream_cdr
from gear_dyn_ros.core.errors import BagError

ROOT = Path(__file__).resolve().parents[1]
NS = '/gear_dyn_sim'
B, WN, SPM = 2.5e-4, 1000.0, 16
CONFIG = {'scales': {'half_backlash': B, 'omega_n': WN}, 'samples_per_mesh': SPM,
          'config': {'name': 'synthetic'}}
FMA = 'std_msgs/msg/Float64MultiArray'
STR = 'std_msgs/msg/String'


def step_signal(omega, n_periods, t0, spm=SPM, wn=WN):
    """Return the samples of one step: (t, lambda, rate, contact, period), a known response."""
    period = 2 * math.pi / (omega * wn)
    t = t0 + period / spm * np.arange(1, n_periods * spm + 1)
    x = (t - t0) * wn * omega
    lam = 1.5 + 0.2 * np.cos(x)
    rate = -0.2 * omega * np.sin(x)
    contact = np.where(lam - 1.0 > 0.0, 1.0, 0.0)
    return t, lam * B, rate * B * wn, contact, period


def marker(i, omega, t0, period, n_transient=20, n_record=10, **edit):
    """Return the step marker sweep_commander writes for step ``i`` (keys edited)."""
    m = {'type': 'step', 'sweep': 0, 'direction': 'up', 'index': i, 'omega': omega,
         'rpm': 0.0, 'torque': 0.0, 'transient': n_transient, 'record': n_record,
         't_start': t0, 't_record': t0 + n_transient * period,
         't_end': t0 + (n_transient + n_record) * period, 'study': {}}
    m.update(edit)
    return {k: v for k, v in m.items() if v is not None}


def write_bag(path, omegas=(0.5, 0.6, 0.7, 0.8), *, markers=True, notes=None, configs=None,
              marker_edits=None, types=None, chunk=40, chunk_size=16 * 1024, streams=None,
              raw_messages=None):
    """
    Write a stepped-sweep bag like sim_node's (20 + 10 mesh periods per step).

    ``notes``: {step index: [annotation text, ...]} written after that step's marker;
    ``configs``: [(log time ns, text)] model_config messages (default: CONFIG at 0);
    ``marker_edits``: {step index: {key: value or None (removed)}}; ``types``: {topic key:
    message type} to give a topic another type; ``raw_messages``: {step index: [(key,
    bytes)]} extra messages written raw at that step's start.
    """
    w = BagWriter(path, chunk_size=chunk_size)
    types = dict(types or {})
    streams = streams or ('dte', 'dte_rate', 'contact_state', 'mesh_force')
    for key in streams:
        w.add_topic(f'{NS}/{key}', types.get(key, FMA))
    for key in ('model_config', 'annotations'):
        w.add_topic(f'{NS}/{key}', types.get(key, STR), 'reliable')

    def put_text(key, text, t_ns):
        if types.get(key, STR) == STR:
            w.write(f'{NS}/{key}', {'data': text}, t_ns)
        else:
            w.write_raw(f'{NS}/{key}', sample_stream_cdr([t_ns * 1e-9], [1.0]), t_ns)

    for t_ns, text in (configs if configs is not None else [(0, json.dumps(CONFIG))]):
        put_text('model_config', text, t_ns)
    t0 = 0.0
    for i, omega in enumerate(omegas):
        t, lam, rate, contact, period = step_signal(omega, 30, t0)
        if markers:
            m = marker(i, omega, t0, period, **(marker_edits or {}).get(i, {}))
            put_text('annotations', json.dumps(m), int(t0 * 1e9))
        for text in (notes or {}).get(i, ()):
            put_text('annotations', text, int(t0 * 1e9) + 1)
        for key, data in (raw_messages or {}).get(i, ()):
            w.write_raw(f'{NS}/{key}', data, int(t0 * 1e9) + 2)
        values = {'dte': lam, 'dte_rate': rate, 'contact_state': contact,
                  'mesh_force': 1e3 * lam}
        for a in range(0, t.size, chunk):
            sl = slice(a, a + chunk)
            for key in streams:
                if key in types and types[key] != FMA:
                    w.write(f'{NS}/{key}', {'data': 'not samples'}, int(t[a] * 1e9))
                else:
                    w.write_raw(f'{NS}/{key}', sample_stream_cdr(t[sl], values[key][sl]),
                                int(t[a] * 1e9))
        t0 = t[-1]
    w.close()
    return Path(path)


def write_ramp(path, n_periods=400, repeat_times=False, config=CONFIG, per_message=64):
    """Write a bag of a speed ramp (W 0.5 -> 1.5), DTE only, of mesh orders 1 and 2."""
    w = BagWriter(path)
    w.add_topic(f'{NS}/dte', FMA)
    w.add_topic(f'{NS}/model_config', STR, 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps(config)}, 0)
    n = n_periods * SPM
    omega = np.linspace(0.5, 1.5, n)
    t = np.cumsum(2 * math.pi / (omega * WN * SPM))
    phase = 2 * math.pi * np.arange(1, n + 1) / SPM
    lam = (1.5 + 0.2 * np.cos(phase) + 0.05 * np.cos(2 * phase)) * B
    bad = []
    for a in range(0, n, per_message):
        ta = t[a:a + per_message].copy()
        if repeat_times and a == per_message * 20:
            ta[:] = ta[0]  # every sample of this message at one instant
            bad.append(ta[0])
        w.write_raw(f'{NS}/dte', sample_stream_cdr(ta, lam[a:a + per_message]),
                    int(ta[0] * 1e9))
    w.close()
    return Path(path), bad


def analyze(path, out, *extra):
    """Run ``gear-dyn analyze`` in this process; returns (exit status, result.json or None)."""
    rc = cli.main(['analyze', str(path), '--out', str(out), *extra])
    result = Path(out) / 'result.json'
    return rc, (json.loads(result.read_text()) if result.exists() else None)


def summary_omegas(out):
    """Return the W column of summary.csv."""
    lines = (Path(out) / 'summary.csv').read_text().splitlines()[1:]
    return [float(line.split(',')[1]) for line in lines]


def error_line(capsys):
    """Return stderr of the last command, checked to hold one error line and no traceback."""
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    errors = [line for line in err.splitlines() if line.startswith('gear-dyn: error:')]
    assert len(errors) == 1, err
    return errors[0]


# -- 8a: annotations are free text ------------------------------------------------------

def test_plain_text_annotations_are_kept_and_never_stop_the_read(tmp_path):
    notes = {1: ['operator: tapped the housing', '[1, 2]', '{"type": "remark"}'],
             2: ['', 'caf\xe9 \u2603 \n second line']}
    bag = write_bag(tmp_path / 'notes.mcap', notes=notes)
    rc, result = analyze(bag, tmp_path / 'out', '--no-plots')
    assert rc == 0
    assert summary_omegas(tmp_path / 'out') == [0.5, 0.6, 0.7, 0.8]
    assert result['status'] == 'complete' and result['damaged'] == []
    texts = [a.get('text') for a in result['annotations']]
    assert 'operator: tapped the housing' in texts and '' in texts
    assert 'caf\xe9 \u2603 \n second line' in texts
    assert {'time': pytest.approx(0.0, abs=1.0), 'data': [1, 2]} in [
        {k: a[k] for k in ('time', 'data')} for a in result['annotations'] if 'data' in a]


def test_read_sim_bag_keeps_every_annotation(tmp_path):
    from gear_dyn_ros.bags.segments import analyze_bag
    from gear_dyn_ros.bags.reader import read_sim_bag
    bag = read_sim_bag(write_bag(tmp_path / 'n.mcap', notes={0: ['not json']}))
    assert bag.damage == ''
    assert [a['index'] for a in bag.annotations if a.get('type') == 'step'] == [0, 1, 2, 3]
    assert (pytest.approx(0.0, abs=1e-6), 'not json') in bag.notes
    assert analyze_bag(bag).groups['']['up'].omega.size == 4


# -- 8b: crafted bags: one line, exit 2, no traceback -----------------------------------

def test_a_model_config_without_scales_is_named(tmp_path, capsys):
    cfg = {k: v for k, v in CONFIG.items() if k != 'scales'}
    bag = write_bag(tmp_path / 'noscales.mcap', configs=[(0, json.dumps(cfg))])
    rc, _ = analyze(bag, tmp_path / 'out')
    assert rc == 2
    line = error_line(capsys)
    assert str(bag) in line and 'scales' in line


@pytest.mark.parametrize('text, fragment', [
    ('{"scales": {"half_backlash": -1.0, "omega_n": 1000.0}}', 'half_backlash'),
    ('{"scales": {"half_backlash": 2.5e-4, "omega_n": "fast"}}', 'omega_n'),
    ('{"scales": {"half_backlash": 2.5e-4, "omega_n": 1000.0}, "samples_per_mesh": 0}',
     'samples_per_mesh'),
    ('[1, 2, 3]', 'not a JSON object'),
    ('this is not json', 'not JSON'),
])
def test_unusable_model_configurations_are_refused_with_the_reason(tmp_path, capsys, text,
                                                                   fragment):
    bag = write_bag(tmp_path / 'cfg.mcap', configs=[(0, text)])
    rc, _ = analyze(bag, tmp_path / 'out')
    assert rc == 2
    line = error_line(capsys)
    assert str(bag) in line and 'model configuration' in line and fragment in line


def test_malformed_step_markers_skip_their_step_only(tmp_path, capsys):
    edits = {0: {'t_start': None},                       # not needed: the step is kept
             1: {'t_record': None},                      # needed: skipped
             2: {'record': '10'},                        # wrong type: skipped
             3: {'direction': '../../escape'}}           # not a direction: skipped
    bag = write_bag(tmp_path / 'm.mcap', (0.5, 0.6, 0.7, 0.8, 0.9), marker_edits=edits)
    rc, result = analyze(bag, tmp_path / 'out', '--no-plots')
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    assert rc == 3 and result['status'] == 'partial'
    assert summary_omegas(tmp_path / 'out') == [0.5, 0.9]
    assert "'t_record'" in err and "'record'" in err and "'direction'" in err
    assert not (tmp_path / 'escape').exists()


def test_a_ramp_with_repeated_sample_times_is_partial_not_a_plot_error(tmp_path, capsys):
    bag, bad = write_ramp(tmp_path / 'dup.mcap', repeat_times=True)
    rc, result = analyze(bag, tmp_path / 'out')
    assert 'Traceback' not in capsys.readouterr().err
    assert rc == 3 and result['status'] == 'partial'
    assert (tmp_path / 'out' / 'order_map.png').exists()
    assert (tmp_path / 'out' / 'ramp_bifurcation.png').exists()
    [damage] = result['damaged']
    assert damage['t_start'] == pytest.approx(bad[0], abs=1e-9)
    assert 'not increasing' in damage['reason']


@pytest.mark.parametrize('n_samples', [0, 1, 10])
def test_too_few_samples_are_refused_in_one_line(tmp_path, capsys, n_samples):
    w = BagWriter(tmp_path / 'few.mcap')
    w.add_topic(f'{NS}/dte', FMA)
    w.add_topic(f'{NS}/dte_rate', FMA)
    w.add_topic(f'{NS}/model_config', STR, 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps(CONFIG)}, 0)
    t = 1e-4 * np.arange(1, n_samples + 1)
    w.write_raw(f'{NS}/dte', sample_stream_cdr(t, np.ones(n_samples) * B), 1)
    w.close()
    rc, _ = analyze(tmp_path / 'few.mcap', tmp_path / 'out')
    assert rc == 2
    line = error_line(capsys)
    assert 'few.mcap' in line and ('no samples' in line or 'too short' in line)


def test_a_sweep_whose_steps_all_lack_samples_is_refused(tmp_path, capsys):
    edits = {i: {'t_record': 100.0 + i, 't_end': 100.5 + i} for i in range(4)}
    rc, _ = analyze(write_bag(tmp_path / 'late.mcap', marker_edits=edits), tmp_path / 'out')
    assert rc == 2
    line = error_line(capsys)
    assert 'late.mcap' in line and 'no step' in line


def test_a_stream_topic_of_another_type_is_named(tmp_path, capsys):
    bag = write_bag(tmp_path / 'type.mcap', types={'dte': STR})
    rc, _ = analyze(bag, tmp_path / 'out')
    assert rc == 2
    line = error_line(capsys)
    assert 'no DTE stream' in line and 'std_msgs/msg/String' in line


# -- 8c: damaged regions are skipped, listed, and make the result partial ----------------

def chunk_offsets(path):
    """Return (offset, length, start_ns, end_ns) of every chunk record of an MCAP file."""
    raw = Path(path).read_bytes()
    pos, out = 8, []
    while pos + 9 <= len(raw):
        op, length = struct.unpack_from('<BQ', raw, pos)
        if op == 0x06:
            start, end = struct.unpack_from('<QQ', raw, pos + 9)
            out.append((pos, length, start, end))
        if op == 0x0F:
            break
        pos += 9 + length
    return out


def third_step_chunk(chunks):
    """Return the chunk 22 of 30 mesh periods into the third step (its recorded window)."""
    length_of = [step_signal(w, 30, 0.0)[4] * 30 for w in (0.5, 0.6, 0.7)]
    when = sum(length_of[:2]) + 22 / 30 * length_of[2]
    chunk = next(c for c in chunks if c[2] * 1e-9 <= when <= c[3] * 1e-9)
    assert chunk[3] * 1e-9 < sum(length_of)  # the next step's marker is not in it
    return chunk


def test_a_corrupt_chunk_is_skipped_and_the_rest_analyzed(tmp_path, capsys):
    bag = write_bag(tmp_path / 'c.mcap', (0.5, 0.6, 0.7, 0.8, 0.9, 1.0), chunk_size=8 * 1024)
    raw = bytearray(bag.read_bytes())
    # A chunk in the recorded window of the third step: flip bytes inside its records.
    offset, length, start, end = third_step_chunk(chunk_offsets(bag))
    raw[offset + 9 + 60:offset + 9 + 68] = b'\xa5' * 8
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(raw))
    rc, result = analyze(bad, tmp_path / 'out', '--no-plots')
    assert 'Traceback' not in capsys.readouterr().err
    assert rc == 3 and result['status'] == 'partial'
    # The damaged step is skipped; every step after the damage is still analyzed.
    assert summary_omegas(tmp_path / 'out') == [0.5, 0.6, 0.8, 0.9, 1.0]
    [damage] = result['damaged']
    assert damage['byte_start'] == offset and damage['byte_end'] == offset + 9 + length
    assert damage['t_start'] == pytest.approx(start * 1e-9)
    assert damage['t_end'] == pytest.approx(end * 1e-9)
    assert 'CRC' in damage['reason']


def test_a_corrupt_record_header_is_resynchronized(tmp_path):
    bag = write_bag(tmp_path / 'h.mcap', (0.5, 0.6, 0.7, 0.8, 0.9, 1.0), chunk_size=8 * 1024)
    chunks = chunk_offsets(bag)
    raw = bytearray(bag.read_bytes())
    chunk = third_step_chunk(chunks)
    offset = chunk[0]
    raw[offset:offset + 9] = b'\x42' * 9  # the chunk's opcode and length are garbage
    (tmp_path / 'bad.mcap').write_bytes(bytes(raw))
    rc, result = analyze(tmp_path / 'bad.mcap', tmp_path / 'out', '--no-plots')
    assert rc == 3
    assert summary_omegas(tmp_path / 'out') == [0.5, 0.6, 0.8, 0.9, 1.0]
    [damage] = result['damaged']
    assert damage['byte_start'] == offset
    assert damage['byte_end'] == chunks[chunks.index(chunk) + 1][0]
    # Its own times are lost with its header: those of the messages around it.
    assert damage['t_start'] <= chunk[2] * 1e-9 and damage['t_end'] >= chunk[3] * 1e-9


def test_a_cut_file_lists_what_is_missing(tmp_path):
    bag = write_bag(tmp_path / 't.mcap')
    raw = bag.read_bytes()
    cut = int(len(raw) * 0.7)
    (tmp_path / 'cut.mcap').write_bytes(raw[:cut])
    rc, result = analyze(tmp_path / 'cut.mcap', tmp_path / 'out', '--no-plots')
    assert rc == 3 and result['status'] == 'partial'
    assert 1 <= len(summary_omegas(tmp_path / 'out')) < 4
    damage = result['damaged'][-1]
    assert damage['byte_end'] == cut and damage['byte_start'] <= cut
    assert damage['t_start'] > 0.0
    assert any('recorded samples' in w for w in result['warnings'])


def test_an_undecodable_message_is_skipped_with_its_time(tmp_path):
    bad = b'\x00\x01\x00\x00' + struct.pack('<I', 7)  # claims 7 dims, holds none
    bag = write_bag(tmp_path / 'u.mcap', raw_messages={2: [('dte', bad)]})
    rc, result = analyze(bag, tmp_path / 'out', '--no-plots')
    assert rc == 3
    assert summary_omegas(tmp_path / 'out') == [0.5, 0.6, 0.7, 0.8]
    [damage] = result['damaged']
    assert damage['topic'] == f'{NS}/dte' and damage['t_start'] == damage['t_end'] > 0


def test_result_json_comes_last_and_a_stale_one_is_replaced_first(tmp_path, monkeypatch):
    from gear_dyn_ros.analysis import results
    out = tmp_path / 'out'
    bag = write_bag(tmp_path / 'b.mcap')
    assert analyze(bag, out)[0] == 0
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert stamps['result.json'] == max(stamps.values())

    def broken(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(results, 'save_result', broken)
    assert cli.main(['analyze', str(bag), '--out', str(out)]) == 130
    assert json.loads((out / 'result.json').read_text())['status'] == 'writing'


# -- 8d: --no-plots ---------------------------------------------------------------------

def test_no_plots_holds_for_ramps(tmp_path):
    bag, _ = write_ramp(tmp_path / 'ramp.mcap')
    rc, result = analyze(bag, tmp_path / 'out', '--no-plots')
    assert rc == 0 and result['status'] == 'complete'
    assert not list((tmp_path / 'out').glob('*.png'))
    assert (tmp_path / 'out' / 'ramp_poincare.csv').exists()
    rc, _ = analyze(bag, tmp_path / 'out2')
    assert {p.name for p in (tmp_path / 'out2').glob('*.png')} == {
        'ramp_bifurcation.png', 'order_map.png'}


# -- 8e: memory bounded by one step -----------------------------------------------------

def write_big_sweep(path, seconds, rate=96_000, tick=0.01, steps_per_s=2.5):
    """
    Write a stepped-sweep bag at sim_node's real rate: one message per stream per tick.

    W steps around 1 (3 kHz mesh at omega_n = 2 pi 3000, 32 samples per mesh period), 1000
    + 200 mesh periods per step as sweep_commander would.  Returns (bytes, steps).
    """
    spm, wn = 32, 2 * math.pi * 3000.0
    cfg = {'scales': {'half_backlash': B, 'omega_n': wn}, 'samples_per_mesh': spm,
           'config': {'name': 'big'}}
    w = BagWriter(path)
    for key in ('dte', 'dte_rate', 'contact_state', 'mesh_force'):
        w.add_topic(f'{NS}/{key}', FMA)
    for key in ('model_config', 'annotations'):
        w.add_topic(f'{NS}/{key}', STR, 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps(cfg)}, 0)
    t_end = seconds
    steps = []
    t0, i = 0.0, 0
    while True:
        omega = 1.0 + 0.05 * math.sin(0.7 * i)
        period = 2 * math.pi / (omega * wn)
        if t0 + 1200 * period > t_end:
            break
        steps.append((i, omega, t0, period))
        w.write(f'{NS}/annotations', {'data': json.dumps(
            marker(i, omega, t0, period, 1000, 200))}, int(t0 * 1e9))
        n = 1200 * spm
        k = np.arange(1, n + 1)
        t = t0 + period / spm * k
        x = 2 * math.pi * k / spm
        lam = (1.5 + 0.2 * np.cos(x)) * B
        values = {'dte': lam, 'dte_rate': -0.2 * omega * wn * B * np.sin(x),
                  'contact_state': np.ones(n), 'mesh_force': 1e3 * lam}
        per = int(rate * tick)
        for a in range(0, n, per):
            for key, v in values.items():
                w.write_raw(f'{NS}/{key}', sample_stream_cdr(t[a:a + per], v[a:a + per]),
                            int(t[a] * 1e9))
        t0 = t[-1]
        i += 1
    w.close()
    return Path(path).stat().st_size, steps


PEAK = ('import resource, sys; from gear_dyn_ros.app import cli; rc = cli.main(sys.argv[1:]); '
        'print("PEAK", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(rc)')


def peak_rss_mb(*args):
    """Run ``gear-dyn ARGS`` in a fresh interpreter; returns (exit status, peak RSS MB)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, '-c', PEAK, *map(str, args)], capture_output=True,
                       text=True, env=env, timeout=300)
    peak = [line for line in r.stdout.splitlines() if line.startswith('PEAK')]
    assert peak, r.stdout + r.stderr
    return r.returncode, int(peak[0].split()[1]) / 1024


@pytest.mark.slow
def test_memory_stays_bounded_by_one_step(tmp_path):
    small, _ = write_big_sweep(tmp_path / 'small.mcap', 1.0)
    size, steps = write_big_sweep(tmp_path / 'big.mcap', 40.0)
    decoded_mb = size / 4 / 16 * 32 / 1e6  # t + dte, rate, contact per sample, float64
    assert size > 200e6 and len(steps) > 90
    rc, base = peak_rss_mb('analyze', tmp_path / 'small.mcap', '--out', tmp_path / 'o1',
                           '--no-plots')
    assert rc == 0
    rc, peak = peak_rss_mb('analyze', tmp_path / 'big.mcap', '--out', tmp_path / 'o2',
                           '--no-plots')
    assert rc == 0
    assert len(summary_omegas(tmp_path / 'o2')) == len(steps)
    print(f'\nbag {size / 1e6:.0f} MB ({decoded_mb:.0f} MB decoded): peak RSS {peak:.0f} MB, '
          f'{base:.0f} MB for a 1 s bag')
    assert peak - base < 0.1 * decoded_mb


# -- 8f: seeded fuzz ----------------------------------------------------------------------

def _numbers(analysis):
    """Return the analysis' numbers, to compare with the intact bag's."""
    out = {}
    for label, group in analysis.groups.items():
        for d, r in group.items():
            out[(label, d)] = (r.omega.tolist(), np.nan_to_num(r.poincare, nan=1e300).tolist(),
                               {c: np.nan_to_num(v, nan=1e300).tolist()
                                for c, v in r.stats.items()})
    return out


def _variants(base, tmp_path, rng):
    """Yield (name, path, intact) bags derived from ``base`` by seeded damage."""
    raw = base.read_bytes()
    data_end = raw.rfind(b'\x0f\x04\x00\x00\x00\x00\x00\x00\x00')
    k = 0

    def put(name, data):
        nonlocal k
        k += 1
        p = tmp_path / f'v{k:04d}.mcap'
        p.write_bytes(data)
        return name, p

    while True:
        kind = rng.integers(6)
        if kind == 0:
            cut = int(rng.integers(0, len(raw)))
            yield (*put(f'cut at {cut}', raw[:cut]), False)
        elif kind == 1:
            b = bytearray(raw)
            where = rng.integers(0, len(raw), size=int(rng.integers(1, 9)))
            for i in where:
                b[i] ^= int(rng.integers(1, 256))
            yield (*put(f'flips at {sorted(where.tolist())}', bytes(b)), False)
        elif kind == 2:
            b = bytearray(raw)
            a = int(rng.integers(0, len(raw)))
            n = int(rng.integers(1, 4096))
            b[a:a + n] = rng.integers(0, 256, size=len(b[a:a + n]), dtype=np.uint8).tobytes()
            yield (*put(f'garbage at {a}+{n}', bytes(b)), False)
        elif kind == 3:
            a = int(rng.integers(8, data_end))
            n = int(rng.integers(1, 20000))
            yield (*put(f'hole at {a}+{n}', raw[:a] + raw[a + n:]), False)
        elif kind == 4:
            key = ['dte', 'dte_rate', 'contact_state', 'model_config', 'annotations'][
                int(rng.integers(5))]
            typ = FMA if key in ('model_config', 'annotations') else STR
            k += 1
            p = write_bag(tmp_path / f'v{k:04d}.mcap', types={key: typ})
            yield f'{key} typed {typ}', p, False
        else:
            choice = int(rng.integers(3))
            k += 1
            text = json.dumps(CONFIG)
            configs = [[(0, text), (0, text)], [], [(0, text), (10**9 // 5, '{"x": 1}')]][choice]
            p = write_bag(tmp_path / f'v{k:04d}.mcap', configs=configs)
            yield f'model_config variant {choice}', p, choice == 0


def test_seeded_fuzz_of_damaged_bags(tmp_path):
    from gear_dyn_ros.bags.segments import analyze_bag_file
    base = write_bag(tmp_path / 'base.mcap', (0.5, 0.6, 0.7, 0.8), chunk_size=4 * 1024)
    reference = _numbers(analyze_bag_file(base))
    rng = np.random.default_rng(20240611)
    deadline = time.monotonic() + 15.0
    tried = {'complete': 0, 'partial': 0, 'refused': 0}
    cli_runs = 0
    for n, (name, path, intact) in enumerate(_variants(base, tmp_path, rng)):
        if n >= 300 or time.monotonic() > deadline:
            break
        try:
            analysis = analyze_bag_file(path)
        except BagError as exc:
            assert str(path) in str(exc), (name, exc)
            assert not intact, (name, exc)
            tried['refused'] += 1
        else:
            assert analysis.status in ('complete', 'partial'), name
            tried[analysis.status] += 1
            if analysis.status == 'complete':
                # Undetectable damage (a header field, an index) must be harmless.
                assert _numbers(analysis) == reference, name
            else:
                assert analysis.problems or analysis.damaged, name
                assert not intact, name
        if n % 10 == 0:
            out = tmp_path / f'out{n}'
            rc = cli.main(['analyze', str(path), '--out', str(out), '--no-plots'])
            cli_runs += 1
            assert rc in (0, 2, 3), name
            if rc != 2:
                status = json.loads((out / 'result.json').read_text())['status']
                assert status == ('complete' if rc == 0 else 'partial'), name
        path.unlink()
    total = sum(tried.values())
    print(f'\nfuzz: {total} bags ({tried}), {cli_runs} through the CLI')
    assert total >= 100 and tried['partial'] > 0 and tried['refused'] > 0


# -- streaming: the same numbers whatever the block boundaries --------------------------

def _ramp_numbers(analysis):
    r = analysis.ramp
    return [r[k].tolist() for k in ('time', 'omega', 'dte')] + [
        r.map_omega.tolist(), r.amplitude.tolist()]


@pytest.mark.parametrize('kind', ['markers', 'plateaus', 'ramp'])
def test_streaming_gives_the_numbers_of_the_whole_bag_in_memory(tmp_path, monkeypatch, kind):
    from gear_dyn_ros.bags import reader as bag_reader
    from gear_dyn_ros.bags.segments import analyze_bag, analyze_bag_file
    if kind == 'ramp':
        path, _ = write_ramp(tmp_path / 'b.mcap')
    else:
        path = write_bag(tmp_path / 'b.mcap', (0.5, 0.9, 0.7), markers=kind == 'markers')
    numbers = _ramp_numbers if kind == 'ramp' else _numbers
    whole = analyze_bag(bag_reader.read_sim_bag(path), transient=15, record=10)
    assert whole.source == kind and whole.status == 'complete'
    results = []
    for batch in (1 << 14, 7, 1):
        monkeypatch.setattr(bag_reader, 'BATCH', batch)
        streamed = analyze_bag_file(path, transient=15, record=10)
        assert streamed.source == kind and streamed.status == 'complete'
        results.append(numbers(streamed))
    assert all(r == numbers(whole) for r in results)
    if kind == 'plateaus':
        assert np.allclose(whole.groups['']['up'].omega, [0.5, 0.9], rtol=1e-9)
        assert list(whole.groups['']['down'].omega) == pytest.approx([0.7], rel=1e-9)


def test_a_long_ramp_keeps_a_bounded_order_map_and_spills_its_points(tmp_path, monkeypatch):
    from gear_dyn_ros.bags import segments
    path, _ = write_ramp(tmp_path / 'ramp.mcap')
    full = segments.analyze_bag_file(path).ramp
    monkeypatch.setattr(segments, 'MAX_COLUMNS', 8)
    monkeypatch.setattr(segments, 'SPILL', 10)
    small = segments.analyze_bag_file(path).ramp
    assert small.points.file is not None and full.points.file is None
    for key in ('time', 'omega', 'dte'):
        assert np.array_equal(small[key], full[key])
    assert full.amplitude.shape[0] == 24 and full.windows_per_column == 1
    assert small.amplitude.shape[0] <= 8 and small.windows_per_column == 4
    # Columns are averages of neighbouring windows: the spectrum's lines stay where they are.
    spectrum = small.amplitude.mean(axis=0)
    orders = small.orders
    assert spectrum[orders == 1.0][0] == pytest.approx(0.2, rel=1e-4)
    assert spectrum[orders == 2.0][0] == pytest.approx(0.05, rel=1e-4)
    assert np.all(np.diff(small.map_omega) > 0)
    rc, result = analyze(path, tmp_path / 'out', '--no-plots')
    lines = (tmp_path / 'out' / 'ramp_poincare.csv').read_text().splitlines()
    assert rc == 0 and len(lines) == 1 + full.n_points


def write_late_bag(path, marker_after=1, config_after=None):
    """Write a 3-step bag whose step ``marker_after`` marker comes last, after all samples."""
    w = BagWriter(path, chunk_size=16 * 1024)
    for key in ('dte', 'dte_rate', 'contact_state'):
        w.add_topic(f'{NS}/{key}', FMA)
    for key in ('model_config', 'annotations'):
        w.add_topic(f'{NS}/{key}', STR, 'reliable')
    if config_after is None:
        w.write(f'{NS}/model_config', {'data': json.dumps(CONFIG)}, 0)
    t0, late = 0.0, None
    for i, omega in enumerate((0.5, 0.6, 0.7)):
        t, lam, rate, contact, period = step_signal(omega, 30, t0)
        note = {'data': json.dumps(marker(i, omega, t0, period))}
        if i != marker_after:
            w.write(f'{NS}/annotations', note, int(t0 * 1e9))
        else:
            late = note
        for a in range(0, t.size, 40):
            for key, v in (('dte', lam), ('dte_rate', rate), ('contact_state', contact)):
                w.write_raw(f'{NS}/{key}', sample_stream_cdr(t[a:a + 40], v[a:a + 40]),
                            int(t[a] * 1e9))
        if i == config_after:
            w.write(f'{NS}/model_config', {'data': json.dumps(CONFIG)}, int(t[-1] * 1e9) + 2)
        t0 = t[-1]
    if late is not None:
        w.write(f'{NS}/annotations', late, int(t0 * 1e9) + 1)
    w.close()
    return Path(path)


def test_a_marker_after_its_samples_uses_the_recent_ones(tmp_path, monkeypatch):
    from gear_dyn_ros.bags import segments
    path = write_late_bag(tmp_path / 'late.mcap')
    analysis = segments.analyze_bag_file(path)
    assert analysis.status == 'complete'
    assert list(analysis.groups['']['up'].omega) == [0.5, 0.6, 0.7]
    # History is kept in whole blocks of samples: with fewer samples than a step, only
    # the last step's are there when the marker comes.
    monkeypatch.setattr(segments, 'HISTORY', 50)
    analysis = segments.analyze_bag_file(path)
    assert analysis.status == 'partial'
    assert list(analysis.groups['']['up'].omega) == [0.5, 0.7]
    assert any('step 1 of sweep 0' in p and 'has 0 of 160 recorded samples (its marker '
               'came after the samples it needed)' in p for p in analysis.problems)


def test_samples_before_the_model_configuration_wait_for_it(tmp_path, monkeypatch):
    from gear_dyn_ros.bags import segments
    path = write_late_bag(tmp_path / 'cfg.mcap', marker_after=None, config_after=1)
    analysis = segments.analyze_bag_file(path)
    assert analysis.status == 'complete'
    assert list(analysis.groups['']['up'].omega) == [0.5, 0.6, 0.7]
    monkeypatch.setattr(segments, 'PENDING', 100)
    analysis = segments.analyze_bag_file(path)
    assert analysis.status == 'partial'
    assert list(analysis.groups['']['up'].omega) == [0.7]
    assert any('before the first model configuration' in p for p in analysis.problems)


def test_study_labels_and_at_write_folders_and_an_index_last(tmp_path):
    edits = {i: {'study': {'backlash': 1e-4 * (1 + i // 2)}} for i in range(4)}
    bag = write_bag(tmp_path / 's.mcap', (0.5, 0.6, 0.5, 0.6), marker_edits=edits)
    out = tmp_path / 'out'
    rc, index = analyze(bag, out, '--at', '0.6')
    assert rc == 0
    assert index['format'] == 'gear_dyn_ros.bag_analysis/1' and index['status'] == 'complete'
    assert [(r['grid_point'], r['status']) for r in index['results']] == [
        ('backlash=0.0001', 'complete'), ('backlash=0.0002', 'complete')]
    for label in ('backlash=0.0001', 'backlash=0.0002'):
        sub = json.loads((out / label / 'result.json').read_text())
        assert sub['status'] == 'complete' and sub['grid_point'] == label
        assert summary_omegas(out / label) == [0.5, 0.6]
        assert (out / label / 'bifurcation.png').exists()
        assert (out / f'at_up_W0.6000_{label}' / 'phase_portrait.png').exists()
    stamps = [p.stat().st_mtime_ns for p in out.rglob('*') if p.is_file()]
    assert (out / 'result.json').stat().st_mtime_ns == max(stamps)
    rc, _ = analyze(bag, tmp_path / 'np', '--at', '0.6', '--no-plots')
    at = tmp_path / 'np' / 'at_up_W0.6000_backlash=0.0001'
    assert rc == 0 and (at / 'time_history.csv').exists() and not list(at.glob('*.png'))
    assert json.loads((at / 'simulation.json').read_text())['status'] == 'complete'


def test_analyze_shows_a_progress_bar_over_the_bag_bytes_only_when_asked(tmp_path, capsys):
    from gear_dyn_ros.bags.segments import analyze_bag_file
    size, steps = write_big_sweep(tmp_path / 'b.mcap', 1.0)
    assert size > 3 * 2 ** 20, size
    quiet = analyze_bag_file(tmp_path / 'b.mcap')
    assert capsys.readouterr().err == ''
    shown = analyze_bag_file(tmp_path / 'b.mcap', progress=True)
    err = capsys.readouterr().err
    mib = size // 2 ** 20
    assert 'analyze' in err and f'{mib}/{mib}' in err and 'MiB' in err, err
    assert '100%' in err and '<' in err, err  # tqdm's elapsed<remaining (ETA)
    assert shown.samples == quiet.samples > 0 and shown.markers == quiet.markers == len(steps)
    assert shown.status == quiet.status == 'complete'
