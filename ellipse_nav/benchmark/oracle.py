"""The no-path oracle: is a world solvable, and how long is its shortest path?

The robot is a disc of radius ``R_R``; a position is free when its TRUE
Euclidean distance to every obstacle ellipse is at least ``R_R``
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
  collision-free path; its length is an upper bound of the shortest path
  (16-connectivity: at most 2.7 % above the continuous optimum on the same
  free space).
- when the two disagree the world is re-decided on a grid 4x finer; if it
  is still undecided it is ``marginal`` (a passage within about
  ``h / 4`` of ``2 R_R``).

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

SQRT2 = math.sqrt(2.0)
SQRT5 = math.sqrt(5.0)
_BIG = 1.0e4
_POINTS_PER_PASS = 400_000


def point_ellipse_distance(e: np.ndarray, p: np.ndarray, iterations: int = 6) -> tuple:
    """Signed Euclidean distance from points to ellipses and the closest point.

    Uses a trigonometry-free fixed-point iteration on the quadrant arc (the
    curvature-centre construction; it converges from inside and outside
    alike): 6 iterations stay within 2e-5 m of a dense-sampling reference
    for ``B / A`` down to 0.01 (test_benchmark_oracle.py).

    Parameters
    ----------
    e : array_like, shape (..., 5)
        Ellipses ``(h, k, A, B, omega)``, ``A >= B > 0`` [m, rad].
    p : array_like, shape (..., 2)
        Points [m]; broadcast against ``e``'s leading axes.
    iterations : int

    Returns
    -------
    d : numpy.ndarray, shape (...)
        Signed distance [m], negative inside.
    q : numpy.ndarray, shape (..., 2)
        Closest point on the ellipse boundary [m].
    """
    e = np.asarray(e, dtype=float)
    p = np.asarray(p, dtype=float)
    h, k, a, b, om = (e[..., i] for i in range(5))
    c, s = np.cos(om), np.sin(om)
    dx, dy = p[..., 0] - h, p[..., 1] - k
    x, y = c * dx + s * dy, -s * dx + c * dy
    px, py = np.abs(x), np.abs(y)
    tx = np.full(np.broadcast(px, a).shape, SQRT2 / 2)
    ty = tx.copy()
    a2b2 = a * a - b * b
    for _ in range(iterations):
        ex = a2b2 * tx ** 3 / a
        ey = -a2b2 * ty ** 3 / b
        rx, ry = a * tx - ex, b * ty - ey
        qx, qy = px - ex, py - ey
        r = np.hypot(rx, ry)
        q = np.hypot(qx, qy)
        ok = q > 1e-12           # at the curvature centre every direction is as good
        q = np.where(ok, q, 1.0)
        nx_ = np.clip((qx * r / q + ex) / a, 0.0, 1.0)
        ny_ = np.clip((qy * r / q + ey) / b, 0.0, 1.0)
        t = np.maximum(np.hypot(nx_, ny_), 1e-15)
        tx, ty = np.where(ok, nx_ / t, tx), np.where(ok, ny_ / t, ty)
    cx, cy = np.copysign(a * tx, x), np.copysign(b * ty, y)
    dist = np.hypot(x - cx, y - cy)
    inside = (x / a) ** 2 + (y / b) ** 2 < 1.0
    dist = np.where(inside, -dist, dist)
    qw = np.stack([c * cx - s * cy + h, s * cx + c * cy + k], -1)
    return dist, qw


@dataclasses.dataclass(frozen=True)
class OracleResult:
    """Verdict for one world.

    Attributes
    ----------
    status : str
        ``'path'`` (a collision-free path was found), ``'no_path'`` (proven
        unreachable), ``'marginal'`` (undecided at the finest grid) or
        ``'moving'`` (moving obstacles: not decided).
    shortest : float
        Length [m] of the shortest path found to the target disc (nan unless
        ``status == 'path'``).
    straight : float
        Straight-line distance start -> target disc [m] (a lower bound).
    margin_status : str
        The same verdict for a robot of radius ``R_R + margin`` (the clearance
        the navigator keeps): ``'path'`` / ``'no_path'`` / ``'marginal'``.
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


