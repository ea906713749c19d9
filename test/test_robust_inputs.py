"""Hostile inputs and environments: input limits, one-line errors, partial results, fuzzing."""

import copy
import csv
import json
import math
import os
from pathlib import Path
import resource
import signal
import subprocess
import sys
from types import SimpleNamespace

from hypothesis import event, given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
import yaml

from gear_dyn_ros.analysis import builder as builder_mod
from gear_dyn_ros.analysis import results as res
from gear_dyn_ros.analysis import sweep as sweep_mod
from gear_dyn_ros.analysis.sweep import run_sweep, STAT_COLUMNS, SweepResult
from gear_dyn_ros.app import cli
from gear_dyn_ros.core.config import (apply_overrides, load_config, load_yaml, MAX_BYTES,
                                      MAX_DEPTH, MAX_NODES, parse_override, validate_config)
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.model import Dimensionless

ROOT = Path(__file__).resolve().parents[1]
BASE = 'model: dimensionless\ndamping_ratio: 0.05\nload: 0.1\n'
SOFT = Dimensionless(damping_ratio=0.05, load=0.1, stiffness_cos=(-0.2, -0.1, -0.05),
                     te_cos=(0.01, 0.004, 0.002))
QUICK = {'transient': 20, 'record': 10}
#: Billion laughs: 8 ** 9 (134 million) strings from 9 lines, were aliases expanded.
LAUGHS = (BASE + 'notes:\n  a: &a [' + ', '.join(['"lol"'] * 8) + ']\n'
          + ''.join(f'  {n}: &{n} [{", ".join([f"*{p}"] * 8)}]\n'
                    for p, n in zip('abcdefgh', 'bcdefghi')))


def _error(fn, *args):
    """Call ``fn``; return the ConfigError message, checked to be one line."""
    with pytest.raises(ConfigError) as err:
        fn(*args)
    msg = str(err.value)
    assert '\n' not in msg and msg.strip() == msg, msg
    return msg


def _file(tmp_path, content, name='pair.yaml'):
    path = tmp_path / name
    if isinstance(content, str):
        content = content.encode()
    path.write_bytes(content)
    return path


def _one_line_exit(r, code=2):
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    assert 'Traceback' not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


# -- 9a: size, depth, node count, aliases ------------------------------------------------
def test_billion_laughs_stops_at_the_first_alias(tmp_path):
    path = _file(tmp_path, LAUGHS)
    msg = _error(load_config, path)
    assert msg.startswith(f'{path}:6:') and 'alias *a refused (aliases are not allowed)' in msg
    # The same alias through a --set value, and a merge key that needs an alias.
    assert 'alias *a refused' in _error(parse_override, 'notes=[&a [1, 2], *a, *a]')
    assert 'alias *base refused' in _error(
        load_yaml, 'base: &base {a: 1}\nother:\n  <<: *base\n  b: 2\n')
    # An anchor that is never used is harmless.
    assert load_yaml('a: &x 1\nb: 2\n') == {'a': 1, 'b': 2}


def test_nesting_deeper_than_the_limit_is_refused(tmp_path):
    ok = BASE + 'notes: ' + '[' * (MAX_DEPTH - 1) + ']' * (MAX_DEPTH - 1) + '\n'
    assert load_config(_file(tmp_path, ok))['notes'] == load_yaml(ok)['notes']
    deeper = BASE + 'notes: ' + '[' * MAX_DEPTH + ']' * MAX_DEPTH + '\n'
    msg = _error(load_config, _file(tmp_path, deeper))
    assert f'nested deeper than {MAX_DEPTH} levels' in msg and ':4:' in msg
    bomb = BASE + 'notes: ' + '[' * 200000 + ']' * 200000 + '\n'
    assert 'nested deeper' in _error(load_config, _file(tmp_path, bomb))
    assert 'nested deeper' in _error(parse_override, 'notes=' + '{a: ' * 40 + '1' + '}' * 40)
    # Data built in Python (overrides given as pairs) meets the same limit.
    deep = [1]
    for _ in range(MAX_DEPTH + 2):
        deep = [deep]
    assert 'notes' in _error(validate_config, dict(load_yaml(BASE), notes=deep))


