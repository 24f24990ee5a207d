"""camera_pose_adapter: overhead-camera detections -> robot ``pose`` in ``world``.

- ``camera/robot_pose`` (PoseStamped, camera frame or pixels) goes through
  the calibration: a planar rigid transform (``calibration: rigid``:
  ``p_world = rigid_scale * R(rigid_yaw) p_camera + (rigid_x, rigid_y)``) or
  a 3x3 homography (``calibration: homography``, row-major, pixels ->
  metres; the heading is mapped through the homography's local Jacobian).
- A detection that moved faster than ``max_speed`` (or turned faster than
  ``max_yaw_rate``) since the last accepted one is rejected as a jump; if
  detections keep disagreeing for ``relock_time``, the adapter re-locks on
  them (the old lock was the wrong one). A change of the calibration in use
  drops the fix: the next detection sets the pose. Detections not newer than
  the last accepted one (a frozen tracker repeating its frame), older than
  ``max_detection_age``, stamped more than ``MAX_STAMP_LEAD`` ahead of this
  node's clock, or not finite once calibrated are ignored (throttled warning).
- With wheel odometry (``odom``), the pose is published on every odometry
  message: the last accepted detection moved by the odometry since its
  stamp (so camera latency is compensated) and extrapolated to now with the
  odometry twist. This also bridges camera dropouts, for at most
  ``dead_reckoning_timeout``; then nothing is published, the pose goes
  stale and the controller stops the robot. Without odometry, or while it
  has been silent for ``odom_gap`` (a serial hiccup), the detection itself
  is published, so the pose never waits on a stalled odometry stream while
  the camera sees the robot; it keeps the detection's stamp (the instant it
  is of), where a fused pose is stamped now.
- ``camera/obstacles`` (PoseArray; detection ``i`` = row ``i`` of the table
  ``obstacle_sizes`` = ``[A0, B0, A1, B1, ...]``, ``A <= 0`` or missing rows
  use ``default_obstacle_size``) -> ``obstacles/camera`` (MarkerArray of
  CYLINDER ellipses, ns ``camera``, id = detection index), at most every
  ``obstacles_period``: a message arriving sooner is held and published
  when the period is over, so the latest detection wins. Rows not finite
  once calibrated are dropped (throttled warning).
"""
from __future__ import annotations

import collections
import math
import time

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.core.geometry import from_frame, to_frame, wrap_angle
from ellipse_nav.core.kinematics import integrate
from ellipse_nav.nav_common import run_node
from ellipse_nav.params import LiveSettings, ParamSpec

MAX_STAMP_LEAD = 0.05
"""Largest lead [s] of a detection's stamp over this node's clock that is accepted.

A stamp is the capture instant, never later than now, so a lead is clock
disagreement: none on one host, a few ms between NTP/chrony-synced hosts.
An accepted detection holds back every later one stamped before it (they are
"not newer"), so a lead is also how long the camera can be locked out: 50 ms
is under ``camera_timeout`` (0.15 s) and the controller's ``pose_timeout``
(0.3 s), so nothing downstream notices it. ``max_detection_age`` (0.5 s)
would allow a lockout longer than ``pose_timeout``.
"""

