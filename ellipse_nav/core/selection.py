"""Algorithm 1 of the paper: hierarchical action selection.

An obstacle is *constrained* when the segment from the robot to the target
(the line ``l`` of Fig. 1) crosses its ellipse of influence. If any is,
obstacle avoidance is active and the closest constrained obstacle (smallest
robot-to-obstacle distance ``D_RO``, Eberly 2008) is the one avoided;
otherwise the robot is attracted to the target.

Deviation R3 (``handover`` argument, ``NavGains.handover``): obstacles
closer than a hand-over distance are candidates too.

Deviation R14 (``NavGains.close_target``, applied by
``navigator.algorithm_1`` with :func:`holds_target` and
:func:`final_approach`): a target closer than ``R_R + Margin`` to an
obstacle keeps that obstacle constrained (or, with R3, a candidate), so the
robot orbits it and never comes within ``R_T`` of a target closer than about
``R_R + Margin + xi - R_T`` to it (more for a flat obstacle's side, where
R5's orbit runs farther out). With R14 the robot is attracted once the
straight way to ``APPROACH_REACH R_T`` short of the target keeps R9's
clearance plus ``APPROACH_SLACK`` from the obstacles that hold the target
and misses the ellipses of influence of the others; it stays attracted
while the way keeps that clearance plus ``APPROACH_KEEP`` (< 0).

Speed (no change of
the result): ``D_RO`` is computed by Eberly only for the ``N_EXACT``
candidates with the smallest :func:`lower_bound`; a row where a skipped
candidate's bound is below the best exact distance is recomputed in full,
so the argmin is the one a full computation gives.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ellipse_nav.core import ellipse
from ellipse_nav.core.geometry import dot2, norm2


@dataclass(frozen=True)
class Selection:
    """Result of Algorithm 1 for a batch of robots.

    Attributes
    ----------
    constrained : numpy.ndarray of bool, shape (W, N)
        Obstacles whose ellipse of influence meets the robot-target segment.
    distance : numpy.ndarray, shape (W, N)
        Signed robot-centre to obstacle distance ``D_RO`` [m] (negative
        inside), exact (Eberly) for the candidates that were ranked and a
        lower bound (:func:`lower_bound`) for the others; ``inf`` for
        invalid (padding) obstacles.
    active : numpy.ndarray of int, shape (W,)
        Index of the closest constrained obstacle, -1 when none.
    """

    constrained: np.ndarray
    distance: np.ndarray
    active: np.ndarray

    @property
    def avoiding(self) -> np.ndarray:
        """Whether obstacle avoidance is the active controller, shape (W,)."""
        return self.active >= 0


N_EXACT = 8
"""Obstacles per robot given an exact Eberly distance in :func:`select`."""

APPROACH_SLACK = 0.01
"""R14: clearance [m] a final approach needs beyond ``R_R`` + R9's clearance to start."""

APPROACH_KEEP = -0.01
"""R14: clearance [m] beyond ``R_R`` + R9's clearance that keeps a final approach going.

Below the start's by two standard deviations of the simulator's perception
noise: with the same value for both, the perceived way's clearance crossed
it from step to step and the mode chattered (docs/experiments.md, R14)."""

APPROACH_REACH = 0.9
"""R14: the final approach is tested to this fraction of ``R_T`` short of the target."""

APPROACH_SAMPLES = 33
"""R14: points along the final approach at which its clearance is measured."""


def select(robot_xy: np.ndarray, target_xy: np.ndarray, obstacles: np.ndarray,
           valid: np.ndarray, growth: float, handover: float | None = None,
           n_exact: int = N_EXACT) -> Selection:
    """Run Algorithm 1 (and, with ``handover``, the safety hand-over R3).

    Parameters
    ----------
    robot_xy : array_like, shape (W, 2)
        Robot (axle-centre) positions [m].
    target_xy : array_like, shape (W, 2)
        Target centres [m].
    obstacles : array_like, shape (W, N, 5)
        Obstacle ellipses ``(h, k, A, B, omega)``; padding rows are ignored.
    valid : array_like of bool, shape (W, N)
        Which rows of ``obstacles`` are real.
    growth : float
        ``R_R + Margin``, added to both semi-axes for the ellipse of influence [m].
    handover : float, optional
        Deviation R3: every obstacle closer than this (``D_RO`` [m]) is a
        candidate too, constrained or not, so the robot never runs into an
        obstacle while following a farther one's orbit. None: the paper.
    n_exact : int
        Candidates (smallest lower bounds first) whose exact ``D_RO`` is
        computed; rows where that cannot prove the minimum fall back to all.

    Returns
    -------
    Selection
    """
    robot_xy = np.asarray(robot_xy, dtype=float)
    target_xy = np.asarray(target_xy, dtype=float)
    obstacles = np.asarray(obstacles, dtype=float)
    valid = np.asarray(valid, dtype=bool)
    w, n = obstacles.shape[0], obstacles.shape[-2]
    if n == 0:
        empty = np.zeros((w, 0))
        return Selection(empty.astype(bool), empty, np.full(w, -1, dtype=int))
    safe = np.where(valid[..., None], obstacles, _FAR_AWAY)
    constrained = _crossing(safe, valid, robot_xy, target_xy, growth)
    lower = np.where(valid, lower_bound(safe, robot_xy[:, None, :]), np.inf)
    maybe = constrained if handover is None else constrained | (valid & (lower < handover))
    d_ro = _exact_where_needed(safe, robot_xy, np.where(maybe, lower, np.inf), lower, n_exact)
    candidate = constrained if handover is None else constrained | (valid & (d_ro < handover))
    ranked = np.where(candidate, d_ro, np.inf)
    active = np.where(candidate.any(axis=-1), np.argmin(ranked, axis=-1), -1)
    return Selection(constrained, d_ro, active)


