"""Rule R2 (merging conflicting neighbours) and the arena walls."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ellipse_nav.core import conflicts, ellipse, navigator as nav
from ellipse_nav.core.control import NavGains

G = NavGains()


def _brute_gap(e1, e2, n=4000):
    """Gap between two ellipses by dense sampling; <= 0 if they overlap or one holds the other."""
    if ellipse.implicit(e1, e2[:2]) < 1.0 or ellipse.implicit(e2, e1[:2]) < 1.0:
        return -1.0
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return ellipse.distance_only(e1, ellipse.points_on(e2, t)).min()


ELLIPSES = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.05, 0.5),
                     st.floats(0.2, 1.0), st.floats(-np.pi, np.pi)).map(
    lambda t: np.array([t[0], t[1], t[2], t[2] * t[3], t[4]]))


@given(e1=ELLIPSES, e2=ELLIPSES)
@settings(max_examples=60, deadline=None, derandomize=True)
def test_gap_estimate_never_underestimates_a_clear_gap(e1, e2):
    true_gap = _brute_gap(e1, e2)
    est = conflicts.gap_estimate(e1[None], e2[None, None])[0, 0]
    if true_gap > 1e-3:
        assert est >= true_gap - 1e-3


def test_gap_estimate_is_exact_for_circles():
    est = conflicts.gap_estimate(np.array([[0.0, 0.0, 0.2, 0.2, 0.0]]),
                                 np.array([[[1.0, 0.0, 0.3, 0.3, 1.0]]]))
    assert est[0, 0] == pytest.approx(0.5, abs=1e-6)


@given(e1=ELLIPSES, e2=ELLIPSES)
@settings(max_examples=80, deadline=None, derandomize=True)
def test_separation_bound_never_exceeds_the_true_gap(e1, e2):
    """R2 skips the gap estimate of pairs this bound rules out: it must be a lower bound."""
    bound = conflicts.separation_bound(e1, e2)
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    gap = ellipse.distance_only(e1, ellipse.points_on(e2, t)).min()   # <= 0 on overlap
    assert bound <= gap + 1e-9
    # and, centres apart, it is no weaker than the bounding circles it replaces
    # (centres closer than 1e-9 m may round to a shared one: -inf, still a bound)
    if np.hypot(*(e2[:2] - e1[:2])) > 1e-9:
        assert bound >= np.hypot(*(e2[:2] - e1[:2])) - e1[2] - e2[2] - 1e-12


def test_gap_below_answers_as_the_gap_estimate_does():
    """R2's shortcut (the second point only where the first does not decide) changes nothing."""
    rng = np.random.default_rng(7)
    n = 3000
    a = rng.uniform(0.02, 0.6, (2, n))
    base = np.stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), a[0],
                     a[0] * rng.uniform(0.05, 1.0, n), rng.uniform(-np.pi, np.pi, n)], -1)
    others = np.stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), a[1],
                       a[1] * rng.uniform(0.05, 1.0, n), rng.uniform(-np.pi, np.pi, n)], -1)
    others[:5] = base[:5]                                  # shared centres
    others[5:10, 3] = others[5:10, 2]                      # circles (a = b)
    for max_gap in (0.0, 0.05, 0.23, 1.0):
        expected = conflicts.gap_estimate(base, others[:, None, :])[:, 0] < max_gap
        got = conflicts.gap_below(base, others, max_gap)
        assert 0 < expected.sum() < n or max_gap == 0.0
        np.testing.assert_array_equal(got, expected)


def test_merges_are_those_of_every_candidate_pair_estimated(monkeypatch):
    """R2 with its shortcuts (shadow bound, first-point decision) merges exactly as without."""
    rng = np.random.default_rng(3)
    w, n = 60, 30
    a = rng.uniform(0.05, 0.35, (w, n))
    obstacles = np.stack([rng.uniform(0, 3, (w, n)), rng.uniform(0, 3, (w, n)), a,
                          a * rng.uniform(0.2, 1.0, (w, n)),
                          rng.uniform(-np.pi, np.pi, (w, n))], -1)
    valid = rng.random((w, n)) < 0.9
    active = np.where(rng.random(w) < 0.9, rng.integers(0, n, w), -1)
    robot, target = rng.uniform(-0.5, 0.0, (w, 2)), rng.uniform(3.0, 3.5, (w, 2))
    args = (obstacles, valid, active, robot, target, G.influence_growth,
            2.0 * G.influence_growth)
    fast = conflicts.merge_neighbours(*args)
    monkeypatch.setattr(conflicts, 'separation_bound',
                        lambda e1, e2: np.full(np.shape(e1)[:-1], -np.inf))
    monkeypatch.setattr(conflicts, 'gap_below', lambda base, others, max_gap:
                        conflicts.gap_estimate(base, others[:, None, :])[:, 0] < max_gap)
    every = conflicts.merge_neighbours(*args)
    assert 10 < every[1].sum() < w                       # some merged, some not
    np.testing.assert_array_equal(fast[0], every[0])
    np.testing.assert_array_equal(fast[1], every[1])


