"""
sim_node under inputs and failures an unattended node meets: real processes, real clients.

The rule under test: an input is refused with a reason and changes nothing, or is accepted
and then handled for the rest of the run; the node never crashes, hangs or silently stops.
Covered: ``use_sim_time`` (timers stay on the steady clock), recording failures (``/dev/full``
gives ENOSPC, a directory as the path, RLIMIT_FSIZE gives EFBIG: tests run as root, where a
read-only folder does not stop writes), an existing bag, recording started and stopped by
services, run-time ``max_speed_rate``, parameters refused by rclpy itself and an empty
parameter name, a huge refused command, the lag in /diagnostics, SIGINT at random moments
of a recording (and more of them while the node closes); and BagWriter alone at every kind
of cut by a file-size limit, on a FIFO nobody reads, with a message it cannot encode and
interrupted in the middle of its writes.
"""

import json
import math
import os
from pathlib import Path
import random
import re
import resource
import signal
import subprocess
import sys
import textwrap
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema, Statistics
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from rosgraph_msgs.msg import Clock
from rosutil import cloud_columns, Samples, spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from gear_dyn_ros.bags.writer import BagWriter, sample_stream_cdr
from gear_dyn_ros.core.errors import BagError
from gear_dyn_ros.ros.processes import NodeProcess, PACKAGE, ros2_run_resolve, ros_env

ros = pytest.mark.ros
NS = '/gear_dyn_sim'
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Watch:
    """Collects DTE, joint states, /clock, /diagnostics and ``~/recording`` of the node."""

    def __init__(self, node):
        self.joint, self.clock, self.diag, self.recording = [], [], [], []
        # The DTE of each ~/samples message, as [t0, v0, t1, v1, ...] in .data.
        self.dte = Samples(node, NS).msgs['dte']
        node.create_subscription(JointState, f'{NS}/joint_states', self.joint.append,
                                 qos_profile_sensor_data)
        node.create_subscription(Clock, '/clock', self.clock.append, 10)
        node.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 10)
        node.create_subscription(String, f'{NS}/recording',
                                 lambda m: self.recording.append(json.loads(m.data)), LATCHED)

    def status(self):
        return self.diag[-1].status[0]

    def values(self):
        return {kv.key: kv.value for kv in self.status().values}

    def last_dte_time(self):
        return self.dte[-1].data[-2] if self.dte else -math.inf


def wait_diag(ex, watch, predicate, timeout=15):
    return spin_until(ex, lambda: bool(watch.diag) and predicate(watch.status(),
                                                                 watch.values()),
                      timeout=timeout)


def keeps_streaming(ex, watch, seconds=1.0):
    """Whether DTE samples beyond the current last one arrive within ``seconds`` + 5 s."""
    spin_until(ex, lambda: False, timeout=0.2)
    last = watch.last_dte_time()
    return spin_until(ex, lambda: watch.last_dte_time() > last + 0.5 * seconds,
                      timeout=seconds + 5.0)


_CLIENTS = {}


def call(node, ex, srv_type, name, request, timeout=15):
    """Call a service of the node (one client per test node and service)."""
    key = (id(node), name)
    client = _CLIENTS.get(key)
    if client is None or client not in node.clients:
        client = _CLIENTS[key] = node.create_client(srv_type, f'{NS}/{name}')
    assert client.wait_for_service(timeout_sec=30)
    future = client.call_async(request)
    assert spin_until(ex, future.done, timeout=timeout)
    return future.result()


def parameter_client(node, ex):
    """One parameter client per test node (each new one waits for discovery)."""
    client = _CLIENTS.get(id(node))
    if client is None or client.node is not node:
        client = _CLIENTS[id(node)] = AsyncParameterClient(node, 'gear_dyn_sim')
    assert spin_until(ex, client.services_are_ready, timeout=30)
    return client


def set_params(node, ex, params):
    client = parameter_client(node, ex)
    future = client.set_parameters(params)
    assert spin_until(ex, future.done, timeout=10)
    return future.result().results


