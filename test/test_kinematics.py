"""Unicycle kinematics (eq 2), exact arc integration, wheel speed maps."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ellipse_nav.core import kinematics


@given(v=st.floats(-0.3, 0.3), w=st.floats(-6, 6), th=st.floats(-np.pi, np.pi))
@settings(max_examples=20, deadline=None, derandomize=True)
def test_arc_integration_matches_fine_euler(v, w, th):
    pose = np.array([0.2, -0.1, th])
    exact = kinematics.integrate(pose, v, w, 0.1)
    p = pose.copy()
    for _ in range(2000):
        rate = kinematics.point_velocity(p, v, w)
        p = p + rate * 5e-5
    assert exact[:2] == pytest.approx(p[:2], abs=1e-5)
    assert np.angle(np.exp(1j * (exact[2] - p[2]))) == pytest.approx(0.0, abs=1e-6)


def test_integration_wraps_the_heading_at_pi():
    p = kinematics.integrate(np.array([0.0, 0.0, np.pi - 0.01]), 0.0, 1.0, 0.02)
    assert -np.pi <= p[2] < -np.pi + 0.011


def test_pure_rotation_and_straight_line():
    p = kinematics.integrate(np.array([1.0, 2.0, 0.0]), 0.0, np.pi / 2, 1.0)
    np.testing.assert_allclose(p, [1.0, 2.0, np.pi / 2], atol=1e-12)
    p = kinematics.integrate(np.array([0.0, 0.0, np.pi / 2]), 0.1, 0.0, 2.0)
    np.testing.assert_allclose(p, [0.0, 0.2, np.pi / 2], atol=1e-12)


def test_point_velocity_of_an_offset_point():
    # a point 0.1 m ahead of the axle, robot turning in place at 1 rad/s facing +x
    vel = kinematics.point_velocity(np.array([0.0, 0.0, 0.0]), 0.0, 1.0, l1=0.1)
    np.testing.assert_allclose(vel, [0.0, 0.1, 1.0], atol=1e-12)


@given(v=st.floats(-1, 1), w=st.floats(-10, 10))
@settings(max_examples=50, deadline=None, derandomize=True)
def test_wheel_speed_round_trip(v, w):
    left, right = kinematics.wheel_speeds(v, w, 0.0885)
    v2, w2 = kinematics.body_velocity(left, right, 0.0885)
    assert v2 == pytest.approx(v, abs=1e-12) and w2 == pytest.approx(w, abs=1e-9)


def test_batched_shapes():
    poses = np.zeros((4, 3))
    out = kinematics.integrate(poses, np.full(4, 0.1), np.linspace(-1, 1, 4), 0.02)
    assert out.shape == (4, 3)
