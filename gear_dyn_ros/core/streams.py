"""
The one table of sim_node's topics: name, message type, QoS, rate and the fields with units.

ROS-free (names and type strings only).  :mod:`gear_dyn_ros.ros.sim_node` builds its
publishers, subscriptions, the topic names it records and the bag's channels by looping over
:data:`TOPICS`; :mod:`gear_dyn_ros.bags.reader` derives the streams it reads and the types it
expects from it (and from :data:`LEGACY_STREAMS`, the sample streams of older bags); the
PlotJuggler and Foxglove layouts in ``config/`` may name only what is here (checked by
``test/test_layouts.py``).  Every typed interface is in SI units: the units of each field are
in :attr:`Topic.fields`.

The sample stream (``~/samples``, sensor_msgs/PointCloud2).  One message per tick carries every
sample the tick computed, all signals at once, with the time base once: the header stamp is
the first sample's simulated time, and the ``t`` field the exact simulated time of each
sample (float64 s; equal to the stamp for the first sample but for the stamp's nanosecond
rounding).  Why PointCloud2: it is the standard ROS message for a batch of records with a
self-describing layout (``fields``: name, offset, datatype) and a header, so any tool decodes
it without our help (rosbags, mcap_ros2 and rclpy out of the box, ``sensor_msgs_py.
point_cloud2.read_points`` and numpy as a structured array, Foxglove's Raw Messages panel);
its payload is one contiguous little-endian block, written and read with numpy at no cost per
sample.  The alternatives: Float64MultiArray (the old four streams) has no header;
trajectory_msgs/JointTrajectory (stamp + time_from_start per point) costs four sequences and a
Duration per sample and rounds the times to nanoseconds, which would no longer reproduce the
sample times the analysis uses (and the sample period is not one number: a scheduled command
changes it in the middle of a tick, and the regime switch at W_low changes the grid);
JointState would be one sample per message.  Per-sample values are for programs (no plotting
tool draws a time series from inside one message); the human-facing topics are ``~/poincare``
and ``~/summary``.

Columns of a :class:`Topic`:

- ``key``: the name inside the package and the key of the ``topics`` entry in the bag's
  ``gear_dyn_ros`` metadata record (unchanged since the first bags for the old topics).
- ``name``: relative to the node (``samples`` is ``~/samples``, ``/gear_dyn_sim/samples`` by
  default) or absolute (``/clock``).  Readers find a recorded topic by its last segment
  (:attr:`Topic.suffix`), whatever the node's name and namespace.
- ``msg_type``: ``pkg/msg/Type``, as bags store it.
- ``qos``: 'sensor' (best effort, keep last 5: rclpy's ``qos_profile_sensor_data``),
  'reliable' (reliable, volatile, keep last ``depth``) or 'latched' (reliable, transient
  local, keep last ``depth``); a recorded topic's class also picks the offered QoS profile
  written into the bag (:data:`gear_dyn_ros.bags.writer.QOS`).
- ``role``: 'publish' (the node publishes it), 'subscribe' (the node takes it in) or
  'record' (only written to the bag).
- ``analyzed``: the bag reader decodes it for the analysis.
- ``recorded``: written to the bag while recording.
- ``rate``: how often it comes (for the README).
- ``fields``: :class:`Field` rows: the message fields a user reads, with their units.

The drive input (``drive.topic``, sensor_msgs/JointState, velocity rad/s and effort N m of
the joint ``drive.joint``) is a topic the user names by parameter, so it has no row: its
effect is recorded on ``~/joint_states``.
"""

from dataclasses import dataclass

FLOAT_ARRAY = 'std_msgs/msg/Float64MultiArray'
STRING = 'std_msgs/msg/String'
JOINT_STATE = 'sensor_msgs/msg/JointState'
POINT_CLOUD = 'sensor_msgs/msg/PointCloud2'
POINT_STAMPED = 'geometry_msgs/msg/PointStamped'
CLOCK = 'rosgraph_msgs/msg/Clock'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'

QOS_CLASSES = ('sensor', 'reliable', 'latched')
ROLES = ('publish', 'subscribe', 'record')


