"""Markdown report and matplotlib plots of a survey (``DIR/results.json``)."""
from __future__ import annotations

import contextlib
import inspect
import json
import math
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ellipse_nav.benchmark.oracle import MAX_CELLS
from ellipse_nav.benchmark.survey import METHODS, SurveyOptions
from ellipse_nav.benchmark.worlds import SurveyConfig
from ellipse_nav.core.control import NavGains
from ellipse_nav.core.simulation import STUCK_TIME

OUTCOME_ORDER = ('reached', 'no_path', 'collision', 'left_arena', 'stuck', 'timeout')
OUTCOME_COLOURS = {'reached': '#2ca02c', 'no_path': '#7f7f7f', 'collision': '#d62728',
                   'left_arena': '#9467bd', 'stuck': '#ff7f0e', 'timeout': '#8c564b'}
PAPER_SUCCESS = 0.97


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _values(worlds, method, field, only_reached=True):
    out = []
    for w in worlds:
        r = w['methods'].get(method)
        if r and (not only_reached or r['outcome'] == 'reached') and r[field] is not None:
            out.append(r[field])
    return np.array(out, dtype=float)


def plot_outcomes(summary: dict, path: Path) -> Path:
    """Stacked bars: outcome shares per method, over all worlds and over solvable ones."""
    plt = _plt()
    methods = list(summary['methods'])
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.6 * len(methods) + 1.8), sharey=True)
    for ax, key, title in ((axes[0], 'outcomes_all', 'all worlds'),
                           (axes[1], 'outcomes_solvable', 'solvable worlds (oracle)')):
        for row, m in enumerate(methods):
            counts = summary['methods'][m][key]
            total = max(sum(counts.values()), 1)
            left = 0.0
            for o in OUTCOME_ORDER:
                share = counts.get(o, 0) / total * 100
                if share:
                    ax.barh(row, share, left=left, color=OUTCOME_COLOURS[o],
                            label=o if row == 0 or o not in ax.get_legend_handles_labels()[1] else None)
                    if share > 6:
                        ax.text(left + share / 2, row, f'{share:.1f}', ha='center', va='center',
                                fontsize=8, color='white')
                    left += share
        ax.axvline(PAPER_SUCCESS * 100, color='k', ls='--', lw=1)
        ax.set_xlim(0, 100)
        ax.set_xlabel('% of runs')
        ax.set_title(title)
    axes[0].set_yticks(range(len(methods)), methods)
    axes[0].invert_yaxis()
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc='lower center', ncol=len(labels), fontsize=8,
               bbox_to_anchor=(0.5, -0.02))
    fig.suptitle('Outcome per method (dashed: the paper\'s 97 %)')
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_distributions(worlds: list, methods: list, path: Path) -> Path:
    """Path-length ratio, minimum clearance and smoothness per method (reached runs)."""
    plt = _plt()
    fields = [('path_ratio', 'path length / shortest', False, True),
              ('min_clearance', 'minimum clearance [m] (all runs)', False, False),
              ('curvature_integral', 'integral of curvature^2 [1/m]', True, True),
              ('angular_acceleration_integral', 'integral of (dw/dt)^2 [rad^2/s^3]', True, True)]
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6))
    for ax, (field, label, log, reached) in zip(axes, fields):
        data = [_values(worlds, m, field, reached) for m in methods]
        data = [d if d.size else np.array([np.nan]) for d in data]
        if log:
            data = [np.maximum(d, 1e-6) for d in data]
        ax.boxplot(data, showfliers=True, flierprops={'markersize': 2})
        ax.set_xticks(range(1, len(methods) + 1), methods)
        if not any(np.isfinite(d).any() for d in data):
            ax.text(0.5, 0.5, 'no run reached', ha='center', va='center',
                    transform=ax.transAxes)
        elif log:
            ax.set_yscale('log')
        ax.set_title(label, fontsize=9)
        if field == 'path_ratio':
            ax.axhline(1.15, color='k', ls='--', lw=1)
        if field == 'min_clearance':
            ax.axhline(0.0, color='r', ls='--', lw=1)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_runs(worlds, options, out_dir: Path, labels=None) -> list:
    """Re-run worlds with recording and plot each trajectory (one PNG per world and method)."""
    plt = _plt()
    from ellipse_nav import plotting
    from ellipse_nav.benchmark.survey import make_method
    from ellipse_nav.core.simulation import simulate
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in options.methods:
        res = simulate(list(worlds), make_method(name, replan=options.replan,
                                                 robot=options.robot), dt=options.dt,
                       t_max=options.t_max, stuck_time=options.stuck_time,
                       stuck_roam=options.stuck_roam,
                       perception=options.perception, noise=tuple(options.noise),
                       seed=options.seed, record=True)
        for i, world in enumerate(worlds):
            fig, ax = plt.subplots(figsize=(5, 5))
            plotting.draw_world(ax, world, influence=world.robot_radius + NavGains().margin,
                                circular=(name == 'circular'))
            plotting.draw_path(ax, res.trace.path(i)[:, :2], res.trace.mode[:, i])
            ax.set_title(f'{world.name} {name}: {res.outcome[i]}'
                         + (f' ({labels[i]})' if labels else ''), fontsize=8)
            ax.set_aspect('equal')
            p = out_dir / f'{world.name}-{name}.png'
            fig.savefig(p, dpi=90, bbox_inches='tight')
            plt.close(fig)
            paths.append(p)
    return paths


