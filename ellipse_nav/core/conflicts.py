"""Conflict rule R2: neighbours too close to pass between are avoided as one.

When two obstacles leave a gap narrower than ``2 (R_R + Margin)``, their
ellipses of influence overlap and their limit cycles conflict: following one
orbit squeezes the robot into the gap, and the closest-obstacle choice of
Algorithm 1 flips between the two. The paper defers such situations to the
authors' earlier orbital-avoidance rules (Adouane 2009b); here the avoided
obstacle and every neighbour within that gap (and, once more, their
neighbours) are enclosed in one virtual ellipse, whose limit cycle goes round
the whole group. The merge is skipped where the virtual ellipse would
contain the robot or the target's ellipse of influence would, since then its
orbit would lead through a real obstacle or never let the robot arrive.

Speed: each pass estimates the gap only to the ``N_CANDIDATES`` obstacles
whose bounding circles come nearest (a bounding-circle gap is a lower bound
of the true gap, so obstacles it rules out can never be merged), and of
those only to the ones whose shadows on the line of centres come within the
merge distance (:func:`separation_bound`, a tighter lower bound); the
enclosing ellipse is built from the members' samples only.
"""
from __future__ import annotations

import numpy as np

from ellipse_nav.core import ellipse
from ellipse_nav.core.geometry import norm2

N_SAMPLES = 12
"""Boundary points per ellipse used to enclose a group."""

PASSES = 2
"""Rounds of neighbour search: the group, then the group's neighbours."""

N_CANDIDATES = 6
"""Per pass, the neighbours (nearest bounding circles first) given the gap estimate."""


