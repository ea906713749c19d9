"""
Rebuild a complete MCAP bag from one cut off by SIGKILL (``gear-dyn bag reindex``).

A killed :class:`~gear_dyn_ros.bags.writer.BagWriter` leaves the data up to its last flush but no
summary section, statistics or footer, so readers that need the summary (rosbags'
AnyReader, mcap's ``make_reader``) read nothing from it.  :func:`reindex` reads the input
record by record with mcap's ``StreamReader`` and copies every intact record into a new file
written by mcap's ``Writer``: the header (profile and library), schemas, channels with their
metadata, messages (log time, publish time and sequence unchanged), metadata records and
attachments.  A chunk is copied only once the whole record has been read and its CRC
checked, so a chunk cut in the middle is dropped with everything after it.  For the ``ros2``
profile the ``rosbag2`` metadata record is regenerated in :class:`BagWriter`'s format with the
counts of what was recovered.  The Writer then adds the summary: schemas, channels,
statistics, chunk and metadata indexes, summary offsets and footer.

The input is only read.  The output is written to a temporary file in the output folder and
linked into place at the end; an existing output is never replaced.

A rosbag2 bag directory (``metadata.yaml`` and one ``.mcap`` file, as sim_node's
``record.format: rosbag2`` and ``ros2 bag record -s mcap`` write it) is reindexed into a new
bag directory (default ``<name>.reindexed`` next to it) holding the reindexed file under the
same name and a ``metadata.yaml`` with the recovered counts.  A directory split into several
files is refused: reindex its files one by one.
"""

from dataclasses import dataclass, field
import os
from pathlib import Path
import struct
import tempfile

from mcap.exceptions import EndOfFile, UnsupportedCompressionError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Message
from mcap.records import Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
from mcap.writer import CompressionType, Writer

from .reader import bag_files
from ..core.errors import BagError, ConfigError
from ..core.timebase import from_ns

MAGIC = b'\x89MCAP0\r\n'
CHUNK_SIZE = 4 * 1024 * 1024


def default_output(path):
    """Return ``<stem>.reindexed.mcap`` next to the bag (for a directory ``<name>.reindexed``)."""
    path = Path(path)
    if path.is_dir():
        return path.with_name(path.name + '.reindexed')
    return path.with_name(path.stem + '.reindexed.mcap')


@dataclass
class ReindexReport:
    """
    What :func:`reindex` recovered.

    ``size`` is the input's length in bytes and ``intact_end`` the offset where its last
    intact record ends (``size`` when nothing was dropped); ``complete`` says the input
    ended with its footer and closing magic, ``data_complete`` that its data section was
    whole (a Data End record was read); ``problem`` why reading stopped early ('' when it
    did not), ``truncated`` whether that was the end of the file rather than damage;
    ``dropped`` what the bytes after ``intact_end`` began with.  ``topics`` maps each
    recovered channel's topic to its message count (in channel order); ``start_ns`` and
    ``end_ns`` are the smallest and largest recovered log times (None without messages).
    """

    source: Path
    out: Path
    size: int = 0
    intact_end: int = 0
    complete: bool = False
    data_complete: bool = False
    truncated: bool = False
    problem: str = ''
    dropped: str = ''
    topics: dict = field(default_factory=dict)
    messages: int = 0
    chunks: int = 0
    metadata: list = field(default_factory=list)
    start_ns: int = None
    end_ns: int = None
    rosbag2: bool = False
    orphans: int = 0
    rosbag2_metadata: str = ''

    def lines(self):
        """Return the one or two report lines printed by ``gear-dyn bag reindex``."""
        if self.messages:
            per_topic = ', '.join(f'{t} {n}' for t, n in self.topics.items())
            first = (f'{self.out}: {self.messages} messages recovered, log time '
                     f'{from_ns(self.start_ns):.6f} .. {from_ns(self.end_ns):.6f} s; {per_topic}')
        else:
            first = (f'{self.out}: no messages recovered ({len(self.topics)} channels, '
                     f'{len(self.metadata)} metadata records)')
        if self.orphans:
            first += f'; {self.orphans} messages of undefined channels dropped'
        if self.complete:
            second = f'input was complete ({self.size} bytes)'
        elif self.truncated:
            if self.data_complete:
                where = ': in its summary section, every data record intact'
            elif self.intact_end == self.size:
                where = ', at a record boundary (nothing dropped)'
            else:
                where = (f': intact up to byte {self.intact_end}, dropped the last '
                         f'{self.size - self.intact_end} bytes ({self.dropped})')
            second = f'input was truncated at byte {self.size}{where}'
        else:
            second = (f'input is damaged at byte {self.intact_end} ({self.problem}): dropped '
                      f'the {self.size - self.intact_end} bytes from there')
        return [first, second]