def plot_gallery(out_dir: Path, data: dict, method: str, n: int, path: Path) -> tuple:
    """Grid of the first ``n`` failed runs of ``method``.

    Each run is drawn from the path the survey saved (its record's
    ``path_file``). Results written before paths were saved, or whose
    ``paths/`` is gone, are replayed with recording instead; a replay of
    results from older code can differ from the survey run, so each such
    panel shows both outcomes.
    """
    from ellipse_nav import plotting
    from ellipse_nav.world_files import load_world
    plt = _plt()
    failed = [w for w in data['worlds'] if w['methods'].get(method)
              and w['methods'][method]['outcome'] != 'reached' and w.get('file')]
    failed = failed[:n]
    if not failed:
        return None, []
    worlds = [load_world(out_dir / w['file']) for w in failed]
    saved = [w['methods'][method].get('path_file') for w in failed]
    if all(saved) and all((out_dir / f).is_file() for f in saved):
        paths = [np.load(out_dir / f) for f in saved]
        drawn = [(p[:, :2], p[:, 2].astype(int), None) for p in paths]
    else:
        drawn = _replay(worlds, data['meta']['options'], method)
    cols = min(4, len(worlds))
    rows = int(np.ceil(len(worlds) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.6 * rows), squeeze=False)
    for ax in axes.flat[len(worlds):]:
        ax.axis('off')
    for ax, w, rec, (xy, mode, replay) in zip(axes.flat, worlds, failed, drawn):
        plotting.draw_world(ax, w, influence=w.robot_radius + NavGains().margin,
                            circular=(method == 'circular'))
        plotting.draw_path(ax, xy, mode, lw=1.2)
        r = rec['methods'][method]
        title = f'{w.name}\n{r["outcome"]} at {r["time"]:.1f} s'
        if replay is not None:
            title = f'{w.name}\nsurvey: {r["outcome"]} at {r["time"]:.1f} s; replay: {replay}'
        ax.set_title(title, fontsize=7)
        ax.set_aspect('equal')
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path, [(w['world'], w['file'], w['methods'][method]['outcome'],
                   w['oracle']['status'], w['oracle']['margin_status']) for w in failed]


def _replay(worlds: list, opt: dict, method: str) -> list:
    """Run the worlds again with recording (results without saved paths).

    Parameters
    ----------
    worlds : list of World
    opt : dict
        The survey's options (``results.json`` meta).
    method : str

    Returns
    -------
    list of tuple
        Per world ``(xy, mode, outcome)``: path (T, 2) [m], mode codes (T',)
        and the replay's outcome name.
    """
    from ellipse_nav.benchmark.survey import make_method
    from ellipse_nav.core.simulation import simulate
    # results written before R12 existed have no 'replan' option: they ran without it
    res = simulate(worlds, make_method(method, replan=opt.get('replan', False),
                                       robot=opt.get('robot')), dt=opt['dt'],
                   t_max=opt['t_max'], stuck_time=opt.get('stuck_time', STUCK_TIME),
                   stuck_roam=_stuck_roam(opt),
                   perception=opt['perception'], noise=tuple(opt['noise']), seed=opt['seed'],
                   record=True)
    return [(res.trace.path(i)[:, :2], res.trace.mode[:, i], res.outcome[i])
            for i in range(len(worlds))]