def read_bag(path):
    with open(path, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        out = {}
        for _, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
        return out


def sample_times(messages):
    """All sample times of decoded ``~/samples`` messages [(log time, PointCloud2)]."""
    return np.concatenate([cloud_columns(m)['t'] for _, m in messages])


def summary_of(path):
    with open(path, 'rb') as fh:
        return make_reader(fh).get_summary()


def read_back_completely(path):
    """
    Read a closed bag record by record and again through its index; {topic: [messages]}.

    Every chunk's CRC is checked and every message decoded; the statistics must count
    exactly the messages the file holds, and the index must lead to the same ones.
    """
    decoders = DecoderFactory()
    schemas, channels, topics, statistics = {}, {}, {}, None
    with open(path, 'rb') as fh:
        for record in StreamReader(fh, validate_crcs=True).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Statistics):
                statistics = record
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                decode = decoders.decoder_for(channel.message_encoding,
                                              schemas[channel.schema_id])
                topics.setdefault(channel.topic, []).append((record.log_time,
                                                             decode(record.data)))
    assert statistics is not None, f'{path}: no statistics (not closed)'
    assert statistics.message_count == sum(map(len, topics.values())), path
    indexed = read_bag(path)
    assert {t: len(m) for t, m in indexed.items()} == {t: len(m) for t, m in topics.items()}
    return topics


class LimitedNode(NodeProcess):
    """A sim_node process whose files may not grow beyond ``fsize`` bytes (RLIMIT_FSIZE)."""

    def __init__(self, prefix, params, log_path, fsize):
        exe = ros2_run_resolve(PACKAGE, 'sim_node', str(prefix))
        args = [str(exe), '--ros-args', '--params-file',
                str(prefix / 'share' / PACKAGE / 'config' / 'sim_node.yaml')]
        for p in params:
            args += ['-p', p]
        self.log_path = log_path
        self._log = open(log_path, 'w')

        def limit():
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
        self.proc = subprocess.Popen(args, env=ros_env(prefix), stdout=self._log,
                                     stderr=subprocess.STDOUT, preexec_fn=limit)


# -- use_sim_time ---------------------------------------------------------------------------
@ros
def test_use_sim_time_keeps_the_timers_on_the_steady_clock_and_stamps_stay_simulated(
        start_node, ros_client):
    """
    use_sim_time true with nobody else publishing /clock: the node goes on streaming.

    Started with use_sim_time true and without its own /clock, the timers would follow a
    clock that never moves; switched off and on again at run time, likewise.  The stamps are
    simulated time: the joint state's stamp equals the last DTE sample time of its tick.
    """
    node, ex = ros_client
    watch = Watch(node)
    proc = start_node('use_sim_time:=true', 'publish_clock:=false')
    # 120 s: the first node of a session compiles the kernels (a fresh install, a cold cache).
    assert spin_until(ex, lambda: len(watch.dte) > 20 and watch.diag, timeout=120), proc.log()
    assert keeps_streaming(ex, watch)
    assert not watch.clock
    wall0, sim0 = time.monotonic(), watch.last_dte_time()
    spin_until(ex, lambda: time.monotonic() - wall0 > 2.0, timeout=5)
    rate = (watch.last_dte_time() - sim0) / (time.monotonic() - wall0)
    assert 0.5 < rate < 1.2
    for value in (False, True):
        assert set_params(node, ex, [Parameter('use_sim_time', value=value)])[0].successful
        assert keeps_streaming(ex, watch), proc.log()
    joint = watch.joint[-1].header.stamp
    stamps = {m.data[-2] for m in watch.dte[-50:]}
    assert any(abs(joint.sec + joint.nanosec * 1e-9 - t) < 1e-9 for t in stamps)
    assert proc.alive()


# -- recording failures ---------------------------------------------------------------------
def assert_failed_and_running(ex, watch, proc, path, reason):
    """Check: the node streams on, /diagnostics is ERROR with the reason, ~/recording failed."""
    assert spin_until(ex, lambda: watch.recording and watch.recording[-1]['state'] == 'failed',
                      timeout=30), (watch.recording, proc.log())
    state = watch.recording[-1]
    assert state['path'] == str(path) and reason in state['reason'], state
    assert {'bytes', 'messages'} <= set(state)
    assert wait_diag(ex, watch, lambda s, v: s.level == DiagnosticStatus.ERROR
                     and reason in s.message), (watch.values(), proc.log())
    assert watch.values()['recording_state'] == 'failed'
    assert keeps_streaming(ex, watch)
    assert proc.alive()
    log = proc.log()
    assert 'Traceback' not in log
    assert sum('recording failed' in line for line in log.splitlines()) == 1, log


