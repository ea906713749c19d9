"""
The ``gear-dyn`` command line: sweeps, single-frequency runs, re-plotting, bag repair.

Every user error (bad file, key, value, option or range) prints one line naming the problem
and exits with status 2; nothing this run wrote is removed (an output file that cannot be
rewritten is removed rather than left stale from an earlier run).  Exit status (one scheme for
every command): :data:`EXIT_OK` 0 complete, :data:`EXIT_ERROR` 2 bad input or an unusable
result (including an output file that could not be written: the message names it, and the
result file lists what was written), :data:`EXIT_PARTIAL` 3 a partial result (e.g. a sweep
stopped early on a non-finite response: every file written, marked 'partial').
"""

import argparse
import contextlib
import csv
import itertools
import json
from pathlib import Path
import re
import sys

from .calibrate import add_parser as add_calibrate_parser, cmd_calibrate
from .. import __version__
from ..core.config import list_presets, load_config, parse_override
from ..core.errors import ConfigError, GearDynError
from ..core.model import dimensionless_model
from ..core.params import SAMPLING, SOLVER
from ..core.settings import flat_settings, split_settings, WindowSettings

DEFAULT_OMEGA = (0.2, 3.5, 0.01)
#: Exit status: complete.
EXIT_OK = 0
#: Exit status: bad input (file, key, value, option, range) or an unusable result.
EXIT_ERROR = 2
#: Exit status: a partial result, written and marked 'partial' (what was computed is kept).
EXIT_PARTIAL = 3
#: Longest error line printed (longer messages are cut in the middle).
MAX_MESSAGE = 1000
ANALYZE_EPILOG = (
    'Damage is skipped, never fatal: a corrupt chunk, a cut-off end or an undecodable '
    'message is listed with its byte and log-time range in result.json ("damaged"), as are '
    'steps that could not be analyzed ("problems"); every annotation is kept '
    '("annotations"). result.json is written last; its "status" is "writing" until then. '
    f'Exit status: {EXIT_OK} complete; {EXIT_PARTIAL} partial (results written, status '
    f'"partial": damaged regions or steps skipped); {EXIT_ERROR} nothing usable (no DTE '
    'stream, no usable model configuration, no complete step, too short, unreadable) or an '
    'output file that could not be written (one line names it).')
SIMULATE_EPILOG = (
    'Continuing a branch: --from RESULT --direction up|down --at W starts from the state the '
    'sweep had when it arrived at the grid frequency nearest W (the end of the previous '
    "frequency's record window; the first frequency starts from the static equilibrium, as "
    'the sweep did) and runs its transient and record at W; W must be within half a grid '
    'step of a frequency the sweep reached. The model and every setting not given come '
    "from the result, so at a grid W the run repeats the sweep's own Poincare points. "
    'The gear-pair file may then be left out.')
ORBITS_EPILOG = (
    'Without --from-sweep the command sweeps the range up and down itself (--transient, '
    '--record per frequency) and takes every periodic point as a seed; each seed not on a '
    'branch found already is solved by Newton and continued both ways by pseudo-arclength. '
    'Writes branches.csv (branch, omega, period, dte, dte_rate, dte_min, dte_max, '
    'max_multiplier, stable), bifurcations.csv (branch, kind, omega, dte_min, dte_max, '
    'multipliers; kind: fold, period_doubling, neimark_sacker, grazing_separation, '
    'grazing_backside), result.json and the plots.')
#: simulate options that --from takes from the result when they are not given.
FROM_RESULT = ('method', 'transient', 'record', 'samples_per_mesh', 'steps_per_natural_period')


class UsageError(Exception):
    """Bad command-line usage (exit status 2)."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors raised as exceptions instead of usage dumps."""

    def error(self, message):
        raise UsageError(f'{self.prog}: error: {message}')


def _positive_int(name):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{name}: {text!r} is not an integer') from None
        spec = SOLVER[name] if name in SOLVER else SAMPLING[name]
        try:
            return spec.validate(v)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return parse


