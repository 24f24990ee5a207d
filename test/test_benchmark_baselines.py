"""APF and DWA baselines: reach, avoid, and APF's local minimum in a U trap."""
import numpy as np
import pytest

from ellipse_nav.benchmark.baselines import ApfMethod, DwaMethod, DwaParams
from ellipse_nav.core.simulation import simulate
from ellipse_nav.core.world import World

R_R = 0.065


def world(obstacles, start=(0.5, 0.5, 0.0), target=(2.5, 0.5), name='w'):
    obstacles = np.array(obstacles, dtype=float).reshape(-1, 5)
    return World(name=name, arena=np.array([0.0, 3.0, 0.0, 3.0]), robot=np.array(start, float),
                 robot_radius=R_R, target=np.array(target, float), target_radius=0.05,
                 obstacles=obstacles, velocities=np.zeros((len(obstacles), 2)))


METHODS = [ApfMethod, DwaMethod]


@pytest.mark.parametrize('method', METHODS, ids=lambda m: m.name)
def test_reaches_the_target_in_an_empty_world_from_any_heading(method):
    worlds = [world([], start=(0.5, 0.5, th), name=f'h{k}')
              for k, th in enumerate([0.0, np.pi / 2, -np.pi + 1e-3, np.pi - 1e-3])]
    res = simulate(worlds, method(), t_max=40.0, noise=(0.0, 0.0))
    assert res.outcome == ['reached'] * 4
    # turning round first costs little: within 0.5 m of the 1.95 m line
    assert np.all(res.path_length < 2.45) and np.all(res.path_length > 1.9)


@pytest.mark.parametrize('method', METHODS, ids=lambda m: m.name)
def test_avoids_a_single_obstacle_on_the_line(method):
    obstacle = [1.5, 0.52, 0.3, 0.12, 0.3]     # across the straight line, slightly off-centre
    res = simulate([world([obstacle])], method(), t_max=60.0, noise=(0.01, 0.05), seed=3)
    assert res.outcome == ['reached']
    assert res.min_clearance[0] > 0.0
    assert res.path_length[0] > 2.0            # it went around


def u_trap():
    """A cup open towards the start, between the start and the target."""
    return world([[1.6, 0.5, 0.45, 0.05, np.pi / 2],     # bottom of the U, across the line
                  [1.2, 0.95, 0.42, 0.05, 0.0],         # upper arm
                  [1.2, 0.05, 0.42, 0.05, 0.0]],        # lower arm
                 start=(0.4, 0.5, 0.0), target=(2.6, 0.5))


def test_apf_is_caught_in_the_u_trap_local_minimum():
    res = simulate([u_trap()], ApfMethod(), t_max=120.0, noise=(0.0, 0.0), stuck_time=10.0,
                   record=True)
    assert res.outcome == ['stuck']
    assert res.min_clearance[0] > 0.0
    final = res.final_pose[0, :2]
    # it rests inside the cup, in front of its bottom, where the forces cancel
    assert 0.8 < final[0] < 1.6 and 0.1 < final[1] < 0.9
    f, _ = ApfMethod().force(res.final_pose[:1], np.array([[2.6, 0.5]]),
                             u_trap().obstacles[None], np.ones((1, 3), bool))
    assert np.linalg.norm(f) < 0.2             # attraction alone would be 1.0 there


def test_apf_steered_by_r12_leaves_the_u_trap_and_alone_runs_as_before():
    # the survey gives every method R12's fallback, as the limit-cycle methods have it
    from ellipse_nav.benchmark.baselines import WithReplan
    from ellipse_nav.core.planner import ReplanOptions
    run = dict(t_max=120.0, noise=(0.0, 0.0), stuck_time=10.0)
    trapped = simulate([u_trap()], WithReplan(ApfMethod(), ReplanOptions(), R_R), **run)
    assert trapped.outcome == ['reached'] and trapped.min_clearance[0] > 0.0
    # where no robot stalls, no plan: the same run as the method's alone
    free = [world([[1.5, 0.52, 0.3, 0.12, 0.3]])]
    a = simulate(free, WithReplan(ApfMethod(), ReplanOptions(), R_R), t_max=60.0, seed=3)
    b = simulate(free, ApfMethod(), t_max=60.0, seed=3)
    assert a.outcome == b.outcome == ['reached']
    np.testing.assert_array_equal(a.path_length, b.path_length)


