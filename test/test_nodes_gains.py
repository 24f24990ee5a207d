"""The method's deviations (R1-R11) are live ROS parameters of the controller."""
import contextlib
import os

import pytest
import rclpy
from rclpy.parameter import Parameter

from ellipse_nav.core.control import GainsError, NavGains
from ellipse_nav.nav_common import GAIN_SPECS
from ellipse_nav.navigation_controller import NavigationControllerNode
from helpers_ros import ros_env

DOMAIN = 48


@contextlib.contextmanager
def _private(node_class):
    """A node of ``node_class`` in a context of its own on this module's domain."""
    os.environ.update({k: v for k, v in ros_env(DOMAIN).items() if k.startswith('ROS_')})
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    n = node_class(context=ctx)
    try:
        yield n
    finally:
        n.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.fixture(scope='module')
def node():
    with _private(NavigationControllerNode) as n:
        yield n


def _gains(node) -> NavGains:
    return node._live.current[0].gains


def test_every_navgains_field_is_a_parameter_with_its_default(node):
    defaults = NavGains()
    for name in NavGains.__dataclass_fields__:
        value = node.get_parameter(name).value
        if name != 'margin':                      # the graph's margin is larger, by design
            assert value == getattr(defaults, name), name


@pytest.mark.parametrize('spec', [s for s in GAIN_SPECS if isinstance(s.low, float)],
                         ids=lambda s: s.name)
def test_each_gain_takes_the_ends_of_its_advertised_range(spec):
    # a value the parameter's descriptor allows is never refused for that value alone
    # (other gains may still refuse it together with theirs, as v_nominal <= max_wheel_speed)
    for value in (spec.low, spec.high):
        try:
            NavGains(**{spec.name: value})
        except GainsError as error:
            # "name must be ..." is a rule of the value alone, "name=value ..." one of a pair
            assert not str(error).startswith(f'{spec.name} must'), str(error)


def test_a_rule_switched_off_live_reaches_the_gains(node):
    assert _gains(node).merge_conflicts is True
    result = node.set_parameters([Parameter('merge_conflicts', value=False)])[0]
    assert result.successful, result.reason
    assert _gains(node).merge_conflicts is False
    node.set_parameters([Parameter('merge_conflicts', value=True)])
    assert _gains(node).merge_conflicts is True


@pytest.mark.parametrize('name,value', [('slow_turn_floor', 0.0), ('handover_distance', -0.1),
                                        ('escape_scale', 1.5), ('escape_time', 0.0),
                                        ('merge_max_axis', float('nan'))])
def test_invalid_rule_settings_are_refused_and_change_nothing(node, name, value):
    before = _gains(node)
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful and result.reason
    assert _gains(node) == before


def test_a_guard_rate_the_control_rate_cannot_follow_is_refused(node):
    # the barrier's margin shrinks by (1 - guard_rate dt) a step: above control_rate it overshoots
    before = _gains(node)
    rate = node.get_parameter('control_rate').value
    result = node.set_parameters([Parameter('guard_rate', value=rate * 1.5)])[0]
    assert not result.successful and 'control_rate' in result.reason
    assert _gains(node) == before
    # below it (and within 1 / range_timeout, see the next test) it is taken
    result = node.set_parameters([Parameter('guard_rate', value=3.0)])[0]
    assert result.successful, result.reason
    assert _gains(node).guard_rate == 3.0
    node.set_parameters([Parameter('guard_rate', value=before.guard_rate)])


def test_a_range_timeout_the_barrier_cannot_hold_is_refused(node):
    # R11 holds a reading until the next: over range_timeout the robot closes at most
    # guard_rate (c - guard_clearance) range_timeout, which must stay below the margin
    before = _gains(node)
    timeout = node.get_parameter('range_timeout').value
    result = node.set_parameters([Parameter('guard_rate', value=1.5 / timeout)])[0]
    assert not result.successful and 'range_timeout' in result.reason
    assert _gains(node) == before
    assert node.set_parameters([Parameter('range_guard', value=False)])[0].successful
    result = node.set_parameters([Parameter('guard_rate', value=1.5 / timeout)])[0]
    assert result.successful, result.reason               # no ranges read: no such limit
    node.set_parameters([Parameter('guard_rate', value=before.guard_rate)])
    node.set_parameters([Parameter('range_guard', value=True)])
    assert _gains(node) == before


