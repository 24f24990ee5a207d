"""Message <-> array conversions: the only module that does them.

Arrays follow docs/design.md: a pose is ``(x, y, theta)``, an ellipse is
``(h, k, A, B, omega)``. An obstacle ellipse travels as a CYLINDER marker
(interfaces.md): ``pose.position`` = centre, ``pose.orientation`` = yaw of
the major axis, ``scale.x`` = 2A, ``scale.y`` = 2B, ``scale.z`` = height.
Every ``*_from_msg`` function rejects non-finite content with ``ValueError``
so that nothing downstream ever sees NaN from the wire.
"""
from __future__ import annotations

import functools
import math
import operator
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped, Pose, PoseArray, PoseStamped, Quaternion, Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Range
from std_msgs.msg import ColorRGBA, Float64, Header, String
from visualization_msgs.msg import Marker, MarkerArray

from ellipse_nav import cdr

DEFAULT_HEIGHT = 0.1
"""Default cylinder height [m] of obstacle markers."""


class FrameError(ValueError):
    """A message in a frame other than the node's fixed frame."""


def check_frame(got: str, expected: str | None, what: str) -> None:
    """Raise :class:`FrameError` unless ``got`` is ``expected`` or empty (None: no check)."""
    if expected is not None and got not in ('', expected):
        raise FrameError(f'{what} in frame "{got}", expected "{expected}"')


# --------------------------------------------------------------------------
# Angles and time
# --------------------------------------------------------------------------

def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Return the quaternion of a rotation by ``yaw`` [rad] about +z."""
    x, y, z, w = _yaw_xyzw(yaw)
    return Quaternion(x=x, y=y, z=z, w=w)


def _yaw_xyzw(yaw: float) -> tuple[float, float, float, float]:
    """:func:`yaw_to_quaternion` as its components ``(x, y, z, w)``."""
    half = 0.5 * float(yaw)
    return 0.0, 0.0, math.sin(half), math.cos(half)


def quaternion_to_yaw(q: Quaternion) -> float:
    """Return the yaw [rad] in [-pi, pi] of a quaternion of any length (roll, pitch ignored).

    Raises
    ------
    ValueError
        If a component is not finite, or all are zero (no rotation at all).
    """
    return _yaw(q.x, q.y, q.z, q.w)


def _yaw(x: float, y: float, z: float, w: float) -> float:
    """:func:`quaternion_to_yaw` of the components ``(x, y, z, w)``.

    ``atan2(2 (w z + x y), w^2 + x^2 - y^2 - z^2)``: both arguments scale
    with the squared length, so the angle does not depend on it (the usual
    ``1 - 2 (y^2 + z^2)`` holds for unit length only: ``(0, 0, 1, 1)`` gave
    116.6 deg, not 90). The components are divided by the largest magnitude
    first, so that no square overflows or underflows.
    """
    finite = math.isfinite
    if not (finite(x) and finite(y) and finite(z) and finite(w)):
        raise ValueError(f'quaternion has a non-finite component: {(x, y, z, w)}')
    size = max(abs(x), abs(y), abs(z), abs(w))
    if size == 0.0:
        raise ValueError('quaternion is all zero: no rotation')
    x, y, z, w = x / size, y / size, z / size, w / size
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def stamp_to_seconds(stamp: Time) -> float:
    """Return a ``builtin_interfaces/Time`` as seconds [s]."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def header(frame_id: str, stamp: Time) -> Header:
    """Return a ``std_msgs/Header`` for ``frame_id`` at ``stamp``."""
    return Header(frame_id=frame_id, stamp=stamp)


def _check_finite(values: Sequence[float], what: str) -> None:
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f'{what} has a non-finite value: {tuple(values)}')


# --------------------------------------------------------------------------
# Poses
# --------------------------------------------------------------------------