@dataclass(frozen=True)
class Field:
    """
    One field a user reads from a topic: its path in the message, unit, meaning.

    ``source``: for the sample stream, the :class:`~gear_dyn_ros.realtime.simulation.Output`
    attribute the field carries.
    """

    path: str
    unit: str
    description: str
    source: str = ''


@dataclass(frozen=True)
class Topic:
    """One topic of sim_node (see the module docstring for the columns)."""

    key: str
    name: str
    msg_type: str
    qos: str
    role: str = 'publish'
    depth: int = 10
    analyzed: bool = False
    recorded: bool = False
    rate: str = ''
    fields: tuple = ()

    def __post_init__(self):
        if self.qos not in QOS_CLASSES or self.role not in ROLES:
            raise ValueError(f'topic {self.key}: qos {self.qos!r} or role {self.role!r} '
                             'unknown')

    @property
    def absolute(self):
        """Whether the name is absolute: the same for every node (``/clock``)."""
        return self.name.startswith('/')

    @property
    def relative(self):
        """Return the name to resolve against the node: ``~/name``, or the absolute name."""
        return self.name if self.absolute else f'~/{self.name}'

    @property
    def suffix(self):
        """Return the last segment of the name, by which readers recognize the topic."""
        return self.name.rsplit('/', 1)[-1]

    def default_name(self, node='/gear_dyn_sim'):
        """Return the full name under the node's default name (what layouts refer to)."""
        return self.name if self.absolute else f'{node}/{self.name}'


def _table(*topics):
    return {t.key: t for t in topics}


#: The PointCloud2 fields of ``~/samples``, in their order in a point (all FLOAT64, little
#: endian, 40 bytes a point).
SAMPLE_FIELDS = (
    Field('t', 's', 'simulated time of the sample', 'time'),
    Field('dte', 'm', 'dynamic transmission error lambda, along the line of action', 'dte'),
    Field('dte_rate', 'm/s', 'its rate d lambda / dt', 'dte_rate'),
    Field('contact_state', '1', '+1 drive-side contact, 0 separation, -1 backside contact',
          'contact'),
    Field('mesh_force', 'N', 'normal mesh force F_n', 'force'),
)

#: The fields of a Poincare point (geometry_msgs/PointStamped).
POINCARE_FIELDS = (
    Field('header.stamp', 's', 'simulated time of the section crossing'),
    Field('point.x', '1', 'frequency ratio W = mesh frequency / natural frequency'),
    Field('point.y', 'm', 'DTE lambda at the crossing'),
    Field('point.z', 'm/s', 'DTE rate at the crossing'),
)

#: The named values of ``~/summary`` (sensor_msgs/JointState: ``name[i]``, value in
#: ``position[i]``; velocity and effort stay empty), in this order.
SUMMARY_FIELDS = (
    Field('omega_ratio', '1', 'frequency ratio W at the end of the tick'),
    Field('pinion_speed_rad_s', 'rad/s', 'pinion speed at the end of the tick'),
    Field('pinion_torque_nm', 'N m', 'pinion torque at the end of the tick'),
    Field('dte_min_m', 'm', 'smallest DTE of the tick'),
    Field('dte_max_m', 'm', 'largest DTE of the tick'),
    Field('dte_mean_m', 'm', 'mean DTE of the tick'),
    Field('dte_rms_m', 'm', 'root mean square of the DTE of the tick'),
    Field('frac_drive', '1', 'fraction of the samples in drive-side contact'),
    Field('frac_separation', '1', 'fraction of the samples in separation'),
    Field('frac_backside', '1', 'fraction of the samples in backside contact'),
    Field('samples', '1', 'samples in the tick'),
)

JOINT_FIELDS = (
    Field('name', '', "['pinion', 'gear']"),
    Field('position', 'rad', 'angles at the last sample of the tick'),
    Field('velocity', 'rad/s', 'angular speeds'),
    Field('effort', 'N m', 'pinion: driving torque (sign of the flank); gear: mesh torque'),
)