def holds_target(obstacles: np.ndarray, valid: np.ndarray, target_xy: np.ndarray,
                 clearance: float) -> np.ndarray:
    """R14: which obstacles are closer than ``clearance`` to the target, shape (W, N).

    Parameters
    ----------
    obstacles : array_like, shape (W, N, 5)
        ``A >= B`` (the cheap bound that skips far pairs assumes it).
    valid : array_like of bool, shape (W, N)
    target_xy : array_like, shape (W, 2)
        [m].
    clearance : float
        [m], e.g. ``R_R + Margin``: the target is then in the obstacle's
        TRUE ``R_R + Margin`` neighbourhood (Eberly distance; only the pairs
        whose :func:`lower_bound` comes that close are computed).

    Returns
    -------
    numpy.ndarray of bool, shape (W, N)
    """
    valid = np.asarray(valid, dtype=bool)
    target_xy = np.asarray(target_xy, dtype=float)
    safe = np.where(valid[..., None], np.asarray(obstacles, dtype=float), _FAR_AWAY)
    near = valid & (lower_bound(safe, target_xy[:, None, :]) < clearance)
    out = np.zeros(valid.shape, dtype=bool)
    i, j = np.nonzero(near)
    if i.size:
        out[i, j] = ellipse.distance_only(safe[i, j], target_xy[i]) < clearance
    return out


def final_approach(obstacles: np.ndarray, valid: np.ndarray, holds: np.ndarray,
                   robot_xy: np.ndarray, target_xy: np.ndarray, growth: float,
                   clearance: np.ndarray | float, target_radius: float) -> np.ndarray:
    """R14: may the robot go straight to within ``R_T`` of its target? Shape (W,).

    The segment runs from the robot to the point ``APPROACH_REACH R_T``
    short of the target (a robot nearer than that is its own end). It
    must keep a TRUE distance of ``clearance`` from each obstacle that
    ``holds`` the target (Eberly distances at ``APPROACH_SAMPLES`` points
    along it: a grown ellipse would overstate the room at a flat side) and
    miss the others' ellipses of influence (grown by ``growth``).

    Parameters
    ----------
    obstacles : array_like, shape (W, N, 5)
    valid, holds : array_like of bool, shape (W, N)
        Real rows; rows closer to the target than ``growth``
        (:func:`holds_target`).
    robot_xy, target_xy : array_like, shape (W, 2)
        [m].
    growth : float
        ``R_R + Margin`` [m].
    clearance : float or array_like, shape (W,)
        The clearance kept from the obstacles that hold the target [m].
    target_radius : float
        ``R_T`` [m].

    Returns
    -------
    numpy.ndarray of bool, shape (W,)
    """
    valid, holds = np.asarray(valid, dtype=bool), np.asarray(holds, dtype=bool)
    robot_xy = np.asarray(robot_xy, dtype=float)
    target_xy = np.asarray(target_xy, dtype=float)
    safe = np.where(valid[..., None], np.asarray(obstacles, dtype=float), _FAR_AWAY)
    off = robot_xy - target_xy
    dist = norm2(off[:, 0], off[:, 1])
    short = np.minimum(APPROACH_REACH * target_radius, dist) / np.maximum(dist, 1e-12)
    end = target_xy + off * short[:, None]
    others = valid & ~holds & ellipse.segment_hits_filled(
        ellipse.inflate(safe, growth), robot_xy[:, None, :], end[:, None, :])
    free = ~others.any(axis=1)
    i, j = np.nonzero(holds & valid & free[:, None])
    if i.size:
        t = np.linspace(0.0, 1.0, APPROACH_SAMPLES)[None, :, None]
        pts = robot_xy[i][:, None, :] + t * (end[i] - robot_xy[i])[:, None, :]
        need = np.broadcast_to(np.asarray(clearance, dtype=float), free.shape)[i]
        near = ellipse.distance_only(safe[i, j][:, None, :], pts).min(axis=1) < need
        free[i[near]] = False
    return free