def test_separation_bound_is_exact_for_circles_and_side_by_side_ellipses():
    circles = conflicts.separation_bound(np.array([0.0, 0.0, 0.2, 0.2, 0.0]),
                                         np.array([1.0, 0.0, 0.3, 0.3, 1.0]))
    assert circles == pytest.approx(0.5, abs=1e-12)
    # two long ellipses side by side (major axes parallel, 0.5 m apart): gap 0.5 - 0.2
    sides = conflicts.separation_bound(np.array([0.0, 0.0, 1.0, 0.1, 0.0]),
                                       np.array([0.0, 0.5, 1.0, 0.1, np.pi]))
    assert sides == pytest.approx(0.3, abs=1e-12)
    # the same centres (no line of centres): nothing is ruled out
    same = conflicts.separation_bound(np.array([0.0, 0.0, 1.0, 0.1, 0.0]),
                                      np.array([0.0, 0.0, 0.5, 0.2, 1.0]))
    assert same < 0.0


@given(st.lists(ELLIPSES, min_size=1, max_size=4))
@settings(max_examples=40, deadline=None, derandomize=True)
def test_enclosing_ellipse_contains_every_member(members):
    members = np.array(members)
    hull = conflicts.enclosing_ellipse(members[None], np.ones((1, len(members)), bool))[0]
    assert hull[2] >= hull[3] > 0
    dense = ellipse.points_on(members[:, None, :], np.linspace(0, 2 * np.pi, 720)[None, :])
    assert ellipse.implicit(hull, dense.reshape(-1, 2)).max() <= 1.0 + 1e-9


@given(st.lists(ELLIPSES, min_size=2, max_size=4))
@settings(max_examples=40, deadline=None, derandomize=True)
def test_enclosing_ellipse_axes_are_those_of_the_member_samples(members):
    """The closed-form moments give the principal axes of the sampled boundary points."""
    members = np.array(members)
    t = np.linspace(0, 2 * np.pi, conflicts.N_SAMPLES, endpoint=False)
    pts = ellipse.points_on(members[:, None, :], t[None, :]).reshape(-1, 2)
    d = pts - pts.mean(axis=0)
    cov = d.T @ d
    if abs(cov[0, 0] - cov[1, 1]) + abs(cov[0, 1]) < 1e-9 * np.trace(cov):
        return                                   # isotropic samples: no principal axis
    hull = conflicts.enclosing_ellipse(members[None], np.ones((1, len(members)), bool))[0]
    np.testing.assert_allclose(hull[:2], pts.mean(axis=0), atol=1e-12)
    major = np.linalg.eigh(cov)[1][:, 1]
    axis = np.array([np.cos(hull[4]), np.sin(hull[4])])
    # the hull's axes lie along the moments' (its major axis is whichever the scale makes longer)
    alignment = abs(major @ axis)
    assert alignment == pytest.approx(1.0, abs=1e-6) or alignment == pytest.approx(0.0, abs=1e-6)


def test_neighbours_with_an_impassable_gap_are_avoided_together():
    obstacles = np.array([[[1.5, 0.0, 0.3, 0.1, 0.0], [1.5, 0.3, 0.3, 0.1, 0.0],
                           [1.5, 2.0, 0.2, 0.2, 0.0]]])
    avoided, merged = conflicts.merge_neighbours(
        obstacles, np.ones((1, 3), bool), np.array([0]), np.array([[0.0, 0.0]]),
        np.array([[3.0, 0.0]]), G.influence_growth, 2 * G.influence_growth)
    assert merged[0]
    t = np.linspace(0, 2 * np.pi, 360)
    for i in (0, 1):
        assert ellipse.implicit(avoided[0], ellipse.points_on(obstacles[0, i], t)).max() <= 1.0
    assert ellipse.implicit(avoided[0], obstacles[0, 2, :2]) > 1.0      # far one left out


def test_no_merge_that_would_swallow_the_target():
    obstacles = np.array([[[1.5, 0.0, 0.3, 0.1, 0.0], [2.3, 0.0, 0.3, 0.1, 0.0]]])
    _, merged = conflicts.merge_neighbours(
        obstacles, np.ones((1, 2), bool), np.array([0]), np.array([[0.0, 0.0]]),
        np.array([[1.9, 0.0]]), G.influence_growth, 2 * G.influence_growth)
    assert not merged[0]


