"""The interface every warp backend implements, and what it returns.

A backend holds one frame at a time (``set_frame``, once per video frame)
and maps projected model vertices to the normalised texture ``j(p)``
(``warp``; ``warp_many`` for training batches), or samples it at positions
already computed from ``p`` (``sample_at``, once per search iteration).

Convention (frames):
    ``uint8``; gray ``(H, W)`` or colour ``(H, W, 3)`` in RGB order (not
    OpenCV's BGR: convert with :func:`glaam.io.images.to_mode`).  Pixel
    ``(row, col)`` has its centre at frame coordinates ``(x, y) = (col, row)``.
    A sample at ``(x, y)`` is valid when it lies on the image,
    ``-0.5 <= x <= W - 0.5`` and ``-0.5 <= y <= H - 0.5``; off-image samples
    read the nearest edge pixel (clamp to edge) and are marked invalid.

Convention (textures):
    Vectors over the layout's masked pixels (see
    :mod:`glaam.warp.layout`): ``(N,)`` gray or ``(N, 3)`` RGB, ``float32``
    in [0, 1]; validity ``(N,)`` bool.  Batches add a leading ``K``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from functools import cached_property

import numpy as np

from glaam.warp.layout import NormalisedLayout


def unit_floats(image: np.ndarray) -> np.ndarray:
    """``image / 255`` as ``float32`` in [0, 1], in one pass: what both backends sample.

    Convention: ``image`` ``uint8`` of any shape; the result has its shape.
    """
    return np.multiply(image, np.float32(1.0 / 255.0), dtype=np.float32)


class WarpBackend(ABC):
    """Renders the normalised texture j(p) of the current frame."""

    name: str = "?"

    def __init__(self, layout: NormalisedLayout):
        self.layout = layout
        self.frame_shape: tuple[int, ...] | None = None

    @property
    def channels(self) -> int:
        """1 for a gray frame, 3 for RGB; the texture has the same."""
        if self.frame_shape is None:
            raise RuntimeError("set_frame() first")
        return 1 if len(self.frame_shape) == 2 else 3

    def _check_frame(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or not (
            frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 3)
        ):
            raise ValueError(f"frame must be uint8 (H, W) or (H, W, 3), got {frame.dtype} {frame.shape}")
        self.frame_shape = frame.shape
        return frame

    @abstractmethod
    def set_frame(self, frame: np.ndarray) -> None:
        """Make ``frame`` the image that following warps sample."""

    def warp(self, frame_vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``j`` for one set of projected vertices ``(n, 2)``; returns (texture, valid).

        A backend that samples at positions samples at :meth:`sample_positions`' (the same
        positions on every backend), else it warps a batch of one."""
        if self.samples_positions:
            return self.sample_at(self.sample_positions(np.asarray(frame_vertices)[None])[:, 0])
        tex, valid = self.warp_many(np.asarray(frame_vertices)[None])
        return tex[0], valid[0]

    def sample_positions(self, frame_vertices: np.ndarray) -> np.ndarray:
        """``(2, K, N)`` float32 sample positions of ``(K, n, 2)`` vertex sets: each sample's
        barycentric combination of its triangle's three vertices (the layout's
        ``pixel_vertices`` and ``pixel_weights``), the x of every set, then the y (each plane
        contiguous, as :meth:`sample_many` and ``cv2.remap`` read them).

        Convention: vertices and positions in frame coordinates (x, y) as the module's; each
        position the float32 products and sums in that order (what every backend samples)."""
        corners, weights = self._barycentric
        v = np.asarray(frame_vertices, np.float32)
        k, n = v.shape[:2]
        vt = np.ascontiguousarray(v.transpose(2, 0, 1)).reshape(2 * k, n)
        # take(): a sixth of fancy indexing's time on these (2 K, 113) rows
        out = vt.take(corners[0], axis=1) * weights[0]
        out += vt.take(corners[1], axis=1) * weights[1]
        out += vt.take(corners[2], axis=1) * weights[2]
        return out.reshape(2, k, -1)

    @cached_property
    def _barycentric(self) -> tuple[np.ndarray, np.ndarray]:
        """``(3, N)`` each sample's three vertices and ``(3, N)`` float32 their weights."""
        return (np.ascontiguousarray(self.layout.pixel_vertices.T),
                np.ascontiguousarray(self.layout.pixel_weights.T, np.float32))

    #: whether :meth:`sample_at` works (else the search warps from vertices)
    samples_positions: bool = False
    #: whether the frame is a ``uint8`` array in memory (``image``) that a compiled search can
    #: sample itself (:mod:`glaam.tracking.kernel`)
    samples_frame: bool = False

    def sample_at(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``j`` from its sample positions, the search's per-iteration path.

        Convention: ``xy`` ``(2, N)`` float32 rows of frame x and y (what
        :meth:`glaam.warp.layout.NormalisedLayout.source_coords` gives,
        transposed; :class:`glaam.candide.projector.Projector` over the
        layout's points computes them straight from ``p``); returns
        ``(texture, valid)`` as :meth:`warp`.
        """
        raise NotImplementedError(f"the {self.name} backend samples from vertices only")

    def compiled_sampling(self, channels: int):
        """:meth:`sample_at` as a compiled search calls it from inside its loop, or ``None`` where the
        backend offers no such path (the GL warp's: :meth:`glaam.warp.gl.GlWarp.compiled_sampling`)."""
        return None

    @abstractmethod
    def warp_many(self, frame_vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``j`` for ``(K, n, 2)`` vertex sets: textures ``(K, N[, 3])``, valid ``(K, N)``."""

    #: whether :meth:`sample_many` works (else a batch warps from vertices)
    samples_batches: bool = False

    def sample_many(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``j`` of a batch from its sample positions (training's perturbed copies).

        Convention: ``xy`` ``(2, K, N)`` float32, the frame x of every copy's samples, then their
        y (:meth:`glaam.candide.projector.Projector.rows_many` over the layout's points);
        returns ``(textures, valid)`` as :meth:`warp_many`.
        """
        raise NotImplementedError(f"the {self.name} backend warps batches from vertices only")

    def close(self) -> None:
        """Release what the backend holds (GL objects); idempotent."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def valid_samples(xy: np.ndarray, frame_shape) -> np.ndarray:
    """Whether sample positions ``(..., 2)`` lie on a frame of ``frame_shape``."""
    return valid_positions(xy[..., 0], xy[..., 1], frame_shape)


def valid_positions(x: np.ndarray, y: np.ndarray, frame_shape) -> np.ndarray:
    """Whether the sample positions with coordinates ``x`` and ``y`` (arrays of one shape) lie on
    a frame of ``frame_shape``."""
    h, w = frame_shape[:2]
    return (x >= -0.5) & (x <= w - 0.5) & (y >= -0.5) & (y <= h - 0.5)
