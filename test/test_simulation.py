"""Batched simulator: the navigator on the shipped worlds, and the outcome logic itself."""
import functools

import numpy as np
import pytest

from ellipse_nav.core import simulation as S
from ellipse_nav.core.world import World, stack_worlds
from ellipse_nav.world_files import load_world
from ellipse_nav.resources import config_path

SEED = 7


def _world(name):
    return load_world(config_path('worlds', f'{name}.yaml'))


@pytest.fixture(scope='module')
def elliptic_runs():
    """The four shipped worlds in ONE batched run (elliptic, ellipse perception, default noise)."""
    worlds = [_world(n) for n in ('default', 'wall', 'u_trap', 'moving')]
    return worlds, S.simulate(worlds, S.EllipticMethod(), seed=SEED, record=True)


@pytest.mark.parametrize('index,name', [(0, 'default'), (1, 'wall'), (2, 'u_trap'), (3, 'moving')])
def test_shipped_world_is_reached_without_collision(elliptic_runs, index, name):
    worlds, res = elliptic_runs
    m = res.metrics(index)
    assert m['outcome'] == 'reached', m
    assert res.min_clearance[index] > 0.0
    # reached means the axle centre is inside the target circle
    w = worlds[index]
    assert np.hypot(*(res.final_pose[index, :2] - w.target)) <= w.target_radius
    # no detour absurdity: at most three times the straight line
    assert res.path_length[index] < 3 * np.hypot(*(w.target - w.robot[:2]))


def test_u_trap_has_no_back_and_forth(elliptic_runs):
    _, res = elliptic_runs
    tr = res.trace
    n = len(tr.path(2))
    mode, direction = tr.mode[:n - 1, 2], tr.direction[:n - 1, 2]
    avoid = mode == S.MODE_AVOIDANCE
    both = avoid[1:] & avoid[:-1]
    flips = both & (direction[1:] != direction[:-1])
    assert not flips.any(), f'avoidance direction flipped at t = {tr.t[1:n - 1][flips][:5]}'
    # progress towards the target never goes back by more than the U's half depth
    xy = tr.pose[:n, 2, :2]
    target = _world('u_trap').target
    d = np.hypot(*(xy - target).T)
    regress = d - np.minimum.accumulate(d)
    assert regress.max() < 0.2, f'moved {regress.max():.2f} m back away from the target'


def test_wall_elliptic_path_is_shorter_than_circular(elliptic_runs):
    worlds, res = elliptic_runs
    circ = S.simulate([worlds[1]], S.CircularMethod(), seed=SEED)
    assert circ.outcome == ['reached']
    assert res.path_length[1] < circ.path_length[0]


# --- the outcome logic, with trivial methods -----------------------------------------------

class Constant:
    """Drives every robot with the same (v, w), never avoids anything."""

    def __init__(self, v, w=0.0):
        self.name, self.v, self.w = 'constant', v, w
        self.calls = 0

    def reset(self, n_worlds):
        self.n = n_worlds

    def step(self, pose, target, obstacles, valid, dt):
        self.calls += 1
        n = pose.shape[0]
        z = np.zeros(n, dtype=int)
        return S.MethodOutput(v=np.full(n, self.v), w=np.full(n, self.w), mode=z, active=z - 1,
                              v1=np.full(n, np.nan), v2=np.full(n, np.nan))


def _w(obstacles=(), theta=0.0, start=(0.3, 0.0), target=(2.7, 0.0), velocities=None):
    obs = np.array(obstacles, dtype=float).reshape(-1, 5)
    vel = np.zeros((len(obs), 2)) if velocities is None else np.array(velocities, dtype=float)
    return World('t', np.array([0.0, 3.0, -1.0, 1.0]), np.array([*start, theta]), 0.065,
                 np.array(target, dtype=float), 0.05, obs, vel)


def test_driving_straight_into_an_obstacle_is_a_collision_at_contact():
    # circle of radius 0.2 at x = 1.0: the disc (R_R 0.065) touches it when x = 0.735
    res = S.simulate([_w([[1.0, 0.0, 0.2, 0.2, 0.0]])], Constant(0.2), noise=(0, 0))
    assert res.outcome == ['collision']
    assert res.time[0] == pytest.approx((0.735 - 0.3) / 0.2, abs=0.021)
    assert res.min_clearance[0] < 0.0
    assert res.path_length[0] == pytest.approx(res.time[0] * 0.2, rel=1e-6)


