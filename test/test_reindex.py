"""
``gear-dyn bag reindex``: complete MCAP files from bags cut off anywhere, and after SIGKILL.

A bag written here by :class:`BagWriter` (small chunks, a channel registered late, a forced
flush) is cut at chosen byte positions and at every few bytes; the reindexed file must hold
exactly the messages of the chunks completed before the cut, with their times, sequence
numbers, channel and schema ids unchanged, and read with rosbags' AnyReader, mcap's
``make_reader`` and :func:`read_sim_bag`.  A real sim_node killed with SIGKILL checks the
data lost; bad inputs check the one-line errors.
"""

import hashlib
import io
import json
from pathlib import Path
import signal
import struct
import time
from types import SimpleNamespace

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
import yaml

from gear_dyn_ros.bags.reader import decode_float64_multiarray, decode_string, read_sim_bag
from gear_dyn_ros.bags.reindex import default_output, reindex
from gear_dyn_ros.bags.writer import BagWriter, sample_stream_cdr
from gear_dyn_ros.core.errors import BagError

NS = '/gear_dyn_sim'
FMA, STR = 'std_msgs/msg/Float64MultiArray', 'std_msgs/msg/String'
CONFIG = {'config': {'name': 'test pair'}, 'model': {'zeta': 0.05}}
META = {'gear_dyn_ros': {'model': json.dumps(CONFIG), 'topics': json.dumps([NS])}}


def write_bag(path):
    """
    Write a small sim_node-like bag; return what was written, in order.

    Every message has its own log time (strictly increasing), so the messages of a chunk
    are those inside its index's time range.
    """
    bag = BagWriter(path, META, flush_period=3600.0, chunk_size=1500)
    for key in ('dte', 'dte_rate'):
        bag.add_topic(f'{NS}/{key}', FMA)
    bag.add_topic(f'{NS}/model_config', STR, 'reliable')
    written = []
    t_ns = 0

    def text(topic, value):
        bag.write(topic, {'data': value}, t_ns)
        written.append((topic, t_ns, 'str', value))

    text(f'{NS}/model_config', json.dumps(CONFIG))
    for step in range(36):
        times = 1e-3 * (step * 16 + np.arange(16))
        for key, values in (('dte', np.sin(times)), ('dte_rate', np.cos(times))):
            t_ns += 1000
            raw = sample_stream_cdr(times, values)
            bag.write_raw(f'{NS}/{key}', raw, t_ns)
            written.append((f'{NS}/{key}', t_ns, 'raw', raw))
        if step == 12:
            bag.add_topic(f'{NS}/annotations', STR, 'reliable')
        if step >= 12 and step % 6 == 0:
            t_ns += 1000
            text(f'{NS}/annotations', json.dumps({'step': step, 'label': 'Zahn äöü'}))
        if step == 20:
            bag.flush()
    bag.close()
    return written


def summary_start(data):
    """Return the summary offset its footer gives (0: none), checking the footer and magic."""
    assert data[-8:] == data[:8] == b'\x89MCAP0\r\n'
    opcode, length, start = struct.unpack_from('<BQQ', data, len(data) - 8 - 29)
    assert (opcode, length) == (0x02, 20)
    return start


def read_all(path):
    """Messages of a complete MCAP file as (topic, log, publish, sequence, data) tuples."""
    with open(path, 'rb') as fh:
        return [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
                for _, c, m in make_reader(fh).iter_messages()]


def sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope='module')
def layout(tmp_path_factory):
    """Write the complete bag; return it, its messages and where its records lie."""
    path = tmp_path_factory.mktemp('bag') / 'full.mcap'
    written = write_bag(path)
    data = path.read_bytes()
    with open(path, 'rb') as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    messages = read_all(path)
    # The complete file holds exactly what was written (the ground truth of the cuts).
    assert [(t, log) for t, log, *_ in messages] == [(t, log) for t, log, _, _ in written]
    for (_, _, kind, value), (*_, raw) in zip(written, messages):
        assert raw == value if kind == 'raw' else decode_string(raw) == value
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 12
    header_end = 8 + 9 + int.from_bytes(data[9:17], 'little')
    return SimpleNamespace(path=path, data=data, summary=summary, chunks=chunks,
                           messages=messages, metadata=metadata, header_end=header_end,
                           summary_start=summary_start(data),
                           model_meta=next(m for m in summary.metadata_indexes
                                           if m.name == 'gear_dyn_ros'))


