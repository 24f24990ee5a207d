"""Tests of ellipse_nav.core.ellipse against independent oracles.

Oracles are geometry, not the code: dense sampling of the boundary (the true
distance is below every sample and within half the sample spacing of the
nearest one), the implicit equation of the closest point, the normal
condition of a stationary distance, and sign changes along sampled segments.
"""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ellipse_nav.core import ellipse as el
from ellipse_nav.core.ellipse import A, B, H, K, OMEGA, EllipseError

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True)
N_SAMPLES = 20001
T_DENSE = np.linspace(-np.pi, np.pi, N_SAMPLES)


@st.composite
def ellipses(draw, max_ratio=100.0):
    a = draw(st.floats(0.01, 10.0))
    ratio = draw(st.one_of(st.just(1.0), st.just(max_ratio), st.floats(1.0, max_ratio)))
    h = draw(st.floats(-10.0, 10.0))
    k = draw(st.floats(-10.0, 10.0))
    w = draw(st.floats(-math.pi / 2, math.pi / 2 - 1e-9))
    return np.array([h, k, a, a / ratio, w])


@st.composite
def ellipse_and_point(draw):
    e = draw(ellipses())
    kind = draw(st.sampled_from(['any', 'inside', 'major', 'minor', 'centre', 'far', 'near']))
    s = draw(st.floats(-3.0, 3.0))
    t = draw(st.floats(-3.0, 3.0))
    if kind == 'any':
        loc = np.array([s * e[A], t * e[A]])
    elif kind == 'inside':
        r = draw(st.floats(0.0, 0.999))
        loc = r * np.array([e[A] * math.cos(3 * s), e[B] * math.sin(3 * s)])
    elif kind == 'major':
        loc = np.array([s * e[A], 0.0])
    elif kind == 'minor':
        loc = np.array([0.0, t * e[B]])
    elif kind == 'centre':
        loc = np.zeros(2)
    elif kind == 'far':
        loc = np.array([s, t]) * 1e4 * e[A] + np.array([1e4 * e[A], 0.0])
    else:
        r = 1.0 + draw(st.floats(-1e-3, 1e-3))
        loc = r * np.array([e[A] * math.cos(3 * s), e[B] * math.sin(3 * s)])
    c, si = math.cos(e[OMEGA]), math.sin(e[OMEGA])
    p = np.array([e[H] + c * loc[0] - si * loc[1], e[K] + si * loc[0] + c * loc[1]])
    return e, p


def _brute_distance(e, p):
    pts = el.points_on(e, T_DENSE)
    return np.min(np.hypot(pts[:, 0] - p[0], pts[:, 1] - p[1]))


