"""What ``action_selector`` and ``navigation_controller`` share.

Both nodes run the same core code on the same inputs (the controller calls
:func:`ellipse_nav.core.navigator.navigation_step`, which runs Algorithm 1
through :func:`ellipse_nav.core.navigator.algorithm_1`; the selector calls
``algorithm_1`` itself), so their modes agree. This module holds the parameter
specs they share (so both declare the same names, ranges and defaults),
:class:`NavInputs`, the latest pose / obstacles / goal with their freshness,
and the body IR sensors (:data:`IR_SPECS`, :class:`RangeInputs`) that the
controller's R11 and the ellipse_estimator both read.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.exceptions import NameValidationException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Range

from ellipse_nav import conversions
from ellipse_nav.core import ir as core_ir
from ellipse_nav.core.control import NavGains
from ellipse_nav.params import ParamSpec

_G = NavGains()

GRAPH_MARGIN = 0.08
"""Margin of the node graph [m], 3 cm more than the simulator's NavGains default.

The paper's Margin is the tolerance for perception error and control
accuracy. The graph sees the robot through a 30 Hz camera (2 mm, 0.01 rad
noise, 40 ms latency) fused with odometry, and drives it through the serial
link and a speed regulator with a 50 ms lag; along a thin wall the ellipse
of influence leaves only about 1.6 cm of clearance with 0.06 m even in the
ideal simulation (benchmark.md), which these delays can eat."""

GAIN_SPECS = (
    ParamSpec('mu', _G.mu, 'limit-cycle convergence rate mu (eqs 6-7)', '1/s', 1e-3, 100.0),
    ParamSpec('margin', GRAPH_MARGIN, 'Margin of the ellipse of influence (A_lc = A + R_R + '
              'Margin): perception, latency and motor-lag tolerance of the camera/odometry '
              'graph', 'm', 0.0, 1.0),
    ParamSpec('xi', _G.xi, 'xi: orbit shrink/grow in the attractive/repulsive phase '
              '(Algorithm 2), must be < margin + robot_radius', 'm', 0.0, 1.0),
    ParamSpec('k_att', _G.k_att, 'attraction gain K (eq 4)', '1/s', 1e-3, 100.0),
    ParamSpec('kp', _G.kp, 'orientation gain Kp (eq 12)', '1/s', 1e-3, 100.0),
    ParamSpec('l1', _G.l1, 'abscissa l1 of the controlled point P_t (eq 3), <= target_radius',
              'm', 1e-4, 1.0),
    ParamSpec('v_nominal', _G.v_nominal, 'nominal forward speed (constant in avoidance), '
              '<= max_wheel_speed', 'm/s', 1e-3, 1.0),
    ParamSpec('robot_radius', _G.robot_radius, 'R_R, radius of the robot enclosing circle',
              'm', 1e-3, 1.0),
    ParamSpec('target_radius', _G.target_radius, 'R_T, radius of the target circle', 'm',
              1e-3, 10.0),
    ParamSpec('max_wheel_speed', _G.max_wheel_speed, 'largest wheel ground speed (Khepera III '
              'regulated limit 0.298)', 'm/s', 1e-3, 1.0),
    ParamSpec('wheel_base', _G.wheel_base, 'axle length between the wheels', 'm', 0.01, 1.0),
    ParamSpec('switch_direction', _G.switch_direction, 'R1: remember the avoidance direction '
              'per obstacle and keep the sense of rotation when switching (false: the paper)'),
    ParamSpec('merge_conflicts', _G.merge_conflicts, 'R2: avoid an obstacle together with the '
              'neighbours that leave less than 2 (R_R + Margin) (false: the paper)'),
    ParamSpec('merge_max_axis', _G.merge_max_axis, 'obstacles with a longer semi-major axis are '
              'walls: never merged (R2) and followed towards their middle (R4)', 'm', 1e-3, 100.0),
    ParamSpec('handover', _G.handover, 'R3: an obstacle closer than handover_distance competes '
              'in Algorithm 1 even if unconstrained (false: the paper)'),
    ParamSpec('handover_distance', _G.handover_distance,
              'R3 distance, <= robot_radius + margin with handover on', 'm', 0.001, 1.0),
    ParamSpec('wall_direction', _G.wall_direction, 'R4: round a wall, run towards its middle '
              '(false: the paper)'),
    ParamSpec('true_clearance', _G.true_clearance, 'R5: the orbit keeps a true distance '
              'R_R + Margin from the obstacle (false: the paper\'s grown semi-axes)'),
    ParamSpec('conflict_direction', _G.conflict_direction, 'R6: keep the rotation sense between '
              'two obstacles with an impassable gap (measured worse; off)'),
    ParamSpec('slow_turns', _G.slow_turns, 'R7: in avoidance v = v_nominal max(cos theta_e, '
              'slow_turn_floor) (false: constant v, the paper)'),
    ParamSpec('slow_turn_floor', _G.slow_turn_floor, 'R7 smallest speed fraction', '', 0.01, 1.0),
    ParamSpec('wall_side', _G.wall_side, 'R8: round an obstacle jammed against a wall on the '
              'free side (measured worse; off)'),
    ParamSpec('guard', _G.guard, 'R9: speed barrier, close on no obstacle faster than '
              'guard_rate (clearance - guard_clearance)'),
    ParamSpec('guard_clearance', _G.guard_clearance, 'R9 smallest clearance of the robot disc '
              'to a perceived obstacle', 'm', 0.001, 0.5),
    ParamSpec('guard_rate', _G.guard_rate, 'R9 barrier rate (larger: later braking), <= '
              'control_rate and, with range_guard, <= 1 / range_timeout', '1/s', 0.01, 100.0),
    ParamSpec('escape', _G.escape, 'R10: reverse the orbit direction when the R9 barrier '
              'has held the robot for escape_time (false: never)'),
    ParamSpec('escape_time', _G.escape_time, 'R10 holding time before the reversal, and how '
              'long the avoided obstacle is then kept', 's', 0.05, 60.0),
    ParamSpec('escape_scale', _G.escape_scale, 'R10: held when the barrier lets through less '
              'than this fraction of the commanded speed', '', 0.01, 1.0),
    ParamSpec('range_guard', _G.range_guard, 'R11 (with guard): the R9 barrier on the raw '
              'ir/* ranges too (an obstacle the estimator misplaces or has not fitted still '
              'stops the robot)'),
    ParamSpec('path_direction', _G.path_direction, 'R13 (with replan): on an R12 plan, orbit '
              'the avoided obstacle in the sense that follows the plan (false: the sense '
              'chosen as without a plan)'),
    ParamSpec('path_direction_hysteresis', _G.path_direction_hysteresis, 'R13: replace the '
              'sense in use only when the other leads closer to the plan by more than this '
              '(difference of the cosines of their angles to the plan\'s way; 2: never)', '',
              0.0, 2.0),
    ParamSpec('close_target', _G.close_target, 'R14: with the target within robot_radius + '
              'margin of an obstacle, go straight to it once that way keeps guard_clearance + '
              '1 cm from such obstacles (false: the paper; the orbit keeps the robot out of '
              'reach of such a target)'),
)
"""Every field of :class:`NavGains`, as ROS parameters (README: R1-R11, R13 and R14 deviations)."""

IR_SPECS = (
    ParamSpec('ir_sensors', list(core_ir.SENSOR_NAMES), 'body IR sensors subscribed as '
              'ir/<name>', read_only=True),
    ParamSpec('ir_headings_deg', list(core_ir.SENSOR_HEADINGS_DEG),
              'heading of each sensor of ir_sensors in the robot frame', 'deg', read_only=True),
    ParamSpec('ir_mount_radius', float(core_ir.MOUNT_RADIUS), 'sensor distance from the robot '
              'centre', 'm', 0.0, 1.0),
    ParamSpec('range_timeout', 0.3, 'older IR ranges are ignored', 's', 0.01, 10.0),
)
"""The body IR sensors as the ellipse_estimator and the navigation_controller (R11) read them."""

GOAL_SPECS = (
    ParamSpec('use_goal_parameters', True, 'take the target from goal_x/goal_y until a goal '
              'message arrives (false: wait for a goal on the goal topic)'),
    ParamSpec('goal_x', 2.7, 'target centre x in frame_id', 'm', -1e3, 1e3),
    ParamSpec('goal_y', 2.7, 'target centre y in frame_id', 'm', -1e3, 1e3),
    ParamSpec('reached_hysteresis', 0.02, 'once reached, the robot stays "reached" until it '
              'is this far outside R_T (pose noise must not restart it)', 'm', 0.0, 1.0),
)

FRESHNESS_SPECS = (
    ParamSpec('pose_timeout', 0.3, 'pose older than this: stop (mode stopped)', 's', 0.01, 10.0),
    ParamSpec('obstacles_timeout', 1.0, 'obstacles older than this: stop (mode stopped)', 's',
              0.01, 60.0),
    ParamSpec('frame_id', 'world', 'fixed frame of pose, obstacles and goal', read_only=True),
)

GAIN_NAMES = tuple(s.name for s in GAIN_SPECS)


def build_gains(values: dict) -> NavGains:
    """Return the NavGains of a parameter dict (raises ``GainsError`` with a reason)."""
    return NavGains(**{name: values[name] if isinstance(values[name], bool)
                       else float(values[name]) for name in GAIN_NAMES})


@dataclass(frozen=True)
class NavSettings:
    """Gains plus the goal and timeouts of a navigation node (frozen)."""

    gains: NavGains
    use_goal_parameters: bool
    goal: tuple[float, float]
    reached_hysteresis: float
    pose_timeout: float
    obstacles_timeout: float
    frame_id: str


def build_settings(values: dict) -> NavSettings:
    """Return NavSettings from a parameter dict (raises ValueError with a reason)."""
    return NavSettings(
        gains=build_gains(values), use_goal_parameters=bool(values['use_goal_parameters']),
        goal=(float(values['goal_x']), float(values['goal_y'])),
        reached_hysteresis=float(values['reached_hysteresis']),
        pose_timeout=float(values['pose_timeout']),
        obstacles_timeout=float(values['obstacles_timeout']),
        frame_id=str(values['frame_id']))


class ReachedLatch:
    """``reached`` with hysteresis: set within R_T, cleared beyond R_T + hysteresis or on a new goal."""

    def __init__(self) -> None:
        self.reached = False
        self._goal: tuple[float, float] | None = None

    def update(self, robot_xy: np.ndarray, goal: tuple[float, float],
               settings: NavSettings) -> bool:
        """Return whether the robot counts as at the target now."""
        if goal != self._goal:
            self.reached, self._goal = False, goal
        d = float(np.hypot(robot_xy[0] - goal[0], robot_xy[1] - goal[1]))
        radius = settings.gains.target_radius
        if d <= radius:
            self.reached = True
        elif d > radius + settings.reached_hysteresis:
            self.reached = False
        return self.reached


class RangeInputs:
    """The latest range of each body IR sensor (``ir/<name>``) with its arrival time.

    Parameters
    ----------
    names : sequence of str
        Sensor names, as in the ``ir_sensors`` parameter.
    headings_deg : sequence of float
        Their headings in the robot frame [deg], one per name.

    Raises
    ------
    ValueError
        If the two lists differ in length or a heading is not finite.
    """

    def __init__(self, names: Sequence[str], headings_deg: Sequence[float]) -> None:
        self.names = [str(n) for n in names]
        self.headings = np.deg2rad(np.asarray(headings_deg, dtype=float).reshape(-1))
        if self.headings.shape != (len(self.names),):
            raise ValueError(f'ir_headings_deg has {self.headings.size} values for '
                             f'{len(self.names)} sensors')
        if not np.all(np.isfinite(self.headings)):
            raise ValueError(f'ir_headings_deg must be finite, got {list(headings_deg)}')
        self.ranges = np.full(len(self.names), math.inf)
        self.times = np.full(len(self.names), -math.inf)
        self.informative = np.zeros(len(self.names), dtype=bool)   # not a NaN reading

    def subscribe(self, node: Node, qos_profile: QoSProfile) -> None:
        """Subscribe ``node`` to every ``ir/<name>``.

        Raises
        ------
        ValueError
            If a name does not make a valid topic name.
        """
        for i, name in enumerate(self.names):
            try:
                node.create_subscription(Range, f'ir/{name}',
                                         lambda msg, i=i: self.set(i, msg, time.monotonic()),
                                         qos_profile)
            except NameValidationException as exc:
                raise ValueError(f'ir_sensors: {name!r} does not make a topic name: '
                                 f'{exc}') from None

    def set(self, index: int, msg: Range, now: float) -> None:
        """Store sensor ``index``'s reading, received at ``now`` [s, monotonic]."""
        self.ranges[index] = conversions.range_to_distance(msg)
        self.informative[index] = conversions.range_informs(msg)
        self.times[index] = now

    def fresh(self, now: float, timeout: float) -> np.ndarray:
        """Ranges [m] of shape (S,), ``+inf`` where older than ``timeout`` [s] or never received."""
        return np.where(now - self.times <= timeout, self.ranges, math.inf)

    def free(self, now: float, timeout: float, max_range: float) -> np.ndarray:
        """How far along each sensor's axis nothing is [m], shape (S,).

        The range capped at ``max_range`` (nothing seen is free that far);
        NaN where the reading is older than ``timeout`` [s], never came, or
        was NaN (no information), so that no stale or empty reading ever
        counts as free space.
        """
        current = (now - self.times <= timeout) & self.informative
        return np.where(current, np.minimum(self.ranges, max_range), math.nan)


