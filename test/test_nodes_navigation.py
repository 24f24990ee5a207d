"""ellipse_estimator, action_selector and navigation_controller on real topics.

Each node runs in this process with a private context; a test node feeds it
messages and reads what it publishes. Expected values come from the world
geometry (an obstacle's true ellipse, the distance to the goal), not from
running the code under test.
"""
from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest
import rclpy
import yaml
from geometry_msgs.msg import PointStamped, PoseStamped, Twist
from rclpy.executors import SingleThreadedExecutor
from rclpy.time import Time
from sensor_msgs.msg import Range
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.core import ir as core_ir
from ellipse_nav.resources import config_path
from ellipse_nav.core import ellipse as ell
from ellipse_nav.ellipse_estimator import (CAMERA_ID_BASE, MAP_ID_BASE, WALL_ID_BASE,
                                           EllipseEstimatorNode)
from helpers_ros import LogRecorder, Spinner, ros_env, wait_until

DOMAIN = 47


class Rig:
    """One node under test plus a probe node, one private context, one spin thread."""

    def __init__(self, factory, params: dict | None = None) -> None:
        os.environ.update({k: v for k, v in ros_env(DOMAIN).items() if k.startswith('ROS_')})
        self.ctx = rclpy.Context()
        args = ['--ros-args'] + [a for k, v in (params or {}).items()
                                 for a in ('-p', f'{k}:={v}')]
        rclpy.init(context=self.ctx, domain_id=DOMAIN, args=args)
        self.dut = factory(context=self.ctx)
        self.node = rclpy.create_node('nav_probe', context=self.ctx)
        self.lock = threading.Lock()
        self.got: dict[str, list] = {}
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.dut)
        self.executor.add_node(self.node)
        self.spinner = Spinner(self.executor, self.ctx)

    def listen(self, msg_type, topic, profile):
        self.got[topic] = []
        self.node.create_subscription(
            msg_type, topic, lambda m, t=topic: self._store(t, m), profile)

    def _store(self, topic, msg):
        with self.lock:
            self.got[topic].append((time.monotonic(), msg))

    def last(self, topic):
        with self.lock:
            return self.got[topic][-1][1] if self.got[topic] else None

    def since(self, topic, t):
        with self.lock:
            return [m for tt, m in self.got[topic] if tt > t]

    def stamp(self):
        return self.node.get_clock().now().to_msg()

    def close(self):
        self.spinner.stop()               # no callback runs while the nodes go
        self.dut.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.spinner.raise_error()


# ------------------------------------------------------------------ estimator

def _ir_publishers(rig):
    """``pose`` and ``ir/<name>`` publishers of the probe, matched by the estimator."""
    pose_pub = rig.node.create_publisher(PoseStamped, 'pose', qos.SENSOR)
    ir_pubs = [rig.node.create_publisher(Range, f'ir/{n}', qos.SENSOR)
               for n in core_ir.SENSOR_NAMES]
    assert wait_until(lambda: all(p.get_subscription_count() > 0 for p in ir_pubs)
                      and pose_pub.get_subscription_count() > 0, 10.0)
    return pose_pub, ir_pubs


def _publish_scan(rig, pubs, pose, obstacles):
    """Publish ``pose`` and the IR ranges it reads of ``obstacles`` (1, N, 5); return them."""
    pose_pub, ir_pubs = pubs
    scan = core_ir.scan(pose[None], obstacles, n_rays=1)
    stamp = rig.stamp()
    pose_pub.publish(conversions.array_to_pose_stamped(pose, 'world', stamp))
    for k, pub in enumerate(ir_pubs):
        pub.publish(conversions.make_range(
            float(scan.ranges[0, k]), f'ir_{core_ir.SENSOR_NAMES[k]}', stamp,
            min_range=0.005, max_range=0.12, field_of_view=0.35))
    return scan.ranges[0], stamp

