"""R12: grid paths on perceived obstacles, and the replanner that moves the target along them."""
import dataclasses

import numpy as np
import pytest

from ellipse_nav.core import ellipse, planner
from ellipse_nav.core.planner import ReplanOptions, Replanner, plan_paths
from ellipse_nav.core.simulation import EllipticMethod, simulate
from ellipse_nav.core.world import World

R_R = 0.065
OPT = ReplanOptions()


def _disc(x, y, r):
    return [x, y, r, r, 0.0]


def _ring(centre, radius, r, gap_at=None, gap=0.0):
    """Discs of radius ``r`` on a circle round ``centre``, touching, with one gap of ``gap`` m."""
    n = int(np.ceil(2 * np.pi * radius / (1.8 * r)))
    angles = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    if gap_at is not None:
        half = np.arcsin((gap / 2 + r) / radius)       # the angle that leaves ``gap`` free
        keep = np.abs(np.angle(np.exp(1j * (angles - gap_at)))) >= half
        angles = angles[keep]
        angles = np.concatenate([angles, [gap_at - half, gap_at + half]])
    return np.array([_disc(centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), r)
                     for a in angles])


def _plan(obstacles, start=(0.0, 0.0), goal=(2.0, 0.0), options=OPT):
    obstacles = np.asarray(obstacles, float).reshape(1, -1, 5)
    return plan_paths(np.array([start]), np.array([goal]), obstacles,
                      np.ones(obstacles.shape[:2], bool), R_R, options)[0]


def _clearance(path, obstacles):
    d = ellipse.distance_only(np.asarray(obstacles)[None], path[:, None, :])
    return d.min(axis=1) - R_R


@pytest.mark.parametrize('obstacle', [_disc(1.0, 0.0, 0.3),                 # a = b
                                      [1.0, 0.05, 0.45, 0.12, np.pi / 2 - 1e-9]])  # flat, tilted
def test_a_path_goes_round_an_obstacle_keeping_the_clearance(obstacle):
    path = _plan([obstacle])
    assert path is not None
    assert np.allclose(path[0], [0.0, 0.0]) and np.allclose(path[-1], [2.0, 0.0])
    inner = path[1:-1]
    far = np.hypot(*inner.T) > OPT.escape_radius + OPT.pitch      # outside the start's escape zone
    assert far.any()
    # cell centres keep R_R + clearance (up to the distance's rounding)
    assert _clearance(inner[far], [obstacle]).min() >= OPT.clearance - 1e-6
    length = np.sum(np.hypot(*np.diff(path, axis=0).T))
    assert 2.0 < length < 2.0 * 1.6                        # round it, not far round it
    steps = np.hypot(*np.diff(path[1:-1], axis=0).T)
    assert steps.max() <= OPT.pitch * np.sqrt(5) + 1e-9     # 16-connected cell moves


def test_no_obstacle_gives_a_straight_path():
    path = _plan(np.zeros((0, 5)), goal=(1.0, 1.0))
    assert path is not None
    d = np.abs(path[:, 0] - path[:, 1]) / np.sqrt(2)         # distance to the diagonal
    assert d.max() <= OPT.pitch
    assert np.sum(np.hypot(*np.diff(path, axis=0).T)) < np.sqrt(2) * 1.1


def test_an_enclosed_goal_has_no_path():
    assert _plan(_ring((2.0, 0.0), 0.6, 0.15)) is None


def test_a_gap_too_narrow_for_the_clearance_is_used_at_the_fallback_clearance():
    # one gap between 2 (R_R + mid_clearance) and 2 (R_R + clearance): the second try passes
    gap = 2 * (R_R + 0.04)
    ring = _ring((2.0, 0.0), 0.6, 0.15, gap_at=np.pi, gap=gap)
    assert _plan(ring) is not None
    strict = ReplanOptions(mid_clearance=OPT.clearance, min_clearance=OPT.clearance)
    assert _plan(ring, options=strict) is None
    loose = _plan(ring, options=ReplanOptions(mid_clearance=0.02, min_clearance=0.02))
    assert _clearance(loose[1:-1], ring).min() >= 0.02 - 1e-6


@pytest.mark.parametrize('side, squeeze', [(0.0675, False), (0.06, True)])
def test_a_gap_r9_lets_through_is_no_squeeze_and_a_narrower_one_is(side, squeeze):
    # the gap's centre line falls between two rows of 4 cm cells, 2 cm from each: with 6.75
    # cm a side the best cells keep 4.75 cm, which fails the 5 cm try and passes the 4.5 cm
    # one (R9 keeps 3 cm); with 6 cm a side they keep 4 cm: only the 1 cm try, a squeeze
    ring = _ring((2.0, 0.0), 0.6, 0.15, gap_at=np.pi, gap=2 * (R_R + side))
    field = planner.goal_field(np.zeros(2), np.array([2.0, 0.0]), ring, np.ones(len(ring), bool),
                               R_R, OPT)
    path = field.path_from(np.zeros(2))
    assert path is not None and field.squeeze == squeeze
    clear = _clearance(path[1:-1], ring).min()
    assert clear >= (OPT.min_clearance if squeeze else OPT.mid_clearance) - 1e-6
    assert clear < OPT.mid_clearance if squeeze else clear < OPT.clearance


