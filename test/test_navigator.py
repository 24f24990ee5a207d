"""Algorithm 1 (selection) and the whole navigation step."""
import numpy as np
import pytest

from ellipse_nav.core import ellipse, kinematics, limit_cycle, navigator as nav, selection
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
                 wall_direction=False, true_clearance=False, slow_turns=False)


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


NAV_FIELDS = ('v', 'w', 'mode', 'active', 'direction', 'repulsive', 'v1', 'v2', 'theta_d',
              'limit_cycle')


def _steps_as_alone(gains, pose, target, obstacles, steps=80, dt=0.02):
    """Step a batch and each robot alone; assert the same bits; return per-step flags.

    Returns ``(mixed, reruns)``: steps whose batch had robots in avoidance and
    in attraction both, and batch steps where R8 ran Algorithm 2 a second time.
    """
    w = pose.shape[0]
    valid = np.ones(obstacles.shape[:2], bool)
    memory, alone = nav.NavMemory.empty(w), [nav.NavMemory.empty(1) for _ in range(w)]
    calls = []
    original = nav.avoidance_command

    def counted(*args, **kwargs):
        calls.append(args[0].shape[0])
        return original(*args, **kwargs)
    mixed = reruns = 0
    for _ in range(steps):
        calls.clear()
        nav.avoidance_command = counted
        try:
            out = nav.navigation_step(pose, target, obstacles, valid, gains, memory, dt=dt)
        finally:
            nav.avoidance_command = original
        avoiding = int((out.mode == nav.MODE_AVOIDANCE).sum())
        mixed += 0 < avoiding < w
        reruns += len(calls) > 1
        for i in range(w):
            one = nav.navigation_step(pose[i:i + 1], target[i:i + 1], obstacles[i:i + 1],
                                      valid[i:i + 1], gains, alone[i], dt=dt)
            for name in NAV_FIELDS:
                np.testing.assert_array_equal(getattr(one, name)[0], getattr(out, name)[i],
                                              err_msg=name)
            for name in ('direction', 'avoiding', 'obstacle', 'held', 'locked'):
                np.testing.assert_array_equal(getattr(alone[i], name)[0],
                                              getattr(memory, name)[i], err_msg=name)
        pose = kinematics.integrate(pose, out.v, out.w, dt)
    return mixed, reruns


@pytest.mark.parametrize('wall_side', [False, True])
def test_a_mixed_batch_steps_each_robot_exactly_as_alone(wall_side):
    """Robots in attraction next to robots in avoidance: the same bits as each alone, always."""
    rng = np.random.default_rng(11)
    w, n = 8, 6
    pose = np.column_stack([rng.uniform(0.0, 0.5, w), rng.uniform(-0.8, 0.8, w),
                            rng.uniform(-np.pi, np.pi, w)])
    obstacles = np.column_stack([rng.uniform(1.0, 2.5, w * n), rng.uniform(-1.0, 1.0, w * n),
                                 rng.uniform(0.1, 0.3, w * n), rng.uniform(0.05, 0.1, w * n),
                                 rng.uniform(-3, 3, w * n)]).reshape(w, n, 5)
    # rooms whose bottom wall is near some obstacles, each at a distance of its own
    arena = np.column_stack([np.full(w, -0.5), np.full(w, 3.5), -1.15 - rng.uniform(0, 0.15, w),
                             np.full(w, 1.3)])
    obstacles = np.concatenate([obstacles, nav.arena_walls(arena)], axis=1)
    target = np.tile([3.0, 0.0], (w, 1))
    mixed, _ = _steps_as_alone(NavGains(wall_side=wall_side), pose, target, obstacles)
    assert mixed > 40                  # most steps had both kinds of robot in the batch


def test_r8s_second_run_in_a_mixed_batch_is_each_robots_own():
    # a disc 0.15 m above the bottom wall (a gap R8 avoids), every other robot in attraction
    w = 8
    arena = np.tile([-0.5, 3.5, -1.0, 1.3], (w, 1))
    disc = np.tile([1.5, -0.73, 0.12, 0.12, 0.0], (w, 1, 1))
    obstacles = np.concatenate([disc, nav.arena_walls(arena)], axis=1)
    pose = np.column_stack([np.full(w, 0.5), -0.73 - np.linspace(0.01, 0.06, w), np.zeros(w)])
    target = np.column_stack([np.full(w, 3.0), pose[:, 1]])
    target[::2] = pose[::2, :2] + [0.1, 0.0]          # near targets, nothing in the way
    mixed, reruns = _steps_as_alone(NavGains(wall_side=True), pose, target, obstacles, 60)
    assert mixed == 60 and reruns >= 1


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


# ------------------------------------------------------------------ speed shortcuts, R3, R4, R5

