"""Pose and the 12-parameter vector of eq. (1), projected into frame pixels.

Convention (parameter vector ``p``, absolute, one per frame):
    ``float64`` ``(6 + k,)`` = ``[rx, ry, rz, tx, ty, scale, sigma_1..sigma_k]``.
    ``rx, ry, rz``: radians, ``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` acting on model
    coordinates (x right, y up, z towards the viewer).  Positive ``rx``
    tips the top of the head towards the camera (nod down), positive ``ry``
    turns the nose to the viewer's right, positive ``rz`` rolls the face
    counter-clockwise as the viewer sees it.  ``tx, ty``: frame pixels of the
    model origin (image origin top-left, x right, y down, pixel centres at
    integers).  ``scale``: frame pixels per CANDIDE model unit (``z + 1`` of
    the paper times a fixed pixel size).  ``sigma``: action-unit levels.

Convention (update vector ``dp``, local, the one ``U r`` predicts):
    ``float64`` ``(6 + k,)`` = ``[drx, dry, drz, dtx, dty, dz, dsigma]``:
    radians added to the angles; ``dtx, dty`` in model units along the
    face's own (rolled) x and y axes; ``dz`` a relative scale change,
    ``scale <- scale * (1 + dz)``; ``dsigma`` added.  Because it is relative
    to the current pose, one update matrix serves every position, size and
    roll of the face.  :func:`compose` is the only place this is written.
"""

from __future__ import annotations

import math

import numpy as np

POSE_KEYS = ("rx", "ry", "rz", "tx", "ty", "scale")
N_POSE = len(POSE_KEYS)


def rotation_matrix(angles) -> np.ndarray:
    """``Rz @ Ry @ Rx`` for ``angles = (..., 3)`` radians; returns ``(..., 3, 3)``.

    >>> R = rotation_matrix([0.1, -0.2, 0.3])
    >>> bool(np.allclose(R @ R.T, np.eye(3))), round(float(np.linalg.det(R)), 12)
    (True, 1.0)
    """
    a = np.asarray(angles, float)
    if a.ndim == 1:  # the per-iteration case: Python floats are 10x faster than 0-d arrays
        return np.array(rotation_entries(*a.tolist())).reshape(3, 3)
    c, s = np.cos(a), np.sin(a)
    entries = _entries(c[..., 0], c[..., 1], c[..., 2], s[..., 0], s[..., 1], s[..., 2])
    return np.stack(entries, axis=-1).reshape(a.shape[:-1] + (3, 3))


def rotation_entries(rx: float, ry: float, rz: float) -> tuple[float, ...]:
    """The nine entries of :func:`rotation_matrix`, row-major, for Python-float angles (radians)."""
    return _entries(math.cos(rx), math.cos(ry), math.cos(rz), math.sin(rx), math.sin(ry), math.sin(rz))


def _entries(cx, cy, cz, sx, sy, sz):
    return (
        cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx,
        sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx,
        -sy, cy * sx, cy * cx,
    )


def pose_points(shape, p) -> np.ndarray:
    """Eq. (1) in frame pixels: ``(u, v, depth)`` of every vertex.

    ``u = tx + scale * (R g)_x``, ``v = ty - scale * (R g)_y`` (image y points
    down), ``depth = scale * (R g)_z`` (larger is nearer the camera), where
    ``g`` is ``shape``, the deformed model ``s + S sigma``.

    Convention: ``shape`` ``(..., n, 3)`` model units; ``p`` ``(..., 6+k)``
    (only the pose part is read); result ``(..., n, 3)`` float64, pixels.
    """
    p = np.asarray(p, float)
    R = rotation_matrix(p[..., :3])
    g = np.asarray(shape, float) @ np.swapaxes(R, -1, -2)  # batched matmul: 10x faster than einsum
    s = p[..., 5, None]
    out = np.empty_like(g)
    out[..., 0] = p[..., 3, None] + s * g[..., 0]
    out[..., 1] = p[..., 4, None] - s * g[..., 1]
    out[..., 2] = s * g[..., 2]
    return out


def compose(p, dp) -> np.ndarray:
    """Apply a local update ``dp`` to the absolute parameters ``p``.

    Both ``(..., 6+k)``; broadcasting allowed.  See the module docstring for
    the units.

    >>> p = np.array([0, 0, 0, 320.0, 240.0, 100.0])
    >>> compose(p, [0, 0, 0, 0.1, 0.1, 0.1]).round(9).tolist()
    [0.0, 0.0, 0.0, 330.0, 230.0, 110.0]
    """
    p = np.asarray(p, float)
    dp = np.asarray(dp, float)
    out = p + dp  # broadcasts; angles and action units simply add
    if out.ndim == 1:  # the per-iteration case: Python floats, 10x cheaper than 0-d arrays
        rz, tx, ty, scale = p[2:6].tolist()
        d3, d4, d5 = dp[3:6].tolist() if dp.ndim else (float(dp),) * 3
        c, s = math.cos(rz), math.sin(rz)
    else:
        if dp.shape != out.shape:
            dp = np.broadcast_to(dp, out.shape)
        rz, tx, ty, scale = p[..., 2], p[..., 3], p[..., 4], p[..., 5]
        d3, d4, d5 = dp[..., 3], dp[..., 4], dp[..., 5]
        c, s = np.cos(rz), np.sin(rz)
    out[..., 3] = tx + scale * (c * d3 - s * d4)
    out[..., 4] = ty - scale * (s * d3 + c * d4)
    out[..., 5] = scale * (1.0 + d5)
    return out


def resample_params(p, factor: float, offset=(0.0, 0.0)) -> np.ndarray:
    """Parameters in an image resampled by ``factor`` after cropping at ``offset``.

    The new image's pixel ``(x', y')`` centre shows old position
    ``offset + (x' + 0.5) / factor - 0.5``: the mapping of
    ``cv2.resize(image[oy:, ox:], None, fx=factor, fy=factor)``.  Angles and
    action units are unchanged; ``tx, ty`` move with the pixels and
    ``scale`` is multiplied by ``factor``.  ``factor = 1/f`` with the
    inverse offset maps back (see :func:`unresample_params`).
    """
    out = np.array(p, float, copy=True)
    # a single p (twice per fit): Python floats, as in compose()
    tx, ty, scale = (out[3:6].tolist() if out.ndim == 1 else (out[..., 3], out[..., 4], out[..., 5]))
    out[..., 3] = (tx - offset[0] + 0.5) * factor - 0.5
    out[..., 4] = (ty - offset[1] + 0.5) * factor - 0.5
    out[..., 5] = scale * factor
    return out


def unresample_params(p, factor: float, offset=(0.0, 0.0)) -> np.ndarray:
    """Inverse of :func:`resample_params`: back to the original image's pixels."""
    out = np.array(p, float, copy=True)
    tx, ty, scale = (out[3:6].tolist() if out.ndim == 1 else (out[..., 3], out[..., 4], out[..., 5]))
    out[..., 3] = (tx + 0.5) / factor - 0.5 + offset[0]
    out[..., 4] = (ty + 0.5) / factor - 0.5 + offset[1]
    out[..., 5] = scale / factor
    return out