def test_the_fallback_grid_reuses_the_first_clearance_grid_and_equals_one_made_afresh(
        monkeypatch):
    ring = _ring((2.0, 0.0), 0.6, 0.15, gap_at=np.pi, gap=2 * (R_R + 0.04))
    start, goal, valid = np.zeros(2), np.array([2.0, 0.0]), np.ones(len(ring), bool)
    batch = (start, goal, ring[None], valid[None], R_R)
    box = planner._box(np.stack([start, goal]), OPT.pad)     # robot and goal grown by pad
    strict = planner._make_field(*batch, OPT.clearance, OPT, box)
    fresh = planner._make_field(*batch, OPT.min_clearance, OPT, box)
    assert strict.path_from(start) is None and fresh.path_from(start) is not None
    calls = []
    made = planner.grid.clearance_field
    monkeypatch.setattr(planner.grid, 'clearance_field',
                        lambda *a: calls.append(a[-1]) or made(*a))
    field = planner.goal_field(start, goal, ring, valid, R_R, OPT)
    assert len(calls) == 1                        # three tries, one clearance grid
    assert np.array_equal(field.dist, fresh.dist)
    assert np.array_equal(field.clearance, fresh.clearance)


def _every_try_in_order(start, goal, obstacles, valid, detour):
    """goal_field by brute force: every (box, clearance) grid made afresh, the first that passes."""
    obstacles, valid = obstacles[None], valid[None]
    # a detour relaxes only the start's own cells (1.5 cells round it)
    opt = dataclasses.replace(OPT, escape_radius=1.5 * OPT.pitch) if detour else OPT
    small = planner._box(np.stack([start, goal]), OPT.pad)
    large = planner._box(np.concatenate([[start, goal], obstacles[0][valid[0], :2]]), OPT.pad)
    boxes = [small] + ([large] if np.any(large[1] > small[1]) else [])
    clearances = sorted({OPT.clearance, OPT.mid_clearance, OPT.min_clearance}, reverse=True)
    tries = [(b, c) for c in clearances for b in boxes] if detour else \
        [(b, c) for b in boxes for c in clearances]
    for box, c in tries:
        field = planner._make_field(start, goal, obstacles, valid, R_R, c, opt, box)
        if field.path_from(start) is not None:
            break
    return field, len(boxes)


def _shut_in():
    """The robot inside a closed ring of discs, and a disc far off (so there are two boxes)."""
    return np.vstack([_ring((0.0, 0.0), 0.6, 0.15), [_disc(3.5, 3.0, 0.2)]])


@pytest.mark.parametrize('detour', [False, True])
@pytest.mark.parametrize('case', ['open', 'gap for the middle try', 'gap for the last try',
                                  'squeeze', 'round a group', 'shut in'])
def test_the_grid_is_the_one_trying_every_grid_in_order_gives(case, detour):
    goal = np.array([0.0, 1.0]) if case in ('squeeze', 'round a group') else np.array([2.0, 0.0])
    obstacles = {
        'open': np.array([_disc(1.0, 0.0, 0.3)]),
        'gap for the middle try': _ring((2.0, 0.0), 0.6, 0.15, gap_at=np.pi,
                                        gap=2 * (R_R + 0.0675)),
        'gap for the last try': _ring((2.0, 0.0), 0.6, 0.15, gap_at=np.pi, gap=2 * (R_R + 0.04)),
        'squeeze': _wall_with_a_squeeze(),
        'round a group': np.array([_disc(x, 0.5, 0.1) for x in np.arange(-1.2, 1.21, 0.18)]),
        'shut in': _shut_in()}[case]
    start, valid = np.zeros(2), np.ones(len(obstacles), bool)
    want, n_boxes = _every_try_in_order(start, goal, obstacles, valid, detour)
    got = planner.goal_field(start, goal, obstacles, valid, R_R, OPT, detour)
    assert np.array_equal(got.dist, want.dist)
    assert np.array_equal(got.clearance, want.clearance)
    assert (got.squeeze, got.pitch) == (want.squeeze, want.pitch)
    assert np.array_equal(got.origin, want.origin)
    assert (got.path_from(start) is None) == (case == 'shut in')
    if case == 'gap for the middle try':
        assert not got.squeeze                    # the 4.5 cm try, not the 1 cm one
    if case in ('round a group', 'shut in'):
        assert n_boxes == 2                       # a second box to skip grids on


@pytest.mark.parametrize('detour', [False, True])
def test_a_robot_shut_in_makes_half_the_grids(monkeypatch, detour):
    # three clearances on two boxes: the smallest clearance fails on each box, so the
    # larger ones are not tried there (a smaller clearance frees more cells)
    made = []
    real = planner.grid.grid_distances
    monkeypatch.setattr(planner.grid, 'grid_distances', lambda *a: made.append(1) or real(*a))
    obstacles = _shut_in()
    field = planner.goal_field(np.zeros(2), np.array([2.0, 0.0]), obstacles,
                               np.ones(len(obstacles), bool), R_R, OPT, detour)
    assert field.path_from(np.zeros(2)) is None
    assert len(made) == 3          # the first try, then each box's smallest clearance