def expected_at(layout, cut):
    """Messages of the chunks whose record ends before ``cut``."""
    done = [c for c in layout.chunks if c.chunk_start_offset + c.chunk_length <= cut]
    last = max((c.message_end_time for c in done), default=-1)
    return [m for m in layout.messages if m[1] <= last]


def cut_file(layout, cut, folder):
    path = folder / f'cut_{cut}.mcap'
    path.write_bytes(layout.data[:cut])
    return path


def chunk_end(c):
    return c.chunk_start_offset + c.chunk_length


CUTS = {
    'just_after_header': lambda lay: lay.header_end,
    'after_the_first_metadata': lambda lay: lay.model_meta.offset + lay.model_meta.length,
    'inside_the_first_chunk': lambda lay: (lay.chunks[0].chunk_start_offset
                                           + lay.chunks[0].chunk_length // 2),
    'after_a_chunk_before_its_message_index': lambda lay: chunk_end(lay.chunks[3]),
    'inside_a_message_index': lambda lay: chunk_end(lay.chunks[4]) + 5,
    'between_chunks': lambda lay: lay.chunks[6].chunk_start_offset,
    'inside_a_chunk_record_header': lambda lay: lay.chunks[7].chunk_start_offset + 4,
    'inside_a_chunk': lambda lay: lay.chunks[8].chunk_start_offset + 200,
    'last_byte_of_a_chunk_missing': lambda lay: chunk_end(lay.chunks[9]) - 1,
    'after_the_last_chunk': lambda lay: chunk_end(lay.chunks[-1]),
    'inside_the_summary': lambda lay: lay.summary_start + 5,
    'closing_magic_missing': lambda lay: len(lay.data) - 3,
    'complete': lambda lay: len(lay.data),
}


@pytest.mark.parametrize('where', list(CUTS))
def test_cut_bag_reindexes_to_a_complete_file_with_every_completed_chunk(layout, tmp_path,
                                                                         where):
    cut = CUTS[where](layout)
    src = cut_file(layout, cut, tmp_path) if cut < len(layout.data) else layout.path
    before = sha(src)
    out = tmp_path / 'out.mcap'
    report = reindex(src, out)
    assert sha(src) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [out.name] + ([src.name] if src.parent == tmp_path else []))
    expected = expected_at(layout, cut)
    if where in ('inside_the_first_chunk', 'just_after_header', 'after_the_first_metadata'):
        assert expected == []
    # What the report says.
    assert report.messages == len(expected)
    assert report.complete == (cut == len(layout.data))
    assert report.truncated == (cut < len(layout.data))
    lines = report.lines()
    assert len(lines) == 2
    if cut < len(layout.data):
        assert lines[1].startswith(f'input was truncated at byte {cut}')
        assert report.intact_end <= cut
    else:
        assert lines[1] == f'input was complete ({cut} bytes)'
    if where == 'between_chunks':
        assert report.intact_end == cut and 'record boundary' in lines[1]
    if where == 'inside_a_chunk':
        assert report.intact_end == layout.chunks[8].chunk_start_offset
        assert 'a partial chunk record' in lines[1]
    # mcap's make_reader: summary, statistics, chunk indexes, footer, the same messages.
    with open(out, 'rb') as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert read_all(out) == expected
    assert summary_start(out.read_bytes()) > 0
    stats = summary.statistics
    assert stats.message_count == len(expected)
    assert len(summary.chunk_indexes) == (1 if expected else 0)
    if expected:
        assert stats.message_start_time == expected[0][1]
        assert stats.message_end_time == expected[-1][1]
    # Channel and schema ids as in the input, channel metadata copied.
    for cid, channel in summary.channels.items():
        original = layout.summary.channels[cid]
        assert (channel.topic, channel.schema_id, channel.metadata) == (
            original.topic, original.schema_id, original.metadata)
        schema, original_schema = summary.schemas[channel.schema_id], layout.summary.schemas[
            original.schema_id]
        assert (schema.name, schema.encoding, schema.data) == (
            original_schema.name, original_schema.encoding, original_schema.data)
    topics = {m[0] for m in expected}
    assert topics <= {c.topic for c in summary.channels.values()}
    # Metadata: the model record when it was complete, and rosbag2 with the counts recovered.
    has_model = cut >= layout.model_meta.offset + layout.model_meta.length
    assert ('gear_dyn_ros' in meta) == has_model
    if has_model:
        assert meta['gear_dyn_ros'] == layout.metadata['gear_dyn_ros']
    info = yaml.safe_load(meta['rosbag2']['serialized_metadata'])['rosbag2_bagfile_information']
    assert info['message_count'] == len(expected)
    counts = {e['topic_metadata']['name']: e['message_count']
              for e in info['topics_with_message_count']}
    assert counts == {c.topic: stats.channel_message_counts.get(cid, 0)
                      for cid, c in summary.channels.items()}
    assert info['files'][0]['path'] == out.name
    # rosbags' AnyReader: every connection, every message, deserialized.
    with AnyReader([out]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            c.topic: stats.channel_message_counts.get(cid, 0)
            for cid, c in summary.channels.items()}
        got = []
        for conn, t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            got.append((conn.topic, t, bytes(raw)))
            if conn.msgtype == FMA:
                assert np.array_equal(msg.data, decode_float64_multiarray(raw))
        assert got == [(m[0], m[1], m[4]) for m in expected]
    # gear_dyn_ros.bags.reader.
    dte = [m for m in expected if m[0] == f'{NS}/dte']
    if dte:
        bag = read_sim_bag(out)
        assert bag.damage == ''
        assert bag.topics == {t: sum(1 for m in expected if m[0] == t) for t in topics}
        assert np.array_equal(bag.t, np.concatenate(
            [decode_float64_multiarray(m[4])[0::2] for m in dte]))
        assert bag.configs == [(0.0, CONFIG)]
    else:
        with pytest.raises(BagError, match='no messages could be read|no DTE stream'):
            read_sim_bag(out)