def _dense_distance(e, p, n=20000):
    """Distance point -> ellipse boundary by dense sampling (independent of Eberly)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.hypot(*(ellipse.points_on(e, t) - p).T).min()


def test_lower_bound_never_exceeds_the_true_distance_outside():
    rng = np.random.default_rng(11)
    for _ in range(40):
        a = rng.uniform(0.05, 2.0)
        e = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), a, a * rng.uniform(0.02, 1.0),
                      rng.uniform(-np.pi, np.pi)])
        p = rng.uniform(-3, 3, 2)
        if ellipse.implicit(e, p) <= 1.0:
            continue
        assert selection.lower_bound(e, p) <= _dense_distance(e, p) + 1e-9


@pytest.mark.parametrize('handover', [None, 0.125])
def test_selection_shortcut_picks_what_the_full_computation_picks(handover):
    """Lower bounds and the n_exact shortcut must not change Algorithm 1's choice."""
    rng = np.random.default_rng(7)
    w, n = 300, 44
    a = rng.uniform(0.1, 0.4, (w, n))
    obstacles = np.stack([rng.uniform(0, 5, (w, n)), rng.uniform(0, 5, (w, n)), a,
                          a * rng.uniform(0.2, 1, (w, n)), rng.uniform(-np.pi, np.pi, (w, n))], -1)
    valid = rng.uniform(size=(w, n)) < 0.9
    robot, target = rng.uniform(0, 5, (w, 2)), rng.uniform(0, 5, (w, 2))
    sel = selection.select(robot, target, obstacles, valid, G.influence_growth, handover)
    infl = ellipse.inflate(obstacles, G.influence_growth)
    crossing = ellipse.segment_intersects(infl, robot[:, None], target[:, None]) & valid
    d = ellipse.distance_only(obstacles, robot[:, None])
    cand = crossing | (valid & (d < handover)) if handover else crossing
    expected = np.where(cand.any(1), np.argmin(np.where(cand, d, np.inf), 1), -1)
    np.testing.assert_array_equal(sel.active, expected)
    assert (sel.active >= 0).sum() > 100       # the case is exercised


def test_handover_takes_an_obstacle_the_robot_touches_outside_its_influence_ellipse():
    # flat obstacle: between its vertices the grown ellipse passes closer than R_R + Margin
    obstacle = np.array([0.0, 0.0, 0.4, 0.05, 0.0])
    robot, target = np.array([0.3, 0.14]), np.array([[0.3, 3.0]])
    infl = ellipse.inflate(obstacle, G.influence_growth)
    assert ellipse.implicit(infl, robot) > 1.0                     # outside the ellipse of influence
    assert _dense_distance(obstacle, robot) < G.handover_distance   # but closer than R_R + Margin
    paper, _ = step([*robot, np.pi / 2], [obstacle], target=target, gains=NavGains(handover=False))
    assert paper.mode[0] == nav.MODE_ATTRACTION
    r3, _ = step([*robot, np.pi / 2], [obstacle], target=target)
    assert r3.mode[0] == nav.MODE_AVOIDANCE and r3.active[0] == 0


@pytest.mark.parametrize('wall', list(nav.arena_walls(np.array([0.0, 2.0, 0.0, 2.0]))))
def test_wall_direction_moves_towards_the_middle_of_the_wall(wall):
    rng = np.random.default_rng(2)
    from ellipse_nav.core.geometry import to_frame
    for _ in range(20):
        p = rng.uniform(0.05, 1.95, (1, 2))
        d = nav.wall_direction(p, wall[None])
        local = to_frame(p, wall[None, :2], wall[None, 4])
        vel = limit_cycle.field(local, wall[2], wall[3], d, 0.0)      # pure rotation
        assert np.sign(vel[0, 0]) == -np.sign(local[0, 0])


def test_walls_keep_a_robot_in_the_arena_at_a_corner():
    """Failure (b): at a corner the two walls' orbits used to hand the robot out."""
    from ellipse_nav.core import simulation as sim
    from ellipse_nav.core.world import World
    world = World(name='corner', arena=np.array([0.0, 2.0, 0.0, 2.0]),
                  robot=np.array([1.0, 1.0, -np.pi / 2]), robot_radius=0.065,
                  target=np.array([1.0, 1.9]), target_radius=0.05,
                  obstacles=np.array([[1.0, 1.5, 0.3, 0.2, 0.0]]), velocities=np.zeros((1, 2)))
    res = sim.simulate([world], sim.EllipticMethod(G), seed=0, record=True, t_max=25.0)
    path = res.trace.path(0)
    assert res.outcome[0] != 'left_arena'
    margin = G.robot_radius - 0.01
    assert path[:, 0].min() > margin and path[:, 0].max() < 2.0 - margin
    assert path[:, 1].min() > margin and path[:, 1].max() < 2.0 - margin


@pytest.mark.parametrize('e', [[0.0, 0.0, 0.4, 0.05, 0.0], [1.0, -1.0, 0.3, 0.1, 2.0],
                               [0.0, 0.0, 0.2, 0.2, 0.0], [0.0, 0.0, 0.8, 0.05, 1.57]])
