"""R14 (``NavGains.close_target``): a target closer than R_R + Margin to an obstacle.

Without R14 such an obstacle stays constrained (its ellipse of influence holds
the target, so every segment to it crosses that ellipse, and R3 takes it when
the robot is near), and the robot circles on its orbit out of reach of the
target. With it the robot goes straight to the target once that way keeps R9's
clearance plus ``selection.APPROACH_SLACK``.
"""
from __future__ import annotations

import numpy as np
import pytest

from ellipse_nav.core import navigator as nav
from ellipse_nav.core import planner, selection
from ellipse_nav.core import simulation as sim
from ellipse_nav.core import world as wd
from ellipse_nav.core.control import NavGains

G = NavGains()
CIRCLE = {'x': 2.0, 'y': 1.5, 'A': 0.1, 'B': 0.1, 'omega': 0.0}
FLAT = {'x': 2.0, 'y': 1.5, 'A': 0.4, 'B': 0.05, 'omega': np.pi / 2}   # flat side to +x


def _world(obstacle: dict, clearance: float) -> wd.World:
    """The robot 1.5 m left of the obstacle, the target ``clearance`` right of its side."""
    side = obstacle['A'] if obstacle['omega'] == 0.0 else obstacle['B']
    return wd.world_from_dict({
        'name': 'close_target', 'arena': [0.0, 3.0, 0.0, 3.0],
        'robot': {'x': 0.5, 'y': 1.5, 'theta': 0.0, 'radius': G.robot_radius},
        'target': {'x': obstacle['x'] + side + clearance, 'y': 1.5,
                   'radius': G.target_radius},
        'obstacles': [obstacle]})


def _run(world: wd.World, gains: NavGains) -> tuple[str, float]:
    """Outcome and the closest the axle centre came to the target [m] (no noise)."""
    res = sim.simulate([world], sim.EllipticMethod(gains, planner.ReplanOptions()),
                       noise=(0.0, 0.0), t_max=60.0, record=True)
    path = res.trace.path(0)[:, :2]
    return str(res.outcome[0]), float(np.min(np.hypot(*(path - world.target[:2]).T)))


def _outcome(world: wd.World, gains: NavGains) -> str:
    return _run(world, gains)[0]


# without R14 the robot comes no closer than 6.0, 8.4 and 7.4 cm to these targets
@pytest.mark.parametrize('obstacle, clearance', [(CIRCLE, 0.065), (FLAT, 0.07), (FLAT, 0.08)])
def test_a_target_near_an_obstacle_is_reached_with_r14_and_not_without(obstacle, clearance):
    world = _world(obstacle, clearance)
    assert _outcome(world, G) == 'reached'
    outcome, closest = _run(world, NavGains(close_target=False))
    assert outcome != 'reached' and closest > G.target_radius


def test_a_target_inside_r9s_reach_stays_out_of_reach():
    # 3 cm from the circle: the robot disc keeps guard_clearance (3 cm), so its
    # centre stays 6.5 cm from the target, more than R_T: R14 must not drive it in
    assert _outcome(_world(CIRCLE, 0.03), G) != 'reached'


def _one(robot, target, obstacles, gains=G):
    obstacles = np.asarray(obstacles, dtype=float)[None]
    return nav.algorithm_1(np.asarray([robot], float), np.asarray([target], float), obstacles,
                           np.ones(obstacles.shape[:2], bool), gains)


def test_the_final_approach_is_taken_only_when_its_way_keeps_the_clearance():
    circle = [2.0, 1.5, 0.1, 0.1, 0.0]
    target = [2.17, 1.5]                                    # 7 cm from the circle
    assert selection.holds_target(np.array([[circle]]), np.ones((1, 1), bool),
                                  np.array([target]), G.influence_growth)[0, 0]
    # beside the target, the way straight to it keeps well over R_R + 4 cm
    assert _one([2.17 + 0.12, 1.52], target, [circle]).active[0] == -1
    assert _one([2.17 + 0.12, 1.52], target, [circle],
                NavGains(close_target=False)).active[0] == 0
    # behind the obstacle the way runs through it: avoid it
    assert _one([1.7, 1.5], target, [circle]).active[0] == 0
    # past the obstacle's top, the chord to the target cuts inside R9's clearance
    assert _one([2.0, 1.5 + 0.1 + 0.12], target, [circle]).active[0] == 0


def test_the_final_approach_keeps_the_other_obstacles_ellipses_of_influence():
    circle = [2.0, 1.5, 0.1, 0.1, 0.0]
    target, robot = [2.17, 1.5], [2.17 + 0.4, 1.5]
    assert _one(robot, target, [circle]).active[0] == -1
    # a second obstacle across the way, 0.1 m off it: its ellipse of influence blocks
    blocker = [2.4, 1.6, 0.05, 0.03, 0.0]
    assert _one(robot, target, [circle, blocker]).active[0] >= 0
    # the same obstacle far from the way changes nothing
    aside = [2.4, 2.4, 0.05, 0.03, 0.0]
    assert _one(robot, target, [circle, aside]).active[0] == -1


