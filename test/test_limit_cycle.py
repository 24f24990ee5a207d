"""Elliptic limit cycles (eqs 6-9, corrected) and Algorithm 2."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ellipse_nav.core import limit_cycle as lc


def rk4(fun, x0, dt, n):
    """Plain RK4 written here, independent of the code under test."""
    x = np.array(x0, dtype=float)
    out = [x.copy()]
    for _ in range(n):
        k1 = fun(x)
        k2 = fun(x + 0.5 * dt * k1)
        k3 = fun(x + 0.5 * dt * k2)
        k4 = fun(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x.copy())
    return np.array(out)


def level(p, a, b):
    return (p[..., 0] / a) ** 2 + (p[..., 1] / b) ** 2


# starts as multiples of (A, B): inside near the centre, inside, outside, far outside
STARTS = np.array([(0.1, 0.1), (0.5, -0.5), (0.0, 0.9), (2.0, 1.0), (-1.5, -3.0)])


@pytest.mark.parametrize('a,b', [(0.4, 0.2), (0.3, 0.3), (1.0, 0.05)])
def test_trajectories_converge_to_the_orbit(a, b):
    mu, dt, n = 1.0, 2e-3, 4000
    starts = np.concatenate([STARTS, STARTS]) * [a, b]
    direction = np.repeat([lc.CLOCKWISE, lc.COUNTER_CLOCKWISE], len(STARTS))
    path = rk4(lambda p: lc.field(p, a, b, direction, mu), starts, dt, n)
    assert np.all(np.abs(level(path[-1], a, b) - 1.0) < 1e-3)
    # F follows the logistic law F' = 2 mu F (1 - F), solved in closed form:
    f0 = level(starts, a, b)
    t = (np.arange(n + 1) * dt)[:, None]
    expected = 1.0 / (1.0 + (1.0 / f0 - 1.0) * np.exp(-2.0 * mu * t))
    np.testing.assert_allclose(level(path, a, b), expected, rtol=1e-4, atol=1e-6)


def test_rotation_sense_is_kept_along_a_trajectory():
    a, b, dt = 0.4, 0.2, 2e-3
    for direction, sign in ((lc.CLOCKWISE, -1.0), (lc.COUNTER_CLOCKWISE, 1.0)):
        path = rk4(lambda p: lc.field(p, a, b, direction, 1.0), [0.5, 0.0], dt, 3000)
        angle = np.unwrap(np.arctan2(path[:, 1] / b, path[:, 0] / a))
        assert np.all(sign * np.diff(angle) > 0.0)


@given(a=st.floats(0.05, 2.0), ratio=st.floats(0.02, 1.0), t=st.floats(-np.pi, np.pi),
       direction=st.sampled_from([lc.CLOCKWISE, lc.COUNTER_CLOCKWISE]))
@settings(max_examples=200, deadline=None, derandomize=True)
def test_field_is_tangent_on_the_orbit(a, ratio, t, direction):
    b = a * ratio
    p = np.array([a * np.cos(t), b * np.sin(t)])
    v = lc.field(p, a, b, direction, mu=3.0)
    normal = np.array([p[0] / a ** 2, p[1] / b ** 2])
    assert abs(v @ normal) <= 1e-9 * np.linalg.norm(v) * np.linalg.norm(normal)
    assert np.linalg.norm(v) > 0.0


@given(x=st.floats(-3, 3), y=st.floats(-3, 3), a=st.floats(0.1, 1.0))
@settings(max_examples=200, deadline=None, derandomize=True)
def test_lyapunov_derivative_sign_matches_eq9_on_a_circle(x, y, a):
    """For A = B, V = (x^2+y^2)/2 has V' = 2 mu V (1 - r^2/A^2): the paper's eq 9
    up to its missing factor 2; it grows inside the orbit and shrinks outside."""
    mu = 0.7
    p = np.array([x, y])
    v_dot = p @ lc.field(p, a, a, lc.CLOCKWISE, mu)
    v = 0.5 * (x * x + y * y)
    f = 1.0 - (x * x + y * y) / (a * a)
    assert v_dot == pytest.approx(2.0 * mu * v * f, abs=1e-9)
    if f > 1e-6 and v > 1e-9:
        assert v_dot > 0.0
    if f < -1e-6:
        assert v_dot < 0.0


def test_direction_of_rotation():
    # on top of the orbit (y > 0), clockwise moves towards +x, counter-clockwise towards -x
    top = np.array([0.0, 0.2])
    assert lc.field(top, 0.4, 0.2, lc.CLOCKWISE, 1.0)[0] > 0
    assert lc.field(top, 0.4, 0.2, lc.COUNTER_CLOCKWISE, 1.0)[0] < 0


@given(x=st.floats(-2, 2), y=st.floats(-2, 2), a=st.floats(0.1, 1), ratio=st.floats(0.05, 1),
       direction=st.sampled_from([lc.CLOCKWISE, lc.COUNTER_CLOCKWISE]))
@settings(max_examples=100, deadline=None, derandomize=True)
def test_jacobian_matches_finite_differences(x, y, a, ratio, direction):
    b = a * ratio
    p = np.array([x, y])
    jac = lc.field_jacobian(p, a, b, direction, 1.3)
    h = 1e-6
    for j in range(2):
        dp = np.zeros(2)
        dp[j] = h
        num = (lc.field(p + dp, a, b, direction, 1.3) - lc.field(p - dp, a, b, direction, 1.3)) / (2 * h)
        np.testing.assert_allclose(jac[:, j], num, rtol=1e-5, atol=1e-5 * (1 + np.abs(num).max()))


@pytest.mark.parametrize('p, vel, a, b, direction', [
    ([0.5, 0.1], [0.05, 0.15], 0.4, 0.2, lc.CLOCKWISE),
    ([0.5, 0.1], [0.05, 0.15], 0.4, 0.2, lc.COUNTER_CLOCKWISE),
    ([0.2, -0.25], [-0.1, 0.05], 0.3, 0.3, lc.CLOCKWISE),            # a = b: a circle
    ([0.0, 0.3], [-0.1, 0.02], 0.3, 0.3, lc.COUNTER_CLOCKWISE),     # heading +-pi, wrapping
    ([0.45, 0.001], [0.0, 0.1], 0.4, 0.02, lc.CLOCKWISE),            # b / a = 0.05
])
def test_heading_rate_matches_finite_difference_along_motion(p, vel, a, b, direction):
    p, vel = np.array(p), np.array(vel)
    dt = 1e-6
    th0, rate = lc.heading_and_rate(p, vel, a, b, direction, 1.0)
    th1, _ = lc.heading_and_rate(p + vel * dt, vel, a, b, direction, 1.0)
    assert -np.pi <= th0 <= np.pi
    assert rate == pytest.approx(np.angle(np.exp(1j * (th1 - th0))) / dt, rel=1e-4, abs=1e-6)


def test_heading_on_a_circle_is_the_tangent_of_its_direction():
    # on the cycle (x^2/A^2 + y^2/B^2 = 1) the field is (+-y, -+x): tangent, either way round
    for direction, expected in ((lc.CLOCKWISE, 0.0), (lc.COUNTER_CLOCKWISE, np.pi)):
        theta, _ = lc.heading_and_rate(np.array([0.0, 0.3]), np.zeros(2), 0.3, 0.3,
                                       direction, 1.0)
        assert np.angle(np.exp(1j * (theta - expected))) == pytest.approx(0.0, abs=1e-12)


def test_heading_rate_is_zero_at_the_centre_where_the_field_vanishes():
    theta, rate = lc.heading_and_rate(np.zeros(2), np.array([0.1, 0.0]), 0.4, 0.2, 1, 1.0)
    assert np.isfinite(theta) and rate == 0.0


def test_obstacle_frame_axes():
    # obstacle at (1, 1), target straight above it: X_O points along world +y
    p = lc.obstacle_frame(np.array([0.0, 1.0]), np.array([1.0, 1.0]), np.array([1.0, 5.0]))
    np.testing.assert_allclose(p, [0.0, 1.0], atol=1e-12)
    p = lc.obstacle_frame(np.array([1.0, 0.0]), np.array([1.0, 1.0]), np.array([1.0, 5.0]))
    np.testing.assert_allclose(p, [-1.0, 0.0], atol=1e-12)


def test_obstacle_frame_with_target_behind_across_pi():
    # target direction at yaw ~ +-pi: the frame must not flip between the two
    obst = np.array([0.0, 0.0])
    robot = np.array([1.0, 0.3])
    a = lc.obstacle_frame(robot, obst, np.array([-3.0, 1e-9]))
    b = lc.obstacle_frame(robot, obst, np.array([-3.0, -1e-9]))
    np.testing.assert_allclose(a, [-1.0, -0.3], atol=1e-6)
    np.testing.assert_allclose(b, [-1.0, -0.3], atol=1e-6)


INFL = np.array([2.0, 0.0, 0.5, 0.3, 0.4])
TARGET = np.array([5.0, 0.0])


@pytest.mark.parametrize('robot,repulsive', [((1.0, 0.1), False), ((2.0, 0.4), False),
                                              ((2.01, 0.4), True), ((3.0, -0.2), True)])
def test_algorithm2_phase_shrinks_then_grows_the_orbit(robot, repulsive):
    a, b, _, rep = lc.algorithm2(np.array(robot), TARGET, INFL, 0.01, 0, False)
    assert bool(rep) is repulsive
    delta = 0.01 if repulsive else -0.01
    assert a == pytest.approx(0.5 + delta) and b == pytest.approx(0.3 + delta)


@pytest.mark.parametrize('y,expected', [(0.2, lc.CLOCKWISE), (0.0, lc.CLOCKWISE),
                                        (-0.2, lc.COUNTER_CLOCKWISE)])
def test_algorithm2_sign_of_y_picks_the_direction(y, expected):
    _, _, d, _ = lc.algorithm2(np.array([1.0, y]), TARGET, INFL, 0.01, lc.NO_DIRECTION, False)
    assert d == expected


def test_algorithm2_keeps_a_direction_already_in_use():
    robot = np.array([1.0, -0.2])          # fresh choice would be counter-clockwise
    _, _, d, _ = lc.algorithm2(robot, TARGET, INFL, 0.01, lc.CLOCKWISE, True)
    assert d == lc.CLOCKWISE
    _, _, d, _ = lc.algorithm2(robot, TARGET, INFL, 0.01, lc.CLOCKWISE, False)
    assert d == lc.COUNTER_CLOCKWISE


def test_algorithm2_is_vectorised():
    robots = np.array([[1.0, 0.2], [1.0, -0.2], [3.0, 0.0]])
    a, b, d, rep = lc.algorithm2(robots, TARGET, INFL, 0.02, np.zeros(3, int), np.zeros(3, bool))
    np.testing.assert_array_equal(d, [1, -1, 1])
    np.testing.assert_array_equal(rep, [False, False, True])
    np.testing.assert_allclose(a, [0.48, 0.48, 0.52])
