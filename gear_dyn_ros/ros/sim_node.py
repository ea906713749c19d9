"""
``sim_node``: the node ``gear_dyn_sim`` streams the gear dynamics in (scaled) real time.

A steady wall timer drives :class:`gear_dyn_ros.realtime.RealtimeSimulation`: each tick
advances simulated time by the measured wall time x ``real_time_factor`` in one kernel
call and publishes every sample of that interval, batched, stamped in simulated time.
"""

import json
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from ..bag import BagWriter, message_fields, sample_stream_cdr
from ..config import load_config
from ..params import ConfigError, NODE
from ..realtime import RealtimeSimulation

STREAMS = (('dte', 'dte'), ('dte_rate', 'dte_rate'), ('contact_state', 'contact'),
           ('mesh_force', 'force'))
STREAM_KEYS = tuple(key for _, key in STREAMS)
# No QoS event handlers: rclpy adds each to the wait set on every spin, which at 100 ticks
# per second costs more CPU than the simulation itself.
QUIET_PUB = {'event_callbacks': PublisherEventCallbacks(use_default_callbacks=False)}
QUIET_SUB = {'event_callbacks': SubscriptionEventCallbacks(use_default_callbacks=False)}
MAX_TICK_S = 0.25


def descriptor(spec):
    """
    Build the ParameterDescriptor of a spec row: description with the allowed values.

    Ranges are stated in the text rather than as descriptor ranges, so that every value
    reaches the node's own validation (one message format, every rejection counted).
    """
    text = f'{spec.description}; allowed: {spec.allowed()}'
    return ParameterDescriptor(description=text, read_only=spec.read_only)


