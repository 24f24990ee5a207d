"""The no-path oracle on hand-made worlds, its grid planner and its distance."""
import heapq
import math

import numpy as np
import pytest

from ellipse_nav.benchmark import oracle
from ellipse_nav.benchmark.worlds import SurveyConfig, random_world, survey_worlds
from ellipse_nav.core import ellipse as core_ellipse
from ellipse_nav.core import grid
from ellipse_nav.core.world import World

R_R = 0.065


def make_world(obstacles, name='hand', start=(0.5, 0.5), target=(4.5, 4.5)):
    obstacles = np.array(obstacles, dtype=float).reshape(-1, 5)
    return World(name=name, arena=np.array([0.0, 5.0, 0.0, 5.0]),
                 robot=np.array([*start, 0.0]), robot_radius=R_R,
                 target=np.array(target, dtype=float), target_radius=0.05,
                 obstacles=obstacles, velocities=np.zeros((len(obstacles), 2)))


def sampled_distance(e, p, n=100_001):
    """Unsigned distance by dense sampling of the boundary (reference)."""
    h, k, a, b, om = e
    t = np.linspace(0.0, 2 * np.pi, n)
    x, y = a * np.cos(t), b * np.sin(t)
    c, s = np.cos(om), np.sin(om)
    return np.hypot(h + c * x - s * y - p[0], k + s * x + c * y - p[1]).min()


def test_point_ellipse_distance_matches_sampling_inside_and_outside():
    rng = np.random.default_rng(7)
    n = 120
    a = rng.uniform(0.05, 0.5, n)
    b = a * np.concatenate([[1.0, 1.0], rng.uniform(0.01, 1.0, n - 2)])  # a = b included
    e = np.stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), a, b, rng.uniform(-4, 4, n)], -1)
    p = e[:, :2] + rng.uniform(-0.7, 0.7, (n, 2))
    p[:5] = e[:5, :2]                                 # centres: deepest inside
    d, q = grid.point_ellipse_distance(e, p)
    ref = np.array([sampled_distance(e[i], p[i]) for i in range(n)])
    assert np.max(np.abs(np.abs(d) - ref)) < 2e-5
    inside = core_ellipse.implicit(e, p) < 1.0
    assert np.all((d < 0) == inside)
    assert np.allclose(core_ellipse.implicit(e, q), 1.0, atol=1e-6)   # q on the boundary
    d_core = core_ellipse.distance_only(e, p)
    assert np.max(np.abs(d - d_core)) < 2e-5


def test_clearance_field_is_the_true_distance_not_the_grown_ellipse():
    # benchmark.md: A = 0.5, B = 0.05 grown by r = 0.065 passes within 0.044 m
    # of the obstacle; the field must report the true distance there.
    e = np.array([[2.5, 2.5, 0.5, 0.05, 0.0]])
    field = grid.clearance_field(e[None], np.ones((1, 1), bool), np.array([0., 5., 0., 5.]),
                                   0.02, 0.3)[0]
    ys, xs = np.mgrid[0:250, 0:250]
    cx, cy = (xs + 0.5) * 0.02, (ys + 0.5) * 0.02
    grown = core_ellipse.implicit(core_ellipse.inflate(e[0], R_R), np.stack([cx, cy], -1)) <= 1.0
    outside = field > 0
    gap = field[grown & outside]
    assert gap.min() < 0.05           # cells the grown ellipse calls "blocked" are this close
    for j, i in [(125, 150), (128, 149), (131, 100), (140, 125), (125, 162)]:
        ref = sampled_distance(e[0], (cx[j, i], cy[j, i]))
        assert abs(field[j, i] - min(ref, 0.3)) < 1e-4


@pytest.mark.parametrize('h', [0.02, 0.04, 0.05])
def test_clearance_field_box_screen_changes_no_cell(h, monkeypatch):
    """Cells screened out by the ellipse's own box would have kept the clip value, bit for bit.

    Axis-aligned ellipses centred on cells, with axes on the grid, put cells exactly
    at ``A + cmax``, where the distance rounds to 1 ulp below ``cmax``.
    """
    rng = np.random.default_rng(11)
    k = rng.integers(20, 80, (12, 2))
    obstacles = np.stack([(k[:, 0] + 0.5) * h, (k[:, 1] + 0.5) * h, rng.integers(3, 10, 12) * h,
                          rng.integers(1, 3, 12) * h,
                          rng.choice([0.0, np.pi / 2, -np.pi / 2, np.pi, 0.3, 2.0], 12)], -1)
    arena, cmax = np.array([0.0, 100 * h, 0.0, 100 * h]), 4 * h
    valid = np.ones((1, 12), bool)
    screened = grid.clearance_field(obstacles[None], valid, arena, h, cmax)
    monkeypatch.setattr(grid, '_SCREEN_SLACK', np.inf)         # no box screen
    every_cell = grid.clearance_field(obstacles[None], valid, arena, h, cmax)
    assert (every_cell < cmax).any() and (every_cell == -1.0).any()
    np.testing.assert_array_equal(screened, every_cell)


