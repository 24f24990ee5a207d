"""The no-path oracle: is a world solvable, and how long is its shortest path?

The robot is a disc of radius ``R_R``; a position is free when its TRUE
Euclidean distance to every obstacle ellipse, and to every side of the arena
(the room's walls: the simulator ends a run whose disc crosses one,
``left_arena``), is at least ``R_R``
(benchmark.md, "Geometry that bites": growing the semi-axes by ``R_R`` is not
the ``R_R``-neighbourhood of an ellipse). The clearance field (minimum true
distance to any obstacle) is evaluated at the centres of a square grid of
pitch ``h``; two grids bracket the continuous answer:

- optimistic grid: a cell is free when its centre has clearance
  ``>= R_R - h / sqrt(2)``. Every collision-free continuous path passes
  through a chain of 8-adjacent cells each holding a free point, and the
  clearance is 1-Lipschitz, so all those cells are optimistic-free: no path
  on this grid PROVES that no path exists (``no_path``).
- pessimistic grid: free when the centre has clearance
  ``>= R_R + h * sqrt(5) / 2``. The grid path uses 16-connected moves (at
  most ``h * sqrt(5)`` long), every point of such a move is within
  ``h * sqrt(5) / 2`` of a free centre, so a path on this grid IS a
  collision-free path; its length is an upper bound of the shortest path,
  but not a tight one: 16-connectivity adds up to 2.7 % on the grid's own
  free space, and that free space keeps ``h * sqrt(5) / 2`` more than
  ``R_R`` of clearance, so where it closes a passage the path goes round
  (world 19 of seed 0: 6.425 m at ``h`` = 0.02 m, 5.774 m at 0.005 m).
- the robot has arrived when its centre is within ``R_T`` of the target
  (the simulator's ``reached``): a path on the pessimistic grid to any cell
  whose centre is within ``R_T`` is a ``path`` (so is one to the target's
  own cell, which gives the length when it is reached), and ``no_path``
  needs every optimistic cell with a point within ``R_T`` closed. This
  matters for a target near a side or an obstacle (its own cell blocked).
- when the two disagree the world is re-decided on a grid 4x finer; if it
  is still undecided it is ``marginal`` (a passage within about
  ``h / 4`` of ``2 R_R``), as it is when the finer grid would exceed
  :data:`MAX_CELLS` cells.
- a world whose arena needs more than :data:`MAX_CELLS` cells at pitch
  ``h`` is not decided: ``too_large`` (its runs keep their own outcomes).

Shortest paths come from row sweeps over a batch of worlds: each row relaxes
from the previous one or two rows (vertical, diagonal and knight moves) and
then exactly along the row (running minimum per free segment), alternating
downward and upward passes until nothing changes. Everything is arrays over
worlds and cells; the only Python loop is over grid rows.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from ellipse_nav.core.grid import (SQRT2, SQRT5, cell_of, clearance_field, grid_distances,
                                   grid_shape)


VERSION = 3
"""Changes when a verdict can change: cached verdicts of another version are recomputed
(2: the arena's sides count as walls; 3: a target whose own cell is blocked is reached
from a cell within its radius)."""

MAX_CELLS = 4_000_000
"""Largest grid of one world (2000 x 2000 cells: a 40 m square arena at the default 0.02 m).
A world whose arena needs more at the pitch asked for is not decided (``too_large``), and
one whose refinement would need more stays ``marginal``: the grid arrays (8 bytes a
cell, several of them) must not take the run down."""

BATCH_CELLS = 4_000_000
"""Cells of one pass over a batch of worlds (a survey batch of 50 worlds of 5 m x 5 m
at 0.02 m is 3.1 million); larger batches are decided in parts of this size, with the
same verdicts (each world's grid is its own)."""


@dataclasses.dataclass(frozen=True)
class OracleResult:
    """Verdict for one world.

    Attributes
    ----------
    status : str
        ``'path'`` (a collision-free path was found), ``'no_path'`` (proven
        unreachable), ``'marginal'`` (undecided at the finest grid),
        ``'moving'`` (moving obstacles: not decided) or ``'too_large'``
        (the arena needs more than :data:`MAX_CELLS` grid cells: not decided).
    shortest : float
        Length [m] of the shortest path found to the target disc, an upper
        bound of the optimum (module doc; nan unless ``status == 'path'``).
    straight : float
        Straight-line distance start -> target disc [m] (a lower bound).
    margin_status : str
        The same verdict for a robot of radius ``R_R + margin`` (the survey's
        0.06 m is 1 cm more than the navigator's default Margin): ``'path'`` / ``'no_path'`` / ``'marginal'``
        (``'moving'`` / ``'too_large'`` as ``status``).
    grid : float
        Grid pitch that decided ``status`` [m].
    """

    status: str
    shortest: float
    straight: float
    margin_status: str
    grid: float

    @property
    def solvable(self) -> bool | None:
        """True / False when decided, None when marginal or moving."""
        return {'path': True, 'no_path': False}.get(self.status)



def _with_sides(field: np.ndarray, arena: np.ndarray, h: float) -> np.ndarray:
    """The clearance field (W, ny, nx) [m], lowered to each cell centre's distance to the sides.

    The distance from a point of the arena to its nearest side is exact and
    1-Lipschitz like the obstacles' part, so both grids' bounds still hold.
    """
    _, ny, nx = field.shape
    x = arena[0] + (np.arange(nx) + 0.5) * h
    y = arena[2] + (np.arange(ny) + 0.5) * h
    side = np.minimum(np.minimum(x - arena[0], arena[1] - x)[None, :],
                      np.minimum(y - arena[2], arena[3] - y)[:, None])
    return np.minimum(field, side)


def _goal_cells(target, t_cell, arena, h, reach, nx, ny):
    """Cells round each target cell, ``(j, i, d)`` of shape (W, K): ``d`` centre-target [m].

    The window covers every cell whose centre is within ``reach`` [m] of the
    target (cells past the grid's edge repeat its edge cells).
    """
    k = int(math.ceil(reach / h)) + 1
    dj, di = (a.ravel() for a in np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1),
                                             indexing='ij'))
    j = np.clip(t_cell[:, :1] + dj, 0, ny - 1)
    i = np.clip(t_cell[:, 1:] + di, 0, nx - 1)
    d = np.hypot(arena[0] + (i + 0.5) * h - target[:, :1], arena[2] + (j + 0.5) * h - target[:, 1:])
    return j, i, d


