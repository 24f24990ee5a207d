"""R12 ``replan``: a grid path on the perceived obstacles once the reactive method stalls.

The limit-cycle method is reactive: in a bay walled by several obstacles
its orbits lead back in, and R10's reversals only move the robot between
the bay's wedges (README, "Extensions for dense worlds"). R12 watches the
progress towards the target; after ``after`` seconds without ``progress``
metres of it, it plans a 16-connected grid path to the target on the
obstacles perceived at that step (free cells keep ``R_R + clearance`` of
true distance, or ``R_R + min_clearance`` when no such path exists) and
hands the navigator a sub-target ``lookahead`` metres ahead along that path
(a carrot), until the rest of the path is shorter than that. The navigator
itself is unchanged: it still avoids every obstacle with its limit cycles
and R9 still guards the clearance; only its target moves. A robot that
stalls on the path (no ``progress`` along it for ``after`` seconds) plans
again from where it is.

The state is per-robot arrays except the paths themselves (a list of
points per robot). Each plan runs on a grid of its own robot (about 50 ms
for a 6 m x 6 m box at 4 cm here), so a robot's path depends on its own
inputs only, never on the other worlds of a batch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ellipse_nav.core import grid

_MOVES = np.array([(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1),
                   (1, 2), (1, -2), (-1, 2), (-1, -2), (2, 1), (2, -1), (-2, 1), (-2, -1)])
_MOVE_LENGTH = np.hypot(_MOVES[:, 0], _MOVES[:, 1])


@dataclass(frozen=True)
class ReplanOptions:
    """Settings of R12 (frozen: rebuild to change).

    Attributes
    ----------
    after : float
        Seconds without ``progress`` before a plan [s], > 0.
    progress : float
        Distance gained towards the target (or along the path) that counts
        as progress [m], >= 0.
    lookahead : float
        Distance of the sub-target ahead along the path [m], > 0.
    pitch : float
        Grid pitch [m], > 0.
    clearance : float
        True clearance a planned path keeps beyond ``R_R`` [m], >= 0.
    min_clearance : float
        The clearance of the second try, and of the cells within
        ``escape_radius`` of the robot (it may stand closer than
        ``clearance`` to what it avoids) [m], 0 <= min_clearance <= clearance.
    escape_radius : float
        [m], >= 0.
    pad : float
        The grid covers the box of robot and target grown by this [m], > 0.
    """

    after: float = 2.0
    progress: float = 0.02
    lookahead: float = 0.4
    pitch: float = 0.04
    clearance: float = 0.05
    min_clearance: float = 0.01
    escape_radius: float = 0.3
    pad: float = 1.0

    def __post_init__(self) -> None:
        ok = (self.after > 0 and self.progress >= 0 and self.lookahead > 0 and self.pitch > 0
              and 0 <= self.min_clearance <= self.clearance and self.escape_radius >= 0
              and self.pad > 0)
        if not ok or not all(math.isfinite(float(v)) for v in vars(self).values()):
            raise ValueError(f'invalid ReplanOptions: {self}')


def plan_paths(start: np.ndarray, goal: np.ndarray, obstacles: np.ndarray, valid: np.ndarray,
               robot_radius: float, options: ReplanOptions) -> list:
    """Grid paths from ``start`` to ``goal`` around perceived obstacles, one per robot.

    Parameters
    ----------
    start, goal : array_like, shape (W, 2)
        [m].
    obstacles : array_like, shape (W, N, 5)
        Perceived ellipses ``(h, k, A, B, omega)`` (true size).
    valid : array_like of bool, shape (W, N)
    robot_radius : float
        ``R_R`` [m].
    options : ReplanOptions

    Returns
    -------
    list of (numpy.ndarray of shape (P, 2) or None)
        Per robot the path's points from ``start`` to ``goal`` [m] (cell
        centres in between), or None when the grid has no path even at
        ``min_clearance``.
    """
    start, goal = np.asarray(start, float).reshape(-1, 2), np.asarray(goal, float).reshape(-1, 2)
    obstacles, valid = np.asarray(obstacles, float), np.asarray(valid, bool)
    # one robot at a time, on a grid of its own: a path never depends on the rest of the
    # batch (the survey gives the same results for any chunk and job count)
    return [_plan_one(start[i:i + 1], goal[i:i + 1], obstacles[i:i + 1], valid[i:i + 1],
                      robot_radius, options) for i in range(start.shape[0])]


def _plan_one(start, goal, obstacles, valid, robot_radius, options):
    """:func:`plan_paths` for one robot (arrays with a leading axis of 1)."""
    for clearance in (options.clearance, options.min_clearance):
        path = _plan_batch(start, goal, obstacles, valid, robot_radius, clearance, options)[0]
        if path is not None or options.min_clearance == options.clearance:
            return path
    return None


def _plan_batch(start, goal, obstacles, valid, robot_radius, clearance, options) -> list:
    """One try of :func:`plan_paths` at ``clearance``, the batch on one grid shape.

    The grid's extent is the largest of the batch, so a path depends on the
    batch: :func:`plan_paths` calls it one robot at a time.
    """
    h = options.pitch
    origin = np.minimum(start, goal) - options.pad
    extent = (np.abs(start - goal) + 2.0 * options.pad).max(axis=0)
    arena = np.array([0.0, extent[0], 0.0, extent[1]])
    local = np.array(obstacles, dtype=float)
    local[..., :2] -= origin[:, None, :]
    need = robot_radius + clearance
    field = grid.clearance_field(local, valid, arena, h, need + 2.0 * h)
    nx, ny = grid.grid_shape(arena, h)
    s_cell = grid.cell_of(start - origin, arena, h, nx, ny)
    g_cell = grid.cell_of(goal - origin, arena, h, nx, ny)
    centres = _centres(nx, ny, h)
    loose = field >= robot_radius + options.min_clearance
    free = field >= need
    for cell, radius in ((s_cell, options.escape_radius), (g_cell, 2.0 * h)):
        c = (cell[:, ::-1] + 0.5) * h                       # (W, 2) x, y of the cell centre
        near = np.hypot(centres[None, ..., 0] - c[:, None, None, 0],
                        centres[None, ..., 1] - c[:, None, None, 1]) <= radius
        free |= near & loose
    rows = np.arange(start.shape[0])
    free[rows, s_cell[:, 0], s_cell[:, 1]] = True
    free[rows, g_cell[:, 0], g_cell[:, 1]] = True
    dist = grid.grid_distances(free, g_cell, h)
    out = []
    for i in rows:
        if not np.isfinite(dist[i, s_cell[i, 0], s_cell[i, 1]]):
            out.append(None)
            continue
        cells = _descend(dist[i], s_cell[i], h)
        pts = (cells[:, ::-1] + 0.5) * h + origin[i]
        out.append(np.vstack([start[i], pts[1:-1], goal[i]]) if len(pts) > 2
                   else np.vstack([start[i], goal[i]]))
    return out


def _centres(nx: int, ny: int, h: float) -> np.ndarray:
    """Cell centres of an ``(ny, nx)`` grid at the origin, shape (ny, nx, 2) [m]."""
    x = (np.arange(nx) + 0.5) * h
    y = (np.arange(ny) + 0.5) * h
    return np.stack(np.meshgrid(x, y), -1)


def _descend(dist: np.ndarray, cell: np.ndarray, h: float) -> np.ndarray:
    """Cells ``(j, i)`` from ``cell`` down ``dist`` (16-connected) to its zero, shape (P, 2)."""
    ny, nx = dist.shape
    padded = np.full((ny + 4, nx + 4), np.inf)
    padded[2:-2, 2:-2] = dist
    cost = _MOVE_LENGTH * h
    j, i = int(cell[0]), int(cell[1])
    cells = [(j, i)]
    for _ in range(4 * (nx + ny) + 16):
        if dist[j, i] <= 0.0:
            break
        cand = padded[j + 2 + _MOVES[:, 0], i + 2 + _MOVES[:, 1]] + cost
        k = int(np.argmin(cand))
        if not cand[k] - cost[k] < dist[j, i]:
            break                                  # no lower neighbour (not on a finite field)
        j, i = j + int(_MOVES[k, 0]), i + int(_MOVES[k, 1])
        cells.append((j, i))
    return np.array(cells)


class Replanner:
    """R12's state for ``W`` robots: progress clocks and the paths being followed.

    Parameters
    ----------
    n_robots : int
    options : ReplanOptions
    robot_radius : float
        ``R_R`` [m].
    """

    def __init__(self, n_robots: int, options: ReplanOptions, robot_radius: float):
        self.options = options
        self.robot_radius = float(robot_radius)
        self.t = 0.0
        self.best = np.full(n_robots, np.inf)       # best distance to the target [m]
        self.best_t = np.zeros(n_robots)            # when it was last improved [s]
        self.paths: list = [None] * n_robots        # (P, 2) points, or None
        self.arc: list = [None] * n_robots          # (P,) arc length along the path [m]
        self.index = np.zeros(n_robots, dtype=int)  # path point reached
        self.best_arc = np.zeros(n_robots)          # farthest arc length reached [m]
        self.plans = np.zeros(n_robots, dtype=int)  # plans made so far, per robot

    def keep(self, mask: np.ndarray) -> None:
        """Forget the robots where ``mask`` is False."""
        m = np.asarray(mask, dtype=bool)
        self.best, self.best_t = self.best[m], self.best_t[m]
        self.index, self.plans, self.best_arc = self.index[m], self.plans[m], self.best_arc[m]
        keep = np.flatnonzero(m)
        self.paths = [self.paths[i] for i in keep]
        self.arc = [self.arc[i] for i in keep]

    def following(self) -> np.ndarray:
        """Which robots follow a path, shape (W,) bool."""
        return np.array([p is not None for p in self.paths], dtype=bool)

    def sub_targets(self, pose: np.ndarray, target: np.ndarray, obstacles: np.ndarray,
                    valid: np.ndarray, dt: float) -> np.ndarray:
        """The target to hand the navigator at this step, shape (W, 2) [m].

        Parameters
        ----------
        pose : array_like, shape (W, 3)
        target : array_like, shape (W, 2)
            The real targets [m].
        obstacles : array_like, shape (W, N, 5)
            Perceived at this step.
        valid : array_like of bool, shape (W, N)
        dt : float
            Time since the previous call [s].
        """
        opt = self.options
        xy = np.asarray(pose, float)[:, :2]
        target = np.asarray(target, float)
        t = self.t
        self.t += dt
        d = np.hypot(xy[:, 0] - target[:, 0], xy[:, 1] - target[:, 1])
        better = d < self.best - opt.progress
        self.best = np.where(better, d, self.best)
        self.best_t = np.where(better, t, self.best_t)
        out = target.copy()
        for i in np.flatnonzero(self.following()):
            out[i] = self._carrot(i, xy[i], target[i], t)
        stalled = np.flatnonzero(t - self.best_t >= opt.after)
        if stalled.size:
            self._plan(stalled, xy, target, obstacles, valid, t)
            for i in stalled:
                out[i] = self._carrot(i, xy[i], target[i], t) if self.paths[i] is not None \
                    else target[i]
        return out

    def _plan(self, rows, xy, target, obstacles, valid, t) -> None:
        """New paths for ``rows``; their progress clocks restart either way."""
        found = plan_paths(xy[rows], target[rows], np.asarray(obstacles)[rows],
                           np.asarray(valid)[rows], self.robot_radius, self.options)
        for i, path in zip(rows, found):
            self.plans[i] += 1
            self.best_t[i] = t
            self.paths[i] = path
            self.index[i] = 0
            self.best_arc[i] = 0.0
            self.arc[i] = None if path is None else np.concatenate(
                [[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])

    def _carrot(self, i: int, xy: np.ndarray, target: np.ndarray, t: float) -> np.ndarray:
        """Robot ``i``'s sub-target on its path; the path is dropped near its end."""
        path, arc, opt = self.paths[i], self.arc[i], self.options
        k0 = self.index[i]
        stop = int(np.searchsorted(arc, arc[k0] + 3.0 * opt.lookahead, side='right'))
        seg = path[k0:max(stop, k0 + 1)]
        k = k0 + int(np.argmin(np.hypot(seg[:, 0] - xy[0], seg[:, 1] - xy[1])))
        if arc[k] > self.best_arc[i] + opt.progress:       # progress along the path
            self.best_arc[i] = arc[k]
            self.best_t[i] = t
        self.index[i] = k
        s = arc[self.index[i]] + opt.lookahead
        if s >= arc[-1]:
            self.paths[i] = self.arc[i] = None              # the rest is in reach: the target
            self.best_t[i] = t
            return target
        j = int(np.searchsorted(arc, s))
        f = (s - arc[j - 1]) / (arc[j] - arc[j - 1])
        return path[j - 1] + f * (path[j] - path[j - 1])