def test_dwa_holds_commands_between_replans_and_respects_the_window():
    m = DwaMethod()
    m.reset(1)
    pose = np.array([[0.5, 0.5, 0.0]])
    target = np.array([[2.5, 0.5]])
    obs = np.zeros((1, 0, 5))
    valid = np.zeros((1, 0), bool)
    out = [m.step(pose, target, obs, valid, 0.02) for _ in range(10)]
    v = np.array([o.v[0] for o in out])
    # from rest the window allows at most acc_v * period per replan
    assert v[0] == pytest.approx(m.params.acc_v * m.params.period)
    assert np.all(v[:5] == v[0])                 # held for the 0.1 s period
    assert v[5] == pytest.approx(2 * m.params.acc_v * m.params.period)


@pytest.mark.parametrize('method', METHODS, ids=lambda m: m.name)
def test_compacting_the_batch_changes_nothing(method):
    # worlds that end at different times; with compaction each step sees only the running ones
    worlds = [world([], start=(2.2, 0.5, 0.0), name='near'),
              world([[1.5, 0.52, 0.3, 0.12, 0.3]], name='round'),
              world([], start=(1.2, 1.0, 2.0), name='turn'),
              world([[1.4, 0.5, 0.2, 0.2, 0.0]], start=(0.5, 0.6, 0.0), name='disc')]

    class Sized(method):
        def step(self, pose, *args):
            self.sizes.add(pose.shape[0])
            return super().step(pose, *args)

    ma, mb = Sized(), Sized()
    ma.sizes, mb.sizes = set(), set()
    a = simulate(worlds, ma, t_max=40.0, seed=2, compact_below=0.0, record=True)
    b = simulate(worlds, mb, t_max=40.0, seed=2, compact_below=0.9, record=True)
    assert ma.sizes == {4} and min(mb.sizes) < 4          # b really was compacted
    assert len(set(a.time.tolist())) > 2                  # worlds ended at different times
    assert a.outcome == b.outcome
    for field in ('time', 'path_length', 'min_clearance', 'final_pose',
                  'angular_acceleration_integral'):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    np.testing.assert_array_equal(a.trace.pose, b.trace.pose)


def _first_period(params):
    """DWA's command 2 cm from a disc, moving past it towards a target behind it, no noise.

    Returns ``(v, clearance now, clearance gained over one period)`` [m/s, m, m].
    """
    from ellipse_nav.core import ellipse, kinematics
    disc = np.array([[[1.5, 1.0, 0.3, 0.3, 0.0]]])
    pose = np.array([[1.5, 1.0 - 0.3 - R_R - 0.02, 0.0]])      # heading along the tangent
    method = DwaMethod(params=params)
    method.reset(1)
    v, w, _ = method.plan(pose, np.array([[2.5, 1.0]]), disc, np.ones((1, 1), bool),
                          (np.array([0.1]), np.array([0.0])))
    now = ellipse.distance_only(disc, pose[:, None, :2])[0, 0] - R_R
    after = kinematics.integrate(pose, v, w, params.period)
    gained = ellipse.distance_only(disc, after[:, None, :2])[0, 0] - R_R - now
    return float(v[0]), now, gained


def test_dwa_within_its_safety_distance_moves_only_to_gain_clearance():
    params = DwaParams()
    v, now, gained = _first_period(params)
    assert now < params.safety                                 # inside: the escape rule
    assert v == 0.0 or gained >= params.escape_gain - 1e-9
    assert gained >= -1e-12
    # the rule before: an arc past the disc that gains almost nothing was allowed
    v_old, _, gained_old = _first_period(DwaParams(escape_gain=-1e-4))
    assert v_old > 0.0 and gained_old < params.escape_gain


def test_dwa_checks_the_nearest_obstacles_not_the_arena_walls_first():
    # the walls' centres are 2.5 m away but their A is about 4 m: by centre distance
    # minus A they came first wherever the robot was, and took half of the places
    from ellipse_nav.core.navigator import arena_walls
    from ellipse_nav.core.selection import lower_bound
    rng = np.random.default_rng(3)
    k = DwaParams().k_obstacles
    inner = np.column_stack([rng.uniform(1.0, 4.0, (12, 2)), rng.uniform(0.1, 0.3, 12),
                             np.full(12, 0.05), rng.uniform(-np.pi, np.pi, 12)])
    inner[:, 2:4] = np.sort(inner[:, 2:4], axis=1)[:, ::-1]
    obstacles = np.concatenate([arena_walls(np.array([0.0, 5.0, 0.0, 5.0])), inner])[None]
    valid = np.ones(obstacles.shape[:2], dtype=bool)
    pose = np.array([[2.5, 2.5, 0.0]])
    sel, sel_valid = DwaMethod()._nearest(pose, obstacles, valid)
    assert sel_valid.all() and sel.shape == (1, k, 5)
    # at the centre of the room every wall is 2.5 m off: the k nearest are all inner ones
    truth = np.argsort(lower_bound(inner, pose[:, :2]))[:k]
    assert sorted(map(tuple, sel[0])) == sorted(map(tuple, inner[truth]))
