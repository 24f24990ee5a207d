"""Algorithm 1 (selection) and the whole navigation step."""
import numpy as np
import pytest

from ellipse_nav.core import kinematics, limit_cycle, navigator as nav, selection
from ellipse_nav.core.control import NavGains

G = NavGains()
TARGET = np.array([[3.0, 0.0]])


def step(pose, obstacles, memory=None, target=TARGET, gains=G):
    obstacles = np.asarray(obstacles, dtype=float).reshape(1, -1, 5)
    memory = memory or nav.NavMemory.empty(1)
    out = nav.navigation_step(np.atleast_2d(pose), target, obstacles,
                              np.ones(obstacles.shape[:2], bool), gains, memory)
    return out, memory


def drive(obstacles, start=(0.0, 0.0, 0.0), target=TARGET, t_max=60.0, dt=0.02):
    obstacles = np.asarray(obstacles, dtype=float).reshape(1, -1, 5)
    valid = np.ones(obstacles.shape[:2], bool)
    pose = np.array([start], dtype=float)
    memory = nav.NavMemory.empty(1)
    log = []
    for _ in range(int(t_max / dt)):
        out = nav.navigation_step(pose, target, obstacles, valid, G, memory)
        log.append((pose[0].copy(), out))
        if out.mode[0] == nav.MODE_REACHED:
            break
        pose = kinematics.integrate(pose, out.v, out.w, dt)
    return log


def test_free_line_means_attraction():
    out, _ = step([0.0, 0.0, 0.0], [[1.5, 1.0, 0.3, 0.1, 0.0]])   # off the line
    assert out.mode[0] == nav.MODE_ATTRACTION and out.active[0] == -1
    assert np.isnan(out.v2[0]) and np.isnan(out.limit_cycle[0]).all()


PAPER = NavGains(switch_direction=False, merge_conflicts=False, handover=False,
                 wall_direction=False, true_clearance=False)


def test_obstacle_on_the_line_means_avoidance():
    out, mem = step([0.0, 0.0, 0.0], [[1.5, 0.05, 0.3, 0.1, 0.0]], gains=PAPER)
    assert out.mode[0] == nav.MODE_AVOIDANCE and out.active[0] == 0
    # the obstacle sits above the line: the robot is at y_O < 0, so counter-clockwise
    assert mem.avoiding[0] and mem.direction[0] == limit_cycle.COUNTER_CLOCKWISE
    # attractive phase: orbit = influence shrunk by xi
    expected = 0.3 + G.robot_radius + G.margin - G.xi
    assert out.limit_cycle[0, 2] == pytest.approx(expected)


def test_influence_ellipse_not_the_obstacle_decides():
    # obstacle clears the line by 0.1 m, less than R_R + Margin: still constrained
    out, _ = step([0.0, 0.0, 0.0], [[1.5, 0.2, 0.3, 0.1, 0.0]])
    assert out.mode[0] == nav.MODE_AVOIDANCE
    # clears it by more than R_R + Margin: free
    out, _ = step([0.0, 0.0, 0.0], [[1.5, 0.1 + G.robot_radius + G.margin + 0.01, 0.3, 0.1, 0.0]])
    assert out.mode[0] == nav.MODE_ATTRACTION


def test_closest_constrained_obstacle_is_avoided_not_the_closest_one():
    obstacles = [[0.3, 0.6, 0.1, 0.1, 0.0],     # closest, off the line
                 [2.0, 0.0, 0.2, 0.2, 0.0],     # constrained, far
                 [1.0, 0.0, 0.2, 0.1, 0.5]]     # constrained, nearer
    out, _ = step([0.0, 0.0, 0.0], obstacles)
    assert out.active[0] == 2
    np.testing.assert_array_equal(out.selection.constrained[0], [False, True, True])


def test_padding_rows_are_ignored():
    obstacles = np.array([[[1.5, 0.0, 0.3, 0.2, 0.0], [np.nan] * 5]])
    out = nav.navigation_step(np.zeros((1, 3)), TARGET, obstacles, np.array([[False, False]]),
                              G, nav.NavMemory.empty(1))
    assert out.mode[0] == nav.MODE_ATTRACTION
    assert np.isfinite(out.v).all() and np.isfinite(out.w).all()


