"""The search of :class:`~glaam.tracking.search.FixedUpdateSearch` compiled with numba: one call per search.

On the cpu backend an evaluation is a handful of small NumPy and OpenCV
calls (the positions product, ``cv2.remap``, the residual's product and
sums) and a step adds :func:`~glaam.candide.pose.compose` and the lip
contact; at N = 1280 samples the calls' own overhead is most of their time.
Here the same work runs in one compiled function per search, so Python
costs nothing per iteration:

- the sample positions from ``p``: the vertices by
  :class:`~glaam.candide.projector.Projector`'s ``outer(M, w) @ C``, then each
  sample's three barycentric weights (the rows of the layout's ``B``);
- bilinear sampling of the frame with clamp-to-edge reads and the validity
  of :func:`glaam.warp.base.valid_samples`, each position rounded to 1/32
  pixel as ``cv2.remap`` rounds it, so the samples are the reference's to
  float32 rounding (exact positions changed the errors by ~2% and, through
  the stopping rule, the tracks: on the cut-and-clutter montage of
  ``tests/test_montage.py`` a clip was lost for four more frames);
- the residual, its error and ``dp`` as :class:`~glaam.texture.residual.CpuResidual`
  computes them, from its constants (``A Z j`` and float64 sums when every
  sample is valid, ``A d`` with the normalisation over the valid samples otherwise);
- the loop of :meth:`FixedUpdateSearch.run <glaam.tracking.search.FixedUpdateSearch.run>`:
  ``compose``, the lip contact of :class:`~glaam.candide.lips.LipContact`, the
  action units' bounds, the step sizes, the stopping rule;
- the texture structure of the sample it ends on (:class:`CompiledStructure`'s sums), which
  the tracker checks on every fit.

The NumPy path stays the reference (the tests compare the two) and the
fallback: the compiled search runs wherever numba is installed (``pip install
glaam[fast]``), unless ``GLAAM_KERNEL=numpy`` or ``SearchSettings(kernel="numpy")``
asks for the reference (:func:`default_kernel`).  The residual's matrix
product is BLAS's sgemv (``np.dot`` inside the kernel: at 81 x 1280 it took
5.2 µs where a vectorised loop took 7.7, the same 25 µs at 83 x 3840).

On the gl backend the same compiled loop samples through the GL warp: at
each evaluation it writes the positions into ``sample.comp``'s uniform
block, dispatches it and reads the samples back, calling the GL entry points
from the compiled code (:mod:`glaam.gl.calls`, :meth:`GlWarp.compiled_sampling
<glaam.warp.gl.GlWarp.compiled_sampling>`), so Python costs nothing per
iteration there either (a GL without compute shaders samples by
rasterising: the Python loop with the residual compiled,
:class:`CompiledResidual`).  Beside either, the tracker's working window is
one compiled call (:meth:`CompiledSearch.window_rect`: the vertices' extent and
the crop's arithmetic), and its fit another (:meth:`CompiledSearch.fit`: the
start into the window's pixels, the search, its end point back into the
frame's and the landmarks there), and so is the texture structure of a fit
the Python loop found (the raster path's: :class:`CompiledStructure`).

The numba functions live in :mod:`glaam.tracking._jit`, imported (with numba)
on the first :class:`CompiledSearch` or :class:`CompiledResidual`.  Compilation:
``cache=True`` keeps the machine code beside that module or, when the package
is installed read-only, in numba's per-user cache (or ``NUMBA_CACHE_DIR``).
The first build in a process compiles or loads it (``docs/speed.md`` has the
cost) on a dummy input, so a tracker's per-frame timings never include it.

The split of a search's time into warp and ``dp`` comes from the processor's
cycle counter read inside the kernel (``llvm.readcyclecounter``), converted
to milliseconds with a rate measured against ``time.perf_counter``.

Convention: as :mod:`glaam.tracking.search`: ``p`` ``(6 + k,)`` float64 in the
pixels of the backend's image; the frame ``(H, W)`` or ``(H, W, 3)`` uint8, what
:attr:`glaam.warp.cpu.CpuWarp.image` holds (read as ``/ 255``, as
:func:`glaam.warp.base.unit_floats`); textures flattened pixel-major ``(N C,)``
float32 in [0, 1].
"""

