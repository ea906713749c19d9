"""
A physical-units simulation that advances in wall-clock-sized pieces (ROS-free).

:class:`RealtimeSimulation` wraps :class:`~gear_dyn_ros.engine.GearSolver` with what a
real-time node needs: pinion speed and torque commands (speed rate-limited, reversal
switching to the reverse-flank data), backlash and damping changes at the next call, and
outputs in SI units stamped in simulated seconds.  The ROS node only converts messages to
these calls and back.

Speed regimes.  From W_low = :func:`~gear_dyn_ros.engine.solver.lowest_mesh_omega` with at
most :data:`TABLE_STEPS` RK4 steps per mesh period on, the solver steps whole sample
intervals of the mesh period and the outputs are *mesh-sampled*: ``samples_per_mesh``
samples per mesh period, on the phase grid of the Poincare phase.  (A mesh period's table
costs about as much as two mesh periods of direct steps, so while the speed ramps and a
call covers less than two mesh periods, the same RK4 steps are taken without a table.)
Below W_low, down to standstill, the solver integrates in *time*
(:meth:`~gear_dyn_ros.engine.GearSolver.step_free`): the same RK4 step per natural
period, the mesh phase advancing by the actual speed (standing still at 0 rpm, where the
stiffness is frozen at the current phase), and the outputs are *time-sampled* at the
sample interval of W_low (mesh period at W_low / ``samples_per_mesh``: W_low = 0.00208,
44 rpm and 3.5 ms for the NASA 12/36 pair at 32 samples), so the streams keep a steady
rate as the mesh-sampled rate falls towards zero.  Integrating in time costs 1024 RK4
steps per natural period whatever the speed (0.3-0.8 s of one core per simulated second
for that pair; at 0 rpm a third of it), against 64 tabulated steps when mesh-sampled.
Speeding up past W_low, the solver first integrates in time to the next grid phase (one
sample, shorter than an interval) and goes on mesh-sampled; the state, the mesh phase and
time are continuous across both switches.

Reversal.  The speed ramps at ``max_speed_rate``.  With ``min_speed_rpm`` = 0 it passes
through 0 rpm continuously; with ``min_speed_rpm`` > 0 (the default 10 rpm, as before) a
reversal jumps the dead band |speed| < min_speed_rpm in one step (+min to -min).  The
loaded flank follows the sign of the last non-zero speed (at 0 rpm it stays).  When it
changes, the new drive side is the old backside: lambda bar and its rate change sign (and
are rescaled to the new flank's scales) while the mesh phase and time stay; the teeth then
cross the backlash to the new drive side, as in a real reversal.  0 rpm can always be
commanded; other commands need min_speed_rpm <= |speed| <= max_speed_rpm.

Work per call.  :meth:`RealtimeSimulation.advance` produces at most ``max_samples``
samples (default :data:`MAX_SAMPLES`: measured 7.3 MB at the peak for 100,000 samples,
plus at most 37 MB while a table of :data:`TABLE_STEPS` steps is built, below the 50 MB a
tick may take) and integrates at most ``max_steps`` RK4 steps (default :data:`MAX_STEPS`:
0.03-0.4 s on one core, tabulated or direct).  What it could not compute is owed: the clock
stops at the last sample and :attr:`RealtimeSimulation.lag_s` says how much simulated time
is owed; later calls pay it back first (:meth:`RealtimeSimulation.drop_lag` forgives it).

Schedules (:meth:`RealtimeSimulation.schedule`).  At most
:data:`~gear_dyn_ros.realtime.schedule.MAX_SCHEDULED` entries wait at a time, each at most
:data:`~gear_dyn_ros.realtime.schedule.HORIZON_S` ahead.  An entry applies at the first mesh-period
boundary at or after t_apply - half a mesh period (time-sampled: the first sample at or
after t_apply - half a sample interval); entries whose time has passed apply at once, at
the next such point.  Several entries due at the same point collapse into the last one (the
earlier ones would hold for no time at all), so a burst of past entries costs one model
change.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from .schedule import check_schedule, HORIZON_S
from ..core.errors import ConfigError
from ..core.model import max_torque, physical_flank
from ..core.params import NODE, PHYSICAL
from ..core.settings import IntegratorSettings, SamplingSettings
from ..engine import GearSolver
from ..engine.solver import lowest_mesh_omega, MAX_STEPS_PER_MESH, steps_per_mesh

#: RK4 steps per mesh period above which a slow mesh is integrated in time (a table of that
#: many steps takes 64 bytes per step while it is built: 34 MB).
TABLE_STEPS = 2 ** 19
#: Default largest number of samples one :meth:`RealtimeSimulation.advance` returns.
MAX_SAMPLES = 100_000
#: Default largest number of RK4 steps (tabulated or direct) one advance integrates.
MAX_STEPS = 2 ** 20
#: The command limits, rows of the node's parameter table.
LIMITS = ('min_speed_rpm', 'max_speed_rpm', 'max_torque_nm')
#: Shortest sample interval (s): sample stamps are integer nanoseconds, and a float64
#: clock keeps 1 ns resolution for 2^53 ns (104 days).
FASTEST_SAMPLE_S = 1e-9


@dataclass
class Output:
    """
    One advance in SI units.

    ``time`` (s, simulated) of every sample, ``dte`` lambda (m), ``dte_rate`` its rate
    (m/s), ``contact`` (+1, 0, -1),
    ``force`` F_n (N); joint state at the last sample: pinion and gear angle (rad), speed
    (rad/s), torque (N m).  ``section``: indices of the samples on the Poincare section (mesh
    phase index 0 of the sample grid, the Poincare phase; mesh-sampled regime only: below
    W_low the samples are not on the grid), ``section_omega`` the frequency ratio W each of
    them was computed at.
    """

    time: np.ndarray
    dte: np.ndarray
    dte_rate: np.ndarray
    contact: np.ndarray
    force: np.ndarray
    angle: tuple
    speed: tuple
    torque: tuple
    section: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    section_omega: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _finite(v):
    """Whether the number ``v`` is a finite float (an int beyond float range is not)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _short(v):
    """Return repr(v), shortened to 40 characters."""
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + '...'


