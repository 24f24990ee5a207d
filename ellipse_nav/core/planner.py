"""R12 ``replan``: a grid path on the perceived obstacles once the reactive method stalls.

The limit-cycle method is reactive: in a bay walled by several obstacles
its orbits lead back in, and R10's reversals only move the robot between
the bay's wedges (README, "Extensions for dense worlds"). R12 watches the
progress towards the target; after ``after`` seconds without ``progress``
metres of it, it plans a 16-connected grid path to the target on the
obstacles perceived at that step (free cells keep ``R_R + clearance`` of
true distance, or, when no such path exists, ``R_R + mid_clearance``, which
R9's barrier lets the robot through, then ``R_R + min_clearance``) and
hands the navigator a sub-target ``lookahead`` metres ahead along that path
(a carrot), until the rest of the path is shorter than that. The navigator
itself is unchanged: it still avoids every obstacle with its limit cycles
and R9 still guards the clearance; only its target moves. A robot that
stalls on the path (no ``progress`` along it for ``after`` seconds) plans
again from where it is. A stall since a squeeze was planned (a path made
at ``min_clearance``, which R9's barrier may not let the robot through)
makes the robot's next plans detours: the full clearance on both grid
boxes first, and never that squeeze's grid again, until it gains on the
target.

R12 is not in the paper, whose method is purely reactive: here the
limit-cycle controller becomes the local layer under a path planned only
when it stalls.

The state is per-robot arrays except the paths themselves (a list of
points per robot). Each new grid is made for one robot (15-65 ms for a
6 m x 6 m box at 4 cm on the development machine) and reused while the
target and the obstacles stay the same (``ReplanOptions.reuse``), so a
robot's path depends on its own inputs only, never on the other worlds of a
batch. ``make_grid`` lets a caller (the node) make the grid elsewhere.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ellipse_nav.core import grid

_MOVES = np.array([(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1),
                   (1, 2), (1, -2), (-1, 2), (-1, -2), (2, 1), (2, -1), (-2, 1), (-2, -1)])
_MOVE_LENGTH = np.hypot(_MOVES[:, 0], _MOVES[:, 1])

MAX_CELLS = 400
"""Cells along the longer side of a grid at most (a 16 m box at 4 cm); beyond, coarser cells."""

DETOUR_ESCAPE = 1.5
"""A detour's ``escape_radius`` is at most this many ``pitch``: the start's own cells."""

REUSE_TOLERANCE = 0.05
"""[m]: an obstacle whose centre and semi-axes are this close to one a grid was made for
is that obstacle again (five noise sigmas of the survey's perception)."""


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
    mid_clearance : float
        The clearance of the second try [m], min_clearance <= mid_clearance
        <= clearance: R9's ``guard_clearance`` (3 cm) with room for the
        perception noise (sigma 1 cm in the survey), so that the robot's
        barrier lets it through a passage that fails the first try (equal to
        either bound: no such try).
    min_clearance : float
        The clearance of the last try, and of the cells within
        ``escape_radius`` of the robot (it may stand closer than
        ``clearance`` to what it avoids) [m], 0 <= min_clearance <= clearance.
        A path made at it is a squeeze (:attr:`GoalField.squeeze`): R9's
        barrier may hold the robot in it.
    escape_radius : float
        [m], >= 0.
    pad : float
        The grid covers the box of robot and target grown by this, or
        (where no path passes there) the box of robot, target and obstacle
        centres grown by this [m], > 0.
    reuse : float
        A robot that stalls off its path reuses its last grid distances if
        they are younger than this [s] and were made for the same target and
        for every obstacle perceived now (each within ``REUSE_TOLERANCE`` of
        one of them, as the same obstacle seen again with noise); a stall on
        a path plans afresh (with the noise of that step: a passage closed
        in one draw may be open in the next), and so does a start the old
        grid cannot serve, unless that grid was made from there and had no
        path either. >= 0 (0: always plan afresh).
    """

    after: float = 2.0
    progress: float = 0.02
    lookahead: float = 0.4
    pitch: float = 0.04
    clearance: float = 0.05
    mid_clearance: float = 0.045
    min_clearance: float = 0.01
    escape_radius: float = 0.3
    pad: float = 1.0
    reuse: float = 30.0

    def __post_init__(self) -> None:
        ok = (self.after > 0 and self.progress >= 0 and self.lookahead > 0 and self.pitch > 0
              and 0 <= self.min_clearance <= self.mid_clearance <= self.clearance
              and self.escape_radius >= 0
              and self.pad > 0 and self.reuse >= 0)
        if not ok or not all(math.isfinite(float(v)) for v in vars(self).values()):
            raise ValueError(f'invalid ReplanOptions: {self}')


@dataclass(frozen=True)
class GoalField:
    """Grid path lengths to one goal, from which paths start anywhere on the grid.

    Attributes
    ----------
    dist : numpy.ndarray, shape (ny, nx)
        Path length from each cell centre to the goal's cell [m], inf where
        blocked or cut off.
    origin : numpy.ndarray, shape (2,)
        World position of the grid's corner [m]; cell ``(j, i)`` is centred at
        ``origin + ((i + 0.5) h, (j + 0.5) h)``.
    pitch : float
        ``h`` [m].
    goal : numpy.ndarray, shape (2,)
        [m].
    obstacles : numpy.ndarray, shape (M, 5)
        The valid obstacles it was made for.
    clearance : numpy.ndarray, shape (ny, nx)
        True clearance of each cell centre beyond ``R_R`` [m] (clipped above;
        negative inside an obstacle).
    min_clearance, escape_radius : float
        A start off the free cells leaves by a cell with ``min_clearance``
        within ``escape_radius``, on a straight way that touches nothing [m].
    squeeze : bool
        Made by a ``min_clearance`` try (below ``mid_clearance`` and
        ``clearance``), so its paths may pass closer than R9's barrier lets
        the robot go.
    """

    dist: np.ndarray
    origin: np.ndarray
    pitch: float
    goal: np.ndarray
    obstacles: np.ndarray
    clearance: np.ndarray
    min_clearance: float
    escape_radius: float
    squeeze: bool = False

    def made_for(self, goal: np.ndarray, obstacles: np.ndarray, valid: np.ndarray) -> bool:
        """Whether this grid holds for ``goal`` and the valid ``obstacles`` (N, 5) now.

        The same goal, and every obstacle within ``REUSE_TOLERANCE`` (centre
        and semi-axes) of one the grid was made for.
        """
        if not np.array_equal(self.goal, goal):
            return False
        now = np.asarray(obstacles, float)[np.asarray(valid, bool)]
        if now.shape[0] == 0:
            return True
        if self.obstacles.shape[0] == 0:
            return False
        old = self.obstacles[None]
        off = np.abs(now[:, None, :4] - old[..., :4]).max(axis=-1)
        # a turn by d omega moves the boundary by up to about (A - B) |sin d omega|
        turn = (old[..., 2] - old[..., 3]) * np.abs(np.sin(now[:, None, 4] - old[..., 4]))
        same = (off <= REUSE_TOLERANCE) & (turn <= 2.0 * REUSE_TOLERANCE)
        return bool(same.any(axis=1).all())

    def path_from(self, start: np.ndarray) -> np.ndarray | None:
        """The path from ``start`` (shape (2,) [m]) to the goal, shape (P, 2), or None.

        From a start whose cell is cut off (closer to an obstacle than the
        clearance, as on an orbit), the path first goes to the loose cell
        within ``escape_radius`` that is nearest the goal along the grid
        plus the straight way there. None when the start is off the grid or
        no such cell exists.
        """
        h, (ny, nx) = self.pitch, self.dist.shape
        start = np.asarray(start, float)
        ij = np.floor((start - self.origin) / h).astype(int)
        if not (0 <= ij[0] < nx and 0 <= ij[1] < ny):
            return None
        cell = ij[::-1]
        escaped = not np.isfinite(self.dist[cell[0], cell[1]])
        if escaped:
            cell = self._escape_cell(start)
            if cell is None:
                return None
        cells = _descend(self.dist, cell, h)
        if self.dist[cells[-1, 0], cells[-1, 1]] > 0.0:
            return None                              # the descent stopped short (cannot happen)
        pts = (cells[:, ::-1] + 0.5) * h + self.origin
        # the start's own cell is replaced by the start, an escape cell is kept
        return np.vstack([start, pts[:-1] if escaped else pts[1:-1], self.goal])

    def narrowest(self, path: np.ndarray, start: np.ndarray) -> float:
        """The least cell clearance of ``path`` (P, 2) beyond ``2 h`` of ``start`` (2,) [m].

        The start's own neighbourhood aside (a stalled robot often stands
        close to what it avoids), the narrowest place the path leads
        through; cells within ``escape_radius`` of the start need only
        ``min_clearance`` whatever the try, so a try's clearance does not
        bound it there. inf for a path with nothing beyond.
        """
        pts = np.asarray(path, float)[1:-1]
        far = np.hypot(pts[:, 0] - start[0], pts[:, 1] - start[1]) > 2.0 * self.pitch
        if not far.any():
            return math.inf
        ny, nx = self.clearance.shape
        ij = np.floor((pts[far] - self.origin) / self.pitch).astype(int)
        return float(self.clearance[np.clip(ij[:, 1], 0, ny - 1),
                                    np.clip(ij[:, 0], 0, nx - 1)].min())

    def _escape_cell(self, start: np.ndarray) -> np.ndarray | None:
        """The cell within ``escape_radius`` of ``start`` best for the goal, reached straight.

        Candidates keep ``min_clearance`` and reach the goal; the best of
        ``grid distance + straight distance`` whose straight way from
        ``start`` passes no cell closer than ``R_R`` to an obstacle (sampled
        every half cell) is taken. None if there is none.
        """
        h, r = self.pitch, self.escape_radius
        lo = np.maximum(np.floor((start - r - self.origin) / h).astype(int), 0)
        hi = np.minimum(np.floor((start + r - self.origin) / h).astype(int) + 1,
                        self.dist.shape[::-1])
        jj, ii = np.mgrid[lo[1]:hi[1], lo[0]:hi[0]]
        cx, cy = self.origin[0] + (ii + 0.5) * h, self.origin[1] + (jj + 0.5) * h
        gap = np.hypot(cx - start[0], cy - start[1])
        sub = self.dist[jj, ii]
        ok = np.isfinite(sub) & (self.clearance[jj, ii] >= self.min_clearance) & (gap <= r)
        order = np.argsort(np.where(ok, sub + gap, np.inf), axis=None)[:int(ok.sum())]
        if order.size == 0:
            return None
        f = np.linspace(0.0, 1.0, int(np.ceil(2.0 * r / h)) + 2)
        px = start[0] + f[None, :] * (cx.flat[order][:, None] - start[0])
        py = start[1] + f[None, :] * (cy.flat[order][:, None] - start[1])
        pi = np.clip(np.floor((px - self.origin[0]) / h).astype(int), 0, self.dist.shape[1] - 1)
        pj = np.clip(np.floor((py - self.origin[1]) / h).astype(int), 0, self.dist.shape[0] - 1)
        clear = (self.clearance[pj, pi] >= 0.0).all(axis=1)
        if not clear.any():
            return None
        k = order[int(np.argmax(clear))]
        return np.array([jj.flat[k], ii.flat[k]])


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
    return [goal_field(start[i], goal[i], obstacles[i], valid[i], robot_radius,
                       options).path_from(start[i]) for i in range(start.shape[0])]


def goal_field(start: np.ndarray, goal: np.ndarray, obstacles: np.ndarray, valid: np.ndarray,
               robot_radius: float, options: ReplanOptions, detour: bool = False) -> GoalField:
    """The grid distances to ``goal``, made so that ``start`` has a path if one passes.

    One robot, on a grid of its own, so a path never depends on the rest of
    a batch. Free cells keep ``R_R + clearance`` of true distance, or ``R_R
    + mid_clearance`` in a second try where no path passes so, or ``R_R +
    min_clearance`` in a third. The grid covers the box of ``start`` and
    ``goal`` grown by ``options.pad``; where no try passes there, they run
    again on the box of ``start``,
    ``goal`` and every obstacle centre grown by ``options.pad`` (the way
    round a group may leave the first box). The last grid of that order
    is returned, whether ``start`` reaches the goal on it or not
    (:meth:`GoalField.path_from` tells). Cells within ``escape_radius`` of
    the start need only ``min_clearance``.

    With ``detour`` each clearance is tried on both boxes before the next
    smaller one is tried on either: for a robot that stalled since its last
    plan was a squeeze (R9's barrier may hold it in a passage a
    ``min_clearance`` try let through), the long way round comes before the
    next squeeze.

    The result is that of making every try in this order, but after a try
    that fails, a box's ``min_clearance`` grid is made before its larger
    clearances, and where it finds no path they are skipped: a smaller
    clearance frees a superset of the cells, so they would fail too. A
    robot with no path anywhere makes the first grid and one per box (3,
    not 6, with two boxes); where the first try fails and the middle one
    passes, it makes 3 grids instead of 2.

    Parameters
    ----------
    start, goal : array_like, shape (2,)
        [m].
    obstacles : array_like, shape (N, 5)
    valid : array_like of bool, shape (N,)
    robot_radius : float
        ``R_R`` [m].
    options : ReplanOptions
    detour : bool
        Try each clearance on both boxes before a smaller one on either
        (default False: every clearance on the first box, then on the second).

    Returns
    -------
    GoalField
        The first grid of the order on which ``start`` reaches the goal,
        else the last of the order (the second box's ``min_clearance`` grid
        where there is a second box). Its ``squeeze`` tells whether a
        ``min_clearance`` try made it.
    """
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    if detour:                          # the start's own cells only: no squeeze next to it
        options = dataclasses.replace(options, escape_radius=min(
            options.escape_radius, DETOUR_ESCAPE * options.pitch))
    obstacles, valid = np.asarray(obstacles, float)[None], np.asarray(valid, bool)[None]
    args = (start, goal, obstacles, valid, robot_radius)
    small = _box(np.stack([start, goal]), options.pad)
    large = _box(np.concatenate([[start, goal], obstacles[0][valid[0], :2]]), options.pad)
    boxes = [small] + ([large] if np.any(large[1] > small[1]) else [])
    clearances = sorted({options.clearance, options.mid_clearance, options.min_clearance},
                        reverse=True)
    tries = [(b, c) for c in clearances for b in range(len(boxes))] if detour else \
        [(b, c) for b in range(len(boxes)) for c in clearances]
    raws: dict = {}
    made: dict = {}

    def passes(b: int, clearance: float) -> bool:
        """Whether ``start`` reaches the goal on box ``b`` at ``clearance`` (grids made once)."""
        if (b, clearance) not in made:
            if b not in raws:                     # one clearance grid per box, the widest
                raws[b] = _box_raw(obstacles, valid, robot_radius, clearances[0], options,
                                   boxes[b])
            field = _make_field(*args, clearance, options, boxes[b], raws[b])
            made[b, clearance] = field, field.path_from(start) is not None
        return made[b, clearance][1]

    failed = False
    for b, clearance in tries:
        # after a failure, a box's smallest clearance first: no path there, none at all
        if failed and clearance != clearances[-1] and not passes(b, clearances[-1]):
            continue
        if passes(b, clearance):
            return made[b, clearance][0]
        failed = True
    return made[tries[-1]][0]                     # the last try is never skipped


def _box(points: np.ndarray, pad: float) -> tuple:
    """``(origin, extent)`` of the bounding box of ``points`` (P, 2) grown by ``pad`` [m]."""
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    return lo, hi - lo


def _make_field(start, goal, obstacles, valid, robot_radius, clearance, options, box,
                raw=None) -> GoalField:
    """:func:`goal_field` at one clearance on one box (``obstacles`` (1, N, 5), ``valid`` (1, N)).

    ``box`` is ``(origin, extent)`` [m]. ``raw`` is :func:`_box_raw`'s
    clearance grid of that box at this or a larger clearance (the grid
    clipped lower is the same grid); None makes it here.
    """
    origin, extent = box
    h = _pitch(extent, options)
    arena = np.array([0.0, extent[0], 0.0, extent[1]])
    need = robot_radius + clearance
    if raw is None:
        raw = _box_raw(obstacles, valid, robot_radius, clearance, options, box)
    field = np.minimum(raw, need + 2.0 * h)
    nx, ny = grid.grid_shape(arena, h)
    s_cell = grid.cell_of(start - origin, arena, h, nx, ny)
    g_cell = grid.cell_of(goal - origin, arena, h, nx, ny)
    centres = _centres(nx, ny, h)
    loose = field >= robot_radius + options.min_clearance
    free = field >= need
    for cell, radius in ((s_cell, options.escape_radius), (g_cell, 2.0 * h)):
        c = (cell[::-1] + 0.5) * h                           # x, y of the cell centre
        free |= loose & (np.hypot(centres[..., 0] - c[0], centres[..., 1] - c[1]) <= radius)
    free[s_cell[0], s_cell[1]] = free[g_cell[0], g_cell[1]] = True
    dist = grid.grid_distances(free[None], g_cell[None], h)[0]
    return GoalField(dist, origin, h, goal.copy(), obstacles[0][valid[0]].copy(),
                     field - robot_radius, options.min_clearance, options.escape_radius,
                     options.min_clearance == clearance < options.clearance)


def _pitch(extent: np.ndarray, options: ReplanOptions) -> float:
    """The grid pitch on a box of ``extent`` (2,) [m]: coarser cells for far goals [m]."""
    return max(options.pitch, float(extent.max()) / MAX_CELLS)


def _box_raw(obstacles, valid, robot_radius, clearance, options, box) -> np.ndarray:
    """The clearance grid :func:`_make_field` needs at ``clearance`` on ``box`` [m].

    Shape (ny, nx): true distances up to ``R_R + clearance + 2 h``, clipped
    there; the grid of a smaller clearance is this one clipped lower.
    """
    origin, extent = box
    h = _pitch(extent, options)
    local = obstacles.copy()
    local[..., :2] -= origin
    arena = np.array([0.0, extent[0], 0.0, extent[1]])
    return grid.clearance_field(local, valid, arena, h, robot_radius + clearance + 2.0 * h)[0]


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
        # the paths again as padded rows, so that every follower steps at once
        self._rows_xy = np.zeros((n_robots, 1, 2))      # path points [m]
        self._rows_arc = np.full((n_robots, 1), np.inf)  # their arc lengths, inf after the end
        self._rows_n = np.zeros(n_robots, dtype=int)     # points per path (0: none)
        self.best_arc = np.zeros(n_robots)          # farthest arc length reached [m]
        self.plans = np.zeros(n_robots, dtype=int)  # plans made so far, per robot
        self.fields: list = [None] * n_robots       # the last GoalField, for reuse
        self.field_t = np.zeros(n_robots)           # when it was computed [s]
        self.field_start = np.zeros((n_robots, 2))  # from where [m]
        self.planned: list = [None] * n_robots      # the last plan's path as made (or None)
        self.squeezed = np.zeros(n_robots, dtype=bool)  # the last plan is a squeeze (_squeeze)
        # stalled since a squeeze was planned, and not `progress` m closer to the target since
        self.detour = np.zeros(n_robots, dtype=bool)

    def keep(self, mask: np.ndarray) -> None:
        """Forget the robots where ``mask`` is False."""
        m = np.asarray(mask, dtype=bool)
        self.best, self.best_t = self.best[m], self.best_t[m]
        self.index, self.plans, self.best_arc = self.index[m], self.plans[m], self.best_arc[m]
        keep = np.flatnonzero(m)
        self.paths = [self.paths[i] for i in keep]
        self.arc = [self.arc[i] for i in keep]
        self._rows_xy, self._rows_arc = self._rows_xy[m], self._rows_arc[m]
        self._rows_n = self._rows_n[m]
        self.fields = [self.fields[i] for i in keep]
        self.field_t, self.field_start = self.field_t[m], self.field_start[m]
        self.planned = [self.planned[i] for i in keep]
        self.squeezed, self.detour = self.squeezed[m], self.detour[m]

    def following(self) -> np.ndarray:
        """Which robots follow a path, shape (W,) bool."""
        return self._rows_n > 0

    def guides(self, pose: np.ndarray, sub_targets: np.ndarray) -> np.ndarray:
        """R13's way along each plan: ``sub_targets - xy`` where a robot follows one.

        Parameters
        ----------
        pose : array_like, shape (W, 3)
        sub_targets : array_like, shape (W, 2)
            This step's :meth:`sub_targets` [m].

        Returns
        -------
        numpy.ndarray, shape (W, 2)
            [m]; NaN rows for robots that follow no path (none, or its rest
            was within reach: they steer to the target itself).
        """
        way = np.asarray(sub_targets, float) - np.asarray(pose, float)[:, :2]
        return np.where(self.following()[:, None], way, np.nan)

    def sub_targets(self, pose: np.ndarray, target: np.ndarray, obstacles: np.ndarray,
                    valid: np.ndarray, dt: float, make_grid=None) -> np.ndarray:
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
        make_grid : callable, optional
            ``make_grid(i, xy, target, obstacles_i, valid_i, t, detour)``
            gives robot ``i`` a new :class:`GoalField` (``goal_field``'s
            ``detour``: it stalled since a squeeze), or None when it will come later
            (computed elsewhere and handed to :meth:`adopt`; the robot keeps
            its target meanwhile and asks again on each step). By default
            :func:`goal_field`, here and now.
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
        self.detour &= ~better
        out = target.copy()
        following = np.flatnonzero(self.following())
        if following.size:
            out[following] = self._carrots(following, xy[following], target[following], t)
        stalled = np.flatnonzero(t - self.best_t >= opt.after)
        for i in stalled:
            if self._plan(i, xy[i], target[i], obstacles, valid, t, make_grid):
                out[i] = self._carrot(i, xy[i], target[i], t) if self.paths[i] is not None \
                    else target[i]
        return out

    def adopt(self, i: int, field: GoalField, made_at: np.ndarray, made_t: float,
              xy: np.ndarray) -> None:
        """Robot ``i`` follows a grid made elsewhere (``make_grid``) from ``made_at`` at ``made_t``.

        Parameters
        ----------
        i : int
        field : GoalField
        made_at : array_like, shape (2,)
            Where the robot was when the grid was asked for [m].
        made_t : float
            This replanner's clock then [s].
        xy : array_like, shape (2,)
            Where the robot is now [m]; the path starts here.
        """
        made_at, xy = np.asarray(made_at, float), np.asarray(xy, float)
        self.fields[i], self.field_t[i], self.field_start[i] = field, made_t, made_at
        path = field.path_from(xy)
        start = xy if path is not None else made_at
        path = path if path is not None else field.path_from(made_at)
        self.squeezed[i] = self._squeeze(field, path, start)
        self._start(i, path, self.t)

    def _plan(self, i, xy, target, obstacles, valid, t, make_grid=None) -> bool:
        """A new path for robot ``i`` (False: its grid comes later); the clock restarts."""
        opt, field = self.options, self.fields[i]
        obstacles, valid = np.asarray(obstacles)[i], np.asarray(valid)[i]
        # a stall since a squeeze was planned (on its path, or after it was dropped near
        # its end): the squeeze may be what holds the robot
        self.detour[i] |= self.planned[i] is not None and self.squeezed[i]
        detour = bool(self.detour[i])
        reuse = self.paths[i] is None and field is not None \
            and t - self.field_t[i] <= opt.reuse and field.made_for(target, obstacles, valid)
        path = None
        if reuse:
            path = field.path_from(xy)                # off its path, the same room: that grid
            if path is not None and detour and self._squeeze(field, path, xy):
                path, reuse = None, False             # not that squeeze again: a detour
        cut_off = reuse and path is None and \
            np.hypot(*(xy - self.field_start[i])) <= REUSE_TOLERANCE
        if path is None and not cut_off:              # a stall on the path, or a new room
            if make_grid is None:
                field = goal_field(xy, target, obstacles, valid, self.robot_radius, opt,
                                   detour)
            else:
                field = make_grid(i, xy, target, obstacles, valid, t, detour)
                if field is None:
                    return False
            self.fields[i], self.field_t[i], self.field_start[i] = field, t, xy
            path = field.path_from(xy)
        self.squeezed[i] = self._squeeze(field, path, xy)
        self._start(i, path, t)
        return True

    def _squeeze(self, field: GoalField, path: np.ndarray | None, xy: np.ndarray) -> bool:
        """Whether R9's barrier may hold a robot on ``path`` from ``xy`` (a squeeze).

        A grid of the ``min_clearance`` try, or a path that passes a cell
        keeping less than ``mid_clearance`` more than two cells from ``xy``.
        Any try lets the path through ``min_clearance`` cells within
        ``escape_radius`` of the start, so this takes in a path through a gap
        beside the robot, and one that runs along the obstacle the robot
        stands beside for more than two cells: R9's barrier (3 cm from what
        is perceived) may hold the robot on either.
        """
        return bool(field.squeeze or (path is not None and field.narrowest(path, xy)
                                      < self.options.mid_clearance))

    def _start(self, i: int, path: np.ndarray | None, t: float) -> None:
        """Robot ``i`` follows ``path`` (None: no path) from time ``t``."""
        self.plans[i] += 1
        self.best_t[i] = t
        self.paths[i] = self.planned[i] = path
        self.index[i] = 0
        self.best_arc[i] = 0.0
        self.arc[i] = None if path is None else np.concatenate(
            [[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        self._set_row(i, path, self.arc[i])

    def drop(self, i: int) -> None:
        """Robot ``i`` follows no path any more (it steers to its target)."""
        self.paths[i] = self.arc[i] = None
        self._set_row(i, None, None)

    def _set_row(self, i: int, path: np.ndarray | None, arc: np.ndarray | None) -> None:
        """Robot ``i``'s padded row: ``path`` (P, 2) and its ``arc`` (P,), or none."""
        n = 0 if path is None else len(path)
        width = self._rows_arc.shape[1]
        if n > width:                                       # room for the longest path
            grow = max(n, 2 * width) - width
            self._rows_xy = np.pad(self._rows_xy, ((0, 0), (0, grow), (0, 0)))
            self._rows_arc = np.pad(self._rows_arc, ((0, 0), (0, grow)),
                                    constant_values=np.inf)
        self._rows_arc[i] = np.inf
        if n:
            self._rows_xy[i, :n], self._rows_arc[i, :n] = path, arc
        self._rows_n[i] = n

    def _carrot(self, i: int, xy: np.ndarray, target: np.ndarray, t: float) -> np.ndarray:
        """Robot ``i``'s sub-target on its path; the path is dropped near its end."""
        return self._carrots(np.array([i]), xy[None], target[None], t)[0]

    def _carrots(self, rows: np.ndarray, xy: np.ndarray, target: np.ndarray,
                 t: float) -> np.ndarray:
        """The sub-targets of the robots ``rows`` on their paths, shape (F, 2) [m].

        Each robot takes the path point nearest it within ``3 lookahead`` of
        arc past the point it reached, and steers to the point ``lookahead``
        further along; a path whose rest is within reach is dropped (the
        target itself). ``xy``, ``target``: shape (F, 2) [m].
        """
        opt = self.options
        arc, pts, k0 = self._rows_arc[rows], self._rows_xy[rows], self.index[rows]
        r, col = np.arange(rows.size), np.arange(arc.shape[1])
        reach = (arc[r, k0] + 3.0 * opt.lookahead)[:, None]
        window = (col >= k0[:, None]) & ((arc <= reach) | (col == k0[:, None]))
        gap = np.hypot(pts[..., 0] - xy[:, None, 0], pts[..., 1] - xy[:, None, 1])
        gap = np.where(window, gap, np.inf)
        k = np.where(np.isfinite(gap.min(axis=1)), np.argmin(gap, axis=1), k0)   # NaN xy: stay
        arc_k = arc[r, k]
        ahead = arc_k > self.best_arc[rows] + opt.progress     # progress along the path
        self.best_arc[rows[ahead]] = arc_k[ahead]
        self.best_t[rows[ahead]] = t
        self.index[rows] = k
        s = arc_k + opt.lookahead
        done = s >= arc[r, self._rows_n[rows] - 1]
        out = np.array(target, dtype=float)
        for i in rows[done]:                                # the rest is in reach: the target
            self.drop(i)
        self.best_t[rows[done]] = t
        go = np.flatnonzero(~done)
        if go.size:
            j = np.count_nonzero(arc[go] < s[go, None], axis=1)
            a0, a1 = arc[go, j - 1], arc[go, j]
            f = ((s[go] - a0) / (a1 - a0))[:, None]
            out[go] = pts[go, j - 1] + f * (pts[go, j] - pts[go, j - 1])
        return out
