"""Ellipse geometry: parameterisations, implicit value, distance, intersections.

An ellipse is a float row ``(h, k, A, B, omega)``: centre ``(h, k)`` [m],
semi-axes ``A >= B > 0`` [m] and ``omega`` [rad], the yaw of the major axis
in the REP-103 world frame (counter-clockwise positive). Many ellipses are an
array of shape ``(..., 5)``; every function here is vectorised over leading
axes and broadcasts them against the points, e.g. ``e`` of shape ``(W, N, 5)``
with ``p`` of shape ``(W, 1, 2)``.

The distance to an ellipse follows D. Eberly, *Distance from a point to an
ellipse, an ellipsoid, or a hyperellipsoid* (Geometric Tools, 2008, cited by
Adouane et al. 2011): reflection to the first quadrant, the axis special
cases, and the root of the reduced function of the quartic, here found on
whole arrays by a few Newton steps on a fixed-point form, with Eberly's
bracketed (bisection) search for the points that have not converged.

Implicit form (eq 1 of Adouane, Benzerrouk, Martinet 2011)::

    a (x - h)^2 + b (y - k)^2 + c (x - h)(y - k) = 1

Writing the rotation into eq 1 gives ``a = cos^2/A^2 + sin^2/B^2``,
``b = sin^2/A^2 + cos^2/B^2`` and ``c = sin(2 omega) (1/A^2 - 1/B^2)``, so
``b - a = cos(2 omega) D`` and ``c = -sin(2 omega) D`` with
``D = 1/B^2 - 1/A^2 >= 0``. Hence ``2 omega = atan2(-c, b - a)``: the paper's
``Omega = 0.5 atan(c / (b - a))`` is ``-omega`` (wrong sign for REP-103 yaw)
and loses the quadrant when ``b < a``.
"""
from __future__ import annotations

import math

import numpy as np

from ellipse_nav.core.geometry import (dot2, from_frame, norm2, rotate_vectors, stack_last,
                                        to_frame, wrap_angle)

H, K, A, B, OMEGA = range(5)

__all__ = ['H', 'K', 'A', 'B', 'OMEGA', 'EllipseError', 'validate', 'canonical',
           'params_to_coeffs', 'coeffs_to_params', 'to_local', 'implicit', 'distance',
           'distance_only', 'distance_local', 'segment_intersects', 'segment_hits_filled', 'ray_intersect',
           'inflate', 'bounding_circle', 'points_on']

#: Newton steps of the fast distance root search (:func:`_root_newton`).
_N_FAST = 6
#: Relative size of the last fast step below which the root counts as converged.
_FAST_TOL = 1e-8
#: Bisection steps (on a logarithmic scale) of the fallback root search.
_N_BISECT = 20
#: Safeguarded Newton steps that polish the root after the bisection.
_N_NEWTON = 4
#: Below this z1 = y/B a point counts as on the major axis (exact formula there).
_TINY = 1e-100
#: Up to this many points the distance runs point by point on Python floats
#: (:func:`_closest_scalar`): the same operations in the same order, so the
#: same bits, without numpy's cost per call on tiny arrays (one robot).
_SCALAR_MAX = 16


class EllipseError(ValueError):
    """An array that should hold ellipses (or eq 1 coefficients) does not."""


def _as_ellipses(e: np.ndarray) -> np.ndarray:
    e = np.asarray(e, dtype=float)
    if e.shape[-1:] != (5,):
        raise EllipseError(f'ellipses must have shape (..., 5), got {e.shape}')
    return e


def _as_points(p: np.ndarray, name: str = 'points') -> np.ndarray:
    p = np.asarray(p, dtype=float)
    if p.shape[-1:] != (2,):
        raise EllipseError(f'{name} must have shape (..., 2), got {p.shape}')
    return p