def pose_to_array(pose: Pose, unset_is_identity: bool = False) -> np.ndarray:
    """Return ``(x, y, theta)`` of a ``geometry_msgs/Pose``, shape (3,) [m, m, rad].

    Parameters
    ----------
    pose : geometry_msgs.msg.Pose
    unset_is_identity : bool
        Take an all-zero quaternion (no orientation given, ROS 1's default)
        as the identity, theta 0, instead of refusing it.

    Raises
    ------
    ValueError
        If any component is not finite, or the quaternion is all zero (unless
        ``unset_is_identity``).
    """
    q = pose.orientation
    unset = unset_is_identity and q.x == 0.0 and q.y == 0.0 and q.z == 0.0 and q.w == 0.0
    values = (pose.position.x, pose.position.y, 0.0 if unset else quaternion_to_yaw(q))
    _check_finite(values, 'pose')
    return np.array(values, dtype=float)


def pose_stamped_to_array(msg: PoseStamped, frame_id: str | None = None) -> np.ndarray:
    """Return ``(x, y, theta)`` of a ``geometry_msgs/PoseStamped``, shape (3,).

    Raises
    ------
    FrameError
        With ``frame_id``: if the pose is in another frame (empty is taken as it).
    ValueError
        If the pose is not finite.
    """
    check_frame(msg.header.frame_id, frame_id, 'pose')
    return pose_to_array(msg.pose)


def pose_stamped_to_xy(msg: PoseStamped) -> np.ndarray:
    """Return ``(x, y)`` [m] of a ``geometry_msgs/PoseStamped``, shape (2,), its orientation unread.

    For a goal, whose heading nothing uses: an all-zero quaternion (ROS 1's
    default, e.g. through ros1_bridge) must not refuse it.

    Raises
    ------
    ValueError
        If ``x`` or ``y`` is not finite.
    """
    values = (msg.pose.position.x, msg.pose.position.y)
    _check_finite(values, 'position')
    return np.array(values, dtype=float)


def array_to_pose(xytheta: Sequence[float], z: float = 0.0) -> Pose:
    """Return a ``geometry_msgs/Pose`` from ``(x, y, theta)`` [m, m, rad]."""
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = float(xytheta[0]), float(xytheta[1]), z
    pose.orientation = yaw_to_quaternion(float(xytheta[2]))
    return pose


def array_to_pose_stamped(xytheta: Sequence[float], frame_id: str, stamp: Time) -> PoseStamped:
    """Return a ``geometry_msgs/PoseStamped`` from ``(x, y, theta)``."""
    return PoseStamped(header=header(frame_id, stamp), pose=array_to_pose(xytheta))


def array_to_point_stamped(xy: Sequence[float], frame_id: str, stamp: Time) -> PointStamped:
    """Return a ``geometry_msgs/PointStamped`` at ``(x, y)`` [m], z = 0."""
    return PointStamped(header=header(frame_id, stamp),
                        point=Point(x=float(xy[0]), y=float(xy[1]), z=0.0))


def point_stamped_to_array(msg: PointStamped) -> np.ndarray:
    """Return ``(x, y)`` of a ``geometry_msgs/PointStamped``, shape (2,) [m].

    Raises
    ------
    ValueError
        If x or y is not finite.
    """
    values = (msg.point.x, msg.point.y)
    _check_finite(values, 'point')
    return np.array(values, dtype=float)


def pose_array_to_array(msg: PoseArray) -> np.ndarray:
    """Return the poses of a ``geometry_msgs/PoseArray`` as shape (M, 3).

    Non-finite poses are dropped (a detector's garbage must not poison the rest).
    """
    rows = []
    for pose in msg.poses:
        try:
            rows.append(pose_to_array(pose))
        except ValueError:
            continue
    return np.array(rows, dtype=float).reshape(-1, 3)


def array_to_pose_array(poses: np.ndarray, frame_id: str, stamp: Time) -> PoseArray:
    """Return a ``geometry_msgs/PoseArray`` from poses of shape (M, 3)."""
    msg = PoseArray(header=header(frame_id, stamp))
    msg.poses = [array_to_pose(p) for p in np.asarray(poses, dtype=float).reshape(-1, 3)]
    return msg


