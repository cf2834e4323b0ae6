"""Fit CANDIDE-3 to 68 iBUG landmarks: pose, shape units and action units.

The fit minimises, by Levenberg-Marquardt (numpy only, analytic Jacobian)::

    sum_k  w_k |proj_k(p, su) - x_k|^2 / (d sigma_pt)^2          (landmarks)
  + sum_j  (su_j / sigma_su)^2 + sum_i (au_i / sigma_au)^2         (Tikhonov)
  + (rx / sigma_rot)^2 + (ry / sigma_rot)^2                       (weak pose prior)

over the pose ``[rx, ry, rz, tx, ty, scale]``, the six action units and
the shape units, where ``proj_k`` is vertex (or vertex mean) ``k`` of
:mod:`glaam.adapt.correspondence` projected by
:func:`glaam.candide.pose.pose_points`, ``w_k`` its weight and ``d`` the
face size in pixels per model unit from the similarity fit that starts the
search (so ``sigma_pt`` is in model units, independent of the image
resolution).  The pose alone is first fitted from several yaw starts
(the similarity fit gives roll, scale and translation); the full fit starts
from the best of them.

Why these priors (defaults of :class:`FitOptions`):
    ``sigma_pt = 0.02`` model units (the face is ~1.2 wide; this is the
    scatter of manual markup plus CANDIDE's own crudeness).
    ``sigma_su = 0.5``: a CANDIDE shape unit at level 1 moves its vertices
    by 0.1-0.2 model units (e.g. eye separation by 20 % of the inter-ocular
    distance), about the range seen between people, so levels stay
    within about +-1.  ``sigma_au = 1.0``: action units are only mildly held
    back (jaw drop 1 opens the mouth ~0.26 units, a wide-open mouth).
    Shape units that move no corresponding vertex (forehead, skull, most
    z-extensions in a frontal view) stay exactly 0 -- the data say nothing
    about them.

Convention (inputs and outputs):
    ``points68``: ``float64`` ``(68, 2)`` image pixels ``(x, y)``, 0-based,
    origin top-left, y down (:mod:`glaam.adapt.landmarks`); NaN rows are
    missing points.  ``params``: ``(6 + k,)`` as in
    :mod:`glaam.candide.pose` (radians, frame pixels, pixels per model
    unit, AU levels).  ``shape_levels``: ``(n_shape_units,)``
    dimensionless, the model's shape-unit order.  Residuals: pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from glaam.adapt import correspondence as corr
from glaam.adapt.landmarks import read_landmarks
from glaam.candide.model import CandideModel
from glaam.candide.pose import N_POSE, pose_points, rotation_entries
from glaam.errors import GlaamError
from glaam.io.images import load_image


@dataclass(frozen=True)
class FitOptions:
    """Priors and solver settings; see the module docstring for the choices."""

    sigma_pt: float = 0.02
    sigma_su: float = 0.5
    sigma_au: float = 1.0
    sigma_rot: float = 0.7
    yaw_starts: tuple[float, ...] = (0.0, -0.5, 0.5)
    max_iterations: int = 100
    #: The solver stops when a step lowers the cost by less than this fraction of it.
    tolerance: float = 1e-8
    #: A fit whose median inner-point residual exceeds this fraction of the
    #: inter-ocular distance is reported as failed.
    max_inner_error: float = 0.15
    #: Shape units to fit (keys); None: all of them.
    shape_units: tuple[str, ...] | None = None


@dataclass
class FitResult:
    """The outcome of :func:`fit_landmarks`.

    Convention:
        ``params`` ``(6 + k,)`` and ``shape_levels`` ``(n_su,)`` as in the
        module docstring.  ``residuals`` ``(68,)`` pixels, the distance from
        each landmark to its fitted model point, NaN where the landmark has
        no CANDIDE vertex (or is missing).  ``model_points`` ``(68, 2)``
        the fitted model points in image pixels (NaN likewise).  ``iod``
        pixels between the outer eye corners (iBUG 36, 45).
        ``inner_error``: median residual of the inner points (brows, eyes,
        nose, mouth) divided by ``iod``.
    """

    params: np.ndarray
    shape_levels: np.ndarray
    residuals: np.ndarray
    model_points: np.ndarray
    iod: float
    inner_error: float
    success: bool
    reason: str = ""
    iterations: int = 0
    cost: float = float("nan")
    image_size: tuple[int, int] | None = None

    def fit_summary(self) -> dict:
        """A JSON-ready summary for :attr:`glaam.candide.adaptation.Adaptation.fit`."""
        r = self.residuals
        ok = np.isfinite(r)
        return {
            "method": "glaam.adapt.fit_landmarks (iBUG-68, regularised LM)",
            "success": bool(self.success),
            "reason": self.reason,
            "iod_px": _f(self.iod),
            "inner_error_iod": _f(self.inner_error),
            "median_residual_px": _f(np.median(r[ok])) if ok.any() else None,
            "max_residual_px": _f(np.max(r[ok])) if ok.any() else None,
            "n_points": int(ok.sum()),
            "iterations": int(self.iterations),
            "residuals_px": {str(i): round(float(v), 3) for i, v in enumerate(r) if np.isfinite(v)},
        }


def _f(x) -> float | None:
    x = float(x)
    return round(x, 6) if np.isfinite(x) else None


def _image_rows(theta, derivatives: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """The first two rows of ``R = Rz Ry Rx`` (:func:`~glaam.candide.pose.rotation_matrix`), ``(2, 3)``,
    and with ``derivatives`` theirs of ``dR/drx``, ``dR/dry``, ``dR/drz`` stacked ``(6, 3)`` (row
    ``2a + i``: row ``i`` of the derivative by angle ``a``; else None): the image plane's, all a
    projection needs.  Python floats: a dozen NumPy calls on 3x3 arrays cost more than the products.

    Convention: ``theta`` ``(3 + ...,)``, its first three ``rx, ry, rz`` radians.
    """
    rx, ry, rz = (float(v) for v in theta[:3])
    R = np.array(rotation_entries(rx, ry, rz)[:6]).reshape(2, 3)
    if not derivatives:
        return R, None
    cx, cy, cz, sx, sy, sz = math.cos(rx), math.cos(ry), math.cos(rz), math.sin(rx), math.sin(ry), math.sin(rz)
    D = np.array([
        (0.0, cz * sy * cx + sz * sx, -cz * sy * sx + sz * cx),  # d/drx
        (0.0, sz * sy * cx - cz * sx, -sz * sy * sx - cz * cx),
        (-cz * sy, cz * cy * sx, cz * cy * cx),  # d/dry
        (-sz * sy, sz * cy * sx, sz * cy * cx),
        (-sz * cy, -sz * sy * sx - cz * cx, -sz * sy * cx + cz * sx),  # d/drz
        (cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx),
    ])
    return R, D


def similarity_init(model_xy: np.ndarray, image_xy: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Least-squares 2D similarity from model ``(x, y)`` (y up) to image pixels.

    Returns the pose ``[0, 0, rz, tx, ty, scale]`` (``(6,)``) that maps the
    model points best onto the image points with weights ``w`` (Umeyama).
    """
    a = np.column_stack([model_xy[:, 0], -model_xy[:, 1]])  # y down, like the image
    w = w / w.sum()
    ma, mb = w @ a, w @ image_xy
    A, B = a - ma, image_xy - mb
    var = w @ (A ** 2).sum(1)
    c = w @ (A[:, 0] * B[:, 0] + A[:, 1] * B[:, 1])  # s cos
    s_ = w @ (A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0])  # s sin (image frame, y down)
    scale = np.hypot(c, s_) / var
    theta = np.arctan2(s_, c)
    # image-frame angle theta (clockwise on screen) is a roll rz = -theta
    t = mb - scale * np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]) @ ma
    return np.array([0.0, 0.0, -theta, t[0], t[1], scale])


