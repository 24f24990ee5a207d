"""``benchmark``: the survey of the paper, reproduced, and replays of world files.

    benchmark survey [--runs 1000 --obstacles 40 --seed 0 --noise 0.01 0.05
                      --perception ellipse|ir --methods elliptic,circular,apf,dwa
                      --out DIR --doc docs/benchmark.md]
    benchmark run WORLD.yaml ... | --worlds DIR [--methods ...] [--plot]
    benchmark report DIR [--doc docs/benchmark.md]
    benchmark scale [--batch 1 10 50 200 500] [--t-max 3]

No ROS graph is needed. Progress goes to stderr; results, speed and the
summary go to stdout and to files in DIR.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import platform
import sys
import time
from pathlib import Path

from ellipse_nav.benchmark import survey as _survey
from ellipse_nav.benchmark.worlds import (SurveyConfig, read_worlds, survey_worlds, world_paths,
                                          write_worlds)
from ellipse_nav.core.control import NavGains
from ellipse_nav.core.simulation import IR_MODEL
from ellipse_nav.core.world import WorldError
from ellipse_nav.simulate import add_stuck_arguments


def _methods(text: str) -> tuple:
    names = tuple(m.strip() for m in text.split(',') if m.strip())
    bad = [m for m in names if m not in _survey.METHODS]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f'unknown method(s) {bad or text!r}; choose from {",".join(_survey.METHODS)}')
    return names


def _positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f'must be > 0, got {value}')
    return value


def _add_run_options(p: argparse.ArgumentParser, default_methods: str) -> None:
    p.add_argument('--methods', type=_methods, default=_methods(default_methods),
                   help=f'comma-separated, from {",".join(_survey.METHODS)} (default %(default)s)')
    p.add_argument('--perception', choices=('ellipse', 'ir'), default='ellipse',
                   help='noisy true ellipses, or the IR pipeline (ray cast + WLS fit)')
    p.add_argument('--noise', type=float, nargs=2, metavar=('SIGMA_POS', 'SIGMA_OMEGA'),
                   default=(0.01, 0.05), help='ellipse-perception noise [m] [rad] (default 0.01 0.05)')
    p.add_argument('--sim-seed', type=int, default=0, help='seed of the perception noise')
    p.add_argument('--chunk', type=_positive_int, default=1000,
                   help='worlds in memory at once, stepped as one batch; a batch steps until '
                        'its last world ends, at about 4 ms a step however few run, so small '
                        'chunks are slow (default 1000)')
    p.add_argument('--jobs', type=_positive_int, default=1,
                   help='worker processes; each chunk is split over them (e.g. the number '
                        'of cores); the same results with any number')
    p.add_argument('--t-max', type=float, default=200.0, help='time limit per run [s]')
    add_stuck_arguments(p)
    p.add_argument('--oracle-grid', type=float, default=0.02, help='oracle grid pitch [m]')
    p.add_argument('--no-progress', action='store_true', help='no progress bar on stderr')
    p.add_argument('--no-replan', action='store_true',
                   help='every method without R12 (the grid plan after a stall): '
                        'the reactive layers alone')


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also used by the docs)."""
    parser = argparse.ArgumentParser(prog='benchmark', description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    s = sub.add_parser('survey', help='random worlds, every method, results + report')
    s.add_argument('--runs', type=_positive_int, default=1000, help='number of worlds')
    s.add_argument('--obstacles', type=int, default=40, help='obstacles per world')
    s.add_argument('--seed', type=int, default=0, help='seed of the worlds')
    s.add_argument('--out', type=Path, default=Path('benchmark_out'), help='output directory')
    s.add_argument('--doc', type=Path, default=None,
                   help='also write the Markdown report here (plots next to it)')
    s.add_argument('--gallery', type=int, default=8, help='failed runs shown per method')
    _add_world_options(s)
    _add_run_options(s, 'elliptic,circular,apf,dwa')
    r = sub.add_parser('run', help='run world files; one JSON line per world')
    r.add_argument('files', nargs='*', type=Path, help='world files')
    r.add_argument('--worlds', type=Path, help='a directory of *.yaml world files')
    r.add_argument('--out', type=Path, default=None, help='output directory (results, plots)')
    r.add_argument('--plot', action='store_true', help='plot each run (needs --out or writes ./)')
    _add_run_options(r, 'elliptic')
    g = sub.add_parser('report', help='regenerate the report from DIR/results.json (or from '
                                     'the results.jsonl of an unfinished run)')
    g.add_argument('dir', type=Path)
    g.add_argument('--doc', type=Path, default=None)
    g.add_argument('--gallery', type=int, default=8)
    f = sub.add_parser('shortest', help="the path ratios of DIR's survey against the oracle's "
                                       'shortest path at a finer grid pitch')
    f.add_argument('dir', type=Path)
    f.add_argument('--grid', type=float, default=0.005, help='the finer pitch [m] (default '
                   '0.005; about 1.2 s a world of the survey there)')
    f.add_argument('--jobs', type=_positive_int, default=1, help='worker processes')
    w = sub.add_parser('clearance', help="how much room beyond R_R the widest way keeps in "
                                         "each solvable world of DIR's survey a method did "
                                         'not reach')
    w.add_argument('dir', type=Path)
    w.add_argument('--grid', type=float, default=0.005, help='the oracle pitch [m] (default '
                   '0.005: the answer is bracketed within about 1 cm; 5-10 s a world)')
    w.add_argument('--guard', type=float, default=NavGains().guard_clearance,
                   help="the clearance to compare with [m] (default R9's guard_clearance, "
                        '%(default)s)')
    w.add_argument('--jobs', type=_positive_int, default=1, help='worker processes')
    c = sub.add_parser('scale', help='time per batch step against batch size: the fixed '
                                     'and the per-world cost of a survey step')
    c.add_argument('--batch', type=_positive_int, nargs='+', default=[1, 10, 50, 200, 500],
                   help='batch sizes (the first N survey worlds each)')
    c.add_argument('--t-max', type=float, default=3.0, help='simulated time per batch [s]')
    c.add_argument('--seed', type=int, default=0, help='seed of the worlds')
    c.add_argument('--method', type=_methods, default=('elliptic',), help='one method')
    return parser


def _add_world_options(p: argparse.ArgumentParser) -> None:
    """The random worlds' flags (benchmark.md's survey defaults)."""
    d = SurveyConfig()
    p.add_argument('--arena', type=float, nargs=4, default=list(d.arena),
                   metavar=('XMIN', 'XMAX', 'YMIN', 'YMAX'), help='arena [m] (default %(default)s)')
    p.add_argument('--start', type=float, nargs=2, default=list(d.start_xy), metavar=('X', 'Y'),
                   help='start [m], heading random (default %(default)s)')
    p.add_argument('--target', type=float, nargs=2, default=list(d.target_xy),
                   metavar=('X', 'Y'), help='target centre [m] (default %(default)s)')
    p.add_argument('--target-radius', type=float, default=d.target_radius,
                   help='R_T [m] (default %(default)s)')
    p.add_argument('--robot-radius', type=float, default=d.robot_radius,
                   help='R_R [m] (default %(default)s); the methods\' gains are fitted to it')
    p.add_argument('--a-range', type=float, nargs=2, default=list(d.a_range),
                   metavar=('A_MIN', 'A_MAX'), help='A ~ U[A_MIN, A_MAX] [m] (default %(default)s)')
    p.add_argument('--b-min', type=float, default=d.b_min,
                   help='B ~ U[B_MIN, A] [m] (default %(default)s)')
    p.add_argument('--keep-out', type=float, default=d.margin,
                   help='obstacles stay R_R + this from the start and the target [m] '
                        '(default %(default)s)')


def _survey_config(args) -> SurveyConfig:
    """The survey's worlds from the parsed flags (:func:`_add_world_options`)."""
    return SurveyConfig(n_obstacles=args.obstacles, arena=tuple(args.arena),
                        start_xy=tuple(args.start), target_xy=tuple(args.target),
                        target_radius=args.target_radius, robot_radius=args.robot_radius,
                        margin=args.keep_out, a_range=tuple(args.a_range), b_min=args.b_min)


def _options(args) -> _survey.SurveyOptions:
    return _survey.SurveyOptions(methods=args.methods, perception=args.perception,
                                 noise=tuple(args.noise), seed=args.sim_seed, chunk=args.chunk,
                                 t_max=args.t_max, stuck_time=args.stuck_time,
                                 stuck_roam=args.stuck_roam,
                                 oracle_h=args.oracle_grid, jobs=args.jobs,
                                 replan=not args.no_replan)


def _meta(args, options, timing, extra) -> dict:
    return {'command': 'benchmark ' + ' '.join(sys.argv[1:]), 'date': time.strftime('%Y-%m-%d %H:%M:%S'),
            'python': platform.python_version(), 'machine': platform.machine(),
            'options': {**options.__dict__, 'methods': list(options.methods),
                        # strict JSON has no inf: null is "no roam rule" (report reads it back)
                        'stuck_roam': options.stuck_roam if math.isfinite(options.stuck_roam)
                        else None},
            'parameters': _survey.method_parameters(_survey.robot_gains(options.robot),
                                                    replan=options.replan), 'timing': timing,
            'ir_model': IR_MODEL, **extra}


def print_speed(timing: dict, dt: float, out=None) -> None:
    """Print wall time, sim-s per wall-s and us per robot-step per method, and peak RSS."""
    out = sys.stdout if out is None else out
    for name, t in timing['methods'].items():
        wall = t['wall']
        rate = t['sim_seconds'] / wall if wall > 0 else float('nan')
        us = wall / t['robot_steps'] * 1e6 if t['robot_steps'] else float('nan')
        us_batch = wall / t['batch_steps'] * 1e6 if t['batch_steps'] else float('nan')
        print(f'speed {name}: {wall:.1f} s wall, {t["robot_steps"]} robot-steps, '
              f'{rate:.0f} simulated-s per wall-s, {us:.1f} us per robot-step '
              f'({us_batch / 1000:.2f} ms per batch step)', file=out)
    print(f'oracle: {timing["oracle_wall"]:.1f} s wall (cached per world in oracle_cache.jsonl)',
          file=out)
    jobs = timing.get('jobs', 1)
    workers = (f' (this process; largest of {jobs} workers {timing["worker_peak_rss_mb"]:.0f} MB)'
               if jobs > 1 and timing.get('worker_peak_rss_mb') is not None else '')
    print(f'total: {timing["wall"]:.1f} s wall with {jobs} job{"s" if jobs > 1 else ""}, '
          f'peak RSS {timing["peak_rss_mb"]:.0f} MB{workers}', file=out)


def _print_summary(summary: dict, margin: float, out=None) -> None:
    """Print the counts and each method's outcomes (``margin``: the oracle's "tight" one [m])."""
    out = sys.stdout if out is None else out
    c = summary['counts']
    large = (f', too large for the oracle\'s grid (not decided) {c["too_large"]}'
             if c.get('too_large') else '')
    print(f'worlds {c["worlds"]}: solvable {c["path"]}, no_path {c["no_path"]}, marginal '
          f'{c["marginal"]}{large}, tight (no path keeping R_R + {margin:g} m) {c["tight"]}', file=out)
    for m, s in summary['methods'].items():
        pct = (lambda x: 'n/a' if x is None else f'{100 * x:.1f}%')
        ratio = 'n/a' if s['path_ratio_mean'] is None else f'{s["path_ratio_mean"]:.3f}'
        print(f'{m}: reached {pct(s["success_all"])} of all, {pct(s["success_solvable"])} of '
              f'solvable; collisions {s["collisions"]}; path/shortest {ratio}; outcomes '
              f'{json.dumps(s["outcomes_all"])}', file=out)


def cmd_survey(args) -> int:
    """``benchmark survey``."""
    from ellipse_nav.benchmark import report
    cfg = _survey_config(args)
    options = dataclasses.replace(_options(args), robot=_survey.robot_option(
        cfg.robot_radius, cfg.target_radius))
    out = args.out
    world_dir = out / 'worlds'
    worlds = write_worlds(survey_worlds(args.runs, args.seed, cfg), world_dir,
                          replace='survey-*.yaml')
    extra = {'survey': {**cfg.__dict__, 'runs': args.runs, 'seed': args.seed}}
    timing = _survey.run(worlds, options, out, n_total=args.runs, progress=not args.no_progress,
                         world_files=lambda w: f'worlds/{w.name}.yaml',
                         meta=_meta(args, options, None, extra))
    with _after_the_runs(out):
        path = _survey.assemble(out, _meta(args, options, timing, extra))
        summary = json.loads(path.read_text())['summary']
        _print_summary(summary, options.margin)
        print_speed(timing, options.dt)
        md = report.write_report(out, doc=args.doc, gallery=args.gallery)
    print(f'results: {path}\nreport: {md}' + (f'\ndoc: {args.doc}' if args.doc else ''))
    return 0


@contextlib.contextmanager
def _after_the_runs(out: Path):
    """Turn a Ctrl-C once every run has ended into one that says what ``out`` holds."""
    try:
        yield
    except KeyboardInterrupt:
        raise _survey.Interrupted(
            f'every run had ended: {out / "results.jsonl"} holds them all; `benchmark report '
            f'{out}` writes the report from it') from None


def cmd_run(args) -> int:
    """``benchmark run``."""
    paths = list(args.files)
    if args.worlds:
        paths += world_paths(args.worlds)
    if not paths:
        print('benchmark run: give world files or --worlds DIR', file=sys.stderr)
        return 2
    worlds = list(read_worlds(paths))     # validate every file before running anything
    options = dataclasses.replace(_options(args), robot=_survey.world_robot(worlds))
    out = args.out or Path('benchmark_run')
    extra = {'files': [str(p) for p in paths]}
    timing = _survey.run(iter(worlds), options, out, n_total=len(worlds),
                         progress=not args.no_progress, world_files=None,
                         meta=_meta(args, options, None, extra))
    with _after_the_runs(out):
        for rec in _survey.iter_jsonl(out / 'results.jsonl', options.methods):
            print(json.dumps({'world': rec['world'], 'oracle': rec['oracle']['status'],
                              **{m: {k: r[k] for k in ('outcome', 'time', 'path_length',
                                                         'path_ratio', 'min_clearance')}
                                 for m, r in rec['methods'].items()}}))
        path = _survey.assemble(out, _meta(args, options, timing, extra))
        _print_summary(json.loads(path.read_text())['summary'], options.margin)
        print_speed(timing, options.dt)
    if args.plot:
        from ellipse_nav.benchmark import report
        for p in report.plot_runs(worlds, options, out / 'plots'):
            print(f'plot: {p}')
    return 0


def cmd_report(args) -> int:
    """``benchmark report``."""
    from ellipse_nav.benchmark import report
    md = report.write_report(args.dir, doc=args.doc, gallery=args.gallery)
    print(f'report: {md}' + (f'\ndoc: {args.doc}' if args.doc else ''))
    return 0


def cmd_shortest(args) -> int:
    """``benchmark shortest``: path ratios against the oracle at a finer pitch."""
    from ellipse_nav.benchmark import report
    if not (math.isfinite(args.grid) and 0.0 < args.grid):
        raise ValueError(f'--grid must be a finite pitch > 0 [m], got {args.grid}')
    tic = time.perf_counter()
    stats = report.finer_shortest(args.dir, args.grid, args.jobs)
    for name, st in stats.items():
        print(f'{name}: {st["n"]} reached runs; path/shortest mean {st["mean"]:.4f} with the '
              f"survey's shortest, {st['mean_finer']:.4f} at {args.grid:g} m (median "
              f'{st["median"]:.4f} / {st["median_finer"]:.4f}); the survey\'s shortest longer '
              f'by {100 * st["longer_mean"]:.2f} % on average, {100 * st["longer_max"]:.1f} % '
              f'at most, over 5 % in {st["longer_5pct"]} worlds')
    print(f'oracle at {args.grid:g} m: {time.perf_counter() - tic:.1f} s wall with {args.jobs} '
          f'job(s)')
    return 0


def cmd_clearance(args) -> int:
    """``benchmark clearance``: the widest way's clearance in the solvable worlds not reached."""
    from ellipse_nav.benchmark import report
    for name, value in (('--grid', args.grid), ('--guard', args.guard)):
        if not (math.isfinite(value) and 0.0 < value):
            raise ValueError(f'{name} must be a finite length > 0 [m], got {value}')
    tic = time.perf_counter()
    counts: dict = {}
    n_worlds = n_errors = 0
    for row in report.failure_clearances(args.dir, args.grid, args.jobs):
        print(json.dumps(row), flush=True)
        n_worlds += 1
        if 'error' in row:
            n_errors += 1
            continue
        lost = math.inf if row['lost'] is None else row['lost']
        kept = -math.inf if row['kept'] is None else row['kept']
        verdict = 'closed' if lost <= args.guard else 'open' if kept >= args.guard else 'undecided'
        for name in row['not_reached']:
            counts.setdefault(name, {'closed': 0, 'undecided': 0, 'open': 0})[verdict] += 1
    for name, c in counts.items():
        print(f'{name}: {sum(c.values())} solvable worlds not reached; no way keeping '
              f'{args.guard:g} m beyond R_R in {c["closed"]}, a way keeping it in {c["open"]}, '
              f'undecided at {args.grid:g} m in {c["undecided"]}')
    print(f'{n_worlds} worlds ({n_errors} the oracle could not decide), oracle at {args.grid:g} '
          f'm: {time.perf_counter() - tic:.1f} s wall with {args.jobs} job(s)')
    return 1 if n_errors else 0


def cmd_scale(args) -> int:
    """``benchmark scale``: ms per batch step for each batch size, and a straight-line fit."""
    if len(args.method) != 1:
        raise ValueError('scale times one method at a time')
    rows = _survey.batch_scaling(args.batch, args.t_max, args.seed, args.method[0])
    for size, wall, batch_steps, robot_steps in rows:
        print(f'batch {size:5d}: {wall / batch_steps * 1e3:7.2f} ms per batch step, '
              f'{wall / robot_steps * 1e6:7.1f} us per robot-step ({batch_steps} steps, '
              f'{robot_steps / batch_steps:.1f} worlds running on average)', flush=True)
    if len(set(args.batch)) >= 2:
        fixed, per_world = _survey.fit_step_cost(rows)
        print(f'fit: {fixed * 1e3:.2f} ms per batch step + {per_world * 1e6:.1f} us per '
              f'running world', flush=True)
    return 0


def main(argv=None) -> int:
    """Console entry point ``benchmark``."""
    args = build_parser().parse_args(argv)
    try:
        return {'survey': cmd_survey, 'run': cmd_run, 'report': cmd_report,
                'scale': cmd_scale, 'shortest': cmd_shortest,
                'clearance': cmd_clearance}[args.command](args)
    except (WorldError, ValueError, OSError) as exc:
        print(f'benchmark: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        kept = f'; {exc}' if isinstance(exc, _survey.Interrupted) else ''
        print(f'\nbenchmark: interrupted{kept}', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
