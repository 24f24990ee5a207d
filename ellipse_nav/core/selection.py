"""Algorithm 1 of the paper: hierarchical action selection.

An obstacle is *constrained* when the segment from the robot to the target
(the line ``l`` of Fig. 1) crosses its ellipse of influence. If any is,
obstacle avoidance is active and the closest constrained obstacle (smallest
robot-to-obstacle distance ``D_RO``, Eberly 2008) is the one avoided;
otherwise the robot is attracted to the target.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ellipse_nav.core import ellipse


@dataclass(frozen=True)
class Selection:
    """Result of Algorithm 1 for a batch of robots.

    Attributes
    ----------
    constrained : numpy.ndarray of bool, shape (W, N)
        Obstacles whose ellipse of influence meets the robot-target segment.
    distance : numpy.ndarray, shape (W, N)
        Signed robot-centre to obstacle distance ``D_RO`` [m] (negative
        inside); ``inf`` for invalid (padding) obstacles.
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


def select(robot_xy: np.ndarray, target_xy: np.ndarray, obstacles: np.ndarray,
           valid: np.ndarray, growth: float) -> Selection:
    """Run Algorithm 1.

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

    Returns
    -------
    Selection
    """
    robot_xy = np.asarray(robot_xy, dtype=float)
    target_xy = np.asarray(target_xy, dtype=float)
    obstacles = np.asarray(obstacles, dtype=float)
    valid = np.asarray(valid, dtype=bool)
    if obstacles.shape[-2] == 0:
        w = robot_xy.shape[0]
        empty = np.zeros((w, 0))
        return Selection(empty.astype(bool), empty, np.full(w, -1, dtype=int))
    safe = np.where(valid[..., None], obstacles, _FAR_AWAY)
    influence = ellipse.inflate(safe, growth)
    crossing = ellipse.segment_intersects(influence, robot_xy[:, None, :], target_xy[:, None, :])
    constrained = crossing & valid
    d_ro = np.where(valid, ellipse.distance_only(safe, robot_xy[:, None, :]), np.inf)
    ranked = np.where(constrained, d_ro, np.inf)
    active = np.where(constrained.any(axis=-1), np.argmin(ranked, axis=-1), -1)
    return Selection(constrained, d_ro, active)


_FAR_AWAY = np.array([1e9, 1e9, 1.0, 1.0, 0.0])
"""A harmless stand-in for padding rows, so the geometry never sees NaN."""
