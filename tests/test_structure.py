"""Texture structure (contrast, sharpness) before normalisation, and the tracker's use of it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from glaam.texture.structure import texture_structure
from glaam.warp import NormalisedLayout


@pytest.fixture(scope="module")
def layout(candide):
    return NormalisedLayout(candide)


def _texture(layout, image):
    """The masked pixels of a ``(42, 40)`` image, as a texture."""
    return image[layout.mask].astype(np.float32), np.ones(layout.n_pixels, bool)


def test_constant_noise_and_blur(layout):
    h, w = layout.mask.shape
    flat = texture_structure(*_texture(layout, np.full((h, w), 0.5)), layout)
    assert flat.contrast == 0.0 and flat.sharpness == 0.0
    rng = np.random.default_rng(11)
    noise = rng.random((h, w))
    s = texture_structure(*_texture(layout, noise), layout)
    # iid uniform: std 1/sqrt(12); E[(a - b)^2] = 2 var, so sharpness 1 up to sampling
    # (~2400 neighbour pairs: a standard error of about 0.03)
    assert s.contrast == pytest.approx(1 / np.sqrt(12), rel=0.05)
    assert s.sharpness == pytest.approx(1.0, abs=0.1)
    # a Gaussian blur of 2 pixels: about 1 / (4 s^2) = 1/16 of white noise's, here within a factor 2
    blurred = texture_structure(*_texture(layout, cv2.GaussianBlur(noise, (0, 0), 2.0)), layout)
    assert 1 / 32 < blurred.sharpness < 1 / 8
    # rescaling the intensities scales the contrast and leaves the sharpness
    half = texture_structure(*_texture(layout, 0.5 * noise), layout)
    assert half.contrast == pytest.approx(0.5 * s.contrast, rel=1e-6)
    assert half.sharpness == pytest.approx(s.sharpness, rel=1e-6)


def test_invalid_samples_are_left_out(layout):
    h, w = layout.mask.shape
    rng = np.random.default_rng(12)
    tex, valid = _texture(layout, rng.random((h, w)))
    tex[: len(tex) // 2] = 0.0
    valid = valid.copy()
    valid[: len(tex) // 2] = False
    s = texture_structure(tex, valid, layout)
    assert s.contrast == pytest.approx(1 / np.sqrt(12), rel=0.1)  # the zeros, invalid, do not count
    assert texture_structure(tex, np.zeros_like(valid), layout).contrast == 0.0


def test_rgb_is_measured_on_its_gray(layout):
    h, w = layout.mask.shape
    rng = np.random.default_rng(13)
    gray = rng.random((h, w))
    rgb = np.stack([gray] * 3, axis=-1)
    a = texture_structure(*_texture(layout, gray), layout)
    b = texture_structure(*_texture(layout, rgb), layout)
    assert b.contrast == pytest.approx(a.contrast, rel=1e-6) and b.sharpness == pytest.approx(a.sharpness, rel=1e-6)


def test_all_valid_path_matches_the_pair_definition(layout):
    """A fully valid texture takes the tile-difference path; it must give the pairs' statistics.

    The reference is the definition itself over :func:`neighbour_pairs`; the two
    sum the same float64 terms in another order, so they agree to ~1e-15 relative
    (1e-9 leaves room for any BLAS's summation order).
    """
    from glaam.texture.structure import neighbour_pairs

    h, w = layout.mask.shape
    rng = np.random.default_rng(14)
    a, b = neighbour_pairs(layout)
    for image in (rng.random((h, w)), cv2.GaussianBlur(rng.random((h, w)), (0, 0), 1.5),
                  rng.random((h, w, 3))):
        tex, valid = _texture(layout, image)
        gray = tex.astype(np.float64).mean(axis=1) if tex.ndim == 2 else tex.astype(np.float64)
        var = gray.var()
        s = texture_structure(tex, valid, layout)
        assert s.contrast == pytest.approx(np.sqrt(var), rel=1e-9)
        assert s.sharpness == pytest.approx(np.mean((gray[a] - gray[b]) ** 2) / (2 * var), rel=1e-9)
        # one invalid sample sends it down the general path: nearly the same figures
        partial = valid.copy()
        partial[len(partial) // 2] = False
        p = texture_structure(tex, partial, layout)
        assert p.contrast == pytest.approx(s.contrast, rel=0.01) and p.sharpness == pytest.approx(s.sharpness, rel=0.01)
    # a gray texture as an (N, 1) column (the tracker passes the mean texture so)
    tex, valid = _texture(layout, rng.random((h, w)))
    column, flat = texture_structure(tex[:, None], valid, layout), texture_structure(tex, valid, layout)
    assert column.contrast == pytest.approx(flat.contrast, rel=1e-12)
    assert column.sharpness == pytest.approx(flat.sharpness, rel=1e-12)