def test_complete_bag_reindexes_to_the_same_content(layout, tmp_path):
    out = tmp_path / 'same.mcap'
    report = reindex(layout.path, out)
    assert report.complete and report.problem == ''
    with open(layout.path, 'rb') as a, open(out, 'rb') as b:
        ra, rb = make_reader(a), make_reader(b)
        assert ra.get_header() == rb.get_header()
        sa, sb = ra.get_summary(), rb.get_summary()
        assert sa.schemas == sb.schemas and sa.channels == sb.channels
        for key in ('message_count', 'channel_message_counts', 'message_start_time',
                    'message_end_time', 'schema_count', 'channel_count', 'metadata_count'):
            assert getattr(sa.statistics, key) == getattr(sb.statistics, key), key
        meta_a = {m.name: dict(m.metadata) for m in ra.iter_metadata()}
        meta_b = {m.name: dict(m.metadata) for m in rb.iter_metadata()}
    assert read_all(out) == layout.messages
    # The rosbag2 record rebuilt from the recovered channels is BagWriter's, naming the output.
    assert meta_b['rosbag2']['serialized_metadata'] == meta_a['rosbag2'][
        'serialized_metadata'].replace(layout.path.name, out.name)
    assert meta_a['gear_dyn_ros'] == meta_b['gear_dyn_ros']
    assert set(meta_a) == set(meta_b)


def test_any_cut_position_keeps_exactly_the_completed_chunks(layout, tmp_path):
    data = layout.data
    path = tmp_path / 'cut.mcap'
    edges = {c.chunk_start_offset + d for c in layout.chunks for d in (-1, 0, 1)}
    edges |= {chunk_end(c) + d for c in layout.chunks for d in (-1, 0, 1)}
    cuts = sorted(edges | set(range(layout.header_end, len(data) + 1, 211)))
    for i, cut in enumerate(cuts):
        path.write_bytes(data[:cut])
        out = tmp_path / f'out_{i}.mcap'
        report = reindex(path, out)
        assert read_all(out) == expected_at(layout, cut), cut
        assert report.truncated == (cut < len(data)) and report.intact_end <= cut
        out.unlink()


def test_damaged_chunk_stops_the_copy_there_and_is_reported(layout, tmp_path):
    bad = layout.chunks[5]
    data = bytearray(layout.data)
    data[bad.chunk_start_offset + 300] ^= 0x40
    src = tmp_path / 'damaged.mcap'
    src.write_bytes(bytes(data))
    out = tmp_path / 'out.mcap'
    report = reindex(src, out)
    assert not report.complete and not report.truncated
    assert report.intact_end == bad.chunk_start_offset
    assert read_all(out) == expected_at(layout, bad.chunk_start_offset)
    assert report.lines()[1].startswith(
        f'input is damaged at byte {bad.chunk_start_offset} (CRCValidationError: crc '
        'validation failed in Chunk')
    assert out.stat().st_mode & 0o777 == layout.path.stat().st_mode & 0o777


