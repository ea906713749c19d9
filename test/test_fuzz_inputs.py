"""
Property-based fuzz of what the node accepts: commands, schedules, parameters, specs.

The rule under test: an input is refused with ConfigError and changes nothing, or is
accepted and the simulation then runs on with finite outputs.  Generated values include
NaN, infinities, subnormals, huge and negative numbers, wrong types and long lists.
"""

import math

from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

from gear_dyn_ros.core.config import load_config
from gear_dyn_ros.core.errors import ConfigError
from gear_dyn_ros.core.params import NODE, PHYSICAL
from gear_dyn_ros.realtime.simulation import RealtimeSimulation

CFG = load_config('nasa_12_36')
SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-70000.0, max_value=70000.0),
    st.sampled_from([0.0, -0.0, 5e-324, 1e-315, 1e-310, 1e306, -1e306, 10.0, 21.0, 60000.0]),
    st.integers(min_value=-10 ** 30, max_value=10 ** 30))
anything = st.one_of(numbers, st.booleans(), st.text(max_size=20), st.none(),
                     st.lists(st.floats(), max_size=4))


@pytest.fixture(scope='module')
def compiled():
    """Compile the kernels once for the module."""
    RealtimeSimulation(CFG, 1000.0, 537.12).warm_up()


def fresh():
    """Return a new simulation at 1000 rpm and the preset torque (kernels already compiled)."""
    return RealtimeSimulation(CFG, 1000.0, 537.12)


def snapshot(s):
    return (s.target_speed, s.torque, list(s.scheduled), dict(s.changes), s.time,
            tuple(s.solver.y))


def runs_on(s, seconds=0.02):
    """Advance a little; every output must be finite."""
    for _ in range(2):
        out = s.advance(seconds / 2)
        for a in (out.time, out.dte, out.dte_rate, out.force):
            assert np.all(np.isfinite(a))


def refused_unchanged_or_runs(call, key):
    """Call ``call(sim)`` on a fresh simulation: ConfigError naming ``key``, or it runs on."""
    sim = fresh()
    before = snapshot(sim)
    try:
        call(sim)
    except ConfigError as exc:
        assert key in str(exc)
        assert snapshot(sim) == before
    else:
        runs_on(sim)


@SETTINGS
@given(speed=numbers, torque=numbers)
def test_any_command_is_refused_unchanged_or_runs(compiled, speed, torque):
    refused_unchanged_or_runs(lambda sim: sim.command(speed, torque), 'cmd')


@SETTINGS
@given(items=st.lists(st.tuples(numbers, numbers, numbers), max_size=6))
def test_any_schedule_is_refused_unchanged_or_runs(compiled, items):
    def call(sim):
        # Finite times are taken relative to now, so that some lie ahead.
        sim.schedule([(t + sim.time if isinstance(t, float) and math.isfinite(t) else t, r, q)
                      for t, r, q in items])
    refused_unchanged_or_runs(call, 'cmd')


@SETTINGS
@given(name=st.sampled_from(['backlash', 'damping_ratio']), value=anything)
def test_any_model_parameter_is_refused_unchanged_or_runs(compiled, name, value):
    refused_unchanged_or_runs(lambda sim: sim.set_parameter(name, value), name)


@settings(max_examples=300, deadline=None)
@given(key=st.sampled_from(sorted(NODE) + sorted(PHYSICAL)), value=anything)
def test_every_spec_returns_a_value_in_range_or_refuses_with_the_key(key, value):
    spec = NODE.get(key) or PHYSICAL[key]
    try:
        got = spec.validate(value)
    except ConfigError as exc:
        assert str(exc).startswith(f'{key}: ')
        return
    if spec.kind in ('float', 'int'):
        assert math.isfinite(got)
        assert spec.low is None or got >= spec.low
        assert spec.high is None or got <= spec.high
    elif spec.kind == 'choice':
        assert got in spec.choices