def _crossing(safe, valid, robot_xy, target_xy, growth):
    """Which ellipses of influence the robot-target segments cross, shape (W, N).

    The exact test runs only on the pairs whose bounding circle (radius
    ``A + growth``) comes within reach of the segment: the others cannot
    cross it.
    """
    p0, p1 = robot_xy[:, None, :], target_xy[:, None, :]
    seg = p1 - p0
    length2 = np.maximum(dot2(seg, seg), 1e-18)
    rel = safe[..., :2] - p0
    t = np.clip(dot2(rel, seg) / length2, 0.0, 1.0)
    off = rel - t[..., None] * seg
    reach = safe[..., 2] + growth
    near = valid & (dot2(off, off) <= reach * reach * (1.0 + 1e-9) + 1e-12)
    out = np.zeros(valid.shape, dtype=bool)
    w_idx, n_idx = np.nonzero(near)
    if w_idx.size:
        out[w_idx, n_idx] = ellipse.segment_intersects(
            ellipse.inflate(safe[w_idx, n_idx], growth), robot_xy[w_idx], target_xy[w_idx])
    return out


def _exact_where_needed(safe, robot_xy, key, lower, k):
    """``D_RO``: exact for the ``k`` smallest ``key`` per row, ``lower`` elsewhere.

    Only finite keys get the exact distance. A row where the ``k``-th
    smallest key is below the smallest exact distance found might hide a
    closer candidate: it is computed in full.
    """
    w, n = key.shape
    if n <= k:
        return _exact_at(safe, robot_xy, key, lower, np.arange(w)[:, None], np.arange(n)[None])
    idx = np.argpartition(key, k - 1, axis=1)[:, :k]
    rows = np.arange(w)[:, None]
    d_k = _exact_at(safe, robot_xy, key, np.full(idx.shape, np.inf), rows, idx)
    out = lower.copy()
    out[rows, idx] = np.where(np.isfinite(d_k), d_k, lower[rows, idx])
    rest = np.where(np.isfinite(key), key, np.inf)
    rest[rows, idx] = np.inf
    unsure = np.flatnonzero(rest.min(axis=1) < d_k.min(axis=1))
    if unsure.size:
        out[unsure] = _exact_at(safe[unsure], robot_xy[unsure], key[unsure], lower[unsure],
                                np.arange(unsure.size)[:, None], np.arange(n)[None])
    return out


def _exact_at(safe, robot_xy, key, fill, rows, cols):
    """Eberly ``D_RO`` at ``(rows, cols)`` (broadcast) where ``key`` is finite, ``fill`` elsewhere."""
    rows, cols = np.broadcast_arrays(rows, cols)
    out = np.array(np.broadcast_to(fill, rows.shape), dtype=float)
    i, j = np.nonzero(np.isfinite(key[rows, cols]))
    if i.size:
        r = rows[i, j]
        out[i, j] = ellipse.distance_only(safe[r, cols[i, j]], robot_xy[r])
    return out


def lower_bound(e: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A cheap lower bound of the signed distance from points to ellipses [m].

    Every boundary point has ``|x| <= A``, ``|y| <= B`` in the ellipse frame
    and lies within ``A`` of the centre, so the distance is at least the
    largest of ``|p - c| - A``, ``|x_p| - A`` and ``|y_p| - B`` (the second
    and third are tight for flat walls). Used to skip exact Eberly calls.

    Parameters
    ----------
    e : array_like, shape (..., 5)
    p : array_like, shape (..., 2)

    Returns
    -------
    numpy.ndarray, shape (...)
        Never above :func:`ellipse.distance_only` (for points outside;
        inside, both are <= 0 and the bound may be above: callers compare
        bounds with positive thresholds only).
    """
    loc = ellipse.to_local(e, p)
    x, y = np.abs(loc[..., 0]), np.abs(loc[..., 1])
    a, b = e[..., 2], e[..., 3]
    return np.maximum(np.maximum(norm2(x, y) - a, x - a), y - b)


_FAR_AWAY = np.array([1e9, 1e9, 1.0, 1.0, 0.0])
"""A harmless stand-in for padding rows, so the geometry never sees NaN."""
