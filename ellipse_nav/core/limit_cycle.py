"""Elliptic limit cycles (eqs 6-9) and the avoidance algorithm (Algorithm 2).

The field is evaluated in the ellipse's own frame (centre at the origin, x
along the major axis), where eq 1's ``c x y`` term vanishes. Writing
``F = x^2/A^2 + y^2/B^2`` and ``f = 1 - F``, the field is

    x' = +d (A/B) y + mu x f
    y' = -d (B/A) x + mu y f

with ``d = +1`` clockwise (eq 6) and ``d = -1`` counter-clockwise (eq 7).

Deviation from the paper: eqs 6-7 as printed use ``(+-y, -+x)`` for the
rotation, which is tangent to circles only; for ``A != B`` the printed ellipse
is not an invariant set. The factors ``A/B`` and ``B/A`` make the rotation
tangent to the ellipse, so along trajectories ``F' = 2 mu F f``: ``F`` rises to
1 from inside and falls to 1 from outside, and the ellipse is exactly the
limit cycle. For ``A = B`` this is the paper's field. The paper's eq 9 for
``V = (x^2 + y^2) / 2`` becomes ``V' = 2 mu V f`` on a circle (the printed
equation lacks the 2 and swaps inside and outside).
"""
from __future__ import annotations

import numpy as np

from ellipse_nav.core.geometry import stack_last, to_frame

CLOCKWISE = 1
COUNTER_CLOCKWISE = -1
NO_DIRECTION = 0


def _shape(local_xy, a, b):
    p = np.asarray(local_xy, dtype=float)
    x, y = p[..., 0], p[..., 1]
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    f = 1.0 - (x / a) ** 2 - (y / b) ** 2
    return x, y, a, b, f


def field(local_xy: np.ndarray, a: np.ndarray, b: np.ndarray, direction: np.ndarray,
          mu: float) -> np.ndarray:
    """The limit-cycle vector field in the ellipse frame.

    Parameters
    ----------
    local_xy : array_like, shape (..., 2)
        Positions in the ellipse frame [m].
    a, b : array_like, shape (...)
        Semi-axes of the orbit along the frame's x and y axes [m], > 0.
    direction : array_like of int, shape (...)
        ``CLOCKWISE`` (+1) or ``COUNTER_CLOCKWISE`` (-1).
    mu : float
        Convergence rate [1/s], > 0.

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        ``(x', y')`` [m/s]; only its direction is used as a set point.
    """
    x, y, a, b, f = _shape(local_xy, a, b)
    d = np.asarray(direction, dtype=float)
    r = a / b
    return stack_last(d * r * y + mu * x * f, -d * x / r + mu * y * f)


def field_jacobian(local_xy: np.ndarray, a: np.ndarray, b: np.ndarray,
                   direction: np.ndarray, mu: float) -> np.ndarray:
    """Jacobian of :func:`field` with respect to the position.

    Returns
    -------
    numpy.ndarray, shape (..., 2, 2)
        ``J[..., i, j] = d field_i / d x_j`` [1/s].
    """
    x, y, a, b, f = _shape(local_xy, a, b)
    d = np.asarray(direction, dtype=float)
    r = a / b
    j00 = mu * (f - 2.0 * x * x / (a * a))
    j01 = d * r - 2.0 * mu * x * y / (b * b)
    j10 = -d / r - 2.0 * mu * x * y / (a * a)
    j11 = mu * (f - 2.0 * y * y / (b * b))
    return np.stack([np.stack([j00, j01], -1), np.stack([j10, j11], -1)], -2)