def validate(e: np.ndarray) -> np.ndarray:
    """Check ellipses and return them as a float array.

    Parameters
    ----------
    e : array_like, shape (..., 5)
        Ellipses ``(h, k, A, B, omega)``.

    Returns
    -------
    numpy.ndarray, shape (..., 5)
        The same ellipses as floats.

    Raises
    ------
    EllipseError
        On a wrong shape, a non-finite value, a non-positive semi-axis or
        ``B > A``; the message gives the first offending index.
    """
    e = _as_ellipses(e)
    bad = ~np.isfinite(e).all(axis=-1)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise EllipseError(f'ellipse {idx} has a non-finite value: {e[idx].tolist()}')
    bad = (e[..., A] <= 0.0) | (e[..., B] <= 0.0)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise EllipseError(f'ellipse {idx} has a non-positive semi-axis: '
                           f'A={e[idx][A]!r}, B={e[idx][B]!r} (both must be > 0 m)')
    bad = e[..., B] > e[..., A]
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise EllipseError(f'ellipse {idx} has B={e[idx][B]!r} > A={e[idx][A]!r}; '
                           'A must be the major semi-axis')
    return e


def canonical(e: np.ndarray) -> np.ndarray:
    """Return the same ellipses with ``A >= B`` and ``omega`` in [-pi/2, pi/2).

    Where ``B > A`` the axes are swapped and ``omega`` turned by pi/2; the
    curve is unchanged. Sizes are not checked (see :func:`validate`).

    Parameters
    ----------
    e : array_like, shape (..., 5)

    Returns
    -------
    numpy.ndarray, shape (..., 5)
    """
    e = _as_ellipses(e).copy()
    swap = e[..., B] > e[..., A]
    a, b = e[..., A].copy(), e[..., B].copy()
    e[..., A] = np.where(swap, b, a)
    e[..., B] = np.where(swap, a, b)
    w = e[..., OMEGA] + np.where(swap, 0.5 * np.pi, 0.0)
    e[..., OMEGA] = 0.5 * wrap_angle(2.0 * w)
    return e


def params_to_coeffs(e: np.ndarray) -> np.ndarray:
    """Ellipse parameters to the coefficients of eq 1.

    Parameters
    ----------
    e : array_like, shape (..., 5)
        Ellipses ``(h, k, A, B, omega)`` [m, m, m, m, rad].

    Returns
    -------
    numpy.ndarray, shape (..., 5)
        ``(a, b, c, h, k)`` with ``a (x-h)^2 + b (y-k)^2 + c (x-h)(y-k) = 1``
        [1/m^2, 1/m^2, 1/m^2, m, m].
    """
    e = _as_ellipses(e)
    ia, ib = 1.0 / e[..., A] ** 2, 1.0 / e[..., B] ** 2
    cw, sw = np.cos(e[..., OMEGA]), np.sin(e[..., OMEGA])
    a = cw * cw * ia + sw * sw * ib
    b = sw * sw * ia + cw * cw * ib
    c = 2.0 * sw * cw * (ia - ib)
    return np.stack([a, b, c, e[..., H], e[..., K]], axis=-1)


def coeffs_to_params(q: np.ndarray) -> np.ndarray:
    """Exact inverse of :func:`params_to_coeffs`.

    ``omega = 0.5 atan2(-c, b - a)`` (see the module docstring for why the
    paper's formula is not used), normalised to [-pi/2, pi/2); a circle
    (``a == b`` and ``c == 0``, up to rounding) gets ``omega = 0``.

    Parameters
    ----------
    q : array_like, shape (..., 5)
        ``(a, b, c, h, k)`` of eq 1.

    Returns
    -------
    numpy.ndarray, shape (..., 5)
        Ellipses ``(h, k, A, B, omega)`` with ``A >= B > 0``.

    Raises
    ------
    EllipseError
        If a row is not finite or its quadratic form is not positive
        definite (then eq 1 is a hyperbola, a parabola, lines or empty).
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (5,):
        raise EllipseError(f'coefficients must have shape (..., 5), got {q.shape}')
    if not np.isfinite(q).all():
        raise EllipseError('eq 1 coefficients must be finite')
    a, b, c = q[..., 0], q[..., 1], q[..., 2]
    d = np.hypot(b - a, c)
    lam_small = 0.5 * (a + b - d)      # 1 / A^2
    lam_large = 0.5 * (a + b + d)      # 1 / B^2
    bad = ~((a > 0.0) & (4.0 * a * b - c * c > 0.0) & (lam_small > 0.0))
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise EllipseError(f'coefficients {idx} (a, b, c) = {q[idx][:3].tolist()} are not an '
                           'ellipse: need a > 0 and 4 a b - c^2 > 0')
    circle = d <= 8.0 * np.finfo(float).eps * (a + b)
    omega = np.where(circle, 0.0, 0.5 * wrap_angle(np.arctan2(-c, b - a)))
    big = 1.0 / np.sqrt(lam_small)
    small = np.where(circle, big, 1.0 / np.sqrt(lam_large))
    return np.stack([q[..., 3], q[..., 4], big, small, omega], axis=-1)


def to_local(e: np.ndarray, p: np.ndarray) -> np.ndarray:
    """World points in each ellipse's frame (origin at the centre, x on the major axis).

    Parameters
    ----------
    e : array_like, shape (..., 5)
    p : array_like, shape (..., 2)
        World points [m]; broadcast against ``e[..., :2]``.

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        [m].
    """
    e = _as_ellipses(e)
    return to_frame(_as_points(p), e[..., :2], e[..., OMEGA])


def implicit(e: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``x^2/A^2 + y^2/B^2`` of the points in the ellipse frame: < 1 inside, 1 on the curve.

    Parameters
    ----------
    e : array_like, shape (..., 5)
    p : array_like, shape (..., 2)
        World points [m].

    Returns
    -------
    numpy.ndarray, shape (...)
        Dimensionless.
    """
    e = _as_ellipses(e)
    loc = to_local(e, p)
    return (loc[..., 0] / e[..., A]) ** 2 + (loc[..., 1] / e[..., B]) ** 2


