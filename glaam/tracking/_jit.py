"""The numba functions of :mod:`glaam.tracking.kernel` (imported only when the compiled search runs).

Importing this module imports numba (about a second); :mod:`glaam.tracking.kernel`
does so on the first :class:`~glaam.tracking.kernel.CompiledSearch`, so the NumPy
path and the GL backend never pay for it.  Conventions as in that module.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from glaam.candide.lips import TOUCH
from glaam.gl import calls as gl
from glaam.texture.model import VARIANCE_EPS

# error_model="numpy": no zero-division checks in the loops (the divisors are never zero)
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@intrinsic
def _ticks(typingctx):
    """The processor's cycle counter (``llvm.readcyclecounter``)."""
    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])
    return types.int64(), codegen


@intrinsic
def _call(typingctx, address, args):
    """Call the C function at ``address`` (int64) with ``args``, a tuple of integers passed as their
    own widths (uint32 as a C ``unsigned``, int64 as a ``ptrdiff_t`` or a pointer); it returns nothing."""
    if not isinstance(address, types.Integer) or not isinstance(args, types.BaseTuple) \
            or not all(isinstance(t, types.Integer) for t in args.types):
        return None

    def codegen(context, builder, signature, llargs):
        function, values = llargs
        arg_types = signature.args[1].types
        fnty = ir.FunctionType(ir.VoidType(), [context.get_value_type(t) for t in arg_types])
        builder.call(builder.inttoptr(function, fnty.as_pointer()),
                     [builder.extract_value(values, i) for i in range(len(arg_types))])
        return context.get_dummy_value()
    return types.none(address, args), codegen


@_jit
def _read_ticks():
    return _ticks()


@_jit
def _vertices(p, C, coef, V):
    """``V (2, n)`` float64: the vertices ``outer(M, w) @ C`` at ``p`` (:meth:`Projector.rows`)."""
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


@_jit
def _extent(p, C, coef, V):
    """``(x_min, y_min, x_max, y_max)`` of the vertices at ``p`` (:func:`_vertices`)."""
    _vertices(p, C, coef, V)
    return V[0].min(), V[1].min(), V[0].max(), V[1].max()


