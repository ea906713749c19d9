"""The README's parameter tables are generated from the one spec table; keep them in sync."""

from pathlib import Path
import re

from gear_dyn_ros.core.params import COMMANDER, markdown_table, NODE, PHYSICAL

README = Path(__file__).resolve().parents[1] / 'README.md'


def test_readme_parameter_tables_match_the_spec_table():
    text = README.read_text()
    for marker, table in (('sim_node', NODE), ('physical', PHYSICAL),
                          ('sweep_commander', COMMANDER)):
        m = re.search(rf'<!-- params:{marker} -->\n(.*?)\n<!-- end -->', text, re.S)
        assert m, marker
        assert m.group(1) == markdown_table(table), (
            f'README table {marker} is stale; regenerate with python -m gear_dyn_ros.core.params')


def test_readme_starts_with_exactly_the_two_commands():
    lines = README.read_text().splitlines()
    block = lines[lines.index('```bash') + 1:lines.index('```')]
    assert [line.split('#')[0].strip() for line in block] == ['scripts/run.sh main',
                                                              'scripts/run.sh test']


def test_sim_node_yaml_holds_every_parameter_at_its_default_with_float_points():
    import yaml
    path = README.parent / 'config' / 'sim_node.yaml'
    params = yaml.safe_load(path.read_text())['/**']['ros__parameters']
    flat = {}
    for key, value in params.items():
        if isinstance(value, dict):
            flat.update({f'{key}.{k}': v for k, v in value.items()})
        else:
            flat[key] = value
    assert set(flat) == set(NODE)
    for key, value in flat.items():
        spec = NODE[key]
        assert spec.validate(value) == spec.default, key
        if spec.kind == 'float':
            assert isinstance(value, float), f'{key}: write floats with a decimal point'
