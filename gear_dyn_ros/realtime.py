"""
A physical-units simulation that advances in wall-clock-sized pieces (ROS-free).

:class:`RealtimeSimulation` wraps :class:`~gear_dyn_ros.engine.GearSolver` with what a
real-time node needs: pinion speed and torque commands (speed rate-limited, reversal
switching to the reverse-flank data), backlash and damping changes at the next call, and
outputs in SI units stamped in simulated seconds.  The ROS node only converts messages to
these calls and back.

A reversal passes the dead band |speed| < min_speed_rpm in one jump (+min to -min): the
equation needs W > 0.  At the switch the loaded flank changes: the new drive side is the
old backside, so lambda bar and its rate change sign (and the rate is rescaled to the new
omega_n); the teeth then cross the backlash to the new drive side, as in a real reversal.
"""

from dataclasses import dataclass
import math

import numpy as np

from .engine import GearSolver
from .model import physical_flank
from .params import ConfigError, PHYSICAL


@dataclass
class Output:
    """
    One advance in SI units.

    ``time`` (s, simulated) of every sample, ``dte`` lambda (m), ``dte_rate`` its rate
    (m/s), ``contact`` (+1, 0, -1),
    ``force`` F_n (N); joint state at the last sample: pinion and gear angle (rad), speed
    (rad/s), torque (N m).
    """

    time: np.ndarray
    dte: np.ndarray
    dte_rate: np.ndarray
    contact: np.ndarray
    force: np.ndarray
    angle: tuple
    speed: tuple
    torque: tuple


