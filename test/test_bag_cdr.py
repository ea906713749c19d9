"""
Exact CDR of every message type the bag writer writes, pinned field by field.

Each message is checked three ways: byte for byte against an independent CDR encoder written
here (length, field bytes, zero padding); against rclpy's ``serialize_message``, equal but for
its alignment padding (left uninitialised) and the trailing bytes it adds after an empty
float64 sequence; and decoded by rosbags, every field compared, floats bit for bit.  A bag
written by :class:`BagWriter` is read back with rosbags' AnyReader and with mcap_ros2.
"""

import json
import struct
from types import SimpleNamespace

from geometry_msgs.msg import PointStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from gear_dyn_ros.bags.writer import BagWriter, CdrEncoder, encoder, point_cloud_cdr
from gear_dyn_ros.bags.writer import sample_stream_cdr

FMA, JS, STR, CLK = ('std_msgs/msg/Float64MultiArray', 'sensor_msgs/msg/JointState',
                     'std_msgs/msg/String', 'rosgraph_msgs/msg/Clock')
PC2, PST = 'sensor_msgs/msg/PointCloud2', 'geometry_msgs/msg/PointStamped'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
HEADER = b'\x00\x01\x00\x00'


def bits_to_float(bits):
    return struct.unpack('<d', struct.pack('<Q', bits))[0]


# Signed zeros, extremes, a subnormal, infinities and NaNs with a payload and a sign.
SPECIAL = [0.0, -0.0, 1.5, -2.25e-300, 5e-324, 1.7976931348623157e308, -1.7976931348623157e308,
           float('inf'), float('-inf'), bits_to_float(0x7ff8_0000_0000_0123),
           bits_to_float(0xfff8_0000_0000_0000)]
UNICODE = 'Zahnflanke äöüß – 齿轮 ⚙ 🦷'


class Cdr:
    """Little-endian plain CDR encoder that records which bytes are alignment padding."""

    def __init__(self):
        self.body = bytearray()
        self.padding = []
        self.empty_float64_sequence = False

    def align(self, size):
        pad = -len(self.body) % size
        self.padding += range(len(self.body), len(self.body) + pad)
        self.body += b'\x00' * pad

    def pack(self, fmt, value):
        self.align(struct.calcsize(fmt))
        self.body += struct.pack('<' + fmt, value)

    def string(self, text):
        raw = text.encode('utf-8') + b'\x00'
        self.pack('I', len(raw))
        self.body += raw

    def float64_sequence(self, values):
        self.pack('I', len(values))
        self.empty_float64_sequence |= not len(values)
        for v in values:
            self.pack('d', v)

    def time(self, sec, nanosec):
        self.pack('i', sec)
        self.pack('I', nanosec)

    @property
    def data(self):
        return HEADER + bytes(self.body)

    @property
    def padding_mask(self):
        """Return a boolean mask over :attr:`data`, true at alignment padding."""
        mask = np.zeros(len(self.data), bool)
        mask[[len(HEADER) + i for i in self.padding]] = True
        return mask


def reference(msg_type, c):
    """Encode a content dict to CDR with :class:`Cdr`, independently of the writer."""
    out = Cdr()
    if msg_type == FMA:
        out.pack('I', len(c['dims']))
        for label, size, stride in c['dims']:
            out.string(label)
            out.pack('I', size)
            out.pack('I', stride)
        out.pack('I', c['data_offset'])
        out.float64_sequence(c['data'])
    elif msg_type == JS:
        out.time(c['sec'], c['nanosec'])
        out.string(c['frame_id'])
        out.pack('I', len(c['name']))
        for name in c['name']:
            out.string(name)
        for key in ('position', 'velocity', 'effort'):
            out.float64_sequence(c[key])
    elif msg_type == STR:
        out.string(c['data'])
    elif msg_type == PST:
        out.time(c['sec'], c['nanosec'])
        out.string(c['frame_id'])
        for v in c['xyz']:
            out.pack('d', v)
    else:
        out.time(c['sec'], c['nanosec'])
    return out