@pytest.mark.parametrize('theta, start, side', [(np.pi, (0.3, 0.0), 0.0),       # x = 0
                                                 (0.0, (2.7, 0.0), 3.0),         # x = 3
                                                 (-np.pi / 2, (1.5, -0.7), -1.0),
                                                 (np.pi / 2, (1.5, 0.7), 1.0)])
def test_leaving_the_arena_is_the_disc_crossing_a_side(theta, start, side):
    # the arena [0, 3] x [-1, 1] is a room: the disc (R_R 0.065) meets a side
    # when its centre is R_R from it
    res = S.simulate([_w(theta=theta, start=start, target=(1.5, 0.0))], Constant(0.2),
                     noise=(0, 0))
    assert res.outcome == ['left_arena']
    gap = abs(side - (start[0] if theta in (0.0, np.pi) else start[1])) - 0.065
    assert res.time[0] == pytest.approx(gap / 0.2, abs=0.021)


def test_reaching_an_empty_world_straight():
    res = S.simulate([_w()], Constant(0.2), noise=(0, 0))
    assert res.outcome == ['reached']
    assert res.time[0] == pytest.approx((2.4 - 0.05) / 0.2, abs=0.021)
    assert res.min_clearance[0] == np.inf


def test_never_moving_is_stuck_then_timeout():
    res = S.simulate([_w()], Constant(0.0), noise=(0, 0), stuck_time=3.0)
    assert res.outcome == ['stuck'] and res.time[0] == pytest.approx(3.0, abs=0.021)
    res = S.simulate([_w()], Constant(0.0), noise=(0, 0), stuck_time=100.0, t_max=2.0)
    assert res.outcome == ['timeout'] and res.time[0] == pytest.approx(2.0, abs=1e-9)
    # circling on the spot also makes no progress
    res = S.simulate([_w()], Constant(0.0, 1.0), noise=(0, 0), stuck_time=3.0)
    assert res.outcome == ['stuck']


def _open_world(theta=0.0):
    return World('open', np.array([-5.0, 5.0, -5.0, 5.0]), np.array([0.0, 0.0, theta]), 0.065,
                 np.array([4.0, 0.0]), 0.05, np.zeros((0, 5)), np.zeros((0, 2)))


def test_new_ground_is_progress_but_going_round_covered_ground_is_not():
    run = dict(noise=(0, 0), stuck_time=10.0, t_max=90.0)
    # straight away from the target: new ground until the disc meets the arena's side, 5 m off
    res = S.simulate([_open_world(np.pi)], Constant(0.2), **run)
    assert res.outcome == ['left_arena'] and res.time[0] == pytest.approx(4.935 / 0.2, abs=0.03)
    res = S.simulate([_open_world(np.pi)], Constant(0.2), stuck_roam=np.inf, **run)
    assert res.outcome == ['stuck'] and res.time[0] == pytest.approx(10.0, abs=0.03)
    # a 0.8 m circle (31.4 s a lap) covers new ground in its first lap, then none
    big = Constant(0.16, 0.2)
    res = S.simulate([_open_world()], big, **run)
    assert res.outcome == ['stuck'] and 25.0 < res.time[0] < 31.5 + 10.0
    res = S.simulate([_open_world()], big, stuck_roam=np.inf, **run)
    assert res.outcome == ['stuck'] and res.time[0] < 25.0
    # a 0.2 m circle never gets STUCK_ROAM from its start: the same end as by the target alone
    small = [S.simulate([_open_world()], Constant(0.04, 0.2), stuck_roam=roam, **run)
             for roam in (S.STUCK_ROAM, np.inf)]
    assert [r.outcome for r in small] == [['stuck'], ['stuck']]
    assert small[0].time[0] == small[1].time[0] < 25.0
    assert S.STUCK_ROAM > 2 * 0.2


def test_the_ground_of_each_world_is_its_own_and_grows_past_its_first_size():
    ground = S._Ground(np.zeros((2, 2)), 1.0)
    idx = np.array([0])
    for k in range(1, 6):                                # world 0 walks 5 m along x
        assert ground.visit(idx, np.array([[float(k), 0.0]])).tolist() == [True]
    assert ground.visit(idx, np.array([[2.5, 0.5]])).tolist() == [False]     # covered
    assert ground.visit(np.array([1]), np.array([[0.5, 0.0]])).tolist() == [False]
    assert ground.visit(np.array([1]), np.array([[3.0, 0.0]])).tolist() == [True]
    assert ground.count.tolist() == [6, 2]


