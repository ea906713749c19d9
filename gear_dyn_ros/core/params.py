"""
One table of parameter specifications, and the validation every entry point shares.

The same :class:`ParamSpec` rows drive the gear-pair file check (:mod:`gear_dyn_ros.core.config`),
the CLI's ``--set`` overrides, the ROS node's parameter descriptors and on-set callback, and
the README's tables (``python -m gear_dyn_ros.core.params`` prints them).
"""

from dataclasses import dataclass, replace
import math

from .errors import ConfigError


@dataclass(frozen=True)
class ParamSpec:
    """
    Specification of one scalar parameter.

    Attributes
    ----------
    name : dotted key, as written in YAML files and ``--set`` options.
    kind : 'float', 'int', 'bool', 'str' or 'choice'.
    unit : unit string for documentation ('' for dimensionless).
    low, high : inclusive limits unless ``low_open``/``high_open`` (None: unbounded).
    choices : allowed strings for kind 'choice'.
    description : one line for descriptors and the README.
    read_only : the ROS node refuses run-time changes.
    default : value used when a file omits the key (None: required, unless ``inherit``).
    inherit : for a node parameter, the gear-pair file key whose value it starts from
        (the node declares it with that value; there is no default of its own).
    """

    name: str
    kind: str
    unit: str
    description: str
    low: float = None
    high: float = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    read_only: bool = False
    default: object = None
    inherit: str = ''

    def allowed(self):
        """Human-readable statement of the allowed values."""
        if self.kind == 'choice':
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if self.kind in ('bool', 'str'):
            return 'a ' + {'bool': 'boolean', 'str': 'string'}[self.kind]
        lo = '-inf' if self.low is None else repr(self.low)
        hi = 'inf' if self.high is None else repr(self.high)
        left = '(' if self.low_open or self.low is None else '['
        right = ')' if self.high_open or self.high is None else ']'
        what = 'an integer' if self.kind == 'int' else 'a finite number'
        unit = f' {self.unit}' if self.unit else ''
        return f'{what} in {left}{lo}, {hi}{right}{unit}'

    def validate(self, value):
        """Return ``value`` converted to this spec's type, or raise :class:`ConfigError`."""
        bad = ConfigError(f'{self.name}: invalid value {value!r}; allowed: {self.allowed()}')
        if self.kind == 'bool':
            if isinstance(value, bool):
                return value
            raise bad
        if self.kind in ('str', 'choice'):
            if not isinstance(value, str):
                raise bad
            if self.kind == 'choice' and value not in self.choices:
                raise bad
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if self.kind == 'int':
            if isinstance(value, float) and not value.is_integer():
                raise bad
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise bad
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            raise bad
        if self.high is not None and (value > self.high
                                      or (self.high_open and value == self.high)):
            raise bad
        return value


def _table(*specs):
    return {s.name: s for s in specs}


POSITIVE = {'low': 0.0, 'low_open': True}

