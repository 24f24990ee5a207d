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


@pytest.mark.parametrize('shape', [(), (1,), (3, 4)])
def test_stack_last_equals_numpy_stack_values_and_dtype(shape):
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=shape), rng.normal(size=shape)
    for arrays in ((a, b), (a, b, a * b), (np.ones(shape, dtype=np.int8), np.zeros(shape, int))):
        got = geometry.stack_last(*arrays)
        want = np.stack(arrays, -1)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(got, want)
