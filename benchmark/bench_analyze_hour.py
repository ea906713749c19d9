"""
Peak memory and time of ``gear-dyn analyze`` on one hour of sim_node output.

Run: ``.venv/bin/python benchmark/bench_analyze_hour.py [--minutes 60] [--dir DIR] [--keep]``.
Writes a stepped-sweep bag at the node's real output rate: 3 kHz mesh frequency x 32
samples per mesh period = 96,000 samples/s in each of the four streams (DTE, its rate,
contact state, mesh force), batched as sim_node batches them: one message per stream per
10 ms tick of simulated time (960 samples, encoded by ``sample_stream_cdr``, written by
``BagWriter``), plus ``joint_states`` every tick, ``/clock`` at 100 Hz, the model
configuration (topic and ``gear_dyn_ros`` metadata record) and sweep_commander's step
markers (an up sweep then a down sweep, W 0.95-1.05, 1000 + 200 mesh periods per step, all
markers of a sweep written at its start).  The response is known: lambda bar = 1.5 +
0.2 cos(phi) + 0.05 cos(2 phi), so every Poincare point is 1.75.  Then it runs
``gear-dyn analyze`` on the bag under ``/usr/bin/time -v`` (with plots, then with
``--no-plots``) and reports wall time and peak resident memory, and checks that every step
was analyzed and its Poincare points are the known ones.  The bag (about 22 GB for an
hour) is deleted unless ``--keep``.
"""

import argparse
import json
import math
from pathlib import Path
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from gear_dyn_ros.bags.writer import BagWriter, sample_stream_cdr

NS = '/gear_dyn_sim'
SPM = 32
MESH_HZ = 3000.0
OMEGA_N = 2 * math.pi * MESH_HZ  # W = 1 is a 3 kHz mesh frequency
B = 2.5e-4
TICK = 0.01
TRANSIENT, RECORD = 1000, 200
STREAMS = ('dte', 'dte_rate', 'contact_state', 'mesh_force')


def plan(seconds):
    """Return the steps (sweep, direction, index, W, t_start, period) filling ``seconds``."""
    steps, t0 = [], 0.0
    n = int(seconds / 2 / ((TRANSIENT + RECORD) / MESH_HZ))  # steps per sweep
    for sweep, direction in enumerate(('up', 'down')):
        ws = np.linspace(0.95, 1.05, n)
        if direction == 'down':
            ws = ws[::-1]
        for i, w in enumerate(ws):
            period = 2 * math.pi / (w * OMEGA_N)
            steps.append((sweep, direction, i, float(w), t0, period))
            t0 += (TRANSIENT + RECORD) * period
    return steps


def marker(sweep, direction, i, w, t0, period):
    """Return sweep_commander's marker of one step."""
    return {'type': 'step', 'sweep': sweep, 'direction': direction, 'index': i, 'omega': w,
            'rpm': 0.0, 'torque': 537.12, 'transient': TRANSIENT, 'record': RECORD,
            't_start': t0, 't_record': t0 + TRANSIENT * period,
            't_end': t0 + (TRANSIENT + RECORD) * period, 'study': {}}


def stamp(t):
    """Return a builtin_interfaces/Time dict."""
    sec = int(math.floor(t))
    return {'sec': sec, 'nanosec': int(round((t - sec) * 1e9)) % 1_000_000_000}


def write_bag(path, seconds, ramp=False):
    """Write the bag (a stepped sweep, or with ``ramp`` a varying speed); (bytes, steps, s)."""
    t_wall = time.perf_counter()
    cfg = {'scales': {'half_backlash': B, 'omega_n': OMEGA_N}, 'samples_per_mesh': SPM,
           'config': {'name': 'benchmark hour'}, 'flank': 'forward', 'changes': {}}
    text = json.dumps(cfg)
    w = BagWriter(path, {'gear_dyn_ros': {'model': text}})
    for key in STREAMS:
        w.add_topic(f'{NS}/{key}', 'std_msgs/msg/Float64MultiArray')
    w.add_topic(f'{NS}/joint_states', 'sensor_msgs/msg/JointState')
    for key in ('model_config', 'annotations'):
        w.add_topic(f'{NS}/{key}', 'std_msgs/msg/String', 'reliable')
    w.add_topic('/clock', 'rosgraph_msgs/msg/Clock', 'reliable')
    w.write(f'{NS}/model_config', {'data': text}, 0)

    def emit(t, values):
        stamp_ns = int(round(t[0] * 1e9))
        for key in STREAMS:
            w.write_raw(f'{NS}/{key}', sample_stream_cdr(t, values[key]), stamp_ns)
        end_ns = int(round(t[-1] * 1e9))
        w.write(f'{NS}/joint_states', {
            'header': {'stamp': stamp(t[-1]), 'frame_id': ''}, 'name': ['pinion', 'gear'],
            'position': [float(t[-1]), float(t[-1]) / 3], 'velocity': [1570.8, 523.6],
            'effort': [537.12, 1611.36]}, end_ns)
        w.write('/clock', {'clock': stamp(t[-1])}, end_ns)

    steps = [] if ramp else plan(seconds)
    segments = ramp_segments(seconds) if ramp else step_segments(steps, w)
    carry, tick_end = None, TICK
    for t, values in segments:  # cut into 10 ms ticks of simulated time, as sim_node does
        if carry is not None:
            t = np.concatenate([carry[0], t])
            values = {key: np.concatenate([carry[1][key], v]) for key, v in values.items()}
        ends = np.arange(tick_end, t[-1], TICK)
        cuts = np.searchsorted(t, ends, side='right')
        a = 0
        for c in cuts:
            if c > a:
                emit(t[a:c], {key: v[a:c] for key, v in values.items()})
            a = c
        tick_end = ends[-1] + TICK if ends.size else tick_end
        carry = (t[a:], {key: v[a:] for key, v in values.items()})
    if carry[0].size:
        emit(carry[0], carry[1])
    w.close()
    return Path(path).stat().st_size, steps, time.perf_counter() - t_wall