def test_robot_goes_round_a_pair_instead_of_into_their_gap():
    # the gap (0.16 m between the ellipses, for a 0.13 m robot) is a trap without R2
    from ellipse_nav.core import kinematics
    pair = np.array([[[1.5, -0.16, 0.3, 0.08, 0.0], [1.5, 0.16, 0.3, 0.08, 0.0]]])
    for merge in (True, False):
        gains = NavGains(merge_conflicts=merge)
        pose, mem = np.array([[0.0, 0.0, 0.0]]), nav.NavMemory.empty(1)
        clearance, beside = np.inf, []      # |y| while beside the pair (1.2 < x < 1.8)
        for _ in range(2000):
            out = nav.navigation_step(pose, np.array([[3.0, 0.0]]), pair, np.ones((1, 2), bool),
                                      gains, mem)
            if out.mode[0] == nav.MODE_REACHED:
                break
            pose = kinematics.integrate(pose, out.v, out.w, 0.02)
            if 1.2 < pose[0, 0] < 1.8:
                beside.append(abs(pose[0, 1]))
            clearance = min(clearance, ellipse.distance_only(pair[0], pose[:, :2]).min()
                            - G.robot_radius)
        if merge:                                   # round the outside of the pair
            assert out.mode[0] == nav.MODE_REACHED and clearance > 0.0
            assert min(beside) > 0.16 + 0.08
        else:                                       # the paper's method heads into the gap
            assert out.mode[0] != nav.MODE_REACHED and min(beside) < 0.08


def test_arena_walls_stay_outside_the_arena_and_touch_mid_side():
    arena = np.array([0.0, 5.0, 0.0, 3.0])
    walls = nav.arena_walls(arena)
    xs, ys = np.linspace(0, 5, 201), np.linspace(0, 3, 121)
    border = np.concatenate([np.stack([xs, np.zeros_like(xs)], -1), np.stack([xs, np.full_like(xs, 3)], -1),
                             np.stack([np.zeros_like(ys), ys], -1), np.stack([np.full_like(ys, 5), ys], -1)])
    for wall in walls:
        assert ellipse.implicit(wall, border).min() >= 1.0 - 1e-9
    mids = np.array([[2.5, 0.0], [2.5, 3.0], [0.0, 1.5], [5.0, 1.5]])
    for wall, mid in zip(walls, mids):
        assert abs(ellipse.distance_only(wall, mid)) < 1e-9


def test_far_obstacles_do_not_change_the_merge():
    """The bounding-circle prefilter: adding obstacles far from a pair changes nothing,
    and a near neighbour hidden among many far ones is still found."""
    rng = np.random.default_rng(4)
    pair = np.array([[1.0, 0.0, 0.3, 0.1, 0.0], [1.5, 0.25, 0.2, 0.1, 0.5]])
    far = np.column_stack([rng.uniform(3, 6, 40), rng.uniform(3, 6, 40), np.full(40, 0.2),
                           np.full(40, 0.1), rng.uniform(-3, 3, 40)])
    robot, target = np.array([[0.0, 0.0]]), np.array([[3.0, 0.0]])
    alone, m1 = conflicts.merge_neighbours(pair[None], np.ones((1, 2), bool), np.array([0]),
                                           robot, target, G.influence_growth,
                                           2 * G.influence_growth)
    crowd = np.concatenate([far[:20], pair[1:], far[20:], pair[:1]])[None]
    mixed, m2 = conflicts.merge_neighbours(crowd, np.ones((1, 42), bool), np.array([41]),
                                           robot, target, G.influence_growth,
                                           2 * G.influence_growth)
    assert m1[0] and m2[0]
    np.testing.assert_allclose(mixed, alone, atol=1e-12)


def test_enclosing_ellipse_ignores_masked_padding_exactly():
    """A group's ellipse must not depend on how long the batch pads its rows."""
    rng = np.random.default_rng(31)
    def ellipses(n, spread):
        a = rng.uniform(0.05, 0.4, (4, n))
        return np.stack([rng.uniform(-spread, spread, (4, n)), rng.uniform(-spread, spread, (4, n)),
                         a, a * rng.uniform(0.2, 1.0, (4, n)), rng.uniform(-np.pi, np.pi, (4, n))],
                        axis=-1)
    members = ellipses(7, 1.0)
    mask = np.ones((4, 7), dtype=bool)
    padded = np.concatenate([members, ellipses(19, 5.0)], axis=1)
    pad_mask = np.concatenate([mask, np.zeros((4, 19), dtype=bool)], axis=1)
    assert np.array_equal(conflicts.enclosing_ellipse(members, mask),
                          conflicts.enclosing_ellipse(padded, pad_mask))


@given(st.lists(ELLIPSES, min_size=1, max_size=4))
@settings(max_examples=40, deadline=None, derandomize=True)
def test_enclosing_ellipse_is_scaled_to_its_outermost_sample(members):
    """Some member sample lies on the hull shrunk by the 4 % chord allowance, none outside it."""
    members = np.array(members)
    hull = conflicts.enclosing_ellipse(members[None], np.ones((1, len(members)), bool))[0]
    t = np.linspace(0, 2 * np.pi, conflicts.N_SAMPLES, endpoint=False)
    samples = ellipse.points_on(members[:, None, :], t[None, :]).reshape(-1, 2)
    assert ellipse.implicit(hull, samples).max() == pytest.approx(1.0 / 1.04 ** 2, rel=1e-9)
