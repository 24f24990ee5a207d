"""Planar helpers of ellipse_nav.core.geometry."""
import numpy as np
import pytest

from ellipse_nav.core import geometry
from ellipse_nav.core.geometry import dot2, from_frame, to_frame, wrap_angle


@pytest.mark.parametrize('shape', [(2,), (7, 2), (50, 44, 2), (3, 0, 2)])
def test_dot2_has_the_bits_of_the_summed_product(shape):
    rng = np.random.default_rng(3)
    a = rng.normal(size=shape) * 10.0 ** rng.uniform(-8, 8, size=shape)
    b = rng.normal(size=shape)
    assert np.array_equal(dot2(a, b), np.sum(a * b, axis=-1))
    assert np.array_equal(dot2(a, a), np.sum(a * a, axis=-1))


def test_dot2_broadcasts():
    a = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert np.array_equal(dot2(a, np.array([1.0, -1.0])), [-1.0, -1.0])


def test_frames_round_trip_across_the_angle_wrap():
    rng = np.random.default_rng(4)
    p, o = rng.normal(size=(100, 2)), rng.normal(size=(100, 2))
    angle = np.concatenate([rng.uniform(-np.pi, np.pi, 98), [np.pi, -np.pi]])
    np.testing.assert_allclose(from_frame(to_frame(p, o, angle), o, angle), p, atol=1e-12)
    np.testing.assert_allclose(to_frame(p, o, angle), to_frame(p, o, wrap_angle(angle)),
                               atol=1e-12)


def test_wrap_angle_stays_in_its_half_open_range_at_the_edges():
    # odd multiples of pi and their neighbours, where the modulo rounds
    edges = np.array([k * np.pi for k in (-5, -3, -1, 1, 3, 5)])
    x = np.concatenate([edges, np.nextafter(edges, -np.inf), np.nextafter(edges, np.inf),
                        [0.0, -0.0, 1e-300, 2.0 * np.pi, -2.0 * np.pi]])
    y = wrap_angle(x)
    assert np.all(y >= -np.pi) and np.all(y < np.pi)
    np.testing.assert_allclose(np.cos(y), np.cos(x), atol=1e-12)
    np.testing.assert_allclose(np.sin(y), np.sin(x), atol=1e-12)
    assert wrap_angle(np.pi) == -np.pi and wrap_angle(-np.pi) == -np.pi
    assert isinstance(wrap_angle(0.5), float) and isinstance(wrap_angle(np.pi), float)


@pytest.mark.parametrize('shape', [(), (1,), (3, 4)])
def test_stack_last_equals_numpy_stack_values_and_dtype(shape):
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=shape), rng.normal(size=shape)
    for arrays in ((a, b), (a, b, a * b), (np.ones(shape, dtype=np.int8), np.zeros(shape, int))):
        got = geometry.stack_last(*arrays)
        want = np.stack(arrays, -1)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(got, want)


def test_ray_box_exit_meets_the_side_it_reaches_first():
    box = np.array([0.0, 2.0, -1.0, 1.0])
    rng = np.random.default_rng(7)
    origins = rng.uniform([0.0, -1.0], [2.0, 1.0], size=(200, 2))
    angles = rng.uniform(-np.pi, np.pi, 200)
    angles[:8] = [0.0, 0.5 * np.pi, np.pi, -0.5 * np.pi, -np.pi, 0.25 * np.pi, 1e-12, np.pi - 1e-12]
    dirs = np.stack([np.cos(angles), np.sin(angles)], -1)
    t = geometry.ray_box_exit(origins, dirs, box)
    hit = origins + t[:, None] * dirs
    # the exit point is on the boundary ...
    on_side = np.minimum.reduce([np.abs(hit[:, 0] - 0.0), np.abs(hit[:, 0] - 2.0),
                                 np.abs(hit[:, 1] + 1.0), np.abs(hit[:, 1] - 1.0)])
    assert np.all(on_side < 1e-9)
    # ... and every point before it is inside (marching in 1 mm steps)
    s = np.linspace(0.0, 1.0, 1001)[None, :, None] * (t[:, None, None] - 1e-9)
    inner = origins[:, None, :] + s * dirs[:, None, :]
    assert np.all((inner[..., 0] >= -1e-12) & (inner[..., 0] <= 2.0 + 1e-12)
                  & (inner[..., 1] >= -1.0 - 1e-12) & (inner[..., 1] <= 1.0 + 1e-12))


def test_ray_box_exit_axis_rays_and_corners():
    box = [0.0, 1.0, 0.0, 1.0]
    o = np.array([[0.25, 0.5], [0.25, 0.5], [0.5, 0.5], [1.0, 0.5]])
    d = np.array([[1.0, 0.0], [-1.0, 0.0], [np.sqrt(0.5), np.sqrt(0.5)], [1.0, 0.0]])
    assert geometry.ray_box_exit(o, d, box) == pytest.approx([0.75, 0.25, np.sqrt(0.5), 0.0])


def test_ray_box_exit_broadcasts_one_box_per_row():
    boxes = np.array([[0.0, 1.0, 0.0, 1.0], [0.0, 3.0, 0.0, 3.0]])
    o = np.full((2, 3, 2), 0.5)
    d = np.broadcast_to([1.0, 0.0], (2, 3, 2))
    assert np.allclose(geometry.ray_box_exit(o, d, boxes[:, None, :]), [[0.5] * 3, [2.5] * 3])


def test_ray_box_exit_is_zero_on_or_outside_the_box():
    o = np.array([[2.0, 0.5], [0.5, -1.0], [1.0, 0.5], [0.0, 0.0]])
    d = np.array([[-1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    assert geometry.ray_box_exit(o, d, [0.0, 1.0, 0.0, 1.0]).tolist() == [0.0] * 4


def test_rotation_matrix_rotates_counter_clockwise_and_batches():
    angles = np.array([[0.0, np.pi / 2], [np.pi, -np.pi]])
    r = geometry.rotation_matrix(angles)
    assert r.shape == (2, 2, 2, 2)
    # orthonormal, determinant 1
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(2), r.shape),
                               atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(r), 1.0)
    np.testing.assert_allclose(r[0, 1] @ [1.0, 0.0], [0.0, 1.0], atol=1e-15)   # +x -> +y
    np.testing.assert_allclose(r[1, 0], r[1, 1], atol=1e-15)                  # +pi == -pi
    # the same rotation as rotate_vectors
    v = np.array([0.3, -0.7])
    for a in (0.0, 1.1, -2.9, np.pi):
        np.testing.assert_allclose(geometry.rotation_matrix(a) @ v,
                                   geometry.rotate_vectors(v, a), atol=1e-15)


def test_norm2_equals_hypot_and_broadcasts():
    rng = np.random.default_rng(7)
    x, y = rng.normal(0.0, 10.0, (5, 1)), rng.normal(0.0, 10.0, (1, 4))
    out = geometry.norm2(x, y)
    assert out.shape == (5, 4)
    np.testing.assert_allclose(out, np.hypot(x, y), rtol=1e-15)
    assert geometry.norm2(0.0, 0.0) == 0.0
    assert geometry.norm2(-3.0, 4.0) == 5.0