def test_a_way_round_a_group_that_leaves_the_box_of_robot_and_goal_is_found():
    # a wall of discs across the way, 2.4 m long, the goal 0.5 m behind its middle: the
    # way round passes 1.2 m to the side, beyond the first box (pad 1 m)
    wall = np.array([_disc(x, 0.5, 0.1) for x in np.arange(-1.2, 1.21, 0.18)])
    start, goal = np.zeros(2), np.array([0.0, 1.0])
    assert np.all(np.abs(wall[:, 0]) < 1.3)
    path = _plan(wall, start=tuple(start), goal=tuple(goal))
    assert path is not None
    assert np.abs(path[:, 0]).max() > 1.2 + 0.1 + R_R           # it goes round an end
    assert _clearance(path[1:-1], wall).min() >= OPT.clearance - 1e-6


def _wall_with_a_squeeze():
    """A wall of discs across the way (y = 0.5, |x| <= 1.26) with one gap in its middle.

    The gap is 2 (R_R + 0.03) wide: open to the second try (1 cm), closed to
    the first (5 cm). The way round an end leaves the box of robot and goal.
    """
    r, half = 0.1, 0.03 + R_R
    side = np.arange(half + r, 1.27, 0.18)
    return np.array([_disc(sx * x, 0.5, r) for x in side for sx in (-1.0, 1.0)])


def test_a_detour_takes_the_long_way_round_before_a_squeeze():
    wall, start, goal = _wall_with_a_squeeze(), np.zeros(2), np.array([0.0, 1.0])
    valid = np.ones(len(wall), bool)
    squeeze = planner.goal_field(start, goal, wall, valid, R_R, OPT)
    detour = planner.goal_field(start, goal, wall, valid, R_R, OPT, detour=True)
    assert squeeze.squeeze and not detour.squeeze
    through, round_ = squeeze.path_from(start), detour.path_from(start)
    end = np.abs(wall[:, 0]).max() + 0.1                        # the wall's ends, |x| [m]
    assert end > 1.0 + 0.1                                      # beyond the first box
    assert np.abs(through[:, 0]).max() < 0.2                    # through the gap
    assert np.abs(round_[:, 0]).max() > end + R_R               # round an end
    assert _clearance(round_[1:-1], wall).min() >= OPT.clearance - 1e-6


def test_a_detour_with_no_way_round_still_squeezes():
    wall = _wall_with_a_squeeze()
    # the wall goes on to side walls at x = +-3 that span the large box: no way round
    more = [_disc(sx * x, 0.5, 0.1) for x in np.arange(1.2, 2.95, 0.18) for sx in (-1.0, 1.0)]
    wall = np.vstack([wall, more, [[sx * 3.0, 0.0, 3.0, 0.05, np.pi / 2] for sx in (-1, 1)]])
    start, goal, valid = np.zeros(2), np.array([0.0, 1.0]), np.ones(len(wall), bool)
    field = planner.goal_field(start, goal, wall, valid, R_R, OPT, detour=True)
    assert field.squeeze and np.abs(field.path_from(start)[:, 0]).max() < 0.2
    # made on the first box's clearance grid from its 5 cm try: the same as made afresh
    box = planner._box(np.stack([start, goal]), OPT.pad)
    fresh = planner._make_field(start, goal, wall[None], valid[None], R_R,
                                OPT.min_clearance, OPT, box)
    assert np.array_equal(field.dist, fresh.dist)
    assert np.array_equal(field.clearance, fresh.clearance)


def test_a_stall_on_a_squeeze_plans_detours_until_the_robot_gains_on_the_target():
    wall, asked = _wall_with_a_squeeze(), []
    rp = Replanner(1, ReplanOptions(after=1.0), R_R)
    drive = _squeeze_spy(rp, wall, asked)
    drive((0.0, 0.0), 3)                                      # t = 1: the first plan
    assert asked == [False] and rp.squeezed[0]
    drive((0.0, 0.2), 3)                                      # held before the gap
    assert asked == [False, True] and not rp.squeezed[0]
    assert np.abs(rp.paths[0][:, 0]).max() > np.abs(wall[:, 0]).max() + 0.1  # round an end
    drive((0.0, 0.2), 2)                                      # held again, on the detour
    assert asked == [False, True, True] and rp.detour[0]
    drive((0.3, 0.3), 3)                                      # 4 cm closer, then held
    assert asked == [False, True, True, False] and not rp.detour[0]


def _squeeze_spy(rp, wall, asked, goal=(0.0, 1.0)):
    def spy(i, xy, target, obstacles, valid, t, detour):
        asked.append(detour)
        return planner.goal_field(xy, target, obstacles, valid, R_R, rp.options, detour)

    def drive(xy, n):
        for _ in range(n):
            rp.sub_targets(np.array([[*xy, 0.0]]), np.array([goal]), wall[None],
                           np.ones((1, len(wall)), bool), 0.5, make_grid=spy)
    return drive


