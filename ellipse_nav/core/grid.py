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
_SCREEN_SLACK = 1e-9
"""[m] Margin of the clearance field's box screen over its clip distance (rounding)."""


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
    # the ellipse lies in its box |x| <= A, |y| <= B: beyond cmax of the box, beyond cmax
    # of it (1 nm more: a cell exactly at A + cmax may round to a distance 1 ulp below cmax)
    near &= (np.abs(lx) < eo[:, 2] + cmax + _SCREEN_SLACK) \
        & (np.abs(ly) < eo[:, 3] + cmax + _SCREEN_SLACK)
    todo = near & ~inside
    # 4 iterations: within 0.3 mm for B / A down to 0.01 (the survey has
    # B / A >= 0.125), far below the grid pitch.
    d, _ = point_ellipse_distance(eo[todo], np.stack([px[todo], py[todo]], -1), iterations=4)
    np.minimum.at(field, flat[todo], d)


_PAD = 2
"""Rows and columns of ``inf`` round the distance array: every move stays inside it."""

_MOVES = np.array([(dj, di) for dj in range(-2, 3) for di in range(-2, 3)
                   if (dj, di) != (0, 0) and math.gcd(abs(dj), abs(di)) == 1])
"""The 16 moves ``(dj, di)``: 8 king moves and 8 knight moves."""

_UNIT_COST = np.hypot(_MOVES[:, 0], _MOVES[:, 1])
"""Their lengths in cells."""


def _segment_offsets(free: np.ndarray, j: np.ndarray) -> tuple:
    """Per-row offsets that restart running minima at blocked cells (both directions).

    Returns ``(j + fwd, j - bwd)`` of shape (W, ny, nx): ``j`` is ``i h`` and
    ``fwd``, ``bwd`` are ``_BIG`` times the blocked cells up to each cell
    from the left and from the right.
    """
    fwd = np.cumsum(~free, axis=-1) * _BIG
    bwd = np.cumsum(~free[..., ::-1], axis=-1)[..., ::-1] * _BIG
    return j + fwd, j - bwd


class _RowBuffers:
    """Scratch rows ``(W, nx)`` reused by every row of a sweep: no allocation per row."""

    def __init__(self, w: int, nx: int) -> None:
        self.cand, self.t1, self.t2 = np.empty((w, nx)), np.empty((w, nx)), np.empty((w, nx))
        self.keep = np.empty((w, nx), dtype=bool)


def _row_relax(row: np.ndarray, blocked: np.ndarray, j_fwd: np.ndarray,
               j_bwd: np.ndarray, out: np.ndarray, buf: _RowBuffers) -> None:
    """Exact shortest distances along one row (cost ``h`` per cell), per world, into ``out``.

    ``row`` (W, nx) holds the candidates (it is overwritten); ``blocked`` is
    ``inf`` at blocked cells and 0 elsewhere. A running minimum of
    ``d - i h`` restarted at every blocked cell gives ``min_k d_k + h (i - k)``
    over the free segment; the restart is an offset of ``_BIG`` per blocked
    cell, so a value borrowed from another segment carries at least ``_BIG``
    and is dropped at the end (``inf``).
    """
    t1, t2 = buf.t1, buf.t2
    row += blocked
    np.subtract(row, j_fwd, out=t1)
    np.minimum.accumulate(t1, axis=1, out=t1)
    t1 += j_fwd
    np.minimum(row, t1, out=t1)
    t1 += blocked                                   # forward pass done
    np.add(t1, j_bwd, out=t2)
    back = t2[:, ::-1]
    np.minimum.accumulate(back, axis=1, out=back)
    t2 -= j_bwd
    np.minimum(t1, t2, out=t1)
    np.less(t1, _BIG / 2, out=buf.keep)
    out[...] = np.inf
    np.copyto(out, t1, where=buf.keep)


def _unsettled(dist: np.ndarray, free: np.ndarray, h: float, tol: float) -> np.ndarray:
    """Per world: can a single move shorten some free cell's distance by more than ``tol``?

    A labelling by lengths of real paths that no move can improve is the
    shortest-path distance, so where this is False a sweep would change
    nothing. ``dist`` (W, ny + 4, nx + 4) is padded by ``_PAD`` on both grid
    axes; returns shape (W,) bool.
    """
    _, ny, nx = free.shape
    inner = dist[:, _PAD:_PAD + ny, _PAD:_PAD + nx]
    best = np.full(inner.shape, np.inf)
    for (dj, di), cost in zip(_MOVES, _UNIT_COST * h):
        np.minimum(best, dist[:, _PAD + dj:_PAD + dj + ny, _PAD + di:_PAD + di + nx] + cost,
                   out=best)
    with np.errstate(invalid='ignore'):
        return np.any((inner - best > tol) & free, axis=(1, 2))