def test_true_clearance_growth_keeps_the_clearance_all_round(e):
    e = np.array(e)
    s = nav.clearance_growth(e[None], G.influence_growth)[0]
    grown = e + [0, 0, s, s, 0]
    t = np.linspace(0, 2 * np.pi, 721, endpoint=False)
    pts = ellipse.points_on(grown, t)
    d = min(_dense_distance(e, q, 4000) for q in pts[::3])
    # survey obstacles (A / B <= 8) within 1 mm; A / B = 16 within 5 mm
    assert d == pytest.approx(G.influence_growth, abs=1e-3 if e[2] <= 8 * e[3] else 5e-3)
    if e[2] == e[3]:
        assert s == pytest.approx(G.influence_growth)


def test_slow_turns_slow_down_only_with_a_large_heading_error():
    obstacle = [[1.5, 0.05, 0.3, 0.1, 0.0]]
    slow = NavGains(slow_turns=True)
    first, _ = step([0.8, 0.0, 0.0], obstacle)
    theta_d = first.theta_d[0]
    aligned, _ = step([0.8, 0.0, theta_d], obstacle, gains=slow)
    paper, _ = step([0.8, 0.0, theta_d], obstacle, gains=NavGains(slow_turns=False))
    assert aligned.mode[0] == nav.MODE_AVOIDANCE
    assert aligned.v[0] == pytest.approx(paper.v[0], rel=1e-3)
    across, _ = step([0.8, 0.0, theta_d + np.pi / 2], obstacle, gains=slow)
    assert across.mode[0] == nav.MODE_AVOIDANCE
    assert 0.0 < across.v[0] <= slow.slow_turn_floor * slow.v_nominal + 1e-9


@pytest.mark.parametrize('robot', [[0.7, 0.3], [1.3, 0.3], [1.0, 0.6]])
def test_wall_side_direction_leads_away_from_a_wall_the_obstacle_nearly_touches(robot):
    walls = nav.arena_walls(np.array([0.0, 2.0, 0.0, 2.0]))
    obstacle = np.array([1.0, 0.3, 0.2, 0.15, 0.0])            # 0.15 m above the bottom wall
    obstacles = np.concatenate([obstacle[None], walls])[None]
    robot = np.array([robot])
    d = nav.away_from_walls(robot, obstacle[None], obstacles, np.ones((1, 5), bool), G)
    r = robot[0] - obstacle[:2]
    if abs(r[0]) < 1e-9:                 # straight above: radial to the wall, no preference
        assert d[0] == 0
        return
    velocity = d[0] * np.array([r[1], -r[0]])       # rotation of the field (circle frame)
    assert d[0] != 0 and velocity[1] > 0.0           # upwards, away from the bottom wall


GUARDED = NavGains(guard=True)
FREE = NavGains(guard=False)
DISC = [0.5, 0.0, 0.2, 0.2, 0.0]       # a circle: its outward normal is the radius


def _closing_limit(clearance, gains=GUARDED):
    return gains.guard_rate * max(clearance - gains.guard_clearance, 0.0)


def test_guard_is_on_by_default():
    assert NavGains().guard


@pytest.mark.parametrize('heading', [0.0, 0.3, -0.3])
def test_guard_stops_closing_below_its_clearance_and_leaves_the_turn(heading):
    # robot disc 2 cm from the circle (below guard_clearance), heading into it
    pose = [0.5 - 0.2 - G.robot_radius - 0.02, 0.0, heading]
    free, _ = step(pose, [DISC], gains=FREE)
    guarded, _ = step(pose, [DISC], gains=GUARDED)
    assert free.v[0] > 0.0
    assert guarded.v[0] == 0.0
    assert guarded.w[0] == pytest.approx(free.w[0])     # the nominal controller still turns it


@pytest.mark.parametrize('clearance', [0.04, 0.06, 0.09])
def test_guard_limits_the_closing_speed_to_the_barrier(clearance):
    pose = [0.5 - 0.2 - G.robot_radius - clearance, 0.0, 0.0]      # straight at the disc
    free, _ = step(pose, [DISC], gains=FREE)
    guarded, _ = step(pose, [DISC], gains=GUARDED)
    limit = _closing_limit(clearance)
    assert guarded.v[0] == pytest.approx(min(free.v[0], limit), rel=1e-9, abs=1e-12)
    if free.v[0] > limit:
        assert guarded.v[0] < free.v[0]


def test_guard_keeps_a_robot_driven_straight_at_an_obstacle_above_its_clearance():
    pose = np.array([[0.5 - 0.2 - G.robot_radius - 0.3, 0.0, 0.0]])
    v_cmd, w_cmd = np.array([G.max_wheel_speed]), np.array([0.0])
    clearances = []
    for _ in range(400):                                # 8 s at full speed into the disc
        c = 0.5 - pose[0, 0] - 0.2 - G.robot_radius
        clearances.append(c)
        v, w = nav.guard_command(pose, v_cmd, w_cmd, np.array([[DISC]]),
                                 np.array([[c + G.robot_radius]]), GUARDED)
        pose = kinematics.integrate(pose, v, w, 0.02)
    assert min(clearances) >= GUARDED.guard_clearance - 1e-9
    assert clearances[-1] < GUARDED.guard_clearance + 0.002   # it did get there


