"""CPU reference warp: a fixed linear map to sample positions, then ``cv2.remap``.

The sample position of every normalised pixel is a barycentric combination
of three projected vertices, so all of them are ``B @ V`` for a constant
``(N, n)`` matrix ``B`` (three non-zeros a row): each pixel's three vertices
are gathered and weighed (:meth:`WarpBackend.sample_positions
<glaam.warp.base.WarpBackend.sample_positions>`; a dense ``B``, 578 KiB in
float32, multiplies 113 vertices a pixel where three count: 105 against 20
µs a warp with OpenBLAS 0.3.29, and 7-28 against 1-5 ms for a training
face's copies), and one ``cv2.remap`` on the float frame interpolates a
whole batch at once.
Training's perturbed copies (121 a face) skip the vertices: their
positions come from the parameters in one product of 28 terms a pixel
(:meth:`glaam.candide.projector.Projector.rows_many`, the search's formula)
and :meth:`CpuWarp.sample_many` samples them (1.6-1.9 ms a face against
2.4 ms for projecting the vertices and gathering).

``cv2.remap`` rounds every sample position to 1/32 pixel (its interpolation
table), even for a float frame; the float frame keeps the interpolated
values from being rounded to 8 bits.  Exact bilinear weights (a compiled
loop, slower here than ``cv2.remap``) changed the synthetic track's median
vertex error from 0.049 to 0.048 px, so the rounding is kept.
"""

from __future__ import annotations

import cv2
import numpy as np

from glaam.warp.base import WarpBackend, unit_floats, valid_positions
from glaam.warp.layout import NormalisedLayout


class CpuWarp(WarpBackend):
    """NumPy/OpenCV implementation of :class:`~glaam.warp.base.WarpBackend`."""

    name = "cpu"
    samples_positions = True
    samples_frame = True
    samples_batches = True

    def __init__(self, layout: NormalisedLayout):
        super().__init__(layout)
        self._image: np.ndarray | None = None
        self._floats: np.ndarray | None = None
        self._ones: dict[tuple, np.ndarray] = {}

    def set_frame(self, frame: np.ndarray) -> None:
        """Hold ``frame`` (a reference: it must not change before the next ``set_frame``).

        The float copy that ``cv2.remap`` samples is made on the first warp, so
        a search that reads :attr:`image` itself (:mod:`glaam.tracking.kernel`) never pays for it.
        """
        self._image = self._check_frame(frame)
        self._floats = None
        self._limits = (frame.shape[1] - 0.5, frame.shape[0] - 0.5)

    @property
    def image(self) -> np.ndarray:
        """The frame given to :meth:`set_frame`: ``(H, W)`` or ``(H, W, 3)`` ``uint8``."""
        if self._image is None:
            raise RuntimeError("set_frame() first")
        return self._image

    @property
    def _frame(self) -> np.ndarray:
        """The float frame ``cv2.remap`` samples, made once per frame."""
        if self._floats is None:
            # float source: cv2.remap's interpolated values are then not rounded to 8 bits
            self._floats = unit_floats(self.image)
        return self._floats

    def sample_at(self, xy):
        # the per-iteration path: the batch code with K = 1 minus its reshapes
        tex, valid = self._sample(xy[0:1], xy[1:2])
        return tex[0], valid[0]

    def warp_many(self, frame_vertices):
        x, y = self.sample_positions(frame_vertices)
        return self._sample(x, y)

    def sample_many(self, xy):
        return self._sample(np.ascontiguousarray(xy[0], np.float32), np.ascontiguousarray(xy[1], np.float32))

    def _all_valid(self, shape) -> np.ndarray:
        """A shared read-only all-True validity array of ``shape``."""
        ones = self._ones.get(shape)
        if ones is None:
            ones = self._ones[shape] = np.ones(shape, bool)
            ones.flags.writeable = False
        return ones

    def _sample(self, x: np.ndarray, y: np.ndarray):
        """Bilinear samples and validity at ``(K, N)`` positions."""
        tex = cv2.remap(self._frame, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        # cv2.minMaxLoc: 2 us where NumPy's min and max take 5 each on these small arrays
        (lo_x, hi_x, _, _), (lo_y, hi_y, _, _) = cv2.minMaxLoc(x), cv2.minMaxLoc(y)
        if lo_x >= -0.5 and lo_y >= -0.5 and hi_x <= self._limits[0] and hi_y <= self._limits[1]:
            return tex, self._all_valid(x.shape)  # the common case, without four compares
        return tex, valid_positions(x, y, self._frame.shape)