#: Every topic of sim_node, by key.  The order is that of the bag's ``topics`` metadata and
#: of its channels.
TOPICS = _table(
    Topic('samples', 'samples', POINT_CLOUD, 'sensor', analyzed=True, recorded=True,
          rate='one message per tick (timer_period of wall time)', fields=SAMPLE_FIELDS),
    Topic('poincare', 'poincare', POINT_STAMPED, 'reliable', depth=100, recorded=True,
          rate='poincare_rate points per wall second on average (mesh-sampled regime only)',
          fields=POINCARE_FIELDS),
    Topic('summary', 'summary', JOINT_STATE, 'reliable', recorded=True,
          rate='one message per tick', fields=SUMMARY_FIELDS),
    Topic('joint', 'joint_states', JOINT_STATE, 'sensor', recorded=True,
          rate='one message per tick', fields=JOINT_FIELDS),
    Topic('cmd', 'cmd', FLOAT_ARRAY, 'reliable', role='subscribe', analyzed=True,
          recorded=True, rate='as sent',
          fields=(Field('data', 'rpm, N m, s', '[pinion_speed_rpm, pinion_torque_Nm] or '
                        'triples [rpm, N m, t_apply (simulated s)], ...'),)),
    Topic('annotations', 'annotations', STRING, 'reliable', role='subscribe', depth=100,
          analyzed=True, recorded=True, rate='as sent',
          fields=(Field('data', '', 'any text; JSON objects are sweep markers'),)),
    Topic('events', 'parameter_changes', STRING, 'reliable', recorded=True,
          rate='at each model parameter change',
          fields=(Field('data', '', 'JSON {time (simulated s), name, value (SI)}'),)),
    Topic('config', 'model_config', STRING, 'reliable', role='record', analyzed=True,
          recorded=True, rate='at start and at each model change',
          fields=(Field('data', '', 'JSON description of the model in use'),)),
    Topic('clock', '/clock', CLOCK, 'reliable', recorded=True, rate='~100 Hz of wall time',
          fields=(Field('clock', 's', 'simulated time'),)),
    Topic('recording', 'recording', STRING, 'latched', depth=1,
          rate='at each change, 1 Hz while recording',
          fields=(Field('data', '', 'JSON {state, path, bytes, messages, reason, time}'),)),
    Topic('diagnostics', '/diagnostics', DIAGNOSTIC_ARRAY, 'reliable', rate='1 Hz',
          fields=(Field('status[0].values', '', 'key/value strings, the unit in each key '
                        '(pinion_speed_rpm, simulated_time_s, ...); hardware_id: the gear '
                        'pair'),)),
)

#: The recorded topics, in table order.
RECORDED = tuple(t for t in TOPICS.values() if t.recorded)

#: The sample streams of bags written before ``~/samples`` (std_msgs/Float64MultiArray, data
#: ``[t0, v0, t1, v1, ...]``, one topic per signal, the times repeated in each): no longer
#: published; the bag reader still reads them.  ``key`` is the Output attribute each carried.
LEGACY_STREAMS = (
    Topic('dte', 'dte', FLOAT_ARRAY, 'sensor', analyzed=True),
    Topic('dte_rate', 'dte_rate', FLOAT_ARRAY, 'sensor', analyzed=True),
    Topic('contact', 'contact_state', FLOAT_ARRAY, 'sensor', analyzed=True),
    Topic('force', 'mesh_force', FLOAT_ARRAY, 'sensor'),
)


def readme_table():
    """Return the Markdown table of the topics: name, type, QoS, rate, fields with units."""
    lines = ['| topic | type | QoS | rate | fields (units) |', '|---|---|---|---|---|']
    for t in TOPICS.values():
        qos = {'sensor': 'best effort, keep last 5', 'reliable': f'reliable, keep last {t.depth}',
               'latched': f'reliable, transient local, keep last {t.depth}'}[t.qos]
        if t.role == 'subscribe':
            qos += ' (subscribed)'
        elif t.role == 'record':
            qos = 'bag only'
        fields = '; '.join(f'`{f.path}`' + (f' [{f.unit}]' if f.unit else '')
                           + f': {f.description}' for f in t.fields)
        lines.append(f'| `{t.relative}` | {t.msg_type} | {qos} | {t.rate} | {fields} |')
    return '\n'.join(lines)