@ros
def test_dev_full_fails_the_recording_not_the_simulation(start_node, ros_client):
    node, ex = ros_client
    watch = Watch(node)
    proc = start_node('record.path:=/dev/full', 'record.overwrite:=true',
                      'record.flush_period:=0.2')
    assert spin_until(ex, lambda: watch.dte, timeout=60), proc.log()
    assert_failed_and_running(ex, watch, proc, '/dev/full', 'No space left on device')
    # Stopping acknowledges the failure: stopped, the diagnostics no longer ERROR.
    response = call(node, ex, Trigger, 'stop_recording', Trigger.Request())
    assert response.success and 'No space left on device' in response.message
    assert spin_until(ex, lambda: watch.recording[-1]['state'] == 'stopped', timeout=10)
    assert wait_diag(ex, watch, lambda s, v: s.level != DiagnosticStatus.ERROR)
    assert proc.stop() == 0
    assert 'Traceback' not in proc.log()


@ros
def test_directory_as_path_fails_the_recording_at_start_and_at_run_time(
        start_node, ros_client, tmp_path):
    node, ex = ros_client
    watch = Watch(node)
    folder = tmp_path / 'a_folder'
    folder.mkdir()
    proc = start_node(f'record.path:={folder}', 'record.overwrite:=true')
    assert spin_until(ex, lambda: watch.dte, timeout=60), proc.log()
    assert_failed_and_running(ex, watch, proc, folder, 'Is a directory')
    # At run time: refused by the service with the reason; the node goes on.
    other = tmp_path / 'another_folder'
    other.mkdir()
    assert set_params(node, ex, [Parameter('record.path', value=str(other))])[0].successful
    response = call(node, ex, Trigger, 'start_recording', Trigger.Request())
    assert not response.success and 'Is a directory' in response.message
    assert spin_until(ex, lambda: watch.recording[-1]['path'] == str(other), timeout=10)
    assert watch.recording[-1]['state'] == 'failed'
    assert keeps_streaming(ex, watch)
    assert proc.stop() == 0
    assert 'Traceback' not in proc.log()


@ros
def test_file_size_limit_fails_the_recording_and_the_bag_is_closed_with_a_summary(
        ros_prefix, ros_client, tmp_path):
    """
    RLIMIT_FSIZE (what a full disk does to a bag): EFBIG, the node goes on.

    The bag is cut back to its last complete flush and closed properly there: summary,
    statistics and the rosbag2 record; its DTE samples tile time without a gap.
    """
    node, ex = ros_client
    watch = Watch(node)
    bag = tmp_path / 'limited.mcap'
    limit = 1_500_000
    proc = LimitedNode(ros_prefix, [f'record.path:={bag}', 'record.flush_period:=0.5'],
                       tmp_path / 'limited.log', limit)
    try:
        assert spin_until(ex, lambda: watch.dte, timeout=60), proc.log()
        assert_failed_and_running(ex, watch, proc, bag, 'File too large')
        size = bag.stat().st_size
        assert size < limit and watch.recording[-1]['bytes'] == size
        summary = summary_of(bag)
        assert summary is not None and summary.statistics.message_count > 100
        assert watch.recording[-1]['messages'] == summary.statistics.message_count
        topics = read_bag(bag)
        times = sample_times(topics[f'{NS}/samples'])
        assert np.allclose(np.diff(times), times[1] - times[0], rtol=1e-6)
        with open(bag, 'rb') as fh:
            meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
        assert f'message_count: {summary.statistics.message_count}' in meta['rosbag2'][
            'serialized_metadata']
        assert proc.stop() == 0
        assert bag.stat().st_size == size
    finally:
        proc.stop()


# -- existing bags, start and stop at run time ---------------------------------------------
@ros
def test_an_existing_bag_is_refused_at_start_unless_record_overwrite(start_node, tmp_path):
    bag = tmp_path / 'old.mcap'
    bag.write_bytes(b'precious')
    proc = start_node(f'record.path:={bag}')
    assert proc.proc.wait(60) == 2
    assert f'record.path: {bag} exists' in proc.log() and 'record.overwrite' in proc.log()
    assert bag.read_bytes() == b'precious'
    proc = start_node('record.path:=/dev/full')
    assert proc.proc.wait(60) == 2
    assert 'record.path: /dev/full exists' in proc.log()
    proc = start_node(f'record.path:={bag}', 'record.overwrite:=true')
    deadline = time.monotonic() + 60
    while 'running' not in proc.log() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert proc.stop() == 0
    assert f'overwriting {bag}' in proc.log()
    assert summary_of(bag).statistics.message_count > 0