def test_a_stall_after_a_squeeze_near_the_goal_was_dropped_plans_a_detour():
    # the gap lies within lookahead of the goal: the path is dropped before the gap, the
    # robot heads for the goal itself and is held there, beyond escape_radius of the gap
    # (nearer, the gap's cells count as the robot's own way out); the squeeze grid is
    # not reused
    wall, asked = _wall_with_a_squeeze(), []
    rp = Replanner(1, ReplanOptions(after=1.0, lookahead=0.8), R_R)
    drive = _squeeze_spy(rp, wall, asked, goal=(0.0, 0.75))
    drive((0.0, -0.2), 3)                                     # t = 1: the first plan
    assert asked == [False] and rp.squeezed[0]
    drive((0.0, 0.15), 1)                                     # the rest is in reach
    assert not rp.following()[0]
    drive((0.0, 0.15), 2)                                     # held there
    assert asked == [False, True] and rp.detour[0] and not rp.squeezed[0]
    assert np.abs(rp.paths[0][:, 0]).max() > np.abs(wall[:, 0]).max() + 0.1  # round an end


def test_an_adopted_squeeze_grid_leads_to_a_detour_after_a_stall():
    wall, asked = _wall_with_a_squeeze(), []
    rp = Replanner(1, ReplanOptions(after=1.0), R_R)
    start, goal = np.zeros(2), np.array([0.0, 1.0])
    field = planner.goal_field(start, goal, wall, np.ones(len(wall), bool), R_R, OPT)
    rp.adopt(0, field, start, 0.0, start)
    assert rp.squeezed[0] and rp.following()[0]
    drive = _squeeze_spy(rp, wall, asked)
    drive((0.0, 0.0), 3)                                      # no progress: a stall
    assert asked == [True] and rp.detour[0]


def test_a_batch_gets_each_robot_its_own_path():
    obstacles = np.array([[_disc(1.0, 0.0, 0.3)], [_disc(5.0, 5.0, 0.3)]])
    paths = plan_paths(np.array([[0.0, 0.0], [3.0, 1.0]]), np.array([[2.0, 0.0], [3.0, 3.0]]),
                       obstacles, np.ones((2, 1), bool), R_R, OPT)
    assert np.allclose(paths[1][0], [3.0, 1.0]) and np.allclose(paths[1][-1], [3.0, 3.0])
    assert np.abs(paths[1][:, 0] - 3.0).max() <= OPT.pitch       # straight: its obstacle is far
    assert np.abs(paths[0][:, 1]).max() > 0.3                      # round the disc
    # each on its own grid: the same path as planned alone
    assert np.array_equal(paths[0], _plan([_disc(1.0, 0.0, 0.3)]))
    alone = plan_paths(np.array([[3.0, 1.0]]), np.array([[3.0, 3.0]]), obstacles[1:],
                       np.ones((1, 1), bool), R_R, OPT)[0]
    assert np.array_equal(paths[1], alone)


def test_no_robot_no_path():
    assert plan_paths(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 1, 5)),
                      np.zeros((0, 1), bool), R_R, OPT) == []


@pytest.mark.parametrize('bad', [dict(after=0.0), dict(lookahead=-1.0), dict(pitch=0.0),
                                 dict(min_clearance=0.1, clearance=0.05), dict(pad=np.inf),
                                 dict(mid_clearance=0.06), dict(mid_clearance=0.005),
                                 dict(progress=np.nan)])
def test_bad_options_are_refused(bad):
    with pytest.raises(ValueError):
        ReplanOptions(**bad)


def _drive(replanner, poses, obstacles, target=(2.0, 0.0), dt=0.5):
    obstacles = np.asarray(obstacles, float).reshape(1, -1, 5)
    valid = np.ones(obstacles.shape[:2], bool)
    return [replanner.sub_targets(np.array([[*p, 0.0]]), np.array([target]), obstacles, valid,
                                  dt)[0] for p in poses]


def test_the_target_moves_only_after_the_robot_stalls():
    rp = Replanner(1, ReplanOptions(after=2.0), R_R)
    obstacle = [_disc(1.0, 0.0, 0.3)]
    subs = _drive(rp, [(0.0, 0.0)] * 4, obstacle)          # t = 0, 0.5, 1, 1.5: no plan yet
    assert all(np.allclose(s, [2.0, 0.0]) for s in subs) and rp.plans[0] == 0
    sub = _drive(rp, [(0.0, 0.0)], obstacle)[0]              # t = 2: stalled for 2 s
    assert rp.plans[0] == 1 and rp.following()[0]
    assert np.hypot(*sub) == pytest.approx(OPT.lookahead, abs=OPT.pitch)
    assert abs(sub[1]) > 0.1                                 # heading round the disc already


_U_TRAP = [[0.5, 0.0, 0.65, 0.05, np.pi / 2],          # the bottom of the U, facing the goal
           [0.0, 0.6, 0.55, 0.05, 0.0], [0.0, -0.6, 0.55, 0.05, 0.0]]   # its arms


