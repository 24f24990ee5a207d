"""action_selector: Algorithm 1 of the paper (hierarchical action selection).

Subscribes ``pose``, ``obstacles`` and ``goal``; at ``rate`` it runs
:func:`ellipse_nav.core.navigator.algorithm_1` (the same function the controller's
navigator runs on the same inputs) and publishes

- ``nav/mode`` (String, latched): ``idle`` (no goal), ``attraction``,
  ``avoidance``, ``reached`` (axle centre within R_T of the target; kept
  until it is ``reached_hysteresis`` beyond R_T or a new goal comes) or
  ``stopped`` (pose or obstacles missing or older than their timeout);
  published on every change and once a second;
- ``nav/active_obstacle`` (Marker, latched): the closest constrained
  obstacle's ellipse of influence (``ns`` ``influence``, always ``id`` 0,
  so each one replaces the last even for a reader that keeps one message;
  ``text`` names the obstacle, e.g. ``ir 3``: the ``ns`` and ``id`` of its
  marker on ``obstacles``), DELETE when there is none.

Algorithm 1 looks at the segment from the robot to the point the
controller steers to, ``nav/target`` (PointStamped, latched, from the
``navigation_controller``): R12's sub-target while a grid path is followed,
else the goal. Until the controller has published one for the current goal
(a new goal drops the last), that point is the goal itself; ``reached`` is
always judged on the goal. With ``handover`` (R3, as in the controller) an
obstacle closer than ``handover_distance`` is a candidate too, and with
``close_target`` (R14, as in the controller, with the same
``guard_clearance``) the robot is attracted to a target near an obstacle
once the straight way to it keeps that clearance.
"""
from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.node import Node
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.core import ellipse as ell
from ellipse_nav.core import navigator
from ellipse_nav.core.control import NavGains
from ellipse_nav.nav_common import (FRESHNESS_SPECS, GAIN_NAMES, GAIN_SPECS, GOAL_SPECS,
                                    NavInputs, ReachedLatch, build_settings, run_node)
from ellipse_nav.params import LiveSettings, ParamSpec

SELECTOR_GAIN_NAMES = ('margin', 'robot_radius', 'target_radius', 'handover',
                       'handover_distance', 'close_target', 'guard_clearance', 'l1', 'xi')
"""The gains Algorithm 1 (with R3 and R14) needs, and ``l1`` and ``xi``, which it does not use
but which bound ``target_radius``, ``margin`` and ``robot_radius`` in the controller (without
them the selector took values the controller refused). They must equal the controller's
(bringup loads both from config/, and a live change must go to both)."""

SPECS = tuple(s for s in GAIN_SPECS if s.name in SELECTOR_GAIN_NAMES) + GOAL_SPECS \
    + FRESHNESS_SPECS + (
    ParamSpec('rate', 20.0, 'selection rate', 'Hz', 1.0, 200.0, read_only=True),
    ParamSpec('heartbeat_period', 1.0, 'nav/mode is re-published at least this often', 's',
              0.05, 60.0),
)


ACTIVE_MARKER_ID = 0
"""``id`` of every ``nav/active_obstacle`` marker (the obstacle itself is in ``text``)."""