# --------------------------------------------------------------------------
# Velocity commands and odometry
# --------------------------------------------------------------------------

def twist_to_array(msg: Twist) -> np.ndarray:
    """Return ``(v, w)`` = ``(linear.x, angular.z)`` of a Twist [m/s, rad/s], shape (2,).

    The value is returned as received (possibly non-finite): whoever acts on
    it decides, so that a refusal can be logged.
    """
    return np.array([msg.linear.x, msg.angular.z], dtype=float)


def array_to_twist(vw: Sequence[float]) -> Twist:
    """Return a ``geometry_msgs/Twist`` with ``linear.x = v``, ``angular.z = w``.

    Raises
    ------
    ValueError
        If ``v`` or ``w`` is not finite: never put NaN on ``cmd_vel``.
    """
    v, w = float(vw[0]), float(vw[1])
    _check_finite((v, w), 'twist')
    msg = Twist()
    msg.linear.x, msg.angular.z = v, w
    return msg


def make_odometry(xytheta: Sequence[float], vw: Sequence[float], stamp: Time,
                  pose_variance: Sequence[float] = (1e-4, 1e-4, 1e-3),
                  twist_variance: Sequence[float] = (1e-4, 1e-3),
                  frame_id: str = 'odom', child_frame_id: str = 'base_link') -> Odometry:
    """Return a ``nav_msgs/Odometry`` for a planar robot.

    Parameters
    ----------
    xytheta : sequence of 3 floats
        Pose of ``child_frame_id`` in ``frame_id`` [m, m, rad].
    vw : sequence of 2 floats
        Body velocities (v forward [m/s], w yaw rate [rad/s]).
    stamp : builtin_interfaces.msg.Time
    pose_variance : (var_x, var_y, var_yaw) [m^2, m^2, rad^2]
    twist_variance : (var_v, var_w) [m^2/s^2, rad^2/s^2]
    frame_id, child_frame_id : str

    Returns
    -------
    nav_msgs.msg.Odometry
        Unobserved dimensions (z, roll, pitch) get a large variance (1e6).
    """
    msg = Odometry(header=header(frame_id, stamp), child_frame_id=child_frame_id)
    msg.pose.pose = array_to_pose(xytheta)
    msg.twist.twist.linear.x = float(vw[0])
    msg.twist.twist.angular.z = float(vw[1])
    big = 1e6
    pose_cov = [0.0] * 36
    twist_cov = [0.0] * 36
    for i, var in zip((0, 7, 14, 21, 28, 35),
                      (pose_variance[0], pose_variance[1], big, big, big, pose_variance[2])):
        pose_cov[i] = float(var)
    for i, var in zip((0, 7, 14, 21, 28, 35),
                      (twist_variance[0], big, big, big, big, twist_variance[1])):
        twist_cov[i] = float(var)
    msg.pose.covariance = pose_cov
    msg.twist.covariance = twist_cov
    return msg


def odometry_to_arrays(msg: Odometry) -> tuple[np.ndarray, np.ndarray]:
    """Return ``((x, y, theta), (v, w))`` of a ``nav_msgs/Odometry``, shapes (3,), (2,)."""
    vw = np.array([msg.twist.twist.linear.x, msg.twist.twist.angular.z], dtype=float)
    _check_finite(tuple(vw), 'odometry twist')
    return pose_to_array(msg.pose.pose), vw


# --------------------------------------------------------------------------
# Range sensors
# --------------------------------------------------------------------------

