"""Attraction and orientation laws, saturation, Lyapunov functions, gains."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ellipse_nav.core import control, kinematics
from ellipse_nav.core.control import GainsError, NavGains

G = NavGains()


def test_attraction_moves_the_controlled_point_straight_at_the_target():
    rng = np.random.default_rng(1)
    pose = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-2, 2, 50),
                            rng.uniform(-np.pi, np.pi, 50)])
    target = np.array([0.3, -0.2])
    v, w = control.attraction(pose, target, G)
    vel = kinematics.point_velocity(pose, v, w, l1=G.l1)[:, :2]   # eq 2, independently
    e = control.controlled_point(pose, G.l1) - target
    np.testing.assert_allclose(vel, -G.k_att * e, atol=1e-9)


@given(x=st.floats(-3, 3), y=st.floats(-3, 3), th=st.floats(-np.pi, np.pi))
@settings(max_examples=30, deadline=None, derandomize=True)
def test_v1_strictly_decreases_under_the_attraction_law(x, y, th):
    pose = np.array([[x, y, th]])
    target = np.array([[0.0, 0.0]])
    v1 = [control.lyapunov_attraction(pose, target, G.l1)[0]]
    for _ in range(400):
        v, w = control.attraction(pose, target, G)
        v, w, _ = control.saturate(v, w, G)
        pose = kinematics.integrate(pose, v, w, 0.02)
        v1.append(control.lyapunov_attraction(pose, target, G.l1)[0])
    v1 = np.array(v1)
    away = v1[:-1] > 1e-8
    assert np.all(np.diff(v1)[away] < 0.0)


def test_orientation_error_decays_as_exp_minus_kp_t():
    """theta_d follows a known curve; with w = theta_d' + Kp theta_e, theta_e = e0 exp(-Kp t)."""
    gains = NavGains(kp=3.0)
    dt, n = 1e-3, 1000
    rate = 0.4                                   # theta_d(t) = th0 + rate t
    for e0 in (0.5, -1.2, 3.0):                  # 3.0: close to the wrap at +-pi
        theta = np.pi - 0.05                     # start near +pi so theta_d crosses the wrap
        theta_d0 = theta + e0
        errors = []
        for i in range(n):
            t = i * dt
            theta_d = theta_d0 + rate * t
            _, w, theta_e = control.orientation(np.array([0.0, 0.0, theta]), theta_d, rate, gains)
            errors.append(float(theta_e))
            theta = float(np.angle(np.exp(1j * (theta + w * dt))))
        t = np.arange(n) * dt
        wrapped_e0 = np.angle(np.exp(1j * e0))
        np.testing.assert_allclose(errors, wrapped_e0 * np.exp(-3.0 * t), atol=2e-3 * abs(e0))


def test_v2_is_half_the_squared_error():
    assert control.lyapunov_avoidance(np.array([0.0, 0.5, -2.0])) == pytest.approx([0, 0.125, 2.0])


@given(v=st.floats(-5, 5), w=st.floats(-50, 50))
@settings(max_examples=300, deadline=None, derandomize=True)
def test_saturation_keeps_curvature_and_wheel_limits(v, w):
    vs, ws, scale = control.saturate(np.array(v), np.array(w), G)
    left, right = kinematics.wheel_speeds(vs, ws, G.wheel_base)
    assert max(abs(left), abs(right)) <= G.max_wheel_speed * (1 + 1e-12)
    assert abs(vs) <= G.v_nominal * (1 + 1e-12)
    assert 0.0 < scale <= 1.0
    assert vs * w == pytest.approx(ws * v, abs=1e-12)        # same curvature
    assert vs * v >= 0.0 and ws * w >= 0.0                      # never reversed


def test_saturation_turns_non_finite_commands_into_a_stop():
    v, w, _ = control.saturate(np.array([np.nan, 0.1, np.inf]), np.array([0.0, np.nan, 1.0]), G)
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(w, 0.0)