def signal(phase, omega):
    """Return the four streams' values of the known response at these mesh phases."""
    lam = 1.5 + 0.2 * np.cos(phase) + 0.05 * np.cos(2 * phase)
    rate = -(0.2 * np.sin(phase) + 0.1 * np.sin(2 * phase)) * omega * OMEGA_N
    return {'dte': lam * B, 'dte_rate': rate * B, 'contact_state': np.ones(phase.size),
            'mesh_force': 2e4 * lam}


def step_segments(steps, w):
    """Yield each step's samples (t, values), writing each sweep's markers at its start."""
    sweep_seen = set()
    for sweep, direction, i, omega, t0, period in steps:
        if sweep not in sweep_seen:  # sweep_commander writes a sweep's markers first
            sweep_seen.add(sweep)
            for s in steps:
                if s[0] == sweep:
                    w.write(f'{NS}/annotations', {'data': json.dumps(marker(*s))},
                            int(round(t0 * 1e9)))
        k = np.arange(1, (TRANSIENT + RECORD) * SPM + 1)
        yield t0 + period / SPM * k, signal(2 * math.pi * k / SPM, omega)


def ramp_segments(seconds, chunk=1 << 16, swing=4.0):
    """
    Yield the samples of a speed that never holds still, in chunks: W = 1 + 0.1 sin.

    W swings between 0.9 and 1.1 every ``swing`` seconds (sample interval changing by about
    1e-6 per sample, far above the plateau detector's 1e-7).
    """
    t_last, k0 = 0.0, 0
    per_s = MESH_HZ * SPM
    while t_last < seconds:
        k = k0 + np.arange(1, chunk + 1)
        omega = 1.0 + 0.1 * np.sin(2 * math.pi * k / (swing * per_s))
        t = t_last + np.cumsum(2 * math.pi / (omega * OMEGA_N * SPM))
        yield t, signal(2 * math.pi * k / SPM, omega)
        t_last, k0 = t[-1], k[-1]


def run_analyze(bag, out, *extra):
    """Run gear-dyn analyze under /usr/bin/time -v; returns (rc, wall s, peak MB, output)."""
    timer = shutil.which('time') or '/usr/bin/time'
    cmd = [timer, '-v', sys.executable, '-m', 'gear_dyn_ros.app.cli', 'analyze', str(bag),
           '--out', str(out), *extra]
    r = subprocess.run(cmd, capture_output=True, text=True)
    peak = re.search(r'Maximum resident set size \(kbytes\): (\d+)', r.stderr)
    wall = re.search(r'Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)', r.stderr)
    seconds = sum(float(x) * 60 ** i for i, x in enumerate(reversed(wall.group(1).split(':'))))
    return r.returncode, seconds, int(peak.group(1)) / 1024, r.stdout + r.stderr


def check(out, steps):
    """Check every step (or ramp point) is in the result; Poincare points are the known 1.75."""
    status = json.loads((Path(out) / 'result.json').read_text())['status']
    if not steps:
        n, worst = 0, 0.0
        with open(Path(out) / 'ramp_poincare.csv') as fh:
            next(fh)
            for line in fh:
                n += 1
                worst = max(worst, abs(float(line.rsplit(',', 1)[1]) - 1.75))
        return True, n, worst, status
    data = np.load(Path(out) / 'result.npz')
    n = sum(data[f'{d}_omega'].size for d in ('up', 'down'))
    worst = max(float(np.max(np.abs(data[f'{d}_poincare'][:, :, 0] - 1.75)))
                for d in ('up', 'down'))
    return n == len(steps), n, worst, status


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=60.0)
    parser.add_argument('--dir', type=Path, default=None, help='where to write the bag')
    parser.add_argument('--keep', action='store_true', help='keep the bag')
    parser.add_argument('--ramp', action='store_true', help='a speed that never holds still '
                        '(W = 1 +- 0.1, 4 s swings) instead of a stepped sweep')
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_hour_', dir=args.dir))
    ok = True
    try:
        bag = tmp / 'hour.mcap'
        size, steps, took = write_bag(bag, args.minutes * 60, args.ramp)
        decoded = size / 4 / 16 * 32  # t + dte, rate, contact as float64 per sample
        what = 'a varying speed' if args.ramp else f'{len(steps)} steps'
        print(f'bag: {args.minutes:g} min of simulated time, {what}, 4 streams x '
              f'{MESH_HZ * SPM:.0f} samples/s in 10 ms messages, {size / 1e9:.2f} GB '
              f'({decoded / 1e9:.1f} GB decoded), written in {took:.0f} s', flush=True)
        for extra in ((), ('--no-plots',)):
            out = tmp / ('out' + ''.join(extra))
            rc, wall, peak, text = run_analyze(bag, out, *extra)
            name = 'gear-dyn analyze ' + ' '.join(extra)
            if rc != 0:
                print(f'{name}: exit status {rc}\n{text[-3000:]}')
                ok = False
                continue
            complete, n, worst, status = check(out, steps)
            ok &= complete and worst < 1e-9 and status == 'complete'
            count = f'{n} Poincare points' if args.ramp else f'{n} of {len(steps)} steps'
            print(f'{name.strip()}: {wall:.0f} s wall, peak memory {peak:.0f} MB; {count}, '
                  f'status {status}, largest Poincare-point error {worst:.1e}', flush=True)
    finally:
        if args.keep:
            print(f'kept {tmp}')
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