from __future__ import annotations

import importlib.util
import os
import time

import numpy as np

from glaam.errors import BackendUnavailableError, GlaamError
from glaam.gl import calls
from glaam.texture.structure import Structure, neighbour_pairs

#: values of ``GLAAM_KERNEL``: which search ``SearchSettings(kernel="auto")`` runs
KERNELS = ("compiled", "numpy")


def available() -> bool:
    """Whether numba is installed, so the compiled search can run (nothing is imported yet)."""
    return importlib.util.find_spec("numba") is not None


#: frames from which a video is searched compiled by default (:func:`kernel_for`): loading
#: numba and its cached code takes about 0.7 s in each process, and the compiled search saves
#: about 0.3 ms a frame on the cpu backend (docs/speed.md), so a shorter video would lose time
COMPILED_FROM_FRAMES = 2500


def kernel_for(frames: int | None) -> str:
    """The search for a video of ``frames`` frames (``None``: unknown or unbounded, e.g. Table 1's
    timed frames): ``GLAAM_KERNEL`` where set, else compiled where numba is installed and the
    video is long enough to pay for loading it (:data:`COMPILED_FROM_FRAMES`)."""
    if frames is not None and frames < COMPILED_FROM_FRAMES and not os.environ.get("GLAAM_KERNEL", "").strip():
        return "numpy"
    return default_kernel()


def default_kernel() -> str:
    """The search ``GLAAM_KERNEL`` names, ``"compiled"`` or ``"numpy"``; unset: compiled where numba is installed.

    Each compiled search matches the reference to float rounding
    (``tests/test_kernel.py``).  A track is a chain of searches whose
    discrete choices (a step taken or not, the stopping rule) flip on such
    rounding, so two tracks part on poorly determined action units, and
    so does the reference's own track under a change of its float order
    (its positions' product in float64): over 36 synthetic sequences the
    two searches' AU RMSE and vertex errors agree within their standard
    errors (``docs/speed.md``).  The reference remains one variable away.
    """
    wanted = os.environ.get("GLAAM_KERNEL", "").strip().lower() or ("compiled" if available() else "numpy")
    if wanted not in KERNELS:
        raise GlaamError(f"GLAAM_KERNEL must be one of {', '.join(KERNELS)}, got {wanted!r}")
    if wanted == "compiled" and not available():
        raise GlaamError("GLAAM_KERNEL=compiled needs numba: pip install 'glaam[fast]'")
    return wanted


def _compiled():
    """The module of numba functions, imported on first use (it imports numba: about a second)."""
    if not available():
        raise BackendUnavailableError("the compiled search needs numba: pip install 'glaam[fast]'")
    from glaam.tracking import _jit

    return _jit


