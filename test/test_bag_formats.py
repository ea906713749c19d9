"""
Bag formats: the batched sample stream, rosbag2 bag directories, zstd chunks (no ROS process).

A bag written by :class:`BagWriter` as a rosbag2 directory must be what ``ros2 bag record -s
mcap`` leaves (metadata.yaml in rosbag2's version 9 format, field by field) and read with
rosbags' Reader and AnyReader and with the package's reader; zstd-compressed chunks likewise;
the package's reader takes PointCloud2 samples of any layout, and the same samples as the
old four streams or as the batched stream give the analysis the same numbers, bit for bit.
"""

import json

from mcap.reader import make_reader
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosHistory, QosReliability
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
import yaml

from gear_dyn_ros.bags.reader import bag_files, decode_point_cloud, read_sim_bag, SimBagStream
from gear_dyn_ros.bags.writer import BagWriter, encoder, point_cloud_cdr, sample_stream_cdr
from gear_dyn_ros.core.errors import BagError
from gear_dyn_ros.core.streams import SAMPLE_FIELDS

NS = '/gear_dyn_sim'
PC2, JS, STR, FMA = ('sensor_msgs/msg/PointCloud2', 'sensor_msgs/msg/JointState',
                     'std_msgs/msg/String', 'std_msgs/msg/Float64MultiArray')
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
CONFIG = json.dumps({'config': {'name': 'test pair'}})


