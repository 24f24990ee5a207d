"""Weighted least-squares ellipse fit of obstacle points (e.g. infrared hits).

The method follows W. Gander, G. H. Golub and R. Strebel, *Least-squares
fitting of circles and ellipses*, BIT 34 (1994) 558-578, as cited by Adouane,
Benzerrouk and Martinet (2011):

1. **Algebraic start.** A weighted direct fit of the general conic with the
   ellipse-specific constraint ``4 a c - b^2 = 1`` (Fitzgibbon, Pilu, Fisher
   1999, in the numerically stable form of Halir and Flusser 1998), on
   coordinates centred on the weighted mean and scaled to unit RMS radius.
   When the conic is not an ellipse, the ellipse of the points' second
   moments is the start instead.
2. **Geometric refinement.** Levenberg-Marquardt on the weighted orthogonal
   distances ``d_i`` of the points to the ellipse in its parametric form
   ``x = c + R(omega) (A cos phi_i, B sin phi_i)`` (GGS section 3.3). The
   per-point parameters ``phi_i`` are not iterated with the five ellipse
   parameters as in GGS: they are eliminated exactly (variable projection)
   by projecting each point onto the current ellipse with Eberly's distance
   (``ellipse.distance``), which the envelope theorem makes legitimate:
   ``d d_i / d theta = -n_i . d x / d theta`` at fixed ``phi_i``. The
   semi-axes are iterated as logarithms, clamped to ``[min_axis, max_axis]``.
3. **One-sided data.** A thin obstacle seen from one side (the paper's Fig 2)
   constrains the far side only weakly: when the robot has not seen the
   wall's ends, a family of ellipses passes within the noise of the points
   and a pure geometric fit drifts along it (to a fatter, longer ellipse
   whose centre moves away from the points). The objective therefore
   carries a penalty ``THIN_PRIOR * C0 * (B / s)^2``, where ``C0`` is the
   weighted cost of the unregularised fit (an estimate of the noise) and
   ``s`` the RMS radius of the points: "prefer the thinnest ellipse
   consistent with the points", consistency measured in noise units. A
   second Levenberg-Marquardt run from the unregularised fit adds it. The
   bias it causes on well-posed data is second order in the noise (exact
   points are fitted exactly) and stays well inside the Cramer-Rao spread
   (see test_fitting.py); along directions the data leave flat it decides.
   Seen along its whole length (the ends included) the wall needs no prior.
   With its ends unseen the prior bounds the worst case and biases towards
   thin and short: 40 IR scans of a 1 m x 0.1 m wall from a path stopping
   0.1 m short of both ends, 2 mm noise (the generator of test_fitting.py),
   worst errors centre 2.9 cm instead of 3.9 cm, A 5.0 cm instead of
   13.6 cm, B 1.3 cm instead of 3.9 cm; medians 1.0 / 1.6 / 0.4 cm instead
   of 1.1 / 1.9 / 0.6 cm; mean error of A -1.5 cm instead of +0.3 cm. The
   semi-major axis of a wall whose ends were never seen is not observable:
   no prior can recover it; the tracker has to wait for more of the wall.
   Sizes a few centimetres short are what the ellipse of influence's
   R_R + Margin is there for.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ellipse_nav.core import ellipse as el
from ellipse_nav.core.ellipse import A, B, H, K, OMEGA

__all__ = ['EllipseFit', 'FitError', 'THIN_PRIOR', 'distance_weights', 'fit_ellipse']

#: Strength of the thin-ellipse prior relative to the data cost of the
#: unregularised fit, with B measured in RMS radii of the points (see the
#: module docstring).
THIN_PRIOR = 0.25
#: Levenberg-Marquardt budget: objective evaluations per start.
MAX_EVALUATIONS = 60


class FitError(ValueError):
    """The points cannot determine an ellipse (too few, degenerate, non-finite)."""


@dataclass(frozen=True)
class EllipseFit:
    """Result of :func:`fit_ellipse`.

    Attributes
    ----------
    params : numpy.ndarray, shape (5,)
        ``(h, k, A, B, omega)`` [m, m, m, m, rad], ``A >= B``, ``omega`` in
        [-pi/2, pi/2).
    residual : float
        Weighted RMS orthogonal distance of the points to the ellipse [m].
    n_points : int
        Number of points used (non-zero weight).
    """

    params: np.ndarray
    residual: float
    n_points: int


def distance_weights(points: np.ndarray, robot_xy: np.ndarray, *,
                     scale: float = 0.1) -> np.ndarray:
    """Weights that fall with the distance between the sensor and each point.

    ``w = 1 / (1 + (d / scale)^2)``: 1 at the sensor, 1/2 at ``d = scale``,
    falling like ``scale^2 / d^2`` beyond (like the variance of a range
    reading whose error grows linearly with range). The paper gives far
    infrared measurements less weight; this is one such law.

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Measured points [m].
    robot_xy : array_like, shape (2,) or (N, 2)
        Sensor (or robot) position for all points, or one per point [m].
    scale : float
        Distance at which the weight halves [m], > 0.

    Returns
    -------
    numpy.ndarray, shape (N,)
        Weights in (0, 1].

    Raises
    ------
    FitError
        On a wrong shape, non-finite input or ``scale <= 0``.
    """
    pts = np.asarray(points, dtype=float)
    xy = np.asarray(robot_xy, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise FitError(f'points must have shape (N, 2), got {pts.shape}')
    if xy.shape not in ((2,), pts.shape):
        raise FitError(f'robot_xy must have shape (2,) or {pts.shape}, got {xy.shape}')
    if not (np.isfinite(scale) and scale > 0.0):
        raise FitError(f'scale must be a positive finite distance [m], got {scale!r}')
    if not (np.isfinite(pts).all() and np.isfinite(xy).all()):
        raise FitError('points and robot_xy must be finite')
    d = np.hypot(pts[:, 0] - xy[..., 0], pts[:, 1] - xy[..., 1])
    return 1.0 / (1.0 + (d / scale) ** 2)


def _check_input(points, weights):
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise FitError(f'points must have shape (N, 2), got {pts.shape}')
    if not np.isfinite(pts).all():
        raise FitError('points must be finite (found NaN or inf)')
    if weights is None:
        w = np.ones(len(pts))
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (len(pts),):
            raise FitError(f'weights must have shape ({len(pts)},), got {w.shape}')
        if not (np.isfinite(w).all() and (w >= 0.0).all()):
            raise FitError('weights must be finite and >= 0')
    keep = w > 0.0
    pts, w = pts[keep], w[keep]
    if len(pts) < 5:
        raise FitError(f'an ellipse needs at least 5 points with positive weight, got {len(pts)}')
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    srt = pts[order]
    n_distinct = 1 + int(np.count_nonzero(np.any(srt[1:] != srt[:-1], axis=1)))
    if n_distinct < 5:
        raise FitError(f'an ellipse needs at least 5 distinct points, got {n_distinct}')
    return pts, w / w.max()


def _normalise(pts, w):
    """Centre on the weighted mean and scale to unit weighted RMS radius."""
    centre = (w[:, None] * pts).sum(0) / w.sum()
    d = pts - centre
    cov = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0) / w.sum()
    evals = np.linalg.eigvalsh(cov)
    if not evals[1] > 0.0:
        raise FitError('all points coincide')
    if evals[0] <= 1e-12 * evals[1]:
        raise FitError('the points are collinear (to 1e-6 of their spread): '
                       'an ellipse is not determined')
    scale = float(np.sqrt(evals.sum()))
    return d / scale, centre, scale


def _conic_to_ellipse(v):
    """General conic ``v0 x^2 + v1 xy + v2 y^2 + v3 x + v4 y + v5 = 0`` to (h, k, A, B, w)."""
    m = np.array([[2.0 * v[0], v[1]], [v[1], 2.0 * v[2]]])
    centre = np.linalg.solve(m, -v[3:5])
    f0 = v[5] + 0.5 * (v[3] * centre[0] + v[4] * centre[1])
    if not f0 != 0.0:
        raise el.EllipseError('degenerate conic')
    q = np.array([v[0], v[2], v[1], centre[0], centre[1]]) / np.array([-f0, -f0, -f0, 1.0, 1.0])
    return el.coeffs_to_params(q)


def _algebraic_start(x, w):
    """Weighted Halir-Flusser direct ellipse fit; None when it does not give an ellipse."""
    sw = np.sqrt(w)[:, None]
    d1 = np.stack([x[:, 0] ** 2, x[:, 0] * x[:, 1], x[:, 1] ** 2], 1) * sw
    d2 = np.stack([x[:, 0], x[:, 1], np.ones(len(x))], 1) * sw
    s1, s2, s3 = d1.T @ d1, d1.T @ d2, d2.T @ d2
    try:
        t = -np.linalg.solve(s3, s2.T)
        m = s1 + s2 @ t
        m = np.array([m[2] / 2.0, -m[1], m[0] / 2.0])
        evals, evecs = np.linalg.eig(m)
        evecs = np.real(evecs)
        cond = 4.0 * evecs[0] * evecs[2] - evecs[1] ** 2
        ok = np.flatnonzero((cond > 0.0) & np.isfinite(cond))
        if len(ok) == 0:
            return None
        a1 = evecs[:, ok[np.argmin(np.abs(np.real(evals[ok])))]]
        e = _conic_to_ellipse(np.concatenate([a1, t @ a1]))
    except (np.linalg.LinAlgError, el.EllipseError):
        return None
    return e if np.isfinite(e).all() else None


def _principal_axes_start(x, w):
    """Ellipse of the weighted second moments (exact for points spread evenly on a curve)."""
    centre = (w[:, None] * x).sum(0) / w.sum()
    d = x - centre
    cov = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0) / w.sum()
    evals, evecs = np.linalg.eigh(cov)
    axes = np.sqrt(2.0 * np.maximum(evals, 1e-12 * evals[1]))
    return np.array([centre[0], centre[1], axes[1], axes[0],
                     np.arctan2(evecs[1, 1], evecs[0, 1])])


class _Problem:
    """Weighted orthogonal-distance objective in normalised coordinates."""

    def __init__(self, x, w, log_lo, log_hi, prior_w=0.0):
        self.x, self.w = x, w
        self.log_lo, self.log_hi = log_lo, log_hi
        self.prior_w = prior_w

    def to_ellipse(self, theta):
        return np.array([theta[0], theta[1], np.exp(theta[2]), np.exp(theta[3]), theta[4]])

    def clip(self, theta):
        theta = theta.copy()
        theta[2:4] = np.clip(theta[2:4], self.log_lo, self.log_hi)
        return theta

    def evaluate(self, theta):
        """Cost, residual vector (data then prior) and Jacobian at ``theta``."""
        e = self.to_ellipse(theta)
        d, ql, _ = el._closest_local(e, self.x)     # closest points in the ellipse frame
        nl = ql / np.array([e[A] ** 2, e[B] ** 2])
        nl /= np.linalg.norm(nl, axis=1, keepdims=True)
        c, s = np.cos(e[OMEGA]), np.sin(e[OMEGA])
        nx, ny = c * nl[:, 0] - s * nl[:, 1], s * nl[:, 0] + c * nl[:, 1]
        jac = np.stack([-nx, -ny, -nl[:, 0] * ql[:, 0], -nl[:, 1] * ql[:, 1],
                        nl[:, 0] * ql[:, 1] - nl[:, 1] * ql[:, 0]], axis=1)
        sw = np.sqrt(self.w)
        # the prior acts on the minor semi-axis, whichever parameter holds it
        minor = 3 if e[B] <= e[A] else 2
        prior_row = np.zeros(5)
        prior_row[minor] = np.sqrt(self.prior_w) * e[minor]
        r = np.concatenate([sw * d, [prior_row[minor]]])
        j = np.vstack([sw[:, None] * jac, prior_row])
        return float(r @ r), r, j, d


def _levenberg_marquardt(problem, theta, max_evals=MAX_EVALUATIONS):
    """Minimise ``problem`` from ``theta``; returns (theta, cost, converged)."""
    theta = problem.clip(theta)
    cost, r, j, _ = problem.evaluate(theta)
    lam, evals = 1e-3, 1
    while evals < max_evals:
        g = j.T @ r
        hess = j.T @ j
        diag = np.diag(hess) + 1e-12 * np.trace(hess) + 1e-300
        while True:
            if lam > 1e12 or evals >= max_evals:
                return theta, cost, lam > 1e12     # no descent left: a minimum
            try:
                step = np.linalg.solve(hess + lam * np.diag(diag), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            trial = problem.clip(theta + step)
            if not np.isfinite(trial).all():
                lam *= 10.0
                continue
            t_cost, t_r, t_j, _ = problem.evaluate(trial)
            evals += 1
            if t_cost < cost:
                break
            lam *= 4.0
        small = cost - t_cost <= 1e-9 * cost or np.max(np.abs(trial - theta)) < 1e-9
        theta, cost, r, j = trial, t_cost, t_r, t_j
        lam = max(lam / 3.0, 1e-12)
        if small:
            return theta, cost, True
    return theta, cost, False


def _theta(e):
    return np.array([e[H], e[K], np.log(e[A]), np.log(e[B]), e[OMEGA]])


def fit_ellipse(points: np.ndarray, weights: np.ndarray | None = None, *,
                min_axis: float = 0.005, max_axis: float = 5.0) -> EllipseFit:
    """Weighted least-squares ellipse through 2-D points (Gander, Golub, Strebel 1994).

    Algebraic direct fit for the start, then Levenberg-Marquardt on the
    weighted orthogonal distances with a weak thin-ellipse prior (see the
    module docstring).

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Points on the obstacle's outline [m]; N >= 5 with at least 5 distinct.
    weights : array_like, shape (N,), optional
        Non-negative weights (e.g. :func:`distance_weights`); points with
        weight 0 are ignored. Default: all 1.
    min_axis, max_axis : float
        Bounds on both semi-axes [m], ``0 < min_axis <= max_axis``.

    Returns
    -------
    EllipseFit
        Finite parameters with ``min_axis <= B <= A <= max_axis``.

    Raises
    ------
    FitError
        Fewer than 5 (distinct) points, non-finite input, negative weights,
        collinear points (spread across the line below 1e-6 of the spread
        along it, i.e. collinear to rounding), bad bounds, or no finite fit.
    """
    if not (np.isfinite(min_axis) and np.isfinite(max_axis) and 0.0 < min_axis <= max_axis):
        raise FitError(f'need 0 < min_axis <= max_axis, got {min_axis!r}, {max_axis!r}')
    pts, w = _check_input(points, weights)
    x, centre, scale = _normalise(pts, w)
    problem = _Problem(x, w, np.log(min_axis / scale), np.log(max_axis / scale))
    algebraic = _algebraic_start(x, w)
    starts = [] if algebraic is None else [algebraic]
    best = None
    with np.errstate(all='ignore'):
        for start in starts + [None]:
            if start is None:       # no algebraic ellipse or no finite refinement of it
                start = _principal_axes_start(x, w)
            theta, cost, _ = _levenberg_marquardt(problem, _theta(el.canonical(start)))
            if np.isfinite(cost) and np.isfinite(theta).all():
                best = (theta, cost)
                break
        if best is not None and THIN_PRIOR > 0.0 and best[1] > 0.0:
            problem.prior_w = THIN_PRIOR * best[1]
            theta, cost, _ = _levenberg_marquardt(problem, best[0])
            if np.isfinite(cost) and np.isfinite(theta).all():
                best = (theta, cost)
    if best is None:
        raise FitError('the fit did not converge to a finite ellipse')
    e = el.canonical(problem.to_ellipse(best[0]))
    e[A:B + 1] = np.clip(e[A:B + 1] * scale, min_axis, max_axis)
    e[H:K + 1] = e[H:K + 1] * scale + centre
    e = el.canonical(e)
    d = el.distance_only(e, pts)
    residual = float(np.sqrt(np.sum(w * d * d) / np.sum(w)))
    if not (np.isfinite(e).all() and np.isfinite(residual)):
        raise FitError('the fit produced a non-finite ellipse')
    return EllipseFit(params=e, residual=residual, n_points=int(len(pts)))
