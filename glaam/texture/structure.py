"""How much structure a warped texture has, before normalisation: is it a face at all?

Normalisation divides a texture by its standard deviation, so a black, flat
or blurred frame normalises to amplified noise or a smooth ramp that a few
eigentextures can match closely: its error says nothing.  Two measures of
the texture as sampled, in ``[0, 1]`` intensities, say what the error
cannot:

- ``contrast``: the standard deviation of the (gray) texture.  A face's
  eyes, brows, nostrils and lips differ from its skin by tens of gray levels
  in any usable exposure; a black or flat frame differs from itself by the
  codec's noise, one or two.
- ``sharpness``: the mean squared difference of neighbouring texture
  pixels over twice the variance, scale-free: 1 for white noise, 0 for a
  constant, and for an image blurred by a Gaussian of ``s`` texture pixels
  about ``1 / (4 s^2)`` of its gradient spectrum.  A face's features (the eye
  corners, the lip line) are a few texture pixels wide.

Convention: textures ``(N,)`` gray or ``(N, 3)`` RGB ``float32`` in
``[0, 1]`` with validity ``(N,)`` bool, as the warp backends return them,
the masked pixels of :class:`glaam.warp.layout.NormalisedLayout` in
row-major order.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from glaam.warp.layout import NormalisedLayout


class Structure(NamedTuple):
    """A texture's structure (a named tuple: one is made for every search, and a tuple is made fastest)."""

    contrast: float  # standard deviation of the gray texture, [0, 1] intensity units
    sharpness: float  # mean squared neighbour difference / (2 variance), 0..~1

    def is_face_like(self, min_contrast: float, min_sharpness: float) -> bool:
        return self.contrast >= min_contrast and self.sharpness >= min_sharpness


@lru_cache(maxsize=8)
def neighbour_pairs(layout: NormalisedLayout) -> tuple[np.ndarray, np.ndarray]:
    """Texture indices ``(a, b)`` of every horizontally or vertically adjacent pair of masked pixels."""
    mask = layout.mask
    index = np.full(mask.shape, -1, np.int64)
    index[mask] = np.arange(int(mask.sum()))
    a, b = [], []
    for ia, ib in ((index[:, :-1], index[:, 1:]), (index[:-1, :], index[1:, :])):
        both = (ia >= 0) & (ib >= 0)
        a.append(ia[both])
        b.append(ib[both])
    return np.concatenate(a), np.concatenate(b)


@lru_cache(maxsize=8)
def _neighbour_weights(layout: NormalisedLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The same pairs as differences of the flattened tile: ``(pixels, horizontal, vertical, count)``.

    ``pixels``: the masked pixels' flat indices in the ``H x W`` tile;
    ``horizontal[i]`` is 1 where tile pixels ``i`` and ``i + 1`` are both
    masked and on one row, ``vertical[i]`` where ``i`` and ``i + W`` are
    (float64, so each sum of squared differences is one dot product);
    ``count`` the number of pairs, that of :func:`neighbour_pairs`.
    """
    mask = layout.mask
    h, w = mask.shape
    flat = mask.reshape(-1)
    horizontal = (flat[:-1] & flat[1:]).astype(np.float64)
    horizontal[w - 1 :: w] = 0.0  # the last pixel of a row and the first of the next
    vertical = (flat[:-w] & flat[w:]).astype(np.float64)
    return np.flatnonzero(flat), horizontal, vertical, float(horizontal.sum() + vertical.sum())


def texture_structure(texture: np.ndarray, valid: np.ndarray, layout: NormalisedLayout) -> Structure:
    """The :class:`Structure` of a sampled texture (see the module docstring).

    Convention: ``texture`` ``(N,)`` / ``(N, 3)`` in [0, 1], the layout's masked
    pixels in row-major order; ``valid`` ``(N,)`` bool.

    Parameters
    ----------
    texture
        ``(N,)`` or ``(N, 3)`` float in [0, 1], un-normalised.
    valid
        ``(N,)`` bool: samples inside the frame; the others are left out.
    layout
        The texture's layout (its neighbours).

    Returns
    -------
    Structure
        Zero contrast and sharpness when fewer than a tenth of the samples are valid.
    """
    t = np.asarray(texture, np.float64)
    gray = t if t.ndim == 1 else t @ _THIRDS if t.shape[1] == 3 else t.mean(axis=1)
    ok = np.asarray(valid, bool)
    n_valid = int(np.count_nonzero(ok))
    if n_valid < 0.1 * len(gray):
        return Structure(0.0, 0.0)
    if n_valid == len(gray):
        # the tracker's case, once per search: the pairs as shifted differences of the
        # tile (a dozen small calls where gathering the pairs costs several times more)
        centred = gray - gray.sum() / len(gray)
        var = float(centred @ centred) / len(gray)
        pixels, horizontal, vertical, count = _neighbour_weights(layout)
        tile = np.zeros(layout.mask.size)
        tile[pixels] = gray
        w = layout.mask.shape[1]
        dx = tile[1:] - tile[:-1]
        dy = tile[w:] - tile[:-w]
        squares = float((dx * dx) @ horizontal + (dy * dy) @ vertical)
        sharp = squares / count / (2.0 * var) if var > 0 and count else 0.0
        return Structure(float(np.sqrt(var)), sharp)
    var = float(gray[ok].var())
    a, b = neighbour_pairs(layout)
    both = ok[a] & ok[b]
    d = gray[a[both]] - gray[b[both]]
    sharp = float(np.mean(d * d) / (2.0 * var)) if var > 0 and len(d) else 0.0
    return Structure(float(np.sqrt(var)), sharp)


_THIRDS = np.full(3, 1.0 / 3.0)  # an RGB texture's gray: the mean of its channels
