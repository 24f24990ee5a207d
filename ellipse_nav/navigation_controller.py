"""navigation_controller: Algorithm 2 and the two control laws -> ``cmd_vel``.

Each step calls :func:`ellipse_nav.core.navigator.navigation_step` (the code
the simulator and the benchmark run; here with an ``ObstacleCache`` kept until
the obstacles or gains change, which gives the same commands faster): Algorithm 1 (the same
:func:`~ellipse_nav.core.selection.select` the ``action_selector`` runs on
the same inputs, so both agree on the mode), Algorithm 2 with its direction
memory, the attraction law (eqs 3-4) or the orientation law on the limit
cycle (eqs 10-12), saturated so the curvature is kept.

A step runs on every ``pose`` message (lowest latency) and on a timer at
``control_rate`` that is restarted by each pose-driven step, so the robot
gets a command at least every control period whatever the camera rate, and
no redundant step when poses come faster. When the pose, the obstacles or the goal is missing or older than its
timeout, the controller publishes zero velocity and ``nav/mode`` =
``stopped``; it resumes by itself when fresh data returns.

Publishes ``cmd_vel`` (Twist), ``nav/lyapunov/attraction`` (V1, every step),
``nav/lyapunov/avoidance`` (V2, in avoidance), ``nav/limit_cycle`` (Marker,
LINE_STRIP of the orbit followed, DELETE when none) and ``nav/mode`` only on
its own transitions into and out of ``stopped``.

It also reads the body IR sensors (``ir/<name>``, sensor-data QoS): R11
applies the R9 speed barrier to their fresh ranges, so an obstacle that the
estimator misplaces or has not fitted yet still stops the robot.

R12 (``replan``, :mod:`ellipse_nav.core.planner`): after ``replan_after``
seconds without progress towards the goal, a grid path on the obstacles
received is planned and the navigator's target runs ``replan_lookahead``
ahead along it; the path is published on ``nav/plan`` (Marker LINE_STRIP,
DELETE when dropped). A new grid (tens of ms) is computed in a worker
thread, never in the control step: the steps go on towards the old target
meanwhile and the first step after it is done takes the path up.

``nav/target`` (PointStamped, latched) is the point the navigator steers to:
the goal, or R12's sub-target while a path is followed; it is published when
it moves by ``TARGET_RESOLUTION`` and on every new goal, so that the
``action_selector`` runs Algorithm 1 towards the same point (its ``nav/mode``
then differs only while R10 keeps an avoided obstacle, which it does not see).
"""
from __future__ import annotations

import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from geometry_msgs.msg import PointStamped, PoseStamped, Twist
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import Float64, String
from visualization_msgs.msg import Marker, MarkerArray

from ellipse_nav import conversions, qos
from ellipse_nav.core import control, navigator, planner
from ellipse_nav.nav_common import (FRESHNESS_SPECS, GAIN_SPECS, GOAL_SPECS, IR_SPECS,
                                    NavInputs, NavSettings, RangeInputs, ReachedLatch,
                                    build_settings, run_node)
from ellipse_nav.params import LiveSettings, ParamSpec

SHUTDOWN_ACK_TIMEOUT = 0.5
"""[s]: at shutdown, the longest wait for the subscribers to acknowledge the last zero."""

TARGET_RESOLUTION = 0.005
"""[m]: ``nav/target`` is published again when the steered-to point moves this far."""

GIL_SWITCH_INTERVAL = 0.0005
"""[s]: how long a thread may hold the GIL while another waits (Python's default: 5 ms)."""