def test_one_outcome_per_world_and_ended_worlds_stop():
    worlds = [_w([[1.0, 0.0, 0.2, 0.2, 0.0]]), _w(theta=np.pi), _w(),
              _w(start=(0.3, 0.5), target=(0.3, -0.5), theta=0.0)]
    res = S.simulate(worlds, Constant(0.2), noise=(0, 0), t_max=30.0, record=True)
    assert res.outcome == ['collision', 'left_arena', 'reached', 'left_arena']
    assert res.counts() == {'reached': 1, 'collision': 1, 'left_arena': 2, 'stuck': 0,
                            'timeout': 0}
    # every world moved only while running: path length = v * its own end time
    np.testing.assert_allclose(res.path_length, 0.2 * res.time, rtol=1e-6)
    tr = res.trace
    for i in range(4):
        rows = tr.running[:, i]
        assert rows[0] and not rows[-1]
        # once ended, never running again, pose frozen
        first_off = np.argmin(rows)
        assert not rows[first_off:].any()
        assert np.all(tr.pose[first_off:, i] == tr.pose[first_off, i])


def test_moving_obstacle_hits_a_parked_robot_and_obstacles_bounce():
    # an obstacle driving at the parked robot
    w = _w([[1.0, 0.0, 0.1, 0.1, 0.0]], velocities=[[-0.1, 0.0]])
    res = S.simulate([w], Constant(0.0), noise=(0, 0), stuck_time=100.0)
    assert res.outcome == ['collision']
    assert res.time[0] == pytest.approx((1.0 - 0.1 - 0.065 - 0.3) / 0.1, abs=0.021)
    # obstacles bounce off the arena walls and stay inside
    w = _w([[1.0, 0.5, 0.2, 0.05, 0.3]], velocities=[[0.3, 0.2]])
    obs = S.obstacles_at(stack_worlds([w]), 60.0)
    assert 0.0 < obs[0, 0, 0] < 3.0 and -1.0 < obs[0, 0, 1] < 1.0


def test_noise_is_seeded_and_perturbs_perception():
    class Spy(Constant):
        def step(self, pose, target, obstacles, valid, dt):
            self.seen = obstacles.copy()
            return super().step(pose, target, obstacles, valid, dt)

    w = _w([[1.0, 0.5, 0.3, 0.1, 0.2]])
    a, b, c = Spy(0.0), Spy(0.0), Spy(0.0)
    for spy, seed in ((a, 1), (b, 1), (c, 2)):
        S.simulate([w], spy, seed=seed, t_max=0.04)
    np.testing.assert_array_equal(a.seen, b.seen)
    assert not np.array_equal(a.seen, c.seen)
    err = a.seen[0, 0] - w.obstacles[0]
    assert 0 < np.abs(err).max() < 0.3
    assert a.seen[0, 0, 2] >= a.seen[0, 0, 3] > 0


def test_bad_arguments_are_refused():
    for kw in ({'dt': 0.0}, {'t_max': -1.0}, {'perception': 'sonar'}, {'noise': (-0.1, 0.0)},
               {'stuck_time': 0.0}, {'stuck_roam': 0.0}, {'stuck_roam': -1.0}):
        with pytest.raises(S.SimulationError):
            S.simulate([_w()], Constant(0.1), **kw)


def test_record_shapes_and_metrics_json():
    res = S.simulate([_w(), _w(theta=np.pi)], Constant(0.2), noise=(0, 0), record=True, t_max=5.0)
    tr = res.trace
    T = len(tr.t)
    assert tr.pose.shape == (T, 2, 3) and tr.mode.shape == (T, 2) and tr.v1.shape == (T, 2)
    assert tr.obstacles is None
    m = res.metrics(0)
    assert set(m) >= {'outcome', 'time', 'path_length', 'min_clearance', 'curvature_integral',
                      'angular_acceleration_integral', 'compute_time_per_step'}
    assert m['min_clearance'] is None          # no obstacle: JSON null instead of inf