def to_rclpy(msg_type, c):
    """Return the rclpy message object of a content dict."""
    if msg_type == FMA:
        msg = Float64MultiArray(data=list(c['data']))
        msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                          for label, size, stride in c['dims']]
        msg.layout.data_offset = c['data_offset']
    elif msg_type == JS:
        msg = JointState(name=list(c['name']), position=list(c['position']),
                         velocity=list(c['velocity']), effort=list(c['effort']))
        msg.header.stamp.sec, msg.header.stamp.nanosec = c['sec'], c['nanosec']
        msg.header.frame_id = c['frame_id']
    elif msg_type == STR:
        msg = String(data=c['data'])
    elif msg_type == PST:
        msg = PointStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = c['sec'], c['nanosec']
        msg.header.frame_id = c['frame_id']
        msg.point.x, msg.point.y, msg.point.z = c['xyz']
    else:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = c['sec'], c['nanosec']
    return msg


def to_dict(msg_type, c):
    """Return the dict that :meth:`BagWriter.write` takes for a content dict."""
    if msg_type == FMA:
        return {'layout': {'dim': [{'label': label, 'size': size, 'stride': stride}
                                   for label, size, stride in c['dims']],
                           'data_offset': c['data_offset']},
                'data': list(c['data'])}
    if msg_type == JS:
        return {'header': {'stamp': {'sec': c['sec'], 'nanosec': c['nanosec']},
                           'frame_id': c['frame_id']},
                'name': list(c['name']), 'position': list(c['position']),
                'velocity': list(c['velocity']), 'effort': list(c['effort'])}
    if msg_type == STR:
        return {'data': c['data']}
    if msg_type == PST:
        return {'header': {'stamp': {'sec': c['sec'], 'nanosec': c['nanosec']},
                           'frame_id': c['frame_id']},
                'point': dict(zip('xyz', c['xyz']))}
    return {'clock': {'sec': c['sec'], 'nanosec': c['nanosec']}}


def assert_same_floats(got, expected, what):
    got = np.asarray(list(got), dtype='<f8').view('<u8')
    expected = np.asarray(list(expected), dtype='<f8').view('<u8')
    np.testing.assert_array_equal(got, expected, err_msg=f'{what}: float64 bits differ')


def check_fields(msg_type, m, c):
    """Compare every field of a decoded message (rosbags or mcap_ros2) with its content."""
    if msg_type == FMA:
        dims = [(d.label, d.size, d.stride) for d in m.layout.dim]
        assert dims == c['dims'], 'layout.dim (label, size, stride)'
        assert m.layout.data_offset == c['data_offset'], 'layout.data_offset'
        assert_same_floats(m.data, c['data'], 'data')
    elif msg_type == JS:
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (c['sec'], c['nanosec'])
        assert m.header.frame_id == c['frame_id']
        assert list(m.name) == c['name']
        for key in ('position', 'velocity', 'effort'):
            assert_same_floats(getattr(m, key), c[key], key)
    elif msg_type == STR:
        assert m.data == c['data']
    elif msg_type == PST:
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (c['sec'], c['nanosec'])
        assert m.header.frame_id == c['frame_id']
        assert_same_floats([m.point.x, m.point.y, m.point.z], c['xyz'], 'point')
    else:
        assert (m.clock.sec, m.clock.nanosec) == (c['sec'], c['nanosec'])


def assert_decodes(msg_type, data, c):
    """Decode with rosbags and compare every field (rosbags tolerates 3 trailing bytes)."""
    check_fields(msg_type, TYPESTORE.deserialize_cdr(data, msg_type), c)


def assert_matches_rclpy(msg_type, ref, c):
    """serialize_message gives the reference bytes but for padding and trailing bytes."""
    theirs = serialize_message(to_rclpy(msg_type, c))
    ours = ref.data
    extra = len(theirs) - len(ours)
    if ref.empty_float64_sequence:
        assert 0 <= extra <= 8, f'rclpy is {extra} bytes longer than exact CDR'
    else:
        assert extra == 0, f'rclpy is {extra} bytes longer than exact CDR'
    differ = np.frombuffer(ours, np.uint8) != np.frombuffer(theirs[:len(ours)], np.uint8)
    offsets = np.flatnonzero(differ & ~ref.padding_mask)
    assert offsets.size == 0, f'bytes differ from serialize_message at offsets {offsets[:8]}'


