"""
sim_node as a real process, talked to by a real rclpy client (localhost-only DDS).

The sample stream is ``~/samples`` (sensor_msgs/PointCloud2, every signal of a tick in one
message; :class:`rosutil.Samples` gives it per signal as the (t, value) pairs the checks
compare); the human-facing ``~/poincare`` and ``~/summary``, the drive input, the parameter
ranges, the launch file and the bag formats are checked at the end.
"""

import json
import math
from pathlib import Path
import re
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from mcap.reader import make_reader, NonSeekingReader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_sensor_data
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from rosutil import batch, Samples, spin_until
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger
import yaml

from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import physical_flank
from gear_dyn_ros.core.streams import SAMPLE_FIELDS, SUMMARY_FIELDS
from gear_dyn_ros.core.timebase import from_stamp, to_stamp
from gear_dyn_ros.engine import GearSolver

pytestmark = pytest.mark.ros
NS = '/gear_dyn_sim'
FAST_RAMP = 'max_speed_rate:=1000000.0'


RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class Streams:
    """Collects the samples (per signal), joint states, clock, diagnostics and the rest."""

    def __init__(self, node, ns=NS):
        self.batches = Samples(node, ns)
        self.msgs = self.batches.msgs
        self.joint, self.clock, self.diag, self.events = [], [], [], []
        self.poincare, self.summary, self.raw = [], [], []
        node.create_subscription(JointState, f'{ns}/joint_states', self.joint.append,
                                 qos_profile_sensor_data)
        node.create_subscription(PointStamped, f'{ns}/poincare', self.poincare.append,
                                 RELIABLE)
        node.create_subscription(JointState, f'{ns}/summary', self.summary.append, RELIABLE)
        node.create_subscription(PointCloud2, f'{ns}/samples', self.raw.append,
                                 qos_profile_sensor_data, raw=True)
        node.create_subscription(Clock, '/clock', self.clock.append, 10)
        node.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 10)
        node.create_subscription(String, f'{ns}/parameter_changes', self.events.append, 10)

    def samples(self, name):
        data = [np.asarray(m.data).reshape(-1, 2) for m in self.msgs[name]]
        return np.concatenate(data) if data else np.zeros((0, 2))

    def diag_values(self):
        return {kv.key: kv.value for kv in self.diag[-1].status[0].values}

    def clock_s(self):
        c = self.clock[-1].clock
        return c.sec + c.nanosec * 1e-9


def consecutive_run(msgs, need=15):
    """
    Return the longest run of ``~/samples`` messages that follow without a lost one.

    The topic is best effort (sensor data QoS): a subscriber that falls behind on a loaded
    machine may lose a message, which is not the node's gap.  A message follows its
    predecessor when its first sample comes one sample interval after the other's last.
    """
    runs, run = [], msgs[:1]
    for prev, msg in zip(msgs, msgs[1:]):
        t_prev, t = np.asarray(prev.data)[0::2], np.asarray(msg.data)[0::2]
        step = t_prev[-1] - t_prev[-2]
        if abs(t[0] - t_prev[-1] - step) <= 1e-6 * step:
            run.append(msg)
        else:
            runs.append(run)
            run = [msg]
    best = max(runs + [run], key=len)
    assert len(best) >= need, [len(r) for r in runs + [run]]
    return best


def test_streams_tile_time_and_equal_the_offline_engine(start_node, ros_client):
    node, ex = ros_client
    streams = Streams(node)
    start_node('initial_speed_rpm:=3000.0')
    assert spin_until(ex, lambda: len(streams.msgs['dte']) >= 30, timeout=60)
    msgs = consecutive_run(streams.msgs['dte'][5:])
    # One PointCloud2 a tick: its own layout names the fields (float64, little endian), the
    # header is stamped at the first sample, and rosbags decodes it without our help.
    from rosbags.typesys import get_typestore, Stores
    cloud = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(bytes(streams.raw[-1]),
                                                             'sensor_msgs/msg/PointCloud2')
    assert [(f.name, f.offset, f.datatype, f.count) for f in cloud.fields] == [
        (f.path, 8 * i, 8, 1) for i, f in enumerate(SAMPLE_FIELDS)]
    assert (cloud.height, cloud.point_step, cloud.is_bigendian) == (1, 40, False)
    assert cloud.row_step == 40 * cloud.width and len(cloud.data) == cloud.row_step
    first = np.frombuffer(cloud.data, '<f8').reshape(-1, 5)[0, 0]
    assert (cloud.header.stamp.sec, cloud.header.stamp.nanosec) == to_stamp(first)
    cfg = load_config('nasa_12_36')
    flank = physical_flank(cfg, 'forward')
    omega = flank.scales.omega_ratio(3000.0)
    dt = 2 * math.pi / (omega * 32) / flank.scales.omega_n
    times = np.concatenate([np.asarray(m.data)[0::2] for m in msgs])
    # Consecutive messages tile time: no gap, no overlap.
    assert np.allclose(np.diff(times), dt, rtol=1e-6)
    # Same inputs offline: static equilibrium at t = 0, constant speed and torque.
    k = np.round(times / dt).astype(int)
    solver = GearSolver(flank.model, omega, 32)
    offline = solver.step(n_samples=int(k.max()) + 2000)
    values = np.concatenate([np.asarray(m.data)[1::2] for m in msgs])
    b, k0 = flank.scales.half_backlash, flank.scales.k0
    assert np.allclose(values, offline.dte[k - 1] * b, rtol=1e-9, atol=1e-15)
    # The three streams carry the same samples: each matches the offline run at its times.
    for name, expected in (('contact_state', offline.contact.astype(float)),
                           ('mesh_force', offline.force * k0 * b),
                           ('dte_rate', offline.dte_rate * b * flank.scales.omega_n)):
        got = streams.samples(name)
        idx = np.round(got[:, 0] / dt).astype(int)
        assert np.allclose(got[:, 0], idx * dt, rtol=1e-9)
        idx, got = idx[idx <= expected.size], got[idx <= expected.size]
        assert idx.size > 1000
        assert np.allclose(got[:, 1], expected[idx - 1], rtol=1e-9, atol=1e-9)