def dijkstra(free, src, h):
    ny, nx = free.shape
    moves = [(dj, di, h * math.hypot(dj, di)) for dj in range(-2, 3) for di in range(-2, 3)
             if (dj, di) != (0, 0) and math.gcd(abs(dj), abs(di)) == 1]
    dist = np.full(free.shape, np.inf)
    dist[src] = 0.0
    heap = [(0.0, src)]
    while heap:
        d, (j, i) = heapq.heappop(heap)
        if d > dist[j, i]:
            continue
        for dj, di, c in moves:
            a, b = j + dj, i + di
            if 0 <= a < ny and 0 <= b < nx and free[a, b] and d + c < dist[a, b]:
                dist[a, b] = d + c
                heapq.heappush(heap, (d + c, (a, b)))
    return dist


@pytest.mark.parametrize('density', [0.0, 0.3, 0.45])
def test_grid_distances_equal_dijkstra_with_16_connectivity(density):
    rng = np.random.default_rng(11)
    free = rng.random((3, 31, 29)) >= density
    src = np.array([[0, 0], [15, 14], [30, 28]])
    free[np.arange(3), src[:, 0], src[:, 1]] = True
    got = grid.grid_distances(free, src, 0.1)
    for w in range(3):
        ref = dijkstra(free[w], tuple(src[w]), 0.1)
        assert np.array_equal(np.isfinite(ref), np.isfinite(got[w]))
        fin = np.isfinite(ref)
        assert np.allclose(got[w][fin], ref[fin], atol=1e-9)


def serpentine(ny, nx, walls):
    """A grid of ``walls`` wall columns whose gaps alternate between top and bottom.

    The way across turns up and down at every wall, and each turn costs the
    row sweeps another pass. Walls are two columns thick: a knight move
    jumps a one-column wall.
    """
    free = np.ones((ny, nx), bool)
    for k, c in enumerate(np.linspace(2, nx - 4, walls).astype(int)):
        free[:, c:c + 2] = False
        free[(ny - 1) if k % 2 == 0 else 0, c:c + 2] = True     # the gap, top and bottom in turn
    return free


def test_grid_distances_mixed_batch_where_worlds_settle_after_different_rounds():
    # an open grid settles in one round, a winding one needs a round per two
    # turns: the batch must keep each world's own result as worlds leave it
    free = np.stack([np.ones((23, 40), bool), serpentine(23, 40, 3), serpentine(23, 40, 9)])
    src = np.zeros((3, 2), dtype=int)
    got = grid.grid_distances(free, src, 0.05)
    for w in range(3):
        ref = dijkstra(free[w], tuple(src[w]), 0.05)
        assert np.array_equal(np.isfinite(ref), np.isfinite(got[w]))
        assert np.allclose(got[w][np.isfinite(ref)], ref[np.isfinite(ref)], atol=1e-9)
    assert got[2][0, 39] > 8 * 22 * 0.05          # it really winds


def test_unsettled_finds_a_cell_a_move_can_improve():
    free = serpentine(15, 20, 4)[None]
    dist = grid.grid_distances(free, np.array([[0, 0]]), 0.1)
    padded = np.pad(dist, ((0, 0), (2, 2), (2, 2)), constant_values=np.inf)
    assert not grid._unsettled(padded, free, 0.1, 1e-7)[0]
    for j, i in [(7, 1), (7, 0), (14, 19), (0, 10)]:   # inside, left edge, a corner, bottom edge
        assert free[0, j, i]
        padded[0, 2 + j, 2 + i] += 0.05           # one free cell made worse than a neighbour
        assert grid._unsettled(padded, free, 0.1, 1e-7)[0]
        padded[0, 2 + j, 2 + i] -= 0.05 - 1e-9    # worse by less than tol: settled
        assert not grid._unsettled(padded, free, 0.1, 1e-7)[0]
        padded[0, 2 + j, 2 + i] -= 1e-9


def test_open_world_is_solvable_with_the_straight_line_length():
    (res,) = oracle.solve([make_world([])])
    straight = math.hypot(4.0, 4.0) - 0.05
    assert res.status == 'path' and res.solvable is True
    assert res.straight == pytest.approx(straight)
    assert straight - 1e-9 <= res.shortest < straight + 0.03