def test_stream_reader_yields_no_message_of_a_cut_chunk(layout):
    """The mcap StreamReader reads a whole chunk record before it yields any of its records."""
    for c in layout.chunks[2:5]:
        for cut in range(c.chunk_start_offset, chunk_end(c), 7):
            got = []
            with pytest.raises((McapError, struct.error)):
                for record in StreamReader(io.BytesIO(layout.data[:cut])).records:
                    if isinstance(record, Message):
                        got.append((record.log_time, record.data))
            assert got == [(m[1], m[4]) for m in expected_at(layout, cut)]


def test_default_output_is_next_to_the_bag():
    assert default_output(Path('/a/b/run.mcap')) == Path('/a/b/run.reindexed.mcap')


def test_cli_reindexes_a_cut_bag_to_the_default_output_and_refuses_to_overwrite(
        layout, tmp_path, run_cli):
    cut = layout.chunks[5].chunk_start_offset + 100
    src = cut_file(layout, cut, tmp_path)
    r = run_cli('bag', 'reindex', src)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    n = len(expected_at(layout, cut))
    out = tmp_path / f'cut_{cut}.reindexed.mcap'
    assert lines[0].startswith(f'{out}: {n} messages recovered, log time ')
    assert f'{NS}/dte {sum(1 for m in expected_at(layout, cut) if m[0] == NS + "/dte")}' in (
        lines[0])
    assert lines[1] == (f'input was truncated at byte {cut}: intact up to byte '
                        f'{layout.chunks[5].chunk_start_offset}, dropped the last 100 bytes '
                        '(a partial chunk record)')
    assert len(read_all(out)) == n
    before = sha(out)
    r = run_cli('bag', 'reindex', src, '--out', out)
    assert r.returncode == 2 and 'Traceback' not in r.stderr
    assert r.stderr.strip() == (f'gear-dyn: error: {out}: exists already; not overwriting it '
                                '(remove it or choose another --out)')
    assert sha(out) == before


@pytest.mark.parametrize('kind, fragment', [
    ('text', 'not an MCAP file (no MCAP magic at the start)'),
    ('empty', 'not an MCAP file (empty file)'),
    ('missing', 'no such file'),
    ('folder', 'is a folder'),
    ('magic_only', 'no complete header record (the file ends at byte 8'),
    ('cut_header', 'no complete header record (the file ends at byte 20'),
    ('existing_out', 'exists already; not overwriting it'),
    ('out_folder_missing', 'cannot write (No such file or directory)'),
])
def test_bad_input_exits_2_with_one_line_no_traceback_and_no_output(
        layout, tmp_path, run_cli, kind, fragment):
    bag = tmp_path / 'in.mcap'
    out = tmp_path / 'in.reindexed.mcap'
    args = []
    contents = {'text': b'hello, not a bag\n', 'empty': b'', 'magic_only': layout.data[:8],
                'cut_header': layout.data[:20]}
    if kind in contents:
        bag.write_bytes(contents[kind])
    elif kind == 'folder':
        bag.mkdir()
    elif kind in ('existing_out', 'out_folder_missing'):
        bag.write_bytes(layout.data)
        if kind == 'existing_out':
            out.write_bytes(b'keep me')
        else:
            out = tmp_path / 'nowhere' / 'x.mcap'
            args = ['--out', out]
    before = sorted((p.name, p.is_file() and sha(p)) for p in tmp_path.iterdir())
    r = run_cli('bag', 'reindex', bag, *args)
    assert r.returncode == 2
    assert 'Traceback' not in r.stderr and r.stdout == ''
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], r.stderr
    named = out if kind in ('existing_out', 'out_folder_missing') else bag
    assert lines[0].startswith(f'gear-dyn: error: {named}: ')
    assert sorted((p.name, p.is_file() and sha(p)) for p in tmp_path.iterdir()) == before


def test_bag_without_subcommand_is_a_usage_error(run_cli):
    r = run_cli('bag')
    assert r.returncode == 2 and r.stderr.strip() == 'gear-dyn bag: error: choose reindex'