def _float(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None


def _add_window_options(p, where):
    p.add_argument('--transient', type=_positive_int('transient'), default=1000,
                   help=f'mesh periods discarded {where} (default 1000)')
    p.add_argument('--record', type=_positive_int('record'), default=200,
                   help=f'mesh periods recorded {where} (default 200)')


def _add_model_options(p, config_optional=False):
    p.add_argument('config', nargs='?' if config_optional else None,
                   help='gear-pair YAML file or preset name '
                   f'({", ".join(list_presets()) or "none found"})'
                   + ("; with --from, default: the result's" if config_optional else ''))
    p.add_argument('--set', dest='overrides', action='append', default=[],
                   metavar='KEY=VALUE', help='override a file value (dotted key, YAML value)')
    p.add_argument('--flank', choices=('forward', 'reverse'),
                   help='loaded flank (physical files; default from the sign of '
                        'pinion_speed)')
    _add_window_options(p, 'per frequency')
    p.add_argument('--method', choices=('rk4', 'dopri5'), default='rk4',
                   help='integrator (default rk4; dopri5 is the adaptive reference)')
    p.add_argument('--samples-per-mesh', type=_positive_int('samples_per_mesh'),
                   default=SAMPLING['samples_per_mesh'].default,
                   help=f"samples per mesh period (default {SAMPLING['samples_per_mesh'].default}"
                        f", at most {SAMPLING['samples_per_mesh'].high})")
    p.add_argument('--steps-per-natural-period', type=_positive_int(
        'steps_per_natural_period'), default=1024, help='RK4 steps per natural period '
        '(default 1024)')
    p.add_argument('--solver', action='append', default=[], metavar='KEY=VALUE',
                   help='any other solver setting (period_max, period_tol, rtol, atol, '
                        'min_steps_per_mesh, poincare_phase)')


def build_parser():
    """Build the argument parser of ``gear-dyn``."""
    parser = Parser(prog='gear-dyn', description='Nonlinear dynamics of a spiral bevel gear '
                    'pair with backlash (Molaie et al. 1-DOF model).')
    parser.add_argument('--version', action='version', version=f'gear-dyn {__version__}')
    sub = parser.add_subparsers(dest='command', parser_class=Parser)
    sw = sub.add_parser('sweep', help='up/down frequency sweep: tables, result file, plots')
    _add_model_options(sw)
    sw.add_argument('--out', required=True, type=Path, help='output folder')
    sw.add_argument('--omega', nargs=3, type=_float, metavar=('START', 'STOP', 'STEP'),
                    default=DEFAULT_OMEGA, help='range of W = omega_m / omega_n (default '
                    '%s %s %s)' % DEFAULT_OMEGA)
    sw.add_argument('--direction', choices=('up', 'down', 'both'), default='both')
    sw.add_argument('--grid', action='append', default=[], metavar='KEY=V1,V2,...',
                    help='also sweep every combination of these values (one sub-folder '
                         'each); repeat for a grid, e.g. --grid backlash=2e-4,4e-4 '
                         '--grid damping_ratio=0.01,0.05')
    sw.add_argument('--workers', type=int, default=None,
                    help='parallel processes (default: all cores)')
    sw.add_argument('--scheduler', default=None, metavar='ADDRESS',
                    help='run the sweeps on Dask: dask (a LocalCluster of --workers '
                    'processes here), tcp://host:8786 (an existing cluster); also processes, '
                    'serial (default: a local process pool)')
    sw.add_argument('--no-progress', action='store_true', help='no progress bar')
    sw.add_argument('--no-plots', action='store_true', help='tables and result file only')
    sw.add_argument('--orbits', action='store_true',
                    help='also continue the periodic branches the sweep reveals (as gear-dyn '
                         'orbits --from-sweep) into DIR/orbits: the unstable branches and '
                         'the folds and grazing points that explain its jumps')
    sw.add_argument('--lyapunov', action='store_true',
                    help='also the largest Lyapunov exponent per frequency and the regime '
                         '(periodic, quasi_periodic, chaotic, transient): summary.csv '
                         'columns lyapunov, lyapunov_error, regime')

    orb = sub.add_parser('orbits', help='periodic orbits: continuation of every branch a '
                         'sweep reveals, Floquet multipliers, folds, period doublings, '
                         'Neimark-Sacker and grazing points', epilog=ORBITS_EPILOG)
    _add_model_options(orb)
    orb.add_argument('--out', required=True, type=Path, help='output folder')
    orb.add_argument('--omega', nargs=3, type=_float, metavar=('START', 'STOP', 'STEP'),
                     default=DEFAULT_OMEGA, help='range of W and the initial continuation '
                     'step (default %s %s %s)' % DEFAULT_OMEGA)
    orb.add_argument('--period', type=int, default=None, metavar='P',
                     help='continue only orbits of period P (default: every period 1-8 '
                          'the seeds show)')
    orb.add_argument('--from-sweep', dest='from_sweep', type=Path, metavar='RESULT',
                     help="seed from a sweep result's periodic points (result.json, "
                          'result.npz or their folder) instead of sweeping')
    orb.add_argument('--switch-period-doubling', action='store_true',
                     help='at each period doubling also continue the period-2P branch')
    orb.add_argument('--workers', type=int, default=None,
                     help='parallel processes of the seeding sweeps (default: all cores)')
    orb.add_argument('--no-progress', action='store_true', help='no progress bar')
    orb.add_argument('--no-plots', action='store_true', help='tables and result file only')

    si = sub.add_parser('simulate', help='one frequency: time history, phase portrait, '
                        'Poincare map, spectrum', epilog=SIMULATE_EPILOG)
    _add_model_options(si, config_optional=True)
    si.add_argument('--omega', type=_float, help='W = omega_m / omega_n (from the static '
                    'equilibrium)')
    si.add_argument('--out', required=True, type=Path, help='output folder')
    si.add_argument('--from', dest='from_result', type=Path, metavar='RESULT',
                    help="start from a sweep result's state (result.json, result.npz or "
                         'their folder); needs --direction and --at')
    si.add_argument('--direction', choices=('up', 'down'),
                    help='with --from: the sweep direction whose branch to continue')
    si.add_argument('--at', type=_float, metavar='W',
                    help='with --from: the W to run at (within half a grid step of the '
                         "sweep's frequencies)")
    # Left None so that --from can tell what was given: the result's values fill the rest.
    si.set_defaults(**dict.fromkeys(FROM_RESULT))

    pl = sub.add_parser('plot', help='redraw the plots of a result file without simulating')
    pl.add_argument('result', type=Path, help='result.json, result.npz or their folder')
    pl.add_argument('--out', type=Path, help='output folder (default: beside the result)')

    an = sub.add_parser('analyze', help='analyze a sim_node bag: the same tables, result '
                        'file and plots as sweep', epilog=ANALYZE_EPILOG)
    an.add_argument('bag', type=Path, help='bare .mcap file written by sim_node')
    an.add_argument('--out', required=True, type=Path, help='output folder')
    an.add_argument('--at', type=_float, nargs='+', metavar='W',
                    help='also time history, phase portrait, Poincare map and spectrum of '
                         'the steps nearest these W')
    _add_window_options(an, 'per speed plateau (bags without markers)')
    an.add_argument('--mode', choices=('auto', 'steps', 'plateaus', 'ramp'), default='auto',
                    help="segmentation: steps (sweep_commander's step markers), plateaus "
                         '(of constant speed), ramp (Poincare points and order map along '
                         'the speed); auto (default): steps when there are markers, else a '
                         'ramp when the speed changes during at least half the time after '
                         'the start-up plateau, else plateaus')
    an.add_argument('--no-plots', action='store_true', help='tables and result file only')
    an.add_argument('--no-progress', action='store_true', help='no progress bar')

    st = sub.add_parser('study', help="reproduce a study: 'paper' runs every dynamic study "
                        "of the reference paper's section 3 and writes report.md")
    st.add_argument('name', choices=('paper',))
    st.add_argument('--out', required=True, type=Path, help='output folder')
    st.add_argument('--omega', nargs=3, type=_float, metavar=('START', 'STOP', 'STEP'),
                    default=DEFAULT_OMEGA)
    st.add_argument('--transient', type=_positive_int('transient'), default=1000)
    st.add_argument('--record', type=_positive_int('record'), default=200)
    st.add_argument('--workers', type=int, default=None)
    st.add_argument('--scheduler', default=None, metavar='ADDRESS',
                    help="the sweeps' executor, as for sweep --scheduler")

    sf = sub.add_parser('stiffness', help='static mesh stiffness: fit LTCA/FEM tables or '
                        'estimate from the gear geometry, into a gear-pair file')
    ssub = sf.add_subparsers(dest='stiffness_command', parser_class=Parser)
    fit = ssub.add_parser('fit', help='Fourier-fit LTCA/FEM tables (one per flank)')
    fit.add_argument('tables', nargs='+', type=Path, help='CSV tables with header block')
    est = ssub.add_parser('estimate', help='estimate from a bevel_geometry YAML file')
    est.add_argument('geometry', type=Path, help='bevel_geometry YAML file')
    est.add_argument('--positions', type=int, default=128, help='mesh positions per period')
    est.add_argument('--slices', type=int, default=400, help='face-width slices')
    for p in (fit, est):
        p.add_argument('--config', default='nasa_12_36', help='base gear-pair file whose '
                       'flanks are replaced (default nasa_12_36)')
        p.add_argument('--out', required=True, type=Path, help='output folder')
        p.add_argument('--energy', type=_float, default=0.999, help='fraction of the AC '
                       'energy the kept harmonics capture (default 0.999)')

    bg = sub.add_parser('bag', help='sim_node bags: reindex one cut off by SIGKILL')
    bsub = bg.add_subparsers(dest='bag_command', parser_class=Parser)
    ri = bsub.add_parser('reindex', help='write a complete MCAP file (summary, statistics, '
                         'indexes, footer) with every intact record of a bag that lacks them')
    ri.add_argument('bag', type=Path, metavar='BAG',
                    help='.mcap file, complete or cut off (never modified)')
    ri.add_argument('--out', type=Path, metavar='FILE', help='output file, must not exist '
                    '(default: <bag stem>.reindexed.mcap next to the bag)')

    add_calibrate_parser(sub)
    sub.add_parser('presets', help='list the gear-pair presets found')
    return parser


def _model(args, overrides=()):
    cfg = load_config(args.config, list(args.overrides) + list(overrides))
    try:
        model, scales = dimensionless_model(cfg, args.flank)
    except (ArithmeticError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f'{args.config}: the values give no representable model '
                          f'({type(exc).__name__}: {exc})') from None
    return cfg, model, scales


def _settings(args, base=None):
    """
    Validate every integrator, sampling and window option once; the three objects.

    ``base`` (simulate --from): the result's flat settings, for every option not given
    (None); without it an option not given takes its default.
    """
    own = {'method': args.method, 'transient': args.transient, 'record': args.record,
           'steps_per_natural_period': args.steps_per_natural_period,
           'samples_per_mesh': args.samples_per_mesh}
    settings = dict(base or {})
    settings.update({k: v for k, v in own.items() if v is not None})
    for item in args.solver:
        key, value = parse_override(item)
        if key not in SOLVER or key in own:
            raise ConfigError(f'--solver {key}: unknown or set by its own option; allowed: '
                              + ', '.join(k for k in SOLVER if k not in own))
        settings[key] = value
    return split_settings(settings)


def _solver_dict(settings):
    """Return the flat settings of result metadata (integrator, window, Poincare phase)."""
    integrator, sampling, window = settings
    return dict(flat_settings(integrator, window), poincare_phase=sampling.poincare_phase)


def _metadata(cfg, model, scales, settings, args, extra=None):
    solver = _solver_dict(settings)
    sampling = settings[1]
    meta = {'config': cfg, 'model': model.as_dict(),
            'scales': scales.as_dict() if scales else None,
            'flank': args.flank, 'solver': solver,
            'samples_per_mesh': sampling.samples_per_mesh}
    meta.update(extra or {})
    return meta


def _grid_points(specs):
    """
    Return [(label, [(key, value), ...]), ...] for every combination of --grid values.

    Each spec is KEY=V1,V2,... (or the YAML list KEY=[V1, V2]); values are read as YAML
    scalars, so 2e-4 is a number.
    """
    axes = []
    for spec in specs:
        key, sep, text = spec.partition('=')
        if sep and not text.strip().startswith('['):
            spec = f'{key}=[{text}]'  # KEY=V1,V2 is the YAML list [V1, V2]
        key, values = parse_override(spec)
        if not isinstance(values, list):
            values = [values]
        if not values:
            raise ConfigError(f'--grid {key}: no values')
        axes.append([(key, v) for v in values])
    points = []
    for combo in itertools.product(*axes):
        label = ','.join(f'{k}={v}' for k, v in combo)
        points.append((label, list(combo)))
    return points


def cmd_sweep(args):
    """Run ``gear-dyn sweep``."""
    from ..analysis import results as res
    from ..analysis.sweep import omega_grid, sweep_grid

    omegas = omega_grid(*args.omega)
    settings = _settings(args)
    if (args.lyapunov or args.orbits) and settings[0].method != 'rk4':
        raise ConfigError(f'--method: {settings[0].method!r} with --lyapunov or --orbits; '
                          'allowed: rk4 (the variational equation uses the RK4 step maps)')
    directions = ('up', 'down') if args.direction == 'both' else (args.direction,)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f'--workers: invalid value {args.workers!r}; allowed: >= 1')
    points = _grid_points(args.grid) if args.grid else [('', [])]
    models = {}
    info = {}
    for label, combo in points:
        cfg, model, scales = _model(args, combo)
        models[label] = model
        info[label] = (cfg, scales)
    args.out.mkdir(parents=True, exist_ok=True)
    with _executor(args) as executor:
        all_results = sweep_grid(models, omegas, directions, settings, workers=args.workers,
                                 progress=not args.no_progress and sys.stderr.isatty(),
                                 lyapunov=args.lyapunov, executor=executor)
    index = []
    status = EXIT_OK
    for label, results in all_results.items():
        out = args.out / _folder(label) if label else args.out
        cfg, scales = info[label]
        meta = _metadata(cfg, models[label], scales, settings, args,
                         {'omega': list(args.omega), 'grid_point': label,
                          'lyapunov': bool(args.lyapunov)})
        path = res.save_result(out, results, meta, plots=not args.no_plots,
                               title=cfg.get('name', '') + (f' [{label}]' if label else ''))
        for d, r in results.items():
            print(f'{label + ": " if label else ""}sweep {d}: {r.omega.size} frequencies in '
                  f'{r.elapsed_s:.2f} s ({r.status}{": " + r.message if r.message else ""})')
            if r.status != 'complete':
                print(f'warning: {label + ": " if label else ""}sweep {d} partial: '
                      f'{r.message}', file=sys.stderr)
                status = EXIT_PARTIAL
        index.append({'grid_point': label, 'result': str(path)})
        _print_events(out)
        if args.orbits:
            _sweep_orbits(out, models[label], results, settings, args, meta, cfg)
    if args.grid:
        res.write_file(args.out / 'grid.csv', lambda fh: _write_index(fh, index))
    print(f'results in {args.out}')
    return status