def test_file_size_and_value_count_limits(tmp_path):
    pad = MAX_BYTES - len(BASE) - len('notes: ""\n')
    assert len(load_config(_file(tmp_path, BASE + f'notes: "{"x" * pad}"\n'))['notes']) == pad
    msg = _error(load_config, _file(tmp_path, BASE + f'notes: "{"x" * (pad + 1)}"\n'))
    assert msg == f'{tmp_path / "pair.yaml"}: larger than {MAX_BYTES} bytes (allowed: at ' \
                  f'most {MAX_BYTES} bytes of YAML)'
    assert f'larger than {MAX_BYTES} bytes' in _error(parse_override,
                                                      'notes=' + 'x' * (MAX_BYTES + 1))
    many = BASE + 'notes: [' + '1,' * MAX_NODES + ']\n'
    assert f'more than {MAX_NODES} values' in _error(load_config, _file(tmp_path, many))


# -- 9b: encodings, syntax, numbers -------------------------------------------------------
def test_decoding_and_syntax_errors_are_one_line_with_line_and_column(tmp_path):
    latin1 = _file(tmp_path, BASE.encode() + b'name: caf\xe9\n')
    assert _error(load_config, latin1).startswith(
        f'{latin1}:4:10: not UTF-8 text (byte 0xe9: invalid continuation byte)')
    syntax = _file(tmp_path, 'model: dimensionless\nload: [0.1\ndamping_ratio: 0.05\n')
    msg = _error(load_config, syntax)
    assert msg.startswith(f'{syntax}:3:') and 'not valid YAML' in msg
    control = _file(tmp_path, BASE + 'name: "a\x07b"\n')
    assert _error(load_config, control).startswith(f'{control}:4:')
    msg = _error(load_config, _file(tmp_path, BASE + 'load: 0.2\n'))
    assert msg.endswith(":4:1: not valid YAML: duplicate key 'load' (first at 3:1)")
    # UTF-16 with a byte-order mark is YAML too.
    utf16 = _file(tmp_path, (BASE + 'name: café\n').encode('utf-16'))
    assert load_config(utf16)['name'] == 'café'


@pytest.mark.parametrize('value, fragment', [
    ('1' * 5000, 'out of range'),
    ('-' + '9' * 400, 'out of range'),
    ('0x' + 'f' * 300, 'out of range'),
    ('1e999', "number '1e999' out of range"),
    ('[1, 1e400]', 'out of range'),
    ('.inf', 'load: invalid value inf'),
    ('!!binary aGVsbG8=', "load: invalid value b'hello'"),
])
def test_numbers_out_of_float_range_are_refused(value, fragment):
    msg = _error(load_config, ROOT / 'config' / 'literature_example.yaml', [f'load={value}'])
    assert fragment in msg and len(msg) < 400


def test_plain_data_only_in_free_keys_and_timestamps_stay_text(tmp_path):
    cfg = load_config(_file(tmp_path, BASE + 'notes: {measured: 2024-05-01, n: 3}\n'))
    assert cfg['notes'] == {'measured': '2024-05-01', 'n': 3}
    assert 'type bytes' in _error(load_config, _file(tmp_path, BASE + 'notes: !!binary aGk=\n'))
    assert 'type set' in _error(load_config, _file(tmp_path, BASE + 'notes: !!set {a}\n'))
    assert 'notes.x: invalid value nan' in _error(load_config,
                                                  _file(tmp_path, BASE + 'notes: {x: .nan}\n'))
    msg = _error(load_config, _file(tmp_path, BASE + '"bad\\nkey": 1\n'))
    assert msg.startswith("'bad\\nkey': unknown key")


# -- 9c: write errors ---------------------------------------------------------------------
def test_atomic_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / 'table.csv'
    target.write_text('old\n')

    def fail(fh):
        fh.write('new, half written')
        raise OSError(28, 'No space left on device')
    with pytest.raises(res.OutputError) as err:
        with res.atomic_file(target) as fh:
            fail(fh)
    assert str(err.value) == f'{target}: cannot write (No space left on device)'
    assert target.read_text() == 'old\n' and os.listdir(tmp_path) == ['table.csv']
    files = {}
    assert res.write_file(target, fail, files=files) is False
    assert files == {'table.csv': {'status': 'failed', 'error': 'No space left on device',
                                   'errno': 28}}
    assert os.listdir(tmp_path) == []    # the stale file of an earlier run is gone too
    assert res.write_file(target, lambda fh: fh.write('a,b\n'), files=files)
    assert files['table.csv'] == {'status': 'written', 'bytes': 4}