def _decide(field, start, target, r_t, arena, h, radius, need_length):
    """Return (status (W,) str array, length (W,)) for one robot radius.

    The robot has arrived when its centre is within ``r_t`` (W,) of the
    target: a pessimistic path to the target's own cell or to any cell whose
    centre is within ``r_t`` is a path (the length comes from the own cell
    when that is reached, else from the nearest such cell: an upper bound
    either way), and ``no_path`` needs every optimistic cell with a point
    within ``r_t`` closed.
    """
    w_count, ny, nx = field.shape
    s_cell, t_cell = cell_of(start, arena, h, nx, ny), cell_of(target, arena, h, nx, ny)
    rows = np.arange(w_count)
    pess = field >= radius + h * SQRT5 / 2
    status = np.full(w_count, 'marginal', dtype=object)
    length = np.full(w_count, np.nan)
    dist = grid_distances(pess, s_cell, h)
    gj, gi, gd = _goal_cells(target, t_cell, arena, h, float(np.max(r_t)) + h, nx, ny)
    to_goal = dist[rows, t_cell[:, 0], t_cell[:, 1]]
    inner = (gd <= r_t[:, None]) & np.isfinite(dist[rows[:, None], gj, gi])
    near = np.where(inner, dist[rows[:, None], gj, gi] + gd, np.inf).min(axis=1)
    reach = np.isfinite(to_goal) | np.isfinite(near)
    if need_length:
        centre = np.stack([arena[0] + (s_cell[:, 1] + 0.5) * h, arena[2] + (s_cell[:, 0] + 0.5) * h], -1)
        t_centre = np.stack([arena[0] + (t_cell[:, 1] + 0.5) * h, arena[2] + (t_cell[:, 0] + 0.5) * h], -1)
        # the target's cell if reached, else the nearest cell within r_t (+ r_t: subtracted later)
        end = np.where(np.isfinite(to_goal), to_goal + np.linalg.norm(target - t_centre, axis=-1),
                       near)
        length = end + np.linalg.norm(start - centre, axis=-1)
    status[reach] = 'path'
    rest = np.flatnonzero(~reach)
    if rest.size:
        opt = field[rest] >= radius - h / SQRT2
        d_opt = grid_distances(opt, s_cell[rest], h)
        k = np.arange(rest.size)[:, None]
        touch = gd[rest] <= (r_t[rest] + h / SQRT2)[:, None]
        closed = ~np.any(touch & np.isfinite(d_opt[k, gj[rest], gi[rest]]), axis=1)
        status[rest[closed]] = 'no_path'
    length[status != 'path'] = np.nan
    return status, length