SPECS = (
    ParamSpec('calibration', 'rigid', 'camera -> world model: "rigid" or "homography"'),
    ParamSpec('rigid_x', 0.0, 'rigid transform: x of the camera origin in world', 'm',
              -1e3, 1e3),
    ParamSpec('rigid_y', 0.0, 'rigid transform: y of the camera origin in world', 'm',
              -1e3, 1e3),
    ParamSpec('rigid_yaw', 0.0, 'rigid transform: yaw of the camera axes in world', 'rad',
              -math.pi, math.pi),
    ParamSpec('rigid_scale', 1.0, 'rigid transform: metres per camera unit', 'm/unit',
              1e-6, 1e3),
    ParamSpec('homography', [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
              'homography pixels -> world metres, 9 values row-major'),
    ParamSpec('max_speed', 0.6, 'faster apparent motion is a jump (rejected)', 'm/s',
              0.01, 100.0),
    ParamSpec('max_yaw_rate', 12.0, 'faster apparent turn is a jump (rejected)', 'rad/s',
              0.1, 1000.0),
    ParamSpec('jump_tolerance', 0.03, 'position slack added to max_speed * dt', 'm', 0.0, 10.0),
    ParamSpec('relock_time', 0.5, 'consistent rejected detections this long: re-lock on them',
              's', 0.0, 60.0),
    ParamSpec('max_detection_age', 0.5, 'older detections are ignored', 's', 0.01, 60.0),
    ParamSpec('camera_timeout', 0.15, 'camera silent this long: dead-reckon with odometry',
              's', 0.01, 10.0),
    ParamSpec('use_odometry', True, 'bring detections forward and bridge dropouts with odom'),
    ParamSpec('odom_timeout', 0.5, 'odometry older than this is not used', 's', 0.01, 10.0),
    ParamSpec('odom_gap', 0.1, 'odometry silent this long (keep it above the odometry '
              'period, at most odom_timeout): detections are published as they come', 's',
              0.01, 10.0),
    ParamSpec('dead_reckoning_timeout', 2.0, 'longest dropout bridged by odometry; then the '
              'pose goes stale (0: none, each detection goes out once, fused with odometry)',
              's', 0.0, 60.0),
    ParamSpec('rate', 10.0, 'rate of the stale-pose watchdog', 'Hz', 1.0, 500.0,
              read_only=True),
    ParamSpec('frame_id', 'world', 'frame of the published pose and obstacles', read_only=True),
    ParamSpec('camera_frame', 'camera', 'frame_id the camera detections must carry (the one '
              'the calibration is for); others are refused; empty: any'),
    ParamSpec('obstacle_sizes', [0.0, 0.0], 'known obstacle semi-axes [A0, B0, A1, B1, ...] '
              'by detection index; A <= 0: unknown', 'm'),
    ParamSpec('default_obstacle_size', [0.1, 0.1], 'semi-axes [A, B] of an obstacle not in '
              'the table', 'm'),
    ParamSpec('obstacle_height', 0.1, 'marker height of camera obstacles', 'm', 0.0, 10.0),
    ParamSpec('obstacles_period', 0.1, 'obstacles/camera is published at most this often '
              '(the latest detection wins)', 's', 0.0, 10.0),
)


class Calibration:
    """Camera (or pixel) coordinates -> world, for points and headings.

    Parameters
    ----------
    values : dict
        The node's parameter values.

    Raises
    ------
    ValueError
        Unknown model, a homography that is not 9 finite values or is singular.
    """

    def __init__(self, values: dict) -> None:
        self.model = str(values['calibration'])
        h = np.asarray(values['homography'], dtype=float)
        if h.shape != (9,) or not np.all(np.isfinite(h)):   # checked with rigid too: stored
            raise ValueError(f'homography must be 9 finite numbers, got {list(h.ravel())}')
        if self.model == 'rigid':
            self.origin = np.array([values['rigid_x'], values['rigid_y']], dtype=float)
            self.yaw = float(values['rigid_yaw'])
            self.scale = float(values['rigid_scale'])
        elif self.model == 'homography':
            self.h = h.reshape(3, 3)
            if abs(np.linalg.det(self.h)) < 1e-12:
                raise ValueError('homography is singular')
        else:
            raise ValueError(f'calibration must be "rigid" or "homography", got "{self.model}"')

    def points(self, p: np.ndarray) -> np.ndarray:
        """Map points, shape (..., 2), to world [m].

        Not finite where the mapping is not (a point on the homography's
        horizon, a coordinate that overflows once scaled): the caller checks.
        """
        p = np.asarray(p, dtype=float)
        with np.errstate(over='ignore', divide='ignore', invalid='ignore'):
            if self.model == 'rigid':
                return from_frame(self.scale * p, self.origin, self.yaw)
            q = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], -1) @ self.h.T
            return q[..., :2] / q[..., 2:3]

    def poses(self, pose: np.ndarray) -> np.ndarray:
        """Map poses ``(x, y, yaw)``, shape (..., 3), to world [m, m, rad]."""
        pose = np.asarray(pose, dtype=float)
        xy = self.points(pose[..., :2])
        if self.model == 'rigid':
            yaw = pose[..., 2] + self.yaw
        else:  # heading through the local Jacobian (finite difference, 1 unit)
            step = np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], -1)
            with np.errstate(invalid='ignore'):
                ahead = self.points(pose[..., :2] + step) - xy
            yaw = np.arctan2(ahead[..., 1], ahead[..., 0])
        with np.errstate(invalid='ignore'):
            return np.concatenate([xy, wrap_angle(yaw)[..., None]], -1)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose composition ``a (+) b`` (b expressed in a's frame), shapes (3,)."""
    xy = from_frame(b[:2], a[:2], a[2])
    return np.array([xy[0], xy[1], float(wrap_angle(a[2] + b[2]))])


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose of ``b`` in the frame of ``a`` (``a (-) b``), shapes (3,)."""
    xy = to_frame(b[:2], a[:2], a[2])
    return np.array([xy[0], xy[1], float(wrap_angle(b[2] - a[2]))])


RIGID_NAMES = ('rigid_x', 'rigid_y', 'rigid_yaw', 'rigid_scale')
"""The parameters of the rigid camera -> world model."""


def _calibration_key(values: dict) -> tuple:
    """The values of the calibration in use, comparable (the other model's do not count).

    Parameters
    ----------
    values : dict
        The adapter's parameter values.

    Returns
    -------
    tuple
        The model's name and its parameters.
    """
    if values['calibration'] == 'homography':
        return ('homography', tuple(values['homography']))
    return (values['calibration'],) + tuple(values[n] for n in RIGID_NAMES)


class CameraPoseAdapterNode(Node):
    """Calibrated, jump-filtered, odometry-bridged robot pose."""

    def __init__(self, **kwargs) -> None:
        super().__init__('camera_pose_adapter', **kwargs)
        self._live = LiveSettings(self, SPECS, self._build, self._on_settings)
        self._calibration_key = _calibration_key(self._live.current[0])
        self._fix: np.ndarray | None = None        # last accepted world pose
        self._fix_time = -math.inf                  # monotonic time of it
        self._fix_odom: np.ndarray | None = None    # odom pose at the fix
        self._fix_pending = False                   # no odometry of the fix's stamp yet
        self._fix_stamp = -math.inf                 # header stamp [s] of the fix
        self._fix_unsent = False                    # no pose of the fix published yet
        self._reject_since: float | None = None
        self._odom = collections.deque(maxlen=200)  # (stamp [s], monotonic, pose)
        self._odom_vw: tuple[float, np.ndarray] | None = None
        self._obstacles_time = -math.inf                 # monotonic time of the last publication
        self._obstacles_held: PoseArray | None = None    # newest, not yet published
        self._bridging_logged = False
        self._stale_logged = False
        self._pub_pose = self.create_publisher(PoseStamped, 'pose', qos.SENSOR)
        self._pub_obstacles = self.create_publisher(MarkerArray, 'obstacles/camera', qos.LATCHED)
        self.create_subscription(PoseStamped, 'camera/robot_pose', self._on_detection, qos.SENSOR)
        self.create_subscription(PoseArray, 'camera/obstacles', self._on_obstacles, qos.SENSOR)
        self.create_subscription(Odometry, 'odom', self._on_odom, qos.SENSOR)
        self.create_timer(1.0 / float(self.get_parameter('rate').value), self._on_timer)
        # armed (one shot) while a held obstacle message waits for its period to end
        self._obstacles_timer = self.create_timer(
            1.0, self._publish_obstacles, clock=Clock(clock_type=ClockType.STEADY_TIME),
            autostart=False)

    @staticmethod
    def _build(values: dict) -> tuple[dict, Calibration]:
        sizes = np.asarray(values['obstacle_sizes'], dtype=float)
        if sizes.size % 2 or not np.all(np.isfinite(sizes)):
            raise ValueError('obstacle_sizes must be finite pairs [A0, B0, A1, B1, ...]')
        default = np.asarray(values['default_obstacle_size'], dtype=float)
        if default.shape != (2,) or not np.all(default > 0) or not np.all(np.isfinite(default)):
            raise ValueError('default_obstacle_size must be [A, B] with A, B > 0')
        if values['odom_gap'] > values['odom_timeout']:
            raise ValueError(f'odom_gap ({values["odom_gap"]} s) must not exceed odom_timeout '
                             f'({values["odom_timeout"]} s)')
        return dict(values), Calibration(values)

    def _on_settings(self, settings: tuple[dict, Calibration]) -> None:
        """A new calibration drops the fix, made with the old one.

        Kept, it made every newly calibrated detection a jump (rejected for
        ``relock_time``) while odometry went on moving the old fix.
        """
        key = _calibration_key(settings[0])
        if key == self._calibration_key:
            return
        self._calibration_key = key
        self._fix, self._fix_time, self._fix_stamp = None, -math.inf, -math.inf
        self._fix_odom, self._fix_pending, self._fix_unsent = None, False, False
        self._reject_since = None
        self.get_logger().info('calibration changed: the next detection sets the pose')

    # ---------------------------------------------------------------- odometry
    def _on_odom(self, msg: Odometry) -> None:
        """Store the odometry; with a camera fix, publish the fused pose now.

        With odometry the pose goes out at the odometry rate: the last camera
        fix moved by the odometry since that fix's stamp, extrapolated to now
        with the odometry twist (the lowest-latency estimate there is).
        """
        try:
            pose, vw = conversions.odometry_to_arrays(msg)
        except ValueError:
            return
        stamp = conversions.stamp_to_seconds(msg.header.stamp)
        self._odom.append((stamp, time.monotonic(), pose))
        self._odom_vw = (stamp, vw)
        if self._fix_pending and stamp >= self._fix_stamp:
            # odometry now brackets the fix: without this, a fix taken while odometry paused
            # stayed paired with the last odometry before the pause, and the first fused
            # pose added the pause's motion again
            self._fix_odom = self._odom_at(self._fix_stamp)
            self._fix_pending = False
        values, _ = self._live.current
        if not values['use_odometry'] or self._fix is None:
            return
        silent = time.monotonic() - self._fix_time
        # a young fix not yet sent goes out even so: with a limit below the odometry's
        # period, no pose at all went out while odometry flowed (one older than
        # camera_timeout is a dropout's, which only dead_reckoning_timeout bridges)
        young_unsent = self._fix_unsent and silent <= values['camera_timeout']
        if silent > values['dead_reckoning_timeout'] and not young_unsent:
            if silent > values['camera_timeout']:
                self._report_stale(silent)
            return
        if silent > values['camera_timeout'] and not self._bridging_logged:
            self.get_logger().warn(f'camera silent for {silent:.2f} s: dead-reckoning')
            self._bridging_logged = True
        predicted = self._predicted(values)
        if predicted is not None:
            self._publish(self._extrapolated(predicted), values)
            self._fix_unsent = False

    def _extrapolated(self, pose: np.ndarray) -> np.ndarray:
        """``pose`` (at the latest odometry stamp) moved to now with the odometry twist."""
        if self._odom_vw is None:
            return pose
        stamp, (v, w) = self._odom_vw
        dt = self.get_clock().now().nanoseconds * 1e-9 - stamp
        if not 0.0 < dt < 0.2:
            return pose
        return np.asarray(integrate(pose, v, w, dt), dtype=float)

    def _report_stale(self, silent: float) -> None:
        if not self._stale_logged:
            self.get_logger().error(f'camera silent for {silent:.2f} s and no usable '
                                    f'odometry bridge: pose is stale')
            self._stale_logged = True

    def _odom_latest(self, values: dict) -> np.ndarray | None:
        if not values['use_odometry'] or not self._odom:
            return None
        _, received, pose = self._odom[-1]
        return pose if time.monotonic() - received <= values['odom_timeout'] else None

    def _odom_silent(self, values: dict) -> bool:
        """No odometry received for ``odom_gap`` (<= ``odom_timeout``): it carries no pose now.

        The fused pose goes out on odometry messages; without this, a pause
        in odometry shorter than ``odom_timeout`` (0.5 s) would hold the
        pose back longer than the controller's ``pose_timeout`` (0.3 s).
        Silence is counted from when the odometry callback last ran: after a
        stall of this process itself, one queued detection may go out before
        the queued odometry, behind it by the robot's motion in the stall.
        """
        if not self._odom:
            return True
        return time.monotonic() - self._odom[-1][1] > values['odom_gap']

    def _odom_at(self, stamp: float) -> np.ndarray | None:
        """Odometry pose at ``stamp`` [s]: interpolated, or the nearest end of the history.

        Under load a detection can arrive before the odometry of its own
        instant; the newest odometry is then the best there is (its error is
        the motion in that gap, far less than dropping the fusion).
        """
        if not self._odom:
            return None
        stamps = np.fromiter((s[0] for s in self._odom), dtype=float, count=len(self._odom))
        i = int(np.searchsorted(stamps, stamp))
        if i <= 0:
            return self._odom[0][2]
        if i >= len(stamps):
            return self._odom[-1][2]
        (t0, _, p0), (t1, _, p1) = self._odom[i - 1], self._odom[i]
        f = (stamp - t0) / (t1 - t0) if t1 > t0 else 1.0
        return np.array([p0[0] + f * (p1[0] - p0[0]), p0[1] + f * (p1[1] - p0[1]),
                         float(wrap_angle(p0[2] + f * wrap_angle(p1[2] - p0[2])))])

    def _predicted(self, values: dict, odom: np.ndarray | None = None) -> np.ndarray | None:
        """The last fix brought forward by odometry to ``odom`` (default: the latest)."""
        if odom is None:
            odom = self._odom_latest(values)
        if self._fix is None or odom is None or self._fix_odom is None:
            return None
        return compose(self._fix, relative(self._fix_odom, odom))

    # ---------------------------------------------------------------- camera
    @staticmethod
    def _in_camera_frame(frame_id: str, values: dict) -> bool:
        """Is a detection in ``camera_frame`` (or is any frame taken)?"""
        return not values['camera_frame'] or frame_id == values['camera_frame']

    @staticmethod
    def _wrong_frame(what: str, frame_id: str, values: dict) -> str:
        """The error for a detection :meth:`_in_camera_frame` refuses."""
        return (f'{what} in frame {frame_id!r} ignored: the calibration is for camera_frame '
                f'{values["camera_frame"]!r} (set camera_frame, or empty to take any)')

    def _on_detection(self, msg: PoseStamped) -> None:
        values, calibration = self._live.current
        if not self._in_camera_frame(msg.header.frame_id, values):
            self.get_logger().error(self._wrong_frame('robot detection', msg.header.frame_id,
                                                      values), throttle_duration_sec=2.0)
            return
        now = time.monotonic()
        stamp = conversions.stamp_to_seconds(msg.header.stamp)
        if not self._timely(stamp, values):
            return
        pose = calibrated(msg.pose, calibration)
        if pose is None:
            self.get_logger().warn('robot detection not finite (on the wire or once '
                                   'calibrated) ignored', throttle_duration_sec=2.0)
            return
        if not self._plausible(pose, stamp, values, now):
            return
        self._fix, self._fix_time, self._fix_stamp = pose, now, stamp
        self._fix_odom, self._fix_pending = None, False
        if values['use_odometry'] and self._odom:
            # an unstamped detection is of now: the newest odometry, not the oldest kept
            self._fix_odom = self._odom_at(stamp) if stamp > 0.0 else self._odom[-1][2]
            # no odometry of the fix's instant yet (odometry late or paused): pair the fix
            # again with the first odometry at or after its stamp (see _on_odom)
            self._fix_pending = stamp > 0.0 and self._odom[-1][0] < stamp
        if self._bridging_logged or self._stale_logged:
            self.get_logger().info('camera back')
        self._bridging_logged = self._stale_logged = False
        self._fix_unsent = True
        if self._fix_odom is None or self._odom_silent(values):
            # no odometry flowing: the detection itself, of its own instant
            self._publish(pose, values, msg.header.stamp if stamp > 0.0 else None)
            self._fix_unsent = False
        # odometry flowing: its next message publishes the fused pose

    def _timely(self, stamp: float, values: dict) -> bool:
        """May a detection stamped ``stamp`` [s] (0: unstamped, i.e. of now) be used?

        Refused, with a throttled warning: stamped more than
        ``MAX_STAMP_LEAD`` ahead of this node's clock (accepted, it would hold
        back every later detection until its stamp), not newer than the last
        accepted fix (the same frame again: a frozen tracker), or older than
        ``max_detection_age``.
        """
        if stamp <= 0.0:
            return True
        lead = stamp - self.get_clock().now().nanoseconds * 1e-9
        reason = None
        if lead > MAX_STAMP_LEAD:
            reason = f'stamped {lead:.3f} s ahead of this clock (clocks out of sync?)'
        elif stamp <= self._fix_stamp:
            reason = (f'not newer than the last accepted one (by {self._fix_stamp - stamp:.3f} '
                      f's; the same frame again: a frozen tracker?)')
        elif -lead > values['max_detection_age']:
            reason = f'{-lead:.2f} s old'
        if reason is not None:
            self.get_logger().warn(f'detection {reason} ignored', throttle_duration_sec=2.0)
        return reason is None

    def _plausible(self, pose: np.ndarray, stamp: float, values: dict, now: float) -> bool:
        """Is ``pose`` (detected at ``stamp``) reachable from the last fix?

        The reference is the last fix brought forward by odometry to the
        detection's own stamp, so a detection that waited in a queue is not
        mistaken for a jump.
        """
        if self._fix is None:
            return True
        stamped = stamp > 0.0 and self._fix_stamp > 0.0
        odom = self._odom_at(stamp) if stamped and values['use_odometry'] else None
        reference = self._predicted(values, odom) if odom is not None else None
        if reference is None:
            reference = self._fix
        dt = max((stamp - self._fix_stamp) if stamped else (now - self._fix_time), 1e-3)
        jump = float(np.hypot(*(pose[:2] - reference[:2])))
        turn = abs(float(wrap_angle(pose[2] - reference[2])))
        if jump <= values['max_speed'] * dt + values['jump_tolerance'] \
                and turn <= values['max_yaw_rate'] * dt + 0.3:
            self._reject_since = None
            return True
        if self._reject_since is None:
            self._reject_since = now
        if now - self._reject_since >= values['relock_time']:
            self.get_logger().warn(f'camera detections disagree for {values["relock_time"]} s: '
                                   f're-locking at ({pose[0]:.3f}, {pose[1]:.3f})')
            self._reject_since = None
            return True
        self.get_logger().warn(f'detection jump of {jump:.3f} m / {turn:.2f} rad in '
                               f'{dt:.3f} s rejected', throttle_duration_sec=1.0)
        return False

    def _on_timer(self) -> None:
        """Watchdog: report a pose that went stale (no camera and no odometry bridge)."""
        values, _ = self._live.current
        if self._fix is None:
            return
        silent = time.monotonic() - self._fix_time
        if silent <= values['camera_timeout']:
            return
        if silent > values['dead_reckoning_timeout'] or self._odom_latest(values) is None:
            self._report_stale(silent)

    def _publish(self, pose: np.ndarray, values: dict, stamp: Time | None = None) -> None:
        """Publish ``pose`` (shape (3,), [m, m, rad]) stamped ``stamp`` (None: now)."""
        self._pub_pose.publish(conversions.array_to_pose_stamped(
            pose, values['frame_id'], self.get_clock().now().to_msg() if stamp is None else stamp))

    # ---------------------------------------------------------------- obstacles
    def _on_obstacles(self, msg: PoseArray) -> None:
        """Hold the newest detection; publish it now or once ``obstacles_period`` is over.

        At most one publication per ``obstacles_period`` [s], and a message
        arriving inside the period is not lost: it waits for the period's end
        (replaced by any newer one meanwhile), so the latest detection wins.
        A message in another frame than ``camera_frame`` is refused.
        """
        values = self._live.current[0]
        if not self._in_camera_frame(msg.header.frame_id, values):     # its own throttle
            self.get_logger().error(self._wrong_frame('obstacle detections',
                                                      msg.header.frame_id, values),
                                    throttle_duration_sec=2.0)
            return
        self._obstacles_held = msg
        if not self._obstacles_timer.is_canceled():
            return   # a publication is due: it takes this newest message
        wait = self._obstacles_time + values['obstacles_period'] - time.monotonic()
        if wait <= 0.0:
            self._publish_obstacles()
            return
        self._obstacles_timer.timer_period_ns = max(int(wait * 1e9), 1)
        self._obstacles_timer.reset()

    def _publish_obstacles(self) -> None:
        """Publish the held obstacle detection (if any) on ``obstacles/camera``."""
        self._obstacles_timer.cancel()
        msg, self._obstacles_held = self._obstacles_held, None
        if msg is None:
            return
        self._obstacles_time = time.monotonic()
        values, calibration = self._live.current
        ids, rows = obstacle_rows(msg, values, calibration)
        if len(ids) < len(msg.poses):
            self.get_logger().warn(f'{len(msg.poses) - len(ids)} of {len(msg.poses)} obstacle '
                                   f'detections not finite (on the wire or once calibrated) '
                                   f'dropped', throttle_duration_sec=2.0)
        self._pub_obstacles.publish(conversions.ellipses_to_marker_array(
            rows, ids, 'camera', values['frame_id'], self.get_clock().now().to_msg(),
            height=values['obstacle_height']))


def calibrated(pose: Pose, calibration: Calibration,
               unset_is_identity: bool = False) -> np.ndarray | None:
    """World pose of a detection, or None where it is not finite.

    Parameters
    ----------
    pose : geometry_msgs.msg.Pose
        A detection in the camera's frame (or pixels).
    calibration : Calibration
    unset_is_identity : bool
        An all-zero quaternion is heading 0 in the camera's frame
        (:func:`ellipse_nav.conversions.pose_to_array`), not a refusal.

    Returns
    -------
    numpy.ndarray or None
        ``(x, y, yaw)`` [m, m, rad], shape (3,); None if not finite on the
        wire or once calibrated (a point on a homography's horizon, a
        coordinate that overflows once scaled), which no message may carry.
    """
    try:
        world = calibration.poses(conversions.pose_to_array(pose, unset_is_identity))
    except ValueError:
        return None
    return world if np.all(np.isfinite(world)) else None


def obstacle_rows(msg: PoseArray, values: dict, calibration: Calibration
                  ) -> tuple[list[int], np.ndarray]:
    """The obstacle ellipses of a ``camera/obstacles`` detection.

    Parameters
    ----------
    msg : geometry_msgs.msg.PoseArray
        Obstacle ``i`` is ``msg.poses[i]``, in the camera's frame.
    values : dict
        The node's parameter values (``obstacle_sizes``, ``default_obstacle_size``).
    calibration : Calibration

    Returns
    -------
    ids : list of int
        Detection index of each ellipse; the detections not finite once
        calibrated (see :func:`calibrated`) are left out. An all-zero
        quaternion is taken as no rotation (yaw 0 in the camera frame).
    rows : numpy.ndarray, shape (len(ids), 5)
        ``(h, k, A, B, omega)`` [m, m, m, m, rad] in world.
    """
    ids, rows = [], []
    table = np.asarray(values['obstacle_sizes'], dtype=float).reshape(-1, 2)
    default = np.asarray(values['default_obstacle_size'], dtype=float)
    for i, pose in enumerate(msg.poses):
        # a tracker that does not estimate an obstacle's heading may leave it unset (ROS
        # 1's default): the obstacle must still be seen, with yaw 0 in the camera frame
        p = calibrated(pose, calibration, unset_is_identity=True)
        if p is None:
            continue
        size = table[i] if i < len(table) and table[i, 0] > 0 and table[i, 1] > 0 \
            else default
        rows.append([p[0], p[1], size[0], size[1], p[2]])
        ids.append(i)
    return ids, np.array(rows, dtype=float).reshape(-1, 5)


def main(args=None):
    """Run the camera pose adapter until Ctrl-C / SIGTERM."""
    run_node(CameraPoseAdapterNode, args)


if __name__ == '__main__':
    main()