def _sweep_orbits(out, model, results, settings, args, meta, cfg):
    """``sweep --orbits``: continue the sweep's branches into ``out/orbits``."""
    from .orbits import run_orbits, save_orbits
    from ..analysis.results import physical_scales

    orbits = run_orbits(model, args.omega, results, settings)
    meta = dict(meta, from_sweep=str(out / 'result.json'))
    save_orbits(out / 'orbits', orbits, meta, results, plots=not args.no_plots,
                title=cfg.get('name', ''), scales=physical_scales(meta))
    for k, br in enumerate(orbits.branches):
        kinds = ', '.join(f'{b.kind} {b.omega:.6f}' for b in br.bifurcations)
        print(f'  branch {k} (period {br.period}): W {br.omega.min():.4f} .. '
              f'{br.omega.max():.4f}, {int((~br.stable).sum())} unstable points'
              + (f'; {kinds}' if kinds else ''))


def _write_index(fh, index):
    w = csv.DictWriter(fh, ['grid_point', 'result'])
    w.writeheader()
    w.writerows(index)


def _folder(label, limit=200):
    """Return a folder name for a grid label: no path separators or control characters."""
    name = re.sub(r'[/\\\x00-\x1f\x7f]', '_', label)[:limit]
    return '_' + name if name.startswith('.') else name