def make_range(distance: float, frame_id: str, stamp: Time, *, min_range: float,
               max_range: float, field_of_view: float,
               radiation_type: int = Range.INFRARED) -> Range:
    """Return a ``sensor_msgs/Range``; nothing seen is ``+inf`` (REP-117).

    Parameters
    ----------
    distance : float
        Measured range [m]; ``inf`` when nothing is in range. Values below
        ``min_range`` are reported as ``-inf`` (too close to measure), per
        REP-117. NaN is refused.
    frame_id : str
        The sensor's frame, e.g. ``ir_front_left``.
    min_range, max_range : float
        Valid interval [m].
    field_of_view : float
        Cone angle [rad].
    """
    d = float(distance)
    if math.isnan(d):
        raise ValueError('range is NaN: report +inf (nothing seen) or -inf (too close)')
    if math.isfinite(d) and d > max_range:
        d = math.inf
    elif math.isfinite(d) and d < min_range:
        d = -math.inf
    return Range(header=header(frame_id, stamp), radiation_type=radiation_type,
                 field_of_view=float(field_of_view), min_range=float(min_range),
                 max_range=float(max_range), range=d)


def range_informs(msg: Range) -> bool:
    """Does a ``sensor_msgs/Range`` say anything? False for a NaN reading (REP-117)."""
    return not math.isnan(float(msg.range))


def range_to_distance(msg: Range) -> float:
    """Return the range [m] of a ``sensor_msgs/Range`` (``inf`` = nothing seen).

    REP-117: a reading outside ``[min_range, max_range]`` is not a
    measurement at that distance.

    - Above ``max_range`` (``+inf`` included): ``inf``, nothing seen.
    - Below ``min_range`` (``-inf``, "too close", and negative values
      included): ``min_range``. Something is there, nearer than the sensor
      can tell, so the conservative hit for obstacle avoidance is at the
      nearest distance it could be (a hit at the reading itself put a
      negative range's phantom obstacle inside the robot; no hit at all would
      hide an obstacle touching the sensor).
    - NaN: ``inf``, no information.

    Limits a sender left unset are not trusted: a ``min_range`` that is not
    a positive number counts as 0 (a hit is never behind the sensor); a
    ``max_range`` that is not above it (0, as in a default Range, or NaN)
    cuts nothing, so the reading is still a hit.

    Returns
    -------
    float
        Distance [m], within the limits that are set, or ``inf``.
    """
    d = float(msg.range)
    if math.isnan(d):
        return math.inf
    lo = float(msg.min_range)
    lo = lo if math.isfinite(lo) and lo > 0.0 else 0.0
    hi = float(msg.max_range)
    if d < lo:
        return lo
    if hi > lo and d > hi:
        return math.inf
    return d


# --------------------------------------------------------------------------
# Obstacle ellipses as CYLINDER markers
# --------------------------------------------------------------------------

_COLOURS = {
    'ir': ColorRGBA(r=0.9, g=0.4, b=0.1, a=0.6),
    'camera': ColorRGBA(r=0.1, g=0.5, b=0.9, a=0.6),
    'map': ColorRGBA(r=0.4, g=0.4, b=0.4, a=0.6),
    'sim': ColorRGBA(r=0.2, g=0.2, b=0.2, a=0.8),
    'influence': ColorRGBA(r=0.9, g=0.1, b=0.1, a=0.25),
    'limit_cycle': ColorRGBA(r=0.1, g=0.8, b=0.2, a=0.9),
    'plan': ColorRGBA(r=0.2, g=0.3, b=0.9, a=0.9),
}


def ellipse_to_marker(ellipse: Sequence[float], marker_id: int, ns: str, frame_id: str,
                      stamp: Time, height: float = DEFAULT_HEIGHT) -> Marker:
    """Return a CYLINDER ``visualization_msgs/Marker`` for ``(h, k, A, B, omega)``.

    Raises
    ------
    ValueError
        If the ellipse has a non-finite value or a non-positive semi-axis.
    """
    h, k, a, b, omega = _wire_ellipse(ellipse, marker_id)
    m = Marker(header=header(frame_id, stamp), ns=ns, id=int(marker_id),
               type=Marker.CYLINDER, action=Marker.ADD)
    m.pose = array_to_pose((h, k, omega), z=0.5 * height)
    m.scale.x, m.scale.y, m.scale.z = 2.0 * a, 2.0 * b, float(height)
    m.color = _COLOURS.get(ns, _COLOURS['map'])
    return m


