"""
Mutation check: do the tests notice plausible one-token bugs in the code they cover.

Run: ``.venv/bin/python benchmark/mutation.py [--list] [--only ID ...] [--jobs N] [--keep]``
(after ``scripts/run.sh test`` or ``main`` has built the venv).  It is not part of CI's
default run: ``scripts/run.sh test`` collects only ``test/`` (and merely lints this file);
run it by hand after changing the tests or the code the mutants below touch.  It takes
several minutes: numba compiles the kernels afresh for every mutant (about 20-40 s each).

The tracked and untracked-but-not-ignored files (``git ls-files --cached --others
--exclude-standard``, no ``__pycache__``) are copied once into a temporary snapshot.  For
each mutant (a file, an exact original text that must occur exactly once in it, its
replacement, and the tests that should notice) the snapshot is copied into a fresh tree,
the mutant is applied there, and
``python -m pytest -x -q -p no:cacheprovider -m 'not ros' TESTS`` runs in that copy with
the copy first on PYTHONPATH, an empty NUMBA_CACHE_DIR of its own and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.  A small pytest plugin loaded into every run
stops it with a usage error unless ``gear_dyn_ros`` comes from the copy (the venv has
this checkout installed editable, which must not win); before the mutants, a preflight
runs the same tests on the unmutated copy and must pass.

Outcomes: ``killed`` (pytest exit 1: a test failed; or exit 2 with a collection error
raised from the mutated file, i.e. the mutant broke the import; or a timeout),
``survived`` (exit 0), ``ERROR`` (stale mutant: the original text is not in the file
exactly once; none of its test files exists; any other pytest exit code).  A listed test
file that does not exist is skipped with a warning.  The kill rate counts killed and
survived mutants only; errors are reported apart.

Exit status: 0 when every mutant run is killed, 1 otherwise, 2 when the preflight fails.
"""

import argparse
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
GUARD_ENV = 'GEAR_DYN_MUTATION_TREE'
GUARD_PLUGIN = '_gear_dyn_mutation_guard'
GUARD_SOURCE = '''\
"""Pytest plugin of benchmark/mutation.py: fail unless gear_dyn_ros comes from the copy."""

import importlib.util
import os
import sys

import pytest


def _inside(path):
    tree = os.path.realpath(os.environ['{env}'])
    return os.path.realpath(path).startswith(tree + os.sep)


def pytest_configure(config):
    spec = importlib.util.find_spec('gear_dyn_ros')
    origin = spec.origin if spec else None
    if origin is None or not _inside(origin):
        raise pytest.UsageError('mutation guard: gear_dyn_ros would be imported from '
                                f'{{origin}}, not from the copy {{os.environ["{env}"]}}')


def pytest_sessionfinish(session, exitstatus):
    module = sys.modules.get('gear_dyn_ros')
    if module is not None and not _inside(module.__file__):
        print(f'\\nmutation guard: gear_dyn_ros was imported from {{module.__file__}}')
        session.exitstatus = pytest.ExitCode.USAGE_ERROR
'''.format(env=GUARD_ENV)

PHYSICS = 'test/test_physics.py'
SOLVER = 'test/test_solver_api.py'
CONFIG = 'test/test_config.py'
SWEEP = 'test/test_sweep.py'
STIFFNESS = 'test/test_stiffness.py'
BAG = 'test/test_bag_analysis.py'
REALTIME = 'test/test_realtime.py'
REFERENCE = 'test/test_reference.py'
BAG_CDR = 'test/test_bag_cdr.py'
CDR_DECODE = CONFIG + '::test_sample_stream_cdr_decodes_like_the_ros_message'
FITS = [STIFFNESS + '::test_lte_minus_ute_gives_the_known_stiffness_and_te',
        STIFFNESS + '::test_fit_recovers_the_coefficients_exactly_without_noise',
        STIFFNESS + '::test_fit_with_noise_is_within_the_stated_tolerance']


@dataclass(frozen=True)
class Mutant:
    """One plausible bug: ``original`` (exactly once in ``file``) becomes ``replacement``."""

    key: str
    file: str
    original: str
    replacement: str
    description: str
    tests: tuple