def test_detour_around_one_obstacle_is_longer_than_the_line():
    (res,) = oracle.solve([make_world([[2.5, 2.5, 0.6, 0.2, -np.pi / 4]])])
    assert res.status == 'path'
    # The tangent detour: from the start to the major-axis tip with R_R
    # clearance and on: at least the two-leg path through the tip point.
    tip = np.array([2.5, 2.5]) + (0.6 + R_R) * np.array([np.cos(-np.pi / 4), np.sin(-np.pi / 4)])
    two_leg = np.linalg.norm(tip - [0.5, 0.5]) + np.linalg.norm([4.5, 4.5] - tip) - 0.05
    assert res.shortest > res.straight + 0.05
    assert res.shortest >= two_leg - 0.02
    assert res.shortest < two_leg * 1.03


def test_ring_of_overlapping_ellipses_seals_the_target():
    centre = np.array([4.1, 4.1])
    ring = []
    for ang in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        c = centre + 0.5 * np.array([np.cos(ang), np.sin(ang)])
        ring.append([*c, 0.2, 0.06, ang + np.pi / 2])   # tangent to the ring, overlapping
    res, = oracle.solve([make_world(ring, target=tuple(centre))])
    assert res.status == 'no_path' and res.solvable is False
    assert math.isnan(res.shortest)


def wall_with_gap(gap):
    """A vertical wall x = 2.5 across the arena with one gap of ``gap`` metres at y = 2.5."""
    a = 1.4
    lower = [2.5, 2.5 - gap / 2 - a, a, 0.1, np.pi / 2]
    upper = [2.5, 2.5 + gap / 2 + a, a, 0.1, np.pi / 2]
    return make_world([lower, upper])


# The default grid (h = 0.02 m, refined to 0.005 m) decides every gap more
# than about 16 mm from 2 R_R (cell-centre offset + pessimistic margin);
# closer ones may be reported "marginal", never wrong (next test).
@pytest.mark.parametrize('gap, expected', [(2 * R_R - 0.03, 'no_path'), (2 * R_R - 0.02, 'no_path'),
                                           (2 * R_R + 0.02, 'path'), (2 * R_R + 0.03, 'path')])
def test_gap_narrower_than_the_robot_is_closed_and_wider_is_open(gap, expected):
    res, = oracle.solve([wall_with_gap(gap)])
    assert res.status == expected
    if expected == 'path':
        assert res.shortest == pytest.approx(math.hypot(4, 4) - 0.05, abs=0.03)
        # a gap below 2 (R_R + margin) is too tight for the navigator's margin
        assert res.margin_status == 'no_path'


@pytest.mark.parametrize('gap, expected', [(1.5 * R_R, 'no_path'), (2 * R_R - 0.02, 'no_path'),
                                           (2 * R_R + 0.03, 'path')])
def test_the_arena_sides_are_walls_the_disc_must_clear(gap, expected):
    # a wall hanging from the top side down to ``gap`` above the bottom one: the disc
    # (not only its centre) must pass between the wall's lower tip and the side
    a = 2.6
    res, = oracle.solve([make_world([[2.5, gap + a, a, 0.1, np.pi / 2]])])
    assert res.status == expected
    if expected == 'path':       # down through the gap (centre below y = gap), then up
        assert res.shortest >= math.hypot(2.0, 0.5 - gap) + math.hypot(2.0, 4.5 - gap) - 0.05


@pytest.mark.parametrize('target, obstacles, expected', [
    ((4.97, 2.5), [], 'path'),                   # the disc's centre gets 0.035 m from it
    ((0.04, 4.96), [], 'path'),                  # in a corner: 0.035 m
    ((0.02, 4.98), [], 'no_path'),               # in a corner: 0.064 m, out of reach
    ((2.5, 2.64), [[2.5, 2.5, 0.3, 0.1, 0.0]], 'path'),       # 0.025 m from the disc's reach
    ((2.5, 2.605), [[2.5, 2.5, 0.3, 0.1, 0.0]], 'no_path'),   # 0.06 m: out of reach
])
def test_a_target_whose_own_cell_is_blocked_is_reached_from_within_its_radius(
        target, obstacles, expected):
    # the robot has arrived when its centre is within R_T = 0.05 m of the target, so a
    # target closer than R_R to a side or an obstacle can still be reached
    res, = oracle.solve([make_world(obstacles, target=target)])
    assert res.status == expected
    if expected == 'path':
        assert res.shortest >= res.straight