@ros
def test_recording_starts_and_stops_by_service_and_reports_its_state(
        start_node, ros_client, tmp_path):
    node, ex = ros_client
    watch = Watch(node)
    proc = start_node()
    assert spin_until(ex, lambda: watch.dte and watch.recording, timeout=60), proc.log()
    assert watch.recording[-1]['state'] == 'stopped'
    response = call(node, ex, Trigger, 'start_recording', Trigger.Request())
    assert not response.success and 'record.path' in response.message
    bag = tmp_path / 'later.mcap'
    assert set_params(node, ex, [Parameter('record.path', value=str(bag))])[0].successful
    response = call(node, ex, Trigger, 'start_recording', Trigger.Request())
    assert response.success, response.message
    assert spin_until(ex, lambda: watch.recording[-1]['state'] == 'recording', timeout=10)
    assert watch.recording[-1]['path'] == str(bag)
    assert wait_diag(ex, watch, lambda s, v: v['recording_state'] == 'recording'
                     and int(v['recording_messages']) > 0)
    # While recording: a second start and a new path are refused, the bag goes on.
    response = call(node, ex, Trigger, 'start_recording', Trigger.Request())
    assert not response.success and 'already recording' in response.message
    result = set_params(node, ex, [Parameter('record.path', value=str(tmp_path / 'x.mcap'))])
    assert not result[0].successful and 'stop_recording' in result[0].reason
    spin_until(ex, lambda: False, timeout=1.0)
    response = call(node, ex, Trigger, 'stop_recording', Trigger.Request())
    assert response.success and str(bag) in response.message
    assert spin_until(ex, lambda: watch.recording[-1]['state'] == 'stopped', timeout=10)
    final = watch.recording[-1]
    assert final['bytes'] == bag.stat().st_size
    assert final['messages'] == summary_of(bag).statistics.message_count > 50
    assert not call(node, ex, Trigger, 'stop_recording', Trigger.Request()).success
    # The same path again: refused, it exists; with record.overwrite it is replaced.
    response = call(node, ex, Trigger, 'start_recording', Trigger.Request())
    assert not response.success and 'exists' in response.message
    assert watch.recording[-1]['state'] == 'stopped'
    assert bag.stat().st_size == final['bytes']
    assert set_params(node, ex, [Parameter('record.overwrite', value=True)])[0].successful
    assert call(node, ex, Trigger, 'start_recording', Trigger.Request()).success
    spin_until(ex, lambda: False, timeout=0.5)
    assert proc.stop() == 0
    assert summary_of(bag).statistics.message_count > 0
    assert 'Traceback' not in proc.log()


# -- parameters -----------------------------------------------------------------------------
@ros
def test_max_speed_rate_set_at_run_time_takes_effect(start_node, ros_client):
    node, ex = ros_client
    watch = Watch(node)
    start_node('initial_speed_rpm:=1000.0')
    cmd = node.create_publisher(Float64MultiArray, f'{NS}/cmd', 10)
    assert spin_until(ex, lambda: cmd.get_subscription_count() > 0 and watch.joint,
                      timeout=60)
    assert set_params(node, ex, [Parameter('max_speed_rate', value=200.0)])[0].successful
    cmd.publish(Float64MultiArray(data=[3000.0, 537.12]))

    def rpm_at(msg):
        stamp = msg.header.stamp
        return msg.velocity[0] * 30 / math.pi, stamp.sec + stamp.nanosec * 1e-9

    assert spin_until(ex, lambda: rpm_at(watch.joint[-1])[0] > 1000.5, timeout=10)
    rpm0, t0 = rpm_at(watch.joint[-1])
    spin_until(ex, lambda: rpm_at(watch.joint[-1])[1] > t0 + 1.5, timeout=10)
    rpm1, t1 = rpm_at(watch.joint[-1])
    # The default (5000 rpm/s) would have reached 3000 rpm within 0.4 s.
    assert rpm1 < 2000.0
    assert (rpm1 - rpm0) / (t1 - t0) == pytest.approx(200.0, rel=0.05)