def sample(frame: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's bilinear sampling alone: ``(j, valid)`` of ``frame`` at ``xy``.

    Convention: ``frame`` ``uint8`` as :meth:`CompiledSearch.run`; ``xy`` ``(2, N)``
    float32 frame x and y rows; ``j`` ``(N,)`` or ``(N, 3)`` float32, ``valid``
    ``(N,)`` bool, as :meth:`glaam.warp.base.WarpBackend.sample_at` returns them.
    """
    jit = _compiled()
    f = np.ascontiguousarray(frame, np.uint8)
    f = f.reshape(f.shape[0], f.shape[1], -1)
    xy = np.ascontiguousarray(xy, np.float32)
    j = np.empty(xy.shape[1] * f.shape[2], np.float32)
    valid = np.empty(xy.shape[1], np.bool_)
    jit._sample(f, xy, j, valid)
    return (j if f.shape[2] == 1 else j.reshape(-1, 3)), valid


def _kernel_constants(c) -> tuple:
    """A :class:`~glaam.texture.residual.ResidualConstants` as the tuple the numba functions take."""
    return (c.A, c.stacked, c.sums, c.A_x, c.x, float(c.x_x), int(c.n_params), int(c.channels))


def _structure_arrays(layout) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """What ``_jit._structure`` takes of a layout: its neighbour pairs ``(a, b)`` as ``int64`` texture
    indices and an ``(N,)`` float64 buffer for the gray texture."""
    a, b = neighbour_pairs(layout)
    return (np.ascontiguousarray(a, np.int64), np.ascontiguousarray(b, np.int64)), np.empty(layout.n_pixels)


class CompiledResidual:
    """:class:`~glaam.texture.residual.CpuResidual`'s ``(dp, error)`` in one compiled call.

    For backends that sample elsewhere (the GL warp's read-back texture): the
    same formulas as the compiled search's evaluation, on ``(j, valid)`` as
    :meth:`glaam.warp.base.WarpBackend.sample_at` returns them (float32,
    ``(N,)`` or ``(N, 3)``).  Building one compiles (or loads) and warms it up.
    """

    name = "cpu"

    def __init__(self, residual):
        self._jit = _compiled()
        c = residual.constants()
        self.n_params = c.n_params
        self._consts = _kernel_constants(c)
        rows, dim = c.A.shape
        self._d, self._z, self._y = np.empty(dim, np.float32), np.empty(rows, np.float32), np.empty(rows)
        n = dim // c.channels
        self(np.full((n, c.channels) if c.channels > 1 else n, 0.5, np.float32), np.ones(n, bool))

    def __call__(self, j: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, float]:
        flat = np.ascontiguousarray(j, np.float32).reshape(-1)
        error = self._jit._solve(flat, valid, self._consts, self._d, self._z, self._y)
        return self._y[: self.n_params].copy(), error


class CompiledStructure:
    """:func:`~glaam.texture.structure.texture_structure` in one compiled call (the same sums in float64).

    Once per search the tracker measures the fit's texture; NumPy takes a
    dozen calls for it.  ``layout``: the texture's
    :class:`~glaam.warp.layout.NormalisedLayout` (its neighbour pairs).

    Convention: ``j`` ``(N,)`` or ``(N, 3)`` float32 in [0, 1], ``valid`` ``(N,)``
    bool, as the warp backends return them.
    """

    def __init__(self, layout):
        self._jit = _compiled()
        self._pairs, self._gray = _structure_arrays(layout)
        self(np.full(layout.n_pixels, 0.5, np.float32), np.ones(layout.n_pixels, bool))  # compile or load

    def __call__(self, j: np.ndarray, valid: np.ndarray):
        channels = 1 if j.ndim == 1 else j.shape[1]
        flat = np.ascontiguousarray(j, np.float32).reshape(-1)
        contrast, sharpness = self._jit._structure(flat, np.ascontiguousarray(valid, np.bool_), channels,
                                                   *self._pairs, self._gray)
        return Structure(contrast, sharpness)


#: no bounds on the action units, as the kernel takes them
_NO_BOUNDS = (np.empty(0), np.empty(0))


class CompiledSearch:
    """The compiled evaluation and search of one person on one residual.

    ``residual``: a :class:`~glaam.texture.residual.CpuResidual` (its
    constants are read once); ``geometry``: the person's
    :class:`~glaam.candide.projector.PersonGeometry`.  Building one compiles
    (or loads from the cache) and warms up the kernel.

    ``gl_sampling``: where given, what :meth:`GlWarp.compiled_sampling
    <glaam.warp.gl.GlWarp.compiled_sampling>` returns; then a ``frame`` of ``None`` samples the
    GL warp's current frame through its ``sample.comp`` from inside the compiled loop.

    Convention: ``frame`` of :meth:`evaluate` and :meth:`run`: ``(H, W)`` or
    ``(H, W, 3)`` C-contiguous ``uint8``, what :attr:`glaam.warp.cpu.CpuWarp.image`
    holds, or ``None`` (the GL warp's); results as :meth:`glaam.texture.residual.CpuResidual.__call__`
    and :class:`~glaam.tracking.search.SearchResult`.
    """

    #: cycle-counter ticks per millisecond, measured once per process
    _ticks_per_ms: float | None = None

    def __init__(self, residual, geometry, gl_sampling=None):
        self._jit = _compiled()
        c = residual.constants()
        self.channels = c.channels
        self.n_params = c.n_params
        self._consts = _kernel_constants(c)
        C = np.ascontiguousarray(geometry.vertices.coefficients, np.float64)
        layout = geometry.layout
        corners = np.ascontiguousarray(layout.pixel_vertices, np.int64)  # (N, 3): the non-zeros of B's rows
        weights = np.ascontiguousarray(layout.pixel_weights, np.float64)
        n = corners.shape[0]
        self._xy = np.empty((2, n), np.float32)
        self._geometry = (C, np.empty((2, C.shape[0])), np.empty((2, C.shape[1])), corners, weights, self._xy)
        self._lips = geometry.lips.arrays()
        rows, dim = c.A.shape
        self._js = np.empty((2, dim), np.float32)
        self._valids = np.empty((2, n), np.bool_)
        self._d = np.empty(dim, np.float32)
        self._z = np.empty(rows, np.float32)
        self._ys = np.empty((2, rows))
        self._clock = np.zeros(2, np.int64)
        self._pairs, self._gray = _structure_arrays(layout)
        self._ps = np.empty((2, C.shape[0] // 4 + 5))  # each slot's p: 6 + k of C's 4 (1 + k) rows
        self._cpu_sampling = (np.empty(0, np.int64), np.zeros((2, 0), np.float32))
        self._gl_sampling = gl_sampling
        self._gl_frame = np.zeros((1, 1, self.channels), np.uint8)  # the frame argument when GL samples
        self._run_key = self._run_bounds = self._run_args = None
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile or load the kernel (the search and the projections) on a dummy frame, and measure
        the tick rate once per process."""
        if CompiledSearch._ticks_per_ms is None:
            self._jit._read_ticks()  # compiled or loaded outside the interval
            t0, k0 = time.perf_counter(), self._jit._read_ticks()
            while time.perf_counter() - t0 < 0.01:  # 10 ms: a rate good to 0.1%
                pass
            t1, k1 = time.perf_counter(), self._jit._read_ticks()
            CompiledSearch._ticks_per_ms = (k1 - k0) / ((t1 - t0) * 1e3) if k1 > k0 else 0.0
        frame = np.full((8, 8, self.channels), 128, np.uint8)
        p = np.zeros(self._geometry[0].shape[0] // 4 + 5)
        p[3:6] = 4.0, 4.0, 2.0
        self.run(frame, p, (1.0, 0.5), 3, 0.03, True)  # the GL sampling is a branch of the same code
        self.fit(frame, p, 0, 0, 0.5, (1.0, 0.5), 3, 0.03, True)
        self.window_rect(p, 0.2, frame.shape, 64.0, 8), self.vertex_rows(p)  # the tracker's projections too

    def _source(self, frame: np.ndarray | None) -> tuple[np.ndarray, tuple]:
        """The kernel's ``(frame, gl_sampling)`` arguments for ``frame`` (``None``: the GL warp's)."""
        if frame is None:
            if self._gl_sampling is None:
                raise ValueError("this compiled search has no GL sampling: give it a frame")
            if not self._gl_sampling[0][calls.FRAME]:
                raise RuntimeError("the GL warp holds no frame: set_frame() first")
            return self._gl_frame, self._gl_sampling
        if frame.dtype != np.uint8 or not frame.flags.c_contiguous:
            raise ValueError(f"the compiled search reads C-contiguous uint8 frames, got {frame.dtype}")
        return frame.reshape(frame.shape[0], frame.shape[1], -1), self._cpu_sampling

    def _bound(self, frame: np.ndarray | None) -> tuple[np.ndarray, tuple]:
        """:meth:`_source`, with the GL sampling bound (for calls that do not bind it themselves)."""
        source = self._source(frame)
        if frame is None:
            self._jit._gl_bind(source[1][0])
        return source

    def _texture(self, slot: int):
        """Copies of the sample in buffer slot ``slot``, as :meth:`_shaped` shapes it."""
        return self._shaped(self._js[slot].copy(), self._valids[slot].copy())

    def _shaped(self, j: np.ndarray, valid: np.ndarray):
        """``(j, valid)`` as the backends return a sample: ``j`` the flat ``(N C,)`` texture viewed as
        ``(N,)`` gray or ``(N, 3)`` RGB."""
        return (j if self.channels == 1 else j.reshape(-1, 3)), valid

    def evaluate(self, frame: np.ndarray | None, p: np.ndarray):
        """``(dp, error, (j, valid))`` at ``p``: one compiled evaluation."""
        error = self._jit._evaluate(np.asarray(p, np.float64), *self._bound(frame), self._geometry, self._js[0],
                                    self._valids[0], self._consts, self._d, self._z, self._ys[0], self._clock)
        return self._ys[0, : self.n_params].copy(), float(error), self._texture(0)

    def positions(self, p: np.ndarray) -> np.ndarray:
        """``(2, N)`` float32 sample positions at ``p`` (what :meth:`glaam.warp.base.WarpBackend.sample_at`
        takes), the kernel's own: the vertices in float64, then each sample's barycentric weights."""
        self._jit._positions(np.asarray(p, np.float64), *self._geometry)
        return self._xy.copy()

    def vertex_rows(self, p: np.ndarray) -> np.ndarray:
        """``(2, n)`` float64 frame x and y of the vertices at ``p``, :meth:`Projector.rows
        <glaam.candide.projector.Projector.rows>` of the person's vertices in one compiled call."""
        C, coef, V = self._geometry[:3]
        self._jit._vertices(np.asarray(p, np.float64), C, coef, V)
        return V.copy()

    def window_rect(self, p: np.ndarray, margin: float, frame_shape, working_scale: float,
                    size_step: int) -> tuple[int, int, int, int, int]:
        """:func:`glaam.warp.window.window_rect` of the vertices' extent at ``p`` widened by ``margin``
        model units all round, ``(x0, y0, x1, y1, n)``, in one compiled call (the same arithmetic)."""
        C, coef, V = self._geometry[:3]
        return self._jit._window_rect(np.asarray(p, np.float64), C, coef, V, float(margin), float(working_scale),
                                      int(size_step), int(frame_shape[0]), int(frame_shape[1]))

    def bare_evaluation(self, frame: np.ndarray | None, p: np.ndarray):
        """A no-argument callable of the kernel's evaluation at ``p`` with nothing around it (benchmarks;
        on GL the sampling is bound once, here)."""
        args = (np.asarray(p, np.float64), *self._bound(frame), self._geometry, self._js[0], self._valids[0],
                self._consts, self._d, self._z, self._ys[0], self._clock)
        evaluate = self._jit._evaluate
        return lambda: evaluate(*args)

    def bare_fit_work(self, p: np.ndarray, margin: float, frame_shape, working_scale: float, size_step: int):
        """A no-argument callable of the compiled work a fit adds to its evaluations, each part bare
        (benchmarks): the working window's rect from the vertices' extent at ``p`` (:meth:`window_rect`'s),
        on GL the sampling's bindings (once a search), the texture structure of the sample in the first
        slot (as :meth:`run` measures the sample it ends on; an evaluation fills the slot) and the
        vertices at ``p`` (the landmarks :meth:`fit` returns); it returns the rect and the structure's
        ``(contrast, sharpness)``.

        Convention: ``p`` ``(6 + k,)`` in the pixels of a frame of ``frame_shape`` ``(H, W[, C])``, as
        :meth:`window_rect`'s.
        """
        C, coef, V = self._geometry[:3]
        p = np.asarray(p, np.float64)
        rect = (p, C, coef, V, float(margin), float(working_scale), int(size_step), int(frame_shape[0]),
                int(frame_shape[1]))
        structure = (self._js[0], self._valids[0], self.channels, *self._pairs, self._gray)
        handles = None if self._gl_sampling is None else self._gl_sampling[0]
        jit = self._jit

        def work():
            window = jit._window_rect(*rect)
            if handles is not None:
                jit._gl_bind(handles)
            out = window, jit._structure(*structure)
            jit._vertices(p, C, coef, V)
            return out
        return work

    def _loop(self, steps, max_iterations: int, min_improvement: float, lip_contact: bool, bounds) -> tuple:
        """The kernel's arguments after ``frame`` and ``gl_sampling`` for these settings, built once per
        settings and ``bounds`` (``(low, high)``, the same object while it holds: the tracker's)."""
        key = (tuple(steps), int(max_iterations), float(min_improvement), bool(lip_contact))
        if key != self._run_key or bounds is not self._run_bounds:
            self._run_key, self._run_bounds = key, bounds
            low, high = _NO_BOUNDS if bounds is None else (np.ascontiguousarray(b, np.float64) for b in bounds)
            self._errors = np.empty(key[1] + 1)
            self._run_args = (self._geometry, self._consts, self._lips, np.asarray(key[0], np.float64), *key[1:],
                              low, high, self._js, self._valids, self._d, self._z, self._ys, self._errors,
                              self._clock, self._pairs, self._gray, self._ps)
        return self._run_args

    def run(self, frame: np.ndarray | None, p0: np.ndarray, steps, max_iterations: int, min_improvement: float,
            lip_contact: bool, bounds=None):
        """``(p, error, iterations, converged, errors, ms_warp, ms_delta_p, (j, valid), structure)`` of one
        search: the last the :class:`~glaam.texture.structure.Structure` of the sample it ends on, as
        :class:`CompiledStructure` measures it (in the same call: the tracker checks every fit's).
        ``bounds``: ``(low, high)`` ``(k,)`` arrays holding every point's action units (``None``: none);
        ``frame`` ``None``: the GL warp's (the search binds its sampling first)."""
        loop = self._loop(steps, max_iterations, min_improvement, lip_contact, bounds)
        out = self._jit._search(np.asarray(p0, np.float64), *self._source(frame), *loop)
        return self._result(out, self._texture(out[0]))

    def fit(self, frame: np.ndarray | None, p0: np.ndarray, x0: int, y0: int, factor: float, steps,
            max_iterations: int, min_improvement: float, lip_contact: bool, bounds=None):
        """``(p, landmarks, result)``: :meth:`run` in a window cut from a frame at ``(x0, y0)`` and resized
        by ``factor`` (a :class:`~glaam.warp.window.Window`'s), from ``p0`` in the frame's pixels, in one
        compiled call with the conversions into the window's pixels and back (``result``, :meth:`run`'s,
        holds its point in the window's).

        Convention: ``p0`` and ``p`` ``(6 + k,)`` float64 in the frame's pixels, ``landmarks`` ``(n, 2)``
        the vertices at ``p`` in them; ``frame`` the window's image as :meth:`run`'s.
        """
        loop = self._loop(steps, max_iterations, min_improvement, lip_contact, bounds)
        p, landmarks = np.empty(self._ps.shape[1]), np.empty((self._geometry[2].shape[1], 2))
        j, valid = np.empty(self._js.shape[1], np.float32), np.empty(self._valids.shape[1], np.bool_)
        out = self._jit._fit(np.asarray(p0, np.float64), float(x0), float(y0), float(factor), p, landmarks, j,
                             valid, *self._source(frame), *loop)
        return p, landmarks, self._result(out, self._shaped(j, valid))

    def _result(self, out: tuple, texture: tuple):
        """:meth:`run`'s tuple from the kernel's scalars ``out`` (``_jit._search``'s) and buffers (copies:
        the buffers are the next search's), with the sample ``texture`` ``(j, valid)`` it ends on."""
        cur, e, it, converged, n_errors, warp_ticks, dp_ticks, contrast, sharpness = out
        rate = CompiledSearch._ticks_per_ms
        return (self._ps[cur].copy(), e, it, converged, self._errors[:n_errors].tolist(),
                warp_ticks / rate if rate else 0.0, dp_ticks / rate if rate else 0.0, texture,
                Structure(contrast, sharpness))