def test_estimator_fits_an_ir_obstacle_and_merges_camera_and_map(tmp_path):
    world = tmp_path / 'map.yaml'
    world.write_text('name: m\narena: [0.0, 3.0, 0.0, 3.0]\n'
                     'robot: {x: 0.2, y: 0.2, theta: 0.0, radius: 0.065}\n'
                     'target: {x: 2.8, y: 2.8, radius: 0.05}\n'
                     'obstacles:\n  - {x: 2.5, y: 0.5, A: 0.2, B: 0.1, omega: 0.3}\n')
    rig = Rig(EllipseEstimatorNode, {'map_file': str(world)})
    try:
        rig.listen(MarkerArray, 'obstacles', qos.LATCHED)
        cam_pub = rig.node.create_publisher(MarkerArray, 'obstacles/camera', qos.LATCHED)
        pubs = _ir_publishers(rig)
        truth = np.array([1.5, 1.5, 0.15, 0.08, 0.4])      # seen by IR only
        camera = np.array([[0.5, 2.5, 0.1, 0.1, 0.0]])
        # the robot drives past the obstacle, its right side facing it
        for i in range(60):
            x = 1.2 + 0.6 * i / 60
            pose = np.array([x, 1.5 + 0.08 + 0.065 + 0.05, 0.0])
            _, stamp = _publish_scan(rig, pubs, pose, truth[None, None])
            if i % 10 == 0:
                cam_pub.publish(conversions.ellipses_to_marker_array(
                    camera, [0], 'camera', 'world', stamp))
            time.sleep(0.05)

        def ir_track():
            msg = rig.last('obstacles')
            if msg is None:
                return None
            ellipses, keys = conversions.marker_array_to_ellipses(msg)
            rows = [e for e, k in zip(ellipses, keys) if k[0] == 'ir']
            return (ellipses, keys, rows[0]) if rows else None

        assert wait_until(lambda: ir_track() is not None, 5.0)
        ellipses, keys, fitted = ir_track()
        # the fit sits on the true obstacle (one side seen: centre within a few cm)
        assert np.hypot(*(fitted[:2] - truth[:2])) < 0.05, fitted
        assert ('map', MAP_ID_BASE) in keys and ('camera', CAMERA_ID_BASE) in keys
        by_key = dict(zip(keys, ellipses))
        assert by_key[('map', MAP_ID_BASE)] == pytest.approx([2.5, 0.5, 0.2, 0.1, 0.3])
        assert by_key[('camera', CAMERA_ID_BASE)][:4] == pytest.approx(camera[0, :4])
        assert len({k[1] for k in keys}) == len(keys)     # ids unique across sources
        assert not any(k[0] == 'walls' for k in keys)      # walls only when asked
    finally:
        rig.close()


def test_estimator_forgets_an_ir_obstacle_once_the_sensors_see_through_its_place():
    # track_timeout is 30 s: only the free rays can clear the track within the test
    rig = Rig(EllipseEstimatorNode)
    try:
        rig.listen(MarkerArray, 'obstacles', qos.LATCHED)
        pubs = _ir_publishers(rig)
        truth = np.array([[[1.5, 1.5, 0.15, 0.08, 0.4]]])
        nothing = np.array([[[9.0, 9.0, 0.1, 0.1, 0.0]]])

        def ir_tracks():
            msg = rig.last('obstacles')
            keys = conversions.marker_array_to_ellipses(msg)[1] if msg is not None else []
            return [k for k in keys if k[0] == 'ir']

        def drive_past(obstacles):
            for i in range(60):
                x = 1.2 + 0.6 * i / 60
                _publish_scan(rig, pubs, np.array([x, 1.5 + 0.08 + 0.065 + 0.05, 0.0]),
                              obstacles)
                time.sleep(0.05)
        drive_past(truth)
        assert wait_until(lambda: len(ir_tracks()) == 1, 5.0)
        drive_past(nothing)                                 # the obstacle was taken away
        assert wait_until(lambda: ir_tracks() == [], 5.0), ir_tracks()
    finally:
        rig.close()


