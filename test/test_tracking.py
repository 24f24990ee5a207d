"""Obstacle tracker: IR points over time -> one track per obstacle, stable ids, fits near truth."""
import numpy as np
import pytest

from ellipse_nav.core import ir
from ellipse_nav.core.tracking import ObstacleTracker, TrackerError, cluster_points

CIRCLE = np.array([1.0, 0.25, 0.10, 0.10, 0.0])
WALL = np.array([2.0, 0.20, 0.50, 0.03, 0.0])


def _drive_past(tracker, obstacles, n=150, step=0.02, dt=0.1, seed=0, noise=0.05, free=False,
                start=0.2, t0=0.0):
    """A robot drives along y = 0 at 0.2 m/s past the obstacles; returns the id history.

    With ``free`` every scan's rays go to the tracker as free space too.
    """
    rng = np.random.default_rng(seed)
    history = []
    for k in range(n):
        pose = np.array([[start + k * step, 0.0, 0.0]])
        sc = ir.scan(pose, obstacles[None], noise=noise, rng=rng)
        pts = ir.range_points(sc.sensor_xy, sc.sensor_heading, sc.ranges)[0]
        ok = np.isfinite(pts[:, 0])
        rays = (sc.sensor_xy[0], sc.sensor_heading[0], sc.ranges[0]) if free else None
        t = t0 + k * dt
        ids, ell = tracker.update(t, pts[ok], sc.sensor_xy[0][ok], rays)
        history.append((t, ids.copy(), ell.copy()))
    return history


def _nearest(ell, truth):
    return int(np.argmin(np.hypot(ell[:, 0] - truth[0], ell[:, 1] - truth[1])))


@pytest.fixture(scope='module')
def circle_and_wall():
    tracker = ObstacleTracker(timeout=30.0)
    return tracker, _drive_past(tracker, np.array([CIRCLE, WALL]))


def test_one_track_per_obstacle(circle_and_wall):
    _, history = circle_and_wall
    _, ids, ell = history[-1]
    assert len(ids) == 2 and ell.shape == (2, 5)
    assert len(set(ids.tolist())) == 2
    # no track ever appears in empty space: every reported ellipse is near a true obstacle
    for _, _, e in history:
        for row in e:
            d = min(np.hypot(*(row[:2] - CIRCLE[:2])), np.hypot(*(row[:2] - WALL[:2])))
            assert d < 0.6


def test_ids_are_stable(circle_and_wall):
    _, history = circle_and_wall
    for truth in (CIRCLE, WALL):
        seen = [ids[_nearest(ell, truth)] for _, ids, ell in history
                if len(ids) and np.hypot(*(ell[_nearest(ell, truth), :2] - truth[:2])) < 0.2]
        assert len(seen) > 10
        assert len(set(seen)) == 1, \
            f'id of the obstacle at {truth[:2]} changed: {sorted(set(seen))}'


def test_fits_are_close_to_truth(circle_and_wall):
    _, history = circle_and_wall
    _, ids, ell = history[-1]
    c = ell[_nearest(ell, CIRCLE)]
    w = ell[_nearest(ell, WALL)]
    # circle seen on one side only, with 5 % reading noise and the cone's angular blur
    assert np.hypot(*(c[:2] - CIRCLE[:2])) < 0.05
    assert abs(c[2] - 0.1) < 0.05 and abs(c[3] - 0.1) < 0.05
    # wall: the fit sits on the seen face (B is unobservable from one side)
    assert np.hypot(*(w[:2] - WALL[:2])) < 0.06
    assert abs(w[2] - 0.5) < 0.08
    assert w[3] < 0.06
    assert abs(np.angle(np.exp(2j * (w[4] - WALL[4])))) / 2 < 0.1   # axis direction mod pi


def test_deterministic():
    a = _drive_past(ObstacleTracker(), np.array([CIRCLE]), n=40)
    b = _drive_past(ObstacleTracker(), np.array([CIRCLE]), n=40)
    for (_, ia, ea), (_, ib, eb) in zip(a, b):
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_array_equal(ea, eb)