class ActionSelectorNode(Node):
    """Algorithm 1 on the latest pose, obstacles and goal."""

    def __init__(self, **kwargs) -> None:
        super().__init__('action_selector', **kwargs)
        self._live = LiveSettings(self, SPECS, self._build, self._on_settings)
        self._last_goal_params = self._live.current[0].goal
        self._inputs = NavInputs()
        self._reached = ReachedLatch()
        self._mode = ''
        self._mode_time = -np.inf
        self._active_key: tuple[str, int] | None = None
        self._active_ellipse = None
        self._steered_to: np.ndarray | None = None     # nav/target, for the current goal
        self._pub_mode = self.create_publisher(String, 'nav/mode', qos.LATCHED)
        self._pub_active = self.create_publisher(Marker, 'nav/active_obstacle', qos.LATCHED)
        self.create_subscription(PoseStamped, 'pose', self._on_pose, qos.SENSOR)
        # raw: read from the bytes (conversions.raw_marker_array_to_ellipses), 4-5 times
        # faster than rclpy's deserializer, which would hold up the next pose
        self.create_subscription(MarkerArray, 'obstacles', self._on_obstacles, qos.LATCHED,
                                 raw=True)
        self.create_subscription(PoseStamped, 'goal', self._on_goal, qos.COMMAND)
        self.create_subscription(PointStamped, 'nav/target', self._on_target, qos.LATCHED)
        self.create_timer(1.0 / self.get_parameter('rate').value, self._step)

    @staticmethod
    def _build(values: dict):
        # gains the selector does not use must not make its own values invalid; those it
        # uses are checked as the controller checks them, so the two refuse the same values
        full = dict(values)
        fitted = NavGains.fitted(**{name: float(values[name])
                                    for name in ('margin', 'robot_radius', 'target_radius')})
        for name in GAIN_NAMES:
            if name not in SELECTOR_GAIN_NAMES:
                full[name] = getattr(fitted, name)
        return (build_settings(full), float(values['heartbeat_period']))

    def _on_settings(self, new) -> None:
        if self._last_goal_params != new[0].goal:
            self._inputs.goal_msg = None  # a new goal parameter is the latest command
            self._steered_to = None       # the controller's target was for the old goal
        self._last_goal_params = new[0].goal

    def _on_pose(self, msg: PoseStamped) -> None:
        error = self._inputs.set_pose(msg, time.monotonic(), self._live.current[0].frame_id)
        if error is not None:
            self.get_logger().error(f'pose ignored: {error}', throttle_duration_sec=2.0)

    def _on_obstacles(self, raw: bytes) -> None:
        error = self._inputs.set_raw_obstacles(raw, time.monotonic(),
                                               self._live.current[0].frame_id)
        if error is not None:
            self.get_logger().error(f'obstacles message ignored: {error}',
                                    throttle_duration_sec=2.0)

    def _on_goal(self, msg: PoseStamped) -> None:
        if self._inputs.set_goal(msg, self._live.current[0].frame_id, self.get_logger()):
            self._steered_to = None

    def _on_target(self, msg: PointStamped) -> None:
        frame_id = self._live.current[0].frame_id
        if msg.header.frame_id not in ('', frame_id):
            self.get_logger().error(f'nav/target in frame "{msg.header.frame_id}" ignored: '
                                    f'expected "{frame_id}"', throttle_duration_sec=5.0)
            return
        try:
            self._steered_to = conversions.point_stamped_to_array(msg)
        except ValueError as exc:
            self.get_logger().warn(f'nav/target ignored: {exc}', throttle_duration_sec=5.0)

    def decide(self, now: float) -> tuple[str, int]:
        """Return ``(mode, active index)`` for the current inputs (-1: none)."""
        settings = self._live.current[0]
        inputs = self._inputs
        if inputs.goal(settings) is None:
            return 'idle', -1
        if inputs.stale_reason(settings, now) is not None:
            return 'stopped', -1
        target = np.asarray(inputs.goal(settings) if self._steered_to is None
                            else self._steered_to, dtype=float)
        robot = inputs.pose[:2]
        if self._reached.update(robot, inputs.goal(settings), settings):
            return 'reached', -1
        obstacles = inputs.obstacles
        sel = navigator.algorithm_1(robot[None], target[None], obstacles[None],
                                    np.ones((1, len(obstacles)), dtype=bool), settings.gains,
                                    attracted=np.array([self._mode == 'attraction']))
        active = int(sel.active[0])
        return ('avoidance' if active >= 0 else 'attraction'), active

    def _step(self) -> None:
        now = time.monotonic()
        settings, heartbeat = self._live.current
        mode, active = self.decide(now)
        if mode != self._mode or now - self._mode_time >= heartbeat:
            if mode != self._mode:
                reason = self._inputs.stale_reason(settings, now) if mode == 'stopped' else ''
                self.get_logger().info(f'mode {self._mode or "-"} -> {mode}'
                                       + (f' ({reason})' if reason else ''))
            self._pub_mode.publish(conversions.make_string(mode))
            self._mode, self._mode_time = mode, now
        self._publish_active(active, settings)

    def _publish_active(self, active: int, settings) -> None:
        stamp = self.get_clock().now().to_msg()
        if active < 0:
            if self._active_key is not None:
                self._pub_active.publish(conversions.delete_marker(
                    'influence', ACTIVE_MARKER_ID, settings.frame_id, stamp))
                self._active_key = None
            return
        key = self._inputs.obstacle_keys[active]
        influence = ell.inflate(self._inputs.obstacles[active], settings.gains.influence_growth)
        if key == self._active_key and np.allclose(influence, self._active_ellipse, atol=1e-3):
            return
        marker = conversions.ellipse_to_marker(influence, ACTIVE_MARKER_ID, 'influence',
                                               settings.frame_id, stamp)
        marker.text = f'{key[0]} {key[1]}'
        self._pub_active.publish(marker)
        self._active_key, self._active_ellipse = key, influence


def main(args=None):
    """Run the action selector until Ctrl-C / SIGTERM."""
    run_node(ActionSelectorNode, args)


if __name__ == '__main__':
    main()