def sample_content(times, values):
    n = len(times)
    data = np.empty(2 * n)
    data[0::2], data[1::2] = times, values
    return {'dims': [('sample', n, 2 * n), ('t_value', 2, 2)], 'data_offset': 0,
            'data': data.tolist()}


def sample_stream(n, seed=0):
    """Return (times, values) of n samples: increasing times, special values cycled in."""
    rng = np.random.default_rng(seed)
    times = 12.5 + np.cumsum(rng.uniform(1e-4, 2e-4, n))
    values = rng.normal(0.0, 1e3, n)
    values[:min(n, len(SPECIAL))] = SPECIAL[:n]
    return times, values


def sample_stream_length(n):
    """Exact CDR length of a sample stream, from the CDR rules."""
    # header; dim count; 'sample' (4 + 7, aligned to 12); size, stride; 't_value' (4 + 8);
    # size, stride; data_offset; data count; then, for n > 0, 4 bytes to align the float64s
    # to 8 and 16 bytes a sample.
    fixed = 4 + 4 + 12 + 8 + 12 + 8 + 4 + 4
    return fixed + (4 + 16 * n if n else 0)


LONG_NAMES = [f'joint_{i}_ä' for i in range(1000)]
RNG = np.random.default_rng(7)
CASES = {
    FMA: {
        'empty': {'dims': [], 'data_offset': 0, 'data': []},
        'cmd_speed_torque': {'dims': [], 'data_offset': 0, 'data': [1500.0, 20.0]},
        'cmd_triples': {'dims': [], 'data_offset': 0,
                        'data': [1000.0, 10.0, 0.5, -1200.0, 0.0, 1.25]},
        'one_value': {'dims': [('x', 1, 1)], 'data_offset': 0, 'data': [-3.5]},
        'special_floats': {'dims': [('x', 11, 11)], 'data_offset': 0, 'data': SPECIAL},
        'dims_without_data': {'dims': [('x', 0, 0)], 'data_offset': 0, 'data': []},
        'unicode_and_long_labels_1000_values': {
            'dims': [(UNICODE, 10, 1000), ('', 100, 100), ('l' * 5001, 1, 1)],
            'data_offset': 3, 'data': RNG.normal(size=1000).tolist()},
        'uint32_extremes': {'dims': [('m', 2**32 - 1, 0)], 'data_offset': 2**32 - 1,
                            'data': [1.0]},
    },
    JS: {
        'empty': {'sec': 0, 'nanosec': 0, 'frame_id': '', 'name': [], 'position': [],
                  'velocity': [], 'effort': []},
        'one_joint': {'sec': 1, 'nanosec': 500, 'frame_id': 'base', 'name': ['pinion'],
                      'position': [0.5], 'velocity': [-1.0], 'effort': [2.0]},
        'pinion_and_gear': {'sec': 12, 'nanosec': 345_678_901, 'frame_id': '',
                            'name': ['pinion', 'gear'], 'position': [1e6, -3.25],
                            'velocity': [157.07963267948966, -52.35987755982989],
                            'effort': [20.0, -60.0]},
        'special_floats_uneven_lengths': {
            'sec': -2**31, 'nanosec': 2**32 - 1, 'frame_id': UNICODE,
            'name': [UNICODE, 'ä', ''], 'position': SPECIAL, 'velocity': [],
            'effort': SPECIAL[::-1][:4]},
        '1000_joints': {'sec': 2**31 - 1, 'nanosec': 999_999_999, 'frame_id': 'f' * 5000,
                        'name': LONG_NAMES, 'position': RNG.normal(size=1000).tolist(),
                        'velocity': RNG.normal(size=1000).tolist(),
                        'effort': RNG.normal(size=1000).tolist()},
    },
    STR: {
        'empty': {'data': ''},
        'one_char': {'data': 'a'},
        'four_chars': {'data': 'abcd'},
        'unicode': {'data': UNICODE},
        'long': {'data': 'x' * 100_001 + 'é'},
        'json_event': {'data': json.dumps({'parameter': 'backlash', 'value': 1e-4,
                                           'sim_time': 1.25, 'note': UNICODE})},
    },
    PST: {
        'poincare_point': {'sec': 3, 'nanosec': 125_000_000, 'frame_id': '',
                           'xyz': [1.0125, 3.25e-4, -1.5e-2]},
        'special_floats': {'sec': -1, 'nanosec': 1, 'frame_id': UNICODE, 'xyz': SPECIAL[-3:]},
    },
    CLK: {
        'zero': {'sec': 0, 'nanosec': 0},
        'last_nanosecond': {'sec': 1, 'nanosec': 999_999_999},
        'int32_uint32_max': {'sec': 2**31 - 1, 'nanosec': 2**32 - 1},
        'int32_min': {'sec': -2**31, 'nanosec': 0},
    },
}
ALL_CASES = [pytest.param(t, c, id=f"{t.split('/')[-1]}-{name}")
             for t, cases in CASES.items() for name, c in cases.items()]