def ticks(n_ticks=20, per_tick=50, seed=1):
    """Return per-tick sample columns, as sim_node's Output attributes."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_ticks):
        t = 1.0 + 1e-4 * (k * per_tick + np.arange(1, per_tick + 1))
        out.append({'time': t, 'dte': rng.normal(3e-4, 1e-5, per_tick),
                    'dte_rate': rng.normal(0.0, 1e-2, per_tick),
                    'contact': rng.choice([1, 0, -1], per_tick).astype(np.int8),
                    'force': rng.normal(4e3, 10.0, per_tick)})
    return out


def columns(tick):
    return [(f.path, tick[f.source]) for f in SAMPLE_FIELDS]


def write_sim_bag(path, legacy=False, **kwargs):
    """Write a sim_node-like bag: config, samples (batched or the old four streams), joints."""
    from gear_dyn_ros.core.timebase import to_ns, to_stamp
    bag = BagWriter(path, {'gear_dyn_ros': {'model': CONFIG}}, **kwargs)
    bag.add_topic(f'{NS}/model_config', STR, 'reliable')
    bag.write(f'{NS}/model_config', {'data': CONFIG}, 0)
    names = [(f.path, f.source) for f in SAMPLE_FIELDS[1:]]
    if legacy:
        for name, _ in names:
            bag.add_topic(f'{NS}/{name}', FMA)
    else:
        bag.add_topic(f'{NS}/samples', PC2)
    bag.add_topic(f'{NS}/joint_states', JS)
    data = ticks()
    for tick in data:
        t_ns = to_ns(tick['time'][0])
        if legacy:
            for name, source in names:
                bag.write_raw(f'{NS}/{name}', sample_stream_cdr(tick['time'], tick[source]),
                              t_ns)
        else:
            bag.write_raw(f'{NS}/samples', point_cloud_cdr(to_stamp(tick['time'][0]),
                                                           columns(tick)), t_ns)
        bag.write(f'{NS}/joint_states', {'name': ['pinion', 'gear'], 'velocity': [1.0, 2.0]},
                  to_ns(tick['time'][-1]))
    bag.close()
    return bag, data


def test_a_bag_directory_is_what_ros2_bag_record_writes(tmp_path):
    """metadata.yaml field by field (rosbag2 version 9), read by rosbags and by the reader."""
    path = tmp_path / 'run'
    bag, data = write_sim_bag(path, layout='rosbag2')
    assert sorted(p.name for p in path.iterdir()) == ['metadata.yaml', 'run_0.mcap']
    assert bag.file == path / 'run_0.mcap' and bag_files(path) == [bag.file]
    text = (path / 'metadata.yaml').read_text()
    with open(bag.file, 'rb') as fh:
        record = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}['rosbag2']
    assert record['serialized_metadata'] == text
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    assert set(info) == {'version', 'storage_identifier', 'duration', 'starting_time',
                         'message_count', 'topics_with_message_count', 'compression_format',
                         'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                         'ros_distro'}
    assert (info['version'], info['storage_identifier']) == (9, 'mcap')
    assert (info['compression_format'], info['compression_mode']) == ('', '')
    assert info['relative_file_paths'] == ['run_0.mcap']
    start = 0  # the first message, the config, is logged at 0
    end = int(round(data[-1]['time'][-1] * 1e9))
    assert info['starting_time'] == {'nanoseconds_since_epoch': start}
    assert info['duration'] == {'nanoseconds': end - start}
    assert info['message_count'] == 1 + 2 * len(data)
    assert info['files'] == [{'path': 'run_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': start},
                              'duration': {'nanoseconds': end - start},
                              'message_count': 1 + 2 * len(data)}]
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert {name: t['message_count'] for name, t in topics.items()} == {
        f'{NS}/model_config': 1, f'{NS}/samples': len(data), f'{NS}/joint_states': len(data)}
    samples = topics[f'{NS}/samples']['topic_metadata']
    assert (samples['type'], samples['serialization_format']) == (PC2, 'cdr')
    assert samples['type_description_hash'] == TYPESTORE.hash_rihs01(PC2)
    [qos] = samples['offered_qos_profiles']
    never = {'sec': 9223372036, 'nsec': 854775807}
    assert qos == {'history': 'keep_last', 'depth': 5, 'reliability': 'best_effort',
                   'durability': 'volatile', 'deadline': never, 'lifespan': never,
                   'liveliness': 'automatic', 'liveliness_lease_duration': never,
                   'avoid_ros_namespace_conventions': False}
    assert topics[f'{NS}/model_config']['topic_metadata']['offered_qos_profiles'][0][
        'reliability'] == 'reliable'
    with Reader(path) as reader:
        assert reader.message_count == info['message_count']
        assert (reader.start_time, reader.duration) == (start, end - start + 1)
        conns = {c.topic: c for c in reader.connections}
        assert conns[f'{NS}/samples'].msgcount == len(data)
        q = conns[f'{NS}/samples'].ext.offered_qos_profiles[0]
        assert (q.history, q.depth, q.reliability, q.durability) == (
            QosHistory.KEEP_LAST, 5, QosReliability.BEST_EFFORT, QosDurability.VOLATILE)
        assert conns[f'{NS}/samples'].digest == TYPESTORE.hash_rihs01(PC2)
    with AnyReader([path]) as reader:
        conn = [c for c in reader.connections if c.topic == f'{NS}/samples']
        widths = [reader.deserialize(raw, c.msgtype).width
                  for c, _, raw in reader.messages(connections=conn)]
    assert widths == [d['time'].size for d in data]
    bag_data = read_sim_bag(path)
    assert np.array_equal(bag_data.t, np.concatenate([d['time'] for d in data]))
    assert bag_data.damage == '' and bag_data.metadata_config == CONFIG


def test_zstd_chunks_read_with_mcap_rosbags_and_the_reader(tmp_path):
    path = tmp_path / 'z.mcap'
    plain, _ = write_sim_bag(tmp_path / 'plain.mcap')
    bag, data = write_sim_bag(path, compression='zstd')
    with open(path, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    assert path.stat().st_size < (tmp_path / 'plain.mcap').stat().st_size
    with AnyReader([path]) as reader:
        assert sum(1 for _ in reader.messages()) == 1 + 2 * len(data)
    assert np.array_equal(read_sim_bag(path).t, read_sim_bag(tmp_path / 'plain.mcap').t)
    # A directory with zstd chunks too.
    write_sim_bag(tmp_path / 'zdir', compression='zstd', layout='rosbag2')
    with Reader(tmp_path / 'zdir') as reader:
        assert reader.message_count == 1 + 2 * len(data)


def test_the_batched_and_the_old_streams_give_the_analysis_the_same_numbers(tmp_path):
    new, _ = write_sim_bag(tmp_path / 'new.mcap')
    old, _ = write_sim_bag(tmp_path / 'old.mcap', legacy=True)
    a, b = read_sim_bag(tmp_path / 'new.mcap'), read_sim_bag(tmp_path / 'old.mcap')
    assert np.array_equal(a.t, b.t)
    assert set(a.streams) == set(b.streams) == {'dte', 'dte_rate', 'contact_state'}
    for key in a.streams:
        assert np.array_equal(a.streams[key].view(np.uint64), b.streams[key].view(np.uint64))
    stream = SimBagStream(tmp_path / 'new.mcap')
    for _ in stream.events():
        pass
    assert stream.present == {'dte', 'dte_rate', 'contact_state', 'mesh_force'}


def test_metadata_yaml_follows_each_flush_so_a_killed_directory_still_reads(tmp_path):
    path = tmp_path / 'killed'
    bag = BagWriter(path, {'gear_dyn_ros': {'model': CONFIG}}, flush_period=3600.0,
                    layout='rosbag2')
    bag.add_topic(f'{NS}/model_config', STR, 'reliable')
    bag.write(f'{NS}/model_config', {'data': CONFIG}, 0)
    bag.add_topic(f'{NS}/samples', PC2)
    data = ticks(5)
    for tick in data:
        bag.write_raw(f'{NS}/samples', point_cloud_cdr((1, 0), columns(tick)),
                      int(tick['time'][0] * 1e9))
    bag.flush()
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == 6
    # Not closed (as after SIGKILL): no summary, but the reader takes the directory.
    got = read_sim_bag(path)
    assert got.t.size == 5 * 50 and 'ends without its summary' in got.damage
    bag._sink.close()


def test_bag_directory_errors_and_overwrite(tmp_path):
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(BagError, match='is a folder without a bag'):
        read_sim_bag(empty)
    # Without metadata.yaml: the directory's .mcap files.
    loose = tmp_path / 'loose'
    loose.mkdir()
    write_sim_bag(loose / 'a.mcap')
    assert read_sim_bag(loose).t.size == 20 * 50
    sqlite = tmp_path / 'sqlite'
    sqlite.mkdir()
    (sqlite / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'version': 5, 'storage_identifier': 'sqlite3', 'relative_file_paths': ['x.db3']}}))
    with pytest.raises(BagError, match="storage 'sqlite3'"):
        read_sim_bag(sqlite)
    (sqlite / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'storage_identifier': 'mcap', 'relative_file_paths': ['gone.mcap']}}))
    with pytest.raises(BagError, match='gone.mcap, not in the folder'):
        read_sim_bag(sqlite)
    (sqlite / 'metadata.yaml').write_text('[not, a, mapping')
    with pytest.raises(BagError, match='not a rosbag2 metadata file'):
        read_sim_bag(sqlite)
    # Overwrite: refused without it; a bag directory is emptied and rewritten with it; a
    # directory holding anything else is never touched.
    target = tmp_path / 'target'
    write_sim_bag(target, layout='rosbag2')
    with pytest.raises(BagError, match='exists'):
        BagWriter(target, layout='rosbag2', overwrite=False)
    BagWriter(target, layout='rosbag2', overwrite=True).close()
    assert sorted(p.name for p in target.iterdir()) == ['metadata.yaml', 'target_0.mcap']
    (target / 'notes.txt').write_text('mine')
    with pytest.raises(BagError, match='holds more than a bag'):
        BagWriter(target, layout='rosbag2', overwrite=True)
    assert (target / 'notes.txt').read_text() == 'mine'
    with pytest.raises(BagError, match='unknown'):
        BagWriter(tmp_path / 'x', layout='sqlite3')


@pytest.mark.parametrize('order, dtype, pad, height', [
    ('<', 'f8', 0, 1), ('>', 'f8', 0, 1), ('<', 'f4', 4, 1), ('>', 'f4', 12, 2),
    ('<', 'f8', 8, 3)])
def test_the_reader_takes_point_clouds_of_any_layout(order, dtype, pad, height):
    """Fields by name: any order, offsets, datatype, byte order, padding, rows."""
    rng = np.random.default_rng(0)
    width = 6
    n = width * height
    values = {'mesh_force': rng.normal(size=n), 'contact_state': rng.choice([-1.0, 0, 1], n),
              'dte': rng.normal(size=n), 'extra': rng.normal(size=n),
              'dte_rate': rng.normal(size=n), 't': np.arange(n) + 0.5}
    item = np.dtype(dtype).itemsize
    names = list(values)
    step = item * len(names) + pad
    point = np.dtype({'names': names, 'formats': [order + dtype] * len(names),
                      'offsets': [item * i for i in range(len(names))], 'itemsize': step})
    block = np.zeros(n, point)
    for k, v in values.items():
        block[k] = v
    code = {'f4': 7, 'f8': 8}[dtype]
    raw = encoder(PC2).encode({
        'header': {'stamp': {'sec': 2, 'nanosec': 5}}, 'height': height, 'width': width,
        'fields': [{'name': k, 'offset': item * i, 'datatype': code, 'count': 1}
                   for i, k in enumerate(names)],
        'is_bigendian': order == '>', 'point_step': step, 'row_step': step * width,
        'data': block.tobytes(), 'is_dense': True})
    stamp, cols = decode_point_cloud(raw)
    assert stamp == 2 + 5e-9
    for k, v in values.items():
        assert np.array_equal(cols[k], v.astype(order + dtype).astype(float)), k
    with pytest.raises(ValueError, match='do not fit'):
        decode_point_cloud(encoder(PC2).encode({'height': 1, 'width': 10, 'point_step': 8,
                                                'row_step': 80, 'data': b'\x00' * 40}))


def test_gear_dyn_analyze_gives_the_same_result_for_a_bag_directory_of_batched_samples(
        tmp_path, run_cli):
    """The same sweep as the old four streams in one .mcap and as ~/samples in a directory."""
    from test_bag_analysis import write_bag
    from gear_dyn_ros.core.timebase import to_ns, to_stamp
    old = write_bag(tmp_path / 'old.mcap', [(0.5, 'period1'), (0.6, 'period2'), (0.7, 'jump')])
    data = read_sim_bag(old)
    new = tmp_path / 'new_bag'
    w = BagWriter(new, layout='rosbag2', compression='zstd')
    w.add_topic(f'{NS}/model_config', STR, 'reliable')
    w.add_topic(f'{NS}/annotations', STR, 'reliable')
    w.add_topic(f'{NS}/samples', PC2)
    events = [(to_ns(t), f'{NS}/model_config', json.dumps(cfg)) for t, cfg in data.configs]
    events += [(to_ns(t), f'{NS}/annotations', text) for t, text in data.notes]
    for a in range(0, data.t.size, 40):
        sl = slice(a, a + 40)
        cols = [('t', data.t[sl]), ('dte', data.streams['dte'][sl]),
                ('dte_rate', data.streams['dte_rate'][sl]),
                ('contact_state', data.streams['contact_state'][sl]),
                ('mesh_force', np.zeros(data.t[sl].size))]
        events.append((to_ns(data.t[a]), f'{NS}/samples',
                       point_cloud_cdr(to_stamp(data.t[a]), cols)))
    for t_ns, topic, payload in sorted(events, key=lambda e: e[0]):
        if topic.endswith('/samples'):
            w.write_raw(topic, payload, t_ns)
        else:
            w.write(topic, {'data': payload}, t_ns)
    w.close()
    outs = {}
    for name, bag in (('old', old), ('new', new)):
        r = run_cli('analyze', bag, '--out', tmp_path / f'out_{name}')
        assert r.returncode == 0, r.stderr
        outs[name] = (tmp_path / f'out_{name}' / 'summary.csv').read_text()
    assert outs['new'] == outs['old'] and len(outs['old'].splitlines()) == 4