class NavInputs:
    """The latest pose, obstacles and goal, each with its arrival time [s, monotonic]."""

    def __init__(self) -> None:
        self.pose: np.ndarray | None = None
        self.pose_time = -math.inf
        self.obstacles = np.zeros((0, 5))
        self.obstacle_keys: list[tuple[str, int]] = []
        self.obstacles_time = -math.inf
        self.goal_msg: tuple[float, float] | None = None

    def set_pose(self, msg: PoseStamped, now: float, frame_id: str) -> str | None:
        """Store a pose in ``frame_id`` (or with an empty frame); else say why not.

        Returns None if stored; else the reason (not finite, another frame),
        the old pose and its time kept, so a wrong pose source ends in the
        stale-pose stop rather than in navigation on the wrong geometry.
        """
        try:
            self.pose = conversions.pose_stamped_to_array(msg, frame_id)
        except ValueError as exc:
            return str(exc) if isinstance(exc, conversions.FrameError) else 'non-finite pose'
        self.pose_time = now
        return None

    def set_raw_obstacles(self, raw: bytes, now: float, frame_id: str) -> str | None:
        """Store the full obstacle set of a serialized MarkerArray (invalid markers skipped).

        Parameters
        ----------
        raw : bytes
            What a ``raw=True`` subscription gives.
        now : float
            Arrival time [s, monotonic].
        frame_id : str
            The node's fixed frame: a set with a marker in another frame is
            refused as a whole.

        Returns
        -------
        str or None
            None if stored; else why not (a marker in another frame, or
            bytes that are no MarkerArray at all: rclpy's deserializer
            refused them too), the previous set and its time kept.
        """
        try:
            self.obstacles, self.obstacle_keys = conversions.raw_marker_array_to_ellipses(
                raw, frame_id)
        except conversions.FrameError as exc:
            return str(exc)
        except Exception as exc:  # noqa: BLE001 - rclpy raises various types on bad bytes
            return f'no MarkerArray ({type(exc).__name__}: {exc})'
        self.obstacles_time = now
        return None

    def set_goal(self, msg: PoseStamped, frame_id: str, logger) -> bool:
        """Store a goal message if it is usable; say why not, or what the new goal is.

        Parameters
        ----------
        msg : geometry_msgs.msg.PoseStamped
        frame_id : str
            The node's fixed frame; a goal in another frame is refused (an empty
            frame_id is taken as this frame).
        logger : rclpy logger
            Where the refusal (error) or the new goal (info) is reported.

        Returns
        -------
        bool
            True if the goal was taken.
        """
        if msg.header.frame_id not in ('', frame_id):
            logger.error(f'goal in frame "{msg.header.frame_id}" ignored: expected "{frame_id}"')
            return False
        try:
            xy = conversions.pose_stamped_to_xy(msg)
        except ValueError as exc:
            logger.error(f'goal ignored: {exc}')
            return False
        self.goal_msg = (float(xy[0]), float(xy[1]))
        logger.info(f'new goal ({self.goal_msg[0]:.3f}, {self.goal_msg[1]:.3f})')
        return True

    def goal(self, settings: NavSettings) -> tuple[float, float] | None:
        """The target in force: the last goal message, else the parameters if allowed."""
        if self.goal_msg is not None:
            return self.goal_msg
        return settings.goal if settings.use_goal_parameters else None

    def stale_reason(self, settings: NavSettings, now: float) -> str | None:
        """Why the node must stop now (missing or old input), or None if all is fresh."""
        if self.pose is None:
            return 'no pose yet'
        if now - self.pose_time > settings.pose_timeout:
            return f'pose is {now - self.pose_time:.2f} s old (> {settings.pose_timeout} s)'
        if self.obstacles_time == -math.inf:
            return 'no obstacles message yet'
        if now - self.obstacles_time > settings.obstacles_timeout:
            return (f'obstacles are {now - self.obstacles_time:.2f} s old '
                    f'(> {settings.obstacles_timeout} s)')
        if self.goal(settings) is None:
            return 'no goal'
        return None