def _qos_block(qos):
    if not qos:
        return '        offered_qos_profiles: ""'
    qos = qos.replace('\n', '\n          ').rstrip()
    return f'        offered_qos_profiles:\n          {qos}'


def rosbag2_metadata(entries, start_ns, end_ns, file_name):
    """
    Text of the ``rosbag2`` metadata record, in the format :class:`BagWriter` writes.

    ``entries``: (topic, type, serialization format, offered_qos_profiles YAML, type hash,
    message count) for every channel; ``start_ns``/``end_ns`` the first and last log time
    (None without messages); ``file_name`` the bag file the record lives in.
    """
    start = start_ns or 0
    duration = (end_ns or 0) - start
    total = sum(e[5] for e in entries)
    lines = ['rosbag2_bagfile_information:', '  version: 9', '  storage_identifier: mcap',
             f'  duration:\n    nanoseconds: {duration}',
             f'  starting_time:\n    nanoseconds_since_epoch: {start}',
             f'  message_count: {total}',
             '  topics_with_message_count:' + ('' if entries else ' []')]
    for topic, msg_type, encoding, qos, type_hash, count in entries:
        lines += ['    - topic_metadata:', f'        name: {topic}',
                  f'        type: {msg_type}', f'        serialization_format: {encoding}',
                  _qos_block(qos), f'        type_description_hash: {type_hash}',
                  f'      message_count: {count}']
    lines += ['  compression_format: ""', '  compression_mode: ""',
              '  relative_file_paths:', f'    - {file_name}',
              '  files:', f'    - path: {file_name}',
              f'      starting_time:\n        nanoseconds_since_epoch: {start}',
              f'      duration:\n        nanoseconds: {duration}',
              f'      message_count: {total}', '  custom_data: ~',
              '  ros_distro: jazzy']
    return '\n'.join(lines) + '\n'


class _Copier:
    """Copies intact records into a Writer, remapping schema and channel ids."""

    def __init__(self, writer, header, report):
        self.writer = writer
        self.ros2 = header.profile == 'ros2'
        self.report = report
        self.schemas = {}
        self.schema_ids = {0: 0}
        self.channels = {}
        self.channel_ids = {}
        self.counts = {}

    def add(self, record):
        if isinstance(record, Schema):
            if record.id not in self.schema_ids:
                self.schema_ids[record.id] = self.writer.register_schema(
                    record.name, record.encoding, record.data)
                self.schemas[record.id] = record
        elif isinstance(record, Channel):
            if record.id not in self.channel_ids:
                self.channel_ids[record.id] = self.writer.register_channel(
                    record.topic, record.message_encoding,
                    self.schema_ids.get(record.schema_id, 0), dict(record.metadata))
                self.channels[record.id] = record
                self.counts[record.id] = 0
        elif isinstance(record, Message):
            self.message(record)
        elif isinstance(record, Metadata):
            self.report.metadata.append(record.name)
            if not (self.ros2 and record.name == 'rosbag2'):
                self.writer.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            self.writer.add_attachment(record.create_time, record.log_time, record.name,
                                       record.media_type, record.data)

    def message(self, msg):
        cid = self.channel_ids.get(msg.channel_id)
        if cid is None:
            self.report.orphans += 1
            return
        self.writer.add_message(cid, msg.log_time, msg.data, msg.publish_time, msg.sequence)
        self.counts[msg.channel_id] += 1
        r = self.report
        r.messages += 1
        r.start_ns = msg.log_time if r.start_ns is None else min(r.start_ns, msg.log_time)
        r.end_ns = msg.log_time if r.end_ns is None else max(r.end_ns, msg.log_time)

    def finish(self, file_name):
        """Fill the report's topic counts; write the rosbag2 record where it can be built."""
        entries = []
        for cid, channel in self.channels.items():
            self.report.topics[channel.topic] = (self.report.topics.get(channel.topic, 0)
                                                 + self.counts[cid])
            schema = self.schemas.get(channel.schema_id)
            entries.append((channel.topic, schema.name if schema else '',
                            channel.message_encoding,
                            channel.metadata.get('offered_qos_profiles', ''),
                            channel.metadata.get('topic_type_hash', ''), self.counts[cid]))
        if self.ros2 and all(e[1] for e in entries):
            text = rosbag2_metadata(entries, self.report.start_ns, self.report.end_ns,
                                    file_name)
            self.writer.add_metadata('rosbag2', {'serialized_metadata': text})
            self.report.rosbag2 = True
            self.report.rosbag2_metadata = text