MUTANTS = (
    Mutant('M01', 'gear_dyn_ros/engine/models/gear_pair.py',
           'offset = stiffness * (te + float(s))',
           'offset = stiffness * (te + abs(float(s)))',
           'backside law u - 1 instead of u + 1',
           (PHYSICS, REFERENCE)),
    Mutant('M02', 'gear_dyn_ros/engine/law.py',
           'c, s = c * c1 - s * s1, s * c1 + c * s1',
           'c, s = c * c1 - s * s1, s * c1 - c * s1',
           'harmonic recurrence: sign of the sin terms flipped',
           (PHYSICS, SOLVER, REFERENCE, SWEEP)),
    Mutant('M03', 'gear_dyn_ros/bags/writer.py',
           "+ struct.pack('<II', 0, 2 * n))",
           "+ struct.pack('<II', 1, 2 * n))",
           'sample stream CDR data_offset 1, not 0',
           (CDR_DECODE, BAG, BAG_CDR)),
    Mutant('M04', 'gear_dyn_ros/engine/models/gear_pair.py',
           'tie_up=(1, 0)',
           'tie_up=(1, 1)',
           'tie rule: u = 1 counts as drive contact',
           (PHYSICS, SOLVER, REFERENCE)),
    Mutant('M05', 'gear_dyn_ros/engine/models/gear_pair.py',
           'fam.rhs(k, 1, 1, -damping)',
           'fam.rhs(k, 1, 1, 0.0)',
           'field: damping of the DTE rate dropped',
           (PHYSICS, REFERENCE)),
    Mutant('M06', 'gear_dyn_ros/engine/models/gear_pair.py',
           "if model.mesh_damping == 'always' else 0.0",
           'if True else 0.0',
           'separation damping ignores mesh_damping',
           (CONFIG, PHYSICS, REFERENCE, SWEEP)),
    Mutant('M07', 'gear_dyn_ros/core/model.py',
           "values['flanks']['forward' if flank == 'reverse' else 'reverse']",
           "values['flanks'][flank]",
           'opposite_flank takes the same flank',
           (CONFIG,)),
    Mutant('M08', 'gear_dyn_ros/engine/models/gear_pair.py',
           'fam.output(k, 1, damping)',
           'fam.output(k, 1, -damping)',
           'mesh force output: damping part sign flipped',
           (SOLVER, PHYSICS, REALTIME, REFERENCE)),
    Mutant('M09', 'gear_dyn_ros/engine/models/gear_pair.py',
           'fam.rhs(k, 1, 2, offset + model.load, per_omega=te_slope * damping)',
           'fam.rhs(k, 1, 2, offset + model.load + te_slope * damping)',
           'field: TE rate not scaled by W',
           (PHYSICS, REFERENCE)),
    Mutant('M10', 'gear_dyn_ros/engine/rk4.py',
           'acc[S_TIME + branch] += theta',
           'acc[S_TIME + 2 - branch] += theta',
           'crossing_step: time to the wrong branch',
           (PHYSICS, SOLVER, REFERENCE, SWEEP)),
    Mutant('M11', 'gear_dyn_ros/core/model.py',
           "values['pinion_torque'] / r_p",
           "values['pinion_torque'] / values['pinion']['pitch_radius']",
           'load uses the pitch radius, not the lever arm',
           (CONFIG,)),
    Mutant('M12', 'gear_dyn_ros/stiffness/fourier.py',
           'cos, sin = coef[1::2], coef[2::2]',
           'cos, sin = coef[2::2], coef[1::2]',
           'fit: cos and sin coefficients swapped',
           tuple(FITS)),
    Mutant('M13', 'gear_dyn_ros/stiffness/fourier.py',
           'np.searchsorted(cumulative, energy - 1e-15) + 1)',
           'np.searchsorted(cumulative, energy - 1e-15))',
           'fit: keeps one harmonic too few',
           tuple(FITS)),
    Mutant('M14', 'gear_dyn_ros/analysis/contact.py',
           'out.append((start, i - 1))',
           'out.append((start, i))',
           'runs: a run ends one index too late',
           (SWEEP, BAG)),
    Mutant('M15', 'gear_dyn_ros/analysis/contact.py',
           'd[i + 1:hi]',
           'd[i:hi]',
           'jump_rows: step counted among its neighbours',
           (SWEEP, BAG)),
    Mutant('M16', 'gear_dyn_ros/analysis/poincare.py',
           'range(1, min(period_max, n - 1) + 1)',
           'range(1, min(period_max, n - 1))',
           'response_period: period_max never tried',
           (SWEEP, BAG)),
)


@dataclass
class Outcome:
    """Result of one pytest run on a mutated (or, for the preflight, unmutated) copy."""

    mutant: Mutant
    status: str
    code: str
    first: str
    seconds: float
    output: str = ''
    tree: str = ''


