"""Tests of ellipse_nav.core.fitting.

The accuracy bounds are tied to geometry: for each data design the test
first computes the Cramer-Rao bound of the parametric ellipse model
``x_i = c + R(omega) (A cos t_i, B sin t_i) + noise`` (the per-point
parameters t_i are nuisance parameters, eliminated by the Schur complement)
and checks that the acceptance number is at least ~3.7 standard deviations,
so that a correct estimator meets it; then it checks the fit does.
"""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ellipse_nav.core import ellipse as el, fitting
from ellipse_nav.core.ellipse import A, B, H, K, OMEGA
from ellipse_nav.core.fitting import EllipseFit, FitError, distance_weights, fit_ellipse

SIGMA = 0.002   # [m] measurement noise of the acceptance tests


def cramer_rao_sd(e, t, sigma):
    """Standard deviations of (h, k, A, B, omega) for points at parameters t, isotropic noise.

    The per-point parameter t_i only moves x_i along the tangent, so the
    Schur complement of the nuisance block keeps the normal components:
    ``F = sum_i (n_i^T dx_i/dtheta)^T (n_i^T dx_i/dtheta) / sigma^2``.
    """
    h, k, a, b, w = e
    c, s = math.cos(w), math.sin(w)
    ct, st_ = np.cos(t), np.sin(t)
    dx = np.stack([np.ones_like(t), np.zeros_like(t), c * ct, -s * st_,
                   -s * a * ct - c * b * st_], -1)
    dy = np.stack([np.zeros_like(t), np.ones_like(t), s * ct, c * st_,
                   c * a * ct - s * b * st_], -1)
    tx, ty = -c * a * st_ - s * b * ct, -s * a * st_ + c * b * ct     # tangent dx/dt
    norm = np.hypot(tx, ty)
    row = (ty / norm)[:, None] * dx - (tx / norm)[:, None] * dy
    cov = sigma ** 2 * np.linalg.pinv(row.T @ row)
    return np.sqrt(np.diag(cov))


def _errors(fit, true):
    e = fit.params
    return np.abs(e[:4] - true[:4])


def _rot(e, loc):
    c, s = math.cos(e[OMEGA]), math.sin(e[OMEGA])
    return np.stack([e[H] + c * loc[..., 0] - s * loc[..., 1],
                     e[K] + s * loc[..., 0] + c * loc[..., 1]], -1)


# ------------------------------------------------------------ accuracy


@pytest.mark.parametrize('seed', range(12))
def test_half_ellipse_twenty_points_within_1cm(seed):
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.1, 0.4)                  # survey obstacle sizes
    b = a * rng.uniform(0.1, 0.25)
    true = np.array([rng.uniform(0, 5), rng.uniform(0, 5), a, b, rng.uniform(-np.pi, np.pi)])
    t = np.linspace(0.0, np.pi, 20)            # one long side, end to end
    sd = cramer_rao_sd(true, t, SIGMA)
    assert np.all(0.01 >= 3.7 * sd[:4]), 'design too weak for a 1 cm test'
    pts = el.points_on(true, t) + rng.normal(0.0, SIGMA, (20, 2))
    fit = fit_ellipse(pts)
    assert np.all(_errors(fit, true) <= 0.01), (fit.params, true)
    assert fit.n_points == 20
    assert 0.3 * SIGMA < fit.residual < 2.0 * SIGMA


def test_any_half_within_cramer_rao_spread():
    """On any half (also those where 1 cm is out of reach) the error is within 4.5 CRB sd."""
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        a = rng.uniform(0.1, 0.4)
        true = np.array([rng.uniform(0, 5), rng.uniform(0, 5), a, rng.uniform(0.05, a),
                         rng.uniform(-1.5, 1.5)])
        t0 = rng.uniform(-np.pi, np.pi)
        t = np.linspace(t0, t0 + np.pi, 20)
        pts = el.points_on(true, t) + rng.normal(0.0, SIGMA, (20, 2))
        sd = cramer_rao_sd(true, t, SIGMA)
        err = _errors(fit_ellipse(pts), true)
        assert np.all(err <= 4.5 * sd[:4] + 2e-4), (seed, err, sd)