def test_estimator_tracker_takes_any_min_points_its_range_allows():
    """track_min_points 200 (in its range) made the tracker refuse its own fit_points (120):
    the node died at start with a reason naming no parameter of it."""
    from ellipse_nav.core.tracking import ObstacleTracker
    from ellipse_nav.ellipse_estimator import SPECS, tracker_options
    values = {s.name: s.default for s in SPECS}
    values.update(track_min_points=200, track_memory=500)
    EllipseEstimatorNode._build(values)
    tracker = ObstacleTracker(**tracker_options(values))
    assert tracker.min_points == 200 and tracker.fit_points == 200
    assert ObstacleTracker(**tracker_options({**values, 'track_min_points': 5})).fit_points == 120
    with pytest.raises(ValueError, match=r'track_memory \(150\) must be >= track_min_points'):
        EllipseEstimatorNode._build({**values, 'track_memory': 150})


def test_estimator_publishes_the_arena_sides_as_walls_when_asked():
    arena = (0.5, 2.5, -1.0, 0.0)
    rig = Rig(EllipseEstimatorNode, {'walls': 'true', 'arena': '[0.5, 2.5, -1.0, 0.0]'})
    try:
        rig.listen(MarkerArray, 'obstacles', qos.LATCHED)
        assert wait_until(lambda: rig.last('obstacles') is not None, 10.0)
        ellipses, keys = conversions.marker_array_to_ellipses(rig.last('obstacles'))
        walls = np.array([e for e, k in zip(ellipses, keys) if k[0] == 'walls'])
        assert sorted(k[1] for k in keys if k[0] == 'walls') == \
            [WALL_ID_BASE + i for i in range(4)]
        x0, x1, y0, y1 = arena
        mids = np.array([[1.5, y0], [1.5, y1], [x0, -0.5], [x1, -0.5]])   # middles of sides
        corners = np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]])
        inside = np.array([[1.5, -0.5], [0.6, -0.9], [2.4, -0.1]])   # 0.1 m or more from a side
        d_mid = ell.distance_only(walls[None], mids[:, None])            # (4 points, 4 walls)
        assert np.min(d_mid, axis=1) == pytest.approx(0.0, abs=1e-6)     # each side touched
        assert np.all(ell.distance_only(walls[None], corners[:, None]) > 0.0)
        assert np.all(ell.distance_only(walls[None], inside[:, None]) > 0.09)
    finally:
        rig.close()


def test_estimator_passes_camera_ids_at_the_ends_of_int32():
    # Marker.id is an int32: a camera's own id near its top must not overflow the offset
    rig = Rig(EllipseEstimatorNode)
    try:
        rig.listen(MarkerArray, 'obstacles', qos.LATCHED)
        cam_pub = rig.node.create_publisher(MarkerArray, 'obstacles/camera', qos.LATCHED)
        ids = [2 ** 31 - 1, -2 ** 31, 7]
        camera = np.array([[0.5, 2.5, 0.1, 0.1, 0.0], [1.5, 2.5, 0.2, 0.1, 0.5],
                           [2.5, 2.5, 0.1, 0.05, 1.0]])
        cam_pub.publish(conversions.ellipses_to_marker_array(camera, ids, 'camera', 'world',
                                                             rig.stamp()))

        def from_camera():
            msg = rig.last('obstacles')
            keys = conversions.marker_array_to_ellipses(msg)[1] if msg is not None else []
            return [k[1] for k in keys if k[0] == 'camera']
        assert wait_until(lambda: len(from_camera()) == 3, 10.0), from_camera()
        # 2^31 - 1 + base wraps round by 2^32; the other two fit as they are
        expected = [CAMERA_ID_BASE - 1 - 2 ** 31, CAMERA_ID_BASE - 2 ** 31, CAMERA_ID_BASE + 7]
        assert sorted(from_camera()) == sorted(expected)
        t = time.monotonic()
        assert wait_until(lambda: len(rig.since('obstacles', t)) >= 2, 5.0)   # still running
    finally:
        rig.close()