def _wire_ellipse(ellipse: Sequence[float], marker_id: int
                  ) -> tuple[float, float, float, float, float]:
    """``(h, k, A, B, omega)`` checked, with ``A >= B`` (swapped, major axis turned)."""
    h, k, a, b, omega = (float(v) for v in ellipse[:5])
    _check_finite((h, k, a, b, omega), f'ellipse {marker_id}')
    if not (a > 0.0 and b > 0.0):
        raise ValueError(f'ellipse {marker_id} has a non-positive semi-axis: A={a}, B={b}')
    if b > a:  # keep A >= B on the wire: swap and turn the major axis
        a, b, omega = b, a, omega + 0.5 * math.pi
    return h, k, a, b, omega


def marker_to_ellipse(marker: Marker) -> np.ndarray:
    """Return ``(h, k, A, B, omega)`` of a CYLINDER marker, shape (5,).

    Raises
    ------
    ValueError
        If the marker is not a CYLINDER, has non-finite or non-positive sizes, or its
        quaternion is not finite or all zero.
    """
    p, q = marker.pose.position, marker.pose.orientation
    return np.array(_cylinder_to_ellipse(marker.ns, marker.id, marker.type, (p.x, p.y),
                                         (q.x, q.y, q.z, q.w), (marker.scale.x, marker.scale.y)),
                    dtype=float)


def _cylinder_to_ellipse(ns: str, marker_id: int, marker_type: int, xy: Sequence[float],
                         xyzw: Sequence[float], scale_xy: Sequence[float]
                         ) -> tuple[float, float, float, float, float]:
    """:func:`marker_to_ellipse` on a marker's fields (message or raw bytes alike), a tuple."""
    if marker_type != Marker.CYLINDER:
        raise ValueError(f'marker {ns}/{marker_id} is type {marker_type}, not CYLINDER')
    yaw = _yaw(*xyzw)
    _check_finite((xy[0], xy[1], yaw), 'pose')
    a, b = 0.5 * float(scale_xy[0]), 0.5 * float(scale_xy[1])
    _check_finite((a, b), f'marker {ns}/{marker_id} scale')
    if not (a > 0.0 and b > 0.0):
        raise ValueError(f'marker {ns}/{marker_id} has a non-positive scale')
    if b > a:
        a, b, yaw = b, a, yaw + 0.5 * math.pi
    return (float(xy[0]), float(xy[1]), a, b, math.atan2(math.sin(yaw), math.cos(yaw)))


def ellipses_to_marker_array(ellipses: np.ndarray, ids: Sequence[int], ns: str, frame_id: str,
                             stamp: Time, height: float = DEFAULT_HEIGHT,
                             delete_first: bool = True) -> MarkerArray:
    """Return a MarkerArray of CYLINDER markers for ellipses of shape (M, 5).

    Parameters
    ----------
    ellipses : array_like, shape (M, 5)
    ids : sequence of M ints
        Stable ids of the tracked obstacles.
    ns : str
        Source of the obstacles: ``ir``, ``camera``, ``map`` (or ``sim``).
    delete_first : bool
        Start with a DELETEALL marker for ``ns`` so that forgotten obstacles
        disappear from subscribers (RViz) and from the consumers' state.
    """
    ellipses = np.asarray(ellipses, dtype=float).reshape(-1, 5)
    if len(ids) != len(ellipses):
        raise ValueError(f'{len(ids)} ids for {len(ellipses)} ellipses')
    msg = MarkerArray()
    if delete_first:
        msg.markers.append(Marker(header=header(frame_id, stamp), ns=ns, action=Marker.DELETEALL))
    msg.markers.extend(ellipse_to_marker(e, i, ns, frame_id, stamp, height)
                       for e, i in zip(ellipses, ids))
    return msg