WAKE_PERIOD = 0.1
"""[s]: the longest the executor waits, so a signal is acted on within this."""


def run_node(factory, args=None) -> None:
    """Jazzy main loop shared by every node of the package.

    ``rclpy.init``, build the node, spin until Ctrl-C / SIGTERM, destroy it,
    ``try_shutdown``. rclpy's own signal handlers are not installed: they
    shut the context down inside the signal, so the node's last messages
    (the controller's zero ``cmd_vel``) could no longer be published. Here
    SIGINT, SIGTERM and SIGHUP raise KeyboardInterrupt in the main thread instead,
    the executor waits at most :data:`WAKE_PERIOD` so that it sees it, and
    ``destroy_node`` runs while the context is still up; a second signal
    during that ends the process at once. A node whose parameters or files
    are invalid raises ``ValueError`` (or rclpy's ``ParameterException``
    for a value out of its declared range or of the wrong type) in its
    constructor: that is printed as one ``[FATAL]`` line (no traceback) and
    the process exits 1, which ``bringup`` reports. A publish or a take that
    races with a context shutdown raises ``RCLError``, or a bare
    ``RuntimeError`` from rclpy's bindings (seen once in CI: "Unable to
    convert call argument '0' to Python object" in ``take_message`` after
    SIGINT); once the context is shut down that is a normal end, not a crash.
    """
    import signal
    import sys

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    # a SIGHUP ignored by the caller (nohup) stays ignored
    previous = {s: signal.signal(s, _interrupt) for s in _stop_signals()
                if signal.getsignal(s) is not signal.SIG_IGN}
    node = None
    failed = False
    try:
        try:
            node = factory()
        except (ValueError, ParameterException) as exc:
            print(f'[FATAL] {exc}', file=sys.stderr, flush=True)
            failed = True
            return
        _spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:                 # RCLError is one
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
        if failed:
            sys.exit(1)


def _stop_signals() -> tuple:
    """SIGINT, SIGTERM and SIGHUP: each stops a node cleanly.

    SIGHUP is what a node started by ``ros2 run`` in an ssh session gets when
    the session drops; by default it ended the process at once, and the
    bridge never sent its stop: the robot kept its last wheel speeds.
    """
    import signal
    return (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _interrupt(signum: int, _frame) -> None:
    """A stop signal: a KeyboardInterrupt now.

    The next SIGINT or SIGTERM ends the process at once; further SIGHUPs are
    ignored, since a dropped session sends several (the shell passes its own on
    to its jobs, the kernel another to the foreground group) and one of them
    must not cut the clean-up short.
    """
    import signal
    if signal.getsignal(signal.SIGHUP) is _interrupt:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_DFL)
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _spin(node: Node) -> None:
    """Execute the node's callbacks until its context shuts down (or a signal)."""
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while node.context.ok():
            executor.spin_once(timeout_sec=WAKE_PERIOD)
    finally:
        executor.remove_node(node)