def _cli_env():
    env = dict(os.environ)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    return env


def _limited(limit):
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_write_error_names_the_file_and_result_json_says_what_was_written(run_cli, tmp_path):
    args = ['sweep', ROOT / 'config' / 'literature_example.yaml', '--omega', '0.9', '1.2',
            '0.1', '--direction', 'up', '--transient', '20', '--record', '100', '--no-plots']
    warm = run_cli(*args, '--out', tmp_path / 'warm')    # kernels cached before the limit
    assert warm.returncode == 0, warm.stderr
    assert (tmp_path / 'warm' / 'poincare.csv').stat().st_size > 16000
    out = tmp_path / 'full'
    r = subprocess.run([sys.executable, '-m', 'gear_dyn_ros.app.cli', *map(str, args), '--out',
                        str(out)], capture_output=True, text=True, env=_cli_env(), cwd=ROOT,
                       timeout=600, preexec_fn=_limited(12000))
    line = _one_line_exit(r, 2)
    assert line == (f'gear-dyn: error: {out / "poincare.csv"}: cannot write (File too '
                    'large); result.json lists what was written (status partial)')
    meta = json.loads((out / 'result.json').read_text())
    assert meta['status'] == 'partial'
    assert meta['files']['poincare.csv'] == {'status': 'failed', 'error': 'File too large',
                                             'errno': 27}
    assert {k for k, v in meta['files'].items() if v['status'] == 'written'} == {
        'result.npz', 'summary.csv', 'events.csv', 'jumps.csv'}
    assert not (out / 'poincare.csv').exists()
    assert sorted(p.name for p in out.iterdir()) == ['events.csv', 'jumps.csv', 'result.json',
                                                     'result.npz', 'summary.csv']
    assert (out / 'summary.csv').read_text() == (tmp_path / 'warm' / 'summary.csv').read_text()
    assert (out / 'poincare.csv').exists() is False
    # plot refuses the arrays of a result whose npz was not written.
    meta['files']['result.npz'] = {'status': 'failed', 'error': 'File too large'}
    (out / 'result.json').write_text(json.dumps(meta))
    assert 'result.npz: was not written (File too large)' in _one_line_exit(
        run_cli('plot', out))


def test_an_output_folder_that_cannot_be_made_is_named(run_cli, tmp_path):
    line = _one_line_exit(run_cli('sweep', ROOT / 'config' / 'literature_example.yaml',
                                  '--out', '/dev/full/sweep', '--omega', '1', '1', '1'))
    assert line == 'gear-dyn: error: /dev/full/sweep: Not a directory'


# -- 9d: non-finite results ---------------------------------------------------------------
def test_non_finite_statistic_stops_the_sweep_and_keeps_the_points_before(
        monkeypatch, tmp_path):
    real = builder_mod.frequency_row

    def overflowing(dte, rate, contact, omega, *rest):
        row, points = real(dte, rate, contact, omega, *rest)
        if omega == 1.1:
            row['dte_rms'] = math.inf
        return row, points
    monkeypatch.setattr(builder_mod, 'frequency_row', overflowing)
    r = run_sweep(SOFT, [0.9, 1.0, 1.1, 1.2], 'up', QUICK)
    assert r.status == 'partial' and list(r.omega) == [0.9, 1.0]
    assert r.message.startswith('stopped at omega = 1.1: non-finite dte_rms')
    assert all(np.all(np.isfinite(v)) for v in r.stats.values())
    path = res.save_result(tmp_path, {'up': r}, {})
    meta = json.loads(path.read_text())
    assert meta['status'] == 'partial' and meta['directions']['up']['status'] == 'partial'
    with open(tmp_path / 'summary.csv') as fh:
        assert [row['omega'] for row in csv.DictReader(fh)] == ['0.9', '1.0']


def test_solver_floating_point_error_stops_the_direction(monkeypatch):
    class Diverging(sweep_mod.GearSolver):
        def skip(self, n_mesh):
            if self.omega == 1.0:
                raise FloatingPointError('state became non-finite at tau = 12.5')
            return super().skip(n_mesh)
    monkeypatch.setattr(sweep_mod, 'GearSolver', Diverging)
    r = run_sweep(SOFT, [0.8, 0.9, 1.0, 1.1], 'up', QUICK)
    assert r.status == 'partial' and list(r.omega) == [0.8, 0.9]
    assert r.message == 'stopped at omega = 1: state became non-finite at tau = 12.5'