_R = planner.ReplanOptions()
REPLAN_SPECS = (
    ParamSpec('replan', True, 'R12: plan a grid path on the obstacles after a stall and move '
              'the target along it (false: the reactive rules alone)'),
    ParamSpec('replan_after', _R.after, 'R12: time without progress before a plan', 's',
              0.5, 600.0),
    ParamSpec('replan_progress', _R.progress, 'R12: gain towards the goal that counts as '
              'progress', 'm', 0.0, 1.0),
    ParamSpec('replan_lookahead', _R.lookahead, 'R12: the target runs this far ahead along '
              'the path', 'm', 0.05, 5.0),
    ParamSpec('replan_pitch', _R.pitch, 'R12: grid pitch of the plan', 'm', 0.01, 0.5),
    ParamSpec('replan_clearance', _R.clearance, 'R12: clearance a path keeps beyond R_R',
              'm', 0.0, 1.0),
    ParamSpec('replan_mid_clearance', _R.mid_clearance, 'R12: the clearance of the second '
              'try (guard_clearance with room for the perception noise), between '
              'replan_min_clearance and replan_clearance', 'm', 0.0, 1.0),
    ParamSpec('replan_min_clearance', _R.min_clearance, 'R12: the clearance of the last '
              'try and near the robot, <= replan_mid_clearance', 'm', 0.0, 1.0),
    ParamSpec('replan_reuse', _R.reuse, 'R12: a stall off the path reuses grid distances '
              'younger than this (0: always plan afresh)', 's', 0.0, 600.0),
)
SPECS = GAIN_SPECS + GOAL_SPECS + FRESHNESS_SPECS + IR_SPECS + REPLAN_SPECS + (
    ParamSpec('control_rate', 50.0, 'control rate (a step also runs on every pose)', 'Hz',
              1.0, 500.0, read_only=True),
    ParamSpec('limit_cycle_period', 0.2, 'nav/limit_cycle is re-published at most this often',
              's', 0.0, 10.0),
)


def _replan_options(values: dict) -> planner.ReplanOptions | None:
    """R12's options from the parameters, None when off (raises ValueError with a reason)."""
    if not values['replan']:
        return None
    low, mid = float(values['replan_min_clearance']), float(values['replan_mid_clearance'])
    if not low <= mid <= float(values['replan_clearance']):
        raise ValueError(f'need replan_min_clearance <= replan_mid_clearance <= '
                         f'replan_clearance, got {low}, {mid} and '
                         f'{values["replan_clearance"]} m')
    return planner.ReplanOptions(
        after=float(values['replan_after']), progress=float(values['replan_progress']),
        lookahead=float(values['replan_lookahead']), pitch=float(values['replan_pitch']),
        clearance=float(values['replan_clearance']),
        mid_clearance=mid, min_clearance=low,
        reuse=float(values['replan_reuse']))