def marker_array_to_ellipses(msg: MarkerArray, frame_id: str | None = None
                             ) -> tuple[np.ndarray, list[tuple[str, int]]]:
    """Return the ellipses of a MarkerArray, shape (M, 5), and their ``(ns, id)`` keys.

    DELETE/DELETEALL entries and invalid markers are skipped (invalid content
    is not an obstacle we can avoid; the publisher is responsible for it).

    Raises
    ------
    FrameError
        With ``frame_id``: if an ADD marker is in another frame (an empty
        ``frame_id`` is taken as that frame). Its geometry cannot be placed.
    """
    return _cylinders_to_ellipses(
        ((m.ns, m.id, m.type, m.action, (m.pose.position.x, m.pose.position.y),
          (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
           m.pose.orientation.w), (m.scale.x, m.scale.y), m.header.frame_id)
         for m in msg.markers), frame_id)


def _cylinders_to_ellipses(markers, frame_id: str | None = None
                           ) -> tuple[np.ndarray, list[tuple[str, int]]]:
    """Ellipses (M, 5) and keys of ``(ns, id, type, action, xy, xyzw, scale_xy, frame)`` fields.

    DELETE/DELETEALL entries and invalid markers are skipped; an ADD marker
    in a frame other than ``frame_id`` (if given) raises :class:`FrameError`.
    """
    rows, keys = [], []
    for ns, marker_id, marker_type, action, xy, xyzw, scale_xy, frame in markers:
        if action != Marker.ADD:
            continue
        check_frame(frame, frame_id, f'marker {ns}/{marker_id}')
        try:
            rows.append(_cylinder_to_ellipse(ns, marker_id, marker_type, xy, xyzw, scale_xy))
        except ValueError:
            continue
        keys.append((ns, int(marker_id)))
    return np.array(rows, dtype=float).reshape(-1, 5), keys


_MARKER_FIELDS = ('ns', 'id', 'type', 'action', 'pose.position.x', 'pose.position.y',
                  'pose.orientation.x', 'pose.orientation.y', 'pose.orientation.z',
                  'pose.orientation.w', 'scale.x', 'scale.y', 'header.frame_id')
@functools.cache
def _raw_markers():
    """The raw MarkerArray reader and the indices of ``_MARKER_FIELDS``, made on first use.

    None if this rclpy's Marker has a field the reader cannot read.
    """
    try:
        reader = cdr.SequenceReader(MarkerArray)
    except ValueError:
        return None
    return reader, [reader.names.index(f) for f in _MARKER_FIELDS]


def raw_marker_array_to_ellipses(raw: bytes, frame_id: str | None = None
                                 ) -> tuple[np.ndarray, list[tuple[str, int]]]:
    """:func:`marker_array_to_ellipses` of a serialized MarkerArray.

    Reads the markers' fields from the bytes (:mod:`ellipse_nav.cdr`, 4-5
    times faster than rclpy's deserializer, which a 45-marker array keeps
    busy for about 5 ms); bytes the reader refuses go through rclpy's
    deserializer, so the result is the same either way.

    Parameters
    ----------
    raw : bytes
        A MarkerArray as a ``raw=True`` subscription gives it (CDR,
        encapsulation header included).
    frame_id : str, optional
        The frame every ADD marker must be in (or empty); None: no check.

    Returns
    -------
    ellipses : numpy.ndarray, shape (M, 5)
        ``(h, k, A, B, omega)`` [m, m, m, m, rad] of the valid CYLINDER ADD markers.
    keys : list of (str, int)
        Their ``(ns, id)``, in the same order.

    Raises
    ------
    FrameError
        If an ADD marker is in another frame than ``frame_id``.
    Exception
        Whatever ``rclpy.serialization.deserialize_message`` raises on bytes
        that are not a MarkerArray at all.
    """
    found = _raw_markers()
    try:
        if found is None:
            raise ValueError('no raw reader for this Marker')
        reader, fields = found
        markers = reader.read(raw)
    except ValueError:
        return marker_array_to_ellipses(deserialize_message(raw, MarkerArray), frame_id)
    pick = operator.itemgetter(*fields)
    return _cylinders_to_ellipses(
        ((ns, marker_id, marker_type, action, (x, y), (qx, qy, qz, qw), (sx, sy), frame)
         for ns, marker_id, marker_type, action, x, y, qx, qy, qz, qw, sx, sy, frame
         in map(pick, markers)), frame_id)