def _print_events(out):
    with open(out / 'events.csv') as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        print(f"  {r['direction']:>4} {r['kind']:<10} W {float(r['start_omega']):.4f} -> "
              f"{float(r['end_omega']):.4f}")


def _start(args):
    """Return (W, StartState or None, base settings) of ``simulate`` (see SIMULATE_EPILOG)."""
    from ..analysis.restart import start_state

    if args.from_result is None:
        if args.direction is not None or args.at is not None:
            raise UsageError('gear-dyn simulate: error: --direction and --at go with --from '
                             'RESULT')
        if args.omega is None or args.config is None:
            raise UsageError('gear-dyn simulate: error: give CONFIG --omega W, or --from '
                             'RESULT --direction up|down --at W')
        return args.omega, None, None
    if args.omega is not None:
        raise UsageError('gear-dyn simulate: error: with --from the frequency is --at W, '
                         'not --omega')
    if args.direction is None or args.at is None:
        raise UsageError('gear-dyn simulate: error: --from needs --direction up|down and '
                         '--at W')
    start = start_state(args.from_result, args.direction, args.at)
    return args.at, start, _solver_dict(start.settings) | {
        'samples_per_mesh': start.settings[1].samples_per_mesh}


def cmd_simulate(args):
    """Run ``gear-dyn simulate`` (from the static equilibrium, or --from a sweep's state)."""
    from ..analysis.restart import result_model, same_model, start_solver
    from ..analysis.results import save_single_run

    omega, start, base = _start(args)
    if start is not None and args.config is None:
        args.flank = args.flank or start.meta.get('flank')
        cfg, model, scales = result_model(start.meta, args.overrides, args.flank,
                                          start.source)
    else:
        cfg, model, scales = _model(args)
    settings = _settings(args, base)
    integrator, sampling, window = settings
    extra = {}
    if start is not None:
        print(start.describe())
        if not same_model(start.meta, model):
            print(f'warning: the model is not the one of {start.source}: its state is '
                  "another model's", file=sys.stderr)
        changed = sorted(k for k, v in _solver_dict(settings).items() if base.get(k) != v)
        if sampling.samples_per_mesh != base['samples_per_mesh']:
            changed.append('samples_per_mesh')
        if changed:
            print(f"warning: {', '.join(changed)} not the sweep's: the run does not repeat "
                  'its window', file=sys.stderr)
        extra['start'] = start.as_dict()
    solver = start_solver(model, omega, settings, start)
    try:
        solver.skip(window.transient)
        begin = (solver.y, solver.t, solver.phase_index)
        poincare, stats, samples = solver.record(window.record, samples=True)
        if integrator.method == 'rk4':
            from ..analysis.sweep import lyapunov_row
            extra['lyapunov'] = lyapunov_row(solver, samples, sampling.samples_per_mesh,
                                             window, begin)
    except (FloatingPointError, OverflowError, ZeroDivisionError) as exc:
        raise ConfigError(f'simulate: stopped at omega = {omega:.6g}: {exc}; nothing '
                          'written') from None
    meta = _metadata(cfg, model, scales, settings, args, dict(extra, exact_stats=vars(stats)))
    row = save_single_run(args.out, samples, poincare, meta, window.period_max,
                          window.period_tol)
    _print_row(omega, row)
    if 'lyapunov' in extra:
        ly = extra['lyapunov']
        print(f"largest Lyapunov exponent {ly['lyapunov']:.6g} per mesh period (error "
              f"{ly['lyapunov_error']:.2g}): {ly['regime']}")
    print(f'results in {args.out}')
    return EXIT_OK


