"""
Read sim_node bags without ROS: streaming, in log-time order, past damage.

A bag is a bare ROS 2 MCAP file or a rosbag2 bag directory (``metadata.yaml`` and its
``.mcap`` files, as ``ros2 bag record -s mcap`` and sim_node's ``record.format: rosbag2``
write it): the files named by ``relative_file_paths`` are read in order (without a
``metadata.yaml``, a recording killed before it was written, the directory's ``.mcap``
files by name).

:class:`SimBagStream` parses the file record by record with its own MCAP reader, so that one
bad record costs only itself: a chunk is used only after its CRC has been checked, a record
that does not parse is skipped by looking for the next intact chunk, and every region
skipped (a corrupt chunk, garbage, a cut-off end, an undecodable message) is listed in
``damaged`` with its byte range and the log-time range it lost (None where unknown).
Messages go out in log-time order, within a reorder window of :data:`REORDER` messages
(sim_node writes in time order, so for its bags the order is exact), as events: model
configurations, annotations (any text), commands, and the samples in blocks of bounded
size.  Memory does not grow with the bag's length.  Samples come from the batched stream
(``~/samples``, sensor_msgs/PointCloud2: every signal of a tick in one message, the fields
found by name in the message's own layout, any datatype and byte order), or, in bags written
before it, from the four std_msgs/Float64MultiArray streams of (t, value) pairs, aligned on
the DTE stream's times.  Both are decoded straight from their CDR bytes with numpy, which
also reads bags written by other writers.

:func:`read_sim_bag` gathers everything into one :class:`SimBagData` (small bags, tests).

Which topics are read, and their types, come from sim_node's table
(:data:`gear_dyn_ros.core.streams.TOPICS` and :data:`~gear_dyn_ros.core.streams.
LEGACY_STREAMS`); a bag that cannot be read at all raises
:class:`~gear_dyn_ros.core.errors.BagError`.
"""

from collections import deque, namedtuple
from dataclasses import dataclass, field
import heapq
import json
import math
import os
from pathlib import Path
import re
import struct
import zlib

import numpy as np
import yaml

from ..core.errors import BagError
from ..core.streams import LEGACY_STREAMS, SAMPLE_FIELDS, TOPICS
from ..core.timebase import from_ns

MAGIC = b'\x89MCAP0\r\n'
#: The batched sample stream, by the last segment of its topic (sim_node's table,
#: :data:`gear_dyn_ros.core.streams.TOPICS`).
SAMPLES = TOPICS['samples'].suffix
#: The legacy per-signal sample streams, by topic suffix; each is also the name of its signal
#: (the field name in the batched stream).
STREAMS = tuple(t.suffix for t in LEGACY_STREAMS)
DTE, RATE, CONTACT = (t.suffix for t in LEGACY_STREAMS[:3])
CONFIG, NOTES, CMD = (TOPICS[k].suffix for k in ('config', 'annotations', 'cmd'))
#: Signals aligned on the DTE samples' times: the other signals analyzed.
ALIGNED = tuple(t.suffix for t in LEGACY_STREAMS if t.analyzed and t.suffix != DTE)
#: Signals decoded (the others are only counted).
DECODED = (DTE,) + ALIGNED
#: Signals only counted (their fields are checked, not converted).
COUNTED = tuple(k for k in STREAMS if k not in DECODED)
#: Field of the batched stream holding the sample times.
TIME_FIELD = SAMPLE_FIELDS[0].path
#: Every topic the reader takes, by suffix: the sample streams and the other analyzed ones.
KEYS = (SAMPLES,) + STREAMS + tuple(t.suffix for t in TOPICS.values()
                                    if t.analyzed and t.key != 'samples')
#: Message type expected on each of them.
EXPECTED = {t.suffix: t.msg_type for t in (*TOPICS.values(), *LEGACY_STREAMS)
            if t.suffix in KEYS}
#: Messages held back to put them in log-time order.
REORDER = 64
#: Samples per block of aligned samples (a block may be one message longer).
BATCH = 1 << 14
#: Samples the DTE stream may run ahead of a stream that stopped before it waits no more.
LAG = 1 << 17
#: Largest record read into memory (bytes).
MAX_RECORD = 1 << 30
#: Bytes read at a time while looking for the next intact record.
SCAN = 1 << 22

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
SUMMARY_OPS = (OP_FOOTER, OP_SCHEMA, OP_CHANNEL, 0x08, 0x0A, 0x0B, 0x0D, 0x0E)

Block = namedtuple('Block', 't dte rate contact')
Block.__doc__ = 'Aligned samples: times (s), DTE (m), its rate (m/s), contact state (NaN: none).'
Channel = namedtuple('Channel', 'topic schema encoding')


def _align(pos, n):
    return pos + (-pos % n)


def _encapsulation(data):
    if len(data) < 8:
        raise ValueError('message too short')
    if data[1] not in (0, 1):
        raise ValueError(f'unsupported CDR encapsulation {bytes(data[:2]).hex()}')
    return '<' if data[1] == 1 else '>'