def wait_diag(ex, streams, predicate, timeout=15):
    return spin_until(ex, lambda: bool(streams.diag) and predicate(streams.diag_values()),
                      timeout=timeout)


def test_commands_change_speed_and_contact_and_bad_ones_are_counted(start_node, ros_client):
    node, ex = ros_client
    streams = Streams(node)
    proc = start_node('initial_speed_rpm:=1000.0', FAST_RAMP)
    cmd = node.create_publisher(Float64MultiArray, f'{NS}/cmd', 10)
    assert spin_until(ex, lambda: cmd.get_subscription_count() > 0 and streams.joint,
                      timeout=60)
    assert np.all(streams.samples('contact_state')[:, 1] == 1.0)
    scales = physical_flank(load_config('nasa_12_36'), 'forward').scales
    resonant = scales.pinion_rpm(1.0)
    cmd.publish(Float64MultiArray(data=[resonant, 537.12]))
    target = resonant * math.pi / 30
    assert spin_until(ex, lambda: abs(streams.joint[-1].velocity[0] - target) < 1e-6 * target,
                      timeout=20)
    for store in streams.msgs.values():
        store.clear()
    assert spin_until(ex, lambda: (streams.samples('contact_state')[:, 1] == 0.0).any(),
                      timeout=30)
    for bad in ([1.0, 2.0, 3.0, 4.0], [float('nan'), 10.0], [1e9, 10.0], [2000.0, -5.0],
                [3.0, 10.0], [2000.0, 100.0, 5.0, 2000.0, 100.0, 4.0]):
        cmd.publish(Float64MultiArray(data=bad))
    assert wait_diag(ex, streams, lambda v: v['rejected_commands'] == '6')
    assert proc.alive()
    assert abs(streams.joint[-1].velocity[0] - target) < 1e-6 * target
    assert 'rejected command' in proc.log()


def set_params(node, ex, params):
    client = AsyncParameterClient(node, 'gear_dyn_sim')
    assert spin_until(ex, client.services_are_ready, timeout=30)
    future = client.set_parameters(params)
    assert spin_until(ex, future.done, timeout=10)
    return future.result().results


def test_parameters_valid_take_effect_invalid_are_rejected_with_reason(
        start_node, ros_client):
    node, ex = ros_client
    streams = Streams(node)
    start_node()
    assert spin_until(ex, lambda: streams.msgs['dte'], timeout=60)
    before = streams.samples('dte')[-1, 1]
    ok = set_params(node, ex, [Parameter('backlash', value=1.0e-3),
                               Parameter('damping_ratio', value=0.05)])
    assert all(r.successful for r in ok)
    assert spin_until(ex, lambda: len(streams.events) == 2, timeout=10)
    event = json.loads(streams.events[0].data)
    assert event['name'] == 'backlash' and event['value'] == 1.0e-3 and event['time'] > 0
    for store in streams.msgs.values():
        store.clear()
    assert spin_until(ex, lambda: len(streams.msgs['dte']) > 5, timeout=10)
    # Larger backlash: the static deflection is the same in metres, so lambda = b + delta
    # grows with b.
    assert streams.samples('dte')[-1, 1] > before + 1e-4
    bad = [('backlash', -1e-4, 'backlash: invalid value'),
           ('damping_ratio', 1.0, 'damping_ratio: invalid value 1.0'),
           ('damping_ratio', float('nan'), 'damping_ratio: invalid value nan'),
           ('samples_per_mesh', 64, 'read-only')]
    for name, value, reason in bad:
        result = set_params(node, ex, [Parameter(name, value=value)])[0]
        assert not result.successful
        assert reason in result.reason, result.reason
    assert wait_diag(ex, streams, lambda v: v['rejected_parameters'] == '4')


