"""The working window: crop, block-mean shrink, and the parameter mapping."""

import cv2
import numpy as np
import pytest

from glaam.warp.window import WORKING_SCALE, shrink, working_window


@pytest.mark.parametrize("n", [2, 3, 4, 5])
@pytest.mark.parametrize("shape", [(390, 390), (301, 257, 3)])
def test_shrink_is_the_block_mean(shape, n):
    img = np.random.default_rng(n).integers(0, 256, shape, dtype=np.uint8)
    h, w = shape[0] // n * n, shape[1] // n * n
    ref = cv2.resize(img[:h, :w], None, fx=1 / n, fy=1 / n, interpolation=cv2.INTER_AREA)
    out = shrink(img, n)
    assert out.shape == ref.shape
    assert np.abs(out.astype(int) - ref.astype(int)).max() <= 1  # rounding only


def rounded_block_means(img: np.ndarray, n: int) -> np.ndarray:
    """The block means rounded to nearest, halves up, from NumPy's integer sums."""
    h, w = img.shape[0] // n * n, img.shape[1] // n * n
    blocks = img[:h, :w].astype(np.int64).reshape(h // n, n, w // n, n, *img.shape[2:])
    N = n * n
    return ((blocks.sum(axis=(1, 3)) + N // 2) // N).astype(np.uint8)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 16, 17])
@pytest.mark.parametrize("channels", [1, 3])
def test_shrink_rounds_block_means_to_nearest(n, channels):
    """Every path (area resize, uint16 sums, box-filter sums) rounds each mean to nearest, halves up."""
    shape = (n * 29 + n - 1, n * 17 + 1) + ((3,) if channels == 3 else ())
    img = np.random.default_rng(10 * n + channels).integers(0, 256, shape, dtype=np.uint8)
    out = shrink(img, n)
    assert out.dtype == np.uint8 and out.flags.c_contiguous
    np.testing.assert_array_equal(out, rounded_block_means(img, n))


@pytest.mark.parametrize("n", [2, 3, 4, 6, 7, 8, 12, 16, 17])
def test_shrink_of_every_block_sum(n):
    """A probe with a block of every sum 0 .. 255 n^2: each path's rounding, ties included, for every sum
    (in gray and in BGR, each channel its own order of sums)."""
    from glaam.warp.window import area_means, block_means, every_sum_probe

    probe = every_sum_probe(n)
    both = np.ascontiguousarray(np.dstack([probe, probe[:, ::-1], probe]))
    for img in (probe, both):
        want = rounded_block_means(img, n)
        np.testing.assert_array_equal(shrink(img, n), want)
        np.testing.assert_array_equal(block_means(img, n), want)
        if n <= 16:  # the uint16 sums' range; odd n too, though shrink takes the uint8 resize there
            np.testing.assert_array_equal(area_means(img, n), want)


@pytest.mark.parametrize("n", [2, 16])
def test_shrink_of_white_and_black_blocks(n):
    """The extreme block sums: 255 n^2 must not overflow the uint16 sums of the even path."""
    img = np.zeros((2 * n, 2 * n, 3), np.uint8)
    img[:n, :n] = 255
    img[n:, n:] = 254
    img[:n, n:, 0] = 1
    out = shrink(img, n)
    np.testing.assert_array_equal(out[..., 1], [[255, 0], [0, 254]])
    np.testing.assert_array_equal(out[..., 0], [[255, 1], [0, 254]])


@pytest.mark.parametrize("scale", [40.0, 150.0, 260.0])
def test_window_maps_frame_points_onto_window_pixels(scale):
    """A smooth blob lands where to_window() says its centre goes."""
    yy, xx = np.mgrid[0:480, 0:640]
    frame = np.round(250 * np.exp(-((xx - 302.5) ** 2 + (yy - 202.5) ** 2) / (2 * 6.0**2))).astype(np.uint8)
    window = working_window(frame, np.array([0, 0, 0, 310.0, 210.0, scale]))
    assert window.factor == pytest.approx(1 / np.ceil(scale / WORKING_SCALE))
    ys, xs = np.nonzero(window.image)
    w = window.image[ys, xs].astype(float)
    measured = np.array([(xs * w).sum(), (ys * w).sum()]) / w.sum()
    predicted = window.to_window(np.array([0, 0, 0, 302.5, 202.5, 1.0]))[3:5]
    np.testing.assert_allclose(measured, predicted, atol=0.02)
    back = window.to_frame(window.to_window(np.array([0.1, 0.2, 0.3, 302.5, 202.5, scale])))
    np.testing.assert_allclose(back, [0.1, 0.2, 0.3, 302.5, 202.5, scale])


def test_window_bounds_choose_the_crop():
    """Given bounds, the crop is that rectangle (clipped to the frame), shrunk as usual."""
    frame = np.random.default_rng(1).integers(0, 256, (480, 640), dtype=np.uint8)
    p = np.array([0, 0, 0, 300.0, 200.0, 100.0])
    window = working_window(frame, p, bounds=(250.2, 120.7, 360.0, 300.0))
    n = int(np.ceil(100.0 / WORKING_SCALE))
    assert (window.x0, window.y0, window.factor) == (250, 120, 1 / n)
    # the last row and column included: y_max = 300 -> rows [120, 301)
    np.testing.assert_array_equal(window.image, shrink(frame[120:301, 250:361], n))
    clipped = working_window(frame, p, bounds=(-40.0, -10.0, 700.0, 100.0))
    assert (clipped.x0, clipped.y0) == (0, 0) and clipped.image.shape == (101 // n, 640 // n)


@pytest.mark.parametrize("scale", [50.0, 100.0, 200.0])
def test_window_size_step_extends_the_far_edges_only(scale):
    """With ``size_step`` the window's sides are whole multiples of it, from the same corner, with
    the same pixels where both windows have them; at the frame's edge the crop stops there."""
    frame = np.random.default_rng(2).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    p = np.array([0, 0, 0, 300.0, 200.0, scale])
    for bounds in ((250.2, 120.7, 360.0, 300.0), (101.0, 33.5, 187.9, 301.2)):
        plain = working_window(frame, p, bounds=bounds)
        stepped = working_window(frame, p, bounds=bounds, size_step=8)
        h, w = plain.image.shape[:2]
        assert (stepped.x0, stepped.y0, stepped.factor) == (plain.x0, plain.y0, plain.factor)
        assert stepped.image.shape[0] % 8 == 0 and stepped.image.shape[1] % 8 == 0
        assert h <= stepped.image.shape[0] <= h + 8 and w <= stepped.image.shape[1] <= w + 8
        np.testing.assert_array_equal(stepped.image[:h, :w], plain.image)
    edge = working_window(frame, p, bounds=(600.0, 0.0, 700.0, 50.0), size_step=8)
    assert edge.x0 + edge.image.shape[1] / edge.factor <= 640


@pytest.mark.parametrize("mode", ["gray", "rgb"])
@pytest.mark.parametrize("scale", [50.0, 150.0])
def test_window_mode_converts_only_the_crop(mode, scale):
    """``mode`` gives the window of the frame converted first (RGB: shrunk, then swapped)."""
    from glaam.io.images import to_mode

    frame = np.random.default_rng(2).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    p = np.array([0, 0, 0, 320.0, 240.0, scale])
    bounds = (201.5, 99.2, 410.8, 388.0)
    got = working_window(frame, p, mode=mode, bounds=bounds)
    ref = working_window(to_mode(frame, mode), p, bounds=bounds)
    assert (got.x0, got.y0, got.factor) == (ref.x0, ref.y0, ref.factor)
    assert got.image.dtype == np.uint8 and got.image.flags.c_contiguous
    np.testing.assert_array_equal(got.image, ref.image)
