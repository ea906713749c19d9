"""
The one table of sim_node's topics: name, message type, QoS, and what each one carries.

ROS-free (names and type strings only).  :mod:`gear_dyn_ros.ros.sim_node` builds its
publishers, subscriptions, the topic names it records and the bag's channels by looping over
:data:`TOPICS`; :mod:`gear_dyn_ros.bags.reader` derives the streams it reads and the types it
expects from it.  A new topic, or a new message type for one (the next step replaces the
Float64MultiArray sample streams by stamped typed messages), is a change of a row here and,
for a new type, of the encoder sim_node uses for it.

Columns of a :class:`Topic`:

- ``key``: the name inside the package: the :class:`~gear_dyn_ros.realtime.simulation.Output`
  attribute a sample stream carries, and the key of the ``topics`` entry in the bag's
  ``gear_dyn_ros`` metadata record (unchanged since the first bags).
- ``name``: relative to the node (``dte`` is ``~/dte``, ``/gear_dyn_sim/dte`` by default) or
  absolute (``/clock``).  Readers find a recorded topic by its last segment
  (:attr:`Topic.suffix`), whatever the node's name and namespace.
- ``msg_type``: ``pkg/msg/Type``, as bags store it.
- ``qos``: 'sensor' (best effort, keep last 5: rclpy's ``qos_profile_sensor_data``),
  'reliable' (reliable, volatile, keep last ``depth``) or 'latched' (reliable, transient
  local, keep last ``depth``); a recorded topic's class also picks the offered QoS profile
  written into the bag (:data:`gear_dyn_ros.bags.writer.QOS`).
- ``role``: 'publish' (the node publishes it), 'subscribe' (the node takes it in) or
  'record' (only written to the bag).
- ``sample``: a stream of (t, value) samples, one value of the simulation per sample.
- ``analyzed``: the bag reader decodes it for the analysis.
- ``recorded``: written to the bag while recording.
"""

from dataclasses import dataclass

FLOAT_ARRAY = 'std_msgs/msg/Float64MultiArray'
STRING = 'std_msgs/msg/String'
JOINT_STATE = 'sensor_msgs/msg/JointState'
CLOCK = 'rosgraph_msgs/msg/Clock'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'

QOS_CLASSES = ('sensor', 'reliable', 'latched')
ROLES = ('publish', 'subscribe', 'record')


@dataclass(frozen=True)
class Topic:
    """One topic of sim_node (see the module docstring for the columns)."""

    key: str
    name: str
    msg_type: str
    qos: str
    role: str = 'publish'
    depth: int = 10
    sample: bool = False
    analyzed: bool = False
    recorded: bool = False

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


def _table(*topics):
    return {t.key: t for t in topics}


#: Every topic of sim_node, by key.  The order is that of the bag's ``topics`` metadata and
#: of its channels.
TOPICS = _table(
    Topic('dte', 'dte', FLOAT_ARRAY, 'sensor', sample=True, analyzed=True, recorded=True),
    Topic('dte_rate', 'dte_rate', FLOAT_ARRAY, 'sensor', sample=True, analyzed=True,
          recorded=True),
    Topic('contact', 'contact_state', FLOAT_ARRAY, 'sensor', sample=True, analyzed=True,
          recorded=True),
    Topic('force', 'mesh_force', FLOAT_ARRAY, 'sensor', sample=True, recorded=True),
    Topic('joint', 'joint_states', JOINT_STATE, 'sensor', recorded=True),
    Topic('cmd', 'cmd', FLOAT_ARRAY, 'reliable', role='subscribe', analyzed=True,
          recorded=True),
    Topic('annotations', 'annotations', STRING, 'reliable', role='subscribe', depth=100,
          analyzed=True, recorded=True),
    Topic('events', 'parameter_changes', STRING, 'reliable', recorded=True),
    Topic('config', 'model_config', STRING, 'reliable', role='record', analyzed=True,
          recorded=True),
    Topic('clock', '/clock', CLOCK, 'reliable', recorded=True),
    Topic('recording', 'recording', STRING, 'latched', depth=1),
    Topic('diagnostics', '/diagnostics', DIAGNOSTIC_ARRAY, 'reliable'),
)

#: The sample streams, in table order.
SAMPLE_STREAMS = tuple(t for t in TOPICS.values() if t.sample)
#: The topics written to the bag, in table order.
RECORDED = tuple(t for t in TOPICS.values() if t.recorded)