def snapshot(dest):
    """
    Copy the checkout's tracked and untracked-not-ignored files into the new folder ``dest``.

    Taken once per run, so that the preflight and every mutant see the same tree even while
    the checkout is being edited; ``__pycache__`` folders are left out.
    """
    out = subprocess.run(['git', 'ls-files', '-z', '--cached', '--others', '--exclude-standard'],
                         cwd=ROOT, check=True, capture_output=True).stdout
    for name in sorted({n for n in out.decode().split('\0') if n}):
        if '__pycache__' in Path(name).parts or not (ROOT / name).is_file():
            continue
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target)


def staleness(mutant, source=ROOT):
    """Return why ``mutant`` cannot be applied to the tree ``source``, or '' when it can."""
    path = source / mutant.file
    if not path.is_file():
        return f'{mutant.file} does not exist'
    count = path.read_text().count(mutant.original)
    return '' if count == 1 else f'original text found {count} times in {mutant.file}'


def existing_tests(tests, source, warn=True):
    """Return the test files / node ids whose file exists in ``source``; warn of the others."""
    kept, missing = [], []
    for test in tests:
        kept_or_missing = kept if (source / test.split('::')[0]).is_file() else missing
        if test not in kept_or_missing:
            kept_or_missing.append(test)
    for test in missing if warn else ():
        print(f'warning: {test} does not exist; skipped', file=sys.stderr, flush=True)
    return kept


def first_failure(output):
    """Return the first FAILED/ERROR node id of pytest's short summary, or ''."""
    match = re.search(r'^(?:FAILED|ERROR) (.+?)(?: - .*)?$', output, re.MULTILINE)
    return match.group(1) if match else ''


def environment(tree, guard_dir, cache_dir):
    """Return the environment of a pytest run in ``tree``: the copy shadows this checkout."""
    env = dict(os.environ)
    for name in ('COVERAGE_PROCESS_START', 'COVERAGE_PROCESS_CONFIG', 'PYTEST_ADDOPTS'):
        env.pop(name, None)
    rest = [p for p in env.get('PYTHONPATH', '').split(os.pathsep)
            if p and Path(p).resolve() != ROOT]
    env['PYTHONPATH'] = os.pathsep.join([str(tree), str(guard_dir), *rest])
    env['NUMBA_CACHE_DIR'] = str(cache_dir)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env[GUARD_ENV] = str(tree)
    return env