def _ir_wall_scan(rng, true, ext=0.0, step=0.02, gap=0.05, r_max=0.10):
    """Khepera III driving along the +y long side of a wall (the paper's Fig 2).

    The robot centre moves on a line ``gap`` [m] from the wall surface, from
    ``-A - ext`` to ``A + ext`` along it; its four right-hand IR sensors
    (khepera3.md headings, 65 mm from the centre, 3 rays over the 20 degree
    cone) report the ray-cast range with ``SIGMA`` noise along the ray, up to
    ``r_max``. Returns hit points, sensor positions and the hit parameters.
    """
    a, b = true[A], true[B]
    headings = np.radians([-13.0, -43.0, -77.0, -128.0])[None, :, None]
    cone = np.radians([-10.0, 0.0, 10.0])[None, None, :]
    x_robot = np.arange(-a - ext, a + ext + 1e-9, step)[:, None, None]
    y_robot = b + gap + 0.065
    s_loc = np.stack(np.broadcast_arrays(x_robot + 0.065 * np.cos(headings),
                                         y_robot + 0.065 * np.sin(headings) + 0 * cone), -1)
    d_loc = np.stack(np.broadcast_arrays(np.cos(headings + cone), np.sin(headings + cone)), -1)
    s_loc, d_loc = np.broadcast_arrays(s_loc, d_loc)
    sensors = _rot(true, s_loc.reshape(-1, 2))
    dirs = _rot(true, (s_loc + d_loc).reshape(-1, 2)) - sensors
    r = el.ray_intersect(true, sensors, dirs)
    hit = r <= r_max
    r, sensors, dirs = r[hit], sensors[hit], dirs[hit]
    pts = sensors + (r + rng.normal(0.0, SIGMA, r.shape))[:, None] * dirs
    loc = el.to_local(true, sensors + r[:, None] * dirs)       # noise-free hits
    t = np.arctan2(loc[:, 1] / b, loc[:, 0] / a)
    return pts, sensors, t


@pytest.mark.parametrize('seed', range(6))
def test_one_sided_wall_ir_scan_within_3cm(seed):
    rng = np.random.default_rng(seed)
    true = np.array([rng.uniform(1, 4), rng.uniform(1, 4), 0.5, 0.05, rng.uniform(-np.pi, np.pi)])
    pts, sensors, t = _ir_wall_scan(rng, true)
    # the noise along the ray has a normal component <= SIGMA: the isotropic
    # bound below is conservative
    sd = cramer_rao_sd(true, t, SIGMA)
    assert np.all(0.03 >= 4.0 * sd[:4])
    assert np.all(el.to_local(true, pts)[:, 1] > -0.02)   # one side only (ends excepted)
    w = distance_weights(pts, sensors, scale=0.05)
    fit = fit_ellipse(pts, w)
    err = _errors(fit, true)
    assert np.hypot(*(fit.params[:2] - true[:2])) <= 0.03 and np.all(err[2:] <= 0.03), err
    assert fit.residual < 2.0 * SIGMA


def test_thin_prior_bounds_the_worst_case_when_the_wall_ends_are_unseen():
    """Path stops 10 cm short of both ends: the far side and A are weakly
    determined. The thin prior must cut the worst error (the drift to a fat,
    long ellipse) and must not make the typical error worse."""
    err = {True: [], False: []}
    for seed in range(20):
        rng = np.random.default_rng(200 + seed)
        true = np.array([2.0, 2.0, 0.5, 0.05, rng.uniform(-np.pi, np.pi)])
        pts, sensors, _ = _ir_wall_scan(rng, true, ext=-0.1)
        w = distance_weights(pts, sensors, scale=0.05)
        for prior in (True, False):
            with pytest.MonkeyPatch.context() as mp:
                if not prior:
                    mp.setattr(fitting, 'THIN_PRIOR', 0.0)
                fit = fit_ellipse(pts, w)
            err[prior].append(np.r_[np.hypot(*(fit.params[:2] - true[:2])),
                                    _errors(fit, true)[2:]])
    with_prior, without = np.array(err[True]), np.array(err[False])
    assert np.all(with_prior.max(0) < 0.8 * without.max(0)), (with_prior.max(0), without.max(0))
    assert np.all(np.median(with_prior, 0) <= 1.1 * np.median(without, 0))


def test_one_sided_wall_half_points():
    # 40 points on one long side of A=0.5, B=0.05, 2 mm noise
    for seed in range(5):
        rng = np.random.default_rng(50 + seed)
        true = np.array([0.0, 0.0, 0.5, 0.05, rng.uniform(-np.pi, np.pi)])
        t = np.linspace(0.0, np.pi, 40)
        sd = cramer_rao_sd(true, t, SIGMA)
        assert np.all(0.03 >= 4.0 * sd[:4])
        fit = fit_ellipse(el.points_on(true, t) + rng.normal(0.0, SIGMA, (40, 2)))
        assert np.all(_errors(fit, true) <= 0.03)