def _outward_normal(e, q):
    loc = el.to_local(e, q)
    n_loc = np.stack([loc[..., 0] / e[..., A] ** 2, loc[..., 1] / e[..., B] ** 2], -1)
    c, s = np.cos(e[..., OMEGA]), np.sin(e[..., OMEGA])
    n = np.stack([c * n_loc[..., 0] - s * n_loc[..., 1],
                  s * n_loc[..., 0] + c * n_loc[..., 1]], -1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


# ---------------------------------------------------------------- conversions


def _same_ellipse(e1, e2, rtol=1e-9):
    atol = rtol * np.max(np.abs(e2[..., :4]))
    assert np.allclose(e1[..., :4], e2[..., :4], rtol=rtol, atol=atol)
    eccentric = e2[..., A] > e2[..., B] * (1 + 1e-6)
    dw = np.abs(np.angle(np.exp(2j * (e1[..., OMEGA] - e2[..., OMEGA])))) / 2
    assert np.all(dw[eccentric] < 1e-6)


@SETTINGS
@given(ellipses())
def test_coefficients_round_trip(e):
    q = el.params_to_coeffs(e)
    back = el.coeffs_to_params(q)
    _same_ellipse(back, e)
    assert -np.pi / 2 <= back[OMEGA] < np.pi / 2
    assert np.allclose(el.params_to_coeffs(back), q, rtol=1e-9, atol=1e-12 * np.abs(q).max())


@SETTINGS
@given(ellipses(), st.floats(-math.pi, math.pi))
def test_coefficients_satisfy_eq1_on_the_curve(e, t):
    a, b, c, h, k = el.params_to_coeffs(e)
    x, y = el.points_on(e, t)
    value = a * (x - h) ** 2 + b * (y - k) ** 2 + c * (x - h) * (y - k)
    assert value == pytest.approx(1.0, rel=1e-9)


def test_omega_sign_is_rep103_yaw_not_the_papers():
    # A = 2 along 30 degrees: (h, k) + 2 (cos 30, sin 30) is on the curve.
    w = math.radians(30)
    e = np.array([1.0, -2.0, 2.0, 1.0, w])
    a, b, c, h, k = el.params_to_coeffs(e)
    x, y = 1.0 + 2 * math.cos(w), -2.0 + 2 * math.sin(w)
    assert a * (x - h) ** 2 + b * (y - k) ** 2 + c * (x - h) * (y - k) == pytest.approx(1.0)
    assert c < 0.0  # for a major axis in the first quadrant
    assert 0.5 * math.atan(c / (b - a)) == pytest.approx(-w)   # the paper's formula: -omega
    assert el.coeffs_to_params([a, b, c, h, k])[OMEGA] == pytest.approx(w)


@pytest.mark.parametrize('w', [0.3, 1.2, -1.2, 1.5, -1.5])
def test_omega_quadrant_recovered_when_b_less_than_a(w):
    # |omega| > pi/4 gives b < a, where atan(c/(b-a)) alone picks the wrong branch
    e = np.array([0.0, 0.0, 3.0, 1.0, w])
    assert el.coeffs_to_params(el.params_to_coeffs(e))[OMEGA] == pytest.approx(w, abs=1e-12)


def test_circle_has_zero_omega():
    q = np.array([4.0, 4.0, 0.0, 1.0, 2.0])
    e = el.coeffs_to_params(q)
    assert e.tolist() == pytest.approx([1.0, 2.0, 0.5, 0.5, 0.0])
    e = el.coeffs_to_params(el.params_to_coeffs([0.0, 0.0, 0.7, 0.7, 1.1]))
    assert e[OMEGA] == 0.0
    assert e[A] == pytest.approx(0.7) and e[B] == pytest.approx(0.7)


@pytest.mark.parametrize('w_in, w_out', [
    (math.pi / 2, -math.pi / 2),
    (-math.pi / 2, -math.pi / 2),
    (math.pi / 2 - 1e-9, math.pi / 2 - 1e-9),
    (-math.pi / 2 + 1e-9, -math.pi / 2 + 1e-9),
    (math.pi, 0.0),
    (3 * math.pi / 4, -math.pi / 4),
])
def test_omega_wraps_to_half_open_interval(w_in, w_out):
    e = el.coeffs_to_params(el.params_to_coeffs([0.0, 0.0, 2.0, 1.0, w_in]))
    assert e[OMEGA] == pytest.approx(w_out, abs=1e-7)
    assert -math.pi / 2 <= e[OMEGA] < math.pi / 2


def test_swapped_axes_become_major_first():
    e = el.coeffs_to_params(el.params_to_coeffs([1.0, 1.0, 0.5, 2.0, 0.2]))
    assert e[A] == pytest.approx(2.0) and e[B] == pytest.approx(0.5)
    assert e[OMEGA] == pytest.approx(0.2 + math.pi / 2 - math.pi)
    c = el.canonical([1.0, 1.0, 0.5, 2.0, 0.2])
    assert np.allclose(c, e)


@pytest.mark.parametrize('abc', [
    (1.0, -1.0, 0.0),      # hyperbola
    (1.0, 1.0, 3.0),       # hyperbola (4ab < c^2)
    (1.0, 1.0, 2.0),       # parabolic cylinder: two lines
    (0.0, 1.0, 0.0),       # lines
    (-1.0, -1.0, 0.0),     # empty
    (math.nan, 1.0, 0.0),
])
def test_not_an_ellipse_raises(abc):
    with pytest.raises(EllipseError):
        el.coeffs_to_params([*abc, 0.0, 0.0])


def test_vectorised_conversion_shapes():
    rng = np.random.default_rng(1)
    e = np.stack([rng.normal(size=(3, 4)), rng.normal(size=(3, 4)),
                  np.full((3, 4), 2.0), np.full((3, 4), 1.0), rng.uniform(-1.5, 1.5, (3, 4))], -1)
    assert el.params_to_coeffs(e).shape == (3, 4, 5)
    _same_ellipse(el.coeffs_to_params(el.params_to_coeffs(e)), e)


# ------------------------------------------------------------------- validate


@pytest.mark.parametrize('bad', [
    [0, 0, math.nan, 1, 0], [0, 0, 1, 1, math.inf], [0, 0, 1, 2, 0],
    [0, 0, 0, 0, 0], [0, 0, 1, -1, 0], [0, 0, 1, 0, 0],
])
def test_validate_rejects(bad):
    with pytest.raises(EllipseError):
        el.validate(np.array([[1, 1, 1, 1, 0], bad], dtype=float))


def test_validate_accepts_and_rejects_shape():
    good = np.array([[1, 1, 2, 1, 3.0], [0, 0, 1, 1, 0]])
    assert np.array_equal(el.validate(good), good)
    with pytest.raises(EllipseError):
        el.validate(np.zeros((2, 4)))


# ------------------------------------------------------------------- distance


@SETTINGS
@given(ellipse_and_point())
def test_distance_against_dense_boundary_sampling(ep):
    e, p = ep
    d, q = el.distance(e, p)
    bf = _brute_distance(e, p)
    spacing = e[A] * (T_DENSE[1] - T_DENSE[0])
    scale = max(np.abs(p).max(), np.abs(e[:2]).max(), e[A])
    # never further than a sample, and within half the sample spacing of it
    assert abs(d) <= bf + 1e-12 * scale
    assert bf - abs(d) <= 0.5 * spacing + 1e-12 * scale
    # sign: negative inside
    f = el.implicit(e, p)
    if abs(f - 1.0) > 1e-9:
        assert (d < 0) == (f < 1)


@SETTINGS
@given(ellipse_and_point())
def test_closest_point_on_curve_and_stationary(ep):
    e, p = ep
    d, q = el.distance(e, p)
    assert el.implicit(e, q) == pytest.approx(1.0, abs=1e-9)
    v = p - q
    assert math.hypot(*v) == pytest.approx(abs(d), rel=1e-12, abs=1e-15)
    if abs(d) > 1e-9 * e[A]:
        n = _outward_normal(e, q)
        # p - q is along the normal at q: its tangential part vanishes
        assert abs(n[0] * v[1] - n[1] * v[0]) <= 1e-8 * abs(d) + 1e-12 * e[A]
        assert np.sign(n @ v) == np.sign(d)


def test_distance_special_points():
    e = np.array([1.0, 2.0, 2.0, 1.0, 0.0])
    cases = [  # point, distance, closest point (any valid one, up to the y/x sign)
        ((1.0, 2.0), -1.0, (1.0, 3.0)),        # centre: end of the minor axis
        ((4.0, 2.0), 1.0, (3.0, 2.0)),         # on the major axis, outside
        ((3.0, 2.0), 0.0, (3.0, 2.0)),         # vertex
        ((1.0, 5.0), 2.0, (1.0, 3.0)),         # on the minor axis, outside
        ((1.0, 2.5), -0.5, (1.0, 3.0)),        # on the minor axis, inside
    ]
    for p, dist, q in cases:
        d, qq = el.distance(e, np.array(p))
        assert d == pytest.approx(dist, abs=1e-12)
        assert abs(qq[0] - q[0]) < 1e-12 and abs(abs(qq[1] - 2.0) - abs(q[1] - 2.0)) < 1e-12


def test_distance_on_major_axis_inside_the_evolute():
    # A = 2, B = 1, point (x, 0) with x < (A^2 - B^2)/A = 1.5: closest point
    # is off the axis at x0 = A^2 x / (A^2 - B^2), distance B sqrt(1 - x^2/(A^2-B^2)).
    e = np.array([0.0, 0.0, 2.0, 1.0, 0.0])
    for x in (0.0, 0.5, 1.0, 1.49):
        d, q = el.distance(e, np.array([x, 0.0]))
        assert q[0] == pytest.approx(4.0 * x / 3.0, abs=1e-12)
        assert d == pytest.approx(-math.sqrt(1.0 - x * x / 3.0), abs=1e-12)
    # beyond the evolute the vertex is closest
    d, q = el.distance(e, np.array([1.6, 0.0]))
    assert d == pytest.approx(-0.4, abs=1e-12) and q == pytest.approx([2.0, 0.0])


def test_distance_circle_and_just_off_axis():
    c = np.array([0.0, 0.0, 1.5, 1.5, 0.7])
    d, q = el.distance(c, np.array([0.0, 0.0]))
    assert d == pytest.approx(-1.5) and math.hypot(*q) == pytest.approx(1.5)
    rng = np.random.default_rng(3)
    p = rng.normal(size=(200, 2)) * 2
    d, q = el.distance(c, p)
    assert np.allclose(d, np.hypot(p[:, 0], p[:, 1]) - 1.5, atol=1e-12)
    # a point 1e-12 off the major axis, inside: same answer as on the axis
    e = np.array([0.0, 0.0, 2.0, 1.0, 0.0])
    d0, q0 = el.distance(e, np.array([0.5, 0.0]))
    d1, q1 = el.distance(e, np.array([0.5, 1e-12]))
    assert d1 == pytest.approx(d0, abs=1e-10) and q1 == pytest.approx(q0, abs=1e-9)
    assert el.implicit(e, q1) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize('scale', [1e-6, 1e-3, 1.0, 1e3, 1e5])
def test_distance_scale_invariant(scale):
    e = np.array([0.3, -0.2, 1.0, 0.01, 0.4])
    rng = np.random.default_rng(4)
    p = rng.normal(size=(500, 2)) * 1.5
    d1, q1 = el.distance(e, p)
    es = e.copy()
    es[:4] *= scale
    ds, qs = el.distance(es, p * scale)
    assert np.allclose(ds, d1 * scale, rtol=1e-9, atol=1e-12 * scale)
    assert np.allclose(qs, q1 * scale, rtol=1e-9, atol=1e-12 * scale)


def test_distance_far_away():
    e = np.array([0.0, 0.0, 0.5, 0.05, 0.3])
    p = np.array([[1e6, 0.0], [0.0, -1e6], [7e5, 7e5]])
    d, q = el.distance(e, p)
    r = np.hypot(p[:, 0], p[:, 1])
    assert np.allclose(d, np.hypot(*(p - q).T), rtol=1e-12)
    assert np.all((d >= r - 0.5 - 1e-9) & (d <= r - 0.05 + 1e-9))
    assert np.allclose(_outward_normal(e, q), (p - q) / d[:, None], atol=1e-9)
    assert np.allclose(el.implicit(e, q), 1.0, atol=1e-9)


def test_distance_broadcasts_and_distance_only_matches():
    rng = np.random.default_rng(5)
    W, N = 7, 4
    e = np.stack([rng.normal(size=(W, N)), rng.normal(size=(W, N)), np.full((W, N), 1.0),
                  rng.uniform(0.01, 1.0, (W, N)), rng.uniform(-3, 3, (W, N))], -1)
    p = rng.normal(size=(W, 1, 2))
    d, q = el.distance(e, p)
    assert d.shape == (W, N) and q.shape == (W, N, 2)
    for w in range(W):
        for n in range(N):
            dd, qq = el.distance(e[w, n], p[w, 0])
            assert dd == pytest.approx(d[w, n], abs=1e-14) and qq == pytest.approx(q[w, n])
    assert np.array_equal(el.distance_only(e, p), d)


def _cusp_points(rng, n):
    """Points inside flat ellipses next to the evolute's cusp on the major axis.

    There the fast Newton root search converges slowly and the bracketed
    search must take over.
    """
    a = rng.uniform(0.5, 2.0, n)
    b = a / rng.uniform(5.0, 60.0, n)
    cusp = (a * a - b * b) / a
    x = cusp * rng.uniform(0.97, 1.03, n)
    y = b * 10.0 ** rng.uniform(-7.0, -2.0, n)
    e = np.stack([np.zeros(n), np.zeros(n), a, b, np.zeros(n)], -1)
    return e, np.stack([x, y], -1)


def test_distance_near_the_evolute_cusp_against_sampling():
    rng = np.random.default_rng(11)
    e, p = _cusp_points(rng, 40)
    d = el.distance_only(e, p)
    for i in range(len(p)):
        bf = _brute_distance(e[i], p[i])
        spacing = e[i, A] * (T_DENSE[1] - T_DENSE[0])
        assert abs(d[i]) <= bf + 1e-12 and bf - abs(d[i]) <= 0.5 * spacing + 1e-12


def test_fast_root_agrees_with_the_bracketed_search_where_it_claims_convergence():
    rng = np.random.default_rng(12)
    n = 20000
    e0 = rng.uniform(0.05, 0.3, n)
    e1 = e0 / 10.0 ** rng.uniform(0.0, 2.0, n)
    y0 = e0 * np.abs(rng.uniform(-2.0, 2.0, n))
    y1 = e1 * np.abs(rng.uniform(-2.0, 2.0, n))
    r0 = (e0 / e1) ** 2
    n0, z1, rm = r0 * y0 / e0, y1 / e1, r0 - 1.0
    u_fast, converged = el._root_newton(n0, z1, rm)
    u_slow = el._root_bracketed(n0, z1, rm)
    assert converged.mean() > 0.99             # the fast path is the common one
    assert np.allclose(u_fast[converged], u_slow[converged], rtol=1e-13, atol=0.0)


def test_a_points_distance_does_not_depend_on_its_batch():
    """Cusp points force the slow search on part of a batch; the others must not change."""
    rng = np.random.default_rng(13)
    e_cusp, p_cusp = _cusp_points(rng, 5)
    e = np.stack([rng.uniform(-1, 1, 30), rng.uniform(-1, 1, 30), rng.uniform(0.1, 0.5, 30),
                  rng.uniform(0.02, 0.1, 30), rng.uniform(-3, 3, 30)], -1)
    p = rng.uniform(-1.5, 1.5, (30, 2))
    batch = el.distance_only(np.concatenate([e, e_cusp]), np.concatenate([p, p_cusp]))
    alone = np.array([el.distance_only(e[i], p[i]) for i in range(30)])
    assert np.array_equal(batch[:30], alone)


def test_the_few_point_path_gives_the_array_paths_bits(monkeypatch):
    """Up to ``_SCALAR_MAX`` points run on Python floats: every special case, same bits."""
    ran = []
    scalar = el._closest_scalar
    monkeypatch.setattr(el, '_closest_scalar', lambda *a: ran.append(a[0].size) or scalar(*a))
    rng = np.random.default_rng(14)
    e_cusp, p_cusp = _cusp_points(rng, 4)                       # the slow root search
    # centred, unrotated ellipses: the points below are exactly where they say
    circle, flat, tall = [0, 0, 0.4, 0.4, 0], [0, 0, 0.5, 0.1, 0], [0, 0, 0.2, 0.6, 0]
    special = [(circle, [0.0, 0.0]), (circle, [0.4, 0.0]), (circle, [0.1, 0.05]),
               ([0, 0, 1.0, 1.0, 0], [0.6, 0.8]),              # a = b, on the curve
               ([0, 0, 0.5, 0.25, 0], [0.3, 0.2]),             # on the curve, off the axes
               (flat, [0.0, 0.0]), (flat, [0.3, 0.0]),          # centre, major axis inside
               (flat, [0.7, -0.0]), (flat, [-0.7, 0.0]),        # major axis outside, -0.0
               (flat, [0.0, -0.3]), (flat, [0.0, 0.05]),        # minor axis out, in
               (flat, [-0.2, 1e-130]), (tall, [0.5, 0.9])]      # just off the axis; B > A
    e = np.array([s[0] for s in special], dtype=float)
    p = np.array([s[1] for s in special], dtype=float)
    tilted = np.stack([rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6), rng.uniform(0.1, 0.5, 6),
                       rng.uniform(0.02, 0.1, 6), rng.uniform(-3, 3, 6)], -1)
    e = np.concatenate([e, e_cusp, tilted])
    p = np.concatenate([p, p_cusp, rng.uniform(-1.5, 1.5, (6, 2))])
    filler_e = np.tile([[0.0, 0.0, 1.0, 0.5, 0.0]], (el._SCALAR_MAX, 1))
    filler_p = rng.uniform(-2.0, 2.0, (el._SCALAR_MAX, 2))
    d_arr, q_arr = el.distance(np.concatenate([e, filler_e]), np.concatenate([p, filler_p]))
    for part in np.array_split(np.arange(len(e)), 3):           # each part takes the few-point path
        assert len(part) <= el._SCALAR_MAX
        ran.clear()
        d, q = el.distance(e[part], p[part])
        assert ran == [len(part)]                                # the few-point path ran
        assert np.array_equal(d, d_arr[part]) and np.array_equal(q, q_arr[part])
        assert np.array_equal(np.signbit(q), np.signbit(q_arr[part]))
    # a degenerate ellipse (B = 0) falls back to the array path's inf / nan rules
    pts = np.array([[0.5, 0.2], [2.0, 0.0]])
    small = el.distance_local(np.array(1.0), np.array(0.0), pts)
    big = el.distance_local(np.array(1.0), np.array(0.0), np.tile(pts, (el._SCALAR_MAX, 1)))
    assert np.array_equal(small, big[:2], equal_nan=True)