def _root_newton(n0, z1s, rm):
    """Eberly's root ``u`` by ``_N_FAST`` Newton steps on a fixed-point form.

    ``F(u) = 0`` is ``u = phi(u) = |(n0 u / (u + rm), z1)|``; Newton on
    ``phi(u) - u`` from the lower bound ``max(z1, |(n0, z1)| - rm)`` and
    clipped to the bracket (upper bound ``|(n0, z1)|``) reaches machine
    precision in 4-6 steps for points outside the ellipse and most inside
    (exact in one step for a circle, where ``phi`` is constant).

    Returns
    -------
    (u, converged) : tuple of numpy.ndarray
        ``converged`` where the last step was below ``_FAST_TOL`` relative and
        inside the bracket: the error is then far smaller where the
        convergence is quadratic, and about that step near the evolute's cusp
        (sub-nanometre distances for metre-scale ellipses).
    """
    z1sq = z1s * z1s
    hi = np.sqrt(n0 * n0 + z1sq)
    lo = np.maximum(z1s, hi - rm)
    u, c = lo, n0 * rm
    for _ in range(_N_FAST):
        w0 = u + rm
        q = n0 * u
        q /= w0
        phi = np.sqrt(q * q + z1sq)
        w0 *= w0
        w0 *= phi
        slope = q * c
        slope /= w0
        slope -= 1.0
        step = phi - u
        step /= slope
        u_new = u - step
        u = np.minimum(np.maximum(u_new, lo), hi)
    converged = (np.abs(step) <= _FAST_TOL * u) & (u == u_new)
    return u, converged


def _root_bracketed(n0, z1s, rm):
    """Eberly's root ``u`` by geometric bisection then Newton (slow, always converges).

    ``F(u) = (n0 / (u + rm))^2 + (z1 / u)^2 - 1`` is decreasing and convex on
    ``u > 0``; ``F(z1) >= 0`` and ``F(max(1, |(n0, z1)|)) <= 0`` bracket the
    root, inside or outside. Bisecting ``log u`` handles any dynamic range.
    """
    lo = z1s.copy()
    ratio = np.maximum(1.0, np.hypot(n0, z1s)) / lo    # the bracket is [lo, lo * ratio]
    u, t0, t1 = np.empty_like(lo), np.empty_like(lo), np.empty_like(lo)
    pos = np.empty(lo.shape, bool)
    for _ in range(_N_BISECT):              # geometric bisection: halve log(ratio)
        np.sqrt(ratio, out=ratio)
        np.multiply(lo, ratio, out=u)
        np.add(u, rm, out=t0)
        np.divide(n0, t0, out=t0)
        np.divide(z1s, u, out=t1)
        t0 *= t0
        t1 *= t1
        t0 += t1
        np.greater(t0, 1.0, out=pos)        # F(u) > 0: the root is above u
        u *= pos
        np.maximum(lo, u, out=lo)
    hi = lo * ratio
    u = np.sqrt(lo) * np.sqrt(hi)
    for _ in range(_N_NEWTON):              # Newton polish, kept in the bracket
        w0 = u + rm
        t0 = n0 / w0
        t1 = z1s / u
        t0 *= t0
        t1 *= t1
        df = -2.0 * (t0 / w0 + t1 / u)
        t0 += t1
        t0 -= 1.0
        u = np.clip(u - t0 / df, lo, hi)
    return u