def test_non_finite_values_are_never_written_as_numbers(tmp_path):
    stats = {c: np.array([0.5, np.nan]) for c in STAT_COLUMNS}
    stats['dte_max'] = np.array([np.inf, 1.0])
    r = SweepResult('up', np.array([1.0, 1.1]), np.zeros((2, 1, 2)), stats, elapsed_s=np.nan)
    res.save_result(tmp_path, {'up': r}, {'x': float('nan')})
    text = (tmp_path / 'summary.csv').read_text()
    assert 'nan' not in text and 'inf' not in text
    rows = list(csv.DictReader(text.splitlines()))
    assert rows[0]['dte_max'] == '' and rows[1]['period'] == '' and rows[1]['dte_max'] == '1.0'
    meta = json.loads((tmp_path / 'result.json').read_text(),
                      parse_constant=lambda c: pytest.fail(f'{c} in result.json'))
    assert meta['x'] is None and meta['directions']['up']['elapsed_s'] is None


def test_extreme_load_ends_partial_without_inf_in_the_tables(run_cli, tmp_path):
    out = tmp_path / 'sweep'
    r = run_cli('sweep', ROOT / 'config' / 'literature_example.yaml', '--out', out,
                '--omega', '1.0', '1.2', '0.1', '--direction', 'up', '--transient', '10',
                '--record', '5', '--no-plots', '--set', 'load=1e300')
    assert 'Traceback' not in r.stderr, r.stderr
    if r.returncode == 2:    # refused as not representable (model check): one line naming it
        assert 'load' in _one_line_exit(r, 2)
        return
    assert r.returncode == 3, r.stderr
    assert r.stderr.strip() == ('warning: sweep up partial: stopped at omega = 1: non-finite '
                                'dte_rms, dte_std (the response overflows float range)')
    meta = json.loads((out / 'result.json').read_text())
    assert meta['status'] == 'partial'
    for name in ('summary.csv', 'poincare.csv'):
        text = (out / name).read_text().lower()
        assert 'inf' not in text and 'nan' not in text, name


def test_cli_partial_sweep_exits_3_keeps_the_points_and_says_where(monkeypatch, tmp_path,
                                                                   capsys):
    real = builder_mod.frequency_row

    def overflowing(dte, rate, contact, omega, *rest):
        row, points = real(dte, rate, contact, omega, *rest)
        if omega >= 1.05:
            row['dte_std'] = math.nan
        return row, points
    monkeypatch.setattr(builder_mod, 'frequency_row', overflowing)
    out = tmp_path / 'sweep'
    code = cli.main(['sweep', str(ROOT / 'config' / 'literature_example.yaml'), '--out',
                     str(out), '--omega', '0.9', '1.2', '0.1', '--workers', '1', '--transient',
                     '20', '--record', '10', '--no-plots'])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == cli.EXIT_PARTIAL == 3
    assert err == ['warning: sweep up partial: stopped at omega = 1.1: non-finite dte_std '
                   '(the response overflows float range)',
                   'warning: sweep down partial: stopped at omega = 1.2: non-finite dte_std '
                   '(the response overflows float range)']
    meta = json.loads((out / 'result.json').read_text())
    assert meta['status'] == 'partial'
    assert {d: v['n_omega'] for d, v in meta['directions'].items()} == {'up': 2, 'down': 0}
    with open(out / 'summary.csv') as fh:
        assert [(r['direction'], r['omega']) for r in csv.DictReader(fh)] == [
            ('up', '0.9'), ('up', '1.0')]


# -- 9e: stiffness must stay positive over the mesh period ---------------------------------
def test_negative_physical_stiffness_is_refused_naming_flank_minimum_and_phase():
    cfg = load_config('nasa_12_36')
    mean = cfg['flanks']['forward']['stiffness']['mean']
    msg = _error(load_config, 'nasa_12_36', [('flanks.forward.stiffness.cos', []),
                                             ('flanks.forward.stiffness.sin', [-2 * mean])])
    assert msg == (f'flanks.forward.stiffness: K_m = mean + harmonics falls to {-mean:.6g} N/m '
                   'at mesh phase 0.2500 periods (90.0 deg); allowed: a stiffness > 0 over '
                   'the whole mesh period')
    rmean = cfg['flanks']['reverse']['stiffness']['mean']
    high = [0.0] * 63 + [-1.5 * rmean]    # harmonic 64: dips between coarse phases
    msg = _error(load_config, 'nasa_12_36', [('flanks.reverse.stiffness.cos', high),
                                             ('flanks.reverse.stiffness.sin', [])])
    assert msg.startswith(f'flanks.reverse.stiffness: K_m = mean + harmonics falls to '
                          f'{-0.5 * rmean:.6g} N/m at mesh phase 0.0000 periods')


