"""
ROS 2 bags as bare MCAP files, written without rosbag2 (and without rclpy).

What rosbag2's MCAP storage writes on Jazzy: profile ``ros2``; one schema per type named
``pkg/msg/Type``, encoding ``ros2msg``, with the dependency definitions concatenated; CDR
channels with ``offered_qos_profiles`` and ``topic_type_hash`` metadata; a ``rosbag2``
metadata record; statistics and summary.  Messages are plain dicts, encoded to exact CDR by
mcap_ros2 (rclpy's serializer pads some messages, which strict readers reject).

:class:`BagWriter` finishes a chunk and flushes the file at least every ``flush_period``
seconds of wall time, so a killed process loses at most about that much.
"""

import array
import json
import os
from pathlib import Path
import re
import struct
import sys
import time

from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic
import numpy as np

SEPARATOR = '=' * 80


def _qos_yaml(depth, reliability):
    """offered_qos_profiles YAML of a keep-last, volatile profile (1 reliable, 2 best effort)."""
    never = '\n    sec: 9223372036\n    nsec: 854775807\n'
    return (f'- history: 1\n  depth: {depth}\n  reliability: {reliability}\n  durability: 2\n'
            f'  deadline:{never}  lifespan:{never}  liveliness: 1\n'
            f'  liveliness_lease_duration:{never}  avoid_ros_namespace_conventions: false\n')


QOS = {'sensor': _qos_yaml(5, 2), 'reliable': _qos_yaml(10, 1)}
BUILTIN = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
           'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring', 'time', 'duration'}


