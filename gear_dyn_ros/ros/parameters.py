"""
ROS parameters from the one parameter table: descriptors, declaration, validation of a set.

Both nodes (``sim_node`` with :data:`~gear_dyn_ros.core.params.NODE`, ``sweep_commander``
with :data:`~gear_dyn_ros.core.params.COMMANDER`) declare their parameters through
:func:`declare` and check every run-time set with :func:`validated`, so the descriptor
(description with the allowed values, read-only flag, type) and the refusal messages of
every row come from its :class:`~gear_dyn_ros.core.params.ParamSpec` alone.

Ranges.  A float or int row with a bound gets a ``floating_point_range`` or
``integer_range`` (step 0: any value) from its ``low``/``high``, so ``ros2 param describe``,
rqt_reconfigure and other tools show them.  ROS ranges are inclusive and need two finite
ends: an open bound (``low_open``: the bound itself is refused) is given as the bound, and
the description and the node still refuse the bound itself; a missing bound is the largest
finite value of the type (+-1.7976931348623157e308, or the int64 limits); a row without any
bound gets no range.  The node's own check runs first (:func:`validated`, from the node's
``set_parameters_atomically``), so a refusal keeps the table's message ("name: invalid
value ...; allowed: ..."); rclpy's range check behind it never refuses what the table
allows.  At start, a parameter is first declared without the range and checked by the
table, then given its full descriptor (:func:`declare`), for the same reason.

A row with ``inherit`` has no default of its own: it is declared with the value of that key
in the gear-pair file the node loaded (``ros2 param get`` shows the value in use), and a
parameter file or ``-p`` override replaces it the normal way.
"""

import sys

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.parameter import Parameter

from ..core.errors import ConfigError

#: ROS parameter type of each ParamSpec kind.
TYPES = {'float': ParameterType.PARAMETER_DOUBLE, 'int': ParameterType.PARAMETER_INTEGER,
         'bool': ParameterType.PARAMETER_BOOL, 'str': ParameterType.PARAMETER_STRING,
         'choice': ParameterType.PARAMETER_STRING}
#: Python type a value of each kind is declared with (a float row's default 5000 is 5000.0:
#: rclpy takes the declared type from the value).
PYTHON_TYPES = {'float': float, 'int': int, 'bool': bool, 'str': str, 'choice': str}


#: Ends of a range where the row has no bound (ROS ranges need finite values).
FLOAT_LIMITS = (-sys.float_info.max, sys.float_info.max)
INT_LIMITS = (-2 ** 63, 2 ** 63 - 1)


def value_range(spec):
    """Return the inclusive (from, to) of a row's range, or None (not a number, unbounded)."""
    if spec.kind not in ('float', 'int') or (spec.low is None and spec.high is None):
        return None
    limits = FLOAT_LIMITS if spec.kind == 'float' else INT_LIMITS
    kind = PYTHON_TYPES[spec.kind]
    return (limits[0] if spec.low is None else kind(spec.low),
            limits[1] if spec.high is None else kind(spec.high))


def descriptor(spec, ranged=True):
    """
    Build the ParameterDescriptor of a spec row: description, read_only, type and range.

    ``ranged`` False leaves the range out and read_only false (the declaration's first step,
    see the module docstring).
    """
    text = f'{spec.description}; allowed: {spec.allowed()}'
    if spec.inherit:
        text += f"; starts from the gear-pair file's {spec.inherit}"
    desc = ParameterDescriptor(description=text, read_only=spec.read_only and ranged,
                               type=TYPES[spec.kind])
    bounds = value_range(spec) if ranged else None
    if bounds is not None and spec.kind == 'float':
        desc.floating_point_range = [FloatingPointRange(from_value=bounds[0],
                                                        to_value=bounds[1], step=0.0)]
    elif bounds is not None:
        desc.integer_range = [IntegerRange(from_value=bounds[0], to_value=bounds[1], step=0)]
    return desc


def start_value(spec, inherited=None):
    """Return the value a row is declared with: its default, or the inherited file value."""
    if spec.inherit:
        if inherited is None or spec.inherit not in inherited:
            raise ConfigError(f'{spec.name}: starts from the gear-pair key {spec.inherit}, '
                              'which was not given')
        value = inherited[spec.inherit]
    else:
        value = spec.default
    return None if value is None else PYTHON_TYPES[spec.kind](value)


def declare(node, specs, inherited=None):
    """
    Declare every row of ``specs`` on ``node``; return their validated values by name.

    ``inherited`` maps gear-pair keys to the values rows with ``inherit`` start from.  A
    value of the wrong type (a parameter file's ``1`` for a float) or out of range raises
    :class:`ConfigError` naming the parameter and what is allowed.
    """
    values = {}
    for spec in specs:
        start = start_value(spec, inherited)
        default = Parameter.Type(TYPES[spec.kind]) if start is None else start
        try:
            node.declare_parameter(spec.name, default, descriptor(spec, ranged=False))
        except InvalidParameterTypeException as exc:
            hint = ', written with a decimal point' if spec.kind == 'float' else ''
            raise ConfigError(f'{spec.name}: wrong type ({exc}); allowed: {spec.allowed()}'
                              f'{hint}') from None
        values[spec.name] = spec.validate(node.get_parameter(spec.name).value)
        # The value passed the table, so it is inside the range: this cannot refuse it.
        node.set_descriptor(spec.name, descriptor(spec))
    return values


def validated(table, params):
    """
    Check a parameter set (rclpy Parameters) against ``table``; return [(name, value)].

    Raises :class:`ConfigError` for an empty name or a value a row refuses; parameters not
    in the table (rclpy's own, such as ``use_sim_time``) are left to rclpy and not returned.
    """
    staged = []
    for param in params:
        if not param.name:
            raise ConfigError('a parameter name must not be empty')
        spec = table.get(param.name)
        if spec is not None:
            staged.append((param.name, spec.validate(param.value)))
    return staged


def on_set_callback(table):
    """Return an on-set-parameters callback that refuses what :func:`validated` refuses."""
    def callback(params):
        try:
            validated(table, params)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    return callback