def reset_expectation(gear_file, rpm, torque, samples_per_mesh=32):
    """
    Return the reset state and how far the first sample after it may move, in SI units.

    Computed from the gear-pair file alone (not through gear_dyn_ros.core.model).  Reset
    (RealtimeSimulation.reset -> a new GearSolver with its default y0 =
    Dimensionless.static_dte()) puts the state at (lambda bar, lambda bar') = (1 + T bar, 0)
    at mesh phase 0, speed and torque kept: lambda = (1 + T bar) b = b + T_p / (r_p k0).
    That is the static equilibrium of the mean mesh; with the stiffness harmonics and the
    transmission error it is not an equilibrium of eq. (12) (the code documents it as exact
    only for constant stiffness and no TE), so the state moves from there at once:
    delta = lambda bar - (1 + T bar) obeys delta'' + 2 zeta delta' + K delta = g with
    g = -(K - 1) T bar + K e + 2 zeta e' (e' = W de/dphase).  From rest, with
    M = max|g| / (1 - K_max h^2 / 2 - 2 zeta h) bounding |delta''| over one sample
    interval h, |delta(h)| <= M h^2 / 2 and |delta'(h)| <= M h.
    """
    cfg = yaml.safe_load(Path(gear_file).read_text())
    a = math.cos(math.radians(cfg['normal_pressure_angle'])) * math.cos(
        math.radians(cfg['spiral_angle']))
    r_p, r_g = a * cfg['pinion']['pitch_radius'], a * cfg['gear']['pitch_radius']
    m_eq = 1.0 / (r_p ** 2 / cfg['pinion']['inertia'] + r_g ** 2 / cfg['gear']['inertia'])
    flank = cfg['flanks']['forward' if rpm > 0 else 'reverse']
    k0 = flank['stiffness']['mean']
    omega_n = math.sqrt(k0 / m_eq)
    b = 0.5 * cfg['backlash']
    load = torque / r_p / (b * k0)
    omega = 2 * math.pi / 60 * cfg['pinion']['teeth'] * abs(rpm) / omega_n
    h = 2 * math.pi / (omega * samples_per_mesh)
    phase = np.linspace(0.0, 2 * math.pi, 20001)

    def series(coeffs, scale):
        j = np.arange(1, len(coeffs['cos']) + 1)[:, None]
        value = np.asarray(coeffs['cos']) @ np.cos(j * phase) + np.asarray(
            coeffs['sin']) @ np.sin(j * phase)
        deriv = np.asarray(coeffs['sin']) @ (j * np.cos(j * phase)) - np.asarray(
            coeffs['cos']) @ (j * np.sin(j * phase))
        return value / scale, deriv / scale

    stiffness, _ = series(flank['stiffness'], k0)
    te, te_deriv = series(flank['transmission_error'], b)
    zeta = cfg['damping_ratio']
    g = -stiffness * load + (1 + stiffness) * te + 2 * zeta * omega * te_deriv
    k_max = 1 + stiffness.max()
    m_bound = np.abs(g).max() / (1 - k_max * h * h / 2 - 2 * zeta * h)
    return {'dte': (1 + load) * b, 'dte_tol': m_bound * h * h / 2 * b,
            'rate_tol': m_bound * h * b * omega_n, 'dt': h / omega_n, 'b': b}


def test_real_time_factor_pause_and_reset_to_static_equilibrium_with_time_going_on(
        start_node, ros_client, ros_prefix):
    """
    The clock runs at the real time factor, stops while paused, and reset restarts the state.

    Reset is checked on the streams: the first samples after the reset time are the static
    equilibrium at mesh phase 0 (computed from the gear-pair file), drive-side contact, and
    their times go on from the reset time.  It is done at 30000 rpm (W = 1.40, about 1/45
    natural period per sample), so the first sample is close enough to the reset state for a
    tight check (offline, the samples of the steady orbit there stay more than 8x the allowed
    distance away from the reset state).
    """
    node, ex = ros_client
    streams = Streams(node)
    start_node('real_time_factor:=2.0', FAST_RAMP)
    assert spin_until(ex, lambda: len(streams.clock) > 5, timeout=60)
    wall0, sim0 = time.monotonic(), streams.clock_s()
    spin_until(ex, lambda: time.monotonic() - wall0 > 2.0, timeout=5)
    rate = (streams.clock_s() - sim0) / (time.monotonic() - wall0)
    assert 1.7 < rate < 2.3
    pause = node.create_client(SetBool, f'{NS}/pause')
    reset = node.create_client(Trigger, f'{NS}/reset')
    assert pause.wait_for_service(timeout_sec=10) and reset.wait_for_service(timeout_sec=10)
    fut = pause.call_async(SetBool.Request(data=True))
    assert spin_until(ex, fut.done) and fut.result().success
    spin_until(ex, lambda: False, timeout=0.3)
    frozen = streams.clock_s()
    spin_until(ex, lambda: False, timeout=1.0)
    assert streams.clock_s() == frozen
    fut = pause.call_async(SetBool.Request(data=False))
    assert spin_until(ex, fut.done) and fut.result().success
    assert spin_until(ex, lambda: streams.clock_s() > frozen + 0.2, timeout=5)

    # Reset at a speed where one sample interval is short against the natural period; a
    # lower real time factor keeps the sample rate the client has to take small.
    rpm, torque = 30000.0, 537.12
    assert all(r.successful for r in set_params(
        node, ex, [Parameter('real_time_factor', value=0.25)]))
    cmd = node.create_publisher(Float64MultiArray, f'{NS}/cmd', 10)
    assert spin_until(ex, lambda: cmd.get_subscription_count() > 0, timeout=10)
    cmd.publish(Float64MultiArray(data=[rpm, torque]))
    assert spin_until(ex, lambda: streams.joint[-1].velocity[0] == rpm * math.pi / 30,
                      timeout=10)
    spin_until(ex, lambda: False, timeout=0.3)
    expect = reset_expectation(ros_prefix / 'share' / 'gear_dyn_ros' / 'config'
                               / 'nasa_12_36.yaml', rpm, torque)
    dt = expect['dt']
    names = ('dte', 'dte_rate', 'contact_state')
    # The streams are best effort: should a first message after the reset be lost, reset
    # again (at most three times).
    for _ in range(3):
        before = streams.samples('dte')[:, 0].max(initial=-math.inf)
        clock_before = streams.clock_s()
        for store in streams.msgs.values():
            store.clear()
        fut = reset.call_async(Trigger.Request())
        assert spin_until(ex, fut.done) and fut.result().success
        t_reset = float(re.search(r't = ([-+.\deE]+) s', fut.result().message).group(1))
        # Simulated time goes on: the reset happens at the last sample's time.
        assert t_reset >= before

        def first(name, t_reset=t_reset):
            return [m for m in streams.msgs[name] if abs(m.data[0] - t_reset - dt) < dt / 2]

        def passed(name, t_reset=t_reset):
            return any(m.data[0] > t_reset + 1.5 * dt for m in streams.msgs[name])

        spin_until(ex, lambda: all(first(n) or passed(n) for n in names), timeout=10)
        if all(first(n) for n in names):
            break
    else:
        pytest.fail('the first messages after three resets were all lost')
    dte, rate, contact = (np.asarray(first(n)[0].data).reshape(-1, 2) for n in names)
    # The next sample follows the reset time by one interval, the clock goes on.
    assert dte[0, 0] == pytest.approx(t_reset + dt, rel=1e-9)
    assert np.allclose(np.diff(dte[:, 0]), dt, rtol=1e-6)
    assert spin_until(ex, lambda: streams.clock_s() > max(clock_before, t_reset), timeout=5)
    # The first sample: the static equilibrium, moved no further than the physics allows in
    # one sample interval (the bound is 7e-5 of lambda); rate about 0; drive-side contact.
    assert expect['dte_tol'] < 1e-4 * expect['dte']
    assert abs(dte[0, 1] - expect['dte']) <= expect['dte_tol']
    assert abs(rate[0, 1]) <= expect['rate_tol']
    assert np.all(contact[:, 1] == 1.0)
    # The whole first message: the offline engine started at that state at mesh phase 0.
    flank = physical_flank(load_config('nasa_12_36'), 'forward', pinion_torque=torque)
    omega = flank.scales.omega_ratio(rpm)
    offline = GearSolver(flank.model, omega, 32, y0=(expect['dte'] / expect['b'], 0.0)).step(
        n_samples=len(dte))
    assert np.allclose(dte[:, 1], offline.dte * expect['b'], rtol=1e-9, atol=1e-15)
    assert np.allclose(rate[:, 1], offline.dte_rate * expect['b'] * flank.scales.omega_n,
                       rtol=1e-9, atol=1e-12)