class _Log:
    def __init__(self):
        self.lines = []

    def error(self, text):
        self.lines.append(('error', text))

    def info(self, text):
        self.lines.append(('info', text))


@pytest.mark.parametrize('frame,x,taken,level', [('world', 1.5, True, 'info'),
                                                 ('', 1.5, True, 'info'),
                                                 ('map', 1.5, False, 'error'),
                                                 ('world', float('nan'), False, 'error')])
def test_goal_messages_are_taken_or_refused_with_a_reason(frame, x, taken, level):
    from geometry_msgs.msg import PoseStamped
    from ellipse_nav.nav_common import NavInputs
    inputs, log = NavInputs(), _Log()
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.orientation.w = x, 2.0, 1.0
    assert inputs.set_goal(msg, 'world', log) is taken
    assert inputs.goal_msg == ((1.5, 2.0) if taken else None)
    assert [lvl for lvl, _ in log.lines] == [level]


def test_r10_counts_the_time_between_steps_but_never_more_than_a_period(node):
    # steps follow every pose and the timer; a gap (stale inputs) is not holding time
    period = 1.0 / node.get_parameter('control_rate').value
    node._last_step = None
    assert node._step_interval(100.0) == pytest.approx(period)
    assert node._step_interval(100.0 + 0.25 * period) == pytest.approx(0.25 * period)
    assert node._step_interval(130.0) == pytest.approx(period)


def _replan(node):
    return node._live.current[3]


def test_replan_options_follow_their_parameters_and_defaults(node):
    from ellipse_nav.core.planner import ReplanOptions
    assert _replan(node) == ReplanOptions()
    result = node.set_parameters([Parameter('replan_after', value=2.5)])[0]
    assert result.successful, result.reason
    assert _replan(node).after == 2.5
    assert node.set_parameters([Parameter('replan', value=False)])[0].successful
    assert _replan(node) is None
    node.set_parameters([Parameter('replan', value=True),
                         Parameter('replan_after', value=ReplanOptions().after)])
    assert _replan(node) == ReplanOptions()


@pytest.mark.parametrize('name, value', [('replan_min_clearance', 0.2),
                                         ('replan_mid_clearance', 0.2),
                                         ('replan_mid_clearance', 0.005)])
def test_fallback_clearances_out_of_order_are_refused(node, name, value):
    before = _replan(node)
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful and 'replan_mid_clearance' in result.reason
    assert _replan(node) == before


def test_the_second_clearance_reaches_the_planner(node):
    from ellipse_nav.core.planner import ReplanOptions
    assert node.set_parameters([Parameter('replan_mid_clearance', value=0.04)])[0].successful
    assert _replan(node).mid_clearance == 0.04
    node.set_parameters([Parameter('replan_mid_clearance', value=ReplanOptions().mid_clearance)])
    assert _replan(node) == ReplanOptions()


def test_a_stalled_robot_gets_a_moving_target_and_a_plan_on_nav_plan(node):
    # a disc between robot and goal, the robot standing still: after replan_after the
    # navigator's target is no longer the goal but a point lookahead ahead on the plan
    import numpy as np
    from ellipse_nav.core.planner import ReplanOptions
    opts = ReplanOptions(after=0.5)
    sent = []
    node._pub_plan.publish = sent.append                  # no subscriber needed to see it
    settings = node._live.current[0]
    target = np.array(settings.goal, dtype=float)
    node._inputs.pose = np.array([target[0] - 1.0, target[1], 0.0])
    obstacles = np.array([[[target[0] - 0.5, target[1], 0.2, 0.2, 0.0]]])
    valid = np.ones((1, 1), bool)
    subs = [node._sub_target(opts, settings, target, obstacles, valid, 0.1) for _ in range(6)]
    assert all(np.allclose(s, target) for s in subs)               # t <= 0.5 s: the goal
    # t = 0.5 s: the grid is being made in the worker thread, not in this step
    assert node._job is not None and node._replanner.plans[0] == 0
    node._job[0].result(timeout=10.0)
    subs.append(node._sub_target(opts, settings, target, obstacles, valid, 0.1))
    assert node._job is None and node._replanner.following()[0]
    assert not np.allclose(subs[-1], target)
    assert np.hypot(*(subs[-1] - node._inputs.pose[:2])) == pytest.approx(
        opts.lookahead, abs=opts.pitch)
    assert len(sent) == 1 and len(sent[0].points) > 10 and sent[0].ns == 'plan'
    node._forget_plan()                                            # a new goal, a stop
    assert len(sent) == 2 and sent[1].action == sent[1].DELETE
    assert node._replanner is None