def failure_classes(worlds: list, method: str) -> dict:
    """Every failed run of ``method`` counted by outcome and by what the oracle says of its world.

    Returns
    -------
    dict
        ``{outcome: {verdict: count}}`` over the runs not ``reached``; the
        verdict is ``'no_path'`` (the oracle found no path or could not
        decide: ``marginal``), ``'tight'`` (solvable only closer than
        R_R + the oracle's margin, or marginal with it) or ``'path'``.
    """
    out: dict = {}
    for w in worlds:
        r = w['methods'].get(method)
        if not r or r['outcome'] == 'reached':
            continue
        oracle = w['oracle']
        verdict = ('no_path' if oracle['status'] != 'path' else
                   'path' if oracle['margin_status'] == 'path' else 'tight')
        row = out.setdefault(r['outcome'], {})
        row[verdict] = row.get(verdict, 0) + 1
    return out


FAILURE_VERDICTS = ('path', 'tight', 'no_path')
"""Columns of the failure table: what the oracle says of the failed worlds."""


def _oracle_margin(meta: dict) -> float:
    """The oracle's extra clearance of the "tight" verdict [m] (0.06 in results without it)."""
    return float(meta['options'].get('margin', 0.06))


def _tight_text(meta: dict) -> str:
    """What "tight" means for the results of ``meta``, against the navigator's own Margin."""
    margin = _oracle_margin(meta)
    nav = meta.get('parameters', {}).get('elliptic', {}).get('margin')
    text = (f'"Tight": solvable for R_R but not for R_R + {margin:g} m, i.e. only through '
            f'passages narrower than 2 (R_R + {margin:g} m)')
    if nav is None or nav == margin:
        return text + ', the navigator\'s clearance.'
    return (text + f'; the navigator\'s Margin here is {nav:g} m, so it keeps R_R + {nav:g} m and '
            f'a tight world may still leave it that ({margin:g} m was its Margin when the survey '
            'was fixed; the survey worlds keep it round the start and the target, and it stays '
            'so that the worlds and verdicts of a seed stay the same).')


def _failure_table(worlds: list, methods: list, margin: float) -> list[str]:
    """Markdown lines: every failure of every method, by outcome and oracle verdict.

    ``margin``: the oracle's extra clearance of the "tight" verdict [m].
    """
    lines = ['### Every failure, by outcome and world', '',
             'Runs not reached, by what the oracle says of the world: `path` (a path keeps '
             f'R_R + {margin:g} m of clearance), `tight` (paths only closer than that, or '
             'marginal), `no_path` (unsolvable or undecided).', '',
             '| method | outcome | ' + ' | '.join(FAILURE_VERDICTS) + ' | all |',
             '|---|---|' + '---|' * (len(FAILURE_VERDICTS) + 1)]
    for m in methods:
        for outcome, row in sorted(failure_classes(worlds, m).items()):
            lines.append(f'| {m} | {outcome} | '
                         + ' | '.join(str(row.get(v, 0)) for v in FAILURE_VERDICTS)
                         + f' | {sum(row.values())} |')
    return lines + ['']


def _pct(x):
    return 'n/a' if x is None else f'{100 * x:.1f} %'


def _f(x, fmt='.3f'):
    return 'n/a' if x is None else format(x, fmt)


def paired_elongation(worlds: list) -> list:
    """Elliptic / circular path length on worlds both reached, by mean obstacle aspect B/A."""
    rows = []
    bins = [(0.0, 0.45), (0.45, 0.6), (0.6, 1.01)]
    for lo, hi in bins:
        ratios = []
        for w in worlds:
            e, c = w['methods'].get('elliptic'), w['methods'].get('circular')
            if (e and c and e['outcome'] == 'reached' and c['outcome'] == 'reached'
                    and w.get('mean_aspect') is not None and lo <= w['mean_aspect'] < hi):
                ratios.append(e['path_length'] / c['path_length'])
        rows.append((lo, hi, len(ratios), float(np.mean(ratios)) if ratios else None,
                     float(np.mean(np.array(ratios) < 1.0)) if ratios else None))
    return rows