#: Scalars of a physical gear-pair file (``model: physical``).
PHYSICAL = _table(
    ParamSpec('name', 'str', '', 'Label of the gear pair', default=''),
    ParamSpec('pinion.teeth', 'int', '', 'Pinion teeth number N_1', low=1, high=1000),
    ParamSpec('gear.teeth', 'int', '', 'Gear teeth number N_2', low=1, high=10000),
    ParamSpec('pinion.pitch_radius', 'float', 'm', 'Pinion pitch radius at mid face '
              'r_pitch-p (eq. 3)', **POSITIVE),
    ParamSpec('gear.pitch_radius', 'float', 'm', 'Gear pitch radius at mid face r_pitch-g '
              '(eq. 3)', **POSITIVE),
    ParamSpec('pinion.base_radius', 'float', 'm', 'Pinion radius r_p of eqs. (2), (10); '
              'default a * r_pitch-p', default=0.0, low=0.0),
    ParamSpec('gear.base_radius', 'float', 'm', 'Gear radius r_g of eqs. (1), (10); '
              'default a * r_pitch-g', default=0.0, low=0.0),
    ParamSpec('pinion.inertia', 'float', 'kg m^2', 'Pinion rotary inertia I_p', **POSITIVE),
    ParamSpec('gear.inertia', 'float', 'kg m^2', 'Gear rotary inertia I_g', **POSITIVE),
    ParamSpec('normal_pressure_angle', 'float', 'deg', 'Normal pressure angle alpha',
              low=0.0, high=45.0, low_open=True),
    ParamSpec('spiral_angle', 'float', 'deg', 'Mean spiral angle beta', low=0.0, high=60.0),
    ParamSpec('backlash', 'float', 'm', 'Total backlash along the line of action, 2b',
              **POSITIVE),
    ParamSpec('damping_ratio', 'float', '', 'Mesh damping ratio zeta (eq. 11)', low=0.0,
              high=1.0, high_open=True),
    ParamSpec('pinion_torque', 'float', 'N m', 'Constant torque on the pinion T_m', low=0.0),
    ParamSpec('pinion_speed', 'float', 'rpm', 'Pinion speed gamma_s; the sign picks the '
              'flank: > 0 forward, < 0 reverse', default=100.0),
    ParamSpec('mesh_damping', 'choice', '', "Damping acts 'always' (eq. 9, the paper) or "
              "only in 'contact'", choices=('always', 'contact'), default='always'),
    ParamSpec('backside_stiffness', 'choice', '', "Stiffness in backside contact: 'same' as "
              "the loaded flank (the paper) or the 'opposite_flank' data",
              choices=('same', 'opposite_flank'), default='same'),
)

#: Scalars of a dimensionless file (``model: dimensionless``).
DIMENSIONLESS = _table(
    ParamSpec('name', 'str', '', 'Label of the case', default=''),
    ParamSpec('damping_ratio', 'float', '', 'Damping ratio zeta', low=0.0, high=1.0,
              high_open=True),
    ParamSpec('load', 'float', '', 'Dimensionless load T_m bar (eq. 11)', low=0.0),
    ParamSpec('mesh_damping', 'choice', '', "Damping acts 'always' or only in 'contact'",
              choices=('always', 'contact'), default='always'),
    ParamSpec('backside_stiffness.mean', 'float', '', 'Mean backside stiffness / k0',
              default=1.0, **POSITIVE),
)

#: Bevel-gear geometry file (``gear-dyn stiffness estimate``, ISO 10300-1 Annex A).
GEOMETRY = _table(
    ParamSpec('name', 'str', '', 'Label', default=''),
    ParamSpec('pinion.teeth', 'int', '', 'Pinion teeth z1', low=3, high=1000),
    ParamSpec('gear.teeth', 'int', '', 'Gear teeth z2', low=3, high=10000),
    ParamSpec('shaft_angle', 'float', 'deg', 'Shaft angle Sigma', default=90.0, low=1.0,
              high=179.0),
    ParamSpec('outer_cone_distance', 'float', 'm', 'Outer cone distance R_e', low=0.0,
              low_open=True),
    ParamSpec('face_width', 'float', 'm', 'Face width b', low=0.0, low_open=True),
    ParamSpec('mean_spiral_angle', 'float', 'deg', 'Mean spiral angle beta_m', low=0.0,
              high=60.0),
    ParamSpec('normal_pressure_angle', 'float', 'deg', 'Normal pressure angle alpha_n',
              low=5.0, high=40.0),
    ParamSpec('pinion.addendum_angle', 'float', 'deg', 'Face angle - pitch angle', low=0.0,
              high=20.0),
    ParamSpec('gear.addendum_angle', 'float', 'deg', 'Face angle - pitch angle', low=0.0,
              high=20.0),
    ParamSpec('pinion.dedendum_angle', 'float', 'deg', 'Pitch angle - root angle', low=0.0,
              high=20.0),
    ParamSpec('gear.dedendum_angle', 'float', 'deg', 'Pitch angle - root angle', low=0.0,
              high=20.0),
    ParamSpec('pinion.thickness_factor', 'float', '', 'Mean normal circular tooth '
              'thickness / (pi m_mn / 2) before backlash', default=1.0, low=0.3, high=1.7),
    ParamSpec('gear.thickness_factor', 'float', '', 'Same for the gear', default=1.0,
              low=0.3, high=1.7),
    ParamSpec('backlash', 'float', 'm', 'Total normal backlash, taken off both teeth '
              'equally (thinner teeth)', default=0.0, low=0.0),
    ParamSpec('young_modulus', 'float', 'Pa', 'Young modulus E', default=2.068e11,
              low=1e9),
    ParamSpec('poisson_ratio', 'float', '', 'Poisson ratio nu', default=0.3, low=0.0,
              high=0.5),
    ParamSpec('pinion_torque', 'float', 'N m', 'Pinion torque of the loaded run', low=0.0,
              low_open=True),
    ParamSpec('ease_off.profile_crowning', 'float', 'm', 'Gap at both ends of the path of '
              'contact (parabolic)', default=0.0, low=0.0),
    ParamSpec('ease_off.lengthwise_crowning', 'float', 'm', 'Gap at both ends of the face '
              '(parabolic)', default=0.0, low=0.0),
    ParamSpec('ease_off.bias', 'float', '', 'Centre of the lengthwise crowning, fraction '
              'of the half face from the middle (+ toward the heel)', default=0.0,
              low=-1.0, high=1.0),
)