class _Problem:
    """Residuals and Jacobian of the cost in the module docstring.

    Unknowns ``theta`` ``(6 + k + m,)``: ``[rx, ry, rz, tx, ty, log(scale),
    au (k), su (m)]``; the log keeps the scale positive.
    """

    def __init__(self, model, table, points68, opts: FitOptions, d: float, su_index):
        idx = corr.ibug_indices(table)
        A = corr.selection_matrix(model.n_vertices, table)
        ok = np.isfinite(points68[idx]).all(1)
        A = A[ok]
        self.target = points68[idx[ok]]
        self.sw = np.sqrt(corr.weights(table)[ok]) / (d * opts.sigma_pt)
        self.P0 = A @ model.standard_shape
        basis = np.concatenate([model.action_basis, model.shape_basis[:, :, su_index]], axis=2)
        self.B = np.einsum("mv,vcj->mcj", A, basis)
        self.k = model.n_action_units
        self.n_def = basis.shape[2]
        prior = np.zeros(N_POSE + self.n_def)
        prior[0] = prior[1] = 1.0 / opts.sigma_rot  # rz, tx, ty, log(scale): free
        prior[N_POSE:N_POSE + self.k] = 1.0 / opts.sigma_au
        prior[N_POSE + self.k:] = 1.0 / opts.sigma_su
        self.prior = prior
        m, n = len(self.P0), N_POSE + self.n_def
        # the same arrays laid out for residuals(): G = P0 + (B_flat @ theta_def).reshape(m, 3), and
        # R's image rows times every basis column at once
        self._B_flat = self.B.reshape(3 * m, self.n_def)
        self._B_rows = np.ascontiguousarray(self.B.transpose(1, 0, 2).reshape(3, m * self.n_def))
        self._sw_rows = np.repeat(self.sw, 2)[:, None]
        self._prior_rows = np.diag(prior)
        self._m, self._n = m, n

    def residuals(self, theta, jacobian=True):
        """``(r, uv)``, and with ``jacobian`` ``(r, uv, J)``: the weighted point residuals (x, y per
        point) then the prior's, the projected points ``(m, 2)``, and ``dr / dtheta``."""
        R, D = _image_rows(theta, jacobian)
        s = math.exp(theta[5])
        m = self._m
        G = self.P0 + (self._B_flat @ theta[N_POSE:]).reshape(m, 3)
        h = G @ R.T  # (m, 2)
        uv = np.empty((m, 2))
        uv[:, 0] = theta[3] + s * h[:, 0]
        uv[:, 1] = theta[4] - s * h[:, 1]
        r = np.concatenate([((uv - self.target) * self.sw[:, None]).ravel(), self.prior * theta])
        if not jacobian:
            return r, uv
        J = np.empty((2 * m + self._n, self._n))
        Jp = J[: 2 * m].reshape(m, 2, self._n)  # row 2i: point i's x, row 2i + 1: its y
        hd = G @ D.T  # (m, 6): dh/d(rx, ry, rz), x and y
        Jp[:, 0, :3], Jp[:, 1, :3] = s * hd[:, 0::2], -s * hd[:, 1::2]
        Jp[:, 0, 3], Jp[:, 1, 3], Jp[:, 0, 4], Jp[:, 1, 4] = 1.0, 0.0, 0.0, 1.0
        Jp[:, 0, 5], Jp[:, 1, 5] = s * h[:, 0], -s * h[:, 1]
        RB = (R @ self._B_rows).reshape(2, m, self.n_def)
        Jp[:, 0, N_POSE:], Jp[:, 1, N_POSE:] = s * RB[0], -s * RB[1]
        J[: 2 * m] *= self._sw_rows
        J[2 * m:] = self._prior_rows
        return r, uv, J