def test_a_detouring_robot_asks_the_worker_thread_for_a_detour_grid(node, monkeypatch):
    import concurrent.futures
    import numpy as np
    from ellipse_nav.core.planner import ReplanOptions
    opts, asked = ReplanOptions(after=0.5), []
    monkeypatch.setattr(node._grids, 'submit',
                        lambda fn, *a: asked.append(a) or concurrent.futures.Future())
    monkeypatch.setattr(node._pub_plan, 'publish', lambda msg: None)
    node._forget_plan()
    settings = node._live.current[0]
    target = np.array(settings.goal, dtype=float)
    node._inputs.pose = np.array([target[0] - 1.0, target[1], 0.0])
    obstacles = np.array([[[target[0] - 0.5, target[1], 0.2, 0.2, 0.0]]])
    valid = np.ones((1, 1), bool)
    try:
        node._sub_target(opts, settings, target, obstacles, valid, 0.1)
        node._replanner.detour[0] = True              # it stalled since a squeeze
        for _ in range(5):
            node._sub_target(opts, settings, target, obstacles, valid, 0.1)
        assert len(asked) == 1 and asked[0][-1] is True   # goal_field(..., detour=True)
    finally:
        node._job = None                              # the grid that never comes
        node._forget_plan()


def test_a_new_goal_parameter_drops_the_plan_to_the_old_goal(node):
    import numpy as np
    from ellipse_nav.core.planner import ReplanOptions
    opts = ReplanOptions(after=0.5)
    sent = []
    node._pub_plan.publish = sent.append
    settings = node._live.current[0]
    target = np.array(settings.goal, dtype=float)
    node._inputs.pose = np.array([target[0] - 1.0, target[1], 0.0])
    obstacles = np.array([[[target[0] - 0.5, target[1], 0.2, 0.2, 0.0]]])
    for _ in range(6):
        node._sub_target(opts, settings, target, obstacles, np.ones((1, 1), bool), 0.1)
    node._job[0].result(timeout=10.0)
    node._sub_target(opts, settings, target, obstacles, np.ones((1, 1), bool), 0.1)
    assert node._replanner.following()[0] and len(sent) == 1
    result = node.set_parameters([Parameter('goal_x', value=float(target[0]) + 0.3)])[0]
    assert result.successful, result.reason
    assert node._replanner is None
    assert len(sent) == 2 and sent[1].action == sent[1].DELETE
    node.set_parameters([Parameter('goal_x', value=float(target[0]))])


def test_a_grid_for_a_forgotten_plan_is_dropped(node):
    import numpy as np
    from ellipse_nav.core.planner import ReplanOptions
    opts = ReplanOptions(after=0.1)
    settings = node._live.current[0]
    target = np.array(settings.goal, dtype=float)
    node._inputs.pose = np.array([target[0] - 1.0, target[1], 0.0])
    obstacles = np.array([[[target[0] - 0.5, target[1], 0.2, 0.2, 0.0]]])
    valid = np.ones((1, 1), bool)
    for _ in range(3):
        node._sub_target(opts, settings, target, obstacles, valid, 0.1)
    future = node._job[0]
    node._forget_plan()                         # e.g. a new goal while the grid was made
    future.result(timeout=10.0)
    sub = node._sub_target(opts, settings, target, obstacles, valid, 0.1)
    assert np.allclose(sub, target) and node._replanner.plans[0] == 0
    node._forget_plan()