#: Integrator settings (:class:`gear_dyn_ros.core.settings.IntegratorSettings`).
INTEGRATOR = _table(
    ParamSpec('method', 'choice', '', 'Integrator', choices=('rk4', 'dopri5'),
              default='rk4'),
    ParamSpec('steps_per_natural_period', 'int', '', 'RK4 resolution: RK4 steps per mesh '
              'period >= max(min_steps_per_mesh, ceil(this / W))', low=8, high=100000,
              default=1024),
    ParamSpec('min_steps_per_mesh', 'int', '', 'Lower bound of RK4 steps per mesh period',
              low=8, high=100000, default=64),
    ParamSpec('rtol', 'float', '', 'DOPRI5 relative tolerance', low=1e-14, high=1e-2,
              default=1e-10),
    ParamSpec('atol', 'float', '', 'DOPRI5 absolute tolerance', low=1e-16, high=1e-2,
              default=1e-12),
)

#: Largest number of samples per mesh period, for every road (offline, node, commander).
MAX_SAMPLES_PER_MESH = 4096

#: Sampling settings (:class:`gear_dyn_ros.core.settings.SamplingSettings`).
SAMPLING = _table(
    ParamSpec('samples_per_mesh', 'int', '', 'Samples per mesh period (output grid; RK4 '
              'steps are a multiple of it)', low=1, high=MAX_SAMPLES_PER_MESH, default=32),
    ParamSpec('poincare_phase', 'float', 'mesh periods', 'Mesh phase of the Poincare '
              'section, fraction of a period', low=0.0, high=1.0, high_open=True,
              default=0.0),
)

#: Sweep-window settings (:class:`gear_dyn_ros.core.settings.WindowSettings`).
WINDOW = _table(
    ParamSpec('transient', 'int', 'mesh periods', 'Mesh periods discarded per frequency',
              low=0, high=10 ** 7, default=1000),
    ParamSpec('record', 'int', 'mesh periods', 'Mesh periods recorded per frequency',
              low=1, high=10 ** 7, default=200),
    ParamSpec('period_max', 'int', 'mesh periods', 'Longest period searched in Poincare '
              'points; longer or aperiodic responses get period 0', low=1, high=1000,
              default=32),
    ParamSpec('period_tol', 'float', '', 'Distance below which Poincare points count as '
              'one (units of b)', default=1e-6, **POSITIVE),
)

#: Every offline setting by its flat key (CLI options, result metadata).
SOLVER = {**INTEGRATOR, **WINDOW, 'poincare_phase': SAMPLING['poincare_phase']}