def test_a_final_approach_under_way_goes_on_until_its_way_loses_1_cm_more():
    circle = [2.0, 1.5, 0.1, 0.1, 0.0]
    target = [2.17, 1.5]
    # robots 0.15 m from the target whose straight ways keep 11.1, 9.5 and 7.9 cm from
    # the circle: above R_R + guard_clearance + 1 cm (10.5 cm), between it and R_R +
    # guard_clearance - 1 cm (8.5 cm), below both
    for angle, when_new, when_attracted in ((0.5, -1, -1), (1.1, 0, -1), (1.5, 0, 0)):
        robot = [2.17 + 0.15 * np.cos(angle), 1.5 + 0.15 * np.sin(angle)]
        new = nav.algorithm_1(np.array([robot]), np.array([target]), np.array([[circle]]),
                              np.ones((1, 1), bool), G, attracted=np.array([False]))
        kept = nav.algorithm_1(np.array([robot]), np.array([target]), np.array([[circle]]),
                               np.ones((1, 1), bool), G, attracted=np.array([True]))
        assert (new.active[0], kept.active[0]) == (when_new, when_attracted), angle


def test_navigation_step_keeps_the_final_approach_of_a_robot_attracted_at_its_last_step():
    circle = np.array([[[2.0, 1.5, 0.1, 0.1, 0.0]]])
    robot = np.array([[2.17 + 0.15 * np.cos(1.1), 1.5 + 0.15 * np.sin(1.1), np.pi]])
    target, valid = np.array([[2.17, 1.5]]), np.ones((1, 1), bool)
    fresh = nav.NavMemory.empty(1)                 # a fresh memory was not attracted
    assert nav.navigation_step(robot, target, circle, valid, G, fresh).mode[0] \
        == nav.MODE_AVOIDANCE
    assert not fresh.attracted[0]
    on_it = nav.NavMemory.empty(1)
    on_it.attracted[:] = True
    assert nav.navigation_step(robot, target, circle, valid, G, on_it).mode[0] \
        == nav.MODE_ATTRACTION
    assert on_it.attracted[0]                      # the step in attraction is remembered
    on_it.reset()                                  # a stop or a new goal forgets it
    assert not on_it.attracted[0]
    assert nav.navigation_step(robot, target, circle, valid, G, on_it).mode[0] \
        == nav.MODE_AVOIDANCE


def test_r14_changes_nothing_when_no_obstacle_holds_the_target():
    rng = np.random.default_rng(14)
    w, n = 200, 6
    robots = rng.uniform(0.0, 3.0, (w, 2))
    targets = rng.uniform(0.0, 3.0, (w, 2))
    obstacles = np.concatenate([rng.uniform(0.5, 2.5, (w, n, 2)),
                                rng.uniform(0.1, 0.3, (w, n, 1)),
                                rng.uniform(0.03, 0.1, (w, n, 1)),
                                rng.uniform(-np.pi, np.pi, (w, n, 1))], axis=2)
    obstacles[..., 2:4] = np.sort(obstacles[..., 2:4], axis=-1)[..., ::-1]     # A >= B
    valid = np.ones((w, n), bool)
    holds = selection.holds_target(obstacles, valid, targets, G.influence_growth)
    keep = ~holds.any(axis=1)
    assert 20 < keep.sum() < w                              # both kinds are in the sample
    with_r14 = nav.algorithm_1(robots, targets, obstacles, valid, G)
    without = nav.algorithm_1(robots, targets, obstacles, valid, NavGains(close_target=False))
    np.testing.assert_array_equal(with_r14.active[keep], without.active[keep])
    # where R14 acts, it only ever turns avoidance into attraction
    changed = with_r14.active != without.active
    assert np.all(with_r14.active[changed] == -1) and np.all(holds[changed].any(axis=1))


def test_holds_target_is_the_true_distance_with_padding_ignored():
    flat = [0.0, 0.0, 0.4, 0.05, 0.0]
    # 0.11 m above the flat side's middle: within R_R + Margin (0.115) of the obstacle
    valid = np.array([[True, False]])
    obstacles = np.array([[flat, [np.nan] * 5]])
    assert selection.holds_target(obstacles, valid, np.array([[0.0, 0.16]]),
                                  G.influence_growth).tolist() == [[True, False]]
    assert not selection.holds_target(obstacles, valid, np.array([[0.0, 0.17]]),
                                      G.influence_growth).any()