def _cells(arena: np.ndarray, h: float) -> float:
    """Cells of the grid of pitch ``h`` [m] over ``arena`` ``(xmin, xmax, ymin, ymax)`` [m].

    ``inf`` for a grid too large to count in integers (a side of 1e308 m).
    """
    if not (arena[1] - arena[0]) / h * ((arena[3] - arena[2]) / h) < 1e15:
        return math.inf
    nx, ny = grid_shape(arena, h)
    return nx * ny


def _refined(b, sel: np.ndarray, arena: np.ndarray, hf: float, radius: float) -> tuple:
    """``(status, length)`` of the stacked worlds ``b`` at ``sel`` on the finer pitch ``hf`` [m]."""
    sub = _with_sides(clearance_field(b.obstacles[sel], b.valid[sel], arena, hf,
                                      radius + 2 * hf), arena, hf)
    return _decide(sub, b.robot[sel, :2], b.target[sel], b.target_radius[sel], arena, hf,
                   radius, True)


def solve(worlds: Sequence, h: float = 0.02, margin: float = 0.06, refine: int = 4) -> list:
    """Decide solvability and shortest path length for a batch of worlds.

    Parameters
    ----------
    worlds : sequence of ellipse_nav.core.world.World
        Static obstacles are decided; a world with moving obstacles gets
        ``'moving'``. Worlds are batched when they share arena and robot
        radius (the survey), else decided one by one.
    h : float
        Grid pitch [m].
    margin : float
        Extra clearance for the ``margin_status`` verdict [m].
    refine : int
        Undecided worlds are re-run at pitch ``h / refine`` (0 or 1: never).

    Returns
    -------
    list of OracleResult
        A world whose grid would exceed :data:`MAX_CELLS` cells is ``'too_large'``.
    """
    from ellipse_nav.core.world import stack_worlds
    worlds = list(worlds)
    if not worlds:
        return []
    if not (h > 0 and margin >= 0 and math.isfinite(h + margin)):
        raise ValueError(f'need finite h > 0 and margin >= 0, got h {h}, margin {margin}')
    b = stack_worlds(worlds)
    arena = b.arena[0]
    radius = b.robot_radius
    if len(worlds) > 1 and not (np.allclose(b.arena, arena) and np.allclose(radius, radius[0])):
        return [r for w in worlds for r in solve([w], h, margin, refine)]
    radius = float(radius[0])
    start, target, r_t = b.robot[:, :2], b.target, b.target_radius
    straight = np.maximum(np.linalg.norm(target - start, axis=-1) - r_t, 0.0)
    moving = np.any(b.velocities != 0.0, axis=(1, 2))
    cells = _cells(arena, h)
    if cells > MAX_CELLS:
        return [OracleResult(s, math.nan, float(d), s, h)
                for s, d in zip(np.where(moving, 'moving', 'too_large'), straight)]
    part = max(1, int(BATCH_CELLS // cells))
    if len(worlds) > part:
        return [r for k in range(0, len(worlds), part) for r in solve(worlds[k:k + part], h,
                                                                      margin, refine)]
    cmax = radius + margin + 2 * h
    field = _with_sides(clearance_field(b.obstacles, b.valid, arena, h, cmax), arena, h)
    status, length = _decide(field, start, target, r_t, arena, h, radius, True)
    m_status, _ = _decide(field, start, target, r_t, arena, h, radius + margin, False)
    del field
    length = length - r_t
    grid = np.full(len(worlds), h)
    fine = np.flatnonzero(status == 'marginal') if refine and refine > 1 else []
    if len(fine) and _cells(arena, h / refine) <= MAX_CELLS:
        hf = h / refine
        per_pass = max(1, int(BATCH_CELLS // _cells(arena, hf)))
        for sel in np.array_split(fine, -(-len(fine) // per_pass)):
            st, ln = _refined(b, sel, arena, hf, radius)
            status[sel], length[sel] = st, ln - r_t[sel]
            grid[sel] = hf
    out = []
    for i in range(len(worlds)):
        if moving[i]:
            out.append(OracleResult('moving', math.nan, float(straight[i]), 'moving', h))
        else:
            out.append(OracleResult(str(status[i]), float(length[i]), float(straight[i]),
                                    str(m_status[i]), float(grid[i])))
    return out


def widest_clearance(world, h: float = 0.005, top: float = 0.06,
                     step: float = 0.0025) -> tuple[float, float]:
    """How much clearance beyond ``R_R`` the widest way from start to target keeps [m].

    The same two grids as :func:`solve`, for robots of radius ``R_R + c``
    with ``c`` on the lattice ``0, step, ..., top``: the verdict falls from
    ``path`` to ``no_path`` as ``c`` grows, and the two lattice points where
    it changes bracket the answer. This tells whether a robot that keeps
    R9's ``guard_clearance`` from what it perceives could pass at all.

    Parameters
    ----------
    world : ellipse_nav.core.world.World
        Static obstacles only.
    h : float
        Grid pitch [m], > 0 (the grid must hold at most :data:`MAX_CELLS`).
    top, step : float
        The largest clearance asked about, and the lattice spacing [m], > 0
        (the lattice ends at ``top`` even where ``step`` does not divide it).

    Returns
    -------
    (kept, lost) : tuple of float
        A path that keeps ``R_R + kept`` is proven, and none that keeps
        ``R_R + lost`` exists (``kept < lost``); ``kept`` is ``-inf`` when
        not even ``R_R`` is proven to pass, ``lost`` is ``inf`` when no
        lattice point up to ``top`` is proven closed. Between them the
        grid cannot tell. The start's and the target's own clearance count
        like a passage's: a start closer than ``R_R + c`` to an obstacle
        closes every way at ``c``.

    Raises
    ------
    ValueError
        On moving obstacles, a grid too large, or bad ``h``, ``top``, ``step``.
    """
    from ellipse_nav.core.world import stack_worlds
    if not (h > 0 and top > 0 and step > 0 and math.isfinite(h + top + step)):
        raise ValueError(f'need finite h, top, step > 0, got {h}, {top}, {step}')
    b = stack_worlds([world])
    arena = b.arena[0]
    if np.any(b.velocities != 0.0):
        raise ValueError(f'{world.name}: moving obstacles have no fixed widest way')
    if _cells(arena, h) > MAX_CELLS:
        raise ValueError(f'{world.name}: a grid of pitch {h:g} m would exceed {MAX_CELLS} cells')
    radius = float(b.robot_radius[0])
    lattice = np.arange(int(math.floor(top / step + 1e-9)) + 1) * step
    if lattice[-1] < top - 1e-12:
        lattice = np.append(lattice, top)          # the lattice ends at top, not past it
    field = _with_sides(clearance_field(b.obstacles, b.valid, arena, h,
                                        radius + top + 2 * h), arena, h)

    def status(k: int) -> str:
        return str(_decide(field, b.robot[:, :2], b.target, b.target_radius, arena, h,
                           radius + lattice[k], False)[0][0])

    def first(k_ok: int, good) -> int:
        """The first lattice index from ``k_ok`` on where ``good`` fails (monotone)."""
        lo, hi = k_ok, len(lattice)                # good(lo) holds or lo is a start
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if good(mid) else (lo, mid)
        return hi
    if status(0) != 'path':
        kept = -math.inf
        k_path = -1
    else:
        k_path = first(0, lambda k: status(k) == 'path') - 1
        kept = float(lattice[k_path])
    start = max(k_path, 0)
    if status(start) == 'no_path':
        return kept, float(lattice[start])
    k_lost = first(start, lambda k: status(k) != 'no_path')
    return kept, float(lattice[k_lost]) if k_lost < len(lattice) else math.inf