def test_smoothness_metrics_see_turning():
    straight = S.simulate([_w()], Constant(0.2), noise=(0, 0), t_max=2.0)
    turning = S.simulate([_w(start=(1.5, 0.0))], Constant(0.2, 0.5), noise=(0, 0), t_max=2.0)
    assert straight.curvature_integral[0] == 0.0
    assert straight.angular_acceleration_integral[0] == 0.0
    # constant curvature 2.5 1/m over 0.4 m of path: integral of k^2 ds = 6.25 * 0.4 = 2.5
    assert turning.curvature_integral[0] == pytest.approx(2.5, rel=1e-6)


def test_ir_perception_sees_a_wall_ahead():
    class Spy(Constant):
        def step(self, pose, target, obstacles, valid, dt):
            self.n_valid = int(valid.sum())
            return super().step(pose, target, obstacles, valid, dt)

    spy = Spy(0.1)
    w = _w([[0.9, 0.0, 0.4, 0.03, np.pi / 2]], start=(0.6, 0.0))
    res = S.simulate([w], spy, perception='ir', t_max=3.0, seed=1)
    assert res.outcome == ['collision']        # the trivial method ignores what it sees ...
    assert spy.n_valid >= 1                    # ... but the IR pipeline did report the wall


def test_range_guard_stops_the_robot_at_an_obstacle_the_tracker_has_not_fitted_yet():
    # a disc 5 cm ahead of the robot: the two front sensors give 2 hits a scan (10 Hz) and the
    # tracker fits after 5 hits, at the third scan (0.2 s), by when the robot driving at
    # 0.2 m/s has closed the 5 cm; R11 brakes on the raw ranges from the first scan on
    from ellipse_nav.core.control import NavGains
    w = _w([[0.3 + 0.065 + 0.05 + 0.08, 0.0, 0.08, 0.08, 0.0]], start=(0.3, 0.0))
    runs = {rg: S.simulate([w], S.EllipticMethod(NavGains(range_guard=rg)), perception='ir',
                           t_max=4.0)
            for rg in (False, True)}
    assert runs[False].outcome == ['collision']
    assert runs[True].outcome != ['collision']
    assert runs[True].min_clearance[0] > 0.02
    assert runs[True].path_length[0] > 0.1          # and it goes round, once the disc is fitted


def test_ellipse_perception_passes_no_ranges():
    class Spy(S.EllipticMethod):
        def __init__(self):
            super().__init__()
            self.seen = []

        def step(self, pose, target, obstacles, valid, dt, ranges=None):
            self.seen.append(ranges)
            return super().step(pose, target, obstacles, valid, dt, ranges=ranges)
    ellipse_mode, ir_mode = Spy(), Spy()
    S.simulate([_w(start=(1.0, 0.0))], ellipse_mode, t_max=0.1)
    S.simulate([_w(start=(1.0, 0.0))], ir_mode, perception='ir', t_max=0.1)
    assert ellipse_mode.seen and all(r is None for r in ellipse_mode.seen)
    assert ir_mode.seen and all(r.ranges.shape == (1, 9) for r in ir_mode.seen)


def test_nearest_distance_matches_the_full_eberly_minimum():
    from ellipse_nav.core import ellipse as E
    rng = np.random.default_rng(5)
    n_w, n = 300, 30
    a = rng.uniform(0.05, 0.6, (n_w, n))
    obs = np.stack([rng.uniform(0, 3, (n_w, n)), rng.uniform(0, 3, (n_w, n)), a,
                    a * rng.uniform(0.05, 1.0, (n_w, n)),
                    rng.uniform(-np.pi, np.pi, (n_w, n))], -1)
    valid = rng.uniform(size=(n_w, n)) < 0.8
    valid[0] = False                                   # a world without obstacles
    for p in (rng.uniform(0, 3, (n_w, 2)), obs[:, 1, :2] + 0.01):   # anywhere, and next to one
        full = np.where(valid, E.distance_only(obs, p[:, None, :]), np.inf).min(axis=1)
        np.testing.assert_array_equal(S.nearest_distance(obs, valid, p), full)
    assert S.nearest_distance(obs, valid, p)[0] == np.inf


