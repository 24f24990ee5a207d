"""conversions: the yaw of a quaternion of any length, the REP-117 limits of a Range."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Pose, Quaternion
from sensor_msgs.msg import Range
from visualization_msgs.msg import Marker, MarkerArray

from ellipse_nav import conversions

# ------------------------------------------------------------------ quaternion -> yaw


def _scaled_yaw_quaternion(yaw: float, scale: float) -> Quaternion:
    """The quaternion of a turn by ``yaw`` [rad] about +z, multiplied by ``scale``."""
    return Quaternion(x=0.0, y=0.0, z=scale * math.sin(0.5 * yaw),
                      w=scale * math.cos(0.5 * yaw))


@pytest.mark.parametrize('yaw', [0.5, -1.2, math.pi / 2, 3.0, -3.0,
                                 math.pi - 1e-9, -math.pi + 1e-9])
def test_yaw_of_a_quaternion_does_not_depend_on_its_length(yaw):
    scales = [1e-200, 1e-3, 0.5, 1.0, 2.0, -3.0, 1e3, 1e200]   # -q is the same rotation
    got = [conversions.quaternion_to_yaw(_scaled_yaw_quaternion(yaw, s)) for s in scales]
    assert got == pytest.approx([yaw] * len(scales), abs=1e-9)


def test_the_unnormalised_quarter_turn_is_90_degrees():
    assert math.degrees(conversions.quaternion_to_yaw(Quaternion(x=0.0, y=0.0, z=1.0, w=1.0))) \
        == pytest.approx(90.0)


def test_yaw_of_a_tilted_quaternion_does_not_depend_on_its_length():
    rng = np.random.default_rng(7)
    for q in rng.normal(size=(200, 4)):
        q = q / np.linalg.norm(q)
        unit = conversions.quaternion_to_yaw(Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
        s = float(rng.uniform(0.05, 20.0))
        scaled = conversions.quaternion_to_yaw(Quaternion(x=s * q[0], y=s * q[1], z=s * q[2],
                                                          w=s * q[3]))
        # the same angle, also where it wraps at +-pi
        assert math.cos(scaled - unit) == pytest.approx(1.0, abs=1e-12), (q, s)
        assert -math.pi <= scaled <= math.pi


def _cylinder(xyzw) -> Marker:
    m = Marker(ns='camera', id=3, type=Marker.CYLINDER, action=Marker.ADD)
    m.pose.orientation = Quaternion(x=xyzw[0], y=xyzw[1], z=xyzw[2], w=xyzw[3])
    m.scale.x, m.scale.y, m.scale.z = 0.4, 0.2, 0.1
    return m


def test_a_quaternion_that_is_no_rotation_is_refused_by_pose_and_marker_alike():
    for xyzw in [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, math.inf, math.inf),
                 (0.0, 0.0, math.nan, 1.0), (-math.inf, 0.0, 0.0, 1.0)]:
        pose = Pose(orientation=Quaternion(x=xyzw[0], y=xyzw[1], z=xyzw[2], w=xyzw[3]))
        with pytest.raises(ValueError, match='quaternion'):
            conversions.pose_to_array(pose)
        with pytest.raises(ValueError, match='quaternion'):
            conversions.marker_to_ellipse(_cylinder(xyzw))
        ellipses, keys = conversions.marker_array_to_ellipses(
            MarkerArray(markers=[_cylinder(xyzw), _cylinder((0.0, 0.0, 0.0, 2.0))]))
        assert keys == [('camera', 3)] and ellipses[0] == pytest.approx([0, 0, 0.2, 0.1, 0])


def test_an_unset_quaternion_is_heading_zero_only_when_asked():
    pose = Pose()
    pose.position.x, pose.position.y, pose.orientation.w = 1.5, -2.0, 0.0   # all zero
    assert list(conversions.pose_to_array(pose, unset_is_identity=True)) == [1.5, -2.0, 0.0]
    with pytest.raises(ValueError, match='quaternion'):
        conversions.pose_to_array(pose)
    # a quaternion that is set is read as always; a broken one is still refused
    pose.orientation = Quaternion(z=1.0, w=0.0)                              # yaw pi
    assert abs(conversions.pose_to_array(pose, unset_is_identity=True)[2]) == \
        pytest.approx(math.pi)
    pose.orientation = Quaternion(z=math.nan, w=1.0)
    with pytest.raises(ValueError):
        conversions.pose_to_array(pose, unset_is_identity=True)


# ------------------------------------------------------------------ Range -> distance

def _distance(measured: float, min_range: float = 0.02, max_range: float = 0.1) -> float:
    return conversions.range_to_distance(Range(range=measured, min_range=min_range,
                                               max_range=max_range))


def test_ranges_outside_the_sensor_limits_follow_rep_117():
    cases = [  # (measured, expected) with min_range 0.02 m, max_range 0.1 m
        (0.05, 0.05), (0.02, 0.02), (0.1, 0.1),                       # inside, ends included
        (0.1001, math.inf), (0.5, math.inf), (math.inf, math.inf),   # beyond: nothing seen
        (math.nan, math.inf),                                        # no information
        (0.019, 0.02), (0.0, 0.02), (-0.05, 0.02), (-math.inf, 0.02),  # too close: at min
    ]
    assert [_distance(m) for m, _ in cases] == [e for _, e in cases]


def test_only_a_nan_range_says_nothing():
    assert [conversions.range_informs(Range(range=r)) for r in
            (0.05, math.inf, -math.inf, 0.0, math.nan)] == [True, True, True, True, False]


def test_ranges_with_unset_limits_are_hits_never_inside_the_sensor():
    # a sender that left the limits at 0 (or NaN): a reading is still an obstacle, but a
    # negative one is no farther inside than the sensor itself
    for lo, hi in [(0.0, 0.0), (math.nan, math.nan), (-1.0, math.nan)]:
        assert [_distance(m, lo, hi) for m in (0.05, -0.05, math.inf)] == [0.05, 0.0, math.inf]