def decode_float64_multiarray(data):
    """Decode a std_msgs/Float64MultiArray CDR message into its float64 data array."""
    e = _encapsulation(data)
    body = memoryview(data)[4:]
    (n_dims,) = struct.unpack_from(e + 'I', body, 0)
    if 4 + 12 * n_dims > len(body):
        raise ValueError(f'layout of {n_dims} dimensions runs past the message')
    pos = 4
    for _ in range(n_dims):
        (length,) = struct.unpack_from(e + 'I', body, pos)
        pos = _align(pos + 4 + length, 4) + 8
        if pos > len(body):
            raise ValueError('layout runs past the message')
    pos += 4
    (n,) = struct.unpack_from(e + 'I', body, pos)
    pos = _align(pos + 4, 8) if n else pos + 4
    if pos + 8 * n > len(body):
        raise ValueError('data array runs past the message')
    return np.frombuffer(body, dtype=e + 'f8', count=n, offset=pos)


#: numpy type of each PointField datatype (sensor_msgs/PointField constants).
POINT_TYPES = {1: 'i1', 2: 'u1', 3: 'i2', 4: 'u2', 5: 'i4', 6: 'u4', 7: 'f4', 8: 'f8'}


def _cdr_text(body, pos, e):
    """Read a CDR string at ``pos`` (aligned to 4 first); returns (text, next position)."""
    pos = _align(pos, 4)
    (length,) = struct.unpack_from(e + 'I', body, pos)
    if pos + 4 + length > len(body):
        raise ValueError('string runs past the message')
    raw = bytes(body[pos + 4:pos + 4 + max(length - 1, 0)])
    return raw.decode('utf-8', 'replace'), pos + 4 + length


def decode_point_cloud(data, names=None, skip=()):
    """
    Decode a sensor_msgs/PointCloud2 CDR message into (stamp (s), {field: float64 array}).

    Fields are found by name in the message's own layout (any offset, datatype and byte
    order; a field with ``count`` > 1 gives its first element); ``names`` picks the fields
    returned (default all); those also in ``skip`` are checked like the others but not
    converted (their value is None).  Raises ValueError when the layout does not fit the
    data.
    """
    e = _encapsulation(data)
    body = memoryview(data)[4:]
    sec, nanosec = struct.unpack_from(e + 'iI', body, 0)
    _, pos = _cdr_text(body, 8, e)
    pos = _align(pos, 4)
    height, width, n_fields = struct.unpack_from(e + 'III', body, pos)
    pos += 12
    if n_fields > 1024:
        raise ValueError(f'{n_fields} point fields')
    layout = {}
    for _ in range(n_fields):
        name, pos = _cdr_text(body, pos, e)
        pos = _align(pos, 4)
        (offset,) = struct.unpack_from(e + 'I', body, pos)
        datatype = body[pos + 4]
        pos = _align(pos + 5, 4)
        (count,) = struct.unpack_from(e + 'I', body, pos)
        pos += 4
        layout[name] = (offset, datatype, count)
    bigendian = bool(body[pos])
    pos = _align(pos + 1, 4)
    point_step, row_step, size = struct.unpack_from(e + 'III', body, pos)
    pos += 12
    if pos + size > len(body):
        raise ValueError('point data run past the message')
    n = height * width
    if n and (point_step * width > row_step or row_step * height > size):
        raise ValueError(f'{height} x {width} points of {point_step} bytes do not fit '
                         f'{size} bytes (row_step {row_step})')
    blob = body[pos:pos + size]
    # Rows that follow each other without padding read as one strided column.
    dense = height <= 1 or row_step == point_step * width
    out = {}
    for name in (layout if names is None else [k for k in names if k in layout]):
        offset, datatype, count = layout[name]
        if datatype not in POINT_TYPES:
            raise ValueError(f'field {name}: unknown datatype {datatype}')
        dt = np.dtype(('>' if bigendian else '<') + POINT_TYPES[datatype])
        if count < 1 or offset + dt.itemsize > point_step:
            raise ValueError(f'field {name} (offset {offset}) runs past its point')
        if name in skip:
            out[name] = None
        elif not n:
            out[name] = np.zeros(0)
        elif dense:  # one copy, straight into native float64
            out[name] = np.ndarray((n,), dt, blob, offset, (point_step,)).astype(float)
        else:
            out[name] = np.concatenate([
                np.ndarray((width,), dt, blob, offset + r * row_step, (point_step,))
                for r in range(height)]).astype(float)
    return sec + nanosec * 1e-9, out


def decode_string(data, errors='strict'):
    """Decode a std_msgs/String CDR message (``errors`` as for ``bytes.decode``)."""
    e = _encapsulation(data)
    (length,) = struct.unpack_from(e + 'I', data, 4)
    if 8 + length > len(data):
        raise ValueError('string runs past the message')
    return bytes(data[8:8 + max(length - 1, 0)]).decode('utf-8', errors)


def _topic_key(topic):
    for key in KEYS:
        if topic.rstrip('/').endswith('/' + key):
            return key
    return None


def _type_name(name):
    return name.replace('/msg/', '/')


class _Bad(Exception):
    """A record that cannot be used; ``framed``: its length is trustworthy."""

    def __init__(self, reason, times=None, framed=False):
        super().__init__(reason)
        self.times = times
        self.framed = framed


