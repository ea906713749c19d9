"""
Read sim_node bags (bare ROS 2 MCAP files) without ROS, streaming, tolerant of damage.

:func:`read_sim_bag` makes one pass over the file and returns a :class:`SimBagData`: the
sample streams (time and value arrays, aligned on the DTE stream's times), the model
configurations with their times, the annotations (sweep markers) and the commands.  A
truncated or corrupt file is read up to the damage; ``damage`` then says where it ends.
Sample streams are decoded straight from their CDR bytes with numpy, which also reads
bags written by other writers (any labels, either byte order).
"""

from dataclasses import dataclass, field
import json
import struct

from mcap.reader import NonSeekingReader
import numpy as np

from .params import ConfigError

STREAMS = ('dte', 'dte_rate', 'contact_state', 'mesh_force')


def _align(pos, n):
    return pos + (-pos % n)


def decode_float64_multiarray(data):
    """Decode a std_msgs/Float64MultiArray CDR message into its float64 data array."""
    if len(data) < 8:
        raise ValueError('message too short')
    kind = data[1]
    if kind not in (0, 1):
        raise ValueError(f'unsupported CDR encapsulation {data[:2].hex()}')
    e = '<' if kind == 1 else '>'
    body = memoryview(data)[4:]
    pos = 0
    (n_dims,) = struct.unpack_from(e + 'I', body, pos)
    pos += 4
    for _ in range(n_dims):
        (length,) = struct.unpack_from(e + 'I', body, pos)
        pos = _align(pos + 4 + length, 4)
        pos += 8
    pos += 4
    (n,) = struct.unpack_from(e + 'I', body, pos)
    pos = _align(pos + 4, 8) if n else pos + 4
    if pos + 8 * n > len(body):
        raise ValueError('data array runs past the message')
    return np.frombuffer(body, dtype=e + 'f8', count=n, offset=pos)


def decode_string(data):
    """Decode a std_msgs/String CDR message."""
    e = '<' if data[1] == 1 else '>'
    (length,) = struct.unpack_from(e + 'I', data, 4)
    return bytes(data[8:8 + max(length - 1, 0)]).decode()


@dataclass
class SimBagData:
    """
    What a sim_node bag holds.

    ``t`` sample times (s); ``streams`` maps dte, dte_rate and contact_state (those found)
    to values on those times (NaN where a stream lacks a sample; the mesh force is not
    needed by the analysis and not kept); ``configs`` is a list of
    (log time s, model description dict); ``annotations`` a list of dicts; ``commands``
    (log time s, data list); ``damage`` a description of where a damaged file ends, or
    ''; ``topics`` the message count of every topic read.
    """

    t: np.ndarray
    streams: dict
    configs: list = field(default_factory=list)
    annotations: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    damage: str = ''
    topics: dict = field(default_factory=dict)

    def config_at(self, t):
        """Return the model description in force at simulated time ``t``."""
        best = None
        for log_t, cfg in self.configs:
            if log_t <= t + 1e-12 or best is None:
                best = cfg
        return best


def _topic_key(topic):
    for key in STREAMS + ('model_config', 'annotations', 'cmd'):
        if topic.rstrip('/').endswith('/' + key):
            return key
    return None


class _Streams:
    """Accumulates sample streams with little memory: copies, aligned per message."""

    def __init__(self):
        self.t, self.dte = [], []
        self.first = {}
        self.n = 0
        self.others = {k: [] for k in STREAMS[1:3]}

    def add(self, key, arr):
        if arr.size == 0:
            return
        pairs = arr.reshape(-1, 2)
        if key == 'dte':
            self.first[pairs[0, 0]] = (self.n, pairs.shape[0])
            self.t.append(pairs[:, 0].copy())
            self.dte.append(pairs[:, 1].copy())
            self.n += pairs.shape[0]
        elif key in self.others:
            where = self.first.get(pairs[0, 0])
            aligned = where is not None and where[1] == pairs.shape[0]
            values = pairs[:, 1].astype(np.int8 if key == 'contact_state' else float)
            self.others[key].append((where[0] if aligned else None, values,
                                     None if aligned else pairs[:, 0].copy()))

    def result(self):
        t = np.concatenate(self.t)
        streams = {'dte': np.concatenate(self.dte)}
        for key, entries in self.others.items():
            if not entries:
                continue
            values = np.full(t.size, np.nan)
            for offset, v, times in entries:
                if offset is not None:
                    values[offset:offset + v.size] = v
                else:
                    idx = np.searchsorted(t, times)
                    ok = (idx < t.size) & (t[np.minimum(idx, t.size - 1)] == times)
                    values[idx[ok]] = v[ok]
            streams[key] = values
        return t, streams


def read_sim_bag(path):
    """
    Read a sim_node bag in one pass; see :class:`SimBagData`.

    Raises ConfigError when the file cannot be read at all, has no DTE stream or no model
    configuration.
    """
    acc = _Streams()
    configs, annotations, commands = [], [], []
    topics = {}
    damage = ''
    last_t = None
    try:
        fh = open(path, 'rb')
    except OSError as exc:
        raise ConfigError(f'{path}: cannot open ({exc.strerror})') from None
    with fh:
        reader = NonSeekingReader(fh, validate_crcs=True)
        try:
            for _, channel, message in reader.iter_messages(log_time_order=False):
                topics[channel.topic] = topics.get(channel.topic, 0) + 1
                key = _topic_key(channel.topic)
                t_log = message.log_time * 1e-9
                try:
                    if key in STREAMS:
                        if key != 'mesh_force':
                            arr = decode_float64_multiarray(message.data)
                            acc.add(key, arr)
                            if key == 'dte' and arr.size:
                                last_t = arr[-2]
                    elif key == 'model_config':
                        configs.append((t_log, json.loads(decode_string(message.data))))
                    elif key == 'annotations':
                        note = json.loads(decode_string(message.data))
                        if isinstance(note, dict):
                            annotations.append(note)
                    elif key == 'cmd':
                        commands.append((t_log, decode_float64_multiarray(message.data)
                                         .tolist()))
                except (ValueError, struct.error, UnicodeDecodeError) as exc:
                    damage = (f'undecodable message on {channel.topic} at log time '
                              f'{t_log:.6f} s ({exc}); read up to there')
                    break
        except Exception as exc:  # noqa: B902 - mcap raises many kinds on torn files
            where = f'simulated t = {last_t:.6f} s' if last_t is not None else 'the start'
            damage = (f'the bag ends early or is corrupt ({type(exc).__name__}: {exc}); '
                      f'analyzed up to {where}')
    if not topics:
        raise ConfigError(f'{path}: no messages could be read'
                          + (f' ({damage})' if damage else ''))
    if not acc.t:
        raise ConfigError(f'{path}: no DTE stream (topic ending in /dte); topics found: '
                          + (', '.join(sorted(topics)) or 'none'))
    if not configs:
        raise ConfigError(f'{path}: no model configuration (topic ending in /model_config); '
                          'the bag was not written by sim_node or lost its start')
    t, streams = acc.result()
    return SimBagData(t, streams, configs, annotations, commands, damage, topics)
