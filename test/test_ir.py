"""Khepera III IR model: layout, calibration curve, ray casting onto ellipses."""
import numpy as np
import pytest

from ellipse_nav.core import ir

FRONT = (ir.SENSOR_NAMES.index('front_left'), ir.SENSOR_NAMES.index('front_right'))
BACK = tuple(ir.SENSOR_NAMES.index(n) for n in ('back_left', 'back_right', 'back'))


def test_layout_matches_khepera3_md():
    assert ir.SENSOR_NAMES == ('back_left', 'left_90', 'left_45', 'front_left', 'front_right',
                               'right_45', 'right_90', 'back_right', 'back')
    np.testing.assert_allclose(np.rad2deg(ir.SENSOR_HEADINGS),
                               [128, 77, 43, 13, -13, -43, -77, -128, 180])
    assert ir.MOUNT_RADIUS == pytest.approx(0.065)
    xy, heading = ir.sensor_poses(np.array([1.0, 2.0, np.pi / 2]))
    np.testing.assert_allclose(np.hypot(xy[:, 0] - 1.0, xy[:, 1] - 2.0), 0.065)
    # heading 180 deg in the robot frame faces -y when the robot faces +y; wrapped to [-pi, pi)
    assert heading[8] == pytest.approx(-np.pi / 2)
    assert np.all((heading >= -np.pi) & (heading < np.pi))


def _wall_ahead(gap):
    """A long thin wall perpendicular to the x axis, `gap` metres in front of the body."""
    b = 0.02
    return np.array([[[ir.MOUNT_RADIUS + gap + b, 0.0, 0.5, b, np.pi / 2]]])


@pytest.mark.parametrize('theta', [0.0, np.pi - 1e-9, -np.pi])
def test_obstacle_5cm_ahead_reads_about_5cm_on_front_sensors_and_inf_behind(theta):
    pose = np.array([[0.0, 0.0, theta]])
    obstacle = _wall_ahead(0.05)
    if abs(theta) > 1:  # robot turned around: mirror the wall to stay ahead of it
        obstacle = obstacle * np.array([-1, 1, 1, 1, 1])
    s = ir.scan(pose, obstacle)
    assert s.ranges.shape == (1, 9)
    for i in FRONT:
        # the sensor sits 0.065 cos(13 deg) ahead of the axle: 1.5 mm farther than 5 cm
        assert s.ranges[0, i] == pytest.approx(0.05, abs=0.004)
        assert np.all(np.isfinite(s.hit_points[0, i]))
        # on the wall face
        assert abs(abs(s.hit_points[0, i, 0]) - (ir.MOUNT_RADIUS + 0.05)) < 1e-4
    for i in BACK:
        assert s.ranges[0, i] == np.inf
        assert np.all(np.isnan(s.hit_points[0, i]))


def test_noise_is_zero_mean_and_needs_an_rng():
    pose = np.zeros((400, 3))
    obstacle = np.broadcast_to(_wall_ahead(0.05), (400, 1, 5))
    s = ir.scan(pose, obstacle, noise=0.05, rng=np.random.default_rng(3))
    r = s.ranges[:, FRONT[0]]
    assert np.all(np.isfinite(r))
    assert r.std() > 1e-4                      # it is noisy
    assert abs(np.median(r) - s.true_ranges[0, FRONT[0]]) < 0.002
    with pytest.raises(ValueError, match='rng'):
        ir.scan(pose[:1], obstacle[:1], noise=0.1)
    with pytest.raises(ValueError):
        ir.scan(pose[:1], obstacle[:1], noise=-0.1, rng=np.random.default_rng(0))
    # given draws instead of an rng: these, scaled by the noise
    normal = np.zeros((1, ir.N_SENSORS))
    normal[0, FRONT[0]] = 1.0
    given = ir.scan(pose[:1], obstacle[:1], noise=0.05, normal=normal)
    clean = ir.range_to_reading(s.true_ranges[0, FRONT[0]])
    assert given.readings[0, FRONT[0]] == pytest.approx(1.05 * clean)
    assert given.readings[0, FRONT[1]] == pytest.approx(clean)      # a zero draw: no noise
    with pytest.raises(ValueError, match='shape'):
        ir.scan(pose[:1], obstacle[:1], noise=0.05, normal=np.zeros((1, 3)))


