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

from dataclasses import dataclass

import numpy as np

from glaam.adapt import correspondence as corr
from glaam.adapt.landmarks import read_landmarks
from glaam.candide.model import CandideModel
from glaam.candide.pose import N_POSE, pose_points, rotation_matrix
from glaam.errors import GlaamError
from glaam.io.images import load_image
from glaam.numerics import median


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
            "median_residual_px": _f(median(r[ok])) if ok.any() else None,
            "max_residual_px": _f(np.max(r[ok])) if ok.any() else None,
            "n_points": int(ok.sum()),
            "iterations": int(self.iterations),
            "residuals_px": {str(i): round(float(v), 3) for i, v in enumerate(r) if np.isfinite(v)},
        }


def _f(x) -> float | None:
    x = float(x)
    return round(x, 6) if np.isfinite(x) else None


def _image_rows(theta, derivatives: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """The first two rows of ``R = Rz Ry Rx`` (:func:`~glaam.candide.pose.rotation_matrix`) of each
    fit, ``(F, 2, 3)``, and with ``derivatives`` theirs of ``dR/drx``, ``dR/dry``, ``dR/drz`` stacked
    ``(F, 6, 3)`` (row ``2a + i``: row ``i`` of the derivative by angle ``a``; else None): the image
    plane's, all a projection needs.

    Convention: ``theta`` ``(F, 3 + ...)``, its first three columns ``rx, ry, rz`` radians.
    """
    R = rotation_matrix(theta[:, :3])[:, :2]
    if not derivatives:
        return R, None
    c, s = np.cos(theta[:, :3]), np.sin(theta[:, :3])
    cx, cy, cz, sx, sy, sz = c[:, 0], c[:, 1], c[:, 2], s[:, 0], s[:, 1], s[:, 2]
    zero = np.zeros_like(cx)
    D = np.stack([
        zero, cz * sy * cx + sz * sx, -cz * sy * sx + sz * cx,  # d/drx
        zero, sz * sy * cx - cz * sx, -sz * sy * sx - cz * cx,
        -cz * sy, cz * cy * sx, cz * cy * cx,  # d/dry
        -sz * sy, sz * cy * sx, sz * cy * cx,
        -sz * cy, -sz * sy * sx - cz * cx, -sz * sy * cx + cz * sx,  # d/drz
        cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx,
    ], axis=-1).reshape(-1, 6, 3)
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
    """Residuals and Jacobian of the cost in the module docstring, for ``F`` fits at once.

    Unknowns ``theta`` ``(F, 6 + k + m)``: ``[rx, ry, rz, tx, ty, log(scale),
    au (k), su (m)]`` per fit; the log keeps the scale positive.  Every fit has
    every correspondence; a landmark a fit lacks weighs 0 in it.

    Convention: ``points68`` ``(F, 68, 2)`` pixels (NaN rows missing); ``d``
    ``(F,)`` each face's pixels per model unit.
    """

    def __init__(self, model, table, points68, opts: FitOptions, d, su_index):
        idx = corr.ibug_indices(table)
        A = corr.selection_matrix(model.n_vertices, table)
        target = np.asarray(points68, float)[:, idx]  # (F, m, 2)
        ok = np.isfinite(target).all(axis=-1)
        self.target = np.where(ok[..., None], target, 0.0)
        self.sw = np.sqrt(corr.weights(table)) * ok / (np.asarray(d, float)[:, None] * opts.sigma_pt)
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
        # the same arrays laid out for residuals(): G = P0 + (theta_def @ B_flat^T).reshape(m, 3), and
        # R's image rows times every basis column at once
        self._B_flat_t = np.ascontiguousarray(self.B.reshape(3 * m, self.n_def).T)
        self._B_rows = np.ascontiguousarray(self.B.transpose(1, 0, 2).reshape(3, m * self.n_def))
        self._sw_rows = np.repeat(self.sw, 2, axis=1)[..., None]  # (F, 2m, 1)
        self._prior_rows = np.diag(prior)
        self._m, self._n = m, n

    def residuals(self, theta, jacobian=True, fits=None):
        """``(r, uv)``, and with ``jacobian`` ``(r, uv, J)``, of the fits ``fits`` (indexes; None:
        all) at ``theta`` ``(len(fits), n)``: the weighted point residuals ``(.., 2m + n)`` (x, y per
        point) then the prior's, the projected points ``(.., m, 2)``, and ``dr / dtheta``
        ``(.., 2m + n, n)``."""
        sel = slice(None) if fits is None else fits
        target, sw = self.target[sel], self.sw[sel]
        R, D = _image_rows(theta, jacobian)
        with np.errstate(over="ignore"):  # a step to a huge scale: an infinite cost, which the solver refuses
            s = np.exp(theta[:, 5])[:, None]
        f, m = len(theta), self._m
        G = self.P0 + (theta[:, N_POSE:] @ self._B_flat_t).reshape(f, m, 3)
        h = G @ R.transpose(0, 2, 1)  # (f, m, 2)
        uv = np.empty((f, m, 2))
        uv[..., 0] = theta[:, 3, None] + s * h[..., 0]
        uv[..., 1] = theta[:, 4, None] - s * h[..., 1]
        r = np.concatenate([((uv - target) * sw[..., None]).reshape(f, -1), self.prior * theta], axis=1)
        if not jacobian:
            return r, uv
        J = np.empty((f, 2 * m + self._n, self._n))
        Jp = J[:, : 2 * m].reshape(f, m, 2, self._n)  # row 2i: point i's x, row 2i + 1: its y
        hd = G @ D.transpose(0, 2, 1)  # (f, m, 6): dh/d(rx, ry, rz), x and y
        s3 = s[..., None]
        Jp[:, :, 0, :3], Jp[:, :, 1, :3] = s3 * hd[..., 0::2], -s3 * hd[..., 1::2]
        Jp[:, :, 0, 3], Jp[:, :, 1, 3], Jp[:, :, 0, 4], Jp[:, :, 1, 4] = 1.0, 0.0, 0.0, 1.0
        Jp[:, :, 0, 5], Jp[:, :, 1, 5] = s * h[..., 0], -s * h[..., 1]
        RB = (R @ self._B_rows).reshape(f, 2, m, self.n_def)
        Jp[:, :, 0, N_POSE:], Jp[:, :, 1, N_POSE:] = s3 * RB[:, 0], -s3 * RB[:, 1]
        J[:, : 2 * m] *= self._sw_rows[sel]
        J[:, 2 * m:] = self._prior_rows
        return r, uv, J


def _solve(H, g):
    """``H^-1 g`` for each of the stacked systems ``H`` ``(f, n, n)``, ``g`` ``(f, n)``, and which
    could be solved ``(f,)``: a singular system's row of the result is left 0."""
    try:
        return np.linalg.solve(H, g[..., None])[..., 0], np.ones(len(H), bool)
    except np.linalg.LinAlgError:  # one at a time, to tell which
        out, solved = np.zeros_like(g), np.ones(len(H), bool)
        for i in range(len(H)):
            try:
                out[i] = np.linalg.solve(H[i], g[i])
            except np.linalg.LinAlgError:
                solved[i] = False
        return out, solved


def _levenberg_marquardt(problem: _Problem, theta, free, max_iter, tolerance=1e-8):
    """Minimise each fit's ``|r|^2`` over the ``free`` unknowns ``(n,)`` from ``theta`` ``(F, n)``;
    returns ``(theta, cost, iterations)``, the last two ``(F,)``.

    The fits run side by side, each with its own damping and its own stop: every operation is
    one NumPy call for all the fits still running.
    """
    theta = np.array(theta, float)
    r, _, J = problem.residuals(theta)
    cost = np.einsum("fi,fi->f", r, r)
    F = len(theta)
    mu = np.full(F, 1e-3)
    iterations = np.zeros(F, int)
    running = np.arange(F)
    every = bool(free.all())
    for it in range(1, max_iter + 1):
        if not running.size:
            break
        iterations[running] = it
        Jf = J if every else J[:, :, free]
        Jt = Jf.transpose(0, 2, 1)
        H = Jt @ Jf
        g = (Jt @ r[..., None])[..., 0]
        damping = np.diagonal(H, axis1=1, axis2=2) + 1e-9
        eye = np.eye(H.shape[1], dtype=bool)
        # each fit's damping raised tenfold until its step lowers its cost, 12 times at most
        trying = np.arange(len(running))  # positions in running
        accepted = np.zeros(len(running), bool)
        cand = theta[running].copy()
        new_cost = np.full(len(running), np.inf)
        steps = np.zeros((len(running), int(free.sum())))
        for _ in range(12):
            if not trying.size:
                break
            fits = running[trying]
            Hd = H[trying].copy()
            Hd[:, eye] += mu[fits][:, None] * damping[trying]
            step, solved = _solve(Hd, -g[trying])
            c = theta[fits].copy()
            c[:, free] += step
            r2, _ = problem.residuals(c, jacobian=False, fits=fits)
            c2 = np.einsum("fi,fi->f", r2, r2)
            better = solved & np.isfinite(c2) & (c2 < cost[fits])
            won = trying[better]
            cand[won], new_cost[won], steps[won], accepted[won] = c[better], c2[better], step[better], True
            mu[fits[~better]] *= 10
            trying = trying[~better]
        # a fit whose step fails 12 times is done; the others move and go on unless they stalled
        moved = running[accepted]
        rel = (cost[moved] - new_cost[accepted]) / np.maximum(cost[moved], 1e-300)
        theta[moved], cost[moved] = cand[accepted], new_cost[accepted]
        mu[moved] = np.maximum(mu[moved] / 10, 1e-9)
        going = (rel >= tolerance) & (np.abs(steps[accepted]).max(axis=1) >= 1e-9)
        running = moved[going]
        if running.size:
            r, _, J = problem.residuals(theta[running], fits=running)
    return theta, cost, iterations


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
    :func:`fit_landmarks_many` fits many faces at once.
    """
    pts = np.asarray(points68, dtype=np.float64)
    if pts.shape != (68, 2):
        raise GlaamError(f"fit_landmarks: need (68, 2) landmarks, got shape {pts.shape}")
    return fit_landmarks_many(model, pts[None], None if image_size is None else [image_size], options, table,
                              None if start is None else [start])[0]


def fit_landmarks_many(model: CandideModel, points68, image_sizes=None, options: FitOptions | None = None,
                       table=corr.TABLE, starts=None) -> list[FitResult]:
    """:func:`fit_landmarks` of each face's points, the faces' solves side by side.

    Each fit is the one :func:`fit_landmarks` makes of its face alone (up to
    rounding): the solver's steps, damping and stop are each face's own;
    only NumPy's calls are shared, a few hundred per solve for any number of
    faces, where one face's solve is about as many calls.

    Parameters
    ----------
    points68 : array_like
        ``(F, 68, 2)`` image pixels, NaN rows missing.
    image_sizes : sequence of ``(width, height)``, optional
        One per face.
    starts : array_like, optional
        ``(F, 6 + k)``: each face's ``start`` (see :func:`fit_landmarks`).

    Returns
    -------
    list of FitResult
        One per face, in order.  Raises :class:`GlaamError` when a face has
        fewer than 8 usable landmarks.
    """
    opts = options or FitOptions()
    pts = np.asarray(points68, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (68, 2):
        raise GlaamError(f"fit_landmarks: need (F, 68, 2) landmarks, got shape {pts.shape}")
    sizes = [None] * len(pts) if image_sizes is None else list(image_sizes)
    su_index = _shape_unit_index(model, opts.shape_units)
    idx = corr.ibug_indices(table)
    A = corr.selection_matrix(model.n_vertices, table)
    model_xy = (A @ model.standard_shape)[:, :2]
    weights = corr.weights(table)
    results: list[FitResult | None] = [None] * len(pts)
    poses, faces = [], []
    for f, p in enumerate(pts):
        ok = np.isfinite(p[idx]).all(1)
        if ok.sum() < 8:
            raise GlaamError(f"fit_landmarks: only {int(ok.sum())} usable landmarks, need at least 8")
        pose0 = similarity_init(model_xy[ok], p[idx[ok]], weights[ok])
        if not np.isfinite(pose0).all() or pose0[5] <= 0:
            results[f] = _failed(model, p, "similarity initialisation failed (degenerate landmarks)", sizes[f])
        else:
            poses.append(pose0)
            faces.append(f)
    if not faces:
        return results
    faces, pose0 = np.array(faces), np.array(poses)
    d = pose0[:, 5]
    problem = _Problem(model, table, pts[faces], opts, d, su_index)
    n = N_POSE + problem.n_def
    pose_only = np.zeros(n, bool)
    pose_only[:N_POSE] = True
    theta0 = np.zeros((len(faces), n))
    theta0[:, :N_POSE] = pose0
    theta0[:, 5] = np.log(d)
    total_it = np.zeros(len(faces), int)
    if starts is not None:
        # each start's pitch, yaw and action units, with the landmarks' own similarity
        start = np.asarray(starts, float)[faces]
        best = theta0.copy()
        best[:, :2] = start[:, :2]
        best[:, N_POSE:N_POSE + problem.k] = start[:, N_POSE:N_POSE + problem.k]
    else:
        # pose alone from each yaw start (the mean face), then everything from the best
        best, best_cost = None, None
        for yaw in opts.yaw_starts:
            theta = theta0.copy()
            theta[:, 1] = yaw
            theta, cost, it = _levenberg_marquardt(problem, theta, pose_only, opts.max_iterations, opts.tolerance)
            total_it += it
            if best is None:
                best, best_cost = theta, cost
            else:
                lower = cost < best_cost
                best[lower], best_cost[lower] = theta[lower], cost[lower]
    theta, cost, it = _levenberg_marquardt(problem, best, np.ones(n, bool), opts.max_iterations, opts.tolerance)
    total_it += it
    for j, f in enumerate(faces):
        params = np.concatenate([theta[j, :N_POSE], theta[j, N_POSE:N_POSE + problem.k]])
        params[5] = np.exp(theta[j, 5])
        su = np.zeros(model.n_shape_units)
        su[su_index] = theta[j, N_POSE + problem.k:]
        result = _evaluate(model, pts[f], params, su, table, sizes[f])
        result.iterations, result.cost = int(total_it[j]), float(cost[j])
        _judge(result, opts, sizes[f])
        results[f] = result
    return results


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
    inner_error = float(median(inner) / iod) if inner.size and iod > 0 else float("nan")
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


__all__ = ["FitOptions", "FitResult", "fit_landmarks", "fit_landmarks_many", "project_model", "similarity_init"]


def fit_face(model: CandideModel, image, landmarks_path):
    """Read one annotated face and fit it: ``(FitResult, landmarks (68, 2), BGR image)``.

    ``image`` is an image file or ``skimage:NAME`` (:func:`glaam.io.images.load_image`);
    ``landmarks_path`` a ``.pts`` / ``.ljson`` file (:func:`glaam.adapt.landmarks.read_landmarks`).
    """
    pts = read_landmarks(landmarks_path)
    img = load_image(image)
    return fit_landmarks(model, pts, image_size=(img.shape[1], img.shape[0])), pts, img