def _regen_flags(meta: dict) -> str:
    """The run's survey flags that differ from the defaults, for the page's regenerate command.

    Everything that changes what is simulated: the worlds (``--obstacles``,
    ``--seed``), the perception and its noise (``--perception``, ``--noise``,
    ``--sim-seed``), the limits (``--t-max``, the stuck rule), the oracle's
    grid and R12 (``--no-replan``; results made before R12 ran without it).
    """
    opt, survey, d = meta['options'], meta.get('survey', {}), SurveyOptions()
    flags = []
    if survey.get('n_obstacles', 40) != 40:
        flags.append(f'--obstacles {survey["n_obstacles"]}')
    if survey.get('seed', 0) != 0:
        flags.append(f'--seed {survey["seed"]}')
    flags += _world_flags(survey)
    if opt['perception'] != 'ellipse':
        flags.append(f'--perception {opt["perception"]}')
    if tuple(opt['noise']) != tuple(d.noise):
        flags.append(f'--noise {opt["noise"][0]:g} {opt["noise"][1]:g}')
    if opt['seed'] != d.seed:
        flags.append(f'--sim-seed {opt["seed"]}')
    if opt['t_max'] != d.t_max:
        flags.append(f'--t-max {opt["t_max"]:g}')
    if opt.get('stuck_time', STUCK_TIME) != d.stuck_time:
        flags.append(f'--stuck-time {opt.get("stuck_time", STUCK_TIME):g}')
    if _stuck_roam(opt) != d.stuck_roam:
        flags.append(f'--stuck-roam {_stuck_roam(opt):g}')
    if opt.get('oracle_h', d.oracle_h) != d.oracle_h:
        flags.append(f'--oracle-grid {opt["oracle_h"]:g}')
    if not opt.get('replan', False):
        flags.append('--no-replan')
    return ''.join(f' {f}' for f in flags)


WORLD_FLAGS = (('arena', '--arena'), ('start_xy', '--start'), ('target_xy', '--target'),
               ('target_radius', '--target-radius'), ('robot_radius', '--robot-radius'),
               ('a_range', '--a-range'), ('b_min', '--b-min'), ('margin', '--keep-out'))
"""``SurveyConfig`` fields and the ``benchmark survey`` flags that set them."""


def _world_flags(survey: dict) -> list[str]:
    """The world flags of a survey's ``meta['survey']`` that differ from ``SurveyConfig()``."""
    default = SurveyConfig()
    flags = []
    for field, flag in WORLD_FLAGS:
        if field not in survey:                  # results made before the flags: the defaults
            continue
        value, d = survey[field], getattr(default, field)
        if np.ndim(d) == 0 and float(value) != d:
            flags.append(f'{flag} {_exact(value)}')
        elif np.ndim(d) and [float(v) for v in value] != [float(v) for v in d]:
            flags.append(f'{flag} ' + ' '.join(_exact(v) for v in value))
    return flags


def _exact(value: float) -> str:
    """``value`` in the fewest digits that read back as the same float (``2`` for 2.0)."""
    text = repr(float(value))
    return text[:-2] if text.endswith('.0') else text


def _stuck_roam(opt: dict) -> float:
    """The run's ``stuck_roam`` [m]: None (strict JSON's inf) and results made before it: inf."""
    roam = opt.get('stuck_roam')
    return float('inf') if roam is None else float(roam)


def _stuck_text(opt: dict) -> str:
    """What counted as progress for the stuck rule of a run with options ``opt``."""
    roam = _stuck_roam(opt)
    if not math.isfinite(roam):
        return 'progress is coming 0.02 m closer to the target than ever (the distance alone)'
    return (f'progress is coming 0.02 m closer to the target than ever, or reaching new ground, '
            f'{roam} m from every landmark of the run: its start and each earlier new-ground '
            'point')


def _perception_text(opt: dict, ir_model: int = 1) -> str:
    """What the methods perceived, in words, for the report header.

    ``ir_model``: ``simulation.IR_MODEL`` of the run (results without one are 1).
    """
    if opt['perception'] != 'ir':
        return f'true ellipses with noise sigma {opt["noise"][0]} m / {opt["noise"][1]} rad'
    # the survey leaves these at simulate()'s defaults: quote them, do not copy them
    from ellipse_nav.core.simulation import simulate
    from ellipse_nav.core.tracking import KNOWN_DISTANCE
    defaults = inspect.signature(simulate).parameters
    seen, walls = ('obstacles', ', and the arena walls') if ir_model < 2 else (
        "obstacles and the arena's sides",
        f' but for those within {KNOWN_DISTANCE:g} m of the arena walls, which the methods '
        'perceive exactly')
    return (f'the 9 body IR sensors ray-cast onto the true {seen} (simulate() defaults: '
            f'{100 * defaults["ir_noise"].default:g} % reading noise, a scan every '
            f'{defaults["ir_period"].default:g} s), hit points fitted and tracked per world '
            f'(WLS ellipses){walls}')