def test_distance_tolerates_b_greater_than_a():
    e = np.array([0.0, 0.0, 1.0, 2.0, 0.3])
    p = np.array([[0.5, 3.0], [0.1, 0.2], [-2.0, 0.0]])
    d, q = el.distance(e, p)
    d2, q2 = el.distance(el.canonical(e), p)
    assert np.allclose(d, d2, atol=1e-12) and np.allclose(el.implicit(e, q), 1.0)


# ------------------------------------------------------------------- segments


def _segment_oracle(e, p0, p1, n=4001):
    """True/False when sampling proves it, None when it cannot decide."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = p0 + t * (p1 - p0)
    f = el.implicit(e, pts) - 1.0
    if f.min() < 0.0 < f.max() or np.any(f == 0.0):
        return True
    gap = 0.5 * math.hypot(*(p1 - p0)) / (n - 1)
    if np.all(np.abs(el.distance_only(e, pts)) > gap * 1.0001):
        return False
    return None


@SETTINGS
@given(ellipses(), st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4))
def test_segment_intersects_against_sampling(e, c):
    p0 = e[:2] + e[A] * np.array(c[:2])
    p1 = e[:2] + e[A] * np.array(c[2:])
    expected = _segment_oracle(e, p0, p1)
    if expected is not None:
        assert bool(el.segment_intersects(e, p0, p1)) is expected
        assert bool(el.segment_intersects(e, p1, p0)) is expected
    inside0, inside1 = el.implicit(e, p0) < 1, el.implicit(e, p1) < 1
    if inside0 or inside1:
        assert el.segment_hits_filled(e, p0, p1)
    if inside0 and inside1:   # convexity: the whole segment is inside
        assert not el.segment_intersects(e, p0, p1)


def test_segment_tangent_and_degenerate():
    e = np.array([0.0, 0.0, 2.0, 1.0, 0.0])
    assert el.segment_intersects(e, [-3.0, 1.0], [3.0, 1.0])               # tangent at (0, 1)
    assert not el.segment_intersects(e, [-3.0, 1.0 + 1e-9], [3.0, 1.0 + 1e-9])
    assert el.segment_intersects(e, [-3.0, 1.0 - 1e-9], [3.0, 1.0 - 1e-9])
    assert el.segment_intersects(e, [2.0, 0.0], [2.0, 0.0])                # zero length on curve
    assert not el.segment_intersects(e, [0.5, 0.0], [0.5, 0.0])            # zero length inside
    assert not el.segment_intersects(e, [5.0, 0.0], [5.0, 0.0])            # zero length outside
    assert el.segment_hits_filled(e, [0.5, 0.0], [0.5, 0.0])
    assert not el.segment_intersects(e, [-1.0, 0.0], [1.0, 0.2])           # fully inside
    assert el.segment_hits_filled(e, [-1.0, 0.0], [1.0, 0.2])
    assert el.segment_intersects(e, [0.0, 0.0], [5.0, 5.0])                # robot in, target out
    assert not el.segment_intersects(e, [3.0, -3.0], [3.0, 3.0])           # passes by
    assert not el.segment_hits_filled(e, [3.0, -3.0], [3.0, 3.0])
    assert el.segment_intersects(e, [2.0, -3.0], [2.0, 3.0])               # tangent at a vertex


def test_segment_tangent_rotated():
    e = np.array([1.0, -1.0, 1.0, 0.3, 0.9])
    rng = np.random.default_rng(6)
    for t in rng.uniform(-np.pi, np.pi, 50):
        q = el.points_on(e, t)
        tangent = el.points_on(e, t + 1e-7) - el.points_on(e, t - 1e-7)
        tangent /= math.hypot(*tangent)
        normal = np.array([tangent[1], -tangent[0]])
        p0, p1 = q - 0.5 * tangent, q + 0.5 * tangent
        assert el.segment_hits_filled(e, p0 - 1e-9 * normal * np.sign(normal @ (q - e[:2])),
                                      p1 - 1e-9 * normal * np.sign(normal @ (q - e[:2])))
        out = 1e-6 * normal * np.sign(normal @ (q - e[:2]))
        assert not el.segment_intersects(e, p0 + out, p1 + out)


def test_segment_broadcasts():
    e = np.zeros((3, 4, 5))
    e[..., A], e[..., B] = 1.0, 0.5
    e[..., H] = np.arange(4)
    p0 = np.zeros((3, 1, 2)) - [10.0, 0.0]
    p1 = np.zeros((3, 1, 2)) + [10.0, 0.0]
    out = el.segment_intersects(e, p0, p1)
    assert out.shape == (3, 4) and out.all()


# ----------------------------------------------------------------------- rays


@SETTINGS
@given(ellipses(), st.floats(-4.0, 4.0), st.floats(-4.0, 4.0), st.floats(-math.pi, math.pi))
def test_ray_against_marching(e, s, t, ang):
    origin = e[:2] + e[A] * np.array([s, t])
    direction = np.array([math.cos(ang), math.sin(ang)])
    r = el.ray_intersect(e, origin, 3.0 * direction)
    f0 = el.implicit(e, origin) - 1.0
    reach = 20.0 * e[A]
    ts = np.linspace(0.0, reach, 4001)
    f = el.implicit(e, origin + ts[:, None] * direction) - 1.0
    if np.isinf(r):
        assert f0 > 0.0
        gap = 0.5 * ts[1]
        dist = el.distance_only(e, origin + ts[:, None] * direction)
        assert np.all((f > 0.0) | (np.abs(dist) <= gap))  # no clear crossing anywhere
        assert not np.any(f < -1e-6)
    else:
        assert r >= 0.0
        hit = origin + r * direction
        assert el.implicit(e, hit) == pytest.approx(1.0, abs=1e-8)
        before = ts < r * (1.0 - 1e-9)
        if f0 != 0.0:
            assert np.all(np.sign(f[before]) == np.sign(f0)) or \
                np.all(np.abs(f[before]) < 1e-6)
        if f0 > 1e-9 and np.any(f < 0.0):   # sampling saw an entry: first sign change
            first = ts[np.argmax(f < 0.0)]
            assert first - ts[1] <= r <= first


def test_ray_special_cases():
    e = np.array([1.0, 1.0, 2.0, 1.0, 0.0])
    assert el.ray_intersect(e, [1.0, 1.0], [1.0, 0.0]) == pytest.approx(2.0)   # exit from centre
    assert el.ray_intersect(e, [1.0, 1.0], [0.0, -5.0]) == pytest.approx(1.0)
    assert el.ray_intersect(e, [-4.0, 1.0], [1.0, 0.0]) == pytest.approx(3.0)  # entry
    assert el.ray_intersect(e, [-4.0, 1.0], [-1.0, 0.0]) == np.inf           # pointing away
    assert el.ray_intersect(e, [-4.0, 5.0], [1.0, 0.0]) == np.inf            # misses
    assert el.ray_intersect(e, [3.0, 1.0], [1.0, 0.0]) == 0.0                # on the curve
    assert el.ray_intersect(e, [-4.0, 2.0], [1.0, 0.0]) == pytest.approx(5.0)  # tangent
    with pytest.raises(EllipseError):
        el.ray_intersect(e, [0.0, 0.0], [0.0, 0.0])
    rays = el.ray_intersect(e[None, None], np.zeros((5, 1, 2)) + [1.0, 1.0],
                            np.stack([np.cos(np.linspace(0, 1, 5)), np.sin(np.linspace(0, 1, 5))],
                                     -1)[:, None])
    assert rays.shape == (5, 1) and np.all(np.isfinite(rays))


# ------------------------------------------------------------ small helpers


def test_inflate_bounding_circle_points_on():
    e = np.array([[1.0, 2.0, 0.5, 0.1, 0.3], [0.0, 0.0, 1.0, 1.0, 0.0]])
    inf = el.inflate(e, 0.2)
    assert inf[:, A] == pytest.approx([0.7, 1.2]) and inf[:, B] == pytest.approx([0.3, 1.2])
    assert np.array_equal(inf[:, [H, K, OMEGA]], e[:, [H, K, OMEGA]])
    assert el.inflate(e, np.array([0.1, 0.2]))[:, B] == pytest.approx([0.2, 1.2])
    with pytest.raises(EllipseError):
        el.inflate(e, -0.1)
    bc = el.bounding_circle(e)
    assert bc[0].tolist() == [1.0, 2.0, 0.5, 0.5, 0.0]
    t = np.linspace(-np.pi, np.pi, 50)
    pts = el.points_on(e[:, None, :], t)
    assert pts.shape == (2, 50, 2)
    assert np.allclose(el.implicit(e[:, None, :], pts), 1.0)
    # the circle encloses the ellipse: no boundary point is outside it
    assert np.all(el.implicit(bc[:, None, :], pts) <= 1.0 + 1e-12)


def test_distance_local_is_distance_only_of_the_centred_ellipse():
    """Points given in the ellipse frame: the distance of ``(0, 0, a, b, 0)``, circles and B > A too."""
    rng = np.random.default_rng(41)
    n = 400
    a = rng.uniform(0.01, 1.0, n)
    b = np.concatenate([a[:100], a[100:300] * rng.uniform(0.02, 1.0, 200),   # a = b, a > b
                        a[300:] * rng.uniform(1.0, 3.0, 100)])                # B > A
    p = rng.normal(scale=0.8, size=(n, 2))
    p[:20] = 0.0                                              # the centre
    p[20:40, 1] = 0.0                                         # on the major axis
    e = np.stack([np.zeros(n), np.zeros(n), a, b, np.zeros(n)], -1)
    np.testing.assert_allclose(el.distance_local(a, b, p), el.distance_only(e, p),
                               rtol=0, atol=1e-15)
    quadrant = np.abs(p)                                      # x, y >= 0: the very same bits
    assert np.array_equal(el.distance_local(a, b, quadrant), el.distance_only(e, quadrant))


def test_distance_local_broadcasts_axes_over_points():
    a, b = np.array([[0.3], [0.2]]), np.array([[0.1], [0.2]])
    p = np.array([[[0.5, 0.0], [0.0, 0.4], [0.0, 0.0]]] * 2)
    d = el.distance_local(a, b, p)
    assert d.shape == (2, 3)
    np.testing.assert_allclose(d, [[0.2, 0.3, -0.1], [0.3, 0.2, -0.2]], atol=1e-12)
