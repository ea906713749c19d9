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

    ``t`` sample times (s); ``streams`` maps each of :data:`STREAMS` found to values on
    those times (NaN where a stream lacks a sample); ``configs`` is a list of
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


def read_sim_bag(path):
    """
    Read a sim_node bag in one pass; see :class:`SimBagData`.

    Raises ConfigError when the file cannot be read at all, has no DTE stream or no model
    configuration.
    """
    chunks = {k: [] for k in STREAMS}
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
                    if key in chunks:
                        arr = decode_float64_multiarray(message.data)
                        chunks[key].append(arr.reshape(-1, 2))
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
    if not any(chunks[k] for k in chunks) and not topics:
        raise ConfigError(f'{path}: no messages could be read'
                          + (f' ({damage})' if damage else ''))
    if not chunks['dte']:
        raise ConfigError(f'{path}: no DTE stream (topic ending in /dte); topics found: '
                          + (', '.join(sorted(topics)) or 'none'))
    if not configs:
        raise ConfigError(f'{path}: no model configuration (topic ending in /model_config); '
                          'the bag was not written by sim_node or lost its start')
    dte = np.concatenate(chunks['dte'])
    t = dte[:, 0].copy()
    streams = {'dte': dte[:, 1].copy()}
    for key in STREAMS[1:]:
        if chunks[key]:
            pairs = np.concatenate(chunks[key])
            idx = np.searchsorted(t, pairs[:, 0])
            ok = (idx < t.size) & (t[np.minimum(idx, t.size - 1)] == pairs[:, 0])
            values = np.full(t.size, np.nan)
            values[idx[ok]] = pairs[ok, 1]
            streams[key] = values
    return SimBagData(t, streams, configs, annotations, commands, damage, topics)