def _string(buf, pos):
    (n,) = struct.unpack_from('<I', buf, pos)
    if pos + 4 + n > len(buf):
        raise struct.error('string runs past its record')
    return bytes(buf[pos + 4:pos + 4 + n]).decode('utf-8', 'replace'), pos + 4 + n


def _parse_inner(op, rec):
    """Parse a schema, channel or message record into a tuple; struct.error when malformed."""
    if op == OP_SCHEMA:
        (sid,) = struct.unpack_from('<H', rec, 0)
        name, _ = _string(rec, 2)
        return ('schema', sid, name)
    if op == OP_CHANNEL:
        cid, sid = struct.unpack_from('<HH', rec, 0)
        topic, pos = _string(rec, 4)
        encoding, _ = _string(rec, pos)
        return ('channel', cid, Channel(topic, sid, encoding))
    if op == OP_MESSAGE:
        cid, _, log_ns = struct.unpack_from('<HIQ', rec, 0)
        return ('message', cid, log_ns, rec[22:])
    return None


def _decompress(compression, records, size, times):
    if compression == b'':
        if size != len(records):
            raise _Bad(f'chunk says {size} bytes, holds {len(records)}', times, True)
        return records
    if size > MAX_RECORD:
        raise _Bad(f'chunk of {size} bytes uncompressed is too large', times, True)
    try:
        if compression == b'zstd':
            import zstandard
            data = zstandard.ZstdDecompressor().decompress(bytes(records),
                                                           max_output_size=size)
        elif compression == b'lz4':
            import lz4.frame
            data = lz4.frame.decompress(bytes(records))
        else:
            raise _Bad(f'unsupported compression {compression!r}', times, True)
    except ImportError as exc:
        raise _Bad(f'{compression.decode()} compression needs {exc.name}', times, True) from None
    except _Bad:
        raise
    except Exception as exc:  # noqa: B902 - the decompressors raise their own types
        raise _Bad(f'{compression.decode()} data do not decompress ({exc})', times, True) from None
    if len(data) != size:
        raise _Bad(f'chunk decompresses to {len(data)} bytes, says {size}', times, True)
    return memoryview(data)


def parse_chunk(content):
    """
    Check and parse a chunk record's content; returns the parsed inner records.

    Raises :class:`_Bad` when its lengths disagree (``framed`` False), or when its CRC,
    compression or inner records are wrong (``framed`` True: the record's length holds).
    """
    if len(content) < 40:
        raise _Bad('chunk record too short')
    start, end, size, crc, clen = struct.unpack_from('<QQQII', content, 0)
    times = (start, end)
    if 40 + clen > len(content):
        raise _Bad('chunk header runs past the record', times)
    compression = bytes(content[32:32 + clen])
    (rlen,) = struct.unpack_from('<Q', content, 32 + clen)
    if 40 + clen + rlen != len(content):
        raise _Bad('chunk lengths disagree', times)
    data = _decompress(compression, memoryview(content)[40 + clen:], size, times)
    if crc and zlib.crc32(data) != crc:
        raise _Bad('chunk CRC mismatch', times, True)
    out, pos, n = [], 0, len(data)
    try:
        while pos < n:
            op, length = struct.unpack_from('<BQ', data, pos)
            end_pos = pos + 9 + length
            if end_pos > n:
                raise struct.error('a record runs past its chunk')
            if op == OP_MESSAGE and length < 22:
                raise struct.error('message record too short')
            item = _parse_inner(op, data[pos + 9:end_pos])
            if item is not None:
                out.append(item)
            pos = end_pos
    except struct.error as exc:
        raise _Bad(f'chunk records malformed ({exc})', times, True) from None
    return out