@functools.cache
def _raw_writer():
    """The raw MarkerArray writer, a default Marker's leaves and ``{leaf name: index}``.

    Made on first use; None if this rclpy's Marker has a field the writer cannot write.
    """
    try:
        writer = cdr.SequenceWriter(MarkerArray)
    except ValueError:
        return None
    leaves = []
    for name in writer.names:
        value = Marker()
        for part in name.split('.'):
            value = getattr(value, part)
        leaves.append(value)
    return writer, leaves, {n: i for i, n in enumerate(writer.names)}


def _serialized_groups(groups, frame_id: str, stamp: Time, height: float) -> bytes:
    """:func:`ellipse_groups_to_raw_marker_array` through Marker objects and rclpy."""
    msg = MarkerArray()
    for i, (ellipses, ids, ns) in enumerate(groups):
        msg.markers += ellipses_to_marker_array(ellipses, ids, ns, frame_id, stamp, height,
                                                delete_first=i == 0).markers
    return serialize_message(msg)


def ellipse_groups_to_raw_marker_array(
        groups: Sequence[tuple[np.ndarray, Sequence[int], str]], frame_id: str, stamp: Time,
        height: float = DEFAULT_HEIGHT) -> bytes:
    """The serialized MarkerArray of several :func:`ellipses_to_marker_array` in one.

    The message is a DELETEALL marker for the first group's namespace, then
    every group's CYLINDER markers (the estimator's ``obstacles``), as
    :func:`ellipses_to_marker_array` makes them; written here about three
    times faster than building the Marker objects for rclpy to serialize.
    Publish it with ``Publisher.publish(bytes)``.

    Parameters
    ----------
    groups : sequence of (ellipses, ids, ns)
        ``ellipses`` array_like of shape (M, 5) ``(h, k, A, B, omega)``
        [m, m, m, m, rad], ``ids`` M ints, ``ns`` the source (``map``,
        ``walls``, ``camera``, ``ir``); at least one group.
    frame_id : str
    stamp : builtin_interfaces.msg.Time
    height : float
        Cylinder height [m].

    Raises
    ------
    ValueError
        As :func:`ellipses_to_marker_array`: an ellipse with a non-finite
        value or a non-positive semi-axis, ids and ellipses of different lengths.
    """
    found = _raw_writer()
    if found is None:
        return _serialized_groups(groups, frame_id, stamp, height)
    writer, leaves, at = found
    head = list(leaves)
    head[at['header.stamp.sec']], head[at['header.stamp.nanosec']] = stamp.sec, stamp.nanosec
    head[at['header.frame_id']] = frame_id
    delete_all = list(head)
    delete_all[at['ns']], delete_all[at['action']] = groups[0][2], Marker.DELETEALL
    rows = [tuple(delete_all)]
    head[at['type']], head[at['action']] = Marker.CYLINDER, Marker.ADD
    head[at['pose.position.z']], head[at['scale.z']] = 0.5 * height, float(height)
    pose = [at[f'pose.{n}'] for n in ('position.x', 'position.y', 'orientation.x',
                                      'orientation.y', 'orientation.z', 'orientation.w')]
    size_x, size_y, rgba = at['scale.x'], at['scale.y'], [at[f'color.{c}'] for c in 'rgba']
    for ellipses, ids, ns in groups:
        ellipses = np.asarray(ellipses, dtype=float).reshape(-1, 5)
        if len(ids) != len(ellipses):
            raise ValueError(f'{len(ids)} ids for {len(ellipses)} ellipses')
        colour = _COLOURS.get(ns, _COLOURS['map'])
        for i, c in zip(rgba, (colour.r, colour.g, colour.b, colour.a)):
            head[i] = c
        head[at['ns']] = ns
        for ellipse, marker_id in zip(ellipses, ids):
            h, k, a, b, omega = _wire_ellipse(ellipse, marker_id)
            row = list(head)
            row[at['id']] = int(marker_id)
            for i, v in zip(pose, (h, k, *_yaw_xyzw(omega))):
                row[i] = v
            row[size_x], row[size_y] = 2.0 * a, 2.0 * b
            rows.append(tuple(row))
    return writer.write(rows)