def test_guard_wraps_the_heading_and_guards_each_robot_of_a_batch():
    x = 0.5 + 0.2 + G.robot_radius + 0.02          # 2 cm right of the disc
    poses = np.array([[x, 0.0, np.pi - 0.3],        # heading into it, just below +pi
                      [x, 0.0, -np.pi + 0.3],       # heading into it, just above -pi
                      [x, 0.0, 0.3 + 2 * np.pi],    # heading away, theta beyond 2 pi
                      [x + 0.3, 0.0, np.pi]])       # heading into it but 32 cm away
    obstacles = np.broadcast_to(np.array(DISC), (4, 1, 5))
    out = nav.navigation_step(poses, np.tile([[-3.0, 0.0]], (4, 1)), obstacles,
                              np.ones((4, 1), bool), GUARDED, nav.NavMemory.empty(4))
    free = nav.navigation_step(poses, np.tile([[-3.0, 0.0]], (4, 1)), obstacles,
                               np.ones((4, 1), bool), FREE, nav.NavMemory.empty(4))
    assert out.v[0] == 0.0 and out.v[1] == 0.0
    np.testing.assert_allclose(out.w, free.w)
    np.testing.assert_allclose(out.v[2:], free.v[2:])


@pytest.mark.parametrize('gap', [0.029, 0.031])
def test_guard_checks_the_exact_distance_not_the_selections_bound(gap):
    # Algorithm 1 hands over lower bounds for obstacles it did not rank (here: 0, valid);
    # they only nominate obstacles, the exact Eberly distance decides
    flat = np.array([[[0.5, 0.0, 0.4, 0.05, np.pi / 2]]])   # flat ellipse along y
    pose = np.array([[0.5 - 0.05 - G.robot_radius - gap, 0.0, 0.3]])   # facing its flat side
    v, w = nav.guard_command(pose, np.array([0.2]), np.array([0.1]), flat, np.zeros((1, 1)),
                             GUARDED)
    closing = v[0] * np.cos(0.3)
    assert closing == pytest.approx(_closing_limit(gap), abs=1e-12)
    assert (v[0] == 0.0) == (gap < GUARDED.guard_clearance)
    assert w[0] == 0.1


def test_guard_follows_the_motion_when_reversing():
    pose = np.array([[0.5 - 0.2 - G.robot_radius - 0.02, 0.0, np.pi]])   # back to the disc
    into = nav.guard_command(pose, np.array([-0.1]), np.array([0.0]),
                             np.array([[DISC]]), np.zeros((1, 1)), GUARDED)
    away = nav.guard_command(pose, np.array([0.1]), np.array([0.0]),
                             np.array([[DISC]]), np.zeros((1, 1)), GUARDED)
    assert into[0][0] == 0.0                             # reversing into it: stopped
    assert away[0][0] == 0.1 and away[1][0] == 0.0       # driving away: unchanged


def test_guard_takes_the_tightest_of_several_close_obstacles():
    # two discs ahead, left and right; the robot closes on both, the nearer one binds
    discs = np.array([[[0.0, 0.3, 0.2, 0.2, 0.0], [0.6, 0.3, 0.2, 0.2, 0.0]]])
    pose = np.array([[0.28, 0.05, np.pi / 2]])
    limits = []
    for h, k in discs[0, :, :2]:
        r = np.array([0.28 - h, 0.05 - k])
        clearance = np.hypot(*r) - 0.2 - G.robot_radius
        inward = -r[1] / np.hypot(*r)               # -(n . heading) per unit speed
        limits.append(_closing_limit(clearance) / inward)
    v, _ = nav.guard_command(pose, np.array([0.4]), np.array([0.0]), discs, np.zeros((1, 2)),
                             GUARDED)
    assert limits[0] < limits[1] < 0.4             # both bind alone, the left one more
    assert v[0] == pytest.approx(limits[0], rel=1e-9)


def test_guard_holds_a_robot_inside_an_obstacle():
    pose = [0.5 - 0.15, 0.0, np.pi - 0.3]           # centre inside the disc, heading to its edge
    out, _ = step(pose, [DISC], gains=GUARDED)
    assert out.v[0] == pytest.approx(step(pose, [DISC], gains=FREE)[0].v[0])   # moving out: free
    pose = [0.5 - 0.15, 0.0, 0.3]                   # inside, heading deeper
    out, _ = step(pose, [DISC], gains=GUARDED)
    assert out.v[0] == 0.0