def stamp(t):
    """(sec, nanosec) of a simulated time in seconds."""
    ns = int(round(t * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


class SimNode(Node):
    """The ROS face of :class:`RealtimeSimulation`."""

    def __init__(self):
        super().__init__('gear_dyn_sim')
        for name, spec in NODE.items():
            self.declare_parameter(name, spec.default, descriptor(spec))
        p = {name: self.get_parameter(name).value for name in NODE}
        for name, spec in NODE.items():
            p[name] = spec.validate(p[name])
        self.params = p
        cfg = load_config(p['gear_pair'])
        changes = {}
        if p['backlash'] > 0:
            changes['backlash'] = p['backlash']
        if p['damping_ratio'] >= 0:
            changes['damping_ratio'] = p['damping_ratio']
        self.sim = RealtimeSimulation(
            cfg, p['initial_speed_rpm'], p['initial_torque_nm'], p['samples_per_mesh'],
            p['max_speed_rate'],
            {k: p[k] for k in ('min_speed_rpm', 'max_speed_rpm', 'max_torque_nm')})
        for name, value in changes.items():
            self.sim.set_parameter(name, value)
        self.sim.advance(0.0)
        self.get_logger().info('warming up the kernels')
        self.sim.warm_up()

        self.pubs = {key: self.create_publisher(Float64MultiArray, f'~/{topic}',
                                                qos_profile_sensor_data, **QUIET_PUB)
                     for topic, key in STREAMS}
        self.joint_pub = self.create_publisher(JointState, '~/joint_states',
                                               qos_profile_sensor_data, **QUIET_PUB)
        self.clock_pub = (self.create_publisher(Clock, '/clock', 10, **QUIET_PUB)
                          if p['publish_clock'] else None)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10, **QUIET_PUB)
        self.events_pub = self.create_publisher(String, '~/parameter_changes', 10, **QUIET_PUB)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(Float64MultiArray, '~/cmd', self.on_cmd, reliable,
                                 **QUIET_SUB)
        self.create_subscription(String, '~/annotations', self.on_annotation,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
                                 **QUIET_SUB)
        self.create_service(Trigger, '~/reset', self.on_reset)
        self.create_service(SetBool, '~/pause', self.on_pause)
        self.add_on_set_parameters_callback(self.on_set_parameters)

        self.paused = False
        self.rejected_commands = 0
        self.rejected_parameters = 0
        self.overruns = 0
        self.ticks = 0
        self._last_warn = 0.0
        self._window = {'wall': 0.0, 'sim': 0.0, 'counts': np.zeros(3), 'busy': 0.0}
        self.recorder = None
        self.topic_names = {key: self.resolve_topic_name(f'~/{topic}')
                            for topic, key in STREAMS}
        self.topic_names.update({'joint': self.resolve_topic_name('~/joint_states'),
                                 'cmd': self.resolve_topic_name('~/cmd'),
                                 'annotations': self.resolve_topic_name('~/annotations'),
                                 'events': self.resolve_topic_name('~/parameter_changes'),
                                 'config': self.resolve_topic_name('~/model_config')})
        if p['record.path']:
            self.start_recorder(p['record.path'], p['record.flush_period'])
        self._last_clock = 0.0
        self._last_diag = time.monotonic()
        self._last_tick = time.monotonic()
        period = p['timer_period'] if p['real_time_factor'] > 0 else 0.0
        self.timer = self.create_timer(period, self.tick)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(
            f"running {cfg.get('name', p['gear_pair'])}: W = {self.sim.omega_ratio():.4f} at "
            f"{self.sim.speed} rpm, real_time_factor {p['real_time_factor']}")

    # -- recording ----------------------------------------------------------------------
    def start_recorder(self, path, flush_period):
        """Open the bag and write the model description as metadata and a topic."""
        desc = json.dumps(self.sim.describe(), default=float)
        meta = {'gear_dyn_ros': {'model': desc,
                                 'node_parameters': json.dumps(self.params),
                                 'topics': json.dumps(self.topic_names)}}
        self.recorder = BagWriter(path, meta, flush_period)
        for key in STREAM_KEYS:
            self.recorder.add_topic(self.topic_names[key], 'std_msgs/msg/Float64MultiArray')
        self.recorder.add_topic(self.topic_names['joint'], 'sensor_msgs/msg/JointState')
        self.recorder.add_topic(self.topic_names['cmd'], 'std_msgs/msg/Float64MultiArray',
                                'reliable')
        self.recorder.add_topic(self.topic_names['events'], 'std_msgs/msg/String',
                                'reliable')
        self.recorder.add_topic(self.topic_names['annotations'], 'std_msgs/msg/String',
                                'reliable')
        self.recorder.add_topic(self.topic_names['config'], 'std_msgs/msg/String',
                                'reliable')
        if self.clock_pub is not None:
            self.recorder.add_topic('/clock', 'rosgraph_msgs/msg/Clock', 'reliable')
        self.recorder.write(self.topic_names['config'], {'data': desc}, 0)
        self.get_logger().info(f'recording to {path}')

    def record(self, key, msg, t):
        if self.recorder is not None:
            self.recorder.write(self.topic_names.get(key, key), message_fields(msg),
                                int(round(t * 1e9)))

    # -- inputs -------------------------------------------------------------------------
    def warn_throttled(self, text):
        now = time.monotonic()
        if now - self._last_warn >= 1.0:
            self.get_logger().warning(text)
            self._last_warn = now

    def on_cmd(self, msg):
        data = [float(v) for v in msg.data]
        self.record('cmd', msg, self.sim.clock)
        try:
            if len(data) == 2:
                self.sim.command(data[0], data[1])
            elif data and len(data) % 3 == 0:
                self.sim.schedule([(data[i + 2], data[i], data[i + 1])
                                   for i in range(0, len(data), 3)])
            else:
                raise ConfigError(f'cmd: {len(data)} values; expected 2 [pinion_speed_rpm, '
                                  'pinion_torque_Nm] or triples [rpm, torque, t_apply, ...]')
        except ConfigError as exc:
            self.rejected_commands += 1
            self.warn_throttled(f'rejected command {data}: {exc}')

    def on_annotation(self, msg):
        if self.recorder is not None:
            self.recorder.write(self.topic_names['annotations'], {'data': msg.data},
                                int(round(self.sim.clock * 1e9)))

    def on_set_parameters(self, params):
        staged = []
        for param in params:
            spec = NODE.get(param.name)
            if spec is None:
                continue
            try:
                value = spec.validate(param.value)
                if param.name == 'backlash' and value == 0.0:
                    raise ConfigError('backlash: 0.0 only means "file value" at start; '
                                      'give a value > 0 m')
                if param.name == 'damping_ratio' and value < 0.0:
                    raise ConfigError('damping_ratio: invalid value; allowed: [0.0, 1.0)')
            except ConfigError as exc:
                self.rejected_parameters += 1
                return SetParametersResult(successful=False, reason=str(exc))
            staged.append((param.name, value))
        for name, value in staged:
            if name in ('backlash', 'damping_ratio'):
                self.sim.set_parameter(name, value)
                event = {'time': self.sim.time, 'name': name, 'value': value}
                self.get_logger().info(f'{name} = {value} from simulated t = '
                                       f'{self.sim.time:.6f} s')
                msg = String(data=json.dumps(event))
                self.events_pub.publish(msg)
                self.record('events', msg, self.sim.time)
            elif name == 'real_time_factor':
                self.set_rate(value)
            self.params[name] = value
        return SetParametersResult(successful=True)

    def set_rate(self, rtf):
        """Restart the timer: free-running for 0.0, else the configured period."""
        self.timer.cancel()
        self.destroy_timer(self.timer)
        self.params['real_time_factor'] = rtf
        self.timer = self.create_timer(self.params['timer_period'] if rtf > 0 else 0.0,
                                       self.tick)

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
        if self.recorder is not None and self.sim.apply_pending():
            self.recorder.write(self.topic_names['config'],
                                {'data': json.dumps(self.sim.describe(), default=float)},
                                int(round(self.sim.time * 1e9)))
        out = self.sim.advance(duration)
        self.ticks += 1
        n = out.time.size
        # Serialize the whole tick and record it before publishing anything: a signal can
        # invalidate the context between two publishes, and the bag must hold every
        # stream of a tick or none.
        outgoing = []
        if n:
            stamp_ns = int(round(out.time[0] * 1e9))
            for key in STREAM_KEYS:
                outgoing.append((self.pubs[key], self.topic_names[key],
                                 sample_stream_cdr(out.time, getattr(out, key)), stamp_ns,
                                 None))
            js = JointState()
            js.header.stamp.sec, js.header.stamp.nanosec = stamp(out.time[-1])
            js.name = ['pinion', 'gear']
            js.position = list(out.angle)
            js.velocity = list(out.speed)
            js.effort = list(out.torque)
            outgoing.append((self.joint_pub, self.topic_names['joint'], serialize_message(js),
                             int(round(out.time[-1] * 1e9)), js))
            counts = np.bincount(out.contact.astype(np.int64) + 1, minlength=3)
            self._window['counts'] += counts
        if self.clock_pub is not None and now - self._last_clock >= 0.01:
            self._last_clock = now
            clk = Clock()
            clk.clock.sec, clk.clock.nanosec = stamp(self.sim.clock)
            outgoing.append((self.clock_pub, '/clock', serialize_message(clk),
                             int(round(self.sim.clock * 1e9)), clk))
        if self.recorder is not None:
            # Exact CDR in the bag: the streams' bytes as they are, rclpy messages through
            # the bag's encoder (serialize_message leaves padding bytes uninitialized).
            for _, topic, raw, t_ns, msg in outgoing:
                if msg is None:
                    self.recorder.write_raw(topic, raw, t_ns)
                else:
                    self.recorder.write(topic, message_fields(msg), t_ns)
        for pub, _, raw, _, _ in outgoing:
            pub.publish(raw)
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
            'rejected_parameters': self.rejected_parameters,
            'simulated_time_s': self.sim.clock, 'pinion_speed_rpm': self.sim.speed,
            'pinion_torque_nm': self.sim.torque, 'omega_ratio': self.sim.omega_ratio(),
            'flank': self.sim.flank_name(), 'paused': self.paused,
            'frac_backside': counts[0] / total, 'frac_separation': counts[1] / total,
            'frac_drive': counts[2] / total,
            'recorder': ('off' if self.recorder is None else
                         f'{self.recorder.path} ({self.recorder.messages} messages)'),
        }
        self._window = {'wall': 0.0, 'sim': 0.0, 'counts': np.zeros(3), 'busy': 0.0}
        rtf = self.params['real_time_factor']
        lagging = rtf > 0 and values['achieved_real_time_factor'] < 0.9 * rtf
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if lagging else DiagnosticStatus.OK,
            name='gear_dyn_sim: simulation', hardware_id='gear_dyn_ros',
            message=('cannot keep up with the real-time factor' if lagging else
                     'paused' if self.paused else 'running'),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp.sec, arr.header.stamp.nanosec = stamp(self.sim.clock)
        self.diag_pub.publish(arr)

    def close(self):
        if self.recorder is not None:
            self.recorder.close()
            text = f'bag closed: {self.recorder.path} ({self.recorder.messages} messages)'
            if self.context.ok():
                self.get_logger().info(text)
            else:
                print(f'[gear_dyn_sim] {text}', flush=True)


def main(args=None):
    """Entry point of ``sim_node``."""
    rclpy.init(args=args)
    node = None
    try:
        node = SimNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy's RCLError from a callback that was running when a signal shut the
        # context down; anything else is re-raised.
        if rclpy.ok():
            raise
    except ConfigError as exc:
        print(f'sim_node: error: {exc}', flush=True)
        raise SystemExit(2)
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == '__main__':
    main()