def heading_and_rate(local_xy: np.ndarray, local_velocity: np.ndarray, a: np.ndarray,
                     b: np.ndarray, direction: np.ndarray,
                     mu: float) -> tuple[np.ndarray, np.ndarray]:
    """Desired heading (eq 10) in the ellipse frame and its rate along a motion.

    Parameters
    ----------
    local_xy : array_like, shape (..., 2)
        Robot position in the ellipse frame [m].
    local_velocity : array_like, shape (..., 2)
        Robot velocity in the ellipse frame [m/s].
    a, b, direction, mu
        As in :func:`field`.

    Returns
    -------
    (theta_d, theta_d_dot) : tuple of numpy.ndarray, shape (...)
        ``atan2(y', x')`` [rad] (frame-relative: add the ellipse's yaw) and
        ``d theta_d / dt = (x' y'' - y' x'') / |field|^2`` [rad/s], 0 where
        the field vanishes (the orbit's centre).
    """
    fv = field(local_xy, a, b, direction, mu)
    jac = field_jacobian(local_xy, a, b, direction, mu)
    acc = np.einsum('...ij,...j->...i', jac, np.asarray(local_velocity, dtype=float))
    norm2 = np.sum(fv * fv, axis=-1)
    cross = fv[..., 0] * acc[..., 1] - fv[..., 1] * acc[..., 0]
    with np.errstate(divide='ignore', invalid='ignore'):
        rate = np.where(norm2 > 1e-18, cross / norm2, 0.0)
    return np.arctan2(fv[..., 1], fv[..., 0]), rate


def obstacle_frame(robot_xy: np.ndarray, obstacle_xy: np.ndarray,
                   target_xy: np.ndarray) -> np.ndarray:
    """Robot position in the obstacle-target frame (eq 15).

    The frame's origin is the obstacle centre and its X axis points at the
    target; Y follows the counter-clockwise convention.

    Parameters
    ----------
    robot_xy, obstacle_xy, target_xy : array_like, shape (..., 2)
        World positions [m].

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        ``(x_O, y_O)`` [m].
    """
    obstacle_xy = np.asarray(obstacle_xy, dtype=float)
    to_target = np.asarray(target_xy, dtype=float) - obstacle_xy
    alpha = np.arctan2(to_target[..., 1], to_target[..., 0])
    return to_frame(robot_xy, obstacle_xy, alpha)


def algorithm2(robot_xy: np.ndarray, target_xy: np.ndarray, influence: np.ndarray, xi: float,
               previous_direction: np.ndarray, was_avoiding: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Algorithm 2: orbit size (phase) and direction for the avoided obstacle.

    Parameters
    ----------
    robot_xy, target_xy : array_like, shape (..., 2)
        World positions [m].
    influence : array_like, shape (..., 5)
        Ellipse of influence ``(h, k, A_lc, B_lc, omega)`` of the closest
        constrained obstacle.
    xi : float
        Orbit shrink (attractive phase, ``x_O <= 0``) or growth (repulsive
        phase, ``x_O > 0``) [m].
    previous_direction : array_like of int, shape (...)
        Direction used at the previous step (``NO_DIRECTION`` if none).
    was_avoiding : array_like of bool, shape (...)
        Whether the avoidance controller was active at the previous step;
        if so the previous direction is kept (no oscillation, no local
        minimum between two obstacles).

    Returns
    -------
    (a, b, direction, repulsive) : tuple of numpy.ndarray, shape (...)
        The orbit's semi-axes ``A'_lc, B'_lc`` [m], the direction (+1
        clockwise, -1 counter-clockwise) and whether the phase is repulsive.
    """
    influence = np.asarray(influence, dtype=float)
    local_o = obstacle_frame(robot_xy, influence[..., :2], target_xy)
    repulsive = local_o[..., 0] > 0.0
    delta = np.where(repulsive, xi, -xi)
    a = influence[..., 2] + delta
    b = influence[..., 3] + delta
    fresh = np.where(local_o[..., 1] >= 0.0, CLOCKWISE, COUNTER_CLOCKWISE)
    previous = np.asarray(previous_direction)
    keep = np.asarray(was_avoiding, dtype=bool) & (previous != NO_DIRECTION)
    direction = np.where(keep, previous, fresh).astype(np.int8)
    return a, b, direction, repulsive