def _grid(arena: np.ndarray, h: float) -> tuple:
    nx = int(math.ceil((arena[1] - arena[0]) / h - 1e-9))
    ny = int(math.ceil((arena[3] - arena[2]) / h - 1e-9))
    return nx, ny


def clearance_field(obstacles: np.ndarray, valid: np.ndarray, arena: np.ndarray, h: float,
                    cmax: float) -> np.ndarray:
    """Minimum true distance from grid-cell centres to any obstacle, clipped.

    Parameters
    ----------
    obstacles : numpy.ndarray, shape (W, N, 5)
    valid : numpy.ndarray, shape (W, N), bool
    arena : numpy.ndarray, shape (4,)
        Common arena of the batch ``xmin, xmax, ymin, ymax`` [m].
    h : float
        Grid pitch [m]; cell ``(j, i)`` is centred at
        ``(xmin + (i + 0.5) h, ymin + (j + 0.5) h)``.
    cmax : float
        Distances above ``cmax`` are reported as ``cmax`` [m] (only cells
        within ``cmax`` of an obstacle are evaluated).

    Returns
    -------
    numpy.ndarray, shape (W, ny, nx)
        Clearance [m]; inside an obstacle the value is -1 (blocked, depth not
        computed).
    """
    w_count = obstacles.shape[0]
    nx, ny = _grid(arena, h)
    field = np.full(w_count * ny * nx, cmax)
    wi, oi = np.nonzero(valid)
    if wi.size == 0:
        return field.reshape(w_count, ny, nx)
    e = obstacles[wi, oi]
    c, s = np.cos(e[:, 4]), np.sin(e[:, 4])
    ex = np.sqrt((e[:, 2] * c) ** 2 + (e[:, 3] * s) ** 2) + cmax
    ey = np.sqrt((e[:, 2] * s) ** 2 + (e[:, 3] * c) ** 2) + cmax
    i0 = np.clip(np.floor((e[:, 0] - ex - arena[0]) / h - 0.5), 0, nx).astype(np.int64)
    i1 = np.clip(np.ceil((e[:, 0] + ex - arena[0]) / h - 0.5) + 1, 0, nx).astype(np.int64)
    j0 = np.clip(np.floor((e[:, 1] - ey - arena[2]) / h - 0.5), 0, ny).astype(np.int64)
    j1 = np.clip(np.ceil((e[:, 1] + ey - arena[2]) / h - 0.5) + 1, 0, ny).astype(np.int64)
    wx, wy = i1 - i0, j1 - j0
    counts = wx * wy
    # Obstacles in groups of about _POINTS_PER_PASS window cells: memory stays
    # bounded whatever the batch size.
    group = np.cumsum(counts) // _POINTS_PER_PASS
    for g in np.unique(group):
        sel = np.flatnonzero(group == g)
        _field_pass(field, e[sel], wi[sel], i0[sel], j0[sel], wx[sel], counts[sel], c[sel], s[sel],
                    arena, h, nx, ny, cmax)
    return field.reshape(w_count, ny, nx)


def _field_pass(field, e, wi, i0, j0, wx, counts, c, s, arena, h, nx, ny, cmax) -> None:
    """Scatter-min the distances of one group of obstacle windows into ``field``."""
    total = int(counts.sum())
    owner = np.repeat(np.arange(len(e)), counts)
    first = np.cumsum(counts) - counts
    off = np.arange(total) - first[owner]
    ix = i0[owner] + off % wx[owner]
    iy = j0[owner] + off // wx[owner]
    px, py = arena[0] + (ix + 0.5) * h, arena[2] + (iy + 0.5) * h
    eo = e[owner]
    dx, dy = px - eo[:, 0], py - eo[:, 1]
    # Cheap screens first: beyond A + cmax from the centre nothing to do;
    # inside the ellipse the cell is blocked (-1 stands for any depth).
    near = np.hypot(dx, dy) < eo[:, 2] + cmax
    co, so = c[owner], s[owner]
    lx, ly = co * dx + so * dy, -so * dx + co * dy
    inside = (lx / eo[:, 2]) ** 2 + (ly / eo[:, 3]) ** 2 < 1.0
    flat = (wi[owner] * ny + iy) * nx + ix
    np.minimum.at(field, flat[inside], -1.0)
    todo = near & ~inside
    # 4 iterations: within 0.3 mm for B / A down to 0.01 (the survey has
    # B / A >= 0.125), far below the grid pitch.
    d, _ = point_ellipse_distance(eo[todo], np.stack([px[todo], py[todo]], -1), iterations=4)
    np.minimum.at(field, flat[todo], d)