@pytest.mark.parametrize('extra, fragment', [
    ('stiffness: {cos: [-1.2]}', 'stiffness: K bar = 1 + harmonics falls to -0.2 at mesh '
                                 'phase 0.0000 periods (0.0 deg)'),
    ('stiffness: {sin: [0.0, 1.5]}', 'stiffness: K bar = 1 + harmonics falls to -0.5 at mesh '
                                     'phase 0.3750 periods (135.0 deg)'),
    ('backside_stiffness: {mean: 0.3, cos: [0.2], sin: [-0.4]}',
     'backside_stiffness: mean + harmonics falls to -0.147'),
    ('stiffness: {cos: [-0.2]}\nbackside_stiffness: {mean: 0.1}',
     'backside_stiffness: mean + harmonics falls to -0.1 at mesh phase 0.0000'),
    ('stiffness: {cos: [1e308, 1e308]}', 'stiffness: K bar = 1 + harmonics overflows float '
                                         'range'),
])
def test_negative_dimensionless_stiffness_is_refused(tmp_path, extra, fragment):
    assert fragment in _error(load_config, _file(tmp_path, BASE + extra + '\n'))


def test_positive_stiffness_close_to_zero_is_accepted(tmp_path):
    cfg = load_config(_file(tmp_path, BASE + 'stiffness: {cos: [-0.999]}\n'
                            'backside_stiffness: {mean: 0.5, cos: [0.2], sin: [-0.4]}\n'))
    assert cfg['stiffness']['cos'] == [-0.999]


# -- the command line: every case above is one line and exit 2 ------------------------------
@pytest.mark.parametrize('content, options, fragment', [
    (LAUGHS, [], 'alias *a refused'),
    (BASE + 'notes: ' + '[' * 5000 + ']' * 5000 + '\n', [], 'nested deeper than 32 levels'),
    (BASE.encode() + b'name: caf\xe9\n', [], ':4:10: not UTF-8 text'),
    (BASE + 'load: [0.1\n', [], 'not valid YAML'),
    (BASE, ['--set', 'load=' + '1' * 5000], '--set load (column 1): not valid YAML: number'),
    (BASE, ['--set', 'notes=[&a [1], *a]'], '--set notes (column 10): not valid YAML: alias'),
    (BASE, ['--set', 'stiffness.cos=[-1.5]'], 'stiffness: K bar = 1 + harmonics falls to -0.5'),
    (BASE, ['--set', 'damping_ratio=' + 'x' * 5000], ' ... '),
    (BASE, ['--grid', 'load=[1, ' + '2' * 5000 + ']'], 'out of range'),
])
def test_cli_bad_input_is_one_line_exit_2(run_cli, tmp_path, content, options, fragment):
    path = _file(tmp_path, content)
    out = tmp_path / 'out'
    line = _one_line_exit(run_cli('sweep', path, '--out', out, '--omega', '1', '1', '1',
                                  *options))
    assert line.startswith('gear-dyn: error: ') and fragment in line
    assert len(line) <= cli.MAX_MESSAGE + 20 and not out.exists()


def test_one_line_cuts_long_messages_and_joins_lines():
    assert cli.one_line('a\nb\tc') == 'a b c'
    text = cli.one_line('x' * 5000 + 'END')
    assert len(text) < cli.MAX_MESSAGE + 10 and text.endswith('END') and ' ... ' in text


# -- 9f: fuzzing ----------------------------------------------------------------------------
#: Examples per fuzz test; GEAR_DYN_FUZZ_EXAMPLES=5000 for a long hunt.
FUZZ = settings(max_examples=int(os.environ.get('GEAR_DYN_FUZZ_EXAMPLES', '150')),
                deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow])
SCALARS = (st.none() | st.booleans() | st.integers() | st.floats()
           | st.text(max_size=20) | st.sampled_from(['physical', 'dimensionless', 'always',
                                                     'forward', 'reverse', '2024-01-01']))