def share_dirs():
    """Folders that hold ``<pkg>/msg/<Type>.msg`` files (ament prefixes, Python prefix)."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / 'share' for p in prefixes if (Path(p) / 'share').is_dir()]


def _msg_file(pkg, name, ext='.msg'):
    for share in share_dirs():
        f = share / pkg / 'msg' / (name + ext)
        if f.is_file():
            return f
    raise FileNotFoundError(f'message definition {pkg}/msg/{name}{ext} not found under '
                            + ', '.join(map(str, share_dirs())))


def _dependencies(pkg, text):
    """Message types a definition refers to, as (pkg, Type)."""
    deps = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        typ = re.sub(r'\[.*\]$', '', line.split()[0]).split('<=')[0]
        if typ in BUILTIN:
            continue
        if '/' in typ:
            dp, dn = typ.split('/')[0], typ.split('/')[-1]
        else:
            dp, dn = (('std_msgs', 'Header') if typ == 'Header' else (pkg, typ))
        if (dp, dn) not in deps:
            deps.append((dp, dn))
    return deps


def message_definition(msg_type):
    """
    Full ros2msg definition of ``pkg/msg/Type`` as rosbag2 stores it.

    The type's own text, then each (recursive) dependency after a separator line and
    ``MSG: pkg/Type``.
    """
    pkg, _, name = msg_type.split('/')
    text = _msg_file(pkg, name).read_text()
    parts = [text]
    seen = set()
    todo = _dependencies(pkg, text)
    while todo:
        dp, dn = todo.pop(0)
        if (dp, dn) in seen:
            continue
        seen.add((dp, dn))
        dtext = _msg_file(dp, dn).read_text()
        parts.append(f'{SEPARATOR}\nMSG: {dp}/{dn}\n{dtext}')
        todo += _dependencies(dp, dtext)
    return '\n'.join(parts)


def type_hash(msg_type):
    """Return the RIHS01 type hash of a message type, from its installed description."""
    pkg, _, name = msg_type.split('/')
    try:
        desc = json.loads(_msg_file(pkg, name, '.json').read_text())
    except (FileNotFoundError, ValueError):
        return ''
    for entry in desc.get('type_hashes', []):
        if entry.get('type_name') == msg_type:
            return entry.get('hash_string', '')
    return ''


def _cdr_string(text):
    raw = text.encode() + b'\x00'
    out = struct.pack('<I', len(raw)) + raw
    return out + b'\x00' * (-len(out) % 4)


_T_VALUE = _cdr_string('t_value') + struct.pack('<II', 2, 2)
_SAMPLE = _cdr_string('sample')


def sample_stream_cdr(times, values):
    """
    Exact CDR bytes of the std_msgs/Float64MultiArray of a sample stream.

    ``data = [t0, v0, t1, v1, ...]`` with layout dims ``[{sample, n, 2n}, {t_value, 2, 2}]``
    and data_offset 0, little endian, zero padding (what ``serialize_message`` gives but
    for the padding bytes, which it leaves uninitialized, and its trailing bytes after an
    empty array).
    """
    n = len(times)
    body = (struct.pack('<I', 2) + _SAMPLE + struct.pack('<II', n, 2 * n) + _T_VALUE
            + struct.pack('<II', 0, 2 * n))
    if n:
        body += b'\x00' * (-len(body) % 8)
    inter = np.empty(2 * n)
    inter[0::2] = times
    inter[1::2] = values
    return b'\x00\x01\x00\x00' + body + inter.astype('<f8').tobytes()


def message_fields(msg):
    """
    Plain-data form (nested dicts and lists) of an rclpy message, for :meth:`BagWriter.write`.

    Recording a received message through the exact encoder rather than rclpy's
    ``serialize_message`` keeps rclpy's trailing and uninitialized padding bytes out of
    the bag (strict CDR readers reject the former).
    """
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: message_fields(getattr(msg, name))
                for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple, array.array, np.ndarray)):
        return [message_fields(v) for v in msg]
    return msg


class BagWriter:
    """
    Write a ROS 2-compatible MCAP bag from dict messages.

    Parameters
    ----------
    path : output ``.mcap`` file (parent folders are created).
    metadata : {name: {key: str}} MCAP metadata records (e.g. the model configuration).
    flush_period : wall seconds between forced chunk flushes.
    chunk_size : bytes after which a chunk is finished anyway.
    """

    def __init__(self, path, metadata=None, flush_period=1.0, chunk_size=4 * 1024 * 1024):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, 'wb')
        self._writer = Writer(self._fh, compression=CompressionType.NONE,
                              chunk_size=chunk_size)
        self._writer.start(profile='ros2', library='gear_dyn_ros')
        self._schemas = {}
        self._encoders = {}
        self._channels = {}
        self._topics = {}
        self._sequence = 0
        self.flush_period = flush_period
        self._last_flush = time.monotonic()
        self.messages = 0
        self.bytes = 0
        self.first_ns = None
        self.last_ns = None
        self.closed = False
        for name, data in (metadata or {}).items():
            self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def add_topic(self, topic, msg_type, qos='sensor'):
        """Register a topic of type ``pkg/msg/Type``; returns its channel id."""
        if topic in self._channels:
            return self._channels[topic]
        if msg_type not in self._schemas:
            text = message_definition(msg_type)
            self._schemas[msg_type] = self._writer.register_schema(
                name=msg_type, encoding='ros2msg', data=text.encode())
            self._encoders[msg_type] = serialize_dynamic(msg_type, text)[msg_type]
        cid = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[msg_type],
            metadata={'offered_qos_profiles': QOS[qos], 'topic_type_hash': type_hash(msg_type)})
        self._channels[topic] = cid
        self._topics[topic] = {'type': msg_type, 'count': 0, 'qos': qos}
        return cid

    def write(self, topic, message, log_time_ns):
        """Encode and write one message (a dict) with the given log time in ns."""
        self.write_raw(topic, self._encoders[self._topics[topic]['type']](message),
                       log_time_ns)

    def write_raw(self, topic, data, log_time_ns):
        """Write one message already serialized to exact CDR bytes."""
        info = self._topics[topic]
        self._writer.add_message(channel_id=self._channels[topic], log_time=int(log_time_ns),
                                 data=data, publish_time=int(log_time_ns),
                                 sequence=self._sequence)
        self._sequence += 1
        info['count'] += 1
        self.messages += 1
        self.bytes += len(data)
        self.first_ns = log_time_ns if self.first_ns is None else min(self.first_ns,
                                                                      log_time_ns)
        self.last_ns = log_time_ns if self.last_ns is None else max(self.last_ns, log_time_ns)
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self):
        """Finish the chunk in progress and flush the file to the OS."""
        self._writer.flush()
        self._last_flush = time.monotonic()

    def _rosbag2_metadata(self):
        start = self.first_ns or 0
        duration = (self.last_ns or 0) - start
        lines = ['rosbag2_bagfile_information:', '  version: 9', '  storage_identifier: mcap',
                 f'  duration:\n    nanoseconds: {duration}',
                 f'  starting_time:\n    nanoseconds_since_epoch: {start}',
                 f'  message_count: {self.messages}', '  topics_with_message_count:']
        for topic, info in self._topics.items():
            qos = QOS[info['qos']].replace('\n', '\n          ').rstrip()
            lines += ['    - topic_metadata:', f'        name: {topic}',
                      f"        type: {info['type']}", '        serialization_format: cdr',
                      f'        offered_qos_profiles:\n          {qos}',
                      f"        type_description_hash: {type_hash(info['type'])}",
                      f"      message_count: {info['count']}"]
        lines += ['  compression_format: ""', '  compression_mode: ""',
                  '  relative_file_paths:', f'    - {self.path.name}',
                  '  files:', f'    - path: {self.path.name}',
                  f'      starting_time:\n        nanoseconds_since_epoch: {start}',
                  f'      duration:\n        nanoseconds: {duration}',
                  f'      message_count: {self.messages}', '  custom_data: ~',
                  '  ros_distro: jazzy']
        return '\n'.join(lines) + '\n'

    def close(self):
        """Write the rosbag2 metadata record, summary and footer; close the file."""
        if self.closed:
            return
        self._writer.add_metadata('rosbag2', {'serialized_metadata': self._rosbag2_metadata()})
        self._writer.finish()
        self._fh.close()
        self.closed = True