def _levenberg_marquardt(problem: _Problem, theta, free, max_iter, tolerance=1e-8):
    """Minimise ``|r|^2`` over the ``free`` unknowns; returns (theta, cost, iterations)."""
    r, _, J = problem.residuals(theta)
    cost = r @ r
    mu = 1e-3
    it = 0
    every = bool(free.all())
    for it in range(1, max_iter + 1):
        Jf = J if every else J[:, free]
        H = Jf.T @ Jf
        g = Jf.T @ r
        damping = np.diag(H) + 1e-9
        improved = False
        for _ in range(12):
            Hd = H + np.diag(mu * damping)
            try:
                step = -np.linalg.solve(Hd, g)
            except np.linalg.LinAlgError:
                mu *= 10
                continue
            cand = theta.copy()
            cand[free] += step
            r2, _ = problem.residuals(cand, jacobian=False)
            c2 = r2 @ r2
            if np.isfinite(c2) and c2 < cost:
                improved = True
                break
            mu *= 10
        if not improved:
            break
        rel = (cost - c2) / max(cost, 1e-300)
        theta, cost = cand, c2
        mu = max(mu / 10, 1e-9)
        r, _, J = problem.residuals(theta)
        if rel < tolerance or np.abs(step).max() < 1e-9:
            break
    return theta, cost, it