@pytest.mark.parametrize('where', ['side', 'corner', 'obstacle'])
def test_the_verdict_follows_the_distance_from_the_disc_s_reach_to_the_target(where):
    # g: how far the target lies beyond the nearest centre a disc can take, against
    # R_T = 0.05 m; within the grids' resolution the oracle may say marginal, never wrong
    gaps = [0.01, 0.03, 0.04, 0.046, 0.049, 0.051, 0.054, 0.06, 0.064]
    for g in gaps:
        if where == 'side':         # beyond x = 5 - R_R, the right side's limit
            target, obstacles = (5.0 - R_R + g, 2.5), []
        elif where == 'corner':     # along the diagonal beyond (5 - R_R, 5 - R_R)
            target, obstacles = (5.0 - R_R + g / math.sqrt(2), 5.0 - R_R + g / math.sqrt(2)), []
        else:                       # above a flat ellipse whose top is y = 2.6
            target, obstacles = (2.5, 2.6 + R_R - g), [[2.5, 2.5, 0.3, 0.1, 0.0]]
        res, = oracle.solve([make_world(obstacles, target=target)])
        if g < 0.05:
            assert res.status != 'no_path', (g, res)
        else:
            assert res.status != 'path', (g, res)
        if g <= 0.03:
            assert res.status == 'path', (g, res)
        if g >= 0.06 and where != 'obstacle':
            assert res.status == 'no_path', (g, res)


def test_moving_world_is_not_decided():
    w = make_world([[2.5, 2.5, 0.2, 0.1, 0.0]])
    w.velocities[:] = [0.02, 0.0]
    res, = oracle.solve([w])
    assert res.status == 'moving' and res.solvable is None


def test_batch_equals_one_by_one_on_survey_worlds():
    worlds = list(survey_worlds(4, seed=3, config=SurveyConfig(n_obstacles=40)))
    batch = oracle.solve(worlds)
    single = [oracle.solve([w])[0] for w in worlds]
    assert [r.status for r in batch] == [r.status for r in single]
    for a, b in zip(batch, single):
        assert a.shortest == pytest.approx(b.shortest, nan_ok=True)


def test_survey_world_respects_the_spec():
    cfg = SurveyConfig()
    w = random_world(5, 0, cfg)
    assert w.obstacles.shape == (40, 5)
    assert np.all((w.obstacles[:, 2] >= 0.10) & (w.obstacles[:, 2] <= 0.40))
    assert np.all((w.obstacles[:, 3] >= 0.05) & (w.obstacles[:, 3] <= w.obstacles[:, 2]))
    for p in (w.robot[:2], w.target):
        d = core_ellipse.distance_only(w.obstacles, p[None, :])
        assert d.min() >= cfg.robot_radius + cfg.margin
    again = random_world(5, 0, cfg)
    assert np.array_equal(w.obstacles, again.obstacles) and w.robot[2] == again.robot[2]
    assert not np.array_equal(w.obstacles, random_world(6, 0, cfg).obstacles)


def test_gap_within_the_resolution_is_never_misjudged():
    # 3 mm either side of 2 R_R: the verdict may be 'marginal', never wrong.
    narrow, = oracle.solve([wall_with_gap(2 * R_R - 0.003)])
    wide, = oracle.solve([wall_with_gap(2 * R_R + 0.003)])
    assert narrow.status in ('no_path', 'marginal')
    assert wide.status in ('path', 'marginal')


@pytest.mark.parametrize('version, reused', [(None, False), (oracle.VERSION - 1, False),
                                             (oracle.VERSION, True)])
def test_cached_verdicts_of_another_oracle_version_are_recomputed(tmp_path, version, reused):
    import json
    from ellipse_nav.benchmark.survey import OracleCache
    from ellipse_nav.benchmark.worlds import digest
    world = make_world([])                                  # open: the oracle says 'path'
    rec = {'digest': digest(world), 'h': 0.02, 'margin': 0.06, 'status': 'no_path',
           'shortest': None, 'straight': 5.6, 'margin_status': 'no_path', 'grid': 0.02}
    if version is not None:
        rec['version'] = version
    path = tmp_path / 'cache.jsonl'
    path.write_text(json.dumps(rec) + '\n')
    verdict, = OracleCache(path, 0.02, 0.06).get([world])
    assert verdict['status'] == ('no_path' if reused else 'path')
    assert json.loads(path.read_text().splitlines()[-1])['version'] == oracle.VERSION


