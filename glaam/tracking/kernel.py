"""The search of :class:`~glaam.tracking.search.FixedUpdateSearch` compiled with numba: one call per search.

On the cpu backend an evaluation is a handful of small NumPy and OpenCV
calls (the positions product, ``cv2.remap``, the residual's product and
sums) and a step adds :func:`~glaam.candide.pose.compose` and the lip
contact; at N = 1280 samples the calls' own overhead is most of their time.
Here the same work runs in one compiled function per search, so Python
costs nothing per iteration:

- the sample positions from ``p``: :class:`~glaam.candide.projector.Projector`'s
  ``outer(M, w) @ C`` with the person's constant ``C``;
- bilinear sampling of the float frame with clamp-to-edge reads and the
  validity of :func:`glaam.warp.base.valid_samples`, at the exact positions
  (``cv2.remap`` rounds them to 1/32 pixel; see :mod:`glaam.warp.cpu`);
- the residual, its error and ``dp`` as :class:`~glaam.texture.residual.CpuResidual`
  computes them, from its constants (``A Z j`` and float64 sums when every
  sample is valid, ``A d`` with the normalisation over the valid samples otherwise);
- the loop of :meth:`FixedUpdateSearch.run <glaam.tracking.search.FixedUpdateSearch.run>`:
  ``compose``, the lip contact of :class:`~glaam.candide.lips.LipContact`, the
  step sizes, the stopping rule.

The NumPy path stays the reference (the tests compare the two) and the
fallback: without numba (``pip install glaam[fast]``) or with
``GLAAM_KERNEL=numpy`` the search runs in Python.  The matrix products are
plain loops: at 81 x 1280 a vectorised loop beat ``np.dot``'s BLAS call
(measured with ``benchmarks/iteration_floor.py``).

Compilation: ``cache=True`` keeps the machine code next to this file, or, when
the package is installed read-only, in numba's per-user cache (or
``NUMBA_CACHE_DIR``).  The first :class:`CompiledSearch` of a process
compiles or loads it (see ``docs/speed.md`` for the cost) on a dummy frame,
so a tracker's per-frame timings never include it.

The split of a search's time into warp and ``dp`` comes from the processor's
cycle counter read inside the kernel (``llvm.readcyclecounter``), converted
to milliseconds with a rate measured against ``time.perf_counter``.

Convention: as :mod:`glaam.tracking.search`: ``p`` ``(6 + k,)`` float64 in the
pixels of the backend's image; the frame ``(H, W, C)`` float32 in [0, 1]
(C = 1 for gray); textures flattened pixel-major ``(N C,)`` float32.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

try:
    import numba
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic
except ImportError:  # the optional extra glaam[fast]: the NumPy search runs instead
    numba = None

from glaam.candide.lips import TOUCH
from glaam.errors import BackendUnavailableError, GlaamError
from glaam.texture.model import VARIANCE_EPS

#: values of ``GLAAM_KERNEL``: which search ``SearchSettings(kernel="auto")`` runs
KERNELS = ("compiled", "numpy")


def available() -> bool:
    """Whether numba is importable, so the compiled search can run."""
    return numba is not None


def default_kernel() -> str:
    """``"compiled"`` when numba is there, unless ``GLAAM_KERNEL=numpy`` asks for the NumPy search."""
    wanted = os.environ.get("GLAAM_KERNEL", "compiled").strip().lower() or "compiled"
    if wanted not in KERNELS:
        raise GlaamError(f"GLAAM_KERNEL must be one of {', '.join(KERNELS)}, got {wanted!r}")
    return "compiled" if wanted == "compiled" and available() else "numpy"


if numba is not None:
    # error_model="numpy": no zero-division checks in the loops (the divisors are never zero)
    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    # reassociation lets LLVM vectorise the float32 dot products, as BLAS sums in any order
    _jit_dot = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"reassoc", "contract"})

    @intrinsic
    def _ticks(typingctx):
        """The processor's cycle counter (``llvm.readcyclecounter``)."""
        def codegen(context, builder, signature, args):
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                                "llvm.readcyclecounter")
            return builder.call(fn, [])
        return types.int64(), codegen

    @_jit
    def _read_ticks():
        return _ticks()

    @_jit
    def _positions(p, C, coef, V, corners, weights, xy):
        """``xy (2, N)`` float32: the vertices ``outer(M, w) @ C`` (:meth:`Projector.rows`), then
        each sample's three barycentric weights (the rows of the layout's ``B``)."""
        cx, cy, cz = math.cos(p[0]), math.cos(p[1]), math.cos(p[2])
        sx, sy, sz = math.sin(p[0]), math.sin(p[1]), math.sin(p[2])
        s = p[5]
        r0, r1, r2 = cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx
        r3, r4, r5 = sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx
        terms = p.shape[0] - 5  # [1, a_1..a_k]
        m = ((s * r0, s * r1, s * r2, p[3]), (-s * r3, -s * r4, -s * r5, p[4]))
        for r in range(2):
            for j in range(4):
                for t in range(terms):
                    coef[r, j * terms + t] = m[r][j] * (1.0 if t == 0 else p[5 + t])
        for r in range(2):
            v = V[r]
            v[:] = 0.0
            for c in range(C.shape[0]):
                a = coef[r, c]
                crow = C[c]
                for i in range(v.shape[0]):
                    v[i] += a * crow[i]
        vx, vy = V[0], V[1]
        for i in range(corners.shape[0]):
            a, b, c = corners[i, 0], corners[i, 1], corners[i, 2]
            wa, wb, wc = weights[i, 0], weights[i, 1], weights[i, 2]
            xy[0, i] = wa * vx[a] + wb * vx[b] + wc * vx[c]
            xy[1, i] = wa * vy[a] + wb * vy[b] + wc * vy[c]

    @_jit
    def _corner(x, y, h, w):
        """``(x0, x1, row0, row1, fx, fy)``: the clamped cell of ``(x, y)`` and the weights within it."""
        if not (x == x and y == y):  # NaN: read pixel 0 (such a sample is marked invalid)
            x, y = np.float32(0.0), np.float32(0.0)
        x, y = min(max(x, np.float32(-1.0)), np.float32(w)), min(max(y, np.float32(-1.0)), np.float32(h))
        xf, yf = np.floor(x), np.floor(y)
        x0, y0 = np.int32(xf), np.int32(yf)
        return max(x0, 0), min(x0 + 1, w - 1), max(y0, 0) * w, min(y0 + 1, h - 1) * w, x - xf, y - yf

    @_jit
    def _bilinear_gray(f, h, w, xs, ys, j):
        for i in range(xs.shape[0]):
            xa, xb, ra, rb, fx, fy = _corner(xs[i], ys[i], h, w)
            a, b, c, d = f[ra + xa], f[ra + xb], f[rb + xa], f[rb + xb]
            top, bottom = a + (b - a) * fx, c + (d - c) * fx
            j[i] = top + (bottom - top) * fy

    @_jit
    def _bilinear_rgb(f, h, w, xs, ys, j):
        for i in range(xs.shape[0]):
            xa, xb, ra, rb, fx, fy = _corner(xs[i], ys[i], h, w)
            pa, pb, pc, pd = 3 * (ra + xa), 3 * (ra + xb), 3 * (rb + xa), 3 * (rb + xb)
            for k in range(3):
                a, b, c, d = f[pa + k], f[pb + k], f[pc + k], f[pd + k]
                top, bottom = a + (b - a) * fx, c + (d - c) * fx
                j[3 * i + k] = top + (bottom - top) * fy

    @_jit
    def _sample(frame, xy, j, valid):
        """Bilinear samples ``j`` and validity at ``xy``; returns whether all are valid.

        ``frame`` ``(H, W, C)``; clamp-to-edge reads, in float32 as ``cv2.remap``'s."""
        h, w, channels = frame.shape
        f = frame.reshape(-1)
        xs, ys = xy[0], xy[1]
        n = xs.shape[0]
        lo, hi_x, hi_y = np.float32(-0.5), np.float32(w - 0.5), np.float32(h - 0.5)
        bad = 0
        for i in range(n):
            x, y = xs[i], ys[i]
            ok = (x >= lo) & (x <= hi_x) & (y >= lo) & (y <= hi_y)  # NaN fails
            valid[i] = ok
            bad += not ok
        if channels == 1:
            _bilinear_gray(f, h, w, xs, ys, j)
        else:
            _bilinear_rgb(f, h, w, xs, ys, j)
        return bad == 0

    @_jit_dot
    def _matvec(M, v, out):
        """``out = M @ v`` for float32 ``M`` and ``v``, float32 sums as BLAS's."""
        for r in range(M.shape[0]):
            row = M[r]
            acc = np.float32(0.0)
            for i in range(v.shape[0]):
                acc += row[i] * v[i]
            out[r] = acc

    @_jit
    def _residual(j, valid, all_valid, consts, d, z, y):
        """``y = A d`` (float64) and the error ``|r|^2 / D`` of ``j``: :class:`CpuResidual`'s formulas."""
        A, stacked, sums, A_x, x, x_x, n_params, channels = consts
        dim = j.shape[0]
        n = dim // channels
        if all_valid:
            _matvec(stacked, j, z)
            j_j, j_zx, sq = 0.0, 0.0, 0.0
            zx = sums[channels]
            for c in range(channels):
                sc = 0.0
                for i in range(c, dim, channels):
                    ji = np.float64(j[i])
                    sc += ji
                    j_j += ji * ji
                    j_zx += zx[i] * ji
                sq += sc * sc
            t_t = j_j - sq / n
            inv = 1.0 / math.sqrt(t_t / dim + VARIANCE_EPS)
            d_d = t_t * inv * inv - 2.0 * j_zx * inv + x_x
            for r in range(y.shape[0]):
                y[r] = np.float64(z[r]) * inv - A_x[r]
        else:  # normalise over the valid samples, zero the others (normalise_textures, difference)
            count = 0
            for i in range(n):
                count += valid[i]
            count = max(count, 1)
            var = 0.0
            for c in range(channels):
                mean = 0.0
                for i in range(n):
                    if valid[i]:
                        mean += j[i * channels + c]
                mean /= count
                for i in range(n):
                    t = (j[i * channels + c] - mean) if valid[i] else 0.0
                    d[i * channels + c] = t
                    var += t * t
            inv = 1.0 / math.sqrt(var / (count * channels) + VARIANCE_EPS)
            d_d = 0.0
            for i in range(n):
                for c in range(channels):
                    k = i * channels + c
                    v = np.float32((d[k] * inv - x[k]) if valid[i] else 0.0)
                    d[k] = v
                    d_d += np.float64(v) * v
            _matvec(A, d, z)
            for r in range(y.shape[0]):
                y[r] = z[r]
        xi_xi = 0.0
        for r in range(n_params, y.shape[0]):
            xi_xi += y[r] * y[r]
        return max((d_d - xi_xi) / dim, 0.0)

    @_jit
    def _evaluate(p, frame, geometry, j, valid, consts, d, z, y, clock):
        """One iteration at ``p``: positions, samples, ``y`` and the error; ``clock`` adds ticks (warp, dp).

        ``geometry``: ``(C, coef, V, corners, weights, xy)``, :func:`_positions`' arguments."""
        t0 = _ticks()
        C, coef, V, corners, weights, xy = geometry
        _positions(p, C, coef, V, corners, weights, xy)
        all_valid = _sample(frame, xy, j, valid)
        t1 = _ticks()
        error = _residual(j, valid, all_valid, consts, d, z, y)
        clock[0] += t1 - t0
        clock[1] += _ticks() - t1
        return error

    @_jit
    def _feasible(p, lips):
        """:meth:`LipContact.project`: ``p`` itself when the lips do not cross, else a corrected copy."""
        rest, rows, steps, coupling, movable = lips
        pairs, k = rows.shape
        o = np.empty(pairs)
        worst = np.inf
        for a in range(pairs):
            o[a] = rest[a]
            for c in range(k):
                o[a] += rows[a, c] * p[6 + c]
            worst = min(worst, o[a])
        if worst >= -TOUCH or not movable.any():
            return p
        q = p.copy()
        for _ in range(2 * pairs):
            best = -1
            for a in range(pairs):
                if movable[a] and (best < 0 or o[a] < o[best]):
                    best = a
            overlap = o[best]
            if overlap >= -TOUCH:
                break
            for c in range(k):
                q[6 + c] -= overlap * steps[best, c]
            o = o - overlap * coupling[best]
        return q

    @_jit
    def _compose(p, dp, k):
        """:func:`glaam.candide.pose.compose` of ``p`` and ``k dp`` (``dp``: the first entries of ``y``)."""
        out = np.empty_like(p)
        for i in range(p.shape[0]):
            out[i] = p[i] + k * dp[i]
        c, s = math.cos(p[2]), math.sin(p[2])
        d3, d4, d5 = k * dp[3], k * dp[4], k * dp[5]
        out[3] = p[3] + p[5] * (c * d3 - s * d4)
        out[4] = p[4] - p[5] * (s * d3 + c * d4)
        out[5] = p[5] * (1.0 + d5)
        return out

    @_jit
    def _search(p0, frame, geometry, consts, lips, steps, max_iterations, min_improvement, lip_contact,
                js, valids, d, z, ys, errors, clock):
        """The loop of ``FixedUpdateSearch.run``; returns ``(p, error, iterations, converged, slot, n_errors)``.

        ``slot`` indexes the buffers ``js``, ``valids``, ``ys`` that hold the sample at ``p``.
        """
        p = _feasible(p0, lips) if lip_contact else p0
        cur = 0
        e = _evaluate(p, frame, geometry, js[cur], valids[cur], consts, d, z, ys[cur], clock)
        it, n_errors, converged = 1, 1, False
        errors[0] = e
        while it < max_iterations and math.isfinite(e):
            moved = False
            for k in steps:
                pt = _compose(p, ys[cur], k)
                if lip_contact:
                    pt = _feasible(pt, lips)
                other = 1 - cur
                et = _evaluate(pt, frame, geometry, js[other], valids[other], consts, d, z, ys[other], clock)
                it += 1
                if et < e:
                    small = e - et < min_improvement * e
                    p, e, cur, moved = pt, et, other, True
                    errors[n_errors] = e
                    n_errors += 1
                    if small:
                        converged = True
                    break
                if it >= max_iterations:
                    break
            if not moved:
                converged = True
            if converged or not moved:
                break
        return p, e, it, converged, cur, n_errors


