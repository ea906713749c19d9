"""
``sim_node``: the node ``gear_dyn_sim`` streams the gear dynamics in (scaled) real time.

A steady wall timer drives :class:`gear_dyn_ros.realtime.simulation.RealtimeSimulation`: each tick
advances simulated time by the measured wall time x ``real_time_factor`` in one kernel
call and publishes every sample of that interval in one message (``~/samples``,
sensor_msgs/PointCloud2), a summary of the tick (``~/summary``), some Poincare points
(``~/poincare``, at ``poincare_rate`` per wall second) and the joint state, all stamped in
simulated time and in SI units (:mod:`gear_dyn_ros.ros.outputs`).

Topics, their types, QoS, rates and fields, and what is recorded come from the one table
:data:`gear_dyn_ros.core.streams.TOPICS`; parameters from
:data:`gear_dyn_ros.core.params.NODE` (:data:`PARAMETERS`,
through :mod:`gear_dyn_ros.ros.parameters`, with ranges in the descriptors).  ``backlash``
and ``damping_ratio`` are declared with the gear-pair file's values (``ros2 param get``
shows the value in use); a parameter file or ``-p`` sets them from the start instead.

Inputs: ``~/cmd`` (std_msgs/Float64MultiArray, rpm and N m: ``[speed, torque]`` or
schedules, see :meth:`SimNode.on_cmd`) and, with ``drive.topic`` set, a
sensor_msgs/JointState drive in SI units (:mod:`gear_dyn_ros.ros.drive`).  Refused inputs
are counted in ``/diagnostics`` (``rejected_commands``, ``rejected_drive``) and logged
(throttled); the simulation goes on.  ``/diagnostics`` names the gear pair as
``hardware_id`` (the file's ``name``, else the ``gear_pair`` parameter).

``use_sim_time``: accepted, at start and at run time, and it changes nothing of the
simulation.  This node is the source of simulated time, so its timers run on the steady
clock whatever ``use_sim_time`` says (rclpy timers on the node's clock would follow a
``/clock`` that only this node publishes, or nobody: they would stop).  Every output is
stamped in simulated time anyway; ``use_sim_time`` only switches the node's ROS clock (log
and parameter-event stamps) to ``/clock``.

Recording: ``record.path`` at start, or set at run time and then ``~/start_recording``
(std_srvs/Trigger; ``record.path`` is a parameter rather than a request field because no
standard service type on PyPI carries a string request, and a parameter shows the path with
``ros2 param get``); ``~/stop_recording`` (std_srvs/Trigger) closes the bag.
``record.format`` picks a bare ``.mcap`` file or a rosbag2 bag directory at the path,
``record.compression`` zstd chunk compression (:mod:`gear_dyn_ros.bags.writer`).  An
existing ``record.path`` is refused (at start: exit status 2) unless ``record.overwrite`` is
true; ``record.path``, ``record.format`` and ``record.compression`` cannot change while
recording.  A recording that fails (disk full, file-size limit, a directory or a device as
the path) ends with one error line in the log, ERROR in
``/diagnostics`` with the reason and ``failed`` on ``~/recording``; the bag is closed as well
as it can be (see :mod:`gear_dyn_ros.bags.writer`) and the simulation goes on.  ``~/recording``
(std_msgs/String, JSON ``{state, path, bytes, messages, reason, time}``, reliable,
transient_local, depth 1) gives the state (``recording``, ``stopped``, ``failed``) at every
change and once a second while recording; ``~/stop_recording`` after a failure acknowledges
it (state ``stopped``).

Commands are recorded (``~/cmd`` in the bag) only when accepted; a refused command is
counted in ``/diagnostics`` and logged (throttled) with its length and first values only.
Parameter sets refused by rclpy itself (wrong type, read-only, undeclared) count in
``rejected_parameters`` like those refused by the node's own checks; an empty parameter
name is refused.

SIGINT and SIGTERM only ask the node to stop: the main loop sees the request between two
callbacks (within :data:`STOP_POLL_S`), closes the bag and exits with status 0.  A signal
must not end the process from inside a callback: a KeyboardInterrupt raised in the middle
of a bag write (rclpy's handlers pass SIGINT on to Python's) left mcap's writer
half-updated, and closing it then wrote garbage or empty chunks.
"""