def write_one(path, msg_type, c):
    """Write one message with :meth:`BagWriter.write`; the bytes stored in the bag."""
    bag = BagWriter(path)
    bag.add_topic('/t', msg_type)
    bag.write('/t', to_dict(msg_type, c), 1)
    bag.close()
    with open(path, 'rb') as fh:
        (message,) = [m for _, _, m in make_reader(fh).iter_messages()]
    return message.data


@pytest.mark.parametrize('n', [0, 1, 7, 1000, 1031])
def test_sample_stream_cdr_is_exact_float64_multi_array_cdr(n):
    times, values = sample_stream(n)
    ours = sample_stream_cdr(times, values)
    c = sample_content(times, values)
    assert len(ours) == sample_stream_length(n)
    assert_decodes(FMA, ours, c)
    ref = reference(FMA, c)
    assert ours == ref.data
    assert_matches_rclpy(FMA, ref, c)


def test_sample_stream_cdr_takes_integer_contact_states_and_lists():
    times = [0.0, 1e-3, 2e-3]
    contact = np.array([-1, 0, 1], dtype=np.int8)
    ours = sample_stream_cdr(np.array(times), contact)
    assert ours == sample_stream_cdr(times, [-1.0, 0.0, 1.0])
    assert_decodes(FMA, ours, sample_content(times, [-1.0, 0.0, 1.0]))


@pytest.mark.parametrize('msg_type, c', ALL_CASES)
def test_bag_writer_write_stores_exact_cdr_of_every_field(tmp_path, msg_type, c):
    data = write_one(tmp_path / 'one.mcap', msg_type, c)
    ref = reference(msg_type, c)
    assert len(data) == len(ref.data)
    assert_decodes(msg_type, data, c)
    assert data == ref.data
    assert_matches_rclpy(msg_type, ref, c)


# What rclpy's serialize_message gives for the types sim_node handles as rclpy messages
# (JointState and Clock it publishes, String events, whatever arrives on ~/cmd): exact CDR
# but for padding, except the trailing bytes after an empty array, which is why the bag
# stores these messages through its own encoder (bag.message_fields).
RCLPY_CASES = [p for p in ALL_CASES if p.values[0] in (STR, CLK, FMA, PST)
               and p.id != 'Float64MultiArray-empty' and 'without_data' not in p.id]
RCLPY_CASES += [pytest.param(JS, CASES[JS]['pinion_and_gear'], id='JointState-pinion_and_gear'),
                pytest.param(JS, CASES[JS]['1000_joints'], id='JointState-1000_joints')]
PADDED_CMD = [pytest.param(FMA, CASES[FMA][name], id=f'Float64MultiArray-{name}',
                           marks=pytest.mark.xfail(strict=True, reason=(
                               'rclpy: 4 trailing bytes after an empty data array')))
              for name in ('empty', 'dims_without_data')]


