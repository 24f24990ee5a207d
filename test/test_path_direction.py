"""R13: a robot on an R12 plan orbits the avoided obstacle the way the plan leads."""
import numpy as np
import pytest

from ellipse_nav.core import limit_cycle, navigator as nav, planner
from ellipse_nav.core.control import NavGains
from ellipse_nav.core.geometry import rotate_vectors, to_frame

G = NavGains()
CW, CCW = limit_cycle.CLOCKWISE, limit_cycle.COUNTER_CLOCKWISE


def _rot(omega, v):
    return rotate_vectors(np.asarray(v, float)[None], np.array([omega]))[0]


def _beside(obstacle, gap=0.1):
    """A robot ``gap`` beyond the obstacle's edge on its local -y side, in world coordinates."""
    h, k, a, b, omega = obstacle
    return np.array([h, k]) + _rot(omega, [0.0, -(b + gap)])


def _guided(obstacle, robot, guide, direction=0):
    obstacle = np.asarray(obstacle, float)[None]
    local = to_frame(robot[None], obstacle[:, :2], obstacle[:, 4])
    a, b = obstacle[:, 2] + 0.1, obstacle[:, 3] + 0.1
    return nav.path_direction(local, a, b, G.mu, obstacle[:, 4], np.asarray(guide, float)[None],
                              np.array([direction], np.int8), G.path_direction_hysteresis)[0]


# a = b, elongated, tilted, and orientations either side of +-pi
@pytest.mark.parametrize('obstacle', [[0.0, 0.0, 0.2, 0.2, 0.0], [1.0, -2.0, 0.4, 0.05, 0.0],
                                      [0.3, 0.4, 0.3, 0.1, 1.0],
                                      [0.0, 0.0, 0.3, 0.1, np.pi - 1e-9],
                                      [0.0, 0.0, 0.3, 0.1, -np.pi + 1e-9]])
def test_the_sense_is_the_one_the_plan_moves_in(obstacle):
    robot = _beside(obstacle)
    along = _rot(obstacle[4], [1.0, 0.0])          # along the local x axis, below the centre
    # moving +x on the -y side of a centre is turning counter-clockwise round it
    assert _guided(obstacle, robot, 0.4 * along, direction=CW) == CCW
    assert _guided(obstacle, robot, -0.4 * along, direction=CCW) == CW


def test_without_a_plan_or_a_clear_sense_the_direction_is_kept():
    circle = [0.0, 0.0, 0.2, 0.2, 0.0]
    robot = _beside(circle)
    assert _guided(circle, robot, [np.nan, np.nan], direction=CW) == CW
    # straight away from a circle's centre both senses are as good: nothing changes
    for kept in (CW, CCW):
        assert _guided(circle, robot, [0.0, -0.4], direction=kept) == kept


def _avoiding(obstacle, robot, heading, direction, locked=0.0):
    memory = nav.NavMemory.empty(1)
    memory.avoiding[:], memory.direction[:] = True, direction
    memory.obstacle_xy[:], memory.active_xy[:] = obstacle[:2], obstacle[:2]
    memory.obstacle[:], memory.locked[:] = obstacle, locked
    return memory, np.array([[*robot, heading]])


@pytest.mark.parametrize('gains, expected', [(G, CCW), (NavGains(path_direction=False), CW)])
def test_the_step_turns_the_remembered_sense_onto_the_plan(gains, expected):
    obstacle = np.array([1.0, 0.0, 0.3, 0.1, 0.0])
    robot = _beside(obstacle, gap=0.06)            # inside the ellipse of influence
    memory, pose = _avoiding(obstacle, robot, 0.0, CW)
    sub_target = robot + [0.4, 0.0]                # the plan runs on, east, under the obstacle
    out = nav.navigation_step(pose, sub_target[None], obstacle[None, None], np.ones((1, 1), bool),
                              gains, memory, dt=0.02, guide=(sub_target - robot)[None])
    assert out.mode[0] == nav.MODE_AVOIDANCE
    assert out.direction[0] == expected
    # the heading it is given leads east with the plan, west (back) without it
    assert np.sign(np.cos(out.theta_d[0])) == (1 if expected == CCW else -1)


def test_r10_turning_a_held_robot_round_comes_first():
    obstacle = np.array([1.0, 0.0, 0.3, 0.1, 0.0])
    robot = _beside(obstacle, gap=0.06)
    memory, pose = _avoiding(obstacle, robot, 0.0, CW, locked=0.5)
    sub_target = robot + [0.4, 0.0]
    out = nav.navigation_step(pose, sub_target[None], obstacle[None, None], np.ones((1, 1), bool),
                              G, memory, dt=0.02, guide=(sub_target - robot)[None])
    assert out.direction[0] == CW


