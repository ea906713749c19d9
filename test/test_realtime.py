"""The ROS-free real-time layer under sim_node: commands, ramps, reversal, parameters."""

import math

import numpy as np
import pytest

from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.params import MAX_SAMPLES_PER_MESH
from gear_dyn_ros.core.settings import IntegratorSettings, SamplingSettings
from gear_dyn_ros.realtime.simulation import RealtimeSimulation


@pytest.fixture
def sim():
    return RealtimeSimulation(load_config('nasa_12_36'), 1000.0, 537.12, 32, 5000.0)


def test_advance_in_pieces_tiles_time_and_keeps_the_joint_state_consistent(sim):
    times = np.concatenate([sim.advance(d).time for d in (0.013, 0.0021, 0.05, 0.0004)])
    dt = 60.0 / (12 * 1000.0 * 32)
    assert np.allclose(np.diff(times), dt, rtol=1e-9)
    assert times[0] == pytest.approx(dt)
    out = sim.advance(0.01)
    assert out.speed[0] == pytest.approx(1000.0 * math.pi / 30)
    # Gear follows at the ratio 12/36 up to the elastic deflection rate (the mesh
    # stiffness variation makes it fluctuate by ~1 % here).
    assert out.speed[1] == pytest.approx(out.speed[0] / 3, rel=2e-2)
    assert out.angle[0] == pytest.approx(out.speed[0] * out.time[-1])
    assert out.torque[0] == 537.12


def test_speed_is_rate_limited_in_simulated_time(sim):
    sim.command(2000.0, 537.12)
    sim.advance(0.1)
    assert sim.speed == pytest.approx(1500.0)
    sim.advance(0.1)
    assert sim.speed == 2000.0


def test_reversal_jumps_the_dead_band_and_switches_flank(sim):
    sim.command(-1000.0, 537.12)
    lam_before = sim.solver.y[0]
    sim.advance(0.19)
    assert sim.speed == pytest.approx(50.0)
    assert sim.flank_name() == 'forward'
    sim.advance(0.01)
    assert sim.speed == -10.0 and sim.flank_name() == 'reverse'
    # The old drive side is the new backside: lambda bar changed sign at the switch.
    assert sim.solver.y[0] < -0.5 and lam_before > 1.0
    out = sim.advance(0.5)
    assert np.all(np.diff(out.time) > 0)
    assert out.speed[0] < 0 and out.torque[0] < 0


@pytest.mark.parametrize('speed, torque, fragment', [
    (5.0, 100.0, 'cmd speed: invalid value 5.0 rpm'),
    (1e7, 100.0, 'cmd speed: invalid value 10000000.0'),
    (1000.0, -1.0, 'cmd torque: invalid value -1.0'),
    (float('nan'), 1.0, 'cmd speed: invalid value nan'),
])
def test_bad_commands_change_nothing(sim, speed, torque, fragment):
    with pytest.raises(ConfigError, match=fragment):
        sim.command(speed, torque)
    assert sim.target_speed == 1000.0 and sim.torque == 537.12


def test_backlash_and_damping_apply_at_the_next_advance(sim):
    sim.advance(0.01)
    b0 = sim.scales.half_backlash
    sim.set_parameter('backlash', 1e-3)
    assert sim.scales.half_backlash == b0
    lam_m = sim.solver.y[0] * b0
    sim.advance(0.0)
    assert sim.scales.half_backlash == 5e-4
    # The physical state is continuous: lambda in metres is the same.
    assert sim.solver.y[0] * 5e-4 == pytest.approx(lam_m)
    with pytest.raises(ConfigError, match='damping_ratio: invalid value 1.5'):
        sim.set_parameter('damping_ratio', 1.5)
    with pytest.raises(ConfigError, match='not a run-time model parameter'):
        sim.set_parameter('spiral_angle', 30.0)


def test_dimensionless_files_are_refused():
    with pytest.raises(ConfigError, match="needs a 'model: physical' file"):
        RealtimeSimulation(load_config('literature_example'), 1000.0, 1.0)


def test_scheduled_commands_switch_exactly_at_mesh_period_boundaries(sim):
    from gear_dyn_ros.engine import GearSolver
    sim.reset()
    t0 = sim.time
    f1, f2 = 12 * 1000.0 / 60, 12 * 3000.0 / 60
    t_switch = t0 + 50 / f1
    sim.schedule([(t_switch, 3000.0, 537.12), (t_switch + 80 / f2, 1000.0, 537.12)])
    times = np.concatenate([sim.advance(0.0137).time for _ in range(40)])
    dt = np.diff(times)
    assert np.allclose(dt[:50 * 32 - 1], 1 / (32 * f1), rtol=1e-9)
    assert np.allclose(dt[50 * 32:50 * 32 + 80 * 32 - 1], 1 / (32 * f2), rtol=1e-9)
    assert sim.speed == 1000.0 and not sim.scheduled
    # Same steps offline: 50 periods at W1, 80 at W2, then W1 again.
    flank = sim.flank
    w1, w2 = (flank.scales.omega_ratio(r) for r in (1000.0, 3000.0))
    ref = GearSolver(flank.model, w1, 32)
    a = ref.step(n_mesh=50).dte
    ref.set_omega(w2)
    b = ref.step(n_mesh=80).dte
    ref.set_omega(w1)
    c = ref.step(n_mesh=10).dte
    expected = np.concatenate([a, b, c]) * flank.scales.half_backlash
    sim2 = RealtimeSimulation(sim.cfg, 1000.0, 537.12, 32)
    sim2.schedule([(50 / f1, 3000.0, 537.12), (50 / f1 + 80 / f2, 1000.0, 537.12)])
    got = np.concatenate([sim2.advance(0.011).dte for _ in range(60)])
    assert np.allclose(got[:expected.size], expected, rtol=1e-12, atol=0)