def _shape_unit_index(model: CandideModel, keys) -> np.ndarray:
    if keys is None:
        return np.arange(model.n_shape_units)
    unknown = set(keys) - set(model.shape_unit_keys)
    if unknown:
        raise GlaamError(f"unknown shape units {sorted(unknown)}; known: {', '.join(model.shape_unit_keys)}")
    return np.array([model.shape_unit_keys.index(k) for k in keys], dtype=np.int64)


def fit_landmarks(model: CandideModel, points68, image_size=None, options: FitOptions | None = None,
                  table=corr.TABLE, start=None) -> FitResult:
    """Fit pose, shape units and action units of ``model`` to iBUG-68 points.

    ``points68``: ``(68, 2)`` 0-based image pixels (NaN rows: missing).
    ``image_size``: ``(width, height)`` if known; a fit whose face centre
    falls outside the image is then reported as failed.  ``start``: the
    parameters ``(6 + k,)`` of a fit of the same face (a neighbouring
    frame's): its pitch, yaw and action units, with the landmarks' own 2D
    similarity for the rest, start one solve of every unknown, in place of
    the pose-alone solves from each yaw start.  Raises
    :class:`GlaamError` for input of the wrong shape; a fit that does not
    converge to plausible values returns ``success=False`` with a reason.
    """
    opts = options or FitOptions()
    pts = np.asarray(points68, dtype=np.float64)
    if pts.shape != (68, 2):
        raise GlaamError(f"fit_landmarks: need (68, 2) landmarks, got shape {pts.shape}")
    su_index = _shape_unit_index(model, opts.shape_units)
    idx = corr.ibug_indices(table)
    ok = np.isfinite(pts[idx]).all(1)
    if ok.sum() < 8:
        raise GlaamError(f"fit_landmarks: only {int(ok.sum())} usable landmarks, need at least 8")
    A = corr.selection_matrix(model.n_vertices, table)[ok]
    w = corr.weights(table)[ok]
    pose0 = similarity_init((A @ model.standard_shape)[:, :2], pts[idx[ok]], w)
    d = pose0[5]
    if not np.isfinite(pose0).all() or d <= 0:
        return _failed(model, pts, "similarity initialisation failed (degenerate landmarks)", image_size)
    problem = _Problem(model, table, pts, opts, d, su_index)
    n = N_POSE + problem.n_def
    pose_only = np.zeros(n, bool)
    pose_only[:N_POSE] = True
    everything = np.ones(n, bool)

    # pose alone from each yaw start (the mean face), then everything from the best
    best = None
    total_it = 0
    if start is not None:
        theta = np.zeros(n)
        theta[:N_POSE] = pose0
        theta[5] = np.log(d)
        theta[:2] = np.asarray(start, float)[:2]
        theta[N_POSE:N_POSE + problem.k] = np.asarray(start, float)[N_POSE:N_POSE + problem.k]
        best = (theta, None)
    for yaw in opts.yaw_starts if start is None else ():
        theta = np.zeros(n)
        theta[:N_POSE] = pose0
        theta[1] = yaw
        theta[5] = np.log(d)
        theta, cost, it = _levenberg_marquardt(problem, theta, pose_only, opts.max_iterations, opts.tolerance)
        total_it += it
        if best is None or cost < best[1]:
            best = (theta, cost)
    theta, cost, it = _levenberg_marquardt(problem, best[0], everything, opts.max_iterations, opts.tolerance)
    total_it += it
    params = np.concatenate([theta[:N_POSE], theta[N_POSE:N_POSE + problem.k]])
    params[5] = np.exp(theta[5])
    su = np.zeros(model.n_shape_units)
    su[su_index] = theta[N_POSE + problem.k:]
    result = _evaluate(model, pts, params, su, table, image_size)
    result.iterations, result.cost = total_it, float(cost)
    _judge(result, opts, image_size)
    return result