import importlib
import json
import os
import signal
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock as RclpyClock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from .drive import drive_command
from .outputs import clock_cdr, contact_counts, joint_cdr, poincare_cdr, PoincareSampler
from .outputs import samples_cdr, summary_cdr
from .parameters import declare, validated
from ..bags.writer import BagWriter, message_fields
from ..core.config import load_config
from ..core.errors import ConfigError, GearDynError
from ..core.params import NODE
from ..core.settings import SamplingSettings
from ..core.streams import RECORDED, TOPICS
from ..core.timebase import to_ns, to_stamp
from ..realtime.simulation import RealtimeSimulation

#: Every parameter of sim_node, in declaration order.
PARAMETERS = NODE
#: Parameters that name the next bag: fixed while recording.
RECORD_TARGET = ('record.path', 'record.format', 'record.compression')

# No QoS event handlers: rclpy adds each to the wait set on every spin, which at 100 ticks
# per second costs more CPU than the simulation itself.
QUIET_PUB = {'event_callbacks': PublisherEventCallbacks(use_default_callbacks=False)}
QUIET_SUB = {'event_callbacks': SubscriptionEventCallbacks(use_default_callbacks=False)}
MAX_TICK_S = 0.25
#: The topics each tick builds, each only when subscribed or recorded.
TICK_TOPICS = ('samples', 'poincare', 'summary', 'joint', 'clock')
SHOWN_VALUES = 4
MAX_TEXT = 300
STOP_POLL_S = 0.1
#: Parameters that start from the gear-pair file and change the model at run time.
MODEL_PARAMETERS = tuple(name for name, spec in PARAMETERS.items() if spec.inherit)


def message_class(msg_type):
    """Return the rclpy message class of a ``pkg/msg/Type`` string."""
    pkg, kind, name = msg_type.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def qos_profile(topic):
    """Return the rclpy QoS profile of a topic's QoS class (see gear_dyn_ros.core.streams)."""
    if topic.qos == 'sensor':
        return qos_profile_sensor_data
    durability = (DurabilityPolicy.TRANSIENT_LOCAL if topic.qos == 'latched'
                  else DurabilityPolicy.VOLATILE)
    return QoSProfile(depth=topic.depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=durability)


def short(text, limit=MAX_TEXT):
    """Return ``text`` cut to ``limit`` characters (with a note of how much was cut)."""
    text = str(text)
    return text if len(text) <= limit else f'{text[:limit]}... ({len(text)} characters)'


def command_summary(data):
    """Length and first values of a command, for a log line of bounded size."""
    head = ', '.join(repr(float(v)) for v in data[:SHOWN_VALUES])
    more = ', ...' if len(data) > SHOWN_VALUES else ''
    return f'{len(data)} values: [{head}{more}]'