def _oracle_text(h: float) -> str:
    """How the oracle decides and what its "shortest" is, for grid pitch ``h`` [m]."""
    return ('- Oracle: clearance field on the true obstacles (not grown semi-axes) and the '
            'arena\'s sides on a grid; an optimistic grid (free if clearance >= R_R - h/sqrt 2) '
            'that finds no path PROVES no_path, a pessimistic one (>= R_R + h sqrt5/2, '
            '16-connected moves) that finds a path PROVES a collision-free path, whose length '
            'is the "shortest" of the path ratio. That is the length of a real path, an upper '
            'bound of the optimum, so the ratio is flattering, never inflated (a run can even '
            'score below 1), but by how much is not bounded: the grid path keeps '
            f'{h * math.sqrt(5) / 2:.3f} m more than R_R of clearance and its moves add up to '
            '2.7 % in the open, and where that extra clearance closes a passage it goes round '
            '(world 19 of seed 0: 6.425 m at h = 0.02 m, 5.774 m at h = 0.005 m: at least 11 % '
            'too long). Lengths are not refined; undecided worlds are re-run at h/4 (unless that '
            f'grid would exceed {MAX_CELLS} cells), then called marginal.')


def load_results(out_dir: Path) -> dict:
    """``out_dir/results.json``, or, where it is missing, the same built from ``results.jsonl``.

    A run interrupted before it wrote ``results.json`` leaves the runs that
    had ended in ``results.jsonl``, its options on the first line; the
    returned ``meta`` then has ``timing`` None and ``partial`` (how many
    worlds and runs there are).

    Raises
    ------
    ValueError
        If neither file is there, or ``results.jsonl`` has no meta line
        (written before it had one) or no run: the message says what is
        missing.
    """
    from ellipse_nav.benchmark.survey import iter_jsonl, read_meta, summarise
    path, jsonl = out_dir / 'results.json', out_dir / 'results.jsonl'
    if path.exists():
        return json.loads(path.read_text())
    if not jsonl.exists():
        raise ValueError(f'{out_dir} holds neither results.json nor results.jsonl: no results '
                         'to report on')
    meta = read_meta(jsonl)
    if meta is None:
        raise ValueError(f'{path} is missing and {jsonl} does not name its options (no meta '
                         'line: written before 2026-12-22); run the survey again')
    methods = meta['options']['methods']
    worlds = list(iter_jsonl(jsonl, methods))
    if not worlds:
        raise ValueError(f'{path} is missing and {jsonl} holds no runs (the survey stopped '
                         'before its first run ended): nothing to report on yet')
    whole = sum(set(methods) <= set(w['methods']) for w in worlds)
    meta = {**meta, 'partial': {'worlds': len(worlds), 'whole_worlds': whole,
                                'runs': sum(len(w['methods']) for w in worlds)}}
    return {'meta': meta, 'summary': summarise(worlds, methods), 'worlds': worlds}


def _finer_verdicts(files: list, h: float) -> list:
    """Oracle verdicts ``(status, shortest)`` of world ``files`` at pitch ``h`` (a pool task)."""
    from ellipse_nav.benchmark import oracle
    from ellipse_nav.world_files import load_world
    margin = SurveyOptions().margin
    return [(r.status, r.shortest)
            for r in oracle.solve([load_world(f) for f in files], h=h, margin=margin, refine=0)]


def finer_shortest(out_dir: Path | str, h: float, jobs: int = 1) -> dict:
    """Each method's path ratio against the oracle's shortest path at a finer pitch ``h`` [m].

    The survey's shortest path is the oracle's on its grid (2 cm), an upper
    bound of the optimum that a finer grid tightens; the mean path ratio
    then rises. Only the runs that reached, in worlds whose file the
    survey wrote (``benchmark run`` results name none) and that the finer
    oracle finds a path in, count.

    Returns
    -------
    dict
        Per method: ``n``, ``mean`` and ``median`` of path / shortest with the
        survey's shortest and with the finer one, and how much longer the
        survey's shortest was (``longer_mean``, ``longer_max``, a fraction,
        and ``longer_5pct``, a count of worlds).
    """
    from concurrent.futures import ProcessPoolExecutor
    out_dir = Path(out_dir)
    worlds = [w for w in load_results(out_dir)['worlds']
              if w.get('file') and any(m['outcome'] == 'reached' for m in w['methods'].values())]
    files = [out_dir / w['file'] for w in worlds]
    batches = [files[i:i + 25] for i in range(0, len(files), 25)]
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as pool:
            done = list(pool.map(_finer_verdicts, batches, [h] * len(batches)))
    else:
        done = [_finer_verdicts(b, h) for b in batches]
    verdicts = [v for b in done for v in b]
    out = {}
    methods = sorted({m for w in worlds for m in w['methods']}, key=METHODS.index)
    for name in methods:
        rows = [(m['path_length'], m['shortest'], fine)
                for w, (status, fine) in zip(worlds, verdicts)
                for m in [w['methods'].get(name)]
                if m and m['outcome'] == 'reached' and status == 'path' and math.isfinite(fine)]
        if not rows:
            continue
        path, coarse, fine = (np.array(c, dtype=float) for c in zip(*rows))
        longer = coarse / fine - 1.0
        out[name] = {'n': len(rows), 'mean': float(np.mean(path / coarse)),
                     'median': float(np.median(path / coarse)),
                     'mean_finer': float(np.mean(path / fine)),
                     'median_finer': float(np.median(path / fine)),
                     'longer_mean': float(np.mean(longer)), 'longer_max': float(np.max(longer)),
                     'longer_5pct': int(np.sum(longer > 0.05))}
    return out