def project_model(model: CandideModel, params, shape_levels=None) -> np.ndarray:
    """All vertices posed into the image: ``(n_vertices, 3)`` ``(u, v, depth)`` pixels.

    ``params``: ``(6 + k,)``, or just the pose ``(6,)`` (action units 0).
    """
    params = np.asarray(params, float)
    sigma = params[N_POSE:] if params.size > N_POSE else np.zeros(model.n_action_units)
    return pose_points(model.shape(sigma, shape_levels), params)


def _evaluate(model, pts, params, su, table, image_size) -> FitResult:
    verts = project_model(model, params, su)[:, :2]
    idx = corr.ibug_indices(table)
    A = corr.selection_matrix(model.n_vertices, table)
    model_points = np.full((68, 2), np.nan)
    model_points[idx] = A @ verts
    residuals = np.linalg.norm(model_points - pts, axis=1)
    iod = float(np.linalg.norm(pts[corr.IBUG_OUTER_EYE_CORNERS[0]] - pts[corr.IBUG_OUTER_EYE_CORNERS[1]]))
    inner = residuals[list(corr.IBUG_INNER)]
    inner = inner[np.isfinite(inner)]
    inner_error = float(np.median(inner) / iod) if inner.size and iod > 0 else float("nan")
    size = tuple(int(v) for v in image_size) if image_size is not None else None
    return FitResult(params=params, shape_levels=su, residuals=residuals, model_points=model_points,
                     iod=iod, inner_error=inner_error, success=True, image_size=size)


def _judge(result: FitResult, opts: FitOptions, image_size) -> None:
    p = result.params
    if not (np.isfinite(p).all() and np.isfinite(result.shape_levels).all()):
        result.success, result.reason = False, "non-finite parameters"
    elif not p[5] > 0:
        result.success, result.reason = False, "non-positive scale"
    elif not np.isfinite(result.inner_error):
        result.success, result.reason = False, "cannot measure the error (outer eye corners missing)"
    elif result.inner_error > opts.max_inner_error:
        result.success = False
        result.reason = (f"residual too large: median inner-point residual {result.inner_error:.3f} "
                         f"of the inter-ocular distance > {opts.max_inner_error}")
    elif image_size is not None and not (0 <= p[3] < image_size[0] and 0 <= p[4] < image_size[1]):
        result.success, result.reason = False, "fitted face centre outside the image"


def _failed(model, pts, reason, image_size) -> FitResult:
    nan2 = np.full((68, 2), np.nan)
    params = np.full(N_POSE + model.n_action_units, np.nan)
    return FitResult(params=params, shape_levels=np.zeros(model.n_shape_units), residuals=np.full(68, np.nan),
                     model_points=nan2, iod=float("nan"), inner_error=float("nan"), success=False,
                     reason=reason, image_size=tuple(image_size) if image_size is not None else None)


__all__ = ["FitOptions", "FitResult", "fit_landmarks", "project_model", "similarity_init"]


def fit_face(model: CandideModel, image, landmarks_path):
    """Read one annotated face and fit it: ``(FitResult, landmarks (68, 2), BGR image)``.

    ``image`` is an image file or ``skimage:NAME`` (:func:`glaam.io.images.load_image`);
    ``landmarks_path`` a ``.pts`` / ``.ljson`` file (:func:`glaam.adapt.landmarks.read_landmarks`).
    """
    pts = read_landmarks(landmarks_path)
    img = load_image(image)
    return fit_landmarks(model, pts, image_size=(img.shape[1], img.shape[0])), pts, img