@pytest.mark.parametrize('msg_type, c', RCLPY_CASES + PADDED_CMD)
def test_serialize_message_is_exact_cdr_but_for_padding(msg_type, c):
    ref = reference(msg_type, c)
    theirs = serialize_message(to_rclpy(msg_type, c))
    assert_decodes(msg_type, theirs, c)
    assert len(theirs) == len(ref.data), 'trailing bytes after the CDR message'
    offsets = np.flatnonzero((np.frombuffer(theirs, np.uint8)
                              != np.frombuffer(ref.data, np.uint8)) & ~ref.padding_mask)
    assert offsets.size == 0, f'bytes differ from exact CDR at offsets {offsets[:8]}'


@pytest.mark.parametrize('key, c', [
    pytest.param('cmd', CASES[FMA]['cmd_speed_torque'], id='cmd-speed_torque'),
    pytest.param('cmd', CASES[FMA]['cmd_triples'], id='cmd-triples'),
    pytest.param('events', CASES[STR]['json_event'], id='events-json'),
    pytest.param('cmd', CASES[FMA]['empty'], id='cmd-empty'),
    pytest.param('cmd', CASES[FMA]['dims_without_data'], id='cmd-dims_without_data')])
def test_sim_node_record_stores_messages_rosbags_reads(tmp_path, key, c):
    from gear_dyn_ros.ros.sim_node import SimNode
    msg_type = FMA if key == 'cmd' else STR
    path = tmp_path / 'record.mcap'
    node = SimpleNamespace(recorder=BagWriter(path), topic_names={key: f'/sim/{key}'})
    node.recorder.add_topic(f'/sim/{key}', msg_type, 'reliable')
    SimNode.record(node, key, to_rclpy(msg_type, c), 2.5)
    node.recorder.close()
    with AnyReader([path]) as reader:
        ((conn, t_ns, raw),) = list(reader.messages())
        assert (conn.topic, conn.msgtype, t_ns) == (f'/sim/{key}', msg_type, 2_500_000_000)
        assert len(raw) == len(reference(msg_type, c).data), 'trailing bytes'
        check_fields(msg_type, reader.deserialize(raw, msg_type), c)