KEYS = st.text(max_size=12) | st.sampled_from(
    ['model', 'notes', 'flanks', 'forward', 'reverse', 'stiffness', 'mean', 'cos', 'sin',
     'load', 'damping_ratio', 'backside_stiffness', 'pinion', 'teeth', 'transmission_error'])
DATA = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=5)
                    | st.dictionaries(KEYS, inner, max_size=5), max_leaves=30)
RAW = {name: load_yaml((ROOT / 'config' / f'{name}.yaml').read_text())
       for name in ('nasa_12_36', 'literature_example')}


def _flat_keys(d, prefix=''):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flat_keys(v, f'{prefix}{k}.')
        yield f'{prefix}{k}'


PRESET_KEYS = {base: sorted(set(_flat_keys(raw)) | {'flanks.forward.stiffness.cos',
                                                    'backside_stiffness.mean', 'notes.x'})
               for base, raw in RAW.items()}
NUMBERS = (st.floats() | st.integers() | st.floats(-2.0, 2.0)
           | st.lists(st.floats() | st.floats(-1e9, 1e9), max_size=70))


def _accepts(fn, *args):
    """Run ``fn``: a result, or None for a one-line ConfigError; anything else fails."""
    try:
        out = fn(*args)
    except ConfigError as exc:
        assert '\n' not in str(exc), str(exc)
        event(f'{getattr(fn, "__name__", "call")}: refused')
        return None
    event(f'{getattr(fn, "__name__", "call")}: accepted')
    return out


@pytest.fixture(scope='module')
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp('fuzz')


@FUZZ
@given(st.text(max_size=200))
def test_fuzz_yaml_text(text):
    _accepts(load_yaml, text)


@FUZZ
@given(st.binary(max_size=200))
def test_fuzz_file_bytes(fuzz_dir, data):
    path = fuzz_dir / 'bytes.yaml'
    path.write_bytes(data)
    cfg = _accepts(load_config, path)
    assert cfg is None or cfg['model'] in ('physical', 'dimensionless')


@FUZZ
@given(st.sampled_from(list(RAW)), DATA, st.booleans())
def test_fuzz_generated_documents(fuzz_dir, base, data, merge):
    doc = dict(RAW[base], **data) if merge and isinstance(data, dict) else data
    path = fuzz_dir / 'doc.yaml'
    path.write_text(yaml.safe_dump(doc, allow_unicode=True), encoding='utf-8')
    cfg = _accepts(load_config, path)
    if cfg is not None:
        json.dumps(res.plain_json(cfg), allow_nan=False)


FACTORS = st.floats(0.1, 10.0) | st.sampled_from([0.0, -1.0, 1e-300, 1e-8, 1e8, 1e300])


def _original(base, key):
    node = RAW[base]
    for part in key.split('.'):
        node = node.get(part) if isinstance(node, dict) else None
    return node


def _scaled(value, factor):
    if isinstance(value, list):
        return [_scaled(v, factor) for v in value]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return type(value)(value * factor) if math.isfinite(value * factor) else value
    return value


@st.composite
def _changes(draw, base):
    """(key, value) pairs: wild values, or a preset value scaled (mostly near-valid)."""
    out = []
    for key in draw(st.lists(st.sampled_from(PRESET_KEYS[base]), min_size=1, max_size=3)):
        original = _original(base, key)
        if original is not None and draw(st.integers(0, 3)):
            # A copy: the preset's own sub-dicts must not be shared with the override.
            out.append((key, copy.deepcopy(_scaled(original, draw(FACTORS)))))
        else:
            out.append((key, draw(NUMBERS | SCALARS)))
    return out


@FUZZ
@given(st.sampled_from(list(RAW)).flatmap(lambda b: st.tuples(st.just(b), _changes(b))))
def test_fuzz_overrides_of_the_presets(case):
    base, changes = case
    cfg = _accepts(lambda: validate_config(apply_overrides(RAW[base], changes)))
    if cfg is not None:
        path = ROOT / 'config' / f'{base}.yaml'
        args = SimpleNamespace(config=str(path), overrides=[], flank=None)
        _accepts(cli._model, args, changes)


@FUZZ
@given(st.text(max_size=80), st.text(max_size=80))
def test_fuzz_override_text(key, value):
    parsed = _accepts(parse_override, f'{key}={value}')
    if parsed is not None:
        _accepts(apply_overrides, RAW['literature_example'], [f'{key}={value}'])