@pytest.mark.parametrize('true', [
    [1.0, 2.0, 0.3, 0.1, 0.4],
    [1.0, 2.0, 0.3, 0.3, 0.0],             # circle
    [-3.0, 0.5, 0.3, 0.1, np.pi / 2 - 1e-6],
    [-3.0, 0.5, 0.3, 0.1, -np.pi / 2],
    [0.0, 0.0, 0.01, 0.006, 1.0],          # 1 cm obstacle
    [2.0, 2.0, 4.0, 0.2, -0.7],            # 4 m wall
])
def test_noiseless_points_recovered_exactly(true):
    true = np.array(true)
    for t in (np.linspace(-np.pi, np.pi, 30, endpoint=False),
              np.array([0.1, 1.3, 2.0, 3.9, 5.0])):      # the minimal 5 points
        fit = fit_ellipse(el.points_on(true, t), min_axis=0.001)
        e = fit.params
        assert np.allclose(e[:4], true[:4], rtol=1e-6, atol=1e-8)
        if true[A] > true[B]:
            assert abs(math.remainder(e[OMEGA] - true[OMEGA], math.pi)) < 1e-6
        assert -np.pi / 2 <= e[OMEGA] < np.pi / 2 and e[A] >= e[B]
        assert fit.residual < 1e-8


def test_sizes_clamped():
    big = np.array([0.0, 0.0, 10.0, 8.0, 0.2])
    pts = el.points_on(big, np.linspace(0, 2 * np.pi, 40, endpoint=False))
    fit = fit_ellipse(pts, max_axis=5.0)
    assert fit.params[A] == 5.0 and fit.params[B] <= 5.0
    small = np.array([0.0, 0.0, 0.002, 0.001, 0.2])
    pts = el.points_on(small, np.linspace(0, 2 * np.pi, 40, endpoint=False))
    fit = fit_ellipse(pts, min_axis=0.005)
    assert fit.params[B] == 0.005 and fit.params[A] >= 0.005
    assert np.hypot(*fit.params[:2]) < 0.005


# ---------------------------------------------------------------- weights


def test_distance_weights():
    pts = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [1.0, 0.0]])
    w = distance_weights(pts, np.zeros(2), scale=0.1)
    assert w == pytest.approx([1.0, 0.5, 0.2, 1.0 / 101.0])
    per_point = distance_weights(pts, pts + [0.0, 0.1], scale=0.1)
    assert per_point == pytest.approx([0.5] * 4)
    for bad in [dict(robot_xy=np.zeros(3)), dict(scale=0.0), dict(scale=np.nan)]:
        kw = dict(robot_xy=np.zeros(2), scale=0.1)
        kw.update(bad)
        with pytest.raises(FitError):
            distance_weights(pts, **kw)


def test_far_outlier_moves_fit_less_than_near_outlier():
    rng = np.random.default_rng(7)
    true = np.array([0.0, 0.0, 0.2, 0.08, 0.3])
    t = np.linspace(0.2, np.pi - 0.2, 25)
    pts = el.points_on(true, t) + rng.normal(0.0, SIGMA, (25, 2))
    normal_dir = pts[12] - true[:2]
    outlier = pts[12] + 0.04 * normal_dir / np.linalg.norm(normal_dir)
    all_pts = np.vstack([pts, outlier])
    sensors = np.vstack([pts + [0.0, 0.06]] * 1)          # every inlier seen from 6 cm
    base = fit_ellipse(pts, distance_weights(pts, sensors, scale=0.05)).params
    shifts = {}
    for name, gap in (('near', 0.02), ('far', 0.25)):
        s_all = np.vstack([sensors, outlier + [0.0, gap]])
        w = distance_weights(all_pts, s_all, scale=0.05)
        shifts[name] = np.max(np.abs(fit_ellipse(all_pts, w).params[:4] - base[:4]))
    assert shifts['far'] < 0.5 * shifts['near'], shifts
    assert shifts['near'] > 1e-3          # the near outlier does pull the fit


def test_zero_weights_drop_points():
    true = np.array([0.0, 0.0, 0.2, 0.1, 0.3])
    pts = el.points_on(true, np.linspace(0, 6, 8))
    junk = np.vstack([pts, [[5.0, 5.0], [-3.0, 1.0]]])
    w = np.r_[np.ones(8), 0.0, 0.0]
    fit = fit_ellipse(junk, w)
    assert fit.n_points == 8 and np.allclose(fit.params[:4], true[:4], atol=1e-7)


# ------------------------------------------------------------------ errors