def test_a_bag_of_every_type_reads_back_with_rosbags_and_mcap_ros2(tmp_path):
    times, values = sample_stream(1000, seed=3)
    joint, clock = CASES[JS]['pinion_and_gear'], CASES[CLK]['last_nanosecond']
    # topic: (type, qos, content, bytes or None to write the dict, log time in ns)
    topics = {
        '/sim/dte': (FMA, 'sensor', sample_content(times, values),
                     sample_stream_cdr(times, values), 10),
        '/sim/cmd': (FMA, 'reliable', CASES[FMA]['cmd_triples'],
                     serialize_message(to_rclpy(FMA, CASES[FMA]['cmd_triples'])), 20),
        '/sim/joint_states': (JS, 'sensor', joint, serialize_message(to_rclpy(JS, joint)), 30),
        '/sim/joint_dict': (JS, 'sensor', CASES[JS]['special_floats_uneven_lengths'], None,
                            35),
        '/sim/annotations': (STR, 'reliable', CASES[STR]['unicode'], None, 40),
        '/sim/parameter_changes': (
            STR, 'reliable', CASES[STR]['json_event'],
            serialize_message(to_rclpy(STR, CASES[STR]['json_event'])), 50),
        '/sim/model_config': (STR, 'reliable', CASES[STR]['long'], None, 0),
        '/clock': (CLK, 'reliable', clock, serialize_message(to_rclpy(CLK, clock)), 60),
    }
    path = tmp_path / 'all.mcap'
    bag = BagWriter(path, {'gear_dyn_ros': {'model': '{}'}})
    for topic, (msg_type, qos, c, raw, t_ns) in topics.items():
        bag.add_topic(topic, msg_type, qos)
        if raw is None:
            bag.write(topic, to_dict(msg_type, c), t_ns)
        else:
            bag.write_raw(topic, raw, t_ns)
    bag.close()

    with open(path, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        schemas = {s.id: s for s in summary.schemas.values()}
        assert sorted(s.name for s in schemas.values()) == sorted({FMA, JS, STR, CLK})
        assert {s.encoding for s in schemas.values()} == {'ros2msg'}
        assert summary.statistics.message_count == len(topics)
        seen = set()
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            msg_type, qos, c, _, t_ns = topics[channel.topic]
            assert schema.name == msg_type
            assert channel.message_encoding == 'cdr'
            assert channel.metadata['topic_type_hash'] == TYPESTORE.hash_rihs01(msg_type)
            # rosbag2's metadata version 9: QoS policies by name.
            reliability = {'sensor': 'best_effort', 'reliable': 'reliable'}[qos]
            assert f'reliability: {reliability}\n' in channel.metadata['offered_qos_profiles']
            assert (message.log_time, message.publish_time) == (t_ns, t_ns)
            assert len(message.data) == len(reference(msg_type, c).data), channel.topic
            check_fields(msg_type, decoded, c)
            seen.add(channel.topic)
        assert seen == set(topics)

    with AnyReader([path]) as reader:
        assert {(conn.topic, conn.msgtype) for conn in reader.connections} == {
            (topic, spec[0]) for topic, spec in topics.items()}
        for conn, t_ns, raw in reader.messages():
            msg_type, _, c, _, log_ns = topics[conn.topic]
            assert t_ns == log_ns
            check_fields(msg_type, reader.deserialize(raw, msg_type), c)


def test_the_stream_table_pins_every_topic_name_type_qos_and_what_is_recorded():
    """The one table of sim_node's topics, and what the bag reader derives from it."""
    from gear_dyn_ros.bags import reader
    from gear_dyn_ros.core.streams import LEGACY_STREAMS, RECORDED, SAMPLE_FIELDS, TOPICS
    diag = 'diagnostic_msgs/msg/DiagnosticArray'
    assert {t.key: (t.relative, t.msg_type, t.qos, t.role, t.recorded)
            for t in TOPICS.values()} == {
        'samples': ('~/samples', PC2, 'sensor', 'publish', True),
        'poincare': ('~/poincare', PST, 'reliable', 'publish', True),
        'summary': ('~/summary', JS, 'reliable', 'publish', True),
        'joint': ('~/joint_states', JS, 'sensor', 'publish', True),
        'cmd': ('~/cmd', FMA, 'reliable', 'subscribe', True),
        'annotations': ('~/annotations', STR, 'reliable', 'subscribe', True),
        'events': ('~/parameter_changes', STR, 'reliable', 'publish', True),
        'config': ('~/model_config', STR, 'reliable', 'record', True),
        'clock': ('/clock', CLK, 'reliable', 'publish', True),
        'recording': ('~/recording', STR, 'latched', 'publish', False),
        'diagnostics': ('/diagnostics', diag, 'reliable', 'publish', False)}
    assert [f.path for f in SAMPLE_FIELDS] == ['t', 'dte', 'dte_rate', 'contact_state',
                                               'mesh_force']
    assert [t.key for t in RECORDED][-1] == 'clock'
    # The legacy streams: the old bags' names and types, still read.
    assert [(t.relative, t.msg_type) for t in LEGACY_STREAMS] == [
        ('~/dte', FMA), ('~/dte_rate', FMA), ('~/contact_state', FMA), ('~/mesh_force', FMA)]
    # The reader's names and types: the legacy streams (whose names are also the batched
    # stream's field names) and the batched stream.
    assert reader.STREAMS == ('dte', 'dte_rate', 'contact_state', 'mesh_force')
    assert reader.STREAMS == tuple(f.path for f in SAMPLE_FIELDS[1:])
    assert reader.ALIGNED == ('dte_rate', 'contact_state')
    assert set(reader.KEYS) == set(reader.STREAMS) | {'samples', 'model_config',
                                                      'annotations', 'cmd'}
    assert reader.EXPECTED == dict({k: FMA for k in reader.STREAMS + ('cmd',)},
                                   samples=PC2, model_config=STR, annotations=STR)


def test_the_readme_topic_table_names_every_topic_with_units():
    from gear_dyn_ros.core.streams import readme_table, TOPICS
    table = readme_table()
    for t in TOPICS.values():
        assert f'`{t.relative}` | {t.msg_type} |' in table
    assert '`dte` [m]' in table and '`point.x` [1]' in table and '`dte_rms_m` [m]' in table


@pytest.mark.parametrize('t', [0.0, 2.5, 1e-9, 0.1 + 0.2, 1234.999999999, 86400.0 * 365,
                               2 ** 31 - 1e-9])
def test_stamps_round_to_the_nearest_nanosecond_and_split_like_ros(t):
    from gear_dyn_ros.core.timebase import from_ns, from_stamp, to_ns, to_stamp
    ns = to_ns(t)
    assert isinstance(ns, int) and abs(ns - t * 1e9) <= 0.5
    sec, nanosec = to_stamp(t)
    assert sec * 1_000_000_000 + nanosec == ns and 0 <= nanosec < 1_000_000_000
    assert from_ns(ns) == ns * 1e-9 and from_stamp(sec, nanosec) == sec + nanosec * 1e-9
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = sec, nanosec  # what rclpy accepts
    assert abs(from_stamp(clock.clock.sec, clock.clock.nanosec) - t) <= 1e-9 * max(1.0, t)


def point_cloud_reference(stamp, columns):
    """Encode the samples' PointCloud2 with :class:`Cdr`, independently of the writer."""
    out = Cdr()
    out.time(*stamp)
    out.string('')
    n = len(columns[0][1]) if columns else 0
    out.pack('I', 1)
    out.pack('I', n)
    out.pack('I', len(columns))
    for i, (name, _) in enumerate(columns):
        out.string(name)
        out.pack('I', 8 * i)
        out.pack('B', 8)
        out.pack('I', 1)
    out.pack('?', False)
    out.pack('I', 8 * len(columns))
    out.pack('I', 8 * len(columns) * n)
    raw = b''.join(struct.pack('<' + 'd' * len(columns), *row)
                   for row in zip(*(values for _, values in columns)))
    out.pack('I', len(raw))
    out.body += raw
    out.pack('?', True)
    return out


@pytest.mark.parametrize('n', [0, 1, 7, 1031])
def test_point_cloud_cdr_is_exact_point_cloud2_cdr(n):
    """~/samples: exact bytes, decoded by rosbags and rclpy, rclpy's bytes but for padding."""
    times, values = sample_stream(n, seed=n)
    contact = np.resize(np.array([1, 0, -1], np.int8), n)
    columns = [('t', times), ('dte', values), ('dte_rate', -values), ('contact_state', contact),
               ('mesh_force', values[::-1])]
    stamp = (12, 500_000_001)
    ours = point_cloud_cdr(stamp, columns)
    ref = point_cloud_reference(stamp, [(k, np.asarray(v, float).tolist()) for k, v in columns])
    assert ours == ref.data
    m = TYPESTORE.deserialize_cdr(ours, PC2)
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.width, m.point_step) == (
        12, 500_000_001, n, 40)
    block = np.frombuffer(m.data, '<f8').reshape(n, 5)
    for i, (_, v) in enumerate(columns):
        assert_same_floats(block[:, i], np.asarray(v, float), columns[i][0])
    theirs = serialize_message(deserialize_message(ours, PointCloud2))
    assert len(theirs) == len(ours)
    offsets = np.flatnonzero((np.frombuffer(theirs, np.uint8) != np.frombuffer(ours, np.uint8))
                             & ~ref.padding_mask)
    assert offsets.size == 0, offsets[:8]