def failure_clearances(out_dir: Path | str, h: float, jobs: int = 1) -> Iterator[dict]:
    """The widest way's clearance in each solvable world of a survey that a method did not reach.

    Parameters
    ----------
    out_dir : path
        A survey's directory (worlds whose file it wrote count).
    h : float
        Grid pitch of :func:`oracle.widest_clearance` [m].
    jobs : int
        Worker processes.

    Yields
    ------
    dict
        Per world, in the survey's order, as soon as it is done: ``world``,
        ``file``, ``not_reached`` (method -> outcome), and ``kept``, ``lost``
        [m]: a path keeping ``R_R + kept`` exists and none keeping ``R_R +
        lost`` does (``None`` for minus and plus infinity, and both ``None``
        with an ``error`` where the oracle could not decide the world).
    """
    from concurrent.futures import ProcessPoolExecutor
    out_dir = Path(out_dir)
    worlds = [w for w in load_results(out_dir)['worlds']
              if w.get('file') and w['oracle']['status'] == 'path'
              and any(m['outcome'] != 'reached' for m in w['methods'].values())]
    files = [out_dir / w['file'] for w in worlds]
    with contextlib.ExitStack() as stack:
        if jobs > 1 and len(files) > 1:
            pool = stack.enter_context(ProcessPoolExecutor(jobs))
            widths = pool.map(_widest, files, [h] * len(files))
        else:
            widths = (_widest(f, h) for f in files)
        for w, (kept, lost, error) in zip(worlds, widths):
            row = {'world': w['world'], 'file': w['file'],
                   'not_reached': {k: m['outcome'] for k, m in w['methods'].items()
                                   if m['outcome'] != 'reached'},
                   'kept': kept if math.isfinite(kept) else None,
                   'lost': lost if math.isfinite(lost) else None}
            yield row if error is None else {**row, 'error': error}


def _widest(path: Path, h: float) -> tuple[float, float, str | None]:
    """:func:`oracle.widest_clearance` of the world file ``path``, and the error if any."""
    from ellipse_nav.benchmark import oracle
    from ellipse_nav.world_files import load_world
    try:
        return (*oracle.widest_clearance(load_world(path), h), None)
    except (ValueError, OSError) as exc:                 # this world only, not the others
        return math.nan, math.nan, str(exc)


def _partial_text(meta: dict) -> list[str]:
    """Report lines saying that the results are those of an unfinished run (none if finished)."""
    part = meta.get('partial')
    if part is None:
        return []
    return [f'**Not a finished run**: results.json is missing, so this page is built from '
            f'results.jsonl, which holds {part["runs"]} runs in {part["worlds"]} worlds '
            f'({part["whole_worlds"]} with every method); the run stopped before it wrote its '
            'timing.', '']


def _speed_lines(meta: dict) -> list[str]:
    """The report's speed section (a note alone where the run left no timing)."""
    timing = meta['timing']
    if timing is None:
        return ['## Speed', '', 'Not measured: the run did not finish.', '']
    lines = ['## Speed', '', '| method | wall [s] | robot-steps | simulated-s per wall-s | '
             'us per robot-step |', '|---|---|---|---|---|']
    for m, t in timing['methods'].items():
        wall = t['wall']
        lines.append(f'| {m} | {wall:.1f} | {t["robot_steps"]} | '
                     f'{t["sim_seconds"] / wall if wall else float("nan"):.0f} | '
                     f'{wall / t["robot_steps"] * 1e6 if t["robot_steps"] else float("nan"):.1f} |')
    jobs = timing.get('jobs', 1)
    workers = (f', largest of {jobs} worker processes {timing["worker_peak_rss_mb"]:.0f} MB'
               if jobs > 1 and timing.get('worker_peak_rss_mb') is not None else '')
    return lines + ['', f'Oracle: {timing["oracle_wall"]:.1f} s (0 when cached). Total '
                    f'{timing["wall"]:.1f} s with {jobs} job{"s" if jobs > 1 else ""}, peak RSS '
                    f'{timing["peak_rss_mb"]:.0f} MB{workers}.', '']