def test_forgets_after_timeout_and_never_reuses_ids():
    tr = ObstacleTracker(timeout=1.0)
    arc = np.linspace(3.5, 5.5, 8)
    pts = CIRCLE[:2] + 0.1 * np.stack([np.cos(arc), np.sin(arc)], 1)
    robot = np.array([1.0, 0.0])
    ids, ell = tr.update(0.0, pts, robot)
    assert len(ids) == 1
    old = int(ids[0])
    ids, _ = tr.update(0.9, np.zeros((0, 2)))
    assert ids.tolist() == [old]                       # still remembered
    ids, _ = tr.update(1.2, np.zeros((0, 2)))
    assert ids.tolist() == []                          # forgotten
    ids, _ = tr.update(1.3, pts, robot)
    assert len(ids) == 1 and int(ids[0]) != old


def test_fewer_than_five_points_give_no_ellipse_yet():
    tr = ObstacleTracker()
    pts = np.array([[0.0, 0.0], [0.01, 0.0], [0.02, 0.001], [0.03, 0.003]])
    ids, ell = tr.update(0.0, pts, np.array([0.0, -0.2]))
    assert ids.size == 0 and ell.shape == (0, 5)
    assert len(tr.tracks) == 1


def test_far_apart_points_make_separate_tracks_and_nan_rows_are_ignored():
    tr = ObstacleTracker(gap=0.05)
    a = np.stack([np.linspace(0, 0.1, 6), np.zeros(6)], 1)
    b = a + [1.0, 0.0]
    pts = np.vstack([a, b, [[np.nan, np.nan]]])
    tr.update(0.0, pts, np.array([0.05, -0.3]))
    assert len(tr.tracks) == 2


def test_bridging_points_merge_tracks_keeping_the_older_id():
    tr = ObstacleTracker(gap=0.05)
    tr.update(0.0, [[0.0, 0.0], [0.03, 0.0]])
    tr.update(0.1, [[0.12, 0.0], [0.15, 0.0]])
    assert sorted(tr.tracks) == [0, 1]
    tr.update(0.2, [[0.075, 0.0]])                     # within the gap of both
    assert sorted(tr.tracks) == [0]
    assert len(tr.tracks[0].points) == 5


def test_cluster_points():
    labels = cluster_points(np.array([[0, 0], [0.04, 0], [0.08, 0], [1, 1], [1.03, 1]]), 0.05)
    assert labels.tolist() == [0, 0, 0, 1, 1]
    assert cluster_points(np.zeros((0, 2)), 0.05).shape == (0,)


def test_bad_settings_and_inputs():
    with pytest.raises(TrackerError):
        ObstacleTracker(min_points=4)
    with pytest.raises(TrackerError):
        ObstacleTracker(gap=0.0)
    with pytest.raises(TrackerError):
        ObstacleTracker(memory=3)
    tr = ObstacleTracker()
    tr.update(1.0, np.zeros((0, 2)))
    with pytest.raises(TrackerError, match='backwards'):
        tr.update(0.5, np.zeros((0, 2)))
    with pytest.raises(TrackerError, match='sensors'):
        tr.update(2.0, np.zeros((3, 2)), np.zeros((2, 2)))


def test_touching_fitted_obstacles_are_not_merged():
    tr = ObstacleTracker(gap=0.05)
    jitter = 0.002 * np.random.default_rng(4).standard_normal((20, 2))
    wall = np.stack([np.linspace(0.0, 0.3, 10), np.zeros(10)], 1)          # along y = 0
    post = np.stack([np.full(10, 0.36), np.linspace(0.05, 0.35, 10)], 1)   # along x = 0.36
    ids, _ = tr.update(0.0, np.vstack([wall, post]) + jitter, np.array([0.2, 0.2]))
    assert len(ids) == 2
    ids, ell = tr.update(0.1, [[0.33, 0.02]], np.array([0.2, 0.2]))       # near both
    assert len(ids) == 2 and len(tr.tracks) == 2