@pytest.mark.ros
def test_sigkilled_sim_node_bag_reindexes_losing_at_most_the_flush_period(
        start_node, ros_client, tmp_path, run_cli):
    from rosgraph_msgs.msg import Clock
    from rosutil import spin_until

    node, ex = ros_client
    clock = []
    node.create_subscription(Clock, '/clock', lambda m: clock.append(
        (time.monotonic(), m.clock.sec + m.clock.nanosec * 1e-9)), 10)
    bag = tmp_path / 'k.mcap'
    proc = start_node(f'record.path:={bag}', 'record.flush_period:=0.2',
                      'real_time_factor:=1.0')
    assert spin_until(ex, lambda: clock, timeout=60), proc.log()
    spin_until(ex, lambda: False, timeout=3.0)
    received, sim_clock = clock[-1]
    killed = time.monotonic()
    assert proc.stop(signal.SIGKILL) == -signal.SIGKILL
    # With real time factor 1, the simulated time at the kill: the last clock plus the wall
    # time since it arrived.
    sim_at_kill = sim_clock + (killed - received)
    # The killed bag has no summary: the summary-based readers cannot use it.
    with open(bag, 'rb') as fh:
        try:
            n = sum(1 for _ in make_reader(fh).iter_messages())
        except Exception:  # noqa: B902 - any failure shows the bag needs reindexing
            n = 0
    assert n == 0
    size = bag.stat().st_size
    r = run_cli('bag', 'reindex', bag)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 2 and lines[1].startswith(f'input was truncated at byte {size}'), (
        r.stdout)
    out = tmp_path / 'k.reindexed.mcap'
    from rosutil import cloud_columns
    with AnyReader([out]) as reader:
        conn = [c for c in reader.connections if c.topic == f'{NS}/samples']
        assert conn and conn[0].msgcount > 0
        times = np.concatenate([cloud_columns(reader.deserialize(raw, c.msgtype))['t']
                                for c, _, raw in reader.messages(connections=conn)])
    assert np.allclose(np.diff(times), times[1] - times[0], rtol=1e-6)
    loss = sim_at_kill - times[-1]
    print(f'\nSIGKILL after {killed - clock[0][0]:.2f} s of wall time: simulated time '
          f'{sim_at_kill:.3f} s at the kill, last recovered sample {times[-1]:.3f} s, '
          f'lost {loss:.3f} s (flush_period 0.2 s); {r.stdout.strip()}')
    assert -0.05 < loss < 1.0
    sim_bag = read_sim_bag(out)
    assert sim_bag.damage == '' and sim_bag.configs
    assert np.array_equal(sim_bag.t, times)


def test_a_bag_directory_reindexes_into_a_new_bag_directory(tmp_path, run_cli):
    """A cut rosbag2 directory: a new directory, the recovered file and its metadata.yaml."""
    from rosbags.rosbag2 import Reader
    bag = tmp_path / 'dirbag'
    w = BagWriter(bag, META, flush_period=3600.0, chunk_size=1500, layout='rosbag2',
                  compression='zstd')
    w.add_topic(f'{NS}/model_config', STR, 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps(CONFIG)}, 0)
    w.add_topic(f'{NS}/dte', FMA)
    for step in range(30):
        times = 1e-3 * (step * 16 + np.arange(16))
        w.write_raw(f'{NS}/dte', sample_stream_cdr(times, np.sin(times)), 1000 * (step + 1))
    w.flush()
    w.close()
    full = bag / 'dirbag_0.mcap'
    data = full.read_bytes()
    cut = summary_start(data) * 2 // 3  # in the data section: what a killed recording leaves
    full.write_bytes(data[:cut])
    r = run_cli('bag', 'reindex', bag)
    assert r.returncode == 0, r.stderr
    out = tmp_path / 'dirbag.reindexed'
    assert str(out) in r.stdout and 'input was truncated' in r.stdout
    assert default_output(bag) == out
    assert sorted(p.name for p in out.iterdir()) == ['dirbag_0.mcap', 'metadata.yaml']
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    with Reader(out) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert reader.message_count == meta['message_count'] == sum(counts.values())
        assert 0 < counts[f'{NS}/dte'] < 30
    recovered = read_sim_bag(out)
    assert recovered.t.size == 16 * counts[f'{NS}/dte'] and recovered.damage == ''
    # The input is only read; a second run refuses to overwrite the output.
    assert full.read_bytes() == data[:cut]
    r = run_cli('bag', 'reindex', bag)
    assert r.returncode == 2 and 'exists already' in r.stderr
