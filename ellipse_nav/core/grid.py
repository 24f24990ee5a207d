"""Occupancy grids over ellipses: clearance fields and 16-connected path lengths.

Pure numpy, shared by the no-path oracle of the benchmark and the planner of
R12 (:mod:`ellipse_nav.core.planner`). The distance here is the curvature-
centre iteration, independent of :mod:`ellipse_nav.core.ellipse`'s Eberly
root (so the oracle does not check the navigator's geometry with itself).

A grid of pitch ``h`` over ``arena = (xmin, xmax, ymin, ymax)`` has
``nx = ceil((xmax - xmin) / h)`` by ``ny`` cells; cell ``(j, i)`` is centred
at ``(xmin + (i + 0.5) h, ymin + (j + 0.5) h)``.
"""
from __future__ import annotations

import math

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



def grid_shape(arena: np.ndarray, h: float) -> tuple:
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
    nx, ny = grid_shape(arena, h)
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


def cell_of(xy: np.ndarray, arena: np.ndarray, h: float, nx: int, ny: int) -> np.ndarray:
    i = np.clip(np.floor((xy[..., 0] - arena[0]) / h), 0, nx - 1).astype(np.int64)
    j = np.clip(np.floor((xy[..., 1] - arena[2]) / h), 0, ny - 1).astype(np.int64)
    return np.stack([j, i], -1)