@pytest.fixture(scope='module')
def selector():
    from ellipse_nav.action_selector import ActionSelectorNode
    with _private(ActionSelectorNode) as n:
        yield n


@pytest.mark.parametrize('params', [[('handover_distance', 0.3)], [('margin', 0.0)],
                                    [('robot_radius', 0.02)]])
def test_the_selector_refuses_the_r3_distances_the_controller_refuses(node, selector, params):
    # both run Algorithm 1 with R3: a value one takes and the other refuses splits their modes
    for n in (node, selector):
        before = _gains(n)
        result = n.set_parameters_atomically([Parameter(k, value=v) for k, v in params])
        assert not result.successful and 'handover_distance' in result.reason, n.get_name()
        assert _gains(n) == before


@pytest.mark.parametrize('params, reason', [
    ([('target_radius', 0.03)], 'l1'),                                  # l1 = 0.04
    ([('handover', False), ('margin', 0.0), ('robot_radius', 0.005)], 'xi'),   # xi = 0.01
])
def test_the_selector_refuses_the_radii_the_controller_refuses(node, selector, params, reason):
    # the selector took both (it had no l1 and no xi): the two judged reached with different
    # target radii, or ran Algorithm 1 with a margin the controller never took
    for n in (node, selector):
        before = _gains(n)
        result = n.set_parameters_atomically([Parameter(k, value=v) for k, v in params])
        assert not result.successful and reason in result.reason, n.get_name()
        assert _gains(n) == before


def test_the_selector_takes_a_new_goal_parameter_over_an_earlier_goal_message():
    # a node of its own: its first successful parameter change is this goal's
    from geometry_msgs.msg import PoseStamped

    from ellipse_nav.action_selector import ActionSelectorNode
    with _private(ActionSelectorNode) as selector:
        _goal_parameter_wins(selector, PoseStamped())


def _goal_parameter_wins(selector, msg) -> None:
    msg.header.frame_id = 'world'
    msg.pose.position.x, msg.pose.position.y, msg.pose.orientation.w = 1.0, 1.0, 1.0
    selector._on_goal(msg)
    settings = selector._live.current[0]
    assert selector._inputs.goal(settings) == (1.0, 1.0)
    assert selector.set_parameters([Parameter('goal_x', value=2.0)])[0].successful
    settings = selector._live.current[0]
    assert selector._inputs.goal(settings) == (2.0, settings.goal[1])


def test_a_new_goal_parameter_forgets_the_direction_as_a_goal_message_does():
    # a node of its own; its memory as that of a robot avoiding, held by R10
    from ellipse_nav.core import limit_cycle
    with _private(NavigationControllerNode) as controller:
        memory = controller._memory
        memory.direction[:], memory.avoiding[:], memory.held[:] = 1, True, 0.5
        assert controller.set_parameters([Parameter('mu', value=2.5)])[0].successful
        assert memory.direction[0] == 1 and memory.avoiding[0]      # no new goal: kept
        assert controller.set_parameters([Parameter('goal_x', value=1.0)])[0].successful
        assert memory.direction[0] == limit_cycle.NO_DIRECTION
        assert not memory.avoiding[0] and memory.held[0] == 0.0


def test_a_goal_is_its_position_whatever_its_orientation():
    # ROS 1's default quaternion is all zero (ros1_bridge): nothing reads a goal's heading
    from geometry_msgs.msg import PoseStamped

    from ellipse_nav.nav_common import NavInputs
    inputs, log, msg = NavInputs(), _Log(), PoseStamped()
    msg.pose.position.x, msg.pose.position.y = 1.5, -0.5
    msg.pose.orientation.w = 0.0                       # x = y = z = w = 0
    assert inputs.set_goal(msg, 'world', log) and inputs.goal_msg == (1.5, -0.5)
    msg.pose.position.y = float('nan')
    assert not inputs.set_goal(msg, 'world', log) and inputs.goal_msg == (1.5, -0.5)
    assert log.lines[-1][0] == 'error' and 'non-finite' in log.lines[-1][1], log.lines