@pytest.mark.parametrize('change,needle', [
    (dict(mu=0.0), 'mu'), (dict(margin=-0.01), 'margin'), (dict(kp=-1.0), 'kp'),
    (dict(l1=0.06), 'l1'), (dict(xi=0.5), 'xi'), (dict(v_nominal=0.5), 'v_nominal'),
    (dict(k_att=float('nan')), 'k_att'), (dict(robot_radius=0.0), 'robot_radius'),
    (dict(handover_distance=0.0), 'handover_distance'), (dict(slow_turn_floor=1.5), 'slow_turn_floor'),
    (dict(slow_turn_floor=0.0), 'slow_turn_floor'), (dict(handover=1), 'handover'),
    (dict(merge_max_axis=-1.0), 'merge_max_axis'), (dict(margin=0.04), 'handover_distance'),
    (dict(path_direction_hysteresis=-0.1), 'path_direction_hysteresis'),
    (dict(path_direction_hysteresis=2.1), 'path_direction_hysteresis')])
def test_invalid_gains_are_refused_with_the_field_named(change, needle):
    with pytest.raises(GainsError, match=needle):
        NavGains(**change)


def test_handover_distance_may_exceed_the_influence_growth_only_without_handover():
    # above R_R + Margin a lone circle's repulsive orbit (R_R + Margin + xi) never lets go
    assert NavGains(margin=0.04, handover=False).handover_distance > 0.065 + 0.04
    assert NavGains(margin=0.04, handover_distance=0.105).handover_distance == 0.105
    assert G.handover_distance <= G.influence_growth + 1e-12


def test_fitted_gains_lower_only_what_the_robot_target_and_margin_bound():
    small = NavGains.fitted(robot_radius=0.04, target_radius=0.01, margin=0.0)
    assert (small.l1, small.xi, small.handover_distance) == pytest.approx((0.01, 0.01, 0.04))
    assert small.mu == G.mu and small.kp == G.kp
    assert NavGains.fitted(robot_radius=G.robot_radius, target_radius=G.target_radius,
                           margin=G.margin) == G
    assert NavGains.fitted(robot_radius=0.04, target_radius=0.05, margin=0.0, handover=False,
                           handover_distance=0.3).handover_distance == 0.3
    with pytest.raises(GainsError, match='margin'):
        NavGains.fitted(robot_radius=0.04, target_radius=0.05, margin=-1.0)


def test_default_gains_follow_the_paper_constraints():
    assert G.l1 <= G.target_radius
    assert G.xi < G.margin        # xi << Margin (Algorithm 2)
    assert G.influence_growth == pytest.approx(G.robot_radius + G.margin)


def test_saturation_under_a_cap_of_its_own_keeps_the_curvature():
    # v_cap below v_nominal (R8's slow approach uses one): |v| <= cap, curvature kept
    v, w, scale = control.saturate(np.array([0.15, -0.15, 0.03]), np.array([0.3, 0.3, 0.1]), G,
                                   v_cap=0.05)
    np.testing.assert_allclose(np.abs(v), [0.05, 0.05, 0.03])
    np.testing.assert_allclose(w, [0.1, 0.1, 0.1])
    np.testing.assert_allclose(scale, [1 / 3, 1 / 3, 1.0])


def test_attraction_is_zero_on_the_target_and_the_same_at_plus_and_minus_pi():
    target = np.array([0.5, -0.2])
    # the controlled point exactly on the target: no command
    for th in (0.0, 1.0, np.pi, -np.pi):
        pose = np.array([target[0] - G.l1 * np.cos(th), target[1] - G.l1 * np.sin(th), th])
        v, w = control.attraction(pose, target, G)
        assert abs(v) < 1e-15 and abs(w) < 1e-12
    # heading +pi and -pi are one heading: one command
    plus = control.attraction(np.array([1.0, 1.0, np.pi]), target, G)
    minus = control.attraction(np.array([1.0, 1.0, -np.pi]), target, G)
    np.testing.assert_allclose(plus, minus, atol=1e-12)
