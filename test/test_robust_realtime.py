"""Hostile inputs to the real-time layer: slow speeds, reversals, schedules, physics, work."""

import copy
import inspect
import math
import time
import tracemalloc

import numpy as np
import pytest

from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.model import dimensionless_model, physical_flank
from gear_dyn_ros.engine import GearSolver
from gear_dyn_ros.realtime.simulation import RealtimeSimulation

CFG = load_config('nasa_12_36')
TORQUE = 537.12
#: The default rate limit of the real-time layer, rpm per simulated second.
RATE = inspect.signature(RealtimeSimulation).parameters['max_speed_rate'].default


def wrap(angle):
    """Return ``angle`` in (-pi, pi]."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def drive(sim, profile, dt=0.05):
    """
    Command each (rpm, hold) of ``profile`` until reached, then hold it ``hold`` s.

    Returns one record per advance: samples, speed before/after, flank before/after, the
    solver state after the call and the simulated span.
    """
    calls = []
    for rpm, hold in profile:
        sim.command(rpm, TORQUE)
        held = 0.0
        for _ in range(1000):
            if held >= hold - 1e-9:
                break
            before = {'speed': sim.speed, 'flank': sim.flank_name(), 'clock': sim.clock,
                      'phase': sim.solver.phase, 'w': sim.omega_ratio(), 'time': sim.time,
                      'omega_n': sim.scales.omega_n}
            out = sim.advance(dt)
            calls.append({'out': out, 'before': before, 'speed': sim.speed,
                          'flank': sim.flank_name(), 'y': sim.solver.y.copy(),
                          'phase': sim.solver.phase, 'b': sim.scales.half_backlash,
                          'omega_n': sim.scales.omega_n, 'clock': sim.clock,
                          'time': sim.time, 'interval': sim.sample_interval()})
            if sim.speed == rpm:
                held += dt
        else:
            raise AssertionError(f'{rpm} rpm never reached (speed {sim.speed})')
    return calls


@pytest.mark.parametrize('min_speed', [None, 0.0])
def test_reversal_through_standstill_and_creeping_survive(min_speed):
    """+1000 -> -1000 -> +15 -> 0 -> +1000 rpm at the default rate limit, 0.05 s calls."""
    limits = None if min_speed is None else {'min_speed_rpm': min_speed}
    sim = RealtimeSimulation(CFG, 1000.0, TORQUE, limits=limits)
    dead_band = sim.limits['min_speed_rpm']
    calls = drive(sim, [(-1000.0, 0.2), (15.0, 0.3), (0.0, 0.3), (1000.0, 0.1)])
    t = np.concatenate([c['out'].time for c in calls])
    # Time tiles: strictly increasing, no gap longer than the longest sample interval (the
    # time-sampled one), clock = sum of the durations, the clock within an interval of
    # the last sample.
    longest = max(c['interval'] for c in calls)
    assert np.all(np.diff(t) > 0) and np.max(np.diff(t)) <= longest * (1 + 1e-9)
    assert sim.clock == pytest.approx(0.05 * len(calls), rel=1e-12) and sim.lag_s == 0.0
    for c in calls:
        assert 0.0 <= c['clock'] - c['time'] < longest
    # DTE finite and bounded by what load and excitation allow (units of b).
    for c in calls:
        lam = c['out'].dte / c['b']
        assert np.all(np.isfinite(lam)) and np.all(np.abs(lam) < 10.0)
        assert np.all(np.isfinite(c['out'].force))
    # The speed follows the rate limit in simulated time (the dead band, when there is
    # one, is jumped: 2 min_speed_rpm more at the reversal).
    for c in calls:
        span = c['clock'] - max(c['before']['clock'], c['before']['time'])
        jump = 2 * dead_band if c['speed'] * c['before']['speed'] < 0 else 0.0
        assert abs(c['speed'] - c['before']['speed']) <= RATE * span * (1 + 1e-9) + jump
    # The flank follows the sign of the speed, and it switched both ways.
    flanks = [c['flank'] for c in calls]
    for c in calls:
        if c['speed'] != 0:
            assert c['flank'] == ('reverse' if c['speed'] < 0 else 'forward')
    assert 'reverse' in flanks and flanks[-1] == 'forward'
    # Slow speeds were integrated in time, and mesh sampling resumed afterwards.
    mesh = [c['before']['w'] >= sim.w_low for c in calls]
    assert not all(mesh) and mesh[-1] and sim.solver.on_grid
    # Continuity: the state left after a call is the last sample (sign-flipped when the
    # flank changed), and the mesh phase advanced by W tau, standing still at 0 rpm.
    for c in calls:
        out = c['out']
        if not out.time.size:
            continue
        sign = -1.0 if c['flank'] != c['before']['flank'] else 1.0
        assert c['y'][0] * c['b'] == pytest.approx(sign * out.dte[-1], rel=1e-12, abs=1e-18)
        assert c['y'][1] * c['b'] * c['omega_n'] == pytest.approx(sign * out.dte_rate[-1],
                                                                  rel=1e-9, abs=1e-12)
        turned = c['before']['w'] * (out.time[-1] - c['before']['time']) * (
            c['before']['omega_n'])
        assert abs(wrap(c['phase'] - c['before']['phase'] - turned)) < 1e-6
        if c['before']['speed'] == 0:
            assert c['phase'] == c['before']['phase']


def test_standstill_is_the_static_gear_pair_with_frozen_stiffness():
    """At 0 rpm the DTE settles where K(phi) (lambda - e - 1) = T bar at the frozen phase."""
    sim = RealtimeSimulation(CFG, 1000.0, TORQUE, limits={'min_speed_rpm': 0.0})
    sim.command(0.0, TORQUE)
    for _ in range(5):
        sim.advance(0.05)
    assert sim.speed == 0.0 and sim.omega_ratio() == 0.0
    phase = sim.solver.phase
    out = sim.advance(0.5)
    assert out.time.size > 0 and sim.solver.phase == phase
    model = sim.flank.model
    k = 1.0 + sum(c * math.cos(j * phase) for j, c in enumerate(model.stiffness_cos, 1)) + sum(
        s * math.sin(j * phase) for j, s in enumerate(model.stiffness_sin, 1))
    e = float(model.transmission_error(phase))
    static = e + 1.0 + model.load / k
    lam = out.dte[-20:] / sim.scales.half_backlash
    assert np.all(np.abs(lam - static) < 1e-7)
    assert np.all(out.contact == 1)
    # The samples keep a steady rate in time: the interval of the slowest mesh-sampled W.
    assert np.allclose(np.diff(out.time), sim.sample_interval(), rtol=1e-9)


def test_zero_rpm_commands_and_start_are_accepted():
    sim = RealtimeSimulation(CFG, 0.0, TORQUE)
    assert sim.flank_name() == 'forward'
    out = sim.advance(0.02)
    assert out.time.size and np.all(np.isfinite(out.dte))
    sim.command(0.0, 100.0)
    with pytest.raises(ConfigError, match='cmd speed: invalid value 5.0 rpm'):
        sim.command(5.0, 100.0)


def test_time_regime_kernel_equals_the_tabulated_mesh_steps():
    """step_free on the grid and step_direct reproduce step(); align returns to the grid."""
    model = physical_flank(CFG, 'forward').model
    w = 0.01
    ref = GearSolver(model, w, 16)
    free = GearSolver(model, w, 16)
    direct = GearSolver(model, w, 16)
    a = ref.step(n_samples=40)
    b = free.step_free(40, free.sample_interval, w)
    c = direct.step_direct(40)
    for got in (b, c):
        assert np.allclose(got.tau, a.tau, rtol=1e-13, atol=0)
        assert np.max(np.abs(got.dte - a.dte)) < 1e-11
        assert np.array_equal(got.contact, a.contact)
    assert not free.on_grid and direct.on_grid and direct.phase_index == ref.phase_index
    assert len(free.align(w)) == 0 and free.on_grid and free.phase_index == ref.phase_index
    assert np.max(np.abs(free.step(n_samples=16).dte - ref.step(n_samples=16).dte)) < 1e-11
    # Off the grid: align integrates to the next grid phase, one sample, time continuous.
    free.step_free(1, 0.37 * free.sample_interval, w)
    t0, phase0 = free.t, free.phase
    with pytest.raises(ConfigError, match='off the sample grid'):
        free.step(n_samples=1)
    s = free.align(w)
    assert len(s) == 1 and free.on_grid
    width = 2 * math.pi / 16
    assert s.tau[0] == pytest.approx(t0 + (math.ceil(phase0 / width) * width - phase0) / w)
    assert free.phase_index == math.ceil(phase0 / width) % 16


# -- schedules ------------------------------------------------------------------------
@pytest.fixture
def sim():
    s = RealtimeSimulation(CFG, 1000.0, TORQUE)
    s.advance(0.02)
    return s


def snapshot(s):
    return (s.solver.y.tolist(), s.solver.t, s.speed, s.torque, list(s.scheduled),
            s.scales.half_backlash, dict(s.changes))


def test_far_future_schedule_is_refused_and_changes_nothing(sim):
    before = snapshot(sim)
    for t_apply in (1e306, 2e9, float('inf'), float('nan')):
        with pytest.raises(ConfigError, match='cmd time: invalid value'):
            sim.schedule([(0.5, 2000.0, TORQUE), (t_apply, 2000.0, TORQUE)])
        assert snapshot(sim) == before
    out = sim.advance(0.05)
    assert out.time.size and sim.scheduled == []
    with pytest.raises(ConfigError, match='not a triple of numbers'):
        sim.schedule([(0.5, 2000.0)])


def test_huge_schedules_are_refused_fast_and_past_entries_applied_at_once(sim):
    past = [(0.001 * i / 100000, 1000.0 + (i % 7), TORQUE) for i in range(100000)]
    before = snapshot(sim)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match='at most 10000 waiting'):
        sim.schedule(past)
    assert time.perf_counter() - t0 < 0.1 and snapshot(sim) == before
    # 10,000 past entries are accepted; they all apply at the next boundary, the last wins.
    burst = [(0.01 * i / 10000, 1000.0 + (i % 7) * 100, TORQUE) for i in range(9999)]
    burst.append((0.0101, 3000.0, 400.0))
    t0 = time.perf_counter()
    sim.schedule(burst)
    out = sim.advance(0.01)
    assert time.perf_counter() - t0 < 0.1
    assert sim.scheduled == [] and sim.speed == 3000.0 and sim.torque == 400.0
    assert np.all(np.diff(out.time) > 0)


# -- physics limits ---------------------------------------------------------------------
@pytest.mark.parametrize('backlash', [1e-315, 5e-324, 1e-310, 1e-11])
def test_tiny_backlash_is_refused_with_the_range_from_the_physics(sim, backlash):
    before = snapshot(sim)
    with pytest.raises(ConfigError, match=rf'backlash: invalid value {backlash!r} m.*T bar = '
                       r'.*allowed: \[1\.342e-10, '):
        sim.set_parameter('backlash', backlash)
    assert snapshot(sim) == before
    out = sim.advance(0.01)
    assert sim.scales.half_backlash == before[5] and np.all(np.isfinite(out.force))


def test_backlash_at_the_limit_runs_and_a_larger_torque_is_then_refused(sim):
    # Smallest backlash with T bar <= 1e6 on both flanks: 2 delta_s / 1e6.
    k0 = min(physical_flank(CFG, f).scales.k0 for f in ('forward', 'reverse'))
    edge = 2 * TORQUE / (sim.scales.r_p * k0) / 1e6 * (1 + 1e-6)
    sim.set_parameter('backlash', edge)
    # Physically continuous: lambda in metres stays, so the new (far smaller) backlash
    # starts a large transient about the new equilibrium 1 + T bar = 1e6 b.
    out = sim.advance(0.02)
    lam = out.dte / sim.scales.half_backlash
    assert np.all(np.isfinite(lam)) and np.max(np.abs(lam)) < 1e7
    sim.reset()
    out = sim.advance(0.02)
    lam = out.dte / sim.scales.half_backlash
    assert sim.flank.model.load == pytest.approx(1e6, rel=1e-3)
    assert np.all(np.abs(lam / (1 + sim.flank.model.load) - 1) < 0.1)
    with pytest.raises(ConfigError, match='cmd torque: invalid value 600.0 N m'):
        sim.command(1000.0, 600.0)
    sim.command(-1000.0, TORQUE)
    for _ in range(10):
        out = sim.advance(0.05)
        assert np.all(np.isfinite(out.dte))
    assert sim.flank_name() == 'reverse'


def test_extreme_torques_are_refused_by_the_physics_and_edges_run():
    sim = RealtimeSimulation(CFG, 1000.0, TORQUE, limits={'max_torque_nm': 1e300})
    t_max = sim.torque_limit()
    assert 1e9 < t_max < 1e10
    before = snapshot(sim)
    for torque in (1e300, 2 * t_max):
        with pytest.raises(ConfigError, match=r'cmd torque: invalid value .*T bar <= 1e6'):
            sim.command(1000.0, torque)
        with pytest.raises(ConfigError, match='cmd torque'):
            sim.schedule([(0.1, 1000.0, torque)])
    assert snapshot(sim) == before
    for torque in (t_max, 1e-300, 0.0):
        sim.command(1000.0, torque)
        out = sim.advance(0.01)
        assert np.all(np.isfinite(out.dte)) and np.all(np.isfinite(out.force))
    with pytest.raises(ConfigError, match='pinion_torque: invalid value 1e\\+300 N m'):
        physical_flank(CFG, 'forward', pinion_torque=1e300)


def test_backlash_change_is_checked_against_scheduled_torques(sim):
    sim.schedule([(10.0, 1000.0, 5000.0)])
    edge = 2 * TORQUE / (sim.scales.r_p * sim.scales.k0) / 1e6 * 1.01
    with pytest.raises(ConfigError, match='backlash: invalid value'):
        sim.set_parameter('backlash', edge)
    assert 'backlash' not in sim.changes


@pytest.mark.parametrize('zeta', [0.0, 0.999999])
def test_damping_edges_stay_bounded_at_resonance(zeta):
    sim = RealtimeSimulation(CFG, physical_flank(CFG).scales.pinion_rpm(1.0), TORQUE)
    sim.set_parameter('damping_ratio', zeta)
    for _ in range(5):
        out = sim.advance(0.05)
        lam = out.dte / sim.scales.half_backlash
        assert np.all(np.isfinite(lam)) and np.all(np.abs(lam) < 10)
    with pytest.raises(ConfigError, match='damping_ratio: invalid value 1.0'):
        sim.set_parameter('damping_ratio', 1.0)


def test_stiffness_must_stay_positive_over_the_mesh_period():
    cfg = copy.deepcopy(CFG)
    k0 = cfg['flanks']['forward']['stiffness']['mean']
    cfg['flanks']['forward']['stiffness']['cos'] = [1.2 * k0]
    with pytest.raises(ConfigError, match=r'flanks.forward.stiffness: mean \+ harmonics '
                       r'reaches -.*allowed: a stiffness > 0'):
        physical_flank(cfg, 'forward')
    # The backside (opposite_flank) of the forward flank is the reverse data.
    cfg = copy.deepcopy(CFG)
    cfg['backside_stiffness'] = 'opposite_flank'
    cfg['flanks']['reverse']['stiffness']['sin'] = [1.2 * k0]
    with pytest.raises(ConfigError, match='flanks.reverse.stiffness'):
        physical_flank(cfg, 'forward')
    with pytest.raises(ConfigError):
        RealtimeSimulation(cfg, 1000.0, TORQUE)


def test_dimensionless_coefficients_are_bounded():
    cfg = load_config('literature_example')
    with pytest.raises(ConfigError, match='load: invalid value 10000000.0'):
        dimensionless_model(cfg, load=1e7)


# -- work per call -----------------------------------------------------------------------
def test_huge_duration_at_top_speed_is_bounded_and_time_still_tiles():
    sim = RealtimeSimulation(CFG, 60000.0, TORQUE)
    sim.advance(0.0)
    sim.warm_up()
    dt = sim.sample_interval()
    tracemalloc.start()
    t0 = time.perf_counter()
    out = sim.advance(1000.0)
    wall = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert wall < 5.0 and peak < 50e6
    assert 0 < out.time.size <= sim.max_samples
    assert sim.clock == sim.time == out.time[-1]
    assert sim.lag_s == pytest.approx(1000.0 - out.time[-1], rel=1e-12)
    nxt = sim.advance(0.001)
    assert nxt.time.size == sim.max_samples
    assert nxt.time[0] - out.time[-1] == pytest.approx(dt, rel=1e-6)
    assert np.allclose(np.diff(nxt.time), dt, rtol=1e-6)
    lag = sim.lag_s
    assert lag == pytest.approx(1000.001 - nxt.time[-1], rel=1e-12)
    assert sim.drop_lag() == lag and sim.lag_s == 0.0
    last = sim.advance(0.001)
    assert last.time.size == pytest.approx(0.001 / dt, abs=1)
    assert sim.clock == pytest.approx(nxt.time[-1] + 0.001, rel=1e-12)


def test_time_regime_work_is_bounded_too():
    sim = RealtimeSimulation(CFG, 0.0, TORQUE, max_steps=2 ** 16)
    sim.advance(0.0)
    t0 = time.perf_counter()
    out = sim.advance(100.0)
    assert time.perf_counter() - t0 < 2.0
    assert out.time.size >= 1 and sim.lag_s > 99.0
    assert sim.clock == out.time[-1]


def test_bad_durations_are_refused():
    sim = RealtimeSimulation(CFG, 1000.0, TORQUE)
    for bad in (float('nan'), -1.0, float('inf'), 1e300):
        with pytest.raises(ConfigError, match='duration: invalid value'):
            sim.advance(bad)
    assert sim.clock == 0.0


def test_integers_beyond_float_range_are_refused(sim):
    before = snapshot(sim)
    with pytest.raises(ConfigError, match='cmd speed: invalid value'):
        sim.command(10 ** 400, TORQUE)
    with pytest.raises(ConfigError, match='cmd time: invalid value'):
        sim.schedule([(10 ** 400, 1000.0, TORQUE)])
    with pytest.raises(ConfigError, match='duration: invalid value'):
        sim.advance(10 ** 400)
    assert snapshot(sim) == before