def _segment_offsets(free: np.ndarray) -> tuple:
    """Per-row offsets that stop running minima at blocked cells (both directions)."""
    fwd = np.cumsum(~free, axis=-1) * _BIG
    bwd = np.cumsum(~free[..., ::-1], axis=-1)[..., ::-1] * _BIG
    return fwd, bwd


def _row_relax(row: np.ndarray, free: np.ndarray, fwd: np.ndarray, bwd: np.ndarray,
               j: np.ndarray) -> np.ndarray:
    """Exact shortest distances along one row (cost ``h`` per cell), per world.

    ``row`` holds the candidates (inf where blocked); ``j`` is ``i * h``.
    A running minimum of ``d - i h`` restarted at every blocked cell gives
    ``min_k d_k + h (i - k)`` over the free segment; the restart is an offset
    of ``_BIG`` per blocked cell, and a result that borrowed an earlier
    segment's value (so carries a ``_BIG`` excess) is discarded.
    """
    row = np.where(free, row, np.inf)
    v = np.minimum.accumulate(row - j - fwd, axis=1) + j + fwd
    out = np.minimum(row, np.where(v < _BIG / 2, v, np.inf))
    v = np.minimum.accumulate((out + j - bwd)[:, ::-1], axis=1)[:, ::-1] - j + bwd
    out = np.minimum(out, np.where(v < _BIG / 2, v, np.inf))
    return np.where(free, out, np.inf)


def grid_distances(free: np.ndarray, source: np.ndarray, h: float, max_rounds: int = 100,
                   tol: float = 1e-7) -> np.ndarray:
    """Shortest 16-connected path lengths from a source cell, for a batch.

    Parameters
    ----------
    free : numpy.ndarray, shape (W, ny, nx), bool
    source : numpy.ndarray, shape (W, 2), int
        ``(j, i)`` source cell per world (must be free to get finite values).
    h : float
        Grid pitch [m].
    max_rounds : int
        Upper bound on down+up sweep pairs (each pair fixes every path with
        one more change of vertical direction).
    tol : float
        Converged when no cell improves by more than this [m].

    Returns
    -------
    numpy.ndarray, shape (W, ny, nx)
        Path length [m] from the source cell centre, inf where unreachable.
    """
    w_count, ny, nx = free.shape
    dist = np.full((w_count, ny, nx + 4), np.inf)
    rows = np.arange(w_count)
    dist[rows, source[:, 0], source[:, 1] + 2] = 0.0
    dist[:, :, 2:-2][~free] = np.inf
    fwd, bwd = _segment_offsets(free)
    j = np.arange(nx) * h
    c1, c2, c5 = h, h * SQRT2, h * SQRT5
    for _ in range(max_rounds):
        before = dist.copy()
        for order, sign in ((range(ny), 1), (range(ny - 1, -1, -1), -1)):
            for r in order:
                cand = dist[:, r, 2:-2]
                p1, p2 = r - sign, r - 2 * sign
                if 0 <= p1 < ny:
                    q = dist[:, p1]
                    cand = np.minimum(cand, q[:, 2:-2] + c1)
                    cand = np.minimum(cand, np.minimum(q[:, 1:-3], q[:, 3:-1]) + c2)
                    cand = np.minimum(cand, np.minimum(q[:, :-4], q[:, 4:]) + c5)
                if 0 <= p2 < ny:
                    q = dist[:, p2]
                    cand = np.minimum(cand, np.minimum(q[:, 1:-3], q[:, 3:-1]) + c5)
                dist[:, r, 2:-2] = _row_relax(cand, free[:, r], fwd[:, r], bwd[:, r], j)
        with np.errstate(invalid='ignore'):
            change = before - dist
        if not np.any(change > tol):
            break
    return dist[:, :, 2:-2]