@pytest.mark.parametrize('walls', [True, False])
def test_estimator_explains_ir_hits_on_a_known_wall_instead_of_tracking_them(walls):
    # the robot drives along the bottom side, its right sensors seeing the wall; with the
    # walls known the hits are explained, without them the tracker fits the wall
    from ellipse_nav.core.navigator import arena_walls
    wall = arena_walls([0.0, 3.0, 0.0, 3.0])[None]
    rig = Rig(EllipseEstimatorNode, {'walls': str(walls).lower(), 'arena': '[0.0, 3.0, 0.0, 3.0]'})
    try:
        rig.listen(MarkerArray, 'obstacles', qos.LATCHED)
        pubs = _ir_publishers(rig)
        hits = 0
        for i in range(60):
            ranges, _ = _publish_scan(rig, pubs, np.array([1.0 + 0.6 * i / 60, 0.105, 0.0]), wall)
            hits += int(np.sum(ranges < 0.12))
            time.sleep(0.05)
        assert hits >= 60                                   # the sensors did see the wall

        def ir_tracks():
            msg = rig.last('obstacles')
            keys = conversions.marker_array_to_ellipses(msg)[1] if msg is not None else []
            return [k for k in keys if k[0] == 'ir']
        if walls:
            # half a second of estimator output after the last hit: time for a fit
            t_end = time.monotonic()
            assert wait_until(lambda: len(rig.since('obstacles', t_end)) >= 10, 5.0)
            assert ir_tracks() == []
        else:
            assert wait_until(lambda: len(ir_tracks()) > 0, 5.0)
    finally:
        rig.close()


@pytest.mark.parametrize('arena', ['[1.0, 0.0, 0.0, 1.0]', '[0.0, 1.0, 0.0]'])
def test_estimator_refuses_an_arena_that_is_not_a_box(arena):
    os.environ.update({k: v for k, v in ros_env(DOMAIN).items() if k.startswith('ROS_')})
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN,
               args=['--ros-args', '-p', 'walls:=true', '-p', f'arena:={arena}'])
    try:
        with pytest.raises(ValueError, match='arena must be four finite values'):
            EllipseEstimatorNode(context=ctx)
    finally:
        rclpy.try_shutdown(context=ctx)


# ------------------------------------------------------------------ selector and controller

def _feeder(rig, pose, obstacles, period=0.02, frame=('world',)):
    """Publish ``pose[0]`` and ``obstacles[0]`` (mutable holders) until ``stop`` is set.

    ``frame[0]`` is the pose's frame_id (a list to change it on the way).
    """
    pose_pub = rig.node.create_publisher(PoseStamped, 'pose', qos.SENSOR)
    obs_pub = rig.node.create_publisher(MarkerArray, 'obstacles', qos.LATCHED)
    stop = threading.Event()
    paused = threading.Event()

    def run():
        while not stop.is_set():
            stamp = rig.stamp()
            if not paused.is_set():
                pose_pub.publish(conversions.array_to_pose_stamped(pose[0], frame[0], stamp))
            obs_pub.publish(conversions.ellipses_to_marker_array(
                obstacles[0], list(range(len(obstacles[0]))), 'map', 'world', stamp))
            time.sleep(period)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return stop, paused, thread


def _decisions(rig) -> list:
    """From now on, each selector step's ``(pose or None, mode)``, as it decided them."""
    steps = []
    decide = rig.dut.decide

    def recorded(now):
        result = decide(now)
        pose = rig.dut._inputs.pose
        steps.append((None if pose is None else pose.copy(), result[0]))
        return result
    rig.dut.decide = recorded            # _step looks it up on the instance each time
    return steps


def _modes_at(steps, x):
    """The modes of the steps decided with the robot at ``x`` [m]."""
    return [mode for pose, mode in list(steps) if pose is not None and abs(pose[0] - x) < 1e-9]


def _modes_after(steps, n):
    """The modes of the steps after the first ``n``."""
    return [mode for _, mode in list(steps)[n:]]


def _close(rig, stop, thread):
    """Stop a :func:`_feeder`, then the rig."""
    stop.set()
    thread.join(2.0)
    rig.close()


def _mode(rig):
    msg = rig.last('nav/mode')
    return msg.data if msg is not None else None