def test_scan_is_vectorised_over_robots_and_respects_valid():
    rng = np.random.default_rng(1)
    poses = np.column_stack([rng.uniform(-0.2, 0.2, 5), rng.uniform(-0.2, 0.2, 5),
                             rng.uniform(-np.pi, np.pi, 5)])
    obs = np.array([[0.25, 0.0, 0.1, 0.05, 0.3], [-0.2, 0.15, 0.12, 0.12, 0.0],
                    [0.0, -0.3, 0.3, 0.02, 0.1]])
    batch = ir.scan(poses, np.broadcast_to(obs, (5, 3, 5)))
    for k in range(5):
        one = ir.scan(poses[k:k + 1], obs[None])
        np.testing.assert_array_equal(one.ranges[0], batch.ranges[k])
    valid = np.array([[True, False, False]] * 5)
    masked = ir.scan(poses, np.broadcast_to(obs, (5, 3, 5)), valid)
    only0 = ir.scan(poses, np.broadcast_to(obs[:1], (5, 1, 5)))
    np.testing.assert_array_equal(masked.ranges, only0.ranges)


def test_sensor_inside_an_obstacle_reads_saturated():
    s = ir.scan(np.array([[0.0, 0.0, 0.0]]), np.array([[[0.1, 0.0, 0.2, 0.2, 0.0]]]))
    assert s.ranges[0, FRONT[0]] == pytest.approx(ir.DEFAULT_CALIBRATION.min_range)


def test_cone_sees_an_obstacle_off_the_axis():
    # a small post 8 deg off the front-left axis at 6 cm: the 20 deg cone sees it,
    # the axis alone does not
    xy, heading = ir.sensor_poses(np.zeros(3))
    ang = heading[FRONT[0]] + np.deg2rad(8)
    centre = xy[FRONT[0]] + 0.07 * np.array([np.cos(ang), np.sin(ang)])
    post = np.array([[[*centre, 0.008, 0.008, 0.0]]])
    assert np.isfinite(ir.scan(np.zeros((1, 3)), post, n_rays=9).ranges[0, FRONT[0]])
    assert ir.scan(np.zeros((1, 3)), post, n_rays=1).ranges[0, FRONT[0]] == np.inf


# --- calibration ---------------------------------------------------------------------------

TABLE_D = np.array([0.0225, 0.0405, 0.0585, 0.0855, 0.1035, 0.153, 0.25])
TABLE_R = np.array([1945, 653, 284, 101, 60, 23, 11])


def test_default_table_is_khepera3_md():
    np.testing.assert_allclose(ir.range_to_reading(TABLE_D), TABLE_R)
    np.testing.assert_allclose(ir.reading_to_range(TABLE_R), TABLE_D)
    # khepera3.md: between 2 and 6 cm the reading is close to 1 / d^2
    d = np.linspace(0.025, 0.058, 20)
    assert np.all(np.abs(ir.range_to_reading(d) * d ** 2 - 1.0) < 0.3)


def test_conversions_are_monotonic():
    r = np.geomspace(1, 5000, 3000)
    d = ir.reading_to_range(r)
    finite = np.isfinite(d)
    assert np.all(np.diff(d[finite]) <= 0)
    dd = np.linspace(0.0, 0.4, 3000)
    rr = ir.range_to_reading(dd)
    assert np.all(np.diff(rr) <= 0)


def test_never_extrapolates():
    cal = ir.DEFAULT_CALIBRATION
    # weaker than the far end of the table: nothing seen
    assert np.all(ir.reading_to_range([10.9, 5.0, 0.0, -3.0, np.nan]) == np.inf)
    # stronger than the saturated entry: the table's nearest distance, not closer
    assert np.all(ir.reading_to_range([3950.0, 4095.0, 1e6]) == cal.min_range)
    assert np.all(ir.range_to_reading([0.0, 0.005]) == 3950.0)
    assert np.all(ir.range_to_reading([0.2501, 1.0, np.inf, np.nan]) == 0.0)


def test_round_trip_over_the_table_range():
    d = np.geomspace(0.01, 0.25, 200)
    np.testing.assert_allclose(ir.reading_to_range(ir.range_to_reading(d)), d, rtol=1e-9)
    r = np.geomspace(11, 3950, 200)
    np.testing.assert_allclose(ir.range_to_reading(ir.reading_to_range(r)), r, rtol=1e-9)


