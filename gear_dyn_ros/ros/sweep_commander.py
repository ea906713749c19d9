"""
``sweep_commander``: drive sim_node through stepped up/down speed sweeps.

The node is ``gear_dyn_sweep``.  For each sweep (each direction, and each value of an
optional backlash or damping study) it sets the study parameter through sim_node's
parameter services, jumps to the first speed, pauses sim_node, resets it to static
equilibrium at mesh phase 0, sends the whole schedule of steps
(:mod:`gear_dyn_ros.realtime.schedule`) as one command and the step markers as annotations (which
sim_node records in its bag), resumes it and follows /clock until the last step ends.
Everything is counted in simulated time, so it works at any real-time factor.  If /clock
stops advancing for ``timeout_s`` of wall time, sim_node is reported gone and the
commander exits with status 1; bad parameters exit with status 2.
"""

import json
import re
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from .parameters import declare, on_set_callback
from ..analysis.sweep import omega_grid
from ..core.config import load_config
from ..core.errors import ConfigError, GearDynError
from ..core.model import physical_flank
from ..core.params import COMMANDER, PHYSICAL
from ..core.streams import TOPICS
from ..core.timebase import from_stamp
from ..realtime.schedule import command_schedule, plan


class SweepFailed(RuntimeError):
    """sim_node did not do what the sweep needs (gone, refused, timed out)."""