def test_selector_modes_and_active_obstacle():
    from ellipse_nav.action_selector import ActionSelectorNode
    rig = Rig(ActionSelectorNode, {'use_goal_parameters': False})
    pose = [np.array([0.3, 0.3, 0.0])]
    obstacles = [np.zeros((0, 5))]
    stop, _, thread = _feeder(rig, pose, obstacles)
    try:
        rig.listen(String, 'nav/mode', qos.LATCHED)
        rig.listen(Marker, 'nav/active_obstacle', qos.LATCHED)
        assert wait_until(lambda: _mode(rig) == 'idle', 10.0)          # no goal yet
        goal_pub = rig.node.create_publisher(PoseStamped, 'goal', qos.COMMAND)
        assert wait_until(lambda: goal_pub.get_subscription_count() > 0, 10.0)
        goal_pub.publish(conversions.array_to_pose_stamped([2.3, 0.3, 0.0], 'world', rig.stamp()))
        assert wait_until(lambda: _mode(rig) == 'attraction', 5.0)
        # an obstacle across the line robot -> goal (map 1; map 0 is out of the way):
        # avoidance, its ellipse of influence active
        obstacles[0] = np.array([[0.3, 2.0, 0.1, 0.05, 0.0], [1.3, 0.35, 0.2, 0.05, 1.5]])
        assert wait_until(lambda: _mode(rig) == 'avoidance', 5.0)
        assert wait_until(lambda: rig.last('nav/active_obstacle') is not None
                          and rig.last('nav/active_obstacle').action == Marker.ADD, 5.0)
        marker = rig.last('nav/active_obstacle')
        # always id 0 (each replaces the last), the obstacle named in text
        assert (marker.ns, marker.id, marker.text) == ('influence', 0, 'map 1')
        active = conversions.marker_to_ellipse(marker)
        config = yaml.safe_load(open(config_path('action_selector.yaml')))
        params = config['action_selector']['ros__parameters']
        growth = params['robot_radius'] + params['margin']   # R_R + Margin, shipped config
        assert active == pytest.approx([1.3, 0.35, 0.2 + growth, 0.05 + growth, 1.5], abs=1e-6)
        # obstacle gone: attraction again, active obstacle deleted
        obstacles[0] = np.zeros((0, 5))
        assert wait_until(lambda: _mode(rig) == 'attraction', 5.0)
        assert wait_until(lambda: rig.last('nav/active_obstacle').action == Marker.DELETE, 5.0)
        # within R_T = 0.05 of the goal: reached; 0.06 away (inside the 0.02 hysteresis): still
        pose[0] = np.array([2.3 - 0.04, 0.3, 0.0])
        assert wait_until(lambda: _mode(rig) == 'reached', 5.0)
        steps = _decisions(rig)
        pose[0] = np.array([2.3 - 0.06, 0.3, 0.0])
        assert wait_until(lambda: len(_modes_at(steps, 2.3 - 0.06)) >= 5, 5.0)
        assert set(_modes_at(steps, 2.3 - 0.06)) == {'reached'}
        assert _mode(rig) == 'reached'
        pose[0] = np.array([2.3 - 0.08, 0.3, 0.0])
        assert wait_until(lambda: _mode(rig) == 'attraction', 5.0)
    finally:
        _close(rig, stop, thread)