def _closest_first_quadrant(y0, y1, e0, e1):
    """Closest point on ``(x/e0)^2 + (y/e1)^2 = 1`` to ``(y0, y1)``, all >= 0, e0 >= e1.

    Eberly's reduced function in ``u = s + 1`` (``s`` his root variable) is
    ``F(u) = (n0 / (u + rm))^2 + (z1 / u)^2 - 1`` with ``z = y / e``,
    ``r0 = (e0 / e1)^2``, ``rm = r0 - 1``, ``n0 = r0 z0``. Using ``u`` rather
    than ``s`` keeps ``u`` exact when it is small (points close to the major
    axis). The root comes from :func:`_root_newton`; the few points it does
    not prove converged (near the evolute's cusp inside a flat ellipse) get
    :func:`_root_bracketed`. Each point's result depends on that point only,
    never on the rest of the batch. On the major axis (``z1 == 0`` up to
    ``_TINY``) the exact formula replaces the root search.

    Returns ``(x0, x1, g)`` with ``g = (y0/e0)^2 + (y1/e1)^2 - 1``.
    """
    z0, z1 = y0 / e0, y1 / e1
    g = z0 * z0 + z1 * z1 - 1.0
    r0 = (e0 / e1) ** 2
    rm = r0 - 1.0
    n0 = r0 * z0
    z1s = np.maximum(z1, _TINY)
    u, converged = _root_newton(n0, z1s, rm)
    on_major = z1 <= _TINY
    slow = np.flatnonzero(~converged & ~on_major)
    if slow.size:
        u[slow] = _root_bracketed(n0[slow], z1s[slow], rm[slow])
    x0 = r0 * y0 / (u + rm)
    x1 = e1 * (z1s / u)
    if on_major.any():
        # Eberly's y1 == 0 case: off-axis closest point inside the evolute.
        numer0, denom0 = e0 * y0, e0 * e0 - e1 * e1
        evol = numer0 < denom0
        xde0 = np.where(evol, numer0 / np.where(evol, denom0, 1.0), 1.0)
        x0 = np.where(on_major, np.where(evol, e0 * xde0, e0), x0)
        x1 = np.where(on_major, np.where(evol, e1 * np.sqrt(np.maximum(0.0, 1.0 - xde0 * xde0)),
                                         0.0), x1)
    on_minor = (y0 <= 0.0) & ~on_major
    if on_minor.any():
        x0 = np.where(on_minor, 0.0, x0)
        x1 = np.where(on_minor, e1, x1)
    on_curve = g == 0.0
    if on_curve.any():
        x0 = np.where(on_curve, y0, x0)
        x1 = np.where(on_curve, y1, x1)
    return x0, x1, g


def _closest_local(e: np.ndarray, p: np.ndarray):
    """Closest boundary point and signed distance in the ellipse frame."""
    e = _as_ellipses(e)
    loc = to_local(e, p)
    shape = loc.shape[:-1]
    d, x0, x1 = _closest_in_frame(e[..., A], e[..., B], loc, shape)
    q = np.stack([x0, x1], axis=-1).reshape(shape + (2,))
    return d.reshape(shape), q, e


def _closest_in_frame(a, b, loc, shape):
    """Eberly on points ``loc`` (..., 2) already in the frame of ellipses with semi-axes ``a``, ``b``.

    Returns flat ``(d, x0, x1)``: signed distance and closest point, ``shape`` raveled.
    """
    # flat contiguous copies: the loops below run much faster than on strided views
    a = (a if a.shape == shape else np.broadcast_to(a, shape)).ravel()
    b = (b if b.shape == shape else np.broadcast_to(b, shape)).ravel()
    u0, u1 = loc[..., 0].ravel(), loc[..., 1].ravel()
    if a.size <= _SCALAR_MAX:
        try:
            return _closest_scalar(a, b, u0, u1)
        except (ZeroDivisionError, OverflowError, ValueError):
            pass                              # degenerate input: numpy's inf / nan rules
    swap = b > a                              # tolerate B > A: swap the roles
    if swap.any():
        a, b = np.where(swap, b, a), np.where(swap, a, b)
        u0, u1 = np.where(swap, u1, u0), np.where(swap, u0, u1)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        x0, x1, g = _closest_first_quadrant(np.abs(u0), np.abs(u1), a, b)
    x0 = np.copysign(x0, u0)
    x1 = np.copysign(x1, u1)
    d = np.copysign(norm2(x0 - u0, x1 - u1), g)
    if swap.any():
        x0, x1 = np.where(swap, x1, x0), np.where(swap, x0, x1)
    return d, x0, x1