def _support_radius(e: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Distance from an ellipse's centre to its boundary along unit ``direction``."""
    rel = np.arctan2(direction[..., 1], direction[..., 0]) - e[..., 4]
    return 1.0 / np.sqrt((np.cos(rel) / e[..., 2]) ** 2 + (np.sin(rel) / e[..., 3]) ** 2)


def gap_estimate(base: np.ndarray, others: np.ndarray) -> np.ndarray:
    """An upper bound of the gap between ``base`` and each of ``others`` [m].

    Two points of each other ellipse are tried (its boundary point facing the
    base's centre, and its point closest to that centre); the smaller
    distance to ``base`` is an upper bound of the true ellipse-ellipse gap
    and is exact for circles.

    Parameters
    ----------
    base : array_like, shape (W, 5)
    others : array_like, shape (W, N, 5)

    Returns
    -------
    numpy.ndarray, shape (W, N)
        Negative where they overlap.
    """
    centre = base[:, None, :2]
    towards = centre - others[..., :2]
    norm = norm2(towards[..., 0], towards[..., 1])
    unit = towards / np.where(norm > 0.0, norm, 1.0)[..., None]
    facing = others[..., :2] + unit * _support_radius(others, unit)[..., None]
    _, nearest = ellipse.distance(others, np.broadcast_to(centre, others[..., :2].shape))
    # both candidate points in one distance call: points (W, N, 2, 2), distances (W, N, 2)
    pair = np.stack([facing, nearest], axis=-2)
    base_b = np.broadcast_to(base[:, None, None, :], pair.shape[:-1] + (5,))
    gap = ellipse.distance_only(base_b, pair).min(axis=-1)
    return np.where(norm > 0.0, gap, -np.inf)


def gap_below(base: np.ndarray, others: np.ndarray, max_gap: float) -> np.ndarray:
    """``gap_estimate(base, others[:, None])[:, 0] < max_gap``, pair by pair, with fewer roots.

    The estimate is the smaller distance of two points of the other ellipse;
    where its boundary point facing the base's centre is already nearer than
    ``max_gap``, the second point (an Eberly root of its own) is not needed.
    The same answer as the estimate for finite ellipses.

    Parameters
    ----------
    base, others : array_like, shape (P, 5)
        Pairs of ellipses ``(h, k, A, B, omega)`` [m, m, m, m, rad].
    max_gap : float
        [m].

    Returns
    -------
    numpy.ndarray of bool, shape (P,)
    """
    towards = base[:, :2] - others[:, :2]
    norm = norm2(towards[:, 0], towards[:, 1])
    unit = towards / np.where(norm > 0.0, norm, 1.0)[:, None]
    facing = others[:, :2] + unit * _support_radius(others, unit)[:, None]
    out = ellipse.distance_only(base, facing) < max_gap
    out |= ~(norm > 0.0)                     # a shared centre: the estimate is -inf
    rest = np.flatnonzero(~out)
    if rest.size:
        _, nearest = ellipse.distance(others[rest], base[rest, :2])
        out[rest] = ellipse.distance_only(base[rest], nearest) < max_gap
    return out


_BOUND_SLACK = 1e-9
"""[m] added to ``max_gap`` before :func:`separation_bound` rules a pair out (rounding)."""


def separation_bound(e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """A lower bound of the distance between two ellipses [m]: their shadows' gap.

    Projected on the line through the centres, each ellipse covers its
    centre plus or minus its support ``sqrt((A u.a)^2 + (B u.b)^2)`` (``u``
    the line's unit vector, ``a``, ``b`` the ellipse's axes); projection
    never lengthens a distance, so every point of one is at least the gap
    between the two intervals from the other. Negative where the shadows
    overlap (nothing is then ruled out), ``-inf`` for a shared centre.
    Exact for circles; for elongated ellipses side by side far tighter than
    the bounding circles.

    Parameters
    ----------
    e1, e2 : array_like, shape (..., 5)
        Ellipses ``(h, k, A, B, omega)`` [m, m, m, m, rad], broadcast together.

    Returns
    -------
    numpy.ndarray, shape (...)
        [m].
    """
    dx, dy = e2[..., 0] - e1[..., 0], e2[..., 1] - e1[..., 1]
    dist = norm2(dx, dy)
    apart = dist > 0.0
    ux, uy = dx / np.where(apart, dist, 1.0), dy / np.where(apart, dist, 1.0)
    return np.where(apart, dist - _support(e1, ux, uy) - _support(e2, ux, uy), -np.inf)


def _support(e: np.ndarray, ux: np.ndarray, uy: np.ndarray) -> np.ndarray:
    """Support ``max (p - c).u`` of ellipses ``e`` (..., 5) along unit ``(ux, uy)`` [m]."""
    c, s = np.cos(e[..., 4]), np.sin(e[..., 4])
    return norm2(e[..., 2] * (ux * c + uy * s), e[..., 3] * (uy * c - ux * s))


def _sum_in_order(x: np.ndarray) -> np.ndarray:
    """Sum over axis 1, term after term, so trailing zeros (masked padding) change nothing.

    ``numpy.sum`` sums in blocks whose rounding depends on the row length,
    so a group's ellipse would depend on the largest group in its batch.
    """
    return np.cumsum(x, axis=1)[:, -1]


def enclosing_ellipse(members: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """An ellipse containing every masked member ellipse (principal axes, then scaled).

    The axes are those of the second moments of ``N_SAMPLES`` equally spaced
    boundary points of each member, taken in closed form (the samples of an
    ellipse average to its centre, and their moments to ``d d^T +
    (A^2 u u^T + B^2 v v^T) / 2`` about the group's centre); the scale makes
    every sample fit, grown by 4 % for the chords between samples.

    Parameters
    ----------
    members : array_like, shape (W, M, 5)
    mask : array_like of bool, shape (W, M)
        At least one member per row.

    Returns
    -------
    numpy.ndarray, shape (W, 5)
        ``(h, k, A, B, omega)`` with ``A >= B > 0``.
    """
    m = mask.astype(float)
    centre = _sum_in_order(members[..., :2] * m[..., None]) / _sum_in_order(m)[:, None]
    d = (members[..., :2] - centre[:, None, :]) * m[..., None]
    cm, sm = np.cos(members[..., 4]), np.sin(members[..., 4])
    a2, b2 = 0.5 * m * members[..., 2] ** 2, 0.5 * m * members[..., 3] ** 2
    cxx = _sum_in_order(d[..., 0] ** 2 + a2 * cm * cm + b2 * sm * sm)
    cyy = _sum_in_order(d[..., 1] ** 2 + a2 * sm * sm + b2 * cm * cm)
    cxy = _sum_in_order(d[..., 0] * d[..., 1] + (a2 - b2) * cm * sm)
    omega = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    u, v = _samples_in_frame(members, m, d, cm, sm, omega)
    a0 = np.maximum(np.abs(u).max(1), 1e-6)
    b0 = np.maximum(np.abs(v).max(1), 1e-6)
    scale = np.sqrt(((u / a0[:, None]) ** 2 + (v / b0[:, None]) ** 2).max(1))
    # N_SAMPLES points of a member leave chords; 4 % covers their sagitta
    a, b = 1.04 * scale * a0, 1.04 * scale * b0
    swap = b > a
    return np.stack([centre[:, 0], centre[:, 1], np.where(swap, b, a), np.where(swap, a, b),
                     np.where(swap, omega + 0.5 * np.pi, omega)], -1)


_COS_T = np.cos(np.linspace(0.0, 2.0 * np.pi, N_SAMPLES, endpoint=False))
_SIN_T = np.sin(np.linspace(0.0, 2.0 * np.pi, N_SAMPLES, endpoint=False))


def _samples_in_frame(members, m, d, cm, sm, omega):
    """The members' boundary samples in the frame at the centre rotated by ``omega``.

    Sample ``t`` of member ``j`` is ``d_j + R(omega_j - omega) (A_j cos t, B_j sin t)``
    there, so only per-member coefficients (shape (W, M)) meet the ``N_SAMPLES``
    angles; masked members give ``(0, 0)``.

    Returns
    -------
    (u, v) : tuple of numpy.ndarray, shapes (W, M * N_SAMPLES)
        [m].
    """
    c, s = np.cos(omega)[:, None], np.sin(omega)[:, None]
    du, dv = d[..., 0] * c + d[..., 1] * s, d[..., 1] * c - d[..., 0] * s
    cd, sd = cm * c + sm * s, sm * c - cm * s          # cos, sin of omega_j - omega
    a, b = m * members[..., 2], m * members[..., 3]
    w = members.shape[0]
    u = (du[..., None] + (a * cd)[..., None] * _COS_T - (b * sd)[..., None] * _SIN_T)
    v = (dv[..., None] + (a * sd)[..., None] * _COS_T + (b * cd)[..., None] * _SIN_T)
    return u.reshape(w, -1), v.reshape(w, -1)


def _grow_pass(obstacles: np.ndarray, mergeable: np.ndarray, members: np.ndarray,
               current: np.ndarray, idx: np.ndarray, max_gap: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One pass of R2 for rows ``idx``: the group grown by its near neighbours.

    Bounding circles give a lower bound of every gap: only the nearest
    ``N_CANDIDATES`` that may be within ``max_gap`` are candidates, and of
    those only the ones whose :func:`separation_bound` is within it too get
    the gap estimate (:func:`gap_below`).

    Returns
    -------
    (idx, group, virtual) : tuple
        The rows that grew, their new member masks ``(len(idx), N)`` and the
        ellipses enclosing the new groups ``(len(idx), 5)``.
    """
    cur = current[idx]
    circle_gap = norm2(*(obstacles[idx, :, :2] - cur[:, None, :2]).transpose(2, 0, 1)) \
        - obstacles[idx, :, 2] - cur[:, None, 2]
    open_ = mergeable[idx] & ~members[idx] & (circle_gap < max_gap)
    some = open_.any(axis=1)                  # rows with no candidate cannot grow
    idx, cur, open_, circle_gap = idx[some], cur[some], open_[some], circle_gap[some]
    key = np.where(open_, circle_gap, np.inf)
    k = min(N_CANDIDATES, key.shape[1])
    cols = np.argpartition(key, k - 1, axis=1)[:, :k]
    # the gap estimate only for the candidate pairs (r, c) that may be within max_gap
    r, c = np.nonzero(np.isfinite(np.take_along_axis(key, cols, axis=1)))
    others = obstacles[idx[r], cols[r, c]]
    # pairs whose shadows on the line of centres leave max_gap cannot merge
    open_pair = separation_bound(cur[r], others) < max_gap + _BOUND_SLACK
    r, c, others = r[open_pair], c[open_pair], others[open_pair]
    near = np.zeros((idx.size, key.shape[1]), dtype=bool)
    near[r, cols[r, c]] = gap_below(cur[r], others, max_gap)
    grow = near.any(axis=1)
    idx, near = idx[grow], near[grow]
    if idx.size == 0:
        return idx, near, np.zeros((0, 5))
    group = members[idx] | near
    m = min(int(group.sum(axis=1).max()), group.shape[1])
    pick = np.argsort(~group, axis=1, kind='stable')[:, :m]      # members first
    sub = np.arange(idx.size)[:, None]
    return idx, group, enclosing_ellipse(obstacles[idx[:, None], pick], group[sub, pick])


def _acceptable(virtual: np.ndarray, robot_xy: np.ndarray, target_xy: np.ndarray,
                growth: float) -> np.ndarray:
    """A merge must contain neither the robot nor, grown, the target."""
    return (ellipse.implicit(virtual, robot_xy) > 1.0) \
        & (ellipse.implicit(ellipse.inflate(virtual, growth), target_xy) > 1.0)


def _start(obstacles, valid, active, mergeable):
    """The avoided obstacle, its member mask and the rows R2 may grow."""
    rows = np.arange(obstacles.shape[0])
    mergeable = valid if mergeable is None else valid & mergeable
    col = np.maximum(active, 0)
    members = np.zeros(valid.shape, dtype=bool)
    members[rows, col] = active >= 0
    work = (active >= 0) & mergeable[rows, col] & (mergeable.sum(axis=1) > 1)
    return obstacles[rows, col], members, work, mergeable


def merge_neighbours(obstacles: np.ndarray, valid: np.ndarray, active: np.ndarray,
                     robot_xy: np.ndarray, target_xy: np.ndarray, growth: float,
                     max_gap: float, mergeable: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Rule R2: the obstacle to avoid, merged with the neighbours it conflicts with.

    Parameters
    ----------
    obstacles : array_like, shape (W, N, 5)
    valid : array_like of bool, shape (W, N)
    active : array_like of int, shape (W,)
        The closest constrained obstacle (Algorithm 1), -1 for none.
    robot_xy, target_xy : array_like, shape (W, 2)
    growth : float
        ``R_R + Margin`` [m].
    max_gap : float
        Neighbours closer than this are merged [m], e.g. ``2 (R_R + Margin)``.
    mergeable : array_like of bool, shape (W, N), optional
        Obstacles that may take part in a merge (default: every valid one);
        walls are avoided on their own, never enclosed.

    Returns
    -------
    (avoided, merged) : tuple
        The ellipse to avoid, shape (W, 5), and whether it is a merge, (W,).
    """
    base, members, work, mergeable = _start(obstacles, valid, active, mergeable)
    merged = np.zeros(obstacles.shape[0], dtype=bool)
    current = base.copy()
    for _ in range(PASSES):
        idx = np.flatnonzero(work)
        if idx.size == 0:
            break
        idx, group, virtual = _grow_pass(obstacles, mergeable, members, current, idx, max_gap)
        ok = _acceptable(virtual, robot_xy[idx], target_xy[idx], growth)
        idx, group, virtual = idx[ok], group[ok], virtual[ok]
        members[idx] = group
        current[idx] = virtual
        merged[idx] = True
        work[:] = False
        work[idx] = True
    return current, merged


def merge_stages(obstacles: np.ndarray, valid: np.ndarray, max_gap: float,
                 mergeable: np.ndarray | None = None, rows: np.ndarray | None = None,
                 cols: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """R2's obstacle-only work for chosen avoided obstacles, to be reused.

    :func:`merge_neighbours` depends on the robot and the target only
    through its acceptance test; this runs its passes with obstacle
    ``cols[i]`` of world ``rows[i]`` as the avoided one, accepting every
    merge, so that :func:`merge_from_stages` can replay the acceptance on
    each step.

    Parameters
    ----------
    obstacles : array_like, shape (W, N, 5)
    valid : array_like of bool, shape (W, N)
    max_gap : float
        [m], as for :func:`merge_neighbours`.
    mergeable : array_like of bool, shape (W, N), optional
    rows, cols : array_like of int, shape (M,), optional
        The (world, avoided obstacle) pairs; default every pair.

    Returns
    -------
    (stages, grew) : tuple
        ``stages[i, k]`` (shape (M, PASSES + 1, 5)) is the ellipse after
        ``k`` accepted passes (``k = 0``: the obstacle itself);
        ``grew[i, k]`` (shape (M, PASSES)) whether pass ``k + 1`` found
        neighbours.
    """
    w, n = valid.shape
    if (rows is None) != (cols is None):
        raise ValueError('merge_stages needs both rows and cols, or neither')
    if rows is None:
        rows, cols = np.repeat(np.arange(w), n), np.tile(np.arange(n), w)
    sub = obstacles[rows]
    base, members, work, mergeable_sub = _start(
        sub, valid[rows], cols, None if mergeable is None else mergeable[rows])
    current = base.copy()
    stages = np.empty((rows.size, PASSES + 1, 5))
    stages[:, 0] = base
    grew = np.zeros((rows.size, PASSES), dtype=bool)
    for k in range(PASSES):
        idx = np.flatnonzero(work)
        if idx.size:
            idx, group, virtual = _grow_pass(sub, mergeable_sub, members, current, idx, max_gap)
            members[idx] = group
            current[idx] = virtual
        grew[idx, k] = True
        work[:] = False
        work[idx] = True
        stages[:, k + 1] = current
    return stages, grew


def merge_from_stages(stages: np.ndarray, grew: np.ndarray, active: np.ndarray,
                      robot_xy: np.ndarray, target_xy: np.ndarray, growth: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`merge_neighbours` from :func:`merge_stages`: only the acceptance tests run.

    Parameters
    ----------
    stages, grew : numpy.ndarray, shapes (W, PASSES + 1, 5), (W, PASSES)
        From :func:`merge_stages` for each world's avoided obstacle.
    active : array_like of int, shape (W,)
    robot_xy, target_xy : array_like, shape (W, 2)
    growth : float

    Returns
    -------
    (avoided, stage) : tuple
        The ellipse to avoid, shape (W, 5), and the number of accepted
        passes, shape (W,) (``stage > 0``: a merge).
    """
    ok = grew & _acceptable(stages[:, 1:], robot_xy[:, None, :], target_xy[:, None, :], growth)
    stage = np.where(np.asarray(active) >= 0, np.cumprod(ok, axis=1).sum(axis=1), 0)
    return stages[np.arange(stages.shape[0]), stage], stage