def write_report(out_dir: Path | str, doc: Path | None = None, gallery: int = 8) -> Path:
    """Write ``DIR/report.md`` and its plots; with ``doc`` also a copy there.

    With ``doc``, the plots are copied to ``<doc stem>_files/`` next to it and
    the copy links them there.
    """
    out_dir = Path(out_dir)
    data = load_results(out_dir)
    meta, summary, worlds = data['meta'], data['summary'], data['worlds']
    methods = list(summary['methods'])
    plots = out_dir / 'plots'
    plots.mkdir(parents=True, exist_ok=True)
    figs = [plot_outcomes(summary, plots / 'outcomes.png'),
            plot_distributions(worlds, methods, plots / 'distributions.png')]
    galleries = {}
    for m in methods:
        if gallery > 0:
            p, listed = plot_gallery(out_dir, data, m, gallery, plots / f'failures-{m}.png')
            if p is not None:
                figs.append(p)
                galleries[m] = (p, listed)
    lines = (_header_lines(meta, summary, methods, doc) + _success_lines(summary, methods)
             + _failure_table(worlds, methods, _oracle_margin(meta))
             + _smoothness_lines(summary, methods) + _elongation_lines(worlds, methods)
             + _speed_lines(meta) + _gallery_lines(galleries, meta) + _how_lines(meta)
             + _parameter_lines(meta, methods))
    text = '\n'.join(lines)
    md = out_dir / 'report.md'
    md.write_text(text)
    if doc is not None:
        doc = Path(doc)
        files = doc.parent / f'{doc.stem}_files'
        files.mkdir(parents=True, exist_ok=True)
        for f in figs:
            shutil.copy(f, files / Path(f).name)
        doc.write_text(text.replace('](plots/', f']({files.name}/'))
    return md


def _header_lines(meta: dict, summary: dict, methods: list[str], doc: Path | None) -> list[str]:
    """The title, the command that made the page, the worlds, perception and oracle."""
    c = summary['counts']
    opt = meta['options']
    doc_name = 'docs/benchmark.md' if doc is None else Path(doc).as_posix()
    large = (f', {c["too_large"]} not decided (their arena needs over {MAX_CELLS} grid cells)'
             if c.get('too_large') else '')
    return [
        '# Benchmark: the paper\'s 1000-world survey, reproduced',
        '',
        f'Generated by `{meta["command"]}` on {meta["date"]} (Python {meta["python"]}, '
        f'{meta["machine"]}); the spec is `shared/benchmark.md`. One command regenerates '
        f'this page: `benchmark survey --runs 1000{_regen_flags(meta)} --methods '
        f'{",".join(methods)} --out build/benchmark --doc {doc_name}` (with the run size used '
        f'here, from the command above); `benchmark report DIR --doc {doc_name}` rebuilds it '
        'from existing results.',
        '',
        *_partial_text(meta),
        f'- Worlds: {c["worlds"]} ({json.dumps(meta.get("survey", {}))})',
        f'- Perception: `{opt["perception"]}`, '
        f'{_perception_text(opt, meta.get("ir_model", 1))}, seed {opt["seed"]}; '
        f'dt {opt["dt"]} s, time limit {opt["t_max"]} s',
        '- Oracle (true robot-inflated obstacles and arena sides, '
        f'grid {opt["oracle_h"]} m bracketing): '
        f'**{c["path"]} solvable, {c["no_path"]} proven no_path, {c["marginal"]} marginal**'
        f'{large}; {c["tight"]} solvable worlds have no path keeping '
        f'R_R + {_oracle_margin(meta):g} m of clearance ("tight").',
        '',
    ]


def _success_lines(summary: dict, methods: list[str]) -> list[str]:
    """The success table, the outcome counts and the outcomes plot."""
    lines = [
        '## Success',
        '',
        '| method | reached (all) | reached (solvable) | paper | collisions | failures in tight worlds '
        '| path/shortest mean | median | p90 | min clearance [m] |',
        '|---|---|---|---|---|---|---|---|---|---|',
    ]
    for m in methods:
        s = summary['methods'][m]
        lines.append(f'| {m} | {_pct(s["success_all"])} | {_pct(s["success_solvable"])} | '
                     f'{"97 %" if m == "elliptic" else ""} | {s["collisions"]} | '
                     f'{s["failures_in_tight_worlds"]} | {_f(s["path_ratio_mean"])} | '
                     f'{_f(s["path_ratio_median"])} | {_f(s["path_ratio_p90"])} | '
                     f'{_f(s["min_clearance"], ".4f")} |')
    lines += ['', '| method | ' + ' | '.join(OUTCOME_ORDER) + ' |',
              '|---|' + '---|' * len(OUTCOME_ORDER)]
    for m in methods:
        oc = summary['methods'][m]['outcomes_all']
        lines.append(f'| {m} | ' + ' | '.join(str(oc.get(o, 0)) for o in OUTCOME_ORDER) + ' |')
    return lines + ['', '![outcomes](plots/outcomes.png)', '']


