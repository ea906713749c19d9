"""
Stand-ins for ``launch``, ``launch_ros`` and ``ament_index_python`` (launch is not on PyPI).

:func:`describe` executes a launch file's ``generate_launch_description()`` with minimal
modules injected into :data:`sys.modules` (restored afterwards) whose classes only record
their arguments; :class:`LaunchPlan` turns the recorded description into what the launch
system would run: the environment it sets and, per ``Node``, the command line launch_ros
builds (``EXE ARGS --ros-args -r __node:=NAME -r __ns:=NS --params-file FILE ...``).
Anything the stand-ins cannot carry out faithfully raises instead of being skipped.

What is carried out: ``DeclareLaunchArgument`` (default values, overridden by the
``arguments`` given to :func:`describe` as ``ros2 launch ... NAME:=VALUE`` would; an argument
that is not declared is refused, as launch does), ``LaunchConfiguration`` (its value, also
through ``.perform(context)``), ``TextSubstitution``, ``PathJoinSubstitution``,
``FindPackageShare``, ``SetEnvironmentVariable``, ``OpaqueFunction`` (called with a context
whose ``launch_configurations`` are the arguments' values; the actions it returns are
planned like the others) and ``Node`` with the keywords in :data:`NODE_HONOURED`.  What is
not: conditions, event handlers, includes, groups, composable nodes, and launch_ros's
YAML-typing of substituted parameter values (a dict value stays the string given).
"""

import os
from pathlib import Path
import runpy
import subprocess
import sys
import types

import yaml

from gear_dyn_ros.ros.processes import NodeProcess

#: Node keyword arguments that do not change the command line or the environment.
NODE_PASSIVE = {'output', 'emulate_tty', 'exec_name', 'respawn', 'respawn_delay',
                'sigterm_timeout', 'sigkill_timeout', 'log_cmd'}
NODE_HONOURED = {'package', 'executable', 'name', 'namespace', 'parameters', 'remappings',
                 'arguments', 'ros_arguments', 'additional_env'} | NODE_PASSIVE


class Recorded:
    """Any launch object: keeps the positional and keyword arguments it was built with."""

    POSITIONAL = ()

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs

    def arg(self, key, default=None):
        """Return argument ``key``, given by keyword or at its place in POSITIONAL."""
        if key in self.kwargs:
            return self.kwargs[key]
        if key in self.POSITIONAL and self.POSITIONAL.index(key) < len(self.args):
            return self.args[self.POSITIONAL.index(key)]
        return default

    def __repr__(self):
        parts = [repr(a) for a in self.args] + [f'{k}={v!r}' for k, v in self.kwargs.items()]
        return f'{type(self).__name__}({", ".join(parts)})'


class LaunchDescription(Recorded):
    """Stand-in of ``launch.LaunchDescription``."""

    POSITIONAL = ('initial_entities',)

    @property
    def entities(self):
        return list(self.arg('initial_entities') or [])


class OpaqueFunction(Recorded):
    """Stand-in of ``launch.actions.OpaqueFunction``."""

    POSITIONAL = ('function',)


class LaunchContext:
    """The part of ``launch.LaunchContext`` an OpaqueFunction reads: the configurations."""

    def __init__(self, plan):
        self.plan = plan
        self.launch_configurations = dict(plan.values)


class SetEnvironmentVariable(Recorded):
    """Stand-in of ``launch.actions.SetEnvironmentVariable``."""

    POSITIONAL = ('name', 'value')


class DeclareLaunchArgument(Recorded):
    """Stand-in of ``launch.actions.DeclareLaunchArgument``."""

    POSITIONAL = ('name', 'default_value', 'description')


class LaunchConfiguration(Recorded):
    """Stand-in of ``launch.substitutions.LaunchConfiguration``."""

    POSITIONAL = ('variable_name', 'default')

    def perform(self, context):
        """Return the configuration's value, as launch does inside an OpaqueFunction."""
        return context.plan.text(self)


class TextSubstitution(Recorded):
    """Stand-in of ``launch.substitutions.TextSubstitution``."""

    POSITIONAL = ('text',)


class PathJoinSubstitution(Recorded):
    """Stand-in of ``launch.substitutions.PathJoinSubstitution``."""

    POSITIONAL = ('substitutions',)


class FindPackageShare(Recorded):
    """Stand-in of ``launch_ros.substitutions.FindPackageShare``."""

    POSITIONAL = ('package',)


class Node(Recorded):
    """Stand-in of ``launch_ros.actions.Node``."""