@pytest.mark.parametrize('pose', [
    [0.5 - 0.2 - G.robot_radius - 0.02, 0.0, np.pi],        # close, heading away
    [0.5 - 0.2 - G.robot_radius - 0.02, 0.0, np.pi / 2],    # close, along the tangent
    [0.5 - 0.2 - G.robot_radius - 0.25, 0.0, 0.0],          # heading at it, far yet
])
def test_guard_leaves_other_commands_alone(pose):
    free, _ = step(pose, [DISC], gains=FREE)
    guarded, _ = step(pose, [DISC], gains=GUARDED)
    assert guarded.v[0] == pytest.approx(free.v[0]) and guarded.w[0] == pytest.approx(free.w[0])


def test_guard_with_no_obstacles_changes_nothing():
    out, _ = step([0.0, 0.0, 0.0], np.zeros((0, 5)), gains=GUARDED)
    free, _ = step([0.0, 0.0, 0.0], np.zeros((0, 5)), gains=FREE)
    assert out.v[0] == pytest.approx(free.v[0]) and out.w[0] == pytest.approx(free.w[0])


def _cluttered(rng, w, n):
    """Worlds of ``n`` obstacles in a 3 m square, many closer than 2 (R_R + Margin)."""
    a = rng.uniform(0.05, 0.25, (w, n))
    return np.stack([rng.uniform(0.4, 2.6, (w, n)), rng.uniform(0.4, 2.6, (w, n)), a,
                     a * rng.uniform(0.15, 1.0, (w, n)), rng.uniform(-np.pi, np.pi, (w, n))], -1)


def _fields(out):
    return (out.v, out.w, out.mode, out.active, out.direction, out.repulsive, out.v1, out.v2,
            out.theta_d, out.limit_cycle)


@pytest.mark.parametrize('gains', [G, NavGains(true_clearance=False), NavGains(merge_conflicts=False),
                                   NavGains(guard=False)], ids=['default', 'no_r5', 'no_r2', 'no_r9'])
def test_obstacle_cache_gives_the_same_steps(gains):
    rng = np.random.default_rng(21)
    w, n = 60, 40
    obstacles = _cluttered(rng, w, n)
    valid = rng.uniform(size=(w, n)) < 0.9
    poses = np.column_stack([rng.uniform(0, 3, w), rng.uniform(0, 3, w), rng.uniform(-4, 4, w)])
    targets = rng.uniform(0, 3, (w, 2))
    cache = nav.ObstacleCache(obstacles, valid, gains)
    mem_a, mem_b = nav.NavMemory.empty(w), nav.NavMemory.empty(w)
    merged = 0
    for _ in range(3):          # a few steps, so the direction memory takes part too
        a = nav.navigation_step(poses, targets, obstacles, valid, gains, mem_a)
        b = nav.navigation_step(poses, targets, obstacles, valid, gains, mem_b, cache)
        for x, y in zip(_fields(a), _fields(b)):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(mem_a.obstacle, mem_b.obstacle)
        centre = a.limit_cycle[:, None, :2]
        merged += int(np.sum(np.isfinite(centre[:, 0, 0])
                             & (np.abs(centre - obstacles[..., :2]).sum(-1).min(-1) > 1e-9)))
        poses = kinematics.integrate(poses, a.v, a.w, 0.05)
    if gains.merge_conflicts:
        assert merged > 0         # R2's virtual ellipses were exercised


def test_obstacle_cache_drives_a_robot_like_the_plain_step():
    rng = np.random.default_rng(22)
    obstacles = _cluttered(rng, 1, 40)
    valid = np.ones((1, 40), bool)
    cache = nav.ObstacleCache(obstacles, valid, G)
    target = np.array([[2.9, 2.9]])
    pose_a = pose_b = np.array([[0.1, 0.1, 0.7]])
    mem_a, mem_b = nav.NavMemory.empty(1), nav.NavMemory.empty(1)
    for _ in range(1500):
        a = nav.navigation_step(pose_a, target, obstacles, valid, G, mem_a)
        b = nav.navigation_step(pose_b, target, obstacles, valid, G, mem_b, cache)
        assert (a.v[0], a.w[0], a.mode[0]) == (b.v[0], b.w[0], b.mode[0])
        if a.mode[0] == nav.MODE_REACHED:
            break
        pose_a = kinematics.integrate(pose_a, a.v, a.w, 0.02)
        pose_b = kinematics.integrate(pose_b, b.v, b.w, 0.02)
    assert np.array_equal(pose_a, pose_b)


@pytest.mark.parametrize('n', [0, 1])
def test_obstacle_cache_with_no_or_one_obstacle(n):
    obstacles = np.tile([1.5, 0.0, 0.3, 0.1, 0.2], (1, n, 1))
    valid = np.ones((1, n), bool)
    pose = np.array([[0.0, 0.05, 0.0]])
    a = nav.navigation_step(pose, TARGET, obstacles, valid, G, nav.NavMemory.empty(1))
    b = nav.navigation_step(pose, TARGET, obstacles, valid, G, nav.NavMemory.empty(1),
                            nav.ObstacleCache(obstacles, valid, G))
    assert (a.v[0], a.w[0], a.mode[0]) == (b.v[0], b.w[0], b.mode[0])
    assert a.mode[0] == (nav.MODE_AVOIDANCE if n else nav.MODE_ATTRACTION)