def _cell(xy: np.ndarray, arena: np.ndarray, h: float, nx: int, ny: int) -> np.ndarray:
    i = np.clip(np.floor((xy[..., 0] - arena[0]) / h), 0, nx - 1).astype(np.int64)
    j = np.clip(np.floor((xy[..., 1] - arena[2]) / h), 0, ny - 1).astype(np.int64)
    return np.stack([j, i], -1)


def _decide(field, start, target, arena, h, radius, need_length):
    """Return (status (W,) str array, length (W,)) for one robot radius."""
    w_count, ny, nx = field.shape
    s_cell, t_cell = _cell(start, arena, h, nx, ny), _cell(target, arena, h, nx, ny)
    rows = np.arange(w_count)
    pess = field >= radius + h * SQRT5 / 2
    status = np.full(w_count, 'marginal', dtype=object)
    length = np.full(w_count, np.nan)
    dist = grid_distances(pess, s_cell, h)
    reach = np.isfinite(dist[rows, t_cell[:, 0], t_cell[:, 1]])
    if need_length:
        centre = np.stack([arena[0] + (s_cell[:, 1] + 0.5) * h, arena[2] + (s_cell[:, 0] + 0.5) * h], -1)
        t_centre = np.stack([arena[0] + (t_cell[:, 1] + 0.5) * h, arena[2] + (t_cell[:, 0] + 0.5) * h], -1)
        length = (dist[rows, t_cell[:, 0], t_cell[:, 1]] + np.linalg.norm(start - centre, axis=-1)
                  + np.linalg.norm(target - t_centre, axis=-1))
    status[reach] = 'path'
    rest = np.flatnonzero(~reach)
    if rest.size:
        opt = field[rest] >= radius - h / SQRT2
        d_opt = grid_distances(opt, s_cell[rest], h)
        closed = ~np.isfinite(d_opt[np.arange(rest.size), t_cell[rest, 0], t_cell[rest, 1]])
        status[rest[closed]] = 'no_path'
    length[status != 'path'] = np.nan
    return status, length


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
    """
    from ellipse_nav.core.world import stack_worlds
    worlds = list(worlds)
    if not worlds:
        return []
    if h <= 0 or margin < 0:
        raise ValueError(f'need h > 0 and margin >= 0, got h {h}, margin {margin}')
    b = stack_worlds(worlds)
    arena = b.arena[0]
    radius = b.robot_radius
    if len(worlds) > 1 and not (np.allclose(b.arena, arena) and np.allclose(radius, radius[0])):
        return [r for w in worlds for r in solve([w], h, margin, refine)]
    radius = float(radius[0])
    start, target, r_t = b.robot[:, :2], b.target, b.target_radius
    straight = np.maximum(np.linalg.norm(target - start, axis=-1) - r_t, 0.0)
    cmax = radius + margin + 2 * h
    field = clearance_field(b.obstacles, b.valid, arena, h, cmax)
    status, length = _decide(field, start, target, arena, h, radius, True)
    m_status, _ = _decide(field, start, target, arena, h, radius + margin, False)
    del field
    length = length - r_t
    grid = np.full(len(worlds), h)
    fine = np.flatnonzero(status == 'marginal') if refine and refine > 1 else []
    if len(fine):
        hf = h / refine
        sub = clearance_field(b.obstacles[fine], b.valid[fine], arena, hf, radius + 2 * hf)
        st, ln = _decide(sub, start[fine], target[fine], arena, hf, radius, True)
        status[fine], length[fine] = st, ln - r_t[fine]
        grid[fine] = hf
    moving = np.any(b.velocities != 0.0, axis=(1, 2))
    out = []
    for i in range(len(worlds)):
        if moving[i]:
            out.append(OracleResult('moving', math.nan, float(straight[i]), 'moving', h))
        else:
            out.append(OracleResult(str(status[i]), float(length[i]), float(straight[i]),
                                    str(m_status[i]), float(grid[i])))
    return out