class _Scanner:
    """
    The records of one MCAP file in file order; damage recorded, skipped, resynchronized.

    :meth:`items` yields ('channel', id, Channel), ('message', log_ns, channel id, data),
    ('metadata', name, dict) and ('damage', entry) tuples.
    """

    def __init__(self, fh, size):
        self.fh = fh
        self.size = size
        self.schemas = {}
        self.channels = {}
        self.last_ns = None
        self.open = []
        self.unchunked = False
        self.orphans = 0
        self.ended = ''
        #: Byte offset of the record being read (progress).
        self.pos = 0

    def _read(self, pos, n):
        self.fh.seek(pos)
        return self.fh.read(n)

    def _record(self, pos, n):
        """
        Return the ``n`` bytes of a record's content at ``pos``.

        Read, not memory-mapped: a mapped file that another program cuts short (a recorder
        truncating to its last checkpoint after a full disk) ends the reader with SIGBUS,
        where a read is just short and reported as damage.
        """
        return self._read(pos, n)

    def _damage(self, start, end, reason, times=None):
        """Return a damage entry for bytes start..end; times (ns) where known and plausible."""
        entry = {'reason': reason, 'byte_start': start, 'byte_end': end, 't_start': None,
                 't_end': None}
        hour = 3600 * 10 ** 9
        if times is not None and times[0] <= times[1] and times[1] - times[0] <= hour and (
                self.last_ns is None or abs(times[0] - self.last_ns) <= hour):
            entry['t_start'], entry['t_end'] = from_ns(times[0]), from_ns(times[1])
        else:
            if self.last_ns is not None:
                entry['t_start'] = from_ns(self.last_ns)
            self.open.append(entry)
        return ('damage', entry)

    def preload_summary(self):
        """Learn the schemas and channels from an intact summary section, if there is one."""
        size = self.size
        if size < 8 + 29 + 8:
            return
        tail = self._read(size - 8 - 29, 29 + 8)
        if len(tail) != 37 or tail[29:] != MAGIC or tail[0] != OP_FOOTER:
            return
        (length,) = struct.unpack_from('<Q', tail, 1)
        start, _, crc = struct.unpack_from('<QQI', tail, 9)
        footer = size - 8 - 29
        if length != 20 or not 8 < start < footer or footer - start > 64 * 1024 * 1024:
            return
        data = self._read(start, footer - start + 9 + 16)
        if crc and zlib.crc32(data) != crc:
            return
        pos, n, found = 0, footer - start, []
        try:
            while pos < n:
                op, length = struct.unpack_from('<BQ', data, pos)
                if pos + 9 + length > n:
                    return
                if op in (OP_SCHEMA, OP_CHANNEL):
                    found.append(_parse_inner(op, memoryview(data)[pos + 9:pos + 9 + length]))
                pos += 9 + length
        except struct.error:
            return
        for item in found:
            if item[0] == 'schema':
                self.schemas.setdefault(item[1], item[2])
            else:
                self.channels.setdefault(item[1], item[2])

    def _plausible(self, pos, head=None):
        """Whether a record that can be trusted starts at ``pos`` (``head``: its bytes)."""
        if head is None or len(head) < 64:
            head = self._read(pos, 64)
        if len(head) < 9:
            return False
        op, length = struct.unpack_from('<BQ', head, 0)
        if op == OP_DATA_END:
            # Only where the summary section or the closing magic follows.
            after = self._read(pos + 13, 9)
            return length == 4 and (after[:8] == MAGIC and pos + 21 == self.size or len(
                after) == 9 and after[0] in SUMMARY_OPS and struct.unpack_from(
                    '<Q', after, 1)[0] <= self.size - pos - 22)
        if pos + 9 + length > self.size or length > MAX_RECORD:
            return False
        if op == OP_CHUNK:
            if length < 40 or len(head) < 9 + 40:
                return False
            start, end, _, _, clen = struct.unpack_from('<QQQII', head, 9)
            if clen > 4 or start > end or 9 + 40 + clen > len(head):
                return False
            if bytes(head[41:41 + clen]) not in (b'', b'zstd', b'lz4'):
                return False
            (rlen,) = struct.unpack_from('<Q', head, 41 + clen)
            if 40 + clen + rlen != length:
                return False
            try:
                parse_chunk(self._read(pos + 9, length))
            except _Bad:
                return False
            return True
        if op == OP_MESSAGE and self.unchunked and 22 <= length <= 1 << 26 and len(head) >= 31:
            cid, _, log_ns = struct.unpack_from('<HIQ', head, 9)
            day = 86400 * 10 ** 9
            return cid in self.channels and (self.last_ns is None
                                             or abs(log_ns - self.last_ns) <= day)
        return False

    def _resync(self, start):
        """Offset of the next trustworthy record at or after ``start``, or None."""
        pattern = re.compile(b'[\x05\x06\x0f]' if self.unchunked else b'[\x06\x0f]')
        pos = start
        while pos < self.size:
            buf = self._read(pos, SCAN)
            if not buf:
                break
            view = memoryview(buf)
            for m in pattern.finditer(buf):
                i = m.start()
                if self._plausible(pos + i, view[i:i + 64]):
                    return pos + i
            pos += len(buf)
        return None

    def _message(self, cid, log_ns, data):
        if cid not in self.channels:
            self.orphans += 1
            return None
        if self.open:
            for entry in self.open:
                entry['t_end'] = from_ns(log_ns)
            self.open.clear()
        self.last_ns = log_ns if self.last_ns is None else max(self.last_ns, log_ns)
        return ('message', log_ns, cid, data)

    def _inner(self, item):
        if item[0] == 'schema':
            self.schemas[item[1]] = item[2]
            return None
        if item[0] == 'channel':
            self.channels[item[1]] = item[2]
            return item
        return self._message(item[1], item[2], item[3])

    def items(self):
        """Yield the file's items in file order (see the class docstring)."""
        size = self.size
        for cid, ch in self.channels.items():
            yield ('channel', cid, ch)
        pos = 8
        if self._read(0, 8) != MAGIC:
            nxt = self._resync(0)
            yield self._damage(0, size if nxt is None else nxt,
                               'the file does not start with the MCAP magic')
            if nxt is None:
                return
            pos = nxt
        while True:
            self.pos = pos
            if pos >= size:
                self.ended = 'cut'
                yield self._damage(size, size, 'the file ends without its summary (the '
                                   'recording was cut off; what came after is missing)')
                return
            head = self._read(pos, 9)
            if len(head) < 9:
                self.ended = 'cut'
                yield self._damage(pos, size, 'the file ends inside a record header')
                return
            op, length = struct.unpack('<BQ', head)
            end = pos + 9 + length
            if op in (OP_DATA_END, OP_FOOTER) and end <= size and length in (4, 20):
                self.ended = 'data end'
                return
            bad = None
            if not (1 <= op <= 0x0F or op >= 0x80):
                bad = _Bad(f'unknown record type 0x{op:02x}')
            elif end > size:
                times = None
                if op == OP_CHUNK:
                    fixed = self._read(pos + 9, 16)
                    times = struct.unpack('<QQ', fixed) if len(fixed) == 16 else None
                bad = _Bad(f'a record of {length} bytes runs past the end of the file',
                           times)
            elif length > MAX_RECORD:
                bad = _Bad(f'a record of {length} bytes is too large to read')
            if bad is None:
                content = self._record(pos + 9, length)
                try:
                    if op == OP_CHUNK:
                        items = [self._inner(item) for item in parse_chunk(content)]
                        yield from (item for item in items if item is not None)
                    elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                        try:
                            item = _parse_inner(op, memoryview(content))
                        except struct.error as exc:
                            raise _Bad(f'malformed record ({exc})', None, True) from None
                        self.unchunked |= op == OP_MESSAGE
                        item = self._inner(item)
                        if item is not None:
                            yield item
                    elif op == OP_METADATA:
                        yield ('metadata',) + self._metadata(content)
                except _Bad as exc:
                    bad = exc
                else:
                    pos = end
                    continue
            if bad.framed:
                yield self._damage(pos, end, str(bad), bad.times)
                pos = end
                continue
            nxt = self._resync(pos + 1)
            if nxt is None:
                self.ended = 'cut'
            yield self._damage(pos, size if nxt is None else nxt, str(bad), bad.times)
            if nxt is None:
                return
            pos = nxt

    @staticmethod
    def _metadata(content):
        try:
            name, pos = _string(content, 0)
            (n,) = struct.unpack_from('<I', content, pos)
            pos += 4
            end = pos + n
            data = {}
            while pos < end:
                key, pos = _string(content, pos)
                value, pos = _string(content, pos)
                data[key] = value
        except struct.error as exc:
            raise _Bad(f'malformed metadata record ({exc})', None, True) from None
        return name, data