def test_no_obstacles_at_all():
    out = nav.navigation_step(np.zeros((2, 3)), np.array([[1.0, 0.0], [0.0, 1.0]]),
                              np.zeros((2, 0, 5)), np.zeros((2, 0), bool), G, nav.NavMemory.empty(2))
    np.testing.assert_array_equal(out.mode, nav.MODE_ATTRACTION)


def test_reached_stops_the_robot():
    out, mem = step([2.98, 0.0, 1.0], [])
    assert out.mode[0] == nav.MODE_REACHED and out.v[0] == 0.0 and out.w[0] == 0.0
    assert not mem.avoiding[0]


@pytest.mark.parametrize('side,expected', [(0.03, limit_cycle.CLOCKWISE),
                                           (-0.03, limit_cycle.COUNTER_CLOCKWISE)])
def test_robot_goes_round_the_side_it_is_on(side, expected):
    log = drive([[1.5, -side, 0.3, 0.15, 0.0]])
    directions = {int(o.direction[0]) for _, o in log if o.mode[0] == nav.MODE_AVOIDANCE}
    assert directions == {expected}
    ys = np.array([p[1] for p, _ in log])
    assert np.sign(ys[np.argmax(np.abs(ys))]) == np.sign(side)
    assert log[-1][1].mode[0] == nav.MODE_REACHED


@pytest.mark.parametrize('obstacle', [[1.5, 0.0, 0.3, 0.3, 0.0],        # a = b
                                      [1.5, 0.05, 0.6, 0.04, np.pi / 2],  # a wall across
                                      [1.5, 0.0, 0.4, 0.1, np.pi - 1e-9],  # yaw at the wrap
                                      [1.5, 0.0, 0.4, 0.1, -np.pi + 1e-9]])
def test_single_obstacles_are_passed_without_touching(obstacle):
    from ellipse_nav.core import ellipse
    log = drive([obstacle])
    assert log[-1][1].mode[0] == nav.MODE_REACHED
    poses = np.array([p for p, _ in log])
    clearance = ellipse.distance_only(np.array(obstacle), poses[:, :2]) - G.robot_radius
    assert clearance.min() > 0.0


def test_direction_is_kept_while_avoidance_stays_active():
    # robot starts on the left (clockwise); mid-way the fresh choice would flip
    mem = nav.NavMemory.empty(1)
    obstacle = [[1.5, 0.0, 0.3, 0.2, 0.0]]
    step([0.0, 0.05, 0.0], obstacle, mem)
    assert mem.direction[0] == limit_cycle.CLOCKWISE
    out, _ = step([0.8, -0.3, 0.0], obstacle, mem)         # y_O < 0 now
    assert out.direction[0] == limit_cycle.CLOCKWISE
    # once attraction took over, the memory is cleared and the choice is fresh
    step([0.0, 2.0, 0.0], obstacle, mem)
    assert mem.direction[0] == 0 and not mem.avoiding[0]
    out, _ = step([0.8, -0.3, 0.0], obstacle, mem)
    assert out.direction[0] == limit_cycle.COUNTER_CLOCKWISE


def test_batch_equals_one_robot_at_a_time():
    rng = np.random.default_rng(7)
    w, n = 6, 5
    poses = np.column_stack([rng.uniform(0, 1, w), rng.uniform(-1, 1, w), rng.uniform(-3, 3, w)])
    obstacles = np.column_stack([rng.uniform(1, 2.5, (w * n)), rng.uniform(-0.5, 0.5, w * n),
                                 rng.uniform(0.2, 0.3, w * n), rng.uniform(0.05, 0.2, w * n),
                                 rng.uniform(-3, 3, w * n)]).reshape(w, n, 5)
    valid = rng.uniform(size=(w, n)) > 0.2
    targets = np.tile([3.0, 0.0], (w, 1))
    batch = nav.navigation_step(poses, targets, obstacles, valid, G, nav.NavMemory.empty(w))
    for i in range(w):
        one = nav.navigation_step(poses[i:i + 1], targets[i:i + 1], obstacles[i:i + 1],
                                  valid[i:i + 1], G, nav.NavMemory.empty(1))
        assert one.v[0] == pytest.approx(batch.v[i]) and one.w[0] == pytest.approx(batch.w[i])
        assert one.active[0] == batch.active[i] and one.mode[0] == batch.mode[i]


