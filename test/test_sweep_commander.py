"""sweep_commander against a live sim_node, and the two roads to one sweep result."""

import signal
import subprocess
import time

import numpy as np
import pytest

from gear_dyn_ros.analysis.sweep import sweep
from gear_dyn_ros.bags.reader import read_sim_bag
from gear_dyn_ros.bags.segments import analyze_bag
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import dimensionless_model, physical_flank
from gear_dyn_ros.ros.processes import ros2_run_resolve, ros_env

pytestmark = pytest.mark.ros
SMALL = ['start:=0.9', 'stop:=1.1', 'step:=0.05', 'transient:=150', 'record:=20']


def run_commander(prefix, params, timeout=120):
    exe = ros2_run_resolve('gear_dyn_ros', 'sweep_commander', str(prefix))
    args = [str(exe), '--ros-args'] + [a for p in params for a in ('-p', p)]
    return subprocess.run(args, env=ros_env(prefix), capture_output=True, text=True,
                          timeout=timeout)


def test_one_answer_two_roads(ros_prefix, start_node, tmp_path):
    bag = tmp_path / 'sweep.mcap'
    node = start_node(f'record.path:={bag}', 'real_time_factor:=0.0')
    r = run_commander(ros_prefix, SMALL)
    assert r.returncode == 0, r.stdout + r.stderr
    assert '2 sweeps done' in r.stdout
    assert node.stop(signal.SIGINT) == 0
    data = read_sim_bag(bag)
    markers = [a for a in data.annotations if a['type'] == 'step']
    assert [m['direction'] for m in markers] == ['up'] * 5 + ['down'] * 5
    assert [m['omega'] for m in markers[:5]] == [0.9, 0.95, 1.0, 1.05, 1.1]
    scales = physical_flank(load_config('nasa_12_36'), 'forward').scales
    assert markers[0]['rpm'] == pytest.approx(scales.pinion_rpm(0.9))
    assert any(a['type'] == 'done' for a in data.annotations)
    ros = analyze_bag(data).groups['']
    model, _ = dimensionless_model(load_config('nasa_12_36'))
    offline = sweep(model, [0.9, 0.95, 1.0, 1.05, 1.1],
                    settings={'transient': 150, 'record': 20}, workers=1)
    for d in ('up', 'down'):
        assert np.array_equal(ros[d].omega, offline[d].omega)
        assert np.max(np.abs(ros[d].poincare - offline[d].poincare)) < 1e-9
        for column, values in offline[d].stats.items():
            assert np.allclose(ros[d].stats[column], values, rtol=0, atol=1e-9), column
    # The resonance separates: the comparison is not between two trivial responses.
    assert ros['up'].stats['frac_separation'].max() > 0


def test_damping_study_steps_the_parameter_between_sweeps(ros_prefix, start_node, tmp_path):
    bag = tmp_path / 'study.mcap'
    node = start_node(f'record.path:={bag}', 'real_time_factor:=0.0')
    r = run_commander(ros_prefix, ['start:=1.0', 'stop:=1.1', 'step:=0.1', 'transient:=50',
                                   'record:=10', 'direction:=up',
                                   'sweep_parameter:=damping_ratio',
                                   'sweep_values:=0.01,0.05'])
    assert r.returncode == 0, r.stdout + r.stderr
    node.stop(signal.SIGINT)
    data = read_sim_bag(bag)
    groups = analyze_bag(data).groups
    assert set(groups) == {'damping_ratio=0.01', 'damping_ratio=0.05'}
    changes = [c for _, c in data.configs if c['changes']]
    assert [c['changes']['damping_ratio'] for c in changes] == [0.01, 0.05]
    # More damping, less vibration.
    amp = {k: g['up'].stats['dte_std'][0] for k, g in groups.items()}
    assert amp['damping_ratio=0.05'] < amp['damping_ratio=0.01']


def test_a_vanished_sim_node_is_reported_not_waited_for(ros_prefix, start_node):
    node = start_node('real_time_factor:=1.0')
    exe = ros2_run_resolve('gear_dyn_ros', 'sweep_commander', str(ros_prefix))
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', 'transient:=100000', '-p',
                             'timeout_s:=3.0', '-p', 'start:=0.5', '-p', 'stop:=0.6'],
                            env=ros_env(ros_prefix), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while 'running' not in node.log() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(6.0)
        node.stop(signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, out + err
    assert 'sim_node stopped: no /clock progress for 3.0 s' in err, err


def test_bad_commander_parameters_exit_2(ros_prefix):
    r = run_commander(ros_prefix, ['sweep_parameter:=damping_ratio', 'sweep_values:=0.5,2.0'])
    assert r.returncode == 2
    assert 'damping_ratio: invalid value 2.0' in r.stderr
    r = run_commander(ros_prefix, ['start:=2.0', 'stop:=1.0'])
    assert r.returncode == 2 and 'stop 1.0 is below start 2.0' in r.stderr
    # Declared from the COMMANDER table: a float written as an integer is a wrong type.
    r = run_commander(ros_prefix, ['start:=1'])
    assert r.returncode == 2 and 'start: wrong type' in r.stderr, r.stderr
    assert 'Traceback' not in r.stderr


def test_markers_are_json_with_the_step_windows(ros_prefix, start_node, tmp_path):
    bag = tmp_path / 'm.mcap'
    node = start_node(f'record.path:={bag}', 'real_time_factor:=0.0')
    r = run_commander(ros_prefix, ['start:=0.5', 'stop:=0.5', 'step:=0.1', 'transient:=10',
                                   'record:=5', 'direction:=down'])
    assert r.returncode == 0, r.stdout + r.stderr
    node.stop(signal.SIGINT)
    data = read_sim_bag(bag)
    step = next(a for a in data.annotations if a['type'] == 'step')
    period = 60.0 / (12 * abs(step['rpm']))
    assert step['t_record'] - step['t_start'] == pytest.approx(10 * period)
    assert step['t_end'] - step['t_record'] == pytest.approx(5 * period)
    assert step['direction'] == 'down' and step['omega'] == pytest.approx(0.5)
    assert (step['index'], step['transient'], step['record']) == (0, 10, 5)
    assert step['torque'] == pytest.approx(537.12)