class SimNode(Node):
    """The ROS face of :class:`RealtimeSimulation`."""

    def __init__(self):
        super().__init__('gear_dyn_sim')
        p = declare(self, [spec for spec in PARAMETERS.values() if not spec.inherit])
        if p['record.path'] and os.path.lexists(p['record.path']) and not p['record.overwrite']:
            raise ConfigError(self.exists_reason(p['record.path']))
        cfg = load_config(p['gear_pair'])
        # backlash, damping_ratio: declared with the file's values, unless overridden.
        p.update(declare(self, [PARAMETERS[name] for name in MODEL_PARAMETERS], cfg))
        self.params = p = {name: p[name] for name in PARAMETERS}
        self.hardware_id = str(cfg.get('name') or p['gear_pair'])
        self.sim = RealtimeSimulation(
            cfg, p['initial_speed_rpm'], p['initial_torque_nm'],
            SamplingSettings(samples_per_mesh=p['samples_per_mesh']), p['max_speed_rate'],
            {k: p[k] for k in ('min_speed_rpm', 'max_speed_rpm', 'max_torque_nm')})
        for name in MODEL_PARAMETERS:
            if p[name] != cfg[PARAMETERS[name].inherit]:
                self.sim.set_parameter(name, p[name])
        self.sim.advance(0.0)
        self.get_logger().info('warming up the kernels')
        self.sim.warm_up()

        # Every topic from the one table (gear_dyn_ros.core.streams).
        self.pubs = {}
        handlers = {'cmd': self.on_cmd, 'annotations': self.on_annotation}
        for topic in TOPICS.values():
            if topic.key == 'clock' and not p['publish_clock']:
                continue
            if topic.role == 'publish':
                self.pubs[topic.key] = self.create_publisher(
                    message_class(topic.msg_type), topic.relative, qos_profile(topic),
                    **QUIET_PUB)
            elif topic.role == 'subscribe':
                self.create_subscription(message_class(topic.msg_type), topic.relative,
                                         handlers[topic.key], qos_profile(topic), **QUIET_SUB)
        if p['drive.topic']:
            self.create_subscription(JointState, p['drive.topic'], self.on_drive,
                                     qos_profile_sensor_data, **QUIET_SUB)
        self.poincare = PoincareSampler(p['poincare_rate'])
        self.clock_pub = self.pubs.get('clock')
        self.diag_pub = self.pubs['diagnostics']
        self.events_pub = self.pubs['events']
        self.recording_pub = self.pubs['recording']
        self.create_service(Trigger, '~/reset', self.on_reset)
        self.create_service(SetBool, '~/pause', self.on_pause)
        self.create_service(Trigger, '~/start_recording', self.on_start_recording)
        self.create_service(Trigger, '~/stop_recording', self.on_stop_recording)
        self.add_on_set_parameters_callback(self.on_set_parameters)

        self.paused = False
        self.rejected_commands = 0
        self.drive_messages = 0
        self.rejected_drive = 0
        self.rejected_parameters = 0
        self.overruns = 0
        self.ticks = 0
        self._throttle = {}
        self._window = {'wall': 0.0, 'sim': 0.0, 'counts': np.zeros(3), 'busy': 0.0}
        self.recorder = None
        self.rec_state = 'stopped'
        self.rec_path = ''
        self.rec_reason = ''
        # Full names of the recorded topics, by key: what the bag's channels are called.
        self.topic_names = {t.key: self.resolve_topic_name(t.relative) for t in RECORDED}
        if p['record.path']:
            self.start_recording()
        else:
            self.publish_recording_state()
        self._last_clock = 0.0
        self._last_diag = time.monotonic()
        self._last_tick = time.monotonic()
        # The simulation is the source of simulated time: its timers never follow /clock
        # (use_sim_time would stop them), they run on the steady clock.
        self.steady = RclpyClock(clock_type=ClockType.STEADY_TIME)
        period = p['timer_period'] if p['real_time_factor'] > 0 else 0.0
        self.timer = self.create_timer(period, self.tick, clock=self.steady)
        self.create_timer(1.0, self.publish_diagnostics, clock=self.steady)
        self.get_logger().info(
            f"running {cfg.get('name', p['gear_pair'])}: W = {self.sim.omega_ratio():.4f} at "
            f"{self.sim.speed} rpm, real_time_factor {p['real_time_factor']}")

    # -- recording ----------------------------------------------------------------------
    @staticmethod
    def exists_reason(path):
        return (f'record.path: {path} exists; set record.overwrite to true to replace it, '
                'or choose another path')

    def start_recording(self):
        """
        Open a bag at ``record.path`` and write the model description; (success, message).

        Refused (nothing changes) while recording, without a path, or when the path exists
        and ``record.overwrite`` is false.  A bag that cannot be opened fails the recording.
        """
        path = self.params['record.path']
        if self.rec_state == 'recording':
            return False, (f'already recording to {self.rec_path}; call ~/stop_recording '
                           'first')
        if not path:
            return False, ('record.path is empty: set the parameter record.path to the bag '
                           'file, then call ~/start_recording')
        exists = os.path.lexists(path)
        if exists and not self.params['record.overwrite']:
            return False, self.exists_reason(path)
        if exists:
            self.get_logger().warning(f'overwriting {path} (record.overwrite is true)')
        self.recorder, self.rec_path, self.rec_reason = None, path, ''
        desc = json.dumps(self.sim.describe(), default=float)
        # The metadata's topics: the node's own (absolute ones, /clock, are every node's).
        own = {t.key: self.topic_names[t.key] for t in RECORDED if not t.absolute}
        meta = {'gear_dyn_ros': {'model': desc,
                                 'node_parameters': json.dumps(self.params),
                                 'topics': json.dumps(own)}}
        try:
            self.recorder = BagWriter(path, meta, self.params['record.flush_period'],
                                      overwrite=self.params['record.overwrite'],
                                      compression=self.params['record.compression'],
                                      layout=self.params['record.format'])
            for topic in RECORDED:
                if topic.role != 'publish' or topic.key in self.pubs:
                    self.recorder.add_topic(self.topic_names[topic.key], topic.msg_type,
                                            topic.qos,
                                            None if topic.qos == 'sensor' else topic.depth)
            self.recorder.write(self.topic_names['config'], {'data': desc},
                                to_ns(self.sim.time))
        except Exception as exc:  # noqa: B902 - a recording failure must not stop the node
            self.recording_failed(exc)
            return False, f'recording failed: {self.rec_reason}'
        self.rec_state = 'recording'
        self.publish_recording_state()
        self.get_logger().info(f'recording to {path}')
        return True, f'recording to {path}'

    def stop_recording(self):
        """Close the bag (or acknowledge a failed recording); (success, message)."""
        if self.rec_state == 'failed':
            reason = self.rec_reason
            self.rec_state, self.rec_reason = 'stopped', ''
            self.publish_recording_state()
            text = (f'recording of {self.rec_path} had ended early ({reason}); '
                    'acknowledged, state stopped')
            self.get_logger().info(text)
            return True, text
        if self.rec_state != 'recording':
            return False, 'not recording'
        try:
            self.recorder.close()
        except Exception as exc:  # noqa: B902 - e.g. no room for the summary
            self.recording_failed(exc)
            return False, f'recording failed: {self.rec_reason}'
        self.rec_state = 'stopped'
        self.publish_recording_state()
        text = (f'bag closed: {self.recorder.path} ({self.recorder.messages} messages, '
                f'{self.recorder.size} bytes)')
        self.get_logger().info(text)
        return True, text

    def recording_failed(self, exc):
        """Report a recording failure once (log, state, diagnostics) and go on without it."""
        rec = self.recorder
        if rec is not None and not rec.closed:
            try:  # not a BagError: the writer did not close itself
                rec.close()
            except Exception:  # noqa: B902 - it is failing anyway
                pass
        self.rec_state = 'failed'
        self.rec_reason = short(exc)
        self.get_logger().error(f'recording failed: {self.rec_reason}; the simulation goes on')
        self.publish_recording_state()

    def recording_state(self):
        rec = self.recorder
        return {'state': self.rec_state, 'path': self.rec_path,
                'bytes': rec.size if rec is not None else 0,
                'messages': rec.messages if rec is not None else 0,
                'reason': self.rec_reason, 'time': self.sim.clock}

    def publish_recording_state(self):
        self.recording_pub.publish(String(data=json.dumps(self.recording_state())))

    def record(self, key, msg, t):
        """Write an rclpy message to the bag, if recording; a failure ends the recording."""
        if self.recorder is None or self.recorder.closed:
            return
        try:
            self.recorder.write(self.topic_names.get(key, key), message_fields(msg), to_ns(t))
        except Exception as exc:  # noqa: B902 - a recording failure must not stop the node
            self.recording_failed(exc)

    def record_fields(self, key, fields, t):
        """Write a message given as plain data, if recording (an open bag)."""
        if self.recorder is None or self.recorder.closed:
            return
        try:
            self.recorder.write(self.topic_names.get(key, key), fields, to_ns(t))
        except Exception as exc:  # noqa: B902 - a recording failure must not stop the node
            self.recording_failed(exc)

    def on_start_recording(self, request, response):
        response.success, response.message = self.start_recording()
        return response

    def on_stop_recording(self, request, response):
        response.success, response.message = self.stop_recording()
        return response

    # -- inputs -------------------------------------------------------------------------
    def warn_throttled(self, key, text, error=False):
        """Log at most one line a second per ``key``, saying how many were left out."""
        now = time.monotonic()
        last, skipped = self._throttle.get(key, (-1e9, 0))
        if now - last < 1.0:
            self._throttle[key] = (last, skipped + 1)
            return
        if skipped:
            text += f' ({skipped} more since the last such message)'
        log = self.get_logger()
        (log.error if error else log.warning)(text)
        self._throttle[key] = (now, 0)

    def on_cmd(self, msg):
        data = msg.data
        n = len(data)
        try:
            if n == 2:
                self.sim.command(float(data[0]), float(data[1]))
            elif n and n % 3 == 0:
                values = [float(v) for v in data]
                self.sim.schedule([(values[i + 2], values[i], values[i + 1])
                                   for i in range(0, n, 3)])
            else:
                raise ConfigError(f'cmd: {n} values; expected 2 [pinion_speed_rpm, '
                                  'pinion_torque_Nm] or triples [rpm, torque, t_apply, ...]')
        except ConfigError as exc:
            self.rejected_commands += 1
            self.warn_throttled('cmd', f'rejected command ({command_summary(data)}): '
                                f'{short(exc)}')
            return
        except Exception as exc:  # noqa: B902 - a bug must not stop the node; shown as one
            self.rejected_commands += 1
            self.warn_throttled('cmd', f'rejected command ({command_summary(data)}) after an '
                                f'internal error: {type(exc).__name__}: {short(exc)}',
                                error=True)
            return
        self.record('cmd', msg, self.sim.clock)

    def on_drive(self, msg):
        """Follow a drive message (``drive.topic``); a bad one is counted and logged."""
        try:
            rpm, torque = drive_command(msg.name, msg.velocity, msg.effort,
                                        self.params['drive.joint'], self.sim.direction,
                                        self.sim.torque)
            self.sim.command(rpm, torque)
        except ConfigError as exc:
            self.rejected_drive += 1
            self.warn_throttled('drive', f'rejected drive message: {short(exc)}')
            return
        except Exception as exc:  # noqa: B902 - a bug must not stop the node; shown as one
            self.rejected_drive += 1
            self.warn_throttled('drive', 'rejected drive message after an internal error: '
                                f'{type(exc).__name__}: {short(exc)}', error=True)
            return
        self.drive_messages += 1

    def on_annotation(self, msg):
        self.record_fields('annotations', {'data': msg.data}, self.sim.clock)

    def parameter_refused(self, params, reason):
        """Count and log a refused parameter set (each: they come from operators, rarely)."""
        self.rejected_parameters += 1
        names = ', '.join(repr(p.name) for p in params)
        self.get_logger().warning(f'refused parameter set {short(names, 100)}: '
                                  f'{short(reason)}')

    def set_parameters_atomically(self, parameter_list):
        """
        Set parameters (rclpy's method); every refusal is counted and logged.

        rclpy refuses wrong types, read-only and undeclared parameters itself, before the
        on-set callbacks run; the parameter services call this method, so counting here
        sees those refusals as well as the node's own.
        """
        try:
            # The table first, so that a value out of range is refused with its message
            # rather than with rclpy's range check behind it (ros/parameters.py).
            validated(PARAMETERS, parameter_list)
        except ConfigError as exc:
            self.parameter_refused(parameter_list, str(exc))
            return SetParametersResult(successful=False, reason=str(exc))
        try:
            result = super().set_parameters_atomically(parameter_list)
        except ParameterNotDeclaredException as exc:
            self.parameter_refused(parameter_list, f'not declared: {exc}')
            raise
        if not result.successful:
            self.parameter_refused(parameter_list, result.reason)
        return result

    def set_parameters(self, parameter_list):
        """Set parameters one at a time, each through :meth:`set_parameters_atomically`."""
        return [self.set_parameters_atomically([param]) for param in parameter_list]

    def on_set_parameters(self, params):
        """Check a parameter set (the table's rows, then the node's state); apply it all."""
        try:
            staged = validated(PARAMETERS, params)
            for i, (name, value) in enumerate(staged):
                if name in MODEL_PARAMETERS:
                    # The physics limits (load, TE over b) on every flank and torque in use.
                    staged[i] = (name, self.sim.check_parameter(name, value))
                if name in RECORD_TARGET and self.rec_state == 'recording':
                    raise ConfigError(f'{name}: cannot change while recording to '
                                      f'{self.rec_path}; call ~/stop_recording first')
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        for name, value in staged:
            if name in MODEL_PARAMETERS + ('max_speed_rate',):
                if name == 'max_speed_rate':
                    self.sim.max_speed_rate = value
                else:
                    self.sim.set_parameter(name, value)
                event = {'time': self.sim.time, 'name': name, 'value': value}
                self.get_logger().info(f'{name} = {value} from simulated t = '
                                       f'{self.sim.time:.6f} s')
                msg = String(data=json.dumps(event))
                self.events_pub.publish(msg)
                self.record('events', msg, self.sim.time)
            elif name == 'real_time_factor':
                # Time owed at the old pace is not owed at the new one.
                self.sim.drop_lag()
                self.set_rate(value)
            elif name == 'poincare_rate':
                self.poincare.rate = value
            self.params[name] = value
        return SetParametersResult(successful=True)

    def set_rate(self, rtf):
        """Restart the timer: free-running for 0.0, else the configured period."""
        self.timer.cancel()
        self.destroy_timer(self.timer)
        self.params['real_time_factor'] = rtf
        self.timer = self.create_timer(self.params['timer_period'] if rtf > 0 else 0.0,
                                       self.tick, clock=self.steady)

    def on_reset(self, request, response):
        t = self.sim.reset()
        response.success = True
        response.message = (f'state reset to static equilibrium at mesh phase 0, t = {t!r} s '
                            '(simulated)')
        return response

    def on_pause(self, request, response):
        self.paused = bool(request.data)
        self._last_tick = time.monotonic()
        response.success = True
        response.message = 'paused' if self.paused else 'running'
        return response

    # -- the tick -----------------------------------------------------------------------
    def tick(self):
        now = time.monotonic()
        wall = now - self._last_tick
        self._last_tick = now
        if self.paused:
            return
        rtf = self.params['real_time_factor']
        duration = self.params['fast_chunk'] if rtf == 0 else wall * rtf
        if rtf > 0 and wall > MAX_TICK_S:
            self.overruns += 1
            duration = MAX_TICK_S * rtf
        if self.rec_state == 'recording' and self.sim.apply_pending():
            self.record_fields('config', {'data': json.dumps(self.sim.describe(), default=float)},
                               self.sim.time)
        out = self.sim.advance(duration)
        self.ticks += 1
        # Serialize the whole tick and record it before publishing anything: a signal can
        # invalidate the context between two publishes, and the bag must hold every
        # message of a tick or none.  The same exact CDR bytes are published and recorded.
        # A topic nobody subscribes to and the bag does not take is not built at all.
        recording = self.rec_state == 'recording'
        listened = {key for key in TICK_TOPICS if key in self.pubs
                    and self.pubs[key].get_subscription_count()}
        wanted = listened | ({key for key in TICK_TOPICS if key in self.topic_names}
                             if recording else set())
        outgoing = []
        if out.time.size:
            counts = contact_counts(out)
            self._window['counts'] += counts
            if 'samples' in wanted:
                outgoing.append(('samples', samples_cdr(out), to_ns(out.time[0])))
            picked = self.poincare.pick(wall, out.section)  # spends credit either way
            if 'poincare' in wanted:
                for j in picked:
                    i = out.section[j]
                    outgoing.append(('poincare', poincare_cdr(
                        out.time[i], out.section_omega[j], out.dte[i], out.dte_rate[i]),
                        to_ns(out.time[i])))
            end_ns = to_ns(out.time[-1])
            if 'summary' in wanted:
                outgoing.append(('summary', summary_cdr(out, counts, self.sim.omega_ratio(),
                                                        out.speed[0], self.sim.torque),
                                 end_ns))
            if 'joint' in wanted:
                outgoing.append(('joint', joint_cdr(out), end_ns))
        if 'clock' in wanted and now - self._last_clock >= 0.01:
            self._last_clock = now
            outgoing.append(('clock', clock_cdr(self.sim.clock), to_ns(self.sim.clock)))
        if recording:
            # One pass over the tick's records; a failure ends the recording, not the tick.
            try:
                self.recorder.write_raw_many([(self.topic_names[key], raw, t_ns)
                                              for key, raw, t_ns in outgoing
                                              if key in self.topic_names])
            except Exception as exc:  # noqa: B902 - a recording failure must not stop the node
                self.recording_failed(exc)
        for key, raw, _ in outgoing:
            if key in listened:
                self.pubs[key].publish(raw)
        busy = time.monotonic() - now
        if rtf > 0 and busy > self.params['timer_period']:
            self.overruns += 1
        self._window['wall'] += wall
        self._window['sim'] += duration
        self._window['busy'] += busy

    def publish_diagnostics(self):
        w = self._window
        now = time.monotonic()
        span = max(now - self._last_diag, 1e-9)
        self._last_diag = now
        counts = w['counts']
        total = max(counts.sum(), 1.0)
        values = {
            'achieved_real_time_factor': w['sim'] / span,
            'requested_real_time_factor': self.params['real_time_factor'],
            'cpu_fraction_of_one_core': w['busy'] / span,
            'overruns': self.overruns, 'ticks': self.ticks,
            'rejected_commands': self.rejected_commands,
            'drive_topic': self.params['drive.topic'], 'drive_messages': self.drive_messages,
            'rejected_drive': self.rejected_drive,
            'rejected_parameters': self.rejected_parameters,
            'simulated_time_s': self.sim.clock, 'pinion_speed_rpm': self.sim.speed,
            'pinion_torque_nm': self.sim.torque, 'omega_ratio': self.sim.omega_ratio(),
            'flank': self.sim.flank_name(), 'paused': self.paused,
            'frac_backside': counts[0] / total, 'frac_separation': counts[1] / total,
            'frac_drive': counts[2] / total,
            'recorder': self.recorder_text(),
            'lag_s': float(getattr(self.sim, 'lag_s', 0.0)),
        }
        rec = self.recording_state()
        values.update({'recording_state': rec['state'], 'recording_path': rec['path'],
                       'recording_bytes': rec['bytes'], 'recording_messages': rec['messages'],
                       'recording_error': rec['reason']})
        self._window = {'wall': 0.0, 'sim': 0.0, 'counts': np.zeros(3), 'busy': 0.0}
        rtf = self.params['real_time_factor']
        lagging = (rtf > 0 and not self.paused
                   and values['achieved_real_time_factor'] < 0.9 * rtf)
        level, texts = DiagnosticStatus.OK, []
        if self.rec_state == 'failed':
            level = DiagnosticStatus.ERROR
            texts.append(f'recording failed: {self.rec_reason}')
        if lagging:
            level = max(level, DiagnosticStatus.WARN)
            texts.append('cannot keep up with the real-time factor')
        if not texts:
            texts.append('paused' if self.paused else 'running')
        status = DiagnosticStatus(
            level=level, name='gear_dyn_sim: simulation', hardware_id=self.hardware_id,
            message='; '.join(texts),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp.sec, arr.header.stamp.nanosec = to_stamp(self.sim.clock)
        self.diag_pub.publish(arr)
        if self.rec_state == 'recording':
            self.publish_recording_state()

    def recorder_text(self):
        rec = self.recorder
        if self.rec_state == 'failed':
            return f'failed: {self.rec_reason}'
        if rec is None:
            return 'off'
        text = f'{rec.path} ({rec.messages} messages)'
        return text if self.rec_state == 'recording' else f'stopped: {text}'

    def close(self):
        """Close the bag at shutdown, or say how the recording ended."""
        if self.rec_state == 'recording':
            try:
                self.recorder.close()
                text = f'bag closed: {self.recorder.path} ({self.recorder.messages} messages)'
            except Exception as exc:  # noqa: B902 - report, the process ends anyway
                text = f'recording of {self.rec_path} ended early: {short(exc)}'
            self.rec_state = 'stopped'
        elif self.rec_state == 'failed':
            text = f'recording of {self.rec_path} ended early: {self.rec_reason}'
        else:
            return
        if self.context.ok():
            self.get_logger().info(text)
        else:
            print(f'[gear_dyn_sim] {text}', flush=True)


def interrupted(exc):
    """Whether ``exc`` was caused by a KeyboardInterrupt (SIGINT)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class StopRequest:
    """Signal handler that only records that a stop was asked for (SIGINT, SIGTERM)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum = None
        self.installed = False

    def __call__(self, signum, frame):
        self.signum = signum

    def install(self):
        """Install for SIGINT and SIGTERM (main thread only); whether it was installed."""
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                signal.signal(sig, self)
            self.installed = True
        return self.installed

    def ignore(self):
        """
        Ignore both signals from now on: the node has stopped and the process is ending.

        Python's own handling would come back at interpreter exit, and one more SIGINT then
        turned a clean exit into death by the signal (exit status -2).
        """
        if self.installed:
            for sig in self.SIGNALS:
                signal.signal(sig, signal.SIG_IGN)


def main(args=None):
    """Entry point of ``sim_node``."""
    stop = StopRequest()
    # Our handlers instead of rclpy's: rclpy's shut the context down and pass SIGINT on to
    # Python's handler, whose KeyboardInterrupt lands wherever the main thread is.
    own = stop.install()
    rclpy.init(args=args, signal_handler_options=(SignalHandlerOptions.NO if own else None))
    node = executor = None
    try:
        node = SimNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while stop.signum is None and executor.context.ok():
            executor.spin_once(timeout_sec=STOP_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy's RCLError from a callback that was running when the context was shut
        # down (by rclpy's handlers, outside the main thread); anything else is re-raised.
        if rclpy.ok():
            raise
    except GearDynError as exc:
        print(f'sim_node: error: {exc}', flush=True)
        raise SystemExit(2)
    except Exception as exc:  # noqa: B902 - only an interrupted call is a shutdown
        # With rclpy's handlers SIGINT raises KeyboardInterrupt wherever the main thread
        # is; inside a numba dispatcher it comes out as a SystemError caused by it.
        if not interrupted(exc):
            raise
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        stop.ignore()


if __name__ == '__main__':
    main()