def cmd_orbits(args):
    """Run ``gear-dyn orbits`` (see :mod:`gear_dyn_ros.app.orbits`)."""
    from .orbits import run_orbits, save_orbits
    from ..analysis.results import load_result, physical_scales
    from ..analysis.sweep import omega_grid, sweep

    omegas = omega_grid(*args.omega)
    settings = _settings(args)
    if settings[0].method != 'rk4':
        raise ConfigError(f'--method: {settings[0].method!r}; allowed: rk4 (the monodromy '
                          'matrix uses the RK4 step maps)')
    if args.period is not None and not 1 <= args.period <= 1000:
        raise ConfigError(f'--period: invalid value {args.period!r}; allowed: an integer in '
                          '[1, 1000]')
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f'--workers: invalid value {args.workers!r}; allowed: >= 1')
    cfg, model, scales = _model(args)
    extra = {'omega': list(args.omega), 'period': args.period}
    if args.from_sweep is not None:
        sweeps, smeta = load_result(args.from_sweep)
        extra['from_sweep'] = str(args.from_sweep)
        if smeta.get('model') != model.as_dict():
            print(f'warning: the model of {args.from_sweep} is not the one given: its points '
                  "are another model's", file=sys.stderr)
    else:
        sweeps = sweep(model, omegas, ('up', 'down'), settings, workers=args.workers,
                       progress=not args.no_progress and sys.stderr.isatty())
        for d, r in sweeps.items():
            print(f'seeding sweep {d}: {r.omega.size} frequencies in {r.elapsed_s:.2f} s '
                  f'({r.status})')
    extra['sweeps'] = {d: {'status': r.status, 'message': r.message,
                           'n_omega': int(r.omega.size)} for d, r in sweeps.items()}
    result = run_orbits(model, args.omega, sweeps, settings, args.period,
                        switch=args.switch_period_doubling)
    meta = _metadata(cfg, model, scales, settings, args, extra)
    path = save_orbits(args.out, result, meta, sweeps, plots=not args.no_plots,
                       title=cfg.get('name', ''), scales=physical_scales(meta))
    for k, br in enumerate(result.branches):
        print(f'branch {k}: period {br.period}, {len(br)} points, W {br.omega.min():.4f} .. '
              f'{br.omega.max():.4f}, {int((~br.stable).sum())} unstable ({br.message})')
        for b in br.bifurcations:
            print(f'  {b.kind:<18} W {b.omega:.10f}  DTE {b.point.dte_min:.4f} .. '
                  f'{b.point.dte_max:.4f}  max |mu| {b.point.max_multiplier:.6f}')
    for m in result.messages:
        print(f'warning: {one_line(m)}', file=sys.stderr)
    print(f'{len(result.branches)} branches in {result.elapsed_s:.2f} s; results in '
          f'{path.parent}')
    if not result.branches:
        print('warning: no periodic seed could be continued (see result.json)',
              file=sys.stderr)
        return EXIT_PARTIAL
    return EXIT_OK