def _closest_scalar(a, b, u0, u1):
    """:func:`_closest_in_frame` point by point on Python floats (flat inputs, a few points).

    Raises ZeroDivisionError where numpy would divide by zero (a degenerate
    ellipse); the caller then takes the array path.
    """
    n = a.size
    d, x0, x1 = np.empty(n), np.empty(n), np.empty(n)
    for i, (ai, bi, p0, p1) in enumerate(zip(a.tolist(), b.tolist(), u0.tolist(), u1.tolist())):
        swap = bi > ai
        if swap:
            ai, bi, p0, p1 = bi, ai, p1, p0
        q0, q1, g = _first_quadrant_scalar(abs(p0), abs(p1), ai, bi)
        q0, q1 = math.copysign(q0, p0), math.copysign(q1, p1)
        r0, r1 = q0 - p0, q1 - p1
        d[i] = math.copysign(math.sqrt(r0 * r0 + r1 * r1), g)
        x0[i], x1[i] = (q1, q0) if swap else (q0, q1)
    return d, x0, x1


def _np_max(x: float, y: float) -> float:
    """``numpy.maximum`` on two floats (nan wins)."""
    return x if x >= y or x != x else y


def _first_quadrant_scalar(y0, y1, e0, e1):
    """:func:`_closest_first_quadrant` for one point: ``(x0, x1, g)``."""
    z0, z1 = y0 / e0, y1 / e1
    g = z0 * z0 + z1 * z1 - 1.0
    ratio = e0 / e1
    r0 = ratio * ratio
    rm = r0 - 1.0
    n0 = r0 * z0
    z1s = _np_max(z1, _TINY)
    on_major = z1 <= _TINY
    if on_major:
        numer0, denom0 = e0 * y0, e0 * e0 - e1 * e1
        if numer0 < denom0:
            xde0 = numer0 / denom0
            x0, x1 = e0 * xde0, e1 * math.sqrt(_np_max(0.0, 1.0 - xde0 * xde0))
        else:
            x0, x1 = e0, 0.0
    else:
        u, converged = _root_newton_scalar(n0, z1s, rm)
        if not converged:
            with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
                u = float(_root_bracketed(np.array([n0]), np.array([z1s]), np.array([rm]))[0])
        x0 = r0 * y0 / (u + rm)
        x1 = e1 * (z1s / u)
        if y0 <= 0.0:
            x0, x1 = 0.0, e1
    if g == 0.0:
        x0, x1 = y0, y1
    return x0, x1, g


def _root_newton_scalar(n0, z1s, rm):
    """:func:`_root_newton` for one point: ``(u, converged)``."""
    z1sq = z1s * z1s
    hi = math.sqrt(n0 * n0 + z1sq)
    lo = _np_max(z1s, hi - rm)
    u, c = lo, n0 * rm
    for _ in range(_N_FAST):
        w0 = u + rm
        q = n0 * u / w0
        phi = math.sqrt(q * q + z1sq)
        step = (phi - u) / (q * c / (w0 * w0 * phi) - 1.0)
        u_new = u - step
        u = u_new if u_new >= lo or u_new != u_new else lo      # _np_max, inlined
        u = u if u <= hi or u != u else hi                       # _np_min, inlined
        if step == 0.0:
            break        # a fixed point: the steps left would change no bit
    return u, abs(step) <= _FAST_TOL * u and u == u_new