def _what_was_cut(fh, offset, size):
    """Describe the record starting at ``offset``; whether it runs past the end of the file."""
    fh.seek(offset)
    head = fh.read(9)
    if len(head) < 9:
        return 'a partial record header', True
    opcode, length = struct.unpack('<BQ', head)
    try:
        name = Opcode(opcode).name.replace('_', ' ').lower()
    except ValueError:
        return f'no valid MCAP record: opcode 0x{opcode:02x}', False
    return f'a partial {name} record', offset + 9 + length > size


def _open_input(path):
    try:
        fh = open(path, 'rb')
    except FileNotFoundError:
        raise BagError(f'{path}: no such file') from None
    except IsADirectoryError:
        raise BagError(f'{path}: is a folder, not an MCAP file') from None
    except OSError as exc:
        raise BagError(f'{path}: cannot read ({exc.strerror})') from None
    try:
        magic = fh.read(len(MAGIC))
    except OSError as exc:
        fh.close()
        raise BagError(f'{path}: cannot read ({exc.strerror})') from None
    if magic != MAGIC:
        fh.close()
        raise BagError(f'{path}: not an MCAP file ('
                       + ('empty file)' if not magic else 'no MCAP magic at the start)'))
    fh.seek(0)
    return fh


def _describe(exc):
    return f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__


def _copy(fh, writer_for, report):
    """Stream the input's records into the Writer made by ``writer_for(header)``."""
    copier = None
    reader = StreamReader(fh, emit_chunks=True, validate_crcs=True)
    report.intact_end = len(MAGIC)
    error = None
    try:
        for record in reader.records:
            end = fh.tell()
            if copier is None:
                if not isinstance(record, Header):
                    raise BagError(f'{report.source}: no header record at the start '
                                   f'(found {type(record).__name__})')
                copier = _Copier(writer_for(record), record, report)
            elif isinstance(record, DataEnd):
                report.data_complete = True
            elif isinstance(record, Footer):
                pass
            elif report.data_complete:
                pass  # summary section: rebuilt by the Writer
            elif isinstance(record, Chunk):
                for inner in breakup_chunk(record, validate_crc=True):
                    copier.add(inner)
                report.chunks += 1
            else:
                copier.add(record)
            report.intact_end = end
    except UnsupportedCompressionError as exc:
        raise BagError(f'{report.source}: {exc} (install its Python package)') from None
    except BagError:
        raise
    except OSError as exc:
        raise BagError(f'{report.source}: I/O error while copying it to {report.out} '
                       f'({exc.strerror or exc})') from None
    except Exception as exc:  # noqa: B902 - a torn file fails in many ways
        error = exc
    if copier is None:
        reason = _describe(error)
        raise BagError(f'{report.source}: no complete header record (the file ends at byte '
                       f'{report.size}; {reason})')
    if error is None:
        report.complete = True
    else:
        report.problem = _describe(error)
        report.dropped, past_end = _what_was_cut(fh, report.intact_end, report.size)
        report.truncated = (past_end or report.intact_end == report.size
                            or isinstance(error, (EndOfFile, struct.error)))
    return copier