def read_bag(path, reader_cls=None):
    """Every message of a bag by topic, decoded by mcap_ros2 (samples: their columns)."""
    with open(path, 'rb') as fh:
        if reader_cls is None:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        else:
            reader = reader_cls(fh, decoder_factories=[DecoderFactory()])
        out = {}
        try:
            for _, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=False):
                if channel.topic.endswith('/samples'):
                    _, cols = batch(message.data)
                    assert decoded.width == cols['t'].size  # mcap_ros2 decodes it too
                    decoded = cols
                out.setdefault(channel.topic, []).append((message.log_time, decoded))
        except Exception as exc:  # noqa: B902 - a killed writer leaves a torn record
            out['__error__'] = exc
        return out


def test_sigint_closes_a_complete_bag_readable_by_mcap_and_rosbags(start_node, ros_client,
                                                                   tmp_path):
    from rosbags.highlevel import AnyReader
    node, ex = ros_client
    streams = Streams(node)
    bag = tmp_path / 'run.mcap'
    proc = start_node(f'record.path:={bag}', FAST_RAMP)
    cmd = node.create_publisher(Float64MultiArray, f'{NS}/cmd', 10)
    assert spin_until(ex, lambda: cmd.get_subscription_count() > 0 and streams.joint,
                      timeout=60)
    cmd.publish(Float64MultiArray(data=[2000.0, 400.0]))
    assert spin_until(ex, lambda: abs(streams.joint[-1].velocity[0] - 2000 * math.pi / 30)
                      < 1e-6, timeout=20)
    set_params(node, ex, [Parameter('damping_ratio', value=0.03)])
    spin_until(ex, lambda: False, timeout=1.0)
    assert proc.stop(signal.SIGINT) == 0
    topics = read_bag(bag)
    assert '__error__' not in topics
    samples = topics[f'{NS}/samples']
    times = np.concatenate([cols['t'] for _, cols in samples])
    gaps = np.diff(times)
    # Tiling: every gap is the sample interval at 1000 rpm or, after the command, 2000 rpm.
    intervals = [60.0 / (12 * rpm * 32) for rpm in (1000.0, 2000.0)]
    nearest = np.min([np.abs(gaps / i - 1) for i in intervals], axis=0)
    assert np.all(nearest < 1e-6)
    # Log time = header stamp = the first sample's time, to the nanosecond.
    assert np.all(np.asarray([t for t, _ in samples]) == np.round(
        np.asarray([cols['t'][0] for _, cols in samples]) * 1e9))
    commands = topics[f'{NS}/cmd']
    assert [list(m.data) for _, m in commands] == [[2000.0, 400.0]]
    changes = [json.loads(m.data) for _, m in topics[f'{NS}/parameter_changes']]
    assert changes[0]['name'] == 'damping_ratio' and changes[0]['value'] == 0.03
    config = json.loads(topics[f'{NS}/model_config'][0][1].data)
    assert config['config']['name'].startswith('NASA 12/36')
    with open(bag, 'rb') as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    assert 'serialized_metadata' in meta['rosbag2']
    k0 = load_config('nasa_12_36')['flanks']['forward']['stiffness']['mean']
    assert json.loads(meta['gear_dyn_ros']['model'])['scales']['k0'] == k0
    # The node's recorded topics, by the keys of the stream table.
    assert json.loads(meta['gear_dyn_ros']['topics']) == {
        'samples': f'{NS}/samples', 'poincare': f'{NS}/poincare', 'summary': f'{NS}/summary',
        'joint': f'{NS}/joint_states', 'cmd': f'{NS}/cmd',
        'annotations': f'{NS}/annotations', 'events': f'{NS}/parameter_changes',
        'config': f'{NS}/model_config'}
    assert topics[f'{NS}/poincare'] and topics[f'{NS}/summary']
    with AnyReader([Path(bag)]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts[f'{NS}/samples'] == len(samples)
        conn = [c for c in reader.connections if c.topic == f'{NS}/samples']
        force = np.concatenate([
            np.frombuffer(reader.deserialize(raw, c.msgtype).data, '<f8').reshape(-1, 5)[:, 4]
            for c, _, raw in reader.messages(connections=conn)])
        assert np.array_equal(force, np.concatenate([c['mesh_force'] for _, c in samples]))
    # The demo's summary reads the bag through the package's own reader: the same content.
    from gear_dyn_ros.ros.ramp_demo import summarize
    summary = summarize(bag)
    assert summary['damage'] == ''
    assert summary['messages'] == {t: len(m) for t, m in topics.items()}
    assert summary['simulated_s'] == times[-1] and summary['samples'] == times.size
    contact = np.concatenate([cols['contact_state'] for _, cols in samples])
    assert summary['frac_drive'] == pytest.approx(np.mean(contact == 1.0), abs=1e-12)
    assert summary['dte_max_m'] == max(cols['dte'].max() for _, cols in samples)


def recording_node(start_node, ros_client, bag, clock_messages):
    """Start a recording sim_node and wait for some /clock messages."""
    node, ex = ros_client
    streams = Streams(node)
    proc = start_node(f'record.path:={bag}')
    assert spin_until(ex, lambda: len(streams.clock) > clock_messages, timeout=60)
    return proc, streams, ex


def test_sigterm_also_closes_the_bag(start_node, ros_client, tmp_path):
    bag = tmp_path / 'term.mcap'
    proc, _, _ = recording_node(start_node, ros_client, bag, 20)
    assert proc.stop(signal.SIGTERM) == 0
    with open(bag, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    assert summary.statistics.message_count > 20
    assert 'bag closed' in proc.log()


def test_sigkill_leaves_a_bag_readable_up_to_the_last_flush(start_node, ros_client, tmp_path):
    bag = tmp_path / 'killed.mcap'
    proc, streams, ex = recording_node(start_node, ros_client, bag, 5)
    spin_until(ex, lambda: False, timeout=3.0)
    sim_at_kill = streams.clock_s()
    assert proc.stop(signal.SIGKILL) == -signal.SIGKILL
    topics = read_bag(bag, NonSeekingReader)
    samples = topics[f'{NS}/samples']
    last = samples[-1][1]['t'][-1]
    # At most about one second (the flush period, real time factor 1) is lost.
    assert sim_at_kill - last < 1.6
    times = np.concatenate([cols['t'] for _, cols in samples])
    assert np.allclose(np.diff(times), times[1] - times[0], rtol=1e-6)


def test_ros2_run_lookup_finds_exactly_one_sim_node(ros_prefix):
    from rosutil import ros2_run_resolve
    exe = ros2_run_resolve('gear_dyn_ros', 'sim_node', str(ros_prefix))
    assert exe.parent == ros_prefix / 'lib' / 'gear_dyn_ros'
    share = ros_prefix / 'share' / 'gear_dyn_ros'
    assert (share / 'config' / 'sim_node.yaml').is_file()
    assert (share / 'config' / 'nasa_12_36.yaml').is_file()
    with pytest.raises(LookupError, match='0 executables'):
        ros2_run_resolve('gear_dyn_ros', 'no_such_node', str(ros_prefix))


def test_launch_file_declares_its_arguments_and_sets_no_environment(ros_prefix):
    """
    The installed sim.launch.py parses, declares its four arguments and forces nothing.

    With the defaults it starts the named node with the installed parameter file only: the
    empty gear_pair and record_path leave the file's values (no override dict at all).
    """
    import ast
    from launch_standin import describe
    share = ros_prefix / 'share' / 'gear_dyn_ros'
    ast.parse((share / 'launch' / 'sim.launch.py').read_text())
    plan = describe(share / 'launch' / 'sim.launch.py', ros_prefix)
    assert set(plan.arguments) == {'params_file', 'gear_pair', 'record_path', 'namespace'}
    assert plan.env == {}, 'the launch file must not set the environment (DDS discovery)'
    [sim] = plan.nodes
    assert (sim.package, sim.executable, sim.name, sim.namespace) == (
        'gear_dyn_ros', 'sim_node', 'gear_dyn_sim', '')
    assert sim.parameters == [share / 'config' / 'sim_node.yaml']
    with pytest.raises(LookupError, match='not declared'):
        describe(share / 'launch' / 'sim.launch.py', ros_prefix, {'no_such_argument': '1'})


def test_installed_launch_file_with_arguments_starts_sim_node_streaming_and_recording(
        ros_prefix, ros_client, tmp_path):
    """
    Run what the installed sim.launch.py describes for given arguments: namespace, gear pair, bag.

    launch and launch_ros are not on PyPI, so generate_launch_description() is executed with
    stand-in modules (launch_standin.py) that record the actions and run its OpaqueFunction;
    the planned Node is then started the way launch_ros would (ros2 run lookup of the
    executable, ``--ros-args -r __node:=NAME -r __ns:=NS --params-file FILE ...``, the
    overrides as a second parameter file).  The environment is the test's own
    (localhost-only DDS, set by conftest and ros_env), not the launch file's.  The installed
    params file repeats the declared defaults, so reading the values back shows the file and
    the overrides are accepted and nothing else overrides them.
    """
    from launch_standin import describe, LaunchedNode
    from rclpy.parameter import parameter_value_to_python
    from rosutil import ros2_run_resolve

    from gear_dyn_ros.bags.reader import read_sim_bag
    from gear_dyn_ros.ros.processes import ros_env
    share = ros_prefix / 'share' / 'gear_dyn_ros'
    gear_file = share / 'config' / 'nasa_12_36.yaml'
    bag = tmp_path / 'launched.mcap'
    plan = describe(share / 'launch' / 'sim.launch.py', ros_prefix,
                    {'namespace': '/bench', 'gear_pair': str(gear_file),
                     'record_path': str(bag)})
    assert plan.package_lookups == ['gear_dyn_ros']
    assert plan.env == {}
    [sim] = plan.nodes
    assert sim.package == 'gear_dyn_ros' and sim.name == 'gear_dyn_sim'
    assert sim.namespace == '/bench'
    assert share / 'config' / 'sim_node.yaml' in sim.params_files
    exe = ros2_run_resolve(sim.package, sim.executable, str(ros_prefix))
    proc = LaunchedNode(sim.command(exe, tmp_path), ros_env(ros_prefix, sim.env),
                        tmp_path / 'launched.log')
    try:
        node, ex = ros_client
        fqn = f'{sim.namespace}/{sim.name}'
        streams = Streams(node, ns=fqn)
        assert spin_until(ex, lambda: (sim.name, sim.namespace)
                          in node.get_node_names_and_namespaces(), timeout=60), proc.log()
        assert spin_until(ex, lambda: all(len(m) >= 5 for m in streams.msgs.values())
                          and streams.joint and streams.clock and streams.diag
                          and streams.summary, timeout=60), proc.log()
        expected = sim.expected_parameters(sim.name)
        assert {'gear_pair', 'initial_speed_rpm', 'samples_per_mesh', 'record.path'} <= set(
            expected)
        assert (expected['gear_pair'], expected['record.path']) == (str(gear_file), str(bag))
        client = AsyncParameterClient(node, fqn)
        assert spin_until(ex, client.services_are_ready, timeout=30)
        future = client.get_parameters(list(expected))
        assert spin_until(ex, future.done, timeout=10)
        got = dict(zip(expected, map(parameter_value_to_python, future.result().values)))
        assert got == expected
        # The streams follow those values: the sample interval of the file's speed.
        cfg = yaml.safe_load(gear_file.read_text())
        dt = 60.0 / (cfg['pinion']['teeth'] * abs(expected['initial_speed_rpm'])
                     * expected['samples_per_mesh'])
        for name, msgs in streams.msgs.items():
            for m in msgs:
                data = np.asarray(m.data).reshape(-1, 2)
                assert np.allclose(np.diff(data[:, 0]), dt, rtol=1e-6), name
        assert streams.joint[-1].velocity[0] == pytest.approx(
            expected['initial_speed_rpm'] * math.pi / 30, rel=1e-12)
        assert streams.diag[-1].status[0].hardware_id == cfg['name']
        assert proc.alive()
    finally:
        assert proc.stop() == 0
    # record_path reached the node: it recorded from the start, under its namespace.
    data = read_sim_bag(bag)
    assert data.t.size > 100 and f'{fqn}/samples' in data.topics


def get_parameters(node, ex, names):
    """Values and descriptors of sim_node's parameters ``names``, through its services."""
    from rclpy.parameter import parameter_value_to_python
    client = AsyncParameterClient(node, 'gear_dyn_sim')
    assert spin_until(ex, client.services_are_ready, timeout=30)
    values, descriptors = client.get_parameters(names), client.describe_parameters(names)
    assert spin_until(ex, lambda: values.done() and descriptors.done(), timeout=10)
    return ({n: parameter_value_to_python(v) for n, v in zip(names, values.result().values)},
            dict(zip(names, descriptors.result().descriptors)))


def test_backlash_and_damping_start_from_the_gear_pair_file_and_descriptors_follow_the_table(
        start_node, ros_client):
    """describe_parameters from a client: type, read-only, description and the ranges."""
    import sys
    from gear_dyn_ros.ros.parameters import TYPES
    from gear_dyn_ros.ros.sim_node import PARAMETERS
    node, ex = ros_client
    start_node()
    values, descriptors = get_parameters(node, ex, list(PARAMETERS))
    cfg = load_config('nasa_12_36')
    # ros2 param get shows the values in use: the file's, no sentinel.
    assert values['backlash'] == cfg['backlash']
    assert values['damping_ratio'] == cfg['damping_ratio']
    ranged = 0
    for name, spec in PARAMETERS.items():
        d = descriptors[name]
        assert (d.read_only, d.type) == (spec.read_only, TYPES[spec.kind]), name
        assert spec.allowed() in d.description, name
        if not spec.inherit:
            assert values[name] == spec.default, name
        floats, ints = list(d.floating_point_range), list(d.integer_range)
        if spec.kind not in ('float', 'int') or (spec.low is None and spec.high is None):
            assert not floats and not ints, name
            continue
        ranged += 1
        [r] = floats if spec.kind == 'float' else ints
        assert not (ints if spec.kind == 'float' else floats), name
        big = sys.float_info.max if spec.kind == 'float' else 2 ** 63 - 1
        low = -big - (spec.kind == 'int') if spec.low is None else spec.low
        high = big if spec.high is None else spec.high
        assert (r.from_value, r.to_value, r.step) == (low, high, 0), name
    assert ranged >= 10
    assert 'gear-pair file' in descriptors['backlash'].description
    # An open bound is the range's end, refused by the node with the table's message.
    r = descriptors['damping_ratio'].floating_point_range[0]
    assert (r.from_value, r.to_value) == (0.0, 1.0)
    [refused] = set_params(node, ex, [Parameter('damping_ratio', value=1.0)])
    assert not refused.successful
    assert refused.reason.startswith('damping_ratio: invalid value 1.0; allowed: ')


def test_overridden_backlash_and_damping_are_the_model_from_the_start(start_node, tmp_path):
    bag = tmp_path / 'override.mcap'
    proc = start_node(f'record.path:={bag}', 'backlash:=0.0005', 'damping_ratio:=0.05')
    deadline = time.monotonic() + 60
    while 'running' not in proc.log() and proc.alive() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert 'running' in proc.log(), proc.log()
    assert proc.stop(signal.SIGINT) == 0
    with open(bag, 'rb') as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    params = json.loads(meta['gear_dyn_ros']['node_parameters'])
    assert (params['backlash'], params['damping_ratio']) == (0.0005, 0.05)
    model = json.loads(meta['gear_dyn_ros']['model'])
    assert model['changes'] == {'backlash': 0.0005, 'damping_ratio': 0.05}
    assert model['scales']['half_backlash'] == 0.00025


@pytest.mark.parametrize('param, reason', [
    ('real_time_factor:=2', 'real_time_factor: wrong type'),
    ('backlash:=-0.001', 'backlash: invalid value -0.001'),
    ('samples_per_mesh:=4097',
     'samples_per_mesh: invalid value 4097; allowed: an integer in [1, 4096]')])
def test_bad_start_parameters_exit_2_with_the_reason(start_node, param, reason):
    proc = start_node(param)
    assert proc.proc.wait(60) == 2
    assert reason in proc.log(), proc.log()
    assert 'Traceback' not in proc.log()


def test_unknown_gear_pair_exits_2_with_the_reason(start_node):
    proc = start_node('gear_pair:=no_such_pair')
    assert proc.proc.wait(60) == 2
    assert "gear_pair: 'no_such_pair' is neither a file nor a preset name" in proc.log()


def test_negative_speed_runs_the_reverse_flank(start_node, ros_client):
    node, ex = ros_client
    streams = Streams(node)
    start_node('initial_speed_rpm:=1500.0', FAST_RAMP)
    cmd = node.create_publisher(Float64MultiArray, f'{NS}/cmd', 10)
    assert spin_until(ex, lambda: cmd.get_subscription_count() > 0 and streams.joint,
                      timeout=60)
    cmd.publish(Float64MultiArray(data=[-1500.0, 537.12]))
    assert spin_until(ex, lambda: streams.joint[-1].velocity[0] < -150.0, timeout=20)
    assert wait_diag(ex, streams, lambda v: v['flank'] == 'reverse')
    assert streams.joint[-1].effort[0] == -537.12


def test_poincare_points_and_summaries_are_stamped_si_and_agree_with_the_samples(
        start_node, ros_client):
    """
    ~/poincare: section crossings of the samples (x = W, y = DTE, z = rate), ~100 a second.

    At constant speed from the start (mesh phase 0 at t = 0), the section is every 32nd
    sample: t = k dt with k a multiple of 32.  ~/summary: min, max, RMS of the DTE and the
    contact fractions of one tick's samples, stamped at its last sample.
    """
    node, ex = ros_client
    streams = Streams(node)
    start_node('initial_speed_rpm:=3000.0')
    assert spin_until(ex, lambda: len(streams.msgs['dte']) >= 5, timeout=60)
    wall0, n0 = time.monotonic(), len(streams.poincare)
    spin_until(ex, lambda: time.monotonic() - wall0 > 3.0, timeout=5)
    rate = (len(streams.poincare) - n0) / (time.monotonic() - wall0)
    assert 60 < rate < 140, rate
    scales = physical_flank(load_config('nasa_12_36'), 'forward').scales
    omega = scales.omega_ratio(3000.0)
    dt = 60.0 / (12 * 3000.0 * 32)
    t = np.concatenate([m.t for m in streams.msgs['dte']])
    dte = np.concatenate([m.v for m in streams.msgs['dte']])
    dte_rate = np.concatenate([m.v for m in streams.msgs['dte_rate']])
    matched = 0
    for p in streams.poincare:
        ts = from_stamp(p.header.stamp.sec, p.header.stamp.nanosec)
        i = np.searchsorted(t, ts - 1e-9)
        if i >= t.size or abs(t[i] - ts) > 1e-9:
            continue  # a best-effort sample message that did not arrive
        matched += 1
        assert round(t[i] / dt) % 32 == 0
        assert (p.point.x, p.point.y, p.point.z) == (omega, dte[i], dte_rate[i])
    assert matched > 100
    names = [f.path for f in SUMMARY_FIELDS]
    by_end = {to_stamp(m.t[-1]): k for k, m in enumerate(streams.msgs['dte'])}
    checked = 0
    for msg in streams.summary:
        assert list(msg.name) == names and not msg.velocity and not msg.effort
        k = by_end.get((msg.header.stamp.sec, msg.header.stamp.nanosec))
        if k is None:
            continue  # its samples message did not arrive (best effort)
        values = dict(zip(names, msg.position))
        d, c = streams.msgs['dte'][k].v, streams.msgs['contact_state'][k].v
        assert values['samples'] == d.size
        checked += 1
        assert (values['dte_min_m'], values['dte_max_m']) == (d.min(), d.max())
        assert values['dte_rms_m'] == pytest.approx(np.sqrt(np.mean(d * d)), rel=1e-12)
        assert values['frac_drive'] == np.mean(c == 1.0)
        assert values['omega_ratio'] == pytest.approx(omega, rel=1e-12)
        assert values['pinion_speed_rad_s'] == pytest.approx(3000 * math.pi / 30, rel=1e-12)
        assert values['pinion_torque_nm'] == 537.12
    assert checked > 20
    # /diagnostics names the gear pair, not the package.
    assert spin_until(ex, lambda: streams.diag, timeout=10)
    assert streams.diag[-1].status[0].hardware_id == load_config('nasa_12_36')['name']


def test_a_motor_node_drives_the_pinion_and_bad_drive_messages_are_counted(
        start_node, ros_client, ros_prefix, tmp_path):
    """drive.topic: a real publisher process leads the gear; bad messages change nothing."""
    import subprocess
    import sys
    from gear_dyn_ros.ros.processes import ros_env
    node, ex = ros_client
    streams = Streams(node)
    proc = start_node('drive.topic:=/motor/joint_states', 'drive.joint:=motor', FAST_RAMP)
    assert spin_until(ex, lambda: streams.joint, timeout=60), proc.log()
    w1, w2 = 2000 * math.pi / 30, 1500 * math.pi / 30
    good = {'name': ['other', 'motor'], 'velocity': [0.0, w1], 'effort': [0.0, 300.0]}
    plan = [dict(good, count=25),
            {'count': 1, 'name': ['other'], 'velocity': [1.0], 'effort': [1.0]},
            {'count': 1, 'name': ['other', 'motor'], 'velocity': [0.0, 'nan'],
             'effort': [0.0, 1.0]},
            {'count': 1, 'name': ['other', 'motor'], 'velocity': [0.0, 1e6],
             'effort': [0.0, 1.0]},
            {'count': 1, 'name': ['other', 'motor'], 'velocity': [0.0, w1],
             'effort': [0.0, -10.0]},
            {'count': 1, 'name': ['other', 'motor'], 'velocity': [0.0],
             'effort': [0.0, 1.0]},
            dict(good, count=10, velocity=[0.0, w2])]
    log = open(tmp_path / 'motor.log', 'w')
    motor = subprocess.Popen([sys.executable, str(Path(__file__).with_name('drive_publisher.py')),
                              '/motor/joint_states', json.dumps(plan)],
                             env=ros_env(ros_prefix), stdout=log, stderr=subprocess.STDOUT)
    try:
        assert spin_until(ex, lambda: streams.joint[-1].velocity[0] == pytest.approx(w2)
                          and streams.joint[-1].effort[0] == 300.0, timeout=60), (
            proc.log(), (tmp_path / 'motor.log').read_text())
        assert wait_diag(ex, streams, lambda v: v['rejected_drive'] == '5'
                         and int(v['drive_messages']) >= 35
                         and v['drive_topic'] == '/motor/joint_states')
        assert proc.alive()
        assert 'rejected drive message' in proc.log()
        assert "no joint 'motor'" in proc.log()
    finally:
        motor.send_signal(signal.SIGINT)
        try:
            motor.wait(20)
        except subprocess.TimeoutExpired:
            motor.kill()
        log.close()


def test_rosbag2_directory_with_zstd_chunks_reads_with_rosbags_the_reader_and_reindexes(
        start_node, tmp_path, run_cli):
    """record.format rosbag2 + record.compression zstd: what ros2 bag record -s mcap writes."""
    from mcap.reader import make_reader as mcap_reader
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    from gear_dyn_ros.bags.reader import read_sim_bag
    bag = tmp_path / 'run_bag'
    proc = start_node(f'record.path:={bag}', 'record.format:=rosbag2',
                      'record.compression:=zstd')
    deadline = time.monotonic() + 60
    while 'recording to' not in proc.log() and proc.alive() and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(2.0)
    assert proc.stop(signal.SIGINT) == 0, proc.log()
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'run_bag_0.mcap']
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert (meta['version'], meta['storage_identifier']) == (9, 'mcap')
    assert meta['relative_file_paths'] == ['run_bag_0.mcap']
    with open(bag / 'run_bag_0.mcap', 'rb') as fh:
        summary = mcap_reader(fh).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    assert summary.statistics.message_count == meta['message_count']
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {t['topic_metadata']['name']: t['message_count']
                          for t in meta['topics_with_message_count']}
        assert sum(counts.values()) == reader.message_count == meta['message_count']
    with AnyReader([bag]) as reader:
        conn = [c for c in reader.connections if c.topic == f'{NS}/samples']
        n = sum(reader.deserialize(raw, c.msgtype).width
                for c, _, raw in reader.messages(connections=conn))
    data = read_sim_bag(bag)
    assert data.t.size == n > 100 and data.damage == ''
    r = run_cli('bag', 'reindex', bag)
    assert r.returncode == 0, r.stderr
    out = tmp_path / 'run_bag.reindexed'
    assert sorted(p.name for p in out.iterdir()) == ['metadata.yaml', 'run_bag_0.mcap']
    with Reader(out) as reader:
        assert reader.message_count == meta['message_count']