class _Aligner:
    """The DTE stream's samples with the rate and contact state at the same times."""

    def __init__(self):
        keys = DECODED
        self.queues = {k: deque() for k in keys}
        self.queued = dict.fromkeys(keys, 0)
        self.last = dict.fromkeys(keys, -math.inf)
        self.expected = set()
        self.out = []
        self.out_n = 0
        self.unmatched = 0

    def push_block(self, t, dte, rate, contact):
        """Take samples that came aligned (the batched stream): they go out as they are."""
        self.out.append((t, dte, rate, contact))
        self.out_n += t.size

    def push(self, key, t, v):
        self.queues[key].append((np.array(t, dtype=float), np.array(v, dtype=float)))
        self.queued[key] += t.size
        self.last[key] = float(t[-1])

    def _drop(self, key):
        bt, _ = self.queues[key].popleft()
        self.queued[key] -= bt.size
        return bt.size

    def _match(self, key, t):
        q = self.queues[key]
        while q and q[0][0][-1] < t[0]:
            self.unmatched += self._drop(key)
        if q:
            bt, bv = q[0]
            if bt.size == t.size and bt[0] == t[0] and bt[-1] == t[-1] and np.array_equal(bt, t):
                self._drop(key)
                return bv
        vals = np.full(t.size, np.nan)
        while q and q[0][0][0] <= t[-1]:
            bt, bv = q[0]
            idx = np.searchsorted(t, bt)
            ok = idx < t.size
            ok[ok] = t[idx[ok]] == bt[ok]
            vals[idx[ok]] = bv[ok]
            if bt[-1] <= t[-1]:
                self._drop(key)
                self.unmatched += int(bt.size - np.count_nonzero(ok))
            else:
                keep = bt > t[-1]
                self.unmatched += int(np.count_nonzero(~keep & ~ok))
                q[0] = (bt[keep], bv[keep])
                self.queued[key] -= int(bt.size - np.count_nonzero(keep))
                break
        return vals

    def _ready(self, final):
        q = self.queues[DTE]
        while q:
            t, v = q[0]
            if not final and self.queued[DTE] <= LAG and any(
                    k in self.expected and self.last[k] < t[-1] for k in ALIGNED):
                break
            self._drop(DTE)
            self.out.append((t, v, self._match(RATE, t), self._match(CONTACT, t)))
            self.out_n += t.size
        for k in ALIGNED:
            while self.queued[k] > 2 * LAG:
                self.unmatched += self._drop(k)

    def blocks(self, flush=False, final=False):
        """Yield a :class:`Block` when enough samples are aligned (any, with ``flush``)."""
        self._ready(final)
        if self.out and (flush or final or self.out_n >= BATCH):
            parts, self.out, self.out_n = self.out, [], 0
            if len(parts) == 1:  # one message's samples: as they are, no copy
                yield Block(*parts[0])
            else:
                yield Block(*(np.concatenate([p[i] for p in parts]) for i in range(4)))


