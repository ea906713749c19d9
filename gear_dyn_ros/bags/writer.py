"""
ROS 2 bags as bare MCAP files, written without rosbag2 (and without rclpy).

What rosbag2's MCAP storage writes on Jazzy: profile ``ros2``; one schema per type named
``pkg/msg/Type``, encoding ``ros2msg``, with the dependency definitions concatenated; CDR
channels with ``offered_qos_profiles`` and ``topic_type_hash`` metadata; a ``rosbag2``
metadata record; statistics and summary.  Messages are plain dicts, encoded to exact CDR by
mcap_ros2 (rclpy's serializer pads some messages, which strict readers reject).

:class:`BagWriter` finishes a chunk and flushes the file at least every ``flush_period``
seconds of wall time, so a killed process loses at most about that much.

Write failures (full disk, file-size limit, a device such as ``/dev/full``, a directory as
the path) do not leave a half-written file open.  The first error ends the bag: the file
is cut back to the end of a complete flush (the last one, or an earlier one if the summary
does not fit there) and closed properly there (rosbag2 record, summary, statistics), so
at most about two flush periods are lost; where even that fails (nothing can be written)
the file is cut back to the last flush and its handle closed, and nothing more is written.
The method that met the error raises :class:`~gear_dyn_ros.core.errors.BagError` with the
reason and what was kept; the writer is closed from then on.

A write, flush or registration cut short by an exception that is not an error of the write
(KeyboardInterrupt from a signal, for one) leaves mcap's writer half-updated: a record whose
length was never filled in, or a chunk whose bytes were already taken.  :meth:`close` then
does not finish from that state (that wrote a chunk with a valid CRC and garbage records,
or an empty chunk that the summary counted): it closes the bag at the last complete flush,
as after a write error, and raises :class:`BagError`.
"""

import array
import copy
import errno
import json
import os
from pathlib import Path
import re
import stat
import struct
import sys
import time

from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic
import numpy as np

from ..core.errors import BagError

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


class _Sink:
    """
    The binary stream mcap's Writer writes to: write, tell, flush over a file descriptor.

    Bytes are buffered (large writes go straight through) and written with ``os.write``, so
    that after an error the buffer can be dropped and the file cut back to a known offset,
    which a buffered Python file does not allow.
    """

    DIRECT = 1 << 16

    def __init__(self, fd):
        self.fd = fd
        self.pos = 0
        self.on_disk = 0
        self._buf = bytearray()

    def write(self, data):
        self.pos += len(data)
        if len(data) >= self.DIRECT:
            self.flush()
            self._write_all(data)
        else:
            self._buf += data
            if len(self._buf) >= self.DIRECT:
                self.flush()
        return len(data)

    def tell(self):
        return self.pos

    def flush(self):
        if self._buf:
            try:
                self._write_all(self._buf)
            finally:
                self._buf.clear()

    def _write_all(self, data):
        with memoryview(data) as view:
            done = 0
            while done < len(view):
                n = os.write(self.fd, view[done:])
                if n <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                done += n
                self.on_disk += n

    def cut(self, offset):
        """Drop the buffer and truncate the file to ``offset``; the next write goes there."""
        self._buf.clear()
        os.ftruncate(self.fd, offset)
        os.lseek(self.fd, offset, os.SEEK_SET)
        self.pos = self.on_disk = offset

    def size(self):
        """Bytes in the file (its size for a regular file, else the bytes written)."""
        try:
            st = os.fstat(self.fd)
        except OSError:
            return self.on_disk
        return st.st_size if stat.S_ISREG(st.st_mode) else self.on_disk

    def close(self):
        if self.fd is not None:
            fd, self.fd = self.fd, None
            os.close(fd)