def raw_set(node, ex, name, value):
    """Set one parameter through the service with a raw ParameterValue (any type, any name)."""
    request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)])
    return call(node, ex, SetParameters, 'set_parameters', request).results[0]


@ros
def test_refusals_by_rclpy_and_an_empty_name_are_refused_and_all_counted(
        start_node, ros_client):
    node, ex = ros_client
    watch = Watch(node)
    proc = start_node()
    assert spin_until(ex, lambda: watch.dte and watch.diag, timeout=60)
    text = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value='abc')
    double = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=1.0)
    refused = [raw_set(node, ex, 'backlash', text),          # type mismatch (rclpy)
               raw_set(node, ex, 'samples_per_mesh', ParameterValue(
                   type=ParameterType.PARAMETER_INTEGER, integer_value=64)),  # read-only
               raw_set(node, ex, 'no_such_parameter', double),  # undeclared (rclpy)
               raw_set(node, ex, '', double),                   # empty name
               raw_set(node, ex, 'backlash', ParameterValue(
                   type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0))]  # own check
    assert [r.successful for r in refused] == [False] * 5, refused
    assert 'empty' in refused[3].reason, refused[3].reason
    assert wait_diag(ex, watch, lambda s, v: v['rejected_parameters'] == '5'), watch.values()
    # The empty name was not stored: listing the node's parameters does not show it.
    future = parameter_client(node, ex).list_parameters()
    assert spin_until(ex, future.done, timeout=10)
    assert '' not in future.result().result.names
    assert proc.alive()


@ros
def test_a_huge_refused_command_is_logged_and_recorded_short(start_node, ros_client, tmp_path):
    node, ex = ros_client
    watch = Watch(node)
    bag = tmp_path / 'huge.mcap'
    proc = start_node(f'record.path:={bag}')
    cmd = node.create_publisher(Float64MultiArray, f'{NS}/cmd', 10)
    assert spin_until(ex, lambda: cmd.get_subscription_count() > 0 and watch.dte, timeout=60)
    cmd.publish(Float64MultiArray(data=np.arange(1e6).tolist()))
    assert wait_diag(ex, watch, lambda s, v: v['rejected_commands'] == '1', timeout=30)
    assert keeps_streaming(ex, watch)
    assert proc.stop() == 0
    log = proc.log()
    assert len(log) < 20_000, len(log)
    assert 'rejected command (1000000 values: [0.0, 1.0, 2.0' in log
    assert bag.stat().st_size < 3_000_000
    assert f'{NS}/cmd' not in read_bag(bag)


@ros
def test_diagnostics_carry_the_lag(start_node, ros_client):
    node, ex = ros_client
    watch = Watch(node)
    start_node()
    assert wait_diag(ex, watch, lambda s, v: 'lag_s' in v, timeout=60)
    assert float(watch.values()['lag_s']) >= 0.0


@ros
def test_the_largest_samples_per_mesh_at_top_speed_runs_behind_and_says_so(
        start_node, ros_client):
    """
    samples_per_mesh 4096 (the table's limit) at 60000 rpm: 49 million samples per second.

    The node cannot keep up: every tick computes its work budget (100,000 samples) and owes
    the rest; ``lag_s`` in /diagnostics grows, the streams go on at the pace it can take
    (the joint states' simulated stamps advance slower than wall time).
    """
    node, ex = ros_client
    diag, joint = [], []
    node.create_subscription(DiagnosticArray, '/diagnostics', diag.append, 10)
    node.create_subscription(JointState, f'{NS}/joint_states', joint.append,
                             qos_profile_sensor_data)
    proc = start_node('samples_per_mesh:=4096', 'initial_speed_rpm:=60000.0')

    def lag():
        return float({kv.key: kv.value for kv in diag[-1].status[0].values}['lag_s'])

    def stamp():
        s = joint[-1].header.stamp
        return s.sec + s.nanosec * 1e-9

    assert spin_until(ex, lambda: joint and diag and lag() > 0.01, timeout=60), proc.log()
    lag0, sim0, wall0 = lag(), stamp(), time.monotonic()
    assert spin_until(ex, lambda: lag() > lag0 + 0.1 and time.monotonic() > wall0 + 2.0,
                      timeout=15), (lag0, lag())
    assert stamp() > sim0
    assert (stamp() - sim0) / (time.monotonic() - wall0) < 0.9
    assert proc.alive()