def test_obstacle_cache_refuses_other_obstacles_or_gains():
    rng = np.random.default_rng(23)
    obstacles = _cluttered(rng, 1, 5)
    valid = np.ones((1, 5), bool)
    cache = nav.ObstacleCache(obstacles, valid, G)
    pose, target = np.array([[0.1, 0.1, 0.0]]), np.array([[2.9, 2.9]])
    moved = obstacles.copy()
    moved[0, 2, 0] += 0.01
    with pytest.raises(ValueError, match='ObstacleCache'):
        nav.navigation_step(pose, target, moved, valid, G, nav.NavMemory.empty(1), cache)
    with pytest.raises(ValueError, match='ObstacleCache'):
        nav.navigation_step(pose, target, obstacles, valid, NavGains(margin=G.margin + 0.01),
                            nav.NavMemory.empty(1), cache)
    # gains the obstacle work does not depend on are fine
    nav.navigation_step(pose, target, obstacles, valid, NavGains(mu=G.mu + 1.0),
                        nav.NavMemory.empty(1), cache)


# ------------------------------------------------------------------ R10: escape from a wedge
ESCAPE = NavGains(escape_time=0.3, escape_scale=0.25)


def _escape(direction, v_command, v_guarded, memory, in_avoidance=True, dt=0.1):
    n = memory.held.shape[0]
    return nav.escape_direction(np.full(n, direction, np.int8), np.full(n, v_command),
                                np.full(n, v_guarded), np.full(n, in_avoidance), dt, ESCAPE,
                                memory)


def test_escape_reverses_the_direction_after_escape_time_held():
    memory = nav.NavMemory.empty(1)
    for _ in range(2):            # 0.1 s, 0.2 s held: not yet
        direction, flipped = _escape(1, 0.2, 0.01, memory)
        assert direction[0] == 1 and not flipped[0]
    direction, flipped = _escape(1, 0.2, 0.01, memory)      # 0.3 s
    assert direction[0] == -1 and flipped[0]
    assert memory.held[0] == 0.0                              # counting starts again


@pytest.mark.parametrize('v_guarded, in_avoidance', [(0.06, True), (0.01, False)])
def test_escape_restarts_its_count_when_let_through_or_not_avoiding(v_guarded, in_avoidance):
    memory = nav.NavMemory.empty(1)
    _escape(-1, 0.2, 0.01, memory)
    _escape(-1, 0.2, 0.01, memory)
    _escape(-1, 0.2, v_guarded, memory, in_avoidance)        # 0.06 > 0.25 * 0.2: let through
    assert memory.held[0] == 0.0
    direction, flipped = _escape(-1, 0.2, 0.01, memory)
    assert direction[0] == -1 and not flipped[0]


def test_escape_counts_each_robot_of_a_batch_on_its_own():
    memory = nav.NavMemory.empty(3)
    memory.held[:] = [0.25, 0.0, 0.25]
    direction, flipped = nav.escape_direction(
        np.array([1, -1, -1], np.int8), np.full(3, 0.2), np.array([0.0, 0.0, 0.2]),
        np.ones(3, bool), 0.1, ESCAPE, memory)
    assert direction.tolist() == [-1, -1, -1]
    assert flipped.tolist() == [True, False, False]
    assert memory.held == pytest.approx([0.0, 0.1, 0.0])


def _wedge_selection(locked):
    # robot between two circles, slightly closer to circle 0; circle 1 was avoided before
    obstacles = np.array([[[0.5, 0.33, 0.3, 0.3, 0.0], [0.5, -0.33, 0.3, 0.3, 0.0]]])
    robot = np.array([[0.2, 0.01]])
    valid = np.ones((1, 2), bool)
    sel = selection.select(robot, np.array([[2.0, 0.0]]), obstacles, valid, G.influence_growth,
                           G.handover_distance)
    memory = nav.NavMemory.empty(1)
    memory.avoiding[:] = True
    memory.active_xy[:] = [0.5, -0.33]
    memory.locked[:] = locked
    return sel, nav.keep_avoided(robot, obstacles, valid, sel, G, memory)


def test_after_a_reversal_the_avoided_obstacle_is_kept_though_another_is_closer():
    sel, kept = _wedge_selection(locked=0.5)
    assert sel.active[0] == 0
    assert kept.active[0] == 1
    assert kept.distance[0, 1] == pytest.approx(
        ellipse.distance_only(np.array([0.5, -0.33, 0.3, 0.3, 0.0]), np.array([0.2, 0.01])))


def test_without_a_reversal_algorithm_1_chooses_as_before():
    sel, kept = _wedge_selection(locked=0.0)
    assert kept.active[0] == sel.active[0] == 0