def bag_files(path):
    """
    Return the MCAP files of a bag: ``[path]`` for a file, a bag directory's files in order.

    A directory's ``metadata.yaml`` (rosbag2's format) names them (``relative_file_paths``,
    storage ``mcap``); without one (a recording killed before it was written) its ``.mcap``
    files are taken in name order.  Raises :class:`BagError` for a directory without a
    bag, a ``metadata.yaml`` that cannot be read, another storage, or a missing file.
    """
    path = Path(path)
    if not path.is_dir():
        return [path]
    meta = path / 'metadata.yaml'
    if not meta.exists():
        files = sorted(p for p in path.iterdir() if p.suffix == '.mcap' and p.is_file())
        if not files:
            raise BagError(f'{path}: is a folder without a bag (no metadata.yaml, no .mcap '
                           'file)')
        return files
    try:
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
        storage = info.get('storage_identifier', '')
        names = [str(name) for name in info['relative_file_paths']]
    except OSError as exc:
        raise BagError(f'{meta}: cannot read ({exc.strerror})') from None
    except (yaml.YAMLError, KeyError, TypeError, AttributeError) as exc:
        raise BagError(f'{meta}: not a rosbag2 metadata file ({type(exc).__name__}: '
                       f'{exc})') from None
    if storage != 'mcap':
        raise BagError(f'{path}: storage {storage!r}; only mcap bags are read (convert with '
                       'ros2 bag convert)')
    if info.get('compression_mode', '') not in ('', None):
        raise BagError(f"{path}: rosbag2 {info['compression_mode']} compression "
                       f"({info.get('compression_format')}) is not read; decompress it with "
                       'ros2 bag convert')
    files = [path / Path(name).name for name in names]
    missing = [f.name for f in files if not f.is_file()]
    if missing or not files:
        raise BagError(f'{path}: metadata.yaml names ' + (
            f'{", ".join(missing)}, not in the folder' if missing else 'no files'))
    return files