def test_compacting_the_batch_changes_nothing():
    worlds = [_w(start=(2.4, 0.0)), _w([[1.5, 0.05, 0.3, 0.1, 1.2]], start=(1.0, 0.0)),
              _w(start=(2.1, 0.3)), _w([[2.0, 0.1, 0.25, 0.05, 0.5]], start=(1.5, 0.0))]
    class Sizes(S.EllipticMethod):
        def step(self, pose, *args):
            self.sizes.add(pose.shape[0])
            return super().step(pose, *args)

    ma, mb = Sizes(), Sizes()
    ma.sizes, mb.sizes = set(), set()
    a = S.simulate(worlds, ma, noise=(0, 0), compact_below=0.0, record=True)
    b = S.simulate(worlds, mb, noise=(0, 0), compact_below=0.9, record=True)
    assert ma.sizes == {4} and min(mb.sizes) < 4      # b really was compacted
    assert a.outcome == b.outcome
    assert len(set(a.time.tolist())) > 2               # worlds ended at different times
    for field in ('time', 'path_length', 'min_clearance', 'final_pose', 'curvature_integral'):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    for field in ('pose', 'mode', 'active', 'direction', 'v1'):
        np.testing.assert_array_equal(getattr(a.trace, field), getattr(b.trace, field))


def test_saved_paths_are_every_kth_recorded_pose_then_the_final_one():
    # worlds ending at different times, the batch compacted as they end
    worlds = [_w(start=(2.4, 0.0)), _w([[1.5, 0.05, 0.3, 0.1, 1.2]], start=(1.0, 0.0)),
              _w(start=(2.1, 0.3)), _w([[2.0, 0.1, 0.25, 0.05, 0.5]], start=(1.5, 0.0))]
    full = S.simulate(worlds, S.EllipticMethod(), noise=(0, 0), record=True, compact_below=0.0)
    kept = S.simulate(worlds, S.EllipticMethod(), noise=(0, 0), path_every=7, compact_below=0.9)
    assert full.trace is not None and kept.trace is None and full.paths is None
    assert len(set(full.steps.tolist())) > 2
    for i in range(len(worlds)):
        k = np.arange(0, full.steps[i], 7)                 # the rows where world i ran
        p = kept.paths[i]
        assert p.dtype == np.float32 and p.shape == (k.size + 1, 3)
        np.testing.assert_allclose(p[:-1, :2], full.trace.pose[k, i, :2], atol=1e-5)
        np.testing.assert_array_equal(p[:-1, 2], full.trace.mode[k, i])
        np.testing.assert_allclose(p[-1, :2], full.final_pose[i, :2], atol=1e-5)
        assert p[-1, 2] == -1


@pytest.mark.parametrize('bad', [-1, 1.5, True, '5', 'x', None])
def test_a_bad_path_period_is_refused(bad):
    with pytest.raises(S.SimulationError, match='path_every'):
        S.simulate([_w()], Constant(0.1), path_every=bad)


def test_progress_callback_and_stacked_input():
    calls = []
    stacked = stack_worlds([_w(), _w(theta=np.pi)])
    res = S.simulate(stacked, Constant(0.2), noise=(0, 0), progress=lambda *a: calls.append(a),
                     progress_every=2.0)
    assert res.outcome == ['reached', 'left_arena']
    assert len(calls) >= 2
    times = [c[0] for c in calls]
    assert times == sorted(times) and calls[-1][1] == 0 and all(c[2] == 2 for c in calls)
    assert calls[0][1] == 1                    # at t = 2 s one world (left_arena at 1.5 s) has ended


@pytest.mark.parametrize('perception', ['ellipse', 'ir'])
def test_a_world_perceives_the_same_noise_alone_as_in_a_batch(perception):
    """Replaying one survey world alone must reproduce its run in the batch.

    In IR mode the reading noise came from one stream per batch, so a survey
    world replayed alone scanned other noise (another end in a reviewer's run).
    """
    names = ('default', 'wall', 'u_trap')
    worlds = [load_world(config_path('worlds', f'{n}.yaml')) for n in names]
    run = functools.partial(S.simulate, method=S.EllipticMethod(), record=True, t_max=6.0,
                            perception=perception)
    batch = run(worlds, seed=4)
    alone = run([worlds[1]], seed=4)
    np.testing.assert_array_equal(batch.trace.pose[:, 1], alone.trace.pose[:, 0])
    other_seed = run([worlds[1]], seed=5)
    assert not np.array_equal(other_seed.trace.pose[:, 0], alone.trace.pose[:, 0])