def test_on_a_wall_the_plan_comes_before_the_run_to_its_middle():
    wall = nav.arena_walls(np.array([0.0, 5.0, 0.0, 5.0]))[1]         # the top side
    robot = np.array([3.0, 4.92])                  # east of its middle, 8 cm below it
    memory, pose = _avoiding(wall, robot, 0.0, 0)
    valid = np.ones((1, 1), bool)
    east = robot + [0.4, 0.0]
    planned = nav.navigation_step(pose, east[None], wall[None, None], valid, G, memory,
                                  dt=0.02, guide=(east - robot)[None])
    memory, _ = _avoiding(wall, robot, 0.0, 0)
    r4 = nav.navigation_step(pose, east[None], wall[None, None], valid, G, memory, dt=0.02)
    assert planned.mode[0] == r4.mode[0] == nav.MODE_AVOIDANCE
    # below the wall's centre, west (R4: to the middle) is clockwise, east counter-clockwise
    assert r4.direction[0] == CW and planned.direction[0] == CCW
    assert np.cos(planned.theta_d[0]) > np.cos(r4.theta_d[0])   # a heading nearer east


def test_guides_are_the_way_to_the_sub_target_on_a_plan_only():
    rp = planner.Replanner(3, planner.ReplanOptions(), G.robot_radius)
    pose = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 0.0]])
    rp._start(1, np.array([[1.0, 1.0], [1.5, 1.0], [2.0, 1.0]]), 0.0)
    subs = rp.sub_targets(pose, np.full((3, 2), 3.0), np.zeros((3, 0, 5)),
                          np.zeros((3, 0), bool), 0.02)
    guide = rp.guides(pose, subs)
    assert np.isnan(guide[[0, 2]]).all()
    np.testing.assert_allclose(guide[1], [0.4, 0.0])


def _wall_step(robot, gains, guided=True, in_use=CW):
    wall = nav.arena_walls(np.array([0.0, 5.0, 0.0, 5.0]))[1]         # the top side
    memory, pose = _avoiding(wall, robot, 0.0, in_use)
    east = robot + [0.4, 0.0]
    return nav.navigation_step(pose, east[None], wall[None, None], np.ones((1, 1), bool), gains,
                               memory, dt=0.02, guide=(east - robot)[None] if guided else None)


def test_a_sense_that_leads_nearly_as_close_to_the_plan_is_kept():
    robot = np.array([4.0, 4.92])                  # near the wall's east end: both senses lead east
    r4 = _wall_step(robot, G, guided=False)
    kept = _wall_step(robot, G)
    eager = _wall_step(robot, NavGains(path_direction_hysteresis=0.0))
    assert r4.direction[0] == kept.direction[0] == CW and eager.direction[0] == CCW
    assert np.cos(r4.theta_d[0]) > 0.9 and np.cos(eager.theta_d[0]) > 0.9   # east, either way


@pytest.mark.parametrize('hysteresis', [0.0, 1.0, 1.99])
@pytest.mark.parametrize('degrees', [0.0, 45.0, 75.0, 89.9])
def test_the_other_sense_must_lead_by_more_than_the_hysteresis(hysteresis, degrees):
    obstacle = np.array([[0.0, 0.0, 0.3, 0.1, 0.3]])
    robot = _beside(obstacle[0])                   # on the orbit below: the two fields are opposite
    angle = np.radians(degrees)                    # the plan's way, this far off the tangent
    guide = 0.4 * _rot(0.3, [np.cos(angle), -np.sin(angle)])
    local = to_frame(robot[None], obstacle[:, :2], obstacle[:, 4])
    got = nav.path_direction(local, obstacle[:, 2] + 0.1, obstacle[:, 3] + 0.1, G.mu,
                             obstacle[:, 4], guide[None], np.array([CW], np.int8), hysteresis)[0]
    lead = 2.0 * np.cos(angle)                     # cos(angle) - cos(pi - angle)
    assert got == (CCW if lead > max(hysteresis, 1e-3) else CW)


def test_without_a_sense_in_use_the_better_one_is_taken():
    obstacle = [0.0, 0.0, 0.3, 0.1, 0.0]
    robot = _beside(obstacle)
    guide = 0.4 * _rot(0.0, [np.cos(np.radians(80)), -np.sin(np.radians(80))])
    assert _guided(obstacle, robot, guide, direction=0) == CCW


def test_rows_without_a_plan_keep_their_sense_beside_rows_that_switch():
    # a = b, an ellipse tilted either side of +-pi, and one row without a plan
    obstacles = np.array([[0.0, 0.0, 0.2, 0.2, 0.0], [0.0, 0.0, 0.3, 0.1, np.pi - 1e-9],
                          [0.0, 0.0, 0.3, 0.1, -np.pi + 1e-9], [0.0, 0.0, 0.3, 0.1, 0.5]])
    robots = np.array([_beside(o) for o in obstacles])
    tangent = np.array([_rot(o[4], [0.4, 0.0]) for o in obstacles])   # CCW on the -y side
    guide = tangent.copy()
    guide[3] = np.nan
    local = to_frame(robots, obstacles[:, :2], obstacles[:, 4])
    got = nav.path_direction(local, obstacles[:, 2] + 0.1, obstacles[:, 3] + 0.1, G.mu,
                             obstacles[:, 4], guide, np.array([CW, CW, 0, CW], np.int8),
                             G.path_direction_hysteresis)
    np.testing.assert_array_equal(got, [CCW, CCW, CCW, CW])
    never = nav.path_direction(local, obstacles[:, 2] + 0.1, obstacles[:, 3] + 0.1, G.mu,
                               obstacles[:, 4], guide, np.array([CW, CW, CW, CW], np.int8), 2.0)
    np.testing.assert_array_equal(never, [CW, CW, CW, CW])