@pytest.mark.parametrize('pts, match', [
    (np.zeros((4, 2)) + np.arange(4)[:, None] * [1.0, 0.3], 'at least 5 points'),
    (np.array([[0, 0], [1, 0], [0, 1], [1, 1], [1, 1], [0, 0]], float), '5 distinct'),
    (np.array([[0, 1], [1, 3], [2, 5], [3, 7], [4, 9], [5, 11]], float), 'collinear'),
    (np.array([[0, 0], [1, 0], [0, 1], [1, 1], [2, np.nan], [3, 1]], float), 'finite'),
    (np.array([[0, 0], [1, 0], [0, 1], [1, 1], [2, np.inf], [3, 1]], float), 'finite'),
    (np.zeros((6, 3)), 'shape'),
    (np.zeros(10), 'shape'),
])
def test_bad_input_raises(pts, match):
    with pytest.raises(FitError, match=match):
        fit_ellipse(pts)


def test_bad_weights_and_bounds_raise():
    pts = el.points_on(np.array([0.0, 0.0, 0.2, 0.1, 0.0]), np.linspace(0, 6, 10))
    for w in (np.ones(9), -np.ones(10), np.full(10, np.nan), np.r_[np.ones(4), np.zeros(6)]):
        with pytest.raises(FitError):
            fit_ellipse(pts, w)
    for lo, hi in ((0.0, 1.0), (1.0, 0.5), (-1.0, 1.0), (0.1, np.inf)):
        with pytest.raises(FitError):
            fit_ellipse(pts, min_axis=lo, max_axis=hi)


def test_fit_result_is_frozen():
    fit = fit_ellipse(el.points_on(np.array([0.0, 0.0, 0.2, 0.1, 0.0]), np.linspace(0, 6, 10)))
    assert isinstance(fit, EllipseFit) and fit.params.shape == (5,)
    with pytest.raises(AttributeError):
        fit.residual = 0.0


coords = st.one_of(st.floats(-1e3, 1e3), st.integers(-3, 3).map(float),
                   st.sampled_from([0.0, 1e-12, 1e6, np.nan, np.inf]))


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.lists(st.tuples(coords, coords), min_size=0, max_size=14),
       st.one_of(st.none(), st.lists(st.floats(0.0, 10.0), min_size=14, max_size=14)))
def test_junk_never_gives_nan(raw, weights):
    pts = np.array(raw, dtype=float).reshape(-1, 2)
    w = None if weights is None else np.array(weights[:len(pts)])
    try:
        fit = fit_ellipse(pts, w)
    except FitError:
        return
    e = fit.params
    assert np.isfinite(e).all() and np.isfinite(fit.residual)
    assert 0.005 <= e[B] <= e[A] <= 5.0
    assert -np.pi / 2 <= e[OMEGA] < np.pi / 2


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.floats(0.05, 0.5), st.floats(0.1, 1.0), st.floats(-np.pi, np.pi),
       st.floats(0.3, 2 * np.pi), st.integers(5, 40), st.integers(0, 2 ** 16))
def test_random_arcs_finite_bounded_and_prior_cost_bounded(a, ratio, w, span, n, seed):
    rng = np.random.default_rng(seed)
    true = np.array([1.0, 1.0, a, a * ratio, w])
    t = rng.uniform(0.0, span, n)
    pts = el.points_on(true, t) + rng.normal(0.0, SIGMA, (n, 2))
    fit = fit_ellipse(pts)      # every such arc fits (none of 3000 drawn like these raised)
    assert np.isfinite(fit.params).all() and 0.005 <= fit.params[B] <= fit.params[A] <= 5.0
    # the thin prior trades at most THIN_PRIOR (B0 / s)^2 of the unregularised cost:
    # the second descent starts at the unregularised fit and never increases
    # cost + prior
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fitting, 'THIN_PRIOR', 0.0)
        free = fit_ellipse(pts)
    s = math.sqrt(np.mean(np.sum((pts - pts.mean(0)) ** 2, axis=1)))
    bound = free.residual ** 2 * (1.0 + fitting.THIN_PRIOR * (free.params[B] / s) ** 2)
    assert fit.residual ** 2 <= bound * (1.0 + 1e-9) + 1e-18


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.floats(0.05, 0.5), st.floats(0.1, 1.0), st.floats(-np.pi, np.pi),
       st.floats(np.pi, 2 * np.pi), st.integers(10, 40), st.integers(0, 2 ** 16))
def test_unregularised_fit_no_worse_than_truth(a, ratio, w, span, n, seed):
    """With more than half the outline seen, the geometric fit beats the true ellipse."""
    rng = np.random.default_rng(seed)
    true = np.array([1.0, 1.0, a, a * ratio, w])
    t = rng.uniform(0.0, span, n)
    t[:2] = [0.0, span]
    pts = el.points_on(true, t) + rng.normal(0.0, SIGMA, (n, 2))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fitting, 'THIN_PRIOR', 0.0)
        fit = fit_ellipse(pts)
    truth_rms = math.sqrt(np.mean(el.distance_only(true, pts) ** 2))
    assert fit.residual <= truth_rms * (1.0 + 1e-6)