def test_unexplained_keeps_the_points_no_known_ellipse_is_near():
    from ellipse_nav.core.tracking import KNOWN_DISTANCE, unexplained
    known = np.array([[0.0, 0.0, 0.2, 0.1, 0.0], [2.0, 0.0, 0.1, 0.1, 0.0]])
    points = np.array([[0.2 + 0.5 * KNOWN_DISTANCE, 0.0],     # near the first, outside
                       [0.0, 0.0],                            # inside the first
                       [0.0, 0.1 + 2.0 * KNOWN_DISTANCE],     # beyond the first's reach
                       [2.0, 0.1 + 0.9 * KNOWN_DISTANCE],     # near the second
                       [1.0, 0.0]])                           # between them, far from both
    assert unexplained(points, known).tolist() == [False, False, True, False, True]
    assert unexplained(points, known[:0]).tolist() == [True] * 5
    assert unexplained(points[:0], known).shape == (0,)
    assert unexplained(points, known, known_distance=0.0).tolist() == [True, False, True,
                                                                        True, True]


def test_unexplained_ignores_non_finite_inputs():
    from ellipse_nav.core.tracking import unexplained
    known = np.array([[0.0, 0.0, 0.2, 0.1, 0.0], [np.nan, 0.0, 0.1, 0.1, 0.0]])
    points = np.array([[1.0, 0.0], [0.2, 0.0], [np.nan, 0.0], [np.inf, 1.0]])
    # the NaN ellipse explains nothing; non-finite points are no obstacle evidence
    assert unexplained(points, known).tolist() == [True, False, False, False]
    assert unexplained(points, known[1:]).tolist() == [True, True, False, False]


# -- free space: the rays a sensor sees through erase the points there -----------------------

def test_free_rays_keep_a_static_obstacle_and_its_fit():
    """Carving must not erode a real obstacle seen through 5 % reading noise."""
    tracker = ObstacleTracker()
    history = _drive_past(tracker, np.array([CIRCLE, WALL]), free=True)
    _, ids, ell = history[-1]
    assert len(ids) == 2
    c, w = ell[_nearest(ell, CIRCLE)], ell[_nearest(ell, WALL)]
    assert np.hypot(*(c[:2] - CIRCLE[:2])) < 0.05 and abs(c[2] - 0.1) < 0.05
    assert np.hypot(*(w[:2] - WALL[:2])) < 0.06 and abs(w[2] - 0.5) < 0.08
    seen = {int(ids[_nearest(e, CIRCLE)]) for _, ids, e in history
            if len(ids) and np.hypot(*(e[_nearest(e, CIRCLE), :2] - CIRCLE[:2])) < 0.2}
    assert len(seen) == 1                               # never dropped and restarted


def _moved_away(free):
    """Track a circle, take it away, drive back past its old place; tracks at the end."""
    tracker = ObstacleTracker(timeout=30.0)
    _drive_past(tracker, np.array([CIRCLE]), n=60, start=0.6, free=free)
    assert len(tracker.tracks) == 1
    gone = np.array([[9.0, 9.0, 0.1, 0.1, 0.0]])       # nowhere near: the old place is empty
    _drive_past(tracker, gone, n=60, start=0.6, free=free, t0=6.0)
    return tracker.update(12.0, np.zeros((0, 2)))


def test_an_obstacle_that_moved_away_is_forgotten_when_seen_through():
    ids, _ = _moved_away(free=True)
    assert ids.size == 0
    ids, _ = _moved_away(free=False)                   # without free rays: until the timeout
    assert ids.size == 1


def _track_of_points():
    tr = ObstacleTracker(carve_range=0.2)
    pts = np.stack([np.full(8, 0.15), np.linspace(-0.03, 0.03, 8)], 1)   # a face at x = 0.15
    tr.update(0.0, pts, np.array([0.0, 0.0]))
    assert len(tr.tracks) == 1 and len(tr.tracks[0].points) == 8
    return tr