@ros
def test_sigterm_after_a_failed_recording_exits_cleanly(start_node, ros_client):
    node, ex = ros_client
    watch = Watch(node)
    proc = start_node('record.path:=/dev/full', 'record.overwrite:=true',
                      'record.flush_period:=0.1')
    assert spin_until(ex, lambda: watch.recording and watch.recording[-1]['state'] == 'failed',
                      timeout=60), proc.log()
    assert keeps_streaming(ex, watch)
    assert proc.stop(signal.SIGTERM) == 0
    assert 'recording of /dev/full ended early: No space left on device' in proc.log()
    assert 'Traceback' not in proc.log()


@ros
def test_sigint_at_random_moments_always_leaves_a_complete_bag(start_node, tmp_path):
    # Real time factor 0 (half-megabyte stream messages) and frequent flushes: most of the
    # node's time is spent inside bag writes.  A SIGINT there once left a chunk with a
    # valid CRC and a message record without its length, or an empty chunk the summary
    # counted.  Every other run goes on sending SIGINT while the node closes its bag.
    seed = time.time_ns()
    rng = random.Random(seed)
    start, runs = time.monotonic(), 0
    while runs < 4 or (runs < 10 and time.monotonic() - start < 40.0):
        bag = tmp_path / f'sigint_{runs}.mcap'
        proc = start_node(f'record.path:={bag}', 'real_time_factor:=0.0',
                          'record.flush_period:=0.05')
        waited = time.monotonic()
        while (not bag.exists() or bag.stat().st_size < 1 << 20) and proc.alive():
            assert time.monotonic() - waited < 60, proc.log()
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.5))
        proc.proc.send_signal(signal.SIGINT)
        if runs % 2:
            burst = time.monotonic()
            while proc.alive() and time.monotonic() - burst < 10:
                time.sleep(rng.uniform(0.0, 0.02))
                proc.proc.send_signal(signal.SIGINT)
        where = f'run {runs} (seed {seed}): {proc.log()[-2000:]}'
        assert proc.stop() == 0, where
        assert 'bag closed' in proc.log() and 'Traceback' not in proc.log(), where
        topics = read_back_completely(bag)
        samples = topics[f'{NS}/samples']
        assert samples and all(m.width for _, m in samples), where
        times = sample_times(samples)
        assert np.all(np.diff(times) > 0), where
        for messages in topics.values():
            stamps = [t for t, _ in messages]
            assert stamps == sorted(stamps), where
        bag.unlink()
        runs += 1


# -- BagWriter alone ------------------------------------------------------------------------
FILL = textwrap.dedent("""
    import json, resource, sys
    import numpy as np
    from gear_dyn_ros.bags.writer import BagWriter, sample_stream_cdr
    from gear_dyn_ros.core.errors import BagError
    path, limit = sys.argv[1], int(sys.argv[2])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    bag = BagWriter(path, {'gear_dyn_ros': {'model': 'x' * 3000}}, flush_period=3600.0)
    bag.add_topic('/dte', 'std_msgs/msg/Float64MultiArray')
    bag.add_topic('/note', 'std_msgs/msg/String', 'reliable')
    t = np.arange(64) * 1e-4
    try:
        for i in range(10 ** 6):
            bag.write_raw('/dte', sample_stream_cdr(t + i, np.sin(t)), i)
            if i % 7 == 0:
                bag.write('/note', {'data': 'step %d' % i}, i)
            if i % 5 == 4:
                bag.flush()
    except BagError as exc:
        print(json.dumps({'error': str(exc), 'messages': bag.messages, 'size': bag.size,
                          'closed': bag.closed}))
""")


