"""
Compiled kernels cannot go stale: an edit of any engine file reaches every cached kernel.

numba checks a cached kernel only against its own file; the engine keys its cache
directory to a hash of all engine sources (gear_dyn_ros/engine/jit.py).  The test edits
the coefficient evaluator (law.py) in a copy of the package and runs the RK4 kernels (in
rk4.py, which call it through steps.py) again with the cache that the unedited copy
filled.
"""

import json
import math
import os
from pathlib import Path
import shutil
import subprocess
import sys

from numba import config
import pytest

from gear_dyn_ros.engine import jit, rk4

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import json, gear_dyn_ros
from gear_dyn_ros.engine import GearSolver, rk4
from gear_dyn_ros.core.model import Dimensionless
solver = GearSolver(Dimensionless(damping_ratio=0.1, load=0.3), 0.7, y0=(1.5, 0.0))
solver.skip(5)
stats = rk4.run_steps.stats
print(json.dumps({'file': gear_dyn_ros.__file__, 'y': list(solver.y), 't': solver.t,
                  'hits': sum(stats.cache_hits.values()),
                  'misses': sum(stats.cache_misses.values())}))
"""


def probe(tree):
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop('NUMBA_CACHE_DIR', None)
    r = subprocess.run([sys.executable, '-c', PROBE], capture_output=True, text=True,
                       env=env, cwd=tree, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert Path(out['file']).is_relative_to(tree)
    return out


def test_engine_kernels_are_cached_under_the_source_hash_only():
    assert rk4.run_steps.stats.cache_path.startswith(jit.cache_dir())
    assert jit.source_hash() in jit.cache_dir()
    # Set only while decorating: other numba code in the process keeps the user's choice.
    assert config.CACHE_DIR == os.environ.get('NUMBA_CACHE_DIR', '')


@pytest.mark.slow
def test_an_edit_of_the_law_reaches_the_cached_kernels_that_call_it(tmp_path):
    tree = tmp_path / 'tree'
    shutil.copytree(ROOT / 'gear_dyn_ros', tree / 'gear_dyn_ros',
                    ignore=shutil.ignore_patterns('__pycache__'))
    first = probe(tree)
    assert first['misses'] > 0
    again = probe(tree)
    assert again['hits'] > 0 and again['misses'] == 0 and again['y'] == first['y']
    # Damped free decay about lam = 1.3: the state is well inside drive-side contact.
    tau = first['t']
    zeta = 0.1
    wd = math.sqrt(1 - zeta ** 2)
    decay = math.exp(-zeta * tau) * (math.cos(wd * tau) + zeta / wd * math.sin(wd * tau))
    assert first['y'][0] == pytest.approx(1.3 + 0.2 * decay, abs=1e-9)

    law = tree / 'gear_dyn_ros' / 'engine' / 'law.py'
    text = law.read_text()
    term = 'acc += coef[crow, t]'
    assert text.count(term) == 1
    law.write_text(text.replace(term, 'acc += 0.0 * coef[crow, t]'))
    edited = probe(tree)
    assert edited['misses'] > 0
    # Every coefficient of x' = A x + b evaluates to 0 now: the state stands still.
    assert edited['y'] == [1.5, 0.0] and edited['t'] == tau