def _count(name, value, low):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ConfigError(f'{name}: invalid value {value!r}; allowed: an integer >= {low}')
    return int(value)


class RealtimeSimulation:
    """
    Physical simulation of one gear pair, advanced by durations in simulated seconds.

    Parameters
    ----------
    cfg : validated ``model: physical`` configuration.
    speed_rpm, torque_nm : initial pinion speed (sign: flank) and torque.
    sampling : :class:`~gear_dyn_ros.core.settings.SamplingSettings` (samples per mesh
        period of the outputs in the mesh-sampled regime, Poincare phase of the grid), or
        just the number of samples per mesh period.
    max_speed_rate : rpm per simulated second.
    limits : dict with min_speed_rpm, max_speed_rpm, max_torque_nm (see the module doc for
        min_speed_rpm).
    max_samples, max_steps : work budget of one :meth:`advance` (module doc).
    integrator : :class:`~gear_dyn_ros.core.settings.IntegratorSettings` (RK4 only: the
        time-sampled regime and the tables step RK4); default the table's defaults.

    The limits and the rate are checked against the node's parameter table
    (:data:`~gear_dyn_ros.core.params.NODE`), the settings by their own classes.

    Attributes
    ----------
    time : simulated time of the state (the last sample), s.
    clock : simulated time reached by the calls so far, s (>= time by less than a sample
        interval, unless work is owed).
    lag_s : simulated time owed because of the work budget, s (0 when keeping up).
    """

    def __init__(self, cfg, speed_rpm, torque_nm, sampling=32, max_speed_rate=5000.0,
                 limits=None, max_samples=MAX_SAMPLES, max_steps=MAX_STEPS, integrator=None):
        if cfg['model'] != 'physical':
            raise ConfigError("gear_pair: the node needs a 'model: physical' file (SI units)")
        self.cfg = cfg
        if not isinstance(sampling, SamplingSettings):
            sampling = SamplingSettings(samples_per_mesh=sampling)
        integrator = IntegratorSettings() if integrator is None else integrator
        if not isinstance(integrator, IntegratorSettings) or integrator.method != 'rk4':
            method = getattr(integrator, 'method', integrator)
            raise ConfigError(f"method: invalid value {method!r}; allowed: 'rk4' (the "
                              'real-time road steps RK4)')
        self.sampling, self.integrator = sampling, integrator
        samples_per_mesh = sampling.samples_per_mesh
        self.limits = {key: NODE[key].default for key in LIMITS}
        self.limits.update(limits or {})
        unknown = sorted(set(self.limits) - set(LIMITS))
        if unknown:
            raise ConfigError(f'{unknown[0]}: not a limit; allowed: ' + ', '.join(LIMITS))
        self.limits = {key: NODE[key].validate(v) for key, v in self.limits.items()}
        if self.limits['min_speed_rpm'] > self.limits['max_speed_rpm']:
            raise ConfigError(f"min_speed_rpm: invalid value {self.limits['min_speed_rpm']!r}; "
                              f"allowed: <= max_speed_rpm ({self.limits['max_speed_rpm']!r})")
        max_speed_rate = NODE['max_speed_rate'].validate(max_speed_rate)
        self.max_samples = _count('max_samples', max_samples, 1)
        self.max_steps = _count('max_steps', max_steps, 1)
        fastest = 60.0 / (cfg['pinion']['teeth'] * samples_per_mesh * FASTEST_SAMPLE_S)
        if self.limits['max_speed_rpm'] > fastest:
            raise ConfigError(f"max_speed_rpm: invalid value {self.limits['max_speed_rpm']!r}; "
                              f'allowed: <= {fastest:.6g} rpm (a sample interval of at least '
                              f'{FASTEST_SAMPLE_S:g} s at {samples_per_mesh} samples per mesh '
                              'period)')
        self.samples_per_mesh = samples_per_mesh
        self.max_speed_rate = max_speed_rate
        self.w_low = lowest_mesh_omega(samples_per_mesh, integrator.steps_per_natural_period,
                                       integrator.min_steps_per_mesh,
                                       limit=min(TABLE_STEPS, MAX_STEPS_PER_MESH))
        self.changes = {}
        self._limits_for(self.changes)
        self.check_command(speed_rpm, torque_nm)
        self.speed = float(speed_rpm)
        self.direction = -1 if self.speed < 0 else 1
        self.target_speed = self.speed
        self.torque = float(torque_nm)
        self.time = 0.0
        self.clock = 0.0
        self.lag_s = 0.0
        self.pinion_angle = 0.0
        self._queue = np.empty((0, 3))
        self._head = 0
        self._build(reset=True)

    # -- limits from the physics --------------------------------------------------------
    def _limits_for(self, changes, torque=0.0):
        """
        Validate ``changes`` (at ``torque``) on every flank and cache what they allow.

        Raises ConfigError (from :func:`~gear_dyn_ros.core.model.physical_flank`) and then
        changes nothing.  Sets the largest torque the physics allows and the flanks' w_n.
        """
        scales = {name: physical_flank(self.cfg, name, pinion_torque=torque, **changes).scales
                  for name in self.cfg['flanks']}
        self._omega_n = {name: sc.omega_n for name, sc in scales.items()}
        self._torque_max = min(max_torque(sc) for sc in scales.values())

    def torque_limit(self):
        """Largest torque (N m) a command may ask for: the limit and the physics (T bar)."""
        return min(self.limits['max_torque_nm'], self._torque_max)

    # -- inputs -------------------------------------------------------------------------
    def check_command(self, speed_rpm, torque_nm):
        """Raise ConfigError unless (speed, torque) is an acceptable command."""
        lim = self.limits
        for name, v in (('speed', speed_rpm), ('torque', torque_nm)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v):
                raise ConfigError(f'cmd {name}: invalid value {_short(v)}; allowed: a finite '
                                  'number')
        if speed_rpm != 0 and not lim['min_speed_rpm'] <= abs(speed_rpm) <= lim['max_speed_rpm']:
            raise ConfigError(f'cmd speed: invalid value {speed_rpm!r} rpm; allowed: 0.0 or '
                              f"{lim['min_speed_rpm']} <= |speed| <= {lim['max_speed_rpm']}")
        if speed_rpm < 0 and 'reverse' not in self.cfg['flanks']:
            raise ConfigError('cmd speed: negative speed needs reverse-flank data in the '
                              'gear-pair file')
        t_max = self.torque_limit()
        if not 0.0 <= torque_nm <= t_max:
            why = '' if t_max == lim['max_torque_nm'] else (
                ' (T bar <= 1e6 at this backlash, see gear_dyn_ros.core.model)')
            raise ConfigError(f'cmd torque: invalid value {torque_nm!r} N m; allowed: '
                              f'[0.0, {t_max!r}]{why}')

    def command(self, speed_rpm, torque_nm):
        """Set the speed target (reached at max_speed_rate) and the torque (next advance)."""
        self.check_command(speed_rpm, torque_nm)
        self.target_speed = float(speed_rpm)
        if torque_nm != self.torque:
            self.torque = float(torque_nm)
            self._pending = True

    def check_parameter(self, name, value):
        """
        Validate ``backlash`` or ``damping_ratio`` without staging it; returns the value.

        The physics is checked on every flank at the largest torque in use (the current
        one and every scheduled one), so that an accepted value stays valid for the run.
        """
        if name not in ('backlash', 'damping_ratio'):
            raise ConfigError(f'{name}: not a run-time model parameter')
        value = PHYSICAL[name].validate(value)
        waiting = self._queue[self._head:, 2]
        torque = max(self.torque, float(waiting.max()) if waiting.size else 0.0)
        trial = dict(self.changes, **{name: value})
        saved = self._omega_n, self._torque_max
        try:
            self._limits_for(trial, torque)
        finally:
            self._omega_n, self._torque_max = saved
        return value

    def set_parameter(self, name, value):
        """Validate and stage ``backlash`` or ``damping_ratio`` (applied at next advance)."""
        value = self.check_parameter(name, value)
        self.changes[name] = value
        self._limits_for(self.changes)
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
        """Return the loaded flank: that of the sign of the last non-zero speed."""
        return 'reverse' if self.direction < 0 else 'forward'

    def omega_ratio(self):
        """Return the current frequency ratio W (0 at standstill)."""
        return self.scales.omega_ratio(self.speed)

    def mesh_sampled(self):
        """Whether the current speed is in the mesh-sampled regime (W >= w_low)."""
        return self.omega_ratio() >= self.w_low

    def _build(self, reset=False):
        flank = physical_flank(self.cfg, self.flank_name(), pinion_torque=self.torque,
                               **self.changes)
        omega = flank.scales.omega_ratio(self.speed)
        mesh_omega = omega if omega >= self.w_low else None
        if reset or not hasattr(self, 'solver'):
            self.solver = self._new_solver(flank.model, mesh_omega or self.w_low)
        else:
            old = self.scales
            lam, rate = self.solver.y
            if flank.name != self.flank.name:
                lam, rate = -lam, -rate
            lam *= old.half_backlash / flank.scales.half_backlash
            rate *= (old.half_backlash * old.omega_n
                     / (flank.scales.half_backlash * flank.scales.omega_n))
            tau = self.solver.t * old.omega_n / flank.scales.omega_n
            where = ({'phase_index': self.solver.phase_index} if self.solver.on_grid else
                     {'phase': self.solver.phase})
            self.solver.set_model(flank.model)
            if mesh_omega is not None:
                self.solver.set_omega(mesh_omega)
            self.solver.reset(lam, rate, tau=tau, **where)
        self.flank = flank
        self.scales = flank.scales
        self._pending = False

    def _new_solver(self, model, omega):
        """Return a GearSolver with this simulation's integrator and sampling settings."""
        options = self.integrator.as_dict()
        method = options.pop('method')
        return GearSolver(model, omega, self.samples_per_mesh, method,
                          poincare_phase=self.sampling.poincare_phase, **options)

    def warm_up(self):
        """Compile the kernels on a throwaway copy (no effect on the state)."""
        g = self._new_solver(self.flank.model, self.solver.omega)
        g.step(n_mesh=2)
        g.step_free(1, 0.5, 0.0)
        g.align(self.solver.omega)

    def reset(self):
        """
        Go back to static equilibrium at mesh phase 0 (the Poincare phase).

        Speed and torque stay; scheduled commands are dropped; time goes on.  Returns the
        simulated time of the reset (the state's time, the last sample's).
        """
        self._build(reset=True)
        self._queue = np.empty((0, 3))
        self._head = 0
        return self.time

    def drop_lag(self):
        """Forgive the simulated time owed (:attr:`lag_s`); returns how much it was."""
        lag, self.lag_s = self.lag_s, 0.0
        return lag

    def _ramp(self, duration):
        """Move the speed towards the target at max_speed_rate; True if it changed."""
        if self.speed == self.target_speed:
            return False
        step = self.max_speed_rate * duration
        lo = self.limits['min_speed_rpm']
        if self.target_speed * self.speed < 0 and lo > 0:
            remaining = abs(self.speed) - lo
            if step <= remaining:
                self.speed -= math.copysign(step, self.speed)
            else:
                self.speed = math.copysign(lo, self.target_speed)
        else:
            delta = self.target_speed - self.speed
            self.speed = self.target_speed if abs(delta) <= step else (
                self.speed + math.copysign(step, delta))
        if self.speed != 0:
            self.direction = -1 if self.speed < 0 else 1
        return True

    # -- stepping -----------------------------------------------------------------------
    def schedule(self, items):
        """
        Queue exact speed/torque changes: ``items`` is a list of (t_apply, rpm, torque).

        Each applies at the first mesh-period boundary (the Poincare phase) at or after
        t_apply - half a mesh period, as a jump (no rate limit), so a stepped sweep changes
        W exactly between whole mesh periods (time-sampled regime and past entries: module
        doc).  Everything is checked before anything is queued (sizes, times and their
        horizon: :func:`gear_dyn_ros.realtime.schedule.check_schedule`; every speed and torque as
        a command); times must not decrease.
        """
        waiting = self._queue[self._head:]
        last = waiting[-1, 0] if waiting.size else -math.inf
        table = check_schedule(items, max(self.clock, self.time) + self.lag_s, last,
                               waiting.shape[0])
        if table.shape[0] == 0:
            return
        t, rpm, torque = table.T
        lim = self.limits
        speed_ok = (rpm == 0) | ((np.abs(rpm) >= lim['min_speed_rpm'])
                                 & (np.abs(rpm) <= lim['max_speed_rpm']))
        if 'reverse' not in self.cfg['flanks']:
            speed_ok &= rpm >= 0
        ok = speed_ok & (torque >= 0) & (torque <= self.torque_limit())
        if not np.all(ok):
            i = int(np.argmin(ok))
            self.check_command(float(rpm[i]), float(torque[i]))
            raise ConfigError(f'cmd: entry {i} ({rpm[i]!r} rpm, {torque[i]!r} N m) refused')
        self._queue = np.concatenate([waiting, table])
        self._head = 0

    @property
    def scheduled(self):
        """The scheduled entries still waiting, as a list of (t_apply, rpm, torque)."""
        return [tuple(row) for row in self._queue[self._head:].tolist()]

    def _apply(self, rpm, torque):
        """Jump to a scheduled speed and torque (flank switch rules as for a reversal)."""
        self.speed = self.target_speed = rpm
        if rpm != 0:
            self.direction = -1 if rpm < 0 else 1
        self.torque = torque
        self._build()

    def sample_interval(self):
        """Return the simulated seconds between two samples at the current speed."""
        return 2.0 * math.pi / (max(self.omega_ratio(), self.w_low) * self.samples_per_mesh
                                * self.scales.omega_n)

    def _half_windows(self, rpm):
        """
        Half the mesh period (mesh-sampled) or sample interval (time-sampled) at ``rpm``.

        ``rpm`` is an array of speeds (each on the flank of its sign); returns seconds.
        """
        omega_n = np.where(rpm < 0, self._omega_n.get('reverse', self.scales.omega_n),
                           self._omega_n['forward'])
        teeth = self.scales.teeth_p
        w = 2.0 * math.pi / 60.0 * teeth * np.abs(rpm) / omega_n
        with np.errstate(divide='ignore'):
            mesh = 30.0 / (teeth * np.abs(rpm))
        return np.where(w >= self.w_low, mesh,
                        math.pi / (self.w_low * self.samples_per_mesh * omega_n))

    def _steps_per_sample(self):
        """
        RK4 steps one sample costs at the current speed: ``(with table, direct)``.

        Mesh-sampled: a tabulated macro step counts as one step, so a sample costs
        n_macro / samples_per_mesh with the table and n_macro * substeps /
        samples_per_mesh without; time-sampled: the RK4 steps of one interval.
        """
        w = self.omega_ratio()
        if w >= self.w_low:
            n, sub = steps_per_mesh(w, self.samples_per_mesh,
                                    self.integrator.steps_per_natural_period,
                                    self.integrator.min_steps_per_mesh)
            return n // self.samples_per_mesh, n * sub // self.samples_per_mesh
        n = self.solver.free_step(2.0 * math.pi / (self.w_low * self.samples_per_mesh), w)[0]
        return n, n

    def _step(self, n, direct=False):
        """Integrate n samples at the current speed; returns their SI arrays and times."""
        w = self.omega_ratio()
        tau0 = self.solver.t
        if w >= self.w_low:
            first = self.solver.phase_index
            samples = (self.solver.step_direct(n) if direct else
                       self.solver.step(n_samples=n))
            return self._si(samples, tau0, first, w)
        interval = 2.0 * math.pi / (self.w_low * self.samples_per_mesh)
        return self._si(self.solver.step_free(n, interval, w), tau0)

    def _si(self, samples, tau0, first=None, w=0.0):
        """
        SI arrays of ``samples`` and the indices of those on the Poincare section.

        ``first``: the grid index before the first sample (mesh-sampled: sample k is at
        index first + k + 1 modulo samples_per_mesh); None off the grid (time-sampled).
        """
        sc = self.scales
        t = self.time + (samples.tau - tau0) / sc.omega_n
        omega_p = self.speed * math.pi / 30.0
        if t.size:
            self.pinion_angle += omega_p * (t[-1] - self.time)
            self.time = float(t[-1])
        b = sc.half_backlash
        spm = self.samples_per_mesh
        section = (np.zeros(0, np.int64) if first is None else
                   np.arange((-first - 1) % spm, t.size, spm, dtype=np.int64))
        return (t, samples.dte * b, samples.dte_rate * b * sc.omega_n, samples.contact,
                samples.force * sc.k0 * b, section, np.full(section.size, w))

    def _due(self, t_apply):
        """Return the samples until the first scheduled entry applies, from the state."""
        dt = self.sample_interval()
        if not self.mesh_sampled():
            return max(0, math.ceil((t_apply - 0.5 * dt - self.time) / dt - 1e-9))
        spm = self.samples_per_mesh
        n = (spm - self.solver.phase_index) % spm
        period = spm * dt
        if self.time + n * dt < t_apply - 0.5 * period:
            n += spm * math.ceil((t_apply - 0.5 * period - self.time - n * dt) / period)
        return n

    def _collapse(self):
        """
        Pop the run of entries due now and return the last of them.

        Entry j + 1 is due at the same instant as entry j when its t_apply minus half the
        window at entry j's speed (:meth:`_half_windows`) is not later than now.  Checked
        vectorized, in chunks growing 4x, so the work is proportional to the run.
        """
        q = self._queue
        head = self._head
        now = self.time + 1e-9 * self.sample_interval()
        j = head
        k = 64
        while j + 1 < q.shape[0]:
            chunk = q[j:j + k + 1]
            due = chunk[1:, 0] - self._half_windows(chunk[:-1, 1]) <= now
            if not due.all():
                j += int(np.argmin(due))
                break
            j += due.size
            k *= 4
        self._head = j + 1
        return tuple(q[j].tolist())

    def advance(self, duration):
        """
        Advance the clock by ``duration`` simulated seconds; returns the samples in it.

        Torque and parameter changes take effect at the start of the call, scheduled
        commands at their mesh-period boundary; the speed ramp is taken at the end, by
        max_speed_rate times the simulated time the call covered, so it holds in simulated
        time even when work is owed.  Samples up to the clock are returned; the clock runs
        ahead of the last sample by less than one interval.  At most ``max_samples``
        samples and ``max_steps`` RK4 steps are computed; time that does not fit is owed
        (:attr:`lag_s`) and computed first by the next calls.
        """
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (
                _finite(duration) and 0 <= duration <= HORIZON_S):
            raise ConfigError(f'duration: invalid value {_short(duration)}; allowed: 0 <= '
                              f'duration <= {HORIZON_S:g} s')
        if self._pending:
            self._build()
        start = max(self.clock, self.time)
        target = start + self.lag_s + duration
        samples_left = self.max_samples
        steps_left = self.max_steps
        parts = []
        capped = False
        while True:
            w = self.omega_ratio()
            if w >= self.w_low and not self.solver.on_grid:
                # Back to mesh sampling: integrate in time to the next grid phase.
                t_grid = self.time + self.solver.time_to_grid(w) / self.scales.omega_n
                if t_grid > target:
                    break
                tau0 = self.solver.t
                aligned = self.solver.align(w)
                parts.append(self._si(aligned, tau0, self.solver.phase_index - 1, w))
                samples_left -= 1
                steps_left -= self._steps_per_sample()[1]
                if samples_left <= 0 or steps_left <= 0:
                    capped = True
                    break
                continue
            dt = self.sample_interval()
            macro, fine = self._steps_per_sample()
            direct = (w >= self.w_low and not self.solver.tables_ready
                      and self.speed != self.target_speed
                      and (target - self.time) < 2 * self.samples_per_mesh * dt)
            cost = fine if direct else macro
            budget = min(samples_left, steps_left // max(cost, 1))
            if not parts:
                budget = max(budget, 1)
            if self._head < self._queue.shape[0]:
                n = self._due(self._queue[self._head, 0])
                if self.time + n * dt <= target + 1e-9 * dt:
                    if n > budget:
                        parts.append(self._step(budget, direct))
                        capped = True
                        break
                    parts.append(self._step(n, direct))
                    samples_left -= n
                    steps_left -= n * cost
                    _, rpm, torque = self._collapse()
                    self._apply(rpm, torque)
                    continue
            n = max(0, int(math.floor((target - self.time) / dt + 1e-9)))
            if n > budget:
                n = budget
                capped = True
            parts.append(self._step(n, direct))
            break
        if capped:
            self.clock = self.time
            self.lag_s = max(0.0, target - self.time)
        else:
            self.clock = target
            self.lag_s = 0.0
        out = self._output(parts)
        self._ramp_after(max(0.0, self.clock - start))
        return out

    def _ramp_after(self, span):
        """Ramp the speed for the simulated ``span`` just computed; rebuild what it needs."""
        flank_before = self.flank_name()
        if not self._ramp(span):
            return
        if self.flank_name() != flank_before:
            self._build()
        elif self.mesh_sampled():
            self.solver.set_omega(self.omega_ratio())

    def _output(self, parts):
        if not parts:
            parts = [(np.empty(0), np.empty(0), np.empty(0), np.empty(0, np.int8),
                      np.empty(0), np.zeros(0, np.int64), np.empty(0))]
        offsets = np.cumsum([0] + [part[0].size for part in parts[:-1]])
        section = np.concatenate([part[5] + off for part, off in zip(parts, offsets)])
        section_omega = np.concatenate([part[6] for part in parts])
        t, dte, rate, contact, force = (np.concatenate(c) for c in list(zip(*parts))[:5])
        sc = self.scales
        b = sc.half_backlash
        sign = -1.0 if self.direction < 0 else 1.0
        model = self.flank.model
        lam, lam_rate = self.solver.y
        phase = self.solver.phase
        te = float(model.transmission_error(phase))
        dphase = 1e-6
        te_rate = float(model.transmission_error(phase + dphase) - te) / dphase * (
            self.omega_ratio())
        omega_p = self.speed * math.pi / 30.0
        rel = sign * (lam - te) * b / sc.a
        rel_rate = sign * (lam_rate - te_rate) * b * sc.omega_n / sc.a
        gear_angle = (sc.pitch_p * self.pinion_angle - rel) / sc.pitch_g
        gear_speed = (sc.pitch_p * omega_p - rel_rate) / sc.pitch_g
        mesh_torque = -sign * sc.r_g * (force[-1] if force.size else 0.0)
        return Output(t, dte, rate, contact, force, (self.pinion_angle, gear_angle),
                      (omega_p, gear_speed), (sign * self.torque, mesh_torque), section,
                      section_omega)

    def describe(self):
        """Plain-data description of the model in use (for bags and diagnostics)."""
        return {'config': self.cfg, 'flank': self.flank.name,
                'model': self.flank.model.as_dict(), 'scales': self.scales.as_dict(),
                'changes': dict(self.changes), 'pinion_speed_rpm': self.speed,
                'pinion_torque_nm': self.torque, 'samples_per_mesh': self.samples_per_mesh,
                'lowest_mesh_sampled_omega': self.w_low}