@pytest.mark.parametrize('filtered', [True, False])
def test_ir_sensors_see_the_sides_which_the_walls_explain(filtered):
    # the robot drives along the bottom side, its disc 4 cm from it: the right-hand sensors
    # see the side; with the wall ellipses the tracker gets none of those points
    from ellipse_nav.core import ir as _ir
    from ellipse_nav.core.navigator import arena_walls
    arena = np.array([[0.0, 3.0, -1.0, 1.0]])
    perception = S._IRPerception(['w'], period=0.1, noise=0.0, max_tracks=16,
                                 seed=0, tracker_options={},
                                 arena=arena, walls=arena_walls(arena) if filtered else None)
    none, running = np.zeros((1, 0, 5)), np.ones(1, dtype=bool)
    right = _ir.SENSOR_NAMES.index('right_90')
    for k in range(10):
        pose = np.array([[0.3 + 0.02 * k, -1.0 + 0.065 + 0.04, 0.0]])
        _, valid = perception(0.1 * k, pose, none, none[..., 0].astype(bool), running)
        assert perception.ranges[0, right] == pytest.approx(0.04 + 0.065 - _ir.MOUNT_RADIUS
                                                            * np.cos(np.deg2rad(13.0)), abs=0.01)
    assert valid.any() != filtered          # unfiltered, the side became a tracked obstacle


def test_ir_tracks_of_an_obstacle_that_left_clear_when_the_sensors_see_through_its_place():
    # the tracker keeps a track 30 s; within 2 s only the free rays of the scans can clear it
    perception = S._IRPerception(['w'], period=0.1, noise=0.0, max_tracks=16,
                                 seed=0, tracker_options={})
    here = np.array([[[0.5, 0.16, 0.1, 0.05, 0.0]]])      # 5 cm left of the robot's disc
    gone = np.array([[[5.0, 5.0, 0.1, 0.05, 0.0]]])
    present, running = np.ones((1, 1), dtype=bool), np.ones(1, dtype=bool)
    for k in range(20):
        pose = np.array([[0.3 + 0.02 * k, 0.0, 0.0]])
        _, valid = perception(0.1 * k, pose, here, present, running)
    assert valid[0].sum() == 1
    for k in range(20):
        pose = np.array([[0.3 + 0.02 * k, 0.0, 0.0]])
        _, valid = perception(2.0 + 0.1 * k, pose, gone, present, running)
    assert not valid[0].any()


def test_ir_sensors_do_not_see_the_sides_without_walls():
    from ellipse_nav.core import ir as _ir
    perception = S._IRPerception(['w'], period=0.1, noise=0.0, max_tracks=16,
                                 seed=0, tracker_options={})
    pose = np.array([[0.3, -1.0 + 0.065 + 0.04, 0.0]])
    none = np.zeros((1, 0, 5))
    perception(0.0, pose, none, none[..., 0].astype(bool), np.ones(1, dtype=bool))
    assert np.all(np.isinf(perception.ranges)) and perception.ranges.shape == (1, _ir.N_SENSORS)


def test_each_world_is_passed_on_once_as_it_ends_with_the_results_returned():
    # worlds ending at 0.26 s, at 5.76 and 5.06 s, and at the time limit (never moving)
    worlds = [_w(start=(2.6, 0.0)), _w(start=(1.5, 0.0)), _w([[1.5, 0.05, 0.3, 0.1, 1.2]]),
              _w(start=(0.3, 0.5), target=(0.3, -0.5))]
    calls = []

    class Still(Constant):                              # the last world never moves
        def step(self, pose, *args, **kwargs):
            out = super().step(pose, *args, **kwargs)
            out.v[pose[:, 1] > 0.4] = 0.0
            return out
    res = S.simulate(worlds, Still(0.2), noise=(0, 0), t_max=12.0, stuck_time=100.0,
                     path_every=3, progress_every=2.0,
                     on_end=lambda idx, r: calls.append((idx.copy(), r)))
    assert res.outcome == ['reached', 'reached', 'collision', 'timeout']
    # each once, at the first call (every 2 s) after it ended
    assert [idx.tolist() for idx, _ in calls] == [[0], [1, 2], [3]]
    for idx, part in calls:
        assert part.trace is None and part.names == [res.names[i] for i in idx]
        for j, i in enumerate(idx):
            assert part.metrics(j) == res.metrics(i)
            np.testing.assert_array_equal(part.paths[j], res.paths[i])