def test_free_ray_limits():
    origin, ahead = np.array([[0.0, 0.0]]), np.array([0.0])
    tr = _track_of_points()                            # seen at t = 0; carve_after is 1 s
    # a track seen within carve_after is in view: a ray through it erases nothing
    tr.update(0.9, np.zeros((0, 2)), free=(origin, ahead, [np.inf]))
    assert len(tr.tracks[0].points) == 8
    # a hit just past the face is no evidence against it (carve_slack: range noise)
    tr.update(1.1, np.zeros((0, 2)), free=(origin, ahead, [0.16]))
    assert len(tr.tracks[0].points) == 8
    # a ray pointing away from the face passes nothing
    tr.update(1.15, np.zeros((0, 2)), free=(origin + [0.3, 0.0], ahead, [np.inf]))
    assert len(tr.tracks[0].points) == 8
    # a stale ray (NaN) and a ray that stops short clear nothing
    tr.update(1.2, np.zeros((0, 2)), free=(origin, ahead, [np.nan]))
    tr.update(1.3, np.zeros((0, 2)), free=(origin, ahead, [0.1]))
    assert len(tr.tracks[0].points) == 8
    # nothing seen is free up to carve_range only: 0.2 m reaches the face, 0.12 m does not
    near = ObstacleTracker(carve_range=0.12)
    near.tracks, near._next_id = tr.tracks, tr._next_id
    near.update(1.4, np.zeros((0, 2)), free=(origin, ahead, [np.inf]))
    assert len(near.tracks[0].points) == 8
    tr.update(1.5, np.zeros((0, 2)), free=(origin, ahead, [np.inf]))
    assert len(tr.tracks[0].points) == 6               # the two points within 1 cm of the axis
    # rays through the rest leave fewer than min_points: the track goes
    fan = np.deg2rad([-10.0, 10.0])
    tr.update(1.6, np.zeros((0, 2)), free=(np.zeros((2, 2)), fan, [0.3, 0.3]))
    assert tr.tracks == {}


def test_free_rays_reach_as_far_as_the_simulated_sensors_see():
    assert ObstacleTracker().carve_range == ir.DEFAULT_CALIBRATION.max_range


def test_carving_off_and_bad_free_rays():
    tr = ObstacleTracker(carve_range=0.0)
    pts = np.stack([np.full(8, 0.15), np.linspace(-0.03, 0.03, 8)], 1)
    tr.update(0.0, pts, np.array([0.0, 0.0]))
    tr.update(2.0, np.zeros((0, 2)), free=([[0.0, 0.0]], [0.0], [np.inf]))
    assert len(tr.tracks[0].points) == 8
    with pytest.raises(TrackerError, match='carve'):
        ObstacleTracker(carve_width=0.0)
    with pytest.raises(TrackerError, match='carve'):
        ObstacleTracker(carve_range=np.inf)
    with pytest.raises(TrackerError, match='carve'):
        ObstacleTracker(carve_after=-1.0)
    tr = ObstacleTracker()
    with pytest.raises(TrackerError, match='free'):
        tr.update(0.0, np.zeros((0, 2)), free=([[0.0, 0.0]], [0.0, 1.0], [0.1]))
    with pytest.raises(TrackerError, match='free'):
        tr.update(0.0, np.zeros((0, 2)), free=np.zeros(3))
    with pytest.raises(TrackerError, match='free'):            # refused with carving off too
        ObstacleTracker(carve_range=0.0).update(0.0, np.zeros((0, 2)), free=np.zeros(3))


def test_a_partly_erased_track_is_refitted_on_what_is_left_at_once():
    # a 0.4 m face at x = 0.15, then rays through its upper half: the refit, at once though
    # the track was fitted less than refit_period ago, covers the lower half only
    tr = ObstacleTracker(carve_range=0.3, refit_period=5.0)
    ys = np.linspace(-0.2, 0.2, 21)
    face = np.stack([np.full(21, 0.15) + 0.002 * np.sin(7 * ys), ys], 1)
    ids, ell = tr.update(0.0, face, np.array([0.0, 0.0]))
    assert len(ids) == 1 and ell[0, 2] > 0.15
    upper = np.arctan2(ys[ys > 0.01], 0.15)                 # one ray through each upper point
    ids, ell = tr.update(1.2, np.zeros((0, 2)),
                         free=(np.zeros((len(upper), 2)), upper, np.full(len(upper), np.inf)))
    assert len(ids) == 1
    kept = tr.tracks[int(ids[0])].xy()
    assert np.all(kept[:, 1] <= 0.011)
    assert ell[0, 1] + ell[0, 2] * abs(np.sin(ell[0, 4])) < 0.05   # its top below y = 0.05


def test_a_refused_update_leaves_the_tracker_as_it_was():
    tr = ObstacleTracker()
    tr.update(1.0, np.zeros((0, 2)))
    with pytest.raises(TrackerError, match='sensors'):
        tr.update(5.0, np.zeros((3, 2)), np.zeros((2, 2)))
    tr.update(2.0, np.zeros((0, 2)))                       # 2.0 < 5.0: accepted all the same