def test_progress_along_the_path_postpones_a_new_plan_and_its_end_gives_the_target():
    # out of a U open away from the goal: the path first leads away from it, so only
    # the progress along the path (not towards the goal) keeps a new plan away
    rp = Replanner(1, ReplanOptions(after=2.0), R_R)
    obstacle = _U_TRAP
    _drive(rp, [(0.0, 0.0)] * 5, obstacle)
    assert rp.paths[0][:, 0].min() < -0.5                   # out through the open side
    path = rp.paths[0].copy()
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    # walk the path in 0.1 m steps every 0.5 s: far slower than `after` allows without progress
    along = [path[np.searchsorted(arc, s)] for s in np.arange(0.1, arc[-1], 0.1)]
    subs = _drive(rp, along, obstacle)
    assert rp.plans[0] == 1                                  # never stalled again
    assert np.allclose(subs[-1], [2.0, 0.0]) and not rp.following()[0]
    # the sub-target runs about `lookahead` ahead along the path (never further in a line)
    gaps = [np.hypot(*(s - p)) for s, p in zip(subs, along) if not np.allclose(s, [2.0, 0.0])]
    assert len(gaps) > 5
    assert max(gaps) <= OPT.lookahead + 1e-9 and min(gaps) >= 0.5 * OPT.lookahead


def test_a_stall_on_the_path_plans_again_from_where_the_robot_is():
    rp = Replanner(1, ReplanOptions(after=2.0), R_R)
    obstacle = [_disc(1.0, 0.0, 0.3)]
    _drive(rp, [(0.0, 0.0)] * 5, obstacle)
    _drive(rp, [(0.0, -0.5)] * 5, obstacle)                  # pushed aside, held there 2.5 s
    assert rp.plans[0] == 2
    assert np.allclose(rp.paths[0][0], [0.0, -0.5])


def test_keep_drops_the_forgotten_robots():
    rp = Replanner(3, ReplanOptions(after=1.0), R_R)
    obstacles = np.tile(np.array(_disc(1.0, 0.0, 0.3)), (3, 1, 1))
    pose = np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])
    for _ in range(3):
        rp.sub_targets(pose, np.tile([2.0, 0.0], (3, 1)), obstacles, np.ones((3, 1), bool), 0.5)
    rp.squeezed[:], rp.detour[:] = [True, False, True], [False, True, True]
    before = {k: (list(v) if isinstance(v, list) else v.copy()) for k, v in vars(rp).items()
              if isinstance(v, (list, np.ndarray))}
    assert len(before) == 16                                 # every per-robot field below
    rp.keep(np.array([False, True, True]))
    for name, old in before.items():
        new = getattr(rp, name)
        assert len(new) == 2, name
        for k in (0, 1):
            a, b = new[k], old[k + 1]
            assert (a is b) if not isinstance(old, np.ndarray) else np.array_equal(a, b), name


def _bay():
    """A bay open away from the target, the robot inside it: discs 0.26 m apart (no way through)."""
    r, obstacles = 0.15, []
    for y in np.arange(1.6, 3.41, 0.26):
        obstacles.append(_disc(2.8, y, r))
    for x in np.arange(1.8, 2.8, 0.26):
        obstacles += [_disc(x, 1.6, r), _disc(x, 3.4, r)]
    obstacles = np.array(obstacles)
    return World('bay', np.array([0.0, 5.0, 0.0, 5.0]), np.array([2.2, 2.5, 0.0]), R_R,
                 np.array([4.2, 2.5]), 0.05, obstacles, np.zeros((len(obstacles), 2)))


def test_a_robot_held_in_a_bay_is_led_out_by_the_plan():
    world = _bay()
    outcomes = {}
    for replan in (None, OPT):
        res = simulate([world], EllipticMethod(replan=replan), noise=(0.01, 0.05), t_max=90.0)
        outcomes[replan is not None] = (res.outcome[0], res.min_clearance[0], res.final_pose[0])
    stuck = outcomes[False]
    assert stuck[0] == 'stuck' and 1.8 < stuck[2][0] < 2.8 and 1.6 < stuck[2][1] < 3.4
    assert outcomes[True][0] == 'reached' and outcomes[True][1] > 0.0


def test_the_simulator_method_forgets_ended_worlds_in_its_replanner():
    m = EllipticMethod(replan=OPT)
    m.reset(3)
    m.keep(np.array([True, False, True]))
    assert len(m.replanner.paths) == 2 and m.replanner.best.shape == (2,)
    assert planner.Replanner(0, OPT, R_R).following().shape == (0,)