def test_the_encoder_reads_any_installed_definition_and_refuses_values_that_do_not_fit():
    enc = encoder('sensor_msgs/msg/JointState')
    assert enc.types['sensor_msgs/JointState'][0] == ('header', 'std_msgs/Header', None, None)
    assert 'builtin_interfaces/Time' in enc.types
    # PointField's constants (INT8=1, ...) are not fields.
    fields = encoder(PC2).types['sensor_msgs/PointField']
    assert [f[0] for f in fields] == ['name', 'offset', 'datatype', 'count']
    clock = encoder(CLK)
    for bad, error in (({'clock': {'sec': 2 ** 31}}, OverflowError),
                       ({'clock': {'sec': 1.5}}, TypeError),
                       ({'clock': {'nanosec': -1}}, OverflowError),
                       ({'clock': {'sec': True}}, TypeError)):
        with pytest.raises(error):
            clock.encode(bad)
    js = encoder(JS)
    with pytest.raises(TypeError):
        js.encode({'position': ['a']})
    with pytest.raises(TypeError):
        js.encode({'name': 'x', 'position': [1.0, None]})
    fixed = CdrEncoder('pkg/msg/Fixed', 'float64[3] v\nuint8[<=2] b\nstring<=4 s\n')
    # Missing fields: zeros, an empty sequence, an empty string.
    assert fixed.encode({}) == HEADER + bytes(24) + bytes(4) + struct.pack('<I', 1) + b'\x00'
    with pytest.raises(ValueError, match='holds 3'):
        fixed.encode({'v': [1.0, 2.0]})
    with pytest.raises(ValueError, match='at most 2'):
        fixed.encode({'v': [1.0, 2.0, 3.0], 'b': b'abc'})


