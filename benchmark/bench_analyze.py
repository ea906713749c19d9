"""
Bag analysis benchmark: a full stepped sweep bag analyzed by ``gear-dyn analyze``.

Run: ``.venv/bin/python benchmark/bench_analyze.py``.  Builds the bag sim_node and
sweep_commander would record for 300 steps (W 0.2-3.2, sweep up) x (1000 + 200) mesh
periods x 32 samples per mesh period, through the same ROS-free code sim_node runs
(:class:`~gear_dyn_ros.realtime.simulation.RealtimeSimulation` with the commander's schedule, the
same CDR encoding and bag writer); then times ``gear-dyn analyze`` on it in a subprocess,
reports its peak memory, and checks the result against the offline sweep.
"""

import argparse
import json
from pathlib import Path
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from gear_dyn_ros.analysis.results import load_result
from gear_dyn_ros.analysis.sweep import omega_grid, sweep
from gear_dyn_ros.bags.writer import BagWriter, sample_stream_cdr
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import dimensionless_model
from gear_dyn_ros.realtime.schedule import plan
from gear_dyn_ros.realtime.simulation import RealtimeSimulation

NS = '/gear_dyn_sim'


def make_bag(path, omegas, transient, record):
    """Write the sweep bag; returns its size in bytes and the seconds it took."""
    t0 = time.perf_counter()
    cfg = load_config('nasa_12_36')
    sim = RealtimeSimulation(cfg, 1000.0, 537.12, 32, limits={'max_speed_rpm': 1e6})
    steps = plan(sim.scales, omegas, 'up', transient, record, 537.12)
    sim.command(steps[0].rpm, 537.12)
    sim.target_speed = sim.speed = steps[0].rpm
    sim.reset()
    sim.schedule([(s.t_start, s.rpm, s.torque) for s in steps[1:]])
    w = BagWriter(path)
    keys = (('dte', 'dte'), ('dte_rate', 'dte_rate'), ('contact_state', 'contact'),
            ('mesh_force', 'force'))
    for topic, _ in keys:
        w.add_topic(f'{NS}/{topic}', 'std_msgs/msg/Float64MultiArray')
    for topic in ('model_config', 'annotations'):
        w.add_topic(f'{NS}/{topic}', 'std_msgs/msg/String', 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps(sim.describe(), default=float)}, 0)
    for s in steps:
        w.write(f'{NS}/annotations', {'data': json.dumps(s.marker(study={}))}, 0)
    while sim.clock < steps[-1].t_end:
        out = sim.advance(0.2)
        for topic, attr in keys:
            w.write_raw(f'{NS}/{topic}', sample_stream_cdr(out.time, getattr(out, attr)),
                        int(out.time[0] * 1e9))
    w.close()
    return Path(path).stat().st_size, time.perf_counter() - t0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=300)
    args = parser.parse_args()
    omegas = omega_grid(0.2, 3.2, 3.0 / (args.steps - 1))
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'sweep.mcap'
        size, t_make = make_bag(bag, omegas, 1000, 200)
        print(f'bag: {args.steps} steps x 1200 mesh periods x 32 samples, '
              f'{size / 1e6:.0f} MB, written in {t_make:.1f} s')
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, '-m', 'gear_dyn_ros.app.cli', 'analyze', str(bag),
                            '--out', str(Path(tmp) / 'out')], capture_output=True,
                           text=True)
        wall = time.perf_counter() - t0
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        if r.returncode != 0:
            print(r.stdout + r.stderr)
            return 1
        print(f'gear-dyn analyze: {wall:.1f} s wall, peak memory {peak_mb:.0f} MB')
        ros, _ = load_result(Path(tmp) / 'out')
        model, _ = dimensionless_model(load_config('nasa_12_36'))
        offline = sweep(model, omegas, ('up',), {'transient': 1000, 'record': 200},
                        workers=1)['up']
        diff = np.max(np.abs(ros['up'].poincare - offline.poincare))
        print(f'largest Poincare-point difference to the offline sweep: {diff:.1e}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
