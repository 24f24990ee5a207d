"""camera_pose_adapter: calibration, jump rejection, odometry fusion and bridging, obstacles.

The calibration is checked against hand-computed transforms; the node runs
in this process with a private context, talking to a test node over real
topics.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from visualization_msgs.msg import MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.camera_pose_adapter import (SPECS, Calibration, CameraPoseAdapterNode, compose,
                                             relative)
from helpers_ros import LogRecorder, Spinner, ros_env, wait_until

DOMAIN = 46
DEFAULTS = {s.name: s.default for s in SPECS}


# ------------------------------------------------------------------ calibration (pure)

def test_rigid_calibration_maps_points_and_headings():
    cal = Calibration({**DEFAULTS, 'rigid_x': 1.0, 'rigid_y': -2.0,
                       'rigid_yaw': math.pi / 2, 'rigid_scale': 0.5})
    # camera (2, 0) -> scaled (1, 0) -> rotated (0, 1) -> shifted (1, -1)
    out = cal.poses(np.array([2.0, 0.0, 0.25]))
    assert out == pytest.approx([1.0, -1.0, 0.25 + math.pi / 2])


def test_homography_calibration_maps_pixels_and_headings():
    # 1 cm per pixel, image y down (world y up), world origin at pixel (100, 300)
    h = [0.01, 0.0, -1.0, 0.0, -0.01, 3.0, 0.0, 0.0, 1.0]
    cal = Calibration({**DEFAULTS, 'calibration': 'homography', 'homography': h})
    out = cal.poses(np.array([[100.0, 300.0, 0.0], [250.0, 100.0, math.pi / 2]]))
    assert out[0] == pytest.approx([0.0, 0.0, 0.0])
    # pixel heading +v (down the image) is world -y
    assert out[1] == pytest.approx([1.5, 2.0, -math.pi / 2])


@pytest.mark.parametrize('values, match', [
    ({'calibration': 'fisheye'}, 'rigid'),
    ({'calibration': 'homography', 'homography': [1.0] * 8}, '9 finite'),
    # stored while the rigid model is used: a later switch to it would find it invalid
    ({'calibration': 'rigid', 'homography': [float('nan')] + [1.0] * 8}, '9 finite'),
    ({'calibration': 'homography', 'homography': [1.0, 2.0, 0.0, 2.0, 4.0, 0.0, 0.0, 0.0, 0.0]},
     'singular'),
])
def test_bad_calibration_is_refused(values, match):
    with pytest.raises(ValueError, match=match):
        Calibration({**DEFAULTS, **values})


def test_odom_gap_above_odom_timeout_is_refused():
    CameraPoseAdapterNode._build({**DEFAULTS, 'odom_gap': 0.5, 'odom_timeout': 0.5})
    with pytest.raises(ValueError, match='odom_gap .* must not exceed odom_timeout'):
        CameraPoseAdapterNode._build({**DEFAULTS, 'odom_gap': 0.6, 'odom_timeout': 0.5})


def test_compose_and_relative_are_inverse_across_the_angle_wrap():
    a = np.array([0.3, -1.2, 3.1])
    b = np.array([0.5, 0.2, 3.0])   # a (+) b turns past +pi
    c = compose(a, b)
    assert -math.pi <= c[2] < math.pi
    assert relative(a, c) == pytest.approx(b)


# ------------------------------------------------------------------ the node

class Rig:
    """The adapter and a test node in one private context, spun in a thread."""

    def __init__(self, **params) -> None:
        import os
        os.environ.update({k: v for k, v in ros_env(DOMAIN).items() if k.startswith('ROS_')})
        self.ctx = rclpy.Context()
        args = ['--ros-args'] + [a for k, v in params.items() for a in ('-p', f'{k}:={v}')]
        rclpy.init(context=self.ctx, domain_id=DOMAIN, args=args)
        self.adapter = CameraPoseAdapterNode(context=self.ctx)
        self.node = rclpy.create_node('adapter_probe', context=self.ctx)
        self.lock = threading.Lock()
        self.poses: list[tuple[float, np.ndarray]] = []
        self.stamps: list[float] = []             # each pose's header stamp [s]
        self.obstacles: list[MarkerArray] = []
        self.obstacle_times: list[float] = []     # each one's arrival [s, monotonic]
        self.cam = self.node.create_publisher(PoseStamped, 'camera/robot_pose', qos.SENSOR)
        self.cam_obs = self.node.create_publisher(PoseArray, 'camera/obstacles', qos.SENSOR)
        self.odom = self.node.create_publisher(Odometry, 'odom', qos.SENSOR)
        self.pose_sub = self.node.create_subscription(PoseStamped, 'pose', self._on_pose,
                                                      qos.SENSOR)
        self.node.create_subscription(MarkerArray, 'obstacles/camera', self._on_obs, qos.LATCHED)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.adapter)
        self.executor.add_node(self.node)
        self.spinner = Spinner(self.executor, self.ctx)
        assert wait_until(lambda: self.cam.get_subscription_count() > 0
                          and self.odom.get_subscription_count() > 0
                          and self.pose_sub.get_publisher_count() > 0, 10.0)

    def _on_pose(self, msg):
        with self.lock:
            self.poses.append((time.monotonic(), conversions.pose_stamped_to_array(msg)))
            self.stamps.append(conversions.stamp_to_seconds(msg.header.stamp))

    def _on_obs(self, msg):
        with self.lock:
            self.obstacles.append(msg)
            self.obstacle_times.append(time.monotonic())

    def stamp(self):
        return self.node.get_clock().now().to_msg()

    def detect(self, pose):
        self.cam.publish(conversions.array_to_pose_stamped(pose, 'camera', self.stamp()))

    def send_odom(self, pose, vw=(0.0, 0.0), stamp=None):
        self.odom.publish(conversions.make_odometry(pose, vw,
                                                    self.stamp() if stamp is None else stamp))

    def detect_at(self, pose, lead=0.0):
        """Publish a detection stamped ``lead`` [s] after now."""
        stamp = self.node.get_clock().now() + Duration(nanoseconds=int(lead * 1e9))
        self.cam.publish(conversions.array_to_pose_stamped(pose, 'camera', stamp.to_msg()))

    def obstacles_out(self, poses):
        """Publish ``camera/obstacles`` detections, shape (M, 3), once the adapter listens."""
        assert wait_until(lambda: self.cam_obs.get_subscription_count() > 0, 5.0)
        self.cam_obs.publish(conversions.array_to_pose_array(np.asarray(poses, dtype=float),
                                                             'camera', self.stamp()))

    def poses_after(self, t):
        with self.lock:
            return [p for tt, p in self.poses if tt > t]

    def close(self):
        self.spinner.stop()               # no callback runs while the nodes go
        self.adapter.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.spinner.raise_error()


@pytest.fixture()
def rig():
    r = Rig()
    yield r
    r.close()


def _recorded(rig) -> LogRecorder:
    log = LogRecorder()
    rig.adapter.get_logger = lambda: log
    return log


def _drive(rig, start, velocity, duration, rate=30.0, jump_at=None, jump=None, odom=False):
    """Publish detections of a robot moving at ``velocity`` [m/s] along x."""
    n = int(duration * rate)
    for i in range(n):
        p = np.array([start[0] + velocity * i / rate, start[1], 0.0])
        if jump_at is not None and i >= jump_at:
            p = p + jump
        if odom:
            rig.send_odom(p - [start[0], start[1], 0.0], (velocity, 0.0))
        rig.detect(p)
        time.sleep(1.0 / rate)


def test_detections_become_poses_and_a_jump_is_rejected_then_relocked(rig):
    _drive(rig, (0.5, 0.5), 0.1, 0.5)
    last = [0.5 + 0.1 * 14 / 30, 0.5, 0.0]           # the 15th detection's pose
    assert wait_until(lambda: len(rig.poses_after(0)) > 5
                      and np.allclose(rig.poses_after(0)[-1], last, atol=1e-6), 5.0), \
        rig.poses_after(0)[-3:]
    t_jump = time.monotonic()
    # 0.5 m sideways in one frame: rejected for relock_time (0.5 s), then accepted
    _drive(rig, (0.55, 0.5), 0.1, 1.2, jump_at=0, jump=np.array([0.0, 0.5, 0.0]))
    with rig.lock:
        after = [(t - t_jump, p) for t, p in rig.poses if t > t_jump]
    jumped = [t for t, p in after if abs(p[1] - 1.0) < 1e-6]
    assert jumped, 'the new track was never accepted'
    assert all(abs(p[1] - 0.5) < 1e-6 for t, p in after if t < jumped[0])
    assert jumped[0] >= 0.5 - 0.05, jumped[0]       # not before relock_time of disagreement
    assert abs(after[-1][1][1] - 1.0) < 1e-6        # re-locked on the new track


def test_repeated_stamp_is_ignored_and_reported(rig):
    log = _recorded(rig)
    msg = conversions.array_to_pose_stamped([1.0, 1.0, 0.0], 'camera', rig.stamp())
    rig.cam.publish(msg)
    assert wait_until(lambda: len(rig.poses_after(0)) == 1, 5.0)
    t = time.monotonic()
    for _ in range(5):
        rig.cam.publish(msg)   # a frozen tracker repeating its last frame
        time.sleep(0.03)
    # then a fresh frame: once its pose is out, the repeats (sent before it) were handled
    rig.cam.publish(conversions.array_to_pose_stamped([1.01, 1.0, 0.0], 'camera', rig.stamp()))
    assert wait_until(lambda: len(rig.poses_after(t)) >= 1, 5.0)
    assert rig.poses_after(t) == [pytest.approx([1.01, 1.0, 0.0])]
    assert log.warned('not newer')   # the user is told


def test_a_detection_in_another_frame_is_refused_unless_any_frame_is_taken(rig):
    # the calibration maps camera_frame ('camera') to world: a pose in odom is not for it
    log = _recorded(rig)
    assert wait_until(lambda: rig.cam_obs.get_subscription_count() > 0, 5.0)
    rig.cam.publish(conversions.array_to_pose_stamped([1.0, 1.0, 0.0], 'odom', rig.stamp()))
    rig.cam_obs.publish(conversions.array_to_pose_array(np.array([[0.5, 0.5, 0.0]]), 'odom',
                                                        rig.stamp()))
    assert wait_until(lambda: sum(level == 'error' and "frame 'odom'" in m
                                  for level, m in log.records) >= 2, 5.0), log.records
    rig.detect([1.2, 1.0, 0.0])                       # then one in 'camera': taken
    assert wait_until(lambda: len(rig.poses_after(0)) >= 1, 5.0)
    assert rig.poses_after(0) == [pytest.approx([1.2, 1.0, 0.0])]
    with rig.lock:
        assert rig.obstacles == []
    assert rig.adapter.set_parameters([Parameter('camera_frame', value='')])[0].successful
    rig.cam.publish(conversions.array_to_pose_stamped([1.21, 1.0, 0.0], 'odom', rig.stamp()))
    assert wait_until(lambda: len(rig.poses_after(0)) == 2, 5.0)   # empty: any frame


def test_a_detection_stamped_in_the_future_is_refused_and_locks_nothing_out(rig):
    """One stamp an hour ahead (a camera clock gone wrong) was accepted, and every later
    detection, not newer than it, was dropped: the pose went stale for an hour."""
    log = _recorded(rig)
    rig.detect_at([0.50, 0.5, 0.0])
    assert wait_until(lambda: len(rig.poses_after(0)) == 1, 5.0)
    rig.detect_at([0.51, 0.5, 0.0], lead=3600.0)
    rig.detect_at([0.515, 0.5, 0.0], lead=0.01)   # clock sync jitter: taken
    for i in range(10):
        time.sleep(1.0 / 30.0)   # the camera's frame rate
        rig.detect_at([0.52 + 0.001 * i, 0.5, 0.0])
    assert wait_until(lambda: rig.poses_after(0)[-1][0] == pytest.approx(0.529), 5.0)
    xs = [p[0] for p in rig.poses_after(0)]
    assert 0.51 not in xs and 0.515 in xs, xs
    assert log.warned('ahead')


def test_odometry_bridges_a_dropout_then_the_pose_goes_stale(rig):
    # camera and odometry together, then the camera stops and odometry goes on
    _drive(rig, (0.0, 0.0), 0.1, 0.6, odom=True)
    t_drop = time.monotonic()
    t0 = rig.node.get_clock().now()
    for _ in range(int(3.0 * 50)):
        # the pose at the message's own stamp, as a real odometry gives it: the adapter
        # extrapolates each to now with the twist, so a pose off its stamp by the sender's
        # jitter would step back by v times that jitter once messages queue up
        now = rig.node.get_clock().now()
        x = 0.06 + 0.1 * (now - t0).nanoseconds * 1e-9
        rig.send_odom([x, 0.0, 0.0], (0.1, 0.0), stamp=now.to_msg())
        time.sleep(0.02)
    bridged = [(t, p) for t, p in rig.poses if t > t_drop]
    times = np.array([t for t, _ in bridged]) - t_drop
    assert len(bridged) > 20
    # poses kept coming, moving with the odometry, for about dead_reckoning_timeout (2 s) ...
    assert 1.7 < times.max() < 2.4, times.max()
    xs = np.array([p[0] for _, p in bridged])
    assert np.all(np.diff(xs) >= -1e-9) and xs[-1] > xs[0] + 0.1
    # ... and then stopped (1 s of odometry without a pose): stale for the controller


def test_a_pause_in_odometry_does_not_hold_the_pose_back(rig):
    """Odometry silent for less than odom_timeout (a serial hiccup) while the camera sees.

    The fused pose goes out on odometry messages; from odom_gap (0.1 s) on the
    detections go out themselves, so the pose never waits out odom_timeout
    (0.5 s), longer than the controller's pose_timeout (0.3 s).
    """
    _drive(rig, (0.0, 0.0), 0.1, 0.6, odom=True)   # 18 odometry messages, 18 detections
    t_stop = time.monotonic()
    _drive(rig, (0.06, 0.0), 0.1, 0.4)            # the camera goes on, the odometry does not
    t_end = time.monotonic()
    last = [0.06 + 0.1 * 11 / 30, 0.0, 0.0]      # the last detection
    assert wait_until(lambda: rig.poses_after(t_end - 0.2)
                      and np.allclose(rig.poses_after(t_end - 0.2)[-1], last, atol=1e-6), 2.0)
    with rig.lock:
        times = np.array([t for t, _ in rig.poses]) - t_stop
    # while odometry flowed, a pose per odometry message, no detection of its own besides
    # (the first one before any odometry may go out, and one queued after a stall: 35 here
    # if every detection went out)
    assert np.sum(times < 0.0) <= 18 + 4, times
    gaps = np.diff(np.append(times[(times > -0.2) & (times <= t_end - t_stop)], t_end - t_stop))
    assert gaps.max() < 0.3, gaps                     # no gap a controller stops for
    assert np.sum(times > 0.15) >= 5, times            # the detections, at the camera's rate


def test_a_fix_taken_while_odometry_paused_is_not_moved_twice(rig):
    """Odometry resumes after a pause in which the camera saw the robot, then the camera stops.

    The fused pose is the last fix moved by the odometry since that fix's stamp. A fix
    taken in the pause was paired with the last odometry before it, so the whole pause's
    motion was added again (4.5 cm here); now the odometry bracketing its stamp is used.
    Each pose is compared with the truth at its own header stamp.
    """
    t0 = time.monotonic()
    stamp0 = rig.node.get_clock().now()
    s0 = stamp0.nanoseconds * 1e-9

    def truth():
        """The robot at 0.1 m/s along x, and the stamp of that instant."""
        now = rig.node.get_clock().now()
        return np.array([0.1 * (now - stamp0).nanoseconds * 1e-9, 0.0, 0.0]), now.to_msg()

    for phase, duration in (('both', 0.6), ('camera', 0.45), ('odometry', 0.6)):
        end = time.monotonic() + duration
        while time.monotonic() < end:
            pose, stamp = truth()
            if phase != 'camera':
                rig.send_odom(pose, (0.1, 0.0), stamp=stamp)
            if phase != 'odometry':
                rig.cam.publish(conversions.array_to_pose_stamped(pose, 'camera', stamp))
            time.sleep(0.02)
    t_resume = t0 + 1.05 + 0.05
    with rig.lock:
        after = [(st, p) for (t, p), st in zip(rig.poses, rig.stamps) if t > t_resume]
    assert len(after) > 10
    errors = [abs(p[0] - 0.1 * (st - s0)) for st, p in after]
    assert max(errors) < 0.02, max(errors)


def test_dead_reckoning_longer_than_the_odometry_history_keeps_moving():
    """The fix keeps its odometry pairing when its stamp leaves the 200 kept messages (4 s
    at 50 Hz): looked up again at each fusion, the pose froze there."""
    r = Rig(dead_reckoning_timeout=6.0)
    try:
        stamp0 = r.node.get_clock().now()
        s0 = stamp0.nanoseconds * 1e-9
        t0 = time.monotonic()
        while time.monotonic() < t0 + 5.0:
            now = r.node.get_clock().now()
            pose = np.array([0.1 * (now - stamp0).nanoseconds * 1e-9, 0.0, 0.0])
            r.send_odom(pose, (0.1, 0.0), stamp=now.to_msg())
            if time.monotonic() < t0 + 0.5:
                r.cam.publish(conversions.array_to_pose_stamped(pose, 'camera', now.to_msg()))
            time.sleep(0.02)
        with r.lock:
            late = [(st, p) for (t, p), st in zip(r.poses, r.stamps) if t > t0 + 4.7]
    finally:
        r.close()
    assert len(late) > 5
    assert max(abs(p[0] - 0.1 * (st - s0)) for st, p in late) < 0.02


def test_an_unstamped_detection_is_fused_with_the_newest_odometry(rig):
    """A tracker that leaves the stamp at zero: its detection is of now, not of the oldest
    odometry kept (1 s of motion back here, which the fused pose would add again)."""
    t0 = time.monotonic()
    stamp0 = rig.node.get_clock().now()
    s0 = stamp0.nanoseconds * 1e-9
    sent = False
    while time.monotonic() < t0 + 1.5:
        now = rig.node.get_clock().now()
        pose = np.array([0.1 * (now - stamp0).nanoseconds * 1e-9, 0.0, 0.0])
        rig.send_odom(pose, (0.1, 0.0), stamp=now.to_msg())
        if not sent and time.monotonic() > t0 + 1.0:
            rig.cam.publish(conversions.array_to_pose_stamped(pose, 'camera', Time()))  # stamp 0
            sent, t_sent = True, time.monotonic()
        time.sleep(0.02)
    with rig.lock:
        after = [(st, p) for (t, p), st in zip(rig.poses, rig.stamps) if t > t_sent + 0.05]
    assert len(after) > 10
    assert max(abs(p[0] - 0.1 * (st - s0)) for st, p in after) < 0.03


def test_camera_obstacles_get_their_sizes_from_the_table():
    r = Rig(obstacle_sizes='[0.3,0.1,0.0,0.0]', default_obstacle_size='[0.05,0.04]')
    try:
        r.obstacles_out([[1.0, 2.0, 0.5], [2.0, 1.0, -0.2], [0.5, 0.5, 0.0]])
        assert wait_until(lambda: len(r.obstacles) > 0, 5.0)
        ellipses, keys = conversions.marker_array_to_ellipses(r.obstacles[-1])
        assert keys == [('camera', 0), ('camera', 1), ('camera', 2)]
        assert ellipses[0] == pytest.approx([1.0, 2.0, 0.3, 0.1, 0.5])
        assert ellipses[1] == pytest.approx([2.0, 1.0, 0.05, 0.04, -0.2])   # A <= 0: default
        assert ellipses[2] == pytest.approx([0.5, 0.5, 0.05, 0.04, 0.0])    # not in the table
    finally:
        r.close()


@pytest.mark.parametrize('params, bad, good', [
    # finite on the wire, infinite once scaled to metres
    ({'rigid_scale': 10.0}, 1e308, 10.0),
    # on the homography's horizon (denominator 0): x -> x / (x + 1)
    ({'calibration': 'homography', 'homography': '[1.0,0.0,0.0,0.0,1.0,0.0,1.0,0.0,1.0]'},
     -1.0, 0.5),
])
def test_a_detection_not_finite_after_the_calibration_is_dropped(params, bad, good):
    """An obstacle row that became inf or NaN in the calibration raised in the callback
    and killed the adapter, pose and all; now it is dropped, the others go out."""
    r = Rig(**params)
    try:
        log = _recorded(r)
        r.obstacles_out([[1.0, 0.0, 0.3], [bad, 0.0, 0.0]])
        assert wait_until(lambda: len(r.obstacles) > 0, 5.0)
        ellipses, keys = conversions.marker_array_to_ellipses(r.obstacles[-1])
        assert keys == [('camera', 0)]
        assert ellipses[0][:2] == pytest.approx([good, 0.0])
        assert log.warned('obstacle', 'not finite')
        r.detect_at([bad, 0.0, 0.0])
        assert wait_until(lambda: log.warned('robot', 'not finite'), 5.0)
        r.detect_at([1.0, 0.0, 0.0])   # the adapter lives on
        assert wait_until(lambda: len(r.poses_after(0)) == 1, 5.0)
        assert r.poses_after(0)[0][:2] == pytest.approx([good, 0.0])
    finally:
        r.close()


def test_obstacles_inside_the_period_are_held_and_the_latest_goes_out():
    """Detections inside obstacles_period were dropped, so after a burst the older set
    stayed latched (the estimator keeps it for 10 s); now the newest goes out when the
    period is over."""
    r = Rig(obstacles_period=0.5)
    try:
        for x in (1.0, 2.0, 3.0):   # a burst, well inside the period
            r.obstacles_out([[x, 0.0, 0.0]])
        assert wait_until(lambda: len(r.obstacles) >= 2, 5.0)
        assert not wait_until(lambda: len(r.obstacles) > 2, 1.0)   # nothing more to send
        centres = [conversions.marker_array_to_ellipses(m)[0][0, 0] for m in r.obstacles]
        assert centres == pytest.approx([1.0, 3.0])
        assert np.diff(r.obstacle_times)[0] > 0.5 - 0.05   # still at most once a period
    finally:
        r.close()


def test_an_obstacle_without_orientation_is_kept_at_yaw_zero():
    # a tracker that does not estimate headings may leave ROS 1's all-zero quaternion
    from geometry_msgs.msg import Pose, PoseArray

    from ellipse_nav.camera_pose_adapter import obstacle_rows
    unset, turned = Pose(), Pose()
    unset.position.x, unset.orientation.w = 1.0, 0.0                  # x = y = z = w = 0
    turned.position.x, turned.orientation.z, turned.orientation.w = 2.0, 1.0, 1.0   # 90 deg
    values = {**DEFAULTS, 'rigid_yaw': 0.25}
    ids, rows = obstacle_rows(PoseArray(poses=[unset, turned]), values, Calibration(values))
    assert ids == [0, 1]
    assert rows[0, 4] == pytest.approx(0.25)          # the camera frame's yaw, nothing more
    assert rows[1, 4] == pytest.approx(0.25 + 0.5 * np.pi)


def _camera_and_odometry(rig, pose, duration, rate=25.0) -> int:
    """Detections at ``rate`` and odometry at 50 Hz of a robot standing at ``pose``.

    Returns the number of detections sent (a loaded machine sends fewer).
    """
    end = time.monotonic() + duration
    i = sent = 0
    while time.monotonic() < end:
        rig.send_odom([0.0, 0.0, 0.0])
        if i % round(50.0 / rate) == 0:
            rig.detect(pose)
            sent += 1
        i += 1
        time.sleep(0.02)
    return sent


def test_no_dead_reckoning_still_publishes_each_detection_fused():
    """dead_reckoning_timeout 0 ("bridge nothing"): every fix is older than that by the next
    odometry message, which alone publishes while odometry flows, so no pose went out."""
    r = Rig(dead_reckoning_timeout=0.0)
    try:
        t0 = time.monotonic()
        sent = _camera_and_odometry(r, [0.4, 0.3, 0.0], 1.0)
        # each goes out once, fused with the next odometry (the last may have none after it)
        assert sent >= 5 and wait_until(lambda: len(r.poses_after(t0)) >= sent - 1, 2.0), \
            (sent, len(r.poses_after(t0)))
        poses = r.poses_after(t0)
    finally:
        r.close()
    assert len(poses) <= sent, (sent, len(poses))
    assert np.allclose(poses[-1], [0.4, 0.3, 0.0], atol=1e-6)


def test_a_new_calibration_takes_effect_on_the_next_detection(rig):
    """rigid_x 0 -> 1: the next detection, mapped 1 m away, was a jump from the old fix and
    was rejected for relock_time (0.5 s) while odometry moved the old fix on."""
    assert rig.adapter.set_parameters([Parameter('relock_time', value=5.0)])[0].successful
    _camera_and_odometry(rig, [0.4, 0.3, 0.0], 0.4)
    assert wait_until(lambda: rig.poses_after(0)
                      and np.allclose(rig.poses_after(0)[-1], [0.4, 0.3, 0.0], atol=1e-6), 5.0)
    assert rig.adapter.set_parameters([Parameter('rigid_x', value=1.0)])[0].successful
    t_change = time.monotonic()
    _camera_and_odometry(rig, [0.4, 0.3, 0.0], 0.4)
    assert wait_until(lambda: rig.poses_after(t_change) and np.allclose(
        rig.poses_after(t_change)[-1], [1.4, 0.3, 0.0], atol=1e-6), 2.0), \
        rig.poses_after(t_change)[-3:]
    # a change of another parameter, or of the model not in use, keeps the fix
    assert rig.adapter.set_parameters([Parameter('max_speed', value=0.5)])[0].successful
    assert rig.adapter.set_parameters([Parameter(
        'homography', value=[2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0])])[0].successful
    assert rig.adapter._fix is not None


def test_a_detection_published_as_it_is_keeps_its_own_stamp(rig):
    """Without odometry the pose is the detection itself, of the instant it was taken: it was
    stamped with the adapter's now, later than that by the camera's latency."""
    stamp = rig.node.get_clock().now() - Duration(nanoseconds=200_000_000)   # 0.2 s ago
    rig.cam.publish(conversions.array_to_pose_stamped([0.7, 0.2, 0.1], 'camera',
                                                      stamp.to_msg()))
    assert wait_until(lambda: len(rig.poses_after(0)) == 1, 5.0)
    with rig.lock:     # float seconds near 1.8e9 resolve about 0.24 us
        assert rig.stamps[-1] == pytest.approx(stamp.nanoseconds * 1e-9, abs=1e-6)


def test_a_fix_left_unsent_when_odometry_stopped_is_not_published_seconds_later():
    """A detection deferred to the next odometry message, then no odometry for 1 s: the first
    odometry after that published the old fix, past dead_reckoning_timeout (0.5 s here)."""
    rig = Rig(dead_reckoning_timeout=0.5)
    try:
        _unsent_fix_after_silence(rig)
    finally:
        rig.close()


def _unsent_fix_after_silence(rig):
    for _ in range(10):
        rig.send_odom([0.0, 0.0, 0.0])
        time.sleep(0.02)
    rig.detect([0.4, 0.3, 0.0])         # odometry was just flowing: deferred to the next one
    assert wait_until(lambda: rig.adapter._fix is not None, 5.0)
    time.sleep(1.0)                     # the silence under test
    t = time.monotonic()
    n = len(rig.adapter._odom)
    rig.send_odom([0.0, 0.0, 0.0])
    assert wait_until(lambda: len(rig.adapter._odom) > n, 5.0)    # the adapter has it
    # its pose, if any, went out before the callback returned; give DDS 0.5 s to deliver it
    assert not wait_until(lambda: rig.poses_after(t), 0.5), rig.poses_after(t)