class SimBagStream:
    """
    One pass over a sim_node bag as events, in log-time order (see :meth:`events`).

    After the pass: ``damaged`` (dicts: reason, byte_start, byte_end, t_start, t_end in
    log time s, None where unknown; topic for a message), ``problems`` (other reasons the
    content is incomplete: messages of unknown channels, streams of the wrong type),
    ``warnings``, ``topics`` (message count of every topic read), ``present`` (streams with
    samples), ``expected`` (streams with a channel), ``last_sample`` (time of the last DTE
    sample, s), ``size`` (bytes, all files), ``files`` (the MCAP files read: the bag itself,
    or a bag directory's; a damage entry of a directory's file names it as ``file``).
    """

    def __init__(self, path):
        self.path = Path(path)
        self.files = []
        self.damaged = []
        self.problems = []
        self.warnings = []
        self.topics = {}
        self.present = set()
        self.expected = set()
        self.ignored = {}
        self.namespace = None
        self.last_sample = None
        self.size = 0
        self._keys = {}
        self._aligner = _Aligner()
        self._scanner = None
        self._last_batch = -math.inf
        self._sizes = {}
        self._done = 0

    @property
    def total_bytes(self):
        """Bytes of all the bag's files (known once :meth:`events` has started)."""
        return sum(p.stat().st_size for p in self.files) if self.files else 0

    @property
    def bytes_done(self):
        """Bytes read so far, all files (for a progress display)."""
        return self._done + (self._scanner.pos if self._scanner is not None else 0)

    def _classify(self, cid, ch):
        key = _topic_key(ch.topic)
        self._keys[cid] = None
        if key is None:
            return
        ns = ch.topic.rstrip('/')[:-len(key) - 1]
        if self.namespace is None and key in (SAMPLES,) + STREAMS + (CONFIG,):
            self.namespace = ns
        if self.namespace is not None and ns != self.namespace:
            self.ignored[ch.topic] = f'not of the node {self.namespace or "/"}'
            return
        schema = self._scanner.schemas.get(ch.schema, '')
        if schema and _type_name(schema) != _type_name(EXPECTED[key]):
            self.ignored[ch.topic] = f'has type {schema} (expected {EXPECTED[key]})'
            return
        if ch.encoding not in ('cdr', ''):
            self.ignored[ch.topic] = f'has message encoding {ch.encoding!r} (expected cdr)'
            return
        self._keys[cid] = key
        if key == SAMPLES:
            self.expected.update(STREAMS)
        elif key in STREAMS:
            self.expected.add(key)
            if key in ALIGNED:
                self._aligner.expected.add(key)

    def _blocks(self, **kw):
        for block in self._aligner.blocks(**kw):
            yield ('samples', block)

    def _undecodable(self, topic, t, exc):
        self.damaged.append({'reason': f'undecodable message on {topic} ({exc})',
                             'byte_start': None, 'byte_end': None, 't_start': t, 't_end': t,
                             'topic': topic})

    def _batch(self, data):
        """Take one message of the batched stream (every signal of a tick)."""
        _, cols = decode_point_cloud(data, (TIME_FIELD,) + STREAMS, skip=COUNTED)
        if TIME_FIELD not in cols or DTE not in cols:
            raise ValueError(f'no {TIME_FIELD!r} or {DTE!r} field')
        t = cols[TIME_FIELD]
        if not t.size:
            return
        self._check_times(t, self._last_batch)
        rate, contact = (cols[k] if k in cols else np.full(t.size, np.nan)
                         for k in (RATE, CONTACT))
        self._aligner.push_block(t, cols[DTE], rate, contact)
        self._last_batch = float(t[-1])
        self.present.update(k for k in STREAMS if k in cols)
        self.last_sample = float(t[-1])

    @staticmethod
    def _check_times(t, last):
        if not (math.isfinite(t[0]) and math.isfinite(t[-1])):
            raise ValueError('non-finite sample times')
        if t.size > 1 and not np.diff(t).min() > 0:  # (NaN fails too)
            raise ValueError('sample times not increasing')
        if t[0] <= last:
            raise ValueError(f'samples from t = {t[0]:.9g} s repeat or precede earlier ones '
                             f'(to {last:.9g} s)')

    def _samples(self, key, data):
        if key not in DECODED:  # not analyzed: only counted
            self.present.add(key)
            return
        arr = decode_float64_multiarray(data)
        if arr.size % 2:
            raise ValueError(f'{arr.size} values, not (t, value) pairs')
        if not arr.size:
            return
        t, v = arr[0::2], arr[1::2]
        self._check_times(t, self._aligner.last[key])
        self._aligner.push(key, t, v)
        self.present.add(key)
        if key == DTE:
            self.last_sample = float(t[-1])

    def _dispatch(self, item):
        kind = item[2]
        if kind == 'damage':
            yield from self._blocks(flush=True)
            entry = item[3]
            yield ('gap', entry['t_start'])
            return
        if kind == 'metadata':
            name, data = item[3], item[4]
            if name == 'gear_dyn_ros' and 'model' in data:
                yield ('config', None, data['model'], 'metadata')
            return
        log_ns, cid, data = item[3], item[4], item[5]
        ch = self._scanner.channels[cid]
        self.topics[ch.topic] = self.topics.get(ch.topic, 0) + 1
        key = self._keys.get(cid)
        if key is None:
            return
        t = from_ns(log_ns)
        try:
            if key == SAMPLES:
                self._batch(data)
                yield from self._blocks()
            elif key in STREAMS:
                self._samples(key, data)
                yield from self._blocks()
            elif key == CONFIG:
                text = decode_string(data, 'replace')
                yield from self._blocks(flush=True)
                yield ('config', t, text, ch.topic)
            elif key == NOTES:
                text = decode_string(data, 'replace')
                yield from self._blocks(flush=True)
                yield ('note', t, text)
            elif key == CMD:
                yield ('cmd', t, decode_float64_multiarray(data)[:64].tolist())
        except (ValueError, struct.error) as exc:
            self._undecodable(ch.topic, t, exc)
            if key in (DTE, SAMPLES):
                yield from self._blocks(flush=True)
                yield ('gap', t)

    def events(self):
        """
        Yield the bag's content in log-time order.

        Events: ``('samples', Block)``; ``('config', t, text, source)`` (a model
        description as text; t is None for the bag's ``gear_dyn_ros`` metadata record,
        which applies from the start); ``('note', t, text)`` (an annotation); ``('cmd', t,
        values)``; ``('gap', t)`` (damage: samples are missing after log time t, which may
        be None).  Raises :class:`BagError` only when the file cannot be read.
        """
        self.files = bag_files(self.path)
        for path in self.files:
            yield from self._file_events(path)
            if self._scanner is not None:
                self._done += self._scanner.size
                self._scanner.pos = 0
        yield from self._blocks(final=True)
        self._finish()

    def _file_events(self, path):
        """Yield the events of one MCAP file (its channel ids are its own)."""
        try:
            fh = open(path, 'rb')
        except OSError as exc:
            raise BagError(f'{path}: cannot open ({exc.strerror})') from None
        self._keys = {}
        with fh:
            try:
                size = os.fstat(fh.fileno()).st_size
                if path != self.path:
                    self._sizes[path.name] = size
                self.size += size
                orphans = self._scanner.orphans if self._scanner is not None else 0
                self._scanner = scanner = _Scanner(fh, size)
                scanner.orphans = orphans
                scanner.preload_summary()
                heap, seq = [], 0
                for item in scanner.items():
                    if item[0] == 'channel':
                        self._classify(item[1], item[2])
                        continue
                    if item[0] == 'message':
                        key = item[1]
                    elif item[0] == 'damage':
                        self.damaged.append(item[1])
                        if path != self.path:
                            item[1]['file'] = path.name
                        key = scanner.last_ns if scanner.last_ns is not None else -1
                    else:
                        key = -1
                    seq += 1
                    heapq.heappush(heap, (key, seq) + item)
                    if len(heap) > REORDER:
                        yield from self._dispatch(heapq.heappop(heap))
                while heap:
                    yield from self._dispatch(heapq.heappop(heap))
            except IsADirectoryError:
                raise BagError(f'{path}: is a directory, not a bag file') from None
            except OSError as exc:
                raise BagError(f'{path}: cannot read ({exc.strerror})') from None

    def _finish(self):
        scanner = self._scanner
        if scanner.orphans:
            self.problems.append(f'{scanner.orphans} messages of channels whose definition '
                                 'was lost in a damaged region skipped')
        for topic, why in self.ignored.items():
            n = self.topics.get(topic, 0)
            if n:
                text = f'{n} messages on {topic} ignored: it {why}'
                (self.warnings if why.startswith('not of') else self.problems).append(text)
        if self._aligner.unmatched:
            self.warnings.append(f'{self._aligner.unmatched} dte_rate/contact_state samples '
                                 'at times without a DTE sample ignored')

    def check(self):
        """Raise :class:`BagError` when nothing was read or there are no DTE samples."""
        if not self.topics:
            raise BagError(f'{self.path}: no messages could be read'
                           + (f' ({self.damage_text()})' if self.damaged else ''))
        if DTE not in self.present:
            dte = [t for t in self.topics if _topic_key(t) == DTE and t not in self.ignored]
            if dte:
                raise BagError(f'{self.path}: no DTE stream (no samples on {dte[0]})')
            why = ''.join(f'; {t} {w}' for t, w in self.ignored.items()
                          if _topic_key(t) == DTE)
            raise BagError(f'{self.path}: no DTE stream (topic ending in /{DTE}); topics '
                           f'found: {", ".join(sorted(self.topics)) or "none"}{why}')

    def damage_text(self):
        """One line describing the damaged regions ('' when none)."""
        parts = []
        for d in self.damaged:
            if d['byte_end'] == self._sizes.get(d.get('file'), self.size):
                where = (f'simulated t = {self.last_sample:.6f} s'
                         if self.last_sample is not None else 'the start')
                parts.append(f"the bag ends early or is corrupt ({d['reason']}, from byte "
                             f"{d['byte_start']}); analyzed up to {where}")
            else:
                parts.append(describe_damage(d))
        return '; '.join(parts)


