"""
ROS 2 bags written without rosbag2 (and without rclpy): a bare MCAP file or a bag directory.

What rosbag2's MCAP storage writes on Jazzy: profile ``ros2``; one schema per type named
``pkg/msg/Type``, encoding ``ros2msg``, with the dependency definitions concatenated; CDR
channels with ``offered_qos_profiles`` (metadata version 9: policies by name) and
``topic_type_hash`` metadata; a ``rosbag2`` metadata record; statistics and summary.
Messages are plain dicts, encoded to exact CDR by :class:`CdrEncoder` from the same message
definitions the schemas hold (rclpy's serializer pads some messages, which strict readers
reject); the sample stream comes already encoded (:func:`point_cloud_cdr`).

Layouts (``layout``): 'mcap', one ``.mcap`` file at ``path``; 'rosbag2', the directory
``ros2 bag record -s mcap`` writes: ``path/`` holding ``<name>_0.mcap`` and
``metadata.yaml`` (the same text as the ``rosbag2`` record, written when the bag is opened,
so a killed recording still has one, and again at the end with the final counts).
Compression (``compression``): 'none' or 'zstd' (MCAP chunk compression, as rosbag2's
``--storage-preset-profile zstd_fast`` does; rosbag2's ``compression_format`` stays empty,
since that names file or message compression, which readers would then undo).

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
import functools
import json
import os
from pathlib import Path
import re
import stat
import struct
import sys
import time

from mcap.writer import CompressionType, Writer
import numpy as np

from ..core.errors import BagError

SEPARATOR = '=' * 80


def qos_yaml(qos, depth=None):
    """
    offered_qos_profiles YAML of a QoS class ('sensor', 'reliable', 'latched'), keep last.

    rosbag2's metadata version 9 format: policies by name, infinite durations as rmw's
    ``RMW_DURATION_INFINITE`` split into sec and nsec; ``depth`` defaults to the class's
    (5 for 'sensor', as rclpy's qos_profile_sensor_data; 10 for 'reliable'; 1 for 'latched').
    """
    reliability, durability, default = {
        'sensor': ('best_effort', 'volatile', 5), 'reliable': ('reliable', 'volatile', 10),
        'latched': ('reliable', 'transient_local', 1)}[qos]
    never = '\n    sec: 9223372036\n    nsec: 854775807\n'
    return (f'- history: keep_last\n  depth: {default if depth is None else depth}\n'
            f'  reliability: {reliability}\n  durability: {durability}\n'
            f'  deadline:{never}  lifespan:{never}  liveliness: automatic\n'
            f'  liveliness_lease_duration:{never}  avoid_ros_namespace_conventions: false\n')


#: offered_qos_profiles of each QoS class at its default depth.
QOS = {name: qos_yaml(name) for name in ('sensor', 'reliable', 'latched')}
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


@functools.lru_cache(maxsize=None)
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


@functools.lru_cache(maxsize=None)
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


#: CDR format and size of each primitive type of the ROS 2 message language.
PRIMITIVES = {'bool': '?', 'byte': 'B', 'char': 'B', 'int8': 'b', 'uint8': 'B', 'int16': 'h',
              'uint16': 'H', 'int32': 'i', 'uint32': 'I', 'int64': 'q', 'uint64': 'Q',
              'float32': 'f', 'float64': 'd'}
_FIELD = re.compile(r'^(?P<type>[A-Za-z_][\w/]*)(?:<=\d+)?(?:\[(?P<bound><=)?(?P<n>\d*)\])?$')


def _type_name(name):
    """Return ``pkg/Type`` for ``pkg/msg/Type`` (the form of ``MSG:`` lines)."""
    parts = name.split('/')
    return f'{parts[0]}/{parts[-1]}' if len(parts) > 1 else name


def _parse_fields(name, body):
    """Fields of one definition: [(name, type, kind, n)] (see :func:`parse_definitions`)."""
    pkg = name.split('/')[0]
    fields = []
    for line in body.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        type_text, _, rest = line.partition(' ')
        rest = rest.strip()
        if not rest or '=' in rest:
            continue  # a constant (NAME=value): not encoded
        m = _FIELD.match(type_text)
        if m is None:
            raise ValueError(f'{name}: cannot parse the field type {type_text!r}')
        typ = m['type']
        if typ == 'Header':
            typ = 'std_msgs/Header'
        elif typ not in PRIMITIVES and typ not in ('string', 'wstring') and '/' not in typ:
            typ = f'{pkg}/{typ}'
        kind = None if '[' not in type_text else (
            'seq' if m['bound'] or not m['n'] else 'fixed')
        fields.append((rest.split()[0], _type_name(typ), kind,
                       int(m['n']) if m['n'] else None))
    return fields


def parse_definitions(msg_type, text):
    """
    Parse a concatenated ros2msg definition into {pkg/Type: [(name, type, kind, n)]}.

    ``type`` is a primitive, 'string' or a 'pkg/Type'; ``kind`` None (one value), 'fixed'
    (exactly ``n``) or 'seq' (a sequence, of at most ``n`` if given).  Constants and
    default values are left out: constants are not encoded, and a dict message gives the
    values it means (a missing field is zero or empty).
    """
    sections = {}
    for i, part in enumerate(text.split(SEPARATOR)):
        name, body = _type_name(msg_type), part
        if i:
            head, _, body = part.lstrip('\n').partition('\n')
            if not head.startswith('MSG: '):
                raise ValueError(f'{msg_type}: definition part {i} has no MSG: line')
            name = _type_name(head[5:].strip())
        sections[name] = _parse_fields(name, body)
    return sections


class CdrEncoder:
    """
    Exact little-endian CDR of one message type, from its ros2msg definition text.

    What rosbag2 and the ROS 2 middlewares write (XCDR1, plain CDR): each primitive aligned
    to its size from the start of the body (after the 4-byte encapsulation header), strings
    as a uint32 length counting the NUL, sequences as a uint32 count (an empty one adds no
    alignment), zero padding.  :meth:`encode` takes nested dicts (a missing field is zero or
    empty) or objects with the fields as attributes; primitive arrays may be lists, numpy
    arrays or, for uint8, bytes.  A value that does not fit its field (wrong type, out of
    range, a fixed array of the wrong length) raises TypeError, ValueError or OverflowError.
    """

    def __init__(self, msg_type, text):
        self.msg_type = _type_name(msg_type)
        self.types = parse_definitions(msg_type, text)
        for fields in self.types.values():
            for _, typ, _, _ in fields:
                if typ not in PRIMITIVES and typ != 'string' and typ not in self.types:
                    raise ValueError(f'{msg_type}: no definition of {typ}')

    def __call__(self, message):
        """Return the CDR bytes of ``message`` (what :meth:`encode` returns)."""
        return self.encode(message)

    def encode(self, message):
        """Return the CDR bytes of ``message`` (a dict or an object)."""
        buf = bytearray(b'\x00\x01\x00\x00')
        self._struct(buf, self.msg_type, message)
        return bytes(buf)

    @staticmethod
    def _align(buf, size):
        buf += b'\x00' * (-(len(buf) - 4) % size)

    def _struct(self, buf, typ, value):
        for name, ftyp, kind, n in self.types[typ]:
            if value is None:
                v = None
            elif isinstance(value, dict):
                v = value.get(name)
            else:
                v = getattr(value, name)
            if kind is None:
                try:
                    self._one(buf, ftyp, v)
                except (TypeError, ValueError, OverflowError) as exc:
                    if ftyp not in PRIMITIVES:
                        raise
                    raise type(exc)(f'{typ}.{name}: {exc}') from None
                continue
            if v is None:
                v = [] if kind == 'seq' else (
                    np.zeros(n, '<' + PRIMITIVES[ftyp]) if ftyp in PRIMITIVES else [None] * n)
            elif isinstance(v, str):
                raise TypeError(f'{typ}.{name}: a string {v[:20]!r} for an array')
            count = len(v)
            if kind == 'fixed' and count != n:
                raise ValueError(f'{typ}.{name}: {count} values, the array holds {n}')
            if kind == 'seq':
                if n is not None and count > n:
                    raise ValueError(f'{typ}.{name}: {count} values, at most {n}')
                self._align(buf, 4)
                buf += struct.pack('<I', count)
            if not count:
                continue
            if ftyp in PRIMITIVES:
                fmt = PRIMITIVES[ftyp]
                self._align(buf, _SIZES[fmt])
                if isinstance(v, (bytes, bytearray, memoryview)) and fmt in 'Bb':
                    buf += v
                    continue
                try:
                    buf += _primitive_array(v, ftyp, fmt)
                except (TypeError, ValueError, OverflowError) as exc:
                    raise type(exc)(f'{typ}.{name}: {exc}') from None
            else:
                for item in v:
                    self._one(buf, ftyp, item)

    def _one(self, buf, typ, value):
        if typ == 'string':
            raw = value if isinstance(value, bytes) else (value or '').encode('utf-8')
            self._align(buf, 4)
            buf += struct.pack('<I', len(raw) + 1) + raw + b'\x00'
        elif typ in PRIMITIVES:
            fmt = PRIMITIVES[typ]
            self._align(buf, _SIZES[fmt])
            buf += _primitive(value, typ, fmt)
        else:
            self._struct(buf, typ, value)


_SIZES = {fmt: struct.calcsize(fmt) for fmt in set(PRIMITIVES.values())}


def _primitive(value, typ, fmt):
    """Little-endian bytes of one primitive value (None: zero), checked against its type."""
    if value is None:
        value = False if fmt == '?' else 0
    if fmt == '?':
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f'{typ}: {value!r} is not a boolean')
        return b'\x01' if value else b'\x00'
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise TypeError(f'{typ}: {value!r} is not a number')
    if fmt in 'fd':
        return struct.pack('<' + fmt, float(value))
    if not isinstance(value, (int, np.integer)):
        raise TypeError(f'{typ}: {value!r} is not an integer')
    try:
        return struct.pack('<' + fmt, int(value))
    except struct.error:
        raise OverflowError(f'{typ}: {value!r} is out of range') from None


def _primitive_array(values, typ, fmt):
    """Little-endian bytes of primitive values of type ``typ``, checked against it."""
    arr = np.asarray(values)
    if fmt == '?':
        if arr.dtype.kind != 'b':
            raise TypeError(f'{typ}: {values[:3]!r}... are not booleans')
        return arr.astype('?').tobytes()
    if fmt in 'fd':
        if arr.dtype.kind not in 'iuf':
            raise TypeError(f'{typ}: {values[:3]!r}... are not numbers')
        return arr.astype('<' + fmt).tobytes()
    if arr.dtype.kind not in 'iu':
        raise TypeError(f'{typ}: {values[:3]!r}... are not integers')
    info = np.iinfo('<' + fmt)
    if arr.min() < info.min or arr.max() > info.max:
        raise OverflowError(f'{typ}: a value is outside [{info.min}, {info.max}]')
    return arr.astype('<' + fmt).tobytes()


def encoder(msg_type):
    """Return the :class:`CdrEncoder` of an installed message type ``pkg/msg/Type``."""
    return CdrEncoder(msg_type, message_definition(msg_type))


#: The PointCloud2 PointField datatype code of FLOAT64.
FLOAT64 = 8
_CLOUD_TEMPLATES = {}


def _cloud_template(names):
    """
    Return the fixed part of the samples' PointCloud2 and where its variable numbers go.

    Everything before ``data`` is the same for every tick but for the stamp, ``width`` and
    ``row_step`` (frame_id and fields fixed), so it is encoded once, by :class:`CdrEncoder`,
    with marker values whose offsets are then looked up; each tick only patches them.
    """
    if names not in _CLOUD_TEMPLATES:
        marks = {'sec': 0x71727374, 'nanosec': 0x75767778, 'width': 0x61626364,
                 'row_step': 0x65666768}
        step = 8 * len(names)
        full = encoder('sensor_msgs/msg/PointCloud2').encode({
            'header': {'stamp': {'sec': marks['sec'], 'nanosec': marks['nanosec']},
                       'frame_id': ''},
            'height': 1, 'width': marks['width'],
            'fields': [{'name': name, 'offset': 8 * i, 'datatype': FLOAT64, 'count': 1}
                       for i, name in enumerate(names)],
            'is_bigendian': False, 'point_step': step, 'row_step': marks['row_step'],
            'data': b'', 'is_dense': True})
        # The end: uint32 data length (0 here), no data, is_dense.
        assert full[-5:] == b'\x00\x00\x00\x00\x01'
        prefix = full[:-5]
        offsets = {key: prefix.index(struct.pack('<I', mark)) for key, mark in marks.items()}
        _CLOUD_TEMPLATES[names] = (prefix, offsets, step)
    return _CLOUD_TEMPLATES[names]


def point_cloud_cdr(stamp, columns):
    """
    Exact CDR bytes of the sensor_msgs/PointCloud2 of a batch of samples.

    ``stamp`` is (sec, nanosec) of the header; ``columns`` a sequence of (field name,
    values) of equal length, written as FLOAT64 fields in that order (little endian,
    ``point_step`` 8 bytes a field, height 1, width the number of samples, dense).  Values
    are converted to float64 (integer contact states too).
    """
    prefix, at, step = _cloud_template(tuple(name for name, _ in columns))
    n = len(columns[0][1]) if columns else 0
    head = len(prefix) + 4
    # One buffer, the columns written straight into it (no block copied in).
    buf = bytearray(head + step * n + 1)
    buf[:len(prefix)] = prefix
    struct.pack_into('<iI', buf, at['sec'], *stamp)
    struct.pack_into('<I', buf, at['width'], n)
    struct.pack_into('<I', buf, at['row_step'], step * n)
    struct.pack_into('<I', buf, len(prefix), step * n)
    if columns:
        block = np.frombuffer(buf, dtype='<f8', count=n * len(columns),
                              offset=head).reshape(n, len(columns))
        for i, (_, values) in enumerate(columns):
            block[:, i] = values
        del block  # release the export before the buffer is copied
    buf[-1] = 1
    return bytes(buf)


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
    path : output ``.mcap`` file, or the bag directory for ``layout`` 'rosbag2' (parent
        folders are created).
    metadata : {name: {key: str}} MCAP metadata records (e.g. the model configuration).
    flush_period : wall seconds between forced chunk flushes.
    chunk_size : bytes after which a chunk is finished anyway.
    overwrite : replace an existing bag (else :class:`BagError` if ``path`` exists).  A bag
        directory is replaced only if it holds nothing but ``metadata.yaml`` and ``.mcap``
        files (those are removed; anything else is refused, never deleted).
    compression : 'none' or 'zstd' (chunk compression).
    layout : 'mcap' (a bare file) or 'rosbag2' (a bag directory; see the module docstring).

    ``messages`` and ``bytes`` (message data) count what the bag holds; after a failure
    they are those of the file as it was closed.  ``error`` is None or the reason of the
    failure, ``kept`` says what the file holds then.  ``file`` is the ``.mcap`` file (``path``
    itself for a bare file).
    """

    LAYOUTS = ('mcap', 'rosbag2')
    COMPRESSIONS = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD}

    CHECKPOINTS = 3
    MAX_LOSS = 1 << 20

    def __init__(self, path, metadata=None, flush_period=1.0, chunk_size=4 * 1024 * 1024,
                 overwrite=True, compression='none', layout='mcap'):
        if layout not in self.LAYOUTS or compression not in self.COMPRESSIONS:
            raise BagError(f'layout {layout!r} or compression {compression!r} unknown; '
                           f'allowed: {self.LAYOUTS}, {tuple(self.COMPRESSIONS)}')
        self.path = Path(path)
        self.layout = layout
        self.compression = compression
        self.file = self.path / f'{self.path.name}_0.mcap' if layout == 'rosbag2' else self.path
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
            if layout == 'rosbag2':
                self._make_directory(overwrite)
            self._sink = _Sink(os.open(self.file, flags, 0o666))
            os.set_blocking(self._sink.fd, True)
            self._writer = Writer(self._sink, compression=self.COMPRESSIONS[compression],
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

    # -- the bag directory ---------------------------------------------------------------
    def _make_directory(self, overwrite):
        """Create the bag directory; with ``overwrite``, empty an existing bag directory."""
        try:
            os.mkdir(self.path)
            return
        except FileExistsError:
            if not overwrite:
                raise BagError(f'cannot open {self.path}: exists') from None
        if not self.path.is_dir() or self.path.is_symlink():
            raise BagError(f'cannot open {self.path}: exists and is not a bag directory')
        entries = list(self.path.iterdir())
        others = [e.name for e in entries if not (e.is_file() and (
            e.name == 'metadata.yaml' or e.suffix == '.mcap'))]
        if others:
            raise BagError(f'cannot open {self.path}: not replaced, it holds more than a bag '
                           f'({", ".join(sorted(others)[:3])})')
        for entry in entries:
            entry.unlink()

    def _write_directory_metadata(self):
        """Write ``metadata.yaml`` of a bag directory (whole or not at all: tmp + rename)."""
        if self.layout != 'rosbag2':
            return
        tmp = self.path / '.metadata.yaml.tmp'
        with open(tmp, 'w') as fh:
            fh.write(self._rosbag2_metadata())
        os.replace(tmp, self.path / 'metadata.yaml')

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
        try:
            self._write_directory_metadata()
        except OSError as exc:
            self.kept += f'; metadata.yaml not written ({_reason(exc)})'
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
    def add_topic(self, topic, msg_type, qos='sensor', depth=None):
        """
        Register a topic of type ``pkg/msg/Type``; returns its channel id.

        ``qos`` and ``depth`` give the offered QoS profile recorded with it (:func:`qos_yaml`).
        """
        self._check_open()
        if topic in self._channels:
            return self._channels[topic]
        self._torn = True
        try:
            if msg_type not in self._schemas:
                text = message_definition(msg_type)
                cdr = CdrEncoder(msg_type, text)
                self._schemas[msg_type] = self._writer.register_schema(
                    name=msg_type, encoding='ros2msg', data=text.encode())
                self._encoders[msg_type] = cdr
            cid = self._writer.register_channel(
                topic=topic, message_encoding='cdr', schema_id=self._schemas[msg_type],
                metadata={'offered_qos_profiles': qos_yaml(qos, depth),
                          'topic_type_hash': type_hash(msg_type)})
        except Exception as exc:  # noqa: B902 - a registration touches no file before a flush
            self._fail(exc, intact=not isinstance(exc, OSError))
        self._channels[topic] = cid
        self._topics[topic] = {'type': msg_type, 'count': 0, 'qos': qos_yaml(qos, depth)}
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
        self.write_raw_many(((topic, data, log_time_ns),))

    def write_raw_many(self, records):
        """
        Write messages already serialized to exact CDR bytes, in one pass.

        ``records``: (topic, data, log_time_ns) tuples, in order.  What a tick of sim_node
        writes; the periodic flush is checked once, after them all.
        """
        self._check_open()
        if not records:
            return
        self._torn = True
        add = self._writer.add_message
        channels, topics = self._channels, self._topics
        first, last = self.first_ns, self.last_ns
        for topic, data, log_time_ns in records:
            t = int(log_time_ns)
            try:
                info = topics[topic]
                add(channel_id=channels[topic], log_time=t, data=data, publish_time=t,
                    sequence=self._sequence)
            except Exception as exc:  # noqa: B902 - an OSError, or a bad argument
                self.first_ns, self.last_ns = first, last
                self._fail(exc, intact=not isinstance(exc, OSError))
            self._sequence += 1
            info['count'] += 1
            self.messages += 1
            self.bytes += len(data)
            first = t if first is None or t < first else first
            last = t if last is None or t > last else last
        self.first_ns, self.last_ns = first, last
        self._torn = False
        if time.monotonic() - self._last_flush >= self.flush_period:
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
        try:
            self._write_directory_metadata()
        except OSError as exc:
            self._fail(exc)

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
                 f'  message_count: {self.messages}',
                 '  topics_with_message_count:' + ('' if self._topics else ' []')]
        for topic, info in self._topics.items():
            qos = info['qos'].replace('\n', '\n          ').rstrip()
            lines += ['    - topic_metadata:', f'        name: {topic}',
                      f"        type: {info['type']}", '        serialization_format: cdr',
                      f'        offered_qos_profiles:\n          {qos}',
                      f"        type_description_hash: {type_hash(info['type'])}",
                      f"      message_count: {info['count']}"]
        lines += ['  compression_format: ""', '  compression_mode: ""',
                  '  relative_file_paths:', f'    - {self.file.name}',
                  '  files:', f'    - path: {self.file.name}',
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
        try:
            self._write_directory_metadata()
        except OSError as exc:
            self.error = _reason(exc)
            self.kept += f'; metadata.yaml not written ({self.error})'
            raise BagError(f'{self.error} writing {self.path}/metadata.yaml; the .mcap file is '
                           'complete') from None