@pytest.mark.parametrize('limit', [5_000, 9_000, 40_000, 300_000, 2_000_000])
def test_bag_writer_at_a_file_size_limit_closes_a_complete_bag(tmp_path, limit):
    """
    Wherever the limit cuts, the bag is closed: with a summary once there is room for one.

    5 kB holds the header and metadata (3 kB) but no summary: the file is cut back to its
    last flush and closed without one.  9 kB holds a summary but no message.  Beyond that
    the room left unused below the limit stays within a band of the checkpoint ladder.
    """
    path = tmp_path / 'cut.mcap'
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    r = subprocess.run([sys.executable, '-c', FILL, str(path), str(limit)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out['closed'] and out['error'].startswith('File too large writing')
    assert out['size'] == path.stat().st_size <= limit
    if limit == 5_000:
        assert 'without a summary' in out['error']
        names = []
        with open(path, 'rb') as fh:
            try:
                for record in StreamReader(fh).records:
                    names.append(type(record).__name__)
            except EndOfFile:
                pass
        assert names == ['Header', 'Metadata']
        return
    assert 'summary written' in out['error']
    summary = summary_of(path)
    assert summary.statistics.message_count == out['messages']
    assert sum(map(len, read_bag(path).values())) == out['messages']
    # Room left unused below the limit: at most a band of the checkpoint ladder.
    assert limit - out['size'] < 32_000 + limit // 50 if limit > 9_000 else (
        out['messages'] == 0)
    if limit == 2_000_000:
        assert summary.statistics.chunk_count > 300


def test_bag_writer_refuses_an_existing_file_and_fails_on_open_without_hanging(tmp_path):
    old = tmp_path / 'old.mcap'
    old.write_bytes(b'keep')
    with pytest.raises(BagError, match='File exists'):
        BagWriter(old, overwrite=False)
    assert old.read_bytes() == b'keep'
    with pytest.raises(BagError, match='No space left on device.*nothing written'):
        BagWriter('/dev/full')
    # A file where a folder should be; a FIFO nobody reads (refused at once, no hang).
    with pytest.raises(BagError, match='cannot open .*: (File exists|Not a directory)'):
        BagWriter(old / 'inside.mcap')
    fifo = tmp_path / 'fifo'
    os.mkfifo(fifo)
    start = time.monotonic()
    with pytest.raises(BagError, match='No such device or address'):
        BagWriter(fifo)
    assert time.monotonic() - start < 5.0


def test_bag_writer_closes_everything_written_when_a_message_cannot_be_encoded(tmp_path):
    path = tmp_path / 'bad.mcap'
    bag = BagWriter(path, flush_period=3600.0)
    bag.add_topic('/note', 'std_msgs/msg/String', 'reliable')
    for i in range(5):
        bag.write('/note', {'data': f'note {i}'}, i)
    bag.add_topic('/cmd', 'std_msgs/msg/Float64MultiArray', 'reliable')
    # The encoder names the field and the value (mcap_ros2's said 'could not convert').
    with pytest.raises(BagError, match=r'Float64MultiArray\.data: .*not numbers.*closed with '
                                       'everything written'):
        bag.write('/cmd', {'data': ['not a number']}, 5)
    assert bag.closed and summary_of(path).statistics.message_count == 5
    with pytest.raises(BagError, match='closed after an error'):
        bag.write('/note', {'data': 'late'}, 6)


def test_bag_writer_interrupted_in_the_middle_of_writes_closes_at_its_last_flush(tmp_path):
    # KeyboardInterrupt (SIGALRM here) at random moments, mostly inside mcap's writer: the
    # bag is closed at its last complete flush (BagError says so), never finished from a
    # half-updated chunk.
    seed = time.time_ns()
    rng = random.Random(seed)
    samples = np.arange(256) * 1e-4
    raw = sample_stream_cdr(samples, np.sin(samples))

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    try:
        cut = 0
        for run in range(20):
            path = tmp_path / f'interrupted_{run}.mcap'
            bag = BagWriter(path, {'gear_dyn_ros': {'model': 'x'}}, flush_period=0.002)
            bag.add_topic('/dte', 'std_msgs/msg/Float64MultiArray')
            bag.add_topic('/note', 'std_msgs/msg/String', 'reliable')
            try:
                signal.setitimer(signal.ITIMER_REAL, rng.uniform(0.001, 0.01))
                for i in range(10 ** 6):
                    bag.write_raw('/dte', raw, i)
                    bag.write('/note', {'data': f'step {i}'}, i)
            except KeyboardInterrupt:
                pass
            signal.setitimer(signal.ITIMER_REAL, 0)
            try:
                bag.close()
            except BagError as exc:
                assert re.search('a write was interrupted.*closed properly at a complete '
                                 'flush', str(exc)), (seed, str(exc))
                cut += 1
            topics = read_back_completely(path)
            assert sum(map(len, topics.values())) == bag.messages, (seed, run)
            assert all(len(m.data) == 512 for _, m in topics.get('/dte', [])), (seed, run)
            path.unlink()
        assert cut > 0, seed
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
