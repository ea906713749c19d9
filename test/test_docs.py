"""The README's parameter tables are generated from the one spec table; keep them in sync."""

from pathlib import Path
import re

from gear_dyn_ros.core.params import markdown_table, NODE, TABLES

README = Path(__file__).resolve().parents[1] / 'README.md'


def test_readme_parameter_tables_match_the_spec_table():
    text = README.read_text()
    for marker, table in TABLES.items():
        m = re.search(rf'<!-- params:{marker} -->\n(.*?)\n<!-- end -->', text, re.S)
        assert m, marker
        assert m.group(1) == markdown_table(table), (
            f'README table {marker} is stale; regenerate with '
            'python -m gear_dyn_ros.core.params --readme README.md')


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
    # backlash and damping_ratio start from the gear-pair file: not in the shipped file
    assert set(flat) == {k for k, spec in NODE.items() if not spec.inherit}
    for key, value in flat.items():
        spec = NODE[key]
        assert spec.validate(value) == spec.default, key
        if spec.kind == 'float':
            assert isinstance(value, float), f'{key}: write floats with a decimal point'


def test_every_parameter_table_lives_in_params_and_is_listed():
    """One table: every ParamSpec is built in core/params.py and every table is in TABLES."""
    import ast
    from gear_dyn_ros.core import params
    root = README.parent / 'gear_dyn_ros'
    outside = []
    for path in root.rglob('*.py'):
        if path == root / 'core' / 'params.py':
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, 'id', '') == 'ParamSpec':
                outside.append(f'{path.relative_to(root)}:{node.lineno}')
    assert not outside, f'ParamSpec rows built outside core/params.py: {outside}'
    tables = [v for k, v in vars(params).items() if k.isupper() and isinstance(v, dict)
              and v and all(isinstance(s, params.ParamSpec) for s in v.values())]
    listed = [id(t) for t in TABLES.values()]
    missing = [k for k, v in vars(params).items() if any(v is t for t in tables)
               and id(v) not in listed and k != 'SOLVER']
    assert not missing, f'tables missing from TABLES (and the README): {missing}'