@_jit
def _window_rect(p, C, coef, V, margin, working_scale, size_step, h, w):
    """:func:`glaam.warp.window.window_rect` of the vertices' extent at ``p`` (:func:`_extent`) widened by
    ``margin`` model units all round, as the tracker's window takes it: ``(x0, y0, x1, y1, n)``."""
    x_min, y_min, x_max, y_max = _extent(p, C, coef, V)
    scale = p[5]
    m = margin * scale
    x0 = min(max(math.floor(x_min - m), 0), w - 1)
    y0 = min(max(math.floor(y_min - m), 0), h - 1)
    x1 = min(max(math.ceil(x_max + m) + 1, x0 + 1), w)
    y1 = min(max(math.ceil(y_max + m) + 1, y0 + 1), h)
    n = math.ceil(scale / working_scale - 1e-9)
    if size_step > 1:
        step = size_step * max(n, 1)
        x1, y1 = min(x0 - (x0 - x1) // step * step, w), min(y0 - (y0 - y1) // step * step, h)
    return x0, y0, x1, y1, n


@_jit
def _positions(p, C, coef, V, corners, weights, xy):
    """``xy (2, N)`` float32: the vertices (:func:`_vertices`), then each sample's three
    barycentric weights (the rows of the layout's ``B``)."""
    _vertices(p, C, coef, V)
    vx, vy = V[0], V[1]
    for i in range(corners.shape[0]):
        a, b, c = corners[i, 0], corners[i, 1], corners[i, 2]
        wa, wb, wc = weights[i, 0], weights[i, 1], weights[i, 2]
        xy[0, i] = wa * vx[a] + wb * vx[b] + wc * vx[c]
        xy[1, i] = wa * vy[a] + wb * vy[b] + wc * vy[c]


@_jit
def _corner(x, y, h, w):
    """``(x0, x1, row0, row1, fx, fy)``: the clamped cell of ``(x, y)`` and the weights within it.

    The position is first rounded to the nearest 1/32 pixel (ties to even), as
    ``cv2.remap``'s interpolation table rounds it: the kernel reproduces the
    reference's samples rather than changing them.
    """
    if not (x == x and y == y):  # NaN: read pixel 0 (such a sample is marked invalid)
        x, y = np.float32(0.0), np.float32(0.0)
    x, y = min(max(x, np.float32(-1.0)), np.float32(w)), min(max(y, np.float32(-1.0)), np.float32(h))
    x, y = np.round(x * np.float32(32.0)) / np.float32(32.0), np.round(y * np.float32(32.0)) / np.float32(32.0)
    xf, yf = np.floor(x), np.floor(y)
    x0, y0 = np.int32(xf), np.int32(yf)
    # x0 is w at x = w (an invalid sample): its reads clamp to the last column as the others'
    xa, ya = min(max(x0, 0), w - 1), min(max(y0, 0), h - 1)
    return xa, min(x0 + 1, w - 1), ya * w, min(y0 + 1, h - 1) * w, x - xf, y - yf


@_jit
def _bilinear_gray(f, h, w, xs, ys, j):
    unit = np.float32(1.0 / 255.0)
    for i in range(xs.shape[0]):
        xa, xb, ra, rb, fx, fy = _corner(xs[i], ys[i], h, w)
        a, b = np.float32(f[ra + xa]), np.float32(f[ra + xb])
        c, d = np.float32(f[rb + xa]), np.float32(f[rb + xb])
        top, bottom = a + (b - a) * fx, c + (d - c) * fx
        j[i] = (top + (bottom - top) * fy) * unit


@_jit
def _bilinear_rgb(f, h, w, xs, ys, j):
    unit = np.float32(1.0 / 255.0)
    for i in range(xs.shape[0]):
        xa, xb, ra, rb, fx, fy = _corner(xs[i], ys[i], h, w)
        pa, pb, pc, pd = 3 * (ra + xa), 3 * (ra + xb), 3 * (rb + xa), 3 * (rb + xb)
        for k in range(3):
            a, b = np.float32(f[pa + k]), np.float32(f[pb + k])
            c, d = np.float32(f[pc + k]), np.float32(f[pd + k])
            top, bottom = a + (b - a) * fx, c + (d - c) * fx
            j[3 * i + k] = (top + (bottom - top) * fy) * unit


@_jit
def _sample(frame, xy, j, valid):
    """Bilinear samples ``j`` and validity at ``xy``; returns whether all are valid.

    ``frame`` ``(H, W, C)`` uint8; clamp-to-edge reads, float32 arithmetic, ``j`` in [0, 1]."""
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


@_jit
def _gl_bind(h):
    """Bind what ``sample.comp``'s dispatch reads (handles ``h``, :mod:`glaam.gl.calls`): its program, the
    positions' uniform buffer and the samples' storage buffer at their bindings and on the copy targets
    that :func:`_sample_gl` writes and reads, the frame texture on its unit."""
    u = np.uint32
    _call(h[gl.USE_PROGRAM], (u(h[gl.PROGRAM]),))
    _call(h[gl.BIND_BUFFER_BASE], (u(gl.GL_UNIFORM_BUFFER), u(h[gl.POSITIONS_BINDING]), u(h[gl.POSITIONS])))
    _call(h[gl.BIND_BUFFER_BASE], (u(gl.GL_SHADER_STORAGE_BUFFER), u(h[gl.SAMPLES_BINDING]), u(h[gl.SAMPLES])))
    _call(h[gl.ACTIVE_TEXTURE], (u(gl.GL_TEXTURE0 + h[gl.FRAME_UNIT]),))
    _call(h[gl.BIND_TEXTURE], (u(gl.GL_TEXTURE_2D), u(h[gl.FRAME])))
    _call(h[gl.BIND_BUFFER], (u(gl.GL_COPY_WRITE_BUFFER), u(h[gl.POSITIONS])))
    _call(h[gl.BIND_BUFFER], (u(gl.GL_COPY_READ_BUFFER), u(h[gl.SAMPLES])))


@_jit
def _sample_gl(h, xy, pad, j, valid):
    """:func:`_sample` through ``sample.comp`` (bound by :func:`_gl_bind`): the positions ``xy`` into its
    uniform block (through ``pad`` ``(2, 4 ceil(N / 4))`` where it has columns), one dispatch, the
    samples into ``j`` and their validity into ``valid``; returns whether all are valid.

    Convention: ``xy`` ``(2, N)`` float32 frame x and y rows (C-contiguous, as ``pad``); ``j``
    ``(N C,)`` float32 in [0, 1] pixel-major and ``valid`` ``(N,)`` bool, contiguous, written in
    place, as ``sample.comp`` lays them out (the texture vector, then a byte per sample)."""
    u, i64 = np.uint32, np.int64
    n = xy.shape[1]
    src = xy
    if pad.shape[1] > 0:
        pad[:, :n] = xy
        src = pad
    _call(h[gl.BUFFER_SUB_DATA], (u(gl.GL_COPY_WRITE_BUFFER), i64(0), i64(4 * src.size), i64(src.ctypes.data)))
    _call(h[gl.DISPATCH_COMPUTE], (u(h[gl.GROUPS]), u(1), u(1)))
    _call(h[gl.MEMORY_BARRIER], (u(gl.GL_BUFFER_UPDATE_BARRIER_BIT),))
    _call(h[gl.GET_BUFFER_SUB_DATA], (u(gl.GL_COPY_READ_BUFFER), i64(0), i64(4 * j.size), i64(j.ctypes.data)))
    _call(h[gl.GET_BUFFER_SUB_DATA], (u(gl.GL_COPY_READ_BUFFER), i64(h[gl.VALID_OFFSET]), i64(n),
                                      i64(valid.ctypes.data)))
    all_valid = True
    for i in range(n):
        all_valid &= valid[i]
    return all_valid


@_jit
def _matvec(M, v, out):
    """``out = M @ v`` for float32 ``M`` and ``v``: BLAS's sgemv, as NumPy's ``@`` calls it."""
    np.dot(M, v, out)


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
def _solve(j, valid, consts, d, z, y):
    """:func:`_residual` of a sample whose validity is not yet summed (the GL read-back's)."""
    all_valid = True
    for i in range(valid.shape[0]):
        all_valid &= valid[i]
    return _residual(j, valid, all_valid, consts, d, z, y)


@_jit
def _evaluate(p, frame, gl_sampling, geometry, j, valid, consts, d, z, y, clock):
    """One iteration at ``p``: positions, samples, ``y`` and the error; ``clock`` adds ticks (warp, dp).

    ``geometry``: ``(C, coef, V, corners, weights, xy)``, :func:`_positions`' arguments; the samples of
    ``frame`` (:func:`_sample`) or, where ``gl_sampling`` ``(handles, pad)`` has handles, of the GL
    warp's (:func:`_sample_gl`, bound)."""
    t0 = _ticks()
    C, coef, V, corners, weights, xy = geometry
    _positions(p, C, coef, V, corners, weights, xy)
    handles, pad = gl_sampling
    all_valid = _sample(frame, xy, j, valid) if handles.shape[0] == 0 else _sample_gl(handles, xy, pad, j, valid)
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
def _rule(et, e, it, step, n_steps, max_iterations, min_improvement):
    """The decision of ``FixedUpdateSearch.run``'s loop after each evaluation: ``et`` the error of the point
    just evaluated, the ``it``-th evaluation, tried at step index ``step`` from the best point so far
    (error ``e``; ``step`` -1: the start).  Returns ``(taken, converged, next)``: whether the point
    becomes the best, whether the search has converged, and the step index of the next point to
    evaluate from the best (-1: the search ends)."""
    if step < 0:  # the start
        return True, False, 0 if it < max_iterations and math.isfinite(et) else -1
    if et < e:
        if e - et < min_improvement * e:
            return True, True, -1
        return True, False, 0 if it < max_iterations and math.isfinite(et) else -1  # the first step again
    if it < max_iterations and step + 1 < n_steps:
        return False, False, step + 1
    return False, True, -1  # no step lowered the error (or the iterations ran out on one that did not)


@_jit
def _candidate(p, dp, k, lips, lip_contact, low, high):
    """The feasible ``compose(p, k dp)``: its action units clipped into the bounds, then the lips'
    contact."""
    pt = _within(_compose(p, dp, k), low, high)
    return _feasible(pt, lips) if lip_contact else pt


@_jit
def _within(p, low, high):
    """``p`` with its action units clipped into ``[low, high]`` (a copy when any moves); empty bounds:
    ``p`` itself (:meth:`FixedUpdateSearch._bounded`)."""
    if low.shape[0] == 0:
        return p
    inside = True
    for c in range(low.shape[0]):
        inside &= low[c] <= p[6 + c] <= high[c]
    if inside:
        return p
    q = p.copy()
    for c in range(low.shape[0]):
        q[6 + c] = min(max(p[6 + c], low[c]), high[c])
    return q


@_jit
def _search(p0, frame, gl_sampling, geometry, consts, lips, steps, max_iterations, min_improvement, lip_contact,
            low, high, js, valids, d, z, ys, errors, clock, pairs, gray, ps):
    """The loop of ``FixedUpdateSearch.run`` (:func:`_rule`), then the :func:`_structure` of the sample
    it ends on.

    Returns ``(slot, error, iterations, converged, n_errors, warp ticks, dp ticks, contrast,
    sharpness)``, scalars only (a returned array would be boxed anew on every call): ``slot``
    indexes the buffers ``ps``, ``js``, ``valids``, ``ys`` that hold the point it ends on and its
    sample, ``errors[:n_errors]`` are the errors after each accepted step (the first at the start);
    ``low``, ``high`` the action units' bounds (empty: none); ``ps`` each slot's point;
    ``pairs`` the texture's neighbour pairs ``(a, b)`` and ``gray`` a buffer, as :func:`_structure`'s;
    ``frame`` and ``gl_sampling`` as :func:`_evaluate`'s.
    """
    clock[0] = clock[1] = 0
    if gl_sampling[0].shape[0] > 0:
        _gl_bind(gl_sampling[0])
    start = _within(p0, low, high)
    ps[0] = _feasible(start, lips) if lip_contact else start
    e, it, step, cur, n_errors, converged, slot = np.inf, 0, -1, 0, 0, False, 0
    while True:
        et = _evaluate(ps[slot], frame, gl_sampling, geometry, js[slot], valids[slot], consts, d, z, ys[slot], clock)
        it += 1
        taken, converged, step = _rule(et, e, it, step, steps.shape[0], max_iterations, min_improvement)
        if taken:
            e, cur = et, slot
            errors[n_errors] = et
            n_errors += 1
        if step < 0:
            break
        slot = 1 - cur
        ps[slot] = _candidate(ps[cur], ys[cur], steps[step], lips, lip_contact, low, high)
    contrast, sharpness = _structure(js[cur], valids[cur], consts[7], pairs[0], pairs[1], gray)
    return cur, e, it, converged, n_errors, clock[0], clock[1], contrast, sharpness


@_jit
def _fit(p0, x0, y0, factor, p, landmarks, j, valid, frame, gl_sampling, geometry, consts, lips, steps,
         max_iterations, min_improvement, lip_contact, low, high, js, valids, d, z, ys, errors, clock, pairs, gray,
         ps):
    """:func:`_search` of a window cut at ``(x0, y0)`` and resized by ``factor`` from a start ``p0`` in the
    frame's pixels: ``p`` the point it ends on and ``landmarks`` ``(n, 2)`` its vertices, both in the
    frame's pixels (:meth:`Window.to_window <glaam.warp.window.Window.to_window>` and back,
    :func:`glaam.candide.pose.resample_params`'s arithmetic), ``j`` ``(N C,)`` float32 and ``valid``
    ``(N,)`` bool its sample (copies of its slot's: the caller's own arrays, filled here, cost less
    than copies made in Python).  Returns :func:`_search`'s."""
    q0 = p0.copy()
    q0[3] = (p0[3] - x0 + 0.5) * factor - 0.5
    q0[4] = (p0[4] - y0 + 0.5) * factor - 0.5
    q0[5] = p0[5] * factor
    out = _search(q0, frame, gl_sampling, geometry, consts, lips, steps, max_iterations, min_improvement,
                  lip_contact, low, high, js, valids, d, z, ys, errors, clock, pairs, gray, ps)
    q = ps[out[0]]
    p[:] = q
    p[3] = (q[3] + 0.5) / factor - 0.5 + x0
    p[4] = (q[4] + 0.5) / factor - 0.5 + y0
    p[5] = q[5] / factor
    V = geometry[2]
    _vertices(p, geometry[0], geometry[1], V)
    for i in range(V.shape[1]):
        landmarks[i, 0] = V[0, i]
        landmarks[i, 1] = V[1, i]
    j[:] = js[out[0]]
    valid[:] = valids[out[0]]
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"reassoc", "contract", "nsz"})
def _structure(j, valid, channels, a, b, gray):
    """``(contrast, sharpness)`` of :func:`glaam.texture.structure.texture_structure`, float64 sums.

    ``j`` the flat texture ``(N C,)``; ``a``, ``b`` the neighbour pairs' texture indices; ``gray``
    an ``(N,)`` float64 buffer.  The sums may be reassociated (vectorised): they are of at most a
    few thousand terms, so that moves them by ~1e-13 relative."""
    n = valid.shape[0]
    third = 1.0 / 3.0
    n_valid = 0
    for i in range(n):
        if channels == 1:
            gray[i] = np.float64(j[i])
        else:
            k = 3 * i
            gray[i] = np.float64(j[k]) * third + np.float64(j[k + 1]) * third + np.float64(j[k + 2]) * third
        n_valid += valid[i]
    if n_valid < 0.1 * n:
        return 0.0, 0.0
    squares, pairs, total, var = 0.0, 0, 0.0, 0.0
    if n_valid == n:  # the tracker's case: no branches, so the loops vectorise
        for i in range(n):
            total += gray[i]
        mean = total / n
        for i in range(n):
            var += (gray[i] - mean) * (gray[i] - mean)
        for k in range(a.shape[0]):
            d = gray[a[k]] - gray[b[k]]
            squares += d * d
        pairs = a.shape[0]
    else:
        for i in range(n):
            if valid[i]:
                total += gray[i]
        mean = total / n_valid
        for i in range(n):
            if valid[i]:
                var += (gray[i] - mean) * (gray[i] - mean)
        for k in range(a.shape[0]):
            if valid[a[k]] and valid[b[k]]:
                d = gray[a[k]] - gray[b[k]]
                squares += d * d
                pairs += 1
    var /= n_valid
    sharp = squares / pairs / (2.0 * var) if var > 0 and pairs > 0 else 0.0
    return math.sqrt(var), sharp