def test_a_stall_off_the_path_reuses_the_grid_made_for_the_same_target_and_obstacles(
        monkeypatch):
    calls = []
    real = planner.goal_field
    monkeypatch.setattr(planner, 'goal_field', lambda *a, **k: calls.append(1) or real(*a, **k))
    disc = _disc(1.0, 0.0, 0.3)
    rp = Replanner(1, ReplanOptions(after=1.0, reuse=10.0), R_R)

    def stall_off_path(obstacles, target=(2.0, 0.0), at=(-0.3, 0.0)):
        rp.drop(0)                                              # as when the rest was in reach
        _drive(rp, [at] * 2, obstacles, target)

    _drive(rp, [(0.0, 0.0)] * 3, [disc])                       # t = 1: the first plan
    assert rp.plans[0] == 1 and len(calls) == 1
    stall_off_path([disc])
    assert rp.plans[0] == 2 and len(calls) == 1                # the same grid, a new start
    assert np.allclose(rp.paths[0][0], [-0.3, 0.0]) and np.allclose(rp.paths[0][-1], [2, 0])
    stall_off_path([[1.0 + 0.02, -0.03, 0.3 + 0.01, 0.3, 0.0]])  # the disc seen again, noisy
    assert rp.plans[0] == 3 and len(calls) == 1
    _drive(rp, [(-0.3, 0.0)] * 2, [disc])                      # a stall on the path: afresh
    assert rp.plans[0] == 4 and len(calls) == 2
    stall_off_path([disc, _disc(0.5, 0.6, 0.1)])               # a new obstacle
    assert len(calls) == 3
    stall_off_path([disc, _disc(0.5, 0.7, 0.1)])               # it moved (a fit improved)
    assert len(calls) == 4
    stall_off_path([disc, _disc(0.5, 0.7, 0.1)], target=(2.0, 0.5))   # another target
    assert len(calls) == 5
    rp.t += 20.0                                                # the grid is too old now
    stall_off_path([disc, _disc(0.5, 0.7, 0.1)], target=(2.0, 0.5))
    assert len(calls) == 6
    fresh = Replanner(1, ReplanOptions(after=1.0, reuse=0.0), R_R)
    _drive(fresh, [(0.0, 0.0)] * 3, [disc])
    fresh.drop(0)
    _drive(fresh, [(-0.3, 0.0)] * 2, [disc])
    assert fresh.plans[0] == 2 and len(calls) == 8             # reuse 0: every plan afresh


def test_a_robot_with_no_way_out_is_not_planned_for_again_and_again(monkeypatch):
    calls = []
    real = planner.goal_field
    monkeypatch.setattr(planner, 'goal_field', lambda *a, **k: calls.append(1) or real(*a, **k))
    ring = _ring((2.0, 0.0), 0.6, 0.15)                         # the goal walled in
    rp = Replanner(1, ReplanOptions(after=1.0), R_R)
    _drive(rp, [(0.0, 0.0)] * 11, ring)                        # plans at t = 1, 2, 3, 4, 5
    assert rp.plans[0] == 5 and not rp.following()[0]
    assert len(calls) == 1                                      # one grid: no way from here
    _drive(rp, [(0.0, 1.0)] * 2, ring)                         # elsewhere: a new grid
    assert len(calls) == 2


def test_a_start_closer_than_the_clearance_leaves_by_the_best_loose_cell_nearby():
    disc = _disc(1.0, 0.0, 0.3)
    field = planner.goal_field(np.array([0.0, 0.0]), np.array([2.0, 0.0]),
                               np.array([disc]), np.ones(1, bool), R_R, OPT)
    near = np.array([1.0, -0.3 - R_R - 0.03])             # 3 cm from the disc, below it
    path = field.path_from(near)
    assert np.allclose(path[0], near) and np.allclose(path[-1], [2.0, 0.0])
    assert np.hypot(*(path[1] - near)) <= OPT.escape_radius
    assert _clearance(path[1:2], [disc])[0] >= OPT.min_clearance - 1e-6
    assert path[:, 1].max() < 0.1                            # on its side: not over the top
    assert field.path_from(np.array([9.0, 9.0])) is None   # off the grid
    assert field.path_from(np.array([1.0, 0.0])) is None   # inside the disc: nothing in reach


def test_an_escape_never_jumps_through_a_thin_wall():
    # a 6 cm wall, the robot 2 cm inside the clearance band on its left: the best cell for
    # the goal lies across the wall, but the way there is blocked
    wall = [1.0, 0.0, 0.6, 0.03, np.pi / 2]
    field = planner.goal_field(np.array([0.3, 0.0]), np.array([2.0, 0.0]), np.array([wall]),
                               np.ones(1, bool), R_R, OPT)
    near = np.array([1.0 - 0.03 - R_R - OPT.clearance + 0.02, 0.0])
    path = field.path_from(near)
    assert path is not None
    assert path[1, 0] < 1.0                                 # the escape stays on its side
    crossing = np.flatnonzero(np.diff(np.sign(path[:, 0] - 1.0)) != 0)
    assert crossing.size and all(abs(path[k, 1]) > 0.6 for k in crossing)   # round the end
    # walled in on the right: no way at all, not a jump across
    room = np.array([wall, [1.8, 0.65, 0.8, 0.03, 0.0], [1.8, -0.65, 0.8, 0.03, 0.0],
                     [2.6, 0.0, 0.7, 0.03, np.pi / 2]])
    field = planner.goal_field(np.array([0.3, 0.0]), np.array([2.0, 0.0]), room,
                               np.ones(4, bool), R_R, OPT)
    assert field.path_from(near) is None and field.path_from(np.array([0.3, 0.0])) is None