def _print_row(omega, row):
    print(f"W = {omega:.6g}: period {row['period'] or 'none found'}, DTE "
          f"{row['dte_min']:.4f} .. {row['dte_max']:.4f}, separation "
          f"{row['frac_separation']:.1%}, backside {row['frac_backside']:.1%}")


def cmd_analyze(args):
    """Run ``gear-dyn analyze`` (exit status: see :data:`ANALYZE_EPILOG`)."""
    from ..bags.segments import analyze_bag_file, save_analysis

    window = WindowSettings(transient=args.transient, record=args.record)
    analysis = analyze_bag_file(args.bag, window=window, at=args.at or (), mode=args.mode,
                                progress=not args.no_progress and sys.stderr.isatty())
    if args.at and analysis.ramp is not None:
        raise ConfigError(f'--at {args.at[0]}: {args.bag} has no steps to pick from (a ramp)')
    for i, w in enumerate(analysis.warnings):
        if i == 20:
            print(f'warning: ... and {len(analysis.warnings) - 20} more (see result.json)',
                  file=sys.stderr)
            break
        print(f'warning: {one_line(w)}', file=sys.stderr)
    report = save_analysis(analysis, args.out, plots=not args.no_plots, title=args.bag.name)
    for line in report['lines']:
        print(line)
    for folder in report['folders']:
        _print_events(folder)
    for omega, row in report['rows']:
        _print_row(omega, row)
    print(f'results in {args.out}')
    if analysis.status != 'complete':
        print(f'warning: {args.bag}: {one_line(analysis.summary())} (exit status '
              f'{EXIT_PARTIAL})', file=sys.stderr)
        return EXIT_PARTIAL
    return EXIT_OK