#: Parameters of the ROS node ``gear_dyn_sim`` (executable ``sim_node``).
NODE = _table(
    ParamSpec('gear_pair', 'str', '', 'Gear-pair preset name or YAML path (physical model)',
              read_only=True, default='nasa_12_36'),
    replace(PHYSICAL['backlash'], inherit='backlash'),
    replace(PHYSICAL['damping_ratio'], inherit='damping_ratio'),
    ParamSpec('real_time_factor', 'float', '', 'Simulated / wall time; 0.0 runs as fast as '
              'possible', low=0.0, high=1000.0, default=1.0),
    replace(SAMPLING['samples_per_mesh'], description='Samples per mesh period on the '
            'streams', read_only=True),
    ParamSpec('initial_speed_rpm', 'float', 'rpm', 'Pinion speed at start (sign: flank)',
              low=-1e6, high=1e6, read_only=True, default=1000.0),
    ParamSpec('initial_torque_nm', 'float', 'N m', 'Pinion torque at start', low=0.0,
              high=1e7, read_only=True, default=537.12),
    ParamSpec('max_speed_rate', 'float', 'rpm/s', 'Largest change of pinion speed per '
              'simulated second', default=5000.0, low=0.0, low_open=True),
    ParamSpec('min_speed_rpm', 'float', 'rpm', 'Smallest non-zero |speed| a command may ask '
              'for (0 rpm, standstill, is always accepted); > 0: a reversal jumps from +min to '
              '-min, 0.0: reversals ramp through standstill', default=10.0, low=0.0,
              read_only=True),
    ParamSpec('max_speed_rpm', 'float', 'rpm', 'Largest |speed| accepted', default=60000.0,
              low=0.0, low_open=True, read_only=True),
    ParamSpec('max_torque_nm', 'float', 'N m', 'Largest torque accepted', default=5000.0,
              low=0.0, low_open=True, read_only=True),
    ParamSpec('timer_period', 'float', 's', 'Wall period of the simulation timer (0.02: '
              'measured 12 % of a core against 20 % at 0.01, recording at 3 kHz mesh)',
              default=0.02, low=0.0005, high=1.0, read_only=True),
    ParamSpec('fast_chunk', 'float', 's', 'Simulated time per tick when real_time_factor '
              'is 0.0', default=0.2, low=1e-4, high=10.0),
    ParamSpec('publish_clock', 'bool', '', 'Publish /clock (simulated time, ~100 Hz)',
              default=True, read_only=True),
    ParamSpec('record.path', 'str', '', 'Bag to write (a file or a directory, see '
              'record.format); empty: no recording. Settable '
              'while not recording, then ~/start_recording', default=''),
    ParamSpec('record.overwrite', 'bool', '', 'Replace an existing record.path (false: '
              'refused, exit status 2 at start)', default=False),
    ParamSpec('record.flush_period', 'float', 's', 'Wall seconds between bag chunk flushes',
              default=1.0, low=0.05, high=60.0, read_only=True),
    ParamSpec('poincare_rate', 'float', 'Hz', 'Poincare points published on ~/poincare per '
              'wall second on average, chosen at random among the section crossings (0.0: '
              'none)', default=100.0, low=0.0, high=10000.0),
    ParamSpec('drive.topic', 'str', '', 'sensor_msgs/JointState topic whose velocity (rad/s) '
              'and effort (N m) of drive.joint drive the pinion (a motor node, an encoder '
              "bridge); '' for none", default='', read_only=True),
    ParamSpec('drive.joint', 'str', '', "Joint of drive.topic that drives the pinion; '' for "
              'the first', default='', read_only=True),
    ParamSpec('record.format', 'choice', '', "'mcap': one MCAP file at record.path; "
              "'rosbag2': a bag directory at record.path (metadata.yaml and an .mcap file, as "
              'ros2 bag record -s mcap writes it)', choices=('mcap', 'rosbag2'),
              default='mcap'),
    ParamSpec('record.compression', 'choice', '', "MCAP chunk compression: 'none' or 'zstd'",
              choices=('none', 'zstd'), default='none'),
)