@pytest.mark.parametrize('d,r', [
    ((0.01, 0.02), (100.0, 200.0)),          # readings must fall
    ((0.02, 0.01), (200.0, 100.0)),          # distances must rise
    ((0.01,), (100.0,)),                     # too short
    ((0.0, 0.01), (200.0, 100.0)),           # log of 0
    ((0.01, np.nan), (200.0, 100.0)),
])
def test_bad_tables_are_refused(d, r):
    with pytest.raises(ir.CalibrationError):
        ir.Calibration(d, r)


@pytest.mark.parametrize('node', ['khepera_bridge', 'fake_khepera'])
def test_one_table_for_the_driver_the_fake_robot_and_the_simulator(node):
    """khepera3.md: 3950 to 3983 under 1 cm; the shipped robot configs use the simulator's table."""
    import yaml
    from ellipse_nav.resources import config_path
    with open(config_path(f'{node}.yaml'), encoding='utf-8') as stream:
        params = yaml.safe_load(stream)[node]['ros__parameters']
    assert tuple(params['ir_table_distances']) == ir.DEFAULT_CALIBRATION.distances
    assert tuple(params['ir_table_readings']) == ir.DEFAULT_CALIBRATION.readings
    assert 3950.0 <= ir.DEFAULT_CALIBRATION.readings[0] <= 3983.0


def test_calibration_methods_are_the_conversions():
    cal = ir.Calibration((0.01, 0.05, 0.2), (3000.0, 300.0, 20.0))
    r = np.array([4000.0, 3000.0, 900.0, 300.0, 25.0, 19.0, np.nan])
    np.testing.assert_array_equal(cal.distance(r), ir.reading_to_range(r, cal))
    d = np.array([0.0, 0.01, 0.03, 0.2, 0.21, np.inf])
    np.testing.assert_array_equal(cal.reading(d), ir.range_to_reading(d, cal))
    # log-log linear: at the geometric-mean distance the reading is the geometric mean
    assert cal.reading(np.sqrt(0.01 * 0.05)) == pytest.approx(np.sqrt(3000.0 * 300.0))


def test_calibration_accepts_lists_as_ros_parameters_give_them():
    cal = ir.Calibration([0.01, 0.1], [1000.0, 10.0])
    assert cal.distances == (0.01, 0.1) and cal.max_range == 0.1


def test_custom_table_is_used():
    cal = ir.Calibration((0.01, 0.1), (1000.0, 10.0))
    # the log-linear midpoint
    assert ir.reading_to_range(100.0, cal) == pytest.approx(np.sqrt(0.01 * 0.1))
    assert ir.reading_to_range(9.0, cal) == np.inf


def test_range_points_along_the_sensor_axes():
    xy, heading = ir.sensor_poses(np.array([[0.0, 0.0, 0.0]]))
    ranges = np.full((1, 9), np.inf)
    ranges[0, 3] = 0.05
    pts = ir.range_points(xy, heading, ranges)
    unit = np.array([np.cos(np.deg2rad(13)), np.sin(np.deg2rad(13))])
    np.testing.assert_allclose(pts[0, 3], (0.065 + 0.05) * unit)
    assert np.all(np.isnan(np.delete(pts[0], 3, axis=0)))


def test_scan_sees_each_robots_own_arena_sides():
    # two robots facing +x, 5 cm (body to side) from the right side of their own box
    boxes = np.array([[0.0, 1.0, 0.0, 1.0], [0.0, 3.0, 0.0, 3.0]])
    pose = np.array([[1.0 - ir.MOUNT_RADIUS - 0.05, 0.5, 0.0],
                     [3.0 - ir.MOUNT_RADIUS - 0.05, 0.5, 0.0]])
    none = np.zeros((2, 0, 5))
    seen = ir.scan(pose, none, box=boxes)
    for i in FRONT:
        assert seen.ranges[:, i] == pytest.approx([0.05, 0.05], abs=0.004)
    for i in BACK:
        assert np.all(seen.ranges[:, i] == np.inf)        # the left sides are beyond range
    assert np.all(ir.scan(pose, none).ranges == np.inf)  # no box: no sides


def test_scan_takes_one_box_for_every_robot():
    pose = np.array([[1.0 - ir.MOUNT_RADIUS - 0.05, 0.5, 0.0], [0.5, 0.5, 0.0]])
    s = ir.scan(pose, np.zeros((2, 0, 5)), box=[0.0, 1.0, 0.0, 1.0])
    assert s.ranges[0, FRONT[0]] == pytest.approx(0.05, abs=0.004)
    assert np.all(s.ranges[1] == np.inf)                  # 0.435 m from every side
