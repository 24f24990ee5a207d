"""Plots of a ``bringup --record`` run, drawn with :mod:`ellipse_nav.plotting`.

The recorded rows (ground-truth pose, mode, V1, V2 per ``sim/pose``
sample) are put into the simulator's :class:`~ellipse_nav.core.simulation.Trace`
/ :class:`~ellipse_nav.core.simulation.SimResult` for one world, so a run of
the node graph and a headless simulation give the same figures.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ellipse_nav.core import simulation as sim

MODE_CODES = {'attraction': sim.MODE_ATTRACTION, 'avoidance': sim.MODE_AVOIDANCE,
              'reached': sim.MODE_REACHED}


def rows_to_result(rows: Sequence[tuple], world: Any, outcome: str = 'reached') -> sim.SimResult:
    """Return a one-world SimResult with a Trace from monitor rows.

    Parameters
    ----------
    rows : sequence of tuples
        ``bringup_monitor.CSV_FIELDS`` rows.
    world : World
    outcome : str
        One of ``simulation.OUTCOMES`` (others are shown as ``timeout``).
    """
    data = np.array([[r[0], r[1], r[2], r[3], r[10], r[11], r[8], r[9], r[12]] for r in rows],
                    dtype=float).reshape(-1, 9)
    t = data[:, 0] - (data[0, 0] if len(data) else 0.0)
    modes = np.array([MODE_CODES.get(r[7], sim.MODE_ATTRACTION) for r in rows], dtype=int)
    n = len(t)
    trace = sim.Trace(
        t=t, pose=data[:, None, 1:4], v=data[:, None, 6], w=data[:, None, 7],
        mode=modes[:, None], active=np.full((n, 1), -1), direction=np.zeros((n, 1), dtype=int),
        v1=data[:, None, 4], v2=data[:, None, 5], obstacles=None,
        running=np.ones((n, 1), dtype=bool))
    xy = data[:, 1:3]
    length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if n > 1 else 0.0
    clearance = data[:, 8]
    code = sim.OUTCOMES.index(outcome) if outcome in sim.OUTCOMES else sim.OUTCOMES.index('timeout')
    return sim.SimResult(
        names=[world.name], method='elliptic', outcome_code=np.array([code]),
        time=np.array([mission_time(rows, t, outcome)]), path_length=np.array([length]),
        min_clearance=np.array([np.nanmin(clearance) if np.any(np.isfinite(clearance))
                                else math.inf]),
        curvature_integral=np.array([math.nan]),
        angular_acceleration_integral=np.array([math.nan]),
        compute_time=np.array([math.nan]), steps=np.array([n]),
        final_pose=data[-1:, 1:4] if n else np.zeros((1, 3)), trace=trace,
        perception='camera+IR (node graph)')


def mission_time(rows: Sequence[tuple], t: np.ndarray, outcome: str) -> float:
    """Seconds from the first driving mode to the end, as in bringup's JSON line.

    The clock starts at the first ``attraction``/``avoidance`` row (before it
    the nodes are still starting) and stops at the first ``reached`` row
    after it when the outcome is ``reached``, else at the last row. NaN
    without rows.
    """
    if len(t) == 0:
        return math.nan
    driving = [i for i, r in enumerate(rows) if r[7] in ('attraction', 'avoidance')]
    start = driving[0] if driving else 0
    end = len(t) - 1
    if outcome == 'reached':
        end = next((i for i in range(start, len(t)) if rows[i][7] == 'reached'), end)
    return float(t[end] - t[start])


PLOT_BORDER = 0.3
"""[m] room round the estimated path and the perceived obstacles in a real robot's plot."""


def perceived_world(rows: Sequence[tuple], obstacles: np.ndarray, keys: Sequence[tuple],
                    goal: np.ndarray, robot_radius: float, target_radius: float) -> Any:
    """The world a real robot's run is drawn in: its estimated path, the obstacles it saw.

    Parameters
    ----------
    rows : sequence of tuples
        ``bringup_monitor.CSV_FIELDS`` rows; on the real robot ``x, y, theta``
        are the estimated pose (there is no ground truth).
    obstacles : numpy.ndarray, shape (M, 5)
        The last obstacle set the estimator published [m, m, m, m, rad].
    keys : sequence of (ns, id)
        Their markers' keys; the ``walls`` (a room's sides, ellipses metres
        long that would fill the plot) are left out.
    goal : numpy.ndarray, shape (2,)
        [m]; NaN if none was given.
    robot_radius, target_radius : float
        [m].

    Returns
    -------
    ellipse_nav.core.world.World
        Arena: the box round the path, the obstacles and the goal, plus
        :data:`PLOT_BORDER` (the plot's frame, not the room's walls).
    """
    from ellipse_nav.core.world import World
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 5)
    keep = np.array([ns != 'walls' for ns, _ in keys], dtype=bool).reshape(-1)
    obstacles = obstacles[keep] if len(keep) == len(obstacles) else obstacles
    xy = np.array([(r[1], r[2]) for r in rows], dtype=float).reshape(-1, 2)
    points = [xy[np.all(np.isfinite(xy), axis=1)],
              obstacles[:, :2] - obstacles[:, 2:3], obstacles[:, :2] + obstacles[:, 2:3]]
    goal = np.asarray(goal, dtype=float)
    if np.all(np.isfinite(goal)):
        points.append(goal[None])
    box = np.concatenate(points) if sum(len(p) for p in points) else np.zeros((1, 2))
    lo, hi = box.min(axis=0) - PLOT_BORDER, box.max(axis=0) + PLOT_BORDER
    start = next((np.array(r[1:4], dtype=float) for r in rows
                  if np.all(np.isfinite(r[1:4]))), np.array([*lo + PLOT_BORDER, 0.0]))
    return World(name='robot (estimated path, obstacles perceived last)',
                 arena=np.array([lo[0], hi[0], lo[1], hi[1]]), robot=start,
                 robot_radius=float(robot_radius),
                 target=goal if np.all(np.isfinite(goal)) else start[:2],
                 target_radius=float(target_radius), obstacles=obstacles,
                 velocities=np.zeros((len(obstacles), 2)))


def write_plots(directory: Path, rows: Sequence[tuple], world: Any, goal: np.ndarray,
                outcome: str = 'reached', influence: float | None = None,
                truth: bool = True) -> list[Path]:
    """Write ``trajectory.png`` and ``lyapunov.png``; return their paths.

    ``influence`` is R_R + Margin [m] of the run (dashed ellipses of
    influence); None draws none. ``truth`` False (the real robot): the rows
    hold the estimated pose, and the title says so.
    """
    from ellipse_nav import plotting
    if not rows or world is None:
        return []
    result = rows_to_result(rows, world, outcome)
    directory = Path(directory)
    title = None
    if not truth:
        m = result.metrics(0)
        title = (f'{world.name}\n{m["outcome"]} at t = {m["time"]:.1f} s, estimated path '
                 f'{m["path_length"]:.2f} m, clearance not measured (no ground truth)')
    return [
        plotting.plot_trajectory(world, result, directory / 'trajectory.png',
                                 influence=influence, title=title),
        plotting.plot_lyapunov(result, directory / 'lyapunov.png'),
    ]