class NavigationControllerNode(Node):
    """The limit-cycle navigator at control rate."""

    def __init__(self, **kwargs) -> None:
        super().__init__('navigation_controller', **kwargs)
        self._live = LiveSettings(self, SPECS, self._build, self._on_settings)
        self._last_goal_params = self._live.current[0].goal
        self._inputs = NavInputs()
        self._ir = RangeInputs(self.get_parameter('ir_sensors').value,
                               self.get_parameter('ir_headings_deg').value)
        self._reached = ReachedLatch()
        self._memory = navigator.NavMemory.empty(1)
        self._cache: navigator.ObstacleCache | None = None    # R2/R5 work per obstacle set
        self._replanner: planner.Replanner | None = None      # R12, made on the first step
        self._plans_seen = 0                                   # R12 plans already shown
        self._plan_visible = False                             # a path is on nav/plan
        self._no_path_said = False                             # R12's warning, said once
        self._grids = ThreadPoolExecutor(1, thread_name_prefix='r12_grid')
        # the grid thread holds the GIL between numpy calls: hand it back to the control
        # step more often than the default 5 ms (this process runs this node only)
        sys.setswitchinterval(GIL_SWITCH_INTERVAL)
        self._job = None                                       # (future, replanner, at, t)
        self._last_step: float | None = None                   # R10 counts time between steps
        self._period = 1.0 / float(self.get_parameter('control_rate').value)
        self._stopped_reason: str | None = None
        self._orbit_shown = False
        self._orbit_time = -np.inf
        self.step_times: list[float] = []
        self._pub_cmd = self.create_publisher(Twist, 'cmd_vel', qos.COMMAND)
        self._pub_v1 = self.create_publisher(Float64, 'nav/lyapunov/attraction', qos.TELEMETRY)
        self._pub_v2 = self.create_publisher(Float64, 'nav/lyapunov/avoidance', qos.TELEMETRY)
        # the time each navigated step took until its cmd_vel went out [s], as this process
        # ran it (other processes share the CPU): what a pose waits for its command
        self._pub_step = self.create_publisher(Float64, 'nav/step_time', qos.RECORD)
        self._pub_orbit = self.create_publisher(Marker, 'nav/limit_cycle', qos.LATCHED)
        self._pub_mode = self.create_publisher(String, 'nav/mode', qos.LATCHED)
        self._pub_plan = self.create_publisher(Marker, 'nav/plan', qos.LATCHED)
        self._pub_target = self.create_publisher(PointStamped, 'nav/target', qos.LATCHED)
        self._shown_target: np.ndarray | None = None           # last point on nav/target
        self.create_subscription(PoseStamped, 'pose', self._on_pose, qos.SENSOR)
        # raw: read from the bytes (conversions.raw_marker_array_to_ellipses), 4-5 times
        # faster than rclpy's deserializer, which would hold up the next pose
        self.create_subscription(MarkerArray, 'obstacles', self._on_obstacles, qos.LATCHED,
                                 raw=True)
        self.create_subscription(PoseStamped, 'goal', self._on_goal, qos.COMMAND)
        self._ir.subscribe(self, qos.SENSOR)           # R11: the raw ranges guard the speed
        self._timer = self.create_timer(self._period, self.step)
        gains = self._live.current[0].gains
        self.get_logger().info(
            f'ready: control at {1.0 / self._period:.0f} Hz, mu {gains.mu}, margin '
            f'{gains.margin} m; waiting for pose, obstacles and goal')

    @staticmethod
    def _build(values: dict):
        # R9's barrier shrinks the clearance margin by (1 - guard_rate dt) a step: it must
        # not overshoot within one control period
        if float(values['guard_rate']) > float(values['control_rate']):
            raise ValueError(f'guard_rate {values["guard_rate"]} 1/s must not exceed '
                             f'control_rate {values["control_rate"]} Hz (the barrier would '
                             f'overshoot within one step)')
        # R11 holds a reading until the next: the robot may move on it for up to range_timeout
        if values['range_guard'] and values['guard'] \
                and float(values['guard_rate']) * float(values['range_timeout']) > 1.0:
            raise ValueError(f'range_timeout {values["range_timeout"]} s must not exceed '
                             f'1 / guard_rate = {1.0 / float(values["guard_rate"]):.3g} s with '
                             f'range_guard on (a held reading would let the barrier overshoot)')
        return (build_settings(values), float(values['limit_cycle_period']),
                (float(values['range_timeout']), float(values['ir_mount_radius'])),
                _replan_options(values))

    def _on_settings(self, new) -> None:
        settings: NavSettings = new[0]
        if settings.goal != self._last_goal_params:
            self._inputs.goal_msg = None  # a new goal parameter is the latest command
            self._last_goal_params = settings.goal
            self._memory.reset()          # the direction and R10's hold were the old goal's
            self._forget_plan()           # R12's path led to the old goal
            self._shown_target = None     # the selector drops its target on a new goal too
        self.get_logger().info('parameters changed: used from the next step on')

    # ---------------------------------------------------------------- inputs
    def _on_pose(self, msg: PoseStamped) -> None:
        error = self._inputs.set_pose(msg, time.monotonic(), self._live.current[0].frame_id)
        if error is not None:
            self.get_logger().error(f'pose ignored: {error}', throttle_duration_sec=2.0)
            return
        self._timer.reset()   # next timer step one full period after this one
        self.step()

    def _on_obstacles(self, raw: bytes) -> None:
        error = self._inputs.set_raw_obstacles(raw, time.monotonic(),
                                               self._live.current[0].frame_id)
        if error is not None:
            self.get_logger().error(f'obstacles message ignored: {error}',
                                    throttle_duration_sec=2.0)

    def _on_goal(self, msg: PoseStamped) -> None:
        if self._inputs.set_goal(msg, self._live.current[0].frame_id, self.get_logger()):
            self._memory.reset()
            self._forget_plan()
            self._shown_target = None

    # ---------------------------------------------------------------- the step
    def step(self, now: float | None = None) -> None:
        """One control step: navigator on the latest inputs, or zero if stale.

        Parameters
        ----------
        now : float, optional
            [s] the step's time on the ``time.monotonic`` clock the inputs
            are stamped with; None (the timer and the pose callback): the
            clock now. A benchmark passes a clock of its own.
        """
        if not self.context.ok():
            return
        start = time.perf_counter()
        now = time.monotonic() if now is None else now
        settings, orbit_period, (range_timeout, mount_radius), replan = self._live.current
        reason = self._inputs.stale_reason(settings, now)
        if reason is not None:
            self._stop(reason, settings)
            return
        goal = self._inputs.goal(settings)
        target = np.asarray(goal, dtype=float)
        if self._reached.update(self._inputs.pose[:2], goal, settings):
            self._hold_at_target(settings, target)
            return
        obstacles = self._inputs.obstacles[None]
        valid = np.ones(obstacles.shape[:2], dtype=bool)
        if self._cache is None or not self._cache.matches(obstacles, valid, settings.gains):
            self._cache = navigator.ObstacleCache(obstacles, valid, settings.gains)
        ranges = navigator.RangeScan(self._ir.fresh(now, range_timeout)[None],
                                     self._ir.headings, mount_radius)
        dt = self._step_interval(now)
        nav_target = self._sub_target(replan, settings, target, obstacles, valid, dt)
        guide = None if self._replanner is None or replan is None else \
            self._replanner.guides(self._inputs.pose[None], nav_target[None])
        out = navigator.navigation_step(self._inputs.pose[None], nav_target[None], obstacles,
                                        valid, settings.gains, self._memory, self._cache,
                                        dt=dt, ranges=ranges, guide=guide)
        v, w = float(out.v[0]), float(out.w[0])
        if not (np.isfinite(v) and np.isfinite(w)):
            self.get_logger().error(f'navigator gave a non-finite command ({v}, {w}): '
                                    f'sending zero', throttle_duration_sec=1.0)
            v = w = 0.0
        self._pub_cmd.publish(conversions.array_to_twist((v, w)))
        self.step_times.append(time.perf_counter() - start)
        self._publish_target(nav_target, settings)      # after the command: not its latency
        self._pub_step.publish(conversions.make_float64(self.step_times[-1]))
        if len(self.step_times) > 10000:
            del self.step_times[:5000]
        if self._stopped_reason is not None:
            self.get_logger().info(f'fresh data again: resuming ({self._stopped_reason} before)')
            self._stopped_reason = None
            self._pub_mode.publish(conversions.make_string(
                navigator.MODE_NAMES[int(out.mode[0])]))
        self._publish_telemetry(out, settings, orbit_period, now)

    def _sub_target(self, replan, settings: NavSettings, target: np.ndarray,
                    obstacles: np.ndarray, valid: np.ndarray, dt: float) -> np.ndarray:
        """R12: the target for the navigator this step (the goal itself when R12 is off)."""
        if replan is None:
            self._forget_plan()
            return target
        r_r = settings.gains.robot_radius
        if self._replanner is None or self._replanner.options != replan \
                or self._replanner.robot_radius != r_r:
            self._forget_plan()
            self._replanner = planner.Replanner(1, replan, r_r)
        rp = self._replanner
        self._take_grid(rp, settings)
        sub = rp.sub_targets(self._inputs.pose[None], target[None], obstacles, valid, dt,
                             make_grid=lambda *a: self._ask_grid(rp, replan, r_r, *a))[0]
        if rp.plans[0] != self._plans_seen:
            self._plans_seen = int(rp.plans[0])
            path = rp.planned[0]                       # as planned (it may be done already)
            if path is None:
                if not self._no_path_said:             # once until a path is found again
                    self.get_logger().warn('R12: no path to the goal on the obstacles known')
                    self._no_path_said = True
                self._hide_plan(settings.frame_id)
            else:
                self._no_path_said = False
                self.get_logger().info(
                    f'R12: no progress for {replan.after:g} s: following a '
                    f'{float(np.sum(np.hypot(*np.diff(path, axis=0).T))):.2f} m path '
                    f'({len(path)} points)')
                self._pub_plan.publish(conversions.path_marker(
                    path, 0, 'plan', settings.frame_id, self.get_clock().now().to_msg()))
                self._plan_visible = True
        if rp.paths[0] is None:
            self._hide_plan(settings.frame_id)         # done (the rest in reach) or none
        return sub

    def _ask_grid(self, rp, replan, r_r, i, xy, target, obstacles, valid, t, detour):
        """R12's ``make_grid``: start the grid in the worker thread; None (it comes later)."""
        if self._job is None:
            future = self._grids.submit(planner.goal_field, xy.copy(), target.copy(),
                                        obstacles.copy(), valid.copy(), r_r, replan, detour)
            self._job = (future, rp, xy.copy(), t)
        return None

    def _take_grid(self, rp, settings: NavSettings) -> None:
        """Hand a finished grid to the replanner that asked for it (a newer one drops it)."""
        if self._job is None or not self._job[0].done():
            return
        future, asked_by, at, t = self._job
        self._job = None
        if asked_by is not rp:
            return
        try:
            field = future.result()
        except Exception as exc:  # noqa: BLE001 - a failed plan must not stop the controller
            self.get_logger().error(f'R12: planning failed ({exc!r}); no plan this time')
            rp.best_t[0] = rp.t            # try again after replan_after
            return
        rp.adopt(0, field, at, t, self._inputs.pose[:2])

    def _publish_target(self, xy: np.ndarray, settings: NavSettings) -> None:
        """``nav/target`` when the steered-to point has moved (or the goal has changed)."""
        if self._shown_target is not None \
                and np.hypot(*(xy - self._shown_target)) < TARGET_RESOLUTION:
            return
        self._pub_target.publish(conversions.array_to_point_stamped(
            xy, settings.frame_id, self.get_clock().now().to_msg()))
        self._shown_target = np.array(xy, dtype=float)

    def _hide_plan(self, frame_id: str) -> None:
        if self._plan_visible:
            self._pub_plan.publish(conversions.delete_marker(
                'plan', 0, frame_id, self.get_clock().now().to_msg()))
            self._plan_visible = False

    def _forget_plan(self) -> None:
        """Drop R12's state (new goal, stop, target reached) and hide its path."""
        self._replanner = None
        self._job = None                   # a grid still being made is for the old state
        self._plans_seen = 0
        self._no_path_said = False
        self._hide_plan(self._live.current[0].frame_id)

    def _step_interval(self, now: float) -> float:
        """Time since the previous navigated step [s], one period at most (R10's clock).

        A step follows every pose and the timer, so the interval varies; a
        gap (stale inputs, the target held) counts as one period, never as
        holding time the robot did not spend held.
        """
        last, self._last_step = self._last_step, now
        if last is None:
            return self._period
        return min(max(now - last, 0.0), self._period)

    def _hold_at_target(self, settings: NavSettings, target: np.ndarray) -> None:
        """At the target (with hysteresis): zero command, V1 telemetry, no orbit."""
        self._pub_cmd.publish(conversions.array_to_twist((0.0, 0.0)))
        self._publish_target(target, settings)
        if self._stopped_reason is not None:
            self._stopped_reason = None
            self._pub_mode.publish(conversions.make_string('reached'))
        self._memory.reset()
        self._forget_plan()
        self._hide_orbit(settings)
        v1 = control.lyapunov_attraction(self._inputs.pose[None], target[None],
                                         settings.gains.l1)
        self._pub_v1.publish(conversions.make_float64(float(v1[0])))

    def _stop(self, reason: str, settings: NavSettings) -> None:
        self._pub_cmd.publish(conversions.array_to_twist((0.0, 0.0)))
        if self._stopped_reason is None:
            self.get_logger().warn(f'stopping: {reason}')
            self._pub_mode.publish(conversions.make_string('stopped'))
            self._memory.reset()
            self._forget_plan()
            self._hide_orbit(settings)
        self._stopped_reason = reason

    def _publish_telemetry(self, out, settings: NavSettings, orbit_period: float,
                           now: float) -> None:
        self._pub_v1.publish(conversions.make_float64(float(out.v1[0])))
        if out.mode[0] == navigator.MODE_AVOIDANCE and np.isfinite(out.v2[0]):
            self._pub_v2.publish(conversions.make_float64(float(out.v2[0])))
        orbit = out.limit_cycle[0]
        if np.all(np.isfinite(orbit)):
            if now - self._orbit_time >= orbit_period:
                self._pub_orbit.publish(conversions.ellipse_outline_marker(
                    orbit, 0, 'limit_cycle', settings.frame_id,
                    self.get_clock().now().to_msg()))
                self._orbit_shown, self._orbit_time = True, now
        else:
            self._hide_orbit(settings)

    def _hide_orbit(self, settings: NavSettings) -> None:
        if self._orbit_shown:
            self._pub_orbit.publish(conversions.delete_marker(
                'limit_cycle', 0, settings.frame_id, self.get_clock().now().to_msg()))
            self._orbit_shown = False

    def destroy_node(self):
        """Send a last zero command (acknowledged, or 0.5 s at most), then destroy the node."""
        try:
            self._pub_cmd.publish(conversions.array_to_twist((0.0, 0.0)))
            # a reliable sample can still be lost if its writer goes before the reader acks it
            self._pub_cmd.wait_for_all_acked(Duration(seconds=SHUTDOWN_ACK_TIMEOUT))
        except Exception:  # noqa: BLE001 - the context may already be shut down
            pass
        self._grids.shutdown(wait=False, cancel_futures=True)
        return super().destroy_node()


def main(args=None):
    """Run the navigation controller until Ctrl-C / SIGTERM."""
    run_node(NavigationControllerNode, args)


if __name__ == '__main__':
    main()