def cmd_study(args):
    """Run ``gear-dyn study``."""
    from .study import run_paper_study
    from ..analysis.sweep import omega_grid

    omega_grid(*args.omega)
    with _executor(args) as executor:
        report = run_paper_study(args.out, args.workers, sys.stderr.isatty(),
                                 tuple(args.omega), args.transient, args.record,
                                 executor=executor)
    print(f'report: {report}')
    return 0


@contextlib.contextmanager
def _executor(args):
    """Yield the executor of ``--scheduler`` (None without it); close it afterwards."""
    if args.scheduler is None:
        yield None
        return
    from ..analysis.executor import make_executor
    executor = make_executor(args.scheduler, args.workers)
    try:
        yield executor
    finally:
        executor.close()


def cmd_stiffness(args):
    """Run ``gear-dyn stiffness fit|estimate``."""
    from .stiffness import estimate_from_geometry, fit_tables

    if args.stiffness_command == 'fit':
        path, records = fit_tables(args.tables, args.config, args.out, args.energy)
        for flank, record in records.items():
            fits = json.loads(record.read_text())
            for name in ('stiffness', 'transmission_error'):
                if name in fits:
                    f = fits[name]
                    print(f"{flank} {name}: mean {f['mean']:.6g}, {f['harmonics']} of "
                          f"{f['max_harmonics']} harmonics, {f['energy_fraction']:.4%} of "
                          f"the AC energy, residual RMS {f['residual_rms']:.3g}")
    elif args.stiffness_command == 'estimate':
        if args.positions < 8 or args.slices < 1:
            raise ConfigError('--positions: at least 8; --slices: at least 1')
        path, report = estimate_from_geometry(args.geometry, args.config, args.out,
                                              args.positions, args.slices, args.energy)
        for flank, r in report.items():
            e, iso = r['estimate'], r['iso10300_method_b']
            print(f"{flank}: mean K_m {e['mean_stiffness_N_per_m']:.4g} N/m (ISO 10300 "
                  f"method B {iso['mesh_stiffness_N_per_m']:.4g}), contact ratios "
                  f"{r['contact_ratio']['transverse']:.3f} / {r['contact_ratio']['face']:.3f}"
                  f", loaded pairs {e['loaded_pairs']}")
    else:
        raise UsageError('gear-dyn stiffness: error: choose fit or estimate')
    print(f'gear pair: {path}')
    return 0