def test_bad_schedules_are_refused_whole(sim):
    with pytest.raises(ConfigError, match='cmd time: invalid value'):
        sim.schedule([(0.2, 2000.0, 537.12), (0.1, 3000.0, 537.12)])
    with pytest.raises(ConfigError, match='cmd speed: invalid value 1.0'):
        sim.schedule([(0.2, 2000.0, 537.12), (0.3, 1.0, 537.12)])
    assert sim.scheduled == []


@pytest.mark.parametrize('spm', [1, MAX_SAMPLES_PER_MESH])
@pytest.mark.parametrize('rpm', [60000.0, 1000.0, 0.0])
def test_every_samples_per_mesh_of_the_table_runs_from_standstill_to_top_speed(spm, rpm):
    """The table's whole range [1, 4096] at the node's top speed: it runs, owing what it must."""
    sim = RealtimeSimulation(load_config('nasa_12_36'), rpm, 537.12,
                             SamplingSettings(samples_per_mesh=spm))
    assert sim.samples_per_mesh == spm
    times = np.concatenate([sim.advance(0.01).time for _ in range(3)])
    if times.size > 1:
        assert np.all(np.diff(times) > 0)
        assert np.allclose(np.diff(times), sim.sample_interval(), rtol=1e-6)
    needed = 0.03 / sim.sample_interval()
    if needed > 3 * sim.max_samples:  # 4096 samples per mesh period at 60000 rpm
        assert times.size == 3 * sim.max_samples and sim.lag_s > 0.0
        assert sim.clock == sim.time
    else:
        assert sim.lag_s == 0.0 and abs(times.size - needed) <= 1
        assert sim.clock == pytest.approx(0.03, rel=1e-12)


@pytest.mark.parametrize('bad', [0, MAX_SAMPLES_PER_MESH + 1, 32.5, True])
def test_samples_per_mesh_outside_the_table_is_refused_with_its_range(bad):
    with pytest.raises(ConfigError, match=rf'samples_per_mesh: invalid value {bad!r}; '
                       r'allowed: an integer in \[1, 4096\]'):
        RealtimeSimulation(load_config('nasa_12_36'), 1000.0, 537.12, bad)


def test_integrator_settings_reach_the_solver_and_only_rk4_is_taken():
    integ = IntegratorSettings(steps_per_natural_period=4096, min_steps_per_mesh=256)
    fine = RealtimeSimulation(load_config('nasa_12_36'), 1000.0, 537.12, 32, integrator=integ)
    default = RealtimeSimulation(load_config('nasa_12_36'), 1000.0, 537.12, 32)
    assert fine.w_low > default.w_low
    # Finer RK4 steps: the same samples, not the same bits.
    a, b = fine.advance(0.02).dte, default.advance(0.02).dte
    assert np.allclose(a, b, rtol=1e-6) and not np.array_equal(a, b)
    with pytest.raises(ConfigError, match="method: invalid value 'dopri5'; allowed: 'rk4'"):
        RealtimeSimulation(load_config('nasa_12_36'), 1000.0, 537.12,
                           integrator=IntegratorSettings(method='dopri5'))


def test_the_poincare_section_is_every_mesh_period_at_phase_index_zero(sim):
    """
    Output.section: the samples on the Poincare section (grid index 0), with their W.

    From the start at mesh phase 0 with constant speed, sample k (counted from 1) is at
    phase index k mod 32: the section is k = 32, 64, ...  Offline, the engine's record gives
    the same Poincare points.  Across a speed change the section stays on mesh-period
    boundaries and carries the W each crossing was computed at; below W_low (time-sampled)
    there is none.
    """
    from gear_dyn_ros.core.model import physical_flank
    from gear_dyn_ros.engine import GearSolver
    outs = [sim.advance(d) for d in (0.013, 0.0021, 0.05, 0.0004, 0.03)]
    t = np.concatenate([o.time for o in outs])
    dt = 60.0 / (12 * 1000.0 * 32)
    k = np.round(t / dt).astype(int)
    section = np.concatenate([o.time[o.section] for o in outs])
    assert np.array_equal(np.round(section / dt).astype(int), k[k % 32 == 0])
    flank = physical_flank(load_config('nasa_12_36'), 'forward')
    omega = flank.scales.omega_ratio(1000.0)
    assert all(np.all(o.section_omega == omega) for o in outs)
    dte = np.concatenate([o.dte[o.section] for o in outs])
    offline = GearSolver(flank.model, omega, 32).step(n_samples=int(k.max()))
    b = flank.scales.half_backlash
    assert np.allclose(dte, offline.dte[31::32][:dte.size] * b, rtol=1e-12, atol=0)
    # A command in the middle of an advance (a schedule): crossings on both sides.
    sim.schedule([(sim.time + 0.02, 1200.0, 537.12)])
    out = sim.advance(0.05)
    w = sorted(set(out.section_omega.tolist()))
    assert w == pytest.approx(sorted([omega, flank.scales.omega_ratio(1200.0)]))
    assert np.all(np.diff(out.section) >= 32)
    # Time-sampled (below W_low): no section.
    slow = RealtimeSimulation(load_config('nasa_12_36'), 20.0, 537.12, 32, 5000.0)
    assert not slow.mesh_sampled()
    assert slow.advance(0.1).section.size == 0