def describe_damage(d):
    """Return one line for a damage entry: what, where in the file, which log times."""
    if d.get('byte_start') is not None:
        where = (f"bytes {d['byte_start']}..{d['byte_end']}" if d['byte_end'] != d['byte_start']
                 else f"at byte {d['byte_start']}")
        if d.get('file'):
            where += f" of {d['file']}"
    else:
        where = ''
    t0, t1 = d.get('t_start'), d.get('t_end')
    if t0 is None and t1 is None:
        when = 'log time unknown'
    elif t0 == t1:
        when = f'log time {t0:.6f} s'
    else:
        when = ('log time ' + ('start' if t0 is None else f'{t0:.6f}') + ' .. '
                + ('end' if t1 is None else f'{t1:.6f} s'))
    return f"{d['reason']} ({', '.join(x for x in (where, when) if x)}): skipped"


@dataclass
class SimBagData:
    """
    What a sim_node bag holds, all in memory.

    ``t`` sample times (s); ``streams`` maps dte, dte_rate and contact_state (those found)
    to values on those times (NaN where a stream lacks a sample; the mesh force is not
    needed by the analysis and not kept); ``configs`` is a list of
    (log time s, model description dict); ``annotations`` the JSON-object annotations (the
    sweep markers); ``notes`` every annotation as (log time s, text); ``commands`` (log
    time s, data list); ``damage`` a description of the damaged regions skipped, or '';
    ``damaged`` and ``problems`` as :class:`SimBagStream` has them; ``topics`` the message
    count of every topic read.
    """

    t: np.ndarray
    streams: dict
    configs: list = field(default_factory=list)
    annotations: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    damage: str = ''
    topics: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    damaged: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    metadata_config: str = None

    def config_at(self, t):
        """Return the model description in force at simulated time ``t``."""
        best = None
        for log_t, cfg in self.configs:
            if log_t <= t + 1e-12 or best is None:
                best = cfg
        return best


def read_sim_bag(path):
    """
    Read a whole sim_node bag into memory; see :class:`SimBagData`.

    Raises :class:`BagError` when the file cannot be read at all, has no DTE stream or no model
    configuration.  For long bags use :class:`SimBagStream` (what ``gear-dyn analyze``
    does), whose memory does not grow with the bag.
    """
    stream = SimBagStream(path)
    blocks, configs, annotations, notes, commands = [], [], [], [], []
    metadata_config = None
    for event in stream.events():
        kind = event[0]
        if kind == 'samples':
            blocks.append(event[1])
        elif kind == 'config':
            if event[3] == 'metadata':
                metadata_config = event[2]
                continue
            try:
                cfg = json.loads(event[2])
            except ValueError:
                continue
            if isinstance(cfg, dict):
                configs.append((event[1], cfg))
        elif kind == 'note':
            notes.append((event[1], event[2]))
            try:
                note = json.loads(event[2])
            except (ValueError, RecursionError):
                continue
            if isinstance(note, dict):
                annotations.append(note)
        elif kind == 'cmd':
            commands.append((event[1], event[2]))
    stream.check()
    if not configs and metadata_config is None:
        raise BagError(f'{path}: no model configuration (topic ending in /{CONFIG}); '
                       'the bag was not written by sim_node or lost its start')
    t = np.concatenate([b.t for b in blocks])
    streams = {DTE: np.concatenate([b.dte for b in blocks])}
    for key, i in ((RATE, 2), (CONTACT, 3)):
        if key in stream.present:
            streams[key] = np.concatenate([b[i] for b in blocks])
    return SimBagData(t, streams, configs, annotations, commands, stream.damage_text(),
                      stream.topics, notes, stream.damaged, stream.problems, stream.warnings,
                      metadata_config)