def _smoothness_lines(summary: dict, methods: list[str]) -> list[str]:
    """Time, curvature, angular acceleration and compute per method, and their plot."""
    lines = ['## Path length, clearance, smoothness', '',
             '| method | mean time to target [s] | median curvature integral [1/m] | '
             'median (dw/dt)^2 integral | compute per step [us, amortised per world] |',
             '|---|---|---|---|---|']
    for m in methods:
        s = summary['methods'][m]
        comp = s['compute_per_step_mean']
        lines.append(f'| {m} | {_f(s["time_mean"], ".1f")} | {_f(s["curvature_median"], ".2f")} | '
                     f'{_f(s["angacc_median"], ".2f")} | {_f(comp * 1e6 if comp else None, ".1f")} |')
    return lines + ['', '![distributions](plots/distributions.png)', '']


def _elongation_lines(worlds: list, methods: list[str]) -> list[str]:
    """Elliptic against circular, binned by obstacle elongation (when both ran)."""
    if not ('elliptic' in methods and 'circular' in methods):
        return []
    lines = ['### Elliptic vs circular on elongated obstacles', '',
             'Worlds both methods reached, binned by the mean obstacle aspect ratio B/A '
             '(small = elongated):', '',
             '| mean B/A | worlds | mean L_elliptic / L_circular | share where elliptic is shorter |',
             '|---|---|---|---|']
    for lo, hi, n, mean, share in paired_elongation(worlds):
        lines.append(f'| [{lo:.2f}, {min(hi, 1.0):.2f}) | {n} | {_f(mean)} | {_pct(share)} |')
    return lines + ['']


def _gallery_lines(galleries: dict, meta: dict) -> list[str]:
    """Per method, the failed runs drawn and their gallery plot."""
    if not galleries:
        return []
    lines = ['## Failed runs', '']
    for m, (p, listed) in galleries.items():
        lines += [f'### {m}', '', '| world | outcome | oracle | oracle with '
                  f'R_R + {_oracle_margin(meta):g} m |',
                  '|---|---|---|---|']
        lines += [f'| `{f}` | {o} | {st} | {ms} |' for _w, f, o, st, ms in listed]
        lines += ['', f'![failures {m}](plots/{p.name})', '']
    return lines


def _how_lines(meta: dict) -> list[str]:
    """How the outcomes, the oracle, the shared noise and the speed are defined."""
    opt = meta['options']
    return ['## How the numbers are made', '',
            '- Outcomes: `reached` (axle centre within R_T of the target), `collision` (the robot '
            'disc touches a TRUE obstacle, true point-ellipse distance), `left_arena` (the robot '
            f'disc crosses a side of the arena, a wall of the room), `stuck` (no progress in {opt.get("stuck_time", STUCK_TIME)} s: '
            f'{_stuck_text(opt)}), `timeout`; a failure in '
            'a world the oracle proves unsolvable is `no_path` (a collision stays a collision).',
            _oracle_text(opt['oracle_h']) + ' ' + _tight_text(meta),
            '- All methods run on the same worlds, the same perception noise (one stream per '
            'world from the seed and its name, in both modes) and the same robot limits. '
            'The failure gallery draws each failed run '
            'from the path the survey saved (`paths/`); where those are missing (older '
            'results) it replays the world, and the panel shows both outcomes.',
            '- Speed: wall time of the batched simulate() calls; robot-steps = control steps '
            'summed over worlds; simulated-s per wall-s = robot-steps x dt / wall.', '']


def _parameter_lines(meta: dict, methods: list[str]) -> list[str]:
    """The parameters of every method run here (and of the robot limits)."""
    lines = ['## Method parameters', '']
    for m, params in meta['parameters'].items():
        if m in METHODS and m not in methods:
            continue                                   # a method not run here
        lines.append(f'- **{m}**: ' + ', '.join(f'{k} = {v}' for k, v in params.items()))
    return lines + ['']