def test_a_far_goal_gets_coarser_cells_not_a_huge_grid():
    field = planner.goal_field(np.array([0.0, 0.0]), np.array([1000.0, 0.0]), np.zeros((0, 5)),
                               np.zeros(0, bool), R_R, OPT)
    assert max(field.dist.shape) <= planner.MAX_CELLS
    assert field.pitch == pytest.approx(1002.0 / planner.MAX_CELLS)
    path = field.path_from(np.array([0.0, 0.0]))
    assert np.allclose(path[-1], [1000.0, 0.0])


def test_a_turned_elongated_obstacle_is_not_the_same_obstacle():
    flat = np.array([[1.0, 0.0, 0.4, 0.05, 0.0]])
    field = planner.goal_field(np.array([0.0, 0.0]), np.array([2.0, 0.0]), flat,
                               np.ones(1, bool), R_R, OPT)
    ok = np.ones(1, bool)
    assert field.made_for(np.array([2.0, 0.0]), flat + [0.01, -0.01, 0.01, 0.0, 0.05], ok)
    assert not field.made_for(np.array([2.0, 0.0]), flat + [0, 0, 0, 0, np.pi / 2], ok)
    assert field.made_for(np.array([2.0, 0.0]), flat + [0, 0, 0, 0, np.pi], ok)   # symmetric
    disc = np.array([[1.0, 0.0, 0.3, 0.3, 0.0]])
    f2 = planner.goal_field(np.array([0.0, 0.0]), np.array([2.0, 0.0]), disc, ok, R_R, OPT)
    assert f2.made_for(np.array([2.0, 0.0]), disc + [0, 0, 0, 0, 1.0], ok)     # a disc's turn


def test_a_world_run_with_others_or_alone_ends_the_same_with_r12():
    bay = _bay()
    other = World('other', bay.arena, np.array([1.0, 1.0, 0.5]), R_R, np.array([4.0, 4.0]),
                  0.05, bay.obstacles[:6], np.zeros((6, 2)))
    both = simulate([other, bay], EllipticMethod(replan=OPT), noise=(0.01, 0.05), t_max=12.0)
    alone = simulate([bay], EllipticMethod(replan=OPT), noise=(0.01, 0.05), t_max=12.0)
    assert np.array_equal(both.final_pose[1], alone.final_pose[0])
    assert both.path_length[1] == alone.path_length[0]


def test_a_grid_made_elsewhere_is_waited_for_then_adopted():
    asked = []
    rp = Replanner(1, ReplanOptions(after=1.0), R_R)
    obstacle = np.array([_disc(1.0, 0.0, 0.3)])

    def later(i, xy, target, obstacles, valid, t, detour):
        asked.append((i, xy.copy(), t))
        return None                                           # not ready: comes later

    for _ in range(5):                                        # t = 0 .. 2: asked at 1, 1.5, 2
        sub = rp.sub_targets(np.array([[0.0, 0.0, 0.0]]), np.array([[2.0, 0.0]]),
                             obstacle[None], np.ones((1, 1), bool), 0.5, make_grid=later)[0]
        assert np.allclose(sub, [2.0, 0.0])
    assert len(asked) == 3 and rp.plans[0] == 0 and not rp.following()[0]
    field = planner.goal_field(asked[0][1], np.array([2.0, 0.0]), obstacle, np.ones(1, bool),
                               R_R, OPT)
    rp.adopt(0, field, asked[0][1], asked[0][2], np.array([0.0, 0.01]))
    assert rp.plans[0] == 1 and rp.following()[0] and rp.field_t[0] == 1.0
    assert np.allclose(rp.paths[0][0], [0.0, 0.01])           # from where the robot is now
    sub = _drive(rp, [(0.0, 0.01)], obstacle)[0]
    assert np.hypot(*sub) == pytest.approx(OPT.lookahead, abs=OPT.pitch)



def _carrot_by_hand(path, arc, k0, best_arc, xy, target, opt):
    """One robot's carrot step by searchsorted on its own path: (sub-target, k, best_arc, dropped)."""
    stop = int(np.searchsorted(arc, arc[k0] + 3.0 * opt.lookahead, side='right'))
    seg = path[k0:max(stop, k0 + 1)]
    k = k0 + int(np.argmin(np.hypot(seg[:, 0] - xy[0], seg[:, 1] - xy[1])))
    best_arc = max(best_arc, arc[k]) if arc[k] > best_arc + opt.progress else best_arc
    s = arc[k] + opt.lookahead
    if s >= arc[-1]:
        return target, k, best_arc, True
    j = int(np.searchsorted(arc, s))
    f = (s - arc[j - 1]) / (arc[j] - arc[j - 1])
    return path[j - 1] + f * (path[j] - path[j - 1]), k, best_arc, False