class _Module(types.ModuleType):
    """A stand-in module; a name it does not define becomes a new recording class."""

    def __getattr__(self, name):
        if name.startswith('__'):
            raise AttributeError(name)
        cls = type(name, (Recorded,), {'__doc__': f'Unknown stand-in {self.__name__}.{name}'})
        setattr(self, name, cls)
        return cls


def standin_modules(share_prefix, calls):
    """Return the stand-in modules by name; package share folders resolve below the prefix."""
    def get_package_share_directory(package, print_warning=True):
        calls.append(package)
        marker = (Path(share_prefix) / 'share' / 'ament_index' / 'resource_index'
                  / 'packages' / package)
        if not marker.is_file():
            raise LookupError(f'package {package!r} not found under {share_prefix}')
        return str(Path(share_prefix) / 'share' / package)

    contents = {
        'launch': {'LaunchDescription': LaunchDescription},
        'launch.actions': {'SetEnvironmentVariable': SetEnvironmentVariable,
                           'DeclareLaunchArgument': DeclareLaunchArgument,
                           'OpaqueFunction': OpaqueFunction},
        'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration,
                                 'TextSubstitution': TextSubstitution,
                                 'PathJoinSubstitution': PathJoinSubstitution},
        'launch_ros': {},
        'launch_ros.actions': {'Node': Node},
        'launch_ros.substitutions': {'FindPackageShare': FindPackageShare},
        'ament_index_python': {},
        'ament_index_python.packages': {
            'get_package_share_directory': get_package_share_directory},
    }
    modules = {}
    for name, attrs in contents.items():
        mod = _Module(name)
        mod.__dict__.update(attrs)
        modules[name] = mod
        parent, _, child = name.rpartition('.')
        if parent:
            setattr(modules[parent], child, mod)
    return modules


def describe(launch_file, share_prefix, arguments=None):
    """
    Execute ``generate_launch_description()`` of ``launch_file`` with the stand-ins.

    ``arguments``: launch arguments by name, as given on the command line.  The stand-in
    modules replace any real ones in :data:`sys.modules` only during the call (and while
    the plan runs the description's OpaqueFunctions).  Returns a :class:`LaunchPlan`.
    """
    calls = []
    modules = standin_modules(share_prefix, calls)
    saved = {name: sys.modules[name] for name in modules if name in sys.modules}
    sys.modules.update(modules)
    try:
        namespace = runpy.run_path(str(launch_file), run_name='launch_file')
        description = namespace['generate_launch_description']()
        assert isinstance(description, LaunchDescription), description
        return LaunchPlan(description, share_prefix, calls, arguments)
    finally:
        for name in modules:
            if name in saved:
                sys.modules[name] = saved[name]
            else:
                sys.modules.pop(name, None)


def _flatten(params, prefix=''):
    out = {}
    for key, value in params.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