def test_the_writer_uses_public_apis_only():
    """bags/writer.py imports no private module (mcap_ros2._dynamic was one)."""
    import ast
    from pathlib import Path
    import gear_dyn_ros.bags.writer as writer
    tree = ast.parse(Path(writer.__file__).read_text())
    modules = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    modules += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module]
    assert not [m for m in modules if any(part.startswith('_') for part in m.split('.'))]
    assert not [m for m in modules if m.startswith('mcap_ros2')]


def test_the_summary_poincare_joint_and_clock_messages_are_exact_cdr():
    """The tick's messages built from templates: the bytes of the reference encoder."""
    from gear_dyn_ros.core.streams import SUMMARY_FIELDS
    from gear_dyn_ros.ros.outputs import clock_cdr, contact_counts, joint_cdr, poincare_cdr
    from gear_dyn_ros.ros.outputs import summary_cdr, summary_values
    times, _ = sample_stream(50, seed=5)
    values = np.random.default_rng(5).uniform(2e-4, 4e-4, 50)
    out = SimpleNamespace(time=times, dte=values, contact=np.resize(
        np.array([1, 0, -1, 1], np.int8), 50))
    counts = contact_counts(out)
    raw = summary_cdr(out, counts, 1.25, 104.7, 537.12)
    names = [f.path for f in SUMMARY_FIELDS]
    sec, nanosec = divmod(int(round(times[-1] * 1e9)), 10 ** 9)
    expected = reference(JS, {'sec': sec, 'nanosec': nanosec, 'frame_id': '', 'name': names,
                              'position': summary_values(out, counts, 1.25, 104.7,
                                                         537.12),
                              'velocity': [], 'effort': []})
    assert raw == expected.data
    m = TYPESTORE.deserialize_cdr(raw, JS)
    got = dict(zip(m.name, m.position))
    assert got['dte_max_m'] == values.max() and got['samples'] == 50.0
    assert (got['frac_drive'], got['frac_separation'], got['frac_backside']) == (
        np.mean(out.contact == 1), np.mean(out.contact == 0), np.mean(out.contact == -1))
    assert got['dte_rms_m'] == pytest.approx(np.sqrt(np.mean(values ** 2)), rel=1e-14)
    raw = poincare_cdr(2.5, 1.0125, 3.25e-4, -0.02)
    assert raw == reference(PST, {'sec': 2, 'nanosec': 500_000_000, 'frame_id': '',
                                  'xyz': [1.0125, 3.25e-4, -0.02]}).data
    out = SimpleNamespace(time=np.array([0.5, 1.75]), angle=(1.0, -2.0), speed=(104.7, -34.9),
                          torque=(537.12, -1611.36))
    assert joint_cdr(out) == reference(JS, {
        'sec': 1, 'nanosec': 750_000_000, 'frame_id': '', 'name': ['pinion', 'gear'],
        'position': [1.0, -2.0], 'velocity': [104.7, -34.9],
        'effort': [537.12, -1611.36]}).data
    clock = reference(CLK, {'sec': 2 ** 31 - 1, 'nanosec': 500_000_000})
    assert clock_cdr(2 ** 31 - 0.5) == clock.data