def distance_local(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Signed distance from points given in the ellipse's own frame (centre 0, x on ``A``).

    :func:`distance_only` without the change of frame: the same result for an
    ellipse ``(0, 0, a, b, 0)``.

    Parameters
    ----------
    a, b : array_like, shape (...)
        Semi-axes [m], broadcast against ``p[..., 0]``.
    p : array_like, shape (..., 2)
        Points in the ellipse frame [m].

    Returns
    -------
    numpy.ndarray, shape (...)
        Signed distance [m], negative inside.
    """
    p = _as_points(p)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    shape = np.broadcast_shapes(a.shape, b.shape, p.shape[:-1])
    loc = np.broadcast_to(p, shape + (2,))
    return _closest_in_frame(a, b, loc, shape)[0].reshape(shape)


def distance(e: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed Euclidean distance from points to ellipses and the closest boundary point.

    Eberly (2008), vectorised with a fixed number of iterations. Robust for
    circles (``A == B``), points inside, on an axis, at the centre (the
    closest point is then an end of the minor axis, ``(0, +-B)`` in the
    ellipse frame; for a circle, where every boundary point is as close,
    ``(A, 0)``), far away, and for tiny or huge ellipses.

    Parameters
    ----------
    e : array_like, shape (..., 5)
        Ellipses ``(h, k, A, B, omega)``.
    p : array_like, shape (..., 2)
        World points [m]; broadcast against ``e[..., :2]``.

    Returns
    -------
    d : numpy.ndarray, shape (...)
        Signed distance [m]: negative inside, 0 on the curve.
    q : numpy.ndarray, shape (..., 2)
        Closest point on the boundary in the world frame [m].
    """
    d, q_loc, e = _closest_local(e, p)
    return d, from_frame(q_loc, e[..., :2], e[..., OMEGA])


def distance_only(e: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Signed distance only (skips the transform of the closest point back to the world).

    Parameters
    ----------
    e : array_like, shape (..., 5)
    p : array_like, shape (..., 2)
        World points [m].

    Returns
    -------
    numpy.ndarray, shape (...)
        Signed distance [m], negative inside.
    """
    e = _as_ellipses(e)
    loc = to_local(e, p)
    shape = loc.shape[:-1]
    return _closest_in_frame(e[..., A], e[..., B], loc, shape)[0].reshape(shape)


def _segment_quadratic(e, p0, p1):
    """Normalised-frame start ``u0`` and step ``du`` of the segment."""
    e = _as_ellipses(e)
    p0, p1 = _as_points(p0, 'p0'), _as_points(p1, 'p1')
    scale = stack_last(e[..., A], e[..., B])
    both = to_local(e[..., None, :], np.stack(np.broadcast_arrays(p0, p1), axis=-2))
    u0 = both[..., 0, :] / scale
    du = both[..., 1, :] / scale - u0
    return u0, du


def _segment_extremes(e, p0, p1):
    """Min and max over t in [0, 1] of ``|u0 + t du|^2 - 1``."""
    u0, du = _segment_quadratic(e, p0, p1)
    dd = dot2(du, du)
    ud = dot2(u0, du)
    with np.errstate(divide='ignore', invalid='ignore'):
        t = np.clip(np.where(dd > 0.0, -ud / np.where(dd > 0.0, dd, 1.0), 0.0), 0.0, 1.0)
    um = u0 + t[..., None] * du
    f_min = dot2(um, um) - 1.0
    f0 = dot2(u0, u0) - 1.0
    u1 = u0 + du
    f1 = dot2(u1, u1) - 1.0
    return f_min, np.maximum(f0, f1)


def segment_intersects(e: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Does the closed segment ``p0``-``p1`` cross or touch the ellipse BOUNDARY?

    In the ellipse's normalised frame (the ellipse is the unit circle) the
    segment is ``u(t) = u0 + t du``, ``t`` in [0, 1], and ``|u(t)|^2 - 1`` is
    a convex quadratic: it has a root on [0, 1] iff its minimum over [0, 1]
    is <= 0 and its larger end value is >= 0. A tangent segment touches
    (True); a segment lying entirely inside the ellipse does NOT cross the
    boundary (False); a zero-length segment is True only on the curve.
    Algorithm 1 of Adouane et al. (2011) uses this with the robot inside an
    ellipse of influence and the target outside, which crosses (True).
    See :func:`segment_hits_filled` for "meets the filled ellipse".

    Parameters
    ----------
    e : array_like, shape (..., 5)
    p0, p1 : array_like, shape (..., 2)
        Segment end points [m]; all broadcast together.

    Returns
    -------
    numpy.ndarray of bool, shape (...)
    """
    f_min, f_max = _segment_extremes(e, p0, p1)
    return (f_min <= 0.0) & (f_max >= 0.0)


def segment_hits_filled(e: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Does the closed segment meet the filled ellipse (boundary or interior)?

    Parameters
    ----------
    e : array_like, shape (..., 5)
    p0, p1 : array_like, shape (..., 2)
        Segment end points [m].

    Returns
    -------
    numpy.ndarray of bool, shape (...)
    """
    return _segment_extremes(e, p0, p1)[0] <= 0.0


def ray_intersect(e: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Distance along a ray to its first boundary hit.

    Parameters
    ----------
    e : array_like, shape (..., 5)
    origin : array_like, shape (..., 2)
        Ray origins [m].
    direction : array_like, shape (..., 2)
        Ray directions (any non-zero length; normalised here).

    Returns
    -------
    numpy.ndarray, shape (...)
        Distance [m] from the origin to the first point where the ray meets
        the boundary: the entry distance from outside, the exit distance from
        inside, 0 for an origin on the curve, ``+inf`` if the ray misses.

    Raises
    ------
    EllipseError
        If a direction has zero length or is not finite.
    """
    e = _as_ellipses(e)
    direction = _as_points(direction, 'direction')
    norm = np.hypot(direction[..., 0], direction[..., 1])
    if not (np.isfinite(norm).all() and (norm > 0.0).all()):
        raise EllipseError('ray directions must be finite and non-zero')
    dirn = direction / norm[..., None]
    scale = stack_last(e[..., A], e[..., B])
    u0 = to_local(e, origin) / scale
    du = rotate_vectors(dirn, -e[..., OMEGA]) / scale
    qa = dot2(du, du)
    qb = dot2(u0, du)
    qc = dot2(u0, u0) - 1.0
    disc = qb * qb - qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide='ignore', invalid='ignore'):
        # outside (qc > 0): both roots share a sign; the nearer is c / (-b + root), b < 0
        entry = np.where((qb < 0.0) & (disc >= 0.0), qc / (root - qb), np.inf)
        # inside (qc < 0): the positive root, written without cancellation
        exit_ = np.where(qb > 0.0, -qc / (qb + root), (root - qb) / qa)
    return np.where(qc > 0.0, entry, np.where(qc < 0.0, exit_, 0.0))


def inflate(e: np.ndarray, r: np.ndarray | float) -> np.ndarray:
    """Grow both semi-axes by ``r`` (the ellipse of influence: ``A + r``, ``B + r``).

    Parameters
    ----------
    e : array_like, shape (..., 5)
    r : array_like, shape (...) or float
        Margin [m]; may be negative as long as the result keeps ``B > 0``.

    Returns
    -------
    numpy.ndarray, shape (..., 5)

    Raises
    ------
    EllipseError
        If a resulting semi-axis is not positive.
    """
    e = _as_ellipses(e)
    r = np.asarray(r, dtype=float)
    out = np.array(np.broadcast_to(e, np.broadcast_shapes(e.shape, r.shape + (5,))))
    out[..., A] = out[..., A] + r
    out[..., B] = out[..., B] + r
    if not (out[..., B] > 0.0).all() or not (out[..., A] > 0.0).all():
        raise EllipseError(f'inflating by {r.min()!r} m leaves a non-positive semi-axis')
    return out


def bounding_circle(e: np.ndarray) -> np.ndarray:
    """Smallest centred circle enclosing each ellipse: ``(h, k, A, A, 0)``.

    Parameters
    ----------
    e : array_like, shape (..., 5)

    Returns
    -------
    numpy.ndarray, shape (..., 5)
    """
    e = _as_ellipses(e)
    r = np.maximum(e[..., A], e[..., B])
    return np.stack([e[..., H], e[..., K], r, r, np.zeros_like(r)], axis=-1)


def points_on(e: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Boundary points ``centre + R(omega) (A cos t, B sin t)``.

    Parameters
    ----------
    e : array_like, shape (..., 5)
    t : array_like, shape (...)
        Parameter angles [rad]; broadcast against ``e[..., 0]`` (pass
        ``e[..., None, :]`` and ``t`` of shape (M,) for M points per ellipse).

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        World points [m].
    """
    e = _as_ellipses(e)
    t = np.asarray(t, dtype=float)
    loc = np.stack([e[..., A] * np.cos(t), e[..., B] * np.sin(t)], axis=-1)
    return from_frame(loc, e[..., :2], e[..., OMEGA])