class RealtimeSimulation:
    """
    Physical simulation of one gear pair, advanced by durations in simulated seconds.

    Parameters
    ----------
    cfg : validated ``model: physical`` configuration.
    speed_rpm, torque_nm : initial pinion speed (sign: flank) and torque.
    samples_per_mesh : samples per mesh period of the outputs.
    max_speed_rate : rpm per simulated second.
    limits : dict with min_speed_rpm, max_speed_rpm, max_torque_nm.
    """

    def __init__(self, cfg, speed_rpm, torque_nm, samples_per_mesh=32, max_speed_rate=5000.0,
                 limits=None):
        if cfg['model'] != 'physical':
            raise ConfigError("gear_pair: the node needs a 'model: physical' file (SI units)")
        self.cfg = cfg
        self.limits = {'min_speed_rpm': 10.0, 'max_speed_rpm': 60000.0,
                       'max_torque_nm': 5000.0}
        self.limits.update(limits or {})
        self.samples_per_mesh = samples_per_mesh
        self.max_speed_rate = max_speed_rate
        self.changes = {}
        self.check_command(speed_rpm, torque_nm)
        self.speed = float(speed_rpm)
        self.target_speed = self.speed
        self.torque = float(torque_nm)
        self.time = 0.0
        self.clock = 0.0
        self.pinion_angle = 0.0
        self.scheduled = []
        self._build(reset=True)

    # -- inputs -------------------------------------------------------------------------
    def check_command(self, speed_rpm, torque_nm):
        """Raise ConfigError unless (speed, torque) is an acceptable command."""
        lim = self.limits
        for name, v in (('speed', speed_rpm), ('torque', torque_nm)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f'cmd {name}: invalid value {v!r}; allowed: a finite number')
        if not lim['min_speed_rpm'] <= abs(speed_rpm) <= lim['max_speed_rpm']:
            raise ConfigError(f'cmd speed: invalid value {speed_rpm!r} rpm; allowed: '
                              f"{lim['min_speed_rpm']} <= |speed| <= {lim['max_speed_rpm']}")
        if speed_rpm < 0 and 'reverse' not in self.cfg['flanks']:
            raise ConfigError('cmd speed: negative speed needs reverse-flank data in the '
                              'gear-pair file')
        if not 0.0 <= torque_nm <= lim['max_torque_nm']:
            raise ConfigError(f'cmd torque: invalid value {torque_nm!r} N m; allowed: '
                              f"[0.0, {lim['max_torque_nm']}]")

    def command(self, speed_rpm, torque_nm):
        """Set the speed target (reached at max_speed_rate) and the torque (next advance)."""
        self.check_command(speed_rpm, torque_nm)
        self.target_speed = float(speed_rpm)
        if torque_nm != self.torque:
            self.torque = float(torque_nm)
            self._pending = True

    def set_parameter(self, name, value):
        """Validate and stage ``backlash`` or ``damping_ratio`` (applied at next advance)."""
        if name not in ('backlash', 'damping_ratio'):
            raise ConfigError(f'{name}: not a run-time model parameter')
        self.changes[name] = PHYSICAL[name].validate(value)
        self._pending = True

    # -- model --------------------------------------------------------------------------
    def apply_pending(self):
        """
        Apply staged torque/parameter changes now; returns whether the model changed.

        (:meth:`advance` does this itself; a caller that records the model uses this to
        know when to record it again.)
        """
        if not self._pending:
            return False
        self._build()
        return True

    def flank_name(self):
        """Return the loaded flank for the current speed sign."""
        return 'reverse' if self.speed < 0 else 'forward'

    def _build(self, reset=False):
        flank = physical_flank(self.cfg, self.flank_name(), pinion_torque=self.torque,
                               **self.changes)
        omega = flank.scales.omega_ratio(self.speed)
        if reset or not hasattr(self, 'solver'):
            self.solver = GearSolver(flank.model, omega, self.samples_per_mesh)
        else:
            old = self.scales
            lam, rate = self.solver.y
            if flank.name != self.flank.name:
                lam, rate = -lam, -rate
            lam *= old.half_backlash / flank.scales.half_backlash
            rate *= (old.half_backlash * old.omega_n
                     / (flank.scales.half_backlash * flank.scales.omega_n))
            tau = self.solver.t * old.omega_n / flank.scales.omega_n
            index = self.solver.phase_index
            self.solver.set_model(flank.model)
            self.solver.set_omega(omega)
            self.solver.reset(lam, rate, tau=tau, phase_index=index)
        self.flank = flank
        self.scales = flank.scales
        self._pending = False

    def warm_up(self):
        """Compile the kernels on a throwaway copy (no effect on the state)."""
        GearSolver(self.flank.model, self.solver.omega, self.samples_per_mesh).step(n_mesh=2)

    def reset(self):
        """
        Go back to static equilibrium at mesh phase 0 (the Poincare phase).

        Speed and torque stay; scheduled commands are dropped; time goes on.  Returns the
        simulated time of the reset (the state's time, the last sample's).
        """
        self._build(reset=True)
        self.scheduled = []
        return self.time

    def _ramp(self, duration):
        """Move the speed towards the target at max_speed_rate; True if it changed."""
        if self.speed == self.target_speed:
            return False
        step = self.max_speed_rate * duration
        lo = self.limits['min_speed_rpm']
        if self.target_speed * self.speed < 0:
            remaining = abs(self.speed) - lo
            if step <= remaining:
                self.speed -= math.copysign(step, self.speed)
            else:
                self.speed = math.copysign(lo, self.target_speed)
            return True
        delta = self.target_speed - self.speed
        self.speed = self.target_speed if abs(delta) <= step else self.speed + math.copysign(
            step, delta)
        return True

    # -- stepping -----------------------------------------------------------------------
    def schedule(self, items):
        """
        Queue exact speed/torque changes: ``items`` is a list of (t_apply, rpm, torque).

        Each applies at the first mesh-period boundary (the Poincare phase) at or after
        t_apply - half a mesh period, as a jump (no rate limit), so a stepped sweep changes
        W exactly between whole mesh periods.  Everything is checked before anything is
        queued; times must not decrease.
        """
        last = self.scheduled[-1][0] if self.scheduled else -math.inf
        for t_apply, rpm, torque in items:
            if not (math.isfinite(t_apply) and t_apply >= last):
                raise ConfigError(f'cmd time: invalid value {t_apply!r}; allowed: finite, not '
                                  'decreasing')
            self.check_command(rpm, torque)
            last = t_apply
        self.scheduled.extend((float(t), float(r), float(q)) for t, r, q in items)

    def _apply(self, rpm, torque):
        """Jump to a scheduled speed and torque (flank switch rules as for a reversal)."""
        self.speed = self.target_speed = rpm
        self.torque = torque
        self._build()

    def sample_interval(self):
        """Return the simulated seconds between two samples at the current speed."""
        return self.solver.sample_interval / self.scales.omega_n

    def _step(self, n):
        """Integrate n samples at the current W; returns their SI arrays and times."""
        sc = self.scales
        tau0 = self.solver.t
        samples = self.solver.step(n_samples=n)
        t = self.time + (samples.tau - tau0) / sc.omega_n
        omega_p = self.speed * math.pi / 30.0
        if n:
            self.pinion_angle += omega_p * (t[-1] - self.time)
            self.time = float(t[-1])
        b = sc.half_backlash
        return (t, samples.dte * b, samples.dte_rate * b * sc.omega_n, samples.contact,
                samples.force * sc.k0 * b)

    def advance(self, duration):
        """
        Advance the clock by ``duration`` simulated seconds; returns the samples in it.

        Speed ramps, torque and parameter changes take effect at the start of the call,
        scheduled commands at their mesh-period boundary.  Samples up to the clock are
        returned; the clock runs ahead of the last sample by less than one interval.
        """
        flank_before = self.flank_name()
        changed = self._ramp(duration)
        if self._pending or self.flank_name() != flank_before:
            self._build()
        elif changed:
            self.solver.set_omega(self.scales.omega_ratio(self.speed))
        self.clock = max(self.clock, self.time) + duration
        parts = []
        while True:
            dt = self.sample_interval()
            if self.scheduled:
                t_apply, rpm, torque = self.scheduled[0]
                spm = self.samples_per_mesh
                n = (spm - self.solver.phase_index) % spm
                period = spm * dt
                if self.time + n * dt < t_apply - 0.5 * period:
                    n += spm * math.ceil((t_apply - 0.5 * period - self.time - n * dt) / period)
                if self.time + n * dt <= self.clock + 1e-9 * dt:
                    parts.append(self._step(n))
                    self.scheduled.pop(0)
                    self._apply(rpm, torque)
                    continue
            n = max(0, int(math.floor((self.clock - self.time) / dt + 1e-9)))
            parts.append(self._step(n))
            break
        return self._output(parts)

    def _output(self, parts):
        t, dte, rate, contact, force = (np.concatenate(c) for c in zip(*parts))
        sc = self.scales
        b = sc.half_backlash
        sign = -1.0 if self.speed < 0 else 1.0
        model = self.flank.model
        lam, lam_rate = self.solver.y
        phase = self.solver.phase
        te = float(model.transmission_error(phase))
        dphase = 1e-6
        te_rate = float(model.transmission_error(phase + dphase) - te) / dphase * (
            self.solver.omega)
        omega_p = self.speed * math.pi / 30.0
        rel = sign * (lam - te) * b / sc.a
        rel_rate = sign * (lam_rate - te_rate) * b * sc.omega_n / sc.a
        gear_angle = (sc.pitch_p * self.pinion_angle - rel) / sc.pitch_g
        gear_speed = (sc.pitch_p * omega_p - rel_rate) / sc.pitch_g
        mesh_torque = -sign * sc.r_g * (force[-1] if force.size else 0.0)
        return Output(t, dte, rate, contact, force, (self.pinion_angle, gear_angle),
                      (omega_p, gear_speed), (sign * self.torque, mesh_torque))

    def omega_ratio(self):
        """Return the current frequency ratio W."""
        return self.solver.omega

    def describe(self):
        """Plain-data description of the model in use (for bags and diagnostics)."""
        return {'config': self.cfg, 'flank': self.flank.name,
                'model': self.flank.model.as_dict(), 'scales': self.scales.as_dict(),
                'changes': dict(self.changes), 'pinion_speed_rpm': self.speed,
                'pinion_torque_nm': self.torque, 'samples_per_mesh': self.samples_per_mesh}