def test_selector_steers_to_nav_target_until_a_new_goal_and_judges_reached_on_the_goal():
    from ellipse_nav.action_selector import ActionSelectorNode
    rig = Rig(ActionSelectorNode, {'use_goal_parameters': False})
    pose = [np.array([0.3, 0.3, 0.0])]
    obstacles = [np.array([[1.3, 0.35, 0.2, 0.05, 1.5]])]   # across the line to the goal
    stop, _, thread = _feeder(rig, pose, obstacles)
    try:
        rig.listen(String, 'nav/mode', qos.LATCHED)
        goal_pub = rig.node.create_publisher(PoseStamped, 'goal', qos.COMMAND)
        target_pub = rig.node.create_publisher(PointStamped, 'nav/target', qos.LATCHED)
        assert wait_until(lambda: goal_pub.get_subscription_count() > 0
                          and target_pub.get_subscription_count() > 0, 10.0)
        goal = conversions.array_to_pose_stamped([2.3, 0.3, 0.0], 'world', rig.stamp())
        goal_pub.publish(goal)
        assert wait_until(lambda: _mode(rig) == 'avoidance', 5.0)
        # the controller steers to a point up and clear of the obstacle: attraction
        target_pub.publish(conversions.array_to_point_stamped([0.3, 1.5], 'world', rig.stamp()))
        assert wait_until(lambda: _mode(rig) == 'attraction', 5.0)
        # the same goal again: the controller's point was for the last goal, so the goal rules
        goal_pub.publish(goal)
        assert wait_until(lambda: _mode(rig) == 'avoidance', 5.0)
        # a point in another frame, or not finite, is not taken: one at a time (the topic
        # keeps the last only), each seen by the selector, then a few of its steps
        log = LogRecorder()
        rig.dut.get_logger = lambda: log
        steps = _decisions(rig)
        for point, frame, level, words in (([0.3, 1.5], 'odom', 'error', ('"odom"',)),
                                           ([np.nan, 1.5], 'world', 'warn', ('non-finite',))):
            target_pub.publish(conversions.array_to_point_stamped(point, frame, rig.stamp()))
            assert wait_until(lambda: log.logged(level, 'nav/target', *words), 5.0), log.records
            n = len(steps)
            assert wait_until(lambda: len(steps) >= n + 3, 5.0)
            assert set(_modes_after(steps, n)) == {'avoidance'}, frame
        # reached is the goal's: steering elsewhere does not hide it
        target_pub.publish(conversions.array_to_point_stamped([0.3, 1.5], 'world', rig.stamp()))
        assert wait_until(lambda: _mode(rig) == 'attraction', 5.0)
        pose[0] = np.array([2.3 - 0.02, 0.3, 0.0])
        assert wait_until(lambda: _mode(rig) == 'reached', 5.0)
    finally:
        _close(rig, stop, thread)


def test_selector_applies_r3_like_the_controller():
    # a flat obstacle 0.1 m from the robot, off the robot -> goal line and its ellipse of
    # influence: only R3's hand-over (on by default, as in the controller) makes it active
    from rclpy.parameter import Parameter
    from ellipse_nav.action_selector import ActionSelectorNode
    rig = Rig(ActionSelectorNode, {'goal_x': 1.93, 'goal_y': 2.6})
    pose = [np.array([1.6276, 1.0972, 0.0])]
    obstacles = [np.array([[1.0, 1.0, 0.6, 0.02, 0.0]])]
    stop, _, thread = _feeder(rig, pose, obstacles)
    try:
        rig.listen(String, 'nav/mode', qos.LATCHED)
        assert wait_until(lambda: _mode(rig) == 'avoidance', 10.0)
        assert rig.dut.set_parameters([Parameter('handover', value=False)])[0].successful
        assert wait_until(lambda: _mode(rig) == 'attraction', 5.0)
    finally:
        _close(rig, stop, thread)


def _point(msg):
    return np.array([msg.point.x, msg.point.y])


def test_controller_publishes_the_goal_then_r12s_sub_target_on_nav_target():
    from ellipse_nav.navigation_controller import NavigationControllerNode
    rig = Rig(NavigationControllerNode, {'goal_x': 2.0, 'goal_y': 0.3, 'replan_after': 0.5})
    pose = [np.array([0.3, 0.3, 0.0])]                      # held still: no progress
    obstacles = [np.array([[0.75, 0.3, 0.15, 0.15, 0.0]])]  # a disc on the way
    rig.listen(PointStamped, 'nav/target', qos.LATCHED)
    rig.listen(Marker, 'nav/plan', qos.LATCHED)
    rig.listen(Twist, 'cmd_vel', qos.COMMAND)
    stop, _, thread = _feeder(rig, pose, obstacles)
    try:
        assert wait_until(lambda: rig.last('nav/target') is not None, 10.0)
        first = rig.got['nav/target'][0][1]
        assert first.header.frame_id == 'world'
        assert _point(first) == pytest.approx([2.0, 0.3])
        assert wait_until(lambda: rig.last('nav/plan') is not None
                          and rig.last('nav/plan').action == Marker.ADD, 10.0)
        assert wait_until(lambda: np.hypot(*(_point(rig.last('nav/target')) - [2.0, 0.3]))
                          > 0.5, 5.0)
        sub = _point(rig.last('nav/target'))
        path = np.array([[p.x, p.y] for p in rig.last('nav/plan').points])
        assert np.hypot(*(path - sub).T).min() < 0.05          # a point on the plan
        assert np.hypot(*(sub - pose[0][:2])) == pytest.approx(0.4, abs=0.05)  # lookahead
        # standing still, the point stays put: nav/target is not re-sent every step
        n, t = len(rig.got['nav/target']), time.monotonic()
        assert wait_until(lambda: len(rig.since('cmd_vel', t)) >= 15, 5.0)   # 15 steps
        assert len(rig.got['nav/target']) <= n + 1
    finally:
        _close(rig, stop, thread)