def test_commands_respect_wheel_limits_everywhere():
    rng = np.random.default_rng(3)
    w = 500
    poses = np.column_stack([rng.uniform(-1, 4, w), rng.uniform(-2, 2, w), rng.uniform(-4, 4, w)])
    obstacles = np.tile([[1.5, 0.0, 0.5, 0.05, 0.3], [2.2, 0.4, 0.2, 0.2, 0.0]], (w, 1, 1))
    out = nav.navigation_step(poses, np.tile([3.0, 0.0], (w, 1)), obstacles,
                              np.ones((w, 2), bool), G, nav.NavMemory.empty(w))
    left, right = kinematics.wheel_speeds(out.v, out.w, G.wheel_base)
    assert np.all(np.abs(left) <= G.max_wheel_speed + 1e-12)
    assert np.all(np.abs(right) <= G.max_wheel_speed + 1e-12)
    assert np.all(np.isfinite(out.v)) and np.all(np.isfinite(out.w))


def test_selection_with_robot_inside_an_influence_ellipse():
    # robot inside the influence ellipse, target outside: constrained (it must get out)
    sel = selection.select(np.array([[1.0, 0.0]]), np.array([[3.0, 0.0]]),
                           np.array([[[1.0, 0.1, 0.1, 0.05, 0.0]]]), np.ones((1, 1), bool),
                           G.influence_growth)
    assert sel.active[0] == 0
    # target inside the same influence ellipse as the robot: nothing to avoid
    sel = selection.select(np.array([[1.0, 0.0]]), np.array([[1.05, 0.0]]),
                           np.array([[[1.0, 0.1, 0.1, 0.05, 0.0]]]), np.ones((1, 1), bool),
                           G.influence_growth)
    assert sel.active[0] == -1


def test_robot_inside_an_influence_ellipse_always_has_it_constrained():
    """Why no extra 'danger' rule is needed: from inside an ellipse of influence,
    the segment to a target outside it always crosses its boundary."""
    rng = np.random.default_rng(5)
    obstacle = np.array([1.0, 1.0, 0.3, 0.1, 0.7])
    infl = obstacle + [0, 0, G.influence_growth, G.influence_growth, 0]
    t = rng.uniform(0, 2 * np.pi, 200)
    robots = obstacle[:2] + rng.uniform(0, 0.99, (200, 1)) * np.stack(
        [infl[2] * np.cos(t), infl[3] * np.sin(t)], -1) @ np.array(
        [[np.cos(0.7), np.sin(0.7)], [-np.sin(0.7), np.cos(0.7)]])
    targets = obstacle[:2] + 3.0 * np.stack([np.cos(t + 1), np.sin(t + 1)], -1)
    sel = selection.select(robots, targets, np.tile(obstacle, (200, 1, 1)), np.ones((200, 1), bool),
                           G.influence_growth)
    np.testing.assert_array_equal(sel.active, 0)


def test_paper_rule_keeps_the_direction_across_obstacles_r1_does_not():
    first, second = [[0.2, 1.5, 0.2, 0.2, 0.0]], [[1.0, 3.0, 0.2, 0.2, 0.0]]
    target = np.array([[1.0, 6.0]])
    for switch, expected in ((False, limit_cycle.CLOCKWISE), (True, limit_cycle.COUNTER_CLOCKWISE)):
        gains = NavGains(switch_direction=switch, merge_conflicts=False)
        mem = nav.NavMemory.empty(1)
        step([0.0, 0.0, np.pi / 2], first, mem, target=target, gains=gains)
        assert mem.avoiding[0]
        mem.direction[:] = limit_cycle.CLOCKWISE
        # inside the second one's influence, left of its centre, moving down (-y):
        # that is counter-clockwise round it
        out, _ = step([0.75, 3.0, -np.pi / 2], second, mem, target=target, gains=gains)
        assert out.direction[0] == expected
