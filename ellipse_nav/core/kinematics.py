"""Unicycle kinematics of the Khepera III (eq 2 of the paper) and wheel maps."""
from __future__ import annotations

import numpy as np

from ellipse_nav.core.geometry import wrap_angle


def point_velocity(pose: np.ndarray, v: np.ndarray, w: np.ndarray,
                   l1: float = 0.0, l2: float = 0.0) -> np.ndarray:
    """Velocity of the body point ``(l1, l2)`` of a unicycle (eq 2).

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        ``(x, y, theta)`` of the axle centre [m, m, rad].
    v, w : array_like, shape (...)
        Forward speed of the axle centre [m/s] and yaw rate [rad/s].
    l1, l2 : float
        The point in the robot frame [m] (x forward, y left).

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        ``(x_dot, y_dot, theta_dot)`` of the point [m/s, m/s, rad/s].
    """
    theta = np.asarray(pose, dtype=float)[..., 2]
    c, s = np.cos(theta), np.sin(theta)
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    return np.stack([c * v + (-l2 * c - l1 * s) * w,
                     s * v + (-l2 * s + l1 * c) * w,
                     np.broadcast_to(w, np.broadcast(v, w, theta).shape)], -1)


def integrate(pose: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """Advance axle-centre poses by ``dt`` at constant ``(v, w)``, exactly (an arc).

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        ``(x, y, theta)`` [m, m, rad].
    v, w : array_like, shape (...)
        [m/s], [rad/s].
    dt : float
        Step [s].

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        The new poses, theta wrapped to [-pi, pi).
    """
    pose = np.asarray(pose, dtype=float)
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    theta = pose[..., 2]
    dtheta = w * dt
    # sin(x)/x, written so that it is exact at x = 0 and smooth nearby
    half = 0.5 * dtheta
    sinc = np.sinc(half / np.pi)
    dist = v * dt * sinc
    mid = theta + half
    return np.stack([pose[..., 0] + dist * np.cos(mid),
                     pose[..., 1] + dist * np.sin(mid),
                     wrap_angle(theta + dtheta)], -1)


def wheel_speeds(v: np.ndarray, w: np.ndarray, wheel_base: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right wheel ground speeds of a differential drive [m/s].

    Parameters
    ----------
    v, w : array_like, shape (...)
        [m/s], [rad/s].
    wheel_base : float
        Distance between the wheels [m].

    Returns
    -------
    (left, right) : tuple of numpy.ndarray, shape (...)
    """
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    return v - 0.5 * wheel_base * w, v + 0.5 * wheel_base * w


def body_velocity(left: np.ndarray, right: np.ndarray,
                  wheel_base: float) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`wheel_speeds`: ``(v, w)`` from wheel speeds [m/s]."""
    left = np.asarray(left, dtype=float)
    right = np.asarray(right, dtype=float)
    return 0.5 * (left + right), (right - left) / wheel_base