class LaunchPlan:
    """What the launch system would do with a recorded description."""

    def __init__(self, description, share_prefix, package_lookups, given=None):
        self.description = description
        self.share_prefix = Path(share_prefix)
        self.package_lookups = package_lookups
        self.arguments = {}
        self.given = dict(given or {})
        self.env = {}
        self.nodes = []
        declared = [a for a in description.entities if isinstance(a, DeclareLaunchArgument)]
        unknown = set(self.given) - {self.text(a.arg('name')) for a in declared}
        if unknown:
            raise LookupError(f'launch arguments not declared: {sorted(unknown)}')
        self.plan_actions(description.entities)

    @property
    def values(self):
        """Return the value of every declared argument (given, else its default)."""
        return {name: self.text(LaunchConfiguration(name)) for name in self.arguments}

    def plan_actions(self, actions):
        """Record what each action does (arguments, environment, nodes; functions run)."""
        for action in actions:
            if isinstance(action, DeclareLaunchArgument):
                name = self.text(action.arg('name'))
                self.arguments[name] = (TextSubstitution(self.given[name])
                                        if name in self.given else action.arg('default_value'))
            elif isinstance(action, OpaqueFunction):
                returned = action.arg('function')(LaunchContext(self), *action.kwargs.get(
                    'args', ()), **action.kwargs.get('kwargs', {}))
                self.plan_actions(returned or [])
            elif isinstance(action, SetEnvironmentVariable):
                self.env[self.text(action.arg('name'))] = self.text(action.arg('value'))
            elif isinstance(action, Node):
                unknown = set(action.kwargs) - NODE_HONOURED
                if action.args or unknown:
                    raise NotImplementedError(f'the stand-in cannot run {action!r}: '
                                              f'{sorted(unknown) or action.args}')
                self.nodes.append(PlannedNode(self, action))
            else:
                raise NotImplementedError(f'the stand-in cannot run {action!r}')

    def resolve(self, value):
        """Replace substitutions by their values (launch configurations: their defaults)."""
        if isinstance(value, LaunchConfiguration):
            name = self.text(value.arg('variable_name'))
            if name in self.arguments and self.arguments[name] is not None:
                return self.resolve(self.arguments[name])
            if value.arg('default') is None:
                raise LookupError(f'launch configuration {name!r} has no default')
            return self.resolve(value.arg('default'))
        if isinstance(value, DeclareLaunchArgument):
            return self.resolve(value.arg('default_value'))
        if isinstance(value, TextSubstitution):
            return self.text(value.arg('text'))
        if isinstance(value, FindPackageShare):
            package = self.text(value.arg('package'))
            self.package_lookups.append(package)
            return str(self.share_prefix / 'share' / package)
        if isinstance(value, PathJoinSubstitution):
            return os.path.join(*[self.text(v) for v in value.arg('substitutions')])
        if isinstance(value, Recorded):
            raise NotImplementedError(f'the stand-in cannot evaluate {value!r}')
        if isinstance(value, dict):
            return {self.text(k): self.resolve(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [self.resolve(v) for v in value]
        return value

    def text(self, value):
        """Resolve ``value`` to a string; a list of parts is concatenated, as launch does."""
        value = self.resolve(value)
        if isinstance(value, list):
            return ''.join(self.text(v) for v in value)
        return str(value)


class PlannedNode:
    """One recorded ``Node`` action with its substitutions resolved."""

    def __init__(self, plan, action):
        self.action = action
        get = action.kwargs.get
        self.package = plan.text(get('package'))
        self.executable = plan.text(get('executable'))
        self.name = plan.text(get('name')) if get('name') is not None else None
        ns = plan.text(get('namespace')) if get('namespace') is not None else ''
        self.namespace = '/' + ns.strip('/') if ns.strip('/') else ''
        self.parameters = []
        for entry in get('parameters') or []:
            entry = plan.resolve(entry)
            if isinstance(entry, dict):
                self.parameters.append(entry)
            else:
                self.parameters.append(Path(plan.text(entry)))
        self.remappings = [(plan.text(a), plan.text(b)) for a, b in get('remappings') or []]
        self.arguments = [plan.text(a) for a in get('arguments') or []]
        self.ros_arguments = [plan.text(a) for a in get('ros_arguments') or []]
        self.env = {plan.text(k): plan.text(v) for k, v in
                    (get('additional_env') or {}).items()}

    @property
    def params_files(self):
        return [p for p in self.parameters if isinstance(p, Path)]

    def command(self, exe, scratch):
        """Return launch_ros' command line for ``exe``; dict parameters go to files here."""
        argv = [str(exe), *self.arguments, '--ros-args']
        if self.name:
            argv += ['-r', f'__node:={self.name}']
        if self.namespace:
            argv += ['-r', f'__ns:={self.namespace}']
        for i, entry in enumerate(self.parameters):
            if isinstance(entry, dict):
                path = Path(scratch) / f'launch_params_{i}.yaml'
                path.write_text(yaml.safe_dump({'/**': {'ros__parameters': entry}}))
                entry = path
            argv += ['--params-file', str(entry)]
        for a, b in self.remappings:
            argv += ['-r', f'{a}:={b}']
        return argv + self.ros_arguments

    def expected_parameters(self, node_name):
        """Parameter values the node gets from its parameter entries (later ones win)."""
        fqn = f'{self.namespace}/{node_name}'
        keys = ('/**', fqn, fqn.lstrip('/'), node_name, f'/**/{node_name}')
        values = {}
        for entry in self.parameters:
            if isinstance(entry, dict):
                values.update(_flatten(entry))
                continue
            for key, section in (yaml.safe_load(entry.read_text()) or {}).items():
                if key in keys and isinstance(section, dict):
                    values.update(_flatten(section.get('ros__parameters') or {}))
        return values


class LaunchedNode(NodeProcess):
    """A process started from a planned command line (stopped like any NodeProcess)."""

    def __init__(self, argv, env, log_path):  # not NodeProcess's: the command is given
        self.log_path = log_path
        self._log = open(log_path, 'w')
        self.proc = subprocess.Popen(argv, env=env, stdout=self._log, stderr=subprocess.STDOUT)