def test_a_kept_obstacle_must_still_be_a_candidate():
    obstacles = np.array([[[0.5, 0.0, 0.2, 0.2, 0.0], [0.5, -2.0, 0.2, 0.2, 0.0]]])
    robot, valid = np.array([[0.0, 0.0]]), np.ones((1, 2), bool)
    sel = selection.select(robot, np.array([[2.0, 0.0]]), obstacles, valid, G.influence_growth,
                           G.handover_distance)
    memory = nav.NavMemory.empty(1)
    memory.avoiding[:], memory.locked[:] = True, 0.5
    memory.active_xy[:] = [0.5, -2.0]          # far away now: neither constrained nor close
    assert nav.keep_avoided(robot, obstacles, valid, sel, G, memory).active[0] == 0


def _wedge_world(start):
    from ellipse_nav.core.world import World
    # two circles 6 cm apart: the robot (0.13 m wide, R9 keeps 3 cm) cannot pass between
    # them; it starts in the wedge, inside their enclosing ellipse, so R2 does not merge them
    obstacles = np.array([[1.5, 0.33, 0.3, 0.3, 0.0], [1.5, -0.33, 0.3, 0.3, 0.0]])
    return World('wedge', np.array([0.0, 4.0, -1.5, 1.5]), np.array([*start, 0.0]), 0.065,
                 np.array([3.2, 0.0]), 0.05, obstacles, np.zeros((2, 2)))


@pytest.mark.parametrize('noise', [(0.0, 0.0), (0.01, 0.05)])
@pytest.mark.parametrize('start', [(1.2, 0.0), (1.25, 0.02)])
def test_a_robot_driven_into_a_wedge_turns_round_and_reaches_the_target(noise, start):
    from ellipse_nav.core import simulation
    outcomes = {}
    for escape in (True, False):
        res = simulation.simulate([_wedge_world(start)],
                                  simulation.EllipticMethod(NavGains(escape=escape)),
                                  noise=noise, t_max=60.0)      # stuck: 30 s, the survey's
        outcomes[escape] = (res.outcome[0], res.min_clearance[0], res.final_pose[0], res.time[0])
    # without R10 the wedge holds the robot: it ends between the two circles
    held = outcomes[False]
    assert held[0] in ('stuck', 'timeout')
    assert 1.1 < held[2][0] < 1.5 and abs(held[2][1]) < 0.15
    assert outcomes[True][0] == 'reached' and outcomes[True][3] < 40.0
    assert outcomes[True][1] > 0.0


def test_without_a_step_time_there_is_no_escape():
    # the node and the simulator give dt; a caller that does not gets R1-R9 only
    obstacles = np.array([[[1.5, 0.33, 0.3, 0.3, 0.0], [1.5, -0.33, 0.3, 0.3, 0.0]]])
    valid = np.ones((1, 2), bool)
    runs = []
    for gains, dt in ((G, None), (NavGains(escape=False), 0.02), (G, 0.02)):
        pose, memory = np.array([[1.2, 0.0, 0.0]]), nav.NavMemory.empty(1)
        for _ in range(300):
            out = nav.navigation_step(pose, np.array([[3.2, 0.0]]), obstacles, valid, gains,
                                      memory, dt=dt)
            pose = kinematics.integrate(pose, out.v, out.w, 0.02)
        runs.append(pose.copy())
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[2], runs[0], atol=0.01)     # with dt, R10 acts in these 6 s


def _held_memory():
    memory = nav.NavMemory.empty(1)
    memory.avoiding[:], memory.direction[:] = True, 1
    memory.active_xy[:] = [1.5, -0.33]
    memory.locked[:], memory.held[:] = 0.5, 0.5
    return memory


@pytest.mark.parametrize('gains, dt', [(NavGains(guard=False), 0.02), (G, None),
                                       (NavGains(escape=False), 0.02)])
def test_without_r10_a_running_hold_is_dropped_not_kept_for_ever(gains, dt):
    # a hold set while R10 ran must not pin the obstacle once R9, dt or R10 are gone
    obstacles = np.array([[[1.5, 0.33, 0.3, 0.3, 0.0], [1.5, -0.33, 0.3, 0.3, 0.0]]])
    memory = _held_memory()
    out = nav.navigation_step(np.array([[1.2, 0.02, 0.0]]), np.array([[3.2, 0.0]]), obstacles,
                              np.ones((1, 2), bool), gains, memory, dt=dt)
    assert out.active[0] == 0                       # Algorithm 1's choice: the closer circle
    assert memory.locked[0] == 0.0 and memory.held[0] == 0.0


def test_a_hold_lapses_when_avoidance_ends():
    # the held obstacle is behind the robot: nothing is constrained, attraction runs
    obstacles = np.array([[[1.5, -0.33, 0.3, 0.3, 0.0]]])
    memory = _held_memory()
    out = nav.navigation_step(np.array([[2.5, 0.0, 0.0]]), np.array([[3.2, 0.0]]), obstacles,
                              np.ones((1, 1), bool), G, memory, dt=0.02)
    assert out.mode[0] == nav.MODE_ATTRACTION
    assert memory.locked[0] == 0.0