def test_followers_step_together_as_each_would_alone_by_hand():
    # paths of 1, 3, 40, 12 and 43 points (padded rows of other lengths), a robot without
    line = np.stack([np.linspace(0.0, 2.0, 40), np.sin(np.linspace(0.0, 3.0, 40))], -1)
    out_x = np.linspace(0.0, 1.0, 21)
    u_turn = np.vstack([np.stack([out_x, 0.0 * out_x], -1), [[1.0, 0.05]],
                        np.stack([out_x[::-1], 0.1 + 0.0 * out_x], -1)])  # out along y 0, back along 0.1
    paths = [np.array([[0.5, 0.5]]), np.array([[0.0, 0.0], [0.3, 0.0], [0.35, 0.0]]), line,
             np.array([[0.0, 0.0], [0.0, 0.1], [0.1, 0.1], [0.1, 0.0], [0.3, 0.0], [0.6, 0.0],
                       [0.9, 0.0], [1.2, 0.0], [1.5, 0.0], [1.8, 0.0], [2.1, 0.0], [2.4, 0.0]]),
             u_turn, u_turn, None]
    target = np.array([[0.5, 0.5], [0.4, 0.0], [2.0, 0.1], [2.5, 0.0], [0.0, 0.1], [0.0, 0.1],
                       [3.0, 3.0]])
    # robot 4 reaches x = 0.5, then is pushed back to 0.2: nothing behind the point
    # reached counts; robot 5 stands by the turn, whose nearest points are 1.0-1.1 m of
    # arc along: within 3 lookahead (1.2 m), not within 2
    u_xy = [(0.5, 0.0), (0.2, 0.0), (0.2, 0.02)]
    rp = Replanner(len(paths), OPT, R_R)
    for i, path in enumerate(paths):
        rp._start(i, path, 0.0)
    hand = [None if p is None else [p, np.concatenate([[0.0], np.cumsum(
        np.hypot(*np.diff(p, axis=0).T))]), 0, 0.0] for p in paths]
    assert list(rp.following()) == [True] * 6 + [False]
    for step in range(12):                        # along the paths: the indices grow
        xy = np.array([[0.5, 0.5], [0.05, 0.0], [0.15 * step, np.sin(0.22 * step) + 0.05],
                       [0.05 + 0.2 * step, 0.05], u_xy[min(step, 2)], (0.98, 0.03), [1.0, 1.0]])
        rows = np.flatnonzero(rp.following())
        got = rp._carrots(rows, xy[rows], target[rows], float(step))
        for g, i in zip(got, rows):
            path, arc, k0, best = hand[i]
            want, k, best, dropped = _carrot_by_hand(path, arc, k0, best, xy[i], target[i], OPT)
            assert np.array_equal(g, want), (step, i)
            assert rp.index[i] == k and rp.best_arc[i] == best and (rp.paths[i] is None) == dropped
            hand[i][2:] = [k, best]
        assert not rp.following()[0] and not rp.following()[1]   # 1 and 3 points: in reach
    assert rp.index[2] > 10 and rp.index[3] > 5 and rp.index[4] >= 10 and rp.index[5] >= 20


def _gap_by_the_start():
    """Two discs 0.2 m ahead of a robot at the origin, 2 (R_R + 4 cm) apart.

    The gap lies within ``escape_radius`` of the start, whose cells need only
    ``min_clearance``, so the first try (5 cm) passes through it.
    """
    off = 0.1 + R_R + 0.04
    return np.array([_disc(0.2, off, 0.1), _disc(0.2, -off, 0.1)])


def test_a_path_through_a_gap_by_the_start_is_a_squeeze_and_a_detour_goes_round():
    discs, start, goal = _gap_by_the_start(), np.zeros(2), np.array([2.0, 0.0])
    valid = np.ones(len(discs), bool)
    field = planner.goal_field(start, goal, discs, valid, R_R, OPT)
    through = field.path_from(start)
    assert not field.squeeze                                   # the 5 cm try made it
    assert np.abs(through[:, 1]).max() < 0.05                  # straight through the gap
    assert _clearance(through[1:-1], discs).min() < OPT.mid_clearance
    rp = Replanner(1, ReplanOptions(after=1.0), R_R)
    _drive(rp, [(0.0, 0.0)] * 3, discs)                        # a stall: the first plan
    assert rp.plans[0] == 1 and rp.squeezed[0]                 # R9 may hold it in there
    # the detour relaxes only the start's own cells: round the pair, with the clearance
    round_ = planner.goal_field(start, goal, discs, valid, R_R, OPT, detour=True)
    path = round_.path_from(start)
    assert np.abs(path[:, 1]).max() > 0.1 + 0.1 + R_R + 0.04
    assert _clearance(path[2:-1], discs).min() >= OPT.clearance - 1e-6


def test_a_stall_off_a_squeezed_path_does_not_reuse_its_grid_for_the_detour():
    discs = _gap_by_the_start()
    rp = Replanner(1, ReplanOptions(after=1.0), R_R)
    _drive(rp, [(0.0, 0.0)] * 3, discs)                  # the first plan, through the gap
    assert rp.squeezed[0] and not rp.fields[0].squeeze
    rp.drop(0)                                           # off its path: the grid may be reused
    _drive(rp, [(0.0, 0.0)] * 3, discs)                  # stalled again
    assert rp.plans[0] == 2 and rp.detour[0]
    path = rp.planned[0]
    assert np.abs(path[:, 1]).max() > 0.1 + 0.1 + R_R + 0.04   # round the pair, not through
    assert _clearance(path[2:-1], discs).min() >= OPT.clearance - 1e-6
