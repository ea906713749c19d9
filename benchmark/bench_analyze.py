"""
Bag analysis benchmark: a full stepped sweep bag analyzed by ``gear-dyn analyze``.

Run: ``.venv/bin/python benchmark/bench_analyze.py``.  Builds the bag sim_node and
sweep_commander would record for 300 steps (W 0.2-3.2, sweep up) x (1000 + 200) mesh
periods x 32 samples per mesh period, through the same ROS-free code sim_node runs
(:class:`~gear_dyn_ros.realtime.simulation.RealtimeSimulation` with the commander's schedule,
one ``~/samples`` PointCloud2 per 0.2 s flat-out tick, the same CDR encoding and bag
writer); then times ``gear-dyn analyze`` on it in a subprocess (wall and CPU, medians of
``--repeat`` runs), reports its peak memory, and checks the result against the offline
sweep.  ``--keep BAG`` keeps the bag it writes; ``--bag BAG`` analyzes one written so before
(same ``--steps``) instead of writing it again; ``--tree DIR`` also times the ``gear-dyn
analyze`` of another checkout (e.g. a ``git worktree`` of an older commit) on the same bag
in the same run, for a before/after comparison on one machine.
"""

import argparse
import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from gear_dyn_ros.analysis.results import load_result
from gear_dyn_ros.analysis.sweep import omega_grid, sweep
from gear_dyn_ros.bags.writer import BagWriter, point_cloud_cdr
from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.model import dimensionless_model
from gear_dyn_ros.core.settings import SamplingSettings
from gear_dyn_ros.core.streams import SAMPLE_FIELDS, TOPICS
from gear_dyn_ros.core.timebase import to_ns, to_stamp
from gear_dyn_ros.realtime.schedule import plan
from gear_dyn_ros.realtime.simulation import RealtimeSimulation

NS = '/gear_dyn_sim'


def make_bag(path, omegas, transient, record):
    """Write the sweep bag; returns its size in bytes and the seconds it took."""
    t0 = time.perf_counter()
    cfg = load_config('nasa_12_36')
    sim = RealtimeSimulation(cfg, 1000.0, 537.12, SamplingSettings(samples_per_mesh=32),
                             limits={'max_speed_rpm': 1e6})
    steps = plan(sim.scales, omegas, 'up', transient, record, 537.12)
    sim.command(steps[0].rpm, 537.12)
    sim.target_speed = sim.speed = steps[0].rpm
    sim.reset()
    sim.schedule([(s.t_start, s.rpm, s.torque) for s in steps[1:]])
    w = BagWriter(path)
    samples = TOPICS['samples']
    w.add_topic(samples.default_name(), samples.msg_type)
    for topic in ('model_config', 'annotations'):
        w.add_topic(f'{NS}/{topic}', 'std_msgs/msg/String', 'reliable')
    w.write(f'{NS}/model_config', {'data': json.dumps(sim.describe(), default=float)}, 0)
    for s in steps:
        w.write(f'{NS}/annotations', {'data': json.dumps(s.marker(study={}))}, 0)
    while sim.clock < steps[-1].t_end:
        out = sim.advance(0.2)  # sim_node's flat-out tick: one ~/samples message
        w.write_raw(samples.default_name(), point_cloud_cdr(
            to_stamp(out.time[0]), [(f.path, getattr(out, f.source)) for f in SAMPLE_FIELDS]),
            to_ns(out.time[0]))
    w.close()
    return Path(path).stat().st_size, time.perf_counter() - t0


def analyze(bag, out, tree, repeat):
    """Return (median wall s, median CPU s, largest peak memory MB) of ``gear-dyn analyze``."""
    env = dict(os.environ, PYTHONPATH=str(tree), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    walls, cpus, peak = [], [], 0.0
    for _ in range(repeat):
        with tempfile.TemporaryFile('w+') as log:
            t0 = time.perf_counter()
            proc = subprocess.Popen([sys.executable, '-m', 'gear_dyn_ros.app.cli', 'analyze',
                                     str(bag), '--out', str(out)], stdout=log,
                                    stderr=subprocess.STDOUT, cwd=tree, env=env)
            _, status, usage = os.wait4(proc.pid, 0)  # this child's own resource usage
            walls.append(time.perf_counter() - t0)
            proc.returncode = os.waitstatus_to_exitcode(status)
            cpus.append(usage.ru_utime + usage.ru_stime)
            peak = max(peak, usage.ru_maxrss / 1024)
            if proc.returncode != 0:
                log.seek(0)
                raise SystemExit(f'gear-dyn analyze failed in {tree}:\n{log.read()}')
    return statistics.median(walls), statistics.median(cpus), peak


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=300)
    parser.add_argument('--keep', metavar='BAG', help='write the bag here and keep it')
    parser.add_argument('--bag', metavar='BAG', help='analyze this bag (written by --keep '
                        'with the same --steps) instead of writing one')
    parser.add_argument('--repeat', type=int, default=1)
    parser.add_argument('--tree', type=Path, help='another checkout to time as well')
    args = parser.parse_args()
    omegas = omega_grid(0.2, 3.2, 3.0 / (args.steps - 1))
    print(f'machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}')
    with tempfile.TemporaryDirectory() as tmp:
        if args.bag:
            bag = Path(args.bag)
            print(f'bag: {bag} ({bag.stat().st_size / 1e6:.0f} MB)')
        else:
            bag = Path(args.keep) if args.keep else Path(tmp) / 'sweep.mcap'
            size, t_make = make_bag(bag, omegas, 1000, 200)
            print(f'bag: {args.steps} steps x 1200 mesh periods x 32 samples, '
                  f'{size / 1e6:.0f} MB, written in {t_make:.1f} s')
        root = Path(__file__).resolve().parents[1]
        for name, tree in (('--tree', args.tree), ('this tree', root)):
            if tree is None:
                continue
            wall, cpu, peak = analyze(bag, Path(tmp) / 'out', tree.resolve(), args.repeat)
            print(f'gear-dyn analyze ({name}): {wall:.2f} s wall, {cpu:.2f} s CPU (median of '
                  f'{args.repeat}), peak memory {peak:.0f} MB')
        ros, _ = load_result(Path(tmp) / 'out')  # this tree's (timed last)
        model, _ = dimensionless_model(load_config('nasa_12_36'))
        offline = sweep(model, omegas, ('up',), {'transient': 1000, 'record': 200},
                        workers=1)['up']
        diff = np.max(np.abs(ros['up'].poincare - offline.poincare))
        print(f'largest Poincare-point difference to the offline sweep: {diff:.1e}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