def reindex(path, out=None):
    """
    Write a complete MCAP file with every intact record of ``path``; return a report.

    ``out`` defaults to :func:`default_output`.  Raises :class:`BagError` (and leaves no
    output) when the input is missing, unreadable, not an MCAP file or has no complete
    header, or the output cannot be written; :class:`ConfigError` when ``out`` exists
    already (it is never replaced).
    """
    path = Path(path)
    if path.is_dir():
        return _reindex_directory(path, out)
    out = Path(out) if out is not None else default_output(path)
    report = ReindexReport(source=path, out=out)
    exists = f'{out}: exists already; not overwriting it (remove it or choose another --out)'
    with _open_input(path) as fh:
        report.size = os.fstat(fh.fileno()).st_size
        if out.exists() or out.is_symlink():
            raise ConfigError(exists)
        state = {}

        def writer_for(header):
            try:
                fd, tmp = tempfile.mkstemp(prefix=f'.{out.name}.', suffix='.tmp',
                                           dir=out.parent)
            except OSError as exc:
                raise BagError(f'{out}: cannot write ({exc.strerror})') from None
            state['tmp'] = tmp
            state['fh'] = os.fdopen(fd, 'wb')
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp's 0600 -> what open() would give
            writer = Writer(state['fh'], chunk_size=CHUNK_SIZE,
                            compression=CompressionType.NONE)
            writer.start(profile=header.profile, library=header.library)
            state['writer'] = writer
            return writer

        try:
            copier = _copy(fh, writer_for, report)
            copier.finish(out.name)
            state['writer'].finish()
            state['fh'].flush()
            os.fsync(state['fh'].fileno())
            state['fh'].close()
            _move_into_place(state['tmp'], out, exists)
        except OSError as exc:
            raise BagError(f'{out}: cannot write ({exc.strerror})') from None
        finally:
            if 'fh' in state:
                state['fh'].close()
            if 'tmp' in state and os.path.lexists(state['tmp']):
                os.unlink(state['tmp'])
    return report


def _reindex_directory(path, out):
    """Reindex a bag directory's one file into a new bag directory (see the module doc)."""
    files = bag_files(path)
    if len(files) > 1:
        raise BagError(f'{path}: a bag split into {len(files)} files; reindex its .mcap files '
                       'one by one')
    out = Path(out) if out is not None else default_output(path)
    if out.exists() or out.is_symlink():
        raise ConfigError(f'{out}: exists already; not overwriting it (remove it or choose '
                          'another --out)')
    try:
        os.mkdir(out)
    except OSError as exc:
        raise BagError(f'{out}: cannot write ({exc.strerror})') from None
    done = False
    try:
        report = reindex(files[0], out / files[0].name)
        if not report.rosbag2_metadata:
            raise BagError(f'{files[0]}: not a ROS 2 bag (no ros2 profile or a channel without '
                           'a schema): no metadata.yaml can be written')
        try:
            (out / 'metadata.yaml').write_text(report.rosbag2_metadata)
        except OSError as exc:
            raise BagError(f'{out}: cannot write ({exc.strerror})') from None
        done = True
    finally:
        if not done:
            for entry in out.iterdir():
                entry.unlink()
            out.rmdir()
    report.source, report.out = path, out
    return report


def _umask():
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _move_into_place(tmp, out, exists):
    """Give the finished temporary file its name, never replacing an existing file."""
    try:
        os.link(tmp, out)
    except FileExistsError:
        raise ConfigError(exists) from None
    except OSError:  # no hard links on this file system
        if os.path.lexists(out):
            raise ConfigError(exists) from None
        os.rename(tmp, out)