def cmd_bag(args):
    """Run ``gear-dyn bag reindex``."""
    from ..bags.reindex import reindex

    if args.bag_command != 'reindex':
        raise UsageError('gear-dyn bag: error: choose reindex')
    report = reindex(args.bag, args.out)
    print('\n'.join(report.lines()))
    return 0


def cmd_plot(args):
    """Run ``gear-dyn plot``."""
    from ..analysis.plotting import save_sweep_plots
    from ..analysis.results import load_result, physical_scales

    results, meta = load_result(args.result)
    base = args.result if args.result.is_dir() else args.result.parent
    out = args.out or base
    out.mkdir(parents=True, exist_ok=True)
    config = meta.get('config')
    title = config.get('name', '') if isinstance(config, dict) else ''
    for p in save_sweep_plots(results, out, title=title, scales=physical_scales(meta)):
        print(p)
    if meta.get('status', 'complete') != 'complete':
        print(f'warning: {args.result}: the result is partial (see its status)', file=sys.stderr)
    return EXIT_OK


def one_line(message, limit=MAX_MESSAGE):
    """Return ``message`` on one line (whitespace runs joined), cut in the middle past limit."""
    text = ' '.join(str(message).split())
    if len(text) > limit:
        text = f'{text[:limit * 2 // 3]} ... {text[-limit // 4:]}'
    return text


def _os_message(exc):
    if hasattr(exc, 'note'):  # core.errors.OutputError: names the file already
        return str(exc)
    names = [str(f) for f in (exc.filename, exc.filename2) if f is not None]
    what = exc.strerror or str(exc)
    return f'{" -> ".join(names)}: {what}' if names else what


def main(argv=None):
    """Entry point of ``gear-dyn``; returns the exit status."""
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help, --version: printed, status 0
            return exc.code if isinstance(exc.code, int) else EXIT_OK
        if args.command is None:
            parser.print_help()
            return 2
        if args.command == 'presets':
            print('\n'.join(list_presets()))
            return 0
        return {'sweep': cmd_sweep, 'simulate': cmd_simulate, 'plot': cmd_plot,
                'analyze': cmd_analyze, 'study': cmd_study, 'orbits': cmd_orbits,
                'stiffness': cmd_stiffness, 'bag': cmd_bag,
                'calibrate': cmd_calibrate}[args.command](args)
    except UsageError as exc:
        print(one_line(exc), file=sys.stderr)
        return EXIT_ERROR
    except GearDynError as exc:
        if isinstance(exc, OSError):  # OutputError: names the file and what was kept
            print(f'gear-dyn: error: {one_line(_os_message(exc))}', file=sys.stderr)
        else:
            print(f'gear-dyn: error: {one_line(exc)}', file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:
        print(f'gear-dyn: error: {one_line(_os_message(exc))}', file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print('gear-dyn: interrupted', file=sys.stderr)
        return 130


def entry():
    """console_scripts wrapper."""
    sys.exit(main())


if __name__ == '__main__':
    entry()