def _three_per_row(B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(corners, weights)`` ``(N, 3)`` int64 / float64: the non-zeros of each row of ``B``, zero-padded."""
    B = np.asarray(B, np.float64)
    corners = np.zeros((B.shape[0], 3), np.int64)
    weights = np.zeros((B.shape[0], 3))
    for i, row in enumerate(B):
        nz = np.flatnonzero(row)
        if nz.size > 3:
            raise ValueError("the layout's barycentric matrix has more than three non-zeros in a row")
        corners[i, : nz.size], weights[i, : nz.size] = nz, row[nz]
    return corners, weights


def sample(frame: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's bilinear sampling alone: ``(j, valid)`` of ``frame`` at ``xy``.

    Convention: ``frame`` as :meth:`CompiledSearch.run`; ``xy`` ``(2, N)``
    float32 frame x and y rows; ``j`` ``(N,)`` or ``(N, 3)`` float32, ``valid``
    ``(N,)`` bool, as :meth:`glaam.warp.base.WarpBackend.sample_at` returns them.
    """
    if numba is None:
        raise BackendUnavailableError("the compiled search needs numba: pip install 'glaam[fast]'")
    f = np.ascontiguousarray(frame, np.float32)
    f = f.reshape(f.shape[0], f.shape[1], -1)
    xy = np.ascontiguousarray(xy, np.float32)
    j = np.empty(xy.shape[1] * f.shape[2], np.float32)
    valid = np.empty(xy.shape[1], np.bool_)
    _sample(f, xy, j, valid)
    return (j if f.shape[2] == 1 else j.reshape(-1, 3)), valid


class CompiledSearch:
    """The compiled evaluation and search of one person on one residual.

    ``residual``: a :class:`~glaam.texture.residual.CpuResidual` (its
    constants are read once); ``geometry``: the person's
    :class:`~glaam.candide.projector.PersonGeometry`.  Building one compiles
    (or loads from the cache) and warms up the kernel.

    Convention: ``frame`` of :meth:`evaluate` and :meth:`run`: ``(H, W)`` or
    ``(H, W, 3)`` float32 in [0, 1], what :attr:`glaam.warp.cpu.CpuWarp.floats`
    holds; results as :meth:`glaam.texture.residual.CpuResidual.__call__`
    and :class:`~glaam.tracking.search.SearchResult`.
    """

    #: cycle-counter ticks per millisecond, measured once per process
    _ticks_per_ms: float | None = None

    def __init__(self, residual, geometry):
        if numba is None:
            raise BackendUnavailableError("the compiled search needs numba: pip install 'glaam[fast]'")
        c = residual.constants()
        self.channels = c.channels
        self.n_params = c.n_params
        self._consts = (c.A, c.stacked, c.sums, c.A_x, c.x, float(c.x_x), int(c.n_params), int(c.channels))
        C = np.ascontiguousarray(geometry.vertices.coefficients, np.float64)
        corners, weights = _three_per_row(geometry.layout.barycentric_matrix)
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
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile or load the kernel on a dummy frame, and measure the tick rate once per process."""
        frame = np.full((8, 8, self.channels), 0.5, np.float32)
        p = np.zeros(self._geometry[0].shape[0] // 4 + 5)
        p[3:6] = 4.0, 4.0, 2.0
        self.run(frame, p, (1.0, 0.5), 3, 0.03, True)
        if CompiledSearch._ticks_per_ms is None:
            _read_ticks()  # compiled or loaded outside the interval
            t0, k0 = time.perf_counter(), _read_ticks()
            while time.perf_counter() - t0 < 0.01:  # 10 ms: a rate good to 0.1%
                pass
            t1, k1 = time.perf_counter(), _read_ticks()
            CompiledSearch._ticks_per_ms = (k1 - k0) / ((t1 - t0) * 1e3) if k1 > k0 else 0.0

    def _frame(self, frame: np.ndarray) -> np.ndarray:
        return frame.reshape(frame.shape[0], frame.shape[1], -1)

    def _texture(self, slot: int):
        j = self._js[slot].copy()
        return (j if self.channels == 1 else j.reshape(-1, 3)), self._valids[slot].copy()

    def evaluate(self, frame: np.ndarray, p: np.ndarray):
        """``(dp, error, (j, valid))`` at ``p``: one compiled evaluation."""
        error = _evaluate(np.asarray(p, np.float64), self._frame(frame), self._geometry, self._js[0], self._valids[0], self._consts, self._d, self._z, self._ys[0], self._clock)
        return self._ys[0, : self.n_params].copy(), float(error), self._texture(0)

    def bare_evaluation(self, frame: np.ndarray, p: np.ndarray):
        """A no-argument callable of the kernel's evaluation at ``p`` with nothing around it (benchmarks)."""
        args = (np.asarray(p, np.float64), self._frame(frame), self._geometry, self._js[0], self._valids[0],
                self._consts, self._d, self._z, self._ys[0], self._clock)
        return lambda: _evaluate(*args)

    def run(self, frame: np.ndarray, p0: np.ndarray, steps, max_iterations: int, min_improvement: float,
            lip_contact: bool):
        """``(p, error, iterations, converged, errors, ms_warp, ms_delta_p, (j, valid))`` of one search."""
        errors = np.empty(max_iterations + 1)
        self._clock[:] = 0
        p, e, it, converged, slot, n_errors = _search(
            np.array(p0, np.float64), self._frame(frame), self._geometry, self._consts, self._lips,
            np.asarray(steps, np.float64), int(max_iterations), float(min_improvement), bool(lip_contact),
            self._js, self._valids, self._d, self._z, self._ys, errors, self._clock)
        rate = CompiledSearch._ticks_per_ms or 0.0
        ms_warp, ms_dp = ((self._clock[0] / rate, self._clock[1] / rate) if rate > 0 else (0.0, 0.0))
        return (p, float(e), int(it), bool(converged), errors[:n_errors].tolist(), float(ms_warp), float(ms_dp),
                self._texture(slot))
