"""The paper's search: ``dp = U r``, ``p <- p + k dp`` with step halving.

Each *iteration* is one evaluation of the model at some ``p``: project the
vertices, warp the frame into ``j(p)``, then the residual, its error and
``dp = U r`` (the paper's Table 1 counts time per iteration and time for
computing ``dp`` this way).  From the current ``p`` the search tries
``compose(p, k dp)`` for ``k`` in :attr:`SearchSettings.steps` (the paper's
1, 1/2, 1/4, ...; by default 1 and 1/2) and moves to the first that lowers
the error; when none does, or the gain is under ``min_improvement``, it has
converged.  Every point tried, and the start, is first put back where the
lips touch when it would pass them through each other
(:mod:`glaam.candide.lips`), and its action units are held within
:attr:`FixedUpdateSearch.bounds` when it has them.

With numba installed (unless ``GLAAM_KERNEL=numpy`` or ``SearchSettings.kernel``
says otherwise), the whole search runs in one compiled call
(:mod:`glaam.tracking.kernel`), on gl sampling through the GL warp's calls from
inside it; the Python loop below with the NumPy residual is the reference and
the fallback.

Convention: ``p`` ``(6 + k,)`` in the pixels of the image the backend holds
(a working window, :mod:`glaam.warp.window`); ``shape_levels``
``(n_shape_units,)``; errors ``|r|^2 / D`` in normalised units.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from glaam.activemodel import ActiveModel
from glaam.candide.model import CandideModel
from glaam.candide.pose import compose
from glaam.candide.projector import PersonGeometry
from glaam.errors import BackendUnavailableError
from glaam.texture.residual import CpuResidual
from glaam.tracking import kernel
from glaam.warp.base import WarpBackend
from glaam.warp.window import WORKING_SCALE, Window, window_rect


@dataclass
class SearchResult:
    params: np.ndarray
    error: float
    iterations: int
    converged: bool
    errors: list[float] = field(default_factory=list)  # after each accepted step, first = start
    ms_warp: float = 0.0
    ms_delta_p: float = 0.0
    #: the backend's sample at ``params`` (what the residual received: ``(j, valid)``
    #: on the CPU path, a GPU texture on the GL one)
    sampled: object = None
    #: the sample's :class:`~glaam.texture.structure.Structure`, when measured (the compiled
    #: search's own; else the tracker's)
    structure: object = None
    #: ``(n, 2)`` the vertices at ``params`` in the pixels of the frame the window was cut from,
    #: where the search measured them (:meth:`FixedUpdateSearch.fit`, compiled); else ``None``
    landmarks: np.ndarray | None = None


@dataclass(frozen=True)
class SearchSettings:
    max_iterations: int = 20
    #: step sizes tried from each point, in order (the paper halves k).  One
    #: halving is enough: on the synthetic and cap12 tracks a second one
    #: changed no error but cost 1.4 iterations a frame (measured)
    steps: tuple[float, ...] = (1.0, 0.5)
    #: a step that lowers the error by less than this fraction ends the search
    min_improvement: float = 0.03
    #: keep the inner lips from crossing (:mod:`glaam.candide.lips`)
    lip_contact: bool = True
    #: ``"compiled"`` (with the CPU residual): the whole search in one numba call, on gl sampling
    #: through the GL warp (:mod:`glaam.tracking.kernel`); ``"numpy"``: the Python loop and the
    #: NumPy residual, the reference; ``"auto"``: what ``GLAAM_KERNEL`` names, else compiled where
    #: numba is installed (:func:`glaam.tracking.kernel.default_kernel`)
    kernel: str = "auto"


class FixedUpdateSearch:
    """Gauss-Newton-like search with the fixed update matrix ``U`` of an active model."""

    def __init__(self, model: CandideModel, active: ActiveModel, backend: WarpBackend,
                 settings: SearchSettings | None = None, residual=None):
        self.model = model
        self.active = active
        self.backend = backend
        self.settings = settings or SearchSettings()
        self.residual = residual or CpuResidual(active.texture, active.update)
        self._ms_warp = 0.0
        self._ms_dp = 0.0
        self._geometry: PersonGeometry | None = None
        self._sampled = None  # the last evaluation's sample
        #: ``(low, high)`` ``(k,)`` arrays, each action unit's range (``None``: unbounded):
        #: every point tried is clipped into it, so a unit that would leave it stops at its bound
        self.bounds: tuple[np.ndarray, np.ndarray] | None = None
        self.kernel = self._kernel_name()
        self._compiled: kernel.CompiledSearch | None = None  # for self._geometry
        # the residual of each evaluation of the Python loop: compiled too on the GL raster path
        self._solve = self.residual.solve
        #: the GL warp's sampling as the compiled search calls it from its loop (``None``: the
        #: backend samples the frame itself, or by rasterising)
        self._gl_sampling = None
        if self.kernel == "compiled" and not self.backend.samples_frame:
            self._gl_sampling = self.backend.compiled_sampling(3 if active.texture.mode == "rgb" else 1)
            if self._gl_sampling is None:  # the GL raster path: the Python loop, the residual compiled
                compiled = kernel.CompiledResidual(self.residual)
                self._solve = lambda sampled: compiled(*sampled)
        #: the whole search runs in one compiled call (its samples the backend's frame or the GL warp's)
        self._loop_compiled = self.kernel == "compiled" and (self.backend.samples_frame
                                                             or self._gl_sampling is not None)

    def _kernel_name(self) -> str:
        """Which search runs: ``"compiled"`` or ``"numpy"`` (see :attr:`SearchSettings.kernel`)."""
        wanted = self.settings.kernel
        if wanted not in ("auto",) + kernel.KERNELS:
            raise ValueError(f"SearchSettings.kernel must be auto, compiled or numpy, got {wanted!r}")
        fits = type(self.residual) is CpuResidual
        if wanted == "compiled":
            if not kernel.available():
                raise BackendUnavailableError("SearchSettings(kernel='compiled') needs numba: "
                                              "pip install 'glaam[fast]'")
            if not fits:
                raise ValueError("the compiled search needs the CPU residual")
        elif wanted == "auto":
            wanted = kernel.default_kernel() if fits else "numpy"
        return wanted

    def geometry(self, shape_levels: np.ndarray) -> PersonGeometry:
        """The person's projectors (built once per person, then cached)."""
        g = self._geometry
        if g is None or not g.is_for(shape_levels):
            g = self._geometry = PersonGeometry(self.model, self.backend.layout, shape_levels)
            self._compiled = None
        return g

    def compiled(self, shape_levels: np.ndarray) -> kernel.CompiledSearch:
        """The person's compiled search (built, and compiled or loaded, on first use)."""
        geometry = self.geometry(shape_levels)
        if self._compiled is None:
            self._compiled = kernel.CompiledSearch(self.residual, geometry, gl_sampling=self._gl_sampling)
        return self._compiled

    def vertex_rows(self, p: np.ndarray, shape_levels: np.ndarray) -> np.ndarray:
        """Projected vertices at ``p`` as ``(2, n)`` x and y rows (in one compiled call when the search is)."""
        if self.kernel == "compiled":
            return self.compiled(shape_levels).vertex_rows(p)
        return self.geometry(shape_levels).vertices.rows(p)

    def window_rect(self, p: np.ndarray, shape_levels: np.ndarray, margin: float, frame_shape,
                    size_step: int) -> tuple[int, int, int, int, int]:
        """:func:`~glaam.warp.window.window_rect` ``(x0, y0, x1, y1, n)`` of the projected vertices' extent
        at ``p`` widened by ``margin`` model units all round (one compiled call when the search is).

        Convention: ``p`` in the pixels of a frame of ``frame_shape`` ``(H, W[, C])``.
        """
        if self.kernel == "compiled":
            return self.compiled(shape_levels).window_rect(p, margin, frame_shape, WORKING_SCALE, size_step)
        xs, ys = self.geometry(shape_levels).vertices.rows(p)
        # cv2.minMaxLoc: one call per row where NumPy's min and max take two each
        (x_min, x_max, _, _), (y_min, y_max, _, _) = cv2.minMaxLoc(xs), cv2.minMaxLoc(ys)
        m = margin * float(p[5])
        return window_rect((x_min - m, y_min - m, x_max + m, y_max + m), float(p[5]), frame_shape,
                           WORKING_SCALE, size_step)

    def vertices(self, p: np.ndarray, shape_levels: np.ndarray) -> np.ndarray:
        """Projected vertices ``(n, 2)`` at ``p``."""
        return self.vertex_rows(p, shape_levels).T

    def evaluate(self, p: np.ndarray, geometry: PersonGeometry) -> tuple[np.ndarray, float]:
        """``(dp, error)`` at ``p`` on the backend's current frame (one iteration)."""
        t0 = time.perf_counter()
        sampled = self._sampled = self.residual.sample(self.backend, p, geometry)
        t1 = time.perf_counter()
        dp, error = self._solve(sampled)
        t2 = time.perf_counter()
        self._ms_warp += (t1 - t0) * 1e3
        self._ms_dp += (t2 - t1) * 1e3
        return dp, error

    def _bounded(self, p: np.ndarray) -> np.ndarray:
        """``p`` ``(6 + k,)`` with its action units clipped into :attr:`bounds` (a copy when any moves)."""
        low, high = self.bounds
        aus = p[6:]
        if (aus >= low).all() and (aus <= high).all():
            return p
        q = p.copy()
        np.clip(aus, low, high, out=q[6:])
        return q

    def fit(self, window: Window, p0: np.ndarray, shape_levels: np.ndarray) -> tuple[np.ndarray, SearchResult]:
        """``(p, result)``: :meth:`run` in ``window`` (the backend holding its image) from ``p0`` in the
        pixels of the frame it was cut from, and ``p``, the point it ends on, in those pixels; the compiled
        search converts in the same call and measures the ``landmarks`` there too."""
        if self._loop_compiled:
            s = self.settings
            p, landmarks, out = self.compiled(shape_levels).fit(
                self._kernel_frame(), p0, window.x0, window.y0, window.factor, s.steps, s.max_iterations,
                s.min_improvement, s.lip_contact, self.bounds)
            return p, SearchResult(*out, landmarks=landmarks)
        result = self.run(window.to_window(p0), shape_levels)
        return window.to_frame(result.params), result

    def _kernel_frame(self) -> np.ndarray | None:
        """The frame argument of the compiled search: the backend's image, or ``None`` (the GL warp's)."""
        return self.backend.image if self.backend.samples_frame else None

    def run(self, p0: np.ndarray, shape_levels: np.ndarray) -> SearchResult:
        """Search from ``p0``; the backend must hold the frame (``set_frame``)."""
        s = self.settings
        if self._loop_compiled:
            return SearchResult(*self.compiled(shape_levels).run(self._kernel_frame(), p0, s.steps, s.max_iterations,
                                                                 s.min_improvement, s.lip_contact, self.bounds))
        self._ms_warp = self._ms_dp = 0.0
        geometry = self.geometry(shape_levels)
        lips = geometry.lips.project if s.lip_contact else (lambda q: q)
        feasible = lips if self.bounds is None else (lambda q: lips(self._bounded(q)))
        p = feasible(np.asarray(p0, float))
        dp, e = self.evaluate(p, geometry)
        sampled = self._sampled
        it, errors, converged = 1, [e], False
        while it < s.max_iterations and math.isfinite(e):
            moved = False
            for k in s.steps:
                pt = feasible(compose(p, k * dp))
                dpt, et = self.evaluate(pt, geometry)
                it += 1
                if et < e:
                    small = e - et < s.min_improvement * e
                    p, e, dp, moved, sampled = pt, et, dpt, True, self._sampled
                    errors.append(e)
                    if small:
                        converged = True
                    break
                if it >= s.max_iterations:
                    break
            if not moved:
                converged = True
            if converged or not moved:
                break
        return SearchResult(p, e, it, converged, errors, self._ms_warp, self._ms_dp, sampled)