def _reason(exc):
    """Short text of an exception: the OS error text without the path, else the message."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return f'{type(exc).__name__}: {exc}'


class BagWriter:
    """
    Write a ROS 2-compatible MCAP bag from dict messages.

    Parameters
    ----------
    path : output ``.mcap`` file (parent folders are created).
    metadata : {name: {key: str}} MCAP metadata records (e.g. the model configuration).
    flush_period : wall seconds between forced chunk flushes.
    chunk_size : bytes after which a chunk is finished anyway.
    overwrite : replace an existing file (else :class:`BagError` if ``path`` exists).

    ``messages`` and ``bytes`` (message data) count what the bag holds; after a failure
    they are those of the file as it was closed.  ``error`` is None or the reason of the
    failure, ``kept`` says what the file holds then.
    """

    CHECKPOINTS = 3
    MAX_LOSS = 1 << 20

    def __init__(self, path, metadata=None, flush_period=1.0, chunk_size=4 * 1024 * 1024,
                 overwrite=True):
        self.path = Path(path)
        self.flush_period = flush_period
        self.messages = 0
        self.bytes = 0
        self.first_ns = None
        self.last_ns = None
        self.closed = False
        self.error = None
        self.kept = ''
        self.file_bytes = 0
        self._last_flush = time.monotonic()
        self._schemas = {}
        self._encoders = {}
        self._channels = {}
        self._topics = {}
        self._sequence = 0
        self._checkpoints = []
        self._sink = None
        # True from the start to the end of each change to the writer's state: still true at
        # close, that change was cut short and the state is not to be finished.
        self._torn = False
        # O_NONBLOCK only for the open: a FIFO without a reader fails (ENXIO) instead of
        # blocking the caller until one comes.
        flags = (os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK
                 | (os.O_TRUNC if overwrite else os.O_EXCL))
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._sink = _Sink(os.open(self.path, flags, 0o666))
            os.set_blocking(self._sink.fd, True)
            self._writer = Writer(self._sink, compression=CompressionType.NONE,
                                  chunk_size=chunk_size)
            self._writer.start(profile='ros2', library='gear_dyn_ros')
            for name, data in (metadata or {}).items():
                self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})
            self.flush()
        except BagError:
            raise
        except Exception as exc:  # noqa: B902 - whatever it was, the file must not stay open
            self.closed = True
            self.error = _reason(exc)
            if self._sink is not None:
                self._sink.close()
                self.kept = 'nothing usable (the header could not be written)'
            else:
                self.kept = 'nothing (not opened)'
            raise BagError(f'cannot open {self.path}: {self.error}') from None

    # -- failure handling ---------------------------------------------------------------
    def _checkpoint(self):
        """Remember the state after a complete flush, to close the bag there after an error."""
        w = self._writer
        try:
            state = {'offset': self._sink.pos, 'chunks': len(w._Writer__chunk_indices),
                     'metadata': len(w._Writer__metadata_indexes),
                     'statistics': copy.deepcopy(w._Writer__statistics)}
        except AttributeError:  # another mcap version: no closing after an error
            return
        state.update(messages=self.messages, bytes=self.bytes, first_ns=self.first_ns,
                     last_ns=self.last_ns, sequence=self._sequence,
                     counts={t: i['count'] for t, i in self._topics.items()})
        self._checkpoints.append(state)
        self._thin_checkpoints()

    def _thin_checkpoints(self):
        """
        Keep the newest checkpoints and a ladder of older ones, ever further apart.

        Older checkpoints are kept one per band of distance from the newest (under 16 KiB,
        then bands doubling in width): the oldest in each band, so that each band is
        refilled from the younger ones as the file grows.  A summary of any size thus finds
        a checkpoint not much further back than it needs, and the list stays short.
        """
        cps = self._checkpoints
        newest = cps[-1]['offset']
        keep, bands = [], set()
        for state in cps[:-self.CHECKPOINTS]:
            band = max(0, (newest - state['offset']) // (16 * 1024)).bit_length()
            if band not in bands:
                bands.add(band)
                keep.append(state)
        self._checkpoints = keep + cps[-self.CHECKPOINTS:]

    def _restore(self, state):
        """Cut the file and the writer back to a checkpoint."""
        self._sink.cut(state['offset'])
        w = self._writer
        w._Writer__chunk_indices = w._Writer__chunk_indices[:state['chunks']]
        w._Writer__metadata_indexes = w._Writer__metadata_indexes[:state['metadata']]
        w._Writer__statistics = copy.deepcopy(state['statistics'])
        w._Writer__summary_offsets = []
        # New builders: a change cut short can leave the old ones unusable (a closed buffer),
        # which their own reset does not repair.
        w._Writer__chunk_builder = type(w._Writer__chunk_builder)()
        w._Writer__record_builder = type(w._Writer__record_builder)()
        self.messages, self.bytes = state['messages'], state['bytes']
        self.first_ns, self.last_ns = state['first_ns'], state['last_ns']
        self._sequence = state['sequence']
        for topic, info in self._topics.items():
            info['count'] = state['counts'].get(topic, 0)

    def _fail(self, exc, intact=False):
        """
        End the bag after an error and raise :class:`BagError`.

        ``intact``: the error left the writer consistent (a message that could not be
        encoded), so the bag is closed with everything written so far; otherwise it is cut
        back to the newest checkpoint (complete flush) after which the summary fits, going
        back no more than max(1 MiB, 10 %) of the file; failing that, to the newest
        checkpoint without a summary (or just closed, where the file cannot be cut).
        """
        self.error = _reason(exc)
        done = False
        if intact:
            try:
                self._finish()
                done = True
                self.kept = f'closed with everything written ({self.messages} messages)'
            except Exception:  # noqa: B902 - then as after a write error
                pass
        newest = self._checkpoints[-1]['offset'] if self._checkpoints else 0
        for state in reversed(self._checkpoints if not done else []):
            if newest - state['offset'] > max(self.MAX_LOSS, newest // 10):
                break
            try:
                self._restore(state)
                self._finish()
            except Exception:  # noqa: B902 - try an earlier checkpoint
                continue
            done = True
            self.kept = (f'closed properly at a complete flush ({self.messages} messages, '
                         'summary written)')
            break
        if not done:
            try:
                self._restore(self._checkpoints[-1])
                self.kept = (f'cut back to the last flush ({self.messages} messages) without '
                             'a summary; gear-dyn bag reindex can complete it')
            except Exception:  # noqa: B902 - the file cannot be cut: leave it as it is
                self.kept = ('nothing written, file handle closed' if not self._sink.on_disk
                             else 'file handle closed; the file may end in a torn record')
        self._close_file()
        raise BagError(f'{self.error} writing {self.path}; {self.kept}') from None

    def _close_file(self):
        self.file_bytes = self._sink.size()
        self._sink.close()
        self.closed = True

    def _check_open(self):
        if self.closed:
            raise BagError(f'{self.path} is closed'
                           + (f' after an error: {self.error}' if self.error else ''))

    # -- writing ------------------------------------------------------------------------
    def add_topic(self, topic, msg_type, qos='sensor'):
        """Register a topic of type ``pkg/msg/Type``; returns its channel id."""
        self._check_open()
        if topic in self._channels:
            return self._channels[topic]
        self._torn = True
        try:
            if msg_type not in self._schemas:
                text = message_definition(msg_type)
                encoder = serialize_dynamic(msg_type, text)[msg_type]
                self._schemas[msg_type] = self._writer.register_schema(
                    name=msg_type, encoding='ros2msg', data=text.encode())
                self._encoders[msg_type] = encoder
            cid = self._writer.register_channel(
                topic=topic, message_encoding='cdr', schema_id=self._schemas[msg_type],
                metadata={'offered_qos_profiles': QOS[qos],
                          'topic_type_hash': type_hash(msg_type)})
        except Exception as exc:  # noqa: B902 - a registration touches no file before a flush
            self._fail(exc, intact=not isinstance(exc, OSError))
        self._channels[topic] = cid
        self._topics[topic] = {'type': msg_type, 'count': 0, 'qos': qos}
        self._torn = False
        return cid

    def write(self, topic, message, log_time_ns):
        """Encode and write one message (a dict) with the given log time in ns."""
        self._check_open()
        try:
            data = self._encoders[self._topics[topic]['type']](message)
        except Exception as exc:  # noqa: B902 - the encoder raises many kinds
            self._fail(exc, intact=True)
        self.write_raw(topic, data, log_time_ns)

    def write_raw(self, topic, data, log_time_ns):
        """Write one message already serialized to exact CDR bytes."""
        self._check_open()
        self._torn = True
        try:
            info = self._topics[topic]
            self._writer.add_message(channel_id=self._channels[topic],
                                     log_time=int(log_time_ns), data=data,
                                     publish_time=int(log_time_ns), sequence=self._sequence)
        except Exception as exc:  # noqa: B902 - an OSError, or a bad argument
            self._fail(exc, intact=not isinstance(exc, OSError))
        self._sequence += 1
        info['count'] += 1
        self.messages += 1
        self.bytes += len(data)
        self.first_ns = log_time_ns if self.first_ns is None else min(self.first_ns,
                                                                      log_time_ns)
        self.last_ns = log_time_ns if self.last_ns is None else max(self.last_ns, log_time_ns)
        self._torn = False
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self):
        """Finish the chunk in progress and write everything to the file."""
        self._check_open()
        self._torn = True
        try:
            self._writer.flush()
        except Exception as exc:  # noqa: B902 - the file could not take it
            self._fail(exc)
        self._last_flush = time.monotonic()
        self._checkpoint()
        self._torn = False

    @property
    def size(self):
        """Return the bytes in the file (including what is still buffered while open)."""
        return self.file_bytes if self.closed else self._sink.pos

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

    def _finish(self):
        self._writer.add_metadata('rosbag2', {'serialized_metadata': self._rosbag2_metadata()})
        self._writer.finish()
        self._sink.flush()

    def close(self):
        """
        Write the rosbag2 metadata record, summary and footer; close the file.

        After a change cut short (see the module docstring) the bag is closed at the last
        complete flush instead, and :class:`BagError` says so.
        """
        if self.closed:
            return
        if self._torn:
            self._fail(InterruptedError(errno.EINTR, 'a write was interrupted'))
        try:
            self._finish()
        except Exception as exc:  # noqa: B902 - e.g. the disk filled up
            self._fail(exc)
        self.kept = f'closed ({self.messages} messages)'
        self._close_file()