def test_controller_stops_on_stale_pose_and_resumes():
    from ellipse_nav.navigation_controller import NavigationControllerNode
    rig = Rig(NavigationControllerNode, {'goal_x': 2.0, 'goal_y': 0.3})
    pose = [np.array([0.3, 0.3, 0.0])]
    obstacles = [np.zeros((0, 5))]
    rig.listen(Twist, 'cmd_vel', qos.COMMAND)
    rig.listen(String, 'nav/mode', qos.LATCHED)
    stop, paused, thread = _feeder(rig, pose, obstacles)
    try:
        assert wait_until(lambda: rig.last('cmd_vel') is not None
                          and rig.last('cmd_vel').linear.x > 0.1, 10.0)
        assert rig.last('cmd_vel').linear.x == pytest.approx(0.2)   # v_nominal cap, heading at goal
        t_pause = time.monotonic()
        paused.set()                                     # the pose stops; obstacles go on
        assert wait_until(lambda: _mode(rig) == 'stopped', 2.0)
        t_stopped = time.monotonic()
        # pose_timeout (0.3 s) and a step, with room for a loaded machine: not a 2 s timeout
        assert t_stopped - t_pause < 0.3 + 0.7
        assert wait_until(lambda: len(rig.since('cmd_vel', t_stopped + 0.05)) >= 3, 2.0)
        late = rig.since('cmd_vel', t_stopped + 0.05)
        assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in late)
        paused.clear()                                   # fresh pose: resumes by itself
        assert wait_until(lambda: _mode(rig) == 'attraction', 2.0)
        assert wait_until(lambda: rig.last('cmd_vel').linear.x > 0.1, 2.0)
        # commands come on the controller's timer, not only on pose arrival: no pose comes
        # now, and they go on (until the pose is stale). Their rate and gaps are
        # benchmark_graph's to measure, not a test's to bound
        paused.set()
        t0 = time.monotonic()
        assert wait_until(lambda: len(rig.since('cmd_vel', t0)) >= 5, 2.0)
        assert any(m.linear.x > 0.1 for m in rig.since('cmd_vel', t0))   # moving, not stopped
    finally:
        _close(rig, stop, thread)


def test_controller_refuses_a_pose_in_another_frame_and_stays_stopped():
    from ellipse_nav.navigation_controller import NavigationControllerNode
    rig = Rig(NavigationControllerNode, {'goal_x': 2.0, 'goal_y': 0.3})
    pose, frame = [np.array([0.3, 0.3, 0.0])], ['odom']
    rig.listen(Twist, 'cmd_vel', qos.COMMAND)
    rig.listen(String, 'nav/mode', qos.LATCHED)
    stop, _, thread = _feeder(rig, pose, [np.zeros((0, 5))], frame=frame)
    try:
        assert wait_until(lambda: len(rig.got['cmd_vel']) >= 20, 10.0)   # a second of steps
        assert _mode(rig) == 'stopped'
        assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for _, m in rig.got['cmd_vel'])
        frame[0] = 'world'                                # the right source: it drives
        assert wait_until(lambda: rig.last('cmd_vel').linear.x > 0.1, 5.0)
        assert _mode(rig) == 'attraction'
    finally:
        _close(rig, stop, thread)