def delete_marker(ns: str, marker_id: int, frame_id: str, stamp: Time) -> Marker:
    """Return a DELETE marker for ``ns/marker_id`` (e.g. no active obstacle)."""
    return Marker(header=header(frame_id, stamp), ns=ns, id=int(marker_id), action=Marker.DELETE)


def ellipse_outline_marker(ellipse: Sequence[float], marker_id: int, ns: str, frame_id: str,
                           stamp: Time, n_points: int = 64, line_width: float = 0.01) -> Marker:
    """Return a LINE_STRIP marker tracing an ellipse (the limit cycle followed)."""
    h, k, a, b, omega = (float(v) for v in ellipse[:5])
    _check_finite((h, k, a, b, omega), 'limit cycle')
    t = np.linspace(0.0, 2.0 * np.pi, n_points + 1)
    c, s = math.cos(omega), math.sin(omega)
    xs = h + a * np.cos(t) * c - b * np.sin(t) * s
    ys = k + a * np.cos(t) * s + b * np.sin(t) * c
    m = Marker(header=header(frame_id, stamp), ns=ns, id=int(marker_id),
               type=Marker.LINE_STRIP, action=Marker.ADD)
    m.pose.orientation.w = 1.0
    m.scale.x = float(line_width)
    m.color = _COLOURS['limit_cycle']
    m.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in zip(xs, ys)]
    return m


def path_marker(points: np.ndarray, marker_id: int, ns: str, frame_id: str, stamp: Time,
                line_width: float = 0.01) -> Marker:
    """Return a LINE_STRIP marker through ``points`` (shape (P, 2) [m]; R12's plan)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    _check_finite(pts.ravel(), 'path')
    m = Marker(header=header(frame_id, stamp), ns=ns, id=int(marker_id),
               type=Marker.LINE_STRIP, action=Marker.ADD)
    m.pose.orientation.w = 1.0
    m.scale.x = float(line_width)
    m.color = _COLOURS['plan']
    m.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in pts]
    return m


# --------------------------------------------------------------------------
# Scalars
# --------------------------------------------------------------------------

def make_float64(value: float) -> Float64:
    """Return a ``std_msgs/Float64``."""
    return Float64(data=float(value))


def make_string(value: str) -> String:
    """Return a ``std_msgs/String``."""
    return String(data=str(value))


# --------------------------------------------------------------------------
# Diagnostics (appended by the Khepera driver work, issue #3)
# --------------------------------------------------------------------------

def make_diagnostic_status(name: str, hardware_id: str, level: int, message: str,
                           values: dict) -> 'DiagnosticStatus':
    """Return a ``diagnostic_msgs/DiagnosticStatus``; ``values`` become KeyValue strings.

    Parameters
    ----------
    name, hardware_id, message : str
    level : int
        ``DiagnosticStatus.OK``, ``WARN``, ``ERROR`` or ``STALE``.
    values : dict
        Key -> value (any type; converted with ``str``).
    """
    level = bytes(level) if isinstance(level, (bytes, bytearray)) else bytes([int(level)])
    return DiagnosticStatus(level=level, name=str(name), message=str(message),
                            hardware_id=str(hardware_id),
                            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])


def make_diagnostic_array(statuses: Sequence[DiagnosticStatus], stamp: Time
                          ) -> 'DiagnosticArray':
    """Return a ``diagnostic_msgs/DiagnosticArray`` of ``statuses`` at ``stamp``."""
    return DiagnosticArray(header=Header(stamp=stamp), status=list(statuses))