def test_a_hold_runs_down_while_the_held_obstacle_stays_chosen():
    obstacles = np.array([[[1.5, 0.33, 0.3, 0.3, 0.0], [1.5, -0.33, 0.3, 0.3, 0.0]]])
    memory = _held_memory()
    out = nav.navigation_step(np.array([[1.2, 0.02, 0.0]]), np.array([[3.2, 0.0]]), obstacles,
                              np.ones((1, 2), bool), G, memory, dt=0.02)
    assert out.active[0] == 1                       # kept, though circle 0 is closer
    assert memory.locked[0] == pytest.approx(0.48)


# --- R11: R9's barrier on the raw range readings --------------------------------------------

HEADINGS = np.deg2rad([128.0, 77.0, 43.0, 13.0, -13.0, -43.0, -77.0, -128.0, 180.0])


def _scan(ranges, mount=G.robot_radius):
    return nav.RangeScan(np.atleast_2d(np.asarray(ranges, dtype=float)), HEADINGS, mount)


def _one_sensor(k, r):
    ranges = np.full(9, np.inf)
    ranges[k] = r
    return ranges


@pytest.mark.parametrize('r', [0.035, 0.05, 0.08])
def test_range_guard_limits_the_closing_speed_along_a_sensor_axis(r):
    v = np.array([0.2])
    out = nav.range_guard_command(v, _scan(_one_sensor(3, r)), G)      # front_left, 13 deg
    closing_limit = G.guard_rate * (r - G.guard_clearance)
    assert out[0] * np.cos(np.deg2rad(13.0)) == pytest.approx(min(0.2 * np.cos(np.deg2rad(13.0)),
                                                                   closing_limit), rel=1e-9)


def test_range_guard_counts_the_mount_radius_against_the_robot_radius():
    # sensors 1 cm inside the disc: a reading of 5 cm is 4 cm of clearance
    out = nav.range_guard_command(np.array([0.2]), _scan(_one_sensor(8, 0.05),
                                                         mount=G.robot_radius - 0.01), G)
    assert out[0] == 0.2                                                 # behind: forward is free
    out = nav.range_guard_command(np.array([-0.2]), _scan(_one_sensor(8, 0.05),
                                                          mount=G.robot_radius - 0.01), G)
    assert out[0] == pytest.approx(-G.guard_rate * (0.04 - G.guard_clearance))


def test_range_guard_ignores_what_is_behind_or_not_seen_and_stops_when_too_close():
    v = np.array([0.2, 0.2, 0.2, 0.2])
    ranges = np.stack([_one_sensor(8, 0.01), _one_sensor(3, np.nan), np.full(9, np.inf),
                       _one_sensor(4, -np.inf)])
    out = nav.range_guard_command(v, _scan(ranges), G)
    assert out.tolist() == [0.2, 0.2, 0.2, 0.0]     # REP-117: -inf is an obstacle too close


def test_range_guard_in_the_step_stops_a_robot_at_an_obstacle_perception_missed():
    # nothing perceived: attraction drives straight on; the front sensors see a wall at 2 cm
    pose, target = np.array([[0.0, 0.0, 0.0]]), np.array([[2.0, 0.0]])
    none, valid = np.zeros((1, 0, 5)), np.zeros((1, 0), bool)
    scan = _scan(np.where(np.cos(HEADINGS) > 0.9, 0.02, np.inf))
    free = nav.navigation_step(pose, target, none, valid, G, nav.NavMemory.empty(1), dt=0.02)
    held = nav.navigation_step(pose, target, none, valid, G, nav.NavMemory.empty(1), dt=0.02,
                               ranges=scan)
    off = nav.navigation_step(pose, target, none, valid, NavGains(range_guard=False),
                              nav.NavMemory.empty(1), dt=0.02, ranges=scan)
    assert free.v[0] > 0.1 and off.v[0] == free.v[0]
    assert held.v[0] == 0.0
    assert held.w[0] == free.w[0]


@pytest.mark.parametrize('ranges, headings', [(np.ones((1, 1)), HEADINGS), (np.ones(9), HEADINGS),
                                              (np.ones((1, 9)), np.r_[HEADINGS[:8], np.nan])])
def test_a_range_scan_of_the_wrong_shape_is_refused(ranges, headings):
    with pytest.raises(ValueError):
        nav.RangeScan(ranges, headings, 0.065)


def test_range_guard_refuses_a_scan_of_another_batch_and_passes_an_empty_one():
    with pytest.raises(ValueError, match='robots'):
        nav.range_guard_command(np.array([0.2, 0.2, 0.2]), _scan(_one_sensor(3, 0.05)), G)
    empty = nav.range_guard_command(np.zeros(0), nav.RangeScan(np.zeros((0, 9)), HEADINGS,
                                                               0.065), G)
    assert empty.shape == (0,)