def test_controller_range_guard_stops_at_what_only_the_ir_sensors_see():
    # R11: no obstacle on `obstacles`, but the two front sensors see something 2 cm away
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from ellipse_nav.navigation_controller import NavigationControllerNode
    rig = Rig(NavigationControllerNode, {'goal_x': 2.0, 'goal_y': 0.3})
    pose = [np.array([0.3, 0.3, 0.0])]
    rig.listen(Twist, 'cmd_vel', qos.COMMAND)
    stop, _, thread = _feeder(rig, pose, [np.zeros((0, 5))])
    front = [rig.node.create_publisher(Range, f'ir/{name}', qos.SENSOR)
             for name in ('front_left', 'front_right')]
    seeing = threading.Event()
    def feed_ir():
        while not stop.is_set():
            if seeing.is_set():
                for pub, name in zip(front, ('front_left', 'front_right')):
                    pub.publish(conversions.make_range(0.02, f'ir_{name}', rig.stamp(),
                                                       min_range=0.01, max_range=0.25,
                                                       field_of_view=0.35))
            time.sleep(0.02)
    ir_thread = threading.Thread(target=feed_ir, daemon=True)
    ir_thread.start()
    try:
        assert wait_until(lambda: all(p.get_subscription_count() > 0 for p in front), 10.0)
        assert wait_until(lambda: rig.last('cmd_vel') is not None
                          and rig.last('cmd_vel').linear.x > 0.1, 10.0)
        seeing.set()
        assert wait_until(lambda: rig.last('cmd_vel').linear.x == 0.0, 2.0)
        seeing.clear()                                   # stale after range_timeout (0.3 s)
        assert wait_until(lambda: rig.last('cmd_vel').linear.x > 0.1, 2.0)
        # switched off live: the same readings no longer hold the robot
        client = rig.node.create_client(SetParameters, 'navigation_controller/set_parameters')
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(SetParameters.Request(parameters=[
            Parameter('range_guard', Parameter.Type.BOOL, False).to_parameter_msg()]))
        assert wait_until(future.done, 5.0) and future.result().results[0].successful
        seeing.set()
        t0 = time.monotonic()
        assert wait_until(lambda: len(rig.since('cmd_vel', t0 + 0.1)) >= 10, 5.0)
        assert all(m.linear.x > 0.1 for m in rig.since('cmd_vel', t0 + 0.1))
    finally:
        stop.set()
        thread.join(2.0)
        ir_thread.join(2.0)
        rig.close()


def test_an_ir_sensor_name_that_makes_no_topic_is_a_clear_error():
    from ellipse_nav.nav_common import RangeInputs
    os.environ.update({k: v for k, v in ros_env(DOMAIN).items() if k.startswith('ROS_')})
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node('ir_names_probe', context=ctx)
    try:
        with pytest.raises(ValueError, match='front left'):
            RangeInputs(['front left'], [0.0]).subscribe(node, qos.SENSOR)
        with pytest.raises(ValueError, match='2 sensors'):
            RangeInputs(['a', 'b'], [0.0])
        with pytest.raises(ValueError, match='finite'):
            RangeInputs(['a'], [float('nan')])     # would make every control step fail
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_ir_free_space_comes_only_from_current_informative_readings():
    from ellipse_nav.nav_common import RangeInputs
    inputs = RangeInputs(['a', 'b', 'c', 'd', 'e'], [0.0] * 5)

    def reading(r):
        return conversions.make_range(r, 'ir', Time().to_msg(), min_range=0.005,
                                      max_range=0.12, field_of_view=0.35)
    inputs.set(0, reading(0.05), now=10.0)             # a hit at 5 cm
    inputs.set(1, reading(float('inf')), now=10.0)     # nothing seen: free up to the cap
    nan = reading(1.0)
    nan.range = float('nan')                           # another driver's "no information"
    inputs.set(2, nan, now=10.0)
    inputs.set(3, reading(0.05), now=9.0)              # stale at 10 s with a 0.3 s timeout
    free = inputs.free(10.0, 0.3, 0.12)                # sensor 'e' never reported
    assert free[:2].tolist() == [0.05, 0.12]
    assert np.isnan(free[2:]).all()