#: Parameters of the ROS node ``gear_dyn_sweep`` (executable ``sweep_commander``); all read
#: once at start (read-only: a run-time set would have no effect).
COMMANDER = {name: replace(spec, read_only=True) for name, spec in _table(
    ParamSpec('target', 'str', '', 'Name of the sim_node to drive', default='gear_dyn_sim'),
    ParamSpec('gear_pair', 'str', '', 'Gear pair of that sim_node (to convert W to rpm)',
              default='nasa_12_36'),
    ParamSpec('direction', 'choice', '', 'Sweep direction', choices=('up', 'down', 'both'),
              default='both'),
    ParamSpec('unit', 'choice', '', "Unit of start/stop/step: 'omega' (W) or 'rpm'",
              choices=('omega', 'rpm'), default='omega'),
    ParamSpec('start', 'float', '', 'First value of the range', default=0.2, low=0.0,
              low_open=True),
    ParamSpec('stop', 'float', '', 'Last value of the range', default=3.5, low=0.0,
              low_open=True),
    ParamSpec('step', 'float', '', 'Step of the range', default=0.01, low=0.0,
              low_open=True),
    ParamSpec('flank', 'choice', '', "'forward' (positive speeds) or 'reverse' (negative)",
              choices=('forward', 'reverse'), default='forward'),
    ParamSpec('transient', 'int', 'mesh periods', 'Mesh periods held before recording',
              default=1000, low=0, high=10 ** 7),
    ParamSpec('record', 'int', 'mesh periods', 'Mesh periods recorded per step',
              default=200, low=1, high=10 ** 7),
    ParamSpec('torque_nm', 'float', 'N m', 'Pinion torque during the sweep', default=537.12,
              low=0.0),
    ParamSpec('sweep_parameter', 'choice', '', 'sim_node parameter stepped between sweeps '
              "('' for none)", choices=('', 'backlash', 'damping_ratio'), default=''),
    ParamSpec('sweep_values', 'str', '', 'Comma-separated values of sweep_parameter',
              default=''),
    ParamSpec('timeout_s', 'float', 's', 'Wall seconds without progress of /clock after '
              'which sim_node counts as gone', default=10.0, low=0.1),
    ParamSpec('startup_timeout_s', 'float', 's', 'Wall seconds to wait for sim_node to '
              'appear', default=60.0, low=0.1),
).items()}


#: Every parameter table, by the marker of its README block ``<!-- params:NAME -->``.
TABLES = {'physical': PHYSICAL, 'dimensionless': DIMENSIONLESS, 'geometry': GEOMETRY,
          'integrator': INTEGRATOR, 'sampling': SAMPLING, 'window': WINDOW, 'sim_node': NODE,
          'sweep_commander': COMMANDER}


def markdown_table(table, columns=None):
    """
    Render a spec table as a Markdown table (for the README).

    Node tables (any read-only row) get a column saying whether a row can be set at run
    time (``ros2 param set``); the others do not.
    """
    if columns is None:
        columns = ('name', 'kind', 'unit', 'allowed', 'default', 'description')
        if any(s.read_only for s in table.values()):
            columns = columns[:5] + ('run time', 'description')
    lines = ['| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]
    for spec in table.values():
        cells = []
        for col in columns:
            if col == 'allowed':
                cells.append(spec.allowed())
            elif col == 'default':
                cells.append(f'gear-pair file `{spec.inherit}`' if spec.inherit else
                             'required' if spec.default is None else repr(spec.default))
            elif col == 'run time':
                cells.append('read-only' if spec.read_only else 'settable')
            else:
                cells.append(str(getattr(spec, col)))
        lines.append('| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
    return '\n'.join(lines)


def update_readme(text):
    """Return ``text`` with every ``<!-- params:NAME -->`` block regenerated from TABLES."""
    for name, table in TABLES.items():
        start, end = f'<!-- params:{name} -->\n', '\n<!-- end -->'
        i = text.find(start)
        if i < 0:
            raise ConfigError(f'README: no block {start.strip()} for table {name}')
        j = text.index(end, i)
        text = text[:i + len(start)] + markdown_table(table) + text[j:]
    return text


if __name__ == '__main__':
    import sys
    if sys.argv[1:2] == ['--readme']:
        from pathlib import Path
        path = Path(sys.argv[2])
        path.write_text(update_readme(path.read_text()))
    else:
        for title, tab in TABLES.items():
            print(f'### {title}\n\n{markdown_table(tab)}\n')