def run_pytest(source, work, mutant, tests, timeout, stop_first=True):
    """Copy the tree ``source`` into ``work``, apply ``mutant`` (None: none), run ``tests``."""
    start = time.monotonic()
    tree = work / 'tree'
    guard_dir = work / 'guard'
    cache_dir = work / 'numba_cache'
    for folder in (guard_dir, cache_dir):
        folder.mkdir(parents=True)
    (guard_dir / f'{GUARD_PLUGIN}.py').write_text(GUARD_SOURCE)
    shutil.copytree(source, tree, symlinks=True)
    if mutant is not None:
        path = tree / mutant.file
        text = path.read_text()
        if text.count(mutant.original) != 1:
            return Outcome(mutant, 'ERROR', 'stale', '', time.monotonic() - start,
                           f'original text found {text.count(mutant.original)} times', str(tree))
        path.write_text(text.replace(mutant.original, mutant.replacement))
    cmd = [sys.executable, '-m', 'pytest', *(['-x'] if stop_first else []), '-q',
           '-p', 'no:cacheprovider', '-p', GUARD_PLUGIN, '-m', 'not ros', *tests]
    # A session of its own, so that a timeout also ends the test run's worker processes.
    proc = subprocess.Popen(cmd, cwd=tree, env=environment(tree, guard_dir, cache_dir),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        output, _ = proc.communicate()
        return Outcome(mutant, 'killed', 'timeout', f'(over {timeout:.0f} s)',
                       time.monotonic() - start, output, str(tree))
    rc = proc.returncode
    if rc == 0:
        status = 'survived'
    elif rc == 1:
        status = 'killed'
    elif rc == 2 and mutant is not None and mutant.file in output:
        status = 'killed'  # the mutated module failed to import during collection
    else:
        status = 'ERROR'
    return Outcome(mutant, status, str(rc), first_failure(output), time.monotonic() - start,
                   output, str(tree))


def run_mutant(top, mutant, timeout):
    """Run one mutant on the snapshot in its own folder under ``top``; returns its Outcome."""
    source = top / 'snapshot'
    reason = staleness(mutant, source)
    if reason:
        return Outcome(mutant, 'ERROR', 'stale', '', 0.0, reason)
    tests = existing_tests(mutant.tests, source, warn=False)
    if not tests:
        return Outcome(mutant, 'ERROR', 'no tests', '', 0.0, 'none of its test files exists')
    outcome = run_pytest(source, top / mutant.key, mutant, tests, timeout)
    print(f'{mutant.key}: {outcome.status} (exit {outcome.code}, {outcome.seconds:.0f} s)',
          flush=True)
    return outcome


def preflight(top, mutants, timeout):
    """Run every selected test on the unmutated copy; exit 2 loudly if anything is wrong."""
    tests = existing_tests([t for m in mutants for t in m.tests], top / 'snapshot')
    if not tests:
        return
    print(f'preflight: {len(tests)} test targets on the unmutated copy', flush=True)
    outcome = run_pytest(top / 'snapshot', top / 'preflight', None, tests, timeout,
                         stop_first=False)
    if outcome.code != '0':
        print(outcome.output[-6000:], file=sys.stderr)
        sys.exit(f'preflight FAILED (pytest exit {outcome.code}): the unmutated copy must '
                 'pass its tests, with gear_dyn_ros imported from the copy')
    print(f'preflight: passed in {outcome.seconds:.0f} s', flush=True)


def table(rows, header):
    """Format rows of strings as an aligned text table."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ['  '.join(c.ljust(w) for c, w in zip(r, widths)).rstrip()
             for r in [header, ['-' * w for w in widths], *rows]]
    return '\n'.join(lines)


def list_mutants(mutants):
    """Print the mutants, their tests and whether they still apply."""
    for m in mutants:
        reason = staleness(m)
        print(f'{m.key}  {m.file}: {m.description}' + (f'  [STALE: {reason}]' if reason else ''))
        print(f'      {m.original!r}\n   -> {m.replacement!r}')
        for test in m.tests:
            missing = '' if (ROOT / test.split('::')[0]).is_file() else '  (missing)'
            print(f'      test: {test}{missing}')


def main(argv=None):
    """Command line entry; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--list', action='store_true', help='print the mutants and exit')
    parser.add_argument('--only', nargs='+', metavar='ID', help='run only these mutants')
    parser.add_argument('--jobs', type=int, default=1, help='mutants run in parallel')
    parser.add_argument('--keep', action='store_true', help='keep the temporary trees')
    parser.add_argument('--timeout', type=float, default=1200.0,
                        help='seconds one pytest run may take (default 1200)')
    parser.add_argument('--skip-preflight-tests', action='store_true',
                        help='do not run the tests on the unmutated copy first (the '
                             'import guard still runs in every mutant)')
    args = parser.parse_args(argv)
    mutants = list(MUTANTS)
    if args.only:
        known = {m.key for m in MUTANTS}
        unknown = sorted(set(args.only) - known)
        if unknown:
            parser.error(f'unknown mutant ids: {", ".join(unknown)}')
        mutants = [m for m in MUTANTS if m.key in args.only]
    if args.list:
        list_mutants(mutants)
        return 0
    if args.jobs < 1:
        parser.error('--jobs must be >= 1')

    start = time.monotonic()
    top = Path(tempfile.mkdtemp(prefix='gear_dyn_mutation_'))
    try:
        snapshot(top / 'snapshot')
        if args.skip_preflight_tests:
            outcome = run_pytest(top / 'snapshot', top / 'preflight', None,
                                 ['--collect-only', CONFIG], args.timeout)
            if outcome.code != '0':
                print(outcome.output[-6000:], file=sys.stderr)
                sys.exit(f'preflight FAILED (pytest exit {outcome.code})')
        else:
            preflight(top, mutants, args.timeout)
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            outcomes = list(pool.map(lambda m: run_mutant(top, m, args.timeout), mutants))
    finally:
        if args.keep:
            print(f'temporary trees kept in {top}')
        else:
            shutil.rmtree(top, ignore_errors=True)

    rows = [[o.mutant.key, o.mutant.file, o.mutant.description, o.status, o.code,
             o.first or '-', f'{o.seconds:.0f}'] for o in outcomes]
    print()
    print(table(rows, ['id', 'file', 'description', 'result', 'exit', 'first failing test',
                       's']))
    for o in outcomes:
        if o.status == 'ERROR':
            print(f'\n{o.mutant.key} ERROR ({o.code}):\n{o.output[-3000:]}')
    killed = sum(o.status == 'killed' for o in outcomes)
    survived = sum(o.status == 'survived' for o in outcomes)
    errors = sum(o.status == 'ERROR' for o in outcomes)
    valid = killed + survived
    rate = f'{100.0 * killed / valid:.0f} %' if valid else 'n/a'
    print(f'\nkill rate: {killed} / {valid} ({rate}); survived: {survived}; errors: {errors}; '
          f'total {time.monotonic() - start:.0f} s')
    return 0 if killed == len(outcomes) else 1


if __name__ == '__main__':
    sys.exit(main())
