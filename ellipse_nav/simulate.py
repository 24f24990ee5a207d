"""``simulate``: run one world headless and write its plots and trajectory.

    simulate [--world FILE] [--method elliptic|circular] [--perception ellipse|ir]
             [--out DIR] [--seed N]

Prints one JSON line (outcome, time, path length, minimum clearance and the
other metrics) on stdout and writes ``trajectory.png``, ``lyapunov.png`` and
``trajectory.csv`` into ``--out`` (default ``out/``). Exit status 0 when the
run completed (whatever its outcome), 2 on a bad world file or argument.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path


from ellipse_nav.core import simulation
from ellipse_nav.core.control import NavGains
from ellipse_nav.core.planner import ReplanOptions
from ellipse_nav.core.world import WorldError
from ellipse_nav.world_files import load_world
from ellipse_nav.resources import config_path

METHODS = {'elliptic': simulation.EllipticMethod, 'circular': simulation.CircularMethod}
CSV_COLUMNS = ('t', 'x', 'y', 'theta', 'v', 'w', 'mode', 'active', 'direction', 'V1', 'V2')


def _seconds(text: str) -> float:
    """argparse type: a finite duration > 0 [s]."""
    value = float(text)
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f'must be a finite number > 0, got {text}')
    return value


def _roam(text: str) -> float:
    """argparse type: a distance > 0 [m], ``inf`` allowed."""
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f'must be > 0 (or inf), got {text}')
    return value


def add_stuck_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--stuck-time`` and ``--stuck-roam`` (``simulate()``'s stuck rule) to ``p``."""
    p.add_argument('--stuck-time', type=_seconds, default=simulation.STUCK_TIME,
                   help='a run without progress for this long ends "stuck" [s] (default '
                        '%(default)s); progress is coming 0.02 m closer to the target than '
                        'ever, or reaching new ground (see --stuck-roam)')
    p.add_argument('--stuck-roam', type=_roam, default=simulation.STUCK_ROAM,
                   help='new ground is at least this far from every landmark of the run: '
                        'its start and each earlier new-ground point [m] (default '
                        '%(default)s; inf: the target distance alone, the rule before '
                        '2026-12-17)')


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    p = argparse.ArgumentParser(
        prog='simulate', description='Run one world headless with the elliptic (or circular) '
        'limit-cycle navigator; print a JSON line and write plots and a CSV trajectory.')
    p.add_argument('--world', type=Path, default=None,
                   help='world file (benchmark.md format); default: config/worlds/default.yaml')
    p.add_argument('--method', choices=sorted(METHODS), default='elliptic')
    p.add_argument('--perception', choices=('ellipse', 'ir'), default='ellipse',
                   help='noisy true ellipses, or simulated IR readings fitted by the tracker')
    p.add_argument('--out', type=Path, default=Path('out'),
                   help='output directory (default: out/)')
    p.add_argument('--seed', type=int, default=0, help='noise seed (default 0)')
    p.add_argument('--dt', type=float, default=0.02, help='control period [s] (default 0.02)')
    p.add_argument('--t-max', type=float, default=200.0, help='time limit [s] (default 200)')
    p.add_argument('--noise', type=float, nargs=2, metavar=('POS', 'OMEGA'), default=(0.01, 0.05),
                   help='ellipse perception noise: sigma of position/axes [m] and omega [rad]')
    p.add_argument('--no-replan', action='store_true',
                   help='without R12 (the grid plan after a stall): the reactive rules alone')
    add_stuck_arguments(p)
    return p


def write_csv(result: simulation.SimResult, path: Path, index: int = 0) -> Path:
    """Write the recorded trajectory of world ``index`` as CSV (one row per step)."""
    tr = result.trace
    n = len(tr.path(index))
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for k in range(n):
            x, y, th = tr.pose[k, index]
            w.writerow([f'{tr.t[k]:.4f}', f'{x:.6f}', f'{y:.6f}', f'{th:.6f}',
                        f'{tr.v[k, index]:.6f}', f'{tr.w[k, index]:.6f}', int(tr.mode[k, index]),
                        int(tr.active[k, index]), int(tr.direction[k, index]),
                        f'{tr.v1[k, index]:.6g}', f'{tr.v2[k, index]:.6g}'])
    return path


def main(argv=None) -> int:
    """Entry point of the ``simulate`` console script."""
    args = build_parser().parse_args(argv)
    world_file = args.world if args.world is not None else config_path('worlds', 'default.yaml')
    try:
        world = load_world(world_file)
        gains = NavGains.fitted(robot_radius=world.robot_radius,
                                target_radius=world.target_radius, margin=NavGains().margin)
        method = METHODS[args.method](gains, None if args.no_replan else ReplanOptions())
        result = simulation.simulate([world], method, dt=args.dt, t_max=args.t_max,
                                     perception=args.perception, noise=tuple(args.noise),
                                     seed=args.seed, record=True, stuck_time=args.stuck_time,
                                     stuck_roam=args.stuck_roam)
    except (WorldError, ValueError) as exc:
        print(f'simulate: error: {exc}', file=sys.stderr)
        return 2
    from ellipse_nav import plotting  # matplotlib only when there is something to draw
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    plotting.plot_trajectory(world, result, out / 'trajectory.png',
                             influence=gains.influence_growth)
    plotting.plot_lyapunov(result, out / 'lyapunov.png')
    write_csv(result, out / 'trajectory.csv')
    line = result.metrics(0)
    line.update({'world_file': str(world_file), 'seed': args.seed, 'out': str(out),
                 'stuck_time': args.stuck_time,
                 'stuck_roam': args.stuck_roam if math.isfinite(args.stuck_roam) else None})
    print(json.dumps(line))
    return 0


if __name__ == '__main__':
    sys.exit(main())