class SweepCommander(Node):
    """Sequential driver of sim_node; :meth:`run` returns the exit status."""

    def __init__(self):
        super().__init__('gear_dyn_sweep')
        self.p = declare(self, COMMANDER.values())
        # Read once here: a later set is checked like this, but does not change the sweep.
        self.add_on_set_parameters_callback(on_set_callback(COMMANDER))
        target = '/' + self.p['target'].strip('/')
        cfg = load_config(self.p['gear_pair'])
        self.scales = physical_flank(cfg, self.p['flank']).scales
        self.omegas = self._range()
        self.values = self._study_values()
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        # sim_node's topics, named by its table (gear_dyn_ros.core.streams).
        self.cmd = self.create_publisher(Float64MultiArray, f"{target}/{TOPICS['cmd'].name}",
                                         reliable)
        self.notes = self.create_publisher(String, f"{target}/{TOPICS['annotations'].name}",
                                           reliable)
        self.markers = self.create_publisher(String, '~/markers', reliable)
        self.clock = None
        self.clock_wall = time.monotonic()
        self.speed = None
        self.create_subscription(Clock, TOPICS['clock'].name, self.on_clock, 10)
        self.create_subscription(JointState, f"{target}/{TOPICS['joint'].name}", self.on_joint,
                                 qos_profile_sensor_data)
        self.reset_client = self.create_client(Trigger, f'{target}/reset')
        self.pause_client = self.create_client(SetBool, f'{target}/pause')
        self.param_client = AsyncParameterClient(self, self.p['target'])

    def _range(self):
        p = self.p
        if p['unit'] == 'omega':
            return omega_grid(p['start'], p['stop'], p['step'])
        rpm = omega_grid(p['start'], p['stop'], p['step'])
        return [self.scales.omega_ratio(r) for r in rpm]

    def _study_values(self):
        name, text = self.p['sweep_parameter'], self.p['sweep_values'].strip()
        if not name:
            if text:
                raise ConfigError('sweep_values: given without sweep_parameter')
            return [None]
        try:
            values = [float(v) for v in text.split(',') if v.strip()]
        except ValueError:
            raise ConfigError(f'sweep_values: invalid value {text!r}; allowed: '
                              'comma-separated numbers') from None
        if not values:
            raise ConfigError(f'sweep_values: empty; give the values of {name}')
        return [PHYSICAL[name].validate(v) for v in values]

    # -- callbacks and waiting ------------------------------------------------------
    def on_clock(self, msg):
        t = from_stamp(msg.clock.sec, msg.clock.nanosec)
        if self.clock is None or t != self.clock:
            self.clock_wall = time.monotonic()
        self.clock = t

    def on_joint(self, msg):
        self.speed = msg.velocity[0] * 30.0 / 3.141592653589793

    def wait(self, condition, what, timeout=None):
        """Spin until ``condition()``; raise SweepFailed naming ``what`` on timeout."""
        end = time.monotonic() + (timeout or self.p['timeout_s'])
        while not condition():
            if time.monotonic() > end:
                raise SweepFailed(f'timed out waiting for {what}')
            rclpy.spin_once(self, timeout_sec=0.02)

    def call(self, client, request, what):
        if not client.wait_for_service(timeout_sec=self.p['timeout_s']):
            raise SweepFailed(f'sim_node service for {what} not available')
        future = client.call_async(request)
        self.wait(future.done, what)
        result = future.result()
        if not result.success:
            raise SweepFailed(f'{what} refused: {result.message}')
        return result

    def note(self, payload):
        text = json.dumps(payload)
        self.notes.publish(String(data=text))
        self.markers.publish(String(data=text))

    def follow(self, t_end, steps):
        """Follow /clock until ``t_end``; report progress; detect a vanished sim_node."""
        done = 0
        while self.clock is None or self.clock < t_end:
            rclpy.spin_once(self, timeout_sec=0.05)
            if time.monotonic() - self.clock_wall > self.p['timeout_s']:
                at = sum(s.t_end <= (self.clock or 0.0) for s in steps)
                raise SweepFailed(f'sim_node stopped: no /clock progress for '
                                  f"{self.p['timeout_s']} s at simulated t = {self.clock} "
                                  f'(step {at} of {len(steps)})')
            now = sum(s.t_end <= self.clock for s in steps) if self.clock else 0
            if now * 10 // len(steps) > done * 10 // len(steps):
                self.get_logger().info(f'{now}/{len(steps)} steps '
                                       f'(W = {steps[min(now, len(steps) - 1)].omega:.4f})')
            done = now

    # -- the sweep --------------------------------------------------------------------
    def one_sweep(self, index, direction, study):
        torque = self.p['torque_nm']
        steps = plan(self.scales, self.omegas, direction, self.p['transient'],
                     self.p['record'], torque, 0.0, index, self.p['flank'] == 'reverse')
        first = steps[0]
        self.cmd.publish(Float64MultiArray(data=[first.rpm, torque, self.clock]))
        self.wait(lambda: self.speed is not None and abs(self.speed - first.rpm)
                  <= 1e-9 * abs(first.rpm), f'the first speed {first.rpm:.3f} rpm')
        self.call(self.pause_client, SetBool.Request(data=True), 'pause')
        reply = self.call(self.reset_client, Trigger.Request(), 'reset')
        match = re.search(r't = ([-+0-9.eE]+) s', reply.message)
        if not match:
            raise SweepFailed(f'reset reply has no time: {reply.message!r}')
        t0 = float(match.group(1))
        steps = plan(self.scales, self.omegas, direction, self.p['transient'],
                     self.p['record'], torque, t0, index, self.p['flank'] == 'reverse')
        extra = {'study': study}
        self.note({'type': 'sweep_start', 'sweep': index, 'direction': direction,
                   'steps': len(steps), 't_start': t0, 'study': study,
                   'flank': self.p['flank']})
        for s in steps:
            self.note(s.marker(**extra))
        if len(steps) > 1:
            self.cmd.publish(Float64MultiArray(data=command_schedule(steps)))
        self.call(self.pause_client, SetBool.Request(data=False), 'resume')
        self.clock_wall = time.monotonic()
        self.follow(steps[-1].t_end, steps)
        self.note({'type': 'sweep_end', 'sweep': index, 'direction': direction,
                   't_end': steps[-1].t_end})
        return len(steps)

    def run(self):
        """Run every sweep; returns 0 when done, 1 when sim_node failed the sweep."""
        try:
            self.wait(lambda: self.clock is not None and self.speed is not None,
                      f"sim_node '{self.p['target']}' (/clock and joint_states)",
                      self.p['startup_timeout_s'])
            if not self.param_client.wait_for_services(timeout_sec=self.p['timeout_s']):
                raise SweepFailed('sim_node parameter services not available')
            directions = (('up', 'down') if self.p['direction'] == 'both'
                          else (self.p['direction'],))
            index = 0
            for value in self.values:
                study = {}
                if value is not None:
                    name = self.p['sweep_parameter']
                    future = self.param_client.set_parameters([Parameter(name, value=value)])
                    self.wait(future.done, f'setting {name}')
                    result = future.result().results[0]
                    if not result.successful:
                        raise SweepFailed(f'{name} = {value} refused: {result.reason}')
                    t_set = self.clock
                    self.wait(lambda: self.clock > t_set, f'{name} to apply')
                    study = {name: value}
                for direction in directions:
                    n = self.one_sweep(index, direction, study)
                    self.get_logger().info(f'sweep {index} ({direction}{", " if study else ""}'
                                           f'{study or ""}) done: {n} steps')
                    index += 1
            self.note({'type': 'done', 'sweeps': index})
            end = time.monotonic() + 0.5
            while time.monotonic() < end:  # let the reliable markers go out
                rclpy.spin_once(self, timeout_sec=0.05)
            print(f'sweep_commander: {index} sweeps done', flush=True)
            return 0
        except SweepFailed as exc:
            print(f'sweep_commander: error: {exc}', file=sys.stderr, flush=True)
            return 1


def main(args=None):
    """Entry point of ``sweep_commander``."""
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        node = SweepCommander()
        status = node.run()
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 130
    except GearDynError as exc:
        print(f'sweep_commander: error: {exc}', file=sys.stderr, flush=True)
        status = 2
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    sys.exit(status)


if __name__ == '__main__':
    main()