def test_a_world_too_large_for_the_grid_is_not_decided():
    # a 100 km arena at 2 cm would be 2.5e13 cells: refused before any grid is made
    huge = make_world([[2.5, 2.5, 0.2, 0.1, 0.0]])
    huge = World(**{**huge.__dict__, 'arena': np.array([0.0, 1.0e5, 0.0, 1.0e5])})
    res, small = oracle.solve([huge, make_world([])])      # two arenas: decided one by one
    assert res.status == res.margin_status == 'too_large' and res.solvable is None
    assert math.isnan(res.shortest) and res.straight == pytest.approx(math.hypot(4, 4) - 0.05)
    assert small.status == 'path'


def test_a_batch_over_the_cell_budget_is_decided_in_parts_with_the_same_verdicts(monkeypatch):
    worlds = list(survey_worlds(3, seed=3, config=SurveyConfig(n_obstacles=40)))
    worlds += [wall_with_gap(2 * R_R + gap) for gap in (0.018, -0.008, 0.003)]  # refined
    whole = oracle.solve(worlds)
    assert [r.status for r in whole[3:]] == ['path', 'no_path', 'marginal']
    assert {r.grid for r in whole[3:]} == {0.005}
    seen = []
    real = oracle.clearance_field

    def spy(obstacles, *args):
        seen.append(len(obstacles))
        return real(obstacles, *args)
    monkeypatch.setattr(oracle, 'clearance_field', spy)
    monkeypatch.setattr(oracle, 'BATCH_CELLS', 2 * 250 * 250)
    assert [repr(r) for r in oracle.solve(worlds)] == [repr(r) for r in whole]   # nan == nan
    assert max(seen) == 2 and seen.count(1) == 3


def test_a_refinement_over_the_cell_limit_leaves_the_world_marginal(monkeypatch):
    world = wall_with_gap(2 * R_R + 0.003)
    assert oracle.solve([world])[0].grid == 0.005
    monkeypatch.setattr(oracle, 'MAX_CELLS', 250 * 250)           # h = 0.02 fits, h / 4 not
    res, = oracle.solve([world])
    assert res.status == 'marginal' and res.grid == 0.02


def _barrier_with_a_gap(gap):
    """A wall across the arena at x = 2.5 (two flat ellipses past its sides), open by ``gap`` m."""
    half = 2.0
    return make_world([[2.5, 2.5 + gap / 2 + half, half, 0.05, np.pi / 2],
                       [2.5, 2.5 - gap / 2 - half, half, 0.05, np.pi / 2]])


@pytest.mark.parametrize('room', [0.0, 0.013, 0.02, 0.037])
def test_the_widest_way_s_clearance_is_bracketed_round_half_the_gap_less_r_r(room):
    # the tips of the two ellipses are the gap's narrowest place: a disc through its middle
    # keeps gap / 2 - R_R from both
    world = _barrier_with_a_gap(2 * (R_R + room))
    h, step = 0.005, 0.0025
    kept, lost = oracle.widest_clearance(world, h=h, step=step)
    assert kept <= room < lost
    # the grids' own slack (h sqrt5 / 2 above, h / sqrt2 below), one lattice step, and
    # below also the best cell centre's offset from the gap's middle (h / 2 at most)
    assert kept >= room - h * (math.sqrt(5) + 1) / 2 - step - 1e-9 or kept == -math.inf < room \
        < h * (math.sqrt(5) + 1) / 2
    assert lost <= room + h / math.sqrt(2) + step + 1e-9


def test_an_open_world_keeps_the_top_and_a_closed_one_not_even_r_r():
    assert oracle.widest_clearance(make_world([]), top=0.04) == (0.04, math.inf)
    assert oracle.widest_clearance(_barrier_with_a_gap(0.0)) == (-math.inf, 0.0)


def test_the_widest_way_refuses_moving_obstacles_and_bad_settings():
    moving = _barrier_with_a_gap(0.2)
    moving = World(**{**moving.__dict__, 'velocities': np.array([[0.1, 0.0], [0.0, 0.0]])})
    with pytest.raises(ValueError, match='moving'):
        oracle.widest_clearance(moving)
    for bad in ({'h': 0.0}, {'top': -0.01}, {'step': math.nan}):
        with pytest.raises(ValueError):
            oracle.widest_clearance(make_world([]), **bad)


@pytest.mark.parametrize('top, step', [(0.06, 0.04), (0.06, 0.025), (0.05, 0.0125)])
def test_the_lattice_ends_at_top_whatever_the_step(top, step):
    # an empty room: every clearance up to top passes, none is proven closed
    assert oracle.widest_clearance(make_world([]), top=top, step=step) == (top, math.inf)