def _sweep_pair(dist: np.ndarray, blocked: np.ndarray, j_fwd: np.ndarray, j_bwd: np.ndarray,
                h: float, first: int = 0) -> None:
    """One Gauss-Seidel sweep down the rows and one up, in place on padded ``dist``.

    Each row takes the best of its moves from the two rows before it in the
    sweep's direction, then the exact shortest distances along itself. The
    down sweep starts at row ``first``: the rows before it must be all
    ``inf`` (in the first sweep, the rows before every source's row), which
    it would leave as they are. The row's arithmetic runs in preallocated
    buffers (a row of a one-world grid is about 150 cells, where numpy's
    allocations cost as much as the sums).
    """
    w, ny, nx = blocked.shape
    c1, c2, c5 = h, h * SQRT2, h * SQRT5
    buf = _RowBuffers(w, nx)
    cand, t1, t2 = buf.cand, buf.t1, buf.t2
    for order, sign in ((range(first, ny), 1), (range(ny - 1, -1, -1), -1)):
        for r in order:
            rr = r + _PAD
            q1, q2 = dist[:, rr - sign], dist[:, rr - 2 * sign]   # the two rows before
            np.minimum(q1[:, :-4], q1[:, 4:], out=t1)            # knight moves
            np.minimum(q2[:, 1:-3], q2[:, 3:-1], out=t2)
            np.minimum(t1, t2, out=t1)
            t1 += c5
            np.minimum(q1[:, 1:-3], q1[:, 3:-1], out=t2)         # diagonal moves
            t2 += c2
            np.minimum(t2, t1, out=t1)
            own = dist[:, rr, _PAD:-_PAD]
            np.add(q1[:, 2:-2], c1, out=t2)                      # the straight move
            np.minimum(own, t2, out=cand)
            np.minimum(cand, t1, out=cand)
            _row_relax(cand, blocked[:, r], j_fwd[:, r], j_bwd[:, r], own, buf)


def grid_distances(free: np.ndarray, source: np.ndarray, h: float, max_rounds: int = 100,
                   tol: float = 1e-7) -> np.ndarray:
    """Shortest 16-connected path lengths from a source cell, for a batch.

    Rounds of Gauss-Seidel sweeps (:func:`_sweep_pair`); a round fixes every
    path with one more change of vertical direction. A world is done after a
    round that improved no cell by more than ``tol``, or when no move could
    improve any of its cells (:func:`_unsettled`), which saves the round that
    would only confirm it; done worlds leave the batch.

    Parameters
    ----------
    free : numpy.ndarray, shape (W, ny, nx), bool
    source : numpy.ndarray, shape (W, 2), int
        ``(j, i)`` source cell per world (must be free to get finite values).
    h : float
        Grid pitch [m].
    max_rounds : int
        Upper bound on rounds (down + up sweep pairs).
    tol : float
        A world is settled when no cell improves, or could improve by one
        move, by more than this [m].

    Returns
    -------
    numpy.ndarray, shape (W, ny, nx)
        Path length [m] from the source cell centre, inf where unreachable.
    """
    w_count, ny, nx = free.shape
    out = np.full((w_count, ny, nx), np.inf)
    dist = np.full((w_count, ny + 2 * _PAD, nx + 2 * _PAD), np.inf)
    dist[np.arange(w_count), source[:, 0] + _PAD, source[:, 1] + _PAD] = 0.0
    dist[:, _PAD:-_PAD, _PAD:-_PAD][~free] = np.inf
    j_fwd, j_bwd = _segment_offsets(free, np.arange(nx) * h)
    blocked = np.where(free, 0.0, np.inf)
    todo = np.arange(w_count)
    # every row before the sources' rows is inf (the down sweep reads only rows before)
    first = int(np.clip(source[:, 0].min(), 0, ny)) if w_count else 0
    for _ in range(max_rounds):
        before = dist[:, _PAD:-_PAD, _PAD:-_PAD].copy()
        _sweep_pair(dist, blocked, j_fwd, j_bwd, h, first)
        first = 0
        with np.errstate(invalid='ignore'):
            going = np.any(before - dist[:, _PAD:-_PAD, _PAD:-_PAD] > tol, axis=(1, 2))
        if going.any():
            going[going] = _unsettled(dist[going], free[going], h, tol)
        out[todo[~going]] = dist[~going, _PAD:-_PAD, _PAD:-_PAD]
        if not going.any():
            return out
        todo, dist, free = todo[going], dist[going], free[going]
        blocked, j_fwd, j_bwd = blocked[going], j_fwd[going], j_bwd[going]
    out[todo] = dist[:, _PAD:-_PAD, _PAD:-_PAD]
    return out


def cell_of(xy: np.ndarray, arena: np.ndarray, h: float, nx: int, ny: int) -> np.ndarray:
    i = np.clip(np.floor((xy[..., 0] - arena[0]) / h), 0, nx - 1).astype(np.int64)
    j = np.clip(np.floor((xy[..., 1] - arena[2]) / h), 0, ny - 1).astype(np.int64)
    return np.stack([j, i], -1)

