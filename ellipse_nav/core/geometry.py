"""Planar geometry shared by the core: angle wrapping and frame changes."""
from __future__ import annotations

import numpy as np


def stack_last(*arrays: np.ndarray) -> np.ndarray:
    """``numpy.stack(arrays, -1)`` for arrays of one shape, without its checks.

    The same values and dtype; a few microseconds faster a call, which is
    most of the call on the small arrays of one robot's control step.

    Parameters
    ----------
    *arrays : numpy.ndarray, shape (...)
        All of the same shape.

    Returns
    -------
    numpy.ndarray, shape (..., len(arrays))
    """
    out = np.empty(arrays[0].shape + (len(arrays),), dtype=np.result_type(*arrays))
    for k, a in enumerate(arrays):
        out[..., k] = a
    return out


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi).

    Parameters
    ----------
    angle : array_like, shape (...)
        Angles [rad].

    Returns
    -------
    numpy.ndarray, shape (...)
        The same angles in [-pi, pi) [rad]. Just below an odd multiple of
        -pi the modulo rounds up to pi; that gives -pi instead.
    """
    out = np.mod(np.asarray(angle, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    edge = out >= np.pi
    return np.where(edge, -np.pi, out)[()] if edge.any() else out


def rotation_matrix(angle: np.ndarray | float) -> np.ndarray:
    """Return 2-D rotation matrices.

    Parameters
    ----------
    angle : array_like, shape (...)
        Rotation angles [rad], counter-clockwise positive.

    Returns
    -------
    numpy.ndarray, shape (..., 2, 2)
        ``[[cos, -sin], [sin, cos]]`` for each angle.
    """
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def to_frame(points: np.ndarray, origin: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Express world points in a frame at ``origin`` rotated by ``angle``.

    This is the inverse homogeneous transform of eq 15 of the paper.

    Parameters
    ----------
    points : array_like, shape (..., 2)
        Points in the world frame [m].
    origin : array_like, shape (..., 2)
        Origin of the frame in the world frame [m].
    angle : array_like, shape (...)
        Yaw of the frame's x axis in the world frame [rad].

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        The points in the frame [m].
    """
    d = np.asarray(points, dtype=float) - np.asarray(origin, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    return stack_last(c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1])


def from_frame(points: np.ndarray, origin: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Inverse of :func:`to_frame`: frame coordinates back to the world frame.

    Parameters
    ----------
    points : array_like, shape (..., 2)
        Points in the frame [m].
    origin : array_like, shape (..., 2)
        Origin of the frame in the world frame [m].
    angle : array_like, shape (...)
        Yaw of the frame's x axis [rad].

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        The points in the world frame [m].
    """
    p = np.asarray(points, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    return stack_last(c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]) \
        + np.asarray(origin, dtype=float)


def rotate_vectors(vectors: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Rotate free vectors (no translation) by ``angle``.

    Parameters
    ----------
    vectors : array_like, shape (..., 2)
    angle : array_like, shape (...)
        [rad], counter-clockwise positive.

    Returns
    -------
    numpy.ndarray, shape (..., 2)
    """
    v = np.asarray(vectors, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    return stack_last(c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1])


def norm2(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``sqrt(x^2 + y^2)``, several times faster than ``numpy.hypot`` on large arrays.

    Without hypot's guard against overflow: for magnitudes below 1e150,
    far beyond any length in metres here.

    Parameters
    ----------
    x, y : array_like, broadcastable

    Returns
    -------
    numpy.ndarray
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    return np.sqrt(x * x + y * y)


def dot2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products of 2-vectors, ``a[..., 0] b[..., 0] + a[..., 1] b[..., 1]``.

    The same bits as ``numpy.sum(a * b, axis=-1)``, without a reduction over
    an axis of length 2 (numpy's slowest case).

    Parameters
    ----------
    a, b : numpy.ndarray, shape (..., 2), broadcastable

    Returns
    -------
    numpy.ndarray, shape (...)
    """
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def ray_box_exit(origins: np.ndarray, directions: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Distance along rays from inside an axis-aligned box to its boundary.

    For a room's walls seen from inside: the smallest positive ``t`` with
    ``origin + t direction`` on a side.

    Parameters
    ----------
    origins : array_like, shape (..., 2)
        Ray origins [m]; a point on a side or outside the box gives 0 (a
        sensor at or past a wall touches it).
    directions : array_like, shape (..., 2)
        Unit directions, broadcast against ``origins``.
    box : array_like, shape (..., 4)
        ``xmin, xmax, ymin, ymax`` [m], broadcast against ``origins[..., 0]``.

    Returns
    -------
    numpy.ndarray, shape (...)
        [m], finite for any non-zero direction.
    """
    o = np.asarray(origins, dtype=float)
    d = np.asarray(directions, dtype=float)
    box = np.asarray(box, dtype=float)
    xmin, xmax, ymin, ymax = (box[..., i] for i in range(4))
    with np.errstate(divide='ignore', invalid='ignore'):
        tx = np.where(d[..., 0] > 0.0, (xmax - o[..., 0]) / d[..., 0],
                      np.where(d[..., 0] < 0.0, (xmin - o[..., 0]) / d[..., 0], np.inf))
        ty = np.where(d[..., 1] > 0.0, (ymax - o[..., 1]) / d[..., 1],
                      np.where(d[..., 1] < 0.0, (ymin - o[..., 1]) / d[..., 1], np.inf))
    inside = (o[..., 0] > xmin) & (o[..., 0] < xmax) & (o[..., 1] > ymin) & (o[..., 1] < ymax)
    return np.where(inside, np.minimum(tx, ty), 0.0)
